"""Run configurations in TOML (the user-facing file format; see data/paper_example.toml).

Tables and keys::

    [system]   A, B
    [graph]    agents, edges (1-based pairs), weights (optional); or family = "path" | "ring" |
               "ring_with_chords" with agents (and seed, for the chords) instead of edges
    [design]   P (optional: solved from eq:LMI when absent), alpha, c (default 1/λ2)
    [trigger]  sampling_period, delay_bound, eta, sigma, b
    [delays]   set (random from a finite set) or fixed (seconds); mode = "same" | "per-neighbour"
    [initial]  x0 (N rows of n)
    [run]      horizon, seed, strategy, allow_unstable (run a sampled loop that diverges anyway),
               memory_limit (bytes, or "2 GiB"; default a fraction of the available memory)
    [faults]   loss_probability, blackouts = [[agent, t_start, t_end], ...], allow_delay_above_bound

A key the loader does not know is an error, never ignored.
"""

from __future__ import annotations

import dataclasses
import os
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ._validate import PetlabTypeError, PetlabValueError, as_bool, as_choice, as_int, as_matrix, as_scalar
from .consensus import MultiAgentSystem
from .delays import DelayModel, FixedDelay, NoDelay, RandomDelay
from .graph import Graph
from .preflight import (
    B_RANGE,
    MAX_DELAY_STEPS,
    MAX_STEPS,
    check_count,
    parse_memory_limit,
    require_stable_sampled_loop,
)
from .simulate import DEFAULT_B, DEFAULT_SIGMA, Faults, SimulationResult, simulate
from .strategies import get_strategy
from .system import AgentDynamics

__all__ = ["Config", "load_config", "load_paper_example", "config_from_dict", "run_config", "SCHEMA"]

#: Allowed keys per table (the file format's contract).
SCHEMA: dict[str, tuple[str, ...]] = {
    "system": ("A", "B"),
    "graph": ("agents", "edges", "weights", "family", "seed"),
    "design": ("P", "alpha", "c"),
    "trigger": ("sampling_period", "delay_bound", "eta", "sigma", "b"),
    "delays": ("set", "fixed", "mode"),
    "initial": ("x0",),
    "run": ("horizon", "seed", "strategy", "allow_unstable", "memory_limit"),
    "faults": ("loss_probability", "blackouts", "allow_delay_above_bound"),
}
_REQUIRED = {"system": ("A", "B"), "graph": (), "trigger": ("sampling_period", "eta"), "initial": ("x0",)}


