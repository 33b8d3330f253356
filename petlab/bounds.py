"""Constants of Theorems 2 and 3 (Sections IV–V), each from its equation.

This module holds the quantities the triggering rules need (``E``, ``Υ``, ``Υ_h``,
``b_e``, ``λ̄``, ``V_M``, ``z̄_i``), the lower bounds on η (eq:eta, eq:etadel) read as
fixed-point conditions, and the consensus bounds eq:disagreement / eq:Voft evaluated
along a trajectory.

The lower bounds on η
---------------------
Both right-hand sides are proportional to ``V_M = max{V(0), Nη/β}``: with
``z̄_i² ∝ V_M`` every term is ``K_i·V_M``, with ``K_i`` independent of η
(:class:`EtaCondition`).  The condition ``η > K_i V_M(η)`` therefore holds for some η iff
``s = max_i K_i N/β < 1`` (the ratio RHS/η as η → ∞), and then for every
``η > max_i K_i V(0)``; when ``s ≥ 1`` it fails for every η, by at least
``inf_η (RHS(η) − η) = (βV(0)/N)(s − 1)``, attained at ``η = βV(0)/N``.
eq:eta and eq:etadel are per agent (``N_i``, ``b_e``); the maximum over agents is used.

Deviations and readings (collected in the reproduction report)
--------------------------------------------------------------
* ``λ_min(L̂)`` is read as the smallest non-zero eigenvalue ``λ₂(ℒ)λ_min(P)``
  (L̂ is singular; see :attr:`MultiAgentSystem.lambda_min_nonzero_Lhat`).
* E is printed with ``c`` while the inputs use ``c₁ = 2c`` (see :func:`E_matrix`).
* The 2nd and 3rd terms of eq:etadel carry no ``λ̄``, although the constant terms of
  eq:deltadd / eq:deltacur they bound do; computed as printed
  (``include_lambda_bar=True`` in :func:`eta_condition_theorem3` multiplies them by λ̄).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
import scipy.integrate as sint
import scipy.linalg as sla

from ._validate import PetlabValueError, as_matrix, as_scalar
from .consensus import MultiAgentSystem
from .delays import seconds_to_steps
from .system import c2d_zoh

__all__ = [
    "QUAD_EPSREL",
    "NormIntegral",
    "E_matrix",
    "upsilon",
    "b_e",
    "lambda_bar",
    "V_M",
    "zbar_theorem2",
    "zbar_theorem3",
    "Theorem3Constants",
    "theorem3_constants",
    "delay_steps",
    "delay_matrices",
    "lambda_min_Lhat",
    "V0",
    "upsilon_gauss_legendre",
    "UpsilonCondition",
    "upsilon_condition",
    "EtaCondition",
    "eta_condition_theorem2",
    "eta_condition_theorem3",
    "eta_slope_floor",
    "disagreement_bound",
    "V_envelope",
    "ConsensusCheck",
    "consensus_check",
    "consensus_check_result",
    "beta_from_blocks",
    "slope_graph_factor",
    "slope_design_factor",
    "SlopeNorms",
    "slope_norms",
    "eta_slopes",
]

#: Relative tolerance requested from ``scipy.integrate.quad`` for the norm integrals Υ, Υ_h.
QUAD_EPSREL = 1e-10


@dataclass(frozen=True)
class NormIntegral:
    """Value of a norm integral and quad's estimate of its absolute error.

    Attributes
    ----------
    value : float
        The integral (Υ or Υ_h of Theorem 3, under eq:deltacur).
    abserr : float
        ``scipy.integrate.quad``'s estimate of the absolute error of ``value``.
    """

    value: float
    abserr: float


def E_matrix(system: MultiAgentSystem, h: float) -> np.ndarray:
    """``E = ∫_0^h e^{A(h−s)} cBF ds = c Γ(h) F`` (Theorem 2, under eq:zibar).

    ``Γ(h) = ∫_0^h e^{As} ds B`` is the zero-order-hold input matrix from
    python-control's ``c2d``.  Note that E is printed with ``c``, while the inputs
    use ``c₁ = 2c``: the one-step error is ``e_i(t_k + h) = −2E z_i`` rather than the
    ``−E z_i`` of eq:erroriDyn (recorded as a deviation in the report).

    Parameters
    ----------
    system : MultiAgentSystem
        The design (A, B, c, F).
    h : float
        Sampling period, ``h > 0``.

    Returns
    -------
    E : (n, n) ndarray
        ``c Γ(h) F``.
    """
    _, Gamma = c2d_zoh(system.A, system.B, h)
    return system.c * Gamma @ system.F


def upsilon(system: MultiAgentSystem, tau: float) -> NormIntegral:
    """``Υ(τ) = ∫_0^τ ‖e^{A(τ−s)} cBF‖₂ ds`` (Theorem 3: Υ = Υ(d), Υ_h = Υ(d − h)).

    Adaptive Gauss–Kronrod quadrature (``scipy.integrate.quad``) of the spectral norm,
    with the substitution ``σ = τ − s``; returns the value and quad's error estimate.
    The definitions of Υ and Υ_h are printed under eq:deltacur.

    Parameters
    ----------
    system : MultiAgentSystem
        The design (A, B, c, F).
    tau : float
        Upper limit ``τ ≥ 0`` of the integral (``Υ(0) = 0``).

    Returns
    -------
    NormIntegral
        ``Υ(τ)`` and quad's absolute error estimate.
    """
    tau = as_scalar("tau", tau, low=0)
    if tau == 0:
        return NormIntegral(0.0, 0.0)
    cBF = np.ascontiguousarray(system.c * system.B @ system.F, dtype=float)
    A = np.ascontiguousarray(system.A, dtype=float)
    return _upsilon_quad(A.tobytes(), A.shape, cBF.tobytes(), cBF.shape, float(tau))


@lru_cache(maxsize=256)
def _upsilon_quad(A_bytes, A_shape, cBF_bytes, cBF_shape, tau) -> NormIntegral:
    # cached on the exact bytes of A and cBF: the report and the η tables ask for the same Υ often
    A = np.frombuffer(A_bytes).reshape(A_shape)
    cBF = np.frombuffer(cBF_bytes).reshape(cBF_shape)

    def integrand(s):
        with np.errstate(over="ignore", invalid="ignore"):  # an overflow is reported below, naming tau
            M = sla.expm(A * s) @ cBF
        if not np.all(np.isfinite(M)):
            raise _Overflow(s)
        return np.linalg.norm(M, 2)

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error", sint.IntegrationWarning)
            try:
                val, err = sint.quad(integrand, 0.0, tau, epsabs=0.0, epsrel=QUAD_EPSREL, limit=200)
            except sint.IntegrationWarning:
                # a stiff A (fast modes, e.g. eigenvalues ~1e7) decays on a scale far below tau: give quad
                # geometric break points down to tau·1e-14, where it meets the tolerance again
                warnings.simplefilter("ignore", sint.IntegrationWarning)
                val, err = sint.quad(integrand, 0.0, tau, points=tau * np.logspace(-14, -1, 14), epsabs=0.0,
                                     epsrel=QUAD_EPSREL, limit=400)
    except _Overflow as exc:
        raise PetlabValueError(
            f"Upsilon(tau) = integral of ||e^(A s) c B F|| over [0, tau] overflows for tau = {tau:g} s "
            f"(e^(A s) is not finite at s = {exc.args[0]:.4g} s): a delay bound this long is out of floating-point "
            "range for these dynamics"
        ) from None
    return NormIntegral(float(val), float(err))


class _Overflow(ArithmeticError):
    """Raised inside the quadrature when the integrand overflows (caught in :func:`_upsilon_quad`)."""


def b_e(N_i, N: int, b: float):
    """``b_e = sqrt(N_i N (N−1)(b/2 + 1/(2b)))`` (Theorems 2 and 3); vectorised over ``N_i``.

    Defined under eq:zibar (Theorem 2) and eq:deltacur (Theorem 3).

    Parameters
    ----------
    N_i : int or array_like of int
        Number of neighbours of agent i (one value, or one per agent).
    N : int
        Number of agents.
    b : float or array_like
        The free constant ``b > 0`` of the theorems (or a grid of values, broadcast against ``N_i``).

    Returns
    -------
    float or ndarray
        ``b_e``, with the broadcast shape of ``N_i`` and ``b``.
    """
    if np.ndim(b) == 0:
        b = as_scalar("b", b, low=0, low_open=True)
    else:  # a grid of b (eta_slopes): broadcast against N_i
        b = np.asarray(b, dtype=float)
        if not np.all(np.isfinite(b) & (b > 0)):
            raise PetlabValueError("b must be finite and > 0")
    return np.sqrt(np.asarray(N_i, dtype=float) * N * (N - 1) * (b / 2 + 1 / (2 * b)))


def lambda_bar(system: MultiAgentSystem) -> float:
    """``λ̄ = λ_max(𝒜² ⊗ PBBᵀP) = λ_max(𝒜²) λ_max(PBBᵀP)`` (Theorem 3).

    Both factors are positive semidefinite, so the Kronecker product's largest eigenvalue
    is the product of the largest ones; ``λ_max(𝒜²)`` is the squared spectral radius of 𝒜.
    Above 1000 agents the spectral radius comes from ``eigsh`` on the sparse adjacency: by
    Perron–Frobenius the spectral radius of a non-negative symmetric matrix is its largest
    eigenvalue, so ``which="LA"`` is exact (also for bipartite graphs, where ±ρ share the
    largest magnitude).  λ̄ is defined under eq:deltacur and enters eq:deltadd and eq:deltacur.

    Parameters
    ----------
    system : MultiAgentSystem
        The design (graph adjacency 𝒜, P, B).

    Returns
    -------
    float
        λ̄.
    """
    return _spectral_radius(system.graph) ** 2 * float(np.linalg.eigvalsh(system.PBBP)[-1])


_RHO_CACHE: dict = {}


def _spectral_radius(graph) -> float:
    """ρ(𝒜), dense up to 1000 agents, ``eigsh`` above; cached by the adjacency's contents."""
    import hashlib

    A = graph.adjacency_sparse
    key = hashlib.sha256(b"".join(np.ascontiguousarray(v).tobytes() for v in (A.indptr, A.indices, A.data))).hexdigest()
    if key not in _RHO_CACHE:
        if graph.N <= 1000:
            rho = float(np.max(np.abs(np.linalg.eigvalsh(graph.adjacency))))
        else:
            from scipy.sparse.linalg import eigsh

            v0 = np.ones(graph.N)  # the Perron vector is positive: a deterministic, good start
            rho = float(eigsh(A.astype(float), k=1, which="LA", v0=v0, return_eigenvectors=False)[0])
        _RHO_CACHE[key] = rho
    return _RHO_CACHE[key]


