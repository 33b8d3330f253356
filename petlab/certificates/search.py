"""The searches: the rate κ of one problem, and the largest σ with a certificate; :func:`certify` builds the problem.

Both take a problem kind (:mod:`petlab.certificates.problems`), so every kind — without delays, with
them, reduced — is searched the same way: :func:`search_rate` brackets the largest feasible rate and
then the smallest bound, :func:`sigma_search` bisects σ on whatever problem a function of σ builds.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from .._validate import PetlabValueError, as_choice, as_scalar
from ..consensus import check_system
from .sdp import RATE_FLOOR, RATE_START, SEARCH_RTOL, SIGMA_FLOOR, check_solver

__all__ = ["certify", "certify_delayed", "search_rate", "max_sigma", "sigma_search", "SigmaSearch",
           "lifted_problem", "delayed_problem", "REGIONS"]

#: The choices of ``certify(regions=…)``: one LMI per firing set, or the reduced O(N) LMIs.
REGIONS = ("all", "per-agent", "local")


def lifted_problem(system, strategy, *, sampling_period: float, sigma: float, eta: float, b: float = 1.0,
                   delay_bound: float = 0.0, solver: str = "CLARABEL", regions: str = "all"):
    """The problem of a rule on the loop without delays (:func:`petlab.certificates.lifted_loop`).

    Parameters
    ----------
    system : MultiAgentSystem
    strategy : str or Strategy
    sampling_period, sigma, eta, b, delay_bound : float
        As :func:`certify`.
    solver : {"CLARABEL", "SCS"}
    regions : {"all", "per-agent", "local"}
        The kind (a rule that always broadcasts has one firing set: "all" is already one LMI).

    Returns
    -------
    Problem
    """
    from .forms import trigger_forms
    from .loops import lifted_loop
    from .problems import FiringSets
    from .reduced import Local, PerAgent

    check_system(system)
    solver = check_solver(solver)
    loop = lifted_loop(system, sampling_period)
    forms = trigger_forms(loop, strategy, sigma=sigma, eta=eta, b=b, delay_bound=delay_bound)
    regions = as_choice("regions", regions, REGIONS)
    kind = {"per-agent": PerAgent, "local": Local}.get(regions) if not forms.always else None
    return (kind or FiringSets)(loop, forms, solver)


def delayed_problem(system, strategy, *, sampling_period: float, delays, sigma: float, eta: float, b: float = 1.0,
                    delay_bound: float | None = None, mode: str | None = None, solver: str = "CLARABEL"):
    """The problem of a rule with a dead time on the loop with messages in flight (every delay sequence of a set).

    Parameters
    ----------
    system : MultiAgentSystem
    strategy : str or Strategy
        With a dead time ≥ p_max (``"theorem3-state:dead_time=7"``).
    sampling_period : float
    delays : float, (float, float), DelayModel or DelaySet
        :func:`petlab.certificates.delay_set`.
    sigma, eta, b : float
    delay_bound : float, optional
        d as the rule's declaration sees it (default: the longest delay of the set, in seconds).
    mode : {"same", "per-neighbour"}, optional
    solver : {"CLARABEL", "SCS"}

    Returns
    -------
    Delayed
    """
    from ..strategies import dead_time_of, get_strategy
    from .forms import trigger_forms
    from .loops import delayed_loop
    from .modes import delay_set, problem_size
    from .problems import MAX_LMIS, Delayed

    check_system(system)
    solver = check_solver(solver)
    rule = get_strategy(strategy)
    h = as_scalar("sampling_period", sampling_period, low=0, low_open=True)
    ds = delay_set(delays, h, mode)
    dead = dead_time_of(rule)
    if dead < ds.p_max:
        raise PetlabValueError(
            f"strategy {rule.name!r} has a dead time of {dead} steps; the certificate with delays of up to "
            f"{ds.p_max} steps needs at least {ds.p_max} (an agent must not broadcast while its previous message "
            f"is in flight): use petlab.with_dead_time(strategy, {ds.p_max}) or '{rule.name}:dead_time={ds.p_max}', "
            "and simulate that rule"
        )
    d_bound = ds.p_max * h if delay_bound is None else as_scalar("delay_bound", delay_bound, low=0)
    loop = delayed_loop(system, h, ds, dead_time=dead)
    size = problem_size(system, ds, sampling_period=h, dead_time=dead)
    if size["lmis"] > MAX_LMIS:
        raise PetlabValueError(
            f"delays: the certificate would need {size['modes']} storages and {size['lmis']} LMIs of size up to "
            f"{size['largest_lmi']} (more than {MAX_LMIS}); fewer agents, a shorter delay or a shorter dead time"
        )
    forms = trigger_forms(loop, rule, sigma=sigma, eta=eta, b=b, delay_bound=d_bound)  # validates the rule
    return Delayed(loop, forms, solver)


def _no_delays(delays) -> bool:
    return delays is None or (np.ndim(delays) == 0 and isinstance(delays, (int, float)) and delays == 0)


def certify(system, strategy="theorem2", *, sampling_period: float, sigma: float = 0.5, eta: float = 0.0,
            b: float = 1.0, delay_bound: float = 0.0, delays=None, rate: float | None = None,
            solver: str = "CLARABEL", regions: str = "all"):
    """Search, solve and verify a certificate of practical consensus for ``strategy`` (S-procedure LMIs).

    The LMIs of :mod:`petlab.certificates.problems`, one per firing set, on the exact sampled loop of
    :func:`petlab.certificates.lifted_loop` (eq:agents, eq:models, eq:newinputs) with the rule's event
    condition (eq:DecCond) as quadratic forms (:func:`petlab.certificates.trigger_forms`).  Unless
    ``rate`` is given, the rate is searched (:func:`search_rate`); the result is re-checked in floating
    point (:func:`petlab.certificates.verify_certificate`) before it is returned as certified.

    Parameters
    ----------
    system : MultiAgentSystem
        The design.
    strategy : str or Strategy
        A rule with the paper's models and quadratic/constant terms (``theorem2``, ``theorem3-state``,
        ``relative:models=1``, a user's own quadratic rule).
    sampling_period : float
        h > 0.
    sigma, eta, b : float
        The rule's parameters (η ≥ 0; η = 0 asks for exponential consensus).
    delay_bound : float
        d in seconds as the rule's declaration sees it (Theorem 3's rules need d ≥ h); the certified
        loop has no delays unless ``delays`` says so.
    delays : None, float, (float, float) or DelayModel
        None: no delays.  Otherwise the delays the certificate covers (every sequence of them,
        :func:`petlab.certificates.delay_set`; d alone: every delay in [0, d]), and the answer is a
        :class:`petlab.certificates.DelayedCertificate` (:func:`certify_delayed`): the rule needs a dead time of
        at least the longest delay in steps (``"theorem3-state:dead_time=7"``).
    rate : float, optional
        Fix κ (1/s, λ = 1 − hκ) instead of searching it.
    solver : {"CLARABEL", "SCS"}
        The SDP solver (named; its status is checked).
    regions : {"all", "per-agent", "local"}
        ``"all"``: one LMI per firing set (2^N, halved by the mirror symmetry), one multiplier per agent
        and firing set.  ``"per-agent"`` and ``"local"``: the reduced O(N) LMIs of
        :mod:`petlab.certificates.reduced` (a sufficient condition for all 2^N LMIs, so never less
        conservative), re-checked on every firing set up to
        :data:`petlab.certificates.reduced.VERIFY_ALL_MAX_N` agents.

    Returns
    -------
    Certificate
        ``status`` "certified", "infeasible" or "inconclusive", with its message.

    Examples
    --------
    >>> import petlab
    >>> system = petlab.load_paper_example().system()
    >>> cert = petlab.certify(system, "theorem2", sampling_period=0.002, sigma=0.05, eta=1.0, rate=0.1)
    >>> cert.status, cert.lam == 1 - 0.002 * 0.1
    ('certified', True)
    """
    t0 = time.perf_counter()
    if not _no_delays(delays):
        if as_choice("regions", regions, REGIONS) != "all":
            raise PetlabValueError("regions: the certificate with delays enumerates its modes and transitions; "
                                   "regions='all' only")
        prob = delayed_problem(system, strategy, sampling_period=sampling_period, delays=delays, sigma=sigma, eta=eta,
                               b=b, delay_bound=delay_bound or None, solver=solver)
    else:
        prob = lifted_problem(system, strategy, sampling_period=sampling_period, sigma=sigma, eta=eta, b=b,
                              delay_bound=delay_bound, solver=solver, regions=regions)
    return search_rate(prob, rate=rate, t0=t0)


def certify_delayed(system, strategy, *, sampling_period: float, delays, sigma: float = 0.5, eta: float = 0.0,
                    b: float = 1.0, delay_bound: float | None = None, mode: str | None = None,
                    rate: float | None = None, rates=None, solver: str = "CLARABEL"):
    """A certificate of practical consensus valid for every delay sequence in a set (:class:`~petlab.certificates.problems.Delayed`).

    Parameters
    ----------
    system : MultiAgentSystem
        The design.
    strategy : str or Strategy
        A rule with the paper's models, quadratic/constant terms and a dead time ≥ p_max
        (``"theorem3-state:dead_time=7"``, :func:`petlab.strategies.with_dead_time`).
    sampling_period : float
        h.
    delays : float, (float, float) or DelayModel
        The delays covered (:func:`petlab.certificates.delay_set`): d alone means every delay in [0, d].
    sigma, eta, b : float
        The rule's parameters.
    delay_bound : float, optional
        d as the rule's declaration sees it (default: the longest delay of the set, in seconds).
    mode : {"same", "per-neighbour"}, optional
        As :func:`petlab.certificates.delay_set`.
    rate : float, optional
        Fix κ instead of searching it.
    rates : sequence of float, optional
        Rates tried in this order on the one compiled problem (instead of the search); the first
        certified one is returned, else the outcome at the last.
    solver : {"CLARABEL", "SCS"}
        The SDP solver.

    Returns
    -------
    DelayedCertificate
    """
    t0 = time.perf_counter()
    prob = delayed_problem(system, strategy, sampling_period=sampling_period, delays=delays, sigma=sigma, eta=eta,
                           b=b, delay_bound=delay_bound, mode=mode, solver=solver)
    return search_rate(prob, rate=rate, rates=rates, t0=t0)


def search_rate(problem, *, rate: float | None = None, rates=None, t0: float | None = None,
                bisection_steps: int = 4, golden_steps: int = 8):
    """The certificate of a problem at the best rate κ (or at a given rate, or the first of given rates that holds).

    Feasibility is monotone in κ (κP enters with P ≻ 0, so a solution at κ is one at every smaller rate).
    From :data:`petlab.certificates.RATE_START` the rate is multiplied by 10 while feasible (up to λ = 1/2);
    if the start is infeasible, :data:`petlab.certificates.RATE_FLOOR` is solved next (infeasible there is the
    answer "infeasible": two solves) and multiplied by 10 while feasible below the start.  With η > 0,
    ``V_inf = c/(hκ)`` falls like 1/κ where c hardly moves and rises where c grows near the largest rate:
    a golden-section search in log κ on the bracket (infeasible rates count as +∞) stops when its two
    inner points agree within :data:`petlab.certificates.SEARCH_RTOL` (or after ``golden_steps``); if the
    best point is the bracket's low end the decade below is searched the same way.  Without η (V_inf = 0)
    the largest feasible rate is bisected (``bisection_steps``, in log κ).  The certificate is the best rate
    solved.

    Parameters
    ----------
    problem : Problem
        Any problem kind.
    rate : float, optional
        Solve at this rate only.
    rates : sequence of float, optional
        Solve at these rates in turn until one is certified.
    t0 : float, optional
        ``time.perf_counter()`` at the start (default now): the certificate's ``solve_s`` counts from it.
    bisection_steps, golden_steps : int
        Steps of the two searches.

    Returns
    -------
    Certificate
    """
    t0 = time.perf_counter() if t0 is None else t0
    h = problem.loop.h
    if rate is not None:
        rates = [rate]
    if rates is not None:
        cert = None
        for r in rates:
            r = as_scalar("rate", r, low=0, low_open=True, high=1.0 / h, high_open=True)
            cert = problem.finish(r, t0)
            if cert.certified:
                break
        if cert is None:
            raise PetlabValueError("rates must hold at least one rate")
        return cert
    results = {}

    def at(kk):
        if kk not in results:
            results[kk] = problem.solve(kk)
        return results[kk]

    bracket = _bracket(at, 0.5 / h)
    if bracket is None:  # no rate above the floor: the floor's answer
        cert = problem.finish(RATE_FLOOR, t0, results[RATE_FLOOR])
        if results[RATE_FLOOR][0] == "infeasible":
            cert.message = (f"infeasible: the LMIs have no solution for any decay rate ≥ {RATE_FLOOR:g} 1/s "
                            + problem.infeasible_reason)
        return cert
    lo, hi = bracket
    if not problem.has_constant:  # V_inf = 0: the largest rate
        for _ in range(bisection_steps if hi > lo else 0):
            mid = math.sqrt(lo * hi)
            lo, hi = (mid, hi) if at(mid)[0] == "optimal" else (lo, mid)
        return problem.finish(lo, t0, results[lo])

    def vinf(x):
        kk = math.exp(x)
        return problem.bound_of(at(kk), kk)

    def best():
        cands = {kk: problem.bound_of(r, kk) for kk, r in results.items() if r[0] == "optimal"}
        return min(cands, key=cands.get)

    if hi > lo:
        _golden(vinf, math.log(lo), math.log(hi), golden_steps)
    if best() == lo and lo > RATE_FLOOR:  # the smallest bound may lie below the bracket
        _golden(vinf, math.log(max(lo / 10, RATE_FLOOR)), math.log(lo), golden_steps)
    kbest = best()
    return problem.finish(kbest, t0, results[kbest])


def _bracket(at, cap: float):
    """``(lo, hi)``: lo feasible, hi infeasible (or the cap), by factors of 10 from RATE_START; None when no rate
    ≥ RATE_FLOOR is feasible."""
    k = min(RATE_START, cap)
    if at(k)[0] == "optimal":
        lo = k
        while lo < cap:  # grow until infeasible (or λ = 1/2)
            k = min(10 * lo, cap)
            if at(k)[0] != "optimal":
                return lo, k
            lo = k
        return lo, lo
    hi = k  # the floor decides whether there is a certificate at all; then grow from it below the start
    if at(RATE_FLOOR)[0] != "optimal":
        return None
    lo = RATE_FLOOR
    while 10 * lo < hi and at(10 * lo)[0] == "optimal":
        lo = 10 * lo
    return lo, (10 * lo if 10 * lo < hi else hi)


def _golden(f, a: float, b: float, steps: int) -> None:
    """A golden-section search of f on [a, b] (f caches its values): stops when the two inner values agree
    within SEARCH_RTOL."""
    g = (math.sqrt(5) - 1) / 2
    x1, x2 = b - g * (b - a), a + g * (b - a)
    f1, f2 = f(x1), f(x2)
    for _ in range(steps):
        if math.isfinite(f1) and math.isfinite(f2) and abs(f1 - f2) <= SEARCH_RTOL * min(f1, f2):
            break
        if f1 < f2:
            b, x2, f2 = x2, x1, f1
            x1 = b - g * (b - a)
            f1 = f(x1)
        else:
            a, x1, f1 = x1, x2, f2
            x2 = a + g * (b - a)
            f2 = f(x2)


@dataclass(eq=False)
class SigmaSearch:
    """The largest σ with a certificate (:func:`max_sigma`).

    Attributes
    ----------
    sigma_max : float or None
        The largest σ found certified (None: none in the searched range).
    certificate : Certificate
        The certificate at ``sigma_max`` (or the failed one at the lowest σ tried).
    bracket : tuple of float
        ``(certified σ, σ without a certificate)`` at the end of the bisection (``sigma_hi`` as the
        upper end when every σ tried was certified).
    evaluations : list of tuple
        ``(σ, status)`` of every σ tried, in order.
    solve_s : float
        Wall time (seconds).
    """

    sigma_max: float | None
    certificate: object
    bracket: tuple
    evaluations: list
    solve_s: float


def sigma_search(problem_at, *, sigma_hi: float = 1.0, tol: float = 1e-3) -> SigmaSearch:
    """Bisection on σ in ``(0, sigma_hi)`` over the problems ``problem_at(σ)`` builds.

    Each σ is tested at the rate :data:`petlab.certificates.RATE_FLOOR` (a certificate exists iff the LMIs
    are feasible for some rate ≥ the floor) and verified; the certificate at the final σ is then searched in
    full (:func:`search_rate`).

    Parameters
    ----------
    problem_at : callable
        σ → a problem kind (:mod:`petlab.certificates.problems`).
    sigma_hi : float
        Upper end of the search (exclusive), > 0.
    tol : float
        Relative width of the final bracket, ``(hi − lo) ≤ tol · hi``.

    Returns
    -------
    SigmaSearch
    """
    t0 = time.perf_counter()
    sigma_hi = as_scalar("sigma_hi", sigma_hi, low=0, low_open=True)
    tol = as_scalar("tol", tol, low=0, high=1, low_open=True, high_open=True)
    evals = []

    def test(s):
        cert = search_rate(problem_at(s), rate=RATE_FLOOR)
        evals.append((s, cert.status))
        return cert

    lo, hi = 0.0, sigma_hi
    lo_cert = None
    s = sigma_hi * (1 - tol / 2)
    top = test(s)
    low_fail = top
    if top.certified:
        lo, lo_cert = s, top
    else:
        # stop at the bracket's tolerance, or when no σ down to SIGMA_FLOOR·σ_hi has a certificate (sigma_max None)
        while hi - lo > tol * hi and (lo > 0 or hi > SIGMA_FLOOR * sigma_hi):
            mid = 0.5 * (lo + hi)
            cert = test(mid)
            if cert.certified:
                lo, lo_cert = mid, cert
            else:
                hi = mid
                low_fail = cert
    if lo_cert is None:
        return SigmaSearch(None, low_fail, (0.0, hi), evals, time.perf_counter() - t0)
    final = search_rate(problem_at(lo))
    if not final.certified:  # the full search failed where the floor rate passed: keep the verified floor one
        final = lo_cert
    return SigmaSearch(lo, final, (lo, hi), evals, time.perf_counter() - t0)


def max_sigma(system, strategy="theorem2", *, sampling_period: float, eta: float = 0.0, b: float = 1.0,
              delay_bound: float = 0.0, delays=None, sigma_hi: float = 1.0, tol: float = 1e-3,
              solver: str = "CLARABEL", regions: str = "all") -> SigmaSearch:
    """The largest σ of the rule's threshold (eq:DecCond) for which :func:`certify` returns a certificate.

    Bisection on σ (:func:`sigma_search`) over the problems :func:`certify` would solve.

    Parameters
    ----------
    system : MultiAgentSystem
        The design.
    strategy : str or Strategy
        As in :func:`certify`; its declared terms must depend on σ (the run's ``sigma``).
    sampling_period : float
        h > 0.
    eta, b, delay_bound : float
        As in :func:`certify`.
    delays : None, float, (float, float) or DelayModel
        As in :func:`certify` (with delays each σ is one solve at the floor rate: minutes for two agents and
        p = 7).
    sigma_hi : float
        Upper end of the search (exclusive), > 0.
    tol : float
        Relative width of the final bracket, ``(hi − lo) ≤ tol · hi``.
    solver : {"CLARABEL", "SCS"}
        The SDP solver.
    regions : {"all", "per-agent", "local"}
        As in :func:`certify`.

    Returns
    -------
    SigmaSearch

    Examples
    --------
    >>> import petlab
    >>> two = petlab.MultiAgentSystem(petlab.load_paper_example().system().dynamics, petlab.path_graph(2))
    >>> search = petlab.max_sigma(two, "theorem2", sampling_period=0.002, eta=1.0, sigma_hi=0.9, tol=0.2)
    >>> search.sigma_max is not None and search.certificate.certified
    True
    """
    regions = as_choice("regions", regions, REGIONS)
    if _no_delays(delays):
        def problem_at(s):
            return lifted_problem(system, strategy, sampling_period=sampling_period, sigma=s, eta=eta, b=b,
                                  delay_bound=delay_bound, solver=solver, regions=regions)
    else:
        if regions != "all":
            raise PetlabValueError("regions: the certificate with delays enumerates its modes and transitions; "
                                   "regions='all' only")

        def problem_at(s):
            return delayed_problem(system, strategy, sampling_period=sampling_period, delays=delays, sigma=s,
                                   eta=eta, b=b, delay_bound=delay_bound or None, solver=solver)
    return sigma_search(problem_at, sigma_hi=sigma_hi, tol=tol)
