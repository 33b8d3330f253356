"""``make figures``: run one notebook headless, deterministically, and record what it was made from.

The Makefile has one rule per product — a notebook, or a table computed by a module of
:mod:`petlab.products` (the atlas, the comparison, the certificates) — from its inputs (the notebook or
the module, the data files it reads, ``environment.lock``, and the import closure of the petlab code it
uses) to its outputs (figures, tables, a stamp).  Staleness is decided by content, not by file times:
every product records the SHA-256 of its inputs beside it, committed (a notebook in its
``metadata.petlab.inputs``, a table in ``inputs.json`` in its folder), and a recipe runs the product only
when the hashes it computes now differ from the record (or ``--force``).  A fresh clone, whose file
times are all new, therefore runs nothing and changes no tracked file; an edited input re-runs exactly
the products whose record names it.

``python -m petlab.products.pipeline deps`` writes ``build/deps.mk`` (included by the Makefile, as
``gcc -MMD -MP`` writes header dependencies): for every product, the petlab modules of its import
closure (:func:`library_modules`: the names a notebook's code takes from petlab, or a module entry
point, closed over what their modules import, read from the sources without running them), so that
``make`` calls exactly those products' recipes when a module changes.

``python -m petlab.products.pipeline run NOTEBOOK --inputs ... --outputs ...``

1. hashes every input (:func:`input_digests`); if they are the notebook's record and every output is
   there, it only writes the stamp and touches the outputs (nothing runs);
2. else hands the hashes to the kernel in ``PETLAB_INPUTS``, so that :func:`petlab.io.provenance`
   records them in the files it writes, and executes a copy of the notebook with papermill in
   ``build/notebooks/`` (a failed run leaves the committed notebook untouched and the failed copy there
   to read);
3. strips what changes from run to run (times, durations, widget ids), adds the input hashes to
   ``metadata.petlab`` and writes the notebook back in place only if a byte changed;
4. checks that every declared output was written, writes the stamp ``build/notebooks/NAME.done`` and
   touches the outputs, so that none is older than the notebook written after them.

``run --into DIR`` (``make reproduce``) executes the notebook with ``PETLAB_OUTPUTS=DIR``: it reads and
writes ``DIR/data`` and ``DIR/figures`` and leaves its executed copy in ``DIR/notebooks``, touching no
committed file.  ``python -m petlab.products.pipeline table`` does step 1 for a table and runs its
command when stale; ``stale`` lists the products whose record differs from their inputs.
"""

from __future__ import annotations

import argparse
import ast
import glob
import hashlib
import importlib
import json
import os
import re
import subprocess
import sys
import time
from pathlib import Path

from .._validate import PetlabError
from ..io import INPUTS_ENV, write_bytes_atomic
from ..paths import NOTEBOOKS, OUTPUTS_ENV, ROOT

__all__ = ["notebook_paths", "library_modules", "input_digests", "source_digest", "normalise_notebook",
           "run_notebook", "run_table", "strip_outputs", "recorded_inputs", "changed_inputs", "stale_products",
           "write_record", "write_deps", "PipelineError", "BUILD", "SAVE_ENV", "RECORD", "main"]

BUILD = ROOT / "build" / "notebooks"  # untracked (.gitignore): executed copies, stamps
SAVE_ENV = "PETLAB_SAVE"  # "0" turns off every file a notebook writes (the test suite sets it for nbval)
RECORD = "inputs.json"  # a computed table's record of its inputs, in the table's folder
_PACKAGE = "petlab"
_WIDGET_MIME = "application/vnd.jupyter.widget-view+json"
_VOLATILE_PAPERMILL = ("start_time", "end_time", "duration", "exception", "status", "input_path", "output_path",
                       "environment_variables")


class PipelineError(PetlabError, RuntimeError):
    """A notebook failed, or did not write what its rule declares."""


def notebook_paths(folder: Path = NOTEBOOKS) -> list[Path]:
    """Notebooks in reading order (``NN_name.ipynb``)."""
    return sorted(p for p in folder.glob("[0-9][0-9]_*.ipynb"))


def _rel(path) -> str:
    p = Path(path).resolve()
    return p.relative_to(ROOT).as_posix() if p.is_relative_to(ROOT) else str(path)


