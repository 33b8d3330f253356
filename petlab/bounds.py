"""Constants of Theorems 2 and 3 (Sections IV–V), each from its equation.

This module holds the quantities the triggering rules need (``E``, ``Υ``, ``Υ_h``,
``b_e``, ``λ̄``, ``V_M``, ``z̄_i``).  The lower bounds on η and the consensus envelope
are built on them (see the functions below and the reproduction report).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.integrate as sint
import scipy.linalg as sla

from ._validate import PetlabValueError, as_matrix, as_scalar
from .consensus import MultiAgentSystem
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
]

#: Relative tolerance requested from ``scipy.integrate.quad`` for the norm integrals Υ, Υ_h.
QUAD_EPSREL = 1e-10


@dataclass(frozen=True)
class NormIntegral:
    """Value of a norm integral and quad's estimate of its absolute error."""

    value: float
    abserr: float


def E_matrix(system: MultiAgentSystem, h: float) -> np.ndarray:
    """``E = ∫_0^h e^{A(h−s)} cBF ds = c Γ(h) F`` (Theorem 2, under eq:zibar).

    ``Γ(h) = ∫_0^h e^{As} ds B`` is the zero-order-hold input matrix from
    python-control's ``c2d``.  Note that E is printed with ``c``, while the inputs
    use ``c₁ = 2c``: the one-step error is ``e_i(t_k + h) = −2E z_i`` rather than the
    ``−E z_i`` of eq:erroriDyn (recorded as a deviation in the report).
    """
    _, Gamma = c2d_zoh(system.A, system.B, h)
    return system.c * Gamma @ system.F


def upsilon(system: MultiAgentSystem, tau: float) -> NormIntegral:
    """``Υ(τ) = ∫_0^τ ‖e^{A(τ−s)} cBF‖₂ ds`` (Theorem 3: Υ = Υ(d), Υ_h = Υ(d − h)).

    Adaptive Gauss–Kronrod quadrature (``scipy.integrate.quad``) of the spectral norm,
    with the substitution ``σ = τ − s``; returns the value and quad's error estimate.
    """
    tau = as_scalar("tau", tau, low=0)
    if tau == 0:
        return NormIntegral(0.0, 0.0)
    cBF = system.c * system.B @ system.F
    A = system.A

    def integrand(s):
        return np.linalg.norm(sla.expm(A * s) @ cBF, 2)

    val, err = sint.quad(integrand, 0.0, tau, epsabs=0.0, epsrel=QUAD_EPSREL, limit=200)
    return NormIntegral(float(val), float(err))


def b_e(N_i, N: int, b: float):
    """``b_e = sqrt(N_i N (N−1)(b/2 + 1/(2b)))`` (Theorems 2 and 3); vectorised over ``N_i``."""
    b = as_scalar("b", b, low=0, low_open=True)
    return np.sqrt(np.asarray(N_i, dtype=float) * N * (N - 1) * (b / 2 + 1 / (2 * b)))


def lambda_bar(system: MultiAgentSystem) -> float:
    """``λ̄ = λ_max(𝒜² ⊗ PBBᵀP) = λ_max(𝒜²) λ_max(PBBᵀP)`` (Theorem 3).

    Both factors are positive semidefinite, so the Kronecker product's largest eigenvalue
    is the product of the largest ones; ``λ_max(𝒜²)`` is the squared spectral radius of 𝒜.
    """
    adj = system.graph.adjacency
    rho = float(np.max(np.abs(np.linalg.eigvalsh(adj))))
    return rho**2 * float(np.linalg.eigvalsh(system.PBBP)[-1])


def V_M(system: MultiAgentSystem, x0, eta: float) -> float:
    """``V_M = max{V(0), Nη/β}`` (Theorem 2, used by both theorems)."""
    x0 = as_matrix("x0", x0, shape=(system.N, system.n))
    eta = as_scalar("eta", eta, low=0, low_open=True)
    return float(max(system.V(x0), system.N * eta / system.beta))


def zbar_theorem2(system: MultiAgentSystem, VM: float) -> float:
    """``z̄_i = λ_max(ℒ) sqrt(V_M / λ_min(L̂))`` (eq:zibar); λ_min(L̂) read as the smallest non-zero eigenvalue."""
    return float(system.graph.lambda_max * np.sqrt(VM / system.lambda_min_nonzero_Lhat))


def zbar_theorem3(system: MultiAgentSystem, VM: float, Ups: float, b: float) -> np.ndarray:
    """``z̄_i = λ_max(ℒ)/(1 − b_e Υ) sqrt(V_M / λ_min(L̂))`` (Theorem 3), one per agent.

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
    """Everything eq:deltadd and eq:deltacur need, evaluated once for a run."""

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
        """The state-independent part of δ_i in eq:deltadel, per agent:
        ``c₁(1+1/b)λ̄(Υz̄_i)² + c₁(1+b)(1+1/b)λ̄(Kz̄_i)²``."""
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
    """
    h = as_scalar("sampling_period", h, low=0, low_open=True)
    d = as_scalar("delay_bound", d, low=0)
    b = as_scalar("b", b, low=0, low_open=True)
    eta = as_scalar("eta", eta, low=0, low_open=True)
    p = int(np.ceil(d / h - 1e-9))
    if p < 1:
        raise PetlabValueError(
            f"Theorem 3 needs delay_bound >= sampling_period (p = d/h >= 1); got d = {d:g}, h = {h:g} "
            "(use the theorem2 strategy for negligible delays)"
        )
    dq = p * h
    G, _ = c2d_zoh(system.A, system.B, h)
    Gp = np.linalg.matrix_power(G, p)
    GmIGp1 = (G - np.eye(system.n)) @ np.linalg.matrix_power(G, p - 1)
    Ups = upsilon(system, dq)
    Ups_h = upsilon(system, dq - h)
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
