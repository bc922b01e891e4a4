# Two entry points (see README): `make demo` runs the main job, `make test` the test suite.
# Both create the virtual environment at .venv on first use and reuse it afterwards.
PYTHON ?= python3
VENV := .venv
STAMP := $(VENV)/.installed

.PHONY: demo demo-paper demo-hover test lint setup

setup: $(STAMP)

# torch==2.13.0 first: on this machine kind pip takes its CPU build from the local disk; any other
# version (or an unpinned torch pulled in by a dependency) would download a multi-GB CUDA build.
$(STAMP): pyproject.toml
	test -x $(VENV)/bin/python || $(PYTHON) -m venv $(VENV)
	$(VENV)/bin/python -m pip install --quiet --upgrade pip
	$(VENV)/bin/python -m pip install --quiet torch==2.13.0
	$(VENV)/bin/python -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

# The main job: the paper's PPO+HCM on L2FC with the preset that learns it on a CPU ('fast': the task
# unchanged, the learner and the reward shaping of docs/paper-vs-code.md), 6M env steps; then an
# evaluation of the deterministic policy and where the run folder, metrics and figures are.
demo: $(STAMP)
	$(VENV)/bin/curiofly train --preset fast --algo ppo-hcm --task l2fc --total-steps 6000000 --out runs

# The paper's preset itself at a small budget (it does not fly L2FC yet: docs/results.md).
demo-paper: $(STAMP)
	$(VENV)/bin/curiofly train --algo ppo-hcm --task l2fc --total-steps 1500000 --out runs

# A shorter job that ends in successes: PPO learns Hover (preset 'hover-demo', 3M steps; time: README.md).
demo-hover: $(STAMP)
	$(VENV)/bin/curiofly train --algo ppo --task hover --out runs

test: $(STAMP)
	$(VENV)/bin/python -m pytest -q

lint: $(STAMP)
	$(VENV)/bin/ruff check curiofly tests
	$(VENV)/bin/mypy
