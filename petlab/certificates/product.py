"""The network's modes and transitions as the product of the agents' automata, enumerated in arrays, not in Python.

A transition of the network is one transition of every agent (:class:`~petlab.certificates.modes.LocalTransition`),
so it is a row of local indices ``K[t] = (k_1, …, k_N)`` and the whole set is the product of the agents' lists
(``ProductIndex.transitions``), or a uniform sample of it (:meth:`ProductIndex.sample`) when it is too large to
enumerate.  A mode of the network is a row of local mode indices.  The storage of a decomposed certificate in a
mode is ``P_m = T_mᵀ(P_0 + Σ_j E_j(m_j))T_m`` (:class:`DecomposedStorage`, E_j agent j's block embedded in ξ), so
every storage a batch of transitions needs is one gather and one sum.

:func:`transition_lmis` and :func:`mode_bounds` turn a certificate into batches of the re-check's inequalities
(:class:`~petlab.certificates.verify.SProcedureLMI` and :class:`~petlab.certificates.verify.StorageBound` with
stacked matrices: the same inequalities, the same margins as for one transition), grouped by the channels in flight
before and after and by the arrivals, so that the coordinates and the trigger forms are shared by a batch.
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import product

import numpy as np

__all__ = ["ProductIndex", "DecomposedStorage", "transition_lmis", "mode_bounds", "pair_factors", "BATCH"]

#: Transitions (or modes) evaluated in one stacked eigenvalue call.
BATCH = 4096


def _ids(*flags: np.ndarray) -> np.ndarray:
    """One id per row of the flag arrays side by side, ``(T, ·)`` bools: equal rows have equal ids, different rows
    different ones (the rows themselves compared, not packed into the bits of an integer, which a network of more
    than 21 channels would overflow).  Ids are the rows' ranks in lexicographic order (False before True)."""
    rows = np.concatenate([np.asarray(f, dtype=bool).reshape(len(f), -1) for f in flags], axis=1)
    if rows.shape[1] == 0:
        return np.zeros(len(rows), dtype=np.int64)
    return np.unique(rows, axis=0, return_inverse=True)[1].reshape(-1).astype(np.int64)


class ProductIndex:
    """Array tables of the agents' automata and of their product (module notes).

    Parameters
    ----------
    loop : DelayedLoop
    agents : list of AgentModes

    Attributes
    ----------
    modes, transitions : int
        How many the product has.
    """

    def __init__(self, loop, agents):
        self.loop, self.agents, self.N, self.C = loop, agents, loop.N, loop.C
        self._t = []
        for a in agents:
            tr = a.transitions
            k = len(a.channels)
            self._t.append({
                "source": np.array([v.source for v in tr]), "target": np.array([v.target for v in tr]),
                "fires": np.array([v.fires for v in tr]), "free": np.array([v.free for v in tr]),
                "arrived": np.array([v.arrived for v in tr], dtype=bool).reshape(len(tr), k),
                "delayed": np.array([v.delayed for v in tr], dtype=bool).reshape(len(tr), k)})
        self._flights = []
        for a in agents:
            f = np.zeros((len(a.modes), loop.C), dtype=bool)
            for m in range(len(a.modes)):
                f[m, a.in_flight(m)] = True
            self._flights.append(f)
        self.modes = int(np.prod([len(a.modes) for a in agents], dtype=object))
        self.transitions = int(np.prod([len(a.transitions) for a in agents], dtype=object))

    def transitions_all(self) -> np.ndarray:
        """Every transition of the network, ``(T, N)`` local indices (agent 1 slowest)."""
        return np.array(list(product(*[range(len(a.transitions)) for a in self.agents])), dtype=np.int64)

    def modes_all(self) -> np.ndarray:
        """Every mode of the network, ``(M, N)`` local mode indices."""
        return np.array(list(product(*[range(len(a.modes)) for a in self.agents])), dtype=np.int64)

    def flat(self, modes: np.ndarray) -> np.ndarray:
        """The position of network modes (local indices, (M, N)) in :meth:`modes_all`."""
        out = np.zeros(len(modes), dtype=np.int64)
        for j, a in enumerate(self.agents):
            out = out * len(a.modes) + modes[:, j]
        return out

    def sample(self, count: int, seed: int = 0) -> np.ndarray:
        """``count`` transitions drawn uniformly from the product (each agent's part independently)."""
        rng = np.random.default_rng(seed)
        return np.stack([rng.integers(0, len(a.transitions), size=count) for a in self.agents], axis=1)

    def arrays(self, K: np.ndarray) -> dict:
        """For transitions K: ``arrived``, ``delayed`` (T, C), ``fired``, ``free``, ``source``, ``target`` (T, N)."""
        T = K.shape[0]
        out = {"arrived": np.zeros((T, self.C), dtype=bool), "delayed": np.zeros((T, self.C), dtype=bool)}
        for key in ("fired", "free", "source", "target"):
            out[key] = np.zeros((T, self.N), dtype=bool if key in ("fired", "free") else np.int64)
        for j, a in enumerate(self.agents):
            tb, kj = self._t[j], K[:, j]
            for q, c in enumerate(a.channels):
                out["arrived"][:, c], out["delayed"][:, c] = tb["arrived"][kj, q], tb["delayed"][kj, q]
            out["fired"][:, j], out["free"][:, j] = tb["fires"][kj], tb["free"][kj]
            out["source"][:, j], out["target"][:, j] = tb["source"][kj], tb["target"][kj]
        return out

    def in_flight(self, modes: np.ndarray) -> np.ndarray:
        """The channels in flight (M, C) of network modes given as local mode indices (M, N)."""
        out = np.zeros((modes.shape[0], self.C), dtype=bool)
        for j in range(self.N):
            out |= self._flights[j][modes[:, j]]
        return out

    def coordinates(self, flying) -> np.ndarray:
        """The coordinates of ξ a mode with the channels ``flying`` ((C,) bools) in flight has: x̃, e, those lags."""
        loop = self.loop
        core = loop.nx + loop.N * loop.n
        idx = list(range(core))
        for c in np.flatnonzero(np.asarray(flying, dtype=bool)):
            idx.extend(range(core + c * loop.n, core + (c + 1) * loop.n))
        return np.array(idx)


