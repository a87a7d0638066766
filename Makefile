# Everything a user needs, from a fresh clone: `make run` and `make test`.
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed-stamp
KERNEL := $(VENV)/.kernels-stamp
SCENARIO ?= S3
ARGS ?=

.PHONY: run sim test test-all lint bench paper clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[dev]'
	@# an editable install leaves the checkout's modules uncompiled; where PYTHONDONTWRITEBYTECODE
	@# is set, every command would compile them again (~50 ms of each start-up)
	$(BIN)/python -m compileall -q common master slave netem testbed analysis teleop >/dev/null
	touch $(STAMP)

# The numba kernels built ahead of time (common/aot.py says why), again whenever a kernel's source
# changes; without a C compiler it says so and the JIT runs.
$(KERNEL): $(STAMP) netem/models/dcf_core.py common/rt/kernels.py slave/plant.py slave/core.py slave/serve.py \
		master/core.py master/serve.py master/strokes.py common/aot.py testbed/build_kernels.py testbed/twin_loop.py \
		$(wildcard common/schemes/*.py)
	@# numba's JIT cache checks only a function's own file: a kernel that calls an edited scheme
	@# (common/schemes/) would keep running its old code under TELEOP_KERNELS=jit
	find common master slave netem -name '*.nb[ic]' -delete
	$(BIN)/python -m testbed.build_kernels
	touch $(KERNEL)

venv: $(KERNEL)

## run: the real-time testbed (three UDP processes) on one scenario, default S3
run: $(KERNEL)
	$(BIN)/teleop run $(SCENARIO) $(ARGS)

## sim: the same scenario in virtual time (faster than real time)
sim: $(KERNEL)
	$(BIN)/teleop sim $(SCENARIO) $(ARGS)

## test: the fast suite (what CI runs)
test: $(KERNEL)
	$(BIN)/pytest -q -m "not slow"

## test-all: everything, slow tests included
test-all: $(KERNEL)
	$(BIN)/pytest -q

lint: $(KERNEL)
	$(BIN)/ruff check .
	$(BIN)/mypy common master slave netem testbed analysis teleop bench tools

## bench: every benchmark, as ratios against baselines measured in the same run (~15 min: the
## soak runs 10 min; `make bench SOAK_S=60` for a shorter one)
bench: $(KERNEL)
	$(BIN)/pip install --quiet -e '.[dev,bench]'
	$(BIN)/python -m bench

## validate-ns2: cross-validate the dcf model against NS2 2.35 (installs the Debian ns2 package if
## `ns` is missing) and write the comparison table into docs/ns2-validation.md
.PHONY: validate-ns2
validate-ns2: $(KERNEL)
	@command -v ns >/dev/null 2>&1 || (apt-get update && apt-get install -y ns2)
	$(BIN)/teleop ns2 validate --doc docs/ns2-validation.md
	$(BIN)/teleop ns2 validate --contention --doc docs/ns2-validation.md

## paper: the report that puts every number the paper quotes next to the tool's (docs/paper-report.md;
## --force: docs/ holds the rest of the documentation, and the report is meant to be replaced)
paper: $(KERNEL)
	$(BIN)/teleop paper --out docs --force

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache
