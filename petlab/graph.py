"""Undirected communication graphs (Section II-A of the paper).

Agents are numbered 1..N in the paper and in every user-facing file; inside petlab
arrays are 0-based.  :class:`Graph` converts at the boundary.
"""

from __future__ import annotations

from functools import cached_property

import numpy as np
import scipy.sparse as sp
import scipy.sparse.csgraph as csgraph

from ._validate import PetlabValueError, as_int, as_matrix

__all__ = ["Graph", "path_graph", "ring_graph", "ring_with_chords"]


class Graph:
    """Connected undirected weighted graph with its Laplacian ``L = D - A``.

    Parameters
    ----------
    adjacency : (N, N) array_like
        Symmetric, non-negative, zero diagonal.  The paper uses ``a_ij = 1``.

    Notes
    -----
    Validation follows the paper's standing assumption (undirected, connected):
    a non-square, asymmetric, self-looped, negatively weighted or disconnected
    graph raises :class:`~petlab.PetlabValueError` naming what is wrong.
    The matrices are kept sparse (``scipy.sparse.csr_array``) so that large graphs
    never allocate N x N dense arrays; the dense properties are for small graphs.
    """

    def __init__(self, adjacency):
        if sp.issparse(adjacency):
            adj = sp.csr_array(adjacency, dtype=float)
            if adj.shape[0] != adj.shape[1]:
                raise PetlabValueError(f"adjacency must be square; got shape {adj.shape}")
            if adj.nnz and not np.all(np.isfinite(adj.data)):
                raise PetlabValueError("adjacency has a non-finite weight; every weight must be finite")
        else:
            dense = as_matrix("adjacency", adjacency, ndim=2)
            if dense.shape[0] != dense.shape[1]:
                raise PetlabValueError(f"adjacency must be square; got shape {dense.shape}")
            adj = sp.csr_array(dense)
        adj.eliminate_zeros()
        n = adj.shape[0]
        if n < 2:
            raise PetlabValueError(f"a graph needs at least 2 agents; got N = {n}")
        if adj.nnz and adj.data.min() < 0:
            coo = adj.tocoo()
            k = int(np.argmin(coo.data))
            raise PetlabValueError(
                f"adjacency has a negative weight {coo.data[k]:g} on edge ({coo.row[k] + 1}, {coo.col[k] + 1}); "
                "weights must be >= 0"
            )
        diag = adj.diagonal()
        if np.any(diag != 0):
            loops = [int(i) + 1 for i in np.flatnonzero(diag)]
            raise PetlabValueError(f"adjacency has self loops at agent(s) {loops}; the diagonal must be zero")
        asym = abs(adj - adj.T)
        if asym.nnz and asym.max() > 1e-12 * max(1.0, abs(adj).max()):
            coo = sp.coo_array(asym)
            k = int(np.argmax(coo.data))
            i, j = int(coo.row[k]), int(coo.col[k])
            raise PetlabValueError(
                f"adjacency is not symmetric (the graph must be undirected): a_{i + 1}{j + 1} = {adj[i, j]:g} "
                f"but a_{j + 1}{i + 1} = {adj[j, i]:g}"
            )
        ncomp, labels = csgraph.connected_components(adj, directed=False)
        if ncomp > 1:
            unreachable = [int(i) + 1 for i in np.flatnonzero(labels != labels[0])]
            shown = unreachable[:10] + (["..."] if len(unreachable) > 10 else [])
            raise PetlabValueError(
                f"the graph is not connected ({ncomp} components): agent(s) {shown} cannot be reached from agent 1"
            )
        self._adj = adj

    # -- constructors -----------------------------------------------------------------
    @classmethod
    def from_edges(cls, edges, agents: int | None = None, weights=None) -> "Graph":
        """Build from an edge list of 1-based agent numbers, as in the paper.

        Parameters
        ----------
        edges : sequence of (i, j)
            Each undirected edge once (``[[1, 2], [2, 3], [3, 4]]`` is the paper's path).
        agents : int, optional
            Number of agents N; defaults to the largest number in ``edges``.
        weights : sequence of float, optional
            One positive weight per edge (default 1, the paper's ``a_ij = 1``).
        """
        try:
            e = np.asarray(edges)
        except ValueError:  # ragged pairs such as [[1, 2], [3]]
            raise PetlabValueError("edges must be a non-empty list of pairs [i, j] of agent numbers; "
                                   "some entries are not pairs") from None
        if e.ndim != 2 or e.shape[1] != 2 or e.shape[0] == 0 or not np.issubdtype(e.dtype, np.number):
            raise PetlabValueError(
                f"edges must be a non-empty list of pairs [i, j] of agent numbers; got shape {e.shape}"
            )
        if not np.all(np.mod(e, 1) == 0):
            raise PetlabValueError("edges must hold whole agent numbers (1-based)")
        e = e.astype(int)
        n = int(e.max()) if agents is None else as_int("agents", agents, low=2)
        if e.min() < 1 or e.max() > n:
            bad = e[(e < 1) | (e > n)][0]
            raise PetlabValueError(f"edges name agent {bad}, out of range; agents are numbered 1..{n}")
        w = np.ones(len(e)) if weights is None else as_matrix("weights", weights, shape=(len(e),))
        if np.any(w <= 0):
            raise PetlabValueError("edge weights must be > 0")
        i, j = e[:, 0] - 1, e[:, 1] - 1
        if np.any(i == j):
            k = int(np.flatnonzero(i == j)[0])
            raise PetlabValueError(f"edge {e[k].tolist()} is a self loop; the graph must have none")
        key = np.minimum(i, j) * n + np.maximum(i, j)
        if len(np.unique(key)) != len(key):
            raise PetlabValueError("edges lists the same undirected edge twice")
        adj = sp.coo_array((np.r_[w, w], (np.r_[i, j], np.r_[j, i])), shape=(n, n)).tocsr()
        return cls(adj)

    # -- the paper's quantities -------------------------------------------------------------
    @property
    def N(self) -> int:
        """Number of agents."""
        return self._adj.shape[0]

    @property
    def adjacency_sparse(self) -> sp.csr_array:
        """Adjacency matrix ``𝒜`` as a sparse array."""
        return self._adj

    @property
    def adjacency(self) -> np.ndarray:
        """Adjacency matrix ``𝒜`` (dense; small graphs)."""
        return self._adj.toarray()

    @cached_property
    def degree_vector(self) -> np.ndarray:
        """Weighted degrees ``d_ii = Σ_j a_ij``."""
        return np.asarray(self._adj.sum(axis=1)).ravel()

    @property
    def degree(self) -> np.ndarray:
        """Degree matrix ``𝒟`` (dense)."""
        return np.diag(self.degree_vector)

    @cached_property
    def laplacian_sparse(self) -> sp.csr_array:
        """Laplacian ``ℒ = 𝒟 − 𝒜`` as a sparse array."""
        return sp.csr_array(sp.diags_array(self.degree_vector) - self._adj)

    @property
    def laplacian(self) -> np.ndarray:
        """Laplacian ``ℒ = 𝒟 − 𝒜`` (dense)."""
        return self.laplacian_sparse.toarray()

    @cached_property
    def neighbor_counts(self) -> np.ndarray:
        """``N_i``: number of neighbours of each agent (cardinality of ``𝒩_i``)."""
        return np.diff(self._adj.indptr).astype(int)

    def neighbors(self, i: int) -> list[int]:
        """``𝒩_i`` of agent ``i``; 1-based in and out, as in the paper."""
        i = as_int("agent", i, low=1, high=self.N)
        row = self._adj.indptr[i - 1], self._adj.indptr[i]
        return [int(j) + 1 for j in np.sort(self._adj.indices[row[0]:row[1]])]

    @cached_property
    def edges(self) -> np.ndarray:
        """Undirected edges as 0-based pairs ``(i, j)``, ``i < j`` (shape (|E|, 2))."""
        coo = sp.triu(self._adj, k=1).tocoo()
        order = np.lexsort((coo.col, coo.row))
        return np.column_stack([coo.row[order], coo.col[order]]).astype(int)

    @cached_property
    def directed_edges(self) -> tuple[np.ndarray, np.ndarray]:
        """``(sender, receiver)`` 0-based arrays over all 2|E| ordered neighbour pairs,
        sorted by receiver then sender (CSR order of the adjacency)."""
        receiver = np.repeat(np.arange(self.N), self.neighbor_counts)
        sender = self._adj.indices.astype(int)
        order = np.lexsort((sender, receiver))
        return sender[order], receiver[order]

    @cached_property
    def edge_weights(self) -> np.ndarray:
        """Weight ``a_ij`` of each directed edge, aligned with :attr:`directed_edges`."""
        s, r = self.directed_edges
        return np.asarray(self._adj[r, s]).ravel()

    @cached_property
    def laplacian_eigenvalues(self) -> np.ndarray:
        """Eigenvalues of ℒ in increasing order (dense eigensolver; fine up to a few thousand agents)."""
        if self.N > 4000:
            raise PetlabValueError(
                f"laplacian_eigenvalues is dense; N = {self.N} is too large (use lambda2/lambda_max)"
            )
        return np.linalg.eigvalsh(self.laplacian)

    @cached_property
    def lambda2(self) -> float:
        """Algebraic connectivity λ2(ℒ) > 0 (the graph is connected)."""
        if self.N <= 4000:
            return float(self.laplacian_eigenvalues[1])
        return self._lambda2_sparse()

    def _lambda2_sparse(self, tol: float = 1e-12) -> float:
        """λ2 without factorising ℒ: the largest eigenvalue of ``λ_max I − ℒ`` on 1⊥ is ``λ_max − λ2``.

        The all-ones direction is deflated in the operator (``ℒ1 = 0``), so Lanczos (``eigsh``,
        matrix-vector products only) finds it quickly; shift-invert needed a sparse LU whose
        fill-in made N = 10 000 take about a minute.
        """
        from scipy.sparse.linalg import LinearOperator, eigsh

        L, lmax, N = self.laplacian_sparse, self.lambda_max, self.N

        def matvec(v):
            v = np.asarray(v).ravel()
            return lmax * (v - v.mean()) - L @ v

        op = LinearOperator((N, N), matvec=matvec, dtype=float)
        mu = float(eigsh(op, k=1, which="LA", return_eigenvectors=False, tol=tol)[0])
        return lmax - mu

    @cached_property
    def lambda_max(self) -> float:
        """Largest Laplacian eigenvalue λmax(ℒ) = λ_N."""
        if self.N <= 4000:
            return float(self.laplacian_eigenvalues[-1])
        from scipy.sparse.linalg import eigsh
        return float(eigsh(self.laplacian_sparse, k=1, which="LA", return_eigenvectors=False)[0])

    def edge_list(self) -> list[list[int]]:
        """Edges as 1-based ``[i, j]`` pairs (the file format's convention)."""
        return (self.edges + 1).tolist()

    def __repr__(self) -> str:
        return f"Graph(N={self.N}, edges={len(self.edges)})"


