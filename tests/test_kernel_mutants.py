"""The compiled kernel (petlab._jit via petlab.simulate) against the oracle on the general case (issue 30).

Each case is chosen to reach a path of the kernel the paper's example does not: a weighted graph of agents with
n = 3 (the general loops, not the unrolled n = 2 path), delays of 1–5 steps per receiver (p_min ≥ 1) and the same
for every receiver, a dead time, losses, a run long enough to form the receivers' sums afresh many times
(REFRESH_EVERY) with models propagated through a table of M^k cut to its minimum (gaps bridged in strides), held
models (M = I), N > 64 agents (the pruned exact diameter), a batch whose runs resume after every draw, and
states that are not symmetric.  Events must be identical and states equal to 1e-10, as in test_core.py.
"""

import sys

import numpy as np
import pytest
from reference import message_rows as _msgs
from reference import reference_simulate
from reference import rel_error as _rel

import petlab
from petlab._kernel_codes import EXACT_DISAGREEMENT_N, REFRESH_EVERY
from petlab.strategies import Strategy, quad

RTOL = 1e-10
H = 0.002


class Relative(Strategy):
    """‖e‖² > σ‖z‖² (a user's rule: the kernel's declared terms)."""

    name = "relative"

    def delta_terms(self, ctx):
        return [quad("e", np.eye(ctx.n))]

    def threshold_terms(self, ctx):
        return [quad("z", np.eye(ctx.n), ctx.sigma)]


def _same(res, ref, events=True):
    np.testing.assert_array_equal(res.triggered, ref["triggered"])
    assert _rel(res.x, ref["x"]) < RTOL
    assert _rel(res.delta, ref["delta"]) < RTOL
    assert _rel(res.threshold, ref["threshold"]) < RTOL
    np.testing.assert_array_equal(_msgs(res.messages), _msgs(ref["messages"]))
    assert res.final_disagreement == pytest.approx(float(petlab.disagreement(ref["x"][-1])), rel=RTOL)
    assert res.max_disagreement == pytest.approx(float(petlab.disagreement(ref["x"]).max()), rel=RTOL)
    if events:
        assert 0 < res.triggered[1:].sum() < res.triggered[1:].size, "the case must exercise events"


@pytest.fixture(scope="module")
def three():
    """Six agents with n = 3 on a weighted graph (degrees 2–4), an initial state without symmetry."""
    rng = np.random.default_rng(11)
    A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-0.2, 0.1, 0.3]])
    B = np.array([[0.0], [0.3], [1.0]])
    g = petlab.Graph.from_edges([[1, 2], [2, 3], [3, 4], [4, 5], [5, 6], [6, 1], [1, 4], [2, 5]],
                                weights=[0.5, 1.5, 2.0, 0.75, 3.0, 1.25, 0.4, 2.5])
    return petlab.MultiAgentSystem((A, B), g, alpha=0.05), rng.uniform(-3, 3, size=(6, 3)) * np.arange(1, 7)[:, None]


@pytest.mark.parametrize("mode", ["per-neighbour", "same"])
@pytest.mark.parametrize("rule", ["theorem3-state", "relative", "zoh"])
def test_weighted_n3_with_a_shortest_delay(three, mode, rule):
    system, x0 = three
    kw = dict(sampling_period=H, horizon=0.4, strategy=Relative() if rule == "relative" else rule, eta=0.3,
              sigma=0.05 if rule == "relative" else 0.5, delay_bound=0.010,
              delays=petlab.RandomDelay([0.002, 0.004, 0.010], mode=mode))
    res = petlab.simulate(system, x0, seed=3, **kw)
    _same(res, reference_simulate(system, x0, seed=3, **kw))
    d = res.messages["delay_steps"][len(system.graph.edges) * 2:]
    assert d.min() == 1 and set(d.tolist()) <= {1, 2, 5}  # p_min = 1 arrives, nothing sooner


