# Everything a user needs, from a fresh clone: `make run` and `make test`.
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed-stamp
SCENARIO ?= S3
ARGS ?=

.PHONY: run sim test test-all lint bench clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[dev]'
	touch $(STAMP)

venv: $(STAMP)

## run: run one scenario (default S3) and print its indices
run: $(STAMP)
	$(BIN)/teleop sim $(SCENARIO) $(ARGS)

sim: run

## test: the fast suite (what CI runs)
test: $(STAMP)
	$(BIN)/pytest -q -m "not slow"

## test-all: everything, slow tests included
test-all: $(STAMP)
	$(BIN)/pytest -q

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/mypy common master slave netem analysis teleop bench

## bench: every benchmark, as ratios against baselines measured in the same run
bench: $(STAMP)
	$(BIN)/python -m bench

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache
