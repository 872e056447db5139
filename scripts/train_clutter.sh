#!/usr/bin/env bash
# Train on clutter and measure it before it ships: generate piles and packed scenes of 3-10 objects of the train
# set, built as the clutter benchmark builds its rounds, with labels that know the neighbours (a grasp whose fingers
# touch another object, or that lifts two, is a negative), drawn without the objects the shipped models' split holds
# out; fine-tune the shipped RGB-D network on them beside the single-object images it was trained on (the split's
# training images among the first IMAGES of data/synth); export and quantise into a candidate model folder (a copy
# of service/models with the RGB-D files replaced); then measure it beside the shipped one: the rectangle metric on
# the split's held-out images, the clutter protocol (scripts/run_clutter.sh) and Table I. Nothing in service/models
# changes: copy the candidate's ugnet_rgbd* files there if its figures are better.
# Every step is seeded and resumable: rerun the script after an interruption and it continues.
# Knobs (environment): CLUTTER_IMAGES, IMAGES (of data/synth: run scripts/train_models.sh's generation, or a smaller
# one of the same seed), STEPS, LR, SEED, SETS and SCENES (scripts/run_clutter.sh's; empty: none), ROUNDS, TRIALS
# (per height; 0: none), RUN, OUT.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
CLUTTER_IMAGES=${CLUTTER_IMAGES:-640}
IMAGES=${IMAGES:-4000}
STEPS=${STEPS:-600}
LR=${LR:-3e-4}
SEED=${SEED:-2031}
SETS=${SETS-"test adversarial"}
SCENES=${SCENES-"pile:5 packed:5 pile:10"}
ROUNDS=${ROUNDS:-20}
TRIALS=${TRIALS:-100}
DATA=data/synth
CLUTTER=data/synth_clutter_piles
SPLIT=model_export/splits/synth_object_4000.json
RUN=${RUN:-runs/ugnet_rgbd_clutter_piles}
OUT=${OUT:-runs/clutter_models}
BF16=${BF16:-1}  # 0 on a CPU without bf16 arithmetic (AVX2 only), where autocast is ~8x slower than float32

mkdir -p "$RUN" "$OUT"
"$PY" -m model_export held-out --data "$DATA" --split "$SPLIT" --out "$RUN/held_out.json"
"$PY" -m sim_harness dataset --out "$CLUTTER" --images "$CLUTTER_IMAGES" --seed "$SEED" --workers 2 \
  --arrangements pile packed --clutter 3 10 --antipodal 160 --random 32 --exclude-objects "$RUN/held_out.json" \
  --samples 4

TRAIN=(--data "$DATA" --extra-data "$CLUTTER" --mode rgbd --out "$RUN" --split "$SPLIT" --max-steps "$STEPS"
       --epochs 1000 --batch-size 8 --train-crop 160 --init-from service/models/ugnet_rgbd.pt --lr "$LR"
       --lr-schedule cosine --width-weight 10 --val-every 150 --seed "$SEED" --resume)
if [ "$IMAGES" -lt 4000 ]; then TRAIN+=(--split-within-data); fi
if [ "$BF16" = 1 ]; then TRAIN+=(--bf16); fi
"$PY" -m model_export train "${TRAIN[@]}"

cp service/models/*.onnx service/models/*.json service/models/*.npz "$OUT"/
rm -f "$OUT"/ugnet_rgbd_int8.*
"$PY" -m model_export export --checkpoint "$RUN/best.pt" --out "$OUT/ugnet_rgbd.onnx" --select-sigma 8
"$PY" -m model_export quantize --onnx "$OUT/ugnet_rgbd.onnx" --data "$DATA" --split "$RUN/split.json" \
  --eval-data "$DATA" --variants int8

# Offline, on the split's held-out images (objects neither network trained on), the shipped network beside.
for folder in service/models "$OUT"; do
  tag=$([ "$folder" = "$OUT" ] && echo candidate || echo shipped)
  for subset in val test; do
    "$PY" -m model_export evaluate --onnx "$folder/ugnet_rgbd.onnx" --data "$DATA" --split "$RUN/split.json" \
      --subset "$subset" --out "$RUN/evaluate_${tag}_$subset.json"
  done
done

# The clutter protocol and Table I, int8 pinned as the shipped figures were measured.
export GRASP_VARIANT=int8
if [ -n "$SETS" ] && [ -n "$SCENES" ]; then
  MODELS="$OUT" SETS="$SETS" SCENES="$SCENES" ROUNDS="$ROUNDS" OUT="$RUN/clutter" scripts/run_clutter.sh
fi
if [ "$TRIALS" -gt 0 ]; then
  "$PY" -m sim_harness trials --serve "$OUT" --objects test --heights 0.35 0.45 0.55 0.70 --trials "$TRIALS" \
    --mode rgbd --robot panda --seed 0 --out "$RUN/trials" --snapshots
fi
