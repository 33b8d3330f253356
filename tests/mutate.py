"""A small AST mutation tester for the modules that decide results (``make mutation``; not part of ``make test``).

Why our own: mutmut 3 copies the tree into ``mutants/`` and rewrites every function into a trampoline, and
cosmic-ray needs a session database and one interpreter start per mutant; here one warm interpreter (numpy,
scipy, the compiled kernel loaded once) forks a child per mutant.  The child compiles the mutated module from
its syntax tree, executes it into the live module object (the file on disk is never written), rebinds every
name other petlab modules imported from it, and runs the module's tests with ``pytest -x``: a failing test,
an error or a timeout kills the mutant; a pass is a survivor.

Operators (one change per mutant): arithmetic ``+ -``, ``* /``, ``** -> *``, ``// -> /``; comparisons
``< <=``, ``> >=``, ``== !=``, ``is / is not``, ``in / not in``; ``and / or``; dropping a unary ``-`` or
``not``; an integer ``k -> k + 1``; a float ``x -> 2x`` (``0.0 -> 1.0``); ``True / False``; ``+= -=``.
Not mutated: docstrings, string constants and f-strings (messages are tested by their own ``match=``),
``__all__``, and the lines of a function outside the module's stated scope.

Usage: ``python tests/mutate.py [MODULE ...] [--out data/mutation] [--workers 1] [--limit K]``; writes
``data/mutation/<module>.csv`` (every mutant: line, operator, outcome, the test that killed it) and
``data/mutation/summary.md`` (killed / survived per module, each survivor with its explanation from
``data/mutation/equivalent.toml`` when it is an equivalent mutant).
"""

from __future__ import annotations

import argparse
import ast
import copy
import csv
import importlib
import io
import os
import pkgutil
import signal
import sys
import time
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TESTS = ROOT / "tests"

FAST = "not slow and not browser and not notebooks and not docs"

#: module -> (tests to run against its mutants, functions/classes in scope (None: the whole module)).
#: The selections are the fast tests that exercise the module's results (scoped for a 2-core machine).
SCOPE = {
    # bounds: the constants of Theorems 2-3, the η conditions and the consensus checks; the atlas's vectorised
    # slope functions (beta_from_blocks ... eta_slopes) are left to tests/test_atlas.py and not mutated here
    "bounds": (["tests/test_bounds_mutants.py", "tests/test_bounds.py", "tests/test_reference.py",
                "tests/test_core.py::test_sparse_lambda_bar"],
               ["NormIntegral", "E_matrix", "upsilon", "_upsilon_quad", "_Overflow", "b_e", "lambda_bar",
                "_spectral_radius", "V_M", "zbar_theorem2", "zbar_theorem3", "Theorem3Constants", "theorem3_constants",
                "delay_steps", "delay_matrices", "lambda_min_Lhat", "V0", "UpsilonCondition", "upsilon_condition",
                "EtaCondition", "_L2_over_lmin", "_eta_terms", "_etadel_terms", "eta_condition_theorem2",
                "eta_condition_theorem3", "eta_slope_floor", "disagreement_bound", "V_envelope", "ConsensusCheck",
                "consensus_check", "consensus_check_result"]),
    "strategies": (["tests/test_strategies_mutants.py", "tests/test_core.py::test_core_matches_the_oracle",
                    "-k", "paper or not test_core"], None),
    "literature": (["tests/test_literature_mutants.py", "tests/test_literature.py"], None),
    "preflight": (["tests/test_preflight_mutants.py", "tests/test_preflight.py"], None),
    "report": (["tests/test_report_mutants.py", "tests/test_statuses.py"], "claims"),
    # the claim registry: Claim's status check, ClaimSpec.evaluate's declaration check, _declare, registered
    "claims": (["tests/test_report_mutants.py", "tests/test_statuses.py",
                "tests/test_report.py::test_claim_rejects_unknown_status"], None),
}

#: modules re-executed after a mutant of the key is installed: their objects were built from the old one (the
#: claims' ClaimSpec instances, made by the old decorator, would keep the old class and its evaluate)
RELOAD = {"claims": ["petlab.products.report", "petlab.products.atlas", "petlab.products.compare",
                      "petlab.products.certificate_claims"]}
#: module (as named on the command line and in data/mutation/) -> its dotted name under petlab, where it is not flat
DOTTED = {"report": "products.report", "claims": "products.claims"}


