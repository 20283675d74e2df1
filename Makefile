# Two entry points (README): `make demo` runs the paper's car-door experiment, `make test` the tests.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
DEMO_OUT ?= demo-out

.PHONY: demo test lint bench clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip

$(VENV)/.sim-installed: $(BIN)/python pyproject.toml
	$(BIN)/pip install --quiet -e '.[sim]'
	touch $@

$(VENV)/.dev-installed: $(BIN)/python pyproject.toml
	$(BIN)/pip install --quiet -e '.[sim,ros,dev]'
	touch $(VENV)/.sim-installed $@

demo: $(VENV)/.sim-installed
	MPLBACKEND=Agg $(BIN)/artimodel demo --out $(DEMO_OUT)

test: $(VENV)/.dev-installed
	MPLBACKEND=Agg $(BIN)/python -m pytest -q

lint: $(VENV)/.dev-installed
	$(BIN)/ruff check src tests benchmarks
	$(BIN)/ruff format --check src tests benchmarks

bench: $(VENV)/.dev-installed
	for b in benchmarks/bench_*.py; do MPLBACKEND=Agg $(BIN)/python $$b || exit 1; done

clean:
	rm -rf $(VENV) build dist src/*.egg-info .pytest_cache .ruff_cache
