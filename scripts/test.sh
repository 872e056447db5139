#!/usr/bin/env bash
# Set up .venv with every extra, install the browser the viewer's tests drive, and run ruff and the whole test
# suite (what CI runs).
# Usage: scripts/test.sh [pytest args...]
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/venv.sh

# Debian's chromium and chromedriver, installed with apt-get when missing; without apt-get the browser tests skip.
ensure_browser() {
  if command -v chromedriver >/dev/null && { command -v chromium >/dev/null || command -v chromium-browser >/dev/null; }; then
    return
  fi
  if ! command -v apt-get >/dev/null; then
    echo "no apt-get here: chromium and chromedriver not installed, the viewer's browser tests will be skipped"
    return
  fi
  local sudo=""
  [ "$(id -u)" -eq 0 ] || sudo="sudo"
  $sudo apt-get update -qq
  $sudo env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium chromium-driver
}

ensure_venv all with-torch
ensure_browser
"$VENV/bin/ruff" check .
set +e
"$PY" -m pytest -q "$@"
rc=$?
set -e
if [ "$rc" -eq 5 ]; then
  echo "pytest collected no tests"
  rc=0
fi
exit "$rc"
