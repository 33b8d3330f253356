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
LOCK        := environment.lock
PAPER       := petlab/data/paper_example.toml
NOTEBOOKS   := $(sort $(wildcard notebooks/[0-9][0-9]_*.ipynb))
RUNS        := build/notebooks
# Independent notebooks run side by side on the machine's cores (the rules order the ones that share a
# file); `make -j1 figures` runs one at a time.
JOBS        ?= $(shell nproc 2>/dev/null || echo 2)
MAKEFLAGS   += --jobs=$(JOBS)
# Headless, reproducible runs: no display, no user config, fixed hash seed.
export MPLBACKEND := agg
export PYTHONHASHSEED := 0
export PYDEVD_DISABLE_FILE_VALIDATION := 1
export JUPYTER_PLATFORM_DIRS := 1

.DEFAULT_GOAL := help

.PHONY: help
help: ## list the targets
	@grep -hE '^[a-z][a-z-]*:.*## ' $(MAKEFILE_LIST) | sed 's/:.*## /\t/' | expand -t 14
	@printf '%s\t%s\n' NN_name 'run one notebook if it is stale, and what it waits for (e.g. make 05_paper_example)' \
	    | expand -t 14

.PHONY: env
env: $(STAMP) ## build .venv from environment.lock (skipped while the venv is newer than the lock)

$(STAMP): environment.lock pyproject.toml jupyter/overrides.json
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --require-hashes --no-deps -r environment.lock
	$(PY) -m pip install --quiet --no-deps --no-build-isolation -e .
	$(PY) -m ipykernel install --sys-prefix --name $(KERNEL) --display-name "Python (petlab)"
	install -D -m 644 jupyter/overrides.json $(VENV)/share/jupyter/lab/settings/overrides.json  # JupyterLab: no news pop-up
	$(PY) -m petlab._warm  # numba's on-disk cache (petlab/__pycache__): the first simulate of a session does not compile
	touch $(STAMP)

# ---- figures: one rule per notebook -----------------------------------------------------------------------
# A rule makes the notebook's stamp $(RUNS)/NAME.done and the files it writes, from the notebook, the data
# it reads and the lock; `petlab.products.pipeline run` adds the petlab modules it uses to $(RUNS)/NAME.d (included
# below), so touching a module re-runs only the notebooks that use it.  The venv is order-only (|): a
# reinstall re-runs nothing, a changed lock re-runs everything.
#
# An executed notebook is written back in place (it is committed, and nbval's reference), so it is an
# output as well as an input.  It is not a make target: a target that is its own prerequisite is a loop
# make would drop.  The stamp stands for it instead: the notebook is written only if a byte changed, and
# then the stamp and the outputs are touched, so no target is older than the notebook and the next
# `make figures` runs nothing.  An edit of the notebook makes it newer than its stamp: it runs again.
run = @$(PY) -m petlab.products.pipeline run $< --kernel $(KERNEL) --inputs $(filter-out $< petlab/%.py,$^) --outputs $(1)
stamp = $(addprefix $(RUNS)/,$(addsuffix .done,$(1)))

# A notebook without a rule of its own writes no file (its outputs are the notebook itself).
$(RUNS)/%.done: notebooks/%.ipynb $(PAPER) $(LOCK) | $(STAMP)
	$(call run,)

OUT_05 := $(foreach f,fig5_states fig6_broadcasts fig7_broadcasts_zoom,figures/$(f).pdf figures/$(f).png)
$(call stamp,05_paper_example) $(OUT_05) &: notebooks/05_paper_example.ipynb $(PAPER) $(LOCK) \
        | $(STAMP) $(call stamp,10_sweeps)
	$(call run,$(OUT_05) figures/meta.json)

OUT_06 := $(foreach f,fig1_sampling_events fig2_discretisation_errors fig3_delayed_models \
            fig4_per_neighbour_delays,figures/$(f).pdf figures/$(f).png)
