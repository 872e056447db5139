#!/usr/bin/env bash
# Reproduce the shipped models end to end: generate the synthetic data (multi-view, dense labels), train UG-Net V2
# on RGB-D with the metric view and the grey+depth and depth-only networks, evaluate (rectangle metric image-wise
# and object-wise, and sim-verified on the unseen objects), export ONNX + manifest + weights to service/models/.
# Every step is seeded and resumable: rerun the script after an interruption and it continues.
# The shipped models were trained on the first 4,000 images (their object-wise split: SPLIT_4000); GO_ON=1 instead
# goes on from the shipped weights (service/models/ugnet_MODE.pt) on all 12,000 images (SPLIT_12000) — measured and
# not better on the validation images (README), kept for a later round.
# Knobs (environment): IMAGES, TEST_IMAGES, SEED, GO_ON, STEPS_RGBD, STEPS_WIDTH, STEPS_FT, STEPS_GO_ON_RGBD,
# STEPS_GO_ON_DEPTH, STEPS_GO_ON_GREY, BATCH, TRAIN_CROP.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
IMAGES=${IMAGES:-12000}
TEST_IMAGES=${TEST_IMAGES:-1000}
SEED=${SEED:-2026}
GO_ON=${GO_ON:-0}
STEPS_RGBD=${STEPS_RGBD:-3000}
STEPS_WIDTH=${STEPS_WIDTH:-600}
STEPS_FT=${STEPS_FT:-500}
BATCH=${BATCH:-8}
TRAIN_CROP=${TRAIN_CROP:-160}
DATA=data/synth
OBJECT_TEST=data/synth_test_objects
# Object-wise splits of the default data (seed 2026): the first 4,000 images' split, and the same extended to the
# 12,000 with `train --extend-split` (every object of the first keeps its side, so nothing validated or tested on
# in one round is trained on in a later one). A split lists image ids: data beyond them is simply not used.
SPLIT_4000=model_export/splits/synth_object_4000.json
SPLIT_12000=model_export/splits/synth_object_12000.json
TRAIN=(--epochs 1000 --batch-size "$BATCH" --train-crop "$TRAIN_CROP" --bf16 --lr-schedule cosine --resume
       --seed "$SEED")

# Training images come from the train object split; the object-wise test set from objects never trained on
# (pybullet_data random_urdfs ids ending in 0, sized to fit the gripper), the objects the closed-loop trials use.
# (The shipped models' data: 96 antipodal + 24 random candidates per scene; the generator's default is now 128 + 32.)
LABELS=(--antipodal 96 --random 24)
"$PY" -m sim_harness dataset --out "$DATA" --images "$IMAGES" --seed "$SEED" --workers 2 "${LABELS[@]}"
"$PY" -m sim_harness dataset --out "$OBJECT_TEST" --images "$TEST_IMAGES" --seed $((SEED + 1)) --workers 2 \
  --objects test "${LABELS[@]}"

if [ "$GO_ON" != 1 ]; then
  # RGB-D from scratch (all maps at lambda 1), then a second stage with the width map's error weighted 10x: at
  # lambda 1 the angle maps' larger errors take the shared features and the width regresses to its mean. The other
  # modes are fine-tuned from the second stage with the same weighting.
  "$PY" -m model_export train --data "$DATA" --mode rgbd --out runs/ugnet_rgbd_base --max-steps "$STEPS_RGBD" \
    --split "$SPLIT_4000" --val-every 750 "${TRAIN[@]}"
  "$PY" -m model_export train --data "$DATA" --mode rgbd --out runs/ugnet_rgbd --max-steps "$STEPS_WIDTH" \
    --split "$SPLIT_4000" --init-from runs/ugnet_rgbd_base/best.pt --lr 5e-4 --val-every 750 "${TRAIN[@]}" \
    --width-weight 10
  for mode in grey_depth depth; do
    "$PY" -m model_export train --data "$DATA" --mode "$mode" --out "runs/ugnet_$mode" --max-steps "$STEPS_FT" \
      --split "$SPLIT_4000" --init-from runs/ugnet_rgbd/best.pt --lr 5e-4 --val-every 750 "${TRAIN[@]}" \
      --width-weight 10
  done
else
  # Go on from the shipped weights, each mode from its own, on all 12,000 images.
  go_on() {
    "$PY" -m model_export train --data "$DATA" --mode "$1" --out "runs/ugnet_$1" --max-steps "$2" \
      --split "$SPLIT_12000" --init-from "service/models/ugnet_$1.pt" --lr 3e-4 --val-every 1000 "${TRAIN[@]}" \
      --width-weight 10
  }
  go_on rgbd "${STEPS_GO_ON_RGBD:-2000}"
  go_on depth "${STEPS_GO_ON_DEPTH:-1200}"
  go_on grey_depth "${STEPS_GO_ON_GREY:-800}"
fi

# Decoding: widths measured in the relief (the export default for metric models), and grasps picked on Q smoothed
# with sigma 8 model pixels (chosen on the validation images by `sim_harness verify --split ... --subset val`:
# top-1 58 / 69 / 74 / 78 / 76 / 73 % for sigma 2 / 4 / 6 / 8 / 10 / 12); quality stays Q smoothed with sigma 2.
# Exported once to evaluate the ONNX as served, then again with that evaluation in the manifest.
SELECT_SIGMA=${SELECT_SIGMA:-8}
for mode in rgbd grey_depth depth; do
  run=runs/ugnet_$mode
  onnx=service/models/ugnet_$mode.onnx
  "$PY" -m model_export export --checkpoint "$run/best.pt" --out "$onnx" --select-sigma "$SELECT_SIGMA"
  "$PY" -m model_export evaluate --onnx "$onnx" --data "$OBJECT_TEST" --out "$run/object_wise.json"
  "$PY" -m model_export export --checkpoint "$run/best.pt" --out "$onnx" --select-sigma "$SELECT_SIGMA" \
    --evaluation "$run/object_wise.json"
done
for mode in rgbd depth grey_depth; do
  "$PY" -m sim_harness verify --serve service/models --data "$OBJECT_TEST" --images 1000 --mode "$mode" \
    --out "runs/ugnet_$mode/verify"
done
# The int8 variants, calibrated on training frames, with their accuracy cost on the unseen-object test set and their
# load-time reference check; the service serves one in place of its source only where, on the CPU it runs on, it has
# >= 1.5x the throughput with every core busy, is no slower alone, and costs <= 1 point of top-1.
for mode in rgbd depth grey_depth; do
  "$PY" -m model_export quantize --onnx "service/models/ugnet_$mode.onnx" --data "$DATA" --eval-data "$OBJECT_TEST" \
    --variants int8
done