# ------------------------------------------------------------------------------------------------
# which petlab modules a notebook uses
# ------------------------------------------------------------------------------------------------
def _module_file(name: str) -> Path | None:
    """The source file of module ``name`` (``petlab.x.y``), or None if it is not a petlab module."""
    parts = name.split(".")
    if parts[0] != _PACKAGE:
        return None
    base = ROOT.joinpath(*parts)
    for candidate in (base.with_suffix(".py"), base / "__init__.py"):
        if candidate.is_file():
            return candidate
    return None


def _defining_module(module: str, name: str) -> str:
    """The petlab module that defines ``module.name`` (a submodule, a re-exported function, a constant)."""
    if _module_file(f"{module}.{name}"):
        return f"{module}.{name}"
    try:
        obj = getattr(importlib.import_module(module), name)
    except (ImportError, AttributeError):
        return module
    owner = getattr(obj, "__module__", None)
    if isinstance(owner, str) and owner.startswith(_PACKAGE):
        return owner
    # a constant (a tuple, a Path): the loaded petlab module that lists it in __all__
    for mod_name, mod in sorted(sys.modules.items()):
        if mod_name.startswith(f"{_PACKAGE}.") and name in getattr(mod, "__all__", ()) and \
                getattr(mod, name, None) is obj:
            return mod_name
    return module


def _notebook_code(nb: dict) -> str:
    """The code cells as one Python source; IPython magics and shell lines become comments."""
    lines = []
    for cell in nb.get("cells", []):
        if cell.get("cell_type") == "code":
            src = cell.get("source", "")
            src = "".join(src) if isinstance(src, list) else src
            lines += ["# " + ln if ln.lstrip().startswith(("%", "!")) else ln for ln in src.splitlines()]
    return "\n".join(lines) + "\n"


def _attribute_module(node: ast.Attribute, package_names: set[str]) -> str | None:
    """The petlab module that ``petlab.a.b.name`` (an attribute chain on the package) takes its last name from.

    The chain is followed through submodules (``petlab.products.report.build_report`` is
    :mod:`petlab.products.report`'s); None if the chain does not start at a name bound to the package.
    """
    attrs = []
    while isinstance(node, ast.Attribute):
        attrs.append(node.attr)
        node = node.value
    if not (isinstance(node, ast.Name) and node.id in package_names):
        return None
    module = _PACKAGE
    for attr in reversed(attrs):
        if not _module_file(f"{module}.{attr}"):
            return _defining_module(module, attr)
        module = f"{module}.{attr}"
    return module


def _names_used(code: str) -> set[str]:
    """Modules the code uses: ``import petlab``, ``petlab.name``, ``petlab.sub.module.name``,
    ``from petlab[.x] import name``."""
    tree = ast.parse(code)
    package_names, used = set(), set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.split(".")[0] != _PACKAGE:
                    continue
                if alias.asname and alias.name != _PACKAGE:
                    used.add(alias.name)  # import petlab.x as y
                else:
                    package_names.add(alias.asname or _PACKAGE)
                    used.add(alias.name)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module \
                and node.module.split(".")[0] == _PACKAGE:
            used.add(node.module)
            used.update(_defining_module(node.module, a.name) for a in node.names if a.name != "*")
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute) and (module := _attribute_module(node, package_names)):
            used.add(module)
    return used


def _walk_runtime(tree):
    """``ast.walk`` without the ``if TYPE_CHECKING:`` blocks (imports for annotations only)."""
    todo = [tree]
    while todo:
        node = todo.pop()
        yield node
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            todo.extend(node.orelse)
        else:
            todo.extend(ast.iter_child_nodes(node))


_MODULE_NAME = re.compile(rf"{_PACKAGE}(\.[A-Za-z_]\w*)+")


