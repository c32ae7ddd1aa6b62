# Set-up and the two main jobs. Each target creates .venv and installs what it needs itself.
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
OUT    ?= runs/paper

.PHONY: reproduce experiments test test-slow test-all test-other-cpu lint js clean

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

## The numeric tests again on another code path for the compiled and vectorised kernels (tests/README.md):
## numba compiled for a generic x86-64 (its cache is keyed by CPU, so it recompiles) and NumPy's
## dispatched SIMD groups disabled (baseline X86_V2 loops only). OpenBLAS is left as the machine sets it.
OTHER_CPU := NUMBA_CPU_NAME=generic NPY_DISABLE_CPU_FEATURES="X86_V3 X86_V4 AVX512_ICL AVX512_SPR"
test-other-cpu: $(BIN)/testbench js
	$(OTHER_CPU) $(BIN)/python -c "import numpy, numba; from numpy._core._multiarray_umath import \
	__cpu_features__ as f; on = [k for k in ('X86_V3', 'X86_V4', 'AVX512_ICL', 'AVX512_SPR') if f.get(k)]; \
	assert not on, on; assert numba.config.CPU_NAME == 'generic'; print('other CPU: numba', \
	numba.config.CPU_NAME, '| numpy SIMD beyond X86_V2 off')"
	$(OTHER_CPU) $(BIN)/python -m pytest -q -m "numeric and not slow"

lint: $(BIN)/testbench
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

clean:
	rm -rf $(VENV) tests/js/node_modules runs
