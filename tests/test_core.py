"""The one simulation core (petlab.kernel via petlab.simulate / simulate_batch) against the oracle.

Contract: same triggers and messages as tests/reference.py, states, δ_i and thresholds to 1e-10
relative, for every built-in rule, a user's rule defined in this file (static relative threshold),
a user's dynamic rule with an internal variable, both delay modes, losses, blackouts, delays above
the bound, block-drawn and asked-per-broadcast delay models, weighted graphs, n = 2 (the kernel's
unrolled path) and n = 3 (its general loops), M = 1 and M > 1.
"""

import numpy as np
import pytest
from reference import message_rows as _msgs
from reference import reference_simulate
from reference import rel_error as _rel

import petlab
from petlab.strategies import Internal, Strategy, internal, quad

BUILT_IN = ["theorem2", "theorem3", "theorem3-state", "periodic", "zoh", "zoh-theorem2"]
RTOL = 1e-10


class RelativeThreshold(Strategy):
    """Static relative-threshold PETC rule: broadcast when ‖e_ii‖² > σ‖z_i‖² (checked every h)."""

    name = "relative"

    def delta_terms(self, ctx):
        return [quad("e", np.eye(ctx.n))]

    def threshold_terms(self, ctx):
        return [quad("z", np.eye(ctx.n), ctx.sigma)]


class DynamicThreshold(Strategy):
    """A dynamic rule: ‖e‖² > σ‖z‖² + ξ/θ with ξ⁺ = e^{-λh}ξ + h(σ‖z‖² − ‖e_post‖²), ξ(0) = 1."""

    name = "dynamic-test"
    theta, lam = 2.0, 1.0

    def delta_terms(self, ctx):
        return [quad("e", np.eye(ctx.n))]

    def threshold_terms(self, ctx):
        return [quad("z", np.eye(ctx.n), ctx.sigma), internal(1 / self.theta)]

    def internal(self, ctx):
        I = np.eye(ctx.n)
        return Internal(initial=1.0, decay=np.exp(-self.lam * ctx.h),
                        forcing=(quad("z", I, ctx.h * ctx.sigma), quad("e_post", I, -ctx.h)))


class HeldRelative(RelativeThreshold):
    """The relative rule with held (zero-order-hold) neighbour values."""

    name = "relative-zoh"
    propagate_models = False


def _assert_matches(res, ref):
    np.testing.assert_array_equal(res.triggered, ref["triggered"])
    assert _rel(res.x, ref["x"]) < RTOL
    assert _rel(res.delta, ref["delta"]) < RTOL
    assert _rel(res.threshold, ref["threshold"]) < RTOL
    np.testing.assert_array_equal(_msgs(res.messages), _msgs(ref["messages"]))
    np.testing.assert_array_equal(res.broadcast_counts, ref["triggered"].sum(axis=0))
    assert res.final_disagreement == pytest.approx(float(petlab.disagreement(ref["x"][-1])), rel=RTOL)
    assert res.max_disagreement == pytest.approx(float(petlab.disagreement(ref["x"]).max()), rel=RTOL)


@pytest.fixture(scope="module")
def random_system():
    rng = np.random.default_rng(7)
    A = rng.normal(size=(3, 3)) * 0.5
    B = rng.normal(size=(3, 1))
    g = petlab.Graph.from_edges([[1, 2], [2, 3], [3, 4], [4, 5], [5, 6], [1, 4], [2, 6]])
    return petlab.MultiAgentSystem((A, B), g, alpha=0.05), rng.uniform(-3, 3, size=(6, 3))


def _case(which, paper_system, random_system):
    from conftest import PAPER_X0

    return (paper_system, PAPER_X0, 10.85) if which == "paper" else (random_system[0], random_system[1], 0.5)


RULES = BUILT_IN + ["relative", "dynamic", "relative-zoh"]


def _rule(name):
    return {"relative": RelativeThreshold(), "dynamic": DynamicThreshold(), "relative-zoh": HeldRelative()}.get(name, name)