def V_M(system: MultiAgentSystem, x0, eta: float) -> float:
    """``V_M = max{V(0), Nη/β}`` (Theorem 2, used by both theorems).

    ``V(0)`` is eq:LyapV at ``x0``; ``V_M`` bounds ``V(t)`` by eq:Voft.

    Parameters
    ----------
    system : MultiAgentSystem
        The design (N, β, L̂).
    x0 : (N, n) array_like
        Initial states.
    eta : float
        Threshold constant ``η > 0``.

    Returns
    -------
    float
        ``V_M``.
    """
    x0 = as_matrix("x0", x0, shape=(system.N, system.n))
    eta = as_scalar("eta", eta, low=0, low_open=True)
    return float(max(system.V(x0), system.N * eta / system.beta))


def zbar_theorem2(system: MultiAgentSystem, VM: float) -> float:
    """``z̄_i = λ_max(ℒ) sqrt(V_M / λ_min(L̂))`` (eq:zibar); λ_min(L̂) read as the smallest non-zero eigenvalue.

    Parameters
    ----------
    system : MultiAgentSystem
        The design (graph Laplacian ℒ, L̂).
    VM : float
        ``V_M`` (see :func:`V_M`).

    Returns
    -------
    float
        z̄_i, the same for every agent.
    """
    return float(system.graph.lambda_max * np.sqrt(VM / system.lambda_min_nonzero_Lhat))


def zbar_theorem3(system: MultiAgentSystem, VM: float, Ups: float, b: float) -> np.ndarray:
    """``z̄_i = λ_max(ℒ)/(1 − b_e Υ) sqrt(V_M / λ_min(L̂))`` (Theorem 3), one per agent.

    Defined under eq:deltacur (the bound eq:zdelb3 of the proof).

    Parameters
    ----------
    system : MultiAgentSystem
        The design (graph Laplacian ℒ, L̂).
    VM : float
        ``V_M`` (see :func:`V_M`).
    Ups : float
        ``Υ`` (see :func:`upsilon`).
    b : float
        The free constant ``b > 0``.

    Returns
    -------
    (N,) ndarray
        z̄_i per agent.

    Raises
    ------
    PetlabValueError
        When ``Υ ≥ 1/b_e`` for some agent (Theorem 3's condition fails, z̄_i is undefined).
    """
    be = b_e(system.graph.neighbor_counts, system.N, b)
    if np.any(be * Ups >= 1):
        i = int(np.argmax(be * Ups))
        raise PetlabValueError(
            f"Theorem 3 needs Upsilon < 1/b_e; agent {i + 1} has b_e Upsilon = {be[i] * Ups:.4g} >= 1 "
            f"(Upsilon = {Ups:.4g}, b = {b:g}); a smaller delay bound d or another b is needed"
        )
    return system.graph.lambda_max / (1 - be * Ups) * np.sqrt(VM / system.lambda_min_nonzero_Lhat)


