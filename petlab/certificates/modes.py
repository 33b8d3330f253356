"""The delays a certificate covers, and the discrete part of the loop with messages in flight: modes and transitions.

Theorem 3's setting: every message of agent j reaches its receivers ``p`` sampling periods after it
was sent, ``p`` in a given set ``{p_min, …, p_max}`` that may change from message to message
(``"same"``: one delay per broadcast for every receiver; ``"per-neighbour"``: one per receiver).

Which channels are in flight and how long ago each agent broadcast (its clock, counted up to the
rule's dead time D) is the discrete part of the state: agent j's *mode* is ``(c_j, in flight?)`` with
``c_j ∈ {1, …, D}`` (D: free to fire).  A message in flight at clock c may arrive when
``p_min ≤ c ≤ p_max`` and must when ``c = p_max``; an agent fires only at ``c = D``.  The modes of
the agents evolve independently, so the reachable modes of the network are the product of each
agent's reachable modes, from the initial exchange (every clock 1, nothing in flight).

Size: agent j has about ``2D`` modes and ``3D`` transitions, so N agents about ``(2D)^N`` storages and
``(3D)^N`` LMIs (:func:`problem_size`): N = 2 with p = 7 is 196 storages and 576 LMIs; the paper's
example (N = 4, p = 7) is 38 416 storages and 331 776 LMIs of size up to 22.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from itertools import product
from typing import NamedTuple

import numpy as np

from .._validate import PetlabValueError, as_choice, as_int, as_scalar

__all__ = ["DelaySet", "delay_set", "Transition", "LocalTransition", "AgentModes", "agent_modes", "network",
           "inflight", "selection", "problem_size", "DELAY_MODES"]

#: How the delays of one broadcast may differ between its receivers.
DELAY_MODES = ("same", "per-neighbour")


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
    delays : float, (float, float), DelayModel or DelaySet
        d: every delay in [0, d] seconds (Theorem 3's setting); ``(d_min, d_max)``; a delay model
        of :mod:`petlab.delays` with a finite largest delay (a FixedDelay or RandomDelay: its
        smallest and largest value; another model: [0, its largest]); or a DelaySet (returned as it is).
    sampling_period : float
        h > 0.
    mode : {"same", "per-neighbour"}, optional
        Default: the model's own, else "same".

    Returns
    -------
    DelaySet
    """
    from ..delays import DelayModel, FixedDelay, RandomDelay, seconds_to_steps

    if isinstance(delays, DelaySet):
        return delays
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
    mode = as_choice("delay mode", mode, DELAY_MODES)
    p_min, p_max = (int(v) for v in seconds_to_steps([lo, hi], h))
    if p_max < 1:
        raise PetlabValueError(f"delays: the longest delay is {p_max} sampling periods; without delays use "
                               "petlab.certify with delays=None")
    return DelaySet(p_min=p_min, p_max=p_max, mode=mode)


class Transition(NamedTuple):
    """One transition of the network's modes: what happens at one instant.

    Attributes
    ----------
    source, target : int
        Indices of the modes before and after.
    arrived : (C,) bool ndarray
        The channels whose message arrives.
    fired : (N,) bool ndarray
        The agents that broadcast.
    delayed : (C,) bool ndarray
        The channels of the agents that fire whose new message has a positive delay.
    free : (N,) bool ndarray
        The agents past their dead time (the others have no trigger and no multiplier).
    """

    source: int
    target: int
    arrived: np.ndarray
    fired: np.ndarray
    delayed: np.ndarray
    free: np.ndarray


def _moves(mode, k: int, dead: int, ds: DelaySet) -> list:
    """The transitions ``((arrived flags, fires, delayed flags), next mode)`` of one agent from ``mode``."""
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


def _agent_automaton(k: int, dead: int, ds: DelaySet) -> tuple:
    """One agent's modes ``(c, flags)`` (flags: which of its k channels are in flight) and transitions.

    A transition is ``(arrived flags, fires, delayed flags)`` → next mode; only the modes reachable
    from ``(1, no flags)`` (the initial exchange) are kept.
    """
    start = (1, (False,) * k)
    modes, todo, trans = {start}, [start], {}
    while todo:
        m = todo.pop()
        trans[m] = _moves(m, k, dead, ds)
        for _, nxt in trans[m]:
            if nxt not in modes:
                modes.add(nxt)
                todo.append(nxt)
    order = sorted(modes, key=lambda m: (m[0], m[1]))
    return order, trans


def _own_channels(channels, N: int) -> dict:
    """Agent j → the indices of the channels it sends on."""
    return {j: [c for c, (s, _) in enumerate(channels) if s == j] for j in range(N)}


class LocalTransition(NamedTuple):
    """One agent's part of a transition of the network (:class:`AgentModes`): its arrivals, broadcast and delays.

    Attributes
    ----------
    source, target : int
        Indices of the agent's modes before and after (in :attr:`AgentModes.modes`).
    arrived : tuple of bool
        Per channel the agent sends on: its message arrives now.
    fires : bool
        The agent broadcasts.
    delayed : tuple of bool
        Per channel the agent sends on: the new message has a positive delay (all False when it does not fire).
    free : bool
        The agent is past its dead time (its trigger applies).
    """

    source: int
    target: int
    arrived: tuple
    fires: bool
    delayed: tuple
    free: bool


