"""The attack's delay sequences chosen by a beam search over the arrivals, on the loop's exact maps.

With delays in ``{p_min, …, p_max}`` the freedom of a delay sequence is, at every instant, which messages in
flight arrive: a message at clock c may arrive when ``p_min ≤ c < p_max`` (at ``p_max`` it must), and with
``p_min = 0`` a new message may also go at once.  The beam plays the network forward from an initial state on the
maps of :meth:`~petlab.certificates.DelayedLoop.step_delta` (the kernel's step, tested against it): at each
instant every combination of arrivals is tried, the free agents fire as the rule decides (the sign of their trigger
forms with those arrivals, eq:CondDelay with eq:zidelay), and of all the children the ``width`` with the largest
``V_{m}(ξ)/envelope`` are kept (distinct modes first).  The sequence of the worst child is then a delay trace
(:class:`petlab.TraceDelay`): the scaffold of :func:`petlab.certificates.attack_certificate` replays it in the
kernel, where V must be the same (the test of this module) and is checked against the envelope like every other
sequence.
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import product

import numpy as np

__all__ = ["BeamPath", "beam_search", "path_delays", "BEAM_STEPS", "BEAM_WIDTH"]

#: Instants the beam plays (the largest ratios of the certificates tried were within the first hundreds).
BEAM_STEPS = 1200
#: Children kept at each instant.
BEAM_WIDTH = 6


@dataclass(frozen=True)
class BeamPath:
    """The worst path the beam found from one initial state.

    Attributes
    ----------
    ratio : float
        Its largest ``V/envelope`` (at instants μ ≥ 2).
    mu : int
        The instant of it.
    arrivals : (K, C) bool ndarray
        The channels whose message arrives at μ = 1 … K along the path.
    delayed : (K, C) bool ndarray
        The channels whose new message at μ has a positive delay.
    V : (K + 1,) ndarray
        ``V_{m_μ}(ξ_μ)`` along the path, μ = 1 … K + 1.
    """

    ratio: float
    mu: int
    arrivals: np.ndarray
    delayed: np.ndarray
    V: np.ndarray


class _Play:
    """The moves of the network one instant ahead: arrival options, firing, next modes, maps (cached)."""

    def __init__(self, cert):
        from .forms import trigger_forms
        from .modes import agent_modes

        self.cert, self.loop = cert, cert.loop
        self.agents = agent_modes(self.loop)
        self.ds, f = self.loop.delays, cert.forms
        self._forms = {}
        self._maps = {}
        self._next = {(j, v.source, v.arrived, v.fires, v.delayed if v.fires else None): v.target
                      for j, a in enumerate(self.agents) for v in a.transitions}

        def forms_at(code):
            if code not in self._forms:
                arr = np.array([(code >> c) & 1 for c in range(self.loop.C)], dtype=bool)
                tf = trigger_forms(self.loop, f.rule, sigma=f.sigma, eta=f.eta, b=f.b, delay_bound=f.delay_bound,
                                   arrived=arr)
                self._forms[code] = (tf.Q, tf.kappa)
            return self._forms[code]

        self.forms_at = forms_at

    def options(self, j: int, m: int) -> list:
        """Agent j's arrival choices in its mode m: tuples over its channels."""
        c, flags = self.agents[j].modes[m]
        per = [(False,) if not f else (True,) if c >= self.ds.p_max else (False, True) if c >= self.ds.p_min
               else (False,) for f in flags]
        return list(product(*per))

    def arrivals(self, combo) -> np.ndarray:
        """The channels that arrive (C,) from every agent's choice."""
        arr = np.zeros(self.loop.C, dtype=bool)
        for j, o in enumerate(combo):
            for q, c in enumerate(self.agents[j].channels):
                arr[c] = o[q]
        return arr

    def fired(self, xi, modes, arr) -> np.ndarray:
        """The agents that fire: past their dead time and (the rule) ``ξᵀQ_iξ > κ_i`` with these arrivals."""
        Q, kap = self.forms_at(int(arr @ (1 << np.arange(self.loop.C))))
        always = bool(self.cert.forms.always)
        return np.array([self.agents[j].modes[modes[j]][0] >= self.loop.dead_time and
                         (always or float(xi @ Q[j] @ xi) > kap[j]) for j in range(self.loop.N)])

    def advance(self, xi, modes, arr, fired, zero_delay: bool) -> tuple:
        """``(ξ⁺, modes⁺, arrivals, delayed)``: the instant's map and every agent's next mode."""
        loop = self.loop
        dly = np.zeros(loop.C, dtype=bool)
        for j in np.flatnonzero(fired):
            dly[list(self.agents[j].channels)] = not zero_delay
        key = (arr.tobytes(), fired.tobytes(), dly.tobytes())
        if key not in self._maps:
            self._maps[key] = np.eye(loop.dim) + loop.step_delta(arr, fired, dly)
        nxt = tuple(self._next[(j, modes[j], tuple(bool(arr[c]) for c in a.channels), bool(fired[j]),
                                tuple(bool(dly[c]) for c in a.channels) if fired[j] else None)]
                    for j, a in enumerate(self.agents))
        return self._maps[key] @ xi, nxt, arr, dly

    def children(self, xi, modes) -> list:
        """Every child of a state: each arrival choice, and with p_min = 0 the new messages at once too."""
        out = []
        for combo in product(*[self.options(j, m) for j, m in enumerate(modes)]):
            arr = self.arrivals(combo)
            fired = self.fired(xi, modes, arr)
            for zero in ((False, True) if self.ds.p_min == 0 and fired.any() else (False,)):
                out.append(self.advance(xi, modes, arr, fired, zero))
        return out