@dataclass(frozen=True)
class Theorem3Constants:
    """Everything eq:deltadd and eq:deltacur need, evaluated once for a run.

    Built by :func:`theorem3_constants`.

    Attributes
    ----------
    h : float
        Sampling period.
    d : float
        Delay bound as used, ``p h``.
    p : int
        ``⌈d/h⌉``.
    b, eta : float
        The constants b and η.
    G : (n, n) ndarray
        ``e^{Ah}``.
    E : (n, n) ndarray
        ``cΓ(h)F`` (:func:`E_matrix`).
    Gp : (n, n) ndarray
        ``G^p``.
    GmIGp1 : (n, n) ndarray
        ``(G − I)G^{p−1}``.
    Upsilon, Upsilon_h : NormIntegral
        ``Υ = Υ(p h)`` and ``Υ_h = Υ((p − 1)h)`` (:func:`upsilon`).
    lambda_bar : float
        λ̄ (:func:`lambda_bar`).
    b_e : (N,) ndarray
        ``b_e`` per agent (:func:`b_e`).
    V0, V_M : float
        ``V(0)`` (eq:LyapV) and ``V_M = max{V(0), Nη/β}``.
    zbar : (N,) ndarray
        z̄_i per agent (Theorem 3's definition; NaN when ``Υ ≥ 1/b_e`` and ``strict=False``).
    norm_E, norm_GmI : float
        ``‖E‖`` and ``‖G − I‖`` (spectral norms, computed from the fields).
    """

    h: float
    d: float
    p: int
    b: float
    eta: float
    G: np.ndarray
    E: np.ndarray
    Gp: np.ndarray  # G^p
    GmIGp1: np.ndarray  # (G − I) G^{p−1}
    Upsilon: NormIntegral
    Upsilon_h: NormIntegral
    lambda_bar: float
    b_e: np.ndarray  # per agent
    V0: float
    V_M: float
    zbar: np.ndarray  # per agent (Theorem 3's definition)
    norm_E: float = field(init=False)
    norm_GmI: float = field(init=False)

    def __post_init__(self):
        object.__setattr__(self, "norm_E", float(np.linalg.norm(self.E, 2)))
        object.__setattr__(self, "norm_GmI", float(np.linalg.norm(self.G - np.eye(len(self.G)), 2)))

    @property
    def K(self) -> float:
        """``‖G − I‖Υ_h + ‖E‖``, the factor of z̄_i in eq:deltacur."""
        return self.norm_GmI * self.Upsilon_h.value + self.norm_E

    def constant_terms(self, c1: float) -> np.ndarray:
        """The state-independent part of δ_i in eq:deltadel, per agent.

        ``c₁(1+1/b)λ̄(Υz̄_i)² + c₁(1+b)(1+1/b)λ̄(Kz̄_i)²``: the last terms of eq:deltadd and
        eq:deltacur.

        Parameters
        ----------
        c1 : float
            The coupling ``c₁ = 2c``.

        Returns
        -------
        (N,) ndarray
            One value per agent.
        """
        b, lb = self.b, self.lambda_bar
        return c1 * (1 + 1 / b) * lb * (self.Upsilon.value * self.zbar) ** 2 + c1 * (1 + b) * (
            1 + 1 / b
        ) * lb * (self.K * self.zbar) ** 2


def theorem3_constants(
    system: MultiAgentSystem, x0, h: float, d: float, b: float, eta: float, *, strict: bool = True
) -> Theorem3Constants:
    """Evaluate the constants of Theorem 3 for sampling period ``h`` and delay bound ``d``.

    With ``strict=False`` a failed condition ``Υ < 1/b_e`` leaves ``zbar`` as NaN instead
    of raising (the state-dependent rule does not use z̄_i).

    ``p = ⌈d/h⌉`` (a delay bound that is not a multiple of h acts at the next sample, Section V).
    The constants are those printed under eq:deltacur, used by eq:deltadd and eq:deltacur.

    Parameters
    ----------
    system : MultiAgentSystem
        The design.
    x0 : (N, n) array_like
        Initial states (for ``V(0)`` and ``V_M``).
    h : float
        Sampling period, ``h > 0``.
    d : float
        Delay bound, ``d > 0`` (used as ``p h`` with ``p = ⌈d/h⌉ ≥ 1``).
    b : float
        The free constant ``b > 0``.
    eta : float
        Threshold constant ``η > 0``.
    strict : bool
        Raise when ``Υ ≥ 1/b_e`` (default); ``False`` leaves ``zbar`` as NaN.

    Returns
    -------
    Theorem3Constants

    Raises
    ------
    PetlabValueError
        When ``p = ⌈d/h⌉ < 1`` (no delay bound), or with ``strict=True`` when ``Υ ≥ 1/b_e`` for some agent.
    """
    h = as_scalar("sampling_period", h, low=0, low_open=True)
    d = as_scalar("delay_bound", d, low=0)
    b = as_scalar("b", b, low=0, low_open=True)
    eta = as_scalar("eta", eta, low=0, low_open=True)
    p = int(seconds_to_steps(d, h))
    if p < 1:
        raise PetlabValueError(
            f"Theorem 3 needs delay_bound >= sampling_period (p = d/h >= 1); got d = {d:g}, h = {h:g} "
            "(use the theorem2 strategy for negligible delays)"
        )
    dq = p * h
    G, _ = c2d_zoh(system.A, system.B, h)
    Gp, GmIGp1 = delay_matrices(G, p, d)
    try:
        Ups = upsilon(system, dq)
        Ups_h = upsilon(system, dq - h)
    except PetlabValueError as exc:
        raise PetlabValueError(f"delay_bound = {d:g} s is too long for Theorem 3's constants: {exc}") from None
    V0 = float(system.V(as_matrix("x0", x0, shape=(system.N, system.n))))
    VM = V_M(system, x0, eta)
    try:
        zbar = zbar_theorem3(system, VM, Ups.value, b)
    except PetlabValueError:
        if strict:
            raise
        zbar = np.full(system.N, np.nan)
    return Theorem3Constants(
        h=h, d=dq, p=p, b=b, eta=eta, G=G, E=E_matrix(system, h), Gp=Gp, GmIGp1=GmIGp1,
        Upsilon=Ups, Upsilon_h=Ups_h, lambda_bar=lambda_bar(system),
        b_e=b_e(system.graph.neighbor_counts, system.N, b), V0=V0, V_M=VM, zbar=zbar,
    )


def delay_steps(d: float, h: float) -> int:
    """``p = ⌈d/h⌉`` (Section V), checked for finiteness and size first (:func:`petlab.preflight.check_count`)."""
    from .preflight import MAX_DELAY_STEPS, check_count

    return check_count("delay_bound / sampling_period", d / h, max_value=MAX_DELAY_STEPS,
                       hint="lower delay_bound or raise sampling_period")


def delay_matrices(G, p: int, delay_bound: float) -> tuple[np.ndarray, np.ndarray]:
    """``G^p`` and ``(G − I)G^{p−1}``, the matrices of eq:deltadd and eq:deltacur (Theorem 3, p >= 1).

    Raises
    ------
    PetlabValueError
        Naming ``delay_bound`` when they overflow (``G^p = e^{Aph}`` for an unstable A and a long delay).
    """
    G = np.asarray(G, dtype=float)
    with np.errstate(over="ignore", invalid="ignore"):  # an overflow is reported just below, naming d
        Gp = np.linalg.matrix_power(G, p)
        GmIGp1 = (G - np.eye(len(G))) @ np.linalg.matrix_power(G, p - 1)
    if not (np.all(np.isfinite(Gp)) and np.all(np.isfinite(GmIGp1))):
        raise PetlabValueError(
            f"delay_bound = {delay_bound:g} s (p = {p} sampling periods) is too long for these dynamics: "
            "G^p = e^(A p h) overflows, so the constants of Theorem 3 are not finite; lower delay_bound"
        )
    return Gp, GmIGp1


