"""Certificates with communication delays: the lifted loop with messages in flight, and clock-dependent storage.

Theorem 3's setting: every message of agent j reaches its receivers ``p`` sampling periods after it
was sent, ``p`` in a given set ``{p_min, …, p_max}`` that may change from message to message
(``"same"``: one delay per broadcast for every receiver; ``"per-neighbour"``: one per receiver),
and a receiver's model then restarts from the value sent, ``y_ji ← G^p x_j(t_s)`` (eq:yij_prop).

The rule's dead time
--------------------
An agent of the paper's rules may broadcast again while its previous message is in flight; then
up to p messages per sender would be part of the state.  The certificate asks instead for a rule
with a dead time of at least p_max steps (``Strategy.dead_time``,
:func:`petlab.strategies.with_dead_time`): an agent does not broadcast within ``dead_time`` steps of
its last broadcast, in the kernel (:mod:`petlab.simulate`) exactly as here.  Then every message has
arrived before its sender's next one is sent (arrivals come before broadcasts at an instant), and
one discrepancy per *channel* holds all that is in flight.  A deviation from the paper (its rules
have none), which the report lists.

The lifted state
----------------
``ξ_μ = (x̃(t_{μ−1}), e⁺(t_{μ−1}), d⁺(t_{μ−1}))`` as in :mod:`petlab.lifted`, plus for every channel
(a sender with ``"same"`` delays; a directed link j → i with ``"per-neighbour"`` delays)
``d = y_ji − y_jj``: how far the receivers' model of j lags behind j's own model (0 when nothing is
in flight).  Both models follow ``y ← Gy`` (eq:models), so ``d ← Gd``; an arrival sets ``d ← 0``;
a broadcast of j with a positive delay sets ``d ← e_j(t_μ)`` (the receivers keep the old model,
the sender resets its own), with a zero delay ``d ← 0``.  From ξ_μ, in the kernel's order:

* ``z⁺(t_{μ−1}) = (ℒ ⊗ I) x − (𝒜 ⊗ I) e⁺ − (H ⊗ I) d⁺`` (H: which channel carries j to i,
  weighted by a_ij), ``u = (I ⊗ c₁F) z⁺`` (eq:newinputs);
* ``x(t_μ) = (I ⊗ G) x + (I ⊗ Γ) u``, ``e(t_μ) = (I ⊗ G) e⁺ − (I ⊗ Γ) u``, ``d(t_μ⁻) = (I ⊗ G) d⁺``;
* arrivals R: ``d_c ← 0`` for c ∈ R;
* ``z(t_μ) = (ℒ ⊗ I) x(t_μ) − (𝒜 ⊗ I) e(t_μ) − (H ⊗ I) d(t_μ)`` (eq:zidelay, after the arrivals);
  ``z̆_i = (I − G) z⁺_i − N_i Γ u_i`` and ``ĕ_i = (I − G) e⁺_i + Γ u_i`` (eq:DExiyj, eq:curzidelay:
  the models just after the previous instant, as the kernel forms them);
* the agents S that fire reset ``e_i``; their channels take ``e_i(t_μ)`` (delayed) or 0 (immediate).

The modes and the storage
-------------------------
Which channels are in flight and how long ago each agent broadcast (its clock, counted up to the
dead time D) is the discrete part of the state: agent j's *mode* is ``(c_j, in flight?)`` with
``c_j ∈ {1, …, D}`` (D: free to fire).  A message in flight at clock c may arrive when
``p_min ≤ c ≤ p_max`` and must when ``c = p_max``; an agent fires only at ``c = D``.  The modes of
the agents evolve independently, so the reachable modes are the product of each agent's
reachable modes, from the initial exchange (every clock 1, nothing in flight).  The storage is
``V_m(ξ) = ξᵀP_mξ`` with one P per mode on the coordinates the mode has (the channels in flight),
and for every transition t: m → m′ (arrivals, firing set, which messages are delayed) the
S-procedure LMI, with one multiplier per *free* agent (agents in their dead time have no trigger)::

    A_tᵀP_{m′}A_t − λP_m + Σ_{i free, fires} τ_{t,i} Q_i^R − Σ_{i free, does not} τ_{t,i} Q_i^R ⪯ 0,
    c ≥ Σ_{i free, does not} τ_{t,i} κ_i − Σ_{i free, fires} τ_{t,i} κ_i,

(``A_t = T_{m′}ᵀ M_t T_m``; Q^R: the trigger with the arrivals R), so that
``V_{m_{μ+1}}(ξ_{μ+1}) ≤ λ V_{m_μ}(ξ_μ) + c`` along every delay sequence of the set.  The clock in
the mode reaches every coordinate, the model errors of the agents in flight included (a storage
that depends on the clocks only through the discrepancies cannot work: when every agent has just
fired no trigger applies, and the never-firing map of the paper's example has spectral radius
1.00025 > 1).  The LMIs are written as in :mod:`petlab.certify` (divided by h, with
``Δ_t = A_t − J_t``, J the selection of the coordinates both modes have) and re-checked in floating
point by :func:`verify_delayed`.

Size: agent j has about ``2D`` modes and ``3D`` transitions, so N agents about ``(2D)^N`` storages and
``(3D)^N`` LMIs (:func:`problem_size`): N = 2 with p = 7 is 196 storages and 576 LMIs; the paper's
example (N = 4, p = 7) is 38 416 storages and 331 776 LMIs of size up to 22, far out of reach here.
"""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass, field
from functools import cached_property
from itertools import product

import numpy as np

from ._validate import PetlabTypeError, PetlabValueError, as_choice, as_int, as_scalar

__all__ = ["DelaySet", "delay_set", "DelayedLoop", "delayed_loop", "DelayedCertificate", "certify_delayed",
           "verify_delayed", "attack_delayed", "storage_trace", "problem_size", "MAX_LMIS"]

#: Largest number of LMIs :func:`certify_delayed` builds (beyond: refused, with the count).
MAX_LMIS = 20000


@dataclass(frozen=True)
class DelaySet:
    """Every delay sequence with delays in ``{p_min, …, p_max}`` sampling periods.

    Attributes
    ----------
    p_min, p_max : int
        Shortest and longest delay in steps (``p = ⌈d/h⌉``, Section V).
    mode : {"same", "per-neighbour"}
        One delay per broadcast, or one per (broadcast, receiver).
    """

    p_min: int
    p_max: int
    mode: str = "same"

    def describe(self) -> dict:
        """The set as plain data.

        Returns
        -------
        dict
            ``p_min``, ``p_max``, ``mode``.
        """
        return {"p_min": self.p_min, "p_max": self.p_max, "mode": self.mode}