@pytest.mark.parametrize("which", ["paper", "random"])
@pytest.mark.parametrize("mode", ["same", "per-neighbour"])
@pytest.mark.parametrize("rule", RULES)
def test_core_matches_the_oracle(paper_system, random_system, which, mode, rule):
    system, x0, eta = _case(which, paper_system, random_system)
    sigma = 0.05 if rule in ("relative", "dynamic", "relative-zoh") else 0.5
    kw = dict(sampling_period=0.002, horizon=0.5, strategy=_rule(rule), eta=eta, sigma=sigma, delay_bound=0.010,
              delays=petlab.RandomDelay([0.004, 0.006, 0.010], mode=mode))
    try:
        ref = reference_simulate(system, x0, seed=11, **kw)
    except ValueError as exc:  # Theorem 3's condition Υ < 1/b_e fails on the random system (the oracle's own check)
        assert "Theorem 3 needs Upsilon < 1/b_e" in str(exc)
        with pytest.raises(petlab.PetlabValueError, match=r"Theorem 3 needs Upsilon < 1/b_e"):
            petlab.simulate(system, x0, seed=11, **kw)
        return
    res = petlab.simulate(system, x0, seed=11, **kw)
    if rule not in ("periodic", "theorem3"):  # the printed theorem3 rule fires at every sample (see the report)
        assert 0 < res.triggered[1:].sum() < res.triggered[1:].size, "the case must exercise events"
    _assert_matches(res, ref)


@pytest.mark.parametrize("rule", ["theorem3-state", "relative", "dynamic"])
def test_batch_runs_equal_single_runs_and_the_oracle(paper_system, rule):
    """M = 4 runs in one call (seeds, initial states and η differ) = the oracle run by run."""
    from conftest import PAPER_X0

    x0s = np.stack([PAPER_X0 * s for s in (1.0, 0.5, 1.5, 0.8)])
    seeds, etas = [0, 1, 2, 3], [10.85, 5.0, 20.0, 10.85]
    kw = dict(sampling_period=0.002, horizon=1.0, strategy=_rule(rule), sigma=0.05 if rule != "theorem3-state" else 0.5,
              delay_bound=0.014, delays=[0.010, 0.012, 0.014])
    batch = petlab.simulate_batch(paper_system, x0s, seeds=seeds, eta=etas, record="full", **kw)
    assert len(batch) == 4 and batch.x.shape == (4, 501, 4, 2)
    for r in range(4):
        ref = reference_simulate(paper_system, x0s[r], seed=seeds[r], eta=etas[r], **kw)
        _assert_matches(batch[r], ref)
        assert batch[r].params["eta"] == etas[r] and batch[r].params["seed"] == seeds[r]


def test_faults_and_delays_above_the_bound_match_the_oracle(paper_system):
    from conftest import PAPER_X0

    kw = dict(sampling_period=0.002, horizon=1.0, strategy="theorem3-state", eta=10.85, delay_bound=0.010,
              delays=petlab.RandomDelay([0.010, 0.012, 0.020], mode="per-neighbour"))
    ref = reference_simulate(paper_system, PAPER_X0, seed=5, loss_probability=0.3, blackouts=[(2, 0.1, 0.5)], **kw)
    faults = petlab.Faults(loss_probability=0.3, blackouts=((2, 0.1, 0.5),), allow_delay_above_bound=True)
    res = petlab.simulate(paper_system, PAPER_X0, seed=5, faults=faults, **kw)
    _assert_matches(res, ref)
    assert not res.triggered[50:250, 1].any()  # agent 2 is silent during its blackout
    assert res.messages_lost == sum(1 for m in ref["messages"] if m[4] < 0) > 0
    assert res.messages_above_bound == sum(1 for m in ref["messages"] if m[3] > 5) > 0
    assert res.triggers_suppressed == int(res.suppressed.sum()) > 0


@pytest.mark.parametrize("delays", [None, 0.006, "trace", "long-trace"])
def test_other_delay_models(paper_system, delays, monkeypatch):
    """No delay and a fixed delay (drawn ahead), a trace asked broadcast by broadcast, and a trace whose
    delays exceed every bound seen so far (the arrival buckets grow during the run)."""
    from conftest import PAPER_X0

    import petlab.kernel as kernel

    grown = []
    rebucket = kernel.rebucket
    monkeypatch.setattr(kernel, "rebucket", lambda st, QB: (grown.append(QB), rebucket(st, QB)))

    bound = 0.008
    faults = None
    if delays == "trace":
        delays = petlab.TraceDelay(lambda s, r, k, rng: 0.002 * (1 + (s + r + k) % 4), max_seconds=0.008)
    elif delays == "long-trace":
        delays = petlab.TraceDelay(lambda s, r, k, rng: 0.002 * (1 + (s * r + k) % 13))
        bound, faults = 0.004, {"allow_delay_above_bound": True}
    strategy = "theorem2" if delays is None else "theorem3-state"
    kw = dict(sampling_period=0.002, horizon=0.6, strategy=strategy, eta=10.85, delays=delays,
              delay_bound=None if delays is None else bound)
    ref = reference_simulate(paper_system, PAPER_X0, seed=3, **kw)
    res = petlab.simulate(paper_system, PAPER_X0, seed=3, faults=faults, **kw)
    _assert_matches(res, ref)
    assert bool(grown) == (faults is not None), grown  # only the long trace outgrows the buckets


def test_record_modes_agree(paper_config):
    """full, states (decimated) and summary give the same events and summary numbers."""
    cfg = paper_config
    kw = dict(sampling_period=cfg.sampling_period, horizon=2.0, strategy="theorem3-state", eta=cfg.eta,
              delay_bound=cfg.delay_bound, delays=cfg.delay_model(), seed=4)
    full = petlab.simulate(cfg.system(), cfg.x0, **kw)
    states = petlab.simulate(cfg.system(), cfg.x0, record="states", decimate=7, **kw)
    summ = petlab.simulate(cfg.system(), cfg.x0, record="summary", **kw)
    for r in (states, summ):
        np.testing.assert_array_equal(r.events, full.events)
        assert r.summary() == full.summary()
        assert r.delta is None and r.messages is None
    np.testing.assert_array_equal(states.t, np.r_[np.arange(0, 1001, 7), 1000] * cfg.sampling_period)
    np.testing.assert_array_equal(states.x, full.x[np.r_[np.arange(0, 1001, 7), 1000]])
    assert summ.x is None and len(summ.t) == 0
    np.testing.assert_array_equal(full.events[:, 0], np.nonzero(full.triggered)[0])
    with pytest.raises(petlab.PetlabValueError, match="record='full'"):
        summ.state_at([0.5])
    with pytest.raises(petlab.PetlabValueError, match="record_models=True needs record='full'"):
        petlab.simulate(cfg.system(), cfg.x0, record="summary", record_models=True, **kw)


def test_paper_example_known_counts(paper_config):
    """The known facts of the paper's example (20 s, seed 0, theorem3-state)."""
    cfg = paper_config
    res = petlab.run_config(cfg)
    assert res.broadcast_counts.tolist() == [16, 8, 10, 26]
    np.testing.assert_allclose(res.min_inter_event_time, [0.18, 0.33, 0.08, 0.094], atol=1e-12)
    assert res.final_disagreement == pytest.approx(2.06, abs=0.005)
    assert res.event_steps(1)[0] == 0 and len(res.event_steps(4)) == 26


def test_nonfinite_state_raises():
    """ẋ = 5x from 1e307 with the agents in consensus: x(t_μ) = 1e307 e^{0.01 μ} exceeds the largest double
    at μ = 289; before that, the trigger's quadratic forms of z_i (eq:zidelay: a difference of numbers
    near 1e307, whose rounding is near 1e291) overflow once z_i is not exactly 0 (at the latest when
    sums like deg_i x_i overflow, μ ≈ 220).  Either way the error names the step and its time."""
    system = petlab.MultiAgentSystem((np.array([[5.0]]), np.array([[1.0]])), petlab.path_graph(4), alpha=0.1)
    x0 = np.full((4, 1), 1e307)
    with pytest.raises(petlab.NonFiniteStateError, match=r"at step (\d+) \(t = ([0-9.]+) s\)") as info:
        petlab.simulate(system, x0, sampling_period=0.002, horizon=1.0, eta=1.0, strategy="theorem2",
                        allow_unstable=True)
    step = int(str(info.value).split("at step ")[1].split()[0])
    assert 1 <= step <= 289
    assert ("state became non-finite" in str(info.value)) == (step > 220)
    assert f"t = {step * 0.002:.6g} s" in str(info.value)


def test_errors_name_the_parameter(paper_system):
    from conftest import PAPER_X0

    kw = dict(sampling_period=0.002, horizon=0.1, eta=1.0, strategy="theorem2")
    with pytest.raises(petlab.PetlabValueError, match="x0 gives 2 runs but the batch has 3"):
        petlab.simulate_batch(paper_system, np.stack([PAPER_X0, PAPER_X0]), seeds=[1, 2, 3], **kw)
    with pytest.raises(petlab.PetlabValueError, match="record"):
        petlab.simulate_batch(paper_system, PAPER_X0, record="everything", **kw)
    with pytest.raises(petlab.PetlabValueError, match="continuous"):
        petlab.simulate_batch(paper_system, PAPER_X0, **dict(kw, strategy="continuous"))
    with pytest.raises(petlab.PetlabValueError, match="above delay_bound"):
        petlab.simulate(paper_system, PAPER_X0, delays=0.01, delay_bound=0.004, **kw)
    with pytest.raises(petlab.PetlabValueError, match=r"eta\[1\]"):
        petlab.simulate_batch(paper_system, PAPER_X0, **dict(kw, eta=[1.0, -2.0]))
    with pytest.raises(petlab.PetlabTypeError, match="strategy must be a name"):
        petlab.simulate(paper_system, PAPER_X0, **dict(kw, strategy=3))


def test_oracle_refuses_unknown_names(paper_system):
    from conftest import PAPER_X0

    with pytest.raises(ValueError, match="does not know the strategy 'mystery'"):
        reference_simulate(paper_system, PAPER_X0, sampling_period=0.002, horizon=0.01, strategy="mystery", eta=1.0)


def test_large_graph_matches_the_oracle():
    """N = 1050 (sparse λ̄, exact diameter with pruning), a few steps, against the oracle."""
    from conftest import PAPER_A, PAPER_B, PAPER_P

    g = petlab.ring_with_chords(1050, 4.0, seed=2)
    system = petlab.MultiAgentSystem((PAPER_A, PAPER_B), g, P=PAPER_P, alpha=0.1)
    x0 = np.random.default_rng(0).uniform(-5, 5, size=(1050, 2))
    kw = dict(sampling_period=0.002, horizon=0.02, strategy="zoh", eta=40.0, delay_bound=0.006,
              delays=petlab.RandomDelay([0.002, 0.004, 0.006], mode="per-neighbour"))
    res = petlab.simulate(system, x0, seed=4, **kw)
    ref = reference_simulate(system, x0, seed=4, **kw)
    assert _rel(res.x, ref["x"]) < RTOL
    np.testing.assert_array_equal(res.triggered, ref["triggered"])
    assert 0 < res.triggered[1:].sum() < res.triggered[1:].size
    assert res.final_disagreement == pytest.approx(float(petlab.disagreement(ref["x"][-1])), rel=RTOL)


def test_kernel_diameter_is_exact(rng):
    from petlab.kernel import diameter

    for pts in (rng.normal(size=(700, 2)), rng.uniform(size=(900, 3)), np.r_[np.zeros((200, 2)), [[5.0, 5.0]]]):
        assert diameter(pts) == pytest.approx(float(petlab.disagreement(pts)), rel=1e-14)


def test_sparse_lambda_bar():
    from conftest import PAPER_A, PAPER_B, PAPER_P

    big = petlab.ring_graph(1002)  # large N: λ̄ = ρ(𝒜)² λmax(PBBᵀP) with ρ = 2 exactly, from eigsh
    s = petlab.MultiAgentSystem((PAPER_A, PAPER_B), big, P=PAPER_P, alpha=0.1)
    assert petlab.bounds.lambda_bar(s) == pytest.approx(4.0 * np.linalg.eigvalsh(s.PBBP)[-1], rel=1e-10)


def test_frames(paper_config):
    res = petlab.run_config(paper_config, horizon=1.0)
    ev = res.events_frame()
    assert list(ev.columns) == ["sender", "receiver", "event_time", "delay", "arrival_time", "lost"]
    assert len(ev) == len(res.messages["sender"])
    np.testing.assert_allclose(ev["arrival_time"] - ev["event_time"], ev["delay"])
    sf = res.summary_frame()
    assert sf["broadcasts"].tolist() == res.broadcast_counts.tolist()
    ens = petlab.simulate_batch(paper_config.system(), paper_config.x0, sampling_period=0.002, horizon=0.5,
                                eta=10.85, seeds=[0, 1], delays=[0.010, 0.012, 0.014], delay_bound=0.014)
    f = ens.summary_frame()
    assert len(f) == 8 and f.groupby("run")["broadcasts"].sum().tolist() == ens.broadcast_counts.sum(1).tolist()