def path_graph(N: int) -> Graph:
    """Path 1–2–…–N (the paper's example uses N = 4)."""
    N = as_int("N", N, low=2)
    return Graph.from_edges([[k, k + 1] for k in range(1, N)], agents=N)


def ring_graph(N: int) -> Graph:
    """Cycle 1–2–…–N–1."""
    N = as_int("N", N, low=3)
    return Graph.from_edges([[k, k % N + 1] for k in range(1, N + 1)], agents=N)


def ring_with_chords(N: int, mean_degree: float = 4.0, seed: int = 0) -> Graph:
    """Ring plus random chords, mean degree about ``mean_degree`` (sparse; for scaling studies)."""
    N = as_int("N", N, low=3)
    rng = np.random.default_rng(seed)
    ring = np.column_stack([np.arange(N), (np.arange(N) + 1) % N])
    extra = max(0, int(round((mean_degree - 2.0) * N / 2)))
    a, b = rng.integers(0, N, size=(2, 2 * extra + 16))
    chords = np.column_stack([np.minimum(a, b), np.maximum(a, b)])
    chords = chords[chords[:, 0] != chords[:, 1]]
    pairs = np.vstack([np.sort(ring, axis=1), chords])
    _, first = np.unique(pairs[:, 0] * N + pairs[:, 1], return_index=True)
    pairs = pairs[np.sort(first)][: N + extra]
    return Graph.from_edges(pairs + 1, agents=N)
