# WindSAR: one entry point for setup, services, tests, benchmarks and evaluation.
# Every target installs what it needs first (`setup`), so each works on a fresh clone.
SHELL := /bin/bash
PY := .venv/bin/python
STAMP := .venv/.installed-$(shell sha1sum pyproject.toml | cut -c1-12)
# Zenoh endpoint the local services share (loopback only). Override: make up ZENOH_ENDPOINT=tcp/127.0.0.1:7500
ZENOH_ENDPOINT ?= tcp/127.0.0.1:7447
WIND_MODEL ?= surrogate
TRAIN_ARGS ?=
# The pilot `make up` trains: forecast (the project's pilot: the paper's 87 values + the surrogate's forecast, the
# map and the felt wind; exported to checkpoints/policy_forecast.pt) or paper87 (the paper's observation alone).
OBSERVATION ?= forecast
UP_BUDGET_MIN ?= 60
UP_ARGS_forecast := --observation forecast --residual-command --budget-minutes $(UP_BUDGET_MIN) --export --run-dir runs/forecast
UP_ARGS_paper87 := --observation paper87
QUICK_DIR_forecast := runs/quick_forecast
QUICK_ARGS_forecast := --residual-command
QUICK_DIR_paper87 := runs/quick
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

up: setup  ## main job: wind server + trainer of the forecast pilot, 60 training minutes, resumable (OBSERVATION=paper87: the paper's)
	WIND_MODEL=$(WIND_MODEL) ZENOH_ENDPOINT=$(ZENOH_ENDPOINT) bash scripts/up.sh $(UP_ARGS_$(OBSERVATION)) $(TRAIN_ARGS)

up-quick: setup  ## the main job in its quick setting (shows learning within a few minutes; analytic wind)
	WIND_MODEL=analytic ZENOH_ENDPOINT=$(ZENOH_ENDPOINT) bash scripts/up.sh --quick --observation $(OBSERVATION) $(QUICK_ARGS_$(OBSERVATION)) \
	  --run-dir $(QUICK_DIR_$(OBSERVATION)) $(TRAIN_ARGS)

down:  ## stop any service `make up` left running
	bash scripts/down.sh

test: setup  ## the test suite (unit + integration over real zenoh; slow tests excluded); a few minutes
	$(PY) -m pytest -m "not slow" -q

lint: setup  ## ruff (pyflakes, bugbear, import order) and mypy over the packages; both must be clean
	$(PY) -m ruff check .
	$(PY) -m mypy

test-all: setup  ## every test, slow ones included
	$(PY) -m pytest -q

# `make bench` runs every module of benchmarks/ except the helpers named in BENCH_HELPERS (imported by the
# benchmarks, no command of their own); tests/house/test_bench_list.py holds the two lists to the folder. One-off
# studies (diagnoses, lever studies) live in experiments/ (experiments/README.md) and are not run here.
BENCHES := transfer sim_speed wind_speed wind_accuracy wind_divergence lstm_kernels train_speed fuzz_server table1 \
           validation chaos quick_spread cfd_sweep pilots_cfd pair_results fig12 wind_learning_curve
BENCH_HELPERS := results flight pilot_specs fig12_plot validation_plot
# The pilots `make eval-cfd` flies in OpenFOAM wind (README: "OpenFOAM success (planner's wins)").
EVAL_CFD_ARGS := --pilot forecast=checkpoints/policy_forecast.pt --pilot shipped=checkpoints/policy.pt --pilot escape=checkpoints/policy.pt \
  --pilot hybrid=checkpoints/policy.pt --escape escape --hybrid hybrid --hybrid-planner surrogate:plan \
  --map-planner surrogate:plan --map-planner surrogate:plan:filter --map-planner still --map-planner still:plan \
  --manhattan-episodes 5 --out results/pilots_cfd_map.json
# The same episodes with the weather report's inlet off (every pilot that reads a forecast reads the same wrong one)
# (the paper-87 pilots read no forecast: their rows are the exact-inlet ones)
EVAL_CFD_ERROR_ARGS := --pilot forecast=checkpoints/policy_forecast.pt --pilot hybrid=checkpoints/policy.pt \
  --hybrid hybrid --hybrid-planner surrogate:plan --map-planner surrogate:plan:filter --manhattan-episodes 5
FORECAST_ERRORS := 10,15 20,25
# Arguments where `make bench` does not run a benchmark's default:
#   pilots_cfd: EVAL_CFD_ARGS (~20-25 min; its default flies the shipped policy alone)
#   fig12: --shipped flies the committed pilots of checkpoints/fig12 in OpenFOAM wind (~8 min) instead of training
#     both runs first (hours: python -m benchmarks.fig12); --quick needs --shipped too on a clone without runs/fig12
#   wind_learning_curve: the URANS recipe, 24 / 48 / 96 layouts (~80 min the first time; trained runs in
#     runs/wind_learning_curve/ are reused); the README's v0.6-class row is `--recipe lowfi` (longer, run by hand)
BENCH_ARGS_pilots_cfd := $(EVAL_CFD_ARGS)
BENCH_ARGS_fig12 := --shipped
QUICK_ARGS_fig12 := --shipped

bench: setup  ## every benchmark in full (hours on a fresh clone: CFD flights, surrogate training); results/NAME.json
	@set -e; $(foreach b,$(BENCHES),echo "== benchmarks.$(b) $(BENCH_ARGS_$(b))"; \
	  $(PY) -m benchmarks.$(b) $(BENCH_ARGS_$(b));)

bench-quick: setup  ## every benchmark in its --quick form (about a minute each); results/quick/NAME.json
	@set -e; $(foreach b,$(BENCHES),echo "== benchmarks.$(b) --quick $(QUICK_ARGS_$(b))"; \
	  $(PY) -m benchmarks.$(b) --quick $(QUICK_ARGS_$(b)) --out results/quick/$(b).json;)

eval: setup  ## evaluate the forecast pilot (results/eval_forecast), the paper's policy alone (results/eval) and with the stuck recovery
	$(PY) -m trainer.evaluate --checkpoint checkpoints/policy_forecast.pt --episodes 200 --seed 7 --wind surrogate --plots 4 --out results/eval_forecast
	$(PY) -m trainer.evaluate --checkpoint checkpoints/policy.pt $(EVAL_ARGS)
	$(PY) -m trainer.evaluate --checkpoint checkpoints/policy.pt --episodes 200 --seed 7 --wind surrogate --escape on --plots 4 --out results/eval_escape
	$(PY) -m trainer.plots --logdir checkpoints/policy_train_log.jsonl --out results/eval/learning_curve.png

eval-cfd: setup  ## the pilots in OpenFOAM wind on the 40 test layouts (~25 min), then with the forecast's inlet off (~2 x 10 min)
	$(PY) -m benchmarks.pilots_cfd $(EVAL_CFD_ARGS)
	@set -e; for e in $(FORECAST_ERRORS); do \
	  $(PY) -m benchmarks.pilots_cfd $(EVAL_CFD_ERROR_ARGS) --forecast-error $$e --out results/pilots_cfd_error_$${e/,/_}.json; done

clean-run:  ## remove pid files and logs of local services
	rm -rf .run
