"""``make reproduce``: re-make every product on this machine and compare it with the committed one.

Every product — the three computed tables (the atlas, the comparison, the certificates) and every
notebook — is re-made into a scratch folder, ``build/reproduce/LABEL/`` (``PETLAB_OUTPUTS``: the
products read and write its ``data/`` and ``figures/``; the committed files are never touched), in the
order the Makefile would make them, :data:`JOBS` at a time.  Then each is compared with the committed
one, quantity by quantity, at the tolerances of the precision policy (:mod:`petlab.precision`):

* tables (CSV) column by column, a number against a number with :func:`petlab.precision.agree` (the
  quantity's relative tolerance plus half a unit in the last written place of each side), counts,
  words and decisions exactly;
* ``meta.json`` files value by value (their provenance — input hashes, file hashes — is not a result);
* notebooks by the outputs nbval compares (the ``# NBVAL_CHECK_OUTPUT`` cells, sanitised as
  ``notebooks/sanitize.cfg`` says), text against text with :func:`petlab.precision.agree_text`;
* the reproduction report (``figures/reproduction.md``) line by line, as text;
* figures by the data they plot: the drawing operators of each PDF (coordinates in points, to
  :data:`PDF_ATOL`); the PNGs are rasters of the same drawings and are not compared.

The tolerance of a quantity is :data:`petlab.precision.MEASURED_RTOL` unless :data:`TOLERANCES` states
another, measured (``benchmarks/precision_probe.py``) and explained there.  A quantity declared a
*reported* (the value a stopped local search reached, the largest ratio an attack found, a solver's margin
at its own tolerance: numbers that depend on the machine beyond any useful tolerance, while what is decided
from them does not) is reported with its difference but not judged; its decisions are compared exactly.

The report — one row per quantity: product, quantity, committed, here, verdict — is
``build/reproduce/LABEL/report.csv`` and ``report.md``; the exit status is 1 when a quantity differs
beyond the policy or a product is missing.  It is what a reader attaches to a bug report.
"""

from __future__ import annotations

import argparse
import configparser
import csv
import fnmatch
import io
import json
import math
import os
import re
import shutil
import subprocess
import sys
import threading
import time
import zlib
from dataclasses import dataclass
from pathlib import Path

from ..paths import OUTPUTS_ENV, ROOT
from ..precision import MEASURED_RTOL, agree, agree_text

__all__ = ["Tolerance", "TOLERANCES", "TEXT_TOLERANCES", "TEXT_TABLES", "Job", "jobs", "run_jobs", "compare_tree", "write_report", "main",
           "SCRATCH", "PDF_ATOL", "JOBS"]

#: Where the products are re-made (``build/reproduce/LABEL``); untracked.
SCRATCH = ROOT / "build" / "reproduce"
#: Products made at the same time (two cores: as ``make -j2``).
JOBS = int(os.environ.get("PETLAB_REPRODUCE_JOBS", "0")) or max(1, min(2, os.cpu_count() or 1))
#: Coordinates of two PDF drawings agree to this many points (1/72 inch): far below what a reader sees.
PDF_ATOL = 1e-3
#: The source data a product reads from ``data/`` (copied into the scratch folder; everything else is made there).
SOURCE_DATA = ("data/paper_example.toml", "data/sweep_example.toml")
#: Provenance in a meta.json: what the files were made from, not what they say.
PROVENANCE_KEYS = {"inputs", "files", "sha256", "git_commit", "git_dirty", "provenance_inputs", "keys"}


@dataclass(frozen=True)
class Tolerance:
    """How a quantity of a product may differ between machines.

    Attributes
    ----------
    path, column : str
        ``fnmatch`` patterns of the file (relative to the repository) and the column (or JSON key path).
    rtol : float
        Relative tolerance (half a unit in the last written place is added by :func:`petlab.precision.agree`).
    reported : bool
        The quantity's value depends on the machine (a search outcome, a solver's margin): reported, not judged.
    why : str
        The measurement behind it.
    """

    path: str
    column: str
    rtol: float = MEASURED_RTOL
    reported: bool = False
    why: str = ""


