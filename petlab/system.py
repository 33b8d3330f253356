"""Agent dynamics ``ẋ_i = A x_i + B u_i`` (eq:agents) and their exact discretisation.

The dynamics are given as arrays ``(A, B)`` or as a continuous-time python-control
state-space system ``control.ss(A, B, C, D)``, of which A and B are used.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from functools import cached_property, lru_cache

import numpy as np

from ._validate import PetlabTypeError, PetlabValueError, as_scalar, as_system

__all__ = ["AgentDynamics", "c2d_zoh", "intersample_matrices", "CTRB_RTOL"]

#: Relative tolerance of the controllability rank test: singular values of the
#: controllability matrix below ``CTRB_RTOL * sigma_max`` count as zero.
CTRB_RTOL = 1e-9


def _state_space(value):
    """The python-control ``StateSpace`` class if ``value`` is an LTI system of python-control, else None.

    Without importing python-control: no such system exists before it is imported.
    """
    control = sys.modules.get("control")
    if control is None or not isinstance(value, control.LTI):
        return None
    if not isinstance(value, control.StateSpace):
        raise PetlabTypeError(
            f"dynamics is a python-control {type(value).__name__}; give a state-space system "
            "(control.ss(sys) realises a transfer function; the realisation fixes the states)"
        )
    if control.isdtime(value, strict=True):
        raise PetlabValueError(
            f"dynamics is a discrete-time system (dt = {value.dt}); eq:agents is continuous-time: "
            "give the continuous-time system (dt = 0); petlab discretises it itself (c2d_zoh)"
        )
    return value


@dataclass(frozen=True, eq=False)
class AgentDynamics:
    """Identical linear agents ``ẋ_i = A x_i + B u_i`` (eq:agents).

    Parameters
    ----------
    A : (n, n) array_like or control.StateSpace
        The state matrix, or a continuous-time python-control system
        ``control.ss(A, B, C, D)`` whose A and B are used (C and D play no role in
        the paper's state-feedback protocol).
    B : (n, m) array_like, optional
        The input matrix; must be omitted when ``A`` is a python-control system.
        A flat B of length n is one input column.

    Attributes
    ----------
    A : (n, n) ndarray
    B : (n, m) ndarray
    n, m : int
        State and input dimensions.

    Raises
    ------
    PetlabTypeError
        When A or B is not numeric, or a python-control system is not state-space.
    PetlabValueError
        On wrong shapes, non-finite entries, a discrete-time system, or an uncontrollable
        pair (the paper assumes (A, B) controllable, which eq:LMI needs).

    Examples
    --------
    The double integrator, from arrays or from python-control:

    >>> import control
    >>> import petlab
    >>> petlab.AgentDynamics([[0, 1], [0, 0]], [[0], [1]]).n
    2
    >>> sys = control.ss([[0, 1], [0, 0]], [[0], [1]], [[1, 0]], [[0]])
    >>> petlab.AgentDynamics(sys).B.ravel()
    array([0., 1.])
    """

    A: np.ndarray
    B: np.ndarray

    def __init__(self, A, B=None):
        ss = _state_space(A)
        if ss is not None:
            if B is not None:
                raise PetlabTypeError("B must be omitted when A is a python-control system (its B is used)")
            A, B = ss.A, ss.B
        elif B is None:
            raise PetlabTypeError("B is missing; give AgentDynamics(A, B) or AgentDynamics(control.ss(A, B, C, D))")
        A, B = as_system(A, B)
        n = A.shape[0]
        object.__setattr__(self, "A", A)
        object.__setattr__(self, "B", B)
        sv = _ctrb_singular_values(A, B)
        rank = int(np.sum(sv > CTRB_RTOL * sv[0])) if sv[0] > 0 else 0
        if rank < n:
            raise PetlabValueError(
                f"(A, B) is not controllable: the controllability matrix has rank {rank} < n = {n} "
                f"(singular values {np.array2string(sv, precision=3)}, relative tolerance {CTRB_RTOL:g}); "
                "the design of eq:LMI needs a controllable pair"
            )

    @classmethod
    def coerce(cls, value, name: str = "dynamics") -> "AgentDynamics":
        """Accept an :class:`AgentDynamics`, a pair ``(A, B)`` or a python-control system.

        Parameters
        ----------
        value : AgentDynamics, (A, B) or control.StateSpace
        name : str, optional
            Parameter name used in the error message.

        Returns
        -------
        AgentDynamics
        """
        if isinstance(value, AgentDynamics):
            return value
        if _state_space(value) is not None:
            return cls(value)
        if isinstance(value, (tuple, list)) and len(value) == 2:
            return cls(*value)
        raise PetlabTypeError(
            f"{name} must be an AgentDynamics, a pair (A, B) or a continuous-time control.ss system; "
            f"got {type(value).__name__}"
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
        return _ctrb_singular_values(self.A, self.B)

    def to_control(self):
        """The agent as a python-control system ``ss(A, B, I, 0)`` (full state output).

        Returns
        -------
        control.StateSpace
        """
        import control

        return control.ss(self.A, self.B, np.eye(self.n), np.zeros((self.n, self.m)))

    @cached_property
    def eigenvalues(self) -> np.ndarray:
        """Eigenvalues of A, sorted by real then imaginary part."""
        ev = np.linalg.eigvals(self.A)
        return ev[np.lexsort((ev.imag, ev.real))]


def _ctrb_singular_values(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    import control

    return np.linalg.svd(control.ctrb(A, B), compute_uv=False)


def c2d_zoh(A, B, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Zero-order-hold discretisation ``G = e^{Ah}``, ``Γ = ∫_0^h e^{As} ds B``.

    Uses python-control's ``c2d(sys, h, 'zoh')`` (eq:models: ``G = e^{Ah}``), so that
    ``x(t_{μ+1}) = G x(t_μ) + Γ u(t_μ)`` is exact for inputs held over ``[t_μ, t_{μ+1})``.

    Parameters
    ----------
    A : (n, n) array_like
    B : (n, m) array_like
    h : float, > 0
        Sampling period.

    Returns
    -------
    G : (n, n) ndarray
    Gamma : (n, m) ndarray
    """
    h = as_scalar("h", h, low=0, low_open=True)
    A, B = (np.ascontiguousarray(M) for M in as_system(A, B))
    G, Gamma = _c2d_cached(A.tobytes(), A.shape, B.tobytes(), B.shape, h)
    return G.copy(), Gamma.copy()


@lru_cache(maxsize=256)
def _c2d_cached(A_bytes, A_shape, B_bytes, B_shape, h):
    """``control.c2d`` once per (A, B, h): bounds, simulations and sweeps ask for the same pair often."""
    import control

    A = np.frombuffer(A_bytes).reshape(A_shape)
    B = np.frombuffer(B_bytes).reshape(B_shape)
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

    Parameters
    ----------
    A : (n, n) array_like
    B : (n, m) array_like
    tau : float, >= 0
        Time since the last sampling instant.

    Returns
    -------
    Phi : (n, n) ndarray
        ``e^{Aτ}``.
    Gamma : (n, m) ndarray
        ``∫_0^τ e^{As} ds B``.
    """
    import scipy.linalg as sla

    # called once per evaluation time by SimulationResult.dense / state_at: float arrays skip the checks
    if not all(isinstance(M, np.ndarray) and M.dtype == float and M.ndim == 2 for M in (A, B)):
        A, B = as_system(A, B)
    tau = as_scalar("tau", tau, low=0)
    n, m = B.shape
    M = np.zeros((n + m, n + m))
    M[:n, :n] = A
    M[:n, n:] = B
    X = sla.expm(M * tau)
    return X[:n, :n], X[:n, n:]
