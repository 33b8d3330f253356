"""The reduced SDPs of ``regions="per-agent"`` and ``regions="local"``: O(N) LMIs that imply all 2^N.

The 2^N LMIs of :class:`~petlab.certificates.problems.FiringSets` (size (2N − 1)n) cost too much beyond
N ≈ 6 on two cores.  Soundness of the reduction: with ``s ∈ {0,1}^N`` the indicator of the firing set
S, ``M_S = (I − Σ_{i∈S} Π_i) M_∅`` (Π_i: the projection on e_i, which a broadcast of i zeroes), so a storage
whose model-error block is block diagonal (``P_{e_ie_j} = 0``, i ≠ j) makes ``M_SᵀPM_S`` and the whole LMI
affine in s, ``L(s) = L_0 + Σ_i s_i L_i`` (the products ``s_i s_j`` only meet ``Π_iPΠ_j = 0``, and
``s_i² = s_i``), when the multipliers do not depend on the firing set (``τ_{S,i} = τ_i``).  If
``L_0 = Σ_i G_i`` with ``G_i ⪯ −mI`` and ``G_i + L_i ⪯ −mI`` then for every s ``L(s) = Σ_i (G_i + s_i L_i)``
is a sum of N matrices each ⪯ −mI, so every firing set's LMI holds; the constant is the worst case over S,
``c ≥ Σ_i τ_i|κ_i|``.  ``regions="local"`` asks for more structure (a banded storage in spanning-tree
coordinates, each ``G_i`` on the blocks ``L_i`` touches, the remainder ``L_0 − Σ G_i`` a sum of windowed
LMIs), so that every LMI has a size independent of N on a path.

Both are re-checked on all 2^N firing sets when N ≤ :data:`VERIFY_ALL_MAX_N`, and beyond on their own
LMIs (``G_i``, ``G_i + L_i`` and the remainder, formed in floating point from the loop's maps).
"""

from __future__ import annotations

import numpy as np

from .problems import Problem, firing_set_lmis
from .sdp import SOLVER_MARGIN
from .verify import SplitLMI

__all__ = ["PerAgent", "Local", "tree_coordinates", "agent_terms", "VERIFY_ALL_MAX_N", "LOCAL_BANDWIDTH",
           "LOCAL_SOLVER_MARGIN"]

#: Certificates of these kinds are re-checked on every firing set up to this N (2^N LMIs), beyond it on their own
#: O(N) LMIs.
VERIFY_ALL_MAX_N = 12
#: ``regions="local"``: largest distance (in blocks of the interleaved tree order) between coupled blocks of P̂.
LOCAL_BANDWIDTH = 2
#: ``regions="local"`` asks the solver for this margin, relative as :data:`petlab.certificates.SOLVER_MARGIN` (the
#: change of coordinates back to ξ scales it by up to ``σ_min(T)²``; the re-check in ξ decides).
LOCAL_SOLVER_MARGIN = 1e-7


def _reset_projections(loop) -> list:
    """``Π_i``: the diagonal 0/1 projection of ξ on agent i's model error e_i (what agent i's broadcast resets)."""
    out = []
    for i in range(loop.N):
        d = np.zeros(loop.dim)
        d[loop.nx + i * loop.n: loop.nx + (i + 1) * loop.n] = 1.0
        out.append(d)
    return out


def _agent_margin_scale(loop) -> float:
    """``(‖Δ‖² + 2‖Δ‖)/h`` with ‖Δ‖ the largest of ``‖M_S − I‖`` over S = ∅, each single agent and all agents."""
    N = loop.N
    sets = [tuple([False] * N), tuple([True] * N)] + [tuple(k == i for k in range(N)) for i in range(N)]
    nD = max(float(np.linalg.norm(loop.step_delta(S), 2)) for S in sets)
    return (nD ** 2 + 2 * nD) / loop.h


def agent_terms(loop, forms, P, tau, kappa):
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


