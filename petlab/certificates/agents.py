"""The loop with messages in flight cut into per-agent pieces: what the decomposed certificate is built from.

For a transition t = (t_1, …, t_N) of the network (agent j's part t_j: its own arrivals, broadcast and the
delays of its new message, :class:`~petlab.certificates.modes.LocalTransition`) the map is

    M_t = R_t F,     F = I + loop.flow_delta,     R_t = I + Σ_j D_j(t_j),

with D_j(t_j) on agent j's rows only (its model error e_j and the lags d_c of its channels,
:meth:`~petlab.certificates.DelayedLoop.agent_rows`): the flow (eq:agents with the input of
eq:newinputs held, and ``y ← Gy``) does not depend on t, an arrival zeroes d_c and a broadcast of j zeroes e_j
and sets its channels' d_c to e_j(t_μ) (0 at zero delay).  The trigger of agent i reads z_i after the
arrivals (eq:zidelay), so its quadratic form depends on the arrival bits of the channels into i only
(:meth:`AgentPieces.trigger`).

Everything here is in the coordinates ``ξ̂ = T̂ξ``: the disagreement as the differences x_parent − x_v along a
BFS spanning tree (:attr:`~petlab.certificates.Loop.spanning_tree`; on a path every map is banded), e and d
unchanged.  Entries of ``T̂ F T̂⁻¹`` below 1e-13 of its largest are round-off of the change of coordinates and are
set to zero (``AgentPieces.zeroed`` records the largest): the SDP's model only — every re-check is on the
loop's own maps in ξ.
"""

from __future__ import annotations

from functools import cached_property
from itertools import product

import numpy as np

from .modes import agent_modes

__all__ = ["AgentPieces", "Mirror", "STORAGE_PARTS"]

#: What an agent's clock-dependent storage block reads besides its own model error and lags: the tree edges at the
#: agent (``"local"``), or nothing (``"none"``: the disagreement only in the common term, for large N).
STORAGE_PARTS = ("local", "none")
#: Relative size below which an entry of the model in tree coordinates is round-off (module notes).
CHOP = 1e-13


