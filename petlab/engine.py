"""Fast engine: the simulator of :mod:`petlab.simulate`, vectorised over agents, edges and runs.

:func:`simulate_batch` runs ``M`` independent runs of one system (different seeds, hence
delay and loss realisations, and/or different initial states) as one array program and
returns per-run results (:class:`EnsembleResult`).  The semantics are exactly those of
:func:`petlab.simulate.simulate` (its module docstring fixes the order of operations at a
sampling instant: propagation, arrivals with newest-send-time-wins, trigger with the
discretisation errors just before reset, broadcasts with zero delays applied at once,
inputs eq:newinputs, exact step); the per-agent oracle ``tests/reference.py`` checks both.

Two paths, picked by size (``method="auto"``):

``"step"`` (large N, or many runs)
    One sampling instant at a time for all runs at once.  States ``x`` and ``y_ii`` have
    shape (M, N, n), the neighbour models ``y_ji`` (M, 2|E|, n), one row per directed edge;
    ``Σ_j a_ij y_ji`` is a ``scipy.sparse`` (N × 2|E|) product.  Nothing N × N is formed.
    Memory O(M (N + |E|) n) plus what is recorded.
``"jump"`` (small N, few runs; event-triggered strategies)
    Between two discrete events (a broadcast or an arrival) plants, models and inputs
    evolve as one LTI system ``s ← T s`` on ``s = (x, y_ii, y_ji)`` (dimension
    (2N + 2|E|) n).  From precomputed powers ``T^j`` the states of a block of up to
    ``J`` future instants are formed at once, the triggers of the whole block are
    evaluated vectorised with the same formulas, the engine jumps to the first instant
    where an agent fires or a message arrives, processes that instant exactly as the
    step path does, and continues.  For the rules with a fast form (theorem2,
    theorem3-state and their ZOH variants) the vectors inside the quadratic forms are
    linear in ``s``, so their maps are folded into the powers: one product
    ``[Q_jᵀ; T^j[:Nn]] s`` per block gives the trigger inputs and the plants' states of
    every instant, and the full state ``T^j s`` is formed only where the block ends or an
    event happens.  ``T`` is dense ((2N+2|E|) n squared), so this path
    is only used while that dimension is small (:data:`JUMP_MAX_DIM`).

Both paths agree with the oracle to ~1e-12 relative; ``T^j s`` differs from ``j``
repeated steps by rounding only, so a trigger decision that is a tie to ~1e-12 could in
principle differ between the paths (none was seen in the tests).

Delay draws: ``np.random.SeedSequence(seed).spawn(2)`` gives each run a delay stream and
a loss stream; the delay model is asked agent by agent in increasing order within a step
(``dmodel.draw_steps(i, receivers, mu, rng, h)``), as in :func:`~petlab.simulate.simulate`.
For the built-in ``NoDelay``/``FixedDelay`` (no randomness) and ``RandomDelay`` the draws
of one step are made in one call; for ``RandomDelay`` this is used only after checking, on
this numpy, that one ``integers`` call of size ``k₁+k₂+…`` yields the same numbers as the
sequence of calls of sizes ``k₁, k₂, …`` (numpy's bounded-integer sampler keeps its 32-bit
buffer in the bit generator).  Loss draws (``random``) are concatenated the same way.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
import scipy.sparse as sp

from ._validate import NonFiniteStateError, PetlabValueError, as_choice, as_int, as_matrix
from .bounds import NormIntegral, Theorem3Constants, b_e, lambda_bar, theorem3_constants
from .consensus import MultiAgentSystem, disagreement
from .delays import FixedDelay, NoDelay, RandomDelay, seconds_to_steps
from .simulate import DEFAULT_B, DEFAULT_SIGMA, Faults, resolve_run_parameters
from .strategies import TriggerContext, get_strategy
from .system import c2d_zoh

__all__ = ["EnsembleResult", "simulate_batch", "JUMP_MAX_DIM", "spectral_radius_sparse", "diameter"]

#: Largest state dimension (2N + 2|E|) n for which the event-jump path is used by ``method="auto"``.
JUMP_MAX_DIM = 160
#: Up to this many agents, aggregation and disagreement use small dense products / all pairs.
SMALL_N = 64
#: Shortest block of candidate instants evaluated at once by the jump path.
JUMP_BLOCK_MIN = 16
#: Longest block of candidate instants (number of precomputed powers of T) of the jump path.
JUMP_BLOCK_MAX = 256
#: After an event the block length is divided by this (it doubles after every quiet block).
_JUMP_SHRINK = 4
#: Above this many agents the dense matrices of MultiAgentSystem / bounds are not touched.
DENSE_MAX_N = 1000
#: Largest number of powers of T formed by one product when the jump path builds them.
_POWER_CHUNK = 16
_RECORD = ("summary", "full")
_METHODS = ("auto", "jump", "step")


# ----------------------------------------------------------------------------------------------
# small numerical helpers
# ----------------------------------------------------------------------------------------------
def spectral_radius_sparse(adj) -> float:
    """Spectral radius of a symmetric non-negative adjacency (``eigsh``, largest algebraic).

    By Perron–Frobenius the spectral radius of a non-negative symmetric matrix is its
    largest eigenvalue, so ``which="LA"`` is exact and robust for bipartite graphs
    (where ``±ρ`` share the largest magnitude).
    """
    from scipy.sparse.linalg import eigsh

    A = sp.csr_array(adj, dtype=float)
    v0 = np.ones(A.shape[0])  # the Perron vector is positive: a deterministic, good start
    return float(eigsh(A, k=1, which="LA", v0=v0, return_eigenvectors=False)[0])


def _lambda_bar(system: MultiAgentSystem) -> float:
    """``λ̄ = ρ(𝒜)² λ_max(PBBᵀP)`` (Theorem 3); sparse ``eigsh`` for large N (bounds.lambda_bar is dense)."""
    if system.N <= DENSE_MAX_N:
        return lambda_bar(system)
    rho = spectral_radius_sparse(system.graph.adjacency_sparse)
    return rho**2 * float(np.linalg.eigvalsh(system.PBBP)[-1])


def diameter(x: np.ndarray) -> float:
    """``max_{i,j} ‖x_i − x_j‖`` of one point set ``x`` (N, n), exact, in O(N n) typical time.

    A lower bound ``L`` comes from a farthest-point sweep; a pair farther apart than ``L``
    needs both points at distance ``> L − r_max`` from the centroid (``r_max`` the largest
    such distance), so only those candidates are compared pairwise (in chunks).
    """
    x = np.asarray(x, dtype=float)
    N = x.shape[0]
    if N <= 64:
        return float(disagreement(x))
    c = x.mean(axis=0)
    r = np.sqrt(np.einsum("ik,ik->i", x - c, x - c))
    rmax = float(r.max())
    a = int(np.argmax(r))
    da = np.einsum("ik,ik->i", x - x[a], x - x[a])
    bidx = int(np.argmax(da))
    db = np.einsum("ik,ik->i", x - x[bidx], x - x[bidx])
    best = max(float(da[bidx]), float(db.max()))
    lower = np.sqrt(best)
    cand = np.flatnonzero(r >= lower - rmax - 1e-12 * max(1.0, rmax))
    xc = x[cand]
    for s in range(0, len(cand), 512):
        d = xc[s : s + 512, None, :] - xc[None, :, :]
        best = max(best, float(np.max(np.einsum("ijk,ijk->ij", d, d))))
    return float(np.sqrt(best))


def _mm(v: np.ndarray, K: np.ndarray) -> np.ndarray:
    """``v @ K`` over the last axis as one 2-D product (numpy loops over the batch of a 3-D matmul)."""
    shape = v.shape
    return (np.ascontiguousarray(v).reshape(-1, shape[-1]) @ K).reshape(shape[:-1] + (K.shape[1],))


@lru_cache(maxsize=None)
def _pairs(N: int):
    return np.triu_indices(N, k=1)


@lru_cache(maxsize=None)
def _pair_difference_matrix(N: int, n: int):
    """(N n, P n) matrix taking stacked agents to the differences x_i − x_j of all P pairs i < j."""
    I, J = _pairs(N)
    Dm = np.zeros((N, len(I)))
    Dm[I, np.arange(len(I))] = 1.0
    Dm[J, np.arange(len(I))] = -1.0
    return np.kron(Dm, np.eye(n)), np.kron(np.eye(len(I)), np.ones((n, 1)))


def _disagreement_batch(x: np.ndarray) -> np.ndarray:
    """Disagreement ``max_{i,j} ‖x_i − x_j‖`` of every leading index of ``x`` (B, N, n)."""
    B_, N, n = x.shape
    if N <= 16:  # all pairs as two small products
        Dk, Sk = _pair_difference_matrix(N, n)
        d = np.ascontiguousarray(x).reshape(B_, N * n) @ Dk
        return np.sqrt(np.max((d * d) @ Sk, axis=1))
    if N <= SMALL_N:
        I, J = _pairs(N)
        d = x[:, I] - x[:, J]
        return np.sqrt(np.max(np.einsum("bpk,bpk->bp", d, d), axis=1))
    return np.array([diameter(xb) for xb in x])


@lru_cache(maxsize=None)
def _concatenated_draws_agree(k_values: int) -> bool:
    """Does one ``integers(0, K, size=a+b+…)`` / ``random(a+b+…)`` call equal the sequence of calls?"""
    sizes = [1, 2, 1, 3, 1, 1, 5, 2, 1, 4] * 7
    g1, g2 = np.random.default_rng(20240611), np.random.default_rng(20240611)
    seq = np.concatenate([g1.integers(0, k_values, size=k) for k in sizes])
    one = g2.integers(0, k_values, size=sum(sizes))
    seqf = np.concatenate([g1.random(k) for k in sizes])
    onef = g2.random(sum(sizes))
    return bool(np.array_equal(seq, one) and np.array_equal(seqf, onef) and g1.random() == g2.random())


def _sparse_theorem3_constants(system, x0, h, d, b, eta, G, Gamma):
    """Theorem 3's constants for the state-dependent rules without any dense N-sized matrix.

    Only ``G^p``, ``(G − I)G^{p−1}`` and λ̄ enter ``theorem3-state``; ``V_M`` and ``z̄_i``
    need β, an eigenvalue of the dense nN × nN matrix L̄ (eq:Lbar), and are left NaN.
    """
    p = int(np.ceil(d / h - 1e-9))
    if p < 1:
        raise PetlabValueError(
            f"Theorem 3 needs delay_bound >= sampling_period (p = d/h >= 1); got d = {d:g}, h = {h:g} "
            "(use the theorem2 strategy for negligible delays)"
        )
    Gp = np.linalg.matrix_power(G, p)
    GmIGp1 = (G - np.eye(system.n)) @ np.linalg.matrix_power(G, p - 1)
    nan = np.full(system.N, np.nan)
    unused = NormIntegral(float("nan"), float("nan"))  # Υ, Υ_h only multiply z̄_i (printed rule)
    return Theorem3Constants(
        h=h, d=p * h, p=p, b=b, eta=eta, G=G, E=system.c * Gamma @ system.F, Gp=Gp, GmIGp1=GmIGp1,
        Upsilon=unused, Upsilon_h=unused, lambda_bar=_lambda_bar(system),
        b_e=b_e(system.graph.neighbor_counts, system.N, b), V0=float(system.V(x0)), V_M=float("nan"), zbar=nan,
    )


# ----------------------------------------------------------------------------------------------
# results
# ----------------------------------------------------------------------------------------------
@dataclass
class EnsembleResult:
    """Per-run results of :func:`simulate_batch` (runs along axis 0, agents 0-based along axis 1).

    ``events[r]`` is an (K, 2) int array of ``(step μ, agent)`` (agent 1-based), the initial
    exchange at μ = 0 included, ordered by step then agent.  ``x`` holds the states at
    ``t_recorded`` (every ``decimate``-th instant and the last; every instant with
    ``record="full"``), or None.  ``delta``, ``threshold``, ``triggered`` (M, steps+1, N) and
    ``messages`` (one dict per run, as ``SimulationResult.messages``) only with ``record="full"``.
    """

    h: float
    steps: int
    seeds: np.ndarray  # (M,)
    broadcasts: np.ndarray  # (M, N) broadcasts per agent, initial exchange included
    min_inter_event_time: np.ndarray  # (M, N) seconds (inf: fewer than two events)
    final_disagreement: np.ndarray  # (M,)
    max_disagreement: np.ndarray  # (M,)
    events: list
    method: str
    params: dict
    wall_s: float
    t_recorded: np.ndarray | None = None
    x: np.ndarray | None = None  # (M, len(t_recorded), N, n)
    delta: np.ndarray | None = field(default=None, repr=False)
    threshold: np.ndarray | None = field(default=None, repr=False)
    triggered: np.ndarray | None = field(default=None, repr=False)
    messages: list | None = field(default=None, repr=False)

    @property
    def runs(self) -> int:
        return len(self.seeds)

    def event_steps(self, run: int, agent: int) -> np.ndarray:
        """Sampling indices μ of one agent's broadcasts in one run (agent 1-based)."""
        ev = self.events[as_int("run", run, low=0, high=self.runs - 1)]
        return ev[ev[:, 1] == as_int("agent", agent, low=1, high=self.broadcasts.shape[1]), 0]

    def summary(self, run: int = 0) -> dict:
        """The numbers :meth:`SimulationResult.summary` gives, for one run."""
        r = as_int("run", run, low=0, high=self.runs - 1)
        return {
            "strategy": self.params["strategy"],
            "broadcasts": self.broadcasts[r].tolist(),
            "min_inter_event_time": [float(v) for v in self.min_inter_event_time[r]],
            "final_disagreement": float(self.final_disagreement[r]),
            "max_disagreement": float(self.max_disagreement[r]),
        }