# -- the remaining constants of Theorems 2 and 3 ------------------------------------------------
def lambda_min_Lhat(system: MultiAgentSystem) -> float:
    """``λ_min(L̂)`` of eq:zibar, eq:Lapnx and eq:etadel, read as the smallest **non-zero** eigenvalue.

    ``L̂ = ℒ ⊗ P`` is singular (``n`` zero eigenvalues on the consensus subspace), so the
    printed ``λ_min(L̂) = 0`` would make z̄_i infinite.  The bound it serves,
    ``‖ℒ_n x‖ ≤ λ_max(ℒ) sqrt(V/λ_min(L̂))`` (eq:Lapnx), holds with the smallest non-zero
    eigenvalue ``λ₂(ℒ)λ_min(P)`` because ``ℒ_n x`` only sees the disagreement part of x.
    """
    return float(system.lambda_min_nonzero_Lhat)


def V0(system: MultiAgentSystem, x0) -> float:
    """``V(0) = x(0)ᵀL̂x(0)`` (eq:LyapV with Q = P; Theorem 2's ``V_M`` and eq:Voft).

    Parameters
    ----------
    system : MultiAgentSystem
        The design (L̂ = ℒ ⊗ P).
    x0 : (N, n) array_like
        Initial states.

    Returns
    -------
    float
        ``V(0)``.
    """
    return float(system.V(as_matrix("x0", x0, shape=(system.N, system.n))))


def upsilon_gauss_legendre(system: MultiAgentSystem, tau: float, panels: int = 8, order: int = 16) -> float:
    """``Υ(τ) = ∫_0^τ ‖e^{As} cBF‖₂ ds`` by composite Gauss–Legendre quadrature (Theorem 3).

    An independent second method for :func:`upsilon` (which uses adaptive Gauss–Kronrod):
    ``panels`` equal sub-intervals, ``order`` nodes each.  The integrand is analytic in s,
    so the error falls geometrically with ``order``; the defaults give about 1e-15
    relative error on the paper's example.
    """
    tau = as_scalar("tau", tau, low=0)
    if tau == 0:
        return 0.0
    nodes, weights = np.polynomial.legendre.leggauss(order)
    edges = np.linspace(0.0, tau, panels + 1)
    cBF = system.c * system.B @ system.F
    total = 0.0
    for a, bnd in zip(edges[:-1], edges[1:]):
        half, mid = (bnd - a) / 2, (bnd + a) / 2
        vals = [np.linalg.norm(sla.expm(system.A * (mid + half * u)) @ cBF, 2) for u in nodes]
        total += half * float(np.dot(weights, vals))
    return total


@dataclass(frozen=True)
class UpsilonCondition:
    """Theorem 3's standing condition ``Υ < 1/b_e`` per agent.

    Attributes
    ----------
    Upsilon : NormIntegral
        ``Υ = Υ(p h)`` with ``p = ⌈d/h⌉``.
    inv_b_e : (N,) ndarray
        ``1/b_e`` per agent.
    """

    Upsilon: NormIntegral
    inv_b_e: np.ndarray

    @property
    def holds(self) -> bool:
        """Whether ``Υ < 1/b_e`` for every agent."""
        return bool(np.all(self.Upsilon.value < self.inv_b_e))

    @property
    def margin(self) -> float:
        """``min_i 1/b_e,i − Υ`` (positive when the condition holds)."""
        return float(np.min(self.inv_b_e) - self.Upsilon.value)


def upsilon_condition(system: MultiAgentSystem, h: float, d: float, b: float) -> UpsilonCondition:
    """Check ``Υ = ∫_0^d ‖e^{A(d−s)}cBF‖ds < 1/b_e`` (Theorem 3), d quantised to ``⌈d/h⌉h``.

    The condition is printed under eq:deltacur.

    Parameters
    ----------
    system : MultiAgentSystem
        The design.
    h : float
        Sampling period, ``h > 0``.
    d : float
        Delay bound, ``d ≥ 0``.
    b : float
        The free constant ``b > 0``.

    Returns
    -------
    UpsilonCondition
    """
    h = as_scalar("sampling_period", h, low=0, low_open=True)
    d = as_scalar("delay_bound", d, low=0)
    p = int(seconds_to_steps(d, h))
    be = b_e(system.graph.neighbor_counts, system.N, b)
    return UpsilonCondition(upsilon(system, p * h), 1.0 / be)


# -- the lower bounds on η as fixed-point conditions --------------------------------------------
@dataclass(frozen=True)
class EtaCondition:
    """``η > RHS_i(η) = K_i V_M(η)`` for every agent, ``V_M = max{V(0), Nη/β}`` (eq:eta, eq:etadel).

    Attributes
    ----------
    equation : str
        ``"eq:eta"`` (Theorem 2) or ``"eq:etadel"`` (Theorem 3).
    h, d, b : float
        Sampling period, delay bound (0 for Theorem 2) and b.
    coefficients : (N,) ndarray
        ``K_i`` with ``RHS_i(η) = K_i V_M(η)``.
    terms : dict of name -> (N,) ndarray
        The printed terms of the right-hand side, each divided by ``V_M`` (they sum to K_i).
    V0, beta : float
        ``V(0)`` and β.
    N : int
        Number of agents.
    upsilon_ok : bool
        Theorem 3's ``Υ < 1/b_e`` (always True for Theorem 2).  When False the right-hand
        side is undefined, ``coefficients`` are ``inf`` and no η satisfies the condition.
    """

    equation: str
    h: float
    d: float
    b: float
    coefficients: np.ndarray
    terms: dict
    V0: float
    beta: float
    N: int
    upsilon_ok: bool = True

    @property
    def K(self) -> float:
        """``max_i K_i`` (the binding agent's coefficient)."""
        return float(np.max(self.coefficients))

    @property
    def binding_agent(self) -> int:
        """1-based agent with the largest right-hand side."""
        return int(np.argmax(self.coefficients)) + 1

    @property
    def slope(self) -> float:
        """``lim_{η→∞} RHS(η)/η = max_i K_i N/β``; the condition is satisfiable iff it is < 1."""
        return self.K * self.N / self.beta

    @property
    def feasible(self) -> bool:
        """Whether some η satisfies ``η > RHS_i(η)`` for every agent."""
        return bool(self.upsilon_ok and self.slope < 1)

    @property
    def eta_min(self) -> float:
        """Infimum of the admissible η, ``max_i K_i V(0)`` (not attained: the inequality is strict); NaN if none."""
        return self.K * self.V0 if self.feasible else float("nan")

    @property
    def eta_star(self) -> float:
        """``βV(0)/N``: where ``V_M`` switches from ``V(0)`` to ``Nη/β`` and ``RHS(η) − η`` is smallest when s ≥ 1."""
        return self.beta * self.V0 / self.N

    @property
    def gap(self) -> float:
        """``inf_η (max_i RHS_i(η) − η)``: by how much the condition fails at best (−inf when feasible).

        ``= (βV(0)/N)(s − 1)`` when ``s ≥ 1``, attained at ``η = βV(0)/N``.
        """
        if not self.upsilon_ok:
            return float("inf")
        return float("-inf") if self.slope < 1 else self.eta_star * (self.slope - 1)

    def V_M(self, eta) -> np.ndarray:
        """``V_M = max{V(0), Nη/β}`` (Theorem 2).

        Parameters
        ----------
        eta : float or array_like
            Threshold constant(s) η.

        Returns
        -------
        ndarray
            ``V_M``, with the shape of ``eta``.
        """
        return np.maximum(self.V0, self.N * np.asarray(eta, dtype=float) / self.beta)

    def rhs(self, eta) -> np.ndarray:
        """``RHS_i(η)`` per agent (last axis) for scalar or array ``eta``.

        Parameters
        ----------
        eta : float or array_like
            Threshold constant(s) η.

        Returns
        -------
        ndarray
            Shape ``eta.shape + (N,)``.
        """
        return np.asarray(self.V_M(eta))[..., None] * self.coefficients

    def margin(self, eta) -> np.ndarray:
        """``max_i RHS_i(η) − η`` (negative where the condition holds).

        Parameters
        ----------
        eta : float or array_like
            Threshold constant(s) η.

        Returns
        -------
        ndarray
            With the shape of ``eta``.
        """
        return self.rhs(eta).max(axis=-1) - np.asarray(eta, dtype=float)

    def holds(self, eta) -> bool:
        """Whether ``η > RHS_i(η)`` for every agent.

        Parameters
        ----------
        eta : float or array_like
            Threshold constant(s) η (all must satisfy the condition).

        Returns
        -------
        bool
        """
        return bool(self.upsilon_ok and np.all(self.margin(eta) < 0))


