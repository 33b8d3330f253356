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
           "lifted_problem", "delayed_problem", "REGIONS", "METHODS", "DECOMPOSED_LOCAL_MAX_N"]

#: The choices of ``certify(regions=…)``: one LMI per firing set, or the reduced O(N) LMIs.
REGIONS = ("all", "per-agent", "local")
#: The choices of ``certify(method=…)`` with delays: the exact enumeration where it is small, the decomposed method.
METHODS = ("auto", "exact", "decomposed")
#: The decomposed kind's agent blocks read the tree edges at the agent up to this N (``storage="local"``), nothing
#: beyond (``"none"``: its SDP stays small at N = 10, at a few per cent of the bound on N = 4).
DECOMPOSED_LOCAL_MAX_N = 5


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
                    delay_bound: float | None = None, mode: str | None = None, solver: str | None = None,
                    method: str = "auto", storage: str | None = None):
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
    solver : str, optional
        ``"CLARABEL"`` or ``"SCS"`` for the exact kind (default Clarabel); ``"auto"``, ``"SDPA"`` or ``"CLARABEL"``
        for the decomposed kind (default ``"auto"``: SDPA if installed, :func:`petlab.certificates.lmi.lmi_backend`).
    method : {"auto", "exact", "decomposed"}
        :data:`METHODS`: ``"exact"`` is :class:`~petlab.certificates.Delayed` (one storage per mode of the network,
        one LMI per transition: at most :data:`petlab.certificates.MAX_LMIS`), ``"decomposed"`` is
        :class:`~petlab.certificates.Decomposed` (per-agent LMIs, polynomial in N and p), ``"auto"`` the exact kind
        when it is within MAX_LMIS, else the decomposed one.
    storage : {"local", "none"}, optional
        The decomposed kind's agent blocks (:data:`petlab.certificates.agents.STORAGE_PARTS`; default ``"local"`` up
        to :data:`DECOMPOSED_LOCAL_MAX_N` agents, ``"none"`` beyond).

    Returns
    -------
    Problem
        A :class:`~petlab.certificates.Delayed` or a :class:`~petlab.certificates.Decomposed`.
    """
    from ..strategies import dead_time_of, get_strategy
    from .decomposed import Decomposed
    from .forms import trigger_forms
    from .loops import delayed_loop
    from .modes import delay_set, problem_size
    from .problems import MAX_LMIS, Delayed

    check_system(system)
    method = as_choice("method", method, METHODS)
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
    size = problem_size(system, ds, sampling_period=h, dead_time=dead)
    if method == "auto":
        method = "exact" if size["lmis"] <= MAX_LMIS else "decomposed"
    if method == "exact" and size["lmis"] > MAX_LMIS:
        raise PetlabValueError(
            f"delays: the exact certificate would need {size['modes']} storages and {size['lmis']} LMIs of size up to "
            f"{size['largest_lmi']} (more than {MAX_LMIS}); method='decomposed' (or 'auto') has per-agent LMIs, "
            "or fewer agents, a shorter delay or a shorter dead time"
        )
    loop = delayed_loop(system, h, ds, dead_time=dead)
    forms = trigger_forms(loop, rule, sigma=sigma, eta=eta, b=b, delay_bound=d_bound)  # validates the rule
    if method == "exact":
        return Delayed(loop, forms, check_solver("CLARABEL" if solver is None else solver))
    storage = ("local" if system.N <= DECOMPOSED_LOCAL_MAX_N else "none") if storage is None else storage
    return Decomposed(loop, forms, "auto" if solver is None else solver, storage=storage)


def _no_delays(delays) -> bool:
    return delays is None or (np.ndim(delays) == 0 and isinstance(delays, (int, float)) and delays == 0)


def certify(system, strategy="theorem2", *, sampling_period: float, sigma: float = 0.5, eta: float = 0.0,
            b: float = 1.0, delay_bound: float = 0.0, delays=None, rate: float | None = None,
            rate_start: float | None = None, solver: str | None = None, regions: str = "all",
            method: str = "auto"):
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
    rate_start : float, optional
        Search the rate by a walk in log κ from this rate (e.g. the rate certified without delays: 3 solves
        where the bracket from :data:`petlab.certificates.RATE_START` takes 6–10; :func:`search_rate`).
    solver : str, optional
        The SDP solver, named (its status is checked): ``"CLARABEL"`` (default) or ``"SCS"`` through cvxpy; with
        the decomposed method ``"auto"`` (default: SDPA if ``sdpa-python`` is installed, else Clarabel's own API),
        ``"SDPA"`` or ``"CLARABEL"`` (:func:`petlab.certificates.lmi.lmi_backend`).
    regions : {"all", "per-agent", "local"}
        Without delays: ``"all"``: one LMI per firing set (2^N, halved by the mirror symmetry), one multiplier per
        agent and firing set.  ``"per-agent"`` and ``"local"``: the reduced O(N) LMIs of
        :mod:`petlab.certificates.reduced` (a sufficient condition for all 2^N LMIs, so never less
        conservative), re-checked on every firing set up to
        :data:`petlab.certificates.reduced.VERIFY_ALL_MAX_N` agents.
    method : {"auto", "exact", "decomposed"}
        With delays (:data:`METHODS`): ``"exact"`` enumerates the network's modes and transitions in one SDP (up to
        :data:`petlab.certificates.MAX_LMIS` LMIs: two agents), ``"decomposed"`` writes per-agent LMIs that imply
        every transition's (:mod:`petlab.certificates.decomposed`; re-checked on every transition), ``"auto"`` the
        exact one where it is small enough, else the decomposed one.  The certificate says which
        (:attr:`~petlab.certificates.Certificate.method`).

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
    prob = _problem(system, strategy, sampling_period=sampling_period, sigma=sigma, eta=eta, b=b,
                    delay_bound=delay_bound, delays=delays, solver=solver, regions=regions, method=method)
    return search_rate(prob, rate=rate, start=rate_start, t0=t0)


def _problem(system, strategy, *, delays, delay_bound, solver, regions, method, **rule):
    """The problem :func:`certify` solves: without delays by ``regions``, with them by ``method``."""
    method = as_choice("method", method, METHODS)
    regions = as_choice("regions", regions, REGIONS)
    if _no_delays(delays):
        if method == "decomposed":
            raise PetlabValueError("method='decomposed' is the certificate with delays; without delays the reduced "
                                   "kinds are regions='per-agent' and 'local'")
        return lifted_problem(system, strategy, delay_bound=delay_bound, solver="CLARABEL" if solver is None
                              else solver, regions=regions, **rule)
    if regions != "all":
        raise PetlabValueError("regions: with delays the kind is chosen by method ('auto', 'exact' or 'decomposed'); "
                               "regions='all' only")
    return delayed_problem(system, strategy, delays=delays, delay_bound=delay_bound or None, solver=solver,
                           method=method, **rule)


def certify_delayed(system, strategy, *, sampling_period: float, delays, sigma: float = 0.5, eta: float = 0.0,
                    b: float = 1.0, delay_bound: float | None = None, mode: str | None = None,
                    rate: float | None = None, rates=None, rate_start: float | None = None, solver: str | None = None,
                    method: str = "auto", storage: str | None = None):
    """A certificate of practical consensus valid for every delay sequence in a set (the exact or decomposed method).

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
    rate_start : float, optional
        As :func:`certify`.
    solver : str, optional
        As :func:`certify`.
    method : {"auto", "exact", "decomposed"}
        As :func:`certify`.
    storage : {"local", "none"}, optional
        The decomposed method's agent blocks (:func:`delayed_problem`).

    Returns
    -------
    DelayedCertificate
        A :class:`~petlab.certificates.DecomposedCertificate` with the decomposed method.
    """
    t0 = time.perf_counter()
    prob = delayed_problem(system, strategy, sampling_period=sampling_period, delays=delays, sigma=sigma, eta=eta,
                           b=b, delay_bound=delay_bound, mode=mode, solver=solver, method=method, storage=storage)
    return search_rate(prob, rate=rate, rates=rates, start=rate_start, t0=t0)


def search_rate(problem, *, rate: float | None = None, rates=None, start: float | None = None, t0: float | None = None,
                bisection_steps: int = 4, golden_steps: int = 8, max_solves: int = 6):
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

    With ``start`` (a good guess: the rate certified without delays) the bracket is a walk instead, for problems
    whose solves cost seconds: from ``start`` (divided by 4 until feasible) the rate is multiplied by
    :data:`WALK_STEP` while V_inf falls (divided, if the first step up does not lower it), then one parabola in
    log κ through the best three rates proposes one more; at most ``max_solves`` solves (3 on the paper's example
    with its delays).

    Parameters
    ----------
    problem : Problem
        Any problem kind.
    rate : float, optional
        Solve at this rate only.
    rates : sequence of float, optional
        Solve at these rates in turn until one is certified.
    start : float, optional
        Walk from this rate (above).
    t0 : float, optional
        ``time.perf_counter()`` at the start (default now): the certificate's ``solve_s`` counts from it.
    bisection_steps, golden_steps : int
        Steps of the two searches.
    max_solves : int
        Most solves of the walk.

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

    def vinf(x):
        kk = math.exp(x)
        return problem.bound_of(at(kk), kk)

    def best():
        cands = {kk: problem.bound_of(r, kk) for kk, r in results.items() if r[0] == "optimal"}
        return min(cands, key=cands.get) if cands else None

    if start is not None:
        start = as_scalar("start", start, low=0, low_open=True)
        kbest = _walk(at, lambda kk: problem.bound_of(at(kk), kk), best, results, start, 0.5 / h, max_solves,
                      problem.has_constant)
        if kbest is None:
            return _infeasible(problem, t0, results)
        return problem.finish(kbest, t0, results[kbest])
    bracket = _bracket(at, 0.5 / h)
    if bracket is None:  # no rate above the floor: the floor's answer
        return _infeasible(problem, t0, results)
    lo, hi = bracket
    if not problem.has_constant:  # V_inf = 0: the largest rate
        for _ in range(bisection_steps if hi > lo else 0):
            mid = math.sqrt(lo * hi)
            lo, hi = (mid, hi) if at(mid)[0] == "optimal" else (lo, mid)
        return problem.finish(lo, t0, results[lo])
    if hi > lo:
        _golden(vinf, math.log(lo), math.log(hi), golden_steps)
    if best() == lo and lo > RATE_FLOOR:  # the smallest bound may lie below the bracket
        _golden(vinf, math.log(max(lo / 10, RATE_FLOOR)), math.log(lo), golden_steps)
    kbest = best()
    return problem.finish(kbest, t0, results[kbest])


#: The factor of the walk of :func:`search_rate` from a given start.
WALK_STEP = 1.4


def _infeasible(problem, t0, results):
    """The certificate at the floor rate when no rate above it was found feasible."""
    found = results.get(RATE_FLOOR)
    cert = problem.finish(RATE_FLOOR, t0, found)
    if cert.status == "infeasible":
        cert.message = (f"infeasible: the LMIs have no solution for any decay rate ≥ {RATE_FLOOR:g} 1/s "
                        + problem.infeasible_reason)
    return cert


def _walk(at, bound, best, results: dict, start: float, cap: float, max_solves: int, has_constant: bool):
    """The walk of :func:`search_rate` from ``start``: the best rate solved, or None (none feasible ≥ RATE_FLOOR);
    ``bound(κ)`` is V_inf at κ (+∞ where infeasible)."""
    def feasible(kk):
        return at(kk)[0] == "optimal"

    k = min(start, cap)
    while not feasible(k):  # down to a feasible rate (the floor decides)
        if k <= RATE_FLOOR:
            return None
        k = max(k / 4, RATE_FLOOR)
    if not has_constant:  # V_inf = 0: up while feasible
        while len(results) < max_solves and k * WALK_STEP < cap and feasible(k * WALK_STEP):
            k *= WALK_STEP
        return k
    step = WALK_STEP if bound(min(k * WALK_STEP, cap)) < bound(k) else 1 / WALK_STEP
    kb = best()
    while len(results) < max_solves - 1:
        nxt = kb * step
        if not RATE_FLOOR <= nxt <= cap or bound(nxt) >= bound(kb):
            break
        kb = nxt
    pts = sorted((math.log(kk), bound(kk)) for kk in list(results) if math.isfinite(bound(kk)))
    if len(pts) >= 3 and len(results) < max_solves:  # one parabola in log κ through the best three
        q = min(max(min(range(len(pts)), key=lambda i: pts[i][1]), 1), len(pts) - 2)
        (x0, y0), (x1, y1), (x2, y2) = pts[q - 1], pts[q], pts[q + 1]
        den = (x0 - x1) * (x0 - x2) * (x1 - x2)
        a2 = (x2 * (y1 - y0) + x1 * (y0 - y2) + x0 * (y2 - y1)) / den
        a1 = (x2 * x2 * (y0 - y1) + x1 * x1 * (y2 - y0) + x0 * x0 * (y1 - y2)) / den
        xv = -a1 / (2 * a2) if a2 > 0 else None
        if xv is not None and x0 < xv < x2 and min(abs(xv - x0), abs(xv - x1), abs(xv - x2)) > 0.05:
            bound(math.exp(xv))
    return best()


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
        upper end when every σ tried was certified; +∞ when the search without a cap reached ``sigma_cap``).
    evaluations : list of tuple
        ``(σ, status)`` of every σ tried, in order.
    solve_s : float
        Wall time (seconds).
    fraction_certificate : Certificate or None
        The certificate at ``fraction · sigma_max`` when a fraction was asked: at σ_max itself the largest feasible
        rate tends to 0 and V_inf = c/(hκ) with it, so the bound there is loose by construction.
    """

    sigma_max: float | None
    certificate: object
    bracket: tuple
    evaluations: list
    solve_s: float
    fraction_certificate: object = None


