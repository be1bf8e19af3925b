# The two quickstart commands: `make run` and `make test`. Both build .venv with Python >= 3.12.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin

.PHONY: venv install install-test run test bench clean

$(BIN)/python:
	@$(PY) -c 'import sys; sys.exit(0 if sys.version_info >= (3, 12) else 1)' || { \
	  echo "jaxdt needs Python >= 3.12 (found $$($(PY) --version 2>&1)); jaxlib 0.10.2 for 3.11 deadlocks on 2-core machines."; \
	  echo "Use pyenv (the repo's .python-version pins 3.12) or set PY=/path/to/python3.12."; exit 1; }
	$(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip

install: $(BIN)/python
	$(BIN)/pip install -q -e .

install-test: $(BIN)/python
	$(BIN)/pip install -q -e ".[test]"

run: install
	$(BIN)/jaxdt train

# Every test has a per-test timeout (pyproject); the whole suite is bounded too so a hang fails fast.
test: install-test
	timeout 40m $(BIN)/python -m pytest -q --timeout=600 tests

bench: install
	$(BIN)/python benchmarks/env_throughput.py

clean:
	rm -rf $(VENV) .pytest_cache .hypothesis
