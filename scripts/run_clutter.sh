#!/usr/bin/env bash
# Clutter removal (VGN's protocol) at the full size of the whole-workspace goals: piles of 5 and 10 and packed scenes
# of 5, 20 rounds per height at 45 / 55 / 70 cm, Panda, for each object set; one output folder per set and scene.
# Resumable: rerun to continue an interrupted run (each folder resumes at its first unfinished round).
# Knobs (environment): ROUNDS, HEIGHTS, SETS, SCENES (scene:objects-per-round), MODELS, MODE, SEED, OUT.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
ROUNDS=${ROUNDS:-20}
HEIGHTS=${HEIGHTS:-"0.45 0.55 0.70"}
SETS=${SETS:-"test adversarial"}
SCENES=${SCENES:-"pile:5 packed:5 pile:10"}
MODELS=${MODELS:-service/models}
MODE=${MODE:-rgbd}
SEED=${SEED:-7}
OUT=${OUT:-runs/clutter}
for objects in $SETS; do
  for scene in $SCENES; do
    kind=${scene%%:*}
    n=${scene##*:}
    # shellcheck disable=SC2086
    "$PY" -m sim_harness clutter --serve "$MODELS" --objects "$objects" --scene "$kind" --objects-per-round "$n" \
      --rounds "$ROUNDS" --heights $HEIGHTS --mode "$MODE" --robot panda --seed "$SEED" \
      --out "$OUT/${objects}_${kind}${n}"
  done
done