def _L2_over_lmin(system: MultiAgentSystem) -> float:
    return system.graph.lambda_max**2 / lambda_min_Lhat(system)


def _eta_terms(c1, Ni, N, b, be, nE, scale):
    """The two terms of eq:eta's coefficient (Theorem 2), elementwise over arrays.

    ``2c₁N_i(b(N−1) + N/b)‖E‖² · scale`` and ``c₁(1+2bN_i)(2 + b_e‖E‖)² · scale`` with
    ``scale = ‖PBBᵀP‖ λ_max(ℒ)²/λ_min(L̂)``; used by :func:`eta_condition_theorem2` (one system)
    and :func:`eta_slopes` (grids).
    """
    return (2 * c1 * Ni * (b * (N - 1) + N / b) * nE**2 * scale,
            c1 * (1 + 2 * b * Ni) * (2 + be * nE) ** 2 * scale)


def _etadel_terms(c1, b, be, q, L2, U, Uh, nGp, nGmIGp1, nGmI, nE, lb):
    """The three terms of eq:etadel's coefficient (Theorem 3), elementwise over arrays.

    With ``z̄_i²/V_M = L2/(1−b_eΥ)²`` (``L2 = λ_max(ℒ)²/λ_min(L̂)``): ``c₁(1+b)² q L2 (1/(1−b_eΥ) +
    1/(1−b_eΥ_h))²``, ``lb c₁(1+1/b)(‖G^p‖+1)²Υ² z̄_i²/V_M`` and ``lb c₁(1+b)(1+1/b)(‖(G−I)G^{p−1}‖Υ
    + ‖G−I‖Υ_h + ‖E‖)² z̄_i²/V_M``; ``inf`` where ``b_eΥ ≥ 1`` or ``b_eΥ_h ≥ 1``.  ``lb`` is 1 as
    printed or λ̄.  Used by :func:`eta_condition_theorem3` and :func:`eta_slopes`.
    """
    ok = (be * U < 1) & (be * Uh < 1)
    with np.errstate(divide="ignore", invalid="ignore"):
        zbar2 = np.where(be * U < 1, L2 / (1 - be * U) ** 2, np.inf)
        first = np.where(ok, c1 * (1 + b) ** 2 * q * L2 * (1 / (1 - be * U) + 1 / (1 - be * Uh)) ** 2, np.inf)
        second = lb * c1 * (1 + 1 / b) * (nGp + 1) ** 2 * U**2 * zbar2
        third = lb * c1 * (1 + b) * (1 + 1 / b) * (nGmIGp1 * U + nGmI * Uh + nE) ** 2 * zbar2
    return first, second, third


def eta_condition_theorem2(system: MultiAgentSystem, x0, h: float, b: float) -> EtaCondition:
    """The lower bound on η of Theorem 2 (eq:eta) as a fixed-point condition.

    ``η > (2c₁N_i(b(N−1) + N/b)‖E‖² + c₁(1+2bN_i)(2 + b_e‖E‖)²) ‖PBBᵀP‖ z̄_i²`` with
    ``z̄_i² = λ_max(ℒ)² V_M/λ_min(L̂)`` (eq:zibar), per agent.

    ``h = 0`` gives the limit ``h → 0`` (``E = 0``), which the Remark after Theorem 2
    says makes η arbitrarily small.  The z̆ term ``c₁(1+2bN_i)(2 + b_e‖E‖)²`` tends to
    ``4c₁(1+2bN_i)``, not 0: it comes from eq:Lapy, which bounds ``‖ℒ_n x̆‖`` by
    ``2λ_max(ℒ)sqrt(V_M/λ_min(L̂))`` whatever h is.

    Parameters
    ----------
    system : MultiAgentSystem
        The design.
    x0 : (N, n) array_like
        Initial states (for ``V(0)``).
    h : float
        Sampling period, ``h ≥ 0``.
    b : float
        The free constant ``b > 0``.

    Returns
    -------
    EtaCondition
        With ``equation = "eq:eta"`` and ``d = 0``.
    """
    h = as_scalar("sampling_period", h, low=0)
    b = as_scalar("b", b, low=0, low_open=True)
    N = system.N
    Ni = system.graph.neighbor_counts.astype(float)
    nE = float(np.linalg.norm(E_matrix(system, h), 2)) if h > 0 else 0.0
    be = b_e(Ni, N, b)
    scale = float(np.linalg.norm(system.PBBP, 2)) * _L2_over_lmin(system)
    e_term, zc_term = _eta_terms(system.c1, Ni, N, b, be, nE, scale)
    terms = {"e (||E||^2)": e_term, "z-breve ((2 + b_e||E||)^2)": zc_term}
    return EtaCondition(
        equation="eq:eta", h=h, d=0.0, b=b, coefficients=sum(terms.values()), terms=terms,
        V0=V0(system, x0), beta=system.beta, N=N,
    )