# ----------------------------------------------------------------------------------------------
# the engine
# ----------------------------------------------------------------------------------------------
class _Engine:
    """Constants of one system + strategy; the instant-processing shared by both paths."""

    def __init__(self, system, strat, h, steps, eta, sigma, b, d, p_bound, dmodel, faults, x0s):
        self.system, self.strat = system, strat
        self.h, self.steps, self.d, self.p_bound = h, steps, d, p_bound
        self.dmodel, self.faults = dmodel, faults
        N, n = system.N, system.n
        self.N, self.n = N, n
        G, Gamma = c2d_zoh(system.A, system.B, h)
        self.G, self.Gamma = G, Gamma
        self.Mm = G if strat.propagate_models else np.eye(n)
        self.MmT = self.Mm.T.copy()
        self.ImM_T = (np.eye(n) - self.Mm).T.copy()  # y − yM^T = y (I − M)^T
        self.Kc1F = system.c1 * system.F
        snd, rcv = system.graph.directed_edges
        self.snd, self.rcv = snd, rcv
        w = system.graph.edge_weights
        self.E2 = E2 = len(snd)
        self.R = sp.csr_array((w, (rcv, np.arange(E2))), shape=(N, E2))
        self.deg = np.asarray(self.R.sum(axis=1)).ravel()
        self.Rk = sp.csr_array(sp.kron(self.R, sp.eye_array(n)))  # (N n, 2|E| n), for batches of runs
        # tiny graphs: a dense (N, 2|E|) product is cheaper than the sparse one (never N x N for large N)
        self.R_dense = self.R.toarray() if N <= SMALL_N else None
        self.Rk_dense = self.Rk.toarray().T.copy() if N <= SMALL_N else None
        self.deg3 = self.deg[None, :, None]
        order = np.argsort(snd, kind="stable")  # out-links of each sender, increasing receiver
        self.out_links = order
        self.out_ptr = np.r_[0, np.cumsum(np.bincount(snd, minlength=N))]
        self.out_deg = np.diff(self.out_ptr)
        self.out_links_of = [order[self.out_ptr[i] : self.out_ptr[i + 1]] for i in range(N)]
        # Theorem 3's constants (per distinct x0 for the printed rule, whose z̄_i depends on V(0))
        self.k3 = None
        self.k3_zbar = None
        if strat.needs_theorem3:
            if getattr(strat, "include_constants", False):
                if N * n > 3000:
                    raise PetlabValueError(
                        "the printed theorem3 rule needs z̄_i, hence β from the dense nN x nN matrix L̄; "
                        f"N n = {N * n} is above 3000 (use theorem3-state for large graphs)"
                    )
                ks = [theorem3_constants(system, x, h, d, b, eta, strict=True) for x in x0s]
                self.k3 = ks[0]
                if len(ks) > 1:
                    self.k3 = dataclasses.replace(ks[0], zbar=np.stack([k.zbar for k in ks]))
            else:  # the state-dependent rule needs G^p, (G - I)G^{p-1} and λ̄ only
                self.k3 = _sparse_theorem3_constants(system, x0s[0], h, d, b, eta, G, Gamma)
        self.ctx = TriggerContext(
            PBBP=system.PBBP, c=system.c, c1=system.c1, N=N, N_i=system.graph.neighbor_counts.astype(float),
            b=b, sigma=sigma, eta=eta, G=G, lambda_bar=_lambda_bar(system), theorem3=self.k3,
        )
        self.blackouts = [
            (agent - 1, int(np.ceil(t0 / h - 1e-9)), int(np.ceil(t1 / h - 1e-9))) for agent, t0, t1 in faults.blackouts
        ]
        kind = type(dmodel)
        self.delay_kind = "generic"
        if kind is NoDelay:
            self.delay_kind = "none"
        elif kind is FixedDelay:
            self.delay_kind = "fixed"
            self.fixed_p = int(seconds_to_steps(dmodel.seconds, h))
        elif kind is RandomDelay and _concatenated_draws_agree(len(dmodel.values)):
            self.delay_kind = "random"
            self.random_p = seconds_to_steps(dmodel.values, h)
        self.loss_q = faults.loss_probability
        self._Mpow = {0: np.eye(n)}
        self._setup_fast_rules()

    # -- linear pieces -------------------------------------------------------------------------
    def agg(self, yn: np.ndarray) -> np.ndarray:
        """``Σ_j a_ij y_ji`` for every receiver: (B, 2|E|, n) -> (B, N, n), one sparse product
        (a small dense (N, 2|E|) product on the jump path's tiny graphs)."""
        B_, E2, n = yn.shape
        if B_ == 1:
            if self.R_dense is not None:
                return (self.R_dense @ yn[0])[None]
            return (self.R @ yn[0])[None]
        # many runs: one product with R ⊗ I_n acting on each run's stacked models
        flat = np.ascontiguousarray(yn).reshape(B_, E2 * n)
        if self.Rk_dense is not None:
            return (flat @ self.Rk_dense).reshape(B_, self.N, n)
        return (self.Rk @ flat.T).T.reshape(B_, self.N, n)

    def mpow_T(self, p: int) -> np.ndarray:
        if p not in self._Mpow:
            self._Mpow[p] = np.linalg.matrix_power(self.Mm, p)
        return self._Mpow[p].T

    def blackout_mask(self, mu: int):
        if not self.blackouts:
            return None
        out = np.zeros(self.N, dtype=bool)
        for a, m0, m1 in self.blackouts:
            if m0 <= mu < m1:
                out[a] = True
        return out

    def _setup_fast_rules(self):
        """δ_i and the threshold as sums ``Σ_t coef_t,i ‖v_t K_t‖²`` (None: use the strategy's code).

        ``PBBᵀP = W Wᵀ`` with ``W = PB`` (rank m), so ``vᵀPBBᵀPv = ‖v W‖²``: the quadratic
        forms of eq:kekz, eq:deltadel and eq:CondDelay become a few small products.  The
        coefficients are those of :mod:`petlab.strategies`, written once more here as the fast
        path; the oracle tests check both against ``tests/reference.py``.
        """
        from .strategies import ZOH, Theorem2, Theorem3State

        ctx, strat = self.ctx, self.strat
        W = self.system.P @ self.system.B
        c, c1, b, N, Ni = ctx.c, ctx.c1, ctx.b, ctx.N, ctx.N_i
        self.W = W
        self.thr_coef = ctx.sigma * c1
        rules = None
        base = strat.base if isinstance(strat, ZOH) else strat
        if type(base) is Theorem2:
            rules = [
                ("e", c * Ni * (b * (N - 1) + (3 * N - 1) / b), W),
                ("zc", c1 * (1 + 2 * b * Ni), W),
                ("ec", c * Ni * ((N + 1) / b + 3 * b * (N - 1)), W),
            ]
        elif type(strat) is ZOH and type(base) is Theorem3State:
            rules = [("zc", c1 * (1 + b) ** 2, W), ("e", c1 * (1 + 1 / b) * ctx.lambda_bar, np.eye(self.n))]
        elif type(strat) is Theorem3State:
            k, lb = ctx.theorem3, ctx.theorem3.lambda_bar
            a1, a2 = c1 * (1 + 1 / b) * lb, c1 * (1 + b) * (1 + 1 / b) * lb
            Ke = np.hstack([np.sqrt(a1) * k.Gp.T, np.sqrt(a2) * k.GmIGp1.T])  # ‖eK‖² = a1‖G^p e‖² + a2‖(G−I)G^{p−1}e‖²
            rules = [("zc", c1 * (1 + b) ** 2, W), ("e", 1.0, Ke)]
        self.fast_rules = rules

    @staticmethod
    def _sq(v, K):
        """``‖v K‖²`` over the last axis."""
        w = _mm(v, K)
        if K.shape[1] == 1:
            return w[..., 0] ** 2
        return _mm(w * w, np.ones((K.shape[1], 1)))[..., 0]

    def rule_vectors(self, x, ys, yn, xp, ysp, ynp) -> dict:
        """z_i (eq:zidelay), e_i = y_ii − x_i and the discretisation errors z̆_i, ĕ_i (eq:DExiyj)
        that enter eq:CondDelay / eq:kekz / eq:deltadel; leading axis: runs or instants."""
        xc = xp - x
        return {
            "z": self.deg3 * x - self.agg(yn),
            "e": ys - x,
            "zc": self.deg3 * xc - self.agg(_mm(ynp, self.ImM_T)),
            "ec": _mm(ysp, self.ImM_T) - xc,
        }

    def trigger(self, x, ys, yn, xp, ysp, ynp):
        """δ_i, threshold and z_i (eq:zidelay) at an instant, from the models after arrivals and the
        previous instant's post-update values (eq:DExiyj); leading axis: runs or instants."""
        z = self.deg3 * x - self.agg(yn)
        if self.fast_rules is not None or self.strat.always:
            thr = self.thr_coef * self._sq(z, self.W) + self.ctx.eta  # eq:CondDelay
        else:
            thr = self.strat.threshold(self.ctx, z)
        if self.strat.always:
            dl = np.zeros(thr.shape)
            fire = np.ones(thr.shape, dtype=bool)
        else:
            e = ys - x
            xc = xp - x
            zc = self.deg3 * xc - self.agg(_mm(ynp, self.ImM_T))
            ec = _mm(ysp, self.ImM_T) - xc
            if self.fast_rules is None:
                dl = self.strat.delta(self.ctx, e, zc, ec)
            else:
                vs = {"e": e, "zc": zc, "ec": ec}
                dl = 0.0
                for name, coef, K in self.fast_rules:
                    dl = dl + coef * self._sq(vs[name], K)
            fire = dl > thr
        return dl, thr, z, fire

    # -- one sampling instant (steps 2-5 of simulate's order) -----------------------------------
    def arrivals(self, mu, st) -> bool:
        """Apply the messages due at μ (newest send time wins on each link); True if any applied."""
        groups = st.pending.pop(mu, None)
        if not groups:
            return False
        yn = st.yn.reshape(-1, self.n)
        applied = False
        for links, send_step, vals in groups:
            newer = send_step > st.last_send[links]
            if np.any(newer):
                sel = links[newer]
                yn[sel] = vals[newer] @ self.mpow_T(mu - send_step)
                st.last_send[sel] = send_step
                applied = True
        return applied

    def draw_delays(self, mu, runs, agents, st) -> np.ndarray:
        """Delays (steps) of every out-link of every firing (run, agent), in that order."""
        counts = self.out_deg[agents]
        total = int(counts.sum())
        if self.delay_kind == "none":
            p = np.zeros(total, dtype=int)
        elif self.delay_kind == "fixed":
            p = np.full(total, self.fixed_p, dtype=int)
        elif self.delay_kind == "random" and len(st.delay_rngs) == 1:  # one run: one call, no grouping
            same = self.dmodel.mode == "same"
            idx = st.delay_rngs[0].integers(0, len(self.dmodel.values), size=len(agents) if same else total)
            p = self.random_p[idx].astype(int)
            if same:
                p = np.repeat(p, counts)
        elif self.delay_kind == "random":
            same = self.dmodel.mode == "same"
            p = np.empty(total, dtype=int)
            pos = 0
            K = len(self.dmodel.values)
            for r in np.unique(runs):
                sel = runs == r
                cnt = counts[sel]
                k = int(sel.sum()) if same else int(cnt.sum())
                idx = st.delay_rngs[r].integers(0, K, size=k)
                vals = self.random_p[idx]
                if same:
                    vals = np.repeat(vals, cnt)
                p[pos : pos + len(vals)] = vals
                pos += len(vals)
        else:
            parts = []
            for r, i in zip(runs, agents):
                links = self.out_links[self.out_ptr[i] : self.out_ptr[i + 1]]
                parts.append(self.dmodel.draw_steps(int(i), self.rcv[links], mu, st.delay_rngs[r], self.h))
            p = np.concatenate(parts).astype(int)
        if not self.faults.allow_delay_above_bound and p.size and p.max() > self.p_bound:
            k = int(np.argmax(p > self.p_bound))
            owner = np.repeat(np.arange(len(agents)), counts)[k]
            raise PetlabValueError(
                f"the delay model gave {p[k] * self.h:g} s at step {mu} for agent {int(agents[owner]) + 1} "
                f"(run {int(runs[owner])}), above delay_bound = {self.d:g} s; set allow_delay_above_bound "
                "to test a violated assumption"
            )
        return p

    def broadcast(self, mu, st, fire) -> bool:
        """Step 4: resets ``y_ii ← x_i`` and sends; True if a zero-delay message changed a model."""
        if fire.shape[0] == 1:
            return self._broadcast_one(mu, st, np.flatnonzero(fire[0]))
        runs, agents = np.nonzero(fire)
        if len(runs) == 0:
            return False
        st.ys[runs, agents] = st.x[runs, agents]
        counts = self.out_deg[agents]
        starts = np.repeat(self.out_ptr[agents], counts)
        offs = np.arange(int(counts.sum())) - np.repeat(np.cumsum(counts) - counts, counts)
        links = self.out_links[starts + offs]
        mrun = np.repeat(runs, counts)
        msnd = np.repeat(agents, counts)
        p = self.draw_delays(mu, runs, agents, st)
        if self.loss_q > 0:
            lost = np.concatenate(
                [st.loss_rngs[r].random(int(counts[runs == r].sum())) for r in np.unique(runs)]
            ) < self.loss_q
        else:
            lost = np.zeros(len(p), dtype=bool)
        st.count[runs, agents] += 1
        gap = mu - st.last_event[runs, agents]
        st.min_gap[runs, agents] = np.minimum(st.min_gap[runs, agents], gap)
        st.last_event[runs, agents] = mu
        st.ev_log.append((runs, np.full(len(runs), mu), agents))
        if st.msg_log is not None:
            st.msg_log.append((mrun, msnd, self.rcv[links], np.full(len(p), mu), p, np.where(lost, -1, mu + p)))
        flat = mrun * self.E2 + links
        vals = st.x[mrun, msnd]
        now = (p == 0) & ~lost
        changed = False
        if np.any(now):
            st.yn.reshape(-1, self.n)[flat[now]] = vals[now]
            st.last_send[flat[now]] = mu
            changed = True
        later = (p > 0) & ~lost
        if np.any(later):
            for pk in np.unique(p[later]):
                sel = later & (p == pk)
                st.pending.setdefault(mu + int(pk), []).append((flat[sel], mu, vals[sel]))
        return changed

    def _broadcast_one(self, mu, st, agents) -> bool:
        """:meth:`broadcast` for a single run (the jump path): the same updates and the same
        draws from the run's delay and loss streams, with less array bookkeeping."""
        if len(agents) == 0:
            return False
        x = st.x[0]
        st.ys[0, agents] = x[agents]
        counts = self.out_deg[agents]
        if len(agents) == 1:
            links = self.out_links_of[agents[0]]
        else:
            links = np.concatenate([self.out_links_of[i] for i in agents])
        runs = np.zeros(len(agents), dtype=int)
        p = self.draw_delays(mu, runs, agents, st)
        if self.loss_q > 0:
            lost = st.loss_rngs[0].random(len(links)) < self.loss_q
        else:
            lost = None
        st.count[0, agents] += 1
        gap = mu - st.last_event[0, agents]
        st.min_gap[0, agents] = np.minimum(st.min_gap[0, agents], gap)
        st.last_event[0, agents] = mu
        st.ev_log.append((runs, np.full(len(agents), mu), agents))
        msnd = np.repeat(agents, counts)
        if st.msg_log is not None:
            lost_ = np.zeros(len(p), dtype=bool) if lost is None else lost
            st.msg_log.append((np.zeros(len(p), dtype=int), msnd, self.rcv[links], np.full(len(p), mu), p,
                               np.where(lost_, -1, mu + p)))
        vals = x[msnd]
        now = p == 0
        later = ~now
        if lost is not None:
            now &= ~lost
            later &= ~lost
        changed = False
        if now.any():
            st.yn.reshape(-1, self.n)[links[now]] = vals[now]
            st.last_send[links[now]] = mu
            changed = True
        if later.any():
            pl = p[later]
            for pk in sorted(set(pl.tolist())):
                sel = later & (p == pk)
                st.pending.setdefault(mu + int(pk), []).append((links[sel], mu, vals[sel]))
        return changed

    def instant(self, mu, st, pre=None, inputs=True):
        """Steps 2-5 at μ ≥ 1 for all runs of ``st``; returns the inputs u (M, N, m).

        ``pre`` = (δ, threshold, z, fire) already evaluated for this instant, after the
        arrivals at μ (jump path; z may be None with ``inputs=False``, which returns None
        instead of u)."""
        if pre is None:
            arrived = self.arrivals(mu, st)
            dl, thr, z, fire = self.trigger(st.x, st.ys, st.yn, st.xp, st.ysp, st.ynp)
        else:
            dl, thr, z, fire = pre
        bo = self.blackout_mask(mu)
        if bo is not None:
            fire = fire & ~bo[None, :]
        if st.full:
            st.DELTA[:, mu], st.THR[:, mu], st.TRIG[:, mu] = dl, thr, fire
        changed = self.broadcast(mu, st, fire)
        if not inputs:
            return None
        z_in = self.deg3 * st.x - self.agg(st.yn) if changed else z
        return _mm(z_in, self.Kc1F.T)

    def initial(self, st):
        """μ = 0: the initial exchange (every agent broadcasts x_i(0) with zero delay); no trigger."""
        M, N = st.x.shape[:2]
        z = self.deg3 * st.x - self.agg(st.yn)
        if st.full:
            st.THR[:, 0] = self.strat.threshold(self.ctx, z)
            st.TRIG[:, 0] = True
        st.count[:] = 1
        st.last_event[:] = 0
        st.last_send[:] = 0
        runs, agents = np.nonzero(np.ones((M, N), dtype=bool))
        st.ev_log.append((runs, np.zeros(len(runs), dtype=int), agents))
        if st.msg_log is not None:
            counts = self.out_deg[agents]
            mrun = np.repeat(runs, counts)
            links = np.tile(self.out_links, M)
            zero = np.zeros(len(links), dtype=int)
            st.msg_log.append((mrun, self.snd[links], self.rcv[links], zero, zero, zero))
        return _mm(z, self.Kc1F.T)