@dataclass(frozen=True, eq=False)
class DecomposedStorage:
    """``V_m(ξ) = ξᵀ T_m T_mᵀ(P_0 + Σ_j E_j(m_j)) T_m T_mᵀ ξ``: the common term and every agent's blocks, in ξ.

    Attributes
    ----------
    P0 : (dim, dim) ndarray
        The common disagreement term (on x̃ only).
    E : list of (modes_j, dim, dim) ndarray
        Agent j's clock-dependent block of each of its modes, embedded in ξ.
    """

    P0: np.ndarray
    E: list

    def full(self, modes: np.ndarray) -> np.ndarray:
        """``P_0 + Σ_j E_j(m_j)`` on the whole ξ for network modes (M, N) given as local indices: (M, dim, dim)."""
        modes = np.asarray(modes, dtype=np.int64).reshape(-1, len(self.E))
        out = np.broadcast_to(self.P0, (modes.shape[0],) + self.P0.shape).copy()
        for j, Ej in enumerate(self.E):
            out += Ej[modes[:, j]]
        return out


def _groups(keys: np.ndarray, batch: int):
    """Index arrays of the rows with one key, in batches of at most ``batch``."""
    order = np.argsort(keys, kind="stable")
    ks = keys[order]
    cuts = np.flatnonzero(np.diff(ks)) + 1
    for part in np.split(order, cuts):
        for s in range(0, part.size, batch):
            yield part[s:s + batch]