@dataclass(frozen=True)
class Config:
    """A validated run configuration (typed view of one TOML file).

    Build it with :func:`load_config` or :func:`config_from_dict`; change it with
    :meth:`replace` (validated again).  The fields are the TOML keys of :data:`SCHEMA`.

    Attributes
    ----------
    A, B : ndarray
        ``[system]``: the agents' matrices (eq:agents).
    agents : int
        ``[graph] agents``: N.
    edges : list of [int, int]
        ``[graph] edges``, 1-based (a ``family`` is resolved into its edges).
    weights : list of float or None
        ``[graph] weights``, one per edge.
    P, alpha, c
        ``[design]``: a solution of eq:LMI (or None: solved), its α, the coupling gain.
    sampling_period, delay_bound, eta, sigma, b : float
        ``[trigger]``: h, d, η, σ and b of eq:CondDelay and eq:deltadel.
    delay_set, delay_fixed, delay_mode
        ``[delays]``: a finite set of delays in seconds, or one fixed delay, and the mode.
    x0 : (N, n) ndarray
        ``[initial]``: initial states.
    horizon : float
        ``[run] horizon`` in seconds.
    seed : int
        ``[run] seed`` of the delay draws and losses.
    strategy : str
        ``[run] strategy``, a name of ``petlab.STRATEGY_NAMES`` (with options: ``"name:key=value,…"``).
    allow_unstable : bool
        ``[run] allow_unstable``: simulate even when periodic sampling at this h diverges
        (the sampled-loop pre-flight of :mod:`petlab.preflight` is skipped).
    memory_limit : float or None
        ``[run] memory_limit`` in bytes for what a run records (None: a fraction of the available memory).
    faults : Faults
        ``[faults]``.
    source : str or None
        File name the configuration was read from.
    """

    A: np.ndarray
    B: np.ndarray
    agents: int
    edges: list
    weights: list | None
    P: np.ndarray | None
    alpha: float | None
    c: float | None
    sampling_period: float
    delay_bound: float
    eta: float
    sigma: float
    b: float
    delay_set: list | None
    delay_fixed: float | None
    delay_mode: str
    x0: np.ndarray
    horizon: float
    seed: int
    strategy: str
    faults: Faults = field(default_factory=Faults)
    allow_unstable: bool = False
    memory_limit: int | None = None
    source: str | None = None

    # -- objects ------------------------------------------------------------------------------
    def graph(self) -> Graph:
        """The communication graph.

        Returns
        -------
        Graph
        """
        return Graph.from_edges(self.edges, agents=self.agents, weights=self.weights)

    def system(self) -> MultiAgentSystem:
        """The multi-agent system with its design (eq:LMI solved when no P is given).

        Returns
        -------
        MultiAgentSystem
        """
        return MultiAgentSystem(AgentDynamics(self.A, self.B), self.graph(), P=self.P, alpha=self.alpha, c=self.c)

    def delay_model(self) -> DelayModel:
        """The delay model of ``[delays]``.

        Returns
        -------
        DelayModel
            :class:`RandomDelay`, :class:`FixedDelay` or :class:`NoDelay`.
        """
        if self.delay_set is not None:
            return RandomDelay(self.delay_set, mode=self.delay_mode)
        if self.delay_fixed is not None and self.delay_fixed > 0:
            return FixedDelay(self.delay_fixed)
        return NoDelay()

    @property
    def delay_set_steps(self) -> list[int]:
        """The delays in sampling periods, ``p = ⌈delay/h⌉`` (``[0]`` without delays)."""
        from .delays import seconds_to_steps

        if self.delay_set is not None:
            return seconds_to_steps(self.delay_set, self.sampling_period).tolist()
        if self.delay_fixed:
            return [int(seconds_to_steps(self.delay_fixed, self.sampling_period))]
        return [0]

    def replace(self, **changes) -> "Config":
        """A copy with some fields changed, validated again.

        Parameters
        ----------
        **changes
            Field names of :class:`Config` and their new values (``strategy="zoh"``,
            ``eta=2.0``, ...); None removes an optional key.

        Returns
        -------
        Config
        """
        unknown = set(changes) - {f.name for f in dataclasses.fields(self)}
        if unknown:
            raise PetlabValueError(
                f"unknown config field(s) {sorted(unknown)}; allowed: {[f.name for f in dataclasses.fields(self)]}"
            )
        d = self.to_dict()
        flat = {
            "A": ("system", "A"), "B": ("system", "B"), "agents": ("graph", "agents"), "edges": ("graph", "edges"),
            "weights": ("graph", "weights"), "P": ("design", "P"), "alpha": ("design", "alpha"), "c": ("design", "c"),
            "sampling_period": ("trigger", "sampling_period"), "delay_bound": ("trigger", "delay_bound"),
            "eta": ("trigger", "eta"), "sigma": ("trigger", "sigma"), "b": ("trigger", "b"),
            "delay_set": ("delays", "set"), "delay_fixed": ("delays", "fixed"), "delay_mode": ("delays", "mode"),
            "x0": ("initial", "x0"), "horizon": ("run", "horizon"), "seed": ("run", "seed"),
            "strategy": ("run", "strategy"), "allow_unstable": ("run", "allow_unstable"),
            "memory_limit": ("run", "memory_limit"),
        }
        for key, value in changes.items():
            if key == "faults":
                f = Faults.coerce(value)
                d["faults"] = {"loss_probability": f.loss_probability, "blackouts": [list(x) for x in f.blackouts],
                               "allow_delay_above_bound": f.allow_delay_above_bound}
            elif key == "source":
                continue
            else:
                table, k = flat[key]
                d.setdefault(table, {})
                if value is None:
                    d[table].pop(k, None)
                else:
                    d[table][k] = value.tolist() if isinstance(value, np.ndarray) else value
            if key == "delay_set" and value is not None:
                d["delays"].pop("fixed", None)
            if key == "delay_fixed" and value is not None:
                d["delays"].pop("set", None)
        return config_from_dict(d, source=self.source)

    def to_dict(self) -> dict:
        """The TOML tables as plain Python (lists, floats).

        Returns
        -------
        dict
            Round-trips through :func:`config_from_dict`.
        """
        d: dict[str, Any] = {
            "system": {"A": self.A.tolist(), "B": self.B.tolist()},
            "graph": {"agents": self.agents, "edges": [list(e) for e in self.edges]},
            "design": {},
            "trigger": {"sampling_period": self.sampling_period, "delay_bound": self.delay_bound,
                        "eta": self.eta, "sigma": self.sigma, "b": self.b},
            "delays": {"mode": self.delay_mode},
            "initial": {"x0": self.x0.tolist()},
            "run": {"horizon": self.horizon, "seed": self.seed, "strategy": self.strategy,
                    "allow_unstable": self.allow_unstable},
            "faults": {"loss_probability": self.faults.loss_probability,
                       "blackouts": [list(x) for x in self.faults.blackouts],
                       "allow_delay_above_bound": self.faults.allow_delay_above_bound},
        }
        if self.weights is not None:
            d["graph"]["weights"] = list(self.weights)
        if self.P is not None:
            d["design"]["P"] = self.P.tolist()
        if self.alpha is not None:
            d["design"]["alpha"] = self.alpha
        if self.c is not None:
            d["design"]["c"] = self.c
        if self.delay_set is not None:
            d["delays"]["set"] = list(self.delay_set)
        if self.delay_fixed is not None:
            d["delays"]["fixed"] = self.delay_fixed
        if self.memory_limit is not None:
            d["run"]["memory_limit"] = self.memory_limit
        return d