def _imports_of(module: str) -> set[str]:
    """The petlab modules that ``module``'s source imports, at the top or inside functions.

    Also those it imports by name (``importlib.import_module("petlab.literature")``, a tuple of module
    names such as ``strategies.RULE_MODULES``): a string constant in its code, not a docstring, that is
    the full name of a petlab module counts as an import of it.
    """
    path = _module_file(module)
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found = set()
    tree = ast.parse(path.read_text(), filename=str(path))
    docstrings = {id(n.value) for n in ast.walk(tree) if isinstance(n, ast.Expr) and isinstance(n.value, ast.Constant)}
    for node in _walk_runtime(tree):
        if (isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in docstrings
                and _MODULE_NAME.fullmatch(node.value) and _module_file(node.value)):
            found.add(node.value)  # a module imported by its name
        elif isinstance(node, ast.Import):
            found.update(a.name for a in node.names if a.name.split(".")[0] == _PACKAGE)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target.split(".")[0] != _PACKAGE:
                continue
            found.add(target)
            found.update(f"{target}.{a.name}" for a in node.names if _module_file(f"{target}.{a.name}"))
    return {m for m in found if _module_file(m)}


def _is_module_name(entry) -> bool:
    return isinstance(entry, str) and entry.split(".")[0] == _PACKAGE and not entry.endswith(".ipynb")


def library_modules(entry) -> list[Path]:
    """The petlab source files a product's results depend on, sorted: its import closure.

    ``entry`` is a notebook (a path) or a module entry point (a name, ``"petlab.products.atlas"``,
    which ``python -m`` runs).  The closure starts at the modules whose names the notebook's code uses
    (or at the module) and follows what those modules import (also lazily, inside functions) and
    the packages that contain them.  ``petlab/__init__.py`` counts (every ``import petlab`` runs
    it) but is not followed: it re-exports every module, and following it would make every product
    depend on all of them.
    """
    if _is_module_name(entry):
        if not _module_file(entry):
            raise PipelineError(f"{entry} is not a module of the petlab checkout at {_rel(ROOT / _PACKAGE)}")
        todo = {entry}
    else:
        nb = json.loads(Path(entry).read_text())
        todo = {m for m in _names_used(_notebook_code(nb)) if _module_file(m)}
    seen = set()
    while todo:
        mod = todo.pop()
        if mod in seen:
            continue
        seen.add(mod)
        parts = mod.split(".")
        todo.update(".".join(parts[:k]) for k in range(1, len(parts)))  # importing a.b.c runs a and a.b
        if mod != _PACKAGE:
            todo.update(_imports_of(mod) - seen)
    return sorted(_module_file(m) for m in seen)


# ------------------------------------------------------------------------------------------------
# hashes of the inputs
# ------------------------------------------------------------------------------------------------
def source_digest(path) -> str:
    """SHA-256 of a file; of a notebook, of its cells' types, tags and sources only (not its outputs)."""
    path = Path(path)
    if path.suffix == ".ipynb":
        nb = json.loads(path.read_text())
        cells = [[c.get("cell_type"), c.get("metadata", {}).get("tags", []),
                  "".join(c["source"]) if isinstance(c.get("source"), list) else c.get("source", "")]
                 for c in nb.get("cells", [])]
        kernel = nb.get("metadata", {}).get("kernelspec", {}).get("name")
        data = json.dumps({"cells": cells, "kernel": kernel}, sort_keys=True, ensure_ascii=False).encode()
    else:
        data = path.read_bytes()
    return hashlib.sha256(data).hexdigest()


def input_digests(paths) -> dict[str, str]:
    """``{path relative to the checkout: sha256}``, sorted by path (see :func:`source_digest`)."""
    return dict(sorted((_rel(p), source_digest(p)) for p in paths))


def product_inputs(entry, inputs=()) -> dict[str, str]:
    """The hashes of everything a product is made from: the notebook (or module), ``inputs`` and the import closure."""
    files = [] if _is_module_name(entry) else [Path(entry)]
    return input_digests([*files, *map(Path, inputs), *library_modules(entry)])


def recorded_inputs(product) -> dict[str, str] | None:
    """The input hashes a product records: a notebook's ``metadata.petlab.inputs``, or a table folder's record
    (:data:`RECORD`, given as the folder or the record's path); None when there is none."""
    product = Path(product)
    if product.suffix == ".ipynb":
        nb = json.loads(product.read_text())
        return nb.get("metadata", {}).get("petlab", {}).get("inputs")
    record = product / RECORD if product.is_dir() else product
    if not record.is_file():
        return None
    return json.loads(record.read_text()).get("inputs")


def changed_inputs(recorded: dict | None, current: dict) -> list[str]:
    """The inputs whose hash differs between the record and now (added, removed or edited), sorted."""
    if recorded is None:
        return ["(no record)"]
    return sorted(k for k in set(recorded) | set(current) if recorded.get(k) != current.get(k))


