"""Issue 13: the pipeline behind ``make figures`` (petlab.products.pipeline and the Makefile's rules)."""

import json
import os
import re
import shutil
import subprocess
import sys

import pytest

from petlab.paths import NOTEBOOKS, ROOT
from petlab.products import pipeline

NB = {p.stem: p for p in pipeline.notebook_paths()}


def _lib(stem):
    return {p.relative_to(ROOT).as_posix() for p in pipeline.library_modules(NB[stem])}


def _notebook(tmp_path, *sources, name="nb.ipynb", tags=()):
    cells = [{"cell_type": "code", "id": f"cell-{i}", "execution_count": None, "metadata": {"tags": list(tags)} if i == 0 else {},
              "outputs": [], "source": src} for i, src in enumerate(sources)]
    nb = {"cells": cells, "metadata": {"kernelspec": {"name": "petlab", "display_name": "Python (petlab)",
                                                      "language": "python"}}, "nbformat": 4, "nbformat_minor": 5}
    path = tmp_path / name
    path.write_text(json.dumps(nb, indent=1))
    return path


# -- which library modules a notebook depends on ---------------------------------------------------------------
def test_each_module_is_a_prerequisite_of_the_notebooks_that_use_it_only():
    libs = {stem: _lib(stem) for stem in NB}
    report = "petlab/products/report.py"
    users = {mod: {s for s, lib in libs.items() if mod in lib} for mod in (report, "petlab/sweep.py")}
    assert users[report] == {"07_reproduction_report"}  # the atlas formats numbers with petlab.precision
    assert users["petlab/sweep.py"] == {"10_sweeps"}
    assert "petlab/plotting.py" not in libs["11_faults"]  # 07 reaches it through the comparison's report row
    assert "petlab/products/pipeline.py" not in set().union(*libs.values())
    for stem, lib in libs.items():  # every notebook imports petlab and simulates
        assert {"petlab/__init__.py", "petlab/simulate.py", "petlab/config.py"} <= lib, stem


@pytest.mark.parametrize("code, module", [
    ("import petlab\npetlab.run_config(cfg)\n", "petlab.config"),
    ("import petlab as pl\nx = pl.STRATEGY_NAMES\n", "petlab.strategies"),
    ("from petlab import plotting\n%matplotlib inline\n", "petlab.plotting"),
    ("from petlab.sweep import run_sweep\n", "petlab.sweep"),
    ("import petlab.products.report as r\n", "petlab.products.report"),
    ("from petlab import simulate_batch\n", "petlab.simulate"),
    ("from petlab import EnsembleResult\n", "petlab.results"),
])
def test_the_names_a_notebook_uses_resolve_to_their_modules(tmp_path, code, module):
    lib = pipeline.library_modules(_notebook(tmp_path, code))
    assert pipeline._module_file(module) in lib
    assert ROOT / "petlab" / "__init__.py" in lib


def test_imports_for_annotations_only_are_no_dependency():
    assert "petlab.simulate" not in pipeline._imports_of("petlab.io")  # under `if TYPE_CHECKING:`
    assert "petlab.paths" in pipeline._imports_of("petlab.io")  # a lazy import inside a function counts


def test_relative_imports_in_a_subpackage_resolve_to_their_files(tmp_path, monkeypatch):
    files = {
        "petlab/__init__.py": "",
        "petlab/bounds.py": "",
        "petlab/io.py": "",
        "petlab/sub/__init__.py": "from .leaf import f\n",  # level 1 from a package's __init__: its own folder
        "petlab/sub/leaf.py": "",
        "petlab/sub/sibling.py": "",
        "petlab/sub/mod.py": ("from .. import bounds, __version__\n"  # level 2: a module and a name of petlab
                              "from ..io import write\n"  # level 2 with a module
                              "from . import sibling\n"  # level 1: a module of the subpackage
                              "from .leaf import g\n"
                              "def late():\n    from ..sub import leaf\n"),  # level 2 back into the subpackage
    }
    for rel, text in files.items():
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / rel).write_text(text)
    monkeypatch.setattr(pipeline, "ROOT", tmp_path)
    assert pipeline._module_file("petlab.sub") == tmp_path / "petlab" / "sub" / "__init__.py"
    assert pipeline._module_file("petlab.sub.mod") == tmp_path / "petlab" / "sub" / "mod.py"
    assert pipeline._imports_of("petlab.sub.mod") == {"petlab", "petlab.bounds", "petlab.io", "petlab.sub",
                                                      "petlab.sub.sibling", "petlab.sub.leaf"}
    assert pipeline._imports_of("petlab.sub") == {"petlab.sub.leaf"}


