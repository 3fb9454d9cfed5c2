# Two entry points, both creating a local virtual environment first:
#   make reproduce   - set up and run the main job into ./results
#   make test        - set up and run the whole test suite (lint included)
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: setup reproduce test lint clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --upgrade pip
	$(BIN)/python -m pip install -e ".[test]"
	touch $(STAMP)

setup: $(STAMP)

reproduce: $(STAMP)
	$(BIN)/slopebal reproduce --out results

lint: $(STAMP)
	$(BIN)/ruff check slopebal_drake tests benchmarks tools notebooks

test: $(STAMP)
	$(BIN)/ruff check slopebal_drake tests benchmarks tools notebooks
	$(BIN)/python -m pytest

clean:
	rm -rf $(VENV) build *.egg-info results