def _module(modname: str) -> str:
    """``petlab.<dotted name>`` of a module of :data:`SCOPE`."""
    return f"petlab.{DOTTED.get(modname, modname)}"


def _source(modname: str) -> Path:
    """The source file of a module of :data:`SCOPE`."""
    return ROOT.joinpath(*_module(modname).split(".")).with_suffix(".py")


# -- mutants -----------------------------------------------------------------------------------------------
BINOP = {ast.Add: ast.Sub, ast.Sub: ast.Add, ast.Mult: ast.Div, ast.Div: ast.Mult, ast.Pow: ast.Mult,
         ast.FloorDiv: ast.Div}
CMPOP = {ast.Lt: ast.LtE, ast.LtE: ast.Lt, ast.Gt: ast.GtE, ast.GtE: ast.Gt, ast.Eq: ast.NotEq, ast.NotEq: ast.Eq,
         ast.Is: ast.IsNot, ast.IsNot: ast.Is, ast.In: ast.NotIn, ast.NotIn: ast.In}
BOOLOP = {ast.And: ast.Or, ast.Or: ast.And}


def _skipped_nodes(tree: ast.AST) -> set[int]:
    """ids of nodes not to mutate: docstrings, f-strings, ``__all__`` and everything under them."""
    skip = set()

    def drop(node):
        for sub in ast.walk(node):
            skip.add(id(sub))

    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            body = node.body
            if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant) \
                    and isinstance(body[0].value.value, str):
                drop(body[0])
        if isinstance(node, ast.JoinedStr):
            drop(node)
        if isinstance(node, ast.Assign) and any(isinstance(t, ast.Name) and t.id == "__all__" for t in node.targets):
            drop(node)
        if isinstance(node, ast.Expr) and isinstance(node.value, ast.Constant):
            drop(node)
    return skip


def _in_scope(tree: ast.Module, names) -> set[int]:
    """ids of the nodes inside the named top-level functions/classes (all nodes when names is None)."""
    if names is None:
        return {id(n) for n in ast.walk(tree)}
    keep = set()
    for node in tree.body:
        if not isinstance(node, (ast.FunctionDef, ast.ClassDef)):
            continue
        decorated = any(isinstance(d, ast.Call) and getattr(d.func, "id", None) in ("claim", "claim_group")
                        for d in getattr(node, "decorator_list", []))
        if (names == "claims" and decorated) or (names != "claims" and node.name in names):
            # the status logic: the claim's body, without its decorator (texts) and without the message strings
            for stmt in node.body:
                keep.update(id(n) for n in ast.walk(stmt))
    return keep


def mutations(tree: ast.Module, scope_names=None):
    """Yield (index, lineno, description, apply) for every mutant of ``tree``; ``apply(node)`` changes a copy."""
    skip = _skipped_nodes(tree)
    scope = _in_scope(tree, scope_names)
    out = []
    for idx, node in enumerate(ast.walk(tree)):
        if id(node) in skip or id(node) not in scope:
            continue
        line = getattr(node, "lineno", 0)
        if isinstance(node, ast.BinOp) and type(node.op) in BINOP:
            new = BINOP[type(node.op)]
            out.append((idx, line, f"{type(node.op).__name__} -> {new.__name__}",
                        lambda n, new=new: setattr(n, "op", new())))
        elif isinstance(node, ast.AugAssign) and type(node.op) in (ast.Add, ast.Sub):
            new = BINOP[type(node.op)]
            out.append((idx, line, f"aug {type(node.op).__name__} -> {new.__name__}",
                        lambda n, new=new: setattr(n, "op", new())))
        elif isinstance(node, ast.Compare):
            for k, op in enumerate(node.ops):
                if type(op) in CMPOP:
                    new = CMPOP[type(op)]

                    def apply(n, k=k, new=new):
                        n.ops[k] = new()

                    out.append((idx, line, f"{type(op).__name__} -> {new.__name__}", apply))
        elif isinstance(node, ast.BoolOp):
            new = BOOLOP[type(node.op)]
            out.append((idx, line, f"{type(node.op).__name__} -> {new.__name__}",
                        lambda n, new=new: setattr(n, "op", new())))
        elif isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.Not)):
            out.append((idx, line, f"drop unary {type(node.op).__name__}", "unwrap"))
        elif isinstance(node, ast.Constant) and type(node.value) in (int, float, bool):
            v = node.value
            if isinstance(v, bool):
                new_v = not v
            elif isinstance(v, int):
                new_v = v + 1
            else:
                new_v = 2 * v if v != 0 else 1.0
            out.append((idx, line, f"{v!r} -> {new_v!r}", lambda n, new_v=new_v: setattr(n, "value", new_v)))
    return out