def write_record(folder, entry: str, command: list[str], digests: dict) -> Path:
    """Write a table folder's record of its inputs (:data:`RECORD`): the entry module, the command, the hashes."""
    path = Path(folder) / RECORD
    data = {"what": "the SHA-256 of every input of the tables in this folder; make recomputes them when one changes "
                    "(petlab.products.pipeline)", "entry": entry, "command": " ".join(command), "inputs": digests}
    write_bytes_atomic(path, (json.dumps(data, indent=1, sort_keys=True) + "\n").encode())
    return path


def _data_inputs(recorded: dict, entry) -> list[str]:
    """The recorded inputs that are data files (not the notebook, not petlab source)."""
    skip = set() if _is_module_name(entry) else {_rel(entry)}
    return [k for k in recorded if k not in skip and not (k.startswith(f"{_PACKAGE}/") and k.endswith(".py"))]


def stale_products(root: Path = ROOT) -> dict[str, list[str]]:
    """Every committed product whose record differs from its inputs now: ``{product: changed inputs}``.

    The notebooks (``notebooks/NN_*.ipynb``) and the table folders with a record (``data/*/inputs.json``);
    a product's data inputs are the ones its record names, its petlab modules its import closure now.
    """
    out = {}
    for nb in notebook_paths(root / "notebooks"):
        rec = recorded_inputs(nb)
        if rec is None:
            out[_rel(nb)] = ["(no record)"]
            continue
        data = [root / k for k in _data_inputs(rec, nb) if (root / k).exists()]
        changed = changed_inputs(rec, product_inputs(nb, data))
        if changed:
            out[_rel(nb)] = changed
    for record in sorted(Path(p) for p in glob.glob(str(root / "data" / "*" / RECORD))):
        meta = json.loads(record.read_text())
        rec, entry = meta.get("inputs"), meta.get("entry", "")
        data = [root / k for k in _data_inputs(rec or {}, entry) if (root / k).exists()]
        changed = changed_inputs(rec, product_inputs(entry, data)) if _module_file(entry) else ["(unknown entry)"]
        if changed:
            out[_rel(record.parent)] = changed
    return out


# ------------------------------------------------------------------------------------------------
# executed notebooks: normalised, written back only if changed
# ------------------------------------------------------------------------------------------------
def _normalised(nb: dict, inputs: dict | None = None) -> bytes:
    """The notebook without volatile metadata, as nbformat writes it (indent 1, sorted keys)."""
    md = nb.setdefault("metadata", {})
    md.pop("widgets", None)  # widget state carries random model ids; headless it is meaningless
    for k in _VOLATILE_PAPERMILL:
        md.get("papermill", {}).pop(k, None)
    if inputs is not None:
        md["petlab"] = {"inputs": inputs}
    for cell in nb.get("cells", []):
        for out in cell.get("outputs", []):
            out.get("data", {}).pop(_WIDGET_MIME, None)
        if cell.get("outputs"):
            cell["outputs"] = _coalesced(cell["outputs"])
        cmd = cell.get("metadata", {})
        cmd.pop("execution", None)
        if "papermill" in cmd:
            for k in _VOLATILE_PAPERMILL:
                cmd["papermill"].pop(k, None)
            if not cmd["papermill"]:
                cmd.pop("papermill")
    return (json.dumps(nb, indent=1, sort_keys=True, ensure_ascii=False) + "\n").encode()


def _coalesced(outputs: list) -> list:
    """Consecutive stream outputs of the same stream as one (the kernel splits them by timing, not content)."""
    out = []
    for o in outputs:
        prev = out[-1] if out else None
        if o.get("output_type") == "stream" and prev is not None and prev.get("output_type") == "stream" \
                and prev.get("name") == o.get("name"):
            text = "".join(prev["text"]) if isinstance(prev["text"], list) else prev["text"]
            text += "".join(o["text"]) if isinstance(o["text"], list) else o["text"]
            prev["text"] = text.splitlines(keepends=True)
        else:
            out.append(dict(o))
    return out


def _write_if_changed(path: Path, data: bytes) -> bool:
    if path.is_file() and path.read_bytes() == data:
        return False
    write_bytes_atomic(path, data)
    return True


