"""Certificates of practical consensus for the sampled, event-triggered scheme: S-procedure LMIs.

API
---
``certify(system, strategy, *, sampling_period, sigma=0.5, eta=0.0, b=1.0, delay_bound=0.0, delays=None, rate=None, solver="CLARABEL", regions="all")``
    Returns a :class:`Certificate` with ``status`` in {"certified", "infeasible", "inconclusive"} and a
    ``message``; when certified: the storage ``V(ξ) = ξᵀPξ`` on the lifted state of
    :mod:`petlab.lifted`, ``lam`` (λ = 1 − h·rate), ``c`` and ``V_inf = c/(1 − λ)`` with
    ``V(ξ_{μ+1}) ≤ λ V(ξ_μ) + c`` for every firing set, the ultimate bounds on every pairwise
    ``‖x_i − x_j‖²`` at the samples (``pair_bound``) and between them (``intersample_bound``),
    the margins of the floating-point re-check (``margins``), ``solve_s``.
    ``Certificate.envelope(V1, k)`` is ``λ^k V1 + (1 − λ^k) V_inf``; ``Certificate.V(xi)``;
    ``Certificate.storage_trace(result)`` gives (μ, V(ξ_μ), envelope) along a simulated run;
    ``Certificate.summary()`` the numbers as plain data.
``verify_certificate(cert)``
    Returns a :class:`Verification` (``ok``, ``margins``, ``failures``): every inequality re-evaluated
    in numpy with the certificate's numbers (the function :func:`certify` itself calls).
``attack_certificate(cert, *, runs=48, steps=None, seed=0, sizes=(1e-2, 1.0, 1e2), substeps=8)``
    Returns an :class:`AttackReport`: simulations (:func:`petlab.simulate_batch`, the fast kernel)
    from random initial states and along the worst directions of P, at several sizes, checked
    against the envelope at every instant and the pairwise bound between samples;
    ``max_ratio`` (largest V / envelope), ``max_pair_ratio``.
``max_sigma(system, strategy, *, sampling_period, eta=0.0, b=1.0, delay_bound=0.0, delays=None, sigma_hi=1.0, tol=1e-3, regions="all")``
    Returns a :class:`SigmaSearch` (``sigma_max``, ``certificate`` at σ_max, ``bracket``,
    ``evaluations``).
``lifted_loop(system, sampling_period)``, ``trigger_forms(loop, strategy, *, sigma, eta, b=1.0, delay_bound=0.0)``
    In :mod:`petlab.lifted`: the lifted map and the rule as quadratic forms.

The method (Heemels, Donkers & Teel 2013, for N agents and η > 0)
-----------------------------------------------------------------
At the sampling instants the closed loop is ``ξ_{μ+1} = M_S ξ_μ`` with S the set of agents
that fire, and agent i fires iff ``ξᵀQ_iξ > κ_i`` (:func:`petlab.lifted.trigger_forms`; κ_i is η
of eq:DecCond for the paper's threshold).  For every S, with multipliers ``τ_{S,i} ≥ 0``::

    M_SᵀPM_S − λP + Σ_{i∈S} τ_{S,i} Q_i − Σ_{i∉S} τ_{S,i} Q_i ⪯ 0,
    c ≥ Σ_{i∉S} τ_{S,i} κ_i − Σ_{i∈S} τ_{S,i} κ_i,

gives ``V⁺ ≤ λV + c`` on every state where S is the firing set (S-procedure; the constant term is
the homogenised η).  With ``λ = 1 − hκ`` the LMI is divided by h and written with ``Δ_S = M_S − I``
(O(h) except in the rows of the agents that reset), ``(Δ_SᵀPΔ_S + Δ_SᵀP + PΔ_S)/h + κP + …``,
so that h = 0.002 is as well conditioned as h = 0.1.  ``P ⪰ C_ijᵀC_ij`` for every pair (C_ij:
``x_i − x_j`` at t_{μ−1} from ξ_μ) makes V bound every pairwise disagreement, so that minimising
``c`` for a given κ minimises the ultimate bound ``V_inf = c/(1 − λ)``; the rate κ is searched
(bracketed by factors of 10 from :data:`RATE_START`, then a golden-section search for the smallest ``V_inf``
that stops when V_inf moves less than :data:`SEARCH_RTOL`: 6 solves on the paper's example).

Note: without linear terms the homogenised S-procedure splits into the quadratic LMIs (which do
not involve κ_i) and the constant inequality, so whether a certificate exists does not depend on
η; η scales ``c`` and the bound.

Symmetry: when the relabelling i → N+1−i maps the graph and the rule to themselves (a path, a ring),
P is asked to commute with it and one LMI of each mirrored pair of firing sets is solved (exact: the
average of a solution and its mirror image is a solution); the re-check is always on every set.

Large N: the 2^N LMIs (size (2N − 1)n) cost too much beyond N ≈ 6 on two cores.  ``regions="per-agent"``
replaces them by 2N LMIs that imply every one of them (multipliers independent of the firing set, a
storage whose model-error block is block diagonal, slack matrices; the argument is in :func:`certify`),
``regions="local"`` by the same condition with a banded storage in spanning-tree coordinates and local
slacks, every LMI of a size independent of N on a path (``_LocalProblem``).  Both are re-checked on
all 2^N firing sets when N ≤ :data:`VERIFY_ALL_MAX_N` and on their own LMIs beyond.

With delays: :mod:`petlab.delayed` (``certify(..., delays=...)`` calls it) adds one discrepancy per
channel in flight to the lifted state and a storage per mode (clocks and messages in flight), for rules
with a dead time of at least the longest delay in steps, the same in the kernel.

Scope: rules with models
(``propagate_models``) and quadratic/constant terms (:func:`petlab.lifted.trigger_forms`).
"Infeasible" means the LMIs have no solution for any rate ≥ :data:`RATE_FLOOR` (this method
cannot certify the rule; it is not a proof of divergence); "inconclusive" means the solver
failed or its answer did not pass the floating-point re-check.
"""

from __future__ import annotations

import math
import time
import warnings
import weakref
from dataclasses import dataclass, field

import numpy as np

from ._validate import PetlabTypeError, PetlabValueError, as_choice, as_int, as_scalar
from ._sdp import (C_ROUND_UP, INTERSAMPLE_POINTS, RATE_FLOOR, SOLVER_MARGIN, VERIFY_RTOL, AttackReport, Verification,
                   intersample_factor as _intersample_factor)
from .lifted import LiftedLoop, TriggerForms, lifted_loop, trigger_forms

__all__ = ["Certificate", "Verification", "AttackReport", "SigmaSearch", "certify", "verify_certificate",
           "attack_certificate", "max_sigma", "RATE_FLOOR", "SIGMA_FLOOR", "SOLVER_MARGIN", "VERIFY_RTOL", "STATUSES",
           "INTERSAMPLE_POINTS", "C_ROUND_UP", "REGIONS", "VERIFY_ALL_MAX_N", "SEARCH_RTOL", "RATE_START",
           "SOLVER_OPTIONS", "LOCAL_BANDWIDTH", "LOCAL_SOLVER_MARGIN"]

#: The choices of ``certify(regions=…)``: one LMI per firing set, or the reduced O(N) LMIs.
REGIONS = ("all", "per-agent", "local")
#: ``regions="local"``: largest distance (in blocks of the interleaved tree order) between coupled blocks of P̂.
LOCAL_BANDWIDTH = 2
#: ``regions="local"`` asks the solver for this margin, relative as :data:`SOLVER_MARGIN` (the change of coordinates
#: back to ξ scales it by up to ``σ_min(T)²``; the re-check in ξ decides).
LOCAL_SOLVER_MARGIN = 1e-7
#: The outcomes of :func:`certify`.
STATUSES = ("certified", "infeasible", "inconclusive")
#: :func:`max_sigma` gives up (``sigma_max`` None) when no σ down to this fraction of ``sigma_hi`` has a certificate.
SIGMA_FLOOR = 1e-6
#: ``regions="per-agent"`` certificates are re-checked on every firing set up to this N (2^N LMIs), beyond it on
#: their own O(N) LMIs.
VERIFY_ALL_MAX_N = 12
#: Options passed to the solver by name (cvxpy's keyword arguments), per solver.  Empty: on the paper's example
#: Clarabel's defaults were as fast as any setting tried (qdldl instead of faer, one thread, no chordal
#: decomposition, no equilibration, no iterative refinement, tolerances 1e-7), within the machine's noise.
SOLVER_OPTIONS = {}
#: The rate search stops when the two inner points of its golden section give V_inf within this relative distance.
SEARCH_RTOL = 0.01
#: First rate tried (1/s): the search grows or shrinks it by 10 until it brackets the largest feasible rate.
RATE_START = 0.1


@dataclass(eq=False)
class Certificate:
    """The outcome of :func:`certify`: a verified storage function, or why there is none.

    Attributes
    ----------
    status : {"certified", "infeasible", "inconclusive"}
        See :data:`STATUSES`.
    message : str
        One line: what was found.
    strategy : str
        The rule's name.
    sampling_period, sigma, eta, b : float
        The parameters certified.
    delay_bound : float
        d (seconds) as the rule's declaration saw it (Theorem 3's rules).
    rate : float or None
        κ in 1/s: ``λ = 1 − h κ``.
    lam : float or None
        λ of ``V(ξ_{μ+1}) ≤ λ V(ξ_μ) + c``.
    c : float or None
        The constant (from the multipliers and κ_i: the homogenised η).
    V_inf : float or None
        ``c/(1 − λ)``, the ultimate bound of V.
    P : (dim, dim) ndarray or None
        The storage ``V(ξ) = ξᵀPξ`` on the lifted state of :mod:`petlab.lifted`.
    multipliers : (2^N, N) ndarray or None
        ``τ_{S,i}`` (divided by h), one row per firing set of :meth:`LiftedLoop.firing_sets`.
    pair_factor : (N, N) ndarray or None
        ``λ_max(C_ij P⁻¹ C_ijᵀ)``: ``‖x_i − x_j‖² ≤ pair_factor[i, j] · V`` at t_{μ−1}.
    intersample_factor : float or None
        An upper bound of ``λ_max(C_ij(τ) P⁻¹ C_ij(τ)ᵀ)`` over pairs and every τ in [0, h]: the largest
        value on a grid of :data:`INTERSAMPLE_POINTS` points plus a Lipschitz bound of the flow
        between grid points (rigorous, not sampled).
    intersample_grid : float or None
        The largest value on the grid itself.
    pair_bound : float or None
        Ultimate bound on ``max_{i,j} ‖x_i − x_j‖²`` at the samples.
    intersample_bound : float or None
        Ultimate bound on ``max_{i,j} ‖x_i(t) − x_j(t)‖²`` for all t (between samples included).
    margins : dict
        The re-check's margins (``lmi``: smallest ``−λ_max/scale`` over firing sets; ``P``:
        ``λ_min(P)/‖P‖``; ``bound``: smallest ``λ_min(P − C_ijᵀC_ij)/‖P‖``; ``multipliers``:
        smallest τ).
    solve_s : float
        Wall time of the whole search (seconds).
    solves : int
        Number of SDP solves.
    solver : str
        The solver's name.
    loop : LiftedLoop
        The lifted loop certified.
    forms : TriggerForms or None
        The rule's quadratic forms.
    regions : {"all", "per-agent", "local"}
        One LMI per firing set, or the reduced O(N) LMIs of :func:`certify` (``multipliers`` then has
        one row, the same for every firing set, and ``slacks`` holds ``G_1 … G_{N−1}``).
    slacks : (N − 1, dim, dim) or (N, dim, dim) ndarray or None
        The slack matrices of ``regions="per-agent"`` (``G_N = L_0 − Σ G_i``) or ``"local"`` (all N, in ξ;
        the remainder ``L_0 − Σ G_i`` is an LMI of its own).
    """

    status: str
    message: str
    strategy: str
    sampling_period: float
    sigma: float
    eta: float
    b: float
    delay_bound: float = 0.0
    rate: float | None = None
    lam: float | None = None
    c: float | None = None
    V_inf: float | None = None
    P: np.ndarray | None = field(default=None, repr=False)
    multipliers: np.ndarray | None = field(default=None, repr=False)
    pair_factor: np.ndarray | None = field(default=None, repr=False)
    intersample_factor: float | None = None
    intersample_grid: float | None = None
    pair_bound: float | None = None
    intersample_bound: float | None = None
    margins: dict = field(default_factory=dict)
    solve_s: float = 0.0
    solves: int = 0
    solver: str = "CLARABEL"
    loop: LiftedLoop | None = field(default=None, repr=False)
    forms: TriggerForms | None = field(default=None, repr=False)
    regions: str = "all"
    slacks: np.ndarray | None = field(default=None, repr=False)

    @property
    def certified(self) -> bool:
        """Whether the status is "certified"."""
        return self.status == "certified"

    def V(self, xi) -> np.ndarray:
        """``ξᵀPξ`` (the certified storage) of lifted states.

        Parameters
        ----------
        xi : (..., dim) array_like
            Lifted states (:meth:`petlab.lifted.LiftedLoop.coordinates`).

        Returns
        -------
        (...) ndarray
        """
        self._need()
        xi = np.asarray(xi, dtype=float)
        return np.einsum("...a,ab,...b->...", xi, self.P, xi)

    def envelope(self, V1, k) -> np.ndarray:
        """``λ^k V1 + (1 − λ^k) V_inf``: the certified bound on V k steps after a state of storage V1.

        Parameters
        ----------
        V1 : float or array_like
            The storage at the start.
        k : int or array_like
            Steps since the start (≥ 0).

        Returns
        -------
        ndarray
        """
        self._need()
        lk = np.power(self.lam, np.asarray(k, dtype=float))
        return lk * np.asarray(V1, dtype=float) + (1 - lk) * self.V_inf

    def storage_trace(self, result) -> tuple:
        """``V(ξ_μ)`` along a simulated run, and the certified envelope from its first value.

        Parameters
        ----------
        result : SimulationResult
            A run of :func:`petlab.simulate` of the certified rule with ``record="full"`` and
            ``record_models=True`` (the own models ``y_self`` give e⁺).

        Returns
        -------
        mu : (K,) int ndarray
            Instants 1 … K (ξ_μ is the state just after the broadcasts of μ − 1).
        V : (K,) ndarray
            ``V(ξ_μ)``.
        envelope : (K,) ndarray
            ``λ^{μ−1} V(ξ_1) + (1 − λ^{μ−1}) V_inf``.
        """
        self._need()
        if getattr(result, "y_self", None) is None or getattr(result, "x", None) is None:
            raise PetlabValueError("result must be a petlab.simulate run with record='full' and record_models=True")
        xi = self.loop.coordinates(result.x[:-1], result.y_self[:-1])
        V = self.V(xi)
        mu = np.arange(1, len(V) + 1)
        return mu, V, self.envelope(V[0], mu - 1)

    def summary(self) -> dict:
        """The certificate's numbers as plain data (no arrays but the margins).

        Returns
        -------
        dict
        """
        keys = ("status", "message", "strategy", "sampling_period", "sigma", "eta", "b", "delay_bound", "rate", "lam",
                "c", "V_inf", "intersample_factor", "intersample_grid", "pair_bound", "intersample_bound", "solve_s",
                "solves", "solver", "regions")
        return {k: getattr(self, k) for k in keys} | {"margins": dict(self.margins)}

    def _need(self):
        if self.status != "certified":
            raise PetlabValueError(f"the certificate is {self.status!r} ({self.message}); it has no storage function")


# ------------------------------------------------------------------------------------------------
# the LMIs
# ------------------------------------------------------------------------------------------------
_PAIRS = weakref.WeakKeyDictionary()


def _pair_matrices(loop: LiftedLoop) -> list:
    """``(i, j, C_ij)`` for every pair (C_ij = :meth:`LiftedLoop.pair_matrix` at τ = 0), once per loop."""
    if loop not in _PAIRS:
        _PAIRS[loop] = [(i, j, loop.pair_matrix(i, j, 0.0)) for i in range(loop.N) for j in range(i + 1, loop.N)]
    return _PAIRS[loop]


def _sets(loop: LiftedLoop, forms: TriggerForms) -> list:
    return [tuple([True] * loop.N)] if forms.always else loop.firing_sets()


def _mirror(loop: LiftedLoop, forms: TriggerForms):
    """The relabelling i → N−1−i as an orthogonal involution T of ξ, if the graph and the rule are invariant under it.

    Then ``M_{πS} = T M_S T`` and ``Q_{πi} = T Q_i T``, and averaging any solution over T gives one with
    ``TPT = P`` (the LMIs are convex): the search loses nothing by asking P to commute with T, one LMI per
    pair {S, πS} and one pair constraint per pair of pairs.  None when there is no such symmetry.
    """
    N, n = loop.N, loop.n
    R = np.eye(N)[::-1]
    Adj = loop.system.graph.adjacency
    if not np.array_equal(R @ Adj @ R, Adj):
        return None
    nx = loop.nx
    T = np.zeros((loop.dim, loop.dim))
    T[:nx, :nx] = np.kron(loop.W.T @ R @ loop.W, np.eye(n))
    T[nx:, nx:] = np.kron(R, np.eye(n))
    scale = max(1.0, float(np.abs(forms.Q).max()))
    for i in range(N):
        if np.abs(T @ forms.Q[i] @ T - forms.Q[N - 1 - i]).max() > 1e-12 * scale or \
                forms.kappa[i] != forms.kappa[N - 1 - i]:
            return None
    return T


@dataclass(frozen=True)
class _Value:
    value: object


