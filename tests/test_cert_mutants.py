"""The certificate's model of the loop with messages in flight, on the general case (issue 30).

Delay sets with ``p_min ≥ 1`` (a message cannot arrive before p_min steps: the window ``p_min ≤ c ≤ p_max`` of
:mod:`petlab.certificates.modes`), per-neighbour as well as same delays, three agents of different degrees, a
weighted graph: the enumerated modes and transitions against an automaton written here from the module notes,
and every instant of kernel runs against the enumerated transitions and the lifted map.
"""

from itertools import product

import numpy as np
import pytest

import petlab
from petlab.certificates import delay_set, delayed_loop, problem_size, trigger_forms
from petlab.certificates.modes import DelaySet, network
from petlab.strategies import get_strategy

H = 0.002


def _automaton(k, dead, p_min, p_max):
    """One agent with k channels, from the module notes of petlab.certificates.modes: mode (c, flags), c ∈ 1..D;
    a message in flight at clock c may arrive iff p_min ≤ c ≤ p_max and must at c = p_max; the agent may fire
    only at c = D; a broadcast restarts the clock at 1 and puts each channel in flight iff its delay is ≥ 1 (a
    delay of 0 is applied at once).  Returns {mode: set of ((arrived, fires, delayed), next mode)}, reachable from
    the initial exchange (1, nothing in flight)."""
    delays = [p for p in range(p_min, p_max + 1)]
    out, todo = {}, [(1, (False,) * k)]
    while todo:
        m = todo.pop()
        if m in out:
            continue
        c, fl = m
        moves = set()
        for arr in product((False, True), repeat=k):
            if any(a and not f for a, f in zip(arr, fl)):
                continue
            if any(a and not (p_min <= c <= p_max) for a in arr):
                continue
            if any(f and not a and c == p_max for a, f in zip(arr, fl)):
                continue
            left = tuple(f and not a for a, f in zip(arr, fl))
            moves.add(((arr, False, (False,) * k), (min(c + 1, dead), left)))
            if c == dead:
                for ps in product(delays, repeat=k):
                    dl = tuple(p >= 1 for p in ps)
                    moves.add(((arr, True, dl), (1, dl)))
        out[m] = moves
        todo.extend(nxt for _, nxt in moves)
    return out


def _weighted_path3():
    A = np.array([[0.2, -0.8], [0.26, 0.05]])
    B = np.array([[0.7], [-1.1]])
    P = np.array([[0.5859, -0.1575], [-0.1575, 0.4274]])
    g = petlab.Graph.from_edges([[1, 2], [2, 3]], weights=[0.5, 2.0])
    return petlab.MultiAgentSystem((A, B), g, P=P)


@pytest.mark.parametrize("p_min,p_max,dead", [(1, 2, 2), (2, 3, 4), (0, 2, 2), (1, 1, 3)])
@pytest.mark.parametrize("mode", ["same", "per-neighbour"])
def test_the_modes_and_transitions_are_those_of_the_notes(p_min, p_max, dead, mode):
    system = _weighted_path3()
    loop = delayed_loop(system, H, (H * p_min, H * p_max), mode=mode, dead_time=dead)
    assert (loop.delays.p_min, loop.delays.p_max, loop.dead_time) == (p_min, p_max, dead)
    modes, trans = network(loop)
    own = {j: [c for c, (s, _) in enumerate(loop.channels) if s == j] for j in range(loop.N)}
    assert [len(own[j]) for j in range(3)] == ([1, 1, 1] if mode == "same" else [1, 2, 1])
    autos = [_automaton(len(own[j]), dead, p_min, p_max) for j in range(3)]
    assert set(modes) == set(product(*[sorted(a) for a in autos]))
    got = set()
    for tr in trans:
        m, nxt = modes[tr.source], modes[tr.target]
        per = tuple(((tuple(bool(tr.arrived[c]) for c in own[j]), bool(tr.fired[j]),
                      tuple(bool(tr.delayed[c]) for c in own[j])), nxt[j]) for j in range(3))
        got.add((m, per))
        assert list(tr.free) == [m[j][0] >= dead for j in range(3)]
    want = {(m, per) for m in product(*[sorted(a) for a in autos]) for per in product(*[autos[j][m[j]]
                                                                                          for j in range(3)])}
    assert got == want
    assert len(trans) == len(got)  # no transition twice
    size = problem_size(system, petlab.RandomDelay([H * p_min, H * p_max], mode=mode), sampling_period=H,
                        dead_time=dead)
    assert (size["modes"], size["lmis"]) == (len(modes), len(trans))
    if p_min >= 1:  # an arrival happens only once the clock has reached p_min
        arrivals = [modes[tr.source] for tr in trans if tr.arrived.any()]
        assert min(min(c for c, _ in m) for m in arrivals) <= p_min
        for tr in trans:
            m = modes[tr.source]
            for j in range(3):
                if any(tr.arrived[c] for c in own[j]):
                    assert p_min <= m[j][0] <= p_max