def transition_lmis(index: ProductIndex, storage: DecomposedStorage, tau_of, forms_of, K: np.ndarray, *,
                    always: bool, batch: int = BATCH):
    """The S-procedure LMI of every transition in K, in batches (module notes).

    For a transition t: m → m′ on the coordinates of m, with ``Δ_t = loop.step_delta(t)`` (the loop's own map)::

        core = (JᵀP_{m′}J − P_m + JᵀP_{m′}Δ + ΔᵀP_{m′}J + ΔᵀP_{m′}Δ)/h,    L = core + κP_m + Σ_i s_i τ_{t,i} Q_i^R

    (J the coordinates both modes have, R the arrivals, s_i = ±1 for a free agent that fires or not, 0 in its
    dead time), exactly :meth:`petlab.certificates.Delayed.inequalities` on one transition.

    Parameters
    ----------
    index : ProductIndex
    storage : DecomposedStorage
    tau_of : callable
        ``(K, arrays) → (T, N)`` multipliers.
    forms_of : callable
        ``arrivals ((C,) bools) → TriggerForms`` with those arrivals.
    K : (T, N) int ndarray
        The transitions.
    always : bool
        The rule broadcasts at every instant (no S-procedure terms).
    batch : int

    Yields
    ------
    SProcedureLMI
        Stacked over a batch.
    """
    from .verify import SProcedureLMI

    loop, h, N = index.loop, index.loop.h, index.N
    arr = index.arrays(K)
    tau = tau_of(K, arr)
    sign = np.where(arr["fired"], 1.0, -1.0) * arr["free"]
    inv = _ids(arr["arrived"], arr["fired"], arr["delayed"])  # the transitions with one map
    first = np.zeros(int(inv.max()) + 1 if len(inv) else 0, dtype=np.int64)
    first[inv[::-1]] = np.arange(len(K))[::-1]
    maps = np.array([loop.step_delta(arr["arrived"][t], arr["fired"][t], arr["delayed"][t]) for t in first])
    fa, fb = index.in_flight(arr["source"]), index.in_flight(arr["target"])
    norms = _storage_norms(index, storage, arr["source"], batch)
    for sel in _groups(_ids(fa, fb, arr["arrived"]), batch):
        t0 = int(sel[0])
        r, r2 = index.coordinates(fa[t0]), index.coordinates(fb[t0])
        J = np.eye(loop.dim)[np.ix_(r2, r)]
        Pa = storage.full(arr["source"][sel])[:, r][:, :, r]
        Pb = storage.full(arr["target"][sel])[:, r2][:, :, r2]
        D = maps[inv[sel]][:, r2][:, :, r]
        PbD = Pb @ D
        JPbD = J.T @ PbD
        core = ((J.T @ Pb @ J - Pa) + JPbD + np.transpose(JPbD, (0, 2, 1)) + np.transpose(D, (0, 2, 1)) @ PbD) / h
        core = (core + np.transpose(core, (0, 2, 1))) / 2  # symmetric up to rounding: exactly, for its norm
        f = forms_of(arr["arrived"][t0])
        terms = () if always else tuple((sign[sel, i], tau[sel, i], f.Q[i][np.ix_(r, r)], float(f.kappa[i]))
                                        for i in range(N))
        rows = K[sel]
        yield SProcedureLMI(lambda q, rows=rows: f"transition {tuple(int(v) for v in rows[q])}", core, Pa,
                            norms[sel], terms)


def _storage_norms(index: ProductIndex, storage: DecomposedStorage, sources: np.ndarray, batch: int) -> np.ndarray:
    """``‖P_m‖₂`` (on the mode's coordinates) of the source mode of every transition, each mode computed once."""
    flat = index.flat(sources)
    uniq, inv = np.unique(flat, return_inverse=True)
    modes = sources[np.unique(flat, return_index=True)[1]]
    flying = index.in_flight(modes)
    out = np.empty(len(uniq))
    for sel in _groups(_ids(flying), batch):
        r = index.coordinates(flying[sel[0]])
        w = np.linalg.eigvalsh(storage.full(modes[sel])[:, r][:, :, r])
        out[sel] = np.max(np.abs(w), axis=-1)
    return out[inv]


def mode_bounds(index: ProductIndex, storage: DecomposedStorage, modes: np.ndarray, batch: int = BATCH):
    """``P_m ≻ 0`` and ``P_m ⪰ C_ijᵀC_ij`` of every mode in ``modes`` (local indices), in batches.

    Parameters
    ----------
    index : ProductIndex
    storage : DecomposedStorage
    modes : (M, N) int ndarray
    batch : int

    Yields
    ------
    StorageBound
        Stacked over a batch of modes with the same channels in flight.
    """
    from .verify import StorageBound

    flying = index.in_flight(modes)
    for sel in _groups(_ids(flying), batch):
        r = index.coordinates(flying[sel[0]])
        yield StorageBound(storage.full(modes[sel])[:, r][:, :, r], np.eye(index.loop.dim)[:, r])


def pair_factors(index: ProductIndex, storage: DecomposedStorage, modes: np.ndarray, *, points: int,
                 batch: int = BATCH) -> tuple:
    """The pairwise factors of every mode at the samples, and the bound over the whole period: the largest over the
    modes of :func:`petlab.certificates.intersample_factor`, called on the modes in batches with the same coordinates.

    Parameters
    ----------
    index : ProductIndex
    storage : DecomposedStorage
    modes : (M, N) int ndarray
    points : int
        Grid points of [0, h].
    batch : int

    Returns
    -------
    pair_factor : (N, N) ndarray
    grid : float
        The largest value on the grid.
    bound : float
        The bound over the whole period.
    """
    from .certificate import intersample_factor

    loop = index.loop
    pf, grid, bound = np.zeros((loop.N, loop.N)), 0.0, 0.0
    flying = index.in_flight(modes)
    for sel in _groups(_ids(flying), batch):
        r = index.coordinates(flying[sel[0]])
        f, g, b = intersample_factor(loop, storage.full(modes[sel])[:, r][:, :, r], np.eye(loop.dim)[:, r],
                                     points=points)
        pf, grid, bound = np.maximum(pf, f), max(grid, g), max(bound, b)
    return pf, grid, bound
