# Two commands set everything up on a fresh clone:
#   make bench   -> the benchmark table (results/benchmark.md) and the README's results table from it
#   make test    -> the test suite
# make bench and make paper are the documented reproductions: they write into results/ on purpose
# (the CLIs alone default to the git-ignored runs/).
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
export NUMBA_NUM_THREADS ?= 1
export OMP_NUM_THREADS ?= 1
export MKL_NUM_THREADS ?= 1

.PHONY: bench test test-all test-e2e paper install lint clean

$(STAMP): pyproject.toml constraints.txt
	$(PY) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -c constraints.txt -e ".[all]"
	touch $(STAMP)

install: $(STAMP)

bench: $(STAMP)
	$(BIN)/mecanum-bench --out results
	$(BIN)/python -m baselines.benchmark.readme --csv results/benchmark.csv --readme README.md --write

paper: $(STAMP)
	$(BIN)/mecanum-paper --out results/paper

test: $(STAMP)
	$(BIN)/python -m pytest -q -m "not slow"

test-all: $(STAMP)
	$(BIN)/python -m pytest -q

# the end-to-end runs alone (reduced lengths; make test includes them)
test-e2e: $(STAMP)
	$(BIN)/python -m pytest -q -m e2e

lint: $(STAMP)
	$(BIN)/ruff check .

clean:
	rm -rf $(VENV) .pytest_cache build *.egg-info
