# YLGS — two commands: `make run` opens the station, `make test` runs every check.
# Both install what is missing first (scripts/setup.sh, idempotent).
SHELL := /bin/bash
CARGO ?= cargo
ORT_DYLIB_PATH := $(CURDIR)/.cache/onnxruntime/libonnxruntime.so.1.31.1
export ORT_DYLIB_PATH

.PHONY: all setup setup-test build run check test soak screenshot bench clean model ablation

all: build

setup:
	@bash scripts/setup.sh run

setup-test:
	@bash scripts/setup.sh test

build: setup
	$(CARGO) build --release --locked

run: build
	bash scripts/calibrate-sim.sh
	./target/release/ylgs

# The lint and doc gates, shared by `check` and `test`.
define LINT
	$(CARGO) fmt --check
	$(CARGO) clippy --release --locked --all-targets -- -D warnings
	RUSTDOCFLAGS="-D warnings" $(CARGO) doc --release --locked --no-deps
endef

# The test loop builds incrementally (a one-line change recompiles seconds,
# not minutes); `make build`/`run`/`bench` keep the fully optimized build.
check test: export CARGO_INCREMENTAL = 1

# Iterating: the gates, the unit tests and the quick integration tests (the
# end-to-end ones are #[ignore]d). `make check TEST=plant` runs one area of
# tests/it (a module path filter) with its end-to-end tests.
check: setup-test
	$(LINT)
ifeq ($(TEST),)
	$(CARGO) test --release --locked
else
	$(CARGO) test --release --locked --test it $(TEST) -- --include-ignored
endif

# Everything: what CI and the README run (docs/CONTRIBUTING.md).
test: setup-test
	$(LINT)
	$(CARGO) test --release --locked -- --include-ignored

# `make test` N times in a row (N=3), each failure printed.
soak:
	bash scripts/soak-tests.sh $(or $(N),3)

# The README's screenshots (docs/*.png) on the calibrated simulated station.
screenshot: build setup-test
	bash scripts/calibrate-sim.sh
	bash scripts/screenshot.sh docs

clean:
	$(CARGO) clean

# The Python onnxruntime peer for `make bench` (not needed to run or test).
.cache/venv/bin/python: setup
	python3 -m venv .cache/venv
	.cache/venv/bin/pip install -q numpy onnx .cache/wheels/onnxruntime-1.31.1-*.whl

# On the calibrated simulated station: engine_frame_ms then times the
# propagation of every calibration's uncertainty too.
bench: build .cache/venv/bin/python
	bash scripts/calibrate-sim.sh
	./target/release/ylgs bench --peer .cache/venv/bin/python --plot docs/scaling.png

# The laser-spot detector (training/): a pinned PyTorch + Ultralytics
# environment (about 6 GB), then `ylgs dataset` and training on the CPU.
.cache/train-venv/.installed: training/requirements.txt
	python3 -m venv .cache/train-venv
	.cache/train-venv/bin/pip install -q -r training/requirements.txt
	touch $@

model: build .cache/train-venv/.installed
	bash scripts/train-model.sh model

ablation: build .cache/train-venv/.installed
	bash scripts/train-model.sh ablation