@pytest.mark.parametrize("rule", ["theorem2", "periodic", "dynamic"])
def test_resuming_after_every_draw_changes_nothing(paper_system, monkeypatch, rule):
    """With one draw per refill the kernel stops and resumes at (almost) every broadcast; the run
    must still equal the oracle (every quantity carried across a resume lives in the run's state)."""
    import sys

    from conftest import PAPER_X0

    monkeypatch.setattr(sys.modules["petlab.simulate"], "BLOCK", 1)
    monkeypatch.setattr(sys.modules["petlab.simulate"], "BLOCK_PER_AGENT", 0)
    kw = dict(sampling_period=0.002, horizon=0.3, strategy=_rule(rule), eta=10.85, sigma=0.05 if rule == "dynamic" else 0.5,
              delay_bound=0.014, delays=petlab.RandomDelay([0.0, 0.010, 0.014], mode="per-neighbour"))
    faults = {"loss_probability": 0.2}
    res = petlab.simulate(paper_system, PAPER_X0, seed=2, faults=faults, **kw)
    ref = reference_simulate(paper_system, PAPER_X0, seed=2, loss_probability=0.2, **kw)
    _assert_matches(res, ref)


class DecayOnly(DynamicThreshold):
    """An internal variable with no forcing terms: ξ only decays, ξ(t_μ) = e^{-λhμ}."""

    name = "decay-only"

    def internal(self, ctx):
        return Internal(initial=50.0, decay=np.exp(-self.lam * ctx.h), forcing=())


def test_an_internal_variable_without_forcing_still_decays(paper_system):
    from conftest import PAPER_X0

    kw = dict(sampling_period=0.002, horizon=0.4, strategy=DecayOnly(), eta=1.0, sigma=0.05, delay_bound=0.014,
              delays=[0.010, 0.012, 0.014])
    res = petlab.simulate(paper_system, PAPER_X0, seed=1, **kw)
    _assert_matches(res, reference_simulate(paper_system, PAPER_X0, seed=1, **kw))


def test_models_older_than_the_power_table_are_bridged(paper_system, monkeypatch):
    """Each link's model is kept as sent and propagated on use from the table T[k] = M^k; with the
    table cut to its minimum (64 entries) most gaps between two messages on a link are longer than
    the table, and the run must still equal the oracle, with recorded models that follow
    y_ji(t_μ) = G y_ji(t_{μ−1}) between arrivals (eq:models)."""
    from conftest import PAPER_X0

    import petlab.kernel as kernel

    monkeypatch.setattr(kernel, "POWER_TABLE_FLOATS", 1)
    kw = dict(sampling_period=0.002, horizon=2.0, strategy="theorem3-state", eta=10.85, delay_bound=0.014,
              delays=[0.010, 0.012, 0.014])
    res = petlab.simulate(paper_system, PAPER_X0, seed=0, record_models=True, **kw)
    _assert_matches(res, reference_simulate(paper_system, PAPER_X0, seed=0, **kw))
    gaps = [np.diff(res.events[res.events[:, 1] == i + 1, 0]) for i in range(paper_system.N)]
    assert max(g.max() for g in gaps if len(g)) > 64, "the case must have gaps longer than the table"
    G = petlab.c2d_zoh(paper_system.A, paper_system.B, 0.002)[0]
    Y = res.y_neighbors
    snd, rcv = res.neighbor_links
    m = res.messages
    arrived = np.zeros(Y.shape[:2], dtype=bool)
    for s, r_, a in zip(m["sender"] - 1, m["receiver"] - 1, m["arrival_step"]):
        if 0 < a < len(Y):
            arrived[a, np.flatnonzero((snd == s) & (rcv == r_))[0]] = True
    step = np.einsum("ab,tlb->tla", G, Y[:-1])
    quiet = ~arrived[1:]
    assert quiet.sum() > 0.9 * quiet.size
    assert _rel(Y[1:][quiet], step[quiet]) < RTOL