class _Problem:
    """The SDP of one (loop, rule), with the rate κ a cvxpy parameter (compiled once, solved often).

    With ``mirror`` (:func:`_mirror`) P is parametrised on the two eigenspaces of T and only one firing set
    of each pair {S, πS} (and one pair of agents of each mirrored pair) is constrained; :meth:`solve`
    returns the full P and the multipliers of every firing set (the mirrored ones permuted), which the
    re-check then verifies for every firing set.
    """

    def __init__(self, loop: LiftedLoop, forms: TriggerForms, sets: list, solver: str, free=None, mirror=None):
        import cvxpy as cp

        self.loop, self.forms, self.sets, self.solver = loop, forms, sets, solver
        N, dim, h = loop.N, loop.dim, loop.h
        self.mirror = mirror if free is None else None
        if self.mirror is not None:
            w, v = np.linalg.eigh(self.mirror)
            bases = [v[:, w > 0], v[:, w < 0]]
            self._rep = [k for k, S in enumerate(sets) if tuple(S) <= tuple(reversed(S))]
            pairs = [(i, j, C) for i, j, C in _pair_matrices(loop) if (i, j) <= (N - 1 - j, N - 1 - i)]
        else:
            bases = [np.eye(dim)]
            self._rep = list(range(len(sets)))
            pairs = _pair_matrices(loop)
        # P = Σ_k x_k P_k over a basis of the symmetric matrices of the form U Y Uᵀ (U: the bases): every LMI is then
        # one affine expression of x with numeric coefficients (a few cvxpy atoms each: compiled in a fraction of
        # the time the matrix expressions take)
        Pb = []
        for U in bases:
            r = U.shape[1]
            for a_ in range(r):
                for b_ in range(a_, r):
                    E = np.outer(U[:, a_], U[:, b_])
                    Pb.append(E + E.T if a_ != b_ else E)
        Pb = np.array(Pb)
        self._Pbasis = Pb
        x = self._x = cp.Variable(len(Pb))
        self.kappa = cp.Parameter(nonneg=True)
        self.tau = tau = cp.Variable((len(self._rep), N))
        self.c = cp.Variable(nonneg=True)
        self.t = t = cp.Variable(nonneg=True)  # t ≥ trace P ≥ ‖P‖: the margins scale with the storage
        I = np.eye(dim)

        def proj(mats, U):  # (K, dim, dim) → the (r², K) coefficients of Uᵀ·U, r = U.shape[1]
            X = U.T @ mats @ U
            return X.reshape(len(mats), -1).T

        def lmi(expr_of, U):  # expr_of(U) is the vec of Uᵀ L U; the LMI symmetrised
            r = U.shape[1]
            L = cp.reshape(expr_of(U), (r, r), order="C")
            return (L + L.T) / 2, np.eye(r)

        # a firing set or pair that the mirror maps to itself: its LMI commutes with T (the multipliers of such a
        # set may be asked to be mirror-symmetric, by the same averaging), so it splits into the two
        # eigenspaces of T: two LMIs of half the size (exact; the re-check is on the full matrices)
        own = bases if self.mirror is not None else [np.eye(dim)]
        mask = np.ones((len(self._rep), N))
        if free is not None:  # a multiplier left without its sign constraint (the verifier's negative tests)
            mask[free] = 0.0
        # P ⪰ margin·t·I is implied by any P − C_ijᵀC_ij ⪰ margin·t·I (C_ijᵀC_ij ⪰ 0): no LMI of its own
        cons = [np.trace(Pb, axis1=1, axis2=2) @ x <= t, cp.multiply(mask, tau) >= 0]
        for i, j, C in pairs:
            split = self.mirror is not None and (i, j) == (N - 1 - j, N - 1 - i)
            for U in (own if split else [np.eye(dim)]):
                L, Ir = lmi(lambda U: proj(Pb, U) @ x - (U.T @ C.T @ C @ U).ravel(), U)
                cons.append(L >> SOLVER_MARGIN * t * Ir)
        for row, k in enumerate(self._rep):
            S = sets[k]
            split = self.mirror is not None and tuple(S) == tuple(reversed(S))
            D = loop.step_delta(S)
            nD = float(np.linalg.norm(D, 2))
            DPD = D.T @ Pb @ D
            PD = Pb @ D
            core = (DPD + PD + np.transpose(PD, (0, 2, 1))) / h
            sign = np.where(np.array(S, dtype=bool), 1.0, -1.0)
            if not forms.always:
                cons.append(self.c >= -(sign * forms.kappa) @ tau[row])
                if split:
                    cons += [tau[row, i] == tau[row, N - 1 - i] for i in range(N // 2)]
            margin = SOLVER_MARGIN * ((nD ** 2 + 2 * nD) / h * t + self.kappa * t)

            def expr_of(U, core=core, sign=sign, row=row):
                e = proj(core, U) @ x + self.kappa * (proj(Pb, U) @ x)
                if not forms.always:
                    e = e + proj(sign[:, None, None] * forms.Q, U) @ tau[row]
                return e

            for U in (own if split else [np.eye(dim)]):
                L, Ir = lmi(expr_of, U)
                cons.append(L << -margin * Ir)
        objective = self.c if np.any(forms.kappa > 0) else t * 1e-6
        self.problem = cp.Problem(cp.Minimize(objective), cons)
        self.solves = 0

    @property
    def P(self):
        """The storage as a value holder (``.value``: ``Σ_k x_k P_k``, None before a solve)."""
        x = self._x.value
        return _Value(None if x is None else np.einsum("k,kab->ab", x, self._Pbasis))

    def _full_tau(self, tau: np.ndarray) -> np.ndarray:
        """The multipliers of every firing set from those of the constrained ones (mirrored: permuted)."""
        if self.mirror is None:
            return tau
        index = {tuple(self.sets[k]): row for row, k in enumerate(self._rep)}
        out = np.empty((len(self.sets), self.loop.N))
        for k, S in enumerate(self.sets):
            S = tuple(S)
            out[k] = tau[index[S]] if S in index else tau[index[tuple(reversed(S))]][::-1]
        return out

    def solve(self, kappa: float):
        """(status, P, tau) at rate κ; status in {"optimal", "infeasible", "failed: ..."}."""
        import cvxpy as cp

        self.kappa.value = float(kappa)
        self.solves += 1
        try:
            with warnings.catch_warnings():
                warnings.filterwarnings("ignore", message="Solution may be inaccurate", category=UserWarning)
                self.problem.solve(solver=self.solver, **SOLVER_OPTIONS.get(self.solver, {}))
        except cp.error.SolverError as exc:
            return f"failed: {exc}", None, None
        st = self.problem.status
        if st == cp.INFEASIBLE:  # an inaccurate infeasibility is not an answer: "failed" (inconclusive)
            return "infeasible", None, None
        if st in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) and self.P.value is not None:
            tau = self.tau.value if self.tau.value is not None else np.zeros((len(self._rep), self.loop.N))
            return "optimal", np.asarray(self.P.value), self._full_tau(tau)
        return f"failed: solver status {st}", None, None


def _reset_projections(loop: LiftedLoop) -> list:
    """``Π_i``: the diagonal 0/1 projection of ξ on agent i's model error e_i (what agent i's broadcast resets)."""
    out = []
    for i in range(loop.N):
        d = np.zeros(loop.dim)
        d[loop.nx + i * loop.n: loop.nx + (i + 1) * loop.n] = 1.0
        out.append(d)
    return out


def _agent_margin_scale(loop: LiftedLoop) -> float:
    """``(‖Δ‖² + 2‖Δ‖)/h`` with ‖Δ‖ the largest of ``‖M_S − I‖`` over S = ∅, each single agent and all agents."""
    N = loop.N
    sets = [tuple([False] * N), tuple([True] * N)] + [tuple(k == i for k in range(N)) for i in range(N)]
    nD = max(float(np.linalg.norm(loop.step_delta(S), 2)) for S in sets)
    return (nD ** 2 + 2 * nD) / loop.h


class _AgentProblem:
    """The reduced SDP of ``regions="per-agent"``: O(N) LMIs instead of one per firing set (see :func:`certify`).

    Multipliers ``τ_i`` independent of the firing set and a storage whose model-error block is block
    diagonal (``P_{e_i e_j} = 0`` for i ≠ j) make the LMI of the firing set with indicator ``s ∈ {0,1}^N``
    affine in s: ``L(s) = L_0 + Σ_i s_i L_i`` (:func:`_agent_terms`).  Slack matrices with
    ``G_1 + … + G_N = L_0``, ``G_i ⪯ −m I`` and ``G_i + L_i ⪯ −m I`` give ``L(s) = Σ_i (G_i + s_i L_i) ⪯ −Nm I``
    for every s.  V bounds every pair through ``P ⪰ 2 E_xᵀE_x`` (``V ≥ 2‖x̃‖² ≥ ‖x_i − x_j‖²``): one LMI
    instead of N(N − 1)/2.
    """

    regions = "per-agent"

    def __init__(self, loop: LiftedLoop, forms: TriggerForms, solver: str):
        import cvxpy as cp

        self.loop, self.forms, self.solver = loop, forms, solver
        self.sets = loop.firing_sets() if loop.N <= VERIFY_ALL_MAX_N else None
        N, n, nx, dim, h = loop.N, loop.n, loop.nx, loop.dim, loop.h
        Pxx = cp.Variable((nx, nx), symmetric=True)
        Pxe = cp.Variable((nx, N * n))
        blocks = [cp.Variable((n, n), symmetric=True) for _ in range(N)]
        Pee = cp.bmat([[blocks[i] if i == j else np.zeros((n, n)) for j in range(N)] for i in range(N)])
        self.P = P = cp.bmat([[Pxx, Pxe], [Pxe.T, Pee]])
        self.kappa = cp.Parameter(nonneg=True)
        self.tau = tau = cp.Variable(N, nonneg=True)
        self.c = cp.Variable(nonneg=True)
        self.t = t = cp.Variable(nonneg=True)
        I = np.eye(dim)
        Ex = np.zeros((nx, dim))
        Ex[:, :nx] = np.eye(nx)
        m = SOLVER_MARGIN * t * (_agent_margin_scale(loop) + self.kappa)
        L0, Ls = _agent_terms(loop, forms, P, tau, self.kappa, np.eye(dim))
        self.G = [cp.Variable((dim, dim), symmetric=True) for _ in range(N - 1)]
        G = self.G + [L0 - sum(self.G)]
        cons = [cp.trace(P) <= t, P - 2 * Ex.T @ Ex >> SOLVER_MARGIN * t * I,
                self.c >= np.abs(forms.kappa) @ tau]
        for Gi, Li in zip(G, Ls):
            cons += [(Gi + Gi.T) / 2 << -m * I, (Gi + Li + (Gi + Li).T) / 2 << -m * I]
        objective = self.c if np.any(forms.kappa > 0) else t * 1e-6
        self.problem = cp.Problem(cp.Minimize(objective), cons)
        self.solves = 0
        self._slacks = {}

    def solve(self, kappa: float):
        """(status, P, tau) at rate κ (tau one row: the same multipliers for every firing set)."""
        import cvxpy as cp

        self.kappa.value = float(kappa)
        self.solves += 1
        try:
            with warnings.catch_warnings():
                warnings.filterwarnings("ignore", message="Solution may be inaccurate", category=UserWarning)
                self.problem.solve(solver=self.solver, **SOLVER_OPTIONS.get(self.solver, {}))
        except cp.error.SolverError as exc:
            return f"failed: {exc}", None, None
        st = self.problem.status
        if st == cp.INFEASIBLE:
            return "infeasible", None, None
        if st in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) and self.P.value is not None:
            self._slacks[float(kappa)] = np.array([np.asarray(G.value) for G in self.G])
            return "optimal", np.asarray(self.P.value), np.asarray(self.tau.value).reshape(1, -1)
        return f"failed: solver status {st}", None, None

    def slacks(self, kappa: float):
        return self._slacks.get(float(kappa))


