# es-atari. `make reproduce GAME=Pong` trains one game; `make test` runs the tests.
# Both create .venv and install into it on first use (CPU torch 2.13.0 first, so pip never
# pulls a multi-GB CUDA build), then reuse it.
#
# Where torch comes from (`make torch-source` says which, without installing):
#   installed  the venv already has a torch that satisfies TORCH_SPEC: nothing to do
#   local      pip's own configured sources hold it without any index (a wheel in a
#              find-links directory): installed from there, no host is contacted
#   TORCH_INDEX otherwise: the CPU-only wheel index of PyTorch (about 190 MB for torch 2.13.0
#              instead of the several GB of PyPI's default CUDA build)
# TORCH_SPEC=torch==2.13.0 and TORCH_INDEX=... override them; TORCH_INDEX= (empty) uses pip's
# configured indexes, e.g. a CUDA build from PyPI: make install TORCH_INDEX=

PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed-stamp

TORCH_SPEC  ?= torch==2.13.0
TORCH_INDEX ?= https://download.pytorch.org/whl/cpu
PIP_Q       := --disable-pip-version-check
# Exit status 0 when the venv's torch satisfies TORCH_SPEC (0.1 s: no import of torch).
TORCH_INSTALLED = $(PY) -c 'import sys; from importlib.metadata import version; \
	from pip._vendor.packaging.requirements import Requirement; r = Requirement(sys.argv[1]); \
	sys.exit(not r.specifier.contains(version(r.name), prereleases=True))' "$(TORCH_SPEC)" \
	2>/dev/null
# Exit status 0 when pip resolves TORCH_SPEC with no index at all (a find-links wheel).
TORCH_LOCAL = $(PY) -m pip install $(PIP_Q) -q --dry-run --no-index --no-deps "$(TORCH_SPEC)" \
	>/dev/null 2>&1

GAME    ?= Pong
BUDGET  ?= local
SEED    ?= 0
BACKEND ?= pool
ARGS    ?=
# Evaluated when used (after `install`): the directory-safe game name, e.g. Q*Bert -> Qbert.
GAME_SLUG = $(shell GAME="$(GAME)" $(PY) -c 'import os; from es_atari.atari.games import resolve_game as r; print(r(os.environ["GAME"]).slug)' 2>/dev/null || echo unknown-game)
RUN_DIR ?= runs/$(BUDGET)/$(GAME_SLUG)/seed=$(SEED)

.PHONY: install test lint format reproduce report bench bench-mujoco clean-venv torch-source

install: $(STAMP)

$(STAMP): pyproject.toml constraints.txt
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	@if $(TORCH_INSTALLED); then \
	  echo "$(TORCH_SPEC): installed"; \
	elif $(TORCH_LOCAL); then \
	  echo "$(TORCH_SPEC) from pip's local sources"; \
	  $(PY) -m pip install $(PIP_Q) -q "$(TORCH_SPEC)"; \
	elif [ -n "$(TORCH_INDEX)" ]; then \
	  echo "$(TORCH_SPEC) from $(TORCH_INDEX)"; \
	  $(PY) -m pip install $(PIP_Q) -q --index-url "$(TORCH_INDEX)" "$(TORCH_SPEC)"; \
	else \
	  $(PY) -m pip install $(PIP_Q) -q "$(TORCH_SPEC)"; \
	fi
	$(PY) -m pip install $(PIP_Q) -q -c constraints.txt -e ".[dev]"
	touch $@

# Where `make install` would take torch from: installed, local, or the index it would use.
torch-source:
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	@if $(TORCH_INSTALLED); then echo installed; \
	elif $(TORCH_LOCAL); then echo local; \
	else echo "$(or $(TORCH_INDEX),configured)"; fi

# pytest-xdist, two workers per core (`-n auto`: tests/conftest.py, fewer where memory is short;
# PYTEST_XDIST_AUTO_NUM_WORKERS=n sets it). Each Ray test's cluster runs in namespaces of its own
# (network, PID, and a tmpfs on /tmp/ray: tests/test_ray.py's in_namespace), and loadgroup runs
# each xdist_group on one worker: the tests that start a cluster are dealt into one group per
# core, so one cluster per core runs at once, started first, while the other workers take the
# rest.
test: install
	$(PY) -m pytest -q -n auto --dist loadgroup

lint: install
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
	$(VENV)/bin/mypy es_atari

format: install
	$(VENV)/bin/ruff format .
	$(VENV)/bin/ruff check --fix .

# One game end to end: train (the Table 2 evaluation runs at the end), then the report of that
# run in <run dir>/report/. The run lands in runs/<budget>/<Game>/seed=<n> (git-ignored: the
# project's own runs are committed under runs/results/, so a fresh clone trains); running the
# same command again resumes it if it was stopped, and does not retrain it if it finished.
# A run stopped with Ctrl-C says to continue with the same make command (ES_ATARI_CONTINUE).
reproduce: install
	ES_ATARI_CONTINUE='make reproduce GAME="$(GAME)" BUDGET=$(BUDGET) SEED=$(SEED) BACKEND=$(BACKEND)$(if $(ARGS), ARGS="$(ARGS)")' \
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

# MuJoCo training's steps/s beside the simulator's (mj_step alone, gymnasium's env.step and
# es_atari's MujocoEnv.step on the same episodes) and bare env.step, 1 and all processes, before
# and after; TASK trains at the table1 budget (Humanoid: humanoid_walk). Writes
# runs/bench/mujoco-<TASK>.json with training_over_simulator. A few minutes.
#   make bench-mujoco TASK=Humanoid
TASK ?= Hopper
bench-mujoco: install
	$(PY) -m es_atari.bench_mujoco --task "$(TASK)" $(ARGS)

clean-venv:
	rm -rf $(VENV)
