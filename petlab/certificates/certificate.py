"""The outcome of a certificate search: a verified storage function and its bounds, or why there is none.

:class:`Certificate` is the one record of every kind; :class:`DelayedCertificate` extends it with the delay
set, the dead time and one storage per mode.  Both carry the problem kind that produced them
(:mod:`petlab.certificates.problems`), which knows the inequalities the re-check evaluates
(:func:`petlab.certificates.verify_certificate`) and the modes a run passes through.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .._validate import PetlabValueError
from .sdp import INTERSAMPLE_POINTS

__all__ = ["Certificate", "DelayedCertificate", "intersample_factor"]


def intersample_factor(loop, P: np.ndarray, selection: np.ndarray | None = None, *,
                       points: int = INTERSAMPLE_POINTS) -> tuple:
    """The pairwise factors at the samples and ``max_{τ∈[0,h]} max_{i<j} ‖C_ij(τ) T P^{-1/2}‖²`` bounded from above
    (not only sampled), of one storage or a stack of storages on the same coordinates (the largest over the stack).

    ``f_ij = λ_max(C_ij(0) T P⁻¹ Tᵀ C_ijᵀ)`` gives ``‖x_i − x_j‖² ≤ f_ij V`` at the samples.  Between them: on a grid
    of ``points`` instants the largest value is evaluated exactly; every τ lies within ``δ = h/(2(K−1))`` of a grid
    point and ``‖dC_ij/dτ T P^{-1/2}‖ ≤ √2 e^{‖A‖h} (‖A‖ ‖X T P^{-1/2}‖ + ‖B‖ ‖U T P^{-1/2}‖)`` (X, U: ``x(t_{μ−1})``
    and ``u(t_{μ−1})`` from ξ; the flow of eq:agents), so ``(√grid max + δ · that)²`` bounds the whole period (each
    storage with its own grid maximum and slope; the largest over the stack).
    Each ``‖M P^{-1/2}‖²`` is ``λ_max(Yᵀ Y)`` with ``Y = L⁻¹Mᵀ`` and ``P = LLᵀ`` (one Cholesky factor per storage).
    The one implementation of these bounds: the exact enumeration calls it per mode, the decomposed method per
    batch of modes (:func:`petlab.certificates.product.pair_factors`).

    Parameters
    ----------
    loop : Loop
        The lifted loop.
    P : (k, k) or (M, k, k) ndarray
        A storage, or a stack of storages, positive definite.
    selection : (dim, k) ndarray, optional
        ``T_m``: the coordinates of ξ the storages are on (default all).
    points : int
        Grid points of [0, h] (at least 2).

    Returns
    -------
    pair_factor : (N, N) ndarray
        ``f_ij`` (the largest over the stack), zero on the diagonal.
    grid : float
        The largest value on the grid.
    bound : float
        The bound over the whole period.
    """
    P = np.asarray(P, dtype=float)
    P = P[None] if P.ndim == 2 else P
    N, n, h = loop.N, loop.n, loop.h
    Lc = np.linalg.cholesky(P)

    def inv_sq(M):  # M T P⁻¹ Tᵀ Mᵀ of every storage, through L⁻¹ (M T)ᵀ
        MT = M if selection is None else M @ selection
        Y = np.linalg.solve(Lc, np.broadcast_to(MT.T, (len(P),) + MT.T.shape))
        return np.transpose(Y, (0, 2, 1)) @ Y

    pairs = [(i, k) for i in range(N) for k in range(i + 1, N)]
    Dp = np.zeros((len(pairs), n, N * n))  # x_i − x_k of every pair, from the agents' states
    for q, (i, k) in enumerate(pairs):
        Dp[q][:, i * n:(i + 1) * n], Dp[q][:, k * n:(k + 1) * n] = np.eye(n), -np.eye(n)
    pf, grid = np.zeros((N, N)), np.zeros(len(P))
    for q_t, tau in enumerate(np.linspace(0.0, h, points)):
        G = np.einsum("qab,kbc,qdc->kqad", Dp, inv_sq(loop.flow_matrix(float(tau))), Dp)  # every pair's n × n block
        top = np.linalg.eigvalsh(G)[..., -1]  # (storages, pairs)
        grid = np.maximum(grid, top.max(axis=1))
        if q_t == 0:
            for q, (i, k) in enumerate(pairs):
                pf[i, k] = pf[k, i] = float(top[:, q].max())
    nA, nB = float(np.linalg.norm(loop.system.A, 2)), float(np.linalg.norm(loop.system.B, 2))
    nX = np.sqrt(np.linalg.eigvalsh(inv_sq(loop.x_prev))[:, -1])
    nU = np.sqrt(np.linalg.eigvalsh(inv_sq(loop.u_prev))[:, -1])
    slope = math.sqrt(2) * math.exp(nA * h) * (nA * nX + nB * nU)
    delta = h / (2 * (points - 1))
    return pf, float(grid.max()), float(np.max((np.sqrt(grid) + delta * slope) ** 2))


@dataclass(eq=False)
class Certificate:
    """The outcome of :func:`petlab.certify`: a verified storage function, or why there is none.

    Attributes
    ----------
    status : {"certified", "infeasible", "inconclusive"}
        See :data:`petlab.certificates.STATUSES`.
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
    storages : tuple of ndarray or None
        The storage ``V_m(ξ) = ξᵀT_m P_m T_mᵀξ`` of each mode, on the mode's coordinates (without delays one
        mode: ``P`` on the whole lifted state).
    multipliers : (rows, N) ndarray or None
        ``τ`` (divided by h): one row per firing set of :meth:`~petlab.certificates.Loop.firing_sets`, per
        transition with delays (zero for agents in their dead time), or one row for every firing set
        (``regions="per-agent"`` and ``"local"``).
    pair_factor : (N, N) ndarray or None
        ``max_m λ_max(C_ij T_m P_m⁻¹ T_mᵀ C_ijᵀ)``: ``‖x_i − x_j‖² ≤ pair_factor[i, j] · V`` at t_{μ−1}.
    intersample_factor : float or None
        An upper bound of ``λ_max(C_ij(τ) P⁻¹ C_ij(τ)ᵀ)`` over pairs, modes and every τ in [0, h]: the largest
        value on a grid of :data:`petlab.certificates.INTERSAMPLE_POINTS` points plus a Lipschitz bound of the
        flow between grid points (rigorous, not sampled; :func:`intersample_factor`).
    intersample_grid : float or None
        The largest value on the grid itself.
    pair_bound : float or None
        Ultimate bound on ``max_{i,j} ‖x_i − x_j‖²`` at the samples.
    intersample_bound : float or None
        Ultimate bound on ``max_{i,j} ‖x_i(t) − x_j(t)‖²`` for all t (between samples included).
    margins : dict
        The re-check's margins (:class:`~petlab.certificates.Verification`).
    solve_s : float
        Wall time of the whole search (seconds).
    solves : int
        Number of SDP solves.
    solver : str
        The solver's name.
    loop : Loop
        The lifted loop certified.
    forms : TriggerForms or None
        The rule's quadratic forms (with delays: with no message arriving).
    problem : Problem or None
        The problem kind that produced the certificate (its inequalities, which the re-check evaluates).
    slacks : ndarray or None
        The slack matrices of ``regions="per-agent"`` (``G_1 … G_{N−1}``, ``G_N = L_0 − Σ G_i``) or ``"local"``
        (all N, in ξ; the remainder ``L_0 − Σ G_i`` is an LMI of its own).
    modes : int
        Storages (one without delays).
    lmis : int
        Matrix inequalities the re-check covers.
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
    storages: tuple | None = field(default=None, repr=False)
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
    loop: object = field(default=None, repr=False)
    forms: object = field(default=None, repr=False)
    problem: object = field(default=None, repr=False)
    slacks: np.ndarray | None = field(default=None, repr=False)
    modes: int = 1
    lmis: int = 0

    #: Longest default attack run (sampling periods).
    ATTACK_STEPS = 4000
    #: The keys of ``summary()``.
    SUMMARY_KEYS = ("status", "message", "strategy", "sampling_period", "sigma", "eta", "b", "delay_bound", "rate",
                    "lam", "c", "V_inf", "intersample_factor", "intersample_grid", "pair_bound", "intersample_bound",
                    "solve_s", "solves", "solver", "regions", "method")

    @property
    def certified(self) -> bool:
        """Whether the status is "certified"."""
        return self.status == "certified"

    @property
    def regions(self) -> str:
        """The problem kind: ``"all"`` (one LMI per firing set or transition), ``"per-agent"`` or ``"local"``."""
        return "all" if self.problem is None else self.problem.regions

    @property
    def method(self) -> str:
        """How the certificate covers the loop: ``"exact"``, ``"reduced"`` or ``"decomposed"`` (its problem kind's
        :attr:`~petlab.certificates.Problem.method`)."""
        return "exact" if self.problem is None else self.problem.method

    @property
    def rule(self):
        """The rule certified (what :func:`petlab.simulate` runs; with delays, with its dead time)."""
        return None if self.forms is None else self.forms.rule

    @property
    def P(self) -> np.ndarray:
        """The storage ``V(ξ) = ξᵀPξ`` on the lifted state (a certificate with one mode)."""
        if self.storages is None:
            return None
        if len(self.storages) != 1:
            raise PetlabValueError(f"the certificate has one storage per mode ({len(self.storages)}): use "
                                   ".storages")
        return self.storages[0]

    def V(self, xi) -> np.ndarray:
        """``ξᵀPξ`` (the certified storage) of lifted states.

        Parameters
        ----------
        xi : (..., dim) array_like
            Lifted states (:meth:`petlab.certificates.LiftedLoop.coordinates`).

        Returns
        -------
        (...) ndarray
        """
        self.require_certified()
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
        self.require_certified()
        lk = np.power(self.lam, np.asarray(k, dtype=float))
        return lk * np.asarray(V1, dtype=float) + (1 - lk) * self.V_inf

    def storage_values(self, trace) -> np.ndarray:
        """``V_{m_μ}(ξ_μ)`` along a run in the lifted coordinates.

        Parameters
        ----------
        trace : LoopTrace
            From :meth:`petlab.certificates.Loop.trace`.

        Returns
        -------
        (K,) ndarray
        """
        return self.V(trace.xi)

    def storage_trace(self, result) -> tuple:
        """``V(ξ_μ)`` along a simulated run, and the certified envelope from its first value.

        Parameters
        ----------
        result : SimulationResult
            A run of :func:`petlab.simulate` of the certified rule with ``record="full"`` and
            ``record_models=True`` (the own models ``y_self`` give e⁺; with delays also the links' models).

        Returns
        -------
        mu : (K,) int ndarray
            Instants 1 … K (ξ_μ is the state just after the broadcasts of μ − 1).
        V : (K,) ndarray
            ``V(ξ_μ)``.
        envelope : (K,) ndarray
            ``λ^{μ−1} V(ξ_1) + (1 − λ^{μ−1}) V_inf``.
        """
        self.require_certified()
        V = self.storage_values(self.loop.trace(result))
        mu = np.arange(1, len(V) + 1)
        return mu, V, self.envelope(V[0], mu - 1)

    def envelope_ratio(self, result) -> tuple:
        """The largest ``V(ξ_μ) / envelope`` along a run, over μ ≥ 2 (at μ = 1 the envelope is V itself).

        Parameters
        ----------
        result : SimulationResult
            As :meth:`storage_trace`.

        Returns
        -------
        ratio : float
            ≤ 1 (up to rounding) wherever the certificate holds.
        mu : int
            The instant of the largest ratio.
        """
        _, V, env = self.storage_trace(result)
        return self.largest_ratio(V, env)

    @staticmethod
    def largest_ratio(V, envelope) -> tuple:
        """``(max_{μ≥2} V_μ / envelope_μ, its μ)`` of a storage trace (:meth:`storage_trace`).

        Parameters
        ----------
        V, envelope : (K,) ndarray
            The storage and the envelope at μ = 1 … K.

        Returns
        -------
        (float, int)
        """
        ratio = V[1:] / envelope[1:]
        k = int(np.argmax(ratio))
        return float(ratio[k]), k + 2

    def start_storage(self) -> np.ndarray:
        """The storage of the first instant's mode (after the initial exchange: nothing in flight).

        Returns
        -------
        ndarray
        """
        self.require_certified()
        return self.P

    def intersample_factors(self, taus) -> list:
        """The certified factor of every pairwise ``‖x_i − x_j‖²`` at ``t_{μ−1} + τ``: ``max_ij λ_max(C_ij(τ)P⁻¹C_ij(τ)ᵀ)``.

        Parameters
        ----------
        taus : sequence of float
            Times in (0, h).

        Returns
        -------
        list of float
        """
        self.require_certified()
        loop = self.loop
        Pinv = np.linalg.inv(self.P)
        return [max(float(np.linalg.eigvalsh(C @ Pinv @ C.T)[-1]) for C in
                    (loop.pair_matrix(i, j, t) for i in range(loop.N) for j in range(i + 1, loop.N))) for t in taus]

    def attack_sequences(self, seeds: int = 6, starts=(), beam: int = 0) -> list:
        """The delay sequences an attack runs (:func:`petlab.certificates.attack_certificate`): without delays one.

        Parameters
        ----------
        seeds : int
            Random sequences (with delays).
        starts : sequence of (nx,) ndarray
            The attack's initial disagreements x̃(0) (a sequence may be chosen for one of them).
        beam : int
            With delays: how many of ``starts`` get a sequence of their own from the beam search over the arrivals
            (:func:`petlab.certificates.beam.beam_search`).

        Returns
        -------
        list of (str, DelayModel or None, int, tuple or None)
            Name, delay model, seed, and the starts it is run from (None: every one).
        """
        return [("none", None, 0, None)]

    def at_eta(self, eta: float, strategy=None) -> "Certificate":
        """The same storages and multipliers at another η, re-checked: the bound scales with η.

        For a rule whose forms at η have the same quadratic parts and constants η/η₀ times those at η₀ (the paper's
        rules, whose threshold's constant is η, eq:DecCond, eq:CondDelay), the LMIs do not involve η and the constant
        ``c`` of every transition is linear in it: ``(P, τ, c·η/η₀)`` satisfies every inequality at η, and V_inf and
        the squared bounds are η/η₀ times those at η₀.  The new certificate is re-checked
        (:func:`petlab.certificates.verify_certificate`) before it is returned as certified: a solve-free
        certificate, what the certified trade-off with delays uses.

        Parameters
        ----------
        eta : float
            η > 0.
        strategy : str or Strategy, optional
            The rule at η, when its η is an option of its own (``"relative:models=1,eta=2.5"``); default the
            certificate's rule.  Its dead time must be the certificate's.

        Returns
        -------
        Certificate
            Of the same kind.

        Raises
        ------
        PetlabValueError
            When this certificate is not certified, has η = 0, or the rule's forms do not scale with η.
        """
        import copy

        from .._validate import as_scalar
        from ..strategies import get_strategy
        from .forms import trigger_forms
        from .verify import verify_certificate

        self.require_certified()
        eta = as_scalar("eta", eta, low=0, low_open=True)
        if self.eta <= 0:
            raise PetlabValueError("a certificate at η = 0 cannot be carried to η > 0 (its constant is 0)")
        f0, ratio = self.forms, eta / self.eta
        rule = f0.rule if strategy is None else get_strategy(strategy)
        if rule.dead_time != f0.rule.dead_time:
            raise PetlabValueError(f"strategy {rule.name!r} has a dead time of {rule.dead_time} steps; the certificate's "
                                   f"rule has {f0.rule.dead_time}")
        f1 = trigger_forms(self.loop, rule, sigma=f0.sigma, eta=eta, b=f0.b, delay_bound=f0.delay_bound)
        if not (np.array_equal(f1.Q, f0.Q) and np.allclose(f1.kappa, ratio * f0.kappa, rtol=1e-12, atol=0.0)):
            raise PetlabValueError(f"the forms of {f0.strategy!r} do not scale with η (their quadratic parts or their "
                                   "constants change otherwise): solve at that η instead")
        problem = self.problem.with_forms(f1)
        out = copy.copy(self)
        out.problem, out.forms, out.eta, out.strategy = problem, f1, eta, f1.strategy
        out.c, out.V_inf = self.c * ratio, self.V_inf * ratio
        out.pair_bound = None if self.pair_bound is None else self.pair_bound * ratio
        out.intersample_bound = None if self.intersample_bound is None else self.intersample_bound * ratio
        ver = verify_certificate(out)
        out.margins = dict(ver.margins)
        out.status = "certified" if ver.ok else "inconclusive"
        out.message = (problem.certified_message(out) if ver.ok else
                       "carried to η = %g but the re-check failed: %s" % (eta, "; ".join(ver.failures[:3])))
        return out

    def summary(self) -> dict:
        """The certificate's numbers as plain data (no arrays but the margins).

        Returns
        -------
        dict
        """
        return {k: getattr(self, k) for k in self.SUMMARY_KEYS} | {"margins": dict(self.margins)}

    def require_certified(self):
        """Raise unless the certificate is certified (a storage function to evaluate).

        Raises
        ------
        PetlabValueError
            With the status and the message.
        """
        if self.status != "certified":
            raise PetlabValueError(f"the certificate is {self.status!r} ({self.message}); it has no storage function")


