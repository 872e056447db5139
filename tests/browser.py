"""Headless Chromium driven through chromedriver (selenium), for the viewer's browser tests and its README screenshot.

Uses the system's browser (Debian's `chromium` and `chromium-driver`, installed by scripts/test.sh), never one
downloaded at run time: selenium is given both paths, so its driver manager is not consulted. The flags keep the
browser from calling home (no background networking, component updates or sync), so every request it makes is one
the page made.

    python -m tests.browser docs/viewer.png   # the README screenshot: the shipped models on the sample frame
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from selenium import webdriver
from selenium.webdriver.chrome.service import Service
from selenium.webdriver.common.by import By
from selenium.webdriver.remote.webdriver import WebDriver
from selenium.webdriver.support.ui import WebDriverWait

FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync")
MISSING = ("chromium and chromedriver are not installed (scripts/test.sh installs them with "
           "`apt-get install chromium chromium-driver` where apt-get exists)")


def binaries() -> tuple[str, str] | None:
    """(browser, driver) paths, or None when either is missing."""
    browser = shutil.which("chromium") or shutil.which("chromium-browser")
    driver = shutil.which("chromedriver")
    return (browser, driver) if browser and driver else None


@contextmanager
def chromium(window: tuple[int, int] = (1400, 1000)) -> Iterator[WebDriver]:
    found = binaries()
    if found is None:
        raise RuntimeError(MISSING)
    browser, driver = found
    with tempfile.TemporaryDirectory(prefix="viewer-chromium-") as profile:
        options = webdriver.ChromeOptions()
        options.binary_location = browser
        for flag in (*FLAGS, f"--user-data-dir={profile}", f"--window-size={window[0]},{window[1]}"):
            options.add_argument(flag)
        session = webdriver.Chrome(service=Service(driver), options=options)
        try:
            yield session
        finally:
            session.quit()


def answered(page: WebDriver, timeout_s: float = 60.0) -> None:
    """Wait until the page shows the grasp table or an error."""
    WebDriverWait(page, timeout_s).until(
        lambda p: p.find_element(By.ID, "grasps").is_displayed() or p.find_element(By.ID, "error").is_displayed()
    )


def screenshot(out: Path) -> None:
    """The whole page with the sample frame answered by the shipped models, as a PNG."""
    from bench.server import CHECK_ENV, ServiceProcess
    from service.settings import DEFAULT_MODEL_DIR

    with ServiceProcess(DEFAULT_MODEL_DIR, env=CHECK_ENV) as server, chromium() as page:
        page.get(server.url + "/ui")
        page.find_element(By.ID, "sample").click()
        answered(page)
        height = page.execute_script(
            "return document.documentElement.scrollHeight + window.outerHeight - window.innerHeight")
        page.set_window_size(page.get_window_size()["width"], height)
        page.save_screenshot(str(out))


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m tests.browser", description=screenshot.__doc__)
    parser.add_argument("out", type=Path, help="PNG to write, e.g. docs/viewer.png")
    screenshot(parser.parse_args(argv).out)


if __name__ == "__main__":
    main()