def test_the_products_subpackage_is_followed_to_the_core():
    deps = pipeline._imports_of("petlab.products.report")
    # `from .. import bounds`, `from ..precision import`, `from .claims import`, `from . import atlas, ...`
    assert {"petlab", "petlab.bounds", "petlab.precision", "petlab.products", "petlab.products.claims",
            "petlab.products.atlas", "petlab.products.compare", "petlab.products.certificate_claims"} <= deps
    lib = {p.relative_to(ROOT).as_posix() for p in pipeline.library_modules(NB["07_reproduction_report"])}
    assert {"petlab/products/__init__.py", "petlab/products/report.py", "petlab/products/certificate_tables.py",
            "petlab/bounds.py", "petlab/certificates/__init__.py", "petlab/certificates/search.py"} <= lib
    # (certificate_tables imports petlab.certificates inside functions)
    assert "petlab/products/pipeline.py" not in lib


@pytest.mark.parametrize("code", ["import petlab\npetlab.products.report.build_report()\n",
                                  "import petlab.products.report\npetlab.products.report.CLAIMS_CSV\n",
                                  "from petlab.products import report\n",
                                  "import petlab\npetlab.build_report()\n"])
def test_a_name_in_the_subpackage_resolves_to_its_module(tmp_path, code):
    lib = pipeline.library_modules(_notebook(tmp_path, code))
    assert {ROOT / "petlab" / "products" / "report.py", ROOT / "petlab" / "products" / "__init__.py"} <= set(lib)


# -- hashes and normalised notebooks ----------------------------------------------------------------------------
def test_a_notebook_digest_covers_its_sources_and_tags_not_its_outputs(tmp_path):
    path = _notebook(tmp_path, "x = 1\n", "print(x)\n", tags=["parameters"])
    before = pipeline.source_digest(path)
    nb = json.loads(path.read_text())
    nb["cells"][1]["outputs"] = [{"output_type": "stream", "name": "stdout", "text": ["1\n"]}]
    nb["cells"][1]["execution_count"] = 2
    nb["metadata"]["petlab"] = {"inputs": {}}
    path.write_text(json.dumps(nb))
    assert pipeline.source_digest(path) == before
    nb["cells"][0]["metadata"]["tags"] = []
    path.write_text(json.dumps(nb))
    assert pipeline.source_digest(path) != before
    assert pipeline.input_digests([path, ROOT / "environment.lock"]).keys() == {str(path), "environment.lock"}


def test_normalising_strips_times_and_widget_state_and_is_idempotent(tmp_path):
    path = _notebook(tmp_path, "x = 1\n")
    nb = json.loads(path.read_text())
    nb["metadata"]["papermill"] = {"start_time": "2026-01-01T00:00:00", "duration": 1.5, "parameters": {},
                                   "input_path": str(path), "version": "2.7.0"}
    nb["metadata"]["widgets"] = {"state": {"abc": {}}}
    nb["cells"][0]["metadata"]["papermill"] = {"duration": 0.1, "status": "completed"}
    nb["cells"][0]["outputs"] = [{"output_type": "display_data", "metadata": {}, "data": {
        "text/plain": ["w"], "application/vnd.jupyter.widget-view+json": {"model_id": "abc"}}}]
    path.write_text(json.dumps(nb))
    assert pipeline.normalise_notebook(path)
    out = json.loads(path.read_text())
    assert out["metadata"]["papermill"] == {"parameters": {}, "version": "2.7.0"}
    assert "widgets" not in out["metadata"] and "papermill" not in out["cells"][0]["metadata"]
    assert out["cells"][0]["outputs"][0]["data"] == {"text/plain": ["w"]}
    assert not pipeline.normalise_notebook(path)  # nothing left to change: the file is not rewritten


