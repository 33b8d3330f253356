"""Against the field: every triggering rule's trade-off between communication and consensus quality.

For each system of :data:`SYSTEMS` and each rule of :data:`RULES`, the rule's own knob(s)
(η, σ, c₀, θ, …) are swept over a grid from "broadcast at almost every sample" to "almost
never", every grid point run with :data:`SEEDS` delay seeds.  The unit of work is one
:class:`Batch`: one (system, rule, knob point) with all its seeds, run as one call of
:func:`petlab.simulate_batch`.  :func:`run_comparison` runs the batches on local processes or a
dask client, writes each batch's rows atomically to a folder and skips the batches already
there (resumable), then reduces them to the tables of ``data/comparison/``:

``runs.csv``
    one row per run: broadcasts, time-averaged, final and tail disagreement;
``points.csv``
    one row per knob point: median and 10-90 % spread over seeds;
``fronts.csv``
    each rule's Pareto front (non-dominated knob points, on the seed medians) per measure;
``levels.csv``
    broadcasts each rule needs to reach a fixed disagreement level, mean and 95 % confidence
    interval over seeds (:func:`broadcasts_at_level`);
``meta.json``
    the inputs (systems, grids, seeds) and package versions, no path, no commit.

Consensus quality
-----------------
Disagreement is ``max_{i,j} ‖x_i − x_j‖`` (:func:`petlab.disagreement`).  Two measures:

``mean_disagreement``
    its time average over ``[0, T]`` (trapezoid over the instants recorded every
    ``DECIMATE``-th sample).  This is the primary measure: it charges a rule for a slow
    transient *and* for its residual ball, so "equal quality" means the same thing for rules
    that converge exactly (periodic sampling, relative thresholds) and rules with a constant
    threshold η (which stop in a ball whose size η sets); and it is the level periodic
    sampling sets (``LEVEL_FACTOR`` × periodic's).
``final_disagreement``
    at ``t = T``: the residual ball; blind to the transient and, for rules that converge
    exactly, only a statement about T.  Its level is ``FINAL_LEVEL`` × the initial disagreement.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from .._validate import NonFiniteStateError, PetlabValueError, as_int
from ..paths import in_repository, output_path
from ..precision import rounded_tree, table_csv
from .claims import Outcome, claim

__all__ = [
    "SYSTEMS", "RULES", "SEEDS", "Batch", "comparison_batches", "run_batch", "run_comparison", "pareto_front",
    "broadcasts_at_level", "reduce_runs", "least_communication", "plot_fronts", "model_based_claim_row", "read_comparison",
]

#: Delay seeds of every knob point.
SEEDS = tuple(range(10))
#: Every DECIMATE-th instant (and the last) is recorded for the time-averaged disagreement.
DECIMATE = 10
#: The fixed level of mean disagreement: this factor times periodic sampling's (seed median).
LEVEL_FACTOR = 1.1
#: The fixed level of final disagreement: this fraction of the initial disagreement.
FINAL_LEVEL = 0.05
#: Where ``make compare`` puts the batches, relative to the repository (``make clean`` removes build/).
BATCH_DIR = Path("build", "comparison", "batches")
#: Where ``make compare`` puts the tables, relative to the repository (callers pass their folders).
OUT_DIR = Path("data", "comparison")
MEASURES = ("mean_disagreement", "final_disagreement")


# ----------------------------------------------------------------------------------------------
# systems
# ----------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Setup:
    """One system of the comparison: agents, graph, initial state, h, horizon and delays."""

    name: str
    description: str
    system: object = field(repr=False)
    x0: np.ndarray = field(repr=False)
    sampling_period: float
    horizon: float
    delays: object = field(repr=False)
    delay_bound: float
    delays_text: str

    def sim_kwargs(self) -> dict:
        return dict(sampling_period=self.sampling_period, horizon=self.horizon, delays=self.delays,
                    delay_bound=self.delay_bound)

    def describe(self) -> dict:
        s = self.system
        return {"description": self.description, "N": s.N, "n": s.n, "A": s.A.tolist(), "B": s.B.tolist(),
                "edges": [[int(a) + 1, int(b) + 1] for a, b in s.graph.edges], "c": s.c, "sampling_period": self.sampling_period,
                "horizon": self.horizon, "delays": self.delays_text, "delay_bound": self.delay_bound,
                "x0": np.asarray(self.x0).tolist()}


def random_connected_graph(N: int, p: float, seed: int):
    """An Erdős–Rényi graph G(N, p), redrawn (same generator) until it is connected.

    Parameters
    ----------
    N : int
        Agents.
    p : float
        Probability of each edge.
    seed : int
        Seed of ``numpy.random.default_rng``.

    Returns
    -------
    Graph
    """
    from ..graph import Graph

    rng = np.random.default_rng(seed)
    for _ in range(1000):
        upper = np.triu(rng.random((N, N)) < p, 1)
        adj = (upper | upper.T).astype(float)
        try:
            return Graph(adj)
        except PetlabValueError:  # disconnected: draw again
            continue
    raise PetlabValueError(f"no connected G({N}, {p}) graph in 1000 draws; raise p")


def _paper() -> Setup:
    from ..config import load_paper_example

    cfg = load_paper_example()
    return Setup("paper", "the paper's example (Section VI): N = 4 unstable 2-state agents on a path, its delays",
                 cfg.system(), np.asarray(cfg.x0), cfg.sampling_period, cfg.horizon, cfg.delay_model(),
                 cfg.delay_bound, "random from {0.010, 0.012, 0.014} s, one per broadcast")


def _double_integrator() -> Setup:
    from ..consensus import MultiAgentSystem
    from ..delays import RandomDelay
    from ..graph import ring_graph

    sys_ = MultiAgentSystem((np.array([[0.0, 1.0], [0.0, 0.0]]), np.array([[0.0], [1.0]])), ring_graph(10),
                            alpha=0.2)
    x0 = np.random.default_rng(1).uniform(-5, 5, size=(10, 2))
    return Setup("double-integrator", "double integrators on a ring, N = 10", sys_, x0, 0.01, 20.0,
                 RandomDelay([0.01, 0.02, 0.03], mode="per-neighbour"), 0.03,
                 "random from {0.01, 0.02, 0.03} s, one per message")


#: A 3-state agent with an unstable oscillatory pair (eigenvalues 0.1 ± 1i and −0.5).
UNSTABLE_A = np.array([[0.1, 1.0, 0.0], [-1.0, 0.1, 0.0], [0.5, 0.0, -0.5]])
UNSTABLE_B = np.array([[0.0], [1.0], [0.0]])


def _unstable3() -> Setup:
    from ..consensus import MultiAgentSystem
    from ..delays import RandomDelay

    sys_ = MultiAgentSystem((UNSTABLE_A, UNSTABLE_B), random_connected_graph(20, 0.2, seed=3), alpha=0.3)
    x0 = np.random.default_rng(2).uniform(-3, 3, size=(20, 3))
    return Setup("unstable-3", "unstable 3-state agents (eigenvalues 0.1 ± 1i, −0.5) on a random G(20, 0.2) graph",
                 sys_, x0, 0.005, 10.0, RandomDelay([0.005, 0.01, 0.02], mode="per-neighbour"), 0.02,
                 "random from {0.005, 0.01, 0.02} s, one per message")


def _single_integrator() -> Setup:
    from ..consensus import MultiAgentSystem
    from ..delays import RandomDelay

    sys_ = MultiAgentSystem((np.zeros((2, 2)), np.eye(2)), random_connected_graph(20, 0.2, seed=4), alpha=0.5)
    x0 = np.random.default_rng(3).uniform(-5, 5, size=(20, 2))
    return Setup("single-integrator", "single integrators in the plane on a random G(20, 0.2) graph (for dfj)",
                 sys_, x0, 0.01, 10.0, RandomDelay([0.01, 0.02, 0.03], mode="per-neighbour"), 0.03,
                 "random from {0.01, 0.02, 0.03} s, one per message")


#: name → builder of the systems compared.
SYSTEMS = {"paper": _paper, "double-integrator": _double_integrator, "unstable-3": _unstable3,
           "single-integrator": _single_integrator}


_setups: dict = {}


def get_setup(name: str) -> Setup:
    """The :class:`Setup` of a system of :data:`SYSTEMS` (built once per process: the LMI design costs).

    Parameters
    ----------
    name : str
        A key of :data:`SYSTEMS`.

    Returns
    -------
    Setup
    """
    if name not in SYSTEMS:
        raise PetlabValueError(f"unknown comparison system {name!r}; known: {', '.join(SYSTEMS)}")
    if name not in _setups:
        _setups[name] = SYSTEMS[name]()
    return _setups[name]


# ----------------------------------------------------------------------------------------------
# rules and their knob grids
# ----------------------------------------------------------------------------------------------
def _log(lo: float, hi: float, k: int) -> list:
    return [float(f"{v:.4g}") for v in np.logspace(lo, hi, k)]


#: rule → (knob points, systems it runs on or None for all).  A knob point is
#: (strategy spec, eta, sigma, {knob: value}); η and σ are the run's, the rest are options.
def _rules() -> dict:
    eta = _log(-5, 4, 10)
    rel_sigma = _log(-4, 2, 13)
    out = {name: ([(name, e, s, {"eta": e, "sigma": s}) for s in (0.05, 0.5) for e in eta], None)
           for name in ("theorem2", "theorem3-state", "zoh")}
    out["periodic"] = ([("periodic", 1.0, 0.5, {})], None)
    for models, suffix, systems in ((0, "", None), (1, "-model", ("paper", "double-integrator", "unstable-3"))):
        out["relative" + suffix] = ([(f"relative:sigma={s},models={models}", 1.0, 0.5, {"sigma": s})
                                     for s in rel_sigma], systems)
        out["dynamic" + suffix] = ([(f"dynamic:theta={th},lam=1,models={models}", 1.0, s, {"sigma": s, "theta": th})
                                    for s in (0.001, 0.1, 0.9) for th in _log(-1.5, 4, 7)], systems)
    out["zoh-exp"] = ([(f"zoh-exp:alpha={a}", c0, 0.5, {"c0": c0, "alpha": a}) for a in (0.2, 1.0)
                       for c0 in _log(-4, 3, 12)], None)
    # the form recalled for Zhu, Jiang & Feng 2014 (neighbours' states propagated by the model); G = I on
    # single integrators, where it is zoh-exp itself
    out["zoh-exp-model"] = ([(f"zoh-exp:alpha={a},models=1", c0, 0.5, {"c0": c0, "alpha": a}) for a in (0.2, 1.0)
                             for c0 in _log(-4, 3, 12)], ("paper", "double-integrator", "unstable-3"))
    out["dfj"] = ([("dfj", 1.0, s, {"sigma": s}) for s in _log(-4, np.log10(0.99), 10)], ("single-integrator",))
    return out


RULES = _rules()
#: The model-based rule of the paper and its zero-order-hold counterpart, and the literature's rules with and
#: without the paper's models: the pairs the claim "model-based triggering saves communication" is judged on.
MODEL_PAIRS = (("theorem3-state", "zoh"), ("relative-model", "relative"), ("dynamic-model", "dynamic"),
               ("zoh-exp-model", "zoh-exp"))


@dataclass(frozen=True)
class Batch:
    """One unit of work: one knob point of one rule on one system, all seeds, one simulate_batch call."""

    system: str
    rule: str
    point: int
    strategy: str
    eta: float
    sigma: float
    knobs: dict
    seeds: tuple = SEEDS

    @property
    def key(self) -> str:
        text = json.dumps({**asdict(self), "setup": _setup_fingerprint(self.system), "code": _code_fingerprint(),
                           "format": BATCH_FORMAT},
                          sort_keys=True)
        return f"{self.system}__{self.rule}__{self.point:03d}__{hashlib.sha256(text.encode()).hexdigest()[:10]}"


#: Bump when :func:`run_batch` computes its rows differently (batch files of another format are not reused).
BATCH_FORMAT = 1
#: The library files a batch's numbers depend on besides this module's systems, rules and BATCH_FORMAT: a batch
#: file made by other code is not reused.
CODE_FILES = ("literature.py", "strategies.py", "simulate.py", "kernel.py", "_jit.py", "_kernel_codes.py", "links.py", "delays.py",
              "results.py", "consensus.py")
_code_hash: list = []


def _code_fingerprint() -> str:
    if not _code_hash:
        h = hashlib.sha256()
        for name in CODE_FILES:
            h.update((Path(__file__).parents[1] / name).read_bytes())  # CODE_FILES are in petlab/
        _code_hash.append(h.hexdigest()[:16])
    return _code_hash[0]


def _setup_fingerprint(name: str) -> str:
    return hashlib.sha256(json.dumps(get_setup(name).describe(), sort_keys=True).encode()).hexdigest()[:16]


def comparison_batches(systems=None, rules=None, seeds=SEEDS) -> list[Batch]:
    """Every batch of the comparison (optionally only some systems / rules).

    Parameters
    ----------
    systems, rules : list of str, optional
        Subsets of :data:`SYSTEMS` / :data:`RULES` (default: all).
    seeds : sequence of int
        The delay seeds of every batch.

    Returns
    -------
    list of Batch
        One per (system, rule, knob point); ``dfj`` only on single integrators.
    """
    systems = list(SYSTEMS) if systems is None else list(systems)
    rules = list(RULES) if rules is None else list(rules)
    out = []
    for s in systems:
        get_setup(s)
        for r in rules:
            if r not in RULES:
                raise PetlabValueError(f"unknown comparison rule {r!r}; known: {', '.join(RULES)}")
            points, only = RULES[r]
            if only is not None and s not in only:
                continue
            out += [Batch(s, r, k, spec, float(e), float(sg), dict(kn), tuple(seeds))
                    for k, (spec, e, sg, kn) in enumerate(points)]
    return out


RUN_COLUMNS = ("system", "rule", "point", "strategy", "eta", "sigma", "knobs", "seed", "broadcasts",
               "broadcast_fraction", "mean_disagreement", "final_disagreement", "tail_disagreement",
               "initial_disagreement", "diverged")


def run_batch(batch: Batch) -> list[dict]:
    """Run one batch (:func:`petlab.simulate_batch`, all seeds as runs); one row per run.

    A batch whose state overflows (a rule that lets an unstable system diverge) gives rows with
    ``diverged = True`` and infinite disagreement, so that it is never on a front.

    Parameters
    ----------
    batch : Batch

    Returns
    -------
    list of dict
        One row per seed with the keys of ``RUN_COLUMNS``.
    """
    from ..simulate import simulate_batch

    setup = get_setup(batch.system)
    base = {"system": batch.system, "rule": batch.rule, "point": batch.point, "strategy": batch.strategy,
            "eta": batch.eta, "sigma": batch.sigma, "knobs": json.dumps(batch.knobs, sort_keys=True)}
    N, steps = setup.system.N, int(np.ceil(setup.horizon / setup.sampling_period - 1e-9))
    try:
        ens = simulate_batch(setup.system, setup.x0, strategy=batch.strategy, eta=batch.eta, sigma=batch.sigma,
                             seeds=list(batch.seeds), record="states", decimate=DECIMATE, **setup.sim_kwargs())
    except NonFiniteStateError:
        return [dict(base, seed=s, broadcasts=np.nan, broadcast_fraction=np.nan, mean_disagreement=np.inf,
                     final_disagreement=np.inf, tail_disagreement=np.inf, initial_disagreement=np.nan, diverged=True)
                for s in batch.seeds]
    dis = ens.disagreement
    mean = np.trapezoid(dis, ens.t, axis=1) / (ens.t[-1] - ens.t[0])
    counts = ens.broadcast_counts.sum(axis=1)
    return [dict(base, seed=int(s), broadcasts=int(counts[r]), broadcast_fraction=float(counts[r] / (N * (steps + 1))),
                 mean_disagreement=float(mean[r]), final_disagreement=float(ens.final_disagreement[r]),
                 tail_disagreement=float(ens.tail_disagreement[r]), initial_disagreement=float(dis[r, 0]),
                 diverged=bool(not np.all(np.isfinite(dis[r]))))
            for r, s in enumerate(batch.seeds)]


# ----------------------------------------------------------------------------------------------
# running: local processes or dask, resumable
# ----------------------------------------------------------------------------------------------
def _batch_file(folder: Path, batch: Batch) -> Path:
    return folder / f"{batch.key}.csv"


def _write_batch(folder: Path, batch: Batch, rows: list[dict]) -> None:
    import pandas as pd

    from ..io import write_bytes_atomic

    write_bytes_atomic(_batch_file(folder, batch), pd.DataFrame(rows, columns=RUN_COLUMNS).to_csv(index=False).encode())


def _iter_results(todo: list[Batch], workers: int, client):
    if client is not None:
        from distributed import as_completed

        futs = [client.submit(run_batch, b, key=f"petlab-compare-{b.key}", pure=False) for b in todo]
        by_key = {f.key: b for f, b in zip(futs, todo)}
        for fut in as_completed(futs, loop=client.loop):
            yield by_key[fut.key], fut.result()
        return
    from ..parallel import as_completed

    done = as_completed(run_batch, todo, workers=workers, died="a comparison worker process died (killed, or out "
                        "of memory); the finished batches are saved: run it again to resume")
    try:
        for k, rows in done:
            yield todo[k], rows
    finally:
        done.close()


def run_comparison(out_dir, *, batch_dir, systems=None, rules=None, seeds=SEEDS, workers: int = 2,
                   client=None, progress: bool = False) -> dict:
    """Run every batch not yet in ``batch_dir`` (atomically, one file a batch), then write the tables.

    Parameters
    ----------
    out_dir : path
        Where ``runs.csv``, ``points.csv``, ``fronts.csv``, ``levels.csv`` and ``meta.json`` go.
    batch_dir : path
        One CSV per finished batch; a batch whose file exists is skipped (resume).
    systems, rules : list of str, optional
        Subsets of :data:`SYSTEMS` / :data:`RULES`.
    seeds : sequence of int
    workers : int
        Local processes (1: in this process); ignored with ``client``.
    client : distributed.Client, optional
        Run the batches on this dask client instead.
    progress : bool
        A tqdm bar over the batches to run (batches done, rate, time left; quiet by default, so in
        tests and notebooks; ``make compare`` turns it on).

    Returns
    -------
    dict
        ``{"batches": total, "ran": run now, "skipped": found on disk, "tables": {name: DataFrame}}``.
    """
    import pandas as pd

    workers = as_int("workers", workers, low=1)
    out_dir, batch_dir = Path(out_dir), Path(batch_dir)
    batch_dir.mkdir(parents=True, exist_ok=True)
    batches = comparison_batches(systems, rules, seeds)
    todo = [b for b in batches if not _batch_file(batch_dir, b).exists()]
    bar = None
    if progress and todo:
        from tqdm.auto import tqdm

        bar = tqdm(total=len(todo), desc="compare", unit="batch", mininterval=0.5)
    try:
        for b, rows in _iter_results(todo, workers, client):
            _write_batch(batch_dir, b, rows)
            if bar is not None:
                bar.update(1)
                bar.set_postfix_str(f"{b.system} {b.rule}", refresh=False)
    finally:
        if bar is not None:
            bar.close()
    runs = pd.concat([pd.read_csv(_batch_file(batch_dir, b)) for b in batches], ignore_index=True)
    tables = reduce_runs(runs)
    write_tables(out_dir, tables, batches, seeds)
    return {"batches": len(batches), "ran": len(todo), "skipped": len(batches) - len(todo), "tables": tables}


# ----------------------------------------------------------------------------------------------
# reduction: points, fronts, levels
# ----------------------------------------------------------------------------------------------
def pareto_front(cost, quality) -> np.ndarray:
    """Indices of the non-dominated points (fewer broadcasts *and* less disagreement), cheapest first.

    A point is dominated when another has no more broadcasts and no more disagreement, and is
    better in one of them; non-finite points are never on the front.

    Parameters
    ----------
    cost, quality : (K,) array_like
        Broadcasts and disagreement of K points.

    Returns
    -------
    (F,) ndarray of int
        Indices of the front, by increasing cost (and so decreasing quality value).
    """
    cost, quality = np.asarray(cost, dtype=float), np.asarray(quality, dtype=float)
    ok = np.flatnonzero(np.isfinite(cost) & np.isfinite(quality))
    order = ok[np.lexsort((quality[ok], cost[ok]))]
    front, best = [], np.inf
    for k in order:
        if quality[k] < best:
            front.append(k)
            best = quality[k]
    return np.array(front, dtype=int)


def _interpolate_front(cost, quality, level: float) -> tuple[float, bool]:
    """Broadcasts at which a front (cheapest first, disagreement falling) reaches ``level`` (log-log).

    Returns (broadcasts, at_edge): NaN when no point reaches the level; ``at_edge`` when the
    cheapest point of the grid already does (the value is then an upper bound).
    """
    if len(cost) == 0 or quality[-1] > level:
        return float("nan"), False
    k = int(np.argmax(quality <= level))
    if k == 0:
        return float(cost[0]), True
    lc, lq = np.log(cost[k - 1: k + 1]), np.log(quality[k - 1: k + 1])
    frac = (np.log(level) - lq[0]) / (lq[1] - lq[0])
    return float(np.exp(lc[0] + frac * (lc[1] - lc[0]))), False


def broadcasts_at_level(runs, measure: str, level: float, confidence: float = 0.95) -> dict:
    """Broadcasts one rule needs on one system to reach ``measure <= level``, over seeds.

    For each seed separately the rule's knob points form a front (:func:`pareto_front`) and the
    broadcasts at the level are interpolated on it, linearly in log-log between the two front
    points around the level.  Returns the mean over the seeds that reach the level and its
    Student-t confidence interval, with how many seeds reached it.

    Parameters
    ----------
    runs : DataFrame
        The rows of one rule on one system (``seed``, ``broadcasts`` and ``measure`` columns).
    measure : str
        ``"mean_disagreement"`` or ``"final_disagreement"``.
    level : float
        The disagreement to reach.
    confidence : float
        Of the interval.

    Returns
    -------
    dict
        measure, level, seeds, reached, at_grid_edge, broadcasts_mean, ci_low, ci_high.
    """
    from scipy import stats

    values, edge = [], False
    seeds = sorted(runs["seed"].unique())
    for s in seeds:
        r = runs[runs["seed"] == s]
        f = pareto_front(r["broadcasts"].to_numpy(), r[measure].to_numpy())
        b, e = _interpolate_front(r["broadcasts"].to_numpy()[f], r[measure].to_numpy()[f], level)
        if np.isfinite(b):
            values.append(b)
            edge |= e
    v = np.array(values)
    out = {"measure": measure, "level": level, "seeds": len(seeds), "reached": len(v), "at_grid_edge": edge,
           "broadcasts_mean": np.nan, "ci_low": np.nan, "ci_high": np.nan}
    if len(v):
        m = float(v.mean())
        half = float(stats.t.ppf(0.5 + confidence / 2, len(v) - 1) * v.std(ddof=1) / np.sqrt(len(v))) if len(v) > 1 else 0.0
        out.update(broadcasts_mean=m, ci_low=m - half, ci_high=m + half)
    return out


def _points(runs):
    import pandas as pd

    rows = []
    for (s, r, p), g in runs.groupby(["system", "rule", "point"], sort=True):
        row = {"system": s, "rule": r, "point": p, "strategy": g["strategy"].iloc[0], "eta": g["eta"].iloc[0],
               "sigma": g["sigma"].iloc[0], "knobs": g["knobs"].iloc[0], "runs": len(g),
               "diverged": int(g["diverged"].sum())}
        for col in ("broadcasts", *MEASURES):
            q = np.nanquantile(g[col].to_numpy(dtype=float), [0.1, 0.5, 0.9]) if np.isfinite(g[col]).any() else [np.inf] * 3
            row.update({f"{col}_q10": q[0], f"{col}_median": q[1], f"{col}_q90": q[2]})
        rows.append(row)
    return pd.DataFrame(rows)


def _levels(runs, points):
    """Per system: the two fixed levels, and every rule's broadcasts to reach them."""
    import pandas as pd

    rows = []
    for s, g in runs.groupby("system", sort=True):
        periodic = g[g["rule"] == "periodic"]
        levels = {"mean_disagreement": LEVEL_FACTOR * float(periodic["mean_disagreement"].median()),
                  "final_disagreement": FINAL_LEVEL * float(g["initial_disagreement"].median())}
        for r, gr in g.groupby("rule", sort=True):
            for measure, level in levels.items():
                rows.append({"system": s, "rule": r, **broadcasts_at_level(gr, measure, level)})
    return pd.DataFrame(rows)