class _State:
    """Mutable state of M runs (plus what is recorded)."""

    def __init__(self, eng: _Engine, x0s: np.ndarray, seeds, full: bool):
        M = len(seeds)
        N, n, E2, steps = eng.N, eng.n, eng.E2, eng.steps
        self.x = x0s.copy()
        self.ys = x0s.copy()
        self.yn = x0s[:, eng.snd].copy()
        self.xp = self.ysp = self.ynp = None
        self.pending: dict[int, list] = {}
        self.last_send = np.full(M * E2, -1)
        self.count = np.zeros((M, N), dtype=int)
        self.last_event = np.zeros((M, N), dtype=int)
        self.min_gap = np.full((M, N), np.iinfo(np.int64).max)
        self.ev_log: list = []
        self.full = full
        self.msg_log = [] if full else None
        if full:
            self.DELTA = np.zeros((M, steps + 1, N))
            self.THR = np.empty((M, steps + 1, N))
            self.TRIG = np.zeros((M, steps + 1, N), dtype=bool)
        rngs = [[np.random.default_rng(s) for s in np.random.SeedSequence(int(seed)).spawn(2)] for seed in seeds]
        self.delay_rngs = [r[0] for r in rngs]
        self.loss_rngs = [r[1] for r in rngs]


def _nonfinite(mu, h, strat, run=None):
    where = "" if run is None else f" in run {run}"
    return NonFiniteStateError(
        f"the state became non-finite at step {mu} (t = {mu * h:.6g} s){where} with strategy {strat.name!r}; "
        "the agents diverged (unstable A with too little communication?)"
    )


