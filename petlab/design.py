"""Design of ``P``, ``F`` and ``c`` (eq:LMI, eq:F, Section III).

``P = Pᵀ > 0`` with ``PA + AᵀP − 2PBBᵀP + 2αP < 0`` (eq:LMI) is not convex in ``P``.
Multiplying left and right by ``W = P⁻¹`` gives the equivalent LMI in ``W``

    ``AW + WAᵀ − 2BBᵀ + 2αW < 0``,   ``W > 0``,

which cvxpy solves.  The returned ``P`` is then checked in numpy (eigenvalues), never
trusted from the solver's status alone.  :func:`riccati_design` is a solver-free second
route through ``control.care``.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from ._validate import PetlabValueError, as_choice, as_matrix, as_scalar, as_system

__all__ = [
    "LMI_MARGIN",
    "LMIResult",
    "lmi_matrix",
    "lmi_design",
    "riccati_design",
    "verify_lmi",
    "max_alpha",
    "feedback_gain",
]

#: Margin used for the strict inequalities of eq:LMI: ``W ⪰ LMI_MARGIN·I`` and
#: ``AW + WAᵀ − 2BBᵀ + 2αW ⪯ −LMI_MARGIN·I``.  Interior-point solvers meet their
#: constraints to about 1e-8, so 1e-6 keeps a verified strict inequality.
LMI_MARGIN = 1e-6


@dataclass(frozen=True)
class LMIResult:
    """A verified solution of eq:LMI.

    Attributes
    ----------
    P : (n, n) ndarray
        Symmetric positive definite.
    alpha : float
        The decay rate α it was designed for.
    max_eig : float
        Largest eigenvalue of ``PA + AᵀP − 2PBBᵀP + 2αP`` (negative).
    solver : str
        Which solver produced it (``"CLARABEL"``, ``"SCS"``, ``"care"``, or ``"given"``).
    status : str
        The solver's status (``"optimal"``, ``"optimal_inaccurate"``), or ``"verified"``
        for a given P.
    """

    P: np.ndarray
    alpha: float
    max_eig: float
    solver: str
    status: str


def lmi_matrix(P, A, B, alpha: float) -> np.ndarray:
    """Left-hand side of eq:LMI, ``PA + AᵀP − 2PBBᵀP + 2αP`` (symmetrised).

    Parameters
    ----------
    P : (n, n) array_like
    A : (n, n) array_like
    B : (n, m) array_like
    alpha : float
        Decay rate α.

    Returns
    -------
    (n, n) ndarray
        Negative definite exactly when P satisfies eq:LMI for this α.

    Raises
    ------
    PetlabValueError
        When it overflows (entries of A, B, P or α near the floating-point range).
    """
    A, B = as_system(A, B)
    P = as_matrix("P", P, shape=A.shape)
    alpha = as_scalar("alpha", alpha)
    with np.errstate(over="ignore", invalid="ignore"):
        M = P @ A + A.T @ P - 2 * P @ B @ B.T @ P + 2 * alpha * P
    if not np.all(np.isfinite(M)):
        big = max(float(np.max(np.abs(X))) for X in (P, A, B))
        raise PetlabValueError(
            f"the eq:LMI matrix PA + A^T P - 2 P B B^T P + 2 alpha P overflows for these A, B, P "
            f"(largest entry {big:.3g}); rescale the problem so that entries stay far below 1e150"
        )
    return (M + M.T) / 2


def lmi_design(A, B, alpha: float = 0.1, *, solver: str | None = None, margin: float = LMI_MARGIN) -> LMIResult:
    """Solve eq:LMI for ``P`` through the equivalent LMI in ``W = P⁻¹`` (cvxpy).

    Parameters
    ----------
    A : (n, n) array_like
    B : (n, m) array_like
    alpha : float, > 0
        Desired decay rate in eq:LMI.
    solver : {"CLARABEL", "SCS"}, optional
        Named solver; by default CLARABEL, falling back to SCS if CLARABEL fails.
    margin : float
        Margin of the strict inequalities (see :data:`LMI_MARGIN`).

    Returns
    -------
    LMIResult
        With ``P = W⁻¹`` verified in numpy: ``P`` positive definite and the largest
        eigenvalue of the eq:LMI matrix negative.

    Notes
    -----
    eq:LMI asks for

    .. math:: PA + A^\\top P - 2 P B B^\\top P + 2 \\alpha P \\prec 0, \\qquad P = P^\\top \\succ 0,

    equivalently (multiplying by :math:`W = P^{-1}` on both sides)
    :math:`AW + WA^\\top - 2BB^\\top + 2\\alpha W \\prec 0`, :math:`W \\succ 0`.

    A feasible ``W`` stays feasible when scaled down (``LMI(sW) = s·LMI(W) − 2(1−s)BBᵀ``
    for ``0 < s ≤ 1``), so ``W ⪯ I`` loses nothing.  Under it we maximise ``t`` with
    ``W ⪰ tI``: the best-conditioned ``P = W⁻¹``, with ``λ_min(P) = 1``.  The paper does
    not say which of the many solutions it printed; this one is reproducible.

    Examples
    --------
    A double integrator:

    >>> import numpy as np
    >>> import petlab
    >>> lmi = petlab.lmi_design([[0, 1], [0, 0]], [[0], [1]], alpha=0.2)
    >>> lmi.solver, lmi.max_eig < 0
    ('CLARABEL', True)
    >>> bool(np.all(np.linalg.eigvalsh(lmi.P) > 0))
    True
    """
    import cvxpy as cp

    A, B = as_system(A, B)
    alpha = as_scalar("alpha", alpha, low=0, low_open=True)
    margin = as_scalar("margin", margin, low=0, low_open=True)
    if solver is not None:
        solver = as_choice("solver", solver, ("CLARABEL", "SCS"))
    n = A.shape[0]
    W = cp.Variable((n, n), symmetric=True)
    t = cp.Variable()
    lhs = A @ W + W @ A.T - 2 * B @ B.T + 2 * alpha * W
    cons = [
        W << np.eye(n),
        W >> t * np.eye(n),
        t >= margin,
        (lhs + lhs.T) / 2 << -margin * np.eye(n),
    ]
    prob = cp.Problem(cp.Maximize(t), cons)
    solvers = [solver] if solver else ["CLARABEL", "SCS"]
    last = "not run"
    for name in solvers:
        try:
            with warnings.catch_warnings():  # OPTIMAL_INACCURATE is accepted only if the numpy check below passes
                warnings.filterwarnings("ignore", message="Solution may be inaccurate", category=UserWarning)
                prob.solve(solver=name)
        except cp.error.SolverError as exc:
            last = f"{name} failed: {exc}"
            continue
        last = f"{name}: {prob.status}"
        if prob.status in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) and W.value is not None:
            Wv = (W.value + W.value.T) / 2
            if np.linalg.eigvalsh(Wv)[0] <= 0:
                continue
            P = np.linalg.inv(Wv)
            P = (P + P.T) / 2
            max_eig = float(np.linalg.eigvalsh(lmi_matrix(P, A, B, alpha))[-1])
            if np.linalg.eigvalsh(P)[0] > 0 and max_eig < 0:
                return LMIResult(P, alpha, max_eig, name, prob.status)
            last = f"{name}: solver reported {prob.status} but the numpy check failed (max eigenvalue {max_eig:.3g})"
    raise PetlabValueError(
        f"eq:LMI has no verified solution for alpha = {alpha:g} ({last}); "
        "try a smaller alpha (see max_alpha) or check that (A, B) is controllable"
    )


def riccati_design(A, B, alpha: float = 0.1, q: float = 1.0) -> LMIResult:
    """Solver-free design of eq:LMI through the Riccati equation (``control.care``).

    ``control.care(A + αI, B, qI, R = I/2)`` returns ``P`` with
    ``PA + AᵀP − 2PBBᵀP + 2αP = −qI < 0``, so ``P`` satisfies eq:LMI.

    Parameters
    ----------
    A : (n, n) array_like
    B : (n, m) array_like
    alpha : float, > 0
        Decay rate in eq:LMI.
    q : float, > 0
        Weight of the Riccati equation's ``Q = qI``.

    Returns
    -------
    LMIResult
        With ``solver = "care"``.
    """
    import control
    A, B = as_system(A, B)
    alpha = as_scalar("alpha", alpha, low=0, low_open=True)
    q = as_scalar("q", q, low=0, low_open=True)
    n, m = B.shape
    P, _, _ = control.care(A + alpha * np.eye(n), B, q * np.eye(n), np.eye(m) / 2)
    P = np.asarray(P, dtype=float)
    P = (P + P.T) / 2
    max_eig = float(np.linalg.eigvalsh(lmi_matrix(P, A, B, alpha))[-1])
    if np.linalg.eigvalsh(P)[0] <= 0 or max_eig >= 0:
        raise PetlabValueError(f"control.care gave a P that fails eq:LMI (max eigenvalue {max_eig:.3g})")
    return LMIResult(P, alpha, max_eig, "care", "optimal")


def max_alpha(P, A, B) -> float:
    """Largest ``α`` (supremum) for which a given ``P`` satisfies eq:LMI.

    ``M₀ + 2αP < 0`` with ``M₀ = PA + AᵀP − 2PBBᵀP`` holds iff ``2α < −λ_max(M₀, P)``,
    the largest generalised eigenvalue of the pencil ``(M₀, P)``.  A non-positive value
    means P satisfies eq:LMI for no α > 0.

    Parameters
    ----------
    P : (n, n) array_like
        Symmetric positive definite.
    A : (n, n) array_like
    B : (n, m) array_like

    Returns
    -------
    float
    """
    import scipy.linalg as sla
    A, B = as_system(A, B)
    P = as_matrix("P", P, shape=A.shape, positive_definite=True)
    M0 = lmi_matrix(P, A, B, 0.0)
    return float(-sla.eigh(M0, P, eigvals_only=True)[-1] / 2)


def verify_lmi(P, A, B, alpha: float | None = None) -> LMIResult:
    """Check a user's ``P`` against eq:LMI and return it as an :class:`LMIResult`.

    Parameters
    ----------
    P : (n, n) array_like
        Must be symmetric positive definite.
    A : (n, n) array_like
    B : (n, m) array_like
    alpha : float, optional
        Decay rate to check; by default the largest one P admits, halved, so that the
        strict inequality holds with room (see :func:`max_alpha`).

    Returns
    -------
    LMIResult
        With ``solver = "given"``.

    Raises
    ------
    PetlabValueError
        When P is not symmetric positive definite or fails eq:LMI for ``alpha``.
    """
    A, B = as_system(A, B)
    P = as_matrix("P", P, shape=A.shape, positive_definite=True)
    a_max = max_alpha(P, A, B)
    if alpha is None:
        if a_max <= 0:
            raise PetlabValueError(
                f"P does not satisfy eq:LMI for any alpha > 0 (largest admissible alpha is {a_max:.6g})"
            )
        alpha = a_max / 2
    alpha = as_scalar("alpha", alpha, low=0, low_open=True)
    max_eig = float(np.linalg.eigvalsh(lmi_matrix(P, A, B, alpha))[-1])
    if max_eig >= 0:
        raise PetlabValueError(
            f"P does not satisfy eq:LMI for alpha = {alpha:g}: the largest eigenvalue of "
            f"PA + A^T P - 2 P B B^T P + 2 alpha P is {max_eig:.6g} (must be < 0); "
            f"this P admits alpha < {a_max:.6g}"
        )
    return LMIResult(P, alpha, max_eig, "given", "verified")


def feedback_gain(P, B) -> np.ndarray:
    """``F = −BᵀP`` (eq:F).

    Parameters
    ----------
    P : (n, n) array_like
        A solution of eq:LMI.
    B : (n, m) array_like

    Returns
    -------
    F : (m, n) ndarray
    """
    P = as_matrix("P", P, ndim=2)
    B = as_matrix("B", B)
    if B.ndim == 1:
        B = B.reshape(-1, 1)
    B = as_matrix("B", B, shape=(P.shape[0], None))
    return -B.T @ P
