# SPRBM: every target installs what it needs (idempotent). See README.md.
SHELL := /bin/bash
VENV := .venv
PY := $(VENV)/bin/python
# DDS stays on loopback, in a domain of its own (README, "Network rule").
export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST
export ROS_DOMAIN_ID ?= 37
export MPLBACKEND := Agg
OUT ?= out

.PHONY: all setup studies-setup test-setup plant-kernels run paper montecarlo montecarlo-paper montecarlo-scatter sweep-boundary sweep-delay sweep-capture \
	tune test test-slow bench faults soak clean step-kernels graph-kernels-simulator graph-kernels-controllers

all: run

# The core's requirements and the packages first (what the kernels' compilation imports), then the
# rest: make test compiles the plant's kernels beside the rest's install (plant-kernels). One pip at
# a time in the venv.
$(VENV)/.core: requirements-core.txt
	@test -x $(PY) || python3 -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -r requirements-core.txt
	@touch $@

$(VENV)/.deps: $(VENV)/.pkgs requirements.txt
	$(PY) -m pip install -q -r requirements.txt
	@touch $@

# the studies' engine (Dask distributed, Parquet, Optuna), and the tests' references and tools
$(VENV)/.studies: $(VENV)/.deps requirements-studies.txt
	$(PY) -m pip install -q -r requirements-studies.txt
	@touch $@

$(VENV)/.testdeps: $(VENV)/.studies requirements-test.txt
	$(PY) -m pip install -q -r requirements-test.txt
	@touch $@

$(VENV)/.pkgs: $(VENV)/.core src/sprbm_sim/setup.py src/sprbm_control/setup.py src/sprbm_bringup/setup.py
	$(PY) -m pip install -q --no-deps --no-build-isolation -e src/sprbm_sim -e src/sprbm_control -e src/sprbm_bringup
	@touch $@

