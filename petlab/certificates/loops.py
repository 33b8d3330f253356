"""The exact sampled closed loop at the sampling instants: the lifted loop without delays and with messages in flight.

Between two events the scheme is linear: the plant is stepped exactly (eq:agents with the input
of eq:newinputs held over one period, ``x⁺ = Gx + Γu``, ``G = e^{Ah}``), the models follow
``y ← Gy`` (eq:models) and, without delays, every neighbour's model of agent j equals j's own
model ``y_jj`` (eq:yij with zero delay).  So at the sampling instants the closed loop is one
linear map per *transition* (without delays: the set of agents that broadcast at that instant),
and a rule declared with ``quad``/``sqnorm``/``const`` terms over the vectors of
:data:`petlab.strategies.VECTORS` fires where a quadratic form exceeds a constant
(:mod:`petlab.certificates.forms`).

Both loops are kinds of one interface, :class:`Loop`: the coordinates ξ of a simulated run
(:meth:`Loop.trace`), the map of each transition (:meth:`Loop.step_matrix`), the vectors the
trigger uses (:meth:`Loop.vectors`), the state between samples (:meth:`Loop.flow_matrix`,
:meth:`Loop.pair_matrix`) and the check of all of it against the kernel (:meth:`Loop.replay`).

The lifted state without delays
-------------------------------
The trigger at t_μ uses ``z̆_i`` and ``ĕ_i`` (eq:DExiyj), which need the previous instant, so the
lifted state at instant μ is the state *just after the broadcasts of the previous instant*::

    ξ_μ = ( x̃(t_{μ−1}),  e⁺(t_{μ−1}) )

with ``x̃ = (Wᵀ ⊗ I_n) x`` the disagreement (W an orthonormal basis of the complement of 1_N: the
common motion, unstable for the paper's example, drops out) and ``e⁺_i = y_ii(t_{μ−1}⁺) − x_i(t_{μ−1})``
each agent's model error after its reset (0 for an agent that broadcast).  From ξ_μ, in the
kernel's order of operations (:mod:`petlab.simulate`):

* ``z⁺(t_{μ−1}) = (ℒ ⊗ I) x − (𝒜 ⊗ I) e⁺`` and ``u = (I ⊗ c₁F) z⁺`` (eq:newinputs);
* ``x(t_μ) = (I ⊗ G) x + (I ⊗ Γ) u``, ``e(t_μ) = (I ⊗ G) e⁺ − (I ⊗ Γ) u`` (eq:eii, before any reset);
* ``z(t_μ) = (ℒ ⊗ I) x(t_μ) − (𝒜 ⊗ I) e(t_μ)`` (eq:zi);
* ``z̆_i(t_μ⁻) = (I − G) z⁺_i − N_i Γ u_i`` and ``ĕ_i(t_μ⁻) = (I − G) e⁺_i + Γ u_i`` (eq:DExiyj with
  ``y(t_μ⁻) = G y(t_{μ−1})``, the absolute states cancelling);
* the firing set S resets ``e_i`` for i ∈ S: ``ξ_{μ+1} = M_S ξ_μ``.

The initial exchange (every agent broadcasts at t_0) gives ``ξ_1 = (x̃(0), 0)``.  Between samples,
``x(t_{μ−1} + τ) = (I ⊗ e^{Aτ}) x + (I ⊗ Γ(τ)) u`` is linear in ξ_μ too (:meth:`Loop.pair_matrix`), so a
bound on ξ_μ bounds the whole period ``[t_{μ−1}, t_μ]``.

With messages in flight
-----------------------
Every message of agent j reaches its receivers after a delay in a set (:mod:`petlab.certificates.modes`),
and a receiver's model then restarts from the value sent, ``y_ji ← G^p x_j(t_s)`` (eq:yij_prop).  With a
rule whose dead time is at least the longest delay (``Strategy.dead_time``, the same in the kernel) every
message has arrived before its sender's next one is sent, and one discrepancy per *channel* holds all that is
in flight: ``ξ_μ = (x̃, e⁺, d⁺)`` with, for every channel (a sender with ``"same"`` delays; a directed link
j → i with ``"per-neighbour"`` delays), ``d = y_ji − y_jj`` (0 when nothing is in flight).  Both models follow
``y ← Gy``, so ``d ← Gd``; an arrival sets ``d ← 0``; a broadcast of j with a positive delay sets
``d ← e_j(t_μ)`` (the receivers keep the old model, the sender resets its own), with a zero delay ``d ← 0``:

* ``z⁺(t_{μ−1}) = (ℒ ⊗ I) x − (𝒜 ⊗ I) e⁺ − (H ⊗ I) d⁺`` (H: which channel carries j to i,
  weighted by a_ij), ``u = (I ⊗ c₁F) z⁺`` (eq:newinputs);
* ``x(t_μ)``, ``e(t_μ)`` as above, ``d(t_μ⁻) = (I ⊗ G) d⁺``; arrivals R: ``d_c ← 0`` for c ∈ R;
* ``z(t_μ) = (ℒ ⊗ I) x(t_μ) − (𝒜 ⊗ I) e(t_μ) − (H ⊗ I) d(t_μ)`` (eq:zidelay, after the arrivals);
  ``z̆_i``, ``ĕ_i`` as above (eq:DExiyj, eq:curzidelay: the models just after the previous instant);
* the agents S that fire reset ``e_i``; their channels take ``e_i(t_μ)`` (delayed) or 0 (immediate).

Scope: rules whose models are propagated (``Strategy.propagate_models``; with held values the
model error ``x_i(t_k) − x_i(t_μ)`` depends on the common motion, which these coordinates drop).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from itertools import product

import numpy as np

from .._validate import PetlabTypeError, PetlabValueError, as_int, as_scalar
from ..consensus import check_system
from .modes import DelaySet, delay_set

__all__ = ["Loop", "LiftedLoop", "DelayedLoop", "LoopTrace", "Replay", "lifted_loop", "delayed_loop"]


def _complement_basis(N: int) -> np.ndarray:
    """An orthonormal basis W (N × (N−1)) of the complement of 1_N (Helmert-like, from a QR)."""
    M = np.eye(N)[:, : N - 1] - np.full((N, N - 1), 1.0 / N)
    Q, _ = np.linalg.qr(M)
    return Q


def _sampled(system, sampling_period) -> tuple:
    """``h, G, Γ, G − I, c₁F, W`` of a system sampled every h (``G − I = A∫_0^h e^{As} ds`` keeps its digits)."""
    from ..system import c2d_zoh, intersample_matrices

    check_system(system)
    h = as_scalar("sampling_period", sampling_period, low=0, low_open=True)
    if system.N < 2:
        raise PetlabValueError(f"the lifted loop needs at least 2 agents; got N = {system.N}")
    A = system.A
    G, Gam = c2d_zoh(A, system.B, h)
    GmI = A @ intersample_matrices(A, np.eye(A.shape[0]), h)[1]
    return h, G, Gam, GmI, system.c1 * system.F, _complement_basis(system.N)


@dataclass(frozen=True)
class LoopTrace:
    """A simulated run in the lifted coordinates (:meth:`Loop.trace`).

    Attributes
    ----------
    xi : (K, dim) ndarray
        ``ξ_μ`` for μ = 1 … K.
    modes : list
        The mode at each μ (without delays: None; with delays: per-agent ``(clock, in-flight flags)``).
    transitions : list of tuple
        The transition taken at each μ, as the arguments of :meth:`Loop.step_matrix` (the last one: only
        what was recorded).
    fired : (K, N) bool ndarray
        Which agents broadcast at each μ.
    """

    xi: np.ndarray
    modes: list
    transitions: list
    fired: np.ndarray


@dataclass(frozen=True)
class Replay:
    """A run of the kernel replayed on a lifted loop (:meth:`Loop.replay`): how far the loop is from the kernel.

    Attributes
    ----------
    steps : int
        Instants compared (one step each).
    step_error : float
        Largest ``|ξ_{μ+1} − M_t ξ_μ| / max|ξ|`` over the run (rounding: below 1e-10).
    decisions : int
        Firing decisions of free agents compared with the rule's quadratic forms (0 without forms).
    disagreements : int
        Decisions where ``ξᵀQ_iξ > κ_i`` and the kernel differ.
    broadcasts : int
        Broadcasts in the run after the initial exchange.
    arrivals : int
        Messages that arrived after a positive delay (0 without delays).
    """

    steps: int
    step_error: float
    decisions: int
    disagreements: int
    broadcasts: int
    arrivals: int = 0

    @property
    def agrees(self) -> bool:
        """Every step is the lifted map (to 1e-10) and every decision the sign of the forms."""
        return self.step_error < 1e-10 and self.disagreements == 0


@dataclass(frozen=True, eq=False)
class Loop:
    """The sampled closed loop on a lifted state ξ: what the two kinds (:class:`LiftedLoop`, :class:`DelayedLoop`) share.

    Attributes
    ----------
    system : MultiAgentSystem
        The design.
    h : float
        Sampling period.
    G, Gamma : ndarray
        ``e^{Ah}`` and ``∫_0^h e^{As} ds B`` (:func:`petlab.system.c2d_zoh`).
    GmI : ndarray
        ``G − I`` computed as ``A∫_0^h e^{As} ds`` (no cancellation).
    K : (m, n) ndarray
        ``c₁F`` (eq:newinputs).
    W : (N, N − 1) ndarray
        Orthonormal basis of the complement of 1_N.
    x_prev, u_prev : ndarray
        ``x(t_{μ−1})`` without its common part and ``u(t_{μ−1})`` as matrices times ξ_μ.
    """

    system: object
    h: float
    G: np.ndarray
    Gamma: np.ndarray
    GmI: np.ndarray
    K: np.ndarray
    W: np.ndarray
    x_prev: np.ndarray
    u_prev: np.ndarray

    #: The channels that carry messages in flight (none without delays).
    channels = ()

    @property
    def N(self) -> int:
        """Number of agents."""
        return self.system.N

    @property
    def n(self) -> int:
        """State dimension of an agent."""
        return self.system.n

    @property
    def nx(self) -> int:
        """Size of the disagreement block x̃, ``(N − 1) n``."""
        return (self.N - 1) * self.n

    @property
    def C(self) -> int:
        """Number of channels."""
        return len(self.channels)

    @property
    def dim(self) -> int:
        """``(N − 1)n + Nn + Cn``, the dimension of ξ."""
        return self.x_prev.shape[1]

    @cached_property
    def _flows(self) -> dict:
        return {}

    def flow_matrix(self, tau: float = 0.0) -> np.ndarray:
        """``x(t_{μ−1} + τ)`` without its common part, as a matrix times ξ_μ (exact flow of eq:agents).

        Parameters
        ----------
        tau : float
            Time since t_{μ−1}, in ``[0, h]``.

        Returns
        -------
        (Nn, dim) ndarray
        """
        from ..system import intersample_matrices

        tau = as_scalar("tau", tau, low=0, high=self.h * (1 + 1e-12))
        if tau not in self._flows:
            Phi, Gt = intersample_matrices(self.system.A, self.system.B, tau)
            I_N = np.eye(self.N)
            self._flows[tau] = np.kron(I_N, Phi) @ self.x_prev + np.kron(I_N, Gt) @ self.u_prev
        return self._flows[tau]

    def pair_matrix(self, i: int, j: int, tau: float = 0.0) -> np.ndarray:
        """``C_ij(τ)``: ``x_i − x_j`` at ``t_{μ−1} + τ`` as a matrix times ξ_μ (exact flow of eq:agents).

        Parameters
        ----------
        i, j : int
            Agents, 0-based.
        tau : float
            Time since t_{μ−1}, in ``[0, h]``.

        Returns
        -------
        (n, dim) ndarray
        """
        F = self.flow_matrix(tau)
        n = self.n
        return F[i * n:(i + 1) * n] - F[j * n:(j + 1) * n]

    @cached_property
    def pair_matrices(self) -> list:
        """``(i, j, C_ij)`` for every pair i < j at τ = 0 (what bounds V from below: ``P ⪰ C_ijᵀC_ij``)."""
        return [(i, j, self.pair_matrix(i, j, 0.0)) for i in range(self.N) for j in range(i + 1, self.N)]

    @cached_property
    def spanning_tree(self) -> tuple:
        """A BFS spanning tree of the graph from agent 1: ``(edges, T_x)``.

        ``edges[k] = (parent, v)`` in BFS order, and ``T_x`` the ((N − 1)n, (N − 1)n) matrix of
        ``x̂ = T_x x̃``: the differences ``x_parent − x_v`` along the edges (an invertible change of the
        disagreement coordinates; on a path, the consecutive differences).

        Returns
        -------
        (list of (int, int), ndarray)
        """
        N, n = self.N, self.n
        Adj = self.system.graph.adjacency
        order, parent, queue = [0], {0: None}, [0]
        while queue:
            v = queue.pop(0)
            for w in np.flatnonzero(Adj[v]):
                if int(w) not in parent:
                    parent[int(w)] = v
                    order.append(int(w))
                    queue.append(int(w))
        edges = [(parent[v], v) for v in order[1:]]
        Dt = np.zeros((N - 1, N))
        for k, (p_, v_) in enumerate(edges):
            Dt[k, p_], Dt[k, v_] = 1.0, -1.0
        return edges, np.kron(Dt @ self.W, np.eye(n))

    def firing_sets(self) -> list:
        """All 2^N firing sets, as tuples of N bools (the empty set first, every agent last).

        Returns
        -------
        list of tuple of bool
        """
        return [tuple(bool(v) for v in reversed(bits)) for bits in product((False, True), repeat=self.N)]

    def _disagreement_and_errors(self, x_prev, y_self_post) -> np.ndarray:
        """``(x̃, e⁺)`` from the states ``x(t_{μ−1})`` and the own models after the broadcasts of t_{μ−1}."""
        x = np.asarray(x_prev, dtype=float)
        y = np.asarray(y_self_post, dtype=float)
        if x.shape[-2:] != (self.N, self.n) or y.shape != x.shape:
            raise PetlabValueError(f"x_prev and y_self_post must have shape (..., {self.N}, {self.n}); got "
                                   f"{x.shape} and {y.shape}")
        xt = np.einsum("ka,...kb->...ab", self.W, x).reshape(*x.shape[:-2], self.nx)
        e = (y - x).reshape(*x.shape[:-2], self.N * self.n)
        return np.concatenate([xt, e], axis=-1)

    @staticmethod
    def _recorded(result):
        """The run, checked: a :func:`petlab.simulate` result with ``record="full"`` and ``record_models=True``."""
        from ..results import SimulationResult

        if not isinstance(result, SimulationResult):
            raise PetlabTypeError(f"result must be a petlab.SimulationResult; got {type(result).__name__}")
        if result.y_self is None or result.y_neighbors is None or result.x is None:
            raise PetlabValueError("result must be a petlab.simulate run with record='full' and record_models=True")
        return result

    def step_matrix(self, *transition) -> np.ndarray:
        """The map ``ξ_{μ+1} = M ξ_μ`` of one transition (the arguments of :meth:`step_delta`).

        Parameters
        ----------
        *transition
            Without delays: the firing set; with delays: arrivals, firing set, delayed channels.

        Returns
        -------
        (dim, dim) ndarray
        """
        return np.eye(self.dim) + self.step_delta(*transition)

    def step_delta(self, *transition) -> np.ndarray:
        """``M − I`` of one transition (O(h) except in the rows that reset).

        Parameters
        ----------
        *transition
            As :meth:`step_matrix`.

        Returns
        -------
        (dim, dim) ndarray
        """
        raise NotImplementedError

    def vectors(self, arrived=None) -> dict:
        """``e``, ``z``, ``z_breve``, ``e_breve`` at t_μ (eq:eii, eq:zi, eq:DExiyj) as matrices times ξ_μ.

        Parameters
        ----------
        arrived : sequence of C bool, optional
            With delays: the channels whose message arrives at t_μ (default none).

        Returns
        -------
        dict of str to (Nn, dim) ndarray
            Agent i's rows are ``i n … (i+1) n − 1``.
        """
        raise NotImplementedError

    def trace(self, result) -> LoopTrace:
        """A simulated run in the lifted coordinates, with its modes and transitions.

        Parameters
        ----------
        result : SimulationResult
            A run of :func:`petlab.simulate` with ``record="full"`` and ``record_models=True``.

        Returns
        -------
        LoopTrace
        """
        raise NotImplementedError

    def replay(self, result, forms=None) -> Replay:
        """Replay a kernel run on the lifted loop: every step against the map of its transition.

        With ``forms`` (from :func:`petlab.certificates.trigger_forms`; with delays, from
        :func:`petlab.certificates.delayed_trigger_forms`) every firing decision of a free agent is compared
        with the sign of ``ξᵀQ_iξ − κ_i`` too.

        Parameters
        ----------
        result : SimulationResult
            A run with ``record="full"`` and ``record_models=True``.
        forms : TriggerForms or dict, optional
            The rule's forms; with delays, one per set of arrivals (a dict keyed by tuples of bool).

        Returns
        -------
        Replay
        """
        tr = self.trace(result)
        xi = tr.xi
        err = 0.0
        for k in range(len(xi) - 1):
            err = max(err, float(np.abs(self.step_matrix(*tr.transitions[k]) @ xi[k] - xi[k + 1]).max()))
        err /= float(np.abs(xi).max())
        decisions = wrong = 0
        if forms is not None:
            for k in range(len(xi)):
                f = forms[tuple(bool(a) for a in tr.transitions[k][0])] if isinstance(forms, dict) else forms
                free = self._free(tr.modes[k])
                fires = f.fires(xi[k])
                decisions += int(free.sum())
                wrong += int(np.sum(free & (fires != tr.fired[k])))
        arrivals = sum(int(np.sum(t[0])) for t in tr.transitions) if self.C else 0
        return Replay(steps=len(xi) - 1, step_error=err, decisions=decisions, disagreements=wrong,
                      broadcasts=int(np.asarray(result.triggered)[1:].sum()), arrivals=arrivals)

    def _free(self, mode) -> np.ndarray:
        """The agents past their dead time in a mode (every agent without delays)."""
        return np.ones(self.N, dtype=bool)

    def channel_permutation(self, agents, *, same_order: bool = True) -> list | None:
        """The channels' order under a relabelling of the agents (None when it does not map channels to channels).

        Parameters
        ----------
        agents : sequence of int
            ``agents[j]``: the new label of agent j.
        same_order : bool
            Also ask that every agent's own channels keep their order (what the per-mode storages of
            :class:`~petlab.certificates.Delayed` index their flags by); the decomposed kind maps the flags itself.

        Returns
        -------
        list of int or None
        """
        return []


@dataclass(frozen=True, eq=False)
class LiftedLoop(Loop):
    """The sampled closed loop without delays, ``ξ_μ = (x̃(t_{μ−1}), e⁺(t_{μ−1}))`` (module notes).

    Built by :func:`lifted_loop` (eq:agents, eq:models, eq:newinputs, eq:eii, eq:zi, eq:DExiyj).
    Every vector the trigger uses at t_μ is a matrix times ξ_μ (:meth:`vectors`), and every firing
    set S has its map ``ξ_{μ+1} = M_S ξ_μ`` (:meth:`step_matrix`).

    Attributes
    ----------
    system, h, G, Gamma, GmI, K, W, x_prev, u_prev
        As :class:`Loop`.
    x_now, e_post : ndarray
        ``x(t_μ)`` without its common part and ``e⁺(t_{μ−1})`` as matrices times ξ_μ.
    trigger_vectors : dict of str to (Nn, dim) ndarray
        ``e``, ``z``, ``z_breve``, ``e_breve`` at t_μ (:meth:`vectors`).
    """

    x_now: np.ndarray = None
    e_post: np.ndarray = None
    trigger_vectors: dict = None

    @cached_property
    def _delta_parts(self) -> tuple:
        """``M_S − I`` without the reset (the common part) and the reset rows, accurate to O(h)."""
        N, n = self.N, self.n
        Wn = np.kron(self.W, np.eye(n))
        dx = np.kron(np.eye(N), self.GmI) @ self.x_prev + np.kron(np.eye(N), self.Gamma) @ self.u_prev
        top = Wn.T @ dx  # x̃(t_μ) − x̃(t_{μ−1}), formed as an O(h) difference (no cancellation)
        bottom = np.kron(np.eye(N), self.GmI) @ self.e_post - np.kron(np.eye(N), self.Gamma) @ self.u_prev
        return top, bottom  # bottom: e(t_μ) − e⁺(t_{μ−1}), O(h)

    def step_delta(self, fired) -> np.ndarray:
        # ``M_S − I`` for the firing set ``fired`` (O(h) except in the rows of the agents that reset).
        s = np.asarray(fired, dtype=bool).ravel()
        if s.shape != (self.N,):
            raise PetlabValueError(f"fired must give one truth value per agent ({self.N}); got {np.shape(fired)}")
        top, bottom = self._delta_parts
        bottom = bottom.copy()
        for i in np.flatnonzero(s):
            rows = slice(i * self.n, (i + 1) * self.n)
            bottom[rows] = -self.e_post[rows]  # e_i ← 0: the change is −e⁺_i(t_{μ−1})
        return np.vstack([top, bottom])

    def vectors(self, arrived=None) -> dict:
        # ``e``, ``z``, ``z_breve``, ``e_breve`` at t_μ as matrices times ξ_μ (no messages in flight).
        if arrived is not None and len(arrived):
            raise PetlabValueError("arrived: the loop without delays has no channels")
        return self.trigger_vectors

    def coordinates(self, x_prev, y_self_post) -> np.ndarray:
        """ξ_μ from the states ``x(t_{μ−1})`` and the own models just after the broadcasts of t_{μ−1}.

        Parameters
        ----------
        x_prev : (..., N, n) array_like
            ``x(t_{μ−1})``.
        y_self_post : (..., N, n) array_like
            ``y_ii(t_{μ−1}⁺)`` (what :func:`petlab.simulate` records as ``y_self`` at μ − 1).

        Returns
        -------
        (..., dim) ndarray
        """
        return self._disagreement_and_errors(x_prev, y_self_post)

    def trace(self, result) -> LoopTrace:
        # A simulated run in the lifted coordinates: ξ_μ and the firing set at every instant.
        result = self._recorded(result)
        xi = self.coordinates(result.x[:-1], result.y_self[:-1])
        fired = np.asarray(result.triggered, dtype=bool)[1:len(xi) + 1]
        return LoopTrace(xi=xi, modes=[None] * len(xi), transitions=[(f,) for f in fired], fired=fired)


def lifted_loop(system, sampling_period: float) -> LiftedLoop:
    """The lifted closed loop of ``system`` sampled every ``sampling_period`` (no delays).

    Parameters
    ----------
    system : MultiAgentSystem
        The design (A, B, graph, P, c); ``u_i = c₁F Σ_j a_ij (x_i − y_ji)`` (eq:newinputs).
    sampling_period : float
        h > 0.

    Returns
    -------
    LiftedLoop

    Examples
    --------
    >>> import petlab
    >>> loop = petlab.certificates.lifted_loop(petlab.load_paper_example().system(), 0.002)
    >>> loop.dim, len(loop.firing_sets())
    (14, 16)
    """
    h, G, Gam, GmI, K, W = _sampled(system, sampling_period)
    N, n = system.N, system.n
    L = system.graph.laplacian
    Adj = system.graph.adjacency
    deg = np.diag(L)
    I_n = np.eye(n)
    nx, ne = (N - 1) * n, N * n
    x_prev = np.hstack([np.kron(W, I_n), np.zeros((ne, ne))])
    e_post = np.hstack([np.zeros((ne, nx)), np.eye(ne)])
    z_post = np.kron(L, I_n) @ x_prev - np.kron(Adj, I_n) @ e_post  # z⁺(t_{μ−1}), after the broadcasts
    u_prev = np.kron(np.eye(N), K) @ z_post  # eq:newinputs
    # x(t_μ) − x(t_{μ−1}) = (I ⊗ (G − I)) x + (I ⊗ Γ) u: formed as an O(h) difference, then added
    dx = np.kron(np.eye(N), GmI) @ x_prev + np.kron(np.eye(N), Gam) @ u_prev
    x_now = x_prev + dx
    e_now = np.kron(np.eye(N), G) @ e_post - np.kron(np.eye(N), Gam) @ u_prev  # eq:eii with y ← Gy (eq:models)
    z_now = np.kron(L, I_n) @ x_now - np.kron(Adj, I_n) @ e_now  # eq:zi, y_ji = y_jj without delays
    ImG = -GmI
    z_breve = np.kron(np.eye(N), ImG) @ z_post - np.kron(np.diag(deg), Gam) @ u_prev  # eq:DExiyj
    e_breve = np.kron(np.eye(N), ImG) @ e_post + np.kron(np.eye(N), Gam) @ u_prev  # eq:DExiyj
    vectors = {"e": e_now, "z": z_now, "z_breve": z_breve, "e_breve": e_breve}
    return LiftedLoop(system=system, h=h, G=G, Gamma=Gam, GmI=GmI, K=K, W=W, x_prev=x_prev, u_prev=u_prev,
                      x_now=x_now, e_post=e_post, trigger_vectors=vectors)


@dataclass(frozen=True, eq=False)
class DelayedLoop(Loop):
    """The sampled loop with messages in flight, ``ξ = (x̃, e⁺, d⁺)`` (module notes), for one delay set.

    Attributes
    ----------
    system, h, G, Gamma, GmI, K, W, x_prev, u_prev
        As :class:`Loop` (``x_prev`` and ``u_prev`` on the whole ξ, channels included).
    delays : DelaySet
        The delays covered.
    dead_time : int
        D ≥ p_max: the rule's dead time (an agent fires only at clock D).
    channels : tuple of (sender, receivers)
        One per sender ("same") or per directed link ("per-neighbour"); 0-based agents.
    H : (N, C) ndarray
        ``H[i, c] = a_ij`` when channel c carries j to i.
    blocks : dict of str to ndarray
        ``x(t_{μ−1})`` (X), ``e⁺`` (E), ``d⁺`` (D), ``z⁺`` (zp), ``u``, their one-step changes (dx, de, dd)
        and ``z̆``, ``ĕ`` (zb, eb), as matrices times ξ.
    """

    delays: DelaySet = None
    dead_time: int = 0
    channels: tuple = ()
    H: np.ndarray = None
    blocks: dict = None

    def _rows(self, c: int) -> slice:
        return slice(c * self.n, (c + 1) * self.n)

    def vectors(self, arrived=None) -> dict:
        # ``e``, ``z``, ``z_breve``, ``e_breve`` at t_μ (after the arrivals ``arrived``) as matrices times ξ_μ.
        k = self.blocks
        n = self.n
        x_now = k["X"] + k["dx"]
        e_now = k["E"] + k["de"]
        d_now = k["D"] + k["dd"]
        for c in np.flatnonzero(np.zeros(self.C, dtype=bool) if arrived is None else np.asarray(arrived, dtype=bool)):
            d_now[self._rows(c)] = 0.0
        L, Adj = self.system.graph.laplacian, self.system.graph.adjacency
        z = np.kron(L, np.eye(n)) @ x_now - np.kron(Adj, np.eye(n)) @ e_now - np.kron(self.H, np.eye(n)) @ d_now
        return {"e": e_now, "z": z, "z_breve": k["zb"], "e_breve": k["eb"]}

    def step_delta(self, arrived, fired, delayed) -> np.ndarray:
        # ``M − I`` of one instant on the full ξ: arrivals, broadcasts of ``fired``, ``delayed`` channels.
        k = self.blocks
        n = self.n
        Wn = np.kron(self.W, np.eye(n))
        top = Wn.T @ k["dx"]
        de = k["de"].copy()
        e_now = k["E"] + k["de"]
        for i in np.flatnonzero(np.asarray(fired, dtype=bool)):
            de[i * n:(i + 1) * n] = -k["E"][i * n:(i + 1) * n]
        dd = k["dd"].copy()
        arrived = np.asarray(arrived, dtype=bool)
        delayed = np.asarray(delayed, dtype=bool)
        fired = np.asarray(fired, dtype=bool)
        for c, (j, _) in enumerate(self.channels):
            r = self._rows(c)
            if fired[j]:
                dd[r] = (e_now[j * n:(j + 1) * n] if delayed[c] else 0.0) - k["D"][r]
            elif arrived[c]:
                dd[r] = -k["D"][r]
        return np.vstack([top, de, dd])

    @cached_property
    def flow_delta(self) -> np.ndarray:
        """``F − I``: :meth:`step_delta` with no arrival, no broadcast and nothing delayed (the plant, the input held
        and the models ``y ← Gy``; every transition is this flow followed by the agents' resets).

        Returns
        -------
        (dim, dim) ndarray
        """
        none = np.zeros(self.C, dtype=bool)
        return self.step_delta(none, np.zeros(self.N, dtype=bool), none)

    def agent_rows(self, agent: int, transition) -> tuple:
        """Agent j's rows of ``M_t − I`` (its model error e_j and the lags of its channels), for its part of a transition.

        They depend on the agent's own arrivals, broadcast and delays only: the map of a transition of the
        network is the flow ``F`` followed by every agent's reset on its own rows (``M_t = R_t F``), which is what
        the decomposed certificate (:mod:`petlab.certificates.decomposed`) rests on.  Read from
        :meth:`step_delta` (the one definition of the map), with the other agents doing nothing.

        Parameters
        ----------
        agent : int
            0-based.
        transition : LocalTransition
            The agent's part (:func:`petlab.certificates.modes.agent_modes`).

        Returns
        -------
        rows : dict
            ``"e"`` → the (n, dim) rows of e_j, and each of its channels c → the (n, dim) rows of d_c.
        """
        arrived = np.zeros(self.C, dtype=bool)
        delayed = np.zeros(self.C, dtype=bool)
        fired = np.zeros(self.N, dtype=bool)
        own = [c for c, (s_, _) in enumerate(self.channels) if s_ == agent]
        for q, c in enumerate(own):
            arrived[c], delayed[c] = transition.arrived[q], transition.delayed[q]
        fired[agent] = transition.fires
        D = self.step_delta(arrived, fired, delayed)
        n, core = self.n, self.nx + self.N * self.n
        out = {"e": D[self.nx + agent * n:self.nx + (agent + 1) * n]}
        for c in own:
            out[c] = D[core + c * n:core + (c + 1) * n]
        return out

    def coordinates(self, x_prev, y_self_post, y_links_post) -> np.ndarray:
        """ξ_μ from ``x(t_{μ−1})``, the own models and the receivers' models just after the broadcasts of t_{μ−1}.

        Parameters
        ----------
        x_prev, y_self_post : (..., N, n) array_like
            As :meth:`LiftedLoop.coordinates`.
        y_links_post : (..., E2, n) array_like
            Every link's model (:func:`petlab.simulate` ``y_neighbors``, the links in the order of
            ``graph.directed_edges``: receiver i's model of sender j).

        Returns
        -------
        (..., dim) ndarray
        """
        from ..links import Links

        base = self._disagreement_and_errors(x_prev, y_self_post)
        links = Links.of(self.system.graph)
        ys = np.asarray(y_self_post, dtype=float)
        yl = np.asarray(y_links_post, dtype=float)
        d = np.zeros(ys.shape[:-2] + (self.C, self.n))
        for c, (j, recv) in enumerate(self.channels):
            i = recv[0]
            link = int(np.flatnonzero((links.snd == j) & (links.rcv == i))[0])
            d[..., c, :] = yl[..., link, :] - ys[..., j, :]
        return np.concatenate([base, d.reshape(ys.shape[:-2] + (self.C * self.n,))], axis=-1)

    def trace(self, result) -> LoopTrace:
        # The lifted states, modes and transitions of a simulated run (:func:`petlab.simulate`).
        result = self._recorded(result)
        N, C, D = self.N, self.C, self.dead_time
        K = result.x.shape[0] - 1
        xi = self.coordinates(result.x[:-1], result.y_self[:-1], result.y_neighbors[:-1])
        msg = result.messages
        snd = np.asarray(msg["sender"]) - (1 if np.asarray(msg["sender"]).min(initial=1) >= 1 else 0)
        rcv = np.asarray(msg["receiver"]) - (1 if np.asarray(msg["receiver"]).min(initial=1) >= 1 else 0)
        sent, p, arr = (np.asarray(msg[k]) for k in ("event_step", "delay_steps", "arrival_step"))
        chan_of = {(j, i): c for c, (j, recv) in enumerate(self.channels) for i in recv}
        first = {c: recv[0] for c, (_, recv) in enumerate(self.channels)}
        inflight = np.zeros((K + 2, C), dtype=bool)
        arrived = np.zeros((K + 1, C), dtype=bool)
        delayed = np.zeros((K + 1, C), dtype=bool)
        for s_, r_, e_, p_, a_ in zip(snd, rcv, sent, p, arr):
            c = chan_of[(int(s_), int(r_))]
            if int(r_) != first[c] or e_ == 0 or p_ <= 0 or a_ < 0:
                continue
            inflight[e_ + 1:a_ + 1, c] = True  # at the instants after the broadcast, up to its arrival
            if a_ <= K:
                arrived[a_, c] = True
            delayed[e_, c] = True
        trig = np.asarray(result.triggered, dtype=bool)
        last = np.zeros(N, dtype=int)
        modes = []
        own = {j: [c for c, (s_, _) in enumerate(self.channels) if s_ == j] for j in range(N)}
        for mu in range(1, K + 1):
            modes.append(tuple((int(min(mu - last[j], D)), tuple(bool(inflight[mu, c]) for c in own[j]))
                               for j in range(N)))
            last[trig[mu]] = mu
        fired = trig[1:K + 1]
        return LoopTrace(xi=xi, modes=modes, fired=fired,
                         transitions=[(arrived[mu], trig[mu], delayed[mu]) for mu in range(1, K + 1)])

    def _free(self, mode) -> np.ndarray:
        return np.array([c >= self.dead_time for c, _ in mode])

    def channel_permutation(self, agents, *, same_order: bool = True) -> list | None:
        # The channels' order under a relabelling of the agents (with ``same_order``: None with per-neighbour delays
        # and N > 2, where a middle agent's two channels swap).
        if same_order and self.delays.mode != "same" and self.N > 2:
            return None
        where = {(j, tuple(sorted(recv))): c for c, (j, recv) in enumerate(self.channels)}
        try:
            return [where[(agents[j], tuple(sorted(agents[r] for r in recv)))] for (j, recv) in self.channels]
        except KeyError:
            return None


def delayed_loop(system, sampling_period: float, delays, *, dead_time: int | None = None,
                 mode: str | None = None) -> DelayedLoop:
    """The lifted loop with messages in flight for the delay set ``delays`` (:func:`petlab.certificates.delay_set`).

    Parameters
    ----------
    system : MultiAgentSystem
        The design.
    sampling_period : float
        h.
    delays : float, (float, float), DelayModel or DelaySet
        The delays covered.
    dead_time : int, optional
        The rule's dead time D ≥ p_max (default p_max).
    mode : {"same", "per-neighbour"}, optional
        As :func:`petlab.certificates.delay_set`.

    Returns
    -------
    DelayedLoop
        Its channels, blocks and delay set.

    Examples
    --------
    >>> import petlab
    >>> from petlab.certificates import delayed_loop
    >>> s = petlab.load_paper_example().system()
    >>> loop = delayed_loop(s, 0.002, 0.014)
    >>> loop.delays.p_max, loop.C, loop.dim
    (7, 4, 22)
    """
    h, G, Gam, GmI, K, W = _sampled(system, sampling_period)
    ds = delay_set(delays, h, mode)
    D = ds.p_max if dead_time is None else as_int("dead_time", dead_time, low=ds.p_max)
    N, n = system.N, system.n
    Adj = system.graph.adjacency
    chans = []
    for j in range(N):
        recv = [i for i in range(N) if Adj[i, j] != 0]
        if not recv:
            continue
        if ds.mode == "same":
            chans.append((j, tuple(recv)))
        else:
            chans.extend((j, (i,)) for i in recv)
    C = len(chans)
    H = np.zeros((N, C))
    for c, (j, recv) in enumerate(chans):
        for i in recv:
            H[i, c] = Adj[i, j]
    nx, ne, nd = (N - 1) * n, N * n, C * n
    I_N, I_n = np.eye(N), np.eye(n)
    X = np.hstack([np.kron(W, I_n), np.zeros((ne, ne + nd))])
    E = np.hstack([np.zeros((ne, nx)), np.eye(ne), np.zeros((ne, nd))])
    Dm = np.hstack([np.zeros((nd, nx + ne)), np.eye(nd)])
    L = system.graph.laplacian
    zp = np.kron(L, I_n) @ X - np.kron(Adj, I_n) @ E - np.kron(H, I_n) @ Dm  # z⁺(t_{μ−1})
    u = np.kron(I_N, K) @ zp  # eq:newinputs
    dx = np.kron(I_N, GmI) @ X + np.kron(I_N, Gam) @ u  # x(t_μ) − x(t_{μ−1}), O(h)
    de = np.kron(I_N, GmI) @ E - np.kron(I_N, Gam) @ u  # e(t_μ) − e⁺(t_{μ−1})
    dd = np.kron(np.eye(C), GmI) @ Dm  # d(t_μ⁻) − d⁺(t_{μ−1})
    deg = np.diag(L)
    ImG = -GmI
    zb = np.kron(I_N, ImG) @ zp - np.kron(np.diag(deg), Gam) @ u  # eq:DExiyj
    eb = np.kron(I_N, ImG) @ E + np.kron(I_N, Gam) @ u
    blocks = dict(X=X, E=E, D=Dm, zp=zp, u=u, dx=dx, de=de, dd=dd, zb=zb, eb=eb)
    return DelayedLoop(system=system, h=h, G=G, Gamma=Gam, GmI=GmI, K=K, W=W, x_prev=X, u_prev=u, delays=ds,
                       dead_time=D, channels=tuple(chans), H=H, blocks=blocks)