@pytest.mark.parametrize("mode", ["per-neighbour", "same"])
def test_a_dead_time_with_losses_on_n3(three, mode):
    from petlab.strategies import with_dead_time

    system, x0 = three
    kw = dict(sampling_period=H, horizon=0.4, eta=0.05, sigma=0.01, delay_bound=0.006,
              delays=petlab.RandomDelay([0.002, 0.006], mode=mode))
    ref = reference_simulate(system, x0, seed=5, strategy=Relative(), dead_time=4, loss_probability=0.25, **kw)
    res = petlab.simulate(system, x0, seed=5, strategy=with_dead_time(Relative(), 4), faults={"loss_probability": 0.25},
                          **kw)
    _same(res, ref)
    assert res.messages_lost == sum(1 for m in ref["messages"] if m[4] < 0) > 0
    for i in range(system.N):
        gaps = np.diff(np.flatnonzero(res.triggered[:, i]))
        assert gaps.size == 0 or gaps.min() >= 4


@pytest.mark.parametrize("rule", ["theorem3-state", "zoh"])
def test_a_long_run_crosses_every_refresh_and_the_power_table(three, rule, monkeypatch):
    """1500 instants: the receivers' sums are formed afresh every REFRESH_EVERY = 64 instants (23 times), and the
    table of M^k is cut to its 64 entries, so gaps longer than it are bridged; held models (zoh) take M = I."""
    import petlab.kernel as kernel

    monkeypatch.setattr(kernel, "POWER_TABLE_FLOATS", 1)
    system, x0 = three
    kw = dict(sampling_period=H, horizon=3.0, strategy=rule, eta=2.0, delay_bound=0.008,
              delays=petlab.RandomDelay([0.004, 0.008], mode="per-neighbour"))
    res = petlab.simulate(system, x0, seed=9, **kw)
    assert res.steps > 20 * REFRESH_EVERY
    _same(res, reference_simulate(system, x0, seed=9, **kw))
    if rule == "theorem3-state":
        gaps = [np.diff(np.flatnonzero(res.triggered[:, i])) for i in range(system.N)]
        assert max(g.max() for g in gaps if len(g)) > 64, "the case must have gaps longer than the table"


def test_more_than_64_agents_against_the_oracle():
    """N = 70 on a ring with chords: the kernel's pruned diameter and its per-agent loops against the oracle."""
    A = np.array([[0.2, -0.8], [0.26, 0.05]])
    B = np.array([[0.7], [-1.1]])
    P = np.array([[0.5859, -0.1575], [-0.1575, 0.4274]])
    g = petlab.ring_with_chords(70, 6.0, seed=1)
    system = petlab.MultiAgentSystem((A, B), g, P=P, alpha=0.1)
    assert system.N > EXACT_DISAGREEMENT_N
    x0 = np.random.default_rng(2).uniform(-4, 4, size=(70, 2)) + np.linspace(0, 3, 70)[:, None]
    kw = dict(sampling_period=H, horizon=0.03, strategy="theorem2", eta=20.0,
              delays=petlab.RandomDelay([0.002, 0.004], mode="per-neighbour"), delay_bound=0.004)
    res = petlab.simulate(system, x0, seed=4, **kw)
    _same(res, reference_simulate(system, x0, seed=4, **kw))
    assert petlab.kernel.diameter(x0) == pytest.approx(float(petlab.disagreement(x0)), rel=1e-14)


@pytest.mark.parametrize("rule", ["theorem3-state", "relative"])
def test_a_batch_resuming_after_every_draw(three, rule, monkeypatch):
    """Four runs (≥ PARALLEL_MIN_RUNS: spread over threads), one draw per refill: the kernel stops and resumes at
    almost every broadcast, and each run still equals the oracle's."""
    monkeypatch.setattr(sys.modules["petlab.simulate"], "BLOCK", 1)
    monkeypatch.setattr(sys.modules["petlab.simulate"], "BLOCK_PER_AGENT", 0)
    system, x0 = three
    x0s = np.stack([x0, -x0[::-1], 0.5 * x0 + 1, x0 * np.array([1, -1, 2])])
    kw = dict(sampling_period=H, horizon=0.3, strategy=Relative() if rule == "relative" else rule,
              sigma=0.05 if rule == "relative" else 0.5, delay_bound=0.008,
              delays=petlab.RandomDelay([0.002, 0.008], mode="per-neighbour"))
    batch = petlab.simulate_batch(system, x0s, seeds=[1, 2, 3, 4], eta=[0.3, 0.6, 0.3, 1.0], record="full",
                                  faults={"loss_probability": 0.1}, **kw)
    for r in range(4):
        ref = reference_simulate(system, x0s[r], seed=r + 1, eta=[0.3, 0.6, 0.3, 1.0][r], loss_probability=0.1, **kw)
        _same(batch[r], ref, events=False)