$(VENV)/.interfaces: $(VENV)/.deps $(wildcard src/sprbm_interfaces/msg/*.msg) src/sprbm_interfaces/CMakeLists.txt \
		$(wildcard tools/vendor/tf2_msgs/msg/*.msg) tools/build_interfaces.sh
	bash tools/build_interfaces.sh
	@touch $@

setup: $(VENV)/.deps $(VENV)/.interfaces
studies-setup: setup $(VENV)/.studies
test-setup: setup $(VENV)/.testdeps

# The simulator's plant kernels compiled without ROS as soon as the packages are installed (first
# those the controllers' configurations share), then the closed loops (their types only) that
# step-kernels, beside it, is not at (make test; ~3 min on a cold cache, a few seconds warm).
plant-kernels: $(VENV)/.pkgs
	$(PY) -m sprbm_bringup.compile_once --part plant

# Beside plant-kernels: the rest's install (requirements.txt, the studies' and the tests'), the
# messages' build (their C and Python parts only: tools/build_interfaces.sh),
# then every compiled controller's step (no plant kernel among them; their configurations find
# the kernels they share with the plant in the cache by then) and the closed loops plant-kernels
# is not at, so that the two job slots end about together. The loops' parts, which call the
# plant, come after.
step-kernels: $(VENV)/.pkgs
	@$(MAKE) --no-print-directory test-setup
	$(PY) -m sprbm_bringup.compile_once --part steps

# make run's kernels without ROS as soon as the packages are installed, beside the rest's install
# and the messages' build: the simulator node's and the controller nodes' in two processes (about
# a minute each on a cold cache); the graph's compilation (start_graph.sh) then finds them cached.
graph-kernels-simulator graph-kernels-controllers: graph-kernels-%: $(VENV)/.pkgs
	$(PY) -m sprbm_bringup.compile_once --part graph-$* --controller rft

# The main job: the node graph (a process per joint controller; the allocator in the simulator's
# process, the bus controller beside #1: --placement paired) on the paper's scenario with RFT, recorded
# as a rosbag2 bag, and its report. Each run gets a folder of its own under $(OUT); nothing is
# overwritten. DURATION=2 make run for a short one. Table II (the dependent joints solved at its
# states) is computed after the run, beside the report, from the kernels the graph compiled (~2 s;
# beside the compilation it compiled its own copy of them, ~27 s of CPU).
DURATION ?= 20
run:
	@$(MAKE) --no-print-directory -j3 setup graph-kernels-simulator graph-kernels-controllers
	@set -e; stamp=$$(date +%Y%m%d-%H%M%S); dir=$(OUT)/run-$$stamp; mkdir -p $$dir; \
	bash src/sprbm_bringup/scripts/start_graph.sh --controller rft --duration $(DURATION) --placement paired --bag $$dir/bag --log-dir $$dir/logs --stats-file $$dir/stats.json; \
	$(VENV)/bin/sprbm-sim table2 > $$dir/table2.md 2>&1 & t2=$$!; \
	$(VENV)/bin/sprbm-bag-report $$dir/bag --out $$dir/report --stats $$dir/stats.json || { wait $$t2; exit 1; }; wait $$t2; cat $$dir/table2.md; \
	ln -sfn run-$$stamp $(OUT)/latest; echo "main job done: $$dir (also $(OUT)/latest)"

# The offline comparison of all controllers (Tables III-IV, Figs. 7-15, stability study).
paper: setup
	$(VENV)/bin/sprbm-experiment paper --out $(OUT)/paper

# The 300-run Monte Carlo over the paper's diss-rate, for rft (resumable: make montecarlo again
# continues it); montecarlo-paper: the same draws for rft-paper too; montecarlo-scatter: with
# every perturbation switch on (docs/experiment.md gives the ranges).
montecarlo: studies-setup
	$(VENV)/bin/sprbm-experiment montecarlo --runs 300 --seed 0 --out $(OUT)/montecarlo --resume

montecarlo-paper: studies-setup
	$(VENV)/bin/sprbm-experiment montecarlo --runs 300 --seed 0 --controller rft --controller rft-paper \
	    --out $(OUT)/montecarlo-paper --resume

montecarlo-scatter: studies-setup
	$(VENV)/bin/sprbm-experiment montecarlo --runs 300 --seed 0 --controller rft --controller cft \
	    --body-scatter 0.2 --com-offset 0.005 --initial-offset 0.002 --ft-noise 1e-3 --encoder-noise 1e-5 \
	    --out $(OUT)/montecarlo-scatter --resume

# The studies (docs/studies.md): the 3000-run stability boundary (control period x mass ratio,
# four controllers; about 40 minutes on 2 cores, resumable) and a gain tuning of rft.
sweep-boundary: studies-setup
	$(VENV)/bin/sprbm-experiment sweep src/sprbm_bringup/studies/boundary.yaml --out $(OUT)/boundary --resume

# The cost of message delay and jitter to tracking, on the free-running graph's model (docs/delay.md).
sweep-delay: studies-setup
	$(VENV)/bin/sprbm-experiment sweep src/sprbm_bringup/studies/delay.yaml --out $(OUT)/delay --resume

sweep-capture: studies-setup
	$(VENV)/bin/sprbm-experiment sweep src/sprbm_bringup/studies/capture.yaml --out $(OUT)/capture --resume

tune: studies-setup
	$(VENV)/bin/sprbm-experiment tune --controller rft --out $(OUT)/tune-rft --trials 20 --batch 8 --resume

# The default test run: the kernels compiled once on both cores, the tests on two pytest workers
# (the composed graphs' too, each worker in ROS domains of its own), then those marked alone one
# at a time (a multi-process graph, a free-running one: they must not share the cores). The
# campaigns are make test-slow (CI runs both). README, "Tests" has the measured times.
PYTEST_WORKERS ?= 2
# Round one on both cores: the plant's kernels beside the messages' build, the test tools' install
# and the controllers' steps, then the closed loops shared between them; round two: the loops'
# parts and the graph's kernels (docs/performance.md, "The test run's compilation").
define setup_and_compile
	@$(MAKE) --no-print-directory -j2 plant-kernels step-kernels
	$(PY) -m sprbm_bringup.compile_once --controller rft --offline
endef
test:
	$(setup_and_compile)
	$(PY) -m pytest -q -p no:cacheprovider -m "not slow and not alone" -n $(PYTEST_WORKERS) tests
	$(PY) -m pytest -q -p no:cacheprovider -m "not slow and alone" tests

# The campaigns: the colcon workspace, the bench smoke, the studies' failure cases, the determinism
# reruns, the cross-host graph, the whole DFT scenario at 10 kHz.
test-slow:
	$(setup_and_compile)
	$(PY) -m pytest -q -p no:cacheprovider -m slow tests

bench: test-setup
	$(PY) tools/bench.py --out bench.json

# The fault campaign (docs/faults.md, which it rewrites): about 10 minutes.
faults: test-setup
	$(PY) tools/faults.py --out docs/faults.md

# A 10-minute composed run: memory growth, timeouts, step-time percentiles (docs/faults.md).
soak: test-setup
	$(PY) tools/soak.py --out docs/faults.md

# Everything built: the venv, the build folders, the kernel cache of this source tree (under the
# user's cache folder), Hypothesis' database. The results in $(OUT)/ are kept.
clean:
	-test -x $(PY) && $(PY) -c "from sprbm_sim import _jit; print(_jit.cache_root())" | xargs rm -rf
	rm -rf $(VENV) build install log bench.json .pytest_cache .hypothesis
	find . -name __pycache__ -type d -prune -exec rm -rf {} +
