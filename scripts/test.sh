#!/usr/bin/env bash
# Set up .venv with every extra and run ruff and the whole test suite (what CI runs).
# Usage: scripts/test.sh [pytest args...]
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/venv.sh
ensure_venv all with-torch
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
