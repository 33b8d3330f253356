"""Result files (a contract other tools read) and provenance; every write is atomic.

Files are written to a temporary file in the destination folder and renamed into place
(``os.replace``), so an interrupted run never leaves a truncated file that looks complete.

Provenance comes in two kinds (:func:`provenance`).  A committed artefact (anything under
``data/`` or ``figures/``) records only what its bytes depend on: petlab's version, the numerical
packages' versions and, when ``make figures`` made it, the SHA-256 of its inputs (the notebook's
source, the library modules it uses, the data files it reads, ``environment.lock``), so it changes
exactly when an input does and is the same in any checkout.  Any other output (a CLI run, a sweep
written elsewhere) also records the git commit and whether the tree had uncommitted changes.
"""

from __future__ import annotations

import contextlib
import csv
import hashlib
import io
import json
import os
import subprocess
import tempfile
from importlib import metadata
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # numpy and the simulator load only when a run is written (the pipeline imports this module)
    from .simulate import SimulationResult

__all__ = ["atomic_write", "json_default", "write_bytes_atomic", "provenance", "write_run", "EVENTS_HEADER", "package_versions",
           "INPUTS_ENV"]

EVENTS_HEADER = ("sender", "receiver", "event_step", "event_time", "delay_steps", "arrival_step")
_PACKAGES = ("numpy", "scipy", "cvxpy", "control", "matplotlib")
INPUTS_ENV = "PETLAB_INPUTS"  # set by petlab.products.pipeline for the notebook's kernel: {input path: sha256}