def _tree_coordinates(loop: LiftedLoop) -> tuple:
    """An invertible T with ``Tξ`` = the differences ``x_parent − x_v`` along a BFS spanning tree (from agent 1) and the
    model errors, interleaved per agent in BFS order (the edge to v's parent, then e_v), and each new coordinate's
    block (agent position in that order, 0 … 2N − 2).  On a path the lifted maps are banded in these coordinates."""
    N, n, nx = loop.N, loop.n, loop.nx
    Adj = loop.system.graph.adjacency
    order, parent, queue = [0], {0: None}, [0]
    while queue:
        v = queue.pop(0)
        for w in np.flatnonzero(Adj[v]):
            if int(w) not in parent:
                parent[int(w)] = v
                order.append(int(w))
                queue.append(int(w))
    edges = {v: k for k, v in enumerate(order[1:])}
    Dt = np.zeros((N - 1, N))
    for v, k in edges.items():
        Dt[k, parent[v]], Dt[k, v] = 1.0, -1.0
    Tx = np.kron(Dt @ loop.W, np.eye(n))  # d = (Dᵀ ⊗ I) x = (DᵀW ⊗ I) x̃
    rows, block = [], []
    for v in order:  # the edge to v's parent just before e_v: on a path each block couples blocks ≤ 3 away
        if v in edges:
            k = edges[v]
            rows += [np.concatenate([Tx[k * n + r], np.zeros(N * n)]) for r in range(n)]
            block += [len(block) // n] * n
        for r in range(n):
            row = np.zeros(loop.dim)
            row[nx + v * n + r] = 1.0
            rows.append(row)
        block += [len(block) // n] * n
    return np.array(rows), np.array(block)


class _LocalProblem:
    """The reduced SDP of ``regions="local"``: the per-agent LMIs of ``_AgentProblem`` with local structure.

    In the coordinates of :func:`_tree_coordinates` (``P = TᵀP̂T``) the storage ``P̂`` is banded (blocks at
    most :data:`LOCAL_BANDWIDTH` apart in the interleaved order, model-error blocks of different agents zero),
    each ``G_i`` lives on the blocks that ``L_i`` touches, and ``L_0 − Σ G_i`` is a sum of matrices ``H_c`` ⪯ −mI
    on consecutive windows of blocks as wide as ``L_0``'s band: every LMI is small (size independent of N
    on a path), and every firing set's LMI is ``Tᵀ(Σ_c H_c + Σ_i (G_i + s_i L_i))T`` ⪯ 0.  V bounds every pair
    through ``P̂ ⪰ (N − 1) E_dᵀE_d`` (a pair's path in the tree has at most N − 1 edges, so
    ``‖x_i − x_j‖² ≤ (N − 1) Σ_k ‖d_k‖²``).  The solver sees the maps in the new coordinates with the
    rounding residue below 1e-13 of their largest entry dropped; the re-check uses the exact maps in ξ.
    """

    regions = "local"

    def __init__(self, loop: LiftedLoop, forms: TriggerForms, solver: str):
        import cvxpy as cp
        import scipy.sparse as sps

        self.loop, self.forms, self.solver = loop, forms, solver
        self.sets = loop.firing_sets() if loop.N <= VERIFY_ALL_MAX_N else None
        N, n, dim, h = loop.N, loop.n, loop.dim, loop.h
        T, block = _tree_coordinates(loop)
        Ti = np.linalg.inv(T)
        self.T = T

        def chop(X):
            X = np.asarray(X, dtype=float)
            return np.where(np.abs(X) > 1e-13 * max(np.abs(X).max(), 1e-300), X, 0.0)

        D = chop(T @ loop.step_delta(tuple([False] * N)) @ Ti)
        M = np.eye(dim) + D
        Q = [chop(Ti.T @ q @ Ti) for q in forms.Q]
        nb = int(block.max()) + 1
        onehot = np.zeros((dim, nb))
        onehot[np.arange(dim), block] = 1.0

        def bpat(X):  # block pattern of a matrix
            return (onehot.T @ (np.abs(X) > 0) @ onehot) > 0

        e_blocks = [int(block[np.flatnonzero(T[:, loop.nx + i * n])[0]]) for i in range(N)]
        pos = np.arange(nb)
        is_e = np.isin(pos, e_blocks)
        Ppat = (np.abs(pos[:, None] - pos[None, :]) <= LOCAL_BANDWIDTH) & ~(is_e[:, None] & is_e[None, :] &
                                                                             (pos[:, None] != pos[None, :]))
        # P̂ from its free entries (the pattern's upper triangle): P̂ = reshape(B p)
        full = (onehot @ Ppat @ onehot.T) > 0
        iu = [(a, b) for a in range(dim) for b in range(a, dim) if full[a, b]]
        r, c, v = [], [], []
        for k, (a, b) in enumerate(iu):
            r.append(a * dim + b), c.append(k), v.append(1.0)
            if a != b:
                r.append(b * dim + a), c.append(k), v.append(1.0)
        Bm = sps.csc_matrix((v, (r, c)), shape=(dim * dim, len(iu)))
        p = cp.Variable(len(iu))
        Ph = cp.reshape(Bm @ p, (dim, dim), order="C")
        self._p, self._Bm = p, Bm
        self.kappa = cp.Parameter(nonneg=True)
        self.tau = tau = cp.Variable(N, nonneg=True)
        self.c = cp.Variable(nonneg=True)
        self.t = t = cp.Variable(nonneg=True)
        Ds, Ms = sps.csr_matrix(D), sps.csr_matrix(M)
        m = LOCAL_SOLVER_MARGIN * t * (_agent_margin_scale(loop) + self.kappa)
        L0 = (Ds.T @ Ph @ Ds + Ds.T @ Ph + Ph @ Ds) / h + self.kappa * Ph
        L0pat = bpat(np.abs(D).T @ full @ np.abs(D) + full)
        for i in range(N):
            L0 = L0 - tau[i] * Q[i]
            L0pat |= bpat(Q[i])
        d_rows = np.flatnonzero(~np.isin(block, e_blocks))
        Ed = np.zeros((len(d_rows), dim))
        Ed[np.arange(len(d_rows)), d_rows] = 1.0
        cons = [cp.sum(p[[k for k, (a, b) in enumerate(iu) if a == b]]) <= t, self.c >= np.abs(forms.kappa) @ tau]
        # the normalisation on its own band (a sum of windowed LMIs would be cheaper; one LMI of size dim is fine)
        cons.append(Ph - (N - 1) * Ed.T @ Ed >> LOCAL_SOLVER_MARGIN * t * np.eye(dim))
        scatter = 0
        self.G, self._J = [], []
        for i in range(N):
            Pi = np.zeros(dim)
            Pi[block == e_blocks[i]] = 1.0
            Pi = sps.diags(Pi)
            Y = Pi @ Ph + Ph @ Pi - Pi @ Ph @ Pi
            Li = -(Ms.T @ Y @ Ms) / h + 2 * tau[i] * Q[i]
            Ypat = np.zeros((nb, nb), dtype=bool)
            Ypat[e_blocks[i], :] = Ppat[e_blocks[i], :]
            Ypat |= Ypat.T
            Lpat = bpat(np.abs(M).T @ (onehot @ Ypat @ onehot.T) @ np.abs(M)) | bpat(Q[i])
            Jb = np.flatnonzero(Lpat.any(axis=0))
            J = np.flatnonzero(np.isin(block, Jb))
            G = cp.Variable((len(J), len(J)), symmetric=True)
            E = sps.csc_matrix((np.ones(len(J)), (J, np.arange(len(J)))), shape=(dim, len(J)))
            LiJ = Li[J, :][:, J]
            cons += [G << -m * np.eye(len(J)), (G + LiJ + (G + LiJ).T) / 2 << -m * np.eye(len(J))]
            scatter = scatter + E @ G @ E.T
            self.G.append(G)
            self._J.append(J)
        ii, jj = np.nonzero(L0pat)
        w = int(np.max(np.abs(ii - jj))) if len(ii) else 0
        for k in range(max(1, nb - w)):
            Cb = np.arange(k, min(nb, k + w + 1))
            C = np.flatnonzero(np.isin(block, Cb))
            H = cp.Variable((len(C), len(C)), symmetric=True)
            E = sps.csc_matrix((np.ones(len(C)), (C, np.arange(len(C)))), shape=(dim, len(C)))
            cons.append(H << -m * np.eye(len(C)))
            scatter = scatter + E @ H @ E.T
        cover = (onehot @ (L0pat | (np.abs(pos[:, None] - pos[None, :]) <= w)) @ onehot.T) > 0
        rows = np.flatnonzero(cover.ravel())
        Sel = sps.csc_matrix((np.ones(len(rows)), (np.arange(len(rows)), rows)), shape=(len(rows), dim * dim))
        cons.append(Sel @ cp.vec(L0 - scatter, order="C") == 0)
        # every entry outside the windows must vanish in L0 by structure (L0's band is w)
        objective = self.c if np.any(forms.kappa > 0) else t * 1e-6
        self.problem = cp.Problem(cp.Minimize(objective), cons)
        self.solves = 0
        self._slacks = {}

    def solve(self, kappa: float):
        """(status, P, tau) at rate κ, P in the lifted coordinates ξ (``TᵀP̂T``)."""
        import cvxpy as cp

        self.kappa.value = float(kappa)
        self.solves += 1
        try:
            with warnings.catch_warnings():
                warnings.filterwarnings("ignore", message="Solution may be inaccurate", category=UserWarning)
                self.problem.solve(solver=self.solver, **SOLVER_OPTIONS.get(self.solver, {}))
        except cp.error.SolverError as exc:
            return f"failed: {exc}", None, None
        st = self.problem.status
        if st == cp.INFEASIBLE:
            return "infeasible", None, None
        if st in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) and self._p.value is not None:
            dim, T = self.loop.dim, self.T
            Ph = (self._Bm @ self._p.value).reshape(dim, dim)
            Gs = []
            for G, J in zip(self.G, self._J):
                X = np.zeros((dim, dim))
                X[np.ix_(J, J)] = G.value
                Gs.append(T.T @ X @ T)
            self._slacks[float(kappa)] = np.array(Gs)
            return "optimal", T.T @ Ph @ T, np.asarray(self.tau.value).reshape(1, -1)
        return f"failed: solver status {st}", None, None

    def slacks(self, kappa: float):
        return self._slacks.get(float(kappa))


def _agent_terms(loop: LiftedLoop, forms: TriggerForms, P, tau, kappa, I):
    """``L_0`` and ``L_i`` of ``L(s) = L_0 + Σ_i s_i L_i`` (divided by h), for cvxpy expressions or numbers.

    ``M_S = (I − Σ_{i∈S} Π_i) M_∅`` (a broadcast zeroes the model error of its sender), so with
    ``P_{e_i e_j} = 0`` (i ≠ j) ``M_SᵀPM_S = M_∅ᵀ(P − Σ_{i∈S} (Π_iP + PΠ_i − Π_iPΠ_i))M_∅``: with
    ``Δ = M_∅ − I``, ``L_0 = (ΔᵀPΔ + ΔᵀP + PΔ)/h + κP − Σ_i τ_iQ_i`` and
    ``L_i = −M_∅ᵀ(Π_iP + PΠ_i − Π_iPΠ_i)M_∅/h + 2τ_iQ_i``.
    """
    h, N = loop.h, loop.N
    D = loop.step_delta(tuple([False] * N))
    M = np.eye(loop.dim) + D
    L0 = (D.T @ P @ D + D.T @ P + P @ D) / h + kappa * P
    Ls = []
    for i, d in enumerate(_reset_projections(loop)):
        Pi = np.diag(d)
        L0 = L0 - tau[i] * forms.Q[i]
        Ls.append(-(M.T @ (Pi @ P + P @ Pi - Pi @ P @ Pi) @ M) / h + 2 * tau[i] * forms.Q[i])
    return L0, Ls


def _assemble(loop, forms, sets, P, tau, kappa, status_message, solver, t0, solves, regions="all",
              slacks=None) -> Certificate:
    """A certificate from the solver's numbers (P symmetrised, τ clipped at 0, c from the multipliers), verified."""
    P = (np.asarray(P) + np.asarray(P).T) / 2
    tau = np.maximum(np.asarray(tau, dtype=float), 0.0)
    h = loop.h
    if forms.always:
        c_scaled = 0.0
    elif regions in ("per-agent", "local"):  # the worst firing set of constant multipliers: nobody fires (for κ_i ≥ 0)
        c_scaled = float(tau[0] @ np.abs(forms.kappa)) * (1 + C_ROUND_UP)
    else:
        signs = np.where(np.array(sets, dtype=bool), 1.0, -1.0)
        # the smallest c the multipliers admit, rounded up by 1e-12 so that c/h ≥ each set's need in floating point
        c_scaled = float(max(0.0, np.max(-(signs * tau) @ forms.kappa))) * (1 + C_ROUND_UP)
    lam = 1.0 - h * kappa
    cert = Certificate(status="inconclusive", message="", strategy=forms.strategy, sampling_period=h,
                       sigma=forms.sigma, eta=forms.eta, b=forms.b, delay_bound=forms.delay_bound, rate=float(kappa), lam=lam, c=c_scaled * h,
                       V_inf=(c_scaled * h) / (h * kappa), P=P, multipliers=tau, solver=solver, loop=loop, forms=forms,
                       regions=regions, slacks=slacks)
    ver = verify_certificate(cert)
    cert.margins = dict(ver.margins)
    cert.solve_s, cert.solves = time.perf_counter() - t0, solves
    if not ver.ok:
        cert.message = (f"the solver answered ({status_message}) but the floating-point re-check failed: "
                        + "; ".join(ver.failures[:3]))
        return cert
    Pinv = np.linalg.inv(P)
    pf = np.zeros((loop.N, loop.N))
    for i, j, C in _pair_matrices(loop):
        pf[i, j] = pf[j, i] = float(np.linalg.eigvalsh(C @ Pinv @ C.T)[-1])
    cert.intersample_grid, rho = _intersample_factor(loop, P)
    cert.pair_factor, cert.intersample_factor = pf, rho
    cert.pair_bound = float(pf.max() * cert.V_inf)
    cert.intersample_bound = float(rho * cert.V_inf)
    cert.status = "certified"
    cert.message = (f"certified: V(ξ⁺) ≤ λV(ξ) + c with λ = 1 − h·{kappa:.4g}, V_inf = {cert.V_inf:.4g}, ultimate "
                    f"max ‖x_i − x_j‖ ≤ {math.sqrt(cert.intersample_bound):.4g} (between samples included); "
                    f"smallest LMI margin {cert.margins['lmi']:.2g}")
    return cert


def verify_certificate(cert: Certificate) -> Verification:
    """Re-check every inequality of a certificate in floating point with its own numbers.

    For every firing set S of the rule: ``λ_max(L_S) ≤ −VERIFY_RTOL · scale_S`` with
    ``L_S = (Δ_SᵀPΔ_S + Δ_SᵀP + PΔ_S)/h + κP + Σ_{i∈S} τ_{S,i}Q_i − Σ_{i∉S} τ_{S,i}Q_i`` and
    ``scale_S`` the sum of the norms of its terms; ``c ≥ Σ_{i∉S} τκ_i − Σ_{i∈S} τκ_i``; every
    ``τ ≥ 0``; ``P ≻ 0`` and ``P − C_ijᵀC_ij ≻ 0`` for every pair, with margin VERIFY_RTOL·‖P‖.

    Parameters
    ----------
    cert : Certificate
        A certificate with ``P``, ``multipliers``, ``rate`` and ``c`` (any status).

    Returns
    -------
    Verification
    """
    from .delayed import DelayedCertificate, verify_delayed

    if isinstance(cert, DelayedCertificate):
        return verify_delayed(cert)
    if not isinstance(cert, Certificate):
        raise PetlabTypeError(f"cert must be a petlab.Certificate; got {type(cert).__name__}")
    if cert.P is None or cert.loop is None or cert.forms is None or cert.rate is None:
        return Verification(False, {}, ("the certificate has no storage function to check",))
    loop, forms, P, tau, kappa = cert.loop, cert.forms, cert.P, cert.multipliers, cert.rate
    h, dim = loop.h, loop.dim
    sets = _sets(loop, forms)
    failures = []
    if P.shape != (dim, dim) or not np.all(np.isfinite(P)) or not np.array_equal(P, P.T):
        return Verification(False, {}, (f"P must be a finite symmetric ({dim}, {dim}) matrix",))
    per_agent = cert.regions in ("per-agent", "local") and not forms.always
    rows = 1 if per_agent else len(sets)
    if tau is None or tau.shape != (rows, loop.N):
        return Verification(False, {}, (f"the multipliers must have shape ({rows}, {loop.N}): one row per "
                                        "firing set" + (" (regions='per-agent': one for all)" if per_agent else ""),))
    if np.any(tau < 0) or not np.all(np.isfinite(tau)):
        failures.append(f"a multiplier is negative or not finite (smallest {tau.min():.3g})")
    nP = float(np.linalg.norm(P, 2))
    lmi_margin = np.inf
    c_scaled = cert.c / h
    if per_agent:
        if loop.N > VERIFY_ALL_MAX_N:
            return _verify_per_agent(cert, failures)
        tau = np.repeat(tau, len(sets), axis=0)  # the same multipliers for every firing set, each LMI re-checked
    for k, S in enumerate(sets):
        D = loop.step_delta(S)
        core = (D.T @ P @ D + D.T @ P + P @ D) / h
        L = core + kappa * P
        scale = float(np.linalg.norm(core, 2) + kappa * nP)
        need = 0.0
        if not forms.always:
            for i in range(loop.N):
                sign = 1.0 if S[i] else -1.0
                L = L + sign * tau[k, i] * forms.Q[i]
                scale += abs(tau[k, i]) * float(np.linalg.norm(forms.Q[i], 2))
                need -= sign * tau[k, i] * forms.kappa[i]
        L = (L + L.T) / 2
        top = float(np.linalg.eigvalsh(L)[-1])
        m = -top / scale
        lmi_margin = min(lmi_margin, m)
        if m < VERIFY_RTOL:
            failures.append(f"firing set {_set_name(S)}: largest eigenvalue {top:.3g} > −{VERIFY_RTOL:g}·{scale:.3g}")
        if c_scaled < need:
            failures.append(f"firing set {_set_name(S)}: c/h = {c_scaled:.6g} < {need:.6g} (the homogenised constant)")
    pmin, bmin = _storage_checks(loop, P, failures)
    margins = {"lmi": float(lmi_margin), "P": pmin, "bound": float(bmin), "multipliers": float(tau.min()),
               "required": VERIFY_RTOL}
    return Verification(not failures, margins, tuple(failures))


def _storage_checks(loop: LiftedLoop, P: np.ndarray, failures: list) -> tuple:
    """``λ_min(P)/‖P‖`` and the smallest ``λ_min(P − C_ijᵀC_ij)/‖P‖``, each ≥ VERIFY_RTOL or a failure line."""
    nP = float(np.linalg.norm(P, 2))
    pmin = float(np.linalg.eigvalsh(P)[0]) / nP
    if pmin < VERIFY_RTOL:
        failures.append(f"P is not positive definite with margin (λ_min/‖P‖ = {pmin:.3g})")
    bmin = np.inf
    for i, j, C in _pair_matrices(loop):
        bmin = min(bmin, float(np.linalg.eigvalsh(P - C.T @ C)[0]) / nP)
    if bmin < VERIFY_RTOL:
        failures.append(f"P − C_ijᵀC_ij is not positive definite with margin ({bmin:.3g}): V does not bound "
                        "the pairwise disagreement")
    return pmin, float(bmin)


def _verify_per_agent(cert: Certificate, failures: list) -> Verification:
    """The re-check of a ``regions="per-agent"`` certificate on its own 2N LMIs (N > VERIFY_ALL_MAX_N).

    Checks, in floating point with the certificate's numbers: ``P_{e_ie_j} = 0`` exactly for i ≠ j (what
    makes the LMI affine in the firing set); with ``G_N = L_0 − Σ_{i<N} G_i`` ("per-agent") or the remainder
    ``R = L_0 − Σ_i G_i`` ("local") and ``L_0``, ``L_i`` of :func:`_agent_terms`, every firing set's LMI
    ``L(s) = [R +] Σ_i (G_i + s_i L_i)`` has ``λ_max ≤ Σ_i max(λ_max(G_i), λ_max(G_i + L_i)) [+ λ_max(R)]``,
    which must be ≤ −VERIFY_RTOL·scale (scale: the norms of every term; a "local" slack lives on a few
    blocks, so its own λ_max is 0 and the margin comes from the remainder); and ``c/h ≥ Σ_i τ_i|κ_i|``
    (the worst firing set).
    """
    loop, forms, P, kappa = cert.loop, cert.forms, cert.P, cert.rate
    N, n, nx, h = loop.N, loop.n, loop.nx, loop.h
    tau = cert.multipliers[0]
    for i in range(N):
        for j in range(N):
            if i != j and np.any(P[nx + i * n: nx + (i + 1) * n, nx + j * n: nx + (j + 1) * n] != 0):
                failures.append(f"P couples the model errors of agents {i + 1} and {j + 1}: the per-agent LMIs do "
                                "not cover every firing set")
                break
    G = cert.slacks
    k = N if cert.regions == "local" else N - 1
    if G is None or np.shape(G) != (k, loop.dim, loop.dim) or not np.all(np.isfinite(G)):
        failures.append(f"the slack matrices must be a finite ({k}, {loop.dim}, {loop.dim}) array")
        return Verification(False, {}, tuple(failures))
    L0, Ls = _agent_terms(loop, forms, P, tau, kappa, np.eye(loop.dim))
    G = list(G) + [L0 - np.sum(G, axis=0)]  # "local": the remainder, an LMI of its own; else G_N
    nP = float(np.linalg.norm(P, 2))
    D = loop.step_delta(tuple([False] * N))
    scale = float(np.linalg.norm((D.T @ P @ D + D.T @ P + P @ D) / h, 2)) + kappa * nP + sum(
        t * float(np.linalg.norm(Q, 2)) for t, Q in zip(tau, forms.Q))
    pieces = []  # L(s) ⪯ (Σ_i max(λ_max(G_i), λ_max(G_i + L_i)) [+ λ_max(remainder)]) I for every firing set s
    for i in range(N):
        scale += float(np.linalg.norm(Ls[i], 2)) + float(np.linalg.norm(G[i], 2))
        tops = [float(np.linalg.eigvalsh((X + X.T) / 2)[-1]) for X in (G[i], G[i] + Ls[i])]
        pieces.append((max(tops), f"agent {i + 1} (G_i, G_i + L_i: {tops[0]:.3g}, {tops[1]:.3g})"))
    if len(G) > N:  # "local": the remainder L_0 − Σ_i G_i
        scale += float(np.linalg.norm(G[N], 2))
        pieces.append((float(np.linalg.eigvalsh((G[N] + G[N].T) / 2)[-1]), "the remainder L_0 − Σ G_i"))
    total = sum(p for p, _ in pieces)
    lmi_margin = -total / scale
    if lmi_margin < VERIFY_RTOL:
        worst = max(pieces)
        failures.append(f"the per-agent LMIs: their largest eigenvalues sum to {total:.3g} > −{VERIFY_RTOL:g}·"
                        f"{scale:.3g} (the largest: {worst[1]}, {worst[0]:.3g})")
    need = float(tau @ np.abs(forms.kappa))
    if cert.c / h < need:
        failures.append(f"c/h = {cert.c / h:.6g} < {need:.6g} (the homogenised constant of the worst firing set)")
    pmin, bmin = _storage_checks(loop, P, failures)
    margins = {"lmi": float(lmi_margin), "P": pmin, "bound": bmin, "multipliers": float(tau.min()),
               "required": VERIFY_RTOL}
    return Verification(not failures, margins, tuple(failures))


def _set_name(S) -> str:
    fired = [str(i + 1) for i, s in enumerate(S) if s]
    return "{" + ",".join(fired) + "}"


# ------------------------------------------------------------------------------------------------
# the search
# ------------------------------------------------------------------------------------------------
def _validated(system, strategy, sampling_period, sigma, eta, b, delays, solver, delay_bound=0.0):
    from .consensus import MultiAgentSystem

    if not isinstance(system, MultiAgentSystem):
        raise PetlabTypeError(f"system must be a petlab.MultiAgentSystem; got {type(system).__name__}")
    solver = as_choice("solver", solver, ("CLARABEL", "SCS"))
    loop = lifted_loop(system, sampling_period)
    forms = trigger_forms(loop, strategy, sigma=sigma, eta=eta, b=b, delay_bound=delay_bound)
    return loop, forms, solver


def _no_delays(delays) -> bool:
    return delays is None or (np.ndim(delays) == 0 and isinstance(delays, (int, float)) and delays == 0)


def certify(system, strategy="theorem2", *, sampling_period: float, sigma: float = 0.5, eta: float = 0.0,
            b: float = 1.0, delay_bound: float = 0.0, delays=None, rate: float | None = None,
            solver: str = "CLARABEL", regions: str = "all") -> Certificate:
    """Search, solve and verify a certificate of practical consensus for ``strategy`` (S-procedure LMIs).

    The LMIs of the module notes, one per firing set, on the exact sampled loop of
    :func:`petlab.lifted.lifted_loop` (eq:agents, eq:models, eq:newinputs) with the rule's event
    condition (eq:DecCond) as quadratic forms (:func:`petlab.lifted.trigger_forms`).  Unless ``rate``
    is given, the largest feasible rate is found by bisection and then the rate with the smallest
    ``V_inf`` by a golden-section search; the result is re-checked in floating point
    (:func:`verify_certificate`) before it is returned as certified.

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
        :func:`petlab.delayed.delay_set`; d alone: every delay in [0, d]), and the answer is a
        :class:`petlab.delayed.DelayedCertificate` of :func:`petlab.delayed.certify_delayed`: the rule
        needs a dead time of at least the longest delay in steps (``"theorem3-state:dead_time=7"``).
    rate : float, optional
        Fix κ (1/s, λ = 1 − hκ) instead of searching it.
    solver : {"CLARABEL", "SCS"}
        The SDP solver (named; its status is checked).
    regions : {"all", "per-agent", "local"}
        ``"all"``: one LMI per firing set (2^N, halved by the mirror symmetry), one multiplier per agent
        and firing set.  ``"per-agent"``: the reduced O(N) LMIs of ``_AgentProblem`` (a sufficient
        condition for all 2^N LMIs, so never less conservative): multipliers independent of the firing set
        (``τ_{S,i} = τ_i``), a storage whose model-error block is block diagonal, and slack matrices.
        Soundness: with ``s ∈ {0,1}^N`` the indicator of S, ``M_S = (I − Σ_{i∈S} Π_i) M_∅`` (Π_i: the
        projection on e_i, which a broadcast of i zeroes), so ``P_{e_ie_j} = 0`` (i ≠ j) makes ``M_SᵀPM_S``
        and the whole LMI affine in s, ``L(s) = L_0 + Σ_i s_i L_i`` (the products ``s_i s_j`` only meet
        ``Π_iPΠ_j = 0``, and ``s_i² = s_i``).  If ``L_0 = Σ_i G_i`` with ``G_i ⪯ −mI`` and
        ``G_i + L_i ⪯ −mI`` then for every s ``L(s) = Σ_i (G_i + s_i L_i)`` is a sum of N matrices each
        ⪯ −mI, so every firing set's LMI holds; the constant is the worst case over S,
        ``c ≥ Σ_i τ_i|κ_i|``.  The floating-point re-check (:func:`verify_certificate`) evaluates the
        full LMI of every firing set when N ≤ :data:`VERIFY_ALL_MAX_N`, and beyond that the 2N LMIs
        ``G_i``, ``G_i + L_i`` themselves (with ``G_N = L_0 − Σ_{i<N} G_i`` formed in floating point and
        L_0, L_i from the loop's maps), each with the margin VERIFY_RTOL.  ``"local"``: the same condition
        with more structure (``_LocalProblem``: a banded storage in spanning-tree coordinates, each
        ``G_i`` on the blocks ``L_i`` touches, the remainder ``L_0 − Σ G_i`` a sum of windowed LMIs), so that
        every LMI has a size independent of N on a path; re-checked as "per-agent" (the remainder as an LMI
        of its own).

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
    if not _no_delays(delays):
        from .delayed import certify_delayed

        if as_choice("regions", regions, REGIONS) != "all":
            raise PetlabValueError("regions: the certificate with delays (petlab.delayed) enumerates its modes and "
                                   "transitions; regions='all' only")
        return certify_delayed(system, strategy, sampling_period=sampling_period, delays=delays, sigma=sigma, eta=eta,
                               b=b, delay_bound=delay_bound or None, rate=rate, solver=solver)
    t0 = time.perf_counter()
    loop, forms, solver = _validated(system, strategy, sampling_period, sigma, eta, b, delays, solver, delay_bound)
    if rate is not None:
        rate = as_scalar("rate", rate, low=0, low_open=True, high=1.0 / loop.h, high_open=True)
    regions = as_choice("regions", regions, REGIONS)
    prob = _make_problem(loop, forms, solver, regions)
    if rate is not None:
        return _finish(prob, rate, t0)
    return _search(prob, t0)


def _make_problem(loop: LiftedLoop, forms: TriggerForms, solver: str, regions: str = "all"):
    """The SDP of ``regions`` (a rule that always broadcasts has one firing set: "all" is already one LMI)."""
    if regions == "per-agent" and not forms.always:
        return _AgentProblem(loop, forms, solver)
    if regions == "local" and not forms.always:
        return _LocalProblem(loop, forms, solver)
    return _Problem(loop, forms, _sets(loop, forms), solver, mirror=_mirror(loop, forms))


def _finish(prob: _Problem, kappa: float, t0: float, found=None) -> Certificate:
    loop, forms = prob.loop, prob.forms
    status, P, tau = found if found is not None else prob.solve(kappa)
    if status != "optimal":
        st = "infeasible" if status == "infeasible" else "inconclusive"
        msg = (f"the LMIs have no solution at rate {kappa:.4g} 1/s (λ = 1 − h·rate)" if st == "infeasible"
               else f"the solver did not answer at rate {kappa:.4g} 1/s ({status})")
        return Certificate(status=st, message=msg, strategy=forms.strategy, sampling_period=loop.h, sigma=forms.sigma,
                           eta=forms.eta, b=forms.b, delay_bound=forms.delay_bound, rate=kappa, solve_s=time.perf_counter() - t0, solves=prob.solves,
                           solver=prob.solver, loop=loop, forms=forms)
    regions = getattr(prob, "regions", "all")
    return _assemble(loop, forms, prob.sets, P, tau, kappa, status, prob.solver, t0, prob.solves, regions=regions,
                     slacks=prob.slacks(kappa) if regions in ("per-agent", "local") else None)


def _search(prob: _Problem, t0: float, bisection_steps: int = 4, golden_steps: int = 8) -> Certificate:
    """The rate κ: bracket the largest feasible rate, then (η > 0) the smallest ``V_inf`` by a golden section.

    Feasibility is monotone in κ (κP enters with P ≻ 0, so a solution at κ is one at every smaller rate).
    From :data:`RATE_START` the rate is multiplied by 10 while feasible (up to λ = 1/2); if the start is
    infeasible, :data:`RATE_FLOOR` is solved next (infeasible there is the answer "infeasible": two solves)
    and multiplied by 10 while feasible below the start.  With η > 0,
    ``V_inf = c/(hκ)`` falls like 1/κ where c hardly moves and rises where c grows near the largest rate:
    a golden-section search in log κ on the bracket (infeasible rates count as +∞) stops when its two
    inner points agree within :data:`SEARCH_RTOL` (or after ``golden_steps``); if the best point is the
    bracket's low end the decade below is searched the same way.  Without η (V_inf = 0) the largest
    feasible rate is bisected (``bisection_steps``, in log κ).  The certificate is the best rate solved.
    """
    loop, forms = prob.loop, prob.forms
    results = {}

    def at(kk):
        if kk not in results:
            results[kk] = prob.solve(kk)
        return results[kk]

    cap = 0.5 / loop.h
    k = min(RATE_START, cap)
    if at(k)[0] == "optimal":
        lo, hi = k, None
        while hi is None:  # grow until infeasible (or λ = 1/2)
            if lo >= cap:
                hi = lo
                break
            k = min(10 * lo, cap)
            if at(k)[0] == "optimal":
                lo = k
            else:
                hi = k
    else:  # the floor decides whether there is a certificate at all; then grow from it below the start
        hi = k
        r = at(RATE_FLOOR)
        if r[0] != "optimal":
            cert = _finish(prob, RATE_FLOOR, t0, r)
            if r[0] == "infeasible":
                cert.message = (f"infeasible: the LMIs have no solution for any decay rate ≥ {RATE_FLOOR:g} 1/s "
                                "(no quadratic storage on the lifted state with these multipliers; this method "
                                "cannot certify the rule, which is not a proof that it diverges)")
            return cert
        lo = RATE_FLOOR
        while 10 * lo < hi and at(10 * lo)[0] == "optimal":
            lo = 10 * lo
        if 10 * lo < hi:
            hi = 10 * lo
    if not np.any(forms.kappa > 0):  # V_inf = 0: the largest rate
        for _ in range(bisection_steps if hi > lo else 0):
            mid = math.sqrt(lo * hi)
            lo, hi = (mid, hi) if at(mid)[0] == "optimal" else (lo, mid)
        return _finish(prob, lo, t0, results[lo])

    def vinf(x):
        kk = math.exp(x)
        return _vinf_of(prob, at(kk), kk)

    def golden(a, b):
        g = (math.sqrt(5) - 1) / 2
        x1, x2 = b - g * (b - a), a + g * (b - a)
        f1, f2 = vinf(x1), vinf(x2)
        for _ in range(golden_steps):
            if math.isfinite(f1) and math.isfinite(f2) and abs(f1 - f2) <= SEARCH_RTOL * min(f1, f2):
                break
            if f1 < f2:
                b, x2, f2 = x2, x1, f1
                x1 = b - g * (b - a)
                f1 = vinf(x1)
            else:
                a, x1, f1 = x1, x2, f2
                x2 = a + g * (b - a)
                f2 = vinf(x2)

    def best():
        cands = {kk: _vinf_of(prob, r, kk) for kk, r in results.items() if r[0] == "optimal"}
        return min(cands, key=cands.get)

    if hi > lo:
        golden(math.log(lo), math.log(hi))
    if best() == lo and lo > RATE_FLOOR:  # the smallest bound may lie below the bracket
        golden(math.log(max(lo / 10, RATE_FLOOR)), math.log(lo))
    kbest = best()
    return _finish(prob, kbest, t0, results[kbest])


def _vinf_of(prob: _Problem, r, kk: float) -> float:
    """V_inf = c/(1 − λ) of a solve (from its multipliers, as the certificate computes c)."""
    if r[0] != "optimal":
        return math.inf
    tau = np.maximum(r[2], 0.0)
    if getattr(prob, "regions", "all") in ("per-agent", "local"):
        return float(tau[0] @ np.abs(prob.forms.kappa)) / kk
    signs = np.where(np.array(prob.sets, dtype=bool), 1.0, -1.0)
    return float(max(0.0, np.max(-(signs * tau) @ prob.forms.kappa))) / kk


# ------------------------------------------------------------------------------------------------
# max_sigma
# ------------------------------------------------------------------------------------------------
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
    certificate: Certificate
    bracket: tuple
    evaluations: list
    solve_s: float


def max_sigma(system, strategy="theorem2", *, sampling_period: float, eta: float = 0.0, b: float = 1.0,
              delay_bound: float = 0.0, delays=None, sigma_hi: float = 1.0, tol: float = 1e-3,
              solver: str = "CLARABEL", regions: str = "all") -> SigmaSearch:
    """The largest σ of the rule's threshold (eq:DecCond) for which :func:`certify` returns a certificate.

    Bisection on σ in ``(0, sigma_hi)``: each σ is tested at the rate :data:`RATE_FLOOR` (a
    certificate exists iff the LMIs are feasible for some rate ≥ the floor) and verified; the
    certificate at the final σ is then searched in full (rate and bound).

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
        As in :func:`certify` (with delays each σ is one solve of :func:`petlab.delayed.certify_delayed`
        at the floor rate: minutes for two agents and p = 7).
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
    """
    t0 = time.perf_counter()
    sigma_hi = as_scalar("sigma_hi", sigma_hi, low=0, low_open=True)
    tol = as_scalar("tol", tol, low=0, high=1, low_open=True, high_open=True)
    regions = as_choice("regions", regions, REGIONS)
    evals = []

    def test(s):
        if not _no_delays(delays):  # petlab.delayed, at the floor rate (one compiled problem per σ)
            cert = certify(system, strategy, sampling_period=sampling_period, sigma=s, eta=eta, b=b,
                           delay_bound=delay_bound, delays=delays, rate=RATE_FLOOR, solver=solver)
            evals.append((s, cert.status))
            return cert
        loop, forms, slv = _validated(system, strategy, sampling_period, s, eta, b, delays, solver, delay_bound)
        prob = _make_problem(loop, forms, slv, regions)
        cert = _finish(prob, RATE_FLOOR, time.perf_counter())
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
    final = certify(system, strategy, sampling_period=sampling_period, sigma=lo, eta=eta, b=b,
                    delay_bound=delay_bound, delays=delays, solver=solver, regions=regions)
    if not final.certified:  # the full search failed where the floor rate passed: keep the verified floor one
        final = lo_cert
    return SigmaSearch(lo, final, (lo, hi), evals, time.perf_counter() - t0)


# ------------------------------------------------------------------------------------------------
# the attack
# ------------------------------------------------------------------------------------------------
def _initial_states(cert: Certificate, runs: int, rng) -> list:
    """(kind, x̃(0)) pairs: the eigenvectors of P's disagreement block, then random directions."""
    loop = cert.loop
    nx = loop.nx
    Pxx = cert.P[:nx, :nx]
    w, v = np.linalg.eigh(Pxx)
    out = [(f"eig{k}", v[:, k]) for k in range(nx)] + [(f"-eig{k}", -v[:, k]) for k in range(nx)]
    while len(out) < runs:
        out.append(("random", rng.normal(size=nx)))
    return out[:runs]


def attack_certificate(cert: Certificate, *, runs: int = 48, steps: int | None = None, seed: int = 0,
                       sizes=(1e-2, 1.0, 1e2), substeps: int = 8) -> AttackReport:
    """Try to break a certificate by simulation: V under the envelope at every instant, pairs between samples.

    Runs of the fast kernel (:func:`petlab.simulate_batch`, the rule and parameters of the
    certificate; a certificate with η = 0 is simulated with η = 1e-300, as the simulator needs η > 0) from initial disagreements along the eigenvectors of P's disagreement block (both
    signs) and random directions, each scaled to ``V(ξ_1) = size · V_inf`` (``size · 1`` when
    ``V_inf = 0``) for every size.  At every instant μ ≥ 1, ``V(ξ_μ)`` is compared with
    ``λ^{μ−1} V(ξ_1) + (1 − λ^{μ−1}) V_inf``, and between t_{μ−1} and t_μ every pairwise
    ``‖x_i − x_j‖²`` (exact flow, ``substeps`` points) with the certified factor times the envelope.

    Parameters
    ----------
    cert : Certificate
        A certified certificate.
    runs : int
        Initial directions (each simulated at every size).
    steps : int, optional
        Sampling periods per run; default ``min(4000, ⌈3/(h·rate)⌉)``.
    seed : int
        Seed of the random directions.
    sizes : sequence of float
        ``V(ξ_1)/V_inf`` of the initial states.
    substeps : int
        Points per period of the between-samples check.

    Returns
    -------
    AttackReport
    """
    from .delayed import DelayedCertificate, attack_delayed
    from .simulate import simulate_batch
    from .system import intersample_matrices

    if isinstance(cert, DelayedCertificate):  # the delay sequences are part of the attack (petlab.delayed)
        return attack_delayed(cert, starts=max(1, runs // 6), steps=steps, sizes=sizes, substeps=substeps)
    if not isinstance(cert, Certificate):
        raise PetlabTypeError(f"cert must be a petlab.Certificate; got {type(cert).__name__}")
    cert._need()
    runs = as_int("runs", runs, low=1)
    seed = as_int("seed", seed, low=0)
    substeps = as_int("substeps", substeps, low=1)
    loop, h = cert.loop, cert.sampling_period
    if steps is None:
        steps = int(min(4000, math.ceil(3.0 / (h * cert.rate))))
    steps = as_int("steps", steps, low=2)
    rng = np.random.default_rng(seed)
    N, n, nx = loop.N, loop.n, loop.nx
    Wn = np.kron(loop.W, np.eye(n))
    starts = _initial_states(cert, runs, rng)
    x0s, kinds = [], []
    unit = cert.V_inf if cert.V_inf > 0 else 1.0
    for size in sizes:
        for kind, d in starts:
            xt = d * math.sqrt(size * unit / float(d @ cert.P[:nx, :nx] @ d))
            x0s.append((Wn @ xt).reshape(N, n))
            kinds.append((kind, size))
    sys = loop.system
    taus = np.linspace(0.0, h, substeps + 1)[1:-1]
    flows = [intersample_matrices(sys.A, sys.B, t) for t in taus]
    Pinv = np.linalg.inv(cert.P)
    fac = [max(float(np.linalg.eigvalsh(C @ Pinv @ C.T)[-1]) for C in
               (loop.pair_matrix(i, j, t) for i in range(N) for j in range(i + 1, N))) for t in taus]
    worst = {"ratio": -np.inf}
    max_pair = 0.0
    batch = 16
    for start in range(0, len(x0s), batch):
        xs = np.array(x0s[start:start + batch])
        ens = simulate_batch(sys, xs, sampling_period=h, horizon=steps * h, strategy=cert.forms.rule,
                             eta=max(cert.eta, 1e-300), sigma=cert.sigma, b=cert.b, delay_bound=cert.delay_bound,
                             record="full",
                             record_models=True, allow_unstable=True)
        xi = loop.coordinates(ens.x[:, :-1], ens.y_self[:, :-1])  # ξ_μ for μ = 1 … steps
        V = cert.V(xi)
        k = np.arange(V.shape[1])
        env = cert.envelope(V[:, :1], k[None, :])
        ratio = V[:, 1:] / env[:, 1:]  # μ ≥ 2 (at μ = 1 the envelope is V itself)
        r, m = np.unravel_index(int(np.argmax(ratio)), ratio.shape)
        if ratio[r, m] > worst["ratio"]:
            worst = {"ratio": float(ratio[r, m]), "start": kinds[start + r][0], "size": kinds[start + r][1],
                     "mu": int(m + 2)}
        # between samples: x(t_{μ−1} + τ) = e^{Aτ} x(t_{μ−1}) + Γ(τ) u(t_{μ−1})
        xprev, u = ens.x[:, :-1], ens.u[:, :steps]
        for (Phi, Gt), f in zip(flows, fac):
            xt = np.einsum("ab,rmib->rmia", Phi, xprev) + np.einsum("ab,rmib->rmia", Gt, u)
            d = xt[:, :, :, None, :] - xt[:, :, None, :, :]
            pair = np.max(np.sum(d * d, axis=-1), axis=(-1, -2))
            max_pair = max(max_pair, float(np.max(pair / (f * env))))
        d = ens.x[:, :-1, :, None, :] - ens.x[:, :-1, None, :, :]
        pair = np.max(np.sum(d * d, axis=-1), axis=(-1, -2))
        max_pair = max(max_pair, float(np.max(pair / (cert.pair_factor.max() * env))))
    held = worst["ratio"] <= 1 + 1e-9 and max_pair <= 1 + 1e-9
    return AttackReport(runs=len(x0s), steps=steps, max_ratio=worst["ratio"], max_pair_ratio=max_pair, worst=worst,
                        held=bool(held))