def _run_step(eng: _Engine, st: _State, rec_steps, progress):
    """The per-instant path for all runs at once; returns (recorded x, disagreement per step)."""
    steps, h = eng.steps, eng.h
    M = st.x.shape[0]
    G_T, Gam_T, MmT = eng.G.T.copy(), eng.Gamma.T.copy(), eng.MmT
    identity_models = not eng.strat.propagate_models
    rec_pos = {int(s): k for k, s in enumerate(rec_steps)}
    XR = np.empty((M, len(rec_steps), eng.N, eng.n))
    dmax = np.zeros(M)
    bar = _bar(progress, steps, f"engine {eng.strat.name} x{M}")
    for mu in range(steps + 1):
        if mu in rec_pos:
            XR[:, rec_pos[mu]] = st.x
        dnow = _disagreement_batch(st.x)
        dmax = np.maximum(dmax, dnow)
        u = eng.initial(st) if mu == 0 else eng.instant(mu, st)
        if mu == steps:
            break
        st.xp, st.ysp, st.ynp = st.x, st.ys, st.yn
        st.x = _mm(st.x, G_T) + _mm(u, Gam_T)
        st.ys = st.ys.copy() if identity_models else _mm(st.ys, MmT)
        st.yn = st.yn.copy() if identity_models else _mm(st.yn, MmT)
        if not np.isfinite(st.x.sum()) and not np.all(np.isfinite(st.x)):  # one reduction per step
            bad = int(np.flatnonzero(~np.all(np.isfinite(st.x.reshape(M, -1)), axis=1))[0])
            raise _nonfinite(mu + 1, h, eng.strat, bad if M > 1 else None)
        if bar is not None and mu % 256 == 0:
            bar.update(min(256, steps - bar.n))
    if bar is not None:
        bar.close()
    return XR, dnow, dmax