def test_strip_removes_outputs_and_run_metadata(tmp_path):
    path = _notebook(tmp_path, "x = 1\n")
    nb = json.loads(path.read_text())
    nb["cells"][0].update(outputs=[{"output_type": "stream", "name": "stdout", "text": ["1\n"]}], execution_count=1)
    nb["metadata"].update(petlab={"inputs": {}}, papermill={"parameters": {}})
    path.write_text(json.dumps(nb))
    assert pipeline.strip_outputs(path)
    out = json.loads(path.read_text())
    assert out["cells"][0]["outputs"] == [] and out["cells"][0]["execution_count"] is None
    assert "petlab" not in out["metadata"] and "papermill" not in out["metadata"]


# -- one run, as a make recipe does it ------------------------------------------------------------------------
@pytest.mark.slow
def test_a_run_writes_the_notebook_stamp_and_dependencies_and_checks_its_outputs(tmp_path):
    data = tmp_path / "input.txt"
    data.write_text("42\n")
    nb = _notebook(tmp_path, "import os\nif False:  # read by the dependency analysis, not run: a light kernel\n    import petlab\n",
                   "print(open('input.txt').read().strip(), os.environ.get('PETLAB_SAVE'))\n"
                   "open('made.txt', 'w').write(os.environ['PETLAB_INPUTS'])\n")
    build = tmp_path / "build"
    res = pipeline.run_notebook(nb, inputs=[data], outputs=[tmp_path / "made.txt"], build=build)
    executed = json.loads(nb.read_text())
    assert "".join(executed["cells"][1]["outputs"][0]["text"]) == "42 None\n"  # PETLAB_SAVE is cleared for make figures
    assert executed["metadata"]["petlab"]["inputs"] == res["inputs"]
    assert json.loads((tmp_path / "made.txt").read_text()) == res["inputs"]  # what io.provenance records
    assert str(data) in res["inputs"] and "petlab/__init__.py" in res["inputs"]
    assert json.loads((build / "nb.done").read_text()) == res["inputs"]
    for target in (tmp_path / "made.txt", build / "nb.done"):
        assert target.stat().st_mtime >= nb.stat().st_mtime  # make sees nothing older than the notebook
    with pytest.raises(pipeline.PipelineError, match=r"did not write .*never.txt"):
        pipeline.run_notebook(nb, outputs=[tmp_path / "never.txt"], build=build)
    # staleness by content: the record is current, so nothing runs (a fresh clone, a touch) ...
    (build / "nb.done").unlink()
    os.utime(data)
    before, made = nb.read_bytes(), (tmp_path / "made.txt").read_bytes()
    again = pipeline.run_notebook(nb, inputs=[data], outputs=[tmp_path / "made.txt"], build=build, force=False)
    assert not again["ran"] and (build / "nb.done").exists()
    assert nb.read_bytes() == before and (tmp_path / "made.txt").read_bytes() == made
    # ... and an edited input runs it
    data.write_text("43\n")
    edited = pipeline.run_notebook(nb, inputs=[data], outputs=[tmp_path / "made.txt"], build=build, force=False)
    assert edited["ran"] and "43" in "".join(json.loads(nb.read_text())["cells"][1]["outputs"][0]["text"])


def _table_command(log, table):
    return [sys.executable, "-c", f"open({str(log)!r}, 'a').write('ran\\n'); open({str(table)!r}, 'w').write('x\\n')"]