def _fronts(points):
    import pandas as pd

    parts = []
    for (s, r), g in points.groupby(["system", "rule"], sort=True):
        for measure in MEASURES:
            f = pareto_front(g["broadcasts_median"].to_numpy(), g[f"{measure}_median"].to_numpy())
            part = g.iloc[f].assign(measure=measure, order=np.arange(len(f)))
            parts.append(part)
    cols = ["system", "rule", "measure", "order", "point", "strategy", "eta", "sigma", "knobs",
            "broadcasts_q10", "broadcasts_median", "broadcasts_q90"]
    out = pd.concat(parts, ignore_index=True)
    for measure in MEASURES:
        for q in ("q10", "median", "q90"):
            out[f"quality_{q}"] = out.get(f"quality_{q}", np.nan)
            sel = out["measure"] == measure
            out.loc[sel, f"quality_{q}"] = out.loc[sel, f"{measure}_{q}"]
    return out[cols + ["quality_q10", "quality_median", "quality_q90"]]


def reduce_runs(runs) -> dict:
    """Reduce the runs to the comparison's tables.

    Parameters
    ----------
    runs : DataFrame
        One row per run (``RUN_COLUMNS``).

    Returns
    -------
    dict of DataFrame
        ``runs`` (sorted), ``points``, ``fronts`` and ``levels`` (see the module docstring).
    """
    runs = runs.sort_values(["system", "rule", "point", "seed"], ignore_index=True)
    points = _points(runs)
    return {"runs": runs, "points": points, "fronts": _fronts(points), "levels": _levels(runs, points)}