@dataclass(eq=False)
class DelayedCertificate(Certificate):
    """A certificate valid for every delay sequence in a set (:func:`petlab.certificates.certify_delayed`).

    The fields of :class:`Certificate` mean the same (``storages``: one per mode, on the mode's
    coordinates ``problem.selections[m]``; ``multipliers``: one row per transition).

    Attributes
    ----------
    status, message, strategy, sampling_period, sigma, eta, b, delay_bound, rate, lam, c, V_inf
        As :class:`Certificate`.
    storages, multipliers, pair_factor, intersample_factor, intersample_grid, pair_bound, intersample_bound
        As :class:`Certificate` (one storage per mode, one row of multipliers per transition).
    margins, solve_s, solves, solver, loop, forms, problem, slacks, modes, lmis
        As :class:`Certificate`.
    delays : DelaySet
        The delay sequences covered.
    dead_time : int
        The rule's dead time (steps).
    """

    delays: object = None
    dead_time: int = 0

    ATTACK_STEPS = 3000
    SUMMARY_KEYS = ("status", "message", "strategy", "sampling_period", "sigma", "eta", "b", "delay_bound",
                    "dead_time", "rate", "lam", "c", "V_inf", "pair_bound", "intersample_bound", "modes", "lmis",
                    "solve_s", "solves", "solver", "method")

    def V(self, xi, mode=None) -> np.ndarray:
        """``V_m(ξ) = (T_mᵀξ)ᵀ P_m (T_mᵀξ)`` of one lifted state in a mode.

        Parameters
        ----------
        xi : (dim,) array_like
            A lifted state (:meth:`petlab.certificates.DelayedLoop.coordinates`).
        mode : tuple
            The network's mode (per-agent ``(clock, in-flight flags)``).

        Returns
        -------
        float
        """
        self.require_certified()
        q = self.problem.mode_index(mode)
        y = self.problem.selections[q].T @ np.asarray(xi, dtype=float)
        return float(y @ self.storages[q] @ y)

    def storage_values(self, trace) -> np.ndarray:
        # ``V_{m_μ}(ξ_μ)`` along a run (each instant in the mode the run is in).
        return self.storage_batch(trace.xi, trace.modes)

    def storage_batch(self, xi, modes) -> np.ndarray:
        """``V_{m_k}(ξ_k)`` of lifted states, each in its own mode of the network.

        Parameters
        ----------
        xi : (K, dim) array_like
        modes : sequence of K tuples
            Per-agent ``(clock, in-flight flags)``.

        Returns
        -------
        (K,) ndarray
        """
        V = np.empty(len(xi))
        for k, (x, m) in enumerate(zip(xi, modes)):
            V[k] = self.V(x, m)
        return V

    def start_storage(self) -> np.ndarray:
        # The storage of the first instant's mode (every clock 1, nothing in flight).
        self.require_certified()
        start = tuple((1, tuple(False for _ in flags)) for (_, flags) in self.problem.modes[0])
        return self.storages[self.problem.mode_index(start)]

    def intersample_factors(self, taus) -> list:
        # The certified factor between samples, :attr:`intersample_factor` at every τ (a bound over modes and τ).
        self.require_certified()
        return [self.intersample_factor] * len(taus)

    def attack_sequences(self, seeds: int = 6, starts=(), beam: int = 0) -> list:
        # The delay sequences an attack runs with delays: the longest, the shortest, alternating and random ones, and
        # for the first ``beam`` starts the beam search's worst sequence (replayed in the kernel through a trace).
        from ..delays import FixedDelay, RandomDelay, TraceDelay
        from .beam import beam_search, path_delays

        ds, h = self.delays, self.sampling_period
        lo, hi = ds.p_min * h, ds.p_max * h
        out = [("longest", FixedDelay(hi), 0, None), ("shortest", FixedDelay(lo), 0, None),
               ("alternating", TraceDelay(lambda s, r, k, g: lo if k % 2 else hi, max_seconds=hi, mode=ds.mode), 0,
                None)]
        out += [(f"random{s}", RandomDelay([h * p for p in range(ds.p_min, ds.p_max + 1)], mode=ds.mode), 3 + s, None)
                for s in range(seeds)]
        for k, x in enumerate(starts[:beam]):
            out.append((f"beam{k}", path_delays(self, beam_search(self, x)), 0, (k,)))
        return out

    def summary(self) -> dict:
        # The certificate's numbers as plain data.
        return super().summary() | {"delays": self.delays.describe()}
