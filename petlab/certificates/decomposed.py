"""The decomposed certificate with delays: a common disagreement storage plus per-agent clock-dependent terms.

The exact method with delays (:class:`~petlab.certificates.Delayed`) has one storage per mode of the network and one
LMI per transition: for the paper's example 38 416 storages and 104 976 LMIs, out of reach in one SDP.  Here the
storage has structure (the notation of :mod:`petlab.certificates.agents`; a mode m = (m_1, …, m_N))::

    V_m(ξ) = x̂ᵀP_0x̂ + Σ_j ξ_jᵀ P_j(m_j) ξ_j,     ξ_j = (x̂ at j, e_j, the lags of j's channels in flight in m_j),

and since ``M_t = R_t F`` (the x̂ rows of ``M_tξ`` do not depend on t, agent j's rows on t_j only), the LMI of a
transition t = (v_1, …, v_N) (eq:CondDelay through the S-procedure, eq:yij_prop in the map) is a sum::

    L_t = Ψ_0 + Σ_j [Φ_j(v_j) + s_j τ_j(v_j, α_j) Q_j^{α_j}]      (on the states of m),
    Ψ_0 = (F_xᵀP_0F_x − P_0)/h + κP_0,
    Φ_j(v) = (B_vᵀP_j(m′_j)B_v − Π_jᵀP_j(m_j)Π_j)/h + κΠ_jᵀP_j(m_j)Π_j      (B_v: j's rows of M_t),

with α_j the arrivals on the channels into j (its trigger reads z_j after them, eq:zidelay) and s_j = +1 if j
fires, −1 if not (free agents only; an agent in its dead time has no trigger).  So N × (one agent's transitions
× its arrival patterns) LMIs imply all of the product's: for every agent j, local transition v and pattern α ::

    Φ_j(v) + s_v τ_j(v, α) Q_j^α − μ_j(v, α) Σ_{c phantom in m_j} E_cᵀE_c ⪯ S_j − εtI/h,
    Ψ_0 + Σ_j S_j ⪯ −εtI/h,

with S_j a slack per agent and μ a penalty on the lags not in flight (zero on the mode's states, so it needs no
sign).  Summed along any transition they give ``L_t ⪯ −(N + 1)εtI/h``: the LMI of every transition of the network
holds with ``P_m = T_mᵀ(P_0 ⊕ Σ_jP_j(m_j))T_m`` and ``τ_{t,j} = τ_j(v_j, α_j)``; the constant (the homogenised η)
is the same kind of sum, ``c/h ≥ Σ_j g_j`` with ``g_j ≥ −s_vτ_j(v, α)κ_j``.  ``P_m ⪰ C_ijᵀC_ij`` (V bounds every
pair) through ``P_j(m) ⪰ B_j + εtI`` and ``P_0 ⊕ Σ_jB_j ⪰ C_ijᵀC_ij + εtI``; ``‖P_m‖ ≤ t`` through ``P_j(m) ⪯ t_jI``,
``P_0 ⪯ t_0I``, ``t ≥ t_0 + Σ_jt_j``.  Each agent's LMIs are written on the coordinates its terms touch, the
mirror image of a path's agent N+1−j is agent j's with mirrored variables (:class:`~petlab.certificates.agents.Mirror`),
and the x̂ block of each agent's first mode is fixed at zero (adding X to P_0 and subtracting it from every P_j(m)'s
x̂ block changes no P_m: without the pin the solver drifts along that direction).

**The re-check is on every transition of the network** (:func:`petlab.certificates.product.transition_lmis`: the
loop's own maps, the rule's forms on the full arrival vector, the assembled P_m and τ; the same inequality and margin
as the exact method) whenever they number at most :data:`GLOBAL_LIMIT`.  Beyond, the proof is the re-check of the
decomposed LMIs themselves (their matrices formed from the solver's numbers, :meth:`~petlab.certificates.lmi.Builder.evaluate`;
by Weyl's inequality ``λ_max(L_t) ≤ Σ_j max_v λ_max(agent j's LMI) + λ_max(the last)``), reported beside a uniform
sample of :data:`SAMPLED_TRANSITIONS` transitions re-checked on the loop's maps.
"""