def beam_search(cert, start, *, steps: int = BEAM_STEPS, width: int = BEAM_WIDTH, after: int = 2) -> BeamPath:
    """The beam search of the module notes from one initial disagreement.

    Parameters
    ----------
    cert : DelayedCertificate
        Certified (exact or decomposed): its storages give ``V_m``, its rate and constant the envelope.
    start : (nx,) array_like
        ``x̃(0)``; the run starts after the initial exchange (ξ_1 = (x̃(0), 0, 0), every clock 1).
    steps : int
        Instants played.
    width : int
        Children kept at each instant.
    after : int
        The worst ratio is sought at the instants μ ≥ ``after`` (2: all; later, once the delays have acted).

    Returns
    -------
    BeamPath
    """
    play = _Play(cert)
    loop = cert.loop
    xi = np.zeros(loop.dim)
    xi[:loop.nx] = np.asarray(start, dtype=float)
    modes = tuple(a.modes.index((1, tuple(False for _ in a.channels))) for a in play.agents)

    def values(states):
        return cert.storage_batch(np.array([s[0] for s in states]),
                                  [tuple(a.modes[m] for a, m in zip(play.agents, s[1])) for s in states])

    V1 = float(values([(xi, modes)])[0])
    beam = [(xi, modes, [], [V1])]  # state, modes, history of (arrivals, delayed), V along the path
    worst = (-np.inf, 0, None)
    for k in range(1, steps + 1):
        kids = [(x2, m2, hist + [(arr, dly)], Vs) for x, m, hist, Vs in beam for x2, m2, arr, dly in play.children(x, m)]
        V = values(kids)
        ratio = V / float(cert.envelope(V1, k))
        keep, seen = [], set()
        for q in np.argsort(-ratio, kind="stable"):
            key = (kids[q][1], round(float(ratio[q]), 9))
            if key not in seen:
                seen.add(key)
                keep.append(q)
            if len(keep) >= width:
                break
        beam = [(kids[q][0], kids[q][1], kids[q][2], kids[q][3] + [float(V[q])]) for q in keep]
        if k + 1 >= after and ratio[keep[0]] > worst[0]:
            worst = (float(ratio[keep[0]]), k + 1, beam[0])
    ratio, mu, (_, _, hist, Vs) = worst
    arrivals = np.array([a for a, _ in hist], dtype=bool).reshape(len(hist), loop.C)
    delayed = np.array([d for _, d in hist], dtype=bool).reshape(len(hist), loop.C)
    return BeamPath(ratio, mu, arrivals, delayed, np.array(Vs))


def path_delays(cert, path: BeamPath):
    """The delay trace of a beam path (:class:`petlab.TraceDelay`): each message's delay is the instant of its
    arrival along the path minus that of its broadcast (``p_max`` for a message the path ends before).

    Parameters
    ----------
    cert : DelayedCertificate
    path : BeamPath

    Returns
    -------
    TraceDelay
    """
    from ..delays import TraceDelay

    loop, h = cert.loop, cert.sampling_period
    ds = loop.delays
    table = {}
    K = len(path.arrivals)
    for c, (j, receivers) in enumerate(loop.channels):
        for mu in np.flatnonzero(path.delayed[:, c]):
            later = np.flatnonzero(path.arrivals[mu + 1:, c])
            p = int(later[0]) + 1 if later.size else ds.p_max
            for i in receivers:
                table[(j, i, int(mu) + 1)] = p * h
        for mu in range(K if ds.p_min == 0 else 0):  # a broadcast at once (p_min = 0): delay 0
            for i in receivers:
                table.setdefault((j, i, mu + 1), 0.0)

    def replay(sender, receivers, step, rng):
        return np.array([table.get((int(sender) - 1, int(r) - 1, int(step)), ds.p_max * h) for r in receivers])

    return TraceDelay(replay, max_seconds=ds.p_max * h, mode=ds.mode)