def test_a_table_runs_only_when_an_input_of_its_record_changes(tmp_path):
    """``pipeline table`` (make atlas, compare, certify): the first run computes and writes inputs.json;
    then a newer file with the same contents (a fresh clone, a touch) runs nothing, changed contents run it."""
    src, table, log = tmp_path / "input.txt", tmp_path / "table.csv", tmp_path / "ran.log"
    src.write_text("one\n")
    cmd = _table_command(log, table)

    def run(**kw):
        pipeline.run_table("petlab.precision", tmp_path, cmd, inputs=[src], outputs=[table], **kw)
        return log.read_text().count("ran") if log.exists() else 0

    assert run() == 1
    record = json.loads((tmp_path / "inputs.json").read_text())
    assert record["entry"] == "petlab.precision"
    assert set(record["inputs"]) == {str(src), "petlab/precision.py", "petlab/__init__.py"}  # importing it runs petlab
    assert run() == 1  # up to date: nothing runs
    os.utime(src, (table.stat().st_mtime + 10,) * 2)  # the input newer, same contents
    assert run() == 1 and table.stat().st_mtime >= src.stat().st_mtime - 10  # only touched
    src.write_text("two\n")
    assert run() == 2  # changed contents: computed again
    assert run(force=True) == 3  # FORCE=1
    table.unlink()
    assert run() == 4  # a missing output is made again


def test_a_failing_table_command_leaves_the_record(tmp_path):
    with pytest.raises(pipeline.PipelineError, match="failed"):
        pipeline.run_table("petlab.precision", tmp_path, [sys.executable, "-c", "raise SystemExit(3)"])
    assert not (tmp_path / "inputs.json").exists()


def test_a_module_entry_point_has_its_import_closure():
    lib = {p.relative_to(ROOT).as_posix() for p in pipeline.library_modules("petlab.products.certificate_tables")}
    assert {"petlab/bounds.py", "petlab/parallel.py", "petlab/precision.py", "petlab/products/compare.py",
            "petlab/products/certificate_tables.py", "petlab/__init__.py"} <= lib  # bounds.py: through the rules
    assert "petlab/explore.py" not in lib and "petlab/products/pipeline.py" not in lib
    with pytest.raises(pipeline.PipelineError, match="not a module"):
        pipeline.library_modules("petlab.no_such_module")


def test_every_committed_product_records_its_current_inputs():
    """What makes a fresh clone run nothing: every product's record is the hashes of its inputs now
    (after a change of the code or the data, `make figures` / `make atlas|compare|certify` brings it back)."""
    assert pipeline.stale_products() == {}


@pytest.mark.slow
def test_a_failing_notebook_is_left_as_it_was(tmp_path):
    nb = _notebook(tmp_path, "raise ValueError('broken on purpose')\n")
    before = nb.read_bytes()
    with pytest.raises(pipeline.PipelineError, match=r"failed in cell .*ValueError: broken on purpose"):
        pipeline.run_notebook(nb, build=tmp_path / "build")
    assert nb.read_bytes() == before
    assert (tmp_path / "build" / "nb.ipynb").is_file()  # the failed run, to read