from __future__ import annotations

import math

import numpy as np

from .agents import STORAGE_PARTS, AgentPieces, Mirror
from .certificate import DelayedCertificate
from .lmi import Builder, Cross, Scal, Sel, lmi_backend
from .problems import Problem
from .product import DecomposedStorage, ProductIndex, mode_bounds, transition_lmis
from .sdp import SOLVER_MARGIN

__all__ = ["Decomposed", "DecomposedCertificate", "GLOBAL_LIMIT", "SAMPLED_TRANSITIONS", "PHANTOM_CAP"]

#: Largest number of transitions (and modes) of the network the re-check enumerates (beyond: the local proof).
GLOBAL_LIMIT = 2_000_000
#: Transitions drawn uniformly and re-checked on the loop's maps beside the local proof, beyond GLOBAL_LIMIT.
SAMPLED_TRANSITIONS = 20_000
#: The penalty μ of a lag not in flight is at most this times t/h (unbounded, the solver drifts along it).
PHANTOM_CAP = 1e3


class Decomposed(Problem):
    """The decomposed SDP of a loop with messages in flight (module notes); a :class:`~petlab.certificates.Problem` kind.

    Parameters
    ----------
    loop : DelayedLoop
        With a dead time ≥ p_max.
    forms : TriggerForms
        The rule's forms with no message arriving.
    solver : {"auto", "SDPA", "CLARABEL"}
        The backend (:func:`petlab.certificates.lmi.lmi_backend`; "auto": SDPA if installed).
    storage : {"local", "none"}
        What each agent's block reads besides its model error and lags (:data:`petlab.certificates.agents.STORAGE_PARTS`).
    mirror : bool
        Use the mirror symmetry of a path when the graph, the channels and the rule have it.

    Attributes
    ----------
    pieces : AgentPieces
    index : ProductIndex
        The network as the product of the agents' automata.
    mirror : Mirror or None
    reps : list of int
        The agents whose LMIs are written (the others are mirror images).
    """

    regions = "all"
    method = "decomposed"
    infeasible_reason = ("(the decomposed LMIs have no solution: this method cannot certify the rule with these delays; "
                         "not a proof that it diverges)")
    unsolved_note = ""
    multiplier_layout = "one table per agent: (its transitions, its incoming arrival patterns)"

    def __init__(self, loop, forms, solver: str = "auto", *, storage: str = "local", mirror: bool = True):
        from .._validate import as_choice

        self.loop, self.forms, self.solves = loop, forms, 0
        self.solver = lmi_backend(solver)
        self.storage = as_choice("storage", storage, STORAGE_PARTS)
        self.pieces = AgentPieces(loop, forms, self.storage)
        self.index = ProductIndex(loop, self.pieces.agents)
        self.mirror = Mirror.of(self.pieces) if mirror else None
        self.reps = [j for j in range(loop.N) if self.mirror is None or j <= self.mirror.agent[j]]
        self._x = {}

    # -- the SDP ------------------------------------------------------------------------------------------------
    def compile(self) -> Builder:
        # The builder: variables, every agent's LMIs, the network's LMI, the bounds (module notes).
        st, b = self.pieces, Builder()
        self.b = b
        self.t, self.c = b.scalar(), b.scalar(nonneg=True)
        self.P0 = b.sym(st.nx)
        self.P = {}
        for j in self.reps:  # the x̂ block of every agent's first mode is pinned at zero (module notes)
            kx = len(st.xloc(j))
            self.P[j] = [b.sym(len(st.coords(j, m)), zero=(lambda a_, c_, kx=kx: a_ < kx and c_ < kx) if m == 0 else None)
                         for m in range(len(st.agents[j].modes))]
        self.tau, self.S, self.g = {}, {}, {}
        for j in self.reps:
            self._agent_lmis(j)
        self._network_lmi()
        self._bounds()
        b.minimize(self.c, 1.0)
        b.minimize(self.t, 1e-6)  # breaks the tie along the storage's shared directions
        return b

    @property
    def _eps(self) -> float:
        return SOLVER_MARGIN / self.loop.h

    def _agent_lmis(self, j: int) -> None:
        """Agent j's LMIs: for each transition v and incoming pattern α, ``Φ_j(v) + s τ Q − μ E_ph ⪯ S_j − εtI/h``."""
        st, b, h = self.pieces, self.b, self.loop.h
        a, sup = st.agents[j], np.asarray(st.supports[j])
        pos = -np.ones(st.dim, dtype=int)
        pos[sup] = np.arange(len(sup))
        ks = len(sup)
        self.S[j], self.g[j], self.tau[j] = b.sym(ks), b.scalar(), {}
        always = bool(self.forms.always)
        for k, v in enumerate(a.transitions):
            idx, idx2 = pos[st.coords(j, v.source)], pos[st.coords(j, v.target)]
            _, D = st.delta_rows(j, v)
            D = D[:, sup]
            Pm, Pm2 = self.P[j][v.source], self.P[j][v.target]
            base = [Cross(Pm2, idx2, D, 1.0 / h), Sel(Pm, idx, 1.0, kappa=True)]
            if v.target != v.source:
                base += [Sel(Pm2, idx2, 1.0 / h), Sel(Pm, idx, -1.0 / h)]
            ph = pos[st.phantoms(j, v.source)]
            E = np.zeros((ks, ks))
            E[ph, ph] = 1.0
            triggered = v.free and not always
            for alpha in (st.patterns(j) if triggered else st.patterns(j)[:1]):
                terms, coeffs = list(base), {self.g[j]: 1.0}
                if triggered:
                    tk = self.tau[j][(k, alpha)] = b.scalar(nonneg=True)
                    Q, kap = st.trigger(j, alpha)
                    sign = 1.0 if v.fires else -1.0
                    terms.append(Scal(tk, sign * Q[np.ix_(sup, sup)]))
                    coeffs[tk] = sign * kap  # g_j ≥ −s τ κ
                if ph.size:
                    mu = b.scalar(nonneg=True)
                    terms.append(Scal(mu, -E))
                    b.linear({self.t: PHANTOM_CAP / h, mu: -1.0})
                terms.append(Sel(self.S[j], np.arange(ks), -1.0))
                b.lmi(ks, terms, margin=(self.t, self._eps), tag=("agent", j, k, alpha))
                b.linear(coeffs)

    def _mirrored(self, j: int, X_of, idx_of) -> Sel:
        """Agent j's variable as a term: its own (a representative) or its mirror image's, signed."""
        if j in self.reps:
            return Sel(X_of(j), idx_of(j), 1.0)
        r = self.mirror.agent[j]
        im, sg = self.mirror.image(idx_of(r))
        return Sel(X_of(r), im, 1.0, signs=sg)

    def _network_lmi(self) -> None:
        """``Ψ_0 + Σ_j S_j ⪯ −εtI/h`` and ``c ≥ Σ_j g_j``."""
        st, b, h = self.pieces, self.b, self.loop.h
        terms = [Cross(self.P0, st.ix, st.Fd[st.ix], 1.0 / h), Sel(self.P0, st.ix, 1.0, kappa=True)]
        terms += [self._mirrored(j, lambda r: self.S[r], lambda r: st.supports[r]) for j in range(st.N)]
        b.lmi(st.dim, terms, margin=(self.t, self._eps), tag=("network",))
        coeffs = {self.c: 1.0}
        for j in range(st.N):
            r = j if j in self.reps else self.mirror.agent[j]
            coeffs[self.g[r]] = coeffs.get(self.g[r], 0.0) - 1.0
        b.linear(coeffs)

    def _bounds(self) -> None:
        """``P_j(m) ⪰ B_j + εtI``, ``P_0 ⊕ Σ_jB_j ⪰ C_ijᵀC_ij + εtI``, and ``‖P_m‖ ≤ t`` (module notes)."""
        st, b, eps = self.pieces, self.b, SOLVER_MARGIN
        self.B, self.tj = {}, {}
        for j in self.reps:
            kb = len(st.xloc(j)) + st.n
            self.B[j], self.tj[j] = b.sym(kb), b.scalar(nonneg=True)  # t_j ≥ λ_max of P_j(m) embedded: ≥ 0
            for m, Pm in enumerate(self.P[j]):
                k = len(st.coords(j, m))
                b.lmi(k, [Sel(Pm, np.arange(k), -1.0), Sel(self.B[j], np.arange(kb), 1.0)], margin=(self.t, eps),
                      tag=("below", j, m))
                b.lmi(k, [Sel(Pm, np.arange(k), 1.0), Scal(self.tj[j], -np.eye(k))], tag=("above", j, m))
        t0 = b.scalar(nonneg=True)
        b.lmi(st.nx, [Sel(self.P0, np.arange(st.nx), 1.0), Scal(t0, -np.eye(st.nx))], tag=("above", -1, 0))
        tsum = {self.t: 1.0, t0: -1.0}
        for j in range(st.N):
            r = j if j in self.reps else self.mirror.agent[j]
            tsum[self.tj[r]] = tsum.get(self.tj[r], 0.0) - 1.0
        b.linear(tsum)
        nb = st.nx + st.N * st.n
        low = [Sel(self.P0, st.ix, -1.0)]
        for j in range(st.N):
            term = self._mirrored(j, lambda r: self.B[r], lambda r: np.concatenate([st.xloc(r), st.ie[r]]))
            low.append(term._replace(scale=-1.0))
        for i, k, C in self.loop.pair_matrices:
            Ch = (C @ st.Thinv)[:, :nb]
            b.lmi(nb, low, const=Ch.T @ Ch, margin=(self.t, eps), tag=("pair", i, k))

    def solve(self, kappa: float) -> tuple:
        """``(status, storage, multipliers)`` at rate κ (:meth:`petlab.certificates.lmi.Builder.solve`).

        Parameters
        ----------
        kappa : float

        Returns
        -------
        tuple
            ``(status, DecomposedStorage, per-agent multiplier tables)``; None, None when not solved.
        """
        builder = self.problem
        self.solves += 1
        status, x, info = builder.solve(float(kappa), self.solver)
        self.last_solve = info
        if status != "optimal":
            return status, None, None
        self._x[float(kappa)] = x
        return ("optimal", *self._values(x))

    def _values(self, x) -> tuple:
        """The storage in ξ and every agent's multiplier table from the solution vector (mirror images filled in)."""
        st, mr = self.pieces, self.mirror
        P0 = np.zeros((st.dim, st.dim))
        P0[:st.nx, :st.nx] = self.P0.value(x)
        P0 = st.That.T @ P0 @ st.That
        blocks, tau = {}, {}
        for j in self.reps:
            blocks[j] = [X.value(x) for X in self.P[j]]
            tau[j] = {key: max(0.0, float(x[k])) for key, k in self.tau[j].items()}
        for j in range(st.N):
            if j in blocks:
                continue
            r = mr.agent[j]
            blocks[j] = [None] * len(st.agents[j].modes)
            for m, Pm in enumerate(blocks[r]):
                im, sg = mr.image(st.coords(r, m))
                dst = list(st.coords(j, mr.mode[r][m]))
                order = [int(np.flatnonzero(im == d_)[0]) for d_ in dst]
                blocks[j][mr.mode[r][m]] = (sg[:, None] * Pm * sg[None, :])[np.ix_(order, order)]
            tau[j] = {(mr.trans[r][k], mr.alpha(r, alpha)): val for (k, alpha), val in tau[r].items()}
        E = [np.array([st.embed(j, m, blocks[j][m]) for m in range(len(st.agents[j].modes))]) for j in range(st.N)]
        tables = []
        for j, a in enumerate(st.agents):
            T = np.zeros((len(a.transitions), 1 << len(a.incoming)))
            for (k, alpha), val in tau[j].items():
                T[k, int(np.dot(np.array(alpha, dtype=np.int64), 1 << np.arange(len(alpha))))] = val
            tables.append(T)
        return DecomposedStorage((P0 + P0.T) / 2, E), tables

    def slacks(self, kappa: float):
        # The solver's whole vector at κ (the slacks S_j, g_j, μ and the bounds' variables): what the local re-check
        # evaluates.
        return self._x.get(float(kappa))

    def clean(self, storages, tau) -> tuple:
        # The storage as built (symmetric), the multipliers clipped at 0.
        return storages, self.clipped(tau)

    def clipped(self, tau):
        # Every agent's table clipped at 0.
        return [np.maximum(np.asarray(T, dtype=float), 0.0) for T in tau]

    # -- the constant ---------------------------------------------------------------------------------------------
    def need(self, tau) -> float:
        # ``Σ_j max(0, max_{v free, α} −s_v τ_j(v, α) κ_j)``: at least every transition's ``−Σ_j s_j τ_{t,j} κ_j``.
        if self.forms.always:
            return 0.0
        total = 0.0
        for j, a in enumerate(self.pieces.agents):
            s = np.array([(1.0 if v.fires else -1.0) * v.free for v in a.transitions])
            total += max(0.0, float(np.max(-(s[:, None] * tau[j]) * self.forms.kappa[j])))
        return total

    @property
    def has_constant(self) -> bool:
        """Some κ_i > 0 (η > 0)."""
        return bool(np.any(self.forms.kappa > 0))

    # -- the re-check ---------------------------------------------------------------------------------------------
    @property
    def multiplier_rows(self) -> int:
        """Transitions of the network (what the re-check covers)."""
        return self.index.transitions

    @property
    def lmis(self) -> int:
        """Transitions of the network the re-check covers (all of them up to :data:`GLOBAL_LIMIT`)."""
        return self.index.transitions

    @property
    def enumerated(self) -> bool:
        """Whether the re-check enumerates every transition and mode (≤ :data:`GLOBAL_LIMIT`)."""
        return self.index.transitions <= GLOBAL_LIMIT and self.index.modes <= GLOBAL_LIMIT

    def multiplier_values(self, cert) -> np.ndarray:
        # Every agent's table, flattened.
        return np.concatenate([np.ravel(T) for T in cert.multipliers])

    def shape_error(self, cert) -> str | None:
        # The storage's common term and blocks, and one multiplier table per agent, of the right shapes.
        st, S = self.pieces, cert.storages
        if not isinstance(S, DecomposedStorage) or len(S.E) != st.N:
            return f"the storage must be a DecomposedStorage with one block per agent ({st.N})"
        for M, what in [(S.P0, "P_0")] + [(S.E[j][m], f"agent {j + 1}'s block {m}") for j in range(st.N)
                                          for m in range(len(S.E[j]))]:
            M = np.asarray(M)
            if M.shape != (st.dim, st.dim) or not np.all(np.isfinite(M)) or not np.array_equal(M, M.T):
                return f"{what} must be a finite symmetric ({st.dim}, {st.dim}) matrix"
        for j, a in enumerate(st.agents):
            if len(S.E[j]) != len(a.modes):
                return f"agent {j + 1} has {len(a.modes)} modes; its storage has {len(S.E[j])} blocks"
        shapes = [(len(a.transitions), 1 << len(a.incoming)) for a in st.agents]
        if len(cert.multipliers) != st.N or any(np.shape(T) != s for T, s in zip(cert.multipliers, shapes)):
            return f"the multipliers must be {self.multiplier_layout}: shapes {shapes}"
        return None

    def structure_failures(self, cert) -> list:
        # A multiplier of an agent's transition in its dead time (it has no trigger there), and an agent's block that
        # reads coordinates outside its own (another agent's model error, a lag not in flight): the decomposition's
        # proof (module notes) rests on both.
        st, out = self.pieces, []
        for j, a in enumerate(st.agents):
            for k, v in enumerate(a.transitions):
                if not v.free and np.any(np.asarray(cert.multipliers[j])[k] != 0):
                    out.append(f"agent {j + 1}, transition {k}: in its dead time but with a multiplier")
            for m in range(len(a.modes)):
                own = np.zeros(st.dim, dtype=bool)
                own[np.concatenate([st.ix if len(st.xloc(j)) else st.ix[:0], st.ie[j]]
                                   + [st.idc[c] for c in a.in_flight(m)])] = True
                E = np.asarray(cert.storages.E[j][m])
                if np.any(E[~own]) or np.any(E[:, ~own]):
                    out.append(f"agent {j + 1}'s storage block of mode {m} reads coordinates outside its own (another "
                               "agent's model error or a lag not in flight)")
        return out

    def _tau_of(self, cert):
        """``(K, arrays) → τ_{t,j} = τ_j(v_j, α_j)`` of every transition (0 in the dead time)."""
        def tau_of(K, arr):
            out = np.zeros(K.shape, dtype=float)
            for j, a in enumerate(self.pieces.agents):
                inc = list(a.incoming)
                code = (arr["arrived"][:, inc].astype(np.int64) @ (1 << np.arange(len(inc)))) if inc else 0
                out[:, j] = np.where(arr["free"][:, j], np.asarray(cert.multipliers[j])[K[:, j], code], 0.0)
            return out
        return tau_of

    def _forms_of(self):
        """Arrivals ((C,) bools) → the rule's forms with those arrivals (cached)."""
        from .forms import trigger_forms

        f, loop, cache = self.forms, self.loop, {}

        def forms_of(arrived):
            arr = np.asarray(arrived, dtype=bool).reshape(loop.C)
            key = arr.tobytes()
            if key not in cache:
                cache[key] = trigger_forms(loop, f.rule, sigma=f.sigma, eta=f.eta, b=f.b, delay_bound=f.delay_bound,
                                           arrived=arr.copy())
            return cache[key]
        return forms_of

    def inequalities(self, cert):
        # Every transition's LMI (enumerated), or the decomposed LMIs' local proof and a sample (module notes).
        K = self.index.transitions_all() if self.enumerated else self.index.sample(SAMPLED_TRANSITIONS)
        yield from transition_lmis(self.index, cert.storages, self._tau_of(cert), self._forms_of(), K,
                                   always=bool(self.forms.always))
        if not self.enumerated:
            yield from self.local_proof(cert)

    def storage_bounds(self, cert) -> list:
        # Every mode's storage (enumerated), else the local proof's (an inequality of its own) and none here.
        return mode_bounds(self.index, cert.storages, self.index.modes_all()) if self.enumerated else []

    def local_proof(self, cert) -> list:
        """The decomposed LMIs re-evaluated at the solver's numbers (without its margins): the proof beyond
        :data:`GLOBAL_LIMIT`.

        Every LMI's matrix is formed from its terms (:meth:`petlab.certificates.lmi.Builder.evaluate`).  For any
        transition t, ``L_t`` is the sum of one LMI of every agent (placed on the coordinates it is written on) and the
        network's (module notes), so by Weyl's inequality ``λ_max(L_t) ≤ Σ_j max_v λ_max(agent j's LMI, placed) +
        λ_max(the network's)`` (a placed matrix has the eigenvalue 0 off its coordinates): one
        :class:`~petlab.certificates.verify.SplitLMI`.  The storage bounds are a sum of positive semidefinite pieces
        on coordinates that cover every mode's (``P_j(m) − B_j`` on agent j's, ``P_0 ⊕ Σ_jB_j − C_ijᵀC_ij`` on x̂ and
        e), so each piece is checked on its own coordinates.

        Parameters
        ----------
        cert : DecomposedCertificate

        Returns
        -------
        list
            The transitions' :class:`~petlab.certificates.verify.SplitLMI` (with the constant ``c/h ≥ Σ_j g_j``), then
            every storage bound as an :class:`~petlab.certificates.verify.SProcedureLMI` without multipliers.
        """
        from .verify import SplitLMI, SProcedureLMI

        st, b, kappa = self.pieces, self.problem, cert.rate
        x = np.array(cert.slacks, dtype=float)
        for j in self.reps:
            for k in self.tau[j].values():
                x[k] = max(0.0, x[k])
        pieces, bounds = {}, []
        for L in b.lmis:
            kind = L.tag[0]
            M = b.evaluate(L, x, kappa)
            if kind in ("below", "pair"):
                bounds.append(SProcedureLMI(f"the storage bound {L.tag} (local proof)", M, np.zeros_like(M), 0.0, ()))
            elif kind in ("agent", "network"):
                idx = st.supports[L.tag[1]] if kind == "agent" else np.arange(st.dim)
                full = np.zeros((st.dim, st.dim))
                full[np.ix_(idx, idx)] = M
                pieces.setdefault(L.tag[:2] if kind == "agent" else kind, []).append(full)
        parts = [(f"agent {j + 1}", tuple(pieces[("agent", j if j in self.reps else self.mirror.agent[j])]))
                 for j in range(st.N)] + [("the network's LMI", tuple(pieces["network"]))]
        scale = sum(max(float(np.linalg.norm(X, 2)) for X in mats) for _, mats in parts)
        return [SplitLMI("the decomposed LMIs (local proof)", tuple(parts), scale, self.need(cert.multipliers))] + bounds

    # -- the certificate ------------------------------------------------------------------------------------------
    def _bound(self, cert) -> None:
        # The pairwise factors and the bound between samples over every mode (enumerated); beyond GLOBAL_LIMIT the
        # factor 1 that P_m ⪰ C_ijᵀC_ij proves at the samples, and no bound between them.
        from .sdp import INTERSAMPLE_POINTS

        if self.enumerated:
            pf, grid, rho = _pair_factors(self.index, cert.storages, self.index.modes_all(),
                                          points=min(INTERSAMPLE_POINTS, DECOMPOSED_INTERSAMPLE_POINTS))
            cert.pair_factor, cert.intersample_grid, cert.intersample_factor = pf, grid, rho
            cert.intersample_bound = float(rho * cert.V_inf)
        else:
            cert.pair_factor = np.ones((self.loop.N, self.loop.N)) - np.eye(self.loop.N)
        cert.pair_bound = float(cert.pair_factor.max() * cert.V_inf)

    def mode_index(self, mode) -> tuple:
        """Every agent's mode index of a network mode (per-agent ``(clock, in-flight flags)``).

        Parameters
        ----------
        mode : tuple

        Returns
        -------
        tuple of int
        """
        from .._validate import PetlabValueError

        try:
            return tuple(a.modes.index(m) for a, m in zip(self.pieces.agents, mode))
        except ValueError:
            raise PetlabValueError(f"the run is in a mode the certificate does not cover ({mode}); was it simulated "
                                   "with the certified rule (its dead time) and delays?") from None

    def record(self, status: str, message: str, **values) -> "DecomposedCertificate":
        # A decomposed certificate of this problem.
        f, loop = self.forms, self.loop
        return DecomposedCertificate(status=status, message=message, strategy=f.strategy, sampling_period=loop.h,
                                     sigma=f.sigma, eta=f.eta, b=f.b, delay_bound=f.delay_bound, solver=self.solver,
                                     loop=loop, forms=f, problem=self, lmis=self.index.transitions,
                                     modes=self.index.modes, delays=loop.delays, dead_time=loop.dead_time, **values)

    def certified_message(self, cert) -> str:
        # The one line of a decomposed certificate: what the re-check covered.
        d = cert.delays
        checked = (f"every one of its {self.index.transitions} transitions re-checked" if self.enumerated else
                   f"its decomposed LMIs re-checked (a proof for all {self.index.transitions:.3g} transitions) and "
                   f"{SAMPLED_TRANSITIONS} sampled transitions")
        between = (f"ultimate max ‖x_i − x_j‖ ≤ {math.sqrt(cert.intersample_bound):.4g}" if cert.intersample_bound
                   is not None else f"ultimate max ‖x_i − x_j‖ ≤ {math.sqrt(cert.pair_bound):.4g} at the samples")
        return (f"certified (decomposed) for every delay of {d.p_min}–{d.p_max} steps ({d.mode}) with a dead time of "
                f"{cert.dead_time} steps: λ = 1 − h·{cert.rate:.4g}, V_inf = {cert.V_inf:.4g}, {between}; {checked}, "
                f"smallest LMI margin {cert.margins['lmi']:.2g}")

    def sizes(self) -> dict:
        """The SDP's size (:meth:`petlab.certificates.lmi.Builder.sizes`) and the network's.

        Returns
        -------
        dict
        """
        return self.problem.sizes() | {"modes": self.index.modes, "transitions": self.index.transitions,
                                       "agents_written": len(self.reps), "zeroed": self.pieces.zeroed}


