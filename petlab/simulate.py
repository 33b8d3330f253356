"""Exact simulation of periodic event-triggered consensus with delays (Sections II, IV, V).

:func:`simulate` runs one configuration, :func:`simulate_batch` M runs of one system at once
(different seeds, initial states, η, σ or b); both drive the one compiled stepping kernel
(:mod:`petlab.kernel`) and return :class:`~petlab.results.SimulationResult` /
:class:`~petlab.results.EnsembleResult`.

The plant between two sampling instants is linear with a constant input, so
``x(t_{μ+1}) = G x(t_μ) + Γ u(t_μ)`` is exact (``G = e^{Ah}``, Γ from ``c2d``); no ODE
solver is involved.  The state between samples is available exactly from
:meth:`SimulationResult.state_at` / :meth:`SimulationResult.dense`.

Order of operations at each sampling instant t_μ (fixed, documented, tested):

1. sample ``x(t_μ)``; the models have been propagated, ``y ← G y`` (eq:models, eq:yii, eq:yij);
2. apply the messages whose arrival step is μ: ``y_ij ← G^{p_ij} x_i(t_{k_i})`` (eq:yij_prop),
   unless a message with a newer send time has already been applied on that link;
3. evaluate the trigger of every agent with ``z_i`` (eq:zi / eq:zidelay) from the models
   after step 2, ``e_ii(t_μ)`` before any reset, and the discretisation errors
   ``x̆_i(t_μ⁻) = x_i(t_{μ−1}) − x_i(t_μ)``, ``y̆(t_μ⁻) = y(t_{μ−1}) − y(t_μ⁻)`` (eq:DExiyj);
   an agent within the rule's dead time (``Strategy.dead_time`` steps after its last broadcast;
   0 for the paper's rules) does not fire;
4. for each triggered agent: ``y_ii ← x_i(t_μ)``, send ``x_i(t_μ)`` to every neighbour
   with its delay (a zero delay is applied at once);
5. compute ``u_i(t_μ) = c₁F Σ_j (x_i(t_μ) − y_ji(t_μ))`` (eq:newinputs) with the models
   after step 4, and advance the rule's internal variable (dynamic rules only);
6. step the plant exactly and propagate the models.

"Just before the reset" (eq:DExiyj): a model jumps at t_μ only through steps 2 and 4.
``y(t_μ⁻)`` is the value the model would have at t_μ without the jump, i.e. the
hypothetical continuous model eq:ContModel started from ``y(t_{μ−1})`` (after its own jump
at t_{μ−1}): ``y(t_μ⁻) = G y(t_{μ−1})``, so ``y̆(t_μ⁻) = (I − G) y(t_{μ−1})``.

How the kernel stores the neighbours' models (their sum per agent is propagated; a link's model
is kept as sent and propagated when it is replaced) is described in :mod:`petlab.kernel`; it is
the same recursion.

At t = 0 every agent broadcasts its initial state with zero delay (the initial exchange),
recorded as each agent's first event; no trigger is evaluated at μ = 0.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass

import numpy as np

from . import kernel as _k
from ._validate import (
    NonFiniteStateError,
    PetlabTypeError,
    PetlabValueError,
    as_bool,
    as_choice,
    as_int,
    as_matrix,
    as_scalar,
)
from .consensus import check_system
from .delays import DelayModel, make_delay_model
from .links import BLOCK, DrawBuffers, DrawStreams, Links, blackout_arrays
from .results import MESSAGE_FIELDS, RECORD_MODES, EnsembleResult, Recording, SimulationResult, recording_bytes
from .strategies import KINDS, VECTOR_INDEX, RuleContext, Strategy, const, dead_time_of, get_strategy, sigma_limits

__all__ = ["Faults", "simulate", "simulate_batch", "DEFAULT_SIGMA", "DEFAULT_B"]

#: Default σ of eq:DecCond / eq:CondDelay (the paper does not print one; its theorems ask 0 < σ < 1).
DEFAULT_SIGMA = 0.5
#: Default b of eq:kekz / eq:deltadel (the paper does not print one; b > 0).
DEFAULT_B = 1.0
#: Draws made ahead per agent of the system (at least :data:`petlab.links.BLOCK`).
BLOCK_PER_AGENT = 4
#: Above this many runs the kernel spreads runs over numba's threads.
PARALLEL_MIN_RUNS = 4


@dataclass(frozen=True)
class Faults:
    """Violations of the theorems' assumptions, injected on purpose.

    Parameters
    ----------
    loss_probability : float in [0, 1)
        Each (broadcast, neighbour) message is lost with this probability (seeded;
        the initial exchange at t = 0 is never lost).
    blackouts : sequence of (agent, t_start, t_end)
        Agent (1-based) does not broadcast for ``t_start <= t < t_end``.
    allow_delay_above_bound : bool
        Accept delays larger than ``delay_bound`` (Theorem 3 assumes ``d_i ≤ d``).
    """

    loss_probability: float = 0.0
    blackouts: tuple = ()
    allow_delay_above_bound: bool = False

    @classmethod
    def coerce(cls, value, name: str = "faults") -> "Faults":
        """A :class:`Faults` from ``None``, a Faults, or a mapping with its field names (the TOML table).

        Parameters
        ----------
        value : Faults, dict or None
            None gives no faults; a dict has keys among the field names.
        name : str
            The parameter's name in error messages.

        Returns
        -------
        Faults
            Not yet checked against a system (see :meth:`validated`).

        Raises
        ------
        PetlabValueError
            A dict with an unknown key.
        PetlabTypeError
            Anything else than None, a Faults or a dict.
        """
        if value is None:
            return cls()
        if isinstance(value, cls):
            return value
        allowed = [f.name for f in dataclasses.fields(cls)]
        if isinstance(value, dict):
            unknown = sorted(set(value) - set(allowed))
            if unknown:
                raise PetlabValueError(f"unknown key(s) {unknown} in {name}; allowed keys: {', '.join(allowed)}")
            return cls(**value)
        raise PetlabTypeError(
            f"{name} must be a petlab.Faults or a dict with keys {', '.join(allowed)}; got {type(value).__name__}"
        )

    def validated(self, N: int, name: str = "faults") -> "Faults":
        """The faults with every field checked against a system of ``N`` agents.

        Parameters
        ----------
        N : int
            Number of agents (blackout agents must be 1 to N).
        name : str
            The parameter's name in error messages.

        Returns
        -------
        Faults
            A new Faults with ``blackouts`` as a tuple of ``(agent, t_start, t_end)``.
        """
        q = as_scalar(f"{name}.loss_probability", self.loss_probability, low=0, high=1, high_open=True)
        if not isinstance(self.blackouts, (list, tuple, np.ndarray)):
            raise PetlabTypeError(
                f"{name}.blackouts must be a list of [agent, t_start, t_end]; got {self.blackouts!r}"
            )
        out = []
        for k, item in enumerate(self.blackouts):
            try:
                agent, t0, t1 = item
            except (TypeError, ValueError):
                raise PetlabValueError(
                    f"{name}.blackouts[{k}] must be [agent, t_start, t_end]; got {item!r}"
                ) from None
            agent = as_int(f"{name}.blackouts[{k}] agent", agent, low=1, high=N)
            t0 = as_scalar(f"{name}.blackouts[{k}] t_start", t0, low=0)
            t1 = as_scalar(f"{name}.blackouts[{k}] t_end", t1, low=t0)
            out.append((agent, t0, t1))
        allow = as_bool(f"{name}.allow_delay_above_bound", self.allow_delay_above_bound)
        return Faults(q, tuple(out), allow)


@dataclass(frozen=True)
class RunParameters:
    """The validated parameters a run (or every run of a batch) shares."""

    h: float
    horizon: float
    delays: DelayModel
    delay_bound: float
    faults: Faults
    p_bound: int
    steps: int


def resolve_run_parameters(N, sampling_period, horizon, delays, delay_bound, faults) -> RunParameters:
    """Validate h, T, the delay model, the delay bound and the faults; ``steps = ⌈T/h⌉``, ``p = ⌈d/h⌉``.

    Raises a :class:`~petlab.PetlabValueError` naming the parameter, and refuses a delay model whose
    largest delay exceeds ``delay_bound`` unless the faults allow it (Theorem 3 assumes ``d_i ≤ d``).
    """
    h = as_scalar("sampling_period", sampling_period, low=0, low_open=True)
    horizon = as_scalar("horizon", horizon, low=0, low_open=True)
    dmodel = make_delay_model(delays)
    if delay_bound is None:  # default: the delay model's largest delay (0 when it has no known maximum)
        delay_bound = dmodel.max_seconds if np.isfinite(dmodel.max_seconds) else 0.0
    d = as_scalar("delay_bound", delay_bound, low=0)
    faults = Faults.coerce(faults).validated(N)
    steps = _count("horizon / sampling_period", horizon, h)
    p_bound = _count("delay_bound / sampling_period", d, h, "delay")
    if np.isfinite(dmodel.max_seconds) and not faults.allow_delay_above_bound:
        if _count("largest delay / sampling_period", dmodel.max_seconds, h, "delay") > p_bound:
            raise PetlabValueError(
                f"the delay model produces delays up to {dmodel.max_seconds:g} s, above delay_bound = {d:g} s; "
                "raise delay_bound, or set allow_delay_above_bound to test a violated assumption"
            )
    return RunParameters(h, horizon, dmodel, d, faults, p_bound, steps)


def _count(name: str, seconds: float, h: float, limit: str = "steps") -> int:
    """``⌈seconds / h⌉`` checked for finiteness and size (:func:`petlab.preflight.check_count`)."""
    from .preflight import MAX_DELAY_STEPS, MAX_STEPS, check_count

    return check_count(name, seconds / h, max_value=MAX_STEPS if limit == "steps" else MAX_DELAY_STEPS)


# ----------------------------------------------------------------------------------------------
# rules as arrays
# ----------------------------------------------------------------------------------------------
def _terms_arrays(term_lists: list, n: int, N: int, what: str, allowed_vectors) -> tuple:
    """Stack one term list per run into the kernel's (kind, vector, matrix, coefficient) arrays.

    Every run must declare the same terms (same kinds, vectors, matrices); coefficients may
    differ per run and per agent.
    """
    first = term_lists[0]
    T = len(first)
    kind = np.array([KINDS.index(t.kind) for t in first], dtype=np.int64)
    vec = np.array([VECTOR_INDEX.get(t.vector, 0) for t in first], dtype=np.int64)
    mat = np.zeros((T, n, n))
    for k, t in enumerate(first):
        if t.kind in ("quad", "norm"):
            if t.vector not in allowed_vectors:
                raise PetlabValueError(f"{what} may use the vectors {', '.join(allowed_vectors)}; got {t.vector!r}")
            if t.matrix.shape != (n, n):
                raise PetlabValueError(f"{what}: a term's matrix has shape {t.matrix.shape}; expected ({n}, {n})")
            mat[k] = t.matrix if t.kind == "quad" else t.matrix.T @ t.matrix
    coef = np.empty((len(term_lists), T, N))
    for r, terms in enumerate(term_lists):
        if len(terms) != T or any(a.kind != b.kind or a.vector != b.vector for a, b in zip(terms, first)):
            raise PetlabValueError(f"{what}: every run of a batch must declare the same terms")
        for k, t in enumerate(terms):
            c = np.broadcast_to(t.coefficient, (N,)) if t.coefficient.ndim == 0 or t.coefficient.size == 1 else t.coefficient
            if c.shape != (N,):
                raise PetlabValueError(f"{what}: a coefficient has {c.size} values; expected 1 or N = {N}")
            coef[r, k] = c
    if not np.all(np.isfinite(coef)):
        raise PetlabValueError(f"{what}: a coefficient is not finite (check eta, sigma, b and the design)")
    return kind, vec, mat, coef


_TRIGGER_VECTORS = ("e", "z", "z_breve", "e_breve")
_INTERNAL_VECTORS = ("z", "e_post")


def _per_context(method, ctxs: list, depends_on_x0: bool) -> list:
    """``method(ctx)`` for every run, asked once per distinct (η, σ, b[, x0]): runs that differ only in
    their seed share their declarations."""
    seen: dict = {}
    out = []
    for c in ctxs:
        key = (c.eta, c.sigma, c.b, c.x0.tobytes() if depends_on_x0 else None)
        if key not in seen:
            seen[key] = method(c)
        out.append(seen[key])
    return out


def _rules(strat: Strategy, ctxs: list, n: int, N: int):
    """The kernel arrays of a rule's δ_i, threshold and internal variable for every run."""
    dep = strat.depends_on_x0
    if strat.always:
        d = _terms_arrays([[]] * len(ctxs), n, N, "delta_terms", _TRIGGER_VECTORS)
    else:
        d = _terms_arrays(_per_context(lambda c: list(strat.delta_terms(c)), ctxs, dep), n, N, "delta_terms",
                          _TRIGGER_VECTORS)
    t = _terms_arrays(_per_context(lambda c: list(strat.threshold_terms(c)), ctxs, dep), n, N, "threshold_terms",
                      _TRIGGER_VECTORS)
    internals = _per_context(strat.internal, ctxs, dep)
    if internals[0] is None:
        f = _terms_arrays([[]] * len(ctxs), n, N, "internal forcing", _INTERNAL_VECTORS)
        decay = np.zeros(len(ctxs))
        xi0 = np.zeros((len(ctxs), N))
    else:
        # an internal variable without forcing still decays: a zero term makes the core carry it
        f = _terms_arrays([list(i.forcing) or [const(0.0)] for i in internals], n, N, "internal forcing",
                          _INTERNAL_VECTORS)
        decay = np.array([as_scalar("internal decay", i.decay) for i in internals])
        xi0 = np.array([np.broadcast_to(np.asarray(i.initial, dtype=float), (N,)) for i in internals])
    if np.any(d[0] == KINDS.index("internal")):
        raise PetlabValueError("internal() terms belong in threshold_terms, not in delta_terms")
    if np.any(t[0] == KINDS.index("internal")) and internals[0] is None:
        raise PetlabValueError(f"strategy {strat.name!r} uses internal() in its threshold but declares no internal()")
    return d, t, f, decay, xi0