def mutated_tree(tree: ast.Module, idx: int, apply) -> ast.Module:
    new = copy.deepcopy(tree)
    nodes = list(ast.walk(new))
    target = nodes[idx]
    if apply == "unwrap":  # replace the UnaryOp by its operand, in its parent
        for parent in nodes:
            for field, value in ast.iter_fields(parent):
                if value is target:
                    setattr(parent, field, target.operand)
                    return ast.fix_missing_locations(new)
                if isinstance(value, list):
                    for k, item in enumerate(value):
                        if item is target:
                            value[k] = target.operand
                            return ast.fix_missing_locations(new)
        raise RuntimeError("unary node without a parent")
    apply(target)
    return ast.fix_missing_locations(new)


# -- the compiled kernel: a few hand-made mutants of petlab/_jit.py, each must fail the oracle tests ----------------
#: (description, original text, mutated text); each original occurs exactly once in _jit.py.
KERNEL_MUTANTS = [
    ("sign: z_i = deg x_i + Σ a_ij y_ji (n = 2 path)", "V[1, 0] = di * x0 - aggbuf[r, i, 0]",
     "V[1, 0] = di * x0 + aggbuf[r, i, 0]"),
    ("index: G[1, 0] for G[0, 1] in the plant step", "n0 = 0.0 + g00 * x0 + g01 * x1",
     "n0 = 0.0 + g00 * x0 + g10 * x1"),
    ("off-by-one: a delayed message arrives one step late", "bq = (mu + p) % QB", "bq = (mu + p + 1) % QB"),
    ("off-by-one: a delayed model propagated one step too few", "power_times(Mpow, mu - s, bk_val[r, bq, k], new, scr)",
     "power_times(Mpow, mu - s - 1, bk_val[r, bq, k], new, scr)"),
    ("sign: z_i (general-n path)", "V[1, a] = deg[i] * x[r, i, a] - aggbuf[r, i, a]  # z_i",
     "V[1, a] = deg[i] * x[r, i, a] + aggbuf[r, i, a]  # z_i"),
    ("off-by-one: the logged arrival step", "msg[r, g, 3] = -1 if lost else mu + p",
     "msg[r, g, 3] = -1 if lost else mu + p - 1"),
]
KERNEL_TESTS = ["tests/test_core.py::test_core_matches_the_oracle", "tests/test_core.py::test_faults_and_delays_above_the_bound_match_the_oracle",
                "-k", "paper or faults"]


