# Set-up and the two main jobs. Each target creates .venv and installs what it needs itself.
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
OUT    ?= runs/paper

.PHONY: reproduce experiments readme tuned test test-slow test-all test-other-cpu test-latest test-example lint lock js versions clean mutate

# Every run-time and test dependency (and pip and setuptools) at the locked version with its hash,
# then the project itself on top (editable, no dependency resolution of its own). `make lock`
# refreshes the lock; `make test-latest` tests against the newest releases pyproject.toml allows.
$(BIN)/testbench: pyproject.toml requirements.lock
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --require-hashes -r requirements.lock
	$(BIN)/python -m pip install --quiet --no-deps --no-build-isolation -e .
	@touch $@

## Refresh requirements.lock (uv pip compile: one version per package for Python >= 3.11 on every
## platform, with the hashes of every released file). uv runs from its own throw-away venv.
UV_VERSION ?= 0.13.8
lock:
	$(PYTHON) -m venv .venv-uv
	.venv-uv/bin/python -m pip install --quiet uv==$(UV_VERSION)
	.venv-uv/bin/uv pip compile pyproject.toml requirements.in --extra dev --extra live --extra peers \
	  --extra ros --extra sweep --universal --fork-strategy fewest --python-version 3.11 \
	  --generate-hashes --quiet -o requirements.lock
	rm -rf .venv-uv

## The quick tier against the newest releases pyproject.toml's ranges allow (not the lock), in .venv-latest.
test-latest: js
	$(PYTHON) -m venv .venv-latest
	.venv-latest/bin/python -m pip install --quiet --upgrade pip
	.venv-latest/bin/python -m pip install --quiet --upgrade --upgrade-strategy eager -e '.[dev]'
	.venv-latest/bin/python -m pip list --format=freeze
	.venv-latest/bin/python -m pytest -q -m "not slow"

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

## The README's generated findings (testbench/evaluation/findings.py) from fresh runs of both jobs.
readme: reproduce experiments
	$(BIN)/python -m testbench.evaluation.findings --paper $(OUT)/metrics.json \
		--motion runs/motion_classes/metrics.json --readme README.md --readings docs/readings.md \
		--tuned docs/tuned/leaderboard.json

## The tuned leaderboard (issue 27): CF and ACF tuned per IMU preset on the motion-class set, peers
## beside at their published settings, into docs/tuned/ (about 5 minutes on 2 cores).
tuned: $(BIN)/testbench
	MPLBACKEND=Agg $(BIN)/python -m testbench.application.tuned_board --out docs/tuned

## The test suite (quick tier; a few minutes on 2 cores).
test: $(BIN)/testbench js
	$(BIN)/python -m pytest -q -m "not slow"
	# the CSV readers' refusals again with the streamed pass 1 first: the same message or the same report
	PYTHONPATH=tests $(BIN)/python -m pytest -q -p csv_stream_check tests/test_ingest_csv.py tests/test_hostile_values.py tests/test_ingest.py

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

## The example project of a filter author (examples/my_filter): installed into .venv (editable,
## without dependencies: the testbench is already there) and tested with its own pytest run.
test-example: $(BIN)/testbench
	$(BIN)/python -m pip install --quiet --no-deps --no-build-isolation -e examples/my_filter
	cd examples/my_filter && $(abspath $(BIN))/python -m pytest -q -p no:cacheprovider

## The standing mutation check (issue 28, mutation/modules.toml): cosmic-ray mutates each configured
## module and runs the tests that should kill its mutants with .venv's Python; prints the survivors
## and a score per module (runs/mutation/report.md). MUTATE_ARGS="--module ekf" runs one module.
## cosmic-ray lives in its own .venv-mutate, so .venv stays exactly what requirements.lock says.
COSMIC_RAY ?= cosmic-ray==8.7.0
.venv-mutate/bin/cosmic-ray:
	$(PYTHON) -m venv .venv-mutate
	.venv-mutate/bin/python -m pip install --quiet '$(COSMIC_RAY)'
	@touch $@

mutate: $(BIN)/testbench .venv-mutate/bin/cosmic-ray
	.venv-mutate/bin/python mutation/run.py --python $(BIN)/python $(MUTATE_ARGS)

lint: $(BIN)/testbench
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

## The resolved versions of everything in .venv (CI prints them).
versions: $(BIN)/testbench
	$(BIN)/python -m pip list --format=freeze

clean:
	rm -rf $(VENV) .venv-latest .venv-mutate tests/js/node_modules runs