def test_delay_sets_with_a_shortest_delay():
    assert delay_set((0.002, 0.004), H) == DelaySet(1, 2, "same")
    assert delay_set(petlab.RandomDelay([0.004, 0.006], mode="per-neighbour"), H) == DelaySet(2, 3, "per-neighbour")
    assert delay_set(petlab.FixedDelay(0.006), H) == DelaySet(3, 3, "same")
    assert delay_set((0.002, 0.004), H, mode="per-neighbour").mode == "per-neighbour"
    with pytest.raises(petlab.PetlabValueError, match="delays=None"):
        delay_set((0.0, 0.0), H)


def _kernel_run(system, rule, values, mode, seed, horizon=0.6):
    rng = np.random.default_rng(seed)
    x0 = rng.normal(size=(system.N, system.n)) * np.arange(1, system.N + 1)[:, None]  # not symmetric
    return petlab.simulate(system, x0, sampling_period=H, horizon=horizon, strategy=rule, eta=0.05, sigma=0.05,
                           delays=petlab.RandomDelay(values, mode=mode), delay_bound=max(values), seed=seed,
                           record="full", record_models=True)


@pytest.mark.parametrize("p_min,p_max", [(1, 3), (2, 3)])
@pytest.mark.parametrize("mode", ["same", "per-neighbour"])
def test_every_instant_of_a_run_with_a_shortest_delay_is_an_enumerated_transition(p_min, p_max, mode):
    """Kernel runs with every delay in {p_min … p_max} on a weighted path of three agents: each instant's
    transition (arrivals, firing set, delayed channels) is enumerated, ξ_{μ+1} = (I + Δ_t)ξ_μ to 1e-10, each free
    agent's decision is the sign of its form with that instant's arrivals; messages arrive at clock p_min."""
    system = _weighted_path3()
    dead = p_max
    rule = get_strategy(f"relative:models=1,dead_time={dead}")
    values = [H * p for p in range(p_min, p_max + 1)]
    loop = delayed_loop(system, H, (H * p_min, H * p_max), mode=mode, dead_time=dead)
    modes, trans = network(loop)
    index = {m: k for k, m in enumerate(modes)}
    known = {(tr.source, tuple(tr.arrived), tuple(tr.fired), tuple(tr.delayed)) for tr in trans}
    clocks_at_arrival, checked = set(), 0
    for seed in range(2):
        res = _kernel_run(system, rule, values, mode, seed)
        tr = loop.trace(res)
        xi = tr.xi
        scale = np.abs(xi).max()
        for k in range(len(xi) - 1):
            arr, fired, dly = tr.transitions[k]
            m = tr.modes[k]
            assert (index[m], tuple(arr), tuple(fired), tuple(dly)) in known, (k, m, arr, fired, dly)
            M = np.eye(loop.dim) + loop.step_delta(arr, fired, dly)
            assert np.abs(M @ xi[k] - xi[k + 1]).max() < 1e-10 * scale, k
            f = trigger_forms(loop, rule, sigma=0.05, eta=0.05, b=1.0, delay_bound=max(values), arrived=arr)
            for i in range(system.N):
                if m[i][0] >= dead:
                    assert (xi[k] @ f.Q[i] @ xi[k] > f.kappa[i]) == fired[i]
                else:
                    assert not fired[i]
            for c in np.flatnonzero(arr):
                clocks_at_arrival.add(m[loop.channels[c][0]][0])
            checked += 1
    assert checked > 500
    assert min(clocks_at_arrival) == p_min and max(clocks_at_arrival) == p_max  # both ends of the window occur