class _Jump:
    """Dense LTI pieces of the event-jump path (one run at a time, small N)."""

    def __init__(self, eng: _Engine, jcap: int):
        N, n, E2 = eng.N, eng.n, eng.E2
        self.D = D = (2 * N + E2) * n
        self.sx, self.sys_, self.syn = slice(0, N * n), slice(N * n, 2 * N * n), slice(2 * N * n, D)
        GK = eng.Gamma @ eng.Kc1F
        Rd = eng.R.toarray()  # (N, 2|E|): small by construction (JUMP_MAX_DIM)
        T = np.zeros((D, D))
        T[self.sx, self.sx] = np.kron(np.eye(N), eng.G) + np.kron(np.diag(eng.deg), GK)
        T[self.sx, self.syn] = -np.kron(Rd, GK)
        T[self.sys_, self.sys_] = np.kron(np.eye(N), eng.Mm)
        T[self.syn, self.syn] = np.kron(np.eye(E2), eng.Mm)
        self.T = T
        # rows j*D:(j+1)*D hold T^j, so S[j] = T^j s for j <= L is one product powers[:(L+1)D] @ s.
        # Built in chunks: T^{m+i} = T^i T^m for i = 1..m is one (m D, D) @ (D, D) product; m is
        # capped at _POWER_CHUNK so that the products stay small (a multi-threaded BLAS call on a
        # busy 2-core machine costs milliseconds).
        pw = np.empty((jcap + 1, D, D))
        pw[0] = np.eye(D)
        pw[1] = T
        m = 1
        while m < jcap:
            k = min(m, _POWER_CHUNK, jcap - m)
            np.matmul(pw[m + 1 - k : m + 1].reshape(k * D, D), pw[k], out=pw[m + 1 : m + k + 1].reshape(k * D, D))
            m += k
        self.powers = pw.reshape((jcap + 1) * D, D)
        self.jcap = jcap
        self.N, self.n, self.E2 = N, n, E2
        self._setup_trigger_maps(eng)

    def _setup_trigger_maps(self, eng: _Engine):
        """δ_i and the threshold of a block of instants as ``(V ∘ V) C`` with ``V = S_now Qn + S_prev Qp``.

        Every vector inside the quadratic forms of the fast rules (z_i, e_i, z̆_i, ĕ_i of
        eq:CondDelay, eq:kekz, eq:deltadel, eq:DExiyj, times the rule's ``K``) is linear in the
        stacked state ``s`` at the instant and at the previous one, so the maps ``Qn``, ``Qp``
        are read off by evaluating :meth:`_Engine.rule_vectors` on the unit vectors (exact:
        the pieces are differences and products with the rules' small matrices).  ``C`` holds
        the rules' per-agent coefficients (columns 0..N−1: δ_i; N..2N−1: σc₁‖z_iW‖², to which
        η is added).  None (the strategy's own code through :meth:`_Engine.trigger`) for rules
        without a fast form.
        """
        self.Qn = self.Qp = self.C = None
        if eng.fast_rules is None or eng.strat.always:
            return
        N, D = self.N, self.D
        I, Z = np.eye(D), np.zeros((D, D))
        maps, cols = [], []
        for now, prev in ((I, Z), (Z, I)):
            vs = eng.rule_vectors(*self.unpack(now), *self.unpack(prev))
            blocks = [_mm(vs["z"], eng.W).reshape(D, -1)]
            blocks += [_mm(vs[name], K).reshape(D, -1) for name, _coef, K in eng.fast_rules]
            maps.append(np.hstack(blocks))
        self.Qn, self.Qp = (np.ascontiguousarray(q) for q in maps)
        m = eng.W.shape[1]
        C = [np.zeros((N * m, 2 * N))]
        for i in range(N):
            C[0][i * m : (i + 1) * m, N + i] = eng.thr_coef
        for _name, coef, K in eng.fast_rules:
            q = K.shape[1]
            cf = np.broadcast_to(np.asarray(coef, dtype=float), (N,))
            Ck = np.zeros((N * q, 2 * N))
            for i in range(N):
                Ck[i * q : (i + 1) * q, i] = cf[i]
            C.append(Ck)
        self.C = np.vstack(C)
        self.eta = eng.ctx.eta
        # folded into the powers: rows (j-1)W:jW of ``block`` (W = q + N n, q the columns of Qn)
        # give, for the instant k + j, V = (T^j s)ᵀQn + (T^{j-1} s)ᵀQp followed by x = (T^j s)[:N n]
        pw = self.powers.reshape(self.jcap + 1, D, D)
        now = np.matmul(self.Qn.T, pw[1:])
        now += np.matmul(self.Qp.T, pw[:-1])
        self.nq = now.shape[1]
        self.block_w = self.nq + self.N * self.n
        self.block = np.ascontiguousarray(np.concatenate([now, pw[1:, self.sx, :]], axis=1)).reshape(-1, D)

    def trigger_block(self, S_now, S_prev, V=None):
        """(δ, threshold, fire) (B, N) of B consecutive instants from the stacked states (B, D)
        (or from their ``V = S_now Qn + S_prev Qp`` (B, q) when given)."""
        if V is None:
            V = S_now @ self.Qn + S_prev @ self.Qp
        out = (V * V) @ self.C
        N = self.N
        dl, thr = out[:, :N], out[:, N:] + self.eta
        return dl, thr, dl > thr

    def unpack(self, S):
        """(B, D) -> x, ys (B, N, n), yn (B, 2|E|, n)."""
        B_ = S.shape[0]
        return (S[:, self.sx].reshape(B_, self.N, self.n), S[:, self.sys_].reshape(B_, self.N, self.n),
                S[:, self.syn].reshape(B_, self.E2, self.n))

    def pack(self, st):
        return np.concatenate([st.x.ravel(), st.ys.ravel(), st.yn.ravel()])


