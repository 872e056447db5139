#!/usr/bin/env bash
# Table II baselines: GG-CNN2 and GR-ConvNet (RGB-D) trained on the same synthetic set and split as UG-Net V2,
# evaluated image-wise and object-wise by the same code, exported with manifests to runs/baselines/ARCH/, and run
# through the same closed-loop trials, served by the same service. Run scripts/train_models.sh first (its data,
# split and object-wise test set). The metric view and decoding of the shipped models (widths measured in the
# relief, grasps picked on Q smoothed with sigma 8), the shipped models' split of the first 4,000 images, their
# batches of 8 windows of 160 px, and their step count (3,600 = 3,000 + 600) in one stage with the width error x10.
# Seeded and resumable like it.
# Knobs (environment): ARCHS (which baselines, in order), STEPS_GGCNN2, STEPS_GRCONVNET, TRIALS (per height),
# VERIFY_IMAGES (sim-verified test images), SEED.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
SEED=${SEED:-2026}
STEPS_GGCNN2=${STEPS_GGCNN2:-3600}
STEPS_GRCONVNET=${STEPS_GRCONVNET:-3600}
TRIALS=${TRIALS:-100}
VERIFY_IMAGES=${VERIFY_IMAGES:-1000}
ARCHS=${ARCHS:-ggcnn2 grconvnet}
DATA=data/synth
OBJECT_TEST=data/synth_test_objects
TRAIN=(--data "$DATA" --mode rgbd --split model_export/splits/synth_object_4000.json --seed "$SEED" --epochs 1000
       --batch-size 8 --train-crop 160 --bf16 --val-every 750 --lr-schedule cosine --resume --width-weight 10)

baseline() {  # ARCH STEPS [train flags...]
  local arch=$1 steps=$2 run=runs/baselines/$1
  shift 2
  "$PY" -m model_export train --arch "$arch" --out "$run" --max-steps "$steps" "${TRAIN[@]}" "$@"
  "$PY" -m model_export evaluate --checkpoint "$run/best.pt" --data "$DATA" --split "$run/split.json" \
    --subset test --out "$run/image_wise.json"
  "$PY" -m model_export evaluate --checkpoint "$run/best.pt" --data "$OBJECT_TEST" --out "$run/object_wise.json"
  mkdir -p "$run/model"
  "$PY" -m model_export export --checkpoint "$run/best.pt" --out "$run/model/${arch}_rgbd.onnx" --select-sigma 8 \
    --evaluation "$run/image_wise.json" "$run/object_wise.json"
  "$PY" -m sim_harness verify --serve "$run/model" --data "$OBJECT_TEST" --images "$VERIFY_IMAGES" --mode rgbd --out "$run/verify"
  "$PY" -m sim_harness trials --serve "$run/model" --objects test --heights 0.35 0.45 0.55 0.70 --trials "$TRIALS" \
    --mode rgbd --robot panda --seed 0 --out "runs/trials_$arch" --snapshots
}

for arch in $ARCHS; do
  case $arch in
    ggcnn2) baseline ggcnn2 "$STEPS_GGCNN2" ;;
    # its own input size (20 GMAC a frame at 304); at 1e-3 it collapsed to constant maps within the first epoch
    grconvnet) baseline grconvnet "$STEPS_GRCONVNET" --input-size 224 --lr 3e-4 ;;
    *) echo "unknown baseline: $arch" >&2; exit 2 ;;
  esac
done
