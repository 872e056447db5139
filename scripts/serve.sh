#!/usr/bin/env bash
# Set up .venv with the runtime extra only (no torch) and serve the shipped default models on port 8000.
# Usage: scripts/serve.sh [python -m service args...]   (e.g. --port 9000, --models DIR)
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/venv.sh
ensure_venv serve
exec "$PY" -m service --host "${HOST:-0.0.0.0}" --port "${PORT:-8000}" "$@"
