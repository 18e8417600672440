#!/usr/bin/env bash
# The laser loop in a real job (issue 27): for each station seed, the
# simulated station calibrated by the project's own chain into its own
# folder, then a 40 s real-time headless run (no --fast); one Markdown row
# per seed from the run's summary line. Every step names the seed's own
# station file (`--station`): without it each step simulates the built-in
# station (seed 1), whatever the folder holds.
# Usage: scripts/job-figures.sh WORK_DIR SEED…   (e.g. /tmp/jobs 1 2 3 4)
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
ylgs=${YLGS_BIN:-$root/target/release/ylgs}
export ORT_DYLIB_PATH=${ORT_DYLIB_PATH:-$root/.cache/onnxruntime/libonnxruntime.so.1.31.1}
work=${1:?usage: scripts/job-figures.sh WORK_DIR SEED…}
shift
echo "| seed | welds | right hole | by scheme | laser share | fix latency median / p90 (ms) | fresh share (with a range) | weld σ median (mm) | truth error median (mm) |"
echo "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"
for seed in "$@"; do
    d="$work/seed-$seed"
    mkdir -p "$d"
    sed -E "s/^seed = [0-9]+/seed = $seed/" "$root/calib/sim-station.toml" >"$d/sim-station.toml"
    for step in "camera --sim --views 24 --board 13x7 --square-mm 40" range galvo plate tool; do
        file=$(case ${step%% *} in camera) echo camera.yaml ;; *) echo "${step%% *}.toml" ;; esac)
        [[ -f $d/$file ]] || "$ylgs" calibrate $step --station "$d/sim-station.toml" --calib-dir "$d" --save >/dev/null 2>"$d/calibrate.err"
    done
    "$ylgs" run --headless --seconds 40 --json --station "$d/sim-station.toml" --calib-dir "$d" >"$d/run.jsonl" 2>"$d/run.err"
    tail -n 1 "$d/run.jsonl" | python3 -c '
import json, sys
s = json.load(sys.stdin)
def f(v, p=2):
    return "–" if v is None else "%.*f" % (p, v)
row = [sys.argv[1], s["welds"], s["welds_matching_truth"], json.dumps(s["welds_by_scheme"]),
       f(s["laser_weld_share"]), f(s["fix_latency_ms"], 0) + " / " + f(s["fix_latency_p90_ms"], 0),
       f(s["fresh_share"]) + " (" + f(s.get("laser_share")) + ")", f(s["weld_sigma_median_mm"]), f(s["truth_error_median_mm"])]
print("| " + " | ".join(str(c) for c in row) + " |")
' "$seed"
done
