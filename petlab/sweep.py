"""Parameter sweeps: a grid of runs, in local worker processes or on a dask cluster, resumable.

A grid file is TOML with three tables::

    [base]            # the configuration every run starts from
    config = "paper_example.toml"   # a run config (path relative to the grid file), and/or
    [base.run]                      # inline tables of a run config (see petlab.config.SCHEMA),
    horizon = 5.0                   # which replace the same keys of the file's tables

    [grid]            # lists; the runs are their Cartesian product (one row per run)
    eta = [2.0, 10.85]
    delay_bound = [0.006, 0.014]
    seed = [0, 1, 2]

    [sweep]           # options (all optional)
    delays = "scale"  # "scale": the base delay set times delay_bound / base delay_bound; "keep": unchanged
    graph_seed = 0    # seed of the random chords of graph = "ring_with_chords"

Grid keys (:data:`GRID_KEYS`): ``strategy``, ``graph`` (``"base"``, ``"path"``, ``"ring"``,
``"ring_with_chords"``), ``agents`` (N), ``sampling_period`` (h), ``delay_bound`` (d),
``delay_set`` (lists of delays in seconds, given instead of scaled), ``eta``, ``sigma``, ``b``,
``horizon``, ``seed``.  A key the loader does not know is an error.

Decisions (also written in the report):

* Rows are in the order of the Cartesian product over :data:`GRID_KEYS` in that fixed order
  (seed varies fastest), whatever the order of the keys in the file.
* ``delays = "scale"`` multiplies the base delay set (or fixed delay) by ``d / d_base`` and rounds
  to 1e-12 s, so the largest delay stays at the bound (the paper's {0.010, 0.012, 0.014} s with
  d = 0.014 s becomes {0.005, 0.006, 0.007} s at d = 0.007 s).  ``"keep"`` leaves the set alone
  (every d must then be at least its largest delay).
* When N differs from the base config's N, the initial states are drawn (ASSUMPTION, the paper
  has only N = 4) uniformly in ``[min x0_base, max x0_base]`` from
  ``numpy.random.default_rng(SeedSequence([seed, N]))``, so they are deterministic in (seed, N);
  the ``x0`` column says ``"base"`` or ``"drawn"``.  With the base N the base x0 is used.
* ``c`` is the base config's (default ``1/λ2`` of each run's own graph); ``P`` and ``alpha`` are
  the base config's (P solves eq:LMI, which does not depend on the graph).
* A point whose configuration is refused (e.g. ``c < 1/λ₂`` on its graph) and a run that raises
  a :class:`~petlab._validate.PetlabError` while simulating (e.g. a diverging state) become rows
  with ``status`` = the message and NaN metrics, and the sweep goes on; any other exception stops
  the sweep (a bug, not a result).  The grid file itself (tables, keys, axis values) is validated
  before any run starts.

Runs that share a system (A, B, graph, P, c, h, d, delays, faults, horizon, strategy) form a
*batch*: one call of :func:`petlab.simulate_batch` with per-run η, σ, b, seeds and initial states.
Workers (local processes or dask) get batches, split so that every worker has work.

Each run's row is written atomically to ``DIR/runs/<key>.json`` as soon as its batch completes,
where ``key`` is a SHA-256 of the run's fully resolved configuration; a sweep started again skips
every run that already has its file (resume, also after a worker or the whole sweep was killed).
At the end ``DIR/sweep.csv`` (the tidy table) and ``DIR/meta.json`` (grid, base config, seeds,
provenance) are written, atomically.  While a sweep runs, ``DIR/sweep.lock`` is held (``flock``):
a second sweep on the same folder refuses to start.  The wall-time column ``wall_s`` (the batch's
wall time divided among its runs) is the only one that differs between two executions.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import os
import time
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from ._validate import (
    PetlabError,
    PetlabTypeError,
    PetlabValueError,
    as_choice,
    as_int,
    as_matrix,
    as_scalar,
    check_scheduler,
)
from .config import SCHEMA, Config, config_from_dict, load_config, run_config
from .delays import seconds_to_steps
from .io import json_default
from .precision import rounded, table_csv
from .simulate import simulate_batch
from .strategies import Theorem3, get_strategy

__all__ = [
    "GRID_KEYS",
    "GRAPH_FAMILIES",
    "TABLE_COLUMNS",
    "SweepGrid",
    "SweepResult",
    "load_grid",
    "grid_from_dict",
    "run_sweep",
    "run_one",
    "run_key",
    "read_table",
    "sweep_summary",
    "plot_sweep",
]

#: Grid axes in the order of the Cartesian product (the last varies fastest).
GRID_KEYS = (
    "strategy", "graph", "agents", "sampling_period", "delay_bound", "delay_set",
    "eta", "sigma", "b", "horizon", "seed",
)
GRAPH_FAMILIES = ("base", "path", "ring", "ring_with_chords")  # "base" and Graph.FAMILIES
_SWEEP_OPTIONS = ("delays", "graph_seed")
_TOP_TABLES = ("base", "grid", "sweep")
#: Version of the per-run file format (part of every run key: a new format redoes the runs).
SWEEP_FORMAT = 2

#: Columns of ``sweep.csv`` in order.
TABLE_COLUMNS = (
    # parameters
    "run", "key", "strategy", "graph", "agents", "edges", "sampling_period", "delay_bound", "delay_steps",
    "delay_set", "eta", "sigma", "b", "c", "horizon", "seed", "x0",
    # outcome
    "status", "broadcasts_mean", "broadcasts_max", "broadcasts_total", "min_inter_event_time",
    "min_inter_event_above_d", "final_disagreement", "max_disagreement",
    # bounds (petlab.bounds)
    "beta", "V0", "V_M", "disagreement_bound", "final_within_bound", "eta_rhs", "eta_holds", "upsilon",
    "be_upsilon_max", "upsilon_condition", "etadel_rhs", "etadel_holds", "etadel_slope",
    # the only non-deterministic column
    "wall_s",
)


# ------------------------------------------------------------------------------------------------
# grid file
# ------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class SweepGrid:
    """A validated sweep: the base configuration, the axes and the options.

    Use :func:`load_grid` or :func:`grid_from_dict`; :meth:`runs` expands the grid into
    fully resolved run configurations (validated, before any work is done).

    Attributes
    ----------
    base : Config
        The configuration every run starts from (``[base]``).
    axes : dict of str -> list
        The ``[grid]`` lists, keys among :data:`GRID_KEYS`.
    delays : {"scale", "keep"}
        ``[sweep] delays``: scale the base delays with ``delay_bound``, or keep them.
    graph_seed : int
        Seed of the random chords of ``graph = "ring_with_chords"``.
    source : str or None
        Where the grid came from (a file path), for messages.
    raw : dict
        The grid as parsed (JSON-safe), recorded in ``meta.json``.
    """

    base: Config
    axes: dict
    delays: str = "scale"
    graph_seed: int = 0
    source: str | None = None
    raw: dict = field(default_factory=dict, repr=False)

    def __len__(self) -> int:
        return math.prod(len(v) for v in self.axes.values()) if self.axes else 1

    def points(self) -> list[dict]:
        """The grid points (dicts over the given axes) in table order.

        Returns
        -------
        list of dict
            One dict per point, the Cartesian product over :data:`GRID_KEYS` (the last fastest).
        """
        keys = [k for k in GRID_KEYS if k in self.axes]
        return [dict(zip(keys, combo)) for combo in itertools.product(*(self.axes[k] for k in keys))]

    def runs(self) -> list[dict]:
        """Every run as a spec ``{"run", "key", "labels", "config"}`` (plain, picklable).

        Returns
        -------
        list of dict
            One spec per grid point, in table order; a point whose configuration is refused
            has ``"config": None`` and the message under ``"error"``.
        """
        specs = []
        for k, point in enumerate(self.points()):
            try:
                cfg, labels = self._resolve(point, k)
            except PetlabError as exc:  # a refused point is a failed row, not the end of the sweep
                what = {"format": SWEEP_FORMAT, "point": point, "base": self.base.to_dict()}
                key = hashlib.sha256(json.dumps(what, sort_keys=True, default=json_default).encode()).hexdigest()[:16]
                specs.append({"run": k, "key": key, "labels": {"graph": point.get("graph", "base"), "x0": ""},
                              "config": None, "point": point, "error": str(exc).replace("\n", " ")})
                continue
            cdict = cfg.to_dict()
            specs.append({"run": k, "key": run_key(cdict), "labels": labels, "config": cdict})
        return specs

    # -- one grid point -> one Config ------------------------------------------------------------
    def _resolve(self, point: dict, k: int) -> tuple[Config, dict]:
        base = self.base
        where = f"run {k} {point}"
        fam = point.get("graph", "base")
        N = point.get("agents", base.agents)
        changes: dict[str, Any] = {}
        if fam == "base":
            if N != base.agents:
                raise PetlabValueError(
                    f"{where}: agents = {N} differs from the base graph's {base.agents}; give a graph family "
                    f"in [grid] graph (one of {', '.join(repr(g) for g in GRAPH_FAMILIES[1:])})"
                )
            edges = base.edges
        else:
            edges = _family_edges(fam, N, self.graph_seed, where)
            changes.update(agents=N, edges=edges, weights=None)
        if N == base.agents:
            x0_label = "base"
        else:
            lo, hi = float(base.x0.min()), float(base.x0.max())
            rng = np.random.default_rng(np.random.SeedSequence([int(point.get("seed", base.seed)), int(N)]))
            changes["x0"] = rng.uniform(lo, hi, size=(N, base.x0.shape[1]))
            x0_label = "drawn"
        for name in ("strategy", "sampling_period", "eta", "sigma", "b", "horizon", "seed"):
            if name in point:
                changes[name] = point[name]
        # delays and their bound
        if "delay_set" in point:
            dset = list(point["delay_set"])
            changes.update(delay_set=dset, delay_bound=point.get("delay_bound", max(dset)))
        elif "delay_bound" in point:
            d = point["delay_bound"]
            changes["delay_bound"] = d
            if self.delays == "scale" and (base.delay_set is not None or base.delay_fixed):
                if base.delay_bound <= 0:
                    raise PetlabValueError(
                        f"{where}: [sweep] delays = 'scale' needs a base delay_bound > 0 to scale from; "
                        "give [grid] delay_set, or delays = 'keep'"
                    )
                factor = d / base.delay_bound
                if base.delay_set is not None:
                    changes["delay_set"] = [round(v * factor, 12) for v in base.delay_set]
                else:
                    changes["delay_fixed"] = round(base.delay_fixed * factor, 12)
        try:
            cfg = base.replace(**changes)
        except PetlabError as exc:
            raise type(exc)(f"{where}: {exc}") from None
        strat = get_strategy(cfg.strategy)
        if isinstance(strat, Theorem3) and int(seconds_to_steps(cfg.delay_bound, cfg.sampling_period)) < 1:
            raise PetlabValueError(
                f"{where}: strategy {cfg.strategy!r} needs delay_bound > 0 (Theorem 3's p = ceil(d/h) >= 1); "
                f"got delay_bound = {cfg.delay_bound:g}, sampling_period = {cfg.sampling_period:g}"
            )
        cfg.system()  # checks c >= 1/lambda2 and the design on this graph, before any run starts
        labels = {"graph": fam, "x0": x0_label}
        return cfg, labels


def _family_edges(fam: str, N: int, graph_seed: int, where: str) -> list:
    from .graph import Graph

    try:
        g = Graph.family(fam, N, seed=graph_seed)
    except PetlabError as exc:
        raise type(exc)(f"{where}: graph {fam!r}: {exc}") from None
    return g.edge_list()


def _axis(name: str, values, where: str) -> list:
    """Validate one [grid] list (every entry with the same check the config loader uses)."""
    if not isinstance(values, list) or not values:
        raise PetlabTypeError(f"{where}: [grid] {name} must be a non-empty list; got {values!r}")
    out = []
    for j, v in enumerate(values):
        label = f"grid.{name}[{j}]"
        if name == "strategy":
            if not isinstance(v, str):
                raise PetlabTypeError(f"{label} must be a strategy name; got {v!r}")
            get_strategy(v, label=label)  # a known name (and options)
            out.append(v)
        elif name == "graph":
            out.append(as_choice(label, v, GRAPH_FAMILIES))
        elif name == "agents":
            out.append(as_int(label, v, low=2))
        elif name == "seed":
            out.append(as_int(label, v, low=0))
        elif name in ("sampling_period", "eta", "b", "horizon"):
            out.append(as_scalar(label, v, low=0, low_open=True))
        elif name == "sigma":
            out.append(as_scalar(label, v, low=0, high=1, low_open=True, high_open=True))
        elif name == "delay_bound":
            out.append(as_scalar(label, v, low=0))
        elif name == "delay_set":
            arr = as_matrix(label, v, ndim=1, nonnegative=True)
            out.append([float(x) for x in arr])
        else:  # pragma: no cover - guarded by the caller
            raise PetlabValueError(f"unknown grid key {name!r}")
    if len({json.dumps(x) for x in out}) != len(out):
        raise PetlabValueError(f"{where}: [grid] {name} has repeated values {values!r}; each run must be distinct")
    return out


def grid_from_dict(raw: dict, *, base_dir: str | Path | None = None, source: str | None = None) -> SweepGrid:
    """Validate a parsed grid file (see the module docstring) into a :class:`SweepGrid`.

    Parameters
    ----------
    raw : dict
        The parsed TOML: tables ``base``, ``grid`` and (optionally) ``sweep``.
    base_dir : str or Path, optional
        Folder against which a relative ``[base] config`` path is resolved (default: the
        current folder).
    source : str, optional
        Where the grid came from, for error messages.

    Returns
    -------
    SweepGrid
        With every run resolved and validated.

    Raises
    ------
    PetlabValueError, PetlabTypeError
        An unknown table or key, or a value the config loader refuses.
    """
    where = source or "grid"
    if not isinstance(raw, dict):
        raise PetlabTypeError(f"{where}: a grid must be a table of tables")
    unknown = sorted(set(raw) - set(_TOP_TABLES))
    if unknown:
        raise PetlabValueError(f"{where}: unknown table(s) {unknown}; allowed tables: {', '.join(_TOP_TABLES)}")
    if "base" not in raw:
        raise PetlabValueError(f"{where}: the table [base] is missing (a config path and/or inline config tables)")
    for name in _TOP_TABLES:
        if name in raw and not isinstance(raw[name], dict):
            raise PetlabTypeError(f"{where}: [{name}] must be a table; got {type(raw[name]).__name__}")
    base_raw = dict(raw["base"])
    bad = sorted(set(base_raw) - set(SCHEMA) - {"config"})
    if bad:
        raise PetlabValueError(
            f"{where}: unknown key(s) {bad} in [base]; allowed: 'config' and the config tables {', '.join(SCHEMA)}"
        )
    cfg_path = base_raw.pop("config", None)
    if cfg_path is not None:
        if not isinstance(cfg_path, str):
            raise PetlabTypeError(f"{where}: [base] config must be a path string; got {cfg_path!r}")
        p = Path(cfg_path)
        if not p.is_absolute():
            p = Path(base_dir or ".") / p
        base = load_config(p)
        merged = base.to_dict()
        for table, values in base_raw.items():
            if not isinstance(values, dict):
                raise PetlabTypeError(f"{where}: [base.{table}] must be a table")
            merged.setdefault(table, {}).update(values)
            if table == "delays" and ("set" in values or "fixed" in values):
                merged["delays"].pop("fixed" if "set" in values else "set", None)
        base = config_from_dict(merged, source=f"{where} [base] ({p})")
    else:
        base = config_from_dict(base_raw, source=f"{where} [base]")
    grid_raw = raw.get("grid", {})
    bad = sorted(set(grid_raw) - set(GRID_KEYS))
    if bad:
        raise PetlabValueError(f"{where}: unknown key(s) {bad} in [grid]; allowed keys: {', '.join(GRID_KEYS)}")
    axes = {k: _axis(k, grid_raw[k], where) for k in GRID_KEYS if k in grid_raw}
    opts = raw.get("sweep", {})
    bad = sorted(set(opts) - set(_SWEEP_OPTIONS))
    if bad:
        raise PetlabValueError(f"{where}: unknown key(s) {bad} in [sweep]; allowed keys: {', '.join(_SWEEP_OPTIONS)}")
    delays = as_choice("sweep.delays", opts.get("delays", "scale"), ("scale", "keep"))
    graph_seed = as_int("sweep.graph_seed", opts.get("graph_seed", 0), low=0)
    grid = SweepGrid(base=base, axes=axes, delays=delays, graph_seed=graph_seed, source=source,
                     raw=json.loads(json.dumps(raw, default=str)))
    grid.runs()  # resolve and validate every run before any work is done
    return grid


def load_grid(path) -> SweepGrid:
    """Read and validate a grid TOML file (relative ``[base] config`` paths are taken from its folder).

    Parameters
    ----------
    path : str or Path
        The grid file (see the module docstring for its tables).

    Returns
    -------
    SweepGrid

    Raises
    ------
    PetlabValueError
        When the file does not exist or is not valid TOML (and see :func:`grid_from_dict`).
    """
    p = Path(path)
    if not p.is_file():
        raise PetlabValueError(f"grid file {str(p)!r} does not exist")
    try:
        raw = tomllib.loads(p.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise PetlabValueError(f"grid file {str(p)!r} is not valid TOML: {exc}") from None
    return grid_from_dict(raw, base_dir=p.parent, source=str(p))


def run_key(config_dict: dict) -> str:
    """Stable key of a run: SHA-256 (first 16 hex digits) of its resolved configuration as sorted JSON."""
    what = {"format": SWEEP_FORMAT, "config": config_dict}
    text = json.dumps(what, sort_keys=True, default=json_default)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


# ------------------------------------------------------------------------------------------------
# bounds of one run
# ------------------------------------------------------------------------------------------------
def _bounds_row(system, cfg: Config) -> dict:
    """The theorems' bound values for one run, all from :mod:`petlab.bounds`.

    ``disagreement_bound`` is the square root of eq:disagreement's ``Nη/(βλ_min(P))`` (a distance,
    comparable with ``max_{i,j}‖x_i − x_j‖``).  ``eta_rhs``/``etadel_rhs`` are the right-hand sides of
    eq:eta (Theorem 2) and eq:etadel (Theorem 3, as printed) at the run's η, maximised over agents;
    ``*_holds`` says whether η exceeds them; ``etadel_slope`` is ``lim RHS(η)/η`` (some η satisfies
    eq:etadel iff it is < 1 and Υ < 1/b_e).  NaN where a theorem does not apply (d < h for Theorem 3).
    """
    from . import bounds

    eta = cfg.eta
    h, d, b = cfg.sampling_period, cfg.delay_bound, cfg.b
    out: dict[str, Any] = {"beta": float(system.beta), "V0": float(bounds.V0(system, cfg.x0)),
                           "V_M": float(bounds.V_M(system, cfg.x0, eta))}
    out["disagreement_bound"] = float(np.sqrt(bounds.disagreement_bound(system, eta)))
    c2 = bounds.eta_condition_theorem2(system, cfg.x0, h, b)
    out.update(eta_rhs=float(np.max(c2.rhs(eta))), eta_holds=c2.holds(eta))
    if int(seconds_to_steps(d, h)) < 1:  # Theorem 3 needs p = ceil(d/h) >= 1
        out.update(upsilon=math.nan, be_upsilon_max=math.nan, upsilon_condition=False, etadel_rhs=math.nan,
                   etadel_holds=False, etadel_slope=math.nan)
        return out
    uc = bounds.upsilon_condition(system, h, d, b)
    c3 = bounds.eta_condition_theorem3(system, cfg.x0, h, d, b)
    out.update(
        upsilon=float(uc.Upsilon.value), be_upsilon_max=float(uc.Upsilon.value / np.min(uc.inv_b_e)),
        upsilon_condition=uc.holds, etadel_rhs=float(np.max(c3.rhs(eta))), etadel_holds=c3.holds(eta),
        etadel_slope=float(c3.slope),
    )
    return out


# ------------------------------------------------------------------------------------------------
# batches of runs (executed in a worker)
# ------------------------------------------------------------------------------------------------
#: Per-run values inside a batch; everything else of a run's configuration is shared by its batch.
_PER_RUN_KEYS = (("trigger", "eta"), ("trigger", "sigma"), ("trigger", "b"), ("run", "seed"), ("initial", "x0"))


def batch_key(spec: dict) -> str:
    """What the runs of one batch share: the configuration without η, σ, b, the seed and x0."""
    if spec.get("config") is None:
        return f"failed-{spec['key']}"
    shared = json.loads(json.dumps(spec["config"], default=json_default))
    for table, key in _PER_RUN_KEYS:
        shared.get(table, {}).pop(key, None)
    return hashlib.sha256(json.dumps(shared, sort_keys=True).encode()).hexdigest()[:16]


def _params_row(spec: dict, cfg: Config | None, system) -> dict:
    if cfg is None:
        p = spec["point"]
        row = {k: p.get(k, math.nan) for k in TABLE_COLUMNS}
        row.update(run=spec["run"], key=spec["key"], graph=spec["labels"]["graph"], x0="")
        return row
    h = cfg.sampling_period
    return {
        "run": spec["run"], "key": spec["key"], "strategy": cfg.strategy, "graph": spec["labels"]["graph"],
        "agents": cfg.agents, "edges": len(cfg.edges), "sampling_period": h, "delay_bound": cfg.delay_bound,
        "delay_steps": int(seconds_to_steps(cfg.delay_bound, h)),
        "delay_set": ";".join(repr(rounded(v)) for v in (cfg.delay_set if cfg.delay_set is not None
                                                         else [cfg.delay_fixed or 0.0])),
        "eta": cfg.eta, "sigma": cfg.sigma, "b": cfg.b, "c": float(system.c), "horizon": cfg.horizon,
        "seed": cfg.seed, "x0": spec["labels"]["x0"],
    }


_NAN_OUTCOME = dict(broadcasts_mean=math.nan, broadcasts_max=math.nan, broadcasts_total=math.nan,
                    min_inter_event_time=math.nan, min_inter_event_above_d=False,
                    final_disagreement=math.nan, max_disagreement=math.nan)


def _finish_row(row: dict, cfg: Config | None, system, outcome: dict | None, status: str, wall_s: float) -> dict:
    row["status"] = status
    row.update(outcome if outcome is not None else _NAN_OUTCOME)
    if cfg is not None:
        row.update(_bounds_row(system, cfg))
        row["final_within_bound"] = bool(row["final_disagreement"] <= row["disagreement_bound"])
    else:
        row["final_within_bound"] = False
    row["wall_s"] = wall_s
    return {k: row.get(k, math.nan) for k in TABLE_COLUMNS}


def _outcome(counts, miet_agents, final_dis, max_dis, d) -> dict:
    miet = float(np.min(miet_agents))
    return dict(broadcasts_mean=float(np.mean(counts)), broadcasts_max=int(np.max(counts)),
                broadcasts_total=int(np.sum(counts)), min_inter_event_time=miet, min_inter_event_above_d=bool(miet > d),
                final_disagreement=float(final_dis), max_disagreement=float(max_dis))


def run_batch(specs: list[dict]) -> list[tuple[dict, dict]]:
    """Simulate runs that share a system (one :func:`batch_key`) in one kernel call; ``(spec, row)`` pairs.

    A batch whose call raises a :class:`PetlabError` (one run diverged, say) is run again run by run,
    so that only the failing runs get a failed row.
    """
    t0 = time.perf_counter()
    if specs[0].get("config") is None:
        return [(s, _finish_row(_params_row(s, None, None), None, None, None, s["error"], 0.0)) for s in specs]
    cfgs = [config_from_dict(s["config"], source=f"sweep run {s['run']}") for s in specs]
    c0 = cfgs[0]
    system = c0.system()
    strat = get_strategy(c0.strategy)
    outcomes: list = []
    if strat.continuous:
        for cfg in cfgs:
            try:
                res = run_config(cfg)
                outcomes.append((_outcome(res.broadcast_counts, res.min_inter_event_time, res.final_disagreement,
                                          res.max_disagreement, cfg.delay_bound), "ok"))
            except PetlabError as exc:
                outcomes.append((None, str(exc).replace("\n", " ")))
    else:
        try:
            ens = simulate_batch(
                system, np.stack([c.x0 for c in cfgs]), sampling_period=c0.sampling_period, horizon=c0.horizon,
                strategy=strat, eta=[c.eta for c in cfgs], sigma=[c.sigma for c in cfgs], b=[c.b for c in cfgs],
                delay_bound=c0.delay_bound, delays=c0.delay_model(), seeds=[c.seed for c in cfgs], faults=c0.faults,
                allow_unstable=True,
            )
        except PetlabError as exc:
            if len(specs) > 1:
                return [pair for s in specs for pair in run_batch([s])]
            ens, outcomes = None, [(None, str(exc).replace("\n", " "))]
        for r, cfg in enumerate(cfgs if ens is not None else ()):
            outcomes.append((_outcome(ens.broadcast_counts[r], ens.min_inter_event_time[r], ens.final_disagreement[r],
                                      ens.max_disagreement[r], cfg.delay_bound), "ok"))
    wall = (time.perf_counter() - t0) / len(specs)
    return [(s, _finish_row(_params_row(s, cfg, system), cfg, system, out, status, wall))
            for s, cfg, (out, status) in zip(specs, cfgs, outcomes)]


def run_one(spec: dict) -> dict:
    """The table row of one run spec (from :meth:`SweepGrid.runs`)."""
    return run_batch([spec])[0][1]


def make_batches(todo: list[dict], workers: int) -> list[list[dict]]:
    """Group run specs by :func:`batch_key`, then split the groups so every worker gets work."""
    groups: dict[str, list] = {}
    for spec in todo:
        groups.setdefault(batch_key(spec), []).append(spec)
    batches = list(groups.values())
    if workers > 1 and len(batches) < 2 * workers:
        target = max(1, math.ceil(len(todo) / (2 * workers)))
        batches = [b[i:i + target] for b in batches for i in range(0, len(b), target)]
    return batches


# ------------------------------------------------------------------------------------------------
# the sweep
# ------------------------------------------------------------------------------------------------
@dataclass
class SweepResult:
    """What :func:`run_sweep` did: the table, where it is, and how many runs were reused.

    Attributes
    ----------
    table : pandas.DataFrame
        One row per run in grid order, columns :data:`TABLE_COLUMNS`.
    out_dir : Path
        The output folder.
    n_runs, n_reused, n_computed : int
        Runs in the grid, taken from existing run files, and simulated now.
    executor : str
        What ran the batches: ``"in-process"``, ``"local processes (W)"`` or ``"dask <address>"``.
    wall_s : float
        Wall time of the sweep in seconds.
    """

    table: Any  # pandas.DataFrame, one row per run in grid order
    out_dir: Path
    n_runs: int
    n_reused: int
    n_computed: int
    executor: str
    wall_s: float

    @property
    def csv(self) -> Path:
        """Path of the table, ``out_dir/sweep.csv``."""
        return self.out_dir / "sweep.csv"


def _run_file(out: Path, key: str) -> Path:
    return out / "runs" / f"{key}.json"


def _read_run(path: Path, spec: dict) -> dict | None:
    """A finished run's row, or None when missing or not this spec's (then it is run again)."""
    if spec.get("config") is None:
        return None  # a refused point is cheap: its row is made again
    try:
        data = json.loads(path.read_text())
    except (FileNotFoundError, json.JSONDecodeError, UnicodeDecodeError):
        return None
    if not isinstance(data, dict) or data.get("key") != spec["key"] or data.get("config") != spec["config"]:
        return None
    row = data.get("row")
    return row if isinstance(row, dict) and set(row) == set(TABLE_COLUMNS) else None


def _write_run(out: Path, spec: dict, row: dict) -> None:
    from .io import write_bytes_atomic

    # the stored row is the one the table is built from, so a resumed and a fresh sweep agree
    row = dict(row, run=spec["run"])
    text = json.dumps({"key": spec["key"], "config": spec["config"], "labels": spec["labels"], "row": row},
                      sort_keys=True, default=json_default) + "\n"
    write_bytes_atomic(_run_file(out, spec["key"]), text.encode())


def _iter_local(batches: list[list[dict]], workers: int):
    from .parallel import as_completed

    died = ("a sweep worker process died (killed, or out of memory); the finished runs are saved: run the same "
            "sweep again to resume")
    done = as_completed(run_batch, batches, workers=workers, died=died)
    try:
        for _, pairs in done:
            yield from pairs
    finally:
        done.close()  # stops the workers at once when the caller stops early


def _iter_dask(batches: list[list[dict]], client):
    from distributed import as_completed

    futs = [client.submit(run_batch, batch, key=f"petlab-sweep-{batch[0]['key']}-{len(batch)}", pure=False)
            for batch in batches]
    try:
        for fut in as_completed(futs, loop=client.loop):  # this client's loop: it need not be the default one
            yield from fut.result()
    finally:
        client.cancel([f for f in futs if not f.done()])


class _FolderLock:
    """An exclusive ``flock`` on ``DIR/sweep.lock`` for the duration of a sweep (released if the process dies)."""

    def __init__(self, out: Path):
        self.path = out / "sweep.lock"
        self.fh = None

    def __enter__(self):
        import fcntl

        self.fh = open(self.path, "a+")
        try:
            fcntl.flock(self.fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            self.fh.close()
            raise PetlabValueError(
                f"another sweep is running in {str(self.path.parent)!r} (it holds {self.path.name}); wait for it to "
                "finish or use another --out folder"
            ) from None
        return self

    def __exit__(self, *exc):
        import fcntl

        try:
            self.path.unlink()  # a finished sweep leaves no lock file behind
        except FileNotFoundError:
            pass
        fcntl.flock(self.fh, fcntl.LOCK_UN)
        self.fh.close()
        return False


def run_sweep(
    grid: SweepGrid | str | Path,
    out_dir,
    *,
    scheduler=None,
    workers: int | None = None,
    resume: bool = True,
    progress: bool = False,
    on_result: Callable[[dict], None] | None = None,
    wall_times: bool = True,
) -> SweepResult:
    """Run every point of ``grid``, write ``out_dir/runs/*.json``, ``sweep.csv`` and ``meta.json``.

    Parameters
    ----------
    grid : SweepGrid or path
        A grid (or a grid TOML file).
    out_dir : path
        Output folder; created if needed.
    scheduler : str or distributed.Client, optional
        A dask scheduler address (``"tcp://host:port"``) or a connected client: the runs are
        submitted to that cluster.  Default: local worker processes.
    workers : int, optional
        Number of local worker processes (default ``os.cpu_count()``; 1 runs in this process).
        Ignored with a scheduler (the cluster decides).
    resume : bool
        Skip runs whose result file exists (default).  ``False`` runs everything again.
    progress : bool
        A tqdm bar over runs (quiet by default).
    on_result : callable, optional
        Called with each new row after its file is written (e.g. to watch or interrupt).
    wall_times : bool
        Keep the ``wall_s`` column in the table (default).  ``False`` drops it from ``sweep.csv``
        and the returned table, so that the written files are byte-identical between executions
        (used by ``make figures``, whose outputs are committed); the per-run files keep it.

    Returns
    -------
    SweepResult

    Examples
    --------
    Two values of η on the paper's example, 0.2 s each, in this process:

    >>> import tempfile
    >>> import petlab
    >>> from petlab.paths import PAPER_EXAMPLE
    >>> grid = petlab.grid_from_dict({
    ...     "base": {"config": str(PAPER_EXAMPLE), "run": {"horizon": 0.2}},
    ...     "grid": {"eta": [2.0, 10.85]},
    ... })
    >>> with tempfile.TemporaryDirectory() as out:
    ...     res = petlab.run_sweep(grid, out, workers=1)
    >>> res.n_runs, res.n_computed
    (2, 2)
    >>> res.table["eta"].tolist()
    [2.0, 10.85]
    """

    if not isinstance(grid, SweepGrid):
        grid = load_grid(grid)
    out = Path(out_dir)
    workers = as_int("workers", workers if workers is not None else (os.cpu_count() or 1), low=1)
    resume = bool(resume)
    specs = grid.runs()
    t_start = time.perf_counter()

    (out / "runs").mkdir(parents=True, exist_ok=True)
    with _FolderLock(out):
        return _run_sweep_locked(grid, out, specs, scheduler, workers, resume, progress, on_result, wall_times,
                                 t_start)


def _run_sweep_locked(grid, out, specs, scheduler, workers, resume, progress, on_result, wall_times, t_start):
    import pandas as pd

    rows: dict[int, dict] = {}
    todo = []
    for spec in specs:
        row = _read_run(_run_file(out, spec["key"]), spec) if resume else None
        if row is None:
            todo.append(spec)
        else:
            rows[spec["run"]] = row
    n_reused = len(rows)

    client, own_client = None, False
    if scheduler is not None:
        from distributed import Client

        if isinstance(check_scheduler(scheduler), Client):
            client = scheduler
        else:
            client, own_client = Client(scheduler, set_as_default=False), True
        executor = f"dask {getattr(client.scheduler, 'address', 'cluster')}"
    else:
        executor = "in-process" if workers == 1 or len(make_batches(todo, workers)) <= 1 else f"local processes ({workers})"

    bar = None
    if progress and todo:
        from tqdm.auto import tqdm

        bar = tqdm(total=len(todo), desc="sweep", unit="run", mininterval=0.5)
    it: Any = ()
    try:
        if not todo:
            pass
        elif client is not None:
            it = _iter_dask(make_batches(todo, 2), client)
        else:
            batches = make_batches(todo, workers)
            it = _iter_local(batches, 1 if len(batches) <= 1 else workers)
        for spec, row in it:
            if spec.get("config") is not None:
                _write_run(out, spec, row)
            rows[spec["run"]] = json.loads(json.dumps(dict(row, run=spec["run"]), default=json_default))
            if bar is not None:
                bar.update(1)
            if on_result is not None:
                on_result(rows[spec["run"]])
    finally:
        if hasattr(it, "close"):  # stop the workers now, also when on_result or Ctrl-C interrupted the loop
            it.close()
        if bar is not None:
            bar.close()
        if own_client:
            client.close()

    columns = [c for c in TABLE_COLUMNS if wall_times or c != "wall_s"]
    table = pd.DataFrame([rows[s["run"]] for s in specs], columns=columns)
    _write_outputs(out, grid, specs, table)
    return SweepResult(table=table, out_dir=out, n_runs=len(specs), n_reused=n_reused,
                       n_computed=len(specs) - n_reused, executor=executor,
                       wall_s=time.perf_counter() - t_start)


def _write_outputs(out: Path, grid: SweepGrid, specs: list[dict], table) -> None:
    from .io import provenance, write_bytes_atomic

    write_bytes_atomic(out / "sweep.csv", table_csv(table))  # results to 6 digits; runs/*.json keep every bit
    seeds = sorted({int(s["config"]["run"]["seed"]) for s in specs if s.get("config") is not None})
    meta = {
        "what": "petlab parameter sweep: one row per run in sweep.csv, per-run results in runs/<key>.json",
        "grid_file": grid.source,
        "grid": grid.raw,
        "axes": grid.axes,
        "options": {"delays": grid.delays, "graph_seed": grid.graph_seed},
        "base": grid.base.to_dict(),
        "runs": len(specs),
        "seeds": seeds,
        "keys": [s["key"] for s in specs],
        "columns": list(table.columns),
        "nondeterministic_columns": [c for c in ("wall_s",) if c in table.columns],
        "format": SWEEP_FORMAT,
        "provenance": provenance(out),
    }
    text = json.dumps(meta, indent=2, sort_keys=True, default=json_default) + "\n"
    write_bytes_atomic(out / "meta.json", text.encode())


def read_table(out_dir):
    """Read ``out_dir/sweep.csv`` back as a DataFrame.

    Parameters
    ----------
    out_dir : str or Path
        The folder :func:`run_sweep` wrote.

    Returns
    -------
    pandas.DataFrame
        The table, one row per run.

    Raises
    ------
    PetlabValueError
        When there is no ``sweep.csv`` in ``out_dir``.
    """
    import pandas as pd

    p = Path(out_dir) / "sweep.csv"
    if not p.is_file():
        raise PetlabValueError(f"no sweep table at {str(p)!r}; run the sweep first")
    return pd.read_csv(p)


# ------------------------------------------------------------------------------------------------
# summaries and figures of a table (the numbers notebook 10 prints and draws)
# ------------------------------------------------------------------------------------------------
def sweep_summary(table, x: str, columns) -> "Any":
    """Mean, min and max of ``columns`` over the successful runs sharing each value of ``x``.

    Returns a DataFrame indexed by ``x`` with columns ``(column, "mean" | "min" | "max")``;
    the runs that share an ``x`` differ in the other axes (typically the seeds).
    """
    import pandas as pd

    columns = list(columns)
    bad = sorted(set(columns + [x]) - set(table.columns))
    if bad:
        raise PetlabValueError(f"unknown column(s) {bad}; the table has: {', '.join(table.columns)}")
    ok = table[table["status"] == "ok"]
    g = ok.groupby(x)[columns]
    out = pd.concat({"mean": g.mean(), "min": g.min(), "max": g.max()}, axis=1)
    return out.swaplevel(axis=1)[[(c, s) for c in columns for s in ("mean", "min", "max")]]


def plot_sweep(table, x: str, columns, *, labels: dict | None = None, references: dict | None = None,
               logx: bool = False, logy=(), xlabel: str | None = None, title: str | None = None):
    """One panel per column of ``columns`` against ``x``: mean over the other axes, min–max band.

    ``references`` maps a panel's column to ``(reference column, label)`` drawn dashed (its mean
    per ``x``), e.g. ``{"final_disagreement": ("disagreement_bound", "eq:disagreement")}``; a
    reference column named ``"x"`` draws the line ``y = x`` (e.g. the delay bound against the
    minimum inter-event time, eq:tkdelay).  Returns the Figure (never saves or shows).
    """
    import matplotlib.pyplot as plt

    columns = list(columns)
    labels, references = labels or {}, references or {}
    summ = sweep_summary(table, x, columns + [r for r, _ in references.values() if r != "x"])
    xs = summ.index.to_numpy(dtype=float)
    fig, axes = plt.subplots(1, len(columns), figsize=(3.6 * len(columns), 3.2), squeeze=False)
    for ax, col in zip(axes[0], columns):
        ax.fill_between(xs, summ[(col, "min")], summ[(col, "max")], color="C0", alpha=0.2, linewidth=0,
                        label="min–max over seeds")
        ax.plot(xs, summ[(col, "mean")], "o-", color="C0", label="mean")
        if col in references:
            ref, ref_label = references[col]
            ax.plot(xs, xs if ref == "x" else summ[(ref, "mean")], "--", color="C3", label=ref_label)
        ax.set_xlabel(xlabel or x)
        ax.set_ylabel(labels.get(col, col))
        if logx:
            ax.set_xscale("log")
        if col in logy:
            ax.set_yscale("log")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize="small")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return fig