def delay_set(delays, sampling_period: float, mode: str | None = None) -> DelaySet:
    """The delay set a certificate covers, from what a user gives.

    Parameters
    ----------
    delays : float, (float, float) or DelayModel
        d: every delay in [0, d] seconds (Theorem 3's setting); ``(d_min, d_max)``; or a delay model
        of :mod:`petlab.delays` with a finite largest delay (a FixedDelay or RandomDelay: its
        smallest and largest value; another model: [0, its largest]).
    sampling_period : float
        h > 0.
    mode : {"same", "per-neighbour"}, optional
        Default: the model's own, else "same".

    Returns
    -------
    DelaySet
    """
    from .delays import DelayModel, FixedDelay, RandomDelay, seconds_to_steps

    h = as_scalar("sampling_period", sampling_period, low=0, low_open=True)
    own = "same"
    if isinstance(delays, DelayModel):
        own = delays.mode
        if isinstance(delays, FixedDelay):
            lo = hi = float(delays.max_seconds)
        elif isinstance(delays, RandomDelay):
            vals = np.asarray(delays.values, dtype=float)
            lo, hi = float(vals.min()), float(vals.max())
        else:
            hi = float(delays.max_seconds)
            if not math.isfinite(hi):
                raise PetlabValueError("delays: the delay model has no finite largest delay (max_seconds); a "
                                       "certificate needs a bound")
            lo = 0.0
    elif isinstance(delays, (tuple, list)) and len(delays) == 2:
        lo = as_scalar("delays[0] (d_min)", delays[0], low=0)
        hi = as_scalar("delays[1] (d_max)", delays[1], low=lo)
    else:
        lo, hi = 0.0, as_scalar("delays", delays, low=0)
    mode = own if mode is None else mode
    mode = as_choice("delay mode", mode, ("same", "per-neighbour"))
    p_min, p_max = (int(v) for v in seconds_to_steps([lo, hi], h))
    if p_max < 1:
        raise PetlabValueError(f"delays: the longest delay is {p_max} sampling periods; without delays use "
                               "petlab.certify with delays=None")
    return DelaySet(p_min=p_min, p_max=p_max, mode=mode)


# ------------------------------------------------------------------------------------------------
# the modes of one agent and of the network
# ------------------------------------------------------------------------------------------------
def _agent_automaton(k: int, dead: int, ds: DelaySet) -> tuple:
    """One agent's modes ``(c, flags)`` (flags: which of its k channels are in flight) and transitions.

    A transition is ``(arrived flags, fires, delayed flags)`` → next mode; only the modes reachable
    from ``(1, no flags)`` (the initial exchange) are kept.
    """
    start = (1, (False,) * k)

    def moves(mode):
        c, fl = mode
        options = []
        for arr in product((False, True), repeat=k):
            ok = True
            for f, a in zip(fl, arr):
                if a and not f:
                    ok = False  # nothing to arrive
                elif f and a and not (ds.p_min <= c <= ds.p_max):
                    ok = False
                elif f and not a and c >= ds.p_max:
                    ok = False  # the longest delay has passed: it arrives now
            if not ok:
                continue
            left = tuple(f and not a for f, a in zip(fl, arr))
            fires_options = (False, True) if c >= dead else (False,)
            for fires in fires_options:
                if not fires:
                    options.append(((arr, False, (False,) * k), (min(c + 1, dead), left)))
                    continue
                per = []
                if ds.p_min == 0:
                    per.append(False)  # zero delay: applied at once
                if ds.p_max >= 1:
                    per.append(True)
                for delayed in product(per, repeat=k):
                    options.append(((arr, True, delayed), (1, tuple(delayed))))
        return options

    modes, todo, trans = {start}, [start], {}
    while todo:
        m = todo.pop()
        trans[m] = moves(m)
        for _, nxt in trans[m]:
            if nxt not in modes:
                modes.add(nxt)
                todo.append(nxt)
    order = sorted(modes, key=lambda m: (m[0], m[1]))
    return order, trans


def problem_size(system, delays, *, sampling_period: float, dead_time: int | None = None) -> dict:
    """How many storages (modes) and LMIs the certificate with delays has, without building it.

    Parameters
    ----------
    system : MultiAgentSystem
        The design.
    delays : float, (float, float), DelayModel or DelaySet
        As :func:`delay_set`.
    sampling_period : float
        h.
    dead_time : int, optional
        The rule's dead time (default p_max, the least the method needs).

    Returns
    -------
    dict
        ``modes``, ``lmis``, ``largest_lmi`` (dimension), ``p_min``, ``p_max``, ``dead_time``, ``mode``.
    """
    ds = delays if isinstance(delays, DelaySet) else delay_set(delays, sampling_period)
    D = ds.p_max if dead_time is None else as_int("dead_time", dead_time, low=ds.p_max)
    N, n = system.N, system.n
    deg = (system.graph.adjacency > 0).sum(axis=1)
    modes = lmis = 1
    chans = 0
    for j in range(N):
        k = 1 if ds.mode == "same" else int(deg[j])
        chans += k
        order, trans = _agent_automaton(k, D, ds)
        modes *= len(order)
        lmis *= sum(len(trans[m]) for m in order)
    return {"modes": modes, "lmis": lmis, "largest_lmi": (N - 1) * n + N * n + chans * n, "p_min": ds.p_min,
            "p_max": ds.p_max, "dead_time": D, "mode": ds.mode}


