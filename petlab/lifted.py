"""The exact sampled closed loop at the sampling instants, and a rule's trigger as quadratic forms.

Between two events the scheme is linear: the plant is stepped exactly (eq:agents with the input
of eq:newinputs held over one period, ``x⁺ = Gx + Γu``, ``G = e^{Ah}``), the models follow
``y ← Gy`` (eq:models) and, without delays, every neighbour's model of agent j equals j's own
model ``y_jj`` (eq:yij with zero delay).  So at the sampling instants the closed loop is one
linear map per *firing set* (the set of agents that broadcast at that instant), and a rule declared
with ``quad``/``sqnorm``/``const`` terms over the vectors of :data:`petlab.strategies.VECTORS`
fires where a quadratic form exceeds a constant.

The lifted state
----------------
The trigger at t_μ uses ``z̆_i`` and ``ĕ_i`` (eq:DExiyj), which need the previous instant, so the
lifted state at instant μ is the state *just after the broadcasts of the previous instant*::

    ξ_μ = ( x̃(t_{μ−1}),  e⁺(t_{μ−1}) )

with ``x̃ = (Wᵀ ⊗ I_n) x`` the disagreement (W an orthonormal basis of the complement of 1_N: the
common motion, unstable for the paper's example, drops out) and ``e⁺_i = y_ii(t_{μ−1}⁺) − x_i(t_{μ−1})``
each agent's model error after its reset (0 for an agent that broadcast).  From ξ_μ, in the
kernel's order of operations (:mod:`petlab.simulate`):

* ``z⁺(t_{μ−1}) = (ℒ ⊗ I) x − (𝒜 ⊗ I) e⁺`` and ``u = (I ⊗ c₁F) z⁺`` (eq:newinputs);
* ``x(t_μ) = (I ⊗ G) x + (I ⊗ Γ) u``, ``e(t_μ) = (I ⊗ G) e⁺ − (I ⊗ Γ) u`` (eq:eii, before any reset);
* ``z(t_μ) = (ℒ ⊗ I) x(t_μ) − (𝒜 ⊗ I) e(t_μ)`` (eq:zi);
* ``z̆_i(t_μ⁻) = (I − G) z⁺_i − N_i Γ u_i`` and ``ĕ_i(t_μ⁻) = (I − G) e⁺_i + Γ u_i`` (eq:DExiyj with
  ``y(t_μ⁻) = G y(t_{μ−1})``, the absolute states cancelling);
* the firing set S resets ``e_i`` for i ∈ S: ``ξ_{μ+1} = M_S ξ_μ``.

The initial exchange (every agent broadcasts at t_0) gives ``ξ_1 = (x̃(0), 0)``.

Between samples, ``x(t_{μ−1} + τ) = (I ⊗ e^{Aτ}) x + (I ⊗ Γ(τ)) u`` is linear in ξ_μ too
(:meth:`LiftedLoop.pair_matrix`), so a bound on ξ_μ bounds the whole period ``[t_{μ−1}, t_μ]``.

Scope: rules whose models are propagated (``Strategy.propagate_models``; with held values the
model error ``x_i(t_k) − x_i(t_μ)`` depends on the common motion, which these coordinates drop),
without delays.  Terms ``norm`` and ``internal`` are not quadratic forms and are refused with one
clear error (:func:`trigger_forms`).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from itertools import product

import numpy as np

from ._validate import PetlabTypeError, PetlabValueError, as_matrix, as_scalar

__all__ = ["LiftedLoop", "lifted_loop", "TriggerForms", "trigger_forms", "LIFTED_VECTORS"]

#: The vectors of :data:`petlab.strategies.VECTORS` a trigger may use here (as in the kernel).
LIFTED_VECTORS = ("e", "z", "z_breve", "e_breve")


def _complement_basis(N: int) -> np.ndarray:
    """An orthonormal basis W (N × (N−1)) of the complement of 1_N (Helmert-like, from a QR)."""
    M = np.eye(N)[:, : N - 1] - np.full((N, N - 1), 1.0 / N)
    Q, _ = np.linalg.qr(M)
    return Q


def _phi1(A: np.ndarray, tau: float) -> np.ndarray:
    """``∫_0^τ e^{As} ds`` from one augmented exponential (so that ``G − I = AΦ₁`` keeps its digits)."""
    from .system import intersample_matrices

    return intersample_matrices(A, np.eye(A.shape[0]), tau)[1]


@dataclass(frozen=True, eq=False)
class LiftedLoop:
    """The sampled closed loop in the lifted coordinates ``ξ_μ = (x̃(t_{μ−1}), e⁺(t_{μ−1}))``.

    Built by :func:`lifted_loop`; see the module notes for the derivation (eq:agents, eq:models,
    eq:newinputs, eq:eii, eq:zi, eq:DExiyj).  Every vector the trigger uses at t_μ is a matrix
    times ξ_μ (:attr:`vectors`), and every firing set S has its map ``ξ_{μ+1} = M_S ξ_μ``
    (:meth:`step_matrix`).

    Attributes
    ----------
    system : MultiAgentSystem
        The design.
    h : float
        Sampling period.
    N, n : int
        Agents and state dimension.
    dim : int
        ``(N − 1)n + Nn``, the dimension of ξ.
    G, Gamma : ndarray
        ``e^{Ah}`` and ``∫_0^h e^{As} ds B`` (:func:`petlab.system.c2d_zoh`).
    GmI : ndarray
        ``G − I`` computed as ``A∫_0^h e^{As} ds`` (no cancellation).
    K : (m, n) ndarray
        ``c₁F`` (eq:newinputs).
    W : (N, N − 1) ndarray
        Orthonormal basis of the complement of 1_N.
    vectors : dict of str to (Nn, dim) ndarray
        ``e``, ``z``, ``z_breve``, ``e_breve`` at t_μ (agent i's rows ``i n … (i+1) n − 1``).
    x_prev, x_now, e_post, u_prev : ndarray
        ``x(t_{μ−1})`` and ``x(t_μ)`` without their common part, ``e⁺(t_{μ−1})`` and ``u(t_{μ−1})``
        as matrices times ξ_μ.
    """

    system: object
    h: float
    N: int
    n: int
    dim: int
    G: np.ndarray
    Gamma: np.ndarray
    GmI: np.ndarray
    K: np.ndarray
    W: np.ndarray
    vectors: dict
    x_prev: np.ndarray
    x_now: np.ndarray
    e_post: np.ndarray
    u_prev: np.ndarray

    @property
    def nx(self) -> int:
        """Size of the disagreement block x̃, ``(N − 1) n``."""
        return (self.N - 1) * self.n

    @cached_property
    def _delta_parts(self) -> tuple:
        """``M_S − I`` without the reset (the common part) and the reset rows, accurate to O(h)."""
        N, n = self.N, self.n
        Wn = np.kron(self.W, np.eye(n))
        dx = np.kron(np.eye(N), self.GmI) @ self.x_prev + np.kron(np.eye(N), self.Gamma) @ self.u_prev
        top = Wn.T @ dx  # x̃(t_μ) − x̃(t_{μ−1}), formed as an O(h) difference (no cancellation)
        bottom = self._e_now_minus_e_post  # e(t_μ) − e⁺(t_{μ−1}), O(h)
        return top, bottom

    @cached_property
    def _e_now_minus_e_post(self) -> np.ndarray:
        N, n = self.N, self.n
        return np.kron(np.eye(N), self.GmI) @ self.e_post - np.kron(np.eye(N), self.Gamma) @ self.u_prev

    def step_delta(self, fired) -> np.ndarray:
        """``M_S − I`` for the firing set ``fired`` (O(h) except in the rows of the agents that reset).

        Parameters
        ----------
        fired : sequence of N bool
            Which agents broadcast at t_μ.

        Returns
        -------
        (dim, dim) ndarray
        """
        s = self._fired(fired)
        top, bottom = self._delta_parts
        bottom = bottom.copy()
        for i in np.flatnonzero(s):
            rows = slice(i * self.n, (i + 1) * self.n)
            bottom[rows] = -self.e_post[rows]  # e_i ← 0: the change is −e⁺_i(t_{μ−1})
        return np.vstack([top, bottom])

    def step_matrix(self, fired) -> np.ndarray:
        """``M_S``: ``ξ_{μ+1} = M_S ξ_μ`` when the agents in ``fired`` broadcast at t_μ.

        Parameters
        ----------
        fired : sequence of N bool
            Which agents broadcast at t_μ.

        Returns
        -------
        (dim, dim) ndarray
        """
        return np.eye(self.dim) + self.step_delta(fired)

    def _fired(self, fired) -> np.ndarray:
        s = np.asarray(fired, dtype=bool).ravel()
        if s.shape != (self.N,):
            raise PetlabValueError(f"fired must give one truth value per agent ({self.N}); got {np.shape(fired)}")
        return s

    def firing_sets(self) -> list:
        """All 2^N firing sets, as tuples of N bools (the empty set first, every agent last).

        Returns
        -------
        list of tuple of bool
        """
        return [tuple(bool(v) for v in reversed(bits)) for bits in product((False, True), repeat=self.N)]

    def coordinates(self, x_prev, y_self_post) -> np.ndarray:
        """ξ_μ from the states ``x(t_{μ−1})`` and the own models just after the broadcasts of t_{μ−1}.

        Parameters
        ----------
        x_prev : (..., N, n) array_like
            ``x(t_{μ−1})``.
        y_self_post : (..., N, n) array_like
            ``y_ii(t_{μ−1}⁺)`` (what :func:`petlab.simulate` records as ``y_self`` at μ − 1).

        Returns
        -------
        (..., dim) ndarray
        """
        x = np.asarray(x_prev, dtype=float)
        y = np.asarray(y_self_post, dtype=float)
        if x.shape[-2:] != (self.N, self.n) or y.shape != x.shape:
            raise PetlabValueError(f"x_prev and y_self_post must have shape (..., {self.N}, {self.n}); got "
                                   f"{x.shape} and {y.shape}")
        xt = np.einsum("ka,...kb->...ab", self.W, x).reshape(*x.shape[:-2], self.nx)
        e = (y - x).reshape(*x.shape[:-2], self.N * self.n)
        return np.concatenate([xt, e], axis=-1)

    def flow_matrix(self, tau: float = 0.0) -> np.ndarray:
        """``x(t_{μ−1} + τ)`` without its common part, as a matrix times ξ_μ (exact flow of eq:agents).

        Parameters
        ----------
        tau : float
            Time since t_{μ−1}, in ``[0, h]``.

        Returns
        -------
        (Nn, dim) ndarray
        """
        from .system import intersample_matrices

        tau = as_scalar("tau", tau, low=0, high=self.h * (1 + 1e-12))
        Phi, Gt = intersample_matrices(self.system.A, self.system.B, tau)
        I_N = np.eye(self.N)
        return np.kron(I_N, Phi) @ self.x_prev + np.kron(I_N, Gt) @ self.u_prev

    def pair_matrix(self, i: int, j: int, tau: float = 0.0) -> np.ndarray:
        """``C_ij(τ)``: ``x_i − x_j`` at ``t_{μ−1} + τ`` as a matrix times ξ_μ (exact flow of eq:agents).

        Parameters
        ----------
        i, j : int
            Agents, 0-based.
        tau : float
            Time since t_{μ−1}, in ``[0, h]``.

        Returns
        -------
        (n, dim) ndarray
        """
        flow = self.flow_matrix(tau)
        n = self.n
        return flow[i * n:(i + 1) * n] - flow[j * n:(j + 1) * n]


def lifted_loop(system, sampling_period: float) -> LiftedLoop:
    """The lifted closed loop of ``system`` sampled every ``sampling_period`` (no delays).

    Parameters
    ----------
    system : MultiAgentSystem
        The design (A, B, graph, P, c); ``u_i = c₁F Σ_j a_ij (x_i − y_ji)`` (eq:newinputs).
    sampling_period : float
        h > 0.

    Returns
    -------
    LiftedLoop

    Examples
    --------
    >>> import petlab
    >>> loop = petlab.lifted_loop(petlab.load_paper_example().system(), 0.002)
    >>> loop.dim, len(loop.firing_sets())
    (14, 16)
    """
    from .consensus import MultiAgentSystem
    from .system import c2d_zoh

    if not isinstance(system, MultiAgentSystem):
        raise PetlabTypeError(f"system must be a petlab.MultiAgentSystem; got {type(system).__name__}")
    h = as_scalar("sampling_period", sampling_period, low=0, low_open=True)
    N, n = system.N, system.n
    if N < 2:
        raise PetlabValueError(f"the lifted loop needs at least 2 agents; got N = {N}")
    A = system.A
    G, Gam = c2d_zoh(A, system.B, h)
    GmI = A @ _phi1(A, h)
    K = system.c1 * system.F
    W = _complement_basis(N)
    L = system.graph.laplacian
    Adj = system.graph.adjacency
    deg = np.diag(L)
    I_n = np.eye(n)
    nx, ne = (N - 1) * n, N * n
    dim = nx + ne
    x_prev = np.hstack([np.kron(W, I_n), np.zeros((ne, ne))])
    e_post = np.hstack([np.zeros((ne, nx)), np.eye(ne)])
    z_post = np.kron(L, I_n) @ x_prev - np.kron(Adj, I_n) @ e_post  # z⁺(t_{μ−1}), after the broadcasts
    u_prev = np.kron(np.eye(N), K) @ z_post  # eq:newinputs
    # x(t_μ) − x(t_{μ−1}) = (I ⊗ (G − I)) x + (I ⊗ Γ) u: formed as an O(h) difference, then added
    dx = np.kron(np.eye(N), GmI) @ x_prev + np.kron(np.eye(N), Gam) @ u_prev
    x_now = x_prev + dx
    e_now = np.kron(np.eye(N), G) @ e_post - np.kron(np.eye(N), Gam) @ u_prev  # eq:eii with y ← Gy (eq:models)
    z_now = np.kron(L, I_n) @ x_now - np.kron(Adj, I_n) @ e_now  # eq:zi, y_ji = y_jj without delays
    ImG = -GmI
    z_breve = np.kron(np.eye(N), ImG) @ z_post - np.kron(np.diag(deg), Gam) @ u_prev  # eq:DExiyj
    e_breve = np.kron(np.eye(N), ImG) @ e_post + np.kron(np.eye(N), Gam) @ u_prev  # eq:DExiyj
    vectors = {"e": e_now, "z": z_now, "z_breve": z_breve, "e_breve": e_breve}
    return LiftedLoop(system=system, h=h, N=N, n=n, dim=dim, G=G, Gamma=Gam, GmI=GmI, K=K, W=W, vectors=vectors,
                      x_prev=x_prev, x_now=x_now, e_post=e_post, u_prev=u_prev)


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
            Lifted states.

        Returns
        -------
        (..., N) bool ndarray
        """
        m = self.margins(xi)
        return np.ones(m.shape, dtype=bool) if self.always else m > 0


def _delay_steps(d: float, h: float) -> int:
    from .preflight import MAX_DELAY_STEPS, check_count

    return check_count("delay_bound / sampling_period", d / h, max_value=MAX_DELAY_STEPS)


def _coefficients(term, N: int, what: str) -> np.ndarray:
    c = np.asarray(term.coefficient, dtype=float)
    c = np.broadcast_to(c, (N,)) if c.size == 1 else c
    if c.shape != (N,) or not np.all(np.isfinite(c)):
        raise PetlabValueError(f"{what}: a coefficient must be finite, one value or one per agent (N = {N})")
    return np.asarray(c, dtype=float).reshape(N)


def trigger_forms(loop: LiftedLoop, strategy, *, sigma: float, eta: float, b: float = 1.0,
                  delay_bound: float = 0.0) -> TriggerForms:
    """The trigger of ``strategy`` as quadratic forms in the lifted state (from its declared terms).

    Every ``quad`` term ``c · vᵀMv`` over ``v`` ∈ {``e``, ``z``, ``z_breve``, ``e_breve``}
    (eq:eii, eq:zi, eq:DExiyj) becomes ``c · ξᵀ(E_vᵢᵀ M E_vᵢ)ξ`` with ``E_vᵢ`` agent i's rows of
    :attr:`LiftedLoop.vectors`; ``const`` terms give κ_i (homogenised: the event condition
    ``δ_i > threshold_i`` of eq:DecCond reads ``ξᵀQ_iξ > κ_i``).

    Parameters
    ----------
    loop : LiftedLoop
        From :func:`lifted_loop`.
    strategy : str or Strategy
        A rule with ``propagate_models`` and only ``quad``/``sqnorm``/``const`` terms.
    sigma, eta, b : float
        The rule's parameters (its :class:`~petlab.strategies.RuleContext`); η ≥ 0 here (η = 0: a
        purely relative rule).
    delay_bound : float
        d ≥ 0 in seconds as the rule's declaration sees it (``p = ⌈d/h⌉``; Theorem 3's rules need
        d ≥ h).  The lifted loop itself has no delays.

    Returns
    -------
    TriggerForms

    Raises
    ------
    PetlabValueError
        For held values (``propagate_models`` False), a continuous rule, or ``norm`` / ``internal``
        terms: one line saying what this method does not cover.
    """
    from .bounds import lambda_bar
    from .strategies import RuleContext, get_strategy

    if not isinstance(loop, LiftedLoop):
        raise PetlabTypeError(f"loop must be a petlab.LiftedLoop (from lifted_loop); got {type(loop).__name__}")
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
    N, n, dim = loop.N, loop.n, loop.dim
    ctx = RuleContext(system=loop.system, x0=np.zeros((N, n)), h=loop.h, eta=eta, sigma=sigma, b=b,
                      delay_bound=delay_bound, p=_delay_steps(delay_bound, loop.h), G=loop.G, lambda_bar=lambda_bar(loop.system))
    Q, kappa = quadratic_forms(strat, ctx, loop.vectors, N, n, dim)
    return TriggerForms(strategy=strat.name, Q=Q, kappa=kappa, always=bool(strat.always), sigma=sigma, eta=eta, b=b,
                        rule=strat, delay_bound=delay_bound)


def quadratic_forms(strat, ctx, vectors: dict, N: int, n: int, dim: int) -> tuple:
    """``(Q, κ)`` of a rule's declared terms over ``vectors`` (matrices times a lifted state).

    The one assembly of a rule's trigger as quadratic forms (:func:`trigger_forms` without delays,
    :mod:`petlab.delayed` with): ``Q_i = Σ ±c_i E_vᵢᵀ M E_vᵢ`` (δ_i terms +, threshold terms −) and
    ``κ_i = Σ ∓c_i`` of the ``const`` terms, so that agent i fires iff ``ξᵀQ_iξ > κ_i`` (eq:DecCond,
    eq:CondDelay).

    Parameters
    ----------
    strat : Strategy
        The rule.
    ctx : RuleContext
        Its parameters.
    vectors : dict of str to (Nn, dim) ndarray
        ``e``, ``z``, ``z_breve``, ``e_breve`` at t_μ.
    N, n, dim : int
        Agents, state dimension, dimension of the lifted state.

    Returns
    -------
    Q : (N, dim, dim) ndarray
    kappa : (N,) ndarray
    """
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
