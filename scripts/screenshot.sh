#!/usr/bin/env bash
# Screenshots of the station window for the README. Each runs the window
# under its own Xvfb display of the given size, with fresh window settings
# (a private XDG_DATA_HOME), on the calibrated simulated station:
#   operator-dark.png   the operator view, dark theme, on a 1366×768 display
#   operator-light.png  the operator view, light theme, on a 1920×1080 display
#   alarm-strip.png     the rangefinder unplugged: its alarm in the strip (1366×768)
#   evaluation.png      the error plot after "Run evaluation" (1920×1080)
#   replay.png          an 8 s recording replayed in the window, paused on a
#                       frame after its first weld (1366×768)
#   verification.png    the calibration wizard's Verification page after a
#                       run: PASS, the tolerance, the residual table (1920×1080)
#   calibration-wizard.png  the camera wizard's guided capture after 12 views
#                       and a shaken one: the target box on the live view and
#                       the maps, the refusal, the views with their errors (1920×1080)
# usage: scripts/screenshot.sh [OUT_DIR] [NAME…]   (default: docs/, all seven)
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
out=${1:-$root/docs}
shift $(($# > 0 ? 1 : 0))
only=("$@")
ylgs="$root/target/release/ylgs"
work=$(mktemp -d)
pids=()
cleanup() {
    for p in "${pids[@]}"; do kill "$p" 2>/dev/null || true; done
    rm -rf "$work"
}
trap cleanup EXIT
mkdir -p "$out"
cd "$root"

# shot NAME WIDTHxHEIGHT WAIT [ylgs gui arguments…]
# WAIT: seconds, or file:PATH (relative to the run's data directory) to
# wait for, then two seconds more.
shot() {
    local name=$1 size=$2 wait=$3
    shift 3
    if ((${#only[@]})) && [[ " ${only[*]} " != *" $name "* ]]; then
        return
    fi
    local run="$work/$name"
    mkdir -p "$run/data" "$run/xdg"
    chmod 700 "$run/xdg"
    Xvfb -displayfd 3 -screen 0 "${size}x24" -nolisten tcp 3>"$run/display" >/dev/null 2>&1 &
    local xv=$!
    pids+=("$xv")
    local n=0
    until [[ -s "$run/display" ]]; do
        sleep 0.2
        ((++n < 50)) || { echo "screenshot: Xvfb did not start" >&2; exit 1; }
    done
    local disp=":$(cat "$run/display")"
    DISPLAY=$disp XDG_DATA_HOME="$run/data" XDG_RUNTIME_DIR="$run/xdg" \
        "$ylgs" gui "$@" >"$run/log" 2>&1 &
    local app=$!
    pids+=("$app")
    case $wait in
        file:*)
            local file="$run/data/${wait#file:}" t=0
            until [[ -s $file ]]; do
                sleep 1
                kill -0 "$app" 2>/dev/null || { echo "screenshot: the app exited; see below" >&2; cat "$run/log" >&2; exit 1; }
                ((++t < 600)) || { echo "screenshot: $file never came" >&2; exit 1; }
            done
            sleep 2
            ;;
        *) sleep "$wait" ;;
    esac
    kill -0 "$app" 2>/dev/null || { echo "screenshot: the app exited early; its log:" >&2; cat "$run/log" >&2; exit 1; }
    DISPLAY=$disp import -window root "$out/$name.png"
    kill "$app" "$xv" 2>/dev/null || true
    wait "$app" "$xv" 2>/dev/null || true
    echo "screenshot: $out/$name.png ($size)"
}

# A station whose rangefinder is unplugged: a serial port that does not exist.
sed 's|^rangefinder = "sim"|rangefinder = "serial"\nrangefinder_port = "/dev/ttyUSB-unplugged"\nrangefinder_protocol = "jrt"|' \
    calib/sim-station.toml >"$work/unplugged.toml"

shot operator-dark 1366x768 25 --theme dark
shot operator-light 1920x1080 25 --theme light
shot alarm-strip 1366x768 15 --theme dark --station "$work/unplugged.toml"
# The station with a journal in the run's data directory: the page's
# verification is recorded there, and its line is what the shot waits for.
cp calib/sim-station.toml "$work/verify.toml"
printf '\n[verification]\njournal = "%s"\n' "$work/verification/data/verify.jsonl" >>"$work/verify.toml"
shot verification 1920x1080 file:verify.jsonl --theme light --station "$work/verify.toml" --run-verify
shot calibration-wizard 1920x1080 25 --theme light --guided-views 12
shot evaluation 1920x1080 file:ylgs/eval.json --theme light --page error-plot --run-eval

# A recording of the calibrated simulated station, replayed in the window
# and paused on frame 110 (after the first weld, named about 3.1 s in).
if ((${#only[@]} == 0)) || [[ " ${only[*]} " == *" replay "* ]]; then
    "$ylgs" run --headless --fast --seconds 8 --record "$work/session.mcap" >"$work/record.log" 2>&1 ||
        { echo "screenshot: the recording failed; see below" >&2; cat "$work/record.log" >&2; exit 1; }
fi
shot replay 1366x768 30 --theme dark --replay "$work/session.mcap" --replay-frame 110