def _meta(batches, seeds) -> dict:
    from ..io import package_versions

    return {
        "what": "Pareto fronts of broadcasts against disagreement for each triggering rule (issue 16); "
                "made by `make compare` (python -m petlab.products.compare)",
        # the setups' computed numbers (c, the seeded x0) rounded as results: the runs use the exact ones
        "systems": {s: rounded_tree(get_setup(s).describe()) for s in sorted({b.system for b in batches})},
        "rules": {r: [b.strategy + f" eta={b.eta:g} sigma={b.sigma:g}" for b in batches if b.rule == r]
                  for r in sorted({b.rule for b in batches})},
        "seeds": list(seeds), "decimate": DECIMATE, "level_factor": LEVEL_FACTOR, "final_level": FINAL_LEVEL,
        "measures": {"mean_disagreement": "time average of max_ij |x_i - x_j| over [0, T] (primary)",
                     "final_disagreement": "max_ij |x_i - x_j| at T"},
        "broadcasts": "total over agents, the initial exchange at t = 0 included",
        "batches": len(batches), "versions": package_versions(),
    }


def write_tables(out_dir, tables: dict, batches, seeds) -> None:
    """The four CSV tables and meta.json, each written atomically (numbers as :mod:`petlab.precision` says)."""
    from ..io import write_bytes_atomic

    out_dir = Path(out_dir)
    for name, df in tables.items():
        write_bytes_atomic(out_dir / f"{name}.csv", table_csv(df))
    write_bytes_atomic(out_dir / "meta.json", (json.dumps(_meta(batches, seeds), indent=1, sort_keys=True) + "\n").encode())


