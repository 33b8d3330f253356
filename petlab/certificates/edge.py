"""The empirical stability edge in σ: the largest σ at which long simulations from many starts stay bounded.

A certificate's σ_max (:func:`petlab.max_sigma`) is the largest σ this method can prove; the edge is what the
rule does.  Their ratio ``σ_max/σ_edge`` is the method's conservatism.  The edge is found by bisection in log σ
on simulations of the fast kernel (:func:`petlab.simulate_batch`, which runs any σ > 0): from the paper's initial
state, random states at ×0.1, ×1 and ×10 its disagreement, and (given a certificate) the eigen-directions of its
storage, under every given delay seed.

**The criterion** (:func:`is_bounded`).  A set of runs is *bounded* when every run is finite and, with D(t) =
``max_ij ‖x_i(t) − x_j(t)‖``, the largest D of the last quarter of the horizon is below :data:`EDGE_CAP` and at most
:data:`EDGE_GROWTH` times the largest of the second quarter (or of :data:`EDGE_FLOOR`, whichever is larger: a run
that has converged may wander within a small band).  An unstable run grows exponentially, so its last quarter is
orders of magnitude above its second; the factor 2 separates the two with a wide margin at a horizon of 100 s.  The
horizon matters: at very large σ no agent fires after the initial exchange and the loop runs open on the models,
whose slow growth (the never-firing map of the paper's example has spectral radius 1.00025 per step) a horizon of a
few seconds does not see — 30 s or more is needed.  The edge is boundedness, not quality: near it the disagreement
may be large and stay bounded.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .._validate import PetlabValueError, as_int, as_scalar

__all__ = ["StabilityEdge", "stability_edge", "steady_disagreement", "is_bounded", "edge_starts", "EDGE_GROWTH", "EDGE_FLOOR", "EDGE_CAP"]

#: The last quarter's largest disagreement may be at most this times the second quarter's (:func:`is_bounded`).
EDGE_GROWTH = 2.0
#: ... or this times 1 (the disagreement's units), whichever is larger.
EDGE_FLOOR = 1.0
#: A disagreement above this is divergence.
EDGE_CAP = 1e6


@dataclass(frozen=True)
class StabilityEdge:
    """The empirical stability edge (:func:`stability_edge`).

    Attributes
    ----------
    sigma_edge : float or None
        The largest σ found bounded (None: not even the lowest σ tried).
    bracket : (float, float)
        ``(bounded σ, σ that diverges)`` at the end (the upper end +∞ when nothing up to ``sigma_cap`` diverged).
    evaluations : list of (float, bool, float)
        ``(σ, bounded, the largest disagreement of the last quarter)`` of every σ tried, in order.
    runs : int
        Runs per σ (starts × delay seeds).
    horizon : float
        Seconds per run.
    """

    sigma_edge: float | None
    bracket: tuple
    evaluations: list
    runs: int
    horizon: float


def is_bounded(q2, q4) -> bool:
    """The criterion of the module notes on the largest disagreements of the second (``q2``) and last (``q4``) quarters.

    Parameters
    ----------
    q2, q4 : (R,) array_like
        One value per run.

    Returns
    -------
    bool
    """
    q2, q4 = np.asarray(q2, dtype=float), np.asarray(q4, dtype=float)
    return bool(np.all(np.isfinite(q4)) and np.all(q4 < EDGE_CAP) and np.all(q4 <= EDGE_GROWTH * np.maximum(q2, EDGE_FLOOR)))


def edge_starts(x0, *, count: int = 16, certificate=None, seed: int = 0) -> np.ndarray:
    """Initial states of the edge search: ``x0``, the certificate's worst directions, random states.

    Parameters
    ----------
    x0 : (N, n) array_like
        The reference state (the paper's); its disagreement sets the scale.
    count : int
        How many.
    certificate : Certificate, optional
        Its first storage's eigen-directions of the disagreement block (both signs), at the scale of ``x0``.
    seed : int
        Seed of the random states (at ×0.1, ×1, ×10 the scale, in turn).

    Returns
    -------
    (count, N, n) ndarray
    """
    x0 = np.asarray(x0, dtype=float)
    count = as_int("count", count, low=1)
    N, n = x0.shape
    scale = float(np.linalg.norm(x0 - x0.mean(axis=0)))
    out = [x0]
    if certificate is not None:
        loop = certificate.loop
        w, v = np.linalg.eigh(certificate.start_storage()[:loop.nx, :loop.nx])
        Wn = np.kron(loop.W, np.eye(n))
        for k in range(loop.nx):
            for sg in (1.0, -1.0):
                d = (Wn @ (sg * v[:, k])).reshape(N, n)
                out.append(d * scale / np.linalg.norm(d))
    rng = np.random.default_rng(seed)
    k = 0
    while len(out) < count:
        r = rng.normal(size=(N, n))
        out.append(r / np.linalg.norm(r - r.mean(axis=0)) * scale * (0.1, 1.0, 10.0)[k % 3])
        k += 1
    return np.array(out[:count])


def _quarters(system, strategy, sigma, x0s, seeds, run) -> tuple:
    """The largest disagreement of the second and the last quarter of every run (runs × seeds)."""
    from ..simulate import simulate_batch

    M = len(x0s)
    xs = np.repeat(x0s, len(seeds), axis=0)
    ss = [int(s) for s in seeds] * M
    ens = simulate_batch(system, xs, strategy=strategy, sigma=sigma, seeds=ss, record="states",
                         decimate=run["decimate"], allow_unstable=True, **run["kw"])
    dis = np.asarray(ens.disagreement, dtype=float)
    t, T = np.asarray(ens.t), run["kw"]["horizon"]
    q2 = (t >= T / 4) & (t < T / 2)
    q4 = t >= 3 * T / 4
    with np.errstate(invalid="ignore"):
        return (np.max(np.where(np.isfinite(dis[:, q2]), dis[:, q2], np.inf), axis=1),
                np.max(np.where(np.isfinite(dis[:, q4]), dis[:, q4], np.inf), axis=1))


def _run_settings(sampling_period, horizon, eta, b, delays, delay_bound, decimate) -> dict:
    """The keyword arguments of every run of :func:`_quarters` (validated once)."""
    return {"decimate": as_int("decimate", decimate, low=1),
            "kw": dict(sampling_period=sampling_period, horizon=as_scalar("horizon", horizon, low=0, low_open=True),
                       eta=eta, b=b, delays=delays, delay_bound=delay_bound)}


def _seeds(seeds) -> list:
    seeds = [as_int("seeds[]", s, low=0) for s in np.atleast_1d(seeds)]
    if not seeds:
        raise PetlabValueError("seeds must hold at least one delay seed")
    return seeds


def steady_disagreement(system, strategy, *, sigma: float, sampling_period: float, x0, eta: float, b: float = 1.0,
                        delays=None, delay_bound: float = 0.0, horizon: float = 100.0, starts: int = 16, seeds=(0,),
                        certificate=None, decimate: int = 50) -> float:
    """The largest steady-state disagreement seen: ``max_ij ‖x_i − x_j‖`` over the last quarter of long runs.

    The runs of :func:`stability_edge` at one σ (the starts of :func:`edge_starts` under every delay seed): what a
    certified ultimate bound is compared with (the bound holds for every run; this is how close runs come to it).

    Parameters
    ----------
    system : MultiAgentSystem
    strategy : str or Strategy
        The rule as simulated.
    sigma : float
        σ > 0.
    sampling_period, x0, eta, b, delays, delay_bound, horizon, starts, seeds, certificate, decimate
        As :func:`stability_edge`.

    Returns
    -------
    float
        The largest disagreement of the last quarter of the horizon over every run (+∞ if a run diverged).
    """
    run = _run_settings(sampling_period, horizon, eta, b, delays, delay_bound, decimate)
    x0s = edge_starts(x0, count=starts, certificate=certificate)
    _, q4 = _quarters(system, strategy, as_scalar("sigma", sigma, low=0, low_open=True), x0s, _seeds(seeds), run)
    return float(np.max(q4))


def stability_edge(system, strategy, *, sampling_period: float, x0, eta: float, b: float = 1.0, delays=None,
                   delay_bound: float = 0.0, horizon: float = 100.0, starts: int = 16, seeds=(0,), certificate=None,
                   start: float = 0.5, rtol: float = 0.05, growth: float = 10.0, sigma_cap: float = 1e8,
                   decimate: int = 50) -> StabilityEdge:
    """The largest σ at which long simulations of ``strategy`` stay bounded (module notes), by bisection in log σ.

    From ``start`` the bracket grows by ``growth`` while bounded (shrinks while not), then is bisected in log σ to
    a relative width ``rtol``.  Each σ runs every start of :func:`edge_starts` under every delay seed.

    Parameters
    ----------
    system : MultiAgentSystem
    strategy : str or Strategy
        The rule (with delays: as simulated, e.g. with its dead time).
    sampling_period, eta, b, delay_bound : float
        As :func:`petlab.simulate`.
    x0 : (N, n) array_like
        The reference initial state.
    delays : optional
        As :func:`petlab.simulate` (a random model: one run per seed).
    horizon : float
        Seconds per run.
    starts : int
        Initial states (:func:`edge_starts`).
    seeds : sequence of int
        Delay seeds.
    certificate : Certificate, optional
        Its storage's worst directions join the starts.
    start, rtol, growth, sigma_cap : float
        The search: first σ, final relative width, bracket growth, largest σ tried.
    decimate : int
        Record every ``decimate``-th instant (the quarters' peaks).

    Returns
    -------
    StabilityEdge

    Examples
    --------
    >>> import petlab
    >>> from petlab.certificates import stability_edge
    >>> cfg = petlab.load_paper_example()
    >>> edge = stability_edge(cfg.system(), "theorem2", sampling_period=0.002, x0=cfg.x0, eta=10.85, horizon=30.0,
    ...                       starts=2, start=100.0, rtol=0.5)
    >>> 1000 < edge.sigma_edge < 10000  # theorem2 stays bounded far past the σ < 1 of Theorem 2
    True
    """
    start = as_scalar("start", start, low=0, low_open=True)
    rtol = as_scalar("rtol", rtol, low=0, low_open=True)
    growth = as_scalar("growth", growth, low=1, low_open=True)
    run = _run_settings(sampling_period, horizon, eta, b, delays, delay_bound, decimate)
    horizon, seeds = run["kw"]["horizon"], _seeds(seeds)
    x0s = edge_starts(x0, count=starts, certificate=certificate)
    evals = []

    def test(s):
        q2, q4 = _quarters(system, strategy, s, x0s, seeds, run)
        ok = is_bounded(q2, q4)
        evals.append((float(s), ok, float(np.max(q4))))
        return ok

    lo, hi = (start, None) if test(start) else (None, start)
    while hi is None and lo * growth <= sigma_cap:
        lo, hi = (lo * growth, None) if test(lo * growth) else (lo, lo * growth)
    while lo is None and hi / growth >= 1e-8 * start:
        lo, hi = (hi / growth, hi) if test(hi / growth) else (None, hi / growth)
    done = StabilityEdge(lo, (0.0 if lo is None else lo, math.inf if hi is None else hi), evals, len(x0s) * len(seeds),
                         horizon)
    if lo is None or hi is None:
        return done
    while hi / lo > 1 + rtol:
        mid = math.sqrt(lo * hi)
        lo, hi = (mid, hi) if test(mid) else (lo, mid)
    return StabilityEdge(lo, (lo, hi), evals, len(x0s) * len(seeds), horizon)
