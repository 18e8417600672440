#!/usr/bin/env bash
# The whole calibration chain on many simulated stations (issue 28): for
# each seed, calib/sim-station.toml with that seed in WORK_DIR/seed-N, the
# five `ylgs calibrate … --station … --save` steps, and one line per seed
# (each step's PASS or FAIL with its last message, the camera's views used,
# the range fit's cyclic term). Exits 1 when a step failed.
# Usage: scripts/calibrate-sweep.sh WORK_DIR SEED…   (e.g. /tmp/sweep $(seq 9 28))
set -uo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
ylgs=${YLGS_BIN:-$root/target/release/ylgs}
export ORT_DYLIB_PATH=${ORT_DYLIB_PATH:-$root/.cache/onnxruntime/libonnxruntime.so.1.31.1}
work=${1:?usage: scripts/calibrate-sweep.sh WORK_DIR SEED…}
shift
cd "$root"
failed=0
for seed in "$@"; do
    d="$work/seed-$seed"
    mkdir -p "$d"
    sed -E "s/^seed = [0-9]+/seed = $seed/" calib/sim-station.toml >"$d/sim-station.toml"
    line="seed $seed:"
    for step in "camera --sim --views 24 --board 13x7 --square-mm 40" range galvo plate tool; do
        name=${step%% *}
        if "$ylgs" calibrate $step --station "$d/sim-station.toml" --calib-dir "$d" --save >"$d/$name.out" 2>"$d/$name.err"; then
            line="$line $name PASS"
        else
            line="$line $name FAIL ($(tail -n 1 "$d/$name.err" | cut -c1-160))"
            failed=1
        fi
    done
    views=$(grep -o '[0-9]* of [0-9]* views' "$d/camera.out" | head -n 1)
    cyclic=$(grep -o 'cyclic error[^(]*' "$d/range.out" | head -n 1)
    echo "$line | $views | $cyclic"
done
exit $failed
