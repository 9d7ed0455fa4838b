# WindSAR: one entry point for setup, services, tests, benchmarks and evaluation.
# Every target installs what it needs first (`setup`), so each works on a fresh clone.
SHELL := /bin/bash
PY := .venv/bin/python
STAMP := .venv/.installed-$(shell sha1sum pyproject.toml | cut -c1-12)
# Zenoh endpoint the local services share (loopback only). Override: make up ZENOH_ENDPOINT=tcp/127.0.0.1:7500
ZENOH_ENDPOINT ?= tcp/127.0.0.1:7447
WIND_MODEL ?= surrogate
TRAIN_ARGS ?=
EVAL_ARGS ?= --episodes 200 --seed 7 --wind surrogate --out results/eval --plots 10

.PHONY: setup system-deps up up-quick down test test-all lint bench bench-quick eval eval-cfd clean-run help

help:  ## list targets
	@grep -E '^[a-z-]+:.*##' $(MAKEFILE_LIST) | sed 's/:.*##/\t/'

setup: $(STAMP)  ## create .venv and install the pinned Python dependencies (and OpenFOAM when root)

$(STAMP): pyproject.toml
	bash scripts/setup.sh
	@touch $@

system-deps:  ## install the system packages (OpenFOAM) with apt-get; needs root
	bash scripts/system_deps.sh

up: setup  ## main job: start the wind server, wait for its health check, train the full curriculum (Ctrl-C stops both)
	WIND_MODEL=$(WIND_MODEL) ZENOH_ENDPOINT=$(ZENOH_ENDPOINT) bash scripts/up.sh $(TRAIN_ARGS)

up-quick: setup  ## the main job in its quick setting (shows learning within a few minutes; analytic wind)
	WIND_MODEL=analytic ZENOH_ENDPOINT=$(ZENOH_ENDPOINT) bash scripts/up.sh --quick $(TRAIN_ARGS)

down:  ## stop any service `make up` left running
	bash scripts/down.sh

test: setup  ## the test suite (unit + integration over real zenoh; slow tests excluded); a few minutes
	$(PY) -m pytest -m "not slow" -q

lint: setup  ## ruff (pyflakes, bugbear, import order) and mypy over the packages; both must be clean
	$(PY) -m ruff check .
	$(PY) -m mypy

test-all: setup  ## every test, slow ones included
	$(PY) -m pytest -q

BENCHES := transfer sim_speed wind_speed wind_accuracy wind_divergence lstm_kernels train_speed fuzz_server table1 \
           validation chaos

bench: setup  ## every benchmark in full (tens of minutes); results/NAME.json
	for b in $(BENCHES); do $(PY) -m benchmarks.$$b || exit 1; done

bench-quick: setup  ## every benchmark in its --quick form (< 1 min each); results/quick/NAME.json
	for b in $(BENCHES); do $(PY) -m benchmarks.$$b --quick --out results/quick/$$b.json || exit 1; done

eval: setup  ## evaluate the shipped policy alone (results/eval) and with the stuck recovery (results/eval_escape)
	$(PY) -m trainer.evaluate --checkpoint checkpoints/policy.pt $(EVAL_ARGS)
	$(PY) -m trainer.evaluate --checkpoint checkpoints/policy.pt --episodes 200 --seed 7 --wind surrogate --escape on --plots 4 --out results/eval_escape
	$(PY) -m trainer.plots --logdir checkpoints/policy_train_log.jsonl --out results/eval/learning_curve.png

eval-cfd: setup  ## the pilots in OpenFOAM wind on the 40 test layouts (~20-25 min): policy, + recovery, hybrid, map planners
	$(PY) -m benchmarks.pilots_cfd --pilot shipped=checkpoints/policy.pt --pilot escape=checkpoints/policy.pt \
	  --pilot hybrid=checkpoints/policy.pt --escape escape --hybrid hybrid --hybrid-planner surrogate:plan \
	  --map-planner surrogate:plan --map-planner surrogate:plan:filter --map-planner still --map-planner still:plan \
	  --manhattan-episodes 5 --out results/pilots_cfd_map.json

clean-run:  ## remove pid files and logs of local services
	rm -rf .run