def normalise_notebook(path) -> bool:
    """Strip timestamps, durations and widget state in place; returns whether a byte changed."""
    path = Path(path)
    return _write_if_changed(path, _normalised(json.loads(path.read_text())))


def strip_outputs(path) -> bool:
    """Remove outputs, execution counts and run metadata (``make clean``); ``make figures`` restores them."""
    path = Path(path)
    nb = json.loads(path.read_text())
    for k in ("papermill", "petlab", "widgets"):
        nb.get("metadata", {}).pop(k, None)
    for cell in nb.get("cells", []):
        if cell.get("cell_type") == "code":
            cell["outputs"], cell["execution_count"] = [], None
        cell.get("metadata", {}).pop("papermill", None)
        cell.get("metadata", {}).pop("execution", None)
    return _write_if_changed(path, (json.dumps(nb, indent=1, sort_keys=True, ensure_ascii=False) + "\n").encode())


def _cell_seconds(nb: dict) -> list[float]:
    return [float(c.get("metadata", {}).get("papermill", {}).get("duration") or 0.0) for c in nb.get("cells", [])]


def _execute(notebook: Path, executed: Path, kernel: str, inputs: dict, outputs_root: Path | None = None) -> None:
    # jsonschema (imported by nbformat) loads an IRI grammar it needs only for "format" checks that a
    # notebook schema does not use: 0.8 s per notebook.  Without the module it skips those checks.
    sys.modules.setdefault("rfc3987_syntax", None)
    import papermill as pm

    saved = {k: os.environ.get(k) for k in (INPUTS_ENV, SAVE_ENV, "MPLBACKEND", OUTPUTS_ENV)}
    os.environ.update({INPUTS_ENV: json.dumps(inputs, sort_keys=True), "MPLBACKEND": "agg"})
    os.environ.pop(SAVE_ENV, None)  # make figures always writes the outputs
    if outputs_root is None:
        os.environ.pop(OUTPUTS_ENV, None)
    else:
        os.environ[OUTPUTS_ENV] = str(outputs_root)
    try:
        # every output is in once the last cell has run: stop the kernel at once rather than wait ~0.3 s for
        # a graceful exit (a notebook closes what it starts, e.g. notebook 10 its dask client)
        pm.execute_notebook(str(notebook), str(executed), kernel_name=kernel, cwd=str(notebook.parent),
                            progress_bar=False, log_output=False, request_save_on_cell_execute=False,
                            shutdown_kernel="immediate")
    except pm.PapermillExecutionError as exc:
        raise PipelineError(f"{_rel(notebook)} failed in cell [{exc.exec_count}]: {exc.ename}: {exc.evalue}\n"
                            f"the notebook is unchanged; the failed run is {_rel(executed)}") from None
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _touch(paths) -> None:
    for target in paths:
        os.utime(target)  # after the notebook: no target is older than a prerequisite it was written before


def _missing(outputs, since: float | None = None) -> list[str]:
    return [str(o) for o in outputs if not Path(o).is_file() or (since is not None and Path(o).stat().st_mtime < since)]


