"""The SDP problems of the certificate: one class per kind, each with its LMIs, its constant and its re-check.

The method (Heemels, Donkers & Teel 2013, for N agents and η > 0): at the sampling instants the
closed loop is ``ξ_{μ+1} = M_t ξ_μ`` with t the transition taken (the set S of agents that fire; with
delays also the arrivals and which new messages are delayed), and agent i fires iff
``ξᵀQ_iξ > κ_i`` (:mod:`petlab.certificates.forms`; κ_i is η of eq:DecCond for the paper's threshold).
For every transition t: m → m′, with multipliers ``τ_{t,i} ≥ 0``::

    M_tᵀP_{m′}M_t − λP_m + Σ_{i∈S} τ_{t,i} Q_i − Σ_{i∉S} τ_{t,i} Q_i ⪯ 0,
    c ≥ Σ_{i∉S} τ_{t,i} κ_i − Σ_{i∈S} τ_{t,i} κ_i,

gives ``V⁺ ≤ λV + c`` on every state where t is taken (S-procedure; the constant term is the
homogenised η).  With ``λ = 1 − hκ`` the LMI is divided by h and written with ``Δ_t = M_t − I`` (O(h)
except in the rows of the agents that reset), so that h = 0.002 is as well conditioned as h = 0.1.
``P ⪰ C_ijᵀC_ij`` for every pair makes V bound every pairwise disagreement, so that minimising c for a
given κ minimises the ultimate bound ``V_inf = c/(1 − λ)``.

Without linear terms the homogenised S-procedure splits into the quadratic LMIs (which do not involve
κ_i) and the constant inequality, so whether a certificate exists does not depend on η; η scales c and
the bound.

The kinds (every one a :class:`Problem`: its SDP compiled once with κ a cvxpy parameter, solved by
:func:`petlab.certificates.sdp.solve_sdp`, its answer re-checked by
:func:`petlab.certificates.verify_certificate` over the inequalities it lists):

* :class:`FiringSets` — one LMI per firing set (``regions="all"``), halved by the mirror symmetry;
* :class:`~petlab.certificates.reduced.PerAgent` and :class:`~petlab.certificates.reduced.Local` — O(N)
  LMIs that imply all 2^N (``regions="per-agent"``, ``"local"``);
* :class:`Delayed` — one storage per mode and one LMI per transition of the loop with messages in flight
  (:mod:`petlab.certificates.modes`).

A new kind (another storage structure, another loop) is one subclass: ``compile``, ``solution``,
``need``, ``inequalities`` and ``storage_bounds``; the searches, the attack and the re-check serve it as
they are.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from .certificate import Certificate, DelayedCertificate, intersample_factor
from .sdp import C_ROUND_UP, SOLVER_MARGIN, check_solver, solve_sdp
from .verify import SProcedureLMI, StorageBound, verify_certificate

__all__ = ["Problem", "FiringSets", "Delayed", "firing_set_lmis", "set_name", "MAX_LMIS"]

#: Largest number of LMIs a certificate with delays builds (beyond: refused, with the count).
MAX_LMIS = 20000


def set_name(S) -> str:
    """A firing set as ``{1,3}`` (1-based agents).

    Parameters
    ----------
    S : sequence of bool

    Returns
    -------
    str
    """
    return "{" + ",".join(str(i + 1) for i, s in enumerate(S) if s) + "}"


def firing_set_lmis(loop, forms, sets, P, tau):
    """The S-procedure LMI of every firing set for one storage P and multipliers τ (one row per set).

    Parameters
    ----------
    loop : LiftedLoop
    forms : TriggerForms
    sets : list of tuple of bool
    P : (dim, dim) ndarray
    tau : (len(sets), N) ndarray

    Yields
    ------
    SProcedureLMI
    """
    h, N = loop.h, loop.N
    nP = float(np.linalg.norm(P, 2))
    for k, S in enumerate(sets):
        D = loop.step_delta(S)
        core = (D.T @ P @ D + D.T @ P + P @ D) / h
        terms = () if forms.always else tuple((1.0 if S[i] else -1.0, tau[k, i], forms.Q[i], forms.kappa[i])
                                              for i in range(N))
        yield SProcedureLMI(f"firing set {set_name(S)}", core, P, nP, terms)


def _symmetric_basis(bases) -> np.ndarray:
    """A basis ``P_k`` of the symmetric matrices of the form ``U Y Uᵀ`` (U: each of ``bases``).

    With ``P = Σ_k x_k P_k`` every LMI is one affine expression of x with numeric coefficients (a few cvxpy atoms
    each: compiled in a fraction of the time the matrix expressions take).
    """
    Pb = []
    for U in bases:
        r = U.shape[1]
        for a_ in range(r):
            for b_ in range(a_, r):
                E = np.outer(U[:, a_], U[:, b_])
                Pb.append(E + E.T if a_ != b_ else E)
    return np.array(Pb)


@dataclass(frozen=True)
class _Value:
    value: object


class Problem:
    """An SDP kind: the LMIs of one loop and rule, compiled on first use with the rate κ a parameter.

    Parameters
    ----------
    loop : Loop
        The lifted loop.
    forms : TriggerForms
        The rule's trigger (with delays: with no message arriving).
    solver : {"CLARABEL", "SCS"}
        The SDP solver.

    Attributes
    ----------
    loop, forms, solver
        As given.
    solves : int
        SDP solves so far.
    regions : str
        The kind's name in a certificate's summary.
    """

    regions = "all"
    #: How the kind covers the loop: ``"exact"`` (one LMI per firing set or transition, one storage per mode),
    #: ``"reduced"`` (O(N) LMIs that imply them), ``"decomposed"`` (per-agent LMIs with delays).
    method = "exact"
    #: What "infeasible at every rate" means, for the search's message.
    infeasible_reason = ("(no quadratic storage on the lifted state with these multipliers; this method cannot "
                         "certify the rule, which is not a proof that it diverges)")
    #: What a solve at one rate that has no solution says after the rate.
    unsolved_note = " (λ = 1 − h·rate)"

    def __init__(self, loop, forms, solver: str = "CLARABEL"):
        self.loop, self.forms, self.solver = loop, forms, check_solver(solver)
        self.solves = 0

    # -- the SDP ------------------------------------------------------------------------------------
    @cached_property
    def problem(self):
        """The compiled cvxpy problem (built on first use by :meth:`compile`)."""
        return self.compile()

    def compile(self):
        """Build the cvxpy problem, with the parameter ``self.kappa`` (the rate).

        Returns
        -------
        cvxpy.Problem
        """
        raise NotImplementedError

    def solution(self, kappa: float):
        """``(storages, multipliers)`` from the solver's values, or None when it has none.

        Parameters
        ----------
        kappa : float
            The rate just solved.

        Returns
        -------
        tuple or None
        """
        raise NotImplementedError

    def solve(self, kappa: float) -> tuple:
        """``(status, storage, multipliers)`` at rate κ; status in {"optimal", "infeasible", "failed: ..."}.

        Parameters
        ----------
        kappa : float
            The rate (1/s).

        Returns
        -------
        tuple
        """
        problem = self.problem
        self.kappa.value = float(kappa)
        self.solves += 1
        status = solve_sdp(problem, self.solver)
        if status != "optimal":
            return status, None, None
        found = self.solution(kappa)
        if found is None:
            return f"failed: solver status {problem.status}", None, None
        return ("optimal", *found)

    def slacks(self, kappa: float):
        """The slack matrices the re-check needs (None for kinds without).

        Parameters
        ----------
        kappa : float

        Returns
        -------
        ndarray or None
        """
        return None

    # -- the constant -------------------------------------------------------------------------------
    @property
    def has_constant(self) -> bool:
        """Some κ_i > 0 (η > 0): the bound V_inf is positive and the search minimises it."""
        return bool(np.any(self.forms.kappa > 0))

    def need(self, tau) -> float:
        """The smallest ``c/h`` the multipliers admit (the worst transition's homogenised constant).

        Parameters
        ----------
        tau : ndarray
            Non-negative multipliers.

        Returns
        -------
        float
        """
        raise NotImplementedError

    def constant(self, tau) -> float:
        """The certificate's ``c/h``: :meth:`need` rounded up by :data:`petlab.certificates.C_ROUND_UP` (0 for a rule
        that always broadcasts), so that c/h ≥ each transition's need in floating point.

        Parameters
        ----------
        tau : ndarray

        Returns
        -------
        float
        """
        return 0.0 if self.forms.always else self.need(tau) * (1 + C_ROUND_UP)

    def bound_of(self, found, kappa: float) -> float:
        """``V_inf = c/(1 − λ)`` of a solve (+∞ if it has no solution), as the certificate computes c.

        Parameters
        ----------
        found : tuple
            What :meth:`solve` returned.
        kappa : float

        Returns
        -------
        float
        """
        if found[0] != "optimal":
            return math.inf
        return self.need(self.clipped(found[2])) / kappa

    def clipped(self, tau):
        """The solver's multipliers clipped at 0 (as a certificate holds them).

        Parameters
        ----------
        tau : ndarray

        Returns
        -------
        ndarray
        """
        return np.maximum(np.asarray(tau, dtype=float), 0.0)

    def clean(self, storages, tau) -> tuple:
        """The solver's numbers as a certificate holds them: storages symmetrised, multipliers clipped at 0.

        Parameters
        ----------
        storages : ndarray or list of ndarray
        tau : ndarray

        Returns
        -------
        (tuple of ndarray, ndarray)
        """
        P = (np.asarray(storages) + np.asarray(storages).T) / 2
        return (P,), np.maximum(np.asarray(tau, dtype=float), 0.0)

    # -- the re-check -------------------------------------------------------------------------------
    @property
    def multiplier_rows(self) -> int:
        """Rows of the multipliers."""
        raise NotImplementedError

    #: How the multipliers are laid out, for the message of a wrong shape.
    multiplier_layout = "one row per firing set"

    def storage_sizes(self) -> list:
        """The size of every storage (one per mode).

        Returns
        -------
        list of int
        """
        return [self.loop.dim]

    @property
    def selections(self) -> list:
        """``T_m`` of every mode (None: the whole ξ)."""
        return [None]

    def shape_error(self, cert) -> str | None:
        """One line if the certificate's storages or multipliers have the wrong shape, else None.

        Parameters
        ----------
        cert : Certificate
            Any certificate of this kind.

        Returns
        -------
        str or None
            What is wrong, in one line.
        """
        sizes = self.storage_sizes()
        if len(cert.storages) != len(sizes):
            return f"one storage per mode ({len(sizes)}) is needed; the certificate has {len(cert.storages)}"
        for k, (P, s) in enumerate(zip(cert.storages, sizes)):
            P = np.asarray(P)
            if P.shape != (s, s) or not np.all(np.isfinite(P)) or not np.array_equal(P, P.T):
                return (f"P must be a finite symmetric ({s}, {s}) matrix" if len(sizes) == 1 else
                        f"mode {k}: P must be a finite symmetric matrix of size {s}")
        rows, N = self.multiplier_rows, self.loop.N
        if np.shape(cert.multipliers) != (rows, N):
            return f"the multipliers must have shape ({rows}, {N}): {self.multiplier_layout}"
        return None

    def with_forms(self, forms) -> "Problem":
        """The same problem with the rule's forms at other parameters (the LMIs' data unchanged).

        Parameters
        ----------
        forms : TriggerForms

        Returns
        -------
        Problem
            A shallow copy holding ``forms`` (kinds that derive data from the forms override this).
        """
        import copy

        out = copy.copy(self)
        out.forms = forms
        return out

    def multiplier_values(self, cert) -> np.ndarray:
        """Every multiplier of a certificate as one array (the re-check asks each to be finite and ≥ 0).

        Parameters
        ----------
        cert : Certificate

        Returns
        -------
        ndarray
        """
        return np.asarray(cert.multipliers, dtype=float)

    def structure_failures(self, cert) -> list:
        """Failures of the certificate's structure that the inequalities assume (none by default).

        Parameters
        ----------
        cert : Certificate
            Its storages and multipliers as the solver left them.

        Returns
        -------
        list of str
            One line per failure, for :class:`~petlab.certificates.Verification`.
        """
        return []

    def inequalities(self, cert):
        """Every matrix inequality the certificate must satisfy, with its numbers.

        Parameters
        ----------
        cert : Certificate
            Storages, multipliers and rate.

        Returns
        -------
        iterable of SProcedureLMI or SplitLMI
        """
        raise NotImplementedError

    def storage_bounds(self, cert) -> list:
        """``P_m ≻ 0`` and ``P_m ⪰ C_ijᵀC_ij`` of every storage (with its mode's selection ``T_m``).

        Parameters
        ----------
        cert : Certificate
            Its storages.

        Returns
        -------
        list of StorageBound
        """
        return [StorageBound(P, T) for P, T in zip(cert.storages, self.selections)]

    @property
    def lmis(self) -> int:
        """Transitions the re-check covers."""
        return self.multiplier_rows

    # -- the certificate ----------------------------------------------------------------------------
    def record(self, status: str, message: str, **values) -> Certificate:
        """A certificate of this kind with the rule's parameters and ``values``.

        Parameters
        ----------
        status, message : str
        **values
            Further fields.

        Returns
        -------
        Certificate
        """
        f = self.forms
        return Certificate(status=status, message=message, strategy=f.strategy, sampling_period=self.loop.h,
                           sigma=f.sigma, eta=f.eta, b=f.b, delay_bound=f.delay_bound, solver=self.solver,
                           loop=self.loop, forms=f, problem=self, lmis=self.lmis, **values)

    def certified_message(self, cert) -> str:
        """The one line of a certified certificate: the rate, the bound, the margin.

        Parameters
        ----------
        cert : Certificate
            Certified, with its bounds.

        Returns
        -------
        str
        """
        return (f"certified: V(ξ⁺) ≤ λV(ξ) + c with λ = 1 − h·{cert.rate:.4g}, V_inf = {cert.V_inf:.4g}, ultimate "
                f"max ‖x_i − x_j‖ ≤ {math.sqrt(cert.intersample_bound):.4g} (between samples included); "
                f"smallest LMI margin {cert.margins['lmi']:.2g}")

    def finish(self, kappa: float, t0: float, found=None, *, bounds: bool = True) -> Certificate:
        """The certificate at rate κ: solved (or ``found``), its constant from the multipliers, re-checked, bounded.

        Parameters
        ----------
        kappa : float
            The rate.
        t0 : float
            ``time.perf_counter()`` at the start of the search (for ``solve_s``).
        found : tuple, optional
            A solve at κ already made.
        bounds : bool
            Compute the pairwise and between-samples bounds of a certified certificate (the σ search's tests do
            not need them).

        Returns
        -------
        Certificate
        """
        status, storages, tau = found if found is not None else self.solve(kappa)
        if status != "optimal":
            st = "infeasible" if status == "infeasible" else "inconclusive"
            msg = (f"the LMIs have no solution at rate {kappa:.4g} 1/s{self.unsolved_note}" if st == "infeasible"
                   else f"the solver did not answer at rate {kappa:.4g} 1/s ({status})")
            return self.record(st, msg, rate=kappa, solve_s=time.perf_counter() - t0, solves=self.solves)
        storages, tau = self.clean(storages, tau)
        c_scaled, h = self.constant(tau), self.loop.h
        cert = self.record("inconclusive", "", rate=float(kappa), lam=1.0 - h * kappa, c=c_scaled * h,
                           V_inf=(c_scaled * h) / (h * kappa), storages=storages, multipliers=tau,
                           slacks=self.slacks(kappa))
        ver = verify_certificate(cert)
        cert.margins = dict(ver.margins)
        cert.solve_s, cert.solves = time.perf_counter() - t0, self.solves
        if not ver.ok:
            cert.message = (f"the solver answered ({status}) but the floating-point re-check failed: "
                            + "; ".join(ver.failures[:3]))
            return cert
        cert.status = "certified"
        if not bounds:
            cert.message = (f"certified: λ = 1 − h·{cert.rate:.4g}, V_inf = {cert.V_inf:.4g} (its pairwise bounds not "
                            f"computed); smallest LMI margin {cert.margins['lmi']:.2g}")
            return cert
        self._bound(cert)
        cert.message = self.certified_message(cert)
        return cert

    def _bound(self, cert) -> None:
        """The pairwise factors and the bounds between samples of a verified certificate (worst mode)."""
        loop = self.loop
        pf = np.zeros((loop.N, loop.N))
        grid = rho = 0.0
        for P, T in zip(cert.storages, self.selections):
            f, g, r = intersample_factor(loop, P, T)
            pf, grid, rho = np.maximum(pf, f), max(grid, g), max(rho, r)
        cert.pair_factor, cert.intersample_grid, cert.intersample_factor = pf, grid, rho
        cert.pair_bound = float(pf.max() * cert.V_inf)
        cert.intersample_bound = float(rho * cert.V_inf)


class FiringSets(Problem):
    """One LMI per firing set (``regions="all"``), the storage on the whole lifted state.

    With the mirror symmetry (:func:`petlab.certificates.symmetry.mirror`: a path, a ring) P is parametrised
    on the two eigenspaces of T and only one firing set of each pair {S, πS} (and one pair of agents of each
    mirrored pair) is constrained; :meth:`solution` returns the full P and the multipliers of every firing
    set (the mirrored ones permuted), which the re-check then verifies for every firing set.

    Parameters
    ----------
    loop : LiftedLoop
    forms : TriggerForms
    solver : {"CLARABEL", "SCS"}
    sets : list of tuple of bool, optional
        The firing sets constrained (default every one; only all agents for a rule that always broadcasts).
    mirror : bool
        Use the mirror symmetry when the graph and the rule have it.
    free : (int, int), optional
        A multiplier (set, agent) left without its sign constraint (the verifier's negative tests).

    Attributes
    ----------
    sets : list of tuple of bool
        The firing sets.
    mirror : ndarray or None
        The relabelling T used.
    """

    def __init__(self, loop, forms, solver: str = "CLARABEL", *, sets=None, mirror: bool = True, free=None):
        from .symmetry import forms_invariant
        from .symmetry import mirror as mirror_of

        super().__init__(loop, forms, solver)
        self.sets = ([tuple([True] * loop.N)] if forms.always else loop.firing_sets()) if sets is None else list(sets)
        self.free = free
        self.mirror = None
        m = mirror_of(loop) if mirror and free is None else None
        if m is not None and forms_invariant(m[0], m[1], (forms.Q, forms.kappa), (forms.Q, forms.kappa)):
            self.mirror = m[0]

    @property
    def multiplier_rows(self) -> int:
        # One row per firing set.
        return len(self.sets)

    def compile(self):
        # The SDP: P on a basis (of T's eigenspaces with the mirror), one LMI per (representative) firing set.
        import cvxpy as cp

        loop, forms, sets = self.loop, self.forms, self.sets
        N, dim, h = loop.N, loop.dim, loop.h
        if self.mirror is not None:
            w, v = np.linalg.eigh(self.mirror)
            bases = [v[:, w > 0], v[:, w < 0]]
            self._rep = [k for k, S in enumerate(sets) if tuple(S) <= tuple(reversed(S))]
            pairs = [(i, j, C) for i, j, C in loop.pair_matrices if (i, j) <= (N - 1 - j, N - 1 - i)]
        else:
            bases = [np.eye(dim)]
            self._rep = list(range(len(sets)))
            pairs = loop.pair_matrices
        self._Pbasis = Pb = _symmetric_basis(bases)
        x = self._x = cp.Variable(len(Pb))
        self.kappa = cp.Parameter(nonneg=True)
        self.tau = tau = cp.Variable((len(self._rep), N))
        self.c = cp.Variable(nonneg=True)
        self.t = t = cp.Variable(nonneg=True)  # t ≥ trace P ≥ ‖P‖: the margins scale with the storage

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
        if self.free is not None:  # a multiplier left without its sign constraint (the verifier's negative tests)
            mask[self.free] = 0.0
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
        return cp.Problem(cp.Minimize(objective), cons)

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

    def solution(self, kappa: float):
        # ``(P, multipliers of every firing set)``, or None.
        if self.P.value is None:
            return None
        tau = self.tau.value if self.tau.value is not None else np.zeros((len(self._rep), self.loop.N))
        return np.asarray(self.P.value), self._full_tau(tau)

    def need(self, tau) -> float:
        # ``max(0, max_S Σ_{i∉S} τ_{S,i}κ_i − Σ_{i∈S} τ_{S,i}κ_i)``.
        signs = np.where(np.array(self.sets, dtype=bool), 1.0, -1.0)
        return float(max(0.0, np.max(-(signs * tau) @ self.forms.kappa)))

    def inequalities(self, cert):
        # The LMI of every firing set (:func:`firing_set_lmis`).
        return firing_set_lmis(self.loop, self.forms, self.sets, cert.P, cert.multipliers)


class Delayed(Problem):
    """One storage per mode and one LMI per transition of the loop with messages in flight.

    For every transition t: m → m′ (arrivals, firing set, which new messages are delayed) the
    S-procedure LMI with one multiplier per *free* agent (agents in their dead time have no trigger)::

        A_tᵀP_{m′}A_t − λP_m + Σ_{i free, fires} τ_{t,i} Q_i^R − Σ_{i free, does not} τ_{t,i} Q_i^R ⪯ 0,

    (``A_t = T_{m′}ᵀ M_t T_m``; Q^R: the trigger with the arrivals R), so that
    ``V_{m_{μ+1}}(ξ_{μ+1}) ≤ λ V_{m_μ}(ξ_μ) + c`` along every delay sequence of the set.  The clock in
    the mode reaches every coordinate, the model errors of the agents in flight included (a storage
    that depends on the clocks only through the discrepancies cannot work: when every agent has just
    fired no trigger applies, and the never-firing map of the paper's example has spectral radius
    1.00025 > 1).  Written divided by h with ``Δ_t = A_t − J_t`` (J the selection of the coordinates
    both modes have).  With the mirror symmetry one storage per pair {m, π(m)} and one LMI per pair
    {t, π(t)} are solved; the re-check runs on every transition.

    Parameters
    ----------
    loop : DelayedLoop
    forms : TriggerForms
        The rule's forms with no message arriving (:func:`petlab.certificates.trigger_forms`).
    solver : {"CLARABEL", "SCS"}
    mirror : bool
        Use the mirror symmetry when the graph, the channels and the rule have it.

    Attributes
    ----------
    modes : list of tuple
        The network's modes.
    trans : list of Transition
        Its transitions.
    selections : list of ndarray
        ``T_m`` of every mode.
    forms_at : dict
        The forms ``(Q, κ)`` of each set of arrivals.
    sym : tuple or None
        ``(mode map, transition map, S_m)`` of the mirror symmetry.
    rep_rows : list of int
        The transitions constrained.
    """

    infeasible_reason = "(this method cannot certify the rule with these delays; not a proof that it diverges)"
    unsolved_note = ""
    multiplier_layout = "one row per transition"

    def __init__(self, loop, forms, solver: str = "CLARABEL", *, mirror: bool = True):
        from .forms import delayed_trigger_forms
        from .modes import inflight, network, selection

        super().__init__(loop, forms, solver)
        self.modes, self.trans = network(loop)
        self._index = {m: k for k, m in enumerate(self.modes)}
        self._selections = [selection(loop, inflight(loop, m)) for m in self.modes]
        every = delayed_trigger_forms(loop, forms.rule, sigma=forms.sigma, eta=forms.eta, b=forms.b,
                                      delay_bound=forms.delay_bound, arrivals=(tr.arrived for tr in self.trans))
        self.forms_at = {key: (f.Q, f.kappa) for key, f in every.items()}  # the arrivals that occur, in order
        self.sym = self._mirror() if mirror else None
        trans_map = self.sym[1] if self.sym else list(range(len(self.trans)))
        self.rep_rows = [r for r in range(len(self.trans)) if trans_map[r] >= r]

    def with_forms(self, forms) -> "Delayed":
        # The same problem with the forms of every set of arrivals at the new parameters.
        from .forms import delayed_trigger_forms

        out = super().with_forms(forms)
        every = delayed_trigger_forms(self.loop, forms.rule, sigma=forms.sigma, eta=forms.eta, b=forms.b,
                                      delay_bound=forms.delay_bound, arrivals=list(self.forms_at))
        out.forms_at = {key: (f.Q, f.kappa) for key, f in every.items()}
        return out

    @property
    def selections(self) -> list:
        # ``T_m`` of every mode.
        return self._selections

    @property
    def multiplier_rows(self) -> int:
        # One row per transition.
        return len(self.trans)

    def storage_sizes(self) -> list:
        # The size of every mode's storage.
        return [T.shape[1] for T in self._selections]

    def mode_index(self, mode) -> int:
        """The index of a network mode (per-agent ``(clock, in-flight flags)``).

        Parameters
        ----------
        mode : tuple

        Returns
        -------
        int
        """
        from .._validate import PetlabValueError

        if mode not in self._index:
            raise PetlabValueError(f"the run is in a mode the certificate does not cover ({mode}); was it "
                                   "simulated with the certified rule (its dead time) and delays?")
        return self._index[mode]

    def _mirror(self):
        """``(mode map, transition map, S)`` of the relabelling i → N−1−i, or None (module notes of
        :mod:`petlab.certificates.symmetry`): ``P_{π(m)} = S_m P_m S_mᵀ`` and ``τ_{π(t), π(i)} = τ_{t,i}``."""
        from .symmetry import forms_invariant, mirror, permuted

        loop, N = self.loop, self.loop.N
        m = mirror(loop)
        if m is None:
            return None
        T, pi, cperm = m
        for key, fq in self.forms_at.items():
            key2 = permuted(key, cperm)
            if key2 not in self.forms_at or not forms_invariant(T, pi, fq, self.forms_at[key2]):
                return None
        mode_map = [self._index[tuple(md[pi[j]] for j in range(N))] for md in self.modes]
        tindex = {(a, b, tuple(ar), tuple(f), tuple(d)): k for k, (a, b, ar, f, d, _) in enumerate(self.trans)}
        trans_map = [tindex[(mode_map[a], mode_map[b], permuted(ar, cperm), tuple(bool(f[pi[i]]) for i in range(N)),
                             permuted(d, cperm))] for a, b, ar, f, d, _ in self.trans]
        Ts = self._selections
        S = [Ts[mode_map[k]].T @ T @ Ts[k] for k in range(len(self.modes))]
        return mode_map, trans_map, S

    def compile(self):
        # The SDP: one storage per (representative) mode, one LMI per (representative) transition.
        import cvxpy as cp

        loop, N, h = self.loop, self.loop.N, self.loop.h
        nm, nt = len(self.modes), len(self.trans)
        mode_map = self.sym[0] if self.sym else list(range(nm))
        self.P = [None] * nm
        rep_modes = []
        for k in range(nm):
            k2 = mode_map[k]
            if k2 < k:
                continue
            size = self._selections[k].shape[1]
            if k2 == k and self.sym:
                w, v = np.linalg.eigh((self.sym[2][k] + self.sym[2][k].T) / 2)
                Up, Um = v[:, w > 0], v[:, w < 0]
                Y = cp.Variable((Up.shape[1], Up.shape[1]), symmetric=True)
                parts = Up @ Y @ Up.T
                if Um.shape[1]:
                    Z = cp.Variable((Um.shape[1], Um.shape[1]), symmetric=True)
                    parts = parts + Um @ Z @ Um.T
                self.P[k] = parts
            else:
                self.P[k] = cp.Variable((size, size), symmetric=True)
                if k2 != k:
                    S = self.sym[2][k]
                    self.P[k2] = S @ self.P[k] @ S.T
            rep_modes.append(k)
        row_of = {r: q for q, r in enumerate(self.rep_rows)}
        self.kappa = cp.Parameter(nonneg=True)
        self.tau = cp.Variable((len(self.rep_rows), N))
        self.c = cp.Variable(nonneg=True)
        self.t = t = cp.Variable(nonneg=True)
        pairs = [C for _, _, C in loop.pair_matrices]
        cons = [self.tau >= 0]
        for k in rep_modes:
            P, T = self.P[k], self._selections[k]
            size = T.shape[1]
            cons += [P << t * np.eye(size), P >> SOLVER_MARGIN * t * np.eye(size)]
            for Cm in pairs:
                CT = Cm @ T
                cons.append(P - CT.T @ CT >> SOLVER_MARGIN * t * np.eye(size))
        fixed = []
        for row in self.rep_rows:
            a, b_, arr, fired, dly, free = self.trans[row]
            q = row_of[row]
            Ta, Tb = self._selections[a], self._selections[b_]
            J = Tb.T @ Ta
            Dl = Tb.T @ loop.step_delta(arr, fired, dly) @ Ta
            Pa, Pb = self.P[a], self.P[b_]
            nD = float(np.linalg.norm(Dl, 2))
            At = J + Dl  # (A_tᵀ P_b A_t − P_a)/h as one sparse map of vec(P_b) (column-major), fast to compile
            ka = Ta.shape[1]
            Kb = np.kron(At.T, At.T) / h
            core = cp.reshape(Kb @ cp.vec(Pb, order="F"), (ka, ka), order="F") - Pa / h
            lhs = core + self.kappa * Pa
            const = 0
            Q, kap = self.forms_at[tuple(bool(x) for x in arr)]
            if not self.forms.always:
                for i in np.flatnonzero(free):
                    sign = 1.0 if fired[i] else -1.0
                    lhs = lhs + sign * self.tau[q, i] * (Ta.T @ Q[i] @ Ta)
                    const = const - sign * self.tau[q, i] * kap[i]
                cons.append(self.c >= const)
            fixed += [self.tau[q, i] == 0 for i in range(N) if not free[i]]
            same = a == b_
            margin = SOLVER_MARGIN * (((nD ** 2 + 2 * nD) + (0.0 if same else 1.0)) / h * t + self.kappa * t)
            cons.append((lhs + lhs.T) / 2 << -margin * np.eye(ka))
        cons += fixed
        self._trans_map, self._row_of = (self.sym[1] if self.sym else list(range(nt))), row_of
        objective = self.c if self.has_constant else t * 1e-6
        return cp.Problem(cp.Minimize(objective), cons)

    def solution(self, kappa: float):
        # Every storage and every row of multipliers from the solved ones (mirrored: permuted), or None.
        if self.P[0].value is None:
            return None
        N = self.loop.N
        P = [np.asarray(p.value) for p in self.P]
        tq = self.tau.value if self.tau.value is not None else np.zeros((len(self.rep_rows), N))
        tau = np.zeros((len(self.trans), N))
        pi = list(range(N))[::-1]
        for r in range(len(self.trans)):
            if r in self._row_of:
                tau[r] = tq[self._row_of[r]]
            else:
                src = tq[self._row_of[self._trans_map[r]]]
                tau[r] = [src[pi[i]] for i in range(N)]
        return P, tau

    def clean(self, storages, tau) -> tuple:
        # Storages symmetrised, multipliers clipped at 0 and zeroed in the dead time.
        P = tuple((np.asarray(p) + np.asarray(p).T) / 2 for p in storages)
        tau = np.maximum(np.asarray(tau, dtype=float), 0.0)
        frees = np.array([tr.free for tr in self.trans])
        return P, np.where(frees, tau, 0.0)

    def need(self, tau) -> float:
        # ``max(0, max_t Σ_{i free, not firing} τ_{t,i}κ_i − Σ_{i free, firing} τ_{t,i}κ_i)``.
        need = 0.0
        for row, tr in enumerate(self.trans):
            kap = self.forms_at[tuple(bool(x) for x in tr.arrived)][1]
            sign = np.where(tr.fired, 1.0, -1.0) * tr.free
            need = max(need, float(-(sign * tau[row]) @ kap))
        return need

    def structure_failures(self, cert) -> list:
        # A multiplier of an agent in its dead time (it has no trigger there).
        tau = np.asarray(cert.multipliers)
        return [f"transition {row}: agent {i + 1} is in its dead time but has a multiplier"
                for row, tr in enumerate(self.trans) for i in range(self.loop.N) if not tr.free[i] and tau[row, i] != 0]

    def inequalities(self, cert):
        # The LMI of every transition.
        loop, h, Ps, tau = self.loop, self.loop.h, cert.storages, cert.multipliers
        norms = [float(np.linalg.norm(P, 2)) for P in Ps]
        for row, (a, b_, arr, fired, dly, free) in enumerate(self.trans):
            Ta, Tb = self._selections[a], self._selections[b_]
            J = Tb.T @ Ta
            Dl = Tb.T @ loop.step_delta(arr, fired, dly) @ Ta
            Pa, Pb = Ps[a], Ps[b_]
            core = (J.T @ Pb @ J - Pa + J.T @ Pb @ Dl + Dl.T @ Pb @ J + Dl.T @ Pb @ Dl) / h
            Q, kap = self.forms_at[tuple(bool(x) for x in arr)]
            terms = () if self.forms.always else tuple(
                (1.0 if fired[i] else -1.0, tau[row, i], Ta.T @ Q[i] @ Ta, kap[i]) for i in range(loop.N) if free[i])
            yield SProcedureLMI(f"transition {row} (mode {a} → {b_})", core, Pa, norms[a], terms)

    def record(self, status: str, message: str, **values) -> DelayedCertificate:
        # A certificate with delays of this problem.
        f, loop = self.forms, self.loop
        return DelayedCertificate(status=status, message=message, strategy=f.strategy, sampling_period=loop.h,
                                  sigma=f.sigma, eta=f.eta, b=f.b, delay_bound=f.delay_bound, solver=self.solver,
                                  loop=loop, forms=f, problem=self, lmis=self.lmis, modes=len(self.modes),
                                  delays=loop.delays, dead_time=loop.dead_time, **values)

    def certified_message(self, cert) -> str:
        # The one line of a certified certificate with delays.
        d = cert.delays
        return (f"certified for every delay of {d.p_min}–{d.p_max} steps ({d.mode}) with a dead time of "
                f"{cert.dead_time} steps: λ = 1 − h·{cert.rate:.4g}, V_inf = {cert.V_inf:.4g}, ultimate max "
                f"‖x_i − x_j‖ ≤ {math.sqrt(cert.intersample_bound):.4g}; {cert.modes} storages, {cert.lmis} LMIs, "
                f"smallest LMI margin {cert.margins['lmi']:.2g}")

