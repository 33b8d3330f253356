# petlab pipeline. Only python3 and make are assumed; everything else comes from environment.lock.
# `make figures` and `make test` each build the environment first, so either one alone works on a fresh clone.

PYTHON      ?= python3
VENV        := .venv
BIN         := $(VENV)/bin
PY          := $(BIN)/python
KERNEL      := petlab
STAMP       := $(VENV)/.petlab-env-stamp
UV_VERSION  := 0.13.8
TOOLS       := .venv-tools
NOTEBOOKS   := $(sort $(wildcard notebooks/[0-9][0-9]_*.ipynb))
LIB         := $(wildcard petlab/*.py)
# Headless, reproducible runs: no display, no user config, fixed hash seed.
export MPLBACKEND := agg
export PYTHONHASHSEED := 0
export PYDEVD_DISABLE_FILE_VALIDATION := 1
export JUPYTER_PLATFORM_DIRS := 1

.PHONY: help env figures test lab lock lock-check bench clean distclean

help: ## list the targets
	@grep -E '^[a-z-]+:.*## ' $(MAKEFILE_LIST) | sed 's/:.*## /\t/' | expand -t 14

env: $(STAMP) ## build .venv from environment.lock (skipped while the venv is newer than the lock)

$(STAMP): environment.lock pyproject.toml jupyter/overrides.json
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --require-hashes --no-deps -r environment.lock
	$(PY) -m pip install --quiet --no-deps --no-build-isolation -e .
	$(PY) -m ipykernel install --sys-prefix --name $(KERNEL) --display-name "Python (petlab)"
	install -D -m 644 jupyter/overrides.json $(VENV)/share/jupyter/lab/settings/overrides.json  # JupyterLab: no news pop-up
	touch $(STAMP)

figures: $(STAMP) ## run every notebook headless with papermill; writes figures/ and data/reproduction/
	$(PY) -m petlab.pipeline figures --kernel $(KERNEL)

test: $(STAMP) ## unit tests, then nbval over the committed notebooks
	$(PY) -m pytest -q tests
ifneq ($(NOTEBOOKS),)
	$(PY) -m pytest -q -p no:cacheprovider --nbval-lax --nbval-sanitize-with notebooks/sanitize.cfg \
	    --nbval-kernel-name $(KERNEL) $(NOTEBOOKS)
endif

lab: $(STAMP) ## open JupyterLab on the notebooks with the project's kernel (settings: jupyter/overrides.json)
	$(BIN)/jupyter lab --ServerApp.root_dir=notebooks $(if $(filter 0,$(shell id -u)),--allow-root)

bench: $(STAMP) ## benchmark the simulation core; writes data/bench/bench.json
	$(PY) benchmarks/bench.py

lock: ## re-compile environment.lock from pyproject.toml (needs the package registry)
	$(PYTHON) -m venv $(TOOLS)
	$(TOOLS)/bin/pip install --quiet uv==$(UV_VERSION)
	$(TOOLS)/bin/uv pip compile pyproject.toml --all-extras --generate-hashes \
	    --python-version 3.11 --python-platform x86_64-manylinux_2_28 -o environment.lock

clean: ## remove caches and executed scratch output (never source data)
	rm -rf .pytest_cache .hypothesis build *.egg-info
	find . -name __pycache__ -prune -exec rm -rf {} +

distclean: clean ## also remove the virtual environments
	rm -rf $(VENV) $(TOOLS)

# -- the certificate atlas (issue 15): where eq:eta / eq:etadel admit a finite η --------------------
# A file rule: `make figures` redraws notebook 12 from the committed table; the table is recomputed
# only when the code it comes from changes (the environment is an order-only prerequisite).
ATLAS_CSV    := data/atlas/atlas.csv
ATLAS_INPUTS := petlab/atlas.py petlab/bounds.py petlab/design.py petlab/graph.py petlab/parallel.py
.PHONY: atlas
atlas: $(ATLAS_CSV) ## the certificate atlas of eq:eta / eq:etadel over systems and graphs (issue 15)

$(ATLAS_CSV): $(ATLAS_INPUTS) | $(STAMP)
	$(PY) -m petlab.atlas

# -- rule comparison (issue 16): every rule's Pareto front, data/comparison/ (a few minutes; resumable) --------------
COMPARE_INPUTS := petlab/compare.py petlab/literature.py petlab/strategies.py petlab/simulate.py petlab/kernel.py petlab/_jit.py \
                  petlab/links.py petlab/delays.py petlab/results.py petlab/consensus.py data/paper_example.toml
.PHONY: compare
compare: data/comparison/levels.csv ## sweep every triggering rule's knobs on four systems; writes data/comparison/

data/comparison/levels.csv: $(COMPARE_INPUTS) | $(STAMP)
	$(PY) -m petlab.compare --workers 1

# -- documentation site (docs/) ------------------------------------------------------------------
# A fresh Sphinx environment every time (-E), so every warning of every page is seen; -W -n makes
# warnings and unresolved references to petlab objects errors. Notebooks render from stored outputs.
DOCS_OUT := build/docs
.PHONY: docs
docs: $(STAMP) ## build the documentation site into build/docs (warnings are errors) and check its internal links
	$(PY) -m sphinx -b html -E -W --keep-going -n -q -c docs . $(DOCS_OUT)
	$(PY) docs/check_links.py $(DOCS_OUT)
