"""The grasp viewer: a static page (plain HTML + a little JS, no build step) and a sample frame, served at /ui.

The page is one more client of the public API: it posts the multipart request to /v1/grasp and draws the response,
so nothing here reads a request or touches the pipeline. Every file is static and holds no secret, hence it is
served without the API key; the key the user types travels only with the page's API calls, which stay guarded.
A strict Content-Security-Policy keeps the page from loading or sending anything outside this service.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from fastapi import APIRouter
from fastapi.responses import FileResponse, RedirectResponse

STATIC = Path(__file__).resolve().parent / "static"
PAGE = "/ui"
FILES = {  # URL path -> file under static/ and its media type
    PAGE: ("viewer.html", "text/html; charset=utf-8"),
    "/ui/viewer.js": ("viewer.js", "text/javascript; charset=utf-8"),
    "/ui/viewer.css": ("viewer.css", "text/css; charset=utf-8"),
    "/ui/sample/depth.png": ("sample/depth.png", "image/png"),
    "/ui/sample/rgb.png": ("sample/rgb.png", "image/png"),
    "/ui/sample/camera.json": ("sample/camera.json", "application/json"),
}
PUBLIC_PATHS = frozenset({"/", *FILES})
HEADERS = {
    "Content-Security-Policy": "default-src 'none'; script-src 'self'; style-src 'self'; img-src 'self' data:; "
    "connect-src 'self'; base-uri 'none'; form-action 'none'; frame-ancestors 'none'",
    "X-Content-Type-Options": "nosniff",
    "Cache-Control": "no-cache",
}


def serve(path: Path, media_type: str) -> Callable[[], FileResponse]:
    """One route per listed file: no part of a URL ever reaches the file system."""

    async def file() -> FileResponse:
        return FileResponse(path, media_type=media_type, headers=HEADERS)

    return file


def router() -> APIRouter:
    """The page's routes, left out of the OpenAPI schema: they are not part of the API contract."""
    routes = APIRouter(include_in_schema=False)

    @routes.get("/")
    async def home() -> RedirectResponse:
        return RedirectResponse(PAGE)

    for url, (name, media_type) in FILES.items():
        routes.add_api_route(url, serve(STATIC / name, media_type), methods=["GET", "HEAD"])
    return routes
