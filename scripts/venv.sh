# Sourced by serve.sh and test.sh: make sure $VENV exists with the given extra installed (pinned by constraints.txt).
# Torch is installed first, as the CPU build, only for extras that need it, so pip never resolves a CUDA build.
# Usage: ensure_venv EXTRA [with-torch]
VENV=${VENV:-.venv}
PY="$VENV/bin/python"

ensure_venv() {
  local extra=$1 torch=${2:-}
  local stamp="$VENV/.installed-$extra"
  [ -x "$PY" ] || python3 -m venv "$VENV"
  if [ ! -f "$stamp" ] || [ pyproject.toml -nt "$stamp" ] || [ constraints.txt -nt "$stamp" ]; then
    "$PY" -m pip install -q --upgrade pip
    if [ -n "$torch" ]; then
      "$PY" -m pip install -q torch==2.13.0 ${TORCH_INDEX_URL:+--index-url "$TORCH_INDEX_URL"}
    fi
    "$PY" -m pip install -q -c constraints.txt -e ".[$extra]"
    touch "$stamp"
  fi
}