# ------------------------------------------------------------------------------------------------
# the lifted loop with messages in flight
# ------------------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class DelayedLoop:
    """The sampled loop with messages in flight, ``ξ = (x̃, e⁺, d⁺)`` (module notes), for one delay set.

    Attributes
    ----------
    base : LiftedLoop
        The loop without delays (its G, Γ, W, K).
    delays : DelaySet
        The delays covered.
    dead_time : int
        D ≥ p_max: the rule's dead time (an agent fires only at clock D).
    channels : list of (sender, receivers)
        One per sender ("same") or per directed link ("per-neighbour"); 0-based agents.
    C : int
        Number of channels.
    dim : int
        ``(N − 1)n + Nn + Cn``.
    H : (N, C) ndarray
        ``H[i, c] = a_ij`` when channel c carries j to i.
    """

    base: object
    delays: DelaySet
    dead_time: int
    channels: list
    H: np.ndarray

    @property
    def N(self) -> int:
        """Number of agents."""
        return self.base.N

    @property
    def n(self) -> int:
        """State dimension of an agent."""
        return self.base.n

    @property
    def h(self) -> float:
        """Sampling period."""
        return self.base.h

    @property
    def system(self):
        """The design (MultiAgentSystem)."""
        return self.base.system

    @property
    def C(self) -> int:
        """Number of channels."""
        return len(self.channels)

    @property
    def nx(self) -> int:
        """Size of the disagreement block x̃, ``(N − 1) n``."""
        return self.base.nx

    @property
    def dim(self) -> int:
        """``(N − 1)n + Nn + Cn``, the dimension of ξ."""
        return self.base.dim + self.C * self.n

    @cached_property
    def _blocks(self) -> dict:
        """``x(t_{μ−1})``, ``e⁺``, ``d⁺``, ``z⁺``, ``u`` and their one-step images as matrices times ξ."""
        b, N, n, C = self.base, self.N, self.n, self.C
        nx, ne, nd = self.nx, N * n, C * n
        dim = nx + ne + nd
        I_N, I_n = np.eye(N), np.eye(n)
        X = np.hstack([np.kron(b.W, I_n), np.zeros((ne, ne + nd))])
        E = np.hstack([np.zeros((ne, nx)), np.eye(ne), np.zeros((ne, nd))])
        Dm = np.hstack([np.zeros((nd, nx + ne)), np.eye(nd)])
        L, Adj = self.system.graph.laplacian, self.system.graph.adjacency
        zp = np.kron(L, I_n) @ X - np.kron(Adj, I_n) @ E - np.kron(self.H, I_n) @ Dm  # z⁺(t_{μ−1})
        u = np.kron(I_N, b.K) @ zp  # eq:newinputs
        dx = np.kron(I_N, b.GmI) @ X + np.kron(I_N, b.Gamma) @ u  # x(t_μ) − x(t_{μ−1}), O(h)
        de = np.kron(I_N, b.GmI) @ E - np.kron(I_N, b.Gamma) @ u  # e(t_μ) − e⁺(t_{μ−1})
        dd = np.kron(np.eye(C), b.GmI) @ Dm  # d(t_μ⁻) − d⁺(t_{μ−1})
        deg = np.diag(L)
        ImG = -b.GmI
        zb = np.kron(I_N, ImG) @ zp - np.kron(np.diag(deg), b.Gamma) @ u  # eq:DExiyj
        eb = np.kron(I_N, ImG) @ E + np.kron(I_N, b.Gamma) @ u
        return dict(X=X, E=E, D=Dm, zp=zp, u=u, dx=dx, de=de, dd=dd, zb=zb, eb=eb, dim=dim)

    def _rows(self, c: int) -> slice:
        return slice(c * self.n, (c + 1) * self.n)

    def vectors(self, arrived) -> dict:
        """``e``, ``z``, ``z_breve``, ``e_breve`` at t_μ (after the arrivals ``arrived``) as matrices times ξ_μ.

        Parameters
        ----------
        arrived : sequence of C bool
            The channels whose message arrives at t_μ.

        Returns
        -------
        dict of str to (Nn, dim) ndarray
        """
        k = self._blocks
        N, n = self.N, self.n
        Wn = np.kron(self.base.W, np.eye(n))
        x_now = k["X"] + k["dx"]
        e_now = k["E"] + k["de"]
        d_now = k["D"] + k["dd"]
        for c in np.flatnonzero(np.asarray(arrived, dtype=bool)):
            d_now[self._rows(c)] = 0.0
        L, Adj = self.system.graph.laplacian, self.system.graph.adjacency
        z = np.kron(L, np.eye(n)) @ x_now - np.kron(Adj, np.eye(n)) @ e_now - np.kron(self.H, np.eye(n)) @ d_now
        del Wn
        return {"e": e_now, "z": z, "z_breve": k["zb"], "e_breve": k["eb"]}

    def step_delta(self, arrived, fired, delayed) -> np.ndarray:
        """``M − I`` of one instant on the full ξ: arrivals, broadcasts of ``fired``, ``delayed`` channels.

        Parameters
        ----------
        arrived : sequence of C bool
            Channels whose message arrives at t_μ.
        fired : sequence of N bool
            Agents that broadcast at t_μ.
        delayed : sequence of C bool
            Channels of the agents that fire whose new message has a positive delay (the others: zero).

        Returns
        -------
        (dim, dim) ndarray
        """
        k = self._blocks
        N, n = self.N, self.n
        Wn = np.kron(self.base.W, np.eye(n))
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

    def coordinates(self, x_prev, y_self_post, y_links_post) -> np.ndarray:
        """ξ_μ from ``x(t_{μ−1})``, the own models and the receivers' models just after the broadcasts of t_{μ−1}.

        Parameters
        ----------
        x_prev, y_self_post : (..., N, n) array_like
            As :meth:`petlab.lifted.LiftedLoop.coordinates`.
        y_links_post : (..., E2, n) array_like
            Every link's model (:func:`petlab.simulate` ``y_neighbors``, the links in the order of
            ``graph.directed_edges``: receiver i's model of sender j).

        Returns
        -------
        (..., dim) ndarray
        """
        from .links import Links

        base = self.base.coordinates(x_prev, y_self_post)
        links = Links.of(self.system.graph)
        ys = np.asarray(y_self_post, dtype=float)
        yl = np.asarray(y_links_post, dtype=float)
        d = np.zeros(ys.shape[:-2] + (self.C, self.n))
        for c, (j, recv) in enumerate(self.channels):
            i = recv[0]
            l = int(np.flatnonzero((links.snd == j) & (links.rcv == i))[0])
            d[..., c, :] = yl[..., l, :] - ys[..., j, :]
        return np.concatenate([base, d.reshape(ys.shape[:-2] + (self.C * self.n,))], axis=-1)

    def trace(self, result) -> dict:
        """The lifted states, modes and transitions of a simulated run (:func:`petlab.simulate`).

        Parameters
        ----------
        result : SimulationResult
            A run of the rule with ``record="full"`` and ``record_models=True``.

        Returns
        -------
        dict
            ``xi`` (K, dim): ξ_μ for μ = 1 … K; ``modes``: the global mode at each μ (tuple of
            per-agent ``(clock, in-flight flags)``); ``arrived``, ``delayed`` (K, C) and ``fired`` (K, N):
            the transition taken at μ (for μ = K only what was recorded).
        """
        from .links import Links

        if getattr(result, "y_self", None) is None or getattr(result, "y_neighbors", None) is None:
            raise PetlabValueError("result must be a petlab.simulate run with record='full' and record_models=True")
        N, C, D = self.N, self.C, self.dead_time
        steps = result.x.shape[0] - 1
        xi = self.coordinates(result.x[:-1], result.y_self[:-1], result.y_neighbors[:-1])
        links = Links.of(self.system.graph)
        msg = result.messages
        snd = np.asarray(msg["sender"]) - (1 if np.asarray(msg["sender"]).min(initial=1) >= 1 else 0)
        rcv = np.asarray(msg["receiver"]) - (1 if np.asarray(msg["receiver"]).min(initial=1) >= 1 else 0)
        sent, p, arr = (np.asarray(msg[k]) for k in ("event_step", "delay_steps", "arrival_step"))
        chan_of = {}
        for c, (j, recv) in enumerate(self.channels):
            for i in recv:
                chan_of[(j, i)] = c
        first = {c: recv[0] for c, (_, recv) in enumerate(self.channels)}
        K = steps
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
        return {"xi": xi, "modes": modes, "arrived": arrived[1:], "fired": trig[1:K + 1], "delayed": delayed[1:]}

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
        from .system import intersample_matrices

        tau = float(tau)
        memo = self._flows
        if tau not in memo:
            k = self._blocks
            Phi, Gt = intersample_matrices(self.system.A, self.system.B, tau)
            I_N = np.eye(self.N)
            memo[tau] = np.kron(I_N, Phi) @ k["X"] + np.kron(I_N, Gt) @ k["u"]
        return memo[tau]

    @cached_property
    def _flows(self) -> dict:
        return {}

    def pair_matrix(self, i: int, j: int, tau: float = 0.0) -> np.ndarray:
        """``x_i − x_j`` at ``t_{μ−1} + τ`` as a matrix times ξ_μ.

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


def delayed_loop(system, sampling_period: float, delays, *, dead_time: int | None = None,
                 mode: str | None = None) -> DelayedLoop:
    """The lifted loop with messages in flight for the delay set ``delays`` (see ``delay_set``).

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
        As :func:`delay_set`.

    Returns
    -------
    DelayedLoop

    Examples
    --------
    >>> import petlab
    >>> from petlab.delayed import delayed_loop
    >>> s = petlab.load_paper_example().system()
    >>> loop = delayed_loop(s, 0.002, 0.014)
    >>> loop.delays.p_max, loop.C, loop.dim
    (7, 4, 22)
    """
    from .lifted import lifted_loop

    base = lifted_loop(system, sampling_period)
    ds = delays if isinstance(delays, DelaySet) else delay_set(delays, base.h, mode)
    D = ds.p_max if dead_time is None else as_int("dead_time", dead_time, low=ds.p_max)
    N = base.N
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
    H = np.zeros((N, len(chans)))
    for c, (j, recv) in enumerate(chans):
        for i in recv:
            H[i, c] = Adj[i, j]
    return DelayedLoop(base=base, delays=ds, dead_time=D, channels=chans, H=H)


# ------------------------------------------------------------------------------------------------
# the modes of the network, the LMIs
# ------------------------------------------------------------------------------------------------
def _network(loop: DelayedLoop):
    """Global modes (tuples of per-agent modes), their in-flight channel lists, and transitions.

    Returns (modes, index, transitions) with transitions as tuples
    ``(m, m′, arrived (C,), fired (N,), delayed (C,), free (N,))``.
    """
    N = loop.N
    own = {j: [c for c, (s, _) in enumerate(loop.channels) if s == j] for j in range(N)}
    autos = [_agent_automaton(len(own[j]), loop.dead_time, loop.delays) for j in range(N)]
    modes = list(product(*[a[0] for a in autos]))
    index = {m: k for k, m in enumerate(modes)}
    trans = []
    C = loop.C
    for m in modes:
        per = [autos[j][1][m[j]] for j in range(N)]
        for combo in product(*per):
            arrived = np.zeros(C, dtype=bool)
            delayed = np.zeros(C, dtype=bool)
            fired = np.zeros(N, dtype=bool)
            free = np.array([m[j][0] >= loop.dead_time for j in range(N)])
            nxt = []
            for j, ((arr, fires, dly), nm) in enumerate(combo):
                for q, c in enumerate(own[j]):
                    arrived[c] = arr[q]
                    delayed[c] = dly[q]
                fired[j] = fires
                nxt.append(nm)
            trans.append((index[m], index[tuple(nxt)], arrived, fired, delayed, free))
    return modes, trans


def _inflight(loop: DelayedLoop, mode) -> np.ndarray:
    """The channels in flight in a global mode, as a (C,) bool array."""
    out = np.zeros(loop.C, dtype=bool)
    own = {j: [c for c, (s, _) in enumerate(loop.channels) if s == j] for j in range(loop.N)}
    for j, (_, flags) in enumerate(mode):
        for q, c in enumerate(own[j]):
            out[c] = flags[q]
    return out


def _selection(loop: DelayedLoop, inflight) -> np.ndarray:
    """T_m: the columns of the identity for the coordinates a mode has (x̃, e⁺, d of the channels in flight)."""
    base = loop.base.dim
    idx = list(range(base))
    for c in np.flatnonzero(inflight):
        idx.extend(range(base + c * loop.n, base + (c + 1) * loop.n))
    return np.eye(loop.dim)[:, idx]


@dataclass(eq=False)
class DelayedCertificate:
    """The outcome of :func:`certify_delayed` (same fields as :class:`petlab.certify.Certificate` where they mean the same).

    Attributes
    ----------
    status, message, strategy, sampling_period, sigma, eta, b, delay_bound, rate, lam, c, V_inf :
        As :class:`petlab.certify.Certificate`.
    delays : DelaySet
        The delay sequences covered.
    dead_time : int
        The rule's dead time (steps).
    P : list of ndarray or None
        One storage per mode, on the mode's coordinates (``problem.T[m]`` selects them from ξ).
    multipliers : list of (N,) ndarray or None
        One row per transition (zero for agents in their dead time).
    pair_bound, intersample_bound : float or None
        Ultimate bounds on ``max ‖x_i − x_j‖²`` at the samples and between them (worst mode).
    margins : dict
        The re-check's margins (as :class:`petlab.certify.Certificate`).
    pair_factor : float or None
        ``max_m max_ij λ_max(C_ij P_m⁻¹ C_ijᵀ)``: ``‖x_i − x_j‖² ≤ pair_factor · V`` at the samples.
    intersample_factor : float or None
        The same between samples (an upper bound over [0, h], as :class:`petlab.certify.Certificate`).
    modes, lmis : int
        Storages and LMIs.
    solve_s : float
        Wall time.
    solves : int
        SDP solves.
    solver : str
        The solver's name.
    loop : DelayedLoop
        The loop certified.
    rule : Strategy
        The rule certified (with its dead time): what :func:`attack_delayed` simulates.
    problem : object
        The SDP (its modes, transitions, selections and trigger forms), which :func:`verify_delayed` re-checks.
    """

    status: str
    message: str
    strategy: str
    sampling_period: float
    sigma: float
    eta: float
    b: float
    delay_bound: float
    delays: DelaySet
    dead_time: int
    rate: float | None = None
    lam: float | None = None
    c: float | None = None
    V_inf: float | None = None
    P: list | None = field(default=None, repr=False)
    multipliers: list | None = field(default=None, repr=False)
    pair_factor: float | None = None
    intersample_factor: float | None = None
    pair_bound: float | None = None
    intersample_bound: float | None = None
    margins: dict = field(default_factory=dict)
    modes: int = 0
    lmis: int = 0
    solve_s: float = 0.0
    solves: int = 0
    solver: str = "CLARABEL"
    loop: DelayedLoop | None = field(default=None, repr=False)
    rule: object = field(default=None, repr=False)
    problem: object = field(default=None, repr=False)

    @property
    def certified(self) -> bool:
        """Whether the status is "certified"."""
        return self.status == "certified"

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
        self._need()
        lk = np.power(self.lam, np.asarray(k, dtype=float))
        return lk * np.asarray(V1, dtype=float) + (1 - lk) * self.V_inf

    def summary(self) -> dict:
        """The certificate's numbers as plain data.

        Returns
        -------
        dict
        """
        keys = ("status", "message", "strategy", "sampling_period", "sigma", "eta", "b", "delay_bound", "dead_time",
                "rate", "lam", "c", "V_inf", "pair_bound", "intersample_bound", "modes", "lmis", "solve_s", "solves",
                "solver")
        return {k: getattr(self, k) for k in keys} | {"delays": self.delays.describe(), "margins": dict(self.margins)}

    def _need(self):
        if self.status != "certified":
            raise PetlabValueError(f"the certificate is {self.status!r} ({self.message}); it has no storage function")


def _mirror(loop: DelayedLoop, modes, trans, forms):
    """The relabelling i → N−1−i on the delayed problem, if the graph and the rule are invariant under it.

    Returns ``(mode_map, trans_map, S)``: the index of each mode's and each transition's mirror image
    and, per mode m, ``S_m = T_{π(m)}ᵀ T T_m`` (T the orthogonal involution of ξ that relabels the
    agents and channels), so that ``P_{π(m)} = S_m P_m S_mᵀ`` and ``τ_{π(t), π(i)} = τ_{t,i}`` map a
    solution to a solution (averaging over the two gives a symmetric one: the search loses nothing).
    None when there is no such symmetry, or with per-neighbour delays and N > 2 (channel order).
    """
    N, n, nx = loop.N, loop.n, loop.nx
    if loop.delays.mode != "same" and N > 2:
        return None
    R = np.eye(N)[::-1]
    pi = list(range(N))[::-1]
    Adj = loop.system.graph.adjacency
    if not np.array_equal(R @ Adj @ R, Adj):
        return None
    where = {(j, tuple(sorted(recv))): c for c, (j, recv) in enumerate(loop.channels)}
    cperm = [where[(pi[j], tuple(sorted(pi[r] for r in recv)))] for (j, recv) in loop.channels]
    T = np.zeros((loop.dim, loop.dim))
    T[:nx, :nx] = np.kron(loop.base.W.T @ R @ loop.base.W, np.eye(n))
    T[nx:nx + N * n, nx:nx + N * n] = np.kron(R, np.eye(n))
    base = nx + N * n
    for c, c2 in enumerate(cperm):
        T[base + c2 * n:base + (c2 + 1) * n, base + c * n:base + (c + 1) * n] = np.eye(n)
    for key, (Q, kap) in forms.items():
        key2 = tuple(key[cperm.index(c2)] for c2 in range(loop.C))
        if key2 not in forms:
            return None
        Q2, kap2 = forms[key2]
        scale = max(1.0, float(np.abs(Q).max()))
        for i in range(N):
            if np.abs(T @ Q[i] @ T - Q2[pi[i]]).max() > 1e-12 * scale or kap[i] != kap2[pi[i]]:
                return None
    index = {m: k for k, m in enumerate(modes)}
    mode_map = [index[tuple(m[pi[j]] for j in range(N))] for m in modes]
    tindex = {(a, b, tuple(ar), tuple(f), tuple(d)): k for k, (a, b, ar, f, d, _) in enumerate(trans)}
    trans_map = []
    for a, b, ar, f, d, _ in trans:
        ar2 = tuple(bool(ar[cperm.index(c2)]) for c2 in range(loop.C))
        d2 = tuple(bool(d[cperm.index(c2)]) for c2 in range(loop.C))
        f2 = tuple(bool(f[pi[i]]) for i in range(N))
        trans_map.append(tindex[(mode_map[a], mode_map[b], ar2, f2, d2)])
    Ts = [_selection(loop, _inflight(loop, m)) for m in modes]
    S = [Ts[mode_map[k]].T @ T @ Ts[k] for k in range(len(modes))]
    return mode_map, trans_map, S


class _Delayed:
    """The SDP of one (delayed loop, rule): one P per mode, one LMI per transition, κ a parameter.

    With the mirror symmetry (:func:`_mirror`: a path, a ring) one storage per pair {m, π(m)} and one LMI
    per pair {t, π(t)} are solved; :meth:`solve` returns every storage and every row of multipliers, and
    the re-check (:func:`verify_delayed`) runs on every transition.
    """

    def __init__(self, loop: DelayedLoop, rule, ctx, solver: str, mirror: bool = True):
        import cvxpy as cp

        from ._sdp import SOLVER_MARGIN
        from .lifted import quadratic_forms

        self.loop, self.rule, self.solver = loop, rule, solver
        N, dim, h = loop.N, loop.dim, loop.h
        self.modes, self.trans = _network(loop)
        self.T = [_selection(loop, _inflight(loop, m)) for m in self.modes]
        forms = {}
        for (_, _, arr, _, _, _) in self.trans:
            key = tuple(bool(a) for a in arr)
            if key not in forms:
                forms[key] = quadratic_forms(rule, ctx, loop.vectors(arr), N, loop.n, dim)
        self.forms = forms
        self.always = bool(rule.always)
        self.kappa_i = next(iter(forms.values()))[1]
        self.sym = _mirror(loop, self.modes, self.trans, forms) if mirror else None
        nm, nt = len(self.modes), len(self.trans)
        mode_map = self.sym[0] if self.sym else list(range(nm))
        trans_map = self.sym[1] if self.sym else list(range(nt))
        self.P = [None] * nm
        rep_modes = []
        for k in range(nm):
            k2 = mode_map[k]
            if k2 < k:
                continue
            size = self.T[k].shape[1]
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
        self.rep_rows = [r for r in range(nt) if trans_map[r] >= r]
        row_of = {r: q for q, r in enumerate(self.rep_rows)}
        self.kappa = cp.Parameter(nonneg=True)
        self.tau = cp.Variable((len(self.rep_rows), N))
        self.c = cp.Variable(nonneg=True)
        self.t = t = cp.Variable(nonneg=True)
        pairs = [loop.pair_matrix(i, j, 0.0) for i in range(N) for j in range(i + 1, N)]
        cons = [self.tau >= 0]
        for k in rep_modes:
            P, T = self.P[k], self.T[k]
            size = T.shape[1]
            cons += [P << t * np.eye(size), P >> SOLVER_MARGIN * t * np.eye(size)]
            for Cm in pairs:
                CT = Cm @ T
                cons.append(P - CT.T @ CT >> SOLVER_MARGIN * t * np.eye(size))
        fixed = []
        for row in self.rep_rows:
            a, b_, arr, fired, dly, free = self.trans[row]
            q = row_of[row]
            Ta, Tb = self.T[a], self.T[b_]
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
            Q, kap = forms[tuple(bool(x) for x in arr)]
            if not self.always:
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
        self._trans_map, self._row_of = trans_map, row_of
        objective = self.c if np.any(self.kappa_i > 0) else t * 1e-6
        self.problem = cp.Problem(cp.Minimize(objective), cons)
        self.solves = 0

    def _full(self):
        """Every storage and every row of multipliers from the solved ones (mirrored: permuted)."""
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

    def solve(self, kappa: float):
        import cvxpy as cp

        self.kappa.value = float(kappa)
        self.solves += 1
        try:
            with warnings.catch_warnings():
                warnings.filterwarnings("ignore", message="Solution may be inaccurate", category=UserWarning)
                self.problem.solve(solver=self.solver)
        except cp.error.SolverError as exc:
            return f"failed: {exc}", None, None
        st = self.problem.status
        if st == cp.INFEASIBLE:
            return "infeasible", None, None
        if st in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) and self.P[0].value is not None:
            P, tau = self._full()
            return "optimal", P, tau
        return f"failed: solver status {st}", None, None


def verify_delayed(cert: DelayedCertificate):
    """Re-check every inequality of a certificate with delays in floating point with its own numbers.

    For every transition t: m → m′: ``λ_max(L_t) ≤ −VERIFY_RTOL · scale_t`` with
    ``L_t = (J_tᵀP_{m′}J_t − P_m + J_tᵀP_{m′}Δ_t + Δ_tᵀP_{m′}J_t + Δ_tᵀP_{m′}Δ_t)/h + κP_m ± Σ τ Q``
    (``scale_t`` the sum of the norms of its terms), ``c ≥`` its constant, ``τ ≥ 0``; for every mode
    ``P_m ≻ 0`` and ``P_m − C_ijᵀC_ij ≻ 0`` with margin VERIFY_RTOL·‖P_m‖.

    Parameters
    ----------
    cert : DelayedCertificate

    Returns
    -------
    petlab.certify.Verification
    """
    from ._sdp import VERIFY_RTOL, Verification

    if not isinstance(cert, DelayedCertificate):
        raise PetlabTypeError(f"cert must be a DelayedCertificate; got {type(cert).__name__}")
    prob = cert.problem
    if cert.P is None or prob is None or cert.rate is None:
        return Verification(False, {}, ("the certificate has no storage function to check",))
    loop, h, kappa = cert.loop, cert.sampling_period, cert.rate
    Ps, tau = cert.P, np.asarray(cert.multipliers, dtype=float)
    failures = []
    if len(Ps) != len(prob.T) or tau.shape != (len(prob.trans), loop.N):
        return Verification(False, {}, ("one storage per mode and one row of multipliers per transition are needed",))
    for k, (P, T) in enumerate(zip(Ps, prob.T)):
        if P.shape != (T.shape[1],) * 2 or not np.all(np.isfinite(P)) or not np.array_equal(P, P.T):
            return Verification(False, {}, (f"mode {k}: P must be a finite symmetric matrix of size {T.shape[1]}",))
    if np.any(tau < 0) or not np.all(np.isfinite(tau)):
        failures.append(f"a multiplier is negative or not finite (smallest {tau.min():.3g})")
    norms = [float(np.linalg.norm(P, 2)) for P in Ps]
    lmi_margin = np.inf
    c_scaled = cert.c / h
    for row, (a, b_, arr, fired, dly, free) in enumerate(prob.trans):
        Ta, Tb = prob.T[a], prob.T[b_]
        J = Tb.T @ Ta
        Dl = Tb.T @ loop.step_delta(arr, fired, dly) @ Ta
        Pa, Pb = Ps[a], Ps[b_]
        core = (J.T @ Pb @ J - Pa + J.T @ Pb @ Dl + Dl.T @ Pb @ J + Dl.T @ Pb @ Dl) / h
        L = core + kappa * Pa
        scale = float(np.linalg.norm(core, 2) + kappa * norms[a])
        need = 0.0
        Q, kap = prob.forms[tuple(bool(x) for x in arr)]
        if not prob.always:
            for i in range(loop.N):
                if not free[i]:
                    if tau[row, i] != 0:
                        failures.append(f"transition {row}: agent {i + 1} is in its dead time but has a multiplier")
                    continue
                sign = 1.0 if fired[i] else -1.0
                Qi = Ta.T @ Q[i] @ Ta
                L = L + sign * tau[row, i] * Qi
                scale += abs(tau[row, i]) * float(np.linalg.norm(Qi, 2))
                need -= sign * tau[row, i] * kap[i]
        L = (L + L.T) / 2
        top = float(np.linalg.eigvalsh(L)[-1])
        m = -top / scale
        lmi_margin = min(lmi_margin, m)
        if m < VERIFY_RTOL:
            failures.append(f"transition {row} (mode {a} → {b_}): largest eigenvalue {top:.3g} > −{VERIFY_RTOL:g}·{scale:.3g}")
        if c_scaled < need:
            failures.append(f"transition {row}: c/h = {c_scaled:.6g} < {need:.6g} (the homogenised constant)")
    pmin = min(float(np.linalg.eigvalsh(P)[0]) / nP for P, nP in zip(Ps, norms))
    if pmin < VERIFY_RTOL:
        failures.append(f"some P_m is not positive definite with margin (λ_min/‖P‖ = {pmin:.3g})")
    bmin = np.inf
    pairs = [loop.pair_matrix(i, j, 0.0) for i in range(loop.N) for j in range(i + 1, loop.N)]
    for P, T, nP in zip(Ps, prob.T, norms):
        for Cm in pairs:
            CT = Cm @ T
            bmin = min(bmin, float(np.linalg.eigvalsh(P - CT.T @ CT)[0]) / nP)
    if bmin < VERIFY_RTOL:
        failures.append(f"P_m − C_ijᵀC_ij is not positive definite with margin ({bmin:.3g}): V does not bound the "
                        "pairwise disagreement")
    margins = {"lmi": float(lmi_margin), "P": pmin, "bound": float(bmin), "multipliers": float(tau.min()),
               "required": VERIFY_RTOL}
    return Verification(not failures, margins, tuple(failures))


def _assemble(prob: _Delayed, base: DelayedCertificate, P, tau, kappa) -> DelayedCertificate:
    """A certificate from the solver's numbers (symmetrised, τ clipped at 0 and zeroed in dead time), verified."""
    from types import SimpleNamespace

    from ._sdp import C_ROUND_UP, intersample_factor as _intersample_factor

    loop, h = prob.loop, prob.loop.h
    P = [(np.asarray(p) + np.asarray(p).T) / 2 for p in P]
    tau = np.maximum(np.asarray(tau, dtype=float), 0.0)
    frees = np.array([tr[5] for tr in prob.trans])
    tau = np.where(frees, tau, 0.0)
    if prob.always:
        c_scaled = 0.0
    else:
        need = 0.0
        for row, (_, _, arr, fired, _, free) in enumerate(prob.trans):
            kap = prob.forms[tuple(bool(x) for x in arr)][1]
            sign = np.where(fired, 1.0, -1.0) * free
            need = max(need, float(-(sign * tau[row]) @ kap))
        c_scaled = need * (1 + C_ROUND_UP)
    cert = base
    cert.rate, cert.lam, cert.c = float(kappa), 1.0 - h * kappa, c_scaled * h
    cert.V_inf = c_scaled / kappa
    cert.P, cert.multipliers = P, tau
    ver = verify_delayed(cert)
    cert.margins = dict(ver.margins)
    if not ver.ok:
        cert.status = "inconclusive"
        cert.message = "the solver answered but the floating-point re-check failed: " + "; ".join(ver.failures[:3])
        return cert
    pf = rho = 0.0
    pairs = [(i, j) for i in range(loop.N) for j in range(i + 1, loop.N)]
    for Pm, T in zip(P, prob.T):
        Pinv = np.linalg.inv(Pm)
        for i, j in pairs:
            CT = loop.pair_matrix(i, j, 0.0) @ T
            pf = max(pf, float(np.linalg.eigvalsh(CT @ Pinv @ CT.T)[-1]))
        k = loop._blocks
        view = SimpleNamespace(h=h, system=loop.system, N=loop.N, n=loop.n, x_prev=k["X"] @ T, u_prev=k["u"] @ T,
                               flow_matrix=lambda tau_, T=T: loop.flow_matrix(tau_) @ T)
        rho = max(rho, _intersample_factor(view, Pm)[1])
    cert.pair_factor, cert.intersample_factor = pf, rho
    cert.pair_bound, cert.intersample_bound = pf * cert.V_inf, rho * cert.V_inf
    cert.status = "certified"
    cert.message = (f"certified for every delay of {cert.delays.p_min}–{cert.delays.p_max} steps ({cert.delays.mode}) "
                    f"with a dead time of {cert.dead_time} steps: λ = 1 − h·{kappa:.4g}, V_inf = {cert.V_inf:.4g}, "
                    f"ultimate max ‖x_i − x_j‖ ≤ {math.sqrt(cert.intersample_bound):.4g}; {cert.modes} storages, "
                    f"{cert.lmis} LMIs, smallest LMI margin {cert.margins['lmi']:.2g}")
    return cert


