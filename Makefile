# SPRBM: every target installs what it needs (idempotent). See README.md.
SHELL := /bin/bash
VENV := .venv
PY := $(VENV)/bin/python
# DDS stays on loopback, in a domain of its own (README, "Network rule").
export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST
export ROS_DOMAIN_ID ?= 37
export MPLBACKEND := Agg
OUT ?= out

.PHONY: all setup run paper test test-all bench clean

all: run

$(VENV)/.deps: requirements.txt
	@test -x $(PY) || python3 -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -r requirements.txt
	@touch $@

$(VENV)/.pkgs: $(VENV)/.deps src/sprbm_sim/setup.py src/sprbm_control/setup.py src/sprbm_bringup/setup.py
	$(PY) -m pip install -q --no-deps --no-build-isolation -e src/sprbm_sim -e src/sprbm_control -e src/sprbm_bringup
	@touch $@

$(VENV)/.interfaces: $(VENV)/.deps $(wildcard src/sprbm_interfaces/msg/*.msg) src/sprbm_interfaces/CMakeLists.txt
	bash tools/build_interfaces.sh
	@touch $@

setup: $(VENV)/.pkgs $(VENV)/.interfaces

# The main job.
run: setup
	$(VENV)/bin/sprbm-sim table2 | tee $(OUT)-table2.md
	@mkdir -p $(OUT)
	$(VENV)/bin/sprbm-sim simulate --duration 2.0 --out $(OUT)/free_motion.npz

# The default test run (well under 10 minutes on 2 cores).
test: setup
	$(PY) -m pytest -q tests

bench: setup
	$(PY) tools/bench.py --out bench.json

clean:
	rm -rf $(VENV) build out out-table2.md bench.json .pytest_cache
	find . -name __pycache__ -type d -prune -exec rm -rf {} +