def eta_condition_theorem3(
    system: MultiAgentSystem, x0, h: float, d: float, b: float, *, include_lambda_bar: bool = False
) -> EtaCondition:
    """The lower bound on η of Theorem 3 (eq:etadel) as a fixed-point condition.

    ``η > c₁(1+b)²‖PBBᵀP‖ λ_max²(ℒ)/λ_min(L̂) V_M (1/(1−b_eΥ) + 1/(1−b_eΥ_h))²
    + c₁(1+1/b)(‖G^p‖+1)²Υ² z̄_i² + c₁(1+b)(1+1/b)(‖(G−I)G^{p−1}‖Υ + ‖G−I‖Υ_h + ‖E‖)² z̄_i²``
    with Theorem 3's ``z̄_i² = λ_max(ℒ)²V_M/((1−b_eΥ)²λ_min(L̂))``, per agent;
    ``p = ⌈d/h⌉`` and d is used as ``p h`` (as in :func:`theorem3_constants`).

    Parameters
    ----------
    system : MultiAgentSystem
        The design.
    x0 : (N, n) array_like
        Initial states (for ``V(0)``).
    h : float
        Sampling period, ``h > 0``.
    d : float
        Delay bound, ``d > 0`` (used as ``p h`` with ``p = ⌈d/h⌉ ≥ 1``).
    b : float
        The free constant ``b > 0``.
    include_lambda_bar : bool
        Multiply the 2nd and 3rd terms by λ̄ (the constant terms of eq:deltadd and
        eq:deltacur carry it; the printed eq:etadel does not).  Default: as printed.

    Returns
    -------
    EtaCondition
        With ``equation = "eq:etadel"``; ``upsilon_ok`` is False (and the coefficients
        ``inf``) when ``Υ ≥ 1/b_e`` or ``Υ_h ≥ 1/b_e``.

    Raises
    ------
    PetlabValueError
        When ``p = ⌈d/h⌉ < 1`` (no delay bound).
    """
    h = as_scalar("sampling_period", h, low=0, low_open=True)
    d = as_scalar("delay_bound", d, low=0)
    b = as_scalar("b", b, low=0, low_open=True)
    p = int(seconds_to_steps(d, h))
    if p < 1:
        raise PetlabValueError(
            f"eq:etadel needs delay_bound >= sampling_period (p = d/h >= 1); got d = {d:g}, h = {h:g}"
        )
    N, n = system.N, system.n
    Ni = system.graph.neighbor_counts.astype(float)
    be = b_e(Ni, N, b)
    G, _ = c2d_zoh(system.A, system.B, h)
    Ups = upsilon(system, p * h).value
    Ups_h = upsilon(system, (p - 1) * h).value
    nE = float(np.linalg.norm(E_matrix(system, h), 2))
    Gp, GmIGp1 = delay_matrices(G, p, d)
    nGp = float(np.linalg.norm(Gp, 2))
    nGmI = float(np.linalg.norm(G - np.eye(n), 2))
    nGmIGp1 = float(np.linalg.norm(GmIGp1, 2))
    L2 = _L2_over_lmin(system)
    ok = bool(np.all(be * Ups < 1) and np.all(be * Ups_h < 1))
    lb = lambda_bar(system) if include_lambda_bar else 1.0
    first, second, third = _etadel_terms(system.c1, b, be, float(np.linalg.norm(system.PBBP, 2)), L2, Ups, Ups_h,
                                         nGp, nGmIGp1, nGmI, nE, lb)
    terms = {
        "z-breve ((1/(1-b_e U) + 1/(1-b_e U_h))^2)": first if ok else np.full_like(first, np.inf),
        "delta_d ((||G^p||+1)^2 U^2)": second,
        "delta-breve ((||(G-I)G^(p-1)||U + ||G-I||U_h + ||E||)^2)": third,
    }
    return EtaCondition(
        equation="eq:etadel", h=h, d=p * h, b=b, coefficients=sum(terms.values()), terms=terms,
        V0=V0(system, x0), beta=system.beta, N=N, upsilon_ok=ok,
    )


def eta_slope_floor(system: MultiAgentSystem) -> float:
    """A lower bound on the slope ``max_i K_i N/β`` of eq:eta **and** eq:etadel, valid for every h, d, b.

    Both right-hand sides contain the z̆ term with ``K_i ≥ 4c₁‖PBBᵀP‖λ_max(ℒ)²/λ_min(L̂)``
    (eq:eta: ``(1+2bN_i)(2+b_e‖E‖)² ≥ 4``; eq:etadel: ``(1+b)²(1/(1−b_eΥ)+1/(1−b_eΥ_h))² ≥ 4``),
    the value approached as ``h, d, b → 0``.  If this floor is ≥ 1, no choice of h, d, b
    and η satisfies either condition for this system.
    """
    return 4 * system.c1 * float(np.linalg.norm(system.PBBP, 2)) * _L2_over_lmin(system) * system.N / system.beta


# -- the consensus bounds along a trajectory ---------------------------------------------------
def disagreement_bound(system: MultiAgentSystem, eta: float) -> float:
    """``lim_{t→∞} ‖x_i(t) − x_j(t)‖² ≤ Nη/(βλ_min(P))`` (eq:disagreement), the squared distance.

    Parameters
    ----------
    system : MultiAgentSystem
        The design (N, β, P).
    eta : float
        Threshold constant ``η > 0``.

    Returns
    -------
    float
        ``Nη/(βλ_min(P))``, a bound on the squared distance.
    """
    eta = as_scalar("eta", eta, low=0, low_open=True)
    return float(system.N * eta / (system.beta * np.linalg.eigvalsh(system.P)[0]))


def V_envelope(system: MultiAgentSystem, V_initial: float, eta: float, t) -> np.ndarray:
    """``V(t) ≤ (V(0) − Nη/β)e^{−βt} + Nη/β`` (eq:Voft).

    Parameters
    ----------
    system : MultiAgentSystem
        The design (N, β).
    V_initial : float
        ``V(0)`` (eq:LyapV).
    eta : float
        Threshold constant ``η > 0``.
    t : float or array_like
        Times ``t ≥ 0``.

    Returns
    -------
    ndarray
        The right-hand side of eq:Voft, with the shape of ``t``.
    """
    eta = as_scalar("eta", eta, low=0, low_open=True)
    t = np.asarray(t, dtype=float)
    Vinf = system.N * eta / system.beta
    return (float(V_initial) - Vinf) * np.exp(-system.beta * t) + Vinf


@dataclass(frozen=True)
class ConsensusCheck:
    """eq:Voft and eq:disagreement evaluated on a trajectory (intersample instants included when given).

    Attributes
    ----------
    t, V, envelope : (T,) ndarray
        Times, ``V(t)`` and the right-hand side of eq:Voft.
    sq_disagreement : (T,) ndarray
        ``max_{i,j} ‖x_i − x_j‖²`` over **all** pairs.
    sq_disagreement_adjacent : (T,) ndarray
        The same over neighbouring pairs only (what the proof's
        ``λ_min(P)‖x_i − x_j‖² ≤ (x_i − x_j)ᵀP(x_i − x_j) ≤ V`` covers).
    pair_bound : (T,) ndarray
        ``envelope/λ_min(P)``: the proof's bound on ``‖x_i − x_j‖²`` at time t.
    limit_bound : float
        ``Nη/(βλ_min(P))`` (eq:disagreement).
    """

    t: np.ndarray
    V: np.ndarray
    envelope: np.ndarray
    sq_disagreement: np.ndarray
    sq_disagreement_adjacent: np.ndarray
    pair_bound: np.ndarray
    limit_bound: float

    @property
    def max_V_ratio(self) -> float:
        """``max_t V(t)/envelope(t)`` (≤ 1 when eq:Voft holds)."""
        return float(np.max(self.V / self.envelope))

    @property
    def V_under_envelope(self) -> bool:
        """Whether ``V(t) ≤ envelope(t)`` at every t (eq:Voft, up to a relative 1e-9)."""
        return bool(np.all(self.V <= self.envelope * (1 + 1e-9) + 1e-12))

    @property
    def max_pair_ratio(self) -> float:
        """``max_t max_{i,j}‖x_i − x_j‖² / pair_bound(t)`` over all pairs."""
        return float(np.max(self.sq_disagreement / self.pair_bound))

    @property
    def max_adjacent_ratio(self) -> float:
        """``max_t max_{(i,j) ∈ edges}‖x_i − x_j‖² / pair_bound(t)`` over neighbouring pairs."""
        return float(np.max(self.sq_disagreement_adjacent / self.pair_bound))

    @property
    def max_limit_ratio(self) -> float:
        """``max_t max_{i,j}‖x_i − x_j‖² / (Nη/(βλ_min(P)))`` ("for any t ≥ 0")."""
        return float(np.max(self.sq_disagreement) / self.limit_bound)

    @property
    def all_pairs_under_bound(self) -> bool:
        """Whether ``max_{i,j}‖x_i − x_j‖² ≤ pair_bound(t)`` at every t (up to a relative 1e-9)."""
        return bool(np.all(self.sq_disagreement <= self.pair_bound * (1 + 1e-9)))

    @property
    def all_pairs_under_limit(self) -> bool:
        """Whether ``max_{i,j}‖x_i − x_j‖² ≤ Nη/(βλ_min(P))`` (eq:disagreement) at every t (up to 1e-9)."""
        return bool(np.all(self.sq_disagreement <= self.limit_bound * (1 + 1e-9)))