def certify_delayed(system, strategy, *, sampling_period: float, delays, sigma: float = 0.5, eta: float = 0.0,
                    b: float = 1.0, delay_bound: float | None = None, mode: str | None = None,
                    rate: float | None = None, rates=None, solver: str = "CLARABEL",
                    bisection_steps: int = 3) -> DelayedCertificate:
    """A certificate of practical consensus valid for every delay sequence in a set (module notes).

    Parameters
    ----------
    system : MultiAgentSystem
        The design.
    strategy : str or Strategy
        A rule with the paper's models, quadratic/constant terms and a dead time ≥ p_max
        (``"theorem3-state:dead_time=7"``, :func:`petlab.strategies.with_dead_time`).
    sampling_period : float
        h.
    delays : float, (float, float) or DelayModel
        The delays covered (:func:`delay_set`): d alone means every delay in [0, d].
    sigma, eta, b : float
        The rule's parameters.
    delay_bound : float, optional
        d as the rule's declaration sees it (default: the longest delay of the set, in seconds).
    mode : {"same", "per-neighbour"}, optional
        As :func:`delay_set`.
    rate : float, optional
        Fix κ instead of searching it.
    rates : sequence of float, optional
        Rates tried in this order on the one compiled problem (instead of the search); the first
        certified one is returned, else the outcome at the last.
    solver : {"CLARABEL", "SCS"}
    bisection_steps : int
        Bisection steps of the rate search (in log κ, after growth by 10).

    Returns
    -------
    DelayedCertificate
    """
    from .bounds import lambda_bar
    from ._sdp import RATE_FLOOR
    from .consensus import MultiAgentSystem
    from .lifted import _delay_steps, trigger_forms
    from .strategies import RuleContext, dead_time_of, get_strategy

    t0 = time.perf_counter()
    if not isinstance(system, MultiAgentSystem):
        raise PetlabTypeError(f"system must be a petlab.MultiAgentSystem; got {type(system).__name__}")
    solver = as_choice("solver", solver, ("CLARABEL", "SCS"))
    rule = get_strategy(strategy)
    h = as_scalar("sampling_period", sampling_period, low=0, low_open=True)
    ds = delays if isinstance(delays, DelaySet) else delay_set(delays, h, mode)
    dead = dead_time_of(rule)
    if dead < ds.p_max:
        raise PetlabValueError(
            f"strategy {rule.name!r} has a dead time of {dead} steps; the certificate with delays of up to "
            f"{ds.p_max} steps needs at least {ds.p_max} (an agent must not broadcast while its previous message "
            f"is in flight): use petlab.with_dead_time(strategy, {ds.p_max}) or '{rule.name}:dead_time={ds.p_max}', "
            "and simulate that rule"
        )
    d_bound = ds.p_max * h if delay_bound is None else as_scalar("delay_bound", delay_bound, low=0)
    loop = delayed_loop(system, h, ds, dead_time=dead)
    size = problem_size(system, ds, sampling_period=h, dead_time=dead)
    if size["lmis"] > MAX_LMIS:
        raise PetlabValueError(
            f"delays: the certificate would need {size['modes']} storages and {size['lmis']} LMIs of size up to "
            f"{size['largest_lmi']} (more than {MAX_LMIS}); fewer agents, a shorter delay or a shorter dead time"
        )
    forms = trigger_forms(loop.base, rule, sigma=sigma, eta=eta, b=b, delay_bound=d_bound)  # validates the rule

    ctx = RuleContext(system=system, x0=np.zeros((system.N, system.n)), h=h, eta=forms.eta, sigma=forms.sigma,
                      b=forms.b, delay_bound=d_bound, p=_delay_steps(d_bound, h), G=loop.base.G,
                      lambda_bar=lambda_bar(system))
    prob = _Delayed(loop, rule, ctx, solver)

    def fresh(status, message, kappa=None):
        return DelayedCertificate(status=status, message=message, strategy=rule.name, sampling_period=h,
                                  sigma=forms.sigma, eta=forms.eta, b=forms.b, delay_bound=d_bound, delays=ds,
                                  dead_time=dead, rate=kappa, modes=len(prob.modes), lmis=len(prob.trans),
                                  solver=solver, loop=loop, rule=rule, problem=prob)

    def finish(kappa, found):
        st, P, tau = found
        if st != "optimal":
            kind = "infeasible" if st == "infeasible" else "inconclusive"
            msg = (f"the LMIs have no solution at rate {kappa:.4g} 1/s" if kind == "infeasible"
                   else f"the solver did not answer at rate {kappa:.4g} 1/s ({st})")
            cert = fresh(kind, msg, kappa)
        else:
            cert = _assemble(prob, fresh("inconclusive", "", kappa), P, tau, kappa)
        cert.solve_s, cert.solves = time.perf_counter() - t0, prob.solves
        return cert

    if rate is not None:
        rates = [rate]
    if rates is not None:
        cert = None
        for r in rates:
            r = as_scalar("rate", r, low=0, low_open=True, high=1.0 / h, high_open=True)
            cert = finish(r, prob.solve(r))
            if cert.certified:
                break
        if cert is None:
            raise PetlabValueError("rates must hold at least one rate")
        return cert
    first = prob.solve(RATE_FLOOR)
    if first[0] != "optimal":
        cert = finish(RATE_FLOOR, first)
        if cert.status == "infeasible":
            cert.message = (f"infeasible: the LMIs have no solution for any decay rate ≥ {RATE_FLOOR:g} 1/s (this "
                            "method cannot certify the rule with these delays; not a proof that it diverges)")
        return cert
    results = {RATE_FLOOR: first}
    lo, hi, k = RATE_FLOOR, None, RATE_FLOOR * 10
    cap = 0.5 / h
    while hi is None:
        r = results[k] = prob.solve(k)
        if r[0] != "optimal":
            hi = k
        elif k >= cap:
            lo = hi = k
        else:
            lo, k = k, min(10 * k, cap)
    for _ in range(bisection_steps if hi > lo else 0):
        mid = math.sqrt(lo * hi)
        r = results[mid] = prob.solve(mid)
        lo, hi = (mid, hi) if r[0] == "optimal" else (lo, mid)
    best = lo
    if np.any(prob.kappa_i > 0):  # the rate with the smallest V_inf among those solved (c/(hκ))
        def vinf(kk):
            r = results[kk]
            return _vinf(prob, r, kk) if r[0] == "optimal" else math.inf

        for kk in (math.sqrt(RATE_FLOOR * lo), lo / 3):
            if RATE_FLOOR < kk < lo and kk not in results:
                results[kk] = prob.solve(kk)
        best = min((kk for kk in results if results[kk][0] == "optimal"), key=vinf)
    return finish(best, results[best])


