# The developer's interface. A newcomer needs two targets: `make demo` and `make test`.
VENV    ?= .venv
PY      := $(VENV)/bin/python
STAMP   := $(VENV)/.deps-installed
CASE    ?= cases/dam_break_2d.toml
OUT     ?= runs/demo
PYDEPS  := maturin numpy h5py pytest ruff mypy matplotlib hypothesis vtk

.PHONY: demo dev check test test-slow lint fmt bench docs clean

$(PY):
	python3 -m venv $(VENV)

$(STAMP): $(PY) pyproject.toml
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q $(PYDEPS)
	touch $@

## dev: build the extension (release) into the virtual environment
dev: $(STAMP)
	$(VENV)/bin/maturin develop --release -q

## demo: build what is needed and run the default case (2D dam break)
demo: dev
	$(PY) -m rsmps run $(CASE) --out $(OUT) --overwrite
	@echo "results: $(OUT)/results.h5 (probe histories under /probes)"

## check: the edit-test loop: lints, the core's unit tests, the Python tests under a second each
check: dev lint
	cargo test --release -p rsmps -p rsmps-py --lib -q
	$(PY) -m pytest -q -m "not slow and not heavy"

## test: everything CI runs: lints, Rust tests, Python tests
test: dev lint
	cargo test --release -p rsmps -p rsmps-py -q
	$(PY) -m pytest -q

## test-slow: the long validation runs
test-slow: dev
	$(PY) -m pytest -q -m slow

lint: dev
	cargo fmt --all -- --check
	cargo clippy --release --all-targets -q -- -D warnings
	$(VENV)/bin/ruff check python tests
	$(VENV)/bin/ruff format --check python tests
	$(PY) -m mypy.stubtest rsmps._rsmps

fmt: $(STAMP)
	cargo fmt --all
	$(VENV)/bin/ruff format python tests
	$(VENV)/bin/ruff check --fix python tests

## docs: write the generated files (core tables, docs/case-file.md, core-api parameters; a test checks them)
docs: $(STAMP)
	PYTHONPATH=python $(PY) -m rsmps.casedoc

## bench: the benchmarks B1 and B2 (docs/method.md, "Benchmarks"), printing their figures
bench: dev
	$(PY) -m rsmps.bench B1 B2

clean:
	rm -rf target $(VENV) runs