def _table(raw: dict, name: str, where: str) -> dict:
    t = raw.get(name, {})
    if not isinstance(t, dict):
        raise PetlabTypeError(f"{where}: [{name}] must be a table; got {type(t).__name__}")
    unknown = sorted(set(t) - set(SCHEMA[name]))
    if unknown:
        raise PetlabValueError(
            f"{where}: unknown key(s) {unknown} in [{name}]; allowed keys: {', '.join(SCHEMA[name])}"
        )
    for k in _REQUIRED.get(name, ()):
        if k not in t:
            raise PetlabValueError(f"{where}: [{name}] is missing the required key {k!r}")
    return t


def config_from_dict(raw: dict, source: str | None = None) -> Config:
    """Validate a dict with the TOML tables into a :class:`Config`.

    Parameters
    ----------
    raw : dict
        The tables and keys of :data:`SCHEMA` (what ``tomllib`` reads from a run file).
    source : str, optional
        Name used in error messages (the file name).

    Returns
    -------
    Config

    Raises
    ------
    PetlabTypeError
        When a table or value has the wrong type.
    PetlabValueError
        On an unknown or missing key, or a value the paper's assumptions exclude.
    """
    if source is not None and not isinstance(source, str):
        raise PetlabTypeError(f"source must be a name (a string) or None; got {type(source).__name__}")
    where = source or "config"
    if not isinstance(raw, dict):
        raise PetlabTypeError(f"{where}: a configuration must be a table of tables")
    unknown = sorted(set(raw) - set(SCHEMA))
    if unknown:
        raise PetlabValueError(f"{where}: unknown table(s) {unknown}; allowed tables: {', '.join(SCHEMA)}")
    for name in _REQUIRED:
        if name not in raw:
            raise PetlabValueError(f"{where}: the table [{name}] is missing")
    sy, gr, de, tr, dl, ini, ru, fa = (_table(raw, k, where) for k in SCHEMA)
    A = as_matrix("system.A", sy["A"], ndim=2)
    if A.shape[0] != A.shape[1]:
        raise PetlabValueError(f"{where}: system.A must be square; got shape {A.shape}")
    n = A.shape[0]
    B = as_matrix("system.B", sy["B"], shape=(n, None))
    gr = _graph_family(gr, where)
    edges = _edge_list(gr["edges"])
    e = np.asarray(edges, dtype=int).reshape(-1, 2)
    agents = as_int("graph.agents", gr["agents"], low=2) if "agents" in gr else int(np.max(e)) if e.size else 0
    weights = as_matrix("graph.weights", gr["weights"], shape=(len(edges),)).tolist() if "weights" in gr else None
    P = as_matrix("design.P", de["P"], shape=(n, n), positive_definite=True) if "P" in de else None
    alpha = as_scalar("design.alpha", de["alpha"], low=0, low_open=True) if "alpha" in de else None
    c = as_scalar("design.c", de["c"], low=0, low_open=True) if "c" in de else None
    h = as_scalar("trigger.sampling_period", tr["sampling_period"], low=0, low_open=True)
    eta = as_scalar("trigger.eta", tr["eta"], low=0, low_open=True)
    sigma = as_scalar("trigger.sigma", tr.get("sigma", DEFAULT_SIGMA), low=0, low_open=True)
    # b enters eq:kekz / eq:deltadel as (1 + b)² and (1 + 1/b): outside B_RANGE they overflow
    b = as_scalar("trigger.b", tr.get("b", DEFAULT_B), low=B_RANGE[0], high=B_RANGE[1])
    if "set" in dl and "fixed" in dl:
        raise PetlabValueError(f"{where}: [delays] takes either 'set' or 'fixed', not both")
    dset = as_matrix("delays.set", dl["set"], ndim=1).tolist() if "set" in dl else None
    if dset is not None and min(dset) < 0:
        raise PetlabValueError(f"delays.set has a negative delay {min(dset):g}; delays must be >= 0")
    dfix = as_scalar("delays.fixed", dl["fixed"], low=0) if "fixed" in dl else None
    mode = as_choice("delays.mode", dl.get("mode", "same"), ("same", "per-neighbour"))
    largest = max(dset) if dset else (dfix or 0.0)
    d = as_scalar("trigger.delay_bound", tr.get("delay_bound", largest), low=0)
    faults = Faults.coerce(fa, name="faults").validated(agents, name="faults")
    if largest > d * (1 + 1e-12) and not faults.allow_delay_above_bound:
        raise PetlabValueError(
            f"{where}: the delays go up to {largest:g} s, above trigger.delay_bound = {d:g} s; raise the bound or "
            "set faults.allow_delay_above_bound = true to test a violated assumption"
        )
    x0 = as_matrix("initial.x0", ini["x0"], shape=(agents, n))
    horizon = as_scalar("run.horizon", ru.get("horizon", 20.0), low=0, low_open=True)
    seed = as_int("run.seed", ru.get("seed", 0), low=0)
    strategy = ru.get("strategy", "theorem3-state")
    if not isinstance(strategy, str):
        raise PetlabTypeError(f"run.strategy must be a strategy name (a string); got {strategy!r}")
    get_strategy(strategy, label="run.strategy")  # a known name, with valid options
    allow_unstable = as_bool("run.allow_unstable", ru.get("allow_unstable", False))
    memory_limit = parse_memory_limit("run.memory_limit", ru.get("memory_limit"))
    cfg = Config(
        A=A, B=B, agents=agents, edges=[[int(a), int(b_)] for a, b_ in e.tolist()] if e.ndim == 2 else edges,
        weights=weights, P=P, alpha=alpha, c=c, sampling_period=h, delay_bound=d, eta=eta, sigma=sigma, b=b,
        delay_set=dset, delay_fixed=dfix, delay_mode=mode, x0=x0, horizon=horizon, seed=seed,
        strategy=strategy, faults=faults, allow_unstable=allow_unstable, memory_limit=memory_limit, source=source,
    )
    # Validate the graph and the design now, before any work: connected, no self loops, agents in range,
    # (A, B) controllable, P positive definite and satisfying eq:LMI, c >= 1/lambda2 (cheap: n x n matrices;
    # without P this solves eq:LMI once, about 20 ms).
    try:
        cfg.system()
    except PetlabValueError as exc:
        raise PetlabValueError(f"{where}: {exc}") from None
    return cfg