def tree_coordinates(loop) -> tuple:
    """An invertible T with ``Tξ`` = the differences ``x_parent − x_v`` along a BFS spanning tree (from agent 1) and the
    model errors, interleaved per agent in BFS order (the edge to v's parent, then e_v), and each new coordinate's
    block (agent position in that order, 0 … 2N − 2).  On a path the lifted maps are banded in these coordinates."""
    N, n, nx = loop.N, loop.n, loop.nx
    tree, Tx = loop.spanning_tree  # Tx: d = (Dᵀ ⊗ I) x = (DᵀW ⊗ I) x̃ along the BFS edges
    order = [0] + [v for _, v in tree]
    edges = {v: k for k, (_, v) in enumerate(tree)}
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


class _TreeMaps:
    """The loop's maps in :func:`tree_coordinates` (the rounding residue below 1e-13 of each largest entry dropped),
    the block of every coordinate, the model-error blocks, and the banded pattern of P̂ (:class:`Local`)."""

    def __init__(self, loop):
        N, n, dim = loop.N, loop.n, loop.dim
        T, block = tree_coordinates(loop)
        Ti = np.linalg.inv(T)

        def chop(X):
            X = np.asarray(X, dtype=float)
            return np.where(np.abs(X) > 1e-13 * max(np.abs(X).max(), 1e-300), X, 0.0)

        self.T, self.block = T, block
        self.D = D = chop(T @ loop.step_delta(tuple([False] * N)) @ Ti)
        self.M = np.eye(dim) + D
        self.Q = None  # forms() sets them
        self.nb = nb = int(block.max()) + 1
        self.onehot = onehot = np.zeros((dim, nb))
        onehot[np.arange(dim), block] = 1.0
        self.e_blocks = e_blocks = [int(block[np.flatnonzero(T[:, loop.nx + i * n])[0]]) for i in range(N)]
        self.pos = pos = np.arange(nb)
        is_e = np.isin(pos, e_blocks)
        self.Ppat = Ppat = (np.abs(pos[:, None] - pos[None, :]) <= LOCAL_BANDWIDTH) & ~(
            is_e[:, None] & is_e[None, :] & (pos[:, None] != pos[None, :]))
        self.full = (onehot @ Ppat @ onehot.T) > 0
        self._Ti = Ti
        self._chop = chop

    def forms(self, Q):
        """The trigger's forms in the tree coordinates."""
        self.Q = [self._chop(self._Ti.T @ q @ self._Ti) for q in Q]
        return self

    def bpat(self, X):
        """The block pattern of a matrix."""
        return (self.onehot.T @ (np.abs(X) > 0) @ self.onehot) > 0


def _window_lmis(tm, L0pat, m, cons, scatter):
    """``L_0 − Σ G_i`` as a sum of matrices ``H_c ⪯ −mI`` on consecutive windows of blocks as wide as L_0's band
    (appended to ``cons``); returns ``scatter + Σ_c E_c H_c E_cᵀ``."""
    import cvxpy as cp
    import scipy.sparse as sps

    dim, nb, block = len(tm.block), tm.nb, tm.block
    ii, jj = np.nonzero(L0pat)
    w = int(np.max(np.abs(ii - jj))) if len(ii) else 0
    for k in range(max(1, nb - w)):
        Cb = np.arange(k, min(nb, k + w + 1))
        C = np.flatnonzero(np.isin(block, Cb))
        H = cp.Variable((len(C), len(C)), symmetric=True)
        E = sps.csc_matrix((np.ones(len(C)), (C, np.arange(len(C)))), shape=(dim, len(C)))
        cons.append(H << -m * np.eye(len(C)))
        scatter = scatter + E @ H @ E.T
    return scatter


