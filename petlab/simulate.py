"""Exact simulation of periodic event-triggered consensus with delays (Sections II, IV, V).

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
4. for each triggered agent: ``y_ii ← x_i(t_μ)``, send ``x_i(t_μ)`` to every neighbour
   with its delay (a zero delay is applied at once);
5. compute ``u_i(t_μ) = c₁F Σ_j (x_i(t_μ) − y_ji(t_μ))`` (eq:newinputs) with the models
   after step 4;
6. step the plant exactly and propagate the models.

"Just before the reset" (eq:DExiyj): a model jumps at t_μ only through steps 2 and 4.
``y(t_μ⁻)`` is the value the model would have at t_μ without the jump, i.e. the
hypothetical continuous model eq:ContModel started from ``y(t_{μ−1})`` (after its own jump
at t_{μ−1}): ``y(t_μ⁻) = G y(t_{μ−1})``, so ``y̆(t_μ⁻) = (I − G) y(t_{μ−1})``.

At t = 0 every agent broadcasts its initial state with zero delay (the initial exchange),
recorded as each agent's first event; no trigger is evaluated at μ = 0.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.sparse as sp

from ._validate import (
    NonFiniteStateError,
    PetlabTypeError,
    PetlabValueError,
    as_bool,
    as_int,
    as_matrix,
    as_scalar,
)
from .bounds import lambda_bar, theorem3_constants
from .consensus import MultiAgentSystem, disagreement, simulate_continuous
from .delays import DelayModel, NoDelay, make_delay_model, seconds_to_steps
from .strategies import Strategy, TriggerContext, get_strategy, quad_form
from .system import c2d_zoh, intersample_matrices

__all__ = ["Faults", "SimulationResult", "simulate", "DEFAULT_SIGMA", "DEFAULT_B"]

#: Default σ of eq:DecCond / eq:CondDelay (the paper does not print one; 0 < σ < 1).
DEFAULT_SIGMA = 0.5
#: Default b of eq:kekz / eq:deltadel (the paper does not print one; b > 0).
DEFAULT_B = 1.0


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
        """A :class:`Faults` from ``None``, a Faults, or a mapping with its field names (the TOML table)."""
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


@dataclass
class SimulationResult:
    """Everything a run produced; plot helpers live in :mod:`petlab.plotting`.

    Arrays over sampling instants have ``steps + 1`` rows (t_0 … t_steps); agents are
    0-based along axes, 1-based in :attr:`messages` and files.
    """

    t: np.ndarray  # (steps+1,)
    x: np.ndarray  # (steps+1, N, n) states at the sampling instants
    u: np.ndarray  # (steps, N, m) inputs held on [t_μ, t_{μ+1})
    delta: np.ndarray  # (steps+1, N) δ_i at each t_μ (0 at μ = 0)
    threshold: np.ndarray  # (steps+1, N) σc₁z_iᵀPBBᵀPz_i + η
    z: np.ndarray  # (steps+1, N, n) z_i used by the trigger
    triggered: np.ndarray  # (steps+1, N) bool, broadcast at t_μ (row 0: initial exchange)
    messages: dict  # arrays sender, receiver (1-based), event_step, delay_steps, arrival_step (-1: lost)
    V: np.ndarray  # (steps+1,) eq:LyapV with Q = P
    disagreement: np.ndarray  # (steps+1,) max_{i,j} ‖x_i − x_j‖
    strategy: str
    params: dict  # resolved run parameters (sigma, b, eta, h, steps, delay_bound_steps, seed, ...)
    system: MultiAgentSystem = field(repr=False)
    y_self: np.ndarray | None = field(default=None, repr=False)  # (steps+1, N, n) y_ii after updates at t_μ
    y_neighbors: np.ndarray | None = field(default=None, repr=False)  # (steps+1, 2|E|, n) y_ji as seen by i
    neighbor_links: tuple | None = field(default=None, repr=False)  # (sender, receiver) 0-based per row of y_neighbors
    suppressed: np.ndarray | None = field(default=None, repr=False)  # (steps+1, N) bool, trigger fired in a blackout
    theorem3: Any = field(default=None, repr=False)  # bounds.Theorem3Constants when used

    # -- events -----------------------------------------------------------------------------
    @property
    def h(self) -> float:
        return self.params["sampling_period"]

    @property
    def steps(self) -> int:
        return self.params["steps"]

    def event_steps(self, agent: int) -> np.ndarray:
        """Sampling indices μ of agent ``agent``'s broadcasts (1-based agent, initial exchange included)."""
        return np.flatnonzero(self.triggered[:, as_int("agent", agent, low=1, high=self.x.shape[1]) - 1])

    def event_times(self, agent: int) -> np.ndarray:
        """Broadcast instants t_{k_i} of agent ``agent`` (1-based)."""
        return self.t[self.event_steps(agent)]

    @property
    def broadcast_counts(self) -> np.ndarray:
        """Broadcasts per agent, the initial exchange included."""
        return self.triggered.sum(axis=0)

    @property
    def min_inter_event_time(self) -> np.ndarray:
        """``min_k (t_{k_i+1} − t_{k_i})`` per agent (inf with fewer than two events)."""
        out = np.full(self.x.shape[1], np.inf)
        for i in range(self.x.shape[1]):
            s = np.flatnonzero(self.triggered[:, i])
            if len(s) > 1:
                out[i] = np.min(np.diff(s)) * self.h
        return out

    # -- exact states between samples -----------------------------------------------------------
    def state_at(self, times) -> np.ndarray:
        """Exact ``x(t)`` for arbitrary ``t`` in ``[0, t_steps]`` (shape (len(t), N, n)).

        ``x(t_μ + τ) = e^{Aτ}x(t_μ) + Γ(τ)u(t_μ)`` with the augmented matrix exponential.
        """
        times = np.atleast_1d(np.asarray(times, dtype=float))
        if np.any(times < 0) or np.any(times > self.t[-1] + 1e-12):
            raise PetlabValueError(f"times must lie in [0, {self.t[-1]:g}]")
        mu = np.minimum(np.floor(times / self.h + 1e-9).astype(int), self.steps)
        out = np.empty((len(times),) + self.x.shape[1:])
        if self.strategy == "continuous":  # eq:ContInput: the closed loop χ̇ = A_c χ, not a held input
            import scipy.linalg as sla

            for k, (tk, m) in enumerate(zip(times, mu)):
                out[k] = (sla.expm(self.system.Ac * (tk - self.t[m])) @ self.x[m].ravel()).reshape(self.x.shape[1:])
            return out
        A, B = self.system.A, self.system.B
        for k, (tk, m) in enumerate(zip(times, mu)):
            tau = tk - self.t[m]
            if m == self.steps or abs(tau) < 1e-15:
                out[k] = self.x[m]
                continue
            Phi, Gam = intersample_matrices(A, B, tau)
            out[k] = self.x[m] @ Phi.T + self.u[m] @ Gam.T
        return out

    def dense(self, substeps: int = 10) -> tuple[np.ndarray, np.ndarray]:
        """Exact states on a grid of ``substeps`` points per sampling interval.

        Returns ``(t, x)`` with ``len(t) = steps·substeps + 1``.
        """
        substeps = as_int("substeps", substeps, low=1)
        taus = np.arange(substeps) * self.h / substeps
        if self.strategy == "continuous":
            t = np.r_[(self.t[:-1, None] + taus[None, :]).ravel(), self.t[-1]]
            return t, self.state_at(t)
        A, B = self.system.A, self.system.B
        mats = [intersample_matrices(A, B, tau) for tau in taus]
        Phi = np.stack([m[0] for m in mats])  # (s, n, n)
        Gam = np.stack([m[1] for m in mats])  # (s, n, m)
        xs = np.einsum("snk,tik->tsin", Phi, self.x[:-1]) + np.einsum("snk,tik->tsin", Gam, self.u)
        xs = xs.reshape(-1, *self.x.shape[1:])
        t = (self.t[:-1, None] + taus[None, :]).ravel()
        return np.r_[t, self.t[-1]], np.concatenate([xs, self.x[-1:]], axis=0)

    def disagreement_bound(self) -> float | None:
        """Ultimate bound of eq:disagreement, ``sqrt(N η / (β λ_min(P)))`` on ``‖x_i − x_j‖``.

        Theorems 2 and 3 claim ``lim_{t→∞} ‖x_i(t) − x_j(t)‖² ≤ Nη / (β λ_min(P))``.  ``None``
        when ``N·n > 1000`` (β needs the dense eigenvalues of L̄ of eq:Lbar, too costly for a summary).
        """
        s = self.system
        if s.N * s.n > 1000:
            return None
        return float(np.sqrt(s.N * self.params["eta"] / (s.beta * np.linalg.eigvalsh(s.P)[0])))

    def summary(self) -> dict:
        """Counts, minimum inter-event times, disagreement and a consensus verdict, as plain numbers.

        ``consensus_kept``: the largest disagreement over the last 10 % of the samples is within
        :meth:`disagreement_bound` (eq:disagreement is a limit; the tail of a finite run stands in
        for it).  ``None`` when the bound is not computed.  ``messages_above_bound`` counts messages
        whose delay exceeds ``delay_bound`` (only with ``allow_delay_above_bound``);
        ``triggers_suppressed`` counts (instant, agent) pairs where the trigger condition held during
        a blackout, so no message was sent (the error is not reset, so it holds at almost every sample).
        """
        bound = self.disagreement_bound()
        tail = self.disagreement[-max(1, len(self.disagreement) // 10):]
        return {
            "strategy": self.strategy,
            "broadcasts": self.broadcast_counts.tolist(),
            "min_inter_event_time": [float(v) for v in self.min_inter_event_time],
            "final_disagreement": float(self.disagreement[-1]),
            "max_disagreement": float(self.disagreement.max()),
            "messages_lost": int(np.sum(self.messages["arrival_step"] < 0)),
            "messages_above_bound": int(np.sum(self.messages["delay_steps"] > self.params["delay_bound_steps"])),
            "triggers_suppressed": 0 if self.suppressed is None else int(self.suppressed.sum()),
            "disagreement_bound": bound,
            "consensus_kept": None if bound is None else bool(np.max(tail) <= bound),
        }


@dataclass(frozen=True)
class RunParameters:
    """The validated scalar parameters of one run (shared by :func:`simulate` and the engine)."""

    h: float
    horizon: float
    eta: float
    sigma: float
    b: float
    delays: DelayModel
    delay_bound: float
    faults: Faults
    p_bound: int
    steps: int


def resolve_run_parameters(N, sampling_period, horizon, eta, sigma, b, delays, delay_bound, faults) -> RunParameters:
    """Validate h, T, η, σ, b, the delay model, the delay bound and the faults; ``steps = ⌈T/h⌉``.

    Raises a :class:`~petlab.PetlabValueError` naming the parameter, and refuses a delay model whose
    largest delay exceeds ``delay_bound`` unless the faults allow it (Theorem 3 assumes ``d_i ≤ d``).
    """
    h = as_scalar("sampling_period", sampling_period, low=0, low_open=True)
    horizon = as_scalar("horizon", horizon, low=0, low_open=True)
    eta = as_scalar("eta", eta, low=0, low_open=True)
    sigma = as_scalar("sigma", sigma, low=0, high=1, low_open=True, high_open=True)
    b = as_scalar("b", b, low=0, low_open=True)
    dmodel = make_delay_model(delays)
    if delay_bound is None:  # default: the delay model's largest delay (0 when it has no known maximum)
        delay_bound = dmodel.max_seconds if np.isfinite(dmodel.max_seconds) else 0.0
    d = as_scalar("delay_bound", delay_bound, low=0)
    faults = Faults.coerce(faults).validated(N)
    p_bound = int(seconds_to_steps(d, h))
    if np.isfinite(dmodel.max_seconds) and not faults.allow_delay_above_bound:
        if seconds_to_steps(dmodel.max_seconds, h) > p_bound:
            raise PetlabValueError(
                f"the delay model produces delays up to {dmodel.max_seconds:g} s, above delay_bound = {d:g} s; "
                "raise delay_bound, or set allow_delay_above_bound to test a violated assumption"
            )
    steps = int(np.ceil(horizon / h - 1e-9))
    return RunParameters(h, horizon, eta, sigma, b, dmodel, d, faults, p_bound, steps)


def simulate(
    system: MultiAgentSystem,
    x0,
    *,
    sampling_period: float,
    horizon: float,
    strategy: str | Strategy = "theorem3-state",
    eta: float,
    sigma: float = DEFAULT_SIGMA,
    b: float = DEFAULT_B,
    delay_bound: float | None = None,
    delays=None,
    seed: int = 0,
    faults: Faults | None = None,
    record_models: bool = False,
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
        See :mod:`petlab.strategies` (``theorem2``, ``theorem3``, ``theorem3-state``,
        ``periodic``, ``zoh``, ``zoh-theorem2``, ``continuous``).
    eta : float
        η > 0 of eq:DecCond / eq:CondDelay.
    sigma : float
        0 < σ < 1.
    b : float
        b > 0 of eq:kekz / eq:deltadel.
    delay_bound : float, optional
        d ≥ 0 in seconds (``p = ⌈d/h⌉``); defaults to the delay model's largest delay.
    delays : DelayModel, number, sequence or callable, optional
        See :func:`petlab.delays.make_delay_model`; ``None`` means no delay.
    seed : int
        Seeds the run's ``numpy.random.Generator`` streams (delays, losses).
    faults : Faults, optional
    record_models : bool
        Also keep ``y_ii`` and ``y_ji`` at every step.
    progress : bool
        Show a tqdm progress bar.

    Returns
    -------
    SimulationResult
    """
    if not isinstance(system, MultiAgentSystem):
        raise PetlabValueError(f"system must be a petlab.MultiAgentSystem; got {type(system).__name__}")
    strat = get_strategy(strategy)
    N, n = system.N, system.n
    x0 = as_matrix("x0", x0, shape=(N, n))
    seed = as_int("seed", seed, low=0)
    run = resolve_run_parameters(N, sampling_period, horizon, eta, sigma, b, delays, delay_bound, faults)
    h, horizon, eta, sigma, b = run.h, run.horizon, run.eta, run.sigma, run.b
    dmodel, d, faults, p_bound, steps = run.delays, run.delay_bound, run.faults, run.p_bound, run.steps
    params = {
        "strategy": strat.name,
        "sampling_period": h,
        "horizon": horizon,
        "steps": steps,
        "eta": eta,
        "sigma": sigma,
        "b": b,
        "c": system.c,
        "c1": system.c1,
        "delay_bound": d,
        "delay_bound_steps": p_bound,
        "delays": dmodel.describe(),
        "seed": seed,
        "faults": dataclasses.asdict(faults),
    }
    if strat.continuous:
        if faults.loss_probability > 0 or faults.blackouts:
            raise PetlabValueError(
                "faults.loss_probability and faults.blackouts need a sampled strategy; the 'continuous' "
                "baseline (eq:ContInput) sends no messages, so there is nothing to lose or black out"
            )
        return _continuous_result(system, x0, h, steps, params)

    G, Gamma = c2d_zoh(system.A, system.B, h)
    M = G if strat.propagate_models else np.eye(n)  # model propagation matrix
    k3 = None
    if strat.needs_theorem3:
        k3 = theorem3_constants(system, x0, h, d, b, eta, strict=getattr(strat, "include_constants", False))
    ctx = TriggerContext(
        PBBP=system.PBBP, c=system.c, c1=system.c1, N=N, N_i=system.graph.neighbor_counts.astype(float),
        b=b, sigma=sigma, eta=eta, G=G, lambda_bar=lambda_bar(system), theorem3=k3,
    )

    snd, rcv = system.graph.directed_edges
    w = system.graph.edge_weights
    E2 = len(snd)
    R = sp.csr_array((w, (rcv, np.arange(E2))), shape=(N, E2))  # sums over in-links of each receiver
    deg = np.asarray(R.sum(axis=1)).ravel()[:, None]
    out_links = [np.flatnonzero(snd == i) for i in range(N)]
    Kc1F = system.c1 * system.F  # u_i = c1 F z_i

    ss = np.random.SeedSequence(seed)
    delay_rng, loss_rng = (np.random.default_rng(s) for s in ss.spawn(2))
    blackout = np.zeros((steps + 1, N), dtype=bool)
    for agent, t0, t1 in faults.blackouts:
        mu0, mu1 = int(np.ceil(t0 / h - 1e-9)), int(np.ceil(t1 / h - 1e-9))
        blackout[mu0:mu1, agent - 1] = True

    Mpow = {0: np.eye(n)}

    def mpow(p):
        if p not in Mpow:
            Mpow[p] = np.linalg.matrix_power(M, p)
        return Mpow[p]

    # outputs
    X = np.empty((steps + 1, N, n))
    U = np.empty((steps, N, system.dynamics.m))
    DELTA = np.zeros((steps + 1, N))
    THR = np.empty((steps + 1, N))
    Z = np.empty((steps + 1, N, n))
    TRIG = np.zeros((steps + 1, N), dtype=bool)
    SUPP = np.zeros((steps + 1, N), dtype=bool)
    YS = np.empty((steps + 1, N, n)) if record_models else None
    YN = np.empty((steps + 1, E2, n)) if record_models else None
    log: list[tuple] = []  # per instant: (sender, receiver, event_step, delay_steps, arrival_step), 1-based agents
    pending: dict[int, list] = {}
    last_send = np.full(E2, -1)

    x = x0.copy()
    y_self = x0.copy()  # initial exchange: every model starts at the true state
    y_nb = x0[snd].copy()
    x_prev = y_self_prev = y_nb_prev = None

    iterator = range(steps + 1)
    if progress:
        from tqdm.auto import tqdm

        iterator = tqdm(iterator, desc=f"simulate {strat.name}", unit="step", mininterval=0.5)

    for mu in iterator:
        X[mu] = x
        if mu == 0:
            TRIG[0] = True
            last_send[:] = 0
            order = np.lexsort((rcv, snd))  # sender by sender, receivers ascending
            zeros = np.zeros(E2, dtype=int)
            log.append((snd[order] + 1, rcv[order] + 1, zeros, zeros, zeros))
            z = deg * x - R @ y_nb
            THR[0] = strat.threshold(ctx, z)
            Z[0] = z
        else:
            # 2. arrivals due now (newest send time wins on each link)
            for links, send_step, vals in pending.pop(mu, ()):
                newer = send_step > last_send[links]
                if np.any(newer):
                    sel = links[newer]
                    y_nb[sel] = vals[newer] @ mpow(mu - send_step).T
                    last_send[sel] = send_step
            # 3. trigger
            z = deg * x - R @ y_nb
            e = y_self - x
            xc = x_prev - x
            ync = y_nb_prev - y_nb_prev @ M.T
            ysc = y_self_prev - y_self_prev @ M.T
            zc = deg * xc - R @ ync
            ec = ysc - xc
            with np.errstate(over="ignore", invalid="ignore"):  # overflow is reported just below
                thr = strat.threshold(ctx, z)
                dl = np.zeros(N) if strat.always else strat.delta(ctx, e, zc, ec)
            if not (np.all(np.isfinite(thr)) and np.all(np.isfinite(dl))):
                raise NonFiniteStateError(
                    f"the trigger quantities (delta_i, threshold) overflowed at step {mu} (t = {mu * h:.6g} s) "
                    f"with strategy {strat.name!r}, largest |x| = {np.max(np.abs(x)):.3g}; the agents diverged "
                    "(unstable A with too little communication?)"
                )
            fire = np.ones(N, dtype=bool) if strat.always else dl > thr
            SUPP[mu] = fire & blackout[mu]
            fire &= ~blackout[mu]
            DELTA[mu], THR[mu], Z[mu] = dl, thr, z
            TRIG[mu] = fire
            # 4. broadcasts (delay and loss draws agent by agent, in increasing order: the seeded contract)
            fired = np.flatnonzero(fire)
            if fired.size:
                y_self[fired] = x[fired]
                parts = []
                for i in fired:
                    lk = out_links[i]
                    p = dmodel.draw_steps(i, rcv[lk], mu, delay_rng, h)
                    if not faults.allow_delay_above_bound and np.any(p > p_bound):
                        raise PetlabValueError(
                            f"the delay model gave {p.max() * h:g} s at step {mu} for agent {i + 1}, above "
                            f"delay_bound = {d:g} s; set allow_delay_above_bound to test a violated assumption"
                        )
                    lost = (loss_rng.random(len(lk)) < faults.loss_probability) if faults.loss_probability > 0 \
                        else np.zeros(len(lk), dtype=bool)
                    parts.append((lk, p, lost))
                links = np.concatenate([q[0] for q in parts])
                p = np.concatenate([q[1] for q in parts]).astype(int)
                lost = np.concatenate([q[2] for q in parts])
                log.append((snd[links] + 1, rcv[links] + 1, np.full(len(links), mu), p, np.where(lost, -1, mu + p)))
                now = (p == 0) & ~lost
                if np.any(now):
                    y_nb[links[now]] = x[snd[links[now]]]
                    last_send[links[now]] = mu
                later = (p > 0) & ~lost
                for pk in np.unique(p[later]):
                    sel = later & (p == pk)
                    pending.setdefault(mu + int(pk), []).append((links[sel], mu, x[snd[links[sel]]].copy()))
        if record_models:
            YS[mu], YN[mu] = y_self, y_nb
        if mu == steps:
            break
        # 5. inputs with the models after this instant's updates; 6. exact step
        z_in = deg * x - R @ y_nb
        u = z_in @ Kc1F.T
        U[mu] = u
        x_prev, y_self_prev, y_nb_prev = x, y_self.copy(), y_nb.copy()
        x = x @ G.T + u @ Gamma.T
        y_self = y_self @ M.T
        y_nb = y_nb @ M.T
        if not np.all(np.isfinite(x)):
            raise NonFiniteStateError(
                f"the state became non-finite at step {mu + 1} (t = {(mu + 1) * h:.6g} s) with strategy "
                f"{strat.name!r}; the agents diverged (unstable A with too little communication?)"
            )

    names = ("sender", "receiver", "event_step", "delay_steps", "arrival_step")
    messages = {k: np.concatenate([np.asarray(chunk[c], dtype=int) for chunk in log]) for c, k in enumerate(names)}
    return SimulationResult(
        t=np.arange(steps + 1) * h, x=X, u=U, delta=DELTA, threshold=THR, z=Z, triggered=TRIG,
        messages=messages, V=system.V(X), disagreement=disagreement(X), strategy=strat.name,
        params=params, system=system, y_self=YS, y_neighbors=YN,
        neighbor_links=(snd, rcv) if record_models else None, theorem3=k3, suppressed=SUPP,
    )


def _continuous_result(system, x0, h, steps, params) -> SimulationResult:
    """Lemma 2's protocol sampled at the same instants (no events, no thresholds)."""
    t = np.arange(steps + 1) * h
    res = simulate_continuous(system, x0, t)
    N = system.N
    z = np.einsum("ij,tjk->tik", system.graph.laplacian, res.x)
    nan = np.full((steps + 1, N), np.nan)
    empty = {k: np.zeros(0, dtype=int) for k in ("sender", "receiver", "event_step", "delay_steps", "arrival_step")}
    u = system.c * z[:-1] @ system.F.T  # eq:ContInput at the samples (the input is continuous in time)
    return SimulationResult(
        t=t, x=res.x, u=u, delta=nan, threshold=nan.copy(), z=z, triggered=np.zeros((steps + 1, N), dtype=bool),
        messages=empty, V=res.V, disagreement=res.disagreement, strategy="continuous", params=params, system=system,
    )
