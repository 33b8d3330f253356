"""``make figures``: run one notebook headless, deterministically, and record what it was made from.

The Makefile has one rule per notebook, from its inputs (the notebook, the data files it reads,
``environment.lock``, and the petlab modules it uses) to its outputs (figures, tables, a stamp).
Each recipe calls ``python -m petlab.products.pipeline run NOTEBOOK --inputs ... --outputs ...``, which

1. finds the petlab modules the notebook uses (:func:`library_modules`: the names its code takes
   from petlab, and what their modules import, read from the sources without running them),
   hashes every input (:func:`input_digests`) and hands the hashes to the kernel in
   ``PETLAB_INPUTS``, so that :func:`petlab.io.provenance` records them in the files it writes;
2. executes a copy of the notebook with papermill in ``build/notebooks/`` (a failed run leaves the
   committed notebook untouched and the failed copy there to read);
3. strips what changes from run to run (times, durations, widget ids), adds the input hashes to
   ``metadata.petlab`` and writes the notebook back in place only if a byte changed;
4. checks that every declared output was written, writes ``build/notebooks/NAME.d`` (the library
   prerequisites of the stamp, read by the Makefile, as ``gcc -MMD -MP`` does for headers) and the
   stamp ``build/notebooks/NAME.done``, and touches the outputs, so that none is older than the
   notebook written after them.
"""

from __future__ import annotations

import argparse
import ast
import hashlib
import importlib
import json
import os
import sys
import time
from pathlib import Path

from .._validate import PetlabError
from ..io import INPUTS_ENV, write_bytes_atomic
from ..paths import NOTEBOOKS, ROOT

__all__ = ["notebook_paths", "library_modules", "input_digests", "source_digest", "normalise_notebook",
           "run_notebook", "strip_outputs", "PipelineError", "BUILD", "SAVE_ENV", "main"]

BUILD = ROOT / "build" / "notebooks"  # untracked (.gitignore): executed copies, stamps, dependency files
SAVE_ENV = "PETLAB_SAVE"  # "0" turns off every file a notebook writes (the test suite sets it for nbval)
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


def _imports_of(module: str) -> set[str]:
    """The petlab modules that ``module``'s source imports, at the top or inside functions."""
    path = _module_file(module)
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found = set()
    for node in _walk_runtime(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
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


def library_modules(notebook) -> list[Path]:
    """The petlab source files a notebook's results depend on, sorted.

    The modules whose names the notebook's code uses, closed over what those modules import
    (also lazily, inside functions) and over the packages that contain them.  ``petlab/__init__.py``
    counts (every ``import petlab`` runs it) but is not followed: it re-exports every module, and
    following it would make every notebook depend on all of them.
    """
    nb = json.loads(Path(notebook).read_text())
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
        cmd = cell.get("metadata", {})
        cmd.pop("execution", None)
        if "papermill" in cmd:
            for k in _VOLATILE_PAPERMILL:
                cmd["papermill"].pop(k, None)
            if not cmd["papermill"]:
                cmd.pop("papermill")
    return (json.dumps(nb, indent=1, sort_keys=True, ensure_ascii=False) + "\n").encode()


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


def _execute(notebook: Path, executed: Path, kernel: str, inputs: dict) -> None:
    # jsonschema (imported by nbformat) loads an IRI grammar it needs only for "format" checks that a
    # notebook schema does not use: 0.8 s per notebook.  Without the module it skips those checks.
    sys.modules.setdefault("rfc3987_syntax", None)
    import papermill as pm

    saved = {k: os.environ.get(k) for k in (INPUTS_ENV, SAVE_ENV, "MPLBACKEND")}
    os.environ.update({INPUTS_ENV: json.dumps(inputs, sort_keys=True), "MPLBACKEND": "agg"})
    os.environ.pop(SAVE_ENV, None)  # make figures always writes the outputs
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


def run_notebook(notebook, *, inputs=(), outputs=(), kernel: str = "petlab", build: Path = BUILD) -> dict:
    """Execute ``notebook`` for its make rule; returns timings (``seconds``, ``cells``) and ``inputs``.

    ``inputs``: the rule's data files and lock (the notebook and its library modules are added);
    ``outputs``: the files the notebook must write.  Raises :class:`PipelineError` when the
    notebook fails or an output was not written.
    """
    notebook = Path(notebook).resolve()
    build = Path(build)
    build.mkdir(parents=True, exist_ok=True)
    name = notebook.stem
    library = library_modules(notebook)
    digests = input_digests([notebook, *map(Path, inputs), *library])
    executed = build / f"{name}.ipynb"
    t0 = time.time()
    _execute(notebook, executed, kernel, digests)
    nb = json.loads(executed.read_text())
    cells = _cell_seconds(nb)
    _write_if_changed(notebook, _normalised(nb, digests))

    stale = [str(o) for o in outputs if not Path(o).is_file() or Path(o).stat().st_mtime < t0 - 1]
    if stale:
        raise PipelineError(f"{_rel(notebook)} did not write {', '.join(stale)}, which its rule in the "
                            "Makefile declares as outputs")
    stamp = build / f"{name}.done"
    deps = " ".join(_rel(p) for p in library)
    write_bytes_atomic(build / f"{name}.d", (f"{_rel(stamp)}: {deps}\n" + "".join(
        f"{_rel(p)}:\n" for p in library)).encode())  # an empty rule per module: a deleted module is no error
    write_bytes_atomic(stamp, (json.dumps(digests, indent=1, sort_keys=True) + "\n").encode())
    for target in [*outputs, stamp]:
        os.utime(target)  # after the notebook: no target is older than a prerequisite it was written before
    return {"seconds": time.time() - t0, "cells": cells, "inputs": digests}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m petlab.products.pipeline", description="the steps behind make figures")
    sub = ap.add_subparsers(dest="command", required=True)
    r = sub.add_parser("run", help="execute one notebook in place for its make rule (see the Makefile)")
    r.add_argument("notebook")
    r.add_argument("--inputs", nargs="*", default=[], help="data files and the lock the notebook reads")
    r.add_argument("--outputs", nargs="*", default=[], help="files the notebook must write")
    r.add_argument("--kernel", default="petlab")
    d = sub.add_parser("deps", help="print the petlab modules a notebook uses")
    d.add_argument("notebooks", nargs="+")
    s = sub.add_parser("strip", help="remove outputs and run metadata from notebooks (make clean)")
    s.add_argument("notebooks", nargs="+")
    args = ap.parse_args(argv)
    if args.command == "run":
        print(f"run {_rel(args.notebook)}", flush=True)
        try:
            res = run_notebook(args.notebook, inputs=args.inputs, outputs=args.outputs, kernel=args.kernel)
        except PipelineError as exc:
            print(f"petlab.products.pipeline: error: {exc}", file=sys.stderr)
            return 1
        cells = res["cells"]
        slowest = max(range(len(cells)), key=cells.__getitem__) if cells else 0
        print(f"  {_rel(args.notebook)}: {res['seconds']:.1f} s, cells {sum(cells):.1f} s (slowest: cell "
              f"{slowest + 1}, {max(cells, default=0):.1f} s), kernel start-up and papermill "
              f"{res['seconds'] - sum(cells):.1f} s", flush=True)
    elif args.command == "deps":
        for nb in args.notebooks:
            print(f"{_rel(nb)}: {' '.join(_rel(p) for p in library_modules(nb))}")
    else:
        changed = [nb for nb in args.notebooks if strip_outputs(nb)]
        print(f"stripped the outputs of {len(changed)} notebook(s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