def _graph_family(gr: dict, where: str) -> dict:
    """``[graph] family = "ring", agents = N`` (and ``seed``) resolved into ``agents`` and ``edges``."""
    if "family" not in gr:
        if "edges" not in gr:
            raise PetlabValueError(f"{where}: [graph] needs 'edges' (1-based pairs) or 'family' with 'agents'")
        if "seed" in gr:
            raise PetlabValueError(f"{where}: graph.seed is the seed of a graph family; give it with 'family'")
        return gr
    if "edges" in gr or "weights" in gr:
        raise PetlabValueError(f"{where}: [graph] takes either 'edges' (and 'weights') or 'family', not both")
    if "agents" not in gr:
        raise PetlabValueError(f"{where}: [graph] family = {gr['family']!r} needs 'agents' (the number N)")
    family = as_choice("graph.family", gr["family"], Graph.FAMILIES)
    agents = as_int("graph.agents", gr["agents"], low=2)
    seed = as_int("graph.seed", gr.get("seed", 0), low=0)
    try:
        edges = Graph.family(family, agents, seed=seed).edge_list()
    except PetlabValueError as exc:
        raise PetlabValueError(f"{where}: graph family {family!r}: {exc}") from None
    return {"agents": agents, "edges": edges}


def _check_counts(cfg: "Config") -> int:
    """``steps = ⌈T/h⌉`` and ``p = ⌈d/h⌉`` (Section V) finite and not absurd, before anything is allocated."""
    h = cfg.sampling_period
    steps = check_count("run.horizon / trigger.sampling_period (the number of steps)", cfg.horizon / h,
                        max_value=MAX_STEPS, hint="use a shorter run.horizon or a larger trigger.sampling_period")
    largest = max(cfg.delay_set) if cfg.delay_set else (cfg.delay_fixed or 0.0)
    for name, value in (("trigger.delay_bound", cfg.delay_bound), ("the largest delay in [delays]", largest)):
        check_count(f"{name} / trigger.sampling_period (delay in sampling periods)", value / h,
                    max_value=MAX_DELAY_STEPS, hint="lower the delays or raise trigger.sampling_period")
    return steps