# -- the Makefile ---------------------------------------------------------------------------------------------
def _make(*args):
    if not shutil.which("make"):
        pytest.skip("no make")
    return subprocess.run(["make", "--no-print-directory", "-s", *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=60)


def _tracked(*folders):
    r = subprocess.run(["git", "ls-files", *folders], cwd=ROOT, capture_output=True, text=True)
    if r.returncode:
        pytest.skip("not a git checkout")
    return set(r.stdout.split())


# tracked files under data/ and figures/ that no notebook writes: hand-written inputs, and `make bench`'s
# measurement (machine-dependent, so neither rebuilt by make figures nor removed by make clean)
NOT_FROM_NOTEBOOKS = {"data/paper_example.toml", "data/sweep_example.toml", "data/bench/bench.json"}
#: Folders written by rules of their own (make atlas, make compare, make certify, make mutation), not by a notebook.
NOT_FROM_NOTEBOOKS_DIRS = ("data/atlas/", "data/comparison/", "data/certificates/", "data/mutation/")


def test_every_generated_file_is_the_declared_output_of_a_rule():
    declared = set(_make("outputs").stdout.split())
    generated = {f for f in _tracked("figures", "data") - NOT_FROM_NOTEBOOKS
                 if not f.endswith("README.md") and not f.split("/")[-1].startswith(".")
                 and not f.startswith(NOT_FROM_NOTEBOOKS_DIRS)}
    assert declared == generated


def test_help_lists_every_target():
    text = _make("help").stdout
    listed = {line.split()[0] for line in text.splitlines() if line.strip()}
    makefile = (ROOT / "Makefile").read_text()
    targets = set(re.findall(r"^([a-z][a-z-]*):(?!=)", makefile, flags=re.M))
    assert targets <= listed, targets - listed
    assert "NN_name" in listed and len(listed) == len(text.strip().splitlines())


def test_notebooks_have_a_target_each():
    for stem in NB:
        r = _make("-n", "--always-make", stem)
        assert r.returncode == 0 and f"{stem}.ipynb" in r.stdout + r.stderr, (stem, r.stderr)
    assert NOTEBOOKS.is_dir()


# -- the products' prerequisites are their import closures (make -n in a copy of the checkout) ------------------
@pytest.fixture(scope="module")
def tree(tmp_path_factory):
    """A copy of the checkout's files (tracked and new) with every product up to date by file times:
    sources old, products (tables, figures, stamps) newer; its venv is this checkout's."""
    if not shutil.which("make"):
        pytest.skip("no make")
    r = subprocess.run(["git", "ls-files", "--cached", "--others", "--exclude-standard"], cwd=ROOT,
                       capture_output=True, text=True)
    if r.returncode:
        pytest.skip("not a git checkout")
    out = tmp_path_factory.mktemp("tree")
    for rel in r.stdout.split():
        if (ROOT / rel).is_file():
            (out / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy(ROOT / rel, out / rel, follow_symlinks=False)
    (out / ".venv").symlink_to(ROOT / ".venv")
    stamp = ROOT / ".venv" / ".petlab-env-stamp"
    old = min(stamp.stat().st_mtime - 120, os.path.getmtime(ROOT / "Makefile") - 3600)
    for p in out.rglob("*"):
        if p.is_file() and not p.is_symlink():
            os.utime(p, (old, old))
    products = set(_make("-C", str(out), "outputs").stdout.split())
    products |= {str(p.relative_to(out)) for d in ("data/atlas", "data/comparison", "data/certificates")
                 for p in (out / d).glob("*") if p.suffix in (".csv", ".json")}
    (out / "build" / "notebooks").mkdir(parents=True)
    for nb in NB:
        products.add(f"build/notebooks/{nb}.done")
        (out / "build" / "notebooks" / f"{nb}.done").write_text("{}\n")
    for rel in products:
        os.utime(out / rel, (old + 60, old + 60))
    assert "Nothing to be done" in _dry(out, "figures") or not _dry(out, "figures").strip()
    return out


def _dry(tree, *args):
    r = subprocess.run(["make", "--no-print-directory", "-n", *args], cwd=tree, capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stderr
    return r.stdout


def _ran(text):
    """The products whose recipe ``make -n`` prints: notebooks by stem, tables by their module."""
    return set(re.findall(r"pipeline run notebooks/(\w+)\.ipynb", text)) | \
        set(re.findall(r"pipeline table --entry petlab\.products\.(\w+)", text))


@pytest.mark.slow
@pytest.mark.parametrize("module, inside, outside", [
    ("petlab/bounds.py", "certificate_tables", None),          # lambda_bar enters every rule of the certificates
    ("petlab/design.py", "atlas", None),
    ("petlab/literature.py", "compare", None),
    ("petlab/explore.py", None, "certificate_tables"),          # the widgets: no table uses them
    ("petlab/sweep.py", None, "atlas"),
])
def test_make_would_rerun_a_table_exactly_when_a_module_of_its_closure_changes(tree, module, inside, outside):
    target = {"certificate_tables": "data/certificates/certificates.csv", "atlas": "data/atlas/atlas.csv",
              "compare": "data/comparison/levels.csv"}
    product = inside or outside
    ran = _ran(_dry(tree, "-W", module, target[product]))
    assert (product in ran) == (inside is not None), (module, ran)


@pytest.mark.slow
def test_a_changed_module_reruns_exactly_the_notebooks_that_use_it(tree):
    assert _ran(_dry(tree, "-W", "petlab/sweep.py", "figures")) == {"10_sweeps"}
    users = {stem for stem in NB if "petlab/explore.py" in _lib(stem)}
    assert _ran(_dry(tree, "-W", "petlab/explore.py", "figures")) == users
    assert _ran(_dry(tree, "-W", "notebooks/03_theorem2.ipynb", "figures")) == {"03_theorem2"}
