#!/usr/bin/env bash
# `make model`: renders the laser-spot dataset with `ylgs dataset`, trains
# the paper's improved YOLO11 (CBAM + DySample + ASFF) on the CPU, offline,
# and exports the float model to assets/models/laser-spot-float.onnx with its
# model card beside it. `make ablation` runs the four variants of Table 2 on
# a smaller budget. Sizes can be overridden: TRAIN_N=… VAL_N=… EPOCHS=….
set -euo pipefail
cd "$(dirname "$0")/.."

mode=${1:-model}
py=.cache/train-venv/bin/python
ylgs=./target/release/ylgs
data=.cache/data
imgsz=${IMGSZ:-160}

if [[ $mode == ablation ]]; then
  train_n=${TRAIN_N:-1000}; val_n=${VAL_N:-600}; epochs=${EPOCHS:-8}
else
  train_n=${TRAIN_N:-3000}; val_n=${VAL_N:-600}; epochs=${EPOCHS:-15}
fi

# Train and val from different seeds (different plates, poses, photos and
# crops); half of each are real photographs with spots composited in (the
# detector tests' twelve photographs are left out of both).
make_split() { # name seed n
  local out=$data/$1
  if [[ ! -f $out/data.yaml ]] || ! grep -q -- "--n $3 --seed $2 --size $imgsz" "$out/data.yaml"; then
    rm -rf "$out"
    "$ylgs" dataset --out "$out" --n "$3" --seed "$2" --size "$imgsz" --composites 0.5 --val-fraction 0
  fi
}
make_split "train-s11-n$train_n" 11 "$train_n"
make_split val-s12 12 "$val_n"
yaml=$data/spot-n$train_n.yaml
cat > "$yaml" <<YAML
path: $PWD/$data
train: train-s11-n$train_n/images/train
val: val-s12/images/train
names:
  0: laser
YAML

if [[ $mode == ablation ]]; then
  "$py" training/ablate.py --data "$yaml" --imgsz "$imgsz" --epochs "$epochs" --batch 16 \
    --workers 0 --seed 0 --threads 2 --out .cache/runs/ablation --table docs/ablation.md
else
  "$py" training/train.py --data "$yaml" --variant full --imgsz "$imgsz" --epochs "$epochs" \
    --batch 16 --seed 0 --workers 0 --threads 2 --out .cache/runs/full
  # Shipped at a 128 px input: the same weights (the network is fully
  # convolutional) on a smaller tracking ROI, 0.64× the work per frame.
  "$py" training/train.py --data "$yaml" --variant full --imgsz "${EXPORT_IMGSZ:-128}" \
    --out .cache/runs/full --weights .cache/runs/full/train/weights/best.pt \
    --export assets/models/laser-spot-float.onnx
  # The shipped default: the same model with INT8 static quantization
  # (QDQ, calibrated on 400 crops of their own seed; the head's tail stays
  # float), 0.7x the float model's time on the station's CPU with the same
  # held-out accuracy (docs/PERFORMANCE.md). The float model stays beside it.
  calib=$data/calib-s21-${EXPORT_IMGSZ:-128}
  if [[ ! -f $calib/data.yaml ]]; then
    "$ylgs" dataset --out "$calib" --n 400 --seed 21 --size "${EXPORT_IMGSZ:-128}" \
      --composites 0.5 --val-fraction 0
  fi
  "$py" training/quantize.py assets/models/laser-spot-float.onnx "$calib" \
    assets/models/laser-spot.onnx
fi