def run_notebook(notebook, *, inputs=(), outputs=(), kernel: str = "petlab", build: Path = BUILD,
                 force: bool = True, into=None) -> dict:
    """Execute ``notebook`` for its make rule unless its record is current; returns what was done.

    ``inputs``: the rule's data files and lock (the notebook and its library modules are added);
    ``outputs``: the files the notebook must write.  Without ``force``, a notebook whose record
    (``metadata.petlab.inputs``) equals the hashes of its inputs now, with every output present, is not
    run: only its stamp is written and its outputs touched.  ``into`` (a folder): execute with
    ``PETLAB_OUTPUTS=into`` (outputs given as ``data/…``/``figures/…`` are checked there), keep the
    executed notebook in ``into/notebooks/`` and write nothing else (no stamp, no write-back).

    Returns
    -------
    dict
        ``ran`` (bool), ``seconds``, ``cells`` (seconds per cell), ``inputs`` (the hashes) and, when
        not run, ``reason``.  Raises :class:`PipelineError` when the notebook fails or an output was
        not written.
    """
    notebook = Path(notebook).resolve()
    build = Path(build)
    name = notebook.stem
    digests = product_inputs(notebook, inputs)
    if into is not None:
        into = Path(into).resolve()
        outputs = [into / o if not Path(o).is_absolute() else Path(o) for o in outputs]
    t0 = time.time()
    if not force and into is None and not changed_inputs(recorded_inputs(notebook), digests) and not _missing(outputs):
        build.mkdir(parents=True, exist_ok=True)
        stamp = build / f"{name}.done"
        write_bytes_atomic(stamp, (json.dumps(digests, indent=1, sort_keys=True) + "\n").encode())
        _touch([*outputs, stamp])
        return {"ran": False, "seconds": time.time() - t0, "cells": [], "inputs": digests,
                "reason": "its inputs are those its record names"}
    runs = build if into is None else into / "notebooks"
    runs.mkdir(parents=True, exist_ok=True)
    executed = runs / f"{name}.ipynb"
    _execute(notebook, executed, kernel, digests, outputs_root=into)
    nb = json.loads(executed.read_text())
    cells = _cell_seconds(nb)
    stale = _missing(outputs, since=t0 - 1)
    if stale:  # checked before the write-back: a failed run leaves the notebook and its record as they were
        raise PipelineError(f"{_rel(notebook)} did not write {', '.join(stale)}, which its rule in the "
                            "Makefile declares as outputs")
    if into is not None:
        _write_if_changed(executed, _normalised(nb, digests))
    else:
        _write_if_changed(notebook, _normalised(nb, digests))
    if into is None:
        stamp = build / f"{name}.done"
        write_bytes_atomic(stamp, (json.dumps(digests, indent=1, sort_keys=True) + "\n").encode())
        _touch([*outputs, stamp])
    return {"ran": True, "seconds": time.time() - t0, "cells": cells, "inputs": digests}


def run_table(entry: str, folder, command: list[str], *, inputs=(), outputs=(), force: bool = False) -> dict:
    """Run ``command`` (which writes the tables of ``folder``) unless the folder's record is current.

    The record (``folder/inputs.json``, :func:`write_record`) holds the hashes of the module entry
    point's import closure and of ``inputs`` (data files, the lock); when they equal the hashes now and
    every output exists, the outputs are only touched.  Otherwise the command runs and, if it
    succeeds, the record is written anew.

    Returns
    -------
    dict
        ``ran``, ``seconds``, ``changed`` (the inputs that differed), ``inputs``.
    """
    folder = Path(folder)
    digests = product_inputs(entry, inputs)
    changed = changed_inputs(recorded_inputs(folder), digests)
    t0 = time.time()
    if not force and not changed and not _missing(outputs):
        _touch(outputs)
        return {"ran": False, "seconds": 0.0, "changed": [], "inputs": digests}
    r = subprocess.run(command)
    if r.returncode:
        raise PipelineError(f"{' '.join(command)} failed (exit status {r.returncode}); {_rel(folder / RECORD)} is "
                            "unchanged")
    missing = _missing(outputs)
    if missing:
        raise PipelineError(f"{' '.join(command)} did not write {', '.join(missing)}")
    write_record(folder, entry, command, digests)
    _touch(outputs)
    return {"ran": True, "seconds": time.time() - t0, "changed": changed, "inputs": digests}


def write_deps(path, notebooks=(), tables=()) -> str:
    """Write the make dependency file of every product (``build/deps.mk``); returns its text.

    ``notebooks``: notebook paths (target: their stamp ``build/notebooks/NAME.done``); ``tables``:
    ``(target, module)`` pairs (the target is a table a module entry point writes).  Each target gets
    the petlab modules of its import closure as prerequisites, and every module an empty rule (a
    deleted module is then no error), as ``gcc -MMD -MP`` writes them.
    """
    lines, modules = [], set()
    items = [(_rel(BUILD / f"{Path(nb).stem}.done"), nb) for nb in notebooks] + list(tables)
    for target, entry in items:
        deps = [_rel(p) for p in library_modules(entry)]
        modules.update(deps)
        lines.append(f"{target}: {' '.join(deps)}")
    text = ("# made by python -m petlab.products.pipeline deps (make includes it): the petlab modules of each "
            "product's import closure\n" + "\n".join(lines) + "\n" + "".join(f"{m}:\n" for m in sorted(modules)))
    write_bytes_atomic(Path(path), text.encode())
    return text


