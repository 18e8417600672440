#!/usr/bin/env bash
# Idempotent set-up for YLGS: Debian packages, the ONNX Runtime library from
# PyPI's onnxruntime wheel, the test data of Debian's opencv-doc, and (test)
# a Python venv with OpenCV for independent checks.
# Usage: scripts/setup.sh [run|test]   (test adds the packages only tests need)
set -euo pipefail
mode=${1:-run}
root=$(cd "$(dirname "$0")/.." && pwd)
cache="$root/.cache"
ort_version=1.31.1
ort_lib="$cache/onnxruntime/libonnxruntime.so.$ort_version"

# Packages and why:
#  pkg-config, clang, libclang-dev     opencv crate's binding generator
#  libopencv-dev, libopencv-contrib-dev OpenCV 4.6 (+ contrib aruco)
#  libudev-dev                          serialport crate (port enumeration)
#  libvulkan1, mesa-vulkan-drivers      wgpu renderer (lavapipe when no GPU)
#  libxkbcommon-x11-0, libx11-6, libxcursor1, libxrandr2, libxi6  winit window on X11
#  opencv-doc                           the simulated scene's background photo; (test)
#                                       real calibration and ArUco photos
#  xvfb, xauth, imagemagick             (test) headless window + screenshots
#  poppler-utils                        (test) pdftotext/pdftoppm read and render the reports
#  mosquitto                            (test) a real MQTT broker for the plant link
#  mold                                 (test) a fast linker for the one test binary (scripts/link-fast.sh)
#  python3-venv                         (test) the venvs of the independent OpenCV and plant clients
packages=(pkg-config clang libclang-dev libopencv-dev libopencv-contrib-dev libudev-dev
  libvulkan1 mesa-vulkan-drivers libxkbcommon-x11-0 libx11-6 libxcursor1 libxrandr2 libxi6
  opencv-doc)
if [ "$mode" = test ]; then
  packages+=(xvfb xauth imagemagick poppler-utils mosquitto python3-venv mold)
fi

missing=()
for p in "${packages[@]}"; do
  if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q 'install ok installed'; then
    missing+=("$p")
  fi
done
if [ ${#missing[@]} -gt 0 ]; then
  if command -v apt-get >/dev/null 2>&1; then
    sudo=""
    [ "$(id -u)" -ne 0 ] && sudo=sudo
    echo "setup: installing Debian packages: ${missing[*]}"
    $sudo apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
  else
    echo "setup: this system has no apt-get; install these packages (or their equivalents) and run again:" >&2
    echo "  ${missing[*]}" >&2
    exit 1
  fi
fi

# ONNX Runtime shared library from PyPI's wheel (no build-time download by cargo).
if [ ! -f "$ort_lib" ]; then
  py=$(command -v python3 || command -v python || true)
  if [ -z "$py" ]; then
    echo "setup: python3 with pip is needed to fetch the onnxruntime $ort_version wheel from PyPI" >&2
    exit 1
  fi
  echo "setup: fetching onnxruntime $ort_version wheel from PyPI"
  mkdir -p "$cache/wheels" "$cache/onnxruntime"
  "$py" -m pip download -q --no-deps --only-binary=:all: -d "$cache/wheels" "onnxruntime==$ort_version"
  wheel=$(ls "$cache"/wheels/onnxruntime-"$ort_version"-*.whl | head -n 1)
  "$py" - "$wheel" "$ort_lib" <<'PY'
import sys, zipfile, os
wheel, out = sys.argv[1], sys.argv[2]
name = "onnxruntime/capi/" + os.path.basename(out)
with zipfile.ZipFile(wheel) as z:
    data = z.read(name)
tmp = out + ".tmp"
with open(tmp, "wb") as f:
    f.write(data)
os.replace(tmp, out)
PY
fi
# Test venv: Python's OpenCV (with contrib) for independent checks of the
# calibration (tests/tools/*.py): calibrateCameraExtended on the same views,
# and ChArUco views drawn by OpenCV's own CharucoBoard. 4.10 is pinned: its
# 7 x 5 board (odd rows) is the same pattern as the OpenCV 4.6 ylgs builds on.
test_venv="$cache/test-venv"
test_reqs="opencv-contrib-python-headless==4.10.0.84 numpy==2.2.6"
if [ "$mode" = test ] && [ "$(cat "$test_venv/.installed" 2>/dev/null)" != "$test_reqs" ]; then
  echo "setup: creating the test venv $test_venv ($test_reqs)"
  rm -rf "$test_venv"
  python3 -m venv "$test_venv"
  # shellcheck disable=SC2086
  "$test_venv/bin/pip" install -q $test_reqs
  echo "$test_reqs" > "$test_venv/.installed"
fi
# The recordings' independent reader (tests/it/recording.rs): Python's mcap
# package and its protobuf decoder, added to the test venv, pinned.
mcap_pins=("mcap==1.6.0" "mcap-protobuf-support==0.6.0" "protobuf==7.37.1" "zstandard==0.26.0" "lz4==4.4.5")
if [ "$mode" = test ] && [ "$(cat "$test_venv/.installed-mcap" 2>/dev/null)" != "${mcap_pins[*]}" ]; then
  echo "setup: adding ${mcap_pins[*]} to $test_venv"
  "$test_venv/bin/pip" install -q "${mcap_pins[@]}"
  echo "${mcap_pins[*]}" > "$test_venv/.installed-mcap"
fi
# The plant link's independent test clients (tests/plant.rs): pymodbus and
# paho-mqtt in their own venv, pinned.
plant_venv="$cache/plant-venv"
plant_pins=("pymodbus==3.16.1" "paho-mqtt==2.2.0")
if [ "$mode" = test ] && [ "$(cat "$plant_venv/.installed" 2>/dev/null)" != "${plant_pins[*]}" ]; then
  echo "setup: making $plant_venv (${plant_pins[*]})"
  python3 -m venv "$plant_venv"
  "$plant_venv/bin/pip" install -q "${plant_pins[@]}"
  echo "${plant_pins[*]}" > "$plant_venv/.installed"
fi
echo "setup: ok"
