# owks: every target installs what it needs into .venv first.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
# The tested dependency versions (pyproject.toml has the compatible ranges); refreshed by `make pins`.
PINS := constraints.txt

.PHONY: help install install-cholmod pins check test test-all demo bench bench-scale bench-query bench-robust shrec11 shrec15 tosca clean

# The first target: `make` alone prints what each target does (its `##` line).
help:
	@awk 'BEGIN {FS = ":.*## "} /^[a-z0-9-]+:.*## / {printf "  make %-16s %s\n", $$1, $$2}' $(MAKEFILE_LIST)

install: $(STAMP) ## build .venv with the pinned dependencies (every target runs it first)

$(STAMP): pyproject.toml $(PINS)
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet -c $(PINS) --upgrade pip
	$(BIN)/pip install --quiet -c $(PINS) -e '.[test,dask]'
	# The eigensolver's loops ahead of time (owks_cli/core/aot.py); without a C compiler numba's JIT serves.
	$(BIN)/python -m owks_cli.core.aot || true
	# Bytecode now: where PYTHONDONTWRITEBYTECODE is set, each start would compile again every stale or missing .pyc.
	$(BIN)/python -m compileall -q owks_cli
	touch $(STAMP)

# Resolve the newest versions pyproject.toml allows in a scratch venv and write them to constraints.txt;
# then run `make test` (the stamp depends on the pins, so the venv is reinstalled) and commit the file.
pins: ## resolve the newest allowed versions into constraints.txt
	rm -rf .pins-venv && $(PYTHON) -m venv .pins-venv
	.pins-venv/bin/pip install --quiet --upgrade pip
	.pins-venv/bin/pip install --quiet '.[test,dask]'
	{ sed -n '/^#/p' $(PINS); .pins-venv/bin/pip freeze --all --exclude-editable | grep -v '^owks\|^setuptools=='; } > $(PINS).new
	mv $(PINS).new $(PINS) && rm -rf .pins-venv

# Optional: CHOLMOD for the fast eigensolver (about 1.2x faster at 100k vertices); needs root for apt.
install-cholmod: install ## add CHOLMOD for the fast eigensolver (needs root for apt)
	apt-get update -qq && apt-get install -y -qq libsuitesparse-dev
	$(BIN)/pip install --quiet -c $(PINS) -e '.[cholmod]'

check: install ## ruff: pyflakes, pycodestyle and import order (part of make test)
	$(BIN)/ruff check .

# Two pytest workers, each taking whole files (a file's fixtures are made once).
test: check ## the lint and the quick suite: everything but the slow scenarios (about 2 minutes)
	$(BIN)/python -m pytest -q -n 2 --dist loadfile

test-all: check ## the lint and every test, the slow scenarios and real-data tests included (what CI runs)
	$(BIN)/python -m pytest -q -n 2 --dist loadfile -m "slow or not slow"

demo: install demo-data/demo.cla ## generate the demo collection (once) and run it (runs/demo)
	$(BIN)/owks run configs/demo.yaml

# Generated once: a second make demo is then a rerun on an unchanged collection (make clean removes it).
demo-data/demo.cla: | install
	$(BIN)/owks demo-data demo-data --poses 6 --resolution 48

bench: install ## micro-benchmarks, the eigensolver, whole processes (ratios) -> docs/benchmarks.md
	$(BIN)/python benchmarks/bench_all.py

# The whole pipeline on 40 SHREC'11 meshes (or generated ones), per stage, projected to 1200 meshes.
bench-scale: install ## the pipeline on 40 SHREC'11 meshes, projected to 1200
	$(BIN)/python benchmarks/bench_scale.py

# Query latency per step (5k, 10k, 50k vertices) and ranking against 1k-100k entries; WORKDIR=W for a real index.
bench-query: install ## query latency per step and ranking at 1k-100k (WORKDIR=W)
	$(BIN)/python benchmarks/bench_query.py $(if $(WORKDIR),--workdir $(WORKDIR))

# The benchmarks' configs find their data under $OWKS_DATA: unless it is set, the research data's places beside
# this checkout.
# Perturbed shapes (ten families, from noise and holes to missing parts and anisotropic remeshing; strengths 1-3) as
# queries against a clean collection, and for the demo also as collections of their own: WORKDIR=W for yours (queries
# only: a collection run per family and strength takes hours at SHREC'11's size), else the demo's, made in runs/robust.
bench-robust: install ## FT of perturbed shapes per family and strength -> runs/robust/robustness.md (WORKDIR=W)
	$(BIN)/python benchmarks/bench_robust.py $(if $(WORKDIR),--workdir $(WORKDIR),--collections)

tosca: export OWKS_DATA ?= $(abspath ../shared/data)
tosca: install ## owks run configs/tosca.yaml
	$(BIN)/owks run configs/tosca.yaml

# SHREC'11 as assembled by ../shared/tools/get_shrec11.sh into ../data/SHREC11 (README: "SHREC'11").
shrec11: export OWKS_DATA ?= $(abspath ../data)
shrec11: install ## owks run configs/shrec11.yaml
	$(BIN)/owks run configs/shrec11.yaml

shrec15: export OWKS_DATA ?= $(abspath ../data)
shrec15: install ## owks run configs/shrec15.yaml
	$(BIN)/owks run configs/shrec15.yaml

clean: ## remove runs/, demo-data/ and the test caches
	rm -rf runs demo-data .pytest_cache
