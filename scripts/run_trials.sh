#!/usr/bin/env bash
# Table I in simulation: closed-loop trials with the Franka Panda on the test objects (never trained on, sized to fit
# the gripper), at the paper's three camera heights and at 70 cm (a height no model was trained at), for each shipped
# model; each served model's figures are written into its manifest (the service ranks its defaults by them).
# Resumable: rerun to continue an interrupted run.
# Knobs (environment): TRIALS (per height per mode), MODES, ROBOT, OUT, SEED, MODELS, OBJECTS, HEIGHTS.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
TRIALS=${TRIALS:-100}
MODES=${MODES:-"rgbd depth grey_depth"}
ROBOT=${ROBOT:-panda}
OUT=${OUT:-runs/trials}
SEED=${SEED:-0}
MODELS=${MODELS:-service/models}
OBJECTS=${OBJECTS:-test}
HEIGHTS=${HEIGHTS:-"0.35 0.45 0.55 0.70"}
RECORD=$([ "$MODELS" = service/models ] && echo --record || true)
for mode in $MODES; do
  # shellcheck disable=SC2086
  "$PY" -m sim_harness trials --serve "$MODELS" --objects "$OBJECTS" --heights $HEIGHTS --trials "$TRIALS" \
    --mode "$mode" --robot "$ROBOT" --seed "$SEED" --out "$OUT" --snapshots $RECORD
done