class PerAgent(Problem):
    """The reduced SDP of ``regions="per-agent"``: 2N LMIs instead of one per firing set (module notes).

    Multipliers ``τ_i`` independent of the firing set, a storage whose model-error block is block
    diagonal, and slack matrices with ``G_1 + … + G_N = L_0`` (:func:`agent_terms`), ``G_i ⪯ −m I`` and
    ``G_i + L_i ⪯ −m I``.  V bounds every pair through ``P ⪰ 2 E_xᵀE_x`` (``V ≥ 2‖x̃‖² ≥ ‖x_i − x_j‖²``): one
    LMI instead of N(N − 1)/2.

    Parameters
    ----------
    loop : LiftedLoop
    forms : TriggerForms
    solver : {"CLARABEL", "SCS"}
    """

    regions = "per-agent"
    method = "reduced"
    multiplier_layout = "one row, the same multipliers for every firing set (regions='per-agent' and 'local')"

    def __init__(self, loop, forms, solver: str = "CLARABEL"):
        super().__init__(loop, forms, solver)
        self._slacks = {}

    @property
    def multiplier_rows(self) -> int:
        # One row: the same multipliers for every firing set.
        return 1

    @property
    def slack_count(self) -> int:
        """Slack matrices the certificate holds (``G_N`` is ``L_0 − Σ G_i``)."""
        return self.loop.N - 1

    @property
    def lmis(self) -> int:
        # The 2^N firing sets the reduced LMIs cover.
        return 2 ** self.loop.N

    def compile(self):
        # The SDP: a storage with a block-diagonal model-error block, 2N slack LMIs.
        import cvxpy as cp

        loop, forms = self.loop, self.forms
        N, n, nx, dim = loop.N, loop.n, loop.nx, loop.dim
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
        L0, Ls = agent_terms(loop, forms, P, tau, self.kappa)
        self.G = [cp.Variable((dim, dim), symmetric=True) for _ in range(N - 1)]
        G = self.G + [L0 - sum(self.G)]
        cons = [cp.trace(P) <= t, P - 2 * Ex.T @ Ex >> SOLVER_MARGIN * t * I,
                self.c >= np.abs(forms.kappa) @ tau]
        for Gi, Li in zip(G, Ls):
            cons += [(Gi + Gi.T) / 2 << -m * I, (Gi + Li + (Gi + Li).T) / 2 << -m * I]
        objective = self.c if self.has_constant else t * 1e-6
        return cp.Problem(cp.Minimize(objective), cons)

    def solution(self, kappa: float):
        # ``(P, multipliers)`` (one row) and the slacks kept for :meth:`slacks`, or None.
        if self.P.value is None:
            return None
        self._slacks[float(kappa)] = np.array([np.asarray(G.value) for G in self.G])
        return np.asarray(self.P.value), np.asarray(self.tau.value).reshape(1, -1)

    def slacks(self, kappa: float):
        # The slack matrices of the solve at κ.
        return self._slacks.get(float(kappa))

    def need(self, tau) -> float:
        # ``Σ_i τ_i|κ_i|``: the worst firing set of constant multipliers (nobody fires, for κ_i ≥ 0).
        return float(tau[0] @ np.abs(self.forms.kappa))

    def shape_error(self, cert) -> str | None:
        # As :meth:`Problem.shape_error`, and beyond :data:`VERIFY_ALL_MAX_N` agents the slacks' shape.
        bad = super().shape_error(cert)
        if bad is not None or self.loop.N <= VERIFY_ALL_MAX_N:
            return bad
        G, k, dim = cert.slacks, self.slack_count, self.loop.dim
        if G is None or np.shape(G) != (k, dim, dim) or not np.all(np.isfinite(G)):
            return f"the slack matrices must be a finite ({k}, {dim}, {dim}) array"
        return None

    def structure_failures(self, cert) -> list:
        # Beyond :data:`VERIFY_ALL_MAX_N` agents: ``P_{e_ie_j} = 0`` exactly for i ≠ j (what makes L affine in S).
        if self.loop.N <= VERIFY_ALL_MAX_N:
            return []
        P, N, n, nx = cert.P, self.loop.N, self.loop.n, self.loop.nx
        out = []
        for i in range(N):
            for j in range(N):
                if i != j and np.any(P[nx + i * n: nx + (i + 1) * n, nx + j * n: nx + (j + 1) * n] != 0):
                    out.append(f"P couples the model errors of agents {i + 1} and {j + 1}: the per-agent LMIs do "
                               "not cover every firing set")
                    break
        return out

    def inequalities(self, cert):
        # Every firing set's LMI with the same multipliers (N ≤ :data:`VERIFY_ALL_MAX_N`), else the reduced LMIs.
        loop, forms, P, kappa = self.loop, self.forms, cert.P, cert.rate
        N, h = loop.N, loop.h
        if N <= VERIFY_ALL_MAX_N:
            sets = loop.firing_sets()
            return firing_set_lmis(loop, forms, sets, P, np.repeat(cert.multipliers, len(sets), axis=0))
        tau = cert.multipliers[0]
        L0, Ls = agent_terms(loop, forms, P, tau, kappa)
        G = list(cert.slacks) + [L0 - np.sum(cert.slacks, axis=0)]  # "local": the remainder, an LMI of its own
        nP = float(np.linalg.norm(P, 2))
        D = loop.step_delta(tuple([False] * N))
        scale = float(np.linalg.norm((D.T @ P @ D + D.T @ P + P @ D) / h, 2)) + kappa * nP + sum(
            t * float(np.linalg.norm(Q, 2)) for t, Q in zip(tau, forms.Q))
        pieces = []
        for i in range(N):
            scale += float(np.linalg.norm(Ls[i], 2)) + float(np.linalg.norm(G[i], 2))
            pieces.append((f"agent {i + 1} (G_i, G_i + L_i)", (G[i], G[i] + Ls[i])))
        if len(G) > N:
            scale += float(np.linalg.norm(G[N], 2))
            pieces.append(("the remainder L_0 − Σ G_i", (G[N],)))
        return [SplitLMI("the per-agent LMIs (their constant: the worst firing set's)", tuple(pieces), scale,
                         float(tau @ np.abs(forms.kappa)))]


