# NavHD workspace. `make demo` runs the main job, `make test` the whole suite; both set up first.
SHELL := /bin/bash
VENV := $(CURDIR)/.venv
PY := $(VENV)/bin/python
# Every target runs with the venv first on PATH, as `source install/setup.bash` would on ROS.
export PATH := $(VENV)/bin:$(PATH)
export AMENT_PREFIX_PATH := $(VENV)

.PHONY: setup test test-python test-firmware demo demo-hil bench firmware flash fuzz lock lint clean help

help:
	@echo "make demo      the main job: train or load a NavHD policy, run sim + policy nodes, record a bag"
	@echo "make demo-hil  the sim around the real firmware (QEMU): bag, summary, agreement, latency"
	@echo "make test      the whole test suite (pytest + firmware host tests through ctest)"
	@echo "make bench     benchmarks; results in bench/results/"
	@echo "make firmware  build the nrf52833 and mps2-an386 firmware images"
	@echo "make flash     build navhd_fw.hex and put it on a micro:bit v2 (MODEL=path/to/model.pt)"
	@echo "make fuzz      fuzz the firmware's frame decoder (FUZZ_SECONDS=60)"
	@echo "make setup     create .venv and build navhd_msgs (the others call it)"
	@echo "make lock      re-resolve requirements/requirements.in into requirements.lock"
	@echo "make lint      ruff over everything, mypy over the ROS-free core (also inside make test)"
	@echo "make experiments        the paper's experiments to results/ (resumable; JOBS=2)"
	@echo "make experiments-smoke  every experiment at a tiny size, afresh, into results-smoke/"

setup:
	@bash scripts/setup.sh

test: setup
	@bash scripts/test.sh

demo: setup
	$(PY) -m navhd_bringup demo --viz

demo-hil: setup
	$(PY) -m navhd_bringup demo-hil

bench: setup
	@bash scripts/bench.sh

firmware: setup
	@bash scripts/firmware.sh build

# MODEL: a checkpoint to export and link instead of the shipped firmware/models blob.
MODEL ?=
flash: setup
	@MODEL="$(MODEL)" bash scripts/flash.sh

FUZZ_SECONDS ?= 60
fuzz: setup
	@bash scripts/firmware.sh fuzz $(FUZZ_SECONDS)

# Every spec of bringup/config/experiments/ (a rerun skips what is done, resumes what a kill cut).
JOBS ?= 2
.PHONY: experiments experiments-smoke
experiments: setup
	$(PY) -m navhd_bringup experiment all --jobs $(JOBS)

# The same pipeline at a tiny size, from nothing each time, so no stage can rot unnoticed.
experiments-smoke: setup
	rm -rf results-smoke
	$(PY) -m navhd_bringup experiment all --smoke --jobs $(JOBS) --results-dir results-smoke

lock:
	uv pip compile --python-version 3.11 --python-platform x86_64-manylinux_2_28 \
	  requirements/requirements.in -o requirements/requirements.lock

lint: setup
	@bash scripts/lint.sh

clean:
	rm -rf build bench/results