#: Growth of the bracket of :func:`sigma_search` without an upper end, and the largest σ it tries.
SIGMA_GROWTH = 4.0
SIGMA_CAP = 1e6


def sigma_search(problem_at, *, sigma_hi: float | None = 1.0, tol: float = 1e-3, start: float = 0.5,
                 fraction: float | None = None, rate_start: float | None = None,
                 verify_each: bool = True) -> SigmaSearch:
    """The largest σ with a certificate over the problems ``problem_at(σ)`` builds.

    Each σ is tested at the rate :data:`petlab.certificates.RATE_FLOOR` (a certificate exists iff the LMIs
    are feasible for some rate ≥ the floor) and verified; the certificate at the final σ is then searched in
    full (:func:`search_rate`).  With ``sigma_hi`` the search bisects ``(0, sigma_hi)``; without (None: no upper
    end, the LMIs do not need σ < 1) the bracket grows from ``start`` by :data:`SIGMA_GROWTH` while certified
    (shrinks while not), up to :data:`SIGMA_CAP`, and is then bisected in log σ.

    Parameters
    ----------
    problem_at : callable
        σ → a problem kind (:mod:`petlab.certificates.problems`).
    sigma_hi : float or None
        Upper end of the search (exclusive), > 0; None: none.
    tol : float
        Relative width of the final bracket, ``(hi − lo) ≤ tol · hi``.
    start : float
        Where the search without an upper end starts.
    fraction : float, optional
        Also certify at ``fraction · sigma_max`` (in (0, 1)): :attr:`SigmaSearch.fraction_certificate`.
    rate_start : float, optional
        The rate searches of the final certificates walk from it (:func:`search_rate`).
    verify_each : bool
        Re-check the solution at every σ tried (default).  False: a σ counts as certified when the solver finds the
        LMIs feasible at the floor rate, and only the final certificates are re-checked (the decomposed method's
        re-check of every transition costs more than its solve); if the final one fails, the σ tried below it are
        re-checked in turn, so the σ_max reported is always that of a re-checked certificate.

    Returns
    -------
    SigmaSearch
    """
    t0 = time.perf_counter()
    tol = as_scalar("tol", tol, low=0, high=1, low_open=True, high_open=True)
    evals = []

    def test(s):
        prob = problem_at(s)
        if verify_each:
            cert = prob.finish(RATE_FLOOR, time.perf_counter(), bounds=False)
        else:
            found = prob.solve(RATE_FLOOR)
            cert = _Feasible(found[0] == "optimal", found[0])
        evals.append((s, cert.status))
        return cert

    if sigma_hi is None:
        lo, hi, lo_cert, low_fail = _grown_bracket(test, as_scalar("start", start, low=0, low_open=True), tol)
    else:
        lo, hi, lo_cert, low_fail = _bisected(test, as_scalar("sigma_hi", sigma_hi, low=0, low_open=True), tol)
    if lo_cert is None:
        if isinstance(low_fail, _Feasible):  # the failure as a certificate says it
            low_fail = problem_at(hi).finish(RATE_FLOOR, time.perf_counter(), bounds=False)
        return SigmaSearch(None, low_fail, (0.0, hi), evals, time.perf_counter() - t0)
    final = search_rate(problem_at(lo), start=rate_start)
    if not final.certified:  # the full search failed where the floor rate passed: the verified floor one, bounded
        final = problem_at(lo).finish(RATE_FLOOR, time.perf_counter())
    while not final.certified and not verify_each:  # a σ found feasible whose solution fails the re-check: lower
        below = sorted(s for s, st in evals if st == "certified" and s < lo)
        if not below:
            return SigmaSearch(None, final, (0.0, lo), evals, time.perf_counter() - t0)
        lo = below[-1]
        final = search_rate(problem_at(lo), start=rate_start)
    part = None
    if fraction is not None:
        fraction = as_scalar("fraction", fraction, low=0, high=1, low_open=True, high_open=True)
        part = search_rate(problem_at(fraction * lo), start=rate_start)
    return SigmaSearch(lo, final, (lo, hi), evals, time.perf_counter() - t0, part)