class AgentPieces:
    """The per-agent pieces of a loop with messages in flight and a rule's forms (module notes).

    Parameters
    ----------
    loop : DelayedLoop
        The loop (its dead time at least p_max).
    forms : TriggerForms
        The rule's forms with no message arriving (their parameters give the forms of every arrival pattern).
    storage : {"local", "none"}
        :data:`STORAGE_PARTS`.

    Attributes
    ----------
    loop, forms, storage
        As given.
    agents : list of AgentModes
        Every agent's automaton (:func:`petlab.certificates.modes.agent_modes`).
    That : (dim, dim) ndarray
        ``T̂`` (ξ̂ = T̂ξ).
    Fd : (dim, dim) ndarray
        ``T̂(F − I)T̂⁻¹``, round-off dropped.
    zeroed : float
        The largest entry dropped.
    ix, ie, idc
        The coordinates of x̂, of each e_j and of each channel's d_c in ξ̂.
    """

    def __init__(self, loop, forms, storage: str = "local"):
        self.loop, self.forms, self.storage = loop, forms, storage
        N, n, nx, C = loop.N, loop.n, loop.nx, loop.C
        self.N, self.n, self.nx, self.C, self.dim, self.h = N, n, nx, C, loop.dim, loop.h
        self.agents = agent_modes(loop)
        self.edges, Tx = loop.spanning_tree
        self.That = np.eye(loop.dim)
        self.That[:nx, :nx] = Tx
        self.Thinv = np.linalg.inv(self.That)
        Fd = self.That @ loop.flow_delta @ self.Thinv
        self._tol = CHOP * np.abs(Fd).max()
        self.zeroed = float(np.abs(Fd[np.abs(Fd) < self._tol]).max(initial=0.0))
        self.Fd = np.where(np.abs(Fd) < self._tol, 0.0, Fd)
        self.ix = np.arange(nx)
        self.ie = [np.arange(nx + j * n, nx + (j + 1) * n) for j in range(N)]
        self.idc = [np.arange(nx + N * n + c * n, nx + N * n + (c + 1) * n) for c in range(C)]
        self._trig = {}

    # -- coordinates ------------------------------------------------------------------------------------------
    def xloc(self, j: int) -> np.ndarray:
        """The x̂ coordinates of agent j's storage block: the tree edges at j (``"local"``), or none."""
        if self.storage == "none":
            return np.zeros(0, dtype=int)
        ks = [k for k, (p_, v_) in enumerate(self.edges) if j in (p_, v_)]
        return np.concatenate([np.arange(k * self.n, (k + 1) * self.n) for k in ks])

    def coords(self, j: int, m: int) -> np.ndarray:
        """Agent j's storage coordinates in its mode m: its x̂ part, e_j and the lags of its channels in flight."""
        return np.concatenate([self.xloc(j), self.ie[j]] + [self.idc[c] for c in self.agents[j].in_flight(m)])

    def phantoms(self, j: int, m: int) -> np.ndarray:
        """Agent j's lags not in flight in mode m (zero on the states of the mode)."""
        a = self.agents[j]
        idx = [self.idc[c] for c in a.channels if c not in a.in_flight(m)]
        return np.concatenate(idx) if idx else np.zeros(0, dtype=int)

    def delta_rows(self, j: int, v) -> tuple:
        """``(J, Δ)``: the rows of I and of ``M_t − I`` (in ξ̂) for agent j's storage coordinates after its
        transition v (its x̂ part follows the flow, e_j and its lags its reset)."""
        rows = self.loop.agent_rows(j, v)
        chop = {k: self._chop(r @ self.Thinv) for k, r in rows.items()}
        D = np.vstack([self.Fd[self.xloc(j)], chop["e"]] + [chop[c] for c in self.agents[j].in_flight(v.target)])
        return np.eye(self.dim)[self.coords(j, v.target)], D

    def _chop(self, X: np.ndarray) -> np.ndarray:
        small = np.abs(X) < self._tol
        self.zeroed = max(self.zeroed, float(np.abs(X[small]).max(initial=0.0)))
        return np.where(small, 0.0, X)

    def patterns(self, i: int) -> list:
        """Every arrival pattern of agent i's incoming channels (tuples of bool)."""
        return list(product((False, True), repeat=len(self.agents[i].incoming)))

    def trigger(self, i: int, alpha: tuple) -> tuple:
        """``(Q_i, κ_i)`` of agent i's trigger in ξ̂ when the arrivals on its incoming channels are ``alpha``
        (:func:`petlab.certificates.trigger_forms`, eq:CondDelay with eq:zidelay)."""
        key = (i, tuple(alpha))
        if key not in self._trig:
            from .forms import trigger_forms

            arr = np.zeros(self.C, dtype=bool)
            for c, a in zip(self.agents[i].incoming, alpha):
                arr[c] = a
            f = self.forms
            tf = trigger_forms(self.loop, f.rule, sigma=f.sigma, eta=f.eta, b=f.b, delay_bound=f.delay_bound,
                               arrived=arr)
            Q = self.Thinv.T @ tf.Q[i] @ self.Thinv
            self._trig[key] = (self._chop((Q + Q.T) / 2), float(tf.kappa[i]))
        return self._trig[key]

    @cached_property
    def supports(self) -> list:
        """Per agent, the coordinates any of its terms touches (storage rows and columns, trigger, phantoms)."""
        out = []
        for j, a in enumerate(self.agents):
            cols = set()
            for v in a.transitions:
                J, D = self.delta_rows(j, v)
                cols |= set(np.flatnonzero(np.any(J + D != 0, axis=0)))
                cols |= set(self.coords(j, v.source)) | set(self.phantoms(j, v.source))
            for alpha in self.patterns(j):
                cols |= set(np.flatnonzero(np.any(self.trigger(j, alpha)[0] != 0, axis=0)))
            out.append(np.array(sorted(cols)))
        return out

    def embed(self, j: int, m: int, block: np.ndarray) -> np.ndarray:
        """Agent j's storage block of mode m as a (dim, dim) matrix in ξ (``T̂ᵀ Π P_j(m) Πᵀ T̂``)."""
        M = np.zeros((self.dim, self.dim))
        idx = self.coords(j, m)
        M[np.ix_(idx, idx)] = block
        M = self.That.T @ M @ self.That
        return (M + M.T) / 2


