#!/usr/bin/env bash
# Table I in simulation: closed-loop trials with the Franka Panda on the test objects (never trained on), at the
# paper's three camera heights, for each shipped model. Resumable: rerun to continue an interrupted run.
# Knobs (environment): TRIALS (per height per mode), MODES, ROBOT, OUT, SEED.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
TRIALS=${TRIALS:-100}
MODES=${MODES:-"rgbd depth grey_depth"}
ROBOT=${ROBOT:-panda}
OUT=${OUT:-runs/trials}
SEED=${SEED:-0}
for mode in $MODES; do
  "$PY" -m sim_harness trials --serve service/models --objects test --heights 0.35 0.45 0.55 --trials "$TRIALS" \
    --mode "$mode" --robot "$ROBOT" --seed "$SEED" --out "$OUT" --snapshots
done