$(call stamp,06_explanatory_figures) $(OUT_06) &: notebooks/06_explanatory_figures.ipynb $(PAPER) $(LOCK) \
        | $(STAMP) $(call stamp,05_paper_example)
	$(call run,$(OUT_06) figures/meta.json)

OUT_07 := data/reproduction/claims.csv data/reproduction/meta.json figures/reproduction.md
$(call stamp,07_reproduction_report) $(OUT_07) &: notebooks/07_reproduction_report.ipynb $(PAPER) $(LOCK) \
        data/atlas/atlas.csv data/comparison/levels.csv data/certificates/certificates.csv | $(STAMP)
	$(call run,$(OUT_07))

OUT_10 := $(foreach a,d eta h,data/sweeps/$(a)/meta.json data/sweeps/$(a)/sweep.csv figures/sweep_$(a).pdf \
            figures/sweep_$(a).png)
$(call stamp,10_sweeps) $(OUT_10) &: notebooks/10_sweeps.ipynb $(PAPER) $(LOCK) | $(STAMP)
	$(call run,$(OUT_10) figures/meta.json)

# figures/meta.json is written by 10, 05 and 06 (each merges in its own figures), so it cannot be the
# target of one of them; their order-only prerequisites above (10, then 05, then 06) keep them from writing
# it at the same time under -j, and `figures` starts with 10, the longest, so that -j2 runs the others beside
# it.  If meta.json is missing while they are up to date, run all three again.
META_WRITERS := $(call stamp,10_sweeps 05_paper_example 06_explanatory_figures)
figures/meta.json: | $(META_WRITERS)
	@test -f $@ || { rm -f $(META_WRITERS) && $(MAKE) --no-print-directory $(META_WRITERS); }

# 12 and 13 draw from committed tables (make atlas, make compare), which are their inputs.
OUT_12 := $(foreach f,atlas_slopes atlas_design_and_rates,figures/$(f).pdf figures/$(f).png)
$(call stamp,12_certificate_atlas) $(OUT_12) &: notebooks/12_certificate_atlas.ipynb data/atlas/atlas.csv $(PAPER) \
        $(LOCK) | $(STAMP)
	$(call run,$(OUT_12))

OUT_13 := figures/rule_comparison_fronts.pdf figures/rule_comparison_fronts.png
$(call stamp,13_rule_comparison) $(OUT_13) &: notebooks/13_rule_comparison.ipynb data/comparison/levels.csv \
        data/comparison/fronts.csv data/comparison/points.csv $(PAPER) $(LOCK) | $(STAMP)
	$(call run,$(OUT_13))

