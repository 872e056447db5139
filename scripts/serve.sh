#!/usr/bin/env bash
# Set up .venv with the runtime extra only (no torch) and serve the shipped default models on port 8000.
# Usage: scripts/serve.sh [python -m service args...]   (e.g. --port 9000, --models DIR)
set -euo pipefail
cd "$(dirname "$0")/.."
VENV=${VENV:-.venv}
PY="$VENV/bin/python"
stamp="$VENV/.installed-serve"
if [ ! -x "$PY" ]; then
  python3 -m venv "$VENV"
fi
if [ ! -f "$stamp" ] || [ pyproject.toml -nt "$stamp" ] || [ constraints.txt -nt "$stamp" ]; then
  "$PY" -m pip install -q --upgrade pip
  "$PY" -m pip install -q -c constraints.txt -e ".[serve]"
  touch "$stamp"
fi
exec "$PY" -m service --host "${HOST:-0.0.0.0}" --port "${PORT:-8000}" "$@"