@dataclass(frozen=True)
class _Feasible:
    """A σ tried without the re-check: feasible at the floor rate or not (:func:`sigma_search`)."""

    certified: bool
    solver_status: str

    @property
    def status(self) -> str:
        return "certified" if self.certified else ("infeasible" if self.solver_status == "infeasible"
                                                   else "inconclusive")


def _bisected(test, sigma_hi: float, tol: float) -> tuple:
    """``(lo, hi, certificate at lo, last failure)``: bisection of (0, sigma_hi)."""
    lo, hi, lo_cert = 0.0, sigma_hi, None
    s = sigma_hi * (1 - tol / 2)
    top = test(s)
    low_fail = top
    if top.certified:
        return s, hi, top, low_fail
    # stop at the bracket's tolerance, or when no σ down to SIGMA_FLOOR·σ_hi has a certificate (sigma_max None)
    return _bisect(test, lo, hi, lo_cert, low_fail, tol, lambda lo, hi: 0.5 * (lo + hi),
                   lambda lo, hi: lo > 0 or hi > SIGMA_FLOOR * sigma_hi)


def _bisect(test, lo, hi, lo_cert, low_fail, tol, middle, go_on=lambda lo, hi: True) -> tuple:
    """``(lo, hi, certificate at lo, last failure)``: the bracket ``[lo, hi)`` narrowed to ``tol · hi`` at the
    points ``middle(lo, hi)``, while ``go_on(lo, hi)``."""
    while hi - lo > tol * hi and go_on(lo, hi):
        mid = middle(lo, hi)
        cert = test(mid)
        if cert.certified:
            lo, lo_cert = mid, cert
        else:
            hi, low_fail = mid, cert
    return lo, hi, lo_cert, low_fail