def consensus_check(system: MultiAgentSystem, t, x, eta: float) -> ConsensusCheck:
    """Evaluate eq:Voft and eq:disagreement on states ``x`` (shape (T, N, n)) at times ``t``.

    ``V(0)`` is taken from ``x[0]`` (``t[0]`` must be 0).

    Parameters
    ----------
    system : MultiAgentSystem
        The design.
    t : (T,) array_like
        Times, starting at 0.
    x : (T, N, n) array_like
        States at ``t``.
    eta : float
        Threshold constant ``η > 0``.

    Returns
    -------
    ConsensusCheck
    """
    from .consensus import disagreement

    t = as_matrix("t", t, ndim=1)
    x = as_matrix("x", x, shape=(len(t), system.N, system.n))
    if t[0] != 0:
        raise PetlabValueError(f"t must start at 0 (V(0) is taken from x[0]); got t[0] = {t[0]:g}")
    V = np.asarray(system.V(x), dtype=float)
    env = V_envelope(system, V[0], eta, t)
    e = system.graph.edges
    diffs = x[:, e[:, 0], :] - x[:, e[:, 1], :]
    adj = np.max(np.sum(diffs**2, axis=-1), axis=-1)
    lmin = float(np.linalg.eigvalsh(system.P)[0])
    return ConsensusCheck(
        t=t, V=V, envelope=env, sq_disagreement=disagreement(x) ** 2, sq_disagreement_adjacent=adj,
        pair_bound=env / lmin, limit_bound=disagreement_bound(system, eta),
    )


def consensus_check_result(result, substeps: int = 10) -> ConsensusCheck:
    """:func:`consensus_check` on a simulation result, with exact intersample states.

    Evaluates eq:Voft and eq:disagreement on ``result.dense(substeps)``.

    Parameters
    ----------
    result : SimulationResult
        A run recorded with ``record="full"``.
    substeps : int
        Exact intersample states per sampling period.

    Returns
    -------
    ConsensusCheck
    """
    t, x = result.dense(substeps)
    return consensus_check(result.system, t, x, result.params["eta"])


# -- the slope of eq:eta / eq:etadel from n x n quantities (the certificate atlas, petlab.products.atlas) ---------
# These evaluate the same right-hand sides as eta_condition_theorem2/3 (tests/test_atlas.py checks the
# agreement on the paper's example) but from a handful of norms, vectorised over grids of h, p and b,
# and without forming any nN x nN matrix: the atlas evaluates them for thousands of (system, graph) pairs.
def beta_from_blocks(A, B, P, c: float, lambda2: float, lambda_max: float) -> float:
    """``β = λ_min≠0(−L̄)/λ_max(L̂)`` (Theorem 2) from one ``n × n`` eigenvalue problem.

    With ``F = −BᵀP`` (eq:F), ``L̄ = ℒ ⊗ (PA + AᵀP) − 2cℒ² ⊗ PBBᵀP`` (eq:Lbar), so in the
    eigenbasis of ℒ, ``−L̄`` is block diagonal with blocks ``λ_k(−(PA + AᵀP) + 2cλ_k PBBᵀP)``.
    The block for ``λ₁ = 0`` vanishes; the others increase with ``λ_k`` (``PBBᵀP ⪰ 0``) and are
    positive definite when ``cλ₂ ≥ 1`` and P satisfies eq:LMI, so
    ``λ_min≠0(−L̄) = λ₂ λ_min(−(PA + AᵀP) + 2cλ₂ PBBᵀP)``; ``λ_max(L̂) = λ_max(ℒ)λ_max(P)``.
    Returns NaN when that block is not positive definite (P fails eq:LMI or cλ₂ < 1).
    """
    A, B, P = (np.asarray(M, dtype=float) for M in (A, B, P))
    S = P @ A + A.T @ P
    Q = P @ B @ B.T @ P
    block = -(S + S.T) / 2 + 2 * c * lambda2 * (Q + Q.T) / 2
    m = float(np.linalg.eigvalsh(block)[0])
    if m <= 0:
        return float("nan")
    return lambda2 * m / (lambda_max * float(np.linalg.eigvalsh(P)[-1]))


def slope_graph_factor(N, lambda2, lambda_max):
    """``4N(λ_max(ℒ)/λ₂(ℒ))³``: the graph's share of :func:`eta_slope_floor` (eq:eta, eq:etadel).

    ``eta_slope_floor = slope_graph_factor · slope_design_factor(P, cλ₂)``; vectorised.
    """
    return 4 * np.asarray(N, dtype=float) * (np.asarray(lambda_max, dtype=float) / np.asarray(lambda2, dtype=float)) ** 3


def slope_design_factor(A, B, P, gamma: float) -> float:
    """``Φ(P, γ) = 2γ‖PBBᵀP‖κ(P)/λ_min(−(PA + AᵀP) + 2γPBBᵀP)``, ``γ = cλ₂ ≥ 1``: the design's share
    of :func:`eta_slope_floor` (eq:eta, eq:etadel, with β from :func:`beta_from_blocks`).

    Substituting ``c₁ = 2c``, ``λ_min(L̂) = λ₂λ_min(P)`` and β into
    ``4c₁‖PBBᵀP‖λ_max(ℒ)²N/(λ_min(L̂)β)`` separates it into ``4N(λ_max/λ₂)³ · Φ(P, cλ₂)``.
    When A has an eigenvalue λ with ``Re λ ≥ 0`` and eigenvector x, the Rayleigh quotient at x
    gives ``λ_min(−(PA + AᵀP) + 2γPBBᵀP) ≤ −2Re λ x*Px/‖x‖² + 2γ‖PBBᵀP‖ ≤ 2γ‖PBBᵀP‖``,
    so ``Φ ≥ κ(P) ≥ 1``.  NaN when the block is not positive definite.
    """
    A, B, P = (np.asarray(M, dtype=float) for M in (A, B, P))
    S = P @ A + A.T @ P
    Q = P @ B @ B.T @ P
    Q = (Q + Q.T) / 2
    m = float(np.linalg.eigvalsh(-(S + S.T) / 2 + 2 * gamma * Q)[0])
    if m <= 0:
        return float("nan")
    wP = np.linalg.eigvalsh(P)
    return 2 * gamma * float(np.linalg.eigvalsh(Q)[-1]) * float(wP[-1] / wP[0]) / m