@dataclass(frozen=True)
class AgentModes:
    """One agent's part of the network's modes: its automaton, its channels and the channels it listens to.

    The network's modes are the product of the agents' modes and its transitions the product of their
    transitions (:func:`network`): an agent's clock, its broadcast and its own messages' arrivals do not depend on
    the other agents.

    Attributes
    ----------
    agent : int
        0-based.
    channels : tuple of int
        The channels the agent sends on (indices of ``loop.channels``).
    incoming : tuple of int
        The channels that carry a neighbour's messages to this agent (its trigger reads their arrivals,
        eq:zidelay).
    modes : tuple
        ``(clock, in-flight flags)``, one flag per channel of :attr:`channels`, in the order of the automaton.
    transitions : tuple of LocalTransition
        Every transition, grouped by source mode in the order of :attr:`modes`.
    """

    agent: int
    channels: tuple
    incoming: tuple
    modes: tuple
    transitions: tuple

    def from_mode(self, m: int) -> list:
        """The indices of the transitions out of mode ``m`` (in order).

        Parameters
        ----------
        m : int

        Returns
        -------
        list of int
        """
        return [k for k, v in enumerate(self.transitions) if v.source == m]

    def in_flight(self, m: int) -> list:
        """The channels (indices of ``loop.channels``) of this agent in flight in mode ``m``.

        Parameters
        ----------
        m : int

        Returns
        -------
        list of int
        """
        return [c for c, f in zip(self.channels, self.modes[m][1]) if f]


def agent_modes(loop) -> list:
    """Every agent's modes and transitions (:class:`AgentModes`), of a loop with messages in flight.

    Parameters
    ----------
    loop : DelayedLoop
        Its channels, delay set and dead time.

    Returns
    -------
    list of AgentModes
    """
    N = loop.N
    own = _own_channels(loop.channels, N)
    out = []
    for j in range(N):
        order, trans = _agent_automaton(len(own[j]), loop.dead_time, loop.delays)
        index = {m: k for k, m in enumerate(order)}
        local = tuple(LocalTransition(k, index[nm], tuple(bool(a) for a in arr), bool(fires),
                                      tuple(bool(d) for d in dly), m[0] >= loop.dead_time)
                      for k, m in enumerate(order) for (arr, fires, dly), nm in trans[m])
        incoming = tuple(int(c) for c in np.flatnonzero(loop.H[j] != 0))
        out.append(AgentModes(j, tuple(own[j]), incoming, tuple(order), local))
    return out


def network(loop) -> tuple:
    """The network's modes (tuples of per-agent modes) and its transitions, for a loop with messages in flight.

    The product of the agents' automata (:func:`agent_modes`), in the order of the product: mode by mode, and
    within a mode agent 1's transitions slowest.

    Parameters
    ----------
    loop : DelayedLoop
        Its channels, delay set and dead time.

    Returns
    -------
    modes : list of tuple
        Per-agent ``(clock, in-flight flags)``.
    transitions : list of Transition
    """
    N, C = loop.N, loop.C
    agents = agent_modes(loop)
    codes = list(product(*[range(len(a.modes)) for a in agents]))
    modes = [tuple(a.modes[k] for a, k in zip(agents, code)) for code in codes]
    index = {code: k for k, code in enumerate(codes)}
    per = [[a.from_mode(m) for m in range(len(a.modes))] for a in agents]
    trans = []
    for code in codes:
        for combo in product(*[per[j][code[j]] for j in range(N)]):
            arrived = np.zeros(C, dtype=bool)
            delayed = np.zeros(C, dtype=bool)
            fired = np.zeros(N, dtype=bool)
            free = np.zeros(N, dtype=bool)
            nxt = []
            for j, k in enumerate(combo):
                v = agents[j].transitions[k]
                for q, c in enumerate(agents[j].channels):
                    arrived[c], delayed[c] = v.arrived[q], v.delayed[q]
                fired[j], free[j] = v.fires, v.free
                nxt.append(v.target)
            trans.append(Transition(index[code], index[tuple(nxt)], arrived, fired, delayed, free))
    return modes, trans


def inflight(loop, mode) -> np.ndarray:
    """The channels in flight in a network mode.

    Parameters
    ----------
    loop : DelayedLoop
    mode : tuple
        Per-agent ``(clock, in-flight flags)``.

    Returns
    -------
    (C,) bool ndarray
    """
    out = np.zeros(loop.C, dtype=bool)
    own = _own_channels(loop.channels, loop.N)
    for j, (_, flags) in enumerate(mode):
        for q, c in enumerate(own[j]):
            out[c] = flags[q]
    return out


def selection(loop, channels_in_flight) -> np.ndarray:
    """``T_m``: the columns of the identity for the coordinates a mode has (x̃, e⁺, d of the channels in flight).

    Parameters
    ----------
    loop : DelayedLoop
    channels_in_flight : (C,) bool array_like

    Returns
    -------
    (dim, k) ndarray
    """
    core = loop.nx + loop.N * loop.n
    idx = list(range(core))
    for c in np.flatnonzero(channels_in_flight):
        idx.extend(range(core + c * loop.n, core + (c + 1) * loop.n))
    return np.eye(loop.dim)[:, idx]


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

    Examples
    --------
    >>> import petlab
    >>> from petlab.certificates import problem_size
    >>> size = problem_size(petlab.load_paper_example().system(), 0.014, sampling_period=0.002)
    >>> size["modes"], size["lmis"], size["largest_lmi"]
    (38416, 331776, 22)
    """
    ds = delay_set(delays, sampling_period)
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