#: Why the comparison's runs have tolerances: their broadcasts are counts of decisions.
_EVENTS_WHY = (
    "a run's broadcasts count trigger decisions, and a threshold crossed within round-off flips one, after which "
    "the run continues elsewhere: a rule that fires at most samples (chattering) or a loop that amplifies its "
    "design's round-off (the unstable-3 system) moves between machines; measured: between the machine that wrote "
    "the committed comparison and this one, 10 runs of 6600 (single-integrator, dynamic, θ = 0.03162, σ = 0.001, "
    "broadcasting at 55 % of the samples) moved by up to 0.39 % in broadcasts and 2.4 % in disagreement; under "
    "imitated machines the unstable-3 runs by up to 0.22 % and 3.9 %")

_DESIGN = ("alpha_max", "c", "gamma", "lambda_min_P", "kappa_P", "P", "beta", "design_factor", "floor_at_design",
           "slope_min", "slope_eta_*", "slope_etadel_*", "h_eta_*", "h_etadel_*", "b_eta_*", "b_etadel_*",
           "p_etadel_*", "beta_over_open_loop", "coupling_ratio", "P_scale")
_SDP_BOUNDS = ("rate", "lam", "V_inf", "pair_bound", "intersample_bound", "ultimate_disagreement", "sigma_max",
               "sigma_bracket_high", "eta", "sigma", "strategy")
_TRADEOFF_RUNS = ("broadcasts_*", "final_*", "mean_*", "delayed_*")

#: The quantities whose tolerance is not :data:`petlab.precision.MEASURED_RTOL`, with the measurement behind each
#: (``benchmarks/precision_probe.py``: OpenBLAS's SSE, AVX and AVX2 kernels, the kernel compiled without FMA; and the
#: tables the machine that wrote them committed, against this one's).
TOLERANCES = (
    *(Tolerance("data/atlas/atlas.csv", col, reported=True, why=(
        "the design of a system that is not Hurwitz is a Nelder-Mead search stopped at 2000 evaluations (the design "
        "factor is an upper bound on its infimum); on the 30 random systems it stops elsewhere on another machine "
        "(up to 6 % in the design factor, more in the slopes at the grid's best (h, p, b)); its decisions "
        "(eta_exists, eta_exists_finite) and the closed-form bounds were the same on every machine imitated"))
      for col in _DESIGN),
    *(Tolerance("data/atlas/atlas.csv", col, rtol=1e-4, why=(
        "κ_LMI, the optimum of an SDP (cvxpy, Clarabel), and the bound it gives: up to 5.1e-6 relative between the "
        "machine that wrote the committed atlas and this one")) for col in ("kappa_lmi_lower", "slope_lower_bound")),
    *(Tolerance("data/certificates/*.csv", col, rtol=2e-3, why=(
        "numbers of the SDP solver (Clarabel) and quantities computed from its solution (the bounds, σ_max, the η of "
        "a target): up to 4.4e-4 relative between the machine that wrote the committed tables and this one")) for col in
      _SDP_BOUNDS),
    Tolerance("data/certificates/*.csv", "margin_*", reported=True, why=(
        "the smallest eigenvalues of the re-checked LMIs, at the solver's tolerance (about 1e-7): up to 12 % apart "
        "between two machines; what is decided from them (each at least margin_required, the status) is exact")),
    Tolerance("data/certificates/*.csv", "message", rtol=0.25, why=(
        "the message prints the certificate's bounds and its smallest LMI margin, which moves by up to 12 % between two "
        "machines (see margin_*); its words (the status, the rule, the storages) are exact")),
    Tolerance("data/certificates/*.csv", "attack_max*", reported=True, why=(
        "the largest ratio an attack found, a search by simulation from the certificate's worst directions, which "
        "move with its solution: 0.966 on one machine, 0.990 on another; attack_held (the bound held) is exact")),
    *(Tolerance("data/certificates/tradeoff*.csv", col, rtol=0.15, why=(
        "simulations at the η chosen from a certified bound (η = 0.98·D²/B₁ to 4 digits, which moves with the "
        "solver's numbers): their broadcasts and disagreements moved by up to 5.4 % between two machines")) for col in
      _TRADEOFF_RUNS),
    *(Tolerance("data/comparison/*.csv", col, rtol=rtol, why=_EVENTS_WHY)
      for col, rtol in (("broadcast*", 0.02), ("ci_*", 0.02), ("*disagreement*", 0.1), ("quality_*", 0.1),
                        ("level", 0.1))),
)

