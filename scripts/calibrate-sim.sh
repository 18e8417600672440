#!/usr/bin/env bash
# Calibrates the simulated station into calib/ the way a technician would
# (camera, rangefinder, galvo, plate, tool), once: files already there are
# kept. `make run` calls it so the window starts calibrated.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
ylgs="$root/target/release/ylgs"
dir="$root/calib"
step() {
    local file=$1
    shift
    if [[ -f "$dir/$file" ]]; then
        return
    fi
    echo "calibrating the simulated station: $1 …"
    "$ylgs" calibrate "$@" --calib-dir "$dir" --save >/dev/null
}
step camera.yaml camera --sim --views 24 --board 13x7 --square-mm 40
step range.toml range
step galvo.toml galvo
step plate.toml plate
step tool.toml tool
