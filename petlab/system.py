"""Agent dynamics ``ẋ_i = A x_i + B u_i`` (eq:agents) and their exact discretisation."""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import control
import numpy as np
import scipy.linalg as sla

from ._validate import PetlabValueError, as_scalar, as_system

__all__ = ["AgentDynamics", "c2d_zoh", "intersample_matrices", "CTRB_RTOL"]

#: Relative tolerance of the controllability rank test: singular values of the
#: controllability matrix below ``CTRB_RTOL * sigma_max`` count as zero.
CTRB_RTOL = 1e-9


@dataclass(frozen=True, eq=False)
class AgentDynamics:
    """Identical linear agents ``ẋ_i = A x_i + B u_i`` (eq:agents).

    Parameters
    ----------
    A : (n, n) array_like
    B : (n, m) array_like

    Raises
    ------
    PetlabValueError
        On wrong shapes, non-finite entries, or an uncontrollable pair (the paper
        assumes (A, B) controllable, which eq:LMI needs).
    """

    A: np.ndarray
    B: np.ndarray

    def __init__(self, A, B):
        A, B = as_system(A, B)
        n = A.shape[0]
        object.__setattr__(self, "A", A)
        object.__setattr__(self, "B", B)
        sv = np.linalg.svd(control.ctrb(A, B), compute_uv=False)
        rank = int(np.sum(sv > CTRB_RTOL * sv[0])) if sv[0] > 0 else 0
        if rank < n:
            raise PetlabValueError(
                f"(A, B) is not controllable: the controllability matrix has rank {rank} < n = {n} "
                f"(singular values {np.array2string(sv, precision=3)}, relative tolerance {CTRB_RTOL:g}); "
                "the design of eq:LMI needs a controllable pair"
            )

    @property
    def n(self) -> int:
        """State dimension."""
        return self.A.shape[0]

    @property
    def m(self) -> int:
        """Input dimension."""
        return self.B.shape[1]

    @cached_property
    def ctrb_singular_values(self) -> np.ndarray:
        """Singular values of ``ctrb(A, B)`` (python-control), largest first."""
        return np.linalg.svd(control.ctrb(self.A, self.B), compute_uv=False)

    @cached_property
    def eigenvalues(self) -> np.ndarray:
        """Eigenvalues of A, sorted by real then imaginary part."""
        ev = np.linalg.eigvals(self.A)
        return ev[np.lexsort((ev.imag, ev.real))]


def c2d_zoh(A, B, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Zero-order-hold discretisation ``G = e^{Ah}``, ``Γ = ∫_0^h e^{As} ds B``.

    Uses python-control's ``c2d(sys, h, 'zoh')`` (eq:models: ``G = e^{Ah}``), so that
    ``x(t_{μ+1}) = G x(t_μ) + Γ u(t_μ)`` is exact for inputs held over ``[t_μ, t_{μ+1})``.

    Returns
    -------
    G : (n, n) ndarray
    Gamma : (n, m) ndarray
    """
    h = as_scalar("h", h, low=0, low_open=True)
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float)
    n, m = B.shape
    with np.errstate(over="ignore", invalid="ignore"):  # an overflow is reported just below, naming h
        sysd = control.c2d(control.ss(A, B, np.eye(n), np.zeros((n, m))), h, method="zoh")
    G, Gamma = np.asarray(sysd.A, dtype=float), np.asarray(sysd.B, dtype=float)
    if not (np.all(np.isfinite(G)) and np.all(np.isfinite(Gamma))):
        raise PetlabValueError(
            f"sampling_period = {h:g} is too large for these dynamics: e^(A h) or its input matrix overflows "
            f"(largest real part of an eigenvalue of A: {np.max(np.linalg.eigvals(A).real):.3g})"
        )
    return G, Gamma


def intersample_matrices(A, B, tau: float) -> tuple[np.ndarray, np.ndarray]:
    """``(e^{Aτ}, ∫_0^τ e^{As} ds B)`` from one augmented matrix exponential.

    ``expm([[A, B], [0, 0]] τ) = [[e^{Aτ}, Γ(τ)], [0, I]]``; used to evaluate the exact
    state between samples (the bound eq:disagreement is claimed for every t ≥ 0).
    """
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float)
    n, m = B.shape
    M = np.zeros((n + m, n + m))
    M[:n, :n] = A
    M[:n, n:] = B
    X = sla.expm(M * float(tau))
    return X[:n, :n], X[:n, n:]
