"""The multi-agent system, Lemma 1, Theorem 1 and Lemma 2 (Sections II–III).

:class:`MultiAgentSystem` validates ``(A, B)``, the graph, ``P`` and ``c`` once and
derives every matrix the paper names: ``F`` (eq:F), ``c₁ = 2c``, ``L̂ = ℒ ⊗ P``,
``A_c`` and ``L̄`` (eq:Lbar), ``β``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from ._validate import PetlabTypeError, PetlabValueError, as_matrix, as_scalar
from .design import LMIResult, feedback_gain, lmi_design, verify_lmi
from .graph import Graph
from .system import AgentDynamics

__all__ = [
    "MultiAgentSystem",
    "Theorem1Report",
    "lyapunov_value",
    "disagreement",
    "ContinuousResult",
    "simulate_continuous",
    "check_system",
    "ZERO_EIG_RTOL",
]

#: Eigenvalues of L̄ with ``|λ| <= ZERO_EIG_RTOL * max|λ|`` count as zero (Theorem 1).
ZERO_EIG_RTOL = 1e-9


class MultiAgentSystem:
    """N identical agents (eq:agents) on an undirected connected graph, with the design of Section III.

    Parameters
    ----------
    dynamics : AgentDynamics, (A, B) or control.StateSpace
        The agents' dynamics; a python-control system must be continuous-time (its A
        and B are used).
    graph : Graph or networkx.Graph
        The communication graph; a networkx graph's nodes become agents 1..N in the
        order of ``G.nodes`` (see :meth:`Graph.from_networkx`).
    P : (n, n) array_like, optional
        A solution of eq:LMI; verified.  When absent, eq:LMI is solved (cvxpy) for ``alpha``.
    alpha : float, optional
        Decay rate of eq:LMI.  With a given ``P`` and no ``alpha``, half the largest
        admissible α is used (only its existence matters to the theorems).
    c : float, optional
        Coupling gain, ``c ≥ 1/λ2`` (eq:ContInput; default ``1/λ2``); smaller values are rejected.

    Attributes
    ----------
    dynamics : AgentDynamics
    graph : Graph
    lmi : LMIResult
        The verified solution of eq:LMI (``P``, ``alpha``).
    c : float
        Coupling gain; ``c1 = 2c`` is used with sampled inputs.
    A, B, P, F : ndarray
        The agents' matrices, the solution of eq:LMI and ``F = −BᵀP`` (eq:F).
    N, n : int
        Number of agents and state dimension.

    Raises
    ------
    PetlabTypeError
        When ``dynamics`` or ``graph`` has a type that cannot be used.
    PetlabValueError
        When the pair is not controllable, P fails eq:LMI, or c < 1/λ2.

    Examples
    --------
    Four double integrators on a ring, the design solved from eq:LMI:

    >>> import numpy as np
    >>> import petlab
    >>> agents = petlab.AgentDynamics([[0, 1], [0, 0]], [[0], [1]])
    >>> system = petlab.MultiAgentSystem(agents, petlab.ring_graph(4), alpha=0.2)
    >>> system.N, system.n, system.c
    (4, 2, 0.5)
    >>> bool(np.all(np.linalg.eigvalsh(system.P) > 0))
    True
    >>> system.theorem1().holds
    True
    """

    def __init__(self, dynamics, graph: Graph, P=None, alpha: float | None = None, c: float | None = None):
        dynamics = AgentDynamics.coerce(dynamics, "dynamics")
        graph = Graph.coerce(graph, "graph")
        self.dynamics = dynamics
        self.graph = graph
        A, B = dynamics.A, dynamics.B
        if P is None:
            self.lmi: LMIResult = lmi_design(A, B, 0.1 if alpha is None else alpha)
        else:
            P = as_matrix("P", P, shape=A.shape, positive_definite=True)
            self.lmi = verify_lmi(P, A, B, alpha)
        lam2 = graph.lambda2
        if c is None:
            c = 1.0 / lam2
        else:
            c = as_scalar("c", c, low=0, low_open=True)
            # a relative slack of 1e-12 lets a c written as 1/λ2 to full precision pass
            if c < (1.0 / lam2) * (1 - 1e-12):
                raise PetlabValueError(
                    f"c = {c:g} is too small; Theorem 1 needs c >= 1/lambda2 = {1.0 / lam2:.6g} for this graph"
                )
        self.c = float(c)

    # -- the design --------------------------------------------------------------------------
    @property
    def A(self) -> np.ndarray:
        """State matrix A of every agent (eq:agents)."""
        return self.dynamics.A

    @property
    def B(self) -> np.ndarray:
        """Input matrix B of every agent (eq:agents)."""
        return self.dynamics.B

    @property
    def P(self) -> np.ndarray:
        """Solution of eq:LMI."""
        return self.lmi.P

    @property
    def alpha(self) -> float:
        """Decay rate α of eq:LMI."""
        return self.lmi.alpha

    @property
    def N(self) -> int:
        """Number of agents."""
        return self.graph.N

    @property
    def n(self) -> int:
        """State dimension of one agent."""
        return self.dynamics.n

    @cached_property
    def F(self) -> np.ndarray:
        """``F = −BᵀP`` (eq:F)."""
        return feedback_gain(self.P, self.B)

    @property
    def c1(self) -> float:
        """Coupling used with sampled inputs (Theorems 2–3): ``c₁ = 2c``."""
        return 2.0 * self.c

    @cached_property
    def PBBP(self) -> np.ndarray:
        """``PBBᵀP``, the weight of every quadratic form in eq:kekz and eq:deltadel."""
        M = self.P @ self.B @ self.B.T @ self.P
        return (M + M.T) / 2

    # -- Theorem 1 (dense: small N) ------------------------------------------------------------
    def _dense_guard(self, what: str):
        if self.N * self.n > 3000:
            raise PetlabValueError(f"{what} is a dense (nN x nN) matrix; N n = {self.N * self.n} is too large")

    @cached_property
    def Lhat(self) -> np.ndarray:
        """``L̂ = ℒ ⊗ P`` (Theorem 1; Lemma 1 with ``Q = P``)."""
        self._dense_guard("Lhat")
        return np.kron(self.graph.laplacian, self.P)

    @cached_property
    def Ac(self) -> np.ndarray:
        """``A_c = I_N ⊗ A + c ℒ ⊗ BF`` (Theorem 1), the closed loop of eq:ContInput."""
        self._dense_guard("Ac")
        return np.kron(np.eye(self.N), self.A) + self.c * np.kron(self.graph.laplacian, self.B @ self.F)

    @cached_property
    def Lbar(self) -> np.ndarray:
        """``L̄ = L̂A_c + A_cᵀL̂`` (eq:Lbar)."""
        M = self.Lhat @ self.Ac + self.Ac.T @ self.Lhat
        return (M + M.T) / 2

    @cached_property
    def lambda_min_nonzero_Lhat(self) -> float:
        """Smallest non-zero eigenvalue of ``L̂ = ℒ ⊗ P``: ``λ2(ℒ) λ_min(P)``.

        The paper writes ``λ_min(L̂)``; L̂ is singular, and the bound it is used in
        (``xᵀx ≤ V/λ_min``) only holds on the disagreement subspace, so the smallest
        non-zero eigenvalue is what is meant.
        """
        return float(self.graph.lambda2 * np.linalg.eigvalsh(self.P)[0])

    @cached_property
    def lambda_max_Lhat(self) -> float:
        """``λ_max(L̂) = λ_max(ℒ) λ_max(P)``."""
        return float(self.graph.lambda_max * np.linalg.eigvalsh(self.P)[-1])

    def theorem1(self) -> "Theorem1Report":
        """Check the eigen-structure claimed by Theorem 1 for ``L̄`` (eq:Lbar).

        Returns
        -------
        Theorem1Report
            The eigenvalues of L̄, how many are zero, and whether the claim holds.
        """
        w, v = np.linalg.eigh(self.Lbar)
        scale = max(1.0, float(np.max(np.abs(w))))
        zero = np.abs(w) <= ZERO_EIG_RTOL * scale
        V0 = v[:, zero]
        # projector onto span{1_N ⊗ ς}: (1 1ᵀ / N) ⊗ I_n
        proj = np.kron(np.full((self.N, self.N), 1.0 / self.N), np.eye(self.n))
        resid = float(np.linalg.norm(V0 - proj @ V0)) if V0.size else 0.0
        nonzero = w[~zero]
        return Theorem1Report(
            eigenvalues=w,
            n_zero=int(zero.sum()),
            n_expected=self.n,
            max_nonzero=float(nonzero.max()) if nonzero.size else float("nan"),
            null_space_residual=resid,
            beta=self.beta,
        )

    @cached_property
    def beta(self) -> float:
        """``β = λ_min≠0(−L̄) / λ_max(L̂)`` (Theorem 2)."""
        w = np.linalg.eigvalsh(-self.Lbar)
        scale = max(1.0, float(np.max(np.abs(w))))
        pos = w[w > ZERO_EIG_RTOL * scale]
        return float(pos.min() / self.lambda_max_Lhat)

    # -- Lemma 1 -------------------------------------------------------------------------------
    def V(self, x, Q=None) -> np.ndarray:
        """Lyapunov function ``V = χᵀ(ℒ ⊗ Q)χ`` (eq:LyapV); ``Q = P`` by default.

        Parameters
        ----------
        x : (..., N, n) array_like
            Agent states.
        Q : (n, n) array_like, optional
            Weight; the design's P by default.

        Returns
        -------
        V : (...) ndarray
        """
        return lyapunov_value(x, self.graph, self.P if Q is None else Q)


def check_system(system, name: str = "system") -> MultiAgentSystem:
    """Check that ``system`` is a :class:`petlab.MultiAgentSystem` (the argument of every simulation and certificate).

    Parameters
    ----------
    system : MultiAgentSystem
        What the user gave.
    name : str
        Parameter name used in the message.

    Returns
    -------
    MultiAgentSystem
        ``system`` itself.

    Raises
    ------
    PetlabTypeError
        For anything else (a wrong type, never a wrong value).
    """
    if not isinstance(system, MultiAgentSystem):
        raise PetlabTypeError(f"{name} must be a petlab.MultiAgentSystem; got {type(system).__name__}")
    return system


@dataclass(frozen=True)
class Theorem1Report:
    """What Theorem 1 claims about ``L̄`` (eq:Lbar) and what was found.

    ``holds`` is True when L̄ has exactly n zero eigenvalues, the others negative, and
    the zero-eigenvalue eigenvectors lie in span{1_N ⊗ ς} (residual ≤ 1e-8).

    Attributes
    ----------
    eigenvalues : ndarray
        Eigenvalues of L̄, increasing.
    n_zero, n_expected : int
        Number of (numerically) zero eigenvalues found, and the n Theorem 1 claims.
    max_nonzero : float
        Largest non-zero eigenvalue (negative when Theorem 1 holds).
    null_space_residual : float
        Distance of the null space from span{1_N ⊗ ς}.
    beta : float
        ``β`` of Theorem 2.
    holds : bool
        Whether the claim of Theorem 1 holds.
    """

    eigenvalues: np.ndarray
    n_zero: int
    n_expected: int
    max_nonzero: float
    null_space_residual: float
    beta: float

    @property
    def holds(self) -> bool:
        """Whether L̄ has the eigen-structure Theorem 1 claims."""
        return bool(self.n_zero == self.n_expected and self.max_nonzero < 0 and self.null_space_residual <= 1e-8)


def lyapunov_value(x, graph: Graph, Q) -> np.ndarray:
    """``V = χᵀ(ℒ ⊗ Q)χ = Σ_{(i,j)∈ℰ} a_ij (χ_i − χ_j)ᵀ Q (χ_i − χ_j)`` (eq:LyapV, eq:LyapV3).

    Parameters
    ----------
    x : (..., N, n) array_like
        Agent states.
    graph : Graph or networkx.Graph
    Q : (n, n) array_like, symmetric positive definite

    Returns
    -------
    V : (...) ndarray
    """
    graph = Graph.coerce(graph, "graph")
    x = as_matrix("x", x, finite=False)
    if x.ndim < 2 or x.shape[-2] != graph.N:
        raise PetlabValueError(f"x must have shape (..., N, n) with N = {graph.N}; got shape {x.shape}")
    Q = as_matrix("Q", Q, shape=(x.shape[-1], x.shape[-1]))
    e = graph.edges
    w = graph.adjacency_sparse[e[:, 0], e[:, 1]]
    d = x[..., e[:, 0], :] - x[..., e[:, 1], :]
    return np.einsum("...ek,kl,...el,e->...", d, Q, d, np.asarray(w).ravel())


def disagreement(x) -> np.ndarray:
    """``max_{i,j} ‖x_i − x_j‖`` over agents, the quantity bounded by eq:disagreement.

    Parameters
    ----------
    x : (..., N, n) array_like
        Agent states.

    Returns
    -------
    (...) ndarray
    """
    x = as_matrix("x", x, finite=False)
    if x.ndim < 2:
        raise PetlabValueError(f"x must have shape (..., N, n); got shape {x.shape}")
    if x.shape[-2] <= 64:
        d = x[..., :, None, :] - x[..., None, :, :]
        return np.sqrt(np.max(np.sum(d * d, axis=-1), axis=(-1, -2)))
    # large N: exact, one agent at a time, so memory stays O(N n) instead of O(N^2 n)
    out = np.zeros(x.shape[:-2])
    for k in range(x.shape[-2]):
        dk = np.sqrt(np.max(np.sum((x - x[..., k : k + 1, :]) ** 2, axis=-1), axis=-1))
        out = np.maximum(out, dk)
    return out


@dataclass
class ContinuousResult:
    """Trajectory of the continuous protocol eq:ContInput (Lemma 2).

    Attributes
    ----------
    t : (T,) ndarray
        Times.
    x : (T, N, n) ndarray
        States.
    V : (T,) ndarray
        Lyapunov function eq:LyapV.
    Vdot : (T,) ndarray
        ``χᵀL̄χ``, what Lemma 2 says dV/dt equals.
    disagreement : (T,) ndarray
        ``max_{i,j} ‖x_i − x_j‖``.
    """

    t: np.ndarray
    x: np.ndarray  # (len(t), N, n)
    V: np.ndarray
    Vdot: np.ndarray  # xᵀ L̄ x, what Lemma 2 says dV/dt equals
    disagreement: np.ndarray


def simulate_continuous(system: MultiAgentSystem, x0, t) -> ContinuousResult:
    """Exact solution of eq:agents with the continuous inputs eq:ContInput (Lemma 2).

    ``χ(t) = e^{A_c t} χ(0)``; evaluated on a uniform grid by repeated multiplication
    with ``e^{A_c Δt}`` (exact up to rounding), or at arbitrary times by ``expm``.

    Parameters
    ----------
    system : MultiAgentSystem
    x0 : (N, n) array_like
        Initial states.
    t : (T,) array_like
        Non-negative, non-decreasing times.

    Returns
    -------
    ContinuousResult
    """
    import scipy.linalg as sla

    check_system(system)
    x0 = as_matrix("x0", x0, shape=(system.N, system.n))
    t = as_matrix("t", t, ndim=1)
    if np.any(np.diff(t) < 0) or t[0] < 0:
        raise PetlabValueError("t must be non-negative and non-decreasing")
    Ac = system.Ac
    chi = np.empty((len(t), system.N * system.n))
    dt = np.diff(t)
    # a grid t_k = k·h in floating point has steps that differ by a few ulp of t (~2e-12 h at
    # t = 20 s, h = 0.002 s); 1e-9 accepts it as uniform, at a time error far below h·1e-9
    uniform = len(t) > 2 and np.allclose(dt, dt[0], rtol=1e-9, atol=0)
    chi[0] = sla.expm(Ac * t[0]) @ x0.ravel()
    if uniform:
        step = sla.expm(Ac * dt[0])
        for k in range(1, len(t)):
            chi[k] = step @ chi[k - 1]
    else:
        for k in range(1, len(t)):
            chi[k] = sla.expm(Ac * t[k]) @ x0.ravel()
    x = chi.reshape(len(t), system.N, system.n)
    V = system.V(x)
    Vdot = np.einsum("ti,ij,tj->t", chi, system.Lbar, chi)
    return ContinuousResult(t=t, x=x, V=V, Vdot=Vdot, disagreement=disagreement(x))