def read_comparison(folder=None) -> dict:
    """The tables of a comparison folder.

    Parameters
    ----------
    folder : path
        Default: the repository's ``data/comparison/`` (the committed tables), in the checkout around
        the current folder.

    Returns
    -------
    dict
        ``runs``, ``points``, ``fronts``, ``levels`` (DataFrames) and ``meta`` (dict).
    """
    import pandas as pd

    folder = in_repository(OUT_DIR) if folder is None else Path(folder)
    missing = [n for n in ("runs", "points", "fronts", "levels") if not (folder / f"{n}.csv").exists()]
    if missing:
        raise PetlabValueError(f"{folder.name}/ lacks {', '.join(m + '.csv' for m in missing)}; run `make compare`")
    out = {n: pd.read_csv(folder / f"{n}.csv") for n in ("runs", "points", "fronts", "levels")}
    out["meta"] = json.loads((folder / "meta.json").read_text())
    return out


# ----------------------------------------------------------------------------------------------
# conclusions: who communicates least, and the reproduction report's row
# ----------------------------------------------------------------------------------------------
def least_communication(levels, measure: str = "mean_disagreement"):
    """Per system, the rules ranked by the broadcasts they need to reach the level (mean over seeds).

    Only rules whose every seed reaches the level are ranked; periodic sampling is kept as the
    reference.

    Parameters
    ----------
    levels : DataFrame
        ``levels.csv``.
    measure : str

    Returns
    -------
    DataFrame
        system, rank, rule, broadcasts_mean, ci_low, ci_high, level, at_grid_edge.
    """
    t = levels[(levels["measure"] == measure) & (levels["reached"] == levels["seeds"])].copy()
    t = t.sort_values(["system", "broadcasts_mean"], ignore_index=True)
    t["rank"] = t.groupby("system").cumcount() + 1
    return t[["system", "rank", "rule", "broadcasts_mean", "ci_low", "ci_high", "level", "at_grid_edge"]]