def _grown_bracket(test, start: float, tol: float) -> tuple:
    """``(lo, hi, certificate at lo, last failure)``: a bracket grown from ``start``, then bisected in log σ."""
    cert = test(start)
    lo_cert, low_fail = (cert, None) if cert.certified else (None, cert)
    lo, hi = (start, None) if cert.certified else (None, start)
    while hi is None and lo * SIGMA_GROWTH <= SIGMA_CAP:
        cert = test(lo * SIGMA_GROWTH)
        if cert.certified:
            lo, lo_cert = lo * SIGMA_GROWTH, cert
        else:
            hi, low_fail = lo * SIGMA_GROWTH, cert
    if hi is None:
        return lo, math.inf, lo_cert, low_fail
    while lo is None and hi / SIGMA_GROWTH >= SIGMA_FLOOR * start:
        cert = test(hi / SIGMA_GROWTH)
        if cert.certified:
            lo, lo_cert = hi / SIGMA_GROWTH, cert
        else:
            hi, low_fail = hi / SIGMA_GROWTH, cert
    if lo is None:
        return 0.0, hi, None, low_fail
    return _bisect(test, lo, hi, lo_cert, low_fail, tol, lambda lo, hi: math.sqrt(lo * hi))


def max_sigma(system, strategy="theorem2", *, sampling_period: float, eta: float = 0.0, b: float = 1.0,
              delay_bound: float = 0.0, delays=None, sigma_hi: float | None = None, tol: float = 1e-3,
              solver: str | None = None, regions: str = "all", method: str = "auto", start: float = 0.5,
              fraction: float | None = None, rate_start: float | None = None,
              verify_each: bool = True) -> SigmaSearch:
    """The largest σ of the rule's threshold (eq:DecCond, eq:CondDelay) for which :func:`certify` returns a certificate.

    The search (:func:`sigma_search`) over the problems :func:`certify` would solve.  The LMIs do not need σ < 1
    (the paper's theorems do): by default the search has no upper end.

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
        As in :func:`certify` (with delays each σ is one solve at the floor rate and its re-check).
    sigma_hi : float, optional
        Upper end of the search (exclusive), > 0; None (default): none (the bracket grows from ``start``).
    tol : float
        Relative width of the final bracket, ``(hi − lo) ≤ tol · hi``.
    solver : str, optional
        As in :func:`certify`.
    regions : {"all", "per-agent", "local"}
        As in :func:`certify`.
    method : {"auto", "exact", "decomposed"}
        As in :func:`certify`.
    start : float
        Where the search without an upper end starts.
    fraction : float, optional
        Also certify at this fraction of σ_max (:attr:`SigmaSearch.fraction_certificate`).
    rate_start : float, optional
        The final certificates' rate searches walk from it (:func:`search_rate`).
    verify_each : bool
        As :func:`sigma_search`.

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
    def problem_at(s):
        return _problem(system, strategy, sampling_period=sampling_period, sigma=s, eta=eta, b=b,
                        delay_bound=delay_bound, delays=delays, solver=solver, regions=regions, method=method)

    problem_at(start)  # the arguments checked once, before the search
    return sigma_search(problem_at, sigma_hi=sigma_hi, tol=tol, start=start, fraction=fraction, rate_start=rate_start,
                        verify_each=verify_each)
