# es-atari. `make reproduce GAME=Pong` trains one game; `make test` runs the tests.
# Both create .venv and install into it on first use (CPU torch 2.13.0 first, so pip never
# pulls a multi-GB CUDA build), then reuse it.

PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed-stamp

GAME    ?= Pong
BUDGET  ?= local
SEED    ?= 0
BACKEND ?= pool
ARGS    ?=
# Evaluated when used (after `install`): the directory-safe game name, e.g. Q*Bert -> Qbert.
GAME_SLUG = $(shell GAME="$(GAME)" $(PY) -c 'import os; from es_atari.games import resolve_game as r; print(r(os.environ["GAME"]).slug)' 2>/dev/null || echo unknown-game)
RUN_DIR ?= runs/$(BUDGET)/$(GAME_SLUG)/seed=$(SEED)

.PHONY: install test lint format reproduce report bench clean-venv

install: $(STAMP)

$(STAMP): pyproject.toml constraints.txt
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --disable-pip-version-check torch==2.13.0
	$(PY) -m pip install -q --disable-pip-version-check -c constraints.txt -e ".[dev]"
	touch $@

test: install
	$(PY) -m pytest -q

lint: install
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

format: install
	$(VENV)/bin/ruff format .
	$(VENV)/bin/ruff check --fix .

# One game end to end: train (the Table 2 evaluation runs at the end), then the report of that
# run in <run dir>/report/. The run lands in runs/<budget>/<Game>/seed=<n> (git-ignored: the
# project's own runs are committed under runs/results/, so a fresh clone trains); running the
# same command again resumes it if it was stopped, and does not retrain it if it finished.
reproduce: install
	$(PY) -m es_atari "game=\"$(GAME)\"" budget=$(BUDGET) seed=$(SEED) backend=$(BACKEND) \
	  'hydra.run.dir="$(RUN_DIR)"' $(ARGS)
	$(PY) -m analysis "$(RUN_DIR)" --out "$(RUN_DIR)/report"

# The Table 2 comparison and learning curves of the committed runs: runs/results/, the runs
# behind report/ (runs/tuning/ holds the experiments behind the budgets, docs/experiments.md:
# forks and superseded budgets, with their own report). Your own runs, which `make reproduce`
# writes under runs/<budget>/: `make report RUNS=runs/local REPORT=runs/local/report`.
RUNS   ?= runs/results
REPORT ?= report
report: install
	$(PY) -m analysis $(RUNS) --out $(REPORT)

# Throughput: emulator ceiling, policy cost, training with 1 and all workers, update cost,
# memory. Prints a table and writes runs/bench/<Game>.json. About 5 minutes on 2 cores.
bench: install
	$(PY) -m es_atari.bench --game "$(GAME)" $(ARGS)

clean-venv:
	rm -rf $(VENV)