# ----------------------------------------------------------------------------------------------
# the driver
# ----------------------------------------------------------------------------------------------
class _Run:
    """M runs of one system: the rule as arrays, the kernel's state, draws and recording, and the
    loop that calls the kernel until every run is done (refilling draws, growing buffers)."""

    def __init__(self, system, strat, run: RunParameters, x0s, seeds, etas, sigmas, bs, record, decimate,
                 record_models):
        from .bounds import lambda_bar
        from .system import c2d_zoh

        N, n, M, h = system.N, system.n, len(seeds), run.h
        self.system, self.strat, self.run, self.M = system, strat, run, M
        self.links = L = Links.of(system.graph)
        G, Gam = c2d_zoh(system.A, system.B, h)
        Mm = G if strat.propagate_models else np.eye(n)
        lb = lambda_bar(system)
        self.ctxs = [RuleContext(system=system, x0=x0s[r], h=h, eta=etas[r], sigma=sigmas[r], b=bs[r],
                                 delay_bound=run.delay_bound, p=run.p_bound, G=Mm, lambda_bar=lb) for r in range(M)]
        d, t, f, decay, xi0 = _rules(strat, self.ctxs, n, N)
        streams = [DrawStreams(run.delays, s, h, run.faults.loss_probability) for s in seeds]
        self.same = bool(streams[0].same)
        self.draws = DrawBuffers(streams, max(BLOCK, BLOCK_PER_AGENT * N))
        pmax = max(run.p_bound, _count("largest delay / sampling_period", run.delays.max_seconds, h, "delay")
                   if np.isfinite(run.delays.max_seconds) else 0)
        self.Mm = np.ascontiguousarray(Mm)
        self.state = _k.allocate_state(np.asarray(x0s, dtype=float), L, pmax + 1, xi0)
        self.table = _k.powers(self.Mm, pmax + 1, run.steps)
        self.rec = Recording(record, M, run.steps, N, n, system.dynamics.m, L.E2, decimate, record_models, system.P)
        self.consts = (np.ascontiguousarray(G), np.ascontiguousarray(Gam), np.ascontiguousarray(system.c1 * system.F),
                       self.Mm)
        self.topo = _k.Topology(L.in_ptr, L.in_lnk, L.w, L.deg, L.out_ptr, L.out_lnk, L.snd, L.rcv)
        self.rule = _k.Rule(_k.Terms(*d), _k.Terms(*t), _k.Terms(*f), np.ascontiguousarray(decay), bool(strat.always),
                            dead_time_of(strat))
        dis_every = 1 if N <= _k.EXACT_DISAGREEMENT_N else max(1, N // 16)
        self.limits = _k.RunLimits(run.steps, run.steps - max(1, (run.steps + 1) // 10) + 1, dis_every)
        self.channels = _k.Channels(self.same, np.full(M, run.faults.loss_probability), run.p_bound,
                                    *blackout_arrays(run.faults.blackouts, h, run.steps))

    def _args(self, mu_stop):
        """The kernel's arguments after the run index (:func:`petlab._jit.run_one`), afresh: the driver may have
        replaced an array (more draws, a longer event list, more arrival buckets, a longer table of M^k)."""
        st = self.state
        model = _k.Model(*self.consts, self.table, bool(not self.strat.propagate_models))
        return (mu_stop, self.limits, model, self.topo, self.rule, self.channels, _k.Draws(*self.draws.arrays()),
                _k.State(*(st[k] for k in _k.STATE_ORDER)), _k.Record(*self.rec.kernel_args()))

    def go(self, progress: bool = False):
        st, steps = self.state, self.run.steps
        todo = np.arange(self.M)
        bar = None
        if progress:
            from tqdm.auto import tqdm

            bar = tqdm(total=steps * self.M, desc=f"simulate {self.strat.name}", unit="step", mininterval=0.5)
        chunk = max(1, steps // 50) if progress else steps + 1
        mu_stop = min(chunk, steps + 1)
        while len(todo):
            before = st["mus"][todo].sum()
            _k.run(todo, self._args(mu_stop), parallel=len(todo) >= PARALLEL_MIN_RUNS)
            if bar is not None:
                bar.update(int(st["mus"][todo].sum() - before))
            status = st["status"][todo]
            for r in todo[(status == _k.NONFINITE_STATE) | (status == _k.NONFINITE_TRIGGER)]:
                raise self._nonfinite(int(r))
            for r in todo[status == _k.NEED_DRAWS]:
                self._refill(int(r))
            if np.any(status == _k.NEED_SPACE):
                self.rec.make_room(int(st["info"][todo, 0].max()), int(st["info"][todo, 1].max()))
            if np.all(status[status != _k.DONE] == _k.PAUSED) and np.any(status == _k.PAUSED):
                mu_stop = min(mu_stop + chunk, steps + 1)
            todo = todo[status != _k.DONE]
        if bar is not None:
            bar.close()

    def _refill(self, r: int):
        """Draws for run r's pending broadcasts; more arrival buckets if a delay outgrew them."""
        st, run = self.state, self.run
        longest = self.draws.refill(r, self.links, np.flatnonzero(st["fire"][r]), int(st["mus"][r]), run.p_bound,
                                    run.faults.allow_delay_above_bound, run.delay_bound)
        if longest >= st["bk_len"].shape[1]:
            _k.rebucket(st, longest + 1)
            if longest >= len(self.table):  # the table of M^k must cover every delay
                self.table = _k.powers(self.Mm, longest + 1, run.steps)

    def _nonfinite(self, r: int) -> NonFiniteStateError:
        st = self.state
        mu, i = int(st["info"][r, 0]), int(st["info"][r, 1])
        where = f" in run {r}" if self.M > 1 else ""
        what = ("the state became non-finite" if st["status"][r] == _k.NONFINITE_STATE
                else "the trigger quantities (delta_i, threshold) overflowed")
        hint = _divergence_hint(self.system, self.run)
        return NonFiniteStateError(
            f"{what} at step {mu} (t = {mu * self.run.h:.6g} s){where} for agent {i + 1} with strategy "
            f"{self.strat.name!r}; {hint}"
        )

    def collect(self, params: dict, wall_s: float) -> EnsembleResult:
        return self.rec.result(self.state, self.links, h=self.run.h, strategy=self.strat.name, params=params,
                               system=self.system, theorem3=[c._k3 for c in self.ctxs], wall_s=wall_s)


def _divergence_hint(system, run: RunParameters) -> str:
    """The likely cause of a divergence (:func:`petlab.preflight.divergence_hint`)."""
    from .preflight import divergence_hint

    return divergence_hint(system, run.h, faults=run.faults, delay_bound=run.delay_bound)


def _sigma_name(strat) -> str:
    """``sigma`` in messages; with the rule's name when the rule is defined below some σ only."""
    return "sigma" if strat.sigma_limit is None else f"sigma of rule {strat.name!r}"


def _per_run(name, value, M, **limits) -> list:
    """A number, or one number per run, validated (``as_scalar``); returns M floats."""
    if np.ndim(value) == 0:
        return [as_scalar(name, value, **limits)] * M
    vals = list(np.asarray(value, dtype=object).ravel()) if np.ndim(value) == 1 else None
    if vals is None or len(vals) not in (1, M):
        raise PetlabValueError(f"{name} must be a number or one value per run ({M}); got shape {np.shape(value)}")
    vals = [as_scalar(f"{name}[{k}]", v, **limits) for k, v in enumerate(vals)]
    return vals * M if len(vals) == 1 else vals


def _preflight(system, run: RunParameters, strat, allow_unstable, memory_limit, runs, record, decimate,
               record_models):
    """The pre-flight checks: the sampled loop (eq:newinputs with every agent broadcasting) and memory."""
    from . import preflight

    if not strat.continuous:
        preflight.require_stable_sampled_loop(system, run.h, allow_unstable=allow_unstable)
    est = recording_bytes(runs=runs, steps=run.steps, N=system.N, n=system.n, m=system.dynamics.m,
                          links=2 * len(system.graph.edges), record=record, decimate=decimate or 1,
                          record_models=record_models)
    preflight.check_memory(est, limit_bytes=memory_limit, what=f"recording {runs} run(s) of {run.steps} steps "
                           f"with record={record!r}")


def simulate_batch(
    system,
    x0,
    *,
    sampling_period: float,
    horizon: float,
    strategy="theorem3-state",
    eta,
    sigma=DEFAULT_SIGMA,
    b=DEFAULT_B,
    delay_bound: float | None = None,
    delays=None,
    seeds=0,
    faults=None,
    record: str = "summary",
    decimate: int | None = None,
    record_models: bool = False,
    allow_unstable: bool = True,
    memory_limit: float | None = None,
    progress: bool = False,
) -> EnsembleResult:
    """Simulate M runs of eq:agents / eq:newinputs / eq:models with events, in one call of the kernel.

    Same parameters and semantics as :func:`simulate` (eq:DecCond, eq:CondDelay, eq:kekz,
    eq:deltadel, eq:yij_prop, eq:DExiyj), for M runs at once.

    Parameters
    ----------
    system : MultiAgentSystem
    x0 : (N, n) or (M, N, n) array_like
        One initial state for every run, or one per run.
    sampling_period, horizon : float
        h > 0 and T > 0, shared by the runs.
    strategy : str or Strategy
    eta, sigma, b : float or (M,) array_like
        One value for every run, or one per run.
    delay_bound, delays, faults
        As in :func:`simulate`, shared by the runs.
    seeds : int or sequence of int
        One seed per run (each run's delay and loss streams come from ``SeedSequence(seed).spawn(2)``,
        as in :func:`simulate`).  M is the longest of seeds, x0, eta, sigma, b.
    record : {"summary", "states", "full"}
        What is kept (:data:`petlab.results.RECORD_MODES`).
    decimate : int, optional
        With ``record="states"``, keep every ``decimate``-th instant (and the last); default 1.
    record_models : bool
        Also keep ``y_ii`` and ``y_ji`` at every step (``record="full"`` only).
    allow_unstable : bool
        Skip the sampled-loop pre-flight check (default True here; :func:`simulate` refuses an unstable
        sampled loop by default).
    memory_limit : float, optional
        Bytes the recorded arrays may take (default: a fraction of the available memory).
    progress : bool
        tqdm progress bar.

    Returns
    -------
    EnsembleResult
    """
    t_start = time.perf_counter()
    check_system(system)
    strat = get_strategy(strategy)
    if strat.continuous:
        raise PetlabValueError("simulate_batch runs sampled, event-triggered rules; use simulate() for 'continuous'")
    N, n = system.N, system.n
    x0s = as_matrix("x0", x0, shape=(None, N, n)) if np.ndim(x0) == 3 else as_matrix("x0", x0, shape=(N, n))[None]
    seeds_arr = np.atleast_1d(np.asarray(seeds))
    if seeds_arr.ndim != 1 or len(seeds_arr) == 0:
        raise PetlabValueError("seeds must be an int or a non-empty sequence of ints")
    seeds_list = [as_int(f"seeds[{k}]", s, low=0) for k, s in enumerate(seeds_arr.tolist())]
    M = max(len(seeds_list), x0s.shape[0], np.size(eta), np.size(sigma), np.size(b))
    for name, n_given in (("seeds", len(seeds_list)), ("x0", x0s.shape[0])):
        if n_given not in (1, M):
            raise PetlabValueError(f"{name} gives {n_given} runs but the batch has {M}; give 1 or {M}")
    seeds_list = seeds_list * M if len(seeds_list) == 1 else seeds_list
    x0s = np.repeat(x0s, M, axis=0) if x0s.shape[0] == 1 else x0s
    etas = _per_run("eta", eta, M, low=0, low_open=True)
    sigmas = _per_run(_sigma_name(strat), sigma, M, **sigma_limits(strat))
    bs = _per_run("b", b, M, low=0, low_open=True)
    record = as_choice("record", record, RECORD_MODES)
    decimate = 1 if decimate is None else as_int("decimate", decimate, low=1)
    record_models = as_bool("record_models", record_models)
    if record_models and record != "full":
        raise PetlabValueError("record_models=True needs record='full'")
    run = resolve_run_parameters(N, sampling_period, horizon, delays, delay_bound, faults)
    _preflight(system, run, strat, as_bool("allow_unstable", allow_unstable), memory_limit, M, record, decimate,
               record_models)
    params = {
        "strategy": strat.name, "sampling_period": run.h, "horizon": run.horizon, "steps": run.steps,
        "eta": etas, "sigma": sigmas, "b": bs, "c": system.c, "c1": system.c1, "delay_bound": run.delay_bound,
        "delay_bound_steps": run.p_bound, "delays": run.delays.describe(), "seed": seeds_list,
        "faults": dataclasses.asdict(run.faults), **_dead_param(strat), "record": record, "decimate": decimate, "runs": M,
    }
    engine = _Run(system, strat, run, x0s, seeds_list, etas, sigmas, bs, record, decimate, record_models)
    params["disagreement_every"] = engine.limits.dis_every
    engine.go(progress)
    return engine.collect(params, time.perf_counter() - t_start)


def _dead_param(strat) -> dict:
    """``{"dead_time_steps": d}`` for a rule with a dead time (nothing for the paper's rules)."""
    d = dead_time_of(strat)
    return {"dead_time_steps": d} if d else {}


def simulate(
    system,
    x0,
    *,
    sampling_period: float,
    horizon: float,
    strategy="theorem3-state",
    eta: float,
    sigma: float = DEFAULT_SIGMA,
    b: float = DEFAULT_B,
    delay_bound: float | None = None,
    delays=None,
    seed: int = 0,
    faults=None,
    record: str = "full",
    decimate: int | None = None,
    record_models: bool = False,
    allow_unstable: bool = False,
    memory_limit: float | None = None,
    progress: bool = False,
) -> SimulationResult:
    """Simulate agents eq:agents with sampled inputs eq:newinputs, models eq:models, and events.

    Parameters
    ----------
    system : MultiAgentSystem
    x0 : (N, n) array_like
        Initial states, one row per agent.
    sampling_period : float
        h > 0 (eq:models).
    horizon : float
        Final time T > 0; ``steps = ⌈T/h⌉``.
    strategy : str or Strategy
        A name of :data:`petlab.strategies.STRATEGY_NAMES` or a :class:`~petlab.strategies.Strategy`
        (a user's own rule runs in the same kernel).
    eta : float
        η > 0 of eq:DecCond / eq:CondDelay.
    sigma : float
        σ > 0 of eq:DecCond / eq:CondDelay.  The kernel runs any σ > 0: Theorems 2 and 3 state their guarantee
        for 0 < σ < 1, and a rule that is undefined beyond some σ says so (``Strategy.sigma_limit``).
    b : float
        b > 0 of eq:kekz / eq:deltadel.
    delay_bound : float, optional
        d ≥ 0 in seconds (``p = ⌈d/h⌉``); defaults to the delay model's largest delay.
    delays : DelayModel, number, sequence or callable, optional
        See :func:`petlab.delays.make_delay_model`; ``None`` means no delay.
    seed : int
        Seeds the run's ``numpy.random.Generator`` streams (delays, losses).
    faults : Faults or dict, optional
    record : {"full", "states", "summary"}
        What is kept (:data:`petlab.results.RECORD_MODES`); "full" by default.
    decimate : int, optional
        With ``record="states"``, keep every ``decimate``-th instant and the last.
    record_models : bool
        Also keep ``y_ii`` and ``y_ji`` at every step.
    allow_unstable : bool
        Run even when periodic sampling at this h diverges (``petlab.preflight.sampled_loop``).
    memory_limit : float, optional
        Bytes the recorded arrays may take (default: a fraction of the available memory).
    progress : bool
        Show a tqdm progress bar.

    Returns
    -------
    SimulationResult

    Examples
    --------
    >>> import petlab
    >>> cfg = petlab.load_paper_example()
    >>> res = petlab.simulate(cfg.system(), cfg.x0, sampling_period=0.002, horizon=1.0, eta=10.85,
    ...                       delays=[0.010, 0.012, 0.014], delay_bound=0.014, seed=0)
    >>> res.broadcast_counts.tolist()
    [4, 2, 3, 6]
    """
    check_system(system)
    strat = get_strategy(strategy)
    if strat.continuous:
        return _continuous(system, x0, strat, sampling_period, horizon, eta, sigma, b, delay_bound, delays, seed,
                           faults, record)
    seed = as_int("seed", seed, low=0)
    if np.ndim(eta) or np.ndim(sigma) or np.ndim(b):
        raise PetlabTypeError("eta, sigma and b of simulate() are numbers (simulate_batch takes one per run)")
    ens = simulate_batch(system, x0, sampling_period=sampling_period, horizon=horizon, strategy=strat, eta=eta,
                         sigma=sigma, b=b, delay_bound=delay_bound, delays=delays, seeds=seed, faults=faults,
                         record=record, decimate=decimate, record_models=record_models,
                         allow_unstable=allow_unstable, memory_limit=memory_limit, progress=progress)
    res = ens[0]
    extra = {} if record == "full" else {"record": ens.record, "decimate": ens.params["decimate"]}
    res.params = {k: res.params[k] for k in _SINGLE_RUN_KEYS} | _dead_param(strat) | extra
    return res


#: The parameters a single run records (``meta.json`` of ``write_run``).
_SINGLE_RUN_KEYS = ("strategy", "sampling_period", "horizon", "steps", "eta", "sigma", "b", "c", "c1", "delay_bound",
                    "delay_bound_steps", "delays", "seed", "faults")


def _continuous(system, x0, strat, sampling_period, horizon, eta, sigma, b, delay_bound, delays, seed, faults,
                record) -> SimulationResult:
    """Lemma 2's protocol eq:ContInput sampled at the same instants (no events, no thresholds)."""
    from .consensus import simulate_continuous

    N, n = system.N, system.n
    x0 = as_matrix("x0", x0, shape=(N, n))
    seed = as_int("seed", seed, low=0)
    as_scalar("eta", eta, low=0, low_open=True)
    sigma = as_scalar(_sigma_name(strat), sigma, **sigma_limits(strat))
    b = as_scalar("b", b, low=0, low_open=True)
    run = resolve_run_parameters(N, sampling_period, horizon, delays, delay_bound, faults)
    if run.faults.loss_probability > 0 or run.faults.blackouts:
        raise PetlabValueError(
            "faults.loss_probability and faults.blackouts need a sampled strategy; the 'continuous' "
            "baseline (eq:ContInput) sends no messages, so there is nothing to lose or black out"
        )
    steps, h = run.steps, run.h
    t = np.arange(steps + 1) * h
    res = simulate_continuous(system, x0, t)
    z = np.einsum("ij,tjk->tik", system.graph.laplacian, res.x)
    nan = np.full((steps + 1, N), np.nan)
    empty = {k: np.zeros(0, dtype=int) for k in MESSAGE_FIELDS}
    u = system.c * z[:-1] @ system.F.T  # eq:ContInput at the samples (the input is continuous in time)
    dis = res.disagreement
    tail = dis[-max(1, len(dis) // 10):]
    params = {
        "strategy": "continuous", "sampling_period": h, "horizon": run.horizon, "steps": steps, "eta": float(eta),
        "sigma": sigma, "b": b, "c": system.c, "c1": system.c1, "delay_bound": run.delay_bound,
        "delay_bound_steps": run.p_bound, "delays": run.delays.describe(), "seed": seed,
        "faults": dataclasses.asdict(run.faults), **_dead_param(strat),
    }
    return SimulationResult(
        t=t, x=res.x, events=np.zeros((0, 2), dtype=int), broadcast_counts=np.zeros(N, dtype=int),
        min_inter_event_time=np.full(N, np.inf), final_disagreement=float(dis[-1]), max_disagreement=float(dis.max()),
        tail_disagreement=float(tail.max()), messages_lost=0, messages_above_bound=0, triggers_suppressed=0,
        strategy="continuous", params=params, system=system, record="full", u=u, delta=nan, threshold=nan.copy(),
        z=z, triggered=np.zeros((steps + 1, N), dtype=bool), suppressed=np.zeros((steps + 1, N), dtype=bool),
        messages=empty, V=res.V, disagreement=dis,
    )