def _vinf(prob: _Delayed, r, kk: float) -> float:
    tau = np.maximum(r[2], 0.0)
    need = 0.0
    for row, (_, _, arr, fired, _, free) in enumerate(prob.trans):
        kap = prob.forms[tuple(bool(x) for x in arr)][1]
        sign = np.where(fired, 1.0, -1.0) * free
        need = max(need, float(-(sign * tau[row]) @ kap))
    return need / kk


# ------------------------------------------------------------------------------------------------
# the attack
# ------------------------------------------------------------------------------------------------
def storage_trace(cert: DelayedCertificate, result) -> tuple:
    """``V_{m_μ}(ξ_μ)`` along a simulated run of the certified rule, and the envelope from its first value.

    Parameters
    ----------
    cert : DelayedCertificate
        A certified certificate.
    result : SimulationResult
        A run of ``cert.rule`` with delays in ``cert.delays``, ``record="full"``, ``record_models=True``.

    Returns
    -------
    mu, V, envelope : (K,) ndarrays
        Instants 1 … K, the storage and ``λ^{μ−1} V(ξ_1) + (1 − λ^{μ−1}) V_inf``.
    """
    cert._need()
    loop, prob = cert.loop, cert.problem
    tr = loop.trace(result)
    index = {m: k for k, m in enumerate(prob.modes)}
    V = np.empty(len(tr["xi"]))
    for k, (x, m) in enumerate(zip(tr["xi"], tr["modes"])):
        if m not in index:
            raise PetlabValueError(f"instant {k + 1}: the run is in a mode the certificate does not cover ({m}); "
                                   "was it simulated with the certified rule (its dead time) and delays?")
        q = index[m]
        y = prob.T[q].T @ x
        V[k] = float(y @ cert.P[q] @ y)
    mu = np.arange(1, len(V) + 1)
    return mu, V, cert.envelope(V[0], mu - 1)


