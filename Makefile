# The two front-door commands: `make run` and `make test`. Both set up .venv first if needed.
SHELL := /bin/bash
.DEFAULT_GOAL := help

PYTHON_BASE ?= python3.11
VENV := .venv
PY := $(VENV)/bin/python
PIP := $(PY) -m pip --disable-pip-version-check
STAMP := $(VENV)/.installed
TORCH := torch==2.13.0
SCALE ?= default
PYTEST_ARGS ?=

# A closed network: no analytics calls home, no update checks; headless MuJoCo rendering.
export DVC_NO_ANALYTICS := 1
export MLFLOW_DISABLE_TELEMETRY := true
export RAY_USAGE_STATS_ENABLED := 0
export MUJOCO_GL ?= egl
# The stages in dvc.yaml run `python -m stages.<name>`: the venv's python.
export PATH := $(CURDIR)/$(VENV)/bin:$(PATH)

.PHONY: help setup run test ui lock bench clean-venv

help:
	@echo "make run [SCALE=default|smoke|paper]  set up .venv, then dvc repro at that scale"
	@echo "make test                            set up .venv, then the test suite"
	@echo "make ui                              MLflow UI on http://127.0.0.1:5000"
	@echo "make bench                           throughput benchmarks (benchmarks/)"
	@echo "make lock                            rewrite requirements.lock from the current .venv"

setup: $(STAMP)

# Re-installs only when the lock or the project metadata changed. torch first and alone: 2.13.0
# is a local CPU build; letting the resolver pick torch would download a multi-GB CUDA build.
$(STAMP): requirements.lock pyproject.toml
	@test -x $(PY) || $(PYTHON_BASE) -m venv $(VENV)
	$(PIP) install -q $(TORCH)
	$(PIP) install -q -r requirements.lock
	$(PIP) install -q --no-deps -e .
	$(PIP) check
	@touch $@

run: setup
	$(PY) -m pipeline.config set-scale $(SCALE)
	$(VENV)/bin/dvc repro

test: setup
	$(PY) -m pytest $(PYTEST_ARGS)

# First the link to each experiment's runs table (MLflow 3 opens a bare #/experiments/<id> on its
# GenAI overview in a fresh browser), then the UI; a failed listing does not stop the UI.
ui: setup
	-@$(PY) -m pipeline.mlflow_ui --tracking-uri sqlite:///$(CURDIR)/mlflow.db --base-url http://127.0.0.1:5000
	$(VENV)/bin/mlflow ui --host 127.0.0.1 --port 5000 \
		--backend-store-uri sqlite:///$(CURDIR)/mlflow.db --default-artifact-root $(CURDIR)/mlartifacts

# The throughput scripts, each a ratio against a baseline in the same run. The rest of
# benchmarks/ (probes, curves, profiles, plots) take arguments and run on their own.
THROUGHPUT := env_throughput collect_throughput skills_throughput replay_sampling eval_throughput \
	rl_throughput mujoco_versions

bench: setup
	$(PIP) install -q -e '.[bench]'
	@for b in $(THROUGHPUT); do echo "== benchmarks/$$b.py"; $(PY) benchmarks/$$b.py || exit 1; done

lock: setup
	@{ echo "# Full pinned dependency tree for \`make setup\` (pip freeze of a fresh .venv, torch excluded:"; \
	   echo "# the Makefile installs $(TORCH) first, on its own). Regenerate with \`make lock\`."; \
	   $(PIP) freeze --exclude-editable | grep -viE '^(torch|reskill-pipeline|stable[-_]baselines3)=='; } > requirements.lock.tmp
	@mv requirements.lock.tmp requirements.lock

clean-venv:
	rm -rf $(VENV)
