#!/usr/bin/env bash
# Issue 33 figures (docs/RESULTS.md): the default station (calib/) on all four conditions, and seeds 2 and 3 calibrated afresh. Usage: scripts/attitude-figures.sh [WORK_DIR]
set -u
cd "$(dirname "$0")/.."
export ORT_DYLIB_PATH=${ORT_DYLIB_PATH:-$PWD/.cache/onnxruntime/libonnxruntime.so.1.31.1}
B=./target/release/ylgs
W=${1:-/tmp/att}
mkdir -p $W
summ() { python3 -c "
import json,sys
r=json.load(open('$1'))
for k,v in sorted(r['schemes'].items()):
    f=lambda x: 'n/a' if x is None else f'{x:.2f}'
    print('$2', k, f(v['avg_rmse_mm']), f(v.get('nees_mean')), f(v['work_angle_rmse_deg']), f(v['axis_rms_error_deg']), f(v['axis_nees_mean']), f(v['work_angle_nees_mean']))
"; }
$B eval --calib-dir calib --station calib/sim-station.toml --json --reps 1 > $W/default.json 2>$W/default.err
summ $W/default.json default
for seed in 2 3; do
  d=$W/seed-$seed; mkdir -p $d
  sed -E "s/^seed = [0-9]+/seed = $seed/" calib/sim-station.toml > $d/sim-station.toml
  for step in "camera --sim --views 24 --board 13x7 --square-mm 40" range galvo plate tool; do
    $B calibrate $step --station $d/sim-station.toml --calib-dir $d --save > $d/${step%% *}.out 2>&1 || echo "seed $seed ${step%% *} FAIL"
  done
  $B eval --calib-dir $d --station $d/sim-station.toml --json --reps 1 --conditions lab,arc > $d/eval.json 2>$d/eval.err
  summ $d/eval.json seed-$seed
done
