#!/usr/bin/env bash
# Fine-tune the shipped RGB-D network for real cameras and measure it before it ships: generate real-camera scenes
# (table edges with the floor below, bins, cameras tilted up to 30 deg, glare holes, 1-5 objects of the train set
# plus the hard composites and superquadrics), fine-tune from service/models/ugnet_rgbd.pt on them (object-wise
# split), export and quantise into a candidate model folder (a copy of service/models with the RGB-D files
# replaced), calibrate its quality on the split's held-out objects, and run Table I and the real-scene trials with
# it. Nothing in service/models changes: copy the candidate's ugnet_rgbd* files there if its figures are better.
# Plain-table scenes of the train set (as the shipped network was trained on) are generated beside them and train
# too (`--extra-data`), so that the fine-tune does not forget the paper's scene.
# Every step is seeded and resumable: rerun the script after an interruption and it continues.
# Knobs (environment): IMAGES, TABLE_IMAGES (0: no plain-table scenes), SEED, STEPS, LR, TRIALS, SCENE_TRIALS, RUN,
# OUT, SPLIT (a split.json to reuse, e.g. an earlier run's, so the held-out images are the same).
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
IMAGES=${IMAGES:-1600}
TABLE_IMAGES=${TABLE_IMAGES:-800}
SEED=${SEED:-2027}
STEPS=${STEPS:-1500}
LR=${LR:-2e-4}
TRIALS=${TRIALS:-100}
SCENE_TRIALS=${SCENE_TRIALS:-100}
DATA=data/real
TABLE_DATA=data/table
RUN=${RUN:-runs/ugnet_rgbd_real}
SPLIT=${SPLIT:-}
OUT=${OUT:-runs/real_models}

"$PY" -m sim_harness dataset --out "$DATA" --images "$IMAGES" --seed "$SEED" --workers 2 --objects train_real \
  --clutter 1 5 --layouts table=0.4,table_edge=0.3,bin=0.3 --tilt-deg 30 --glare 0.002 --table-textures 0.6 \
  --texture-kinds 6 --antipodal 96 --random 24 --samples 8

EXTRA=()
if [ "$TABLE_IMAGES" -gt 0 ]; then
  "$PY" -m sim_harness dataset --out "$TABLE_DATA" --images "$TABLE_IMAGES" --seed $((SEED + 1)) --workers 2 \
    --objects train --clutter 1 2 --antipodal 96 --random 24 --samples 4
  EXTRA=(--extra-data "$TABLE_DATA")
fi
SPLIT_ARGS=(--split-kind object)
[ -n "$SPLIT" ] && SPLIT_ARGS=(--split "$SPLIT")

"$PY" -m model_export train --data "$DATA" "${EXTRA[@]}" --mode rgbd --out "$RUN" --max-steps "$STEPS" \
  --epochs 1000 --batch-size 8 --train-crop 160 --init-from service/models/ugnet_rgbd.pt --lr "$LR" \
  --lr-schedule cosine --width-weight 10 "${SPLIT_ARGS[@]}" --val-every 500 --seed "$SEED" --resume

mkdir -p "$OUT"
cp service/models/*.onnx service/models/*.json service/models/*.npz "$OUT"/
rm -f "$OUT"/ugnet_rgbd_int8.*
"$PY" -m model_export export --checkpoint "$RUN/best.pt" --out "$OUT/ugnet_rgbd.onnx" --select-sigma 8
"$PY" -m model_export quantize --onnx "$OUT/ugnet_rgbd.onnx" --data "$DATA" --split "$RUN/split.json" \
  --eval-data "$DATA" --variants int8
"$PY" -m sim_harness calibrate --models "$OUT" --mode rgbd --data "$DATA" --split "$RUN/split.json" \
  --images 150 --out "$RUN/calibration"

# Offline, on the split's test images (real-camera scenes of objects the fine-tune never saw): rectangle top-1 and
# the top grasp executed in each image's own scene, the shipped network beside the candidate.
for folder in service/models "$OUT"; do
  tag=$([ "$folder" = "$OUT" ] && echo candidate || echo shipped)
  "$PY" -m model_export evaluate --onnx "$folder/ugnet_rgbd.onnx" --data "$DATA" --split "$RUN/split.json" \
    --subset test --out "$RUN/evaluate_$tag.json"
  GRASP_VARIANT=int8 "$PY" -m sim_harness verify --serve "$folder" --data "$DATA" --split "$RUN/split.json" \
    --subset test --mode rgbd --out "$RUN/verify_$tag"
done

# Table I (the paper's scene, test objects, Panda) and the real scenes at 45 cm, int8 pinned as the figures before.
export GRASP_VARIANT=int8
"$PY" -m sim_harness trials --serve "$OUT" --objects test --heights 0.35 0.45 0.55 0.70 --trials "$TRIALS" \
  --mode rgbd --robot panda --seed 0 --out "$RUN/trials" --snapshots --record
for scene in table_edge bin bin_unbounded tilted; do
  "$PY" -m sim_harness trials --serve "$OUT" --objects test --heights 0.45 --trials "$SCENE_TRIALS" --mode rgbd \
    --robot panda --seed 0 --scene "$scene" --out "$RUN/scene_$scene"
done