_SDP_WHY = ("lines that print certificates: the solver's numbers (4.4e-4), its margins (12 %) and the attacks' "
            "largest ratios (2.4 %), as measured between two machines")

#: Tolerances of lines of text (notebook outputs, the report) that print the quantities above:
#: ``(file pattern, a regular expression the committed line matches, rtol, why)``.
TEXT_TOLERANCES = (
    ("notebooks/13_rule_comparison.ipynb", r".", 0.1, _EVENTS_WHY),
    ("data/reproduction/claims.csv", r"broadcasts to reach", 0.1, _EVENTS_WHY),
    ("figures/reproduction.md", r"broadcasts to reach", 0.1, _EVENTS_WHY),
    ("notebooks/14_certificate.ipynb", r".", 0.25, _SDP_WHY),
    ("data/reproduction/claims.csv", r"LMI margin|certif", 0.25, _SDP_WHY),
    ("figures/reproduction.md", r"LMI margin|certif", 0.25, _SDP_WHY),
)


def _text_rtol(path: str, line: str) -> tuple[float, str]:
    for pattern, rx, rtol, why in TEXT_TOLERANCES:
        if fnmatch.fnmatch(path, pattern) and re.search(rx, line):
            return rtol, why
    return MEASURED_RTOL, ""


def _compare_lines(rel: str, quantity: str, a: str, b: str) -> Row:
    """Two texts line by line (the same number of lines), each at its tolerance."""
    la, lb = a.splitlines(), b.splitlines()
    if len(la) != len(lb):
        return Row(rel, quantity, f"{len(la)} lines", f"{len(lb)} lines", "differs", "the number of lines differs")
    worst = None
    for x, y in zip(la, lb):
        if x == y:
            continue
        rtol, why = _text_rtol(rel, x)
        ok, what = agree_text(x, y, rtol)
        if not ok:
            return Row(rel, quantity, x, y, "differs", what + (f" (rtol {rtol:g})" if what != "the words differ" else ""))
        worst = worst or (x, y, rtol, why)
    if worst is None:
        return Row(rel, quantity, "", "", "identical")
    x, y, rtol, why = worst
    return Row(rel, quantity, x, y, "within tolerance", f"rtol {rtol:g}" + (f": {why}" if why else ""))


def _tolerance(path: str, column: str) -> Tolerance:
    for t in TOLERANCES:
        if fnmatch.fnmatch(path, t.path) and fnmatch.fnmatch(column, t.column):
            return t
    return Tolerance(path, column)


# ------------------------------------------------------------------------------------------------
# re-making the products
# ------------------------------------------------------------------------------------------------
@dataclass
class Job:
    """One product to re-make: a command, the products it waits for."""

    name: str
    command: list[str]
    after: tuple = ()
    seconds: float = 0.0
    status: str = "pending"
    log: str = ""


NOTEBOOK_AFTER = {"05_paper_example": ("10_sweeps",), "06_explanatory_figures": ("05_paper_example",),
                  "07_reproduction_report": ("atlas", "comparison", "certificates"), "12_certificate_atlas": ("atlas",),
                  "13_rule_comparison": ("comparison",), "14_certificate": ("certificates", "comparison")}