#: Grid points of [0, h] for the bound between samples of a decomposed certificate (every mode of the network: fewer
#: than :data:`petlab.certificates.INTERSAMPLE_POINTS`, the Lipschitz bound in between closes the gaps).
DECOMPOSED_INTERSAMPLE_POINTS = 9


def _pair_factors(index, storage, modes, *, points):
    from .product import pair_factors

    return pair_factors(index, storage, modes, points=points)


class DecomposedCertificate(DelayedCertificate):
    """A decomposed certificate with delays (:class:`Decomposed`): ``storages`` is a
    :class:`~petlab.certificates.product.DecomposedStorage` and ``multipliers`` one table per agent.

    Attributes
    ----------
    status, message, strategy, sampling_period, sigma, eta, b, delay_bound, rate, lam, c, V_inf
        As :class:`~petlab.certificates.Certificate`.
    storages : DecomposedStorage
        ``V_m(ξ) = ξᵀ(P_0 + Σ_j E_j(m_j))ξ``.
    multipliers : list of ndarray
        Agent j's ``τ_j(v, α)``: one row per transition of its automaton, one column per incoming arrival pattern.
    pair_factor, intersample_factor, intersample_grid, pair_bound, intersample_bound
        As :class:`~petlab.certificates.Certificate` (over every mode of the network).
    margins, solve_s, solves, solver, loop, forms, problem, modes, lmis, delays, dead_time
        As :class:`~petlab.certificates.DelayedCertificate`.
    slacks : ndarray
        The solver's whole vector (what the local proof evaluates).
    """

    SUMMARY_KEYS = DelayedCertificate.SUMMARY_KEYS

    def storage_batch(self, xi, modes) -> np.ndarray:
        # ``V_{m_k}(ξ_k)`` of lifted states each in its mode, at once.
        self.require_certified()
        idx = np.array([self.problem.mode_index(m) for m in modes], dtype=np.int64).reshape(len(modes), -1)
        xi = np.asarray(xi, dtype=float)
        return np.einsum("ka,kab,kb->k", xi, self.storages.full(idx), xi)

    def V(self, xi, mode=None) -> float:
        # ``V_m(ξ)`` of one lifted state in a mode of the network.
        self.require_certified()
        M = self.storages.full(np.array([self.problem.mode_index(mode)]))[0]
        xi = np.asarray(xi, dtype=float)
        return float(xi @ M @ xi)

    def start_storage(self) -> np.ndarray:
        # The storage of the first instant's mode (every clock 1, nothing in flight), on its coordinates.
        self.require_certified()
        start = tuple(a.modes.index((1, tuple(False for _ in a.channels))) for a in self.problem.pieces.agents)
        r = self.problem.index.coordinates(np.zeros(self.loop.C, dtype=bool))
        return self.storages.full(np.array([start]))[0][np.ix_(r, r)]