def _pair_verdict(levels, system: str, model: str, held: str, measure: str):
    """('fewer' | 'more' | 'same' | None, text) for a model-based rule against its held-value twin."""
    t = levels[(levels["system"] == system) & (levels["measure"] == measure)].set_index("rule")
    if model not in t.index or held not in t.index:
        return None, ""
    a, b = t.loc[model], t.loc[held]
    if a["reached"] < a["seeds"] or b["reached"] < b["seeds"]:
        return None, f"{model} {int(a['reached'])}/{int(a['seeds'])} seeds, {held} {int(b['reached'])}/{int(b['seeds'])}"
    text = (f"{model} {a['broadcasts_mean']:.0f} [{a['ci_low']:.0f}, {a['ci_high']:.0f}] vs "
            f"{held} {b['broadcasts_mean']:.0f} [{b['ci_low']:.0f}, {b['ci_high']:.0f}]")
    if a["ci_high"] < b["ci_low"]:
        return "fewer", text
    if a["ci_low"] > b["ci_high"]:
        return "more", text
    return "same", text


MODEL_BASED_CLAIM = ("model-based triggering (models of the neighbours, eq:models) saves communication against "
                     "holding their last values (ZOH)")
MODEL_BASED_WHERE = "sec:one (Introduction); sec:two (models eq:models)"


