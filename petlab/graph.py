"""Undirected communication graphs (Section II-A of the paper).

Agents are numbered 1..N in the paper and in every user-facing file; inside petlab
arrays are 0-based.  :class:`Graph` converts at the boundary.  A networkx graph is
accepted wherever a :class:`Graph` is (see :meth:`Graph.from_networkx` for the order
in which its nodes become agents 1..N).
"""

from __future__ import annotations

import sys
from functools import cached_property

import numpy as np
import scipy.sparse as sp
import scipy.sparse.csgraph as csgraph

from ._validate import PetlabTypeError, PetlabValueError, as_choice, as_int, as_matrix, as_scalar

__all__ = ["Graph", "path_graph", "ring_graph", "ring_with_chords"]


def _is_networkx_graph(value) -> bool:
    """True for a networkx graph (without importing networkx: none exists before it is imported)."""
    nx = sys.modules.get("networkx")
    return nx is not None and isinstance(value, nx.Graph)


class Graph:
    """Connected undirected weighted graph with its Laplacian ``ℒ = 𝒟 − 𝒜``.

    Parameters
    ----------
    adjacency : (N, N) array_like or scipy sparse array
        Symmetric, non-negative, zero diagonal.  The paper uses ``a_ij = 1``.

    Attributes
    ----------
    N : int
        Number of agents.
    adjacency, degree, laplacian : (N, N) ndarray
        ``𝒜``, ``𝒟`` and ``ℒ`` (dense; ``adjacency_sparse`` and ``laplacian_sparse``
        are the sparse forms).
    lambda2, lambda_max : float
        Algebraic connectivity and largest eigenvalue of ``ℒ``.
    edges : (E, 2) ndarray of int
        The E undirected edges, 0-based, ``i < j``.

    Raises
    ------
    PetlabTypeError
        When ``adjacency`` is not numeric (a networkx graph goes through
        :meth:`from_networkx`).
    PetlabValueError
        When the graph is not square, symmetric, loop-free, non-negative and connected.

    See Also
    --------
    from_edges, from_networkx, family

    Notes
    -----
    Validation follows the paper's standing assumption (undirected, connected):
    a non-square, asymmetric, self-looped, negatively weighted or disconnected
    graph raises :class:`~petlab.PetlabValueError` naming what is wrong.
    The matrices are kept sparse (``scipy.sparse.csr_array``) so that large graphs
    never allocate N x N dense arrays; the dense properties are for small graphs.

    Examples
    --------
    The path of the paper's example, from its 1-based edge list:

    >>> import petlab
    >>> g = petlab.Graph.from_edges([[1, 2], [2, 3], [3, 4]])
    >>> g
    Graph(N=4, edges=3)
    >>> g.neighbors(2)
    [1, 3]
    >>> round(g.lambda2, 4)
    0.5858
    """

    #: Names accepted by :meth:`family`.
    FAMILIES = ("path", "ring", "ring_with_chords")

    def __init__(self, adjacency):
        if isinstance(adjacency, Graph):
            adjacency = adjacency.adjacency_sparse
        if _is_networkx_graph(adjacency):
            raise PetlabTypeError("adjacency is a networkx graph; use petlab.Graph.from_networkx(G) to convert it")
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

        Returns
        -------
        Graph
        """
        if isinstance(edges, (str, bytes)) or not hasattr(edges, "__len__"):
            raise PetlabTypeError(
                f"edges must be a list of pairs [i, j] of agent numbers; got {type(edges).__name__} {edges!r}"
            )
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

    @classmethod
    def from_networkx(cls, G, weight: str = "weight", nodelist=None) -> "Graph":
        """Build from an undirected networkx graph, carrying its edge weights.

        Parameters
        ----------
        G : networkx.Graph
            Undirected, connected, without self loops (a ``DiGraph`` or ``MultiGraph``
            is refused).
        weight : str, optional
            Edge attribute holding ``a_ij`` (default ``"weight"``); an edge without it
            has weight 1, the paper's ``a_ij = 1``.
        nodelist : sequence, optional
            The nodes in the order they become agents 1..N.  By default the order of
            ``G.nodes`` (networkx keeps insertion order), so ``nx.path_graph(4)``'s nodes
            0, 1, 2, 3 become agents 1, 2, 3, 4.

        Returns
        -------
        Graph

        Raises
        ------
        PetlabTypeError
            When ``G`` is not a networkx graph or a weight is not a number.
        PetlabValueError
            When ``G`` is directed, a multigraph, or fails the checks of :class:`Graph`.

        Examples
        --------
        >>> import networkx as nx
        >>> import petlab
        >>> G = nx.cycle_graph(["a", "b", "c", "d"])
        >>> G["a"]["b"]["weight"] = 2.0
        >>> g = petlab.Graph.from_networkx(G)
        >>> g.adjacency[0]
        array([0., 2., 0., 1.])
        """
        if not _is_networkx_graph(G):
            raise PetlabTypeError(f"G must be a networkx graph; got {type(G).__name__}")
        import networkx as nx

        if not isinstance(weight, str):
            raise PetlabTypeError(f"weight must be the name of an edge attribute (a string); got {type(weight).__name__}")
        if G.is_directed():
            raise PetlabValueError("G is a directed networkx graph; the paper's graphs are undirected (use nx.Graph)")
        if G.is_multigraph():
            raise PetlabValueError("G is a networkx multigraph; give a simple nx.Graph (one edge per pair)")
        try:
            nodes = list(G.nodes if nodelist is None else nodelist)
        except TypeError:
            raise PetlabTypeError(f"nodelist must be a sequence of the nodes of G; got {type(nodelist).__name__}") from None
        if len(nodes) != G.number_of_nodes() or set(nodes) != set(G.nodes):
            raise PetlabValueError("nodelist must list every node of G exactly once")
        for u, v, w in G.edges(data=weight, default=1.0):
            if isinstance(w, bool) or not isinstance(w, (int, float, np.integer, np.floating)):
                raise PetlabTypeError(f"the weight of edge ({u!r}, {v!r}) must be a number; got {w!r}")
        return cls(nx.to_scipy_sparse_array(G, nodelist=nodes, weight=weight, dtype=float, format="csr"))

    @classmethod
    def family(cls, name: str, N: int, seed: int = 0) -> "Graph":
        """A graph of a named family, as TOML configs and sweeps name them.

        Parameters
        ----------
        name : {"path", "ring", "ring_with_chords"}
            :func:`path_graph`, :func:`ring_graph` or :func:`ring_with_chords`.
        N : int
            Number of agents.
        seed : int, optional
            Seed of the random chords (``"ring_with_chords"`` only).

        Returns
        -------
        Graph

        Examples
        --------
        >>> import petlab
        >>> petlab.Graph.family("ring", 10)
        Graph(N=10, edges=10)
        """
        name = as_choice("graph family", name, cls.FAMILIES)
        seed = as_int("seed", seed, low=0)
        if name == "path":
            return path_graph(N)
        if name == "ring":
            return ring_graph(N)
        return ring_with_chords(N, seed=seed)

    @classmethod
    def coerce(cls, value, name: str = "graph") -> "Graph":
        """Accept a :class:`Graph` or a networkx graph (through :meth:`from_networkx`).

        Parameters
        ----------
        value : Graph or networkx.Graph
        name : str, optional
            Parameter name used in the error message.

        Returns
        -------
        Graph
        """
        if isinstance(value, Graph):
            return value
        if _is_networkx_graph(value):
            return cls.from_networkx(value)
        raise PetlabTypeError(f"{name} must be a petlab.Graph or a networkx graph; got {type(value).__name__}")

    def to_networkx(self):
        """The graph as a ``networkx.Graph`` with nodes 1..N (the paper's agent numbers).

        Returns
        -------
        networkx.Graph
            Every edge carries its ``a_ij`` as the ``"weight"`` attribute.

        Examples
        --------
        >>> import petlab
        >>> sorted(petlab.path_graph(3).to_networkx().edges(data="weight"))
        [(1, 2, 1.0), (2, 3, 1.0)]
        """
        import networkx as nx

        G = nx.Graph()
        G.add_nodes_from(range(1, self.N + 1))
        w = np.asarray(self._adj[self.edges[:, 0], self.edges[:, 1]]).ravel()
        G.add_weighted_edges_from((int(i) + 1, int(j) + 1, float(a)) for (i, j), a in zip(self.edges, w))
        return G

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
        """``𝒩_i``, the neighbours of agent ``i``; 1-based in and out, as in the paper.

        Parameters
        ----------
        i : int
            Agent number, 1..N.

        Returns
        -------
        list of int
            The neighbours' numbers, increasing.
        """
        i = as_int("agent", i, low=1, high=self.N)
        row = self._adj.indptr[i - 1], self._adj.indptr[i]
        return [int(j) + 1 for j in np.sort(self._adj.indices[row[0]:row[1]])]

    @cached_property
    def edges(self) -> np.ndarray:
        """Undirected edges as 0-based pairs ``(i, j)``, ``i < j`` (shape ``(|E|, 2)``)."""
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
        """Edges as 1-based ``[i, j]`` pairs (the file format's convention).

        Returns
        -------
        list of [int, int]
        """
        return (self.edges + 1).tolist()

    def __repr__(self) -> str:
        return f"Graph(N={self.N}, edges={len(self.edges)})"


def path_graph(N: int) -> Graph:
    """Path 1–2–…–N (the paper's example uses N = 4).

    Parameters
    ----------
    N : int
        Number of agents, at least 2.

    Returns
    -------
    Graph
    """
    N = as_int("N", N, low=2)
    return Graph.from_edges([[k, k + 1] for k in range(1, N)], agents=N)


def ring_graph(N: int) -> Graph:
    """Cycle 1–2–…–N–1.

    Parameters
    ----------
    N : int
        Number of agents, at least 3.

    Returns
    -------
    Graph
    """
    N = as_int("N", N, low=3)
    return Graph.from_edges([[k, k % N + 1] for k in range(1, N + 1)], agents=N)


def ring_with_chords(N: int, mean_degree: float = 4.0, seed: int = 0) -> Graph:
    """Ring plus random chords, mean degree about ``mean_degree`` (sparse; for scaling studies).

    Parameters
    ----------
    N : int
        Number of agents, at least 3.
    mean_degree : float, optional
        Target mean number of neighbours (the ring alone gives 2).
    seed : int, optional
        Seed of the chords (``numpy.random.default_rng``).

    Returns
    -------
    Graph
    """
    N = as_int("N", N, low=3)
    mean_degree = as_scalar("mean_degree", mean_degree, low=2)
    rng = np.random.default_rng(as_int("seed", seed, low=0))
    ring = np.column_stack([np.arange(N), (np.arange(N) + 1) % N])
    extra = max(0, int(round((mean_degree - 2.0) * N / 2)))
    a, b = rng.integers(0, N, size=(2, 2 * extra + 16))
    chords = np.column_stack([np.minimum(a, b), np.maximum(a, b)])
    chords = chords[chords[:, 0] != chords[:, 1]]
    pairs = np.vstack([np.sort(ring, axis=1), chords])
    _, first = np.unique(pairs[:, 0] * N + pairs[:, 1], return_index=True)
    pairs = pairs[np.sort(first)][: N + extra]
    return Graph.from_edges(pairs + 1, agents=N)