def _report_run(path: str, res: dict) -> None:
    if not res["ran"]:
        print(f"  {path}: up to date ({res['reason']}), not run", flush=True)
        return
    cells = res["cells"]
    slowest = max(range(len(cells)), key=cells.__getitem__) if cells else 0
    print(f"  {path}: {res['seconds']:.1f} s, cells {sum(cells):.1f} s (slowest: cell "
          f"{slowest + 1}, {max(cells, default=0):.1f} s), kernel start-up and papermill "
          f"{res['seconds'] - sum(cells):.1f} s", flush=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m petlab.products.pipeline", description="the steps behind make figures")
    sub = ap.add_subparsers(dest="command", required=True)
    r = sub.add_parser("run", help="execute one notebook in place for its make rule, unless its record is current")
    r.add_argument("notebook")
    r.add_argument("--inputs", nargs="*", default=[], help="data files and the lock the notebook reads")
    r.add_argument("--outputs", nargs="*", default=[], help="files the notebook must write")
    r.add_argument("--kernel", default="petlab")
    r.add_argument("--force", action="store_true", help="run even when the record is current")
    r.add_argument("--into", help="run with PETLAB_OUTPUTS=INTO, the executed copy in INTO/notebooks (make reproduce)")
    t = sub.add_parser("table", help="run COMMAND (after --) to remake a table folder, unless its record is current")
    t.add_argument("--entry", required=True, help="the module the command runs (its import closure is an input)")
    t.add_argument("--folder", required=True, help="the table folder; its record is FOLDER/inputs.json")
    t.add_argument("--inputs", nargs="*", default=[], help="data files and the lock the tables are made from")
    t.add_argument("--outputs", nargs="*", default=[], help="files the command must write")
    t.add_argument("--force", action="store_true", help="run even when the record is current")
    t.add_argument("cmd", nargs=argparse.REMAINDER, help="-- the command")
    d = sub.add_parser("deps", help="write the make dependency file of the products (or print a notebook's modules)")
    d.add_argument("notebooks", nargs="*")
    d.add_argument("--makefile", help="write the rules into this file (build/deps.mk) instead of printing")
    d.add_argument("--table", action="append", default=[], metavar="TARGET=MODULE",
                   help="a table target and the module entry point that writes it")
    sub.add_parser("stale", help="list the committed products whose record differs from their inputs (exit 1 if any)")
    s = sub.add_parser("strip", help="remove outputs and run metadata from notebooks (make clean)")
    s.add_argument("notebooks", nargs="+")
    args = ap.parse_args(argv)
    try:
        if args.command == "run":
            print(f"{'reproduce' if args.into else 'run'} {_rel(args.notebook)}", flush=True)
            res = run_notebook(args.notebook, inputs=args.inputs, outputs=args.outputs, kernel=args.kernel,
                               force=args.force, into=args.into)
            _report_run(_rel(args.notebook), res)
        elif args.command == "table":
            cmd = args.cmd[1:] if args.cmd[:1] == ["--"] else args.cmd
            if not cmd:
                ap.error("table needs a command after --")
            res = run_table(args.entry, args.folder, cmd, inputs=args.inputs, outputs=args.outputs, force=args.force)
            if res["ran"]:
                print(f"  {args.folder}: made in {res['seconds']:.0f} s ({_rel(Path(args.folder) / RECORD)} "
                      f"written; changed: {', '.join(res['changed']) or 'forced'})", flush=True)
            else:
                print(f"  {args.folder}: up to date (its inputs are those {RECORD} names), not run", flush=True)
        elif args.command == "deps":
            if args.makefile:
                tables = [tuple(spec.split("=", 1)) for spec in args.table]
                write_deps(args.makefile, args.notebooks, tables)
            else:
                for nb in args.notebooks:
                    print(f"{_rel(nb)}: {' '.join(_rel(p) for p in library_modules(nb))}")
        elif args.command == "stale":
            stale = stale_products()
            for product, changed in stale.items():
                print(f"{product}: {', '.join(changed)}")
            if not stale:
                print("every product is up to date")
            return 1 if stale else 0
        else:
            changed = [nb for nb in args.notebooks if strip_outputs(nb)]
            print(f"stripped the outputs of {len(changed)} notebook(s)")
    except PipelineError as exc:
        print(f"petlab.products.pipeline: error: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