def _edge_list(edges) -> list:
    """``graph.edges`` as ``[[i, j], ...]`` of whole 1-based agent numbers (checked pair by pair)."""
    if not isinstance(edges, (list, tuple, np.ndarray)):
        raise PetlabTypeError(f"graph.edges must be a list of [i, j] pairs of agent numbers; got {edges!r}")
    if len(edges) == 0:
        raise PetlabValueError("graph.edges is empty; the graph needs at least one edge [i, j]")
    out = []
    for k, pair in enumerate(edges):
        ok = isinstance(pair, (list, tuple, np.ndarray)) and len(pair) == 2 and all(
            isinstance(a, (int, np.integer)) and not isinstance(a, bool) for a in pair
        )
        if not ok:
            raise PetlabValueError(
                f"graph.edges[{k}] = {pair!r} is not a pair [i, j] of whole agent numbers (1-based)"
            )
        bad = [int(a) for a in pair if not 1 <= int(a) <= 2**62]  # 2**63 would overflow the int64 edge array
        if bad:
            raise PetlabValueError(
                f"graph.edges[{k}] = {pair!r} names agent {bad[0]}; agents are numbered 1, 2, ..., graph.agents"
            )
        out.append([int(pair[0]), int(pair[1])])
    return out


def load_config(path) -> Config:
    """Read and validate a TOML run configuration.

    Parameters
    ----------
    path : str or os.PathLike
        A TOML file with the tables of :data:`SCHEMA` (``data/paper_example.toml`` is
        the paper's example).

    Returns
    -------
    Config

    Raises
    ------
    PetlabValueError
        When the file is missing or not TOML, or its content is invalid (see
        :func:`config_from_dict`).

    Examples
    --------
    A ring of ten double integrators, the graph named by its family:

    >>> import pathlib, tempfile
    >>> import petlab
    >>> text = '''
    ... [system]
    ... A = [[0.0, 1.0], [0.0, 0.0]]
    ... B = [[0.0], [1.0]]
    ... [graph]
    ... family = "ring"
    ... agents = 10
    ... [trigger]
    ... sampling_period = 0.01
    ... eta = 0.5
    ... [initial]
    ... x0 = [[1.0, 0.0], [2.0, 0.0], [3.0, 0.0], [4.0, 0.0], [5.0, 0.0],
    ...       [6.0, 0.0], [7.0, 0.0], [8.0, 0.0], [9.0, 0.0], [10.0, 0.0]]
    ... '''
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "ring.toml"
    >>> _ = path.write_text(text)
    >>> cfg = petlab.load_config(path)
    >>> cfg.agents, len(cfg.edges), cfg.strategy
    (10, 10, 'theorem3-state')
    """
    if not isinstance(path, (str, os.PathLike)):
        raise PetlabTypeError(f"path must be a file path (str or os.PathLike); got {type(path).__name__}")
    p = Path(path)
    if not p.exists():
        raise PetlabValueError(f"config file {str(path)!r} does not exist")
    if not p.is_file():
        raise PetlabValueError(f"config file {str(path)!r} is not a file; expected a TOML file")
    try:
        with p.open("rb") as fh:
            raw = tomllib.load(fh)
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise PetlabValueError(f"config file {str(path)!r} is not valid TOML: {exc}") from None
    except OSError as exc:
        raise PetlabValueError(f"config file {str(path)!r} cannot be read: {exc.strerror or exc}") from None
    return config_from_dict(raw, source=p.name)