def jobs(out: Path, only=None) -> list[Job]:
    """The products' jobs into ``out`` (its data/, figures/, notebooks/), the longest chains first (the certificates,
    then the atlas, the comparison and the sweeps; each table before the notebooks that read it)."""
    from .pipeline import notebook_paths

    py = sys.executable
    tables = [
        Job("atlas", [py, "-m", "petlab.products.atlas", "--out", str(out / "data" / "atlas" / "atlas.csv")]),
        Job("comparison", [py, "-m", "petlab.products.compare", "--workers", "1", "--out", str(out / "data" / "comparison"),
                           "--batches", str(out / "batches")]),
        Job("certificates", [py, "-m", "petlab.products.certificate_tables", str(out / "data" / "certificates")]),
    ]
    nbs = [Job(nb.stem, [py, "-m", "petlab.products.pipeline", "run", str(nb), "--into", str(out)],
               after=NOTEBOOK_AFTER.get(nb.stem, ())) for nb in notebook_paths()]
    order = {"certificates": 0, "atlas": 1, "comparison": 2, "10_sweeps": 3}  # the longest chains first
    out_jobs = sorted(tables + nbs, key=lambda j: order.get(j.name, 10))
    if only:
        keep = set()
        for sel in only:
            keep |= {j.name for j in out_jobs if sel == j.name or (sel == "tables" and j in tables)
                     or (sel == "notebooks" and j in nbs)}
        out_jobs = [j for j in out_jobs if j.name in keep]
        names = {j.name for j in out_jobs}
        for j in out_jobs:
            j.after = tuple(a for a in j.after if a in names)
    return out_jobs