@dataclass(frozen=True)
class SlopeNorms:
    """The norms eq:eta and eq:etadel need, for one P, on a grid of sampling periods h and ``p = d/h``.

    ``E = cΓ(h)F`` with ``F = −BᵀP`` has ``‖E‖ = c·gamma_BP``; ``Υ(τ) = c·I(τ)`` with
    ``I(τ) = ∫_0^τ ‖e^{As}BBᵀP‖ds`` (``ups = I(ph)``, ``ups_h = I((p−1)h)``).  Every entry scales
    linearly with P except ``q = ‖PBBᵀP‖`` (quadratically) and the G terms (not at all):
    :meth:`scaled` gives the norms of ``κP`` without recomputation.
    """

    h: np.ndarray  # (H,)
    p: np.ndarray  # (Pp,) integers >= 1
    gamma_BP: np.ndarray  # (H,)  ‖Γ(h)BᵀP‖
    norm_Gp: np.ndarray  # (H, Pp)  ‖G^p‖
    norm_GmI: np.ndarray  # (H,)  ‖G − I‖
    norm_GmIGp1: np.ndarray  # (H, Pp)  ‖(G − I)G^{p−1}‖
    ups: np.ndarray  # (H, Pp)  I(ph)
    ups_h: np.ndarray  # (H, Pp)  I((p−1)h)
    q: float  # ‖PBBᵀP‖
    lmin_P: float
    lmax_P: float

    def scaled(self, k: float) -> "SlopeNorms":
        """The norms of ``kP`` (``k > 0``)."""
        return SlopeNorms(self.h, self.p, k * self.gamma_BP, self.norm_Gp, self.norm_GmI, self.norm_GmIGp1,
                          k * self.ups, k * self.ups_h, k * k * self.q, k * self.lmin_P, k * self.lmax_P)


def slope_norms(A, B, P, h, p, *, panels: int = 4, order: int = 12) -> SlopeNorms:
    """Evaluate :class:`SlopeNorms` for ``P`` on sampling periods ``h`` and delay multiples ``p`` (Theorems 2-3).

    ``G = e^{Ah}`` and ``Γ(h) = ∫_0^h e^{As}ds B`` from one batched exponential of the
    augmented matrix ``[[A, B], [0, 0]]h``; the norm integrals ``I(τ)`` by composite
    Gauss-Legendre quadrature (``panels`` × ``order`` nodes per τ, as in
    :func:`upsilon_gauss_legendre`), with all exponentials in one batched ``expm``.
    """
    A, B, P = (np.asarray(M, dtype=float) for M in (A, B, P))
    h = np.atleast_1d(np.asarray(h, dtype=float))
    p = np.atleast_1d(np.asarray(p, dtype=int))
    if np.any(h <= 0) or np.any(p < 1):
        raise PetlabValueError("slope_norms needs sampling periods h > 0 and delay multiples p >= 1")
    n, m = B.shape
    aug = np.zeros((len(h), n + m, n + m))
    aug[:, :n, :n] = A
    aug[:, :n, n:] = B
    Phi = sla.expm(aug * h[:, None, None])
    G, Gam = Phi[:, :n, :n], Phi[:, :n, n:]
    BtP = B.T @ P
    gamma_BP = np.linalg.norm(Gam @ BtP, 2, axis=(-2, -1))
    I_n = np.eye(n)
    pmax = int(p.max())
    Gpow = np.empty((len(h), pmax + 1, n, n))
    Gpow[:, 0] = I_n
    for k in range(1, pmax + 1):
        Gpow[:, k] = Gpow[:, k - 1] @ G
    norm_Gp = np.linalg.norm(Gpow[:, p], 2, axis=(-2, -1))
    GmI = G - I_n
    norm_GmI = np.linalg.norm(GmI, 2, axis=(-2, -1))
    norm_GmIGp1 = np.linalg.norm(GmI[:, None] @ Gpow[:, p - 1], 2, axis=(-2, -1))
    # I(k h) for k = 0..pmax, each on its own Gauss-Legendre rule over [0, k h]
    u, w = np.polynomial.legendre.leggauss(order)
    taus = h[:, None] * np.arange(pmax + 1)[None, :]  # (H, pmax+1)
    edges = np.linspace(0.0, 1.0, panels + 1)
    half = (edges[1:] - edges[:-1]) / 2
    mid = (edges[1:] + edges[:-1]) / 2
    frac = (mid[:, None] + half[:, None] * u[None, :]).ravel()  # nodes as fractions of τ
    wfrac = (half[:, None] * w[None, :]).ravel()
    s = taus[..., None] * frac  # (H, pmax+1, K)
    BBtP = B @ BtP
    vals = np.linalg.norm(sla.expm(A * s[..., None, None]) @ BBtP, 2, axis=(-2, -1))
    I_tau = taus * np.sum(vals * wfrac, axis=-1)
    Q = BtP.T @ BtP
    wP = np.linalg.eigvalsh(P)
    return SlopeNorms(h=h, p=p, gamma_BP=gamma_BP, norm_Gp=norm_Gp, norm_GmI=norm_GmI, norm_GmIGp1=norm_GmIGp1,
                      ups=I_tau[:, p], ups_h=I_tau[:, p - 1], q=float(np.linalg.eigvalsh((Q + Q.T) / 2)[-1]),
                      lmin_P=float(wP[0]), lmax_P=float(wP[-1]))


def eta_slopes(norms: SlopeNorms, b, *, c: float, beta: float, N: int, lambda2: float, lambda_max: float,
               max_degree: float, rho_adjacency: float, corrected: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Slopes ``s = max_i K_i N/β`` of eq:eta and eq:etadel on the grid (h, p, b), as printed or corrected.

    The same right-hand sides as :func:`eta_condition_theorem2` and :func:`eta_condition_theorem3`,
    from :class:`SlopeNorms`.  Both K_i increase with N_i, so the maximum over agents is at the
    largest degree ``max_degree``.  ``corrected=True`` reads the two inconsistencies of the
    report the other way: the one-step error carries ``c₁ = 2c`` (E, and Υ, Υ_h, the integrals
    of the same input in eq:errtkpd, use c₁), and the 2nd and 3rd terms of eq:etadel carry
    ``λ̄ = ρ(𝒜)²‖PBBᵀP‖`` as the terms of eq:deltadd / eq:deltacur they bound do.

    Returns
    -------
    s_eta : (H, B) ndarray
        eq:eta (Theorem 2).
    s_etadel : (H, Pp, B) ndarray
        eq:etadel (Theorem 3); ``inf`` where ``Υ ≥ 1/b_e``.
    """
    b = np.atleast_1d(np.asarray(b, dtype=float))
    k = 2.0 if corrected else 1.0  # the coupling in E and Υ: c (printed) or c₁ = 2c
    c1, Ni = 2 * c, float(max_degree)
    q, L2 = norms.q, lambda_max**2 / (lambda2 * norms.lmin_P)
    be = b_e(Ni, N, b)  # (B,)
    nE = (k * c * norms.gamma_BP)[:, None]  # (H, 1)
    K2 = sum(_eta_terms(c1, Ni, N, b, be, nE, q * L2))
    lb = rho_adjacency**2 * q if corrected else 1.0
    K3 = sum(_etadel_terms(c1, b, be, q, L2, (k * c * norms.ups)[..., None], (k * c * norms.ups_h)[..., None],
                           norms.norm_Gp[..., None], norms.norm_GmIGp1[..., None], norms.norm_GmI[:, None, None],
                           nE[:, None], lb))
    return K2 * N / beta, K3 * N / beta
