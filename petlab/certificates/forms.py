"""A rule's trigger as quadratic forms in the lifted state: agent i fires at t_μ iff ``ξᵀQ_iξ > κ_i``.

Every ``quad`` term ``c · vᵀMv`` over ``v`` ∈ {``e``, ``z``, ``z_breve``, ``e_breve``} (eq:eii, eq:zi,
eq:DExiyj) becomes ``c · ξᵀ(E_vᵢᵀ M E_vᵢ)ξ`` with ``E_vᵢ`` agent i's rows of the loop's
:meth:`~petlab.certificates.Loop.vectors`; ``const`` terms give κ_i (homogenised: the event condition
``δ_i > threshold_i`` of eq:DecCond / eq:CondDelay reads ``ξᵀQ_iξ > κ_i``).  The terms are the same
:meth:`~petlab.strategies.Strategy.delta_terms` and :meth:`~petlab.strategies.Strategy.threshold_terms`
the kernel evaluates.  With delays the vectors depend on which messages arrive at t_μ, so there is one
set of forms per set of arrivals (``trigger_forms(loop, …, arrived=…)``).

Terms ``norm`` and ``internal`` are not quadratic forms and are refused with one clear error.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._validate import PetlabTypeError, PetlabValueError, as_matrix, as_scalar
from .loops import Loop

__all__ = ["TriggerForms", "trigger_forms", "delayed_trigger_forms", "LIFTED_VECTORS"]

#: The vectors of :data:`petlab.strategies.VECTORS` a trigger may use here (as in the kernel).
LIFTED_VECTORS = ("e", "z", "z_breve", "e_breve")


@dataclass(frozen=True, eq=False)
class TriggerForms:
    """A rule's trigger as quadratic forms in ξ_μ: agent i fires at t_μ iff ``ξᵀQ_iξ > κ_i``.

    ``Q_i`` is the quadratic part of ``δ_i − threshold_i`` and ``κ_i`` the constant part of
    ``threshold_i − δ_i`` (η of eq:DecCond / eq:CondDelay for the paper's threshold), both
    assembled from the same :meth:`~petlab.strategies.Strategy.delta_terms` and
    :meth:`~petlab.strategies.Strategy.threshold_terms` the kernel evaluates.

    Attributes
    ----------
    strategy : str
        The rule's name.
    Q : (N, dim, dim) ndarray
        Symmetric quadratic forms.
    kappa : (N,) ndarray
        Constants.
    always : bool
        The rule broadcasts at every instant (``periodic``): only the firing set of every agent occurs.
    sigma, eta, b : float
        The parameters the rule was declared with.
    rule : Strategy
        The rule itself (what :func:`petlab.simulate` runs).
    delay_bound : float
        d as the rule's declaration saw it (seconds).
    """

    strategy: str
    Q: np.ndarray
    kappa: np.ndarray
    always: bool
    sigma: float
    eta: float
    b: float
    rule: object = None
    delay_bound: float = 0.0

    def margins(self, xi) -> np.ndarray:
        """``ξᵀQ_iξ − κ_i`` for every agent (positive: the agent fires).

        Parameters
        ----------
        xi : (..., dim) array_like
            Lifted states.

        Returns
        -------
        (..., N) ndarray
        """
        xi = np.asarray(xi, dtype=float)
        return np.einsum("...a,iab,...b->...i", xi, self.Q, xi) - self.kappa

    def fires(self, xi) -> np.ndarray:
        """Which agents fire at the lifted state ξ (``ξᵀQ_iξ > κ_i``; every agent for ``always``).

        Parameters
        ----------
        xi : (..., dim) array_like
            Lifted states, as for :meth:`margins`.

        Returns
        -------
        (..., N) bool ndarray
            True where the agent broadcasts at t_μ.
        """
        m = self.margins(xi)
        return np.ones(m.shape, dtype=bool) if self.always else m > 0


def _delay_steps(d: float, h: float) -> int:
    from ..preflight import MAX_DELAY_STEPS, check_count

    return check_count("delay_bound / sampling_period", d / h, max_value=MAX_DELAY_STEPS)


def _coefficients(term, N: int, what: str) -> np.ndarray:
    c = np.asarray(term.coefficient, dtype=float)
    c = np.broadcast_to(c, (N,)) if c.size == 1 else c
    if c.shape != (N,) or not np.all(np.isfinite(c)):
        raise PetlabValueError(f"{what}: a coefficient must be finite, one value or one per agent (N = {N})")
    return np.asarray(c, dtype=float).reshape(N)


def trigger_forms(loop: Loop, strategy, *, sigma: float, eta: float, b: float = 1.0, delay_bound: float = 0.0,
                  arrived=None) -> TriggerForms:
    """The trigger of ``strategy`` as quadratic forms in the lifted state (from its declared terms).

    Parameters
    ----------
    loop : Loop
        From :func:`petlab.certificates.lifted_loop` or :func:`petlab.certificates.delayed_loop`.
    strategy : str or Strategy
        A rule with ``propagate_models`` and only ``quad``/``sqnorm``/``const`` terms.
    sigma, eta, b : float
        The rule's parameters (its :class:`~petlab.strategies.RuleContext`); η ≥ 0 here (η = 0: a
        purely relative rule).
    delay_bound : float
        d ≥ 0 in seconds as the rule's declaration sees it (``p = ⌈d/h⌉``; Theorem 3's rules need
        d ≥ h).
    arrived : sequence of C bool, optional
        With delays: the channels whose message arrives at t_μ (eq:zidelay after the arrivals; default none).

    Returns
    -------
    TriggerForms

    Raises
    ------
    PetlabValueError
        For held values (``propagate_models`` False), a continuous rule, or ``norm`` / ``internal``
        terms: one line saying what this method does not cover.

    Examples
    --------
    >>> import petlab
    >>> from petlab.certificates import lifted_loop, trigger_forms
    >>> loop = lifted_loop(petlab.load_paper_example().system(), 0.002)
    >>> forms = trigger_forms(loop, "theorem2", sigma=0.5, eta=10.85)
    >>> forms.Q.shape, forms.kappa.tolist()
    ((4, 14, 14), [10.85, 10.85, 10.85, 10.85])
    """
    from ..bounds import lambda_bar
    from ..strategies import RuleContext, get_strategy

    if not isinstance(loop, Loop):
        raise PetlabTypeError(f"loop must be a petlab.certificates.Loop (from lifted_loop or delayed_loop); got "
                              f"{type(loop).__name__}")
    strat = get_strategy(strategy)
    sigma = as_scalar("sigma", sigma, low=0, low_open=True)
    eta = as_scalar("eta", eta, low=0)
    b = as_scalar("b", b, low=0, low_open=True)
    delay_bound = as_scalar("delay_bound", delay_bound, low=0)
    if strat.continuous:
        raise PetlabValueError(f"strategy {strat.name!r} is not a sampled rule; the lifted loop certifies sampled rules")
    if not strat.propagate_models:
        raise PetlabValueError(
            f"strategy {strat.name!r} holds the last received values (propagate_models is False); the certificate "
            "covers rules with the paper's models y ← e^(Ah) y (eq:models), e.g. 'relative:models=1': with held "
            "values the model error depends on the agents' common motion, which the disagreement coordinates drop"
        )
    N, n = loop.N, loop.n
    ctx = RuleContext(system=loop.system, x0=np.zeros((N, n)), h=loop.h, eta=eta, sigma=sigma, b=b,
                      delay_bound=delay_bound, p=_delay_steps(delay_bound, loop.h), G=loop.G,
                      lambda_bar=lambda_bar(loop.system))
    Q, kappa = _quadratic_forms(strat, ctx, loop.vectors(arrived), N, n, loop.dim)
    return TriggerForms(strategy=strat.name, Q=Q, kappa=kappa, always=bool(strat.always), sigma=sigma, eta=eta, b=b,
                        rule=strat, delay_bound=delay_bound)


def delayed_trigger_forms(loop, strategy, *, sigma: float, eta: float, b: float = 1.0, delay_bound: float = 0.0,
                          arrivals=None) -> dict:
    """The trigger's forms for every set of arrivals of a loop with messages in flight (eq:CondDelay, eq:zidelay).

    Parameters
    ----------
    loop : DelayedLoop
        From :func:`petlab.certificates.delayed_loop`.
    strategy : str or Strategy
        As :func:`trigger_forms`.
    sigma, eta, b, delay_bound : float
        As :func:`trigger_forms`.
    arrivals : iterable of tuple of bool, optional
        The sets of arrivals wanted (default: every subset of the channels, 2^C).

    Returns
    -------
    dict of tuple of bool to TriggerForms
        One entry per set of arrivals (``key[c]``: channel c's message arrives at t_μ); the forms differ
        only in ``z``, which sees the arrivals.

    Examples
    --------
    >>> import petlab
    >>> from petlab.certificates import delayed_loop, delayed_trigger_forms
    >>> loop = delayed_loop(petlab.load_paper_example().system(), 0.002, 0.006)
    >>> forms = delayed_trigger_forms(loop, "theorem2", sigma=0.5, eta=10.85)
    >>> len(forms), forms[(False,) * loop.C].Q.shape
    (16, (4, 22, 22))
    """
    from itertools import product

    keys = product((False, True), repeat=loop.C) if arrivals is None else arrivals
    out = {}
    for key in keys:
        key = tuple(bool(a) for a in key)
        if key not in out:
            out[key] = trigger_forms(loop, strategy, sigma=sigma, eta=eta, b=b, delay_bound=delay_bound, arrived=key)
    return out


def _quadratic_forms(strat, ctx, vectors: dict, N: int, n: int, dim: int) -> tuple:
    """``(Q, κ)`` of a rule's declared terms over ``vectors``: ``Q_i = Σ ±c_i E_vᵢᵀ M E_vᵢ`` (δ_i terms +,
    threshold terms −) and ``κ_i = Σ ∓c_i`` of the ``const`` terms (eq:DecCond, eq:CondDelay)."""
    Q = np.zeros((N, dim, dim))
    kappa = np.zeros(N)
    lists = [(-1.0, "threshold_terms", list(strat.threshold_terms(ctx)))]
    if not strat.always:
        lists.insert(0, (1.0, "delta_terms", list(strat.delta_terms(ctx))))
    for sign, what, terms in lists:
        for t in terms:
            if t.kind in ("norm", "internal"):
                raise PetlabValueError(
                    f"strategy {strat.name!r} declares a {t.kind!r} term in its {what}: the S-procedure certificate "
                    "covers rules whose δ_i and threshold are quadratic forms (quad, sqnorm) and constants (const)"
                )
            c = _coefficients(t, N, f"{strat.name} {what}")
            if t.kind == "const":
                kappa -= sign * c
                continue
            if t.vector not in LIFTED_VECTORS:
                raise PetlabValueError(f"{what} may use the vectors {', '.join(LIFTED_VECTORS)}; got {t.vector!r}")
            M = as_matrix(f"{strat.name} {what} matrix", t.matrix, shape=(n, n))
            Ms = (M + M.T) / 2
            E = vectors[t.vector]
            for i in range(N):
                Ei = E[i * n:(i + 1) * n]
                Q[i] += sign * c[i] * (Ei.T @ Ms @ Ei)
    Q = (Q + np.transpose(Q, (0, 2, 1))) / 2
    return Q, kappa
