# owks: every target installs what it needs into .venv first.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: install install-cholmod test test-all demo bench shrec15 tosca clean

install: $(STAMP)

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[test,dask]'
	touch $(STAMP)

# Optional: CHOLMOD for the fast eigensolver (about 1.2x faster at 100k vertices); needs root for apt.
install-cholmod: install
	apt-get update -qq && apt-get install -y -qq libsuitesparse-dev
	$(BIN)/pip install --quiet -e '.[cholmod]'

test: install
	$(BIN)/python -m pytest -q

test-all: install
	$(BIN)/python -m pytest -q -m "slow or not slow"

demo: install
	$(BIN)/owks demo-data demo-data --poses 6
	$(BIN)/owks run configs/demo.yaml

bench: install
	$(BIN)/python benchmarks/bench.py
	$(BIN)/python benchmarks/bench_eigen.py

tosca: install
	$(BIN)/owks run configs/tosca.yaml

shrec15: install
	$(BIN)/owks run configs/shrec15.yaml

clean:
	rm -rf runs demo-data .pytest_cache
