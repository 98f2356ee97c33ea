# Two commands for a fresh machine with Python 3.11, pip and git:
#   make demo   sets up .venv and runs demo 1 (soup transfer) in simulation -> logs/demo1.mcap + logs/demo1.rrd
#   make test   sets up .venv and runs ruff and the whole test suite (what CI runs: .ci/run)
# The tiers of `make test`, for the edit-test loop:
#   make test-fast         unit and property tests (everything not marked integration or corpus), about a minute
#   make test-integration  the integration tier alone: real processes over a real Zenoh router
#   make test-stress       the integration tier while stress-ng keeps every core busy
PYTHON ?= python3.11
VENV ?= .venv
BIN := $(VENV)/bin
STRETCH_BODY ?= hello-robot-stretch-body==0.7.31
# stretch_body without its dependencies (cameras, open3d, GUIs): the tests run its real classes over
# emulated hardware and need only the pure-Python modules listed in pyproject's test extra.

# pytest-xdist workers: one more than the cores. An episode's processes spend part of their time waiting
# on each other (the lockstep, start-up, the idle robot's real-time ticks), so with one worker per core
# 1.75 of 2 cores were busy; with three, 1.94 (the whole suite, back to back: 374 s against 339 s, the
# same CPU). --dist loadgroup keeps the tests that share the shipped scenes' episodes (xdist_group
# "shipped", tests/conftest.py) on one worker, so each episode runs once.
WORKERS ?= $(shell echo $$(( $$(nproc) + 1 )))
PYTEST := $(BIN)/python -m pytest -q -n $(WORKERS) --dist loadgroup --durations=15
STRESS_CPUS ?= $(shell nproc)

# Bytecode is cached (in __pycache__, ignored by git) even where the environment says not to: without it
# every test run re-compiles and re-rewrites the asserts of every test module in each xdist worker (6.6 s
# of the 13 s collection here), and every service process of every episode compiles its modules again.
unexport PYTHONDONTWRITEBYTECODE

.PHONY: demo test test-fast test-integration test-stress setup lint bench clean

# --no-compile: pip byte-compiles every module of every package it installs (rerun's, scipy's and their
# tests), 19 of the 47 s of a fresh setup here; the modules a run imports (about 2 s of compiling) are
# compiled on their first import instead and cached from then on (see PYTHONDONTWRITEBYTECODE below).
$(BIN)/tamp: pyproject.toml
	@command -v $(PYTHON) >/dev/null 2>&1 || { echo "need $(PYTHON) on PATH (or make PYTHON=python3)"; exit 2; }
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet --no-compile -e ".[test]"
	$(BIN)/pip install --quiet --no-compile --no-deps "$(STRETCH_BODY)"
	@touch $(BIN)/tamp

setup: $(BIN)/tamp

demo: setup
	$(BIN)/tamp up scenes/soup_demo1.json --speed 0 --log logs/demo1.mcap
	$(BIN)/tamp view logs/demo1.mcap --save logs/demo1.rrd
	@echo "demo: logs/demo1.mcap and logs/demo1.rrd written; open with: $(BIN)/rerun logs/demo1.rrd"

test: setup
	$(BIN)/ruff check services tests benchmarks
	$(PYTEST)

# fewer examples per property test (tests/tiers.py); `make test` runs them all
test-fast: setup
	TAMP_TEST_TIER=fast $(PYTEST) -m "not integration and not corpus"

test-integration: setup
	$(PYTEST) -m integration

# stress-ng (Debian/Ubuntu package stress-ng) runs one CPU hog per core for as long as the tests run.
test-stress: setup
	@command -v stress-ng >/dev/null 2>&1 || { \
	  if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then \
	    apt-get install -y -qq stress-ng >/dev/null 2>&1 || { apt-get update -qq && apt-get install -y -qq stress-ng; }; \
	  else echo "make test-stress needs stress-ng: sudo apt-get install stress-ng"; exit 2; fi; }
	@stress-ng --cpu $(STRESS_CPUS) --timeout 3h --quiet & hog=$$!; \
	  trap 'kill $$hog 2>/dev/null; wait $$hog 2>/dev/null' EXIT; \
	  echo "test-stress: stress-ng --cpu $(STRESS_CPUS) (pid $$hog) keeps the cores busy"; \
	  $(PYTEST) -m integration

bench: setup
	$(BIN)/tamp bench

clean:
	rm -rf $(VENV) build *.egg-info
