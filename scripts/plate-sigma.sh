#!/usr/bin/env bash
# The plate calibration's stated σ against its true error (issue 31), over
# simulated stations: for each seed, calib/sim-station.toml with that seed
# in WORK_DIR/seed-N, the `ylgs calibrate camera|range|galvo|plate` steps
# (steps whose file is there are kept), then a 3-trial `ylgs eval --json`
# for its `plate` block. One line per seed: each parameter's error / σ
# (translation x y z, rotation about the plate's x y z) and the mean
# (error/σ)²; last, that mean over the seeds (about 1 for an honest σ).
# Usage: scripts/plate-sigma.sh WORK_DIR SEED…   (e.g. /tmp/plate $(seq 2 14))
set -uo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
ylgs=${YLGS_BIN:-$root/target/release/ylgs}
export ORT_DYLIB_PATH=${ORT_DYLIB_PATH:-$root/.cache/onnxruntime/libonnxruntime.so.1.31.1}
work=${1:?usage: scripts/plate-sigma.sh WORK_DIR SEED…}
shift
seeds=("$@")
cd "$root"
for seed in "${seeds[@]}"; do
    d="$work/seed-$seed"
    mkdir -p "$d"
    sed -E "s/^seed = [0-9]+/seed = $seed/" calib/sim-station.toml >"$d/sim-station.toml"
    for step in "camera.yaml camera --sim --views 24 --board 13x7 --square-mm 40" \
        "range.toml range" "galvo.toml galvo" "plate.toml plate"; do
        set -- $step
        file=$1
        shift
        [ -f "$d/$file" ] && continue
        "$ylgs" calibrate "$@" --station "$d/sim-station.toml" --calib-dir "$d" --save \
            >"$d/$1.out" 2>"$d/$1.err" || echo "seed $seed: $1 FAILED ($(tail -n 1 "$d/$1.err"))"
    done
    "$ylgs" eval --json --reps 1 --conditions lab --distances 1.2 --seed "$seed" \
        --station "$d/sim-station.toml" --calib-dir "$d" >"$d/eval.json" 2>"$d/eval.err" ||
        echo "seed $seed: eval FAILED ($(tail -n 1 "$d/eval.err"))"
done
python3 - "$work" "${seeds[@]}" <<'PY'
import json, sys
work, seeds = sys.argv[1], sys.argv[2:]
means = []
for seed in seeds:
    try:
        p = json.load(open(f"{work}/seed-{seed}/eval.json"))["plate"]
    except (OSError, ValueError, KeyError, TypeError) as e:
        p, why = None, e
    else:
        why = "the eval has no plate block"
    if not p:
        print(f"seed {seed}: no plate check ({why})")
        continue
    m = p["normalized_error_sq_mean"]
    if m is None or not p["translation_std_mm"] or not p["rotation_std_deg"]:
        print(f"seed {seed}: the plate calibration states no σ")
        continue
    e = p["translation_error_mm"] + p["rotation_error_deg"]
    s = p["translation_std_mm"] + p["rotation_std_deg"]
    z = " ".join(f"{a / b:+.2f}" if b > 0 else "inf" for a, b in zip(e, s))
    t = " ".join(f"{a:+.3f}" for a in p["translation_error_mm"])
    st = " ".join(f"{b:.3f}" for b in s[:3])
    means.append(m)
    print(f"seed {seed}: translation error [{t}] mm, σ [{st}] mm; error/σ [{z}]; mean (error/σ)² {m:.2f}")
if means:
    print(f"{len(means)} stations: mean (error/σ)² {sum(means) / len(means):.2f} (1 for an honest σ)")
PY