@pytest.fixture(scope="module")
def weighted_system():
    g = petlab.Graph.from_edges([[1, 2], [2, 3], [3, 4], [4, 5], [5, 1], [1, 3]], weights=[0.5, 2.0, 1.0, 3.0, 0.25, 1.5])
    A = np.array([[0.2, -0.8], [0.26, 0.05]])
    B = np.array([[0.7], [-1.1]])
    x0 = np.random.default_rng(3).uniform(-2, 2, size=(5, 2))
    return petlab.MultiAgentSystem((A, B), g), x0


@pytest.mark.parametrize("mode", ["same", "per-neighbour"])
@pytest.mark.parametrize("rule", ["theorem2", "theorem3-state", "periodic", "zoh", "relative", "dynamic"])
def test_weighted_graphs_match_the_oracle(weighted_system, mode, rule):
    """Weights a_ij ≠ 1 enter z_i, z̆_i and u_i (eq:zidelay, eq:newinputs) through the kernel's
    weighted path; the oracle forms the same weighted sums its own way."""
    system, x0 = weighted_system
    sigma = 0.05 if rule in ("relative", "dynamic") else 0.5
    kw = dict(sampling_period=0.002, horizon=0.5, strategy=_rule(rule), eta=0.5, sigma=sigma, delay_bound=0.010,
              delays=petlab.RandomDelay([0.004, 0.006, 0.010], mode=mode))
    res = petlab.simulate(system, x0, seed=5, **kw)
    if rule != "periodic":
        assert 0 < res.triggered[1:].sum() < res.triggered[1:].size, "the case must exercise events"
    _assert_matches(res, reference_simulate(system, x0, seed=5, **kw))


@pytest.mark.parametrize("mode", ["same", "per-neighbour"])
def test_a_dead_time_matches_the_oracle(paper_system, mode):
    """A rule with a dead time of 25 steps (Strategy.dead_time, by ``with_dead_time`` and by
    ``"name:dead_time=25"``) = the oracle told the dead time by its own argument: events identical, states
    to 1e-10; no agent broadcasts twice within 25 steps, and without it agents do (the case exercises it)."""
    from conftest import PAPER_X0

    from petlab.strategies import with_dead_time

    kw = dict(sampling_period=0.002, horizon=1.0, eta=0.05, sigma=0.002, delay_bound=0.014,
              delays=petlab.RandomDelay([0.0, 0.004, 0.014], mode=mode))
    ref = reference_simulate(paper_system, PAPER_X0, seed=4, strategy=RelativeThreshold(), dead_time=25, **kw)
    res = petlab.simulate(paper_system, PAPER_X0, seed=4, strategy=with_dead_time(RelativeThreshold(), 25), **kw)
    _assert_matches(res, ref)
    assert res.params["dead_time_steps"] == 25
    free = petlab.simulate(paper_system, PAPER_X0, seed=4, strategy=RelativeThreshold(), **kw)
    gaps = [np.diff(np.flatnonzero(r.triggered[:, i])) for r in (res, free) for i in range(paper_system.N)]
    N = paper_system.N
    assert all(g.size >= 5 and g.min() >= 25 for g in gaps[:N])
    assert min(g.min() for g in gaps[N:]) < 25
    assert "dead_time_steps" not in free.params
    kw["eta"] = 1.0
    spec = reference_simulate(paper_system, PAPER_X0, seed=4, strategy="theorem3-state", dead_time=25, **kw)
    _assert_matches(petlab.simulate(paper_system, PAPER_X0, seed=4, strategy="theorem3-state:dead_time=25", **kw), spec)


def test_a_dead_time_is_checked():
    from petlab.strategies import get_strategy, with_dead_time

    for bad in ("theorem2:dead_time=1.5", "theorem2:dead_time=-1"):
        with pytest.raises(petlab.PetlabValueError, match="dead_time must be a whole number"):
            get_strategy(bad)
    with pytest.raises(petlab.PetlabValueError, match="steps"):
        with_dead_time("theorem2", -2)
    assert get_strategy("theorem2").dead_time == 0 and get_strategy("theorem2:dead_time=3").dead_time == 3
