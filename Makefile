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
# it reads and the lock; build/deps.mk (below) adds the petlab modules of the notebook's import closure, so
# that make calls the recipe of exactly the notebooks that use a module when it changes.  The venv is
# order-only (|): a reinstall re-runs nothing.
#
# Staleness is decided by content, not by file times (a fresh clone's are all new): every notebook records
# the SHA-256 of its inputs in its metadata (metadata.petlab.inputs, committed), and the recipe
# (`petlab.products.pipeline run`) executes the notebook only when the hashes differ; otherwise it writes the
# stamp and touches the outputs.  So in a fresh clone `make figures` runs nothing and changes no tracked
# file, and `touch` of an input runs nothing either; an edited input re-runs the notebooks that read it.
# `make figures FORCE=1` re-runs everything (the tables of make atlas, compare and certify too).
#
# An executed notebook is written back in place (it is committed, and nbval's reference), so it is an
# output as well as an input.  It is not a make target: a target that is its own prerequisite is a loop
# make would drop.  The stamp stands for it instead: the notebook is written only if a byte changed, and
# then the stamp and the outputs are touched, so no target is older than the notebook and the next
# `make figures` runs nothing.
FORCE       ?=
FORCE_DEP   := $(if $(FORCE),_force)
FORCE_FLAG  := $(if $(FORCE),--force)
NOT_INPUTS  := petlab/%.py _force
run = @$(PY) -m petlab.products.pipeline run $< --kernel $(KERNEL) $(FORCE_FLAG) \
	--inputs $(filter-out $< $(NOT_INPUTS),$^) --outputs $(1)
stamp = $(addprefix $(RUNS)/,$(addsuffix .done,$(1)))

.PHONY: _force
_force: ;

# A notebook without a rule of its own writes no file (its outputs are the notebook itself).
$(RUNS)/%.done: notebooks/%.ipynb $(PAPER) $(LOCK) $(FORCE_DEP) | $(STAMP)
	$(call run,)

OUT_05 := $(foreach f,fig5_states fig6_broadcasts fig7_broadcasts_zoom,figures/$(f).pdf figures/$(f).png)
$(call stamp,05_paper_example) $(OUT_05) &: notebooks/05_paper_example.ipynb $(PAPER) $(LOCK) $(FORCE_DEP) \
        | $(STAMP) $(call stamp,10_sweeps)
	$(call run,$(OUT_05) figures/meta.json)

OUT_06 := $(foreach f,fig1_sampling_events fig2_discretisation_errors fig3_delayed_models \
            fig4_per_neighbour_delays,figures/$(f).pdf figures/$(f).png)
$(call stamp,06_explanatory_figures) $(OUT_06) &: notebooks/06_explanatory_figures.ipynb $(PAPER) $(LOCK) $(FORCE_DEP) \
        | $(STAMP) $(call stamp,05_paper_example)
	$(call run,$(OUT_06) figures/meta.json)

OUT_07 := data/reproduction/claims.csv data/reproduction/meta.json figures/reproduction.md
$(call stamp,07_reproduction_report) $(OUT_07) &: notebooks/07_reproduction_report.ipynb $(PAPER) $(LOCK) \
        data/atlas/atlas.csv data/comparison/levels.csv data/certificates/certificates.csv \
        data/certificates/certificates_delays.csv $(FORCE_DEP) | $(STAMP)
	$(call run,$(OUT_07))

OUT_10 := $(foreach a,d eta h,data/sweeps/$(a)/meta.json data/sweeps/$(a)/sweep.csv figures/sweep_$(a).pdf \
            figures/sweep_$(a).png)
$(call stamp,10_sweeps) $(OUT_10) &: notebooks/10_sweeps.ipynb $(PAPER) $(LOCK) $(FORCE_DEP) | $(STAMP)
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
        $(LOCK) $(FORCE_DEP) | $(STAMP)
	$(call run,$(OUT_12))

OUT_13 := figures/rule_comparison_fronts.pdf figures/rule_comparison_fronts.png
$(call stamp,13_rule_comparison) $(OUT_13) &: notebooks/13_rule_comparison.ipynb data/comparison/levels.csv \
        data/comparison/fronts.csv data/comparison/points.csv data/comparison/runs.csv data/comparison/meta.json \
        $(PAPER) $(LOCK) $(FORCE_DEP) | $(STAMP)
	$(call run,$(OUT_13))

OUTPUTS := $(OUT_05) $(OUT_06) $(OUT_07) $(OUT_10) $(OUT_12) $(OUT_13) figures/meta.json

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

# -- the computed tables: the atlas, the comparison, the certificates ------------------------------------------
# A table folder records the SHA-256 of its inputs in inputs.json (committed): the module entry point's import
# closure (build/deps.mk gives make the same list), the data files it reads and the lock.  The recipe
# (`petlab.products.pipeline table`) runs the command only when a hash differs (or FORCE=1), then writes the
# record; otherwise it touches the tables.  `make figures` depends on them through notebooks 07, 12, 13, 14.
table = @$(PY) -m petlab.products.pipeline table --entry $(1) --folder $(2) $(FORCE_FLAG) \
	--inputs $(filter-out $(NOT_INPUTS),$^) --outputs $(3) -- $(4)

