# Two commands for a fresh machine with Python 3.11, pip and git:
#   make demo   sets up .venv and runs demo 1 (soup transfer) in simulation -> logs/demo1.mcap + logs/demo1.rrd
#   make test   sets up .venv and runs the whole test suite
PYTHON ?= python3.11
VENV ?= .venv
BIN := $(VENV)/bin

.PHONY: demo test setup lint bench clean

$(BIN)/tamp: pyproject.toml
	@command -v $(PYTHON) >/dev/null 2>&1 || { echo "need $(PYTHON) on PATH (or make PYTHON=python3)"; exit 2; }
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e ".[test]"
	@touch $(BIN)/tamp

setup: $(BIN)/tamp

demo: setup
	$(BIN)/tamp up scenes/soup_demo1.json --speed 0 --log logs/demo1.mcap
	$(BIN)/tamp view logs/demo1.mcap --save logs/demo1.rrd
	@echo "demo: logs/demo1.mcap and logs/demo1.rrd written; open with: $(BIN)/rerun logs/demo1.rrd"

test: setup
	$(BIN)/ruff check services tests benchmarks
	$(BIN)/python -m pytest -q

bench: setup
	$(BIN)/tamp bench

clean:
	rm -rf $(VENV) build *.egg-info