def _install_kernel(source: str, folder: Path):
    """Compile a mutated _jit.py from ``folder`` (outside the tree) and make petlab.kernel use it."""
    import importlib.util

    import petlab.kernel as K

    path = folder / "_jit.py"
    path.write_text(source)
    spec = importlib.util.spec_from_file_location("petlab._jit_mutant", path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    spec.loader.exec_module(mod)
    K._compiled.clear()
    K._compiled.update(one=mod.run_one, diameter=mod.diameter, powers=mod.powers)


def run_kernel(out: Path, timeout: float = 1800, limit: int = 0):
    import tempfile

    src = (ROOT / "petlab" / "_jit.py").read_text()
    rows = []
    for desc, before, after in KERNEL_MUTANTS[: limit or None]:
        assert src.count(before) == 1, f"kernel mutant {desc!r}: the text occurs {src.count(before)} times"
        with tempfile.TemporaryDirectory(prefix="petlab-kmut-") as d:
            outcome, killer, secs = run_one("kernel", ("kernel", src.replace(before, after), Path(d)), KERNEL_TESTS,
                                            timeout)
        rows.append(dict(line=src[: src.index(before)].count("\n") + 1, operator=desc, outcome=outcome,
                         killed_by=killer, seconds=round(secs, 1), equivalent=""))
        print(f"  kernel: {desc}: {outcome} {killer}", flush=True)
        _write_rows(out / "kernel.csv", rows)
    return rows


# -- running ----------------------------------------------------------------------------------------------
class _FirstFailure:
    """pytest plugin: remembers the first failing test."""

    def __init__(self):
        self.failed = None

    def pytest_runtest_logreport(self, report):
        if report.failed and self.failed is None:
            self.failed = report.nodeid


def _warm():
    """Import every petlab module and run one tiny simulation, so forked children start warm."""
    import hypothesis  # noqa: F401
    import matplotlib

    matplotlib.use("agg")
    import matplotlib.pyplot  # noqa: F401
    import numpy as np  # noqa: F401
    import pytest  # noqa: F401

    import petlab

    for info in pkgutil.walk_packages(petlab.__path__, "petlab."):
        if info.name != "petlab.__main__":
            importlib.import_module(info.name)
    cfg = petlab.load_paper_example()
    petlab.simulate(cfg.system(), cfg.x0, sampling_period=0.002, horizon=0.01, eta=10.85, strategy="zoh",
                    delays=[0.002, 0.004], delay_bound=0.004)


def _install(modname: str, tree: ast.Module):
    """Execute ``tree`` into the live module of ``modname`` and rebind the names others took from it."""
    mod = sys.modules[_module(modname)]
    old = dict(mod.__dict__)
    exec(compile(tree, mod.__file__, "exec"), mod.__dict__)
    moved = {id(v): mod.__dict__[k] for k, v in old.items()
             if k in mod.__dict__ and mod.__dict__[k] is not v and not k.startswith("__")}
    for name, other in list(sys.modules.items()):
        if other is None or other is mod or not (name == "petlab" or name.startswith("petlab.")):
            continue
        d = getattr(other, "__dict__", {})
        for k, v in list(d.items()):
            if id(v) in moved and not isinstance(v, (int, float, str, bool)):
                d[k] = moved[id(v)]


def _child(modname, tree, tests, timeout):
    signal.alarm(int(timeout))
    os.environ["PETLAB_SAVE"] = "0"
    os.environ["PYTEST_DISABLE_PLUGIN_AUTOLOAD"] = "1"  # nbval, playwright ...: 10 s of start-up, unused here
    if isinstance(tree, tuple) and tree[0] == "kernel":
        _install_kernel(tree[1], tree[2])
    elif tree is not None:
        _install(modname, tree)
        for name in RELOAD.get(modname, ()):
            importlib.reload(sys.modules[name])
    for name in [n for n, m in sys.modules.items()
                 if getattr(m, "__file__", None) and str(m.__file__).startswith(str(TESTS))]:
        del sys.modules[name]
    import pytest

    plug = _FirstFailure()
    sink = io.StringIO()
    sys.stdout = sys.stderr = sink
    code = pytest.main(["-q", "-x", "-p", "no:cacheprovider", "-m", FAST, "--no-header", "-W",
                        "ignore::pytest.PytestUnraisableExceptionWarning", *tests], plugins=[plug])
    return int(code), plug.failed


def _start(modname, tree, tests, timeout):
    """Fork a child that runs the tests against ``tree`` (None: unmutated); returns its handle."""
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:
        os.close(r)
        try:
            code, failed = _child(modname, tree, tests, timeout)
            msg = f"{code}\t{failed or ''}"
        except BaseException as exc:  # a mutant that breaks the module's import is killed
            msg = f"99\timport: {type(exc).__name__}: {str(exc)[:80]}"
        os.write(w, msg.encode())
        os._exit(0)
    os.close(w)
    return {"pid": pid, "fd": r, "t0": time.perf_counter(), "deadline": time.monotonic() + timeout + 30}


def _finish(h, block=False):
    """(outcome, killer, seconds) of a finished child, or None while it runs (unless ``block``)."""
    while True:
        done, _ = os.waitpid(h["pid"], os.WNOHANG)
        if done:
            break
        if time.monotonic() > h["deadline"]:
            os.kill(h["pid"], signal.SIGKILL)
            os.waitpid(h["pid"], 0)
            break
        if not block:
            return None
        time.sleep(0.05)
    data = os.read(h["fd"], 4096).decode()
    os.close(h["fd"])
    secs = time.perf_counter() - h["t0"]
    if not data:  # not counted as killed: on a loaded machine a slow run is not a failing test
        return "timeout", "", secs
    code, failed = data.split("\t", 1)
    if code == "0":
        return "survived", "", secs
    if code == "5":  # no test collected: a broken selection, not a kill
        return "error", "no tests collected", secs
    return "killed", failed or f"pytest exit {code}", secs


def run_one(modname, tree, tests, timeout):
    return _finish(_start(modname, tree, tests, timeout), block=True)


def run_many(modname, jobs, tests, timeout, workers):
    """Run ``jobs`` (key, tree) ``workers`` at a time; yields (key, (outcome, killer, seconds)) as they finish."""
    jobs = list(jobs)
    running = []
    while jobs or running:
        while jobs and len(running) < workers:
            key, tree = jobs.pop(0)
            running.append((key, _start(modname, tree, tests, timeout)))
        for item in list(running):
            res = _finish(item[1])
            if res is not None:
                running.remove(item)
                yield item[0], res
        time.sleep(0.05)


FIELDS = ["line", "operator", "outcome", "killed_by", "seconds", "equivalent", "first_outcome"]


def _write_rows(path: Path, rows):
    rows = sorted(rows, key=lambda r: (int(r["line"]), r.get("order", -1)))
    tmp = path.with_suffix(".csv.tmp")
    with open(tmp, "w", newline="") as fh:
        wr = csv.DictWriter(fh, fieldnames=FIELDS, extrasaction="ignore")
        wr.writeheader()
        wr.writerows(rows)
    os.replace(tmp, path)


def load_equivalent(path: Path) -> dict:
    if not path.exists():
        return {}
    data = tomllib.loads(path.read_text())
    return {(m, int(e["line"]), e["operator"]): e["why"] for m, items in data.items() for e in items}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("modules", nargs="*", default=[*SCOPE, "kernel"])
    ap.add_argument("--out", default="data/mutation")
    ap.add_argument("--limit", type=int, default=0, help="at most this many mutants per module (0: all)")
    ap.add_argument("--workers", type=int, default=2, help="mutants tested at the same time")
    ap.add_argument("--sample", type=int, default=1,
                    help="test every K-th mutant only (a deterministic sample; the table says so)")
    ap.add_argument("--timeout-factor", type=float, default=10.0)
    ap.add_argument("--summary-only", action="store_true", help="rewrite summary.md from the tables in --out")
    ap.add_argument("--retest", action="store_true",
                    help="run again only the survivors (and the timeouts) of the module's table in --out (after new tests "
                         "were added); "
                         "their earlier outcome is kept in the column first_outcome")
    args = ap.parse_args(argv)
    os.chdir(ROOT)
    sys.path.insert(0, str(TESTS))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if args.summary_only:
        write_summary(out, [])
        return
    _warm()
    equivalent = load_equivalent(out / "equivalent.toml")
    summary = []
    for modname in args.modules:
        if modname == "kernel":
            summary.append(("kernel", run_kernel(out, limit=args.limit), KERNEL_TESTS))
            continue
        tests, scope_names = SCOPE[modname]
        path = _source(modname)
        tree = ast.parse(path.read_text(), filename=str(path))
        base, why, base_secs = run_one(modname, None, tests, 1800)
        if base != "survived":
            sys.exit(f"mutation: the unmutated {modname}.py fails its tests ({why}); fix that first")
        muts = mutations(tree, scope_names)
        if args.sample > 1:
            muts = muts[:: args.sample]
        kept = []
        if args.retest:
            with open(out / f"{modname}.csv", newline="") as fh:
                old_rows = list(csv.DictReader(fh))
            # survivors, and mutants that timed out (on a loaded machine a timeout is no verdict), with their outcome
            again = {(int(r["line"]), r["operator"]): r["outcome"] for r in old_rows
                     if r["outcome"] in ("survived", "timeout")}
            kept = [dict(r, first_outcome=r.get("first_outcome") or r["outcome"]) for r in old_rows
                    if (int(r["line"]), r["operator"]) not in again]
            muts = [m for m in muts if (m[1], m[2]) in again]
        if args.limit:
            muts = muts[: args.limit]
        print(f"{modname}: {len(muts)} mutants (every {args.sample}), tests {base_secs:.1f} s unmutated", flush=True)
        (out / f"{modname}.sample").write_text(f"{args.sample}\n")
        rows, jobs, meta = list(kept), [], {}
        for k, (idx, line, desc, apply) in enumerate(muts):
            try:
                mtree = mutated_tree(tree, idx, apply)
                compile(mtree, str(path), "exec")
            except (SyntaxError, ValueError, TypeError, RuntimeError) as exc:
                rows.append(dict(line=line, operator=desc, outcome="invalid", killed_by=str(exc)[:60], seconds=0,
                                 equivalent=""))
                continue
            jobs.append((k, mtree))
            meta[k] = (line, desc)
        for n_done, (k, (outcome, killer, secs)) in enumerate(
                run_many(modname, jobs, tests, args.timeout_factor * base_secs + 20, args.workers)):
            line, desc = meta[k]
            note = equivalent.get((modname, line, desc), "")
            rows.append(dict(line=line, operator=desc, outcome=outcome, killed_by=killer, seconds=round(secs, 1),
                             equivalent=note, order=k,
                             first_outcome=again.get((line, desc), "survived") if args.retest else outcome))
            print(f"  [{n_done + 1}/{len(jobs)}] line {line} {desc}: {outcome} {killer}", flush=True)
            _write_rows(out / f"{modname}.csv", rows)  # after every mutant: an interrupted run keeps its results
        _write_rows(out / f"{modname}.csv", rows)
        summary.append((modname, rows, tests))
    write_summary(out, summary)


def write_summary(out: Path, summary):
    """summary.md from every <module>.csv in ``out`` (this run's modules and earlier ones)."""
    equivalent = load_equivalent(out / "equivalent.toml")
    done = {m for m, _, _ in summary}
    for path in sorted(out.glob("*.csv")):
        if path.stem not in done and (path.stem in SCOPE or path.stem == "kernel") and path.stat().st_size:
            with open(path, newline="") as fh:
                rows = list(csv.DictReader(fh))
            summary.append((path.stem, rows, SCOPE[path.stem][0] if path.stem in SCOPE else KERNEL_TESTS))
    for modname, rows, _ in summary:  # explanations are read afresh: equivalent.toml may be newer than a table
        for r in rows:
            r["equivalent"] = equivalent.get((modname, int(r["line"]), r["operator"]), "")
    order = [*SCOPE, "kernel"]
    summary.sort(key=lambda item: order.index(item[0]))
    lines = ["# Mutation score (`make mutation`, tests/mutate.py)", "",
             "| module | mutants | killed | survived | explained (equivalent.toml) | timed out | first run: killed / all | "
             "score: killed / (all − explained) |", "|---|---|---|---|---|---|---|---|"]
    detail = []
    for modname, rows, tests in summary:
        real = [r for r in rows if r["outcome"] in ("killed", "survived")]
        killed = sum(r["outcome"] == "killed" for r in real)
        surv = [r for r in real if r["outcome"] == "survived"]
        eq = [r for r in surv if r.get("equivalent")]
        denom = len(real) - len(eq)
        score = 100.0 * killed / denom if denom else float("nan")
        tout = sum(r["outcome"] == "timeout" for r in rows)
        sample_file = out / f"{modname}.sample"
        k = int(sample_file.read_text()) if sample_file.exists() else 1
        sampled = f" (1 in {k} mutants)" if k > 1 else ""
        first_killed = sum((r.get("first_outcome") or r["outcome"]) == "killed" for r in real)
        before = f"{100.0 * first_killed / len(real):.1f} %" if real else "-"
        lines.append(f"| {'_jit.py (kernel)' if modname == 'kernel' else modname + '.py'}{sampled} | {len(real)} | {killed} | {len(surv)} | {len(eq)} | {tout} | "
                     f"{before} | {score:.1f} % |")
        label = "_jit.py (the compiled kernel: hand-made mutants, KERNEL_MUTANTS)" if modname == "kernel" else f"{modname}.py"
        detail += ["", f"## {label} — survivors (tests: {' '.join(tests)})", ""]
        if not surv:
            detail.append("none")
        for r in surv:
            detail.append(f"- line {r['line']}: `{r['operator']}`" + (f" — {r['equivalent']}"
                                                                      if r.get("equivalent") else " — NOT explained"))
    notes = ["", "'first run' is the outcome before the survivors' new tests (tests/test_*_mutants.py; `--retest` ran the "
             "survivors again); some of those tests were added while the first strategies run was still going, so its "
             "first-run figure already counts a few of them (the first runs of literature, preflight, report and claims "
             "used only the tests that existed before them). A module marked '1 in K' was run on every K-th mutant "
             "only (`--sample K`, machine time); `make mutation` runs them all. A timeout (10 × the unmutated tests' "
             "time + 20 s, on a shared machine) is no verdict: it counts neither as killed nor in the score, and "
             "`--retest` runs it again."]
    (out / "summary.md").write_text("\n".join(lines + notes + detail) + "\n")


if __name__ == "__main__":
    main()