class Mirror:
    """The relabelling i → N−1−i (:func:`petlab.certificates.symmetry.mirror`) on ξ̂, the agents' modes and transitions.

    ``R = T̂ T T̂⁻¹`` is a signed permutation of ξ̂ (``R e_a = s_a e_{σ(a)}``) with ``R M_t Rᵀ = M_{π(t)}`` and
    ``R Q_i^α Rᵀ = Q_{π(i)}^{α′}`` (:meth:`errors` measures both): so agent π(j)'s LMIs are agent j's with
    mirrored variables.  ``agent[j]`` is π(j), ``chan[c]`` the image channel, ``mode[j][m]`` and ``trans[j][k]``
    the images of agent j's modes and transitions in agent π(j)'s lists.
    """

    def __init__(self, pieces: AgentPieces, T: np.ndarray, agents: list, channels: list):
        from .._validate import PetlabValueError

        self.pieces = pieces
        self.agent, self.chan = list(agents), list(channels)
        R = pieces.That @ T @ pieces.Thinv
        R = np.where(np.abs(R) < 1e-12, 0.0, R)
        if not np.allclose(np.abs(R), np.round(np.abs(R)), atol=1e-12):
            raise PetlabValueError("the mirror is not a signed permutation of the tree coordinates")
        self.R = np.round(R)
        self.sigma = np.argmax(np.abs(self.R), axis=0)
        self.sign = self.R[self.sigma, np.arange(pieces.dim)]
        self.mode, self.trans = [], []
        for j, a in enumerate(pieces.agents):
            b = pieces.agents[self.agent[j]]
            qmap = [b.channels.index(self.chan[c]) for c in a.channels]

            def perm(flags, qmap=qmap):
                out = [None] * len(flags)
                for q, f in enumerate(flags):
                    out[qmap[q]] = f
                return tuple(out)

            mindex = {m: k for k, m in enumerate(b.modes)}
            mm = [mindex[(c_, perm(fl))] for (c_, fl) in a.modes]
            tindex = {(v.source, v.target, v.arrived, v.fires, v.delayed): k for k, v in enumerate(b.transitions)}
            self.mode.append(mm)
            self.trans.append([tindex[(mm[v.source], mm[v.target], perm(v.arrived), v.fires, perm(v.delayed))]
                               for v in a.transitions])

    @classmethod
    def of(cls, pieces: AgentPieces):
        """The mirror of the pieces' loop, or None (no such symmetry, or the forms break it)."""
        from .._validate import PetlabValueError
        from .symmetry import mirror

        m = mirror(pieces.loop, same_order=False)
        if m is None:
            return None
        try:
            out = cls(pieces, *m)
        except (PetlabValueError, ValueError, KeyError):
            return None
        return out if max(out.errors().values()) <= 1e-10 else None

    def alpha(self, j: int, alpha: tuple) -> tuple:
        """The image of agent j's incoming arrival pattern among agent π(j)'s incoming channels."""
        a, b = self.pieces.agents[j], self.pieces.agents[self.agent[j]]
        out = [None] * len(alpha)
        for q, c in enumerate(a.incoming):
            out[b.incoming.index(self.chan[c])] = alpha[q]
        return tuple(out)

    def image(self, idx) -> tuple:
        """Positions and signs of the images of the coordinates ``idx``."""
        idx = np.asarray(idx)
        return self.sigma[idx], self.sign[idx]

    def errors(self) -> dict:
        """``F``: ``|RFRᵀ − F|``; ``Q``: the trigger forms; ``rows``: every agent's rows, all relative."""
        st, R = self.pieces, self.R
        F = np.eye(st.dim) + st.Fd
        err_F = float(np.abs(R @ F @ R.T - F).max() / np.abs(F).max())
        err_Q = 0.0
        for i in range(st.N):
            for alpha in st.patterns(i):
                Q, k = st.trigger(i, alpha)
                Q2, k2 = st.trigger(self.agent[i], self.alpha(i, alpha))
                err_Q = max(err_Q, float(np.abs(R @ Q @ R.T - Q2).max() / max(1e-300, np.abs(Q).max())), abs(k - k2))
        err_T = 0.0
        for j in range(st.N):
            for k, v in enumerate(st.agents[j].transitions):
                J, D = st.delta_rows(j, v)
                v2 = st.agents[self.agent[j]].transitions[self.trans[j][k]]
                J2, D2 = st.delta_rows(self.agent[j], v2)
                pos, sg = self.image(st.coords(j, v.target))
                idx2 = list(st.coords(self.agent[j], v2.target))
                order = [idx2.index(p_) for p_ in pos]
                err_T = max(err_T, float(np.abs(sg[:, None] * ((J + D) @ R.T) - (J2 + D2)[order]).max()))
        return {"F": err_F, "Q": err_Q, "rows": err_T}