def _run_jump(eng: _Engine, jmp: _Jump, st: _State, progress):
    """Event-jump path for one run (``st`` has M = 1); returns (x at every step, disagreement per step)."""
    steps, h = eng.steps, eng.h
    N, n, D = eng.N, eng.n, jmp.D
    X = np.empty((steps + 1, N, n))
    Xf = X.reshape(steps + 1, N * n)
    X[0] = st.x[0]
    u = eng.initial(st)
    s = jmp.pack(st)  # s_0^+ (u is implied by s: T applies the input law eq:newinputs)
    del u
    k = 0
    jcur = JUMP_BLOCK_MIN  # block length adapts: doubles after a quiet block, shrinks after an event
    bar = _bar(progress, steps, f"engine {eng.strat.name} (jump)")
    bo_any = bool(eng.blackouts)
    fast = jmp.C is not None
    powers, nx = jmp.powers, N * n
    pending = st.pending
    if fast:
        block, W, nq = jmp.block, jmp.block_w, jmp.nq
    while k < steps:
        nxt = min(pending) if pending else steps + 1
        L = min(jcur, steps - k, nxt - k)
        if fast:  # rows j = 1..L: (V_j, x_j) of the instants k + 1 .. k + L, one product
            B = (block[: L * W] @ s).reshape(L, W)
            ok = np.isfinite(B.sum())
        else:
            S = (powers[: (L + 1) * D] @ s).reshape(L + 1, D)  # S[j] = T^j s_k^+
            ok = np.isfinite(S.sum())
        if not ok:
            S = (powers[: (L + 1) * D] @ s).reshape(L + 1, D)
            if not np.all(np.isfinite(S)):
                bad = int(np.flatnonzero(~np.all(np.isfinite(S), axis=1))[0])
                raise _nonfinite(k + bad, h, eng.strat)
        free = L if k + L != nxt else L - 1  # the arrival instant is processed by the step code
        jstar = None
        if free > 0:
            if fast:
                dl, thr, fire = jmp.trigger_block(None, None, B[:free, :nq])
            else:
                xs, yss, yns = jmp.unpack(S)
                dl, thr, _z, fire = eng.trigger(xs[1 : free + 1], yss[1 : free + 1], yns[1 : free + 1],
                                                xs[:free], yss[:free], yns[:free])
            if bo_any:
                for j in range(free):
                    bo = eng.blackout_mask(k + 1 + j)
                    fire[j] &= ~bo
            anyf = np.flatnonzero(fire.any(axis=1))
            if len(anyf):
                jstar = int(anyf[0]) + 1
            quiet = (jstar - 1) if jstar is not None else free
            if st.full and quiet:
                st.DELTA[0, k + 1 : k + 1 + quiet] = dl[:quiet]
                st.THR[0, k + 1 : k + 1 + quiet] = thr[:quiet]
        if jstar is None and k + L != nxt:  # no event in the block: jump to its end
            if fast:
                Xf[k + 1 : k + L + 1] = B[:, nq:]
                s = powers[L * D : (L + 1) * D] @ s
            else:
                Xf[k + 1 : k + L + 1] = S[1:, :nx]
                s = S[L]
            if bar is not None:
                bar.update(L)
            k += L
            jcur = min(2 * jcur, jmp.jcap)
            continue
        mu = k + (jstar if jstar is not None else L)
        j = mu - k
        if fast:
            Xf[k + 1 : mu + 1] = B[:j, nq:]
            S2 = (powers[(j - 1) * D : (j + 1) * D] @ s).reshape(2, D)  # T^{j-1} s, T^j s
        else:
            Xf[k + 1 : mu + 1] = S[1 : j + 1, :nx]
            S2 = S[j - 1 : j + 1]
        xs, yss, yns = jmp.unpack(S2)
        st.x, st.ys, st.yn = xs[1:].copy(), yss[1:].copy(), yns[1:].copy()
        st.xp, st.ysp, st.ynp = xs[:1], yss[:1], yns[:1]
        pre = None
        if jstar is not None:
            pre = (dl[j - 1 : j], thr[j - 1 : j], None, fire[j - 1 : j])
        elif fast:  # an arrival instant: step 2 here, then the trigger from the maps of trigger_block
            eng.arrivals(mu, st)
            dlm, thrm, firem = jmp.trigger_block(jmp.pack(st)[None], S2[:1])
            pre = (dlm, thrm, None, firem)
        eng.instant(mu, st, pre, inputs=False)  # u is implied by the state s (T applies eq:newinputs)
        s = jmp.pack(st)
        if bar is not None:
            bar.update(j)
        k = mu
        jcur = max(JUMP_BLOCK_MIN, jcur // _JUMP_SHRINK)
    if bar is not None:
        bar.close()
    dis = _disagreement_batch(X)
    return X, dis[-1], dis.max()


def _bar(progress, total, desc):
    if not progress:
        return None
    from tqdm.auto import tqdm

    return tqdm(total=total, desc=desc, unit="step", mininterval=0.5)


def simulate_batch(
    system: MultiAgentSystem,
    x0,
    *,
    sampling_period: float,
    horizon: float,
    strategy: str = "theorem3-state",
    eta: float,
    sigma: float = DEFAULT_SIGMA,
    b: float = DEFAULT_B,
    delay_bound: float | None = None,
    delays=None,
    seeds=0,
    faults: Faults | None = None,
    record: str = "summary",
    decimate: int | None = None,
    method: str = "auto",
    progress: bool = False,
) -> EnsembleResult:
    """Simulate M independent runs of eq:agents / eq:newinputs / eq:models with events, at once.

    Same parameters and semantics as :func:`petlab.simulate.simulate` (eq:DecCond,
    eq:CondDelay, eq:kekz, eq:deltadel, eq:yij_prop, eq:DExiyj), plus:

    Parameters
    ----------
    x0 : (N, n) or (M, N, n) array_like
        One initial state for every run, or one per run.
    seeds : int or sequence of int
        One seed per run (each run's delay and loss streams come from
        ``SeedSequence(seed).spawn(2)``, as in ``simulate``); M is ``len(seeds)`` (or
        ``x0.shape[0]``; a single seed is then used by every run).
    record : {"summary", "full"}
        ``"full"`` also keeps δ_i, thresholds, triggers and the message log of every run
        (O(M · steps · N)), and every state.
    decimate : int, optional
        Keep the states every ``decimate`` instants (and the last); default: none kept with
        ``"summary"`` (the jump path records all states anyway and returns the decimated ones).
    method : {"auto", "jump", "step"}
        See the module docstring; ``"auto"`` uses ``"jump"`` for at most 8 runs of an
        event-triggered strategy with (2N + 2|E|) n ≤ :data:`JUMP_MAX_DIM`.
    progress : bool
        tqdm progress bar (off by default).

    Returns
    -------
    EnsembleResult

    Notes
    -----
    The continuous protocol (``strategy="continuous"``) is not an event-triggered run and is
    not handled here (see :func:`petlab.consensus.simulate_continuous`).
    """
    t_start = time.perf_counter()
    if not isinstance(system, MultiAgentSystem):
        raise PetlabValueError(f"system must be a petlab.MultiAgentSystem; got {type(system).__name__}")
    strat = get_strategy(strategy)
    if strat.continuous:
        raise PetlabValueError("the engine simulates sampled, event-triggered runs; use simulate() for 'continuous'")
    N, n = system.N, system.n
    x0 = np.asarray(x0, dtype=float) if not isinstance(x0, np.ndarray) else x0
    if np.ndim(x0) == 3:
        x0s = as_matrix("x0", x0, shape=(None, N, n))
    else:
        x0s = as_matrix("x0", x0, shape=(N, n))[None]
    seeds_arr = np.atleast_1d(np.asarray(seeds))
    if seeds_arr.ndim != 1 or len(seeds_arr) == 0:
        raise PetlabValueError("seeds must be an int or a non-empty sequence of ints")
    seeds_list = [as_int(f"seeds[{k}]", s, low=0) for k, s in enumerate(seeds_arr.tolist())]
    M = max(len(seeds_list), x0s.shape[0])
    if len(seeds_list) == 1:
        seeds_list = seeds_list * M
    if x0s.shape[0] == 1:
        x0s = np.repeat(x0s, M, axis=0)
    if len(seeds_list) != M or x0s.shape[0] != M:
        raise PetlabValueError(f"seeds gives {len(seeds_list)} runs but x0 gives {x0s.shape[0]}; they must match")
    record = as_choice("record", record, _RECORD)
    method = as_choice("method", method, _METHODS)
    if decimate is not None:
        decimate = as_int("decimate", decimate, low=1)
    run = resolve_run_parameters(N, sampling_period, horizon, eta, sigma, b, delays, delay_bound, faults)
    h, horizon, eta, sigma, b = run.h, run.horizon, run.eta, run.sigma, run.b
    dmodel, d, faults, p_bound, steps = run.delays, run.delay_bound, run.faults, run.p_bound, run.steps
    # distinct initial states only matter to the printed theorem3 rule (z̄_i depends on V(0))
    distinct = x0s if (strat.needs_theorem3 and getattr(strat, "include_constants", False)) else x0s[:1]
    eng = _Engine(system, strat, h, steps, eta, sigma, b, d, p_bound, dmodel, faults, distinct)
    D = (2 * N + eng.E2) * n
    if method == "auto":
        method = "jump" if (M <= 8 and not strat.always and D <= JUMP_MAX_DIM) else "step"
    full = record == "full"
    if full:
        rec_steps = np.arange(steps + 1)
    elif decimate is not None:
        rec_steps = np.arange(0, steps + 1, decimate)  # every decimate-th instant and the last
        if rec_steps[-1] != steps:
            rec_steps = np.r_[rec_steps, steps]
    else:
        rec_steps = np.zeros(0, dtype=int)
    params = {
        "strategy": strat.name, "sampling_period": h, "horizon": horizon, "steps": steps, "eta": eta,
        "sigma": sigma, "b": b, "c": system.c, "c1": system.c1, "delay_bound": d, "delay_bound_steps": p_bound,
        "delays": dmodel.describe(), "faults": dataclasses.asdict(faults), "runs": M, "method": method,
    }

    with np.errstate(over="ignore", invalid="ignore"):  # divergence is reported as NonFiniteStateError
        XR, dfinal, dmax, states = _run(eng, method, x0s, seeds_list, full, rec_steps, D, progress)
    return _collect(eng, method, states, XR, dfinal, dmax, seeds_list, full, rec_steps, params, t_start)


def _run(eng, method, x0s, seeds_list, full, rec_steps, D, progress):
    M = len(seeds_list)
    if method == "step":
        st = _State(eng, x0s, seeds_list, full)
        XR, dfinal, dmax = _run_step(eng, st, rec_steps, progress)
        states = [st]
    else:
        jcap = int(max(8, min(JUMP_BLOCK_MAX, 4e7 / (8.0 * D * D))))  # powers of T: at most ~40 MB
        jmp = _Jump(eng, jcap)
        states, XRs, dfs, dms = [], [], [], []
        single = eng.k3
        for r in range(M):
            if single is not None and np.ndim(single.zbar) == 2:
                eng.k3 = dataclasses.replace(single, zbar=single.zbar[r])
                eng.ctx = dataclasses.replace(eng.ctx, theorem3=eng.k3)
            st = _State(eng, x0s[r : r + 1], seeds_list[r : r + 1], full)
            X, df, dm = _run_jump(eng, jmp, st, progress)
            states.append(st)
            XRs.append(X[rec_steps])
            dfs.append(df)
            dms.append(dm)
        XR = np.stack(XRs)
        dfinal, dmax = np.array(dfs), np.array(dms)
    return XR, dfinal, dmax, states


def _collect(eng, method, states, XR, dfinal, dmax, seeds_list, full, rec_steps, params, t_start):
    h, steps = eng.h, eng.steps

    # collect per-run results
    broadcasts = np.concatenate([s.count for s in states])
    min_gap = np.concatenate([s.min_gap for s in states])
    mie = np.where(broadcasts > 1, min_gap * h, np.inf)
    events = []
    messages = [] if full else None
    for s in states:
        runs = np.concatenate([e[0] for e in s.ev_log])
        stp = np.concatenate([e[1] for e in s.ev_log])
        agt = np.concatenate([e[2] for e in s.ev_log])
        order = np.argsort(runs, kind="stable")
        bounds = np.r_[0, np.cumsum(np.bincount(runs, minlength=s.x.shape[0]))]
        ev = np.column_stack([stp[order], agt[order] + 1]).astype(int)
        events.extend(ev[bounds[r] : bounds[r + 1]] for r in range(s.x.shape[0]))
        if full:
            cols = [np.concatenate([m[c] for m in s.msg_log]) for c in range(6)]
            order = np.argsort(cols[0], kind="stable")
            cols = [c[order] for c in cols]
            mb = np.r_[0, np.cumsum(np.bincount(cols[0], minlength=s.x.shape[0]))]
            for r in range(s.x.shape[0]):
                sl = slice(mb[r], mb[r + 1])
                messages.append({
                    "sender": cols[1][sl] + 1, "receiver": cols[2][sl] + 1, "event_step": cols[3][sl],
                    "delay_steps": cols[4][sl], "arrival_step": cols[5][sl],
                })
    cat = (lambda name: np.concatenate([getattr(s, name) for s in states])) if full else (lambda name: None)
    return EnsembleResult(
        h=h, steps=steps, seeds=np.asarray(seeds_list), broadcasts=broadcasts, min_inter_event_time=mie,
        final_disagreement=np.asarray(dfinal, dtype=float), max_disagreement=np.asarray(dmax, dtype=float), events=events, method=method,
        params=params, wall_s=time.perf_counter() - t_start,
        t_recorded=rec_steps * h if len(rec_steps) else None, x=XR if len(rec_steps) else None,
        delta=cat("DELTA"), threshold=cat("THR"), triggered=cat("TRIG"), messages=messages,
    )