OUTPUTS := $(OUT_05) $(OUT_06) $(OUT_07) $(OUT_10) $(OUT_12) $(OUT_13) figures/meta.json
-include $(wildcard $(RUNS)/*.d)

.PHONY: figures
figures: $(META_WRITERS) $(patsubst notebooks/%.ipynb,$(RUNS)/%.done,$(NOTEBOOKS)) $(OUTPUTS) ## run the notebooks whose inputs changed (headless, papermill); writes figures/ and data/

.PHONY: $(patsubst notebooks/%.ipynb,%,$(NOTEBOOKS))
$(patsubst notebooks/%.ipynb,%,$(NOTEBOOKS)): %: $(RUNS)/%.done

.PHONY: outputs
outputs: ## print the files the notebooks write, one a line
	@printf '%s\n' $(sort $(OUTPUTS))

# ---- tests --------------------------------------------------------------------------------------------------
# One pytest session: the unit tests, then nbval over the committed notebooks (PETLAB_SAVE=0: they write no
# file); its last test checks that `git status` is what it was when the session started.
NBVAL := --nbval-lax --nbval-sanitize-with notebooks/sanitize.cfg --nbval-kernel-name $(KERNEL)

.PHONY: test
DOCTESTS := petlab/graph.py petlab/system.py petlab/consensus.py petlab/design.py petlab/config.py \
            petlab/strategies.py petlab/results.py petlab/simulate.py petlab/bounds.py petlab/sweep.py \
            $(sort $(wildcard petlab/certificates/*.py))

test: $(STAMP) ## ruff (pyflakes and imports), every test (markers slow, browser, notebooks, docs included) and the docstrings' examples; changes no file
	$(BIN)/ruff check --no-cache .
	PETLAB_SAVE=0 $(PY) -m pytest -q -p no:cacheprovider --doctest-modules $(DOCTESTS)
	PETLAB_SAVE=0 $(PY) -m pytest -q $(NBVAL) tests $(NOTEBOOKS)

.PHONY: test-fast
test-fast: $(STAMP) ## the tests not marked slow, browser, notebooks or docs
	PETLAB_SAVE=0 $(PY) -m pytest -q -m "not slow and not browser and not notebooks and not docs" tests

.PHONY: lab
lab: $(STAMP) ## open JupyterLab on the notebooks with the project's kernel (settings: jupyter/overrides.json)
	$(BIN)/jupyter lab --ServerApp.root_dir=notebooks $(if $(filter 0,$(shell id -u)),--allow-root)

.PHONY: bench
bench: $(STAMP) ## benchmark the simulation core; writes data/bench/bench.json
	$(PY) benchmarks/bench.py

.PHONY: lock
lock: ## re-compile environment.lock from pyproject.toml (needs the package registry)
	$(PYTHON) -m venv $(TOOLS)
	$(TOOLS)/bin/pip install --quiet uv==$(UV_VERSION)
	$(TOOLS)/bin/uv pip compile pyproject.toml --all-extras --generate-hashes \
	    --python-version 3.11 --python-platform x86_64-manylinux_2_28 -o environment.lock

.PHONY: clean
clean: ## remove what make figures writes (figures, tables, notebook outputs), build/ and caches; never source data
	@rm -f $(OUTPUTS) && echo "removed the $(words $(OUTPUTS)) files of make outputs"
	rm -rf data/sweeps/*/runs
	test ! -x $(PY) || $(PY) -m petlab.products.pipeline strip $(NOTEBOOKS)
	rm -rf build .pytest_cache .hypothesis *.egg-info
	find . \( -path ./$(VENV) -o -path ./$(TOOLS) \) -prune -o -name __pycache__ -prune -exec rm -rf {} +

.PHONY: distclean
distclean: clean ## also remove the virtual environments
	rm -rf $(VENV) $(TOOLS)

# -- the certificate atlas (issue 15): where eq:eta / eq:etadel admit a finite η --------------------
# A file rule: `make figures` redraws notebook 12 from the committed table; the table is recomputed
# only when the code it comes from changes (the environment is an order-only prerequisite).
ATLAS_CSV    := data/atlas/atlas.csv
ATLAS_INPUTS := petlab/products/atlas.py petlab/bounds.py petlab/design.py petlab/graph.py petlab/parallel.py
.PHONY: atlas
atlas: $(ATLAS_CSV) ## the certificate atlas of eq:eta / eq:etadel over systems and graphs (issue 15)

# Computed tables are committed with the SHA-256 of their inputs (inputs.sha256): a file time newer than the
# table (a fresh clone, a touch) with the same contents only touches the table; changed contents recompute it.
cached = @if sha256sum $(2) | cmp -s - $(1); then touch $@; echo "$@: inputs unchanged ($(1))"; \
	else $(3) && sha256sum $(2) > $(1); fi

$(ATLAS_CSV): $(ATLAS_INPUTS) | $(STAMP)
	$(call cached,data/atlas/inputs.sha256,$(ATLAS_INPUTS),$(PY) -m petlab.products.atlas --progress)

# -- rule comparison (issue 16): every rule's Pareto front, data/comparison/ (a few minutes; resumable) --------------
COMPARE_INPUTS := petlab/products/compare.py petlab/literature.py petlab/strategies.py petlab/simulate.py petlab/kernel.py petlab/_jit.py \
                  petlab/_kernel_codes.py \
                  petlab/links.py petlab/delays.py petlab/results.py petlab/consensus.py data/paper_example.toml
.PHONY: compare
compare: data/comparison/levels.csv ## sweep every triggering rule's knobs on four systems; writes data/comparison/

data/comparison/levels.csv: $(COMPARE_INPUTS) | $(STAMP)
	$(call cached,data/comparison/inputs.sha256,$(COMPARE_INPUTS),$(PY) -m petlab.products.compare --workers 1 --progress)

# -- documentation site (docs/) ------------------------------------------------------------------
# A fresh Sphinx environment every time (-E), so every warning of every page is seen; -W -n makes
# warnings and unresolved references to petlab objects errors. Notebooks render from stored outputs.
DOCS_OUT := build/docs
.PHONY: docs
docs: $(STAMP) ## build the documentation site into build/docs (warnings are errors) and check its internal links
	$(PY) -m sphinx -b html -E -W --keep-going -n -q -c docs . $(DOCS_OUT)
	$(PY) docs/check_links.py $(DOCS_OUT)

# -- the explorer as an app (issue 21): app/explorer.ipynb served by Voila, no code shown ------------------------
APP_PORT ?= 8866
.PHONY: app
app: $(STAMP) ## serve the interactive explorer as a web app (Voila) on http://127.0.0.1:$(APP_PORT)/
	$(BIN)/voila app/explorer.ipynb --port=$(APP_PORT) --no-browser --Voila.ip=127.0.0.1

# -- mutation score (issues 20, 30): tests/mutate.py mutates the modules that decide results in memory and runs, for
# each mutant, the fast tests that ran its line.  `make mutation` runs every module that decides a result (tests/mutate.py
# SCOPE, every module of petlab/certificates/ added since, the kernel), 1 mutant in 2; `make mutation
# MUTATION_MODULES="certificates.verify kernel"` runs those only (a new module of petlab/certificates/ by its name),
# MUTATION_ARGS="--sample 2 --resume" continues an interrupted run, "--sample 2 --retest" runs the survivors again.
# Not part of `make test`: CPU-heavy, niced, each child's address space capped (4 GiB, two at a time).
MUTATION_MODULES ?=
MUTATION_ARGS ?= --sample 2
.PHONY: mutation
mutation: $(STAMP) ## mutation score of every module that decides a result (tests/mutate.py); writes data/mutation/
	PETLAB_SAVE=0 OPENBLAS_NUM_THREADS=1 nice -n 19 $(PY) tests/mutate.py $(MUTATION_MODULES) $(MUTATION_ARGS) --out data/mutation

# -- certificates (issue 22): S-procedure certificates of the paper's example, the certified trade-off ----------
# `make certify` recomputes data/certificates/ only when the code it comes from changes (inputs.sha256, as the
# atlas); notebook 14 draws from the committed tables.
CERT_CSV    := data/certificates/certificates.csv
CERT_INPUTS := petlab/products/certificate_tables.py $(sort $(wildcard petlab/certificates/*.py)) petlab/_jit.py petlab/strategies.py petlab/literature.py \
               petlab/simulate.py petlab/kernel.py petlab/products/compare.py petlab/consensus.py petlab/system.py \
               data/paper_example.toml
.PHONY: certify
certify: $(CERT_CSV) ## certificates of the paper's example and the certified trade-off; writes data/certificates/

$(CERT_CSV): $(CERT_INPUTS) | $(STAMP)
	$(call cached,data/certificates/inputs.sha256,$(CERT_INPUTS),$(PY) -m petlab.products.certificate_tables data/certificates)

OUT_14 := figures/certificate_tradeoff.pdf figures/certificate_tradeoff.png
$(call stamp,14_certificate) $(OUT_14) &: notebooks/14_certificate.ipynb $(CERT_CSV) \
        data/certificates/tradeoff.csv data/certificates/tradeoff_points.csv data/comparison/fronts.csv $(PAPER) \
        $(LOCK) | $(STAMP)
	$(call run,$(OUT_14))
OUTPUTS += $(OUT_14)