def load_paper_example() -> Config:
    """The example of Section VI (``petlab/data/paper_example.toml``, shipped with the package;
    the repository's ``data/paper_example.toml`` links to it).

    Returns
    -------
    Config
    """
    from .paths import PAPER_EXAMPLE

    return load_config(PAPER_EXAMPLE)


def run_config(cfg: Config, *, record: str = "full", decimate: int | None = None, record_models: bool = False,
               progress: bool = False, **overrides) -> SimulationResult:
    """Simulate a configuration with :func:`petlab.simulate`.

    Before simulating, the counts of sampling periods are checked (finite, not absurd) and the
    periodic sampled loop at ``cfg.sampling_period`` (:func:`petlab.preflight.require_stable_sampled_loop`,
    its refusal prefixed with the config file; skipped with ``[run] allow_unstable``); :func:`petlab.simulate`
    checks the memory the recorded run needs against ``[run] memory_limit`` (:func:`petlab.preflight.check_memory`).

    Parameters
    ----------
    cfg : Config
    record : {"full", "states", "summary"}, optional
        What the run keeps (see :func:`petlab.simulate`).
    decimate : int, optional
        With ``record="states"``, keep every ``decimate``-th instant.
    record_models : bool, optional
        Record the neighbour models ``y_ij`` too (memory: one array per directed edge).
    progress : bool, optional
        Show a progress bar.
    **overrides
        Config fields to replace first (``strategy="zoh"``, ``eta=2.0``, ``horizon=5.0``, ...;
        see :meth:`Config.replace`).  ``strategy`` also takes what :func:`petlab.simulate` takes:
        a :class:`petlab.Strategy` instance or subclass (your own rule), which a TOML file cannot name.

    Returns
    -------
    SimulationResult

    Examples
    --------
    >>> import petlab
    >>> cfg = petlab.load_paper_example()
    >>> res = petlab.run_config(cfg, horizon=2.0)
    >>> res.x.shape
    (1001, 4, 2)
    """
    if not isinstance(cfg, Config):
        raise PetlabTypeError(f"cfg must be a petlab.Config (from load_config/config_from_dict); got {type(cfg).__name__}")
    strategy = overrides.pop("strategy", None)
    if isinstance(strategy, str):  # a name (with options) is validated with the config
        overrides["strategy"], strategy = strategy, None
    if overrides:
        cfg = cfg.replace(**overrides)
    # a Strategy object or class goes to simulate as it is (a TOML file can only name a rule)
    strategy = cfg.strategy if strategy is None else get_strategy(strategy)
    _check_counts(cfg)
    system = cfg.system()
    if not cfg.allow_unstable and not get_strategy(strategy).continuous:
        try:  # the sampled-loop pre-flight here, so that its refusal names the config file
            require_stable_sampled_loop(system, cfg.sampling_period)
        except PetlabValueError as exc:
            raise PetlabValueError(f"{cfg.source}: {exc}" if cfg.source else str(exc)) from None
    return simulate(
        system, cfg.x0, sampling_period=cfg.sampling_period, horizon=cfg.horizon, strategy=strategy,
        eta=cfg.eta, sigma=cfg.sigma, b=cfg.b, delay_bound=cfg.delay_bound, delays=cfg.delay_model(),
        seed=cfg.seed, faults=cfg.faults, record=record, decimate=decimate, record_models=record_models,
        allow_unstable=True, memory_limit=cfg.memory_limit, progress=progress,  # the loop was checked above
    )