class Local(PerAgent):
    """The reduced SDP of ``regions="local"``: the per-agent LMIs with local structure (module notes).

    In the coordinates of :func:`tree_coordinates` (``P = TᵀP̂T``) the storage ``P̂`` is banded (blocks at
    most :data:`LOCAL_BANDWIDTH` apart in the interleaved order, model-error blocks of different agents zero),
    each ``G_i`` lives on the blocks that ``L_i`` touches, and ``L_0 − Σ G_i`` is a sum of matrices ``H_c`` ⪯ −mI
    on consecutive windows of blocks as wide as ``L_0``'s band: every LMI is small (size independent of N
    on a path), and every firing set's LMI is ``Tᵀ(Σ_c H_c + Σ_i (G_i + s_i L_i))T`` ⪯ 0.  V bounds every pair
    through ``P̂ ⪰ (N − 1) E_dᵀE_d`` (a pair's path in the tree has at most N − 1 edges, so
    ``‖x_i − x_j‖² ≤ (N − 1) Σ_k ‖d_k‖²``).  The solver sees the maps in the new coordinates with the
    rounding residue below 1e-13 of their largest entry dropped; the re-check uses the exact maps in ξ.
    Constructed as :class:`PerAgent`.
    """

    regions = "local"

    @property
    def slack_count(self) -> int:
        # Slack matrices the certificate holds (all N, in ξ; the remainder is an LMI of its own).
        return self.loop.N

    def compile(self):
        # The SDP in tree coordinates: a banded storage, local slacks, windowed remainder LMIs.
        import cvxpy as cp
        import scipy.sparse as sps

        loop, forms = self.loop, self.forms
        N, dim, h = loop.N, loop.dim, loop.h
        tm = _TreeMaps(loop).forms(forms.Q)
        self.T = tm.T
        D, M, Q, block, e_blocks, full = tm.D, tm.M, tm.Q, tm.block, tm.e_blocks, tm.full
        # P̂ from its free entries (the pattern's upper triangle): P̂ = reshape(B p)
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
        L0pat = tm.bpat(np.abs(D).T @ full @ np.abs(D) + full)
        for i in range(N):
            L0 = L0 - tau[i] * Q[i]
            L0pat |= tm.bpat(Q[i])
        d_rows = np.flatnonzero(~np.isin(block, e_blocks))
        Ed = np.zeros((len(d_rows), dim))
        Ed[np.arange(len(d_rows)), d_rows] = 1.0
        cons = [cp.sum(p[[k for k, (a, b) in enumerate(iu) if a == b]]) <= t, self.c >= np.abs(forms.kappa) @ tau]
        # the normalisation on its own band (a sum of windowed LMIs would be cheaper; one LMI of size dim is fine)
        cons.append(Ph - (N - 1) * Ed.T @ Ed >> LOCAL_SOLVER_MARGIN * t * np.eye(dim))
        scatter = _window_lmis(tm, L0pat, m, cons, self._slack_lmis(tm, Ph, Ms, tau, m, cons))
        ii, jj = np.nonzero(L0pat)
        w = int(np.max(np.abs(ii - jj))) if len(ii) else 0
        cover = (tm.onehot @ (L0pat | (np.abs(tm.pos[:, None] - tm.pos[None, :]) <= w)) @ tm.onehot.T) > 0
        rows = np.flatnonzero(cover.ravel())
        Sel = sps.csc_matrix((np.ones(len(rows)), (np.arange(len(rows)), rows)), shape=(len(rows), dim * dim))
        cons.append(Sel @ cp.vec(L0 - scatter, order="C") == 0)
        # every entry outside the windows must vanish in L0 by structure (L0's band is w)
        objective = self.c if self.has_constant else t * 1e-6
        return cp.Problem(cp.Minimize(objective), cons)

    def _slack_lmis(self, tm, Ph, Ms, tau, m, cons):
        """Agent i's slack G_i on the blocks L_i touches: ``G_i ⪯ −mI`` and ``G_i + L_i ⪯ −mI`` (appended to
        ``cons``); returns ``Σ_i E_i G_i E_iᵀ``."""
        import cvxpy as cp
        import scipy.sparse as sps

        loop = self.loop
        dim, h, block, e_blocks, M, Q = loop.dim, loop.h, tm.block, tm.e_blocks, tm.M, tm.Q
        scatter = 0
        self.G, self._J = [], []
        for i in range(loop.N):
            Pi = np.zeros(dim)
            Pi[block == e_blocks[i]] = 1.0
            Pi = sps.diags(Pi)
            Y = Pi @ Ph + Ph @ Pi - Pi @ Ph @ Pi
            Li = -(Ms.T @ Y @ Ms) / h + 2 * tau[i] * Q[i]
            Ypat = np.zeros((tm.nb, tm.nb), dtype=bool)
            Ypat[e_blocks[i], :] = tm.Ppat[e_blocks[i], :]
            Ypat |= Ypat.T
            Lpat = tm.bpat(np.abs(M).T @ (tm.onehot @ Ypat @ tm.onehot.T) @ np.abs(M)) | tm.bpat(Q[i])
            Jb = np.flatnonzero(Lpat.any(axis=0))
            J = np.flatnonzero(np.isin(block, Jb))
            G = cp.Variable((len(J), len(J)), symmetric=True)
            E = sps.csc_matrix((np.ones(len(J)), (J, np.arange(len(J)))), shape=(dim, len(J)))
            LiJ = Li[J, :][:, J]
            cons += [G << -m * np.eye(len(J)), (G + LiJ + (G + LiJ).T) / 2 << -m * np.eye(len(J))]
            scatter = scatter + E @ G @ E.T
            self.G.append(G)
            self._J.append(J)
        return scatter

    def solution(self, kappa: float):
        # ``(P in ξ, multipliers)`` (``P = TᵀP̂T``) and the slacks in ξ kept for :meth:`slacks`, or None.
        if self._p.value is None:
            return None
        dim, T = self.loop.dim, self.T
        Ph = (self._Bm @ self._p.value).reshape(dim, dim)
        Gs = []
        for G, J in zip(self.G, self._J):
            X = np.zeros((dim, dim))
            X[np.ix_(J, J)] = G.value
            Gs.append(T.T @ X @ T)
        self._slacks[float(kappa)] = np.array(Gs)
        return T.T @ Ph @ T, np.asarray(self.tau.value).reshape(1, -1)