def model_based_claim_row(levels=None, measure: str = "mean_disagreement") -> dict:
    """The reproduction report's row for the claim that model-based triggering saves communication.

    The claim (sec:one): agents that propagate models of their neighbours (eq:models) instead of
    holding their last values (ZOH, ``LiuHill12``, ``Zhu14``) need fewer events.  It is judged on
    the comparison's fronts at equal time-averaged disagreement (``LEVEL_FACTOR`` × periodic
    sampling's), for each pair of a model-based rule and its held-value twin
    (``MODEL_PAIRS``), on every system where the two differ (not single integrators,
    where ``G = I``): ``holds empirically`` when the model-based rule needs fewer broadcasts
    (95 % intervals apart) in every pair on every system, ``differs`` when it never does, and
    ``depends on the system`` otherwise.

    Parameters
    ----------
    levels : DataFrame, optional
        ``levels.csv`` (default: the committed one in ``data/comparison/``).

    Returns
    -------
    dict
        Keys of ``data/reproduction/claims.csv``: claim, where, paper_value, reproduced_value,
        status, explanation.
    """
    if levels is None:
        levels = read_comparison()["levels"]
    verdicts, parts, by_pair = [], [], {}
    for system in sorted(set(levels["system"]) - {"single-integrator"}):
        texts = []
        for model, held in MODEL_PAIRS:
            v, text = _pair_verdict(levels, system, model, held, measure)
            if v is not None:
                verdicts.append(v)
                by_pair.setdefault(f"{model} vs {held}", []).append(f"{system} {v}")
            if text:
                texts.append(f"{text} ({v or 'not reached'})")
        parts.append(f"{system}: " + "; ".join(texts))
    if verdicts and all(v == "fewer" for v in verdicts):
        status = "holds empirically"
    elif verdicts and not any(v == "fewer" for v in verdicts):
        status = "differs"
    else:
        status = "depends on the system"
    n_fewer = sum(v == "fewer" for v in verdicts)
    per_pair = {k: {x.endswith(" fewer") for x in v} for k, v in by_pair.items()}
    if status == "depends on the system" and all(len(v) == 1 for v in per_pair.values()):
        status_note = "the verdict depends on the trigger rule (each pair gives the same answer on every system); "
    else:
        status_note = ""
    return {
        "claim": MODEL_BASED_CLAIM,
        "where": MODEL_BASED_WHERE,
        "paper_value": "the model-based approach offers better performance than ZOH and reduces the generation of "
                       "events (no number printed)",
        "reproduced_value": "broadcasts to reach the time-averaged disagreement of periodic sampling x "
                            f"{LEVEL_FACTOR:g}, mean [95% CI] over seeds: " + " | ".join(parts),
        "status": status,
        "explanation": status_note + f"model-based rule needs fewer broadcasts in {n_fewer} of {len(verdicts)} (system, rule pair) "
                       "comparisons (" + "; ".join(f"{k}: {', '.join(v)}" for k, v in by_pair.items()) + "); 'same' = "
                       "95% intervals overlap; Pareto fronts over each rule's knobs, 10 delay seeds a point, broadcasts "
                       "interpolated on each seed's front (petlab.products.compare, data/comparison/levels.csv); "
                       "single integrators left out (G = I: the two are the same rule)",
    }