def attack_delayed(cert: DelayedCertificate, *, starts: int = 8, seeds: int = 6, steps: int | None = None,
                   sizes=(1e-2, 1.0, 1e2), substeps: int = 4):
    """Try to break a certificate with delays by simulation (the kernel, the certified rule with its dead time).

    Initial disagreements along the eigenvectors of the first storage's disagreement block (both signs,
    then random directions), scaled to ``V(ξ_1) = size · V_inf``, each run under the delay sequences
    *longest* (always p_max), *shortest* (always p_min), *alternating* (p_min, p_max, … by instant) and
    ``seeds`` random ones (uniform over {p_min, …, p_max}, same/per-neighbour as certified).  At every
    instant ``V_{m_μ}(ξ_μ)`` is compared with the envelope, and every pairwise ``‖x_i − x_j‖²`` with the
    certified factor times the envelope, at the samples and ``substeps`` points between them.

    Parameters
    ----------
    cert : DelayedCertificate
        A certified certificate.
    starts : int
        Initial directions.
    seeds : int
        Random delay sequences per initial state.
    steps : int, optional
        Sampling periods per run; default ``min(3000, ⌈3/(h·rate)⌉)``.
    sizes : sequence of float
        ``V(ξ_1)/V_inf``.
    substeps : int
        Points per period of the between-samples check.

    Returns
    -------
    petlab.certify.AttackReport
        ``worst`` names the delay sequence, start, size and instant of the largest ratio.
    """
    from ._sdp import AttackReport
    from .delays import FixedDelay, RandomDelay, TraceDelay
    from .simulate import simulate
    from .system import intersample_matrices

    if not isinstance(cert, DelayedCertificate):
        raise PetlabTypeError(f"cert must be a DelayedCertificate; got {type(cert).__name__}")
    cert._need()
    starts = as_int("starts", starts, low=1)
    seeds = as_int("seeds", seeds, low=0)
    substeps = as_int("substeps", substeps, low=1)
    loop, prob, h = cert.loop, cert.problem, cert.sampling_period
    ds = cert.delays
    if steps is None:
        steps = int(min(3000, math.ceil(3.0 / (h * cert.rate))))
    steps = as_int("steps", steps, low=2)
    N, n, nx = loop.N, loop.n, loop.nx
    Wn = np.kron(loop.base.W, np.eye(n))
    start_mode = tuple((1, tuple(False for _ in flags)) for (_, flags) in prob.modes[0])
    P0 = cert.P[prob.modes.index(start_mode)]
    Pxx = P0[:nx, :nx]
    w, v = np.linalg.eigh(Pxx)
    rng = np.random.default_rng(0)
    dirs = [(f"eig{k}", v[:, k]) for k in range(nx)] + [(f"-eig{k}", -v[:, k]) for k in range(nx)]
    while len(dirs) < starts:
        dirs.append(("random", rng.normal(size=nx)))
    dirs = dirs[:starts]
    lo, hi = ds.p_min * h, ds.p_max * h
    models = [("longest", FixedDelay(hi)), ("shortest", FixedDelay(lo)),
              ("alternating", TraceDelay(lambda s, r, k, g: lo if k % 2 else hi, max_seconds=hi, mode=ds.mode))]
    models += [(f"random{s}", RandomDelay([h * p for p in range(ds.p_min, ds.p_max + 1)], mode=ds.mode))
               for s in range(seeds)]
    taus = np.linspace(0.0, h, substeps + 1)[1:-1]
    flows = [intersample_matrices(loop.system.A, loop.system.B, t) for t in taus]
    unit = cert.V_inf if cert.V_inf > 0 else 1.0
    worst = {"ratio": -np.inf}
    max_pair, runs = 0.0, 0
    for size in sizes:
        for kind, d in dirs:
            xt = d * math.sqrt(size * unit / float(d @ Pxx @ d))
            x0 = (Wn @ xt).reshape(N, n)
            for q, (name, model) in enumerate(models):
                seed = q if name.startswith("random") else 0
                res = simulate(loop.system, x0, sampling_period=h, horizon=steps * h, strategy=cert.rule,
                               eta=max(cert.eta, 1e-300), sigma=cert.sigma, b=cert.b, delays=model,
                               delay_bound=cert.delay_bound, seed=seed, record="full", record_models=True,
                               allow_unstable=True)
                runs += 1
                mu, V, env = storage_trace(cert, res)
                ratio = V[1:] / env[1:]
                k = int(np.argmax(ratio))
                if ratio[k] > worst["ratio"]:
                    worst = {"ratio": float(ratio[k]), "delays": name, "start": kind, "size": size, "mu": int(k + 2)}
                xprev, u = res.x[:-1], res.u[:steps]
                dx = xprev[:, :, None, :] - xprev[:, None, :, :]
                pair = np.max(np.sum(dx * dx, axis=-1), axis=(-1, -2))
                max_pair = max(max_pair, float(np.max(pair / (cert.pair_factor * env))))
                for Phi, Gt in flows:
                    xs = xprev @ Phi.T + u @ Gt.T
                    dx = xs[:, :, None, :] - xs[:, None, :, :]
                    pair = np.max(np.sum(dx * dx, axis=-1), axis=(-1, -2))
                    max_pair = max(max_pair, float(np.max(pair / (cert.intersample_factor * env))))
    held = worst["ratio"] <= 1 + 1e-9 and max_pair <= 1 + 1e-9
    return AttackReport(runs=runs, steps=steps, max_ratio=worst["ratio"], max_pair_ratio=max_pair, worst=worst,
                        held=bool(held))
