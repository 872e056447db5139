#!/usr/bin/env bash
# The whole suite on a slowed CPU: pinned to one core that a busy loop of our own shares for at most HOG_S seconds
# (default 1800), so every test sees about half a core. No test may depend on speed; this run shows they do not.
# Usage: scripts/test_slowed.sh [pytest args...]   (needs `taskset`, from util-linux)
set -euo pipefail
cd "$(dirname "$0")/.."
CORE=${CORE:-0}
HOG_S=${HOG_S:-1800}
taskset -c "$CORE" timeout "$HOG_S" python3 -c "while True: pass" &
hog=$!
trap 'kill "$hog" 2>/dev/null || true' EXIT
taskset -c "$CORE" bash scripts/test.sh "$@"
