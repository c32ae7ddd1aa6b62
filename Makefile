# Set-up and the two main jobs. Each target creates .venv and installs what it needs itself.
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
OUT    ?= runs/paper

.PHONY: reproduce experiments test test-slow test-all lint js clean mutate

$(BIN)/testbench: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	@touch $@

# Independent MCAP reader (@mcap/core, the one Foxglove uses) and the official Foxglove schemas.
tests/js/node_modules/.package-lock.json: tests/js/package-lock.json
	npm ci --prefix tests/js --no-audit --no-fund --loglevel=error

js: tests/js/node_modules/.package-lock.json

## The main job: the paper reproduction into $(OUT)/ (MCAP per experiment, report.md, metrics.json, figures/).
## compileall: the project's bytecode cached in its __pycache__ folders (ignored by git) even where
## PYTHONDONTWRITEBYTECODE is set, so the run and its worker do not recompile every module (~0.4 s each).
reproduce: $(BIN)/testbench
	$(BIN)/python -m compileall -q testbench filters > /dev/null
	MPLBACKEND=Agg $(BIN)/testbench run experiments/paper.toml --out $(OUT) --force

## The motion-class experiments (issue 11) into runs/motion_classes/ (experiments/README.md).
experiments: $(BIN)/testbench
	MPLBACKEND=Agg $(BIN)/testbench run experiments/motion_classes.toml --out runs/motion_classes --force

## The test suite (quick tier; a few minutes on 2 cores).
test: $(BIN)/testbench js
	$(BIN)/python -m pytest -q -m "not slow"

## The long tier (CI runs it too).
test-slow: $(BIN)/testbench js
	$(BIN)/python -m pytest -q -m slow; rc=$$?; [ $$rc -eq 0 ] || [ $$rc -eq 5 ]

test-all: test test-slow

## The standing mutation check (issue 28, mutation/modules.toml): cosmic-ray, installed into .venv
## here, mutates each configured module and runs the tests that should kill its mutants; prints the
## survivors and a score per module (runs/mutation/report.md). MUTATE_ARGS="--module ekf" runs one.
COSMIC_RAY ?= cosmic-ray==8.7.0
$(BIN)/cosmic-ray: $(BIN)/testbench
	$(BIN)/python -m pip install --quiet '$(COSMIC_RAY)'
	@touch $@

mutate: $(BIN)/cosmic-ray
	$(BIN)/python mutation/run.py $(MUTATE_ARGS)

lint: $(BIN)/testbench
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

clean:
	rm -rf $(VENV) tests/js/node_modules runs
