#!/usr/bin/env bash
# The README's example commands, run top to bottom as a newcomer would, so
# that the README cannot drift from what the binary does.
#
# It takes the ```sh block under "Other commands" in README.md and runs each
# line in a fresh temporary folder that looks like a fresh clone (layouts/,
# assets/ and calib/sim-station.toml, no calibration results), with the
# release binary (target/release/ylgs) as `ylgs`. Sizes and durations are
# made small so the walk takes about two minutes on a 2-core machine:
#   --n N → --n 20, --reps N → --reps 1 --conditions lab --distances 1.2,
#   --seconds N → --seconds 8 for `run` (added where missing; two welds),
#   3 for `plant` (it reads the retained statuses), `bench` gets --runs 1; /tmp/ paths go into the temporary folder, and the
#   MQTT broker (127.0.0.1:1883: a Mosquitto started here) and the Modbus
#   server (127.0.0.1:1502) get free ports.
# A line ending in `&` starts in the background (an emulator): the walk
# waits for its --link, and at the end stops it with SIGTERM and checks
# that it removed its link.
#
# The calibration chain can be shared: with YLGS_WALK_SHARED_CALIB=DIR and
# YLGS_WALK_CHAIN (lines "FILE ARGS…", the library's chain), a `ylgs
# calibrate ARGS --save` line whose ARGS are exactly a chain step's is not
# run again: DIR/FILE, which that same command wrote earlier in the same
# test run (tests/it/support.rs, the calibrated station), is copied into
# calib/. A line that differs from its chain step runs as written. The
# integration test sets both, so one `make test` calibrates once.
#
# Skipped, because they cannot run headless here in minutes: `make bench`
# (the Python onnxruntime peer's venv), `make model` and `make ablation`
# (6 GB of PyTorch, ~25 min of training).
#
# An example fails on a non-zero exit, a timeout, a panic, printing nothing
# (stdout and stderr both empty), or a `second_weld` (each run writes its
# own journal, so none may be a second weld).
#
# Usage: scripts/readme-walk.sh            (KEEP=1 keeps the folder)
set -uo pipefail

repo=$(cd "$(dirname "$0")/.." && pwd)
bin=${YLGS_BIN:-$repo/target/release/ylgs}
export ORT_DYLIB_PATH=${ORT_DYLIB_PATH:-$repo/.cache/onnxruntime/libonnxruntime.so.1.31.1}
timeout_s=${YLGS_WALK_TIMEOUT_S:-90}
# `ylgs bench` holds real-time stages (the station for 10 s, a 20 s
# recording and its replay) besides its timed ones: about 75 s on a quiet
# 2-core machine, so it gets longer under a loaded `make test`.
bench_timeout_s=${YLGS_WALK_BENCH_TIMEOUT_S:-240}

if [[ ! -x $bin ]]; then
    echo "readme-walk: no binary at $bin (cargo build --release --locked)" >&2
    exit 1
fi

work=$(mktemp -d "${TMPDIR:-/tmp}/ylgs-readme-walk.XXXXXX")
background=()
broker=
cleanup() {
    for pid in "${background[@]}" $broker; do
        kill "$pid" 2>/dev/null
    done
    if [[ ${KEEP:-0} == 1 ]]; then
        echo "readme-walk: kept $work"
    else
        rm -rf "$work"
    fi
}
trap cleanup EXIT

# A fresh clone's state: the tracked inputs, no calibration results.
mkdir -p "$work/calib" "$work/bin" "$work/logs"
ln -s "$repo/layouts" "$work/layouts"
ln -s "$repo/assets" "$work/assets"
cp "$repo/calib/sim-station.toml" "$work/calib/"
# `ylgs` on PATH is the binary under test, each run under a timeout.
cat >"$work/bin/ylgs" <<EOF
#!/bin/sh
limit=$timeout_s
[ "\$1" = bench ] && limit=$bench_timeout_s
exec timeout "\$limit" "$bin" "\$@"
EOF
chmod +x "$work/bin/ylgs"
export PATH="$work/bin:$PATH"

# A free TCP port on 127.0.0.1.
free_port() {
    python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])'
}
modbus_port=$(free_port)
mqtt_port=$(free_port)
# The plant's MQTT broker: a Mosquitto of our own on a free port.
mosquitto=${MOSQUITTO:-/usr/sbin/mosquitto}
if [[ ! -x $mosquitto ]]; then
    echo "readme-walk: no $mosquitto for the MQTT examples (scripts/setup.sh test installs it)" >&2
    exit 1
fi
printf 'listener %s 127.0.0.1\nallow_anonymous true\n' "$mqtt_port" >"$work/mosquitto.conf"
"$mosquitto" -c "$work/mosquitto.conf" >"$work/logs/mosquitto.log" 2>&1 &
broker=$!
for _ in $(seq 100); do
    (exec 3<>"/dev/tcp/127.0.0.1/$mqtt_port") 2>/dev/null && break
    sleep 0.1
done

# The block: from the "Other commands" paragraph to the end of its sh fence.
mapfile -t lines < <(awk '
    /^Other commands/ { found = 1 }
    found && /^```sh/ { inside = 1; next }
    inside && /^```/ { exit }
    inside { print }
' "$repo/README.md")
if ((${#lines[@]} < 10)); then
    echo "readme-walk: found ${#lines[@]} example lines under \"Other commands\" in README.md" >&2
    exit 1
fi

# The example, smaller and shorter (see the head of this file).
shrink() {
    local c=$1
    c=$(sed -E \
        -e 's/ +#.*$//' \
        -e 's/--n [0-9]+/--n 20/' \
        -e 's/--reps [0-9]+/--reps 1 --conditions lab --distances 1.2/' \
        -e 's/--seconds [0-9]+/--seconds 8/' \
        -e "s#/tmp/#$work/#g" \
        -e "s/127\.0\.0\.1:1883/127.0.0.1:$mqtt_port/g" \
        -e "s/127\.0\.0\.1:1502/127.0.0.1:$modbus_port/g" <<<"$c")
    if [[ $c =~ ^ylgs\ (run|plant)\  && ! $c =~ --seconds ]]; then
        c=${c/ylgs ${BASH_REMATCH[1]}/ylgs ${BASH_REMATCH[1]} --seconds 8}
    fi
    [[ $c =~ ^ylgs\ plant ]] && c=${c/--seconds 8/--seconds 3}
    [[ $c =~ ^ylgs\ bench && ! $c =~ --runs ]] && c="$c --runs 1"
    printf '%s' "$c"
}

# Seconds since a $EPOCHREALTIME.
since() {
    awk -v a="$1" -v b="$EPOCHREALTIME" 'BEGIN { printf "%.1f", b - a }'
}

failures=()
fail() {
    failures+=("$1")
    echo "FAIL  $1" >&2
}

# Checks one finished example's output.
check_output() {
    local name=$1 out=$2 err=$3
    if grep -q "panicked at" "$out" "$err"; then
        fail "$name: panicked: $(grep -h -m1 "panicked at" "$out" "$err")"
        return 1
    fi
    if [[ ! -s $out && ! -s $err ]]; then
        fail "$name: printed nothing"
        return 1
    fi
    if grep -q second_weld "$out" "$err"; then
        fail "$name: a second_weld: $(grep -h -m1 -o '.\{0,80\}second_weld.\{0,80\}' "$out" "$err" | head -n1)"
        return 1
    fi
    return 0
}

# The chain step whose file a `ylgs calibrate … --save` line writes, when
# the line is exactly that step and a shared calibration is given.
declare -A shared_file
if [[ -n ${YLGS_WALK_SHARED_CALIB:-} ]]; then
    while read -r file args; do
        [[ -n $file ]] && shared_file["ylgs calibrate $args --save"]=$file
    done <<<"${YLGS_WALK_CHAIN:-}"
fi

t_start=$EPOCHREALTIME
n=0
declare -A links
for line in "${lines[@]}"; do
    c=$(sed -E 's/ +#.*$//; s/[[:space:]]+$//' <<<"$line")
    [[ -z $c ]] && continue
    if [[ $c =~ ^make\  ]]; then
        echo "SKIP  $c (not headless in minutes: see scripts/readme-walk.sh)"
        continue
    fi
    n=$((n + 1))
    cmd=$(shrink "$c")
    out="$work/logs/$n.out" err="$work/logs/$n.err"
    t0=$EPOCHREALTIME
    if [[ $cmd =~ \&$ ]]; then
        cmd=${cmd%&}
        (cd "$work" && exec bash -c "exec $cmd") >"$out" 2>"$err" &
        pid=$!
        background+=("$pid")
        link=$(grep -oE -- '--link [^ ]+' <<<"$cmd" | cut -d' ' -f2)
        if [[ -n $link ]]; then
            links[$pid]="$link|$c|$out|$err"
            for _ in $(seq 300); do
                [[ -e $link ]] && break
                kill -0 "$pid" 2>/dev/null || break
                sleep 0.1
            done
            [[ -e $link ]] || fail "$c: no $link after 30 s ($(head -c 300 "$err"))"
        fi
        printf 'bg    %5.1fs  %s &\n' "$(since "$t0")" "$cmd"
        continue
    fi
    if [[ -n ${shared_file[$cmd]:-} ]]; then
        f=${shared_file[$cmd]}
        if cp "$YLGS_WALK_SHARED_CALIB/$f" "$work/calib/$f"; then
            printf 'ok    %5.1fs  %s (calib/%s from the shared chain)\n' "$(since "$t0")" "$cmd" "$f"
        else
            fail "$c: no $f in the shared calibration $YLGS_WALK_SHARED_CALIB"
        fi
        continue
    fi
    (cd "$work" && bash -c "$cmd") >"$out" 2>"$err"
    rc=$?
    dt=$(since "$t0")
    if ((rc != 0)); then
        what="exit $rc"
        ((rc == 124)) && what="timed out after $timeout_s s (ylgs bench: $bench_timeout_s s)"
        fail "$c: $what: $(tail -n 3 "$err" | tr '\n' ' ')"
        continue
    fi
    check_output "$c" "$out" "$err" && printf 'ok    %5.1fs  %s\n' "$dt" "$cmd"
done

# The emulators: SIGTERM stops them, and each removes its --link.
for pid in "${!links[@]}"; do
    IFS='|' read -r link c out err <<<"${links[$pid]}"
    kill -TERM "$pid" 2>/dev/null
    for _ in $(seq 50); do
        kill -0 "$pid" 2>/dev/null || break
        sleep 0.1
    done
    if kill -0 "$pid" 2>/dev/null; then
        fail "$c: still running 5 s after SIGTERM"
        kill -KILL "$pid" 2>/dev/null
        continue
    fi
    wait "$pid" 2>/dev/null
    [[ -e $link ]] && fail "$c: left its link $link after SIGTERM"
    check_output "$c" "$out" "$err" && echo "ok    stopped  $c"
done
background=()

total=$(since "$t_start")
if ((${#failures[@]} > 0)); then
    printf 'readme-walk: %d of %d examples failed in %.0f s (logs: KEEP=1 %s)\n' \
        "${#failures[@]}" "$n" "$total" "$0" >&2
    printf '  %s\n' "${failures[@]}" >&2
    exit 1
fi
printf 'readme-walk: %d README examples passed in %.0f s\n' "$n" "$total"