@claim("model_based_saves", claim=MODEL_BASED_CLAIM, where=MODEL_BASED_WHERE,
       statuses=("holds empirically", "differs", "depends on the system"))
def _model_based_report_row(ctx):
    """The report's row on the claim (none until ``make compare`` has written ``levels.csv``)."""
    levels = output_path(OUT_DIR / "levels.csv")
    if levels is None or not levels.exists():
        return None
    r = model_based_claim_row()
    return Outcome(r["paper_value"], r["reproduced_value"], r["status"], r["explanation"])


#: Colours and markers of the rules in the figures (the paper's rules solid, the literature's dashed).
RULE_STYLE = {
    "theorem3-state": ("#d62728", "o", "-"), "theorem2": ("#ff7f0e", "s", "-"), "zoh": ("#1f77b4", "v", "-"),
    "periodic": ("black", "*", "-"), "relative": ("#2ca02c", "^", "--"), "relative-model": ("#2ca02c", "^", "-"),
    "dynamic": ("#9467bd", "D", "--"), "dynamic-model": ("#9467bd", "D", "-"), "zoh-exp": ("#8c564b", "x", "--"),
    "zoh-exp-model": ("#8c564b", "x", "-"),
    "dfj": ("#e377c2", "P", "--"),
}


def plot_fronts(fronts, system: str, measure: str = "mean_disagreement", ax=None, level: float | None = None):
    """Each rule's Pareto front on one system: median broadcasts against median disagreement, with
    the 10-90 % spread over seeds as error bars on both axes (log-log).

    Parameters
    ----------
    fronts : DataFrame
        ``fronts.csv``.
    system : str
    measure : str
    ax : matplotlib Axes, optional
    level : float, optional
        Drawn as a horizontal line.

    Returns
    -------
    matplotlib.figure.Figure
    """
    from ..plotting import subplots as _subplots

    if ax is None:
        fig, ax = _subplots(figsize=(5.2, 3.8))
    else:
        fig = ax.figure
    f = fronts[(fronts["system"] == system) & (fronts["measure"] == measure)]
    for rule, g in f.groupby("rule", sort=True):
        g = g.sort_values("order")
        color, marker, ls = RULE_STYLE.get(rule, ("grey", ".", ":"))
        x, y = g["broadcasts_median"].to_numpy(), g["quality_median"].to_numpy()
        ax.errorbar(x, y, xerr=[x - g["broadcasts_q10"], g["broadcasts_q90"] - x],
                    yerr=[y - g["quality_q10"], g["quality_q90"] - y], color=color, marker=marker, ls=ls,
                    ms=4, lw=1.0, elinewidth=0.6, capsize=1.5, label=rule)
    if level is not None:
        ax.axhline(level, color="grey", lw=0.8, ls=":", label="level")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("total broadcasts (median over seeds)")
    ax.set_ylabel({"mean_disagreement": "time-averaged disagreement", "final_disagreement": "final disagreement"}
                  [measure])
    ax.set_title(system)
    return fig


def main(argv=None) -> int:
    """``python -m petlab.products.compare [--workers K] [--out DIR] [--batches DIR] [--system S ...]
    [--rule R ...]``."""
    import argparse
    import time

    ap = argparse.ArgumentParser(prog="python -m petlab.products.compare", description=main.__doc__)
    ap.add_argument("--out", default=str(OUT_DIR), help="folder of the tables (default data/comparison)")
    ap.add_argument("--batches", default=str(BATCH_DIR), help="folder of the per-batch files (resume)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--system", action="append", choices=list(SYSTEMS))
    ap.add_argument("--rule", action="append", choices=list(RULES))
    ap.add_argument("--progress", action="store_true", help="show a progress bar (tqdm) over the batches")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    try:
        info = run_comparison(args.out, batch_dir=args.batches, systems=args.system, rules=args.rule,
                              workers=args.workers, progress=args.progress)
    except PetlabValueError as exc:
        print(f"error: {exc}", flush=True)
        return 2
    print(f"comparison: {info['batches']} batches ({info['ran']} run, {info['skipped']} found on disk), "
          f"{len(info['tables']['runs'])} runs, {time.perf_counter() - t0:.1f} s wall", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