def _prepare(out: Path) -> None:
    """A fresh scratch tree: the source data copied in, every product folder empty."""
    for sub in ("data", "figures", "notebooks", "batches"):
        shutil.rmtree(out / sub, ignore_errors=True)
    for rel in SOURCE_DATA:
        src = ROOT / rel
        if src.exists():
            (out / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(src.resolve(), out / rel)


def run_jobs(job_list: list[Job], out: Path, workers: int = JOBS, log=print) -> float:
    """Run the jobs, ``workers`` at a time, each after the ones it waits for; returns the wall time."""
    env = {**os.environ, OUTPUTS_ENV: str(out), "MPLBACKEND": "agg", "PYTHONHASHSEED": "0"}
    env.pop("PETLAB_SAVE", None)
    lock = threading.Condition()
    t0 = time.time()
    logs = out / "logs"
    logs.mkdir(parents=True, exist_ok=True)

    def ready(j):
        return j.status == "pending" and all(d.status == "done" for d in job_list if d.name in j.after)

    def blocked(j):
        return any(d.status == "failed" for d in job_list if d.name in j.after)

    def worker():
        while True:
            with lock:
                while True:
                    for j in job_list:
                        if j.status == "pending" and blocked(j):
                            j.status = "failed"
                            j.log = "not run: a product it reads failed"
                            lock.notify_all()
                    todo = [j for j in job_list if ready(j)]
                    if todo or all(j.status in ("done", "failed") for j in job_list):
                        break
                    lock.wait()
                if not todo:
                    return
                job = todo[0]
                job.status = "running"
            t = time.time()
            with open(logs / f"{job.name}.log", "w") as fh:
                r = subprocess.run(job.command, cwd=ROOT, env=env, stdout=fh, stderr=subprocess.STDOUT)
            with lock:
                job.seconds = time.time() - t
                job.status = "done" if r.returncode == 0 else "failed"
                if r.returncode:
                    job.log = f"exit status {r.returncode}; see {(logs / f'{job.name}.log').relative_to(ROOT)}"
                log(f"  {job.name}: {job.status} in {job.seconds:.0f} s" + (f" ({job.log})" if job.log else ""))
                lock.notify_all()

    threads = [threading.Thread(target=worker) for _ in range(max(1, workers))]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    return time.time() - t0


# ------------------------------------------------------------------------------------------------
# comparing
# ------------------------------------------------------------------------------------------------
@dataclass
class Row:
    """One line of the report."""

    product: str
    quantity: str
    committed: str
    here: str
    verdict: str  # identical | within tolerance | differs | missing | reported | not compared
    note: str = ""


def _cell(v) -> str:
    return "" if v is None else str(v)


def _read_csv(path: Path) -> tuple[list[str], list[dict]]:
    with open(path, newline="") as fh:
        r = csv.DictReader(fh)
        return list(r.fieldnames or []), list(r)


def _numeric(s: str) -> bool:
    try:
        float(s)
        return True
    except ValueError:
        return False


def _relative_difference(a: str, b: str) -> float:
    try:
        x, y = float(a), float(b)
    except ValueError:
        return math.inf
    if x == y or (math.isnan(x) and math.isnan(y)):
        return 0.0
    scale = max(abs(x), abs(y))
    return abs(x - y) / scale if scale and math.isfinite(scale) else math.inf


def compare_csv(rel: str, committed: Path, here: Path) -> list[Row]:
    """Column by column: one row per column (its worst cell), ``identical`` when every cell is."""
    cols_a, rows_a = _read_csv(committed)
    cols_b, rows_b = _read_csv(here)
    if cols_a != cols_b:
        return [Row(rel, "columns", ",".join(cols_a), ",".join(cols_b), "differs", "the columns differ")]
    if len(rows_a) != len(rows_b):
        return [Row(rel, "rows", str(len(rows_a)), str(len(rows_b)), "differs", "the number of rows differs")]
    out = []
    for col in cols_a:
        diffs = []  # (beyond the tolerance, relative difference, committed, here, tolerance)
        for ra, rb in zip(rows_a, rows_b):
            a, b = ra[col], rb[col]
            if a != b:
                tol = _tolerance(rel, col)
                same = tol.reported or agree(a, b, tol.rtol) or (not _numeric(a) and agree_text(a, b, tol.rtol)[0])
                diffs.append((not same, _relative_difference(a, b), a, b, tol))
        if not diffs:
            out.append(Row(rel, col, "", "", "identical"))
            continue
        bad, d, a, b, tol = max(diffs, key=lambda x: (x[0], x[1]))
        n_bad = sum(x[0] for x in diffs)
        if n_bad:
            verdict, note = "differs", f"{n_bad} of {len(rows_a)} cells beyond rtol {tol.rtol:g}"
        elif tol.reported:
            verdict, note = "reported", (f"{len(diffs)} of {len(rows_a)} cells differ (largest relative "
                                               f"difference {d:.2g}): {tol.why}")
        else:
            verdict, note = "within tolerance", (f"{len(diffs)} of {len(rows_a)} cells differ, largest relative "
                                                 f"difference {d:.2g} (rtol {tol.rtol:g})")
        out.append(Row(rel, col, a, b, verdict, note))
    return out


def _flatten(obj, prefix="") -> dict:
    out = {}
    if isinstance(obj, dict):
        for k, v in obj.items():
            if k in PROVENANCE_KEYS:
                continue
            out.update(_flatten(v, f"{prefix}.{k}" if prefix else str(k)))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            out.update(_flatten(v, f"{prefix}[{i}]"))
    else:
        out[prefix] = json.dumps(obj)
    return out


def compare_json(rel: str, committed: Path, here: Path) -> list[Row]:
    """Value by value (provenance skipped): one row for the file, or one per differing value."""
    a = _flatten(json.loads(committed.read_text()))
    b = _flatten(json.loads(here.read_text()))
    out = []
    for key in sorted(set(a) | set(b)):
        va, vb = a.get(key), b.get(key)
        if va == vb:
            continue
        if va is None or vb is None:
            out.append(Row(rel, key, _cell(va), _cell(vb), "differs", "present on one side only"))
            continue
        tol = _tolerance(rel, key)
        ok = tol.reported or agree(va, vb, tol.rtol) or agree_text(va, vb, tol.rtol)[0]
        out.append(Row(rel, key, va, vb, "differs" if not ok else "reported" if tol.reported else "within tolerance"))
    return out or [Row(rel, "every value", "", "", "identical")]


def _sanitisers():
    cfg = configparser.ConfigParser()
    cfg.read(ROOT / "notebooks" / "sanitize.cfg")
    return [(re.compile(cfg[s]["regex"]), cfg[s]["replace"]) for s in cfg.sections()]


def _checked_outputs(path: Path) -> list[str]:
    nb = json.loads(path.read_text())
    subs = _sanitisers()
    out = []
    for cell in (c for c in nb["cells"] if c["cell_type"] == "code"):
        src = "".join(cell["source"]) if isinstance(cell["source"], list) else cell["source"]
        if "NBVAL_CHECK_OUTPUT" not in src:
            out.append(None)
            continue
        texts = []
        for o in cell.get("outputs", []):
            t = o.get("text", "") if o.get("output_type") == "stream" else o.get("data", {}).get("text/plain", "")
            t = "".join(t) if isinstance(t, list) else t
            for rx, rep in subs:
                t = rx.sub(rep, t)
            texts.append(t)
        out.append("".join(texts))
    return out


def compare_notebook(rel: str, committed: Path, here: Path) -> list[Row]:
    """The outputs nbval compares, cell by cell (sanitised), as text."""
    a, b = _checked_outputs(committed), _checked_outputs(here)
    if len(a) != len(b):
        return [Row(rel, "cells", str(len(a)), str(len(b)), "differs", "the number of code cells differs")]
    return [_compare_lines(rel, f"cell {k}", ta, tb) for k, (ta, tb) in enumerate(zip(a, b)) if ta is not None]


def compare_text(rel: str, committed: Path, here: Path) -> list[Row]:
    """Line by line: numbers at the policy's tolerance (or the line's, :data:`TEXT_TOLERANCES`), words exactly."""
    a, b = committed.read_text().splitlines(), here.read_text().splitlines()
    if len(a) != len(b):
        return [Row(rel, "lines", str(len(a)), str(len(b)), "differs", "the number of lines differs")]
    rows = [_compare_lines(rel, f"line {k + 1}", la, lb) for k, (la, lb) in enumerate(zip(a, b)) if la != lb]
    return rows or [Row(rel, "every line", "", "", "identical")]


_PDF_STREAM = re.compile(rb"stream\r?\n(.*?)\r?\nendstream", re.S)
_PDF_TOKEN = re.compile(rb"-?\d*\.\d+|-?\d+|[^\s\d.-]+|\S")


def _pdf_tokens(path: Path) -> list[bytes]:
    data = path.read_bytes()
    tokens = []
    for s in _PDF_STREAM.findall(data):
        try:
            s = zlib.decompress(s)
        except zlib.error:
            pass
        tokens += _PDF_TOKEN.findall(s)
    return tokens


def compare_pdf(rel: str, committed: Path, here: Path) -> list[Row]:
    """The drawing operators of two PDFs: the same operators, coordinates within :data:`PDF_ATOL` points."""
    a, b = _pdf_tokens(committed), _pdf_tokens(here)
    if a == b:
        return [Row(rel, "drawing", "", "", "identical")]
    if len(a) != len(b):
        return [Row(rel, "drawing", f"{len(a)} tokens", f"{len(b)} tokens", "differs",
                    "the drawings differ in their operators (another number of points or marks)")]
    worst, first = 0.0, None
    for ta, tb in zip(a, b):
        if ta == tb:
            continue
        try:
            d = abs(float(ta) - float(tb))
        except ValueError:
            return [Row(rel, "drawing", ta.decode(errors="replace"), tb.decode(errors="replace"), "differs",
                        "the drawings differ in an operator")]
        if d > worst:
            worst, first = d, (ta.decode(), tb.decode())
    verdict = "within tolerance" if worst <= PDF_ATOL else "differs"
    return [Row(rel, "drawing", first[0], first[1], verdict, f"largest coordinate difference {worst:.2g} pt "
                f"(tolerance {PDF_ATOL:g} pt)")]


def _committed_products() -> list[str]:
    r = subprocess.run(["git", "ls-files", "data", "figures", "notebooks"], cwd=ROOT, capture_output=True, text=True)
    files = r.stdout.split() if r.returncode == 0 else []
    skip = ("data/bench/", "data/mutation/", "data/sweeps/.gitignore")
    return [f for f in files if not f.startswith(skip) and not f.endswith(("README.md", ".toml", "sanitize.cfg",
                                                                           "inputs.json", "inputs.sha256"))
            and (not f.startswith("notebooks/") or re.match(r"notebooks/\d\d_.*\.ipynb$", f))]


def compare_tree(out: Path, products=None) -> list[Row]:
    """Compare every committed product with its counterpart under ``out`` (``products``: some file paths)."""
    rows = []
    for rel in products or _committed_products():
        committed = ROOT / rel
        here = out / rel
        if rel.endswith(".png"):
            rows.append(Row(rel, "image", "", "", "not compared", "a raster of the PDF beside it, which is compared"))
            continue
        if Path(rel).name in TIMINGS:
            rows.append(Row(rel, "wall times", "", "", "not compared", "timings, not results (petlab.precision)"))
            continue
        if not here.exists():
            rows.append(Row(rel, "file", "present", "missing", "missing", "the product was not made"))
            continue
        if committed.read_bytes() == here.read_bytes():
            rows.append(Row(rel, "file", "", "", "identical", "byte for byte"))
            continue
        kind = {".csv": compare_csv, ".json": compare_json, ".ipynb": compare_notebook, ".md": compare_text,
                ".pdf": compare_pdf}.get(Path(rel).suffix)
        if rel in TEXT_TABLES:
            kind = compare_text
        if kind is None:
            rows.append(Row(rel, "file", "", "", "differs", "bytes differ and no comparison is defined"))
        else:
            rows += kind(rel, committed, here)
    return rows


#: Files of wall times kept apart from the results: not compared.
TIMINGS = ("timings.csv",)
#: Tables whose cells are sentences (the report's claims): compared line by line, as text.
TEXT_TABLES = ("data/reproduction/claims.csv",)
FAILING = ("differs", "missing")


def write_report(rows: list[Row], out: Path, jobs_run=(), wall: float | None = None, label: str = "here") -> dict:
    """Write ``report.csv`` (every row) and ``report.md`` (the summary and every row not identical)."""
    import platform

    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(("product", "quantity", "committed", label, "verdict", "note"))
    for r in rows:
        w.writerow((r.product, r.quantity, r.committed, r.here, r.verdict, r.note))
    (out / "report.csv").write_text(buf.getvalue())
    counts = {}
    for r in rows:
        counts[r.verdict] = counts.get(r.verdict, 0) + 1
    files = sorted({r.product for r in rows})
    failed_files = sorted({r.product for r in rows if r.verdict in FAILING})
    env = {k: os.environ[k] for k in ("OPENBLAS_CORETYPE", "NUMBA_CPU_NAME") if k in os.environ}
    lines = [
        f"# make reproduce: {label}", "",
        f"Every product re-made on this machine ({platform.machine()}, {os.cpu_count()} CPUs"
        + (", " + ", ".join(f"{k}={v}" for k, v in env.items()) if env else "") + ") into "
        f"`{out.relative_to(ROOT) if out.is_relative_to(ROOT) else out}` and compared with the committed one at the "
        "precision policy's tolerances (`petlab/precision.py`, `petlab/products/reproduce.py`).", "",
        f"**{'FAIL' if failed_files else 'PASS'}**: {len(files)} files, {len(rows)} quantities: "
        + ", ".join(f"{v} {k}" for k, v in sorted(counts.items())) + ".", "",
    ]
    if jobs_run:
        lines += ["| product | made in | status |", "|---|---|---|"]
        lines += [f"| {j.name} | {j.seconds:.0f} s | {j.status}{' — ' + j.log if j.log else ''} |" for j in jobs_run]
        lines += ["", f"Wall time: {wall:.0f} s." if wall is not None else "", ""]
    lines += ["| product | quantity | committed | here | verdict | note |", "|---|---|---|---|---|---|"]
    for r in rows:
        if r.verdict != "identical":
            cells = (r.product, r.quantity, r.committed[:80], r.here[:80], r.verdict, r.note)
            lines.append("| " + " | ".join(str(c).replace("|", "\\|").replace("\n", " ") for c in cells) + " |")
    (out / "report.md").write_text("\n".join(lines) + "\n")
    return {"files": len(files), "quantities": len(rows), "counts": counts, "failed": failed_files}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m petlab.products.reproduce", description=__doc__.split("\n")[0])
    ap.add_argument("--label", default="here", help="the scratch folder build/reproduce/LABEL (default here)")
    ap.add_argument("--only", nargs="*", help="some products: names (atlas, comparison, certificates, 05_paper_example, "
                                              "…), 'tables' or 'notebooks'; the rest is not compared")
    ap.add_argument("--compare-only", action="store_true", help="compare what is already in the scratch folder")
    ap.add_argument("--jobs", type=int, default=JOBS, help=f"products made at the same time (default {JOBS})")
    args = ap.parse_args(argv)
    out = SCRATCH / args.label
    out.mkdir(parents=True, exist_ok=True)
    job_list, wall = [], None
    if not args.compare_only:
        job_list = jobs(out, args.only)
        _prepare(out)
        print(f"make reproduce: {len(job_list)} products into {out.relative_to(ROOT)}, {args.jobs} at a time", flush=True)
        wall = run_jobs(job_list, out, workers=args.jobs)
    products = None
    if args.only:
        names = {j.name for j in jobs(out, args.only)}
        folders = {"atlas": "data/atlas/", "comparison": "data/comparison/", "certificates": "data/certificates/"}
        products = [p for p in _committed_products()
                    if any(p.startswith(folders.get(n, "\0")) or Path(p).stem == n for n in names)
                    or (p.startswith(("figures/", "data/sweeps/", "data/reproduction/")) and _made_by(p) & names)]
    rows = compare_tree(out, products)
    summary = write_report(rows, out, job_list, wall, args.label)
    print(f"make reproduce: {summary['files']} files, {summary['quantities']} quantities: "
          + ", ".join(f"{v} {k}" for k, v in sorted(summary['counts'].items()))
          + (f"; wall time {wall:.0f} s" if wall is not None else "")
          + f"; report: {(out / 'report.md').relative_to(ROOT)}", flush=True)
    if summary["failed"]:
        print("differs beyond the policy or missing: " + ", ".join(summary["failed"]), flush=True)
    return 1 if summary["failed"] else 0


_MADE_BY = {"figures/fig1": "06_explanatory_figures", "figures/fig2": "06_explanatory_figures",
            "figures/fig3": "06_explanatory_figures", "figures/fig4": "06_explanatory_figures",
            "figures/fig5": "05_paper_example", "figures/fig6": "05_paper_example", "figures/fig7": "05_paper_example",
            "figures/sweep_": "10_sweeps", "data/sweeps/": "10_sweeps", "figures/reproduction": "07_reproduction_report",
            "data/reproduction/": "07_reproduction_report", "figures/atlas_": "12_certificate_atlas",
            "figures/rule_comparison": "13_rule_comparison", "figures/certificate_": "14_certificate",
            "figures/meta.json": "10_sweeps"}


def _made_by(path: str) -> set[str]:
    return {nb for prefix, nb in _MADE_BY.items() if path.startswith(prefix)}


if __name__ == "__main__":
    sys.exit(main())