@contextlib.contextmanager
def atomic_write(path, mode: str = "wb"):
    """Open a temporary file beside ``path``; on success rename it onto ``path``.

    On any exception the temporary file is removed and ``path`` is left untouched.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600; give the file the usual permissions
    try:
        with os.fdopen(fd, mode) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def write_bytes_atomic(path, data: bytes) -> None:
    with atomic_write(path, "wb") as fh:
        fh.write(data)


def package_versions() -> dict:
    out = {}
    for name in _PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    return out


def _git(*args: str) -> str | None:
    """Output of ``git args`` in the checkout whose code is running (an editable install), or None.

    The commit a run records is the one of the code that made it, so the checkout is looked up
    from this module's file (reading only); an installed copy lies in no checkout and records none.
    """
    from .paths import checkout

    root = checkout(Path(__file__).parent)
    if root is None or not (root / ".git").exists():
        return None
    try:
        r = subprocess.run(["git", *args], cwd=root, capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    return r.stdout if r.returncode == 0 else None


def _git_commit() -> str | None:
    head = _git("rev-parse", "HEAD")
    return head.strip() or None if head is not None else None


def _git_dirty() -> bool | None:
    """True when tracked files differ from the commit (untracked files do not count)."""
    status = _git("status", "--porcelain", "--untracked-files=no")
    return None if status is None else bool(status.strip())


def is_committed_location(path) -> bool:
    """Whether ``path`` lies in the ``data/`` or ``figures/`` of a petlab checkout (where committed artefacts live),
    or of the folder ``make reproduce`` re-makes them in (``PETLAB_OUTPUTS``, :func:`petlab.paths.output_path`)."""
    from .paths import checkout, output_path

    p = Path(path).resolve()
    root = checkout(_existing_parent(p))
    folders = [root / "data", root / "figures"] if root is not None else []
    folders += [f for f in (output_path("data"), output_path("figures")) if f is not None]
    return any(p == d or d in p.parents for d in folders)


def _existing_parent(p: Path) -> Path:
    """``p`` or its nearest existing parent (an output folder may not exist yet)."""
    while not p.exists() and p != p.parent:
        p = p.parent
    return p


def provenance(out=None) -> dict:
    """What an output was made with: ``petlab_version``, ``packages`` and, under make, ``inputs``.

    ``inputs`` (``{path relative to the checkout: sha256}``) is present when ``petlab.products.pipeline``
    runs the notebook that writes the output (it passes the hashes of the notebook rule's inputs
    in the environment variable ``PETLAB_INPUTS``).  ``out`` is where the output goes: outside
    ``data/`` and ``figures/`` (an output that is not committed) the record also holds
    ``git_commit`` and ``git_dirty``; with ``out=None`` it does not (the safe choice for a
    committed file, which cannot contain its own commit).  No absolute path is ever recorded.
    """
    from . import __version__

    prov = {"petlab_version": __version__, "packages": package_versions()}
    inputs = os.environ.get(INPUTS_ENV)
    if inputs:
        prov["inputs"] = json.loads(inputs)
    if out is not None and not is_committed_location(out):
        prov["git_commit"] = _git_commit()
        prov["git_dirty"] = _git_dirty()
    return prov


def json_default(o):
    """What ``json.dumps`` writes for numpy arrays and scalars and for tuples (its ``default=``).

    Parameters
    ----------
    o : object
        A value the ``json`` module does not know.

    Returns
    -------
    list, float, int or bool

    Raises
    ------
    TypeError
        For anything else (as ``json.dumps`` expects).
    """
    import numpy as np

    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer, np.bool_)):
        return o.item()
    if isinstance(o, tuple):
        return list(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def run_meta(result: SimulationResult, out=None) -> dict:
    """The fully resolved run, as written to ``meta.json`` in ``out`` (see :func:`provenance`)."""
    s = result.system
    p = result.params
    meta = {
        "A": s.A, "B": s.B, "P": s.P, "F": s.F, "alpha": s.alpha, "c": s.c, "c1": s.c1,
        "h": p["sampling_period"], "steps": p["steps"], "horizon": p["horizon"],
        "x0": result.x[0], "edges": s.graph.edge_list(), "strategy": result.strategy,
        "eta": p["eta"], "sigma": p["sigma"], "b": p["b"],
        "delay_bound": p["delay_bound"], "delay_bound_steps": p["delay_bound_steps"],
        "delays": p["delays"], "delay_set_steps": p.get("delay_set_steps"),
        "seed": p["seed"], "faults": p["faults"],
        "summary": result.summary(),
    }
    prov = provenance(out)
    meta["petlab_version"] = prov.pop("petlab_version")
    meta["package_versions"] = prov.pop("packages")
    meta.update(prov)  # git_commit and git_dirty outside data/ and figures/; inputs under make
    return meta


def write_run(result: SimulationResult, out_dir, extra_meta: dict | None = None) -> dict:
    """Write ``meta.json``, ``events.csv`` and ``states.npz`` into ``out_dir`` (atomically each).

    ``events.csv``: one row per (event, neighbour), agents 1-based, initial exchange
    included; ``arrival_step`` is empty for a lost message.  Byte-identical for the same
    config and seed (no timestamps; npz members written with a fixed date).

    All three files are rendered in memory first, so a failure (or Ctrl-C) while they are
    prepared changes nothing on disk; ``meta.json`` is written last and records the SHA-256
    of the two data files (``files``), so a folder whose data files do not match its
    ``meta.json`` (a run interrupted between two renames) can be detected.
    """
    out = Path(out_dir)
    meta = run_meta(result, out)
    if extra_meta:
        meta.update(extra_meta)

    m = result.messages
    buf = io.StringIO()
    wr = csv.writer(buf, lineterminator="\n")
    wr.writerow(EVENTS_HEADER)
    h = result.h
    for s_, r_, e_, d_, a_ in zip(m["sender"], m["receiver"], m["event_step"], m["delay_steps"], m["arrival_step"]):
        wr.writerow([int(s_), int(r_), int(e_), repr(round(float(e_) * h, 12)), int(d_), "" if a_ < 0 else int(a_)])
    data = {
        "events.csv": buf.getvalue().encode(),
        "states.npz": _npz_bytes(
            t=result.t, x=result.x, delta=result.delta, threshold=result.threshold, triggered=result.triggered,
            V=result.V, disagreement=result.disagreement,
        ),
    }
    meta["files"] = {name: hashlib.sha256(blob).hexdigest() for name, blob in data.items()}
    text = json.dumps(meta, indent=2, sort_keys=True, default=json_default) + "\n"

    out.mkdir(parents=True, exist_ok=True)
    for name, blob in data.items():
        write_bytes_atomic(out / name, blob)
    write_bytes_atomic(out / "meta.json", text.encode())
    return meta


def _npz_bytes(**arrays) -> bytes:
    """An uncompressed .npz with fixed member timestamps (np.savez stamps the current time)."""
    import zipfile

    import numpy as np

    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_STORED) as zf:
        for name, arr in arrays.items():
            info = zipfile.ZipInfo(f"{name}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            member = io.BytesIO()
            np.lib.format.write_array(member, np.ascontiguousarray(arr), allow_pickle=False)
            zf.writestr(info, member.getvalue())
    return buf.getvalue()