# the certificate atlas (issue 15): where eq:eta / eq:etadel admit a finite η (8-12 min on two shared cores)
ATLAS_CSV := data/atlas/atlas.csv
.PHONY: atlas
atlas: $(ATLAS_CSV) ## the certificate atlas of eq:eta / eq:etadel over systems and graphs (issue 15)

ATLAS_TABLES := $(ATLAS_CSV) data/atlas/meta.json
$(ATLAS_TABLES) &: $(LOCK) $(FORCE_DEP) | $(STAMP)
	$(call table,petlab.products.atlas,data/atlas,$(ATLAS_TABLES),$(PY) -m petlab.products.atlas --progress)

# rule comparison (issue 16): every rule's Pareto front, data/comparison/ (a few minutes; resumable)
COMPARE_TABLES := $(addprefix data/comparison/,levels.csv fronts.csv points.csv runs.csv meta.json)
.PHONY: compare
compare: data/comparison/levels.csv ## sweep every triggering rule's knobs on four systems; writes data/comparison/

$(COMPARE_TABLES) &: $(PAPER) $(LOCK) $(FORCE_DEP) | $(STAMP)
	$(if $(FORCE),rm -rf build/comparison/batches)  # FORCE=1: every batch again, not the resumable ones on disk
	$(call table,petlab.products.compare,data/comparison,$(COMPARE_TABLES),$(PY) -m petlab.products.compare --workers 1 --progress)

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
	cd app && ../$(BIN)/voila explorer.ipynb --port=$(APP_PORT) --no-browser --Voila.ip=127.0.0.1  # reads app/voila.json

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
# `make certify` recomputes data/certificates/ only when its inputs change (inputs.json, as the atlas);
# notebook 14 draws from the committed tables.
CERT_CSV    := data/certificates/certificates.csv
CERT_TABLES := $(addprefix data/certificates/,certificates.csv certificates_delays.csv edges.csv tradeoff.csv \
                 tradeoff_points.csv timings.csv meta.json)
.PHONY: certify
certify: $(CERT_CSV) ## certificates of the paper's example and the certified trade-off; writes data/certificates/

$(CERT_TABLES) &: $(PAPER) $(LOCK) $(FORCE_DEP) | $(STAMP)
	$(call table,petlab.products.certificate_tables,data/certificates,$(CERT_TABLES),$(PY) -m petlab.products.certificate_tables data/certificates)

OUT_14 := figures/certificate_tradeoff.pdf figures/certificate_tradeoff.png
$(call stamp,14_certificate) $(OUT_14) &: notebooks/14_certificate.ipynb $(CERT_TABLES) data/comparison/fronts.csv \
        $(PAPER) $(LOCK) $(FORCE_DEP) | $(STAMP)
	$(call run,$(OUT_14))
OUTPUTS += $(OUT_14)

# -- content-addressed dependencies, make reproduce ----------------------------------------------------------
# build/deps.mk: the petlab modules of every product's import closure (notebooks and tables), remade when a
# notebook or a module changes (a new import changes a closure) and included, as gcc -MMD does for headers.
# Only for the goals that build products, once the venv exists (the same `make` makes it; each recipe then
# computes its closure itself), and not under -B (which remakes everything anyway).
DEPS          := build/deps.mk
TABLE_ENTRIES := $(ATLAS_CSV)=petlab.products.atlas data/comparison/levels.csv=petlab.products.compare \
                 $(CERT_CSV)=petlab.products.certificate_tables
NO_DEPS_GOALS := help env lock clean distclean outputs lab docs app bench mutation test test-fast stale reproduce
ifneq ($(wildcard $(PY)),)
ifneq ($(filter-out $(NO_DEPS_GOALS),$(MAKECMDGOALS)),)
ifeq ($(findstring B,$(filter-out --%,$(firstword $(MAKEFLAGS)))),)
-include $(DEPS)
endif
endif
endif
$(DEPS): $(NOTEBOOKS) $(wildcard petlab/*.py petlab/*/*.py petlab/*/*/*.py)
	@$(PY) -m petlab.products.pipeline deps --makefile $@ $(NOTEBOOKS) $(addprefix --table ,$(TABLE_ENTRIES))

.PHONY: stale
stale: $(STAMP) ## list the committed products whose recorded input hashes differ from their inputs now
	@$(PY) -m petlab.products.pipeline stale

# make reproduce: every product re-made into build/reproduce/here/ (PETLAB_OUTPUTS) and compared with the
# committed one quantity by quantity at the precision policy's tolerances (petlab.precision); the report is
# build/reproduce/here/report.md (and .csv); exits 1 on a difference beyond the policy.  REPRODUCE_ARGS: e.g.
# "--only notebooks" or "--label other --compare-only".
REPRODUCE_ARGS ?=
.PHONY: reproduce
reproduce: $(STAMP) ## re-make every product into build/reproduce/ and compare it with the committed one (report.md)
	$(PY) -m petlab.products.reproduce $(REPRODUCE_ARGS)
