#!/usr/bin/env bash
# Reproduce the shipped models end to end: generate the synthetic data, train UG-Net V2 on RGB-D, fine-tune the
# grey+depth and depth-only networks from it, evaluate image-wise and object-wise, export to service/models/.
# Every step is seeded and resumable: rerun the script after an interruption and it continues where it stopped.
# Knobs (environment): IMAGES, SEED, STEPS_RGBD, STEPS_FT, TEST_IMAGES.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
IMAGES=${IMAGES:-3000}
SEED=${SEED:-2026}
STEPS_RGBD=${STEPS_RGBD:-2000}
STEPS_FT=${STEPS_FT:-400}
TEST_IMAGES=${TEST_IMAGES:-200}
DATA=data/synth
OBJECT_TEST=data/synth_test_objects
LABELS=(--antipodal 16 --random 4 --retests 1)
TRAIN=(--epochs 30 --batch-size 4 --bf16 --crop-fraction 0.6 --val-every 400 --lr-schedule cosine --resume)

# Training images come from the train object split; the object-wise test set from objects never trained on
# (pybullet_data random_urdfs ids ending in 0), the same objects the closed-loop trials use.
"$PY" -m sim_harness dataset --out "$DATA" --images "$IMAGES" --seed "$SEED" --workers 2 "${LABELS[@]}"

"$PY" -m model_export train --data "$DATA" --mode rgbd --out runs/ugnet_rgbd --max-steps "$STEPS_RGBD" \
  --split-kind image --seed "$SEED" "${TRAIN[@]}"
for mode in grey_depth depth; do
  "$PY" -m model_export train --data "$DATA" --mode "$mode" --out "runs/ugnet_$mode" --max-steps "$STEPS_FT" \
    --split runs/ugnet_rgbd/split.json --init-from runs/ugnet_rgbd/best.pt --lr 5e-4 --seed "$SEED" "${TRAIN[@]}"
done

"$PY" -m sim_harness dataset --out "$OBJECT_TEST" --images "$TEST_IMAGES" --seed $((SEED + 1)) --workers 2 \
  --objects test "${LABELS[@]}"
for mode in rgbd grey_depth depth; do
  run=runs/ugnet_$mode
  "$PY" -m model_export evaluate --checkpoint "$run/best.pt" --data "$DATA" --split "$run/split.json" \
    --subset test --out "$run/image_wise.json"
  "$PY" -m model_export evaluate --checkpoint "$run/best.pt" --data "$OBJECT_TEST" --out "$run/object_wise.json"
  "$PY" -m model_export export --checkpoint "$run/best.pt" --out "service/models/ugnet_$mode.onnx" \
    --evaluation "$run/image_wise.json" "$run/object_wise.json"
done
# The int8 variant of every model, calibrated on training frames, with its accuracy cost on the test split and its
# load-time reference check; the service serves it in place of its source only where it is >= 1.5x as fast.
for mode in rgbd grey_depth depth; do
  "$PY" -m model_export quantize --onnx "service/models/ugnet_$mode.onnx" --data "$DATA" \
    --split "runs/ugnet_$mode/split.json" --eval-data "$DATA" --variants int8
done
