#!/usr/bin/env bash
# Table II baselines: GG-CNN2 and GR-ConvNet (RGB-D) trained on the same synthetic set and split as UG-Net V2,
# evaluated image-wise and object-wise by the same code, exported with manifests to runs/baselines/ARCH/, and run
# through the same closed-loop trials, served by the same service. Run scripts/train_models.sh first (its data,
# split and object-wise test set). The metric view and decoding of the shipped models (widths measured in the
# relief, grasps picked on Q smoothed with sigma 8), the shipped models' split of the first 4,000 images, their
# batches of 8 windows of 160 px, and their step count (3,600 = 3,000 + 600) in one stage with the width error x10.
# Seeded and resumable like it. Then each baseline clears clutter as the shipped models do (scripts/run_clutter.sh).
# IMAGES below 4,000 trains on the split's images among the first IMAGES of the data (the same scenes: a smaller
# generation of the same seeded data, e.g. `python -m sim_harness dataset --out data/synth --images 1200 --seed 2026
# --antipodal 96 --random 24`), where the shipped models' 4,000 were not generated; without the object-wise test
# set (data/synth_test_objects) its evaluation and the sim-verified rate are left out, and say so.
# Knobs (environment): ARCHS (which baselines, in order), STEPS_GGCNN2, STEPS_GRCONVNET, IMAGES, BF16, TRIALS (per
# height; 0: none), VERIFY_IMAGES (sim-verified test images), CLUTTER_SETS and CLUTTER_SCENES (scripts/run_clutter.sh's
# SETS and SCENES; empty: none), CLUTTER_ROUNDS, SEED.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
SEED=${SEED:-2026}
STEPS_GGCNN2=${STEPS_GGCNN2:-3600}
STEPS_GRCONVNET=${STEPS_GRCONVNET:-3600}
IMAGES=${IMAGES:-4000}
BF16=${BF16:-1}  # 0 on a CPU without bf16 arithmetic (AVX2 only), where autocast is ~8x slower than float32
TRIALS=${TRIALS:-100}
VERIFY_IMAGES=${VERIFY_IMAGES:-1000}
CLUTTER_SETS=${CLUTTER_SETS-"test adversarial"}
CLUTTER_SCENES=${CLUTTER_SCENES-"pile:5 packed:5 pile:10"}
CLUTTER_ROUNDS=${CLUTTER_ROUNDS:-20}
ARCHS=${ARCHS:-ggcnn2 grconvnet}
DATA=data/synth
OBJECT_TEST=data/synth_test_objects
TRAIN=(--data "$DATA" --mode rgbd --split model_export/splits/synth_object_4000.json --seed "$SEED" --epochs 1000
       --batch-size 8 --train-crop 160 --val-every 750 --lr-schedule cosine --resume --width-weight 10)
if [ "$IMAGES" -lt 4000 ]; then TRAIN+=(--split-within-data); fi
if [ "$BF16" = 1 ]; then TRAIN+=(--bf16); fi

baseline() {  # ARCH STEPS [train flags...]
  local arch=$1 steps=$2 run=runs/baselines/$1
  shift 2
  "$PY" -m model_export train --arch "$arch" --out "$run" --max-steps "$steps" "${TRAIN[@]}" "$@"
  "$PY" -m model_export evaluate --checkpoint "$run/best.pt" --data "$DATA" --split "$run/split.json" \
    --subset test --out "$run/image_wise.json"
  local evaluations=("$run/image_wise.json")
  if [ -d "$OBJECT_TEST" ]; then
    "$PY" -m model_export evaluate --checkpoint "$run/best.pt" --data "$OBJECT_TEST" --out "$run/object_wise.json"
    evaluations+=("$run/object_wise.json")
  else
    echo "no $OBJECT_TEST: object-wise evaluation and sim-verified rate left out" >&2
  fi
  mkdir -p "$run/model"
  "$PY" -m model_export export --checkpoint "$run/best.pt" --out "$run/model/${arch}_rgbd.onnx" --select-sigma 8 \
    --evaluation "${evaluations[@]}"
  if [ -d "$OBJECT_TEST" ]; then
    "$PY" -m sim_harness verify --serve "$run/model" --data "$OBJECT_TEST" --images "$VERIFY_IMAGES" --mode rgbd \
      --out "$run/verify"
  fi
  if [ "$TRIALS" -gt 0 ]; then
    "$PY" -m sim_harness trials --serve "$run/model" --objects test --heights 0.35 0.45 0.55 0.70 --trials "$TRIALS" \
      --mode rgbd --robot panda --seed 0 --out "runs/trials_$arch" --snapshots
  fi
  if [ -n "$CLUTTER_SETS" ] && [ -n "$CLUTTER_SCENES" ]; then
    MODELS="$run/model" SETS="$CLUTTER_SETS" SCENES="$CLUTTER_SCENES" ROUNDS="$CLUTTER_ROUNDS" \
      OUT="runs/clutter_$arch" scripts/run_clutter.sh
  fi
}

for arch in $ARCHS; do
  case $arch in
    ggcnn2) baseline ggcnn2 "$STEPS_GGCNN2" ;;
    # its own input size (20 GMAC a frame at 304); at 1e-3 it collapsed to constant maps within the first epoch
    grconvnet) baseline grconvnet "$STEPS_GRCONVNET" --input-size 224 --lr 3e-4 ;;
    *) echo "unknown baseline: $arch" >&2; exit 2 ;;
  esac
done
