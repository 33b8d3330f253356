"""The survivors of the first mutation run of petlab.simulate, petlab.results and petlab.sweep (issue 30).

Each test checks documented behaviour through the public API against the oracle (tests/reference.py) or an
independent numpy computation, on the general case: a weighted graph of agents with n = 3, delays with
p_min ≥ 1 (per neighbour and the same for every receiver), initial states without symmetry.  What a survivor
could not be told apart by is written in data/mutation/equivalent.toml.
"""

import numpy as np
import pytest
import scipy.linalg as sla
from reference import message_rows as _msgs
from reference import reference_simulate
from reference import rel_error as _rel

import petlab
from petlab.strategies import Internal, Strategy, const, internal, quad

RTOL = 1e-10
H = 0.002


@pytest.fixture(scope="module")
def three():
    """Four agents with n = 3 on a weighted graph, an initial state without symmetry."""
    A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-0.2, 0.1, 0.3]])
    B = np.array([[0.0], [0.3], [1.0]])
    g = petlab.Graph.from_edges([[1, 2], [2, 3], [3, 4], [4, 1], [1, 3]], weights=[0.5, 1.5, 2.0, 0.75, 3.0])
    x0 = np.random.default_rng(21).uniform(-3, 3, size=(4, 3)) * np.arange(1, 5)[:, None]
    return petlab.MultiAgentSystem((A, B), g, alpha=0.05), x0


def _pairmax(x):
    d = x[..., :, None, :] - x[..., None, :, :]
    return np.sqrt((d ** 2).sum(-1).max(axis=(-1, -2)))


def _same(res, ref):
    np.testing.assert_array_equal(res.triggered, ref["triggered"])
    assert _rel(res.x, ref["x"]) < RTOL
    assert _rel(res.delta, ref["delta"]) < RTOL
    assert _rel(res.threshold, ref["threshold"]) < RTOL
    np.testing.assert_array_equal(_msgs(res.messages), _msgs(ref["messages"]))
    dis = _pairmax(ref["x"])
    assert res.final_disagreement == pytest.approx(dis[-1], rel=RTOL)
    assert res.max_disagreement == pytest.approx(dis.max(), rel=RTOL)
    tail = max(1, len(dis) // 10)
    assert res.tail_disagreement == pytest.approx(dis[-tail:].max(), rel=RTOL)


@pytest.fixture(autouse=True)
def _the_driver_ends(monkeypatch):
    """Every simulation here needs a few kernel calls (refills, more room, progress pauses), never thousands: a
    driver that stops making progress fails instead of looping."""
    import petlab.kernel as kernel

    calls = []
    run = kernel.run

    def counted(*a, **kw):
        calls.append(1)
        assert len(calls) < 5000, "the simulation driver calls the kernel without making progress"
        return run(*a, **kw)

    monkeypatch.setattr(kernel, "run", counted)


KW = dict(sampling_period=H, horizon=0.3, strategy="theorem3-state", eta=0.3, delay_bound=0.008,
          delays=petlab.RandomDelay([0.002, 0.004, 0.008], mode="per-neighbour"))


# -- simulate: the defaults of simulate and simulate_batch ---------------------------------------------------
def test_the_default_seed_is_the_oracles(three):
    """simulate's seed and simulate_batch's seeds default to the same streams (seed 0), as the oracle's."""
    system, x0 = three
    ref = reference_simulate(system, x0, **KW)
    _same(petlab.simulate(system, x0, **KW), ref)
    _same(petlab.simulate_batch(system, x0, record="full", **KW)[0], ref)


def _unstable():
    """A sampled loop that diverges at h = 0.5 (eq:newinputs with every agent broadcasting)."""
    A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-0.2, 0.1, 0.3]])
    B = np.array([[0.0], [0.3], [1.0]])
    g = petlab.Graph.from_edges([[1, 2], [2, 3], [3, 1]], weights=[2.0, 1.0, 3.0])
    return petlab.MultiAgentSystem((A, B), g, alpha=0.05)


def test_simulate_refuses_an_unstable_sampled_loop_and_simulate_batch_runs_it():
    """simulate refuses a diverging sampled loop unless allow_unstable; simulate_batch allows it by default."""
    system = _unstable()
    x0 = np.array([[1.0, -0.5, 0.2], [0.3, 0.8, -1.0], [-0.7, 0.1, 0.4]])
    kw = dict(sampling_period=0.5, horizon=2.0, strategy="theorem2", eta=0.1)
    assert not petlab.preflight.sampled_loop(system, 0.5).stable
    with pytest.raises(petlab.PetlabValueError, match="allow_unstable"):
        petlab.simulate(system, x0, **kw)
    batch = petlab.simulate_batch(system, x0, record="full", **kw)
    _same(batch[0], reference_simulate(system, x0, **kw))


# -- simulate: validation of the per-run values -------------------------------------------------------------
def test_per_run_values_must_be_one_or_one_per_run(three):
    system, x0 = three
    with pytest.raises(petlab.PetlabValueError, match="eta must be a number or one value per run"):
        petlab.simulate_batch(system, x0, seeds=[1, 2, 3], **dict(KW, eta=[0.3, 0.6]))
    with pytest.raises(petlab.PetlabValueError, match="eta must be a number or one value per run"):
        petlab.simulate_batch(system, x0, **dict(KW, eta=[[0.3]]))
    for seeds in ([], [[1, 2]]):
        with pytest.raises(petlab.PetlabValueError, match="seeds must be an int or a non-empty sequence"):
            petlab.simulate_batch(system, x0, seeds=seeds, **KW)
    with pytest.raises(petlab.PetlabTypeError, match="eta, sigma and b of simulate"):
        petlab.simulate(system, x0, **dict(KW, eta=[0.3, 0.6]))


def test_one_value_is_shared_by_every_run(three):
    """One seed, one x0 and a one-element eta serve all M = 3 runs: each run is the oracle's with them."""
    system, x0 = three
    etas = [0.3, 0.6, 1.2]
    kw = dict(KW, eta=None)
    batch = petlab.simulate_batch(system, x0, seeds=5, record="full", **dict(kw, eta=etas))
    assert len(batch) == 3
    for r in range(3):
        _same(batch[r], reference_simulate(system, x0, seed=5, **dict(kw, eta=etas[r])))
    one = petlab.simulate_batch(system, [x0, -x0[::-1]], seeds=[4], record="full", **dict(kw, eta=[0.6]))
    for r, x in enumerate([x0, -x0[::-1]]):
        _same(one[r], reference_simulate(system, x, seed=4, **dict(kw, eta=0.6)))


# -- simulate: faults ---------------------------------------------------------------------------------------
def test_faults_are_validated_and_a_blackout_of_agent_1_silences_it(three):
    system, x0 = three
    with pytest.raises(petlab.PetlabValueError, match="loss_probability"):
        petlab.simulate(system, x0, faults={"loss_probability": 1.0}, **KW)
    kw = dict(KW, horizon=0.3)
    res = petlab.simulate(system, x0, seed=2, faults={"blackouts": [[1, 0.05, 0.2]]}, **kw)
    _same(res, reference_simulate(system, x0, seed=2, blackouts=[(1, 0.05, 0.2)], **kw))
    assert not res.triggered[25:100, 0].any() and res.suppressed[25:100, 0].any()


def test_a_delay_model_without_a_maximum_defaults_to_a_zero_bound(three):
    """delay_bound defaults to 0 for a trace without max_seconds: every delayed message is above the bound."""
    system, x0 = three
    trace = petlab.TraceDelay(lambda s, r, k, rng: 0.002 * (1 + (s + 2 * r + k) % 3))
    kw = dict(KW, strategy="theorem2", delays=trace, delay_bound=None)
    res = petlab.simulate(system, x0, seed=1, faults={"allow_delay_above_bound": True}, **kw)
    _same(res, reference_simulate(system, x0, seed=1, **kw))
    assert res.params["delay_bound"] == 0 and res.params["delay_bound_steps"] == 0
    d = res.messages["delay_steps"]
    assert res.messages_above_bound == int((d > 0).sum()) > 0


def test_a_trace_whose_delay_just_fills_the_buckets(three):
    """delay_bound 2 steps (3 arrival buckets), delays up to exactly 3 steps: the buckets must grow."""
    import petlab.kernel as kernel

    system, x0 = three
    trace = petlab.TraceDelay(lambda s, r, k, rng: 0.002 * (1 + (s + r + k) % 3))
    kw = dict(KW, strategy="theorem2", delays=trace, delay_bound=0.004)
    grown = []
    rebucket = kernel.rebucket
    mp = pytest.MonkeyPatch()
    mp.setattr(kernel, "rebucket", lambda st, QB: (grown.append(QB), rebucket(st, QB)))
    try:
        res = petlab.simulate(system, x0, seed=1, faults={"allow_delay_above_bound": True}, **kw)
    finally:
        mp.undo()
    _same(res, reference_simulate(system, x0, seed=1, **kw))
    assert res.messages["delay_steps"].max() == 3 and grown
    assert res.messages_above_bound == int((res.messages["delay_steps"] > 2).sum()) > 0


# -- simulate: a user's rule --------------------------------------------------------------------------------
class Dynamic(Strategy):
    """‖e‖² > σ‖z‖² + ξ_i, ξ_i ← decay ξ_i + forcing (a user's dynamic rule); ``forcing=False``: none."""

    name = "dynamic"

    def __init__(self, forcing=True, per_agent=False):
        self.forcing, self.per_agent = forcing, per_agent

    def delta_terms(self, ctx):
        return [quad("e", np.eye(ctx.n))]

    def threshold_terms(self, ctx):
        s = np.array([ctx.sigma]) if self.per_agent else ctx.sigma
        return [quad("z", np.eye(ctx.n), s), internal(1.0)]

    def internal(self, ctx):
        forcing = (quad("z", np.eye(ctx.n), 0.0001), const(0.001)) if self.forcing else ()
        return Internal(initial=np.linspace(0.01, 0.04, ctx.system.N), decay=0.9, forcing=forcing)


@pytest.mark.parametrize("forcing", [True, False])
def test_a_dynamic_rule_with_and_without_forcing_matches_the_oracle(three, forcing):
    system, x0 = three
    kw = dict(KW, strategy=Dynamic(forcing), sigma=0.002, horizon=0.6)
    res = petlab.simulate(system, x0, seed=3, **kw)
    _same(res, reference_simulate(system, x0, seed=3, **kw))
    assert 0 < res.triggered[1:].sum() < res.triggered[1:].size


def test_a_one_element_coefficient_is_shared_by_every_agent(three):
    system, x0 = three
    kw = dict(KW, sigma=0.002, horizon=0.6)
    res = petlab.simulate(system, x0, seed=3, **dict(kw, strategy=Dynamic(per_agent=True)))
    _same(res, reference_simulate(system, x0, seed=3, **dict(kw, strategy=Dynamic())))
    assert res.triggered[1:].any()


class _Changing(Strategy):
    """A rule whose terms change with η: its runs cannot share one kernel call."""

    name = "changing"

    def __init__(self, what):
        self.what = what

    def delta_terms(self, ctx):
        if self.what == "vector":
            return [quad("e" if ctx.eta < 1 else "z_breve", np.eye(ctx.n))]
        return [quad("e", np.eye(ctx.n))]

    def threshold_terms(self, ctx):
        if self.what == "count":
            return [quad("z", np.eye(ctx.n), 0.1)] + ([const(ctx.eta)] if ctx.eta < 1 else [])
        return [quad("z", np.eye(ctx.n), 0.1), const(ctx.eta)]


@pytest.mark.parametrize("what", ["count", "vector"])
def test_a_batch_refuses_runs_that_declare_different_terms(three, what):
    system, x0 = three
    with pytest.raises(petlab.PetlabValueError, match="every run of a batch must declare the same terms"):
        petlab.simulate_batch(system, x0, seeds=[1, 2], **dict(KW, strategy=_Changing(what), eta=[0.5, 2.0]))


class _NoInternal(Strategy):
    name = "no-internal"

    def delta_terms(self, ctx):
        return [quad("e", np.eye(ctx.n))]

    def threshold_terms(self, ctx):
        return [internal(1.0), const(ctx.eta)]


def test_an_internal_term_needs_an_internal_variable(three):
    system, x0 = three
    with pytest.raises(petlab.PetlabValueError, match="declares no internal"):
        petlab.simulate(system, x0, **dict(KW, strategy=_NoInternal()))


# -- simulate: the progress bar, the recording's memory, non-finite states ------------------------------------
def test_the_progress_bar_counts_every_step_and_changes_nothing(three, monkeypatch):
    """progress=True: the bar's total and its count are steps × runs, and the runs are those without it."""
    import tqdm.auto

    bars = []

    class Bar:
        def __init__(self, total, **kw):
            self.total, self.n, self.calls = total, 0, 0
            bars.append(self)

        def update(self, k):
            self.calls += 1
            assert self.calls < 10_000, "the progress loop does not advance"
            self.n += k

        def close(self):
            pass

    monkeypatch.setattr(tqdm.auto, "tqdm", Bar)
    system, x0 = three
    kw = dict(KW, eta=[0.3, 0.6])
    plain = petlab.simulate_batch(system, x0, seeds=[1, 2], record="full", **kw)
    shown = petlab.simulate_batch(system, x0, seeds=[1, 2], record="full", progress=True, **kw)
    steps = plain.params["steps"]
    assert len(bars) == 1 and bars[0].total == bars[0].n == 2 * steps
    for r in range(2):
        np.testing.assert_array_equal(shown[r].triggered, plain[r].triggered)
        np.testing.assert_array_equal(shown[r].x, plain[r].x)


def test_the_memory_limit_is_the_recorded_arrays_bytes(three):
    """With record_models the estimate of the recorded arrays is their bytes exactly: that limit passes and one
    byte less is refused."""
    system, x0 = three
    kw = dict(KW, horizon=0.05)
    res = petlab.simulate(system, x0, record_models=True, **kw)
    arrays = ("x", "z", "u", "delta", "threshold", "triggered", "suppressed", "y_self", "y_neighbors")
    total = sum(getattr(res, a).nbytes for a in arrays)
    assert res.y_neighbors.shape[1] == 2 * len(system.graph.edges)
    petlab.simulate(system, x0, record_models=True, memory_limit=total, **kw)
    with pytest.raises(petlab.PetlabValueError, match="memory"):
        petlab.simulate(system, x0, record_models=True, memory_limit=total - 1, **kw)


def _diverging():
    A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-0.2, 0.1, 0.3]]) * 40 + 60 * np.eye(3)
    B = np.array([[0.0], [0.3], [1.0]])
    g = petlab.Graph.from_edges([[1, 2], [2, 3], [3, 1]], weights=[2.0, 1.0, 3.0])
    return petlab.MultiAgentSystem((A, B), g, alpha=0.05)


def test_a_diverging_run_names_its_run_only_in_a_batch():
    system = _diverging()
    x0 = np.array([[1.0, -0.5, 0.2], [0.3, 0.8, -1.0], [-0.7, 0.1, 0.4]])
    kw = dict(sampling_period=0.05, horizon=20.0, strategy="theorem2", eta=0.1, allow_unstable=True)
    with pytest.raises(petlab.NonFiniteStateError) as one:
        petlab.simulate(system, x0, **kw)
    assert " in run " not in str(one.value)
    with pytest.raises(petlab.NonFiniteStateError, match=r"\) in run 0 for agent"):
        petlab.simulate_batch(system, x0, seeds=[0, 1], **kw)


# -- simulate: the continuous baseline (eq:ContInput) ----------------------------------------------------------
def test_the_continuous_baseline_against_the_matrix_exponential(three):
    """'continuous': x(t) = e^{(I⊗A + c L⊗BF) t} x0 at the samples, u = cF z, no events, no messages."""
    system, x0 = three
    N, n = x0.shape
    h, T = 0.01, 0.6  # 61 instants: a tail of 6 (61 // 10), not 5 (61 // 11)
    res = petlab.simulate(system, x0, sampling_period=h, horizon=T, strategy="continuous", eta=0.3)
    L = system.graph.laplacian
    Acl = np.kron(np.eye(N), system.A) + system.c * np.kron(L, system.B @ system.F)
    steps = int(np.ceil(T / h - 1e-9))
    t = np.arange(steps + 1) * h
    x = np.stack([(sla.expm(Acl * tk) @ x0.ravel()).reshape(N, n) for tk in t])
    np.testing.assert_allclose(res.t, t, rtol=0, atol=1e-15)
    assert res.x.shape == x.shape and _rel(res.x, x) < RTOL
    z = np.einsum("ij,tjk->tik", L, x)
    assert _rel(res.z, z) < RTOL
    u = system.c * z[:-1] @ system.F.T
    assert res.u.shape == u.shape and _rel(res.u, u) < RTOL
    for a in ("delta", "threshold"):
        assert getattr(res, a).shape == (steps + 1, N) and np.isnan(getattr(res, a)).all()
    for a in ("triggered", "suppressed"):
        assert getattr(res, a).shape == (steps + 1, N) and not getattr(res, a).any()
    dis = _pairmax(x)
    tail = max(1, len(dis) // 10)
    s = res.summary()
    assert s["broadcasts"] == [0] * N and s["messages_lost"] == 0 and s["messages_above_bound"] == 0
    assert s["triggers_suppressed"] == 0
    assert s["final_disagreement"] == pytest.approx(dis[-1], rel=RTOL)
    assert s["max_disagreement"] == pytest.approx(dis.max(), rel=RTOL)
    assert res.tail_disagreement == pytest.approx(dis[-tail:].max(), rel=RTOL)
    assert dis[-tail:].max() < dis[:-tail].min()  # the tail is the last instants, not more
    assert res.events.shape == (0, 2) and len(res.event_steps(1)) == 0
    with pytest.raises(petlab.PetlabValueError, match="need a sampled strategy"):
        petlab.simulate(system, x0, sampling_period=h, horizon=T, strategy="continuous", eta=0.3,
                        faults={"loss_probability": 0.3})


# -- simulate: the disagreement is exact up to 64 agents -----------------------------------------------------
def test_64_agents_take_the_disagreement_at_every_instant():
    A = np.array([[0.2, -0.8], [0.26, 0.05]])
    B = np.array([[0.7], [-1.1]])
    P = np.array([[0.5859, -0.1575], [-0.1575, 0.4274]])
    g = petlab.ring_with_chords(64, 6.0, seed=1)
    system = petlab.MultiAgentSystem((A, B), g, P=P, alpha=0.1)
    x0 = np.random.default_rng(2).uniform(-4, 4, size=(64, 2)) + np.linspace(0, 3, 64)[:, None]
    kw = dict(sampling_period=H, horizon=0.08, strategy="theorem2", eta=20.0,
              delays=petlab.RandomDelay([0.002, 0.004], mode="same"), delay_bound=0.004)
    res = petlab.simulate(system, x0, seed=4, **kw)
    summ = petlab.simulate(system, x0, seed=4, record="summary", **kw)
    dis = _pairmax(res.x)
    np.testing.assert_allclose(res.disagreement, dis, rtol=1e-12)
    tail = max(1, len(dis) // 10)
    assert np.argmax(dis[-tail:]) == 0 and (len(dis) - tail) % 2 == 1  # the tail's largest at an odd instant
    for r in (res, summ):
        assert r.max_disagreement == pytest.approx(dis.max(), rel=1e-12)
        assert r.final_disagreement == pytest.approx(dis[-1], rel=1e-12)
        assert r.tail_disagreement == pytest.approx(dis[-tail:].max(), rel=1e-12)


@pytest.mark.parametrize("horizon", [0.02, 0.036])
def test_a_short_run_has_a_tail_of_one_instant(three, horizon):
    """steps + 1 = 11 or 19 instants: the tail is max(1, (steps + 1) // 10) = 1 instant, the last."""
    system, x0 = three
    kw = dict(KW, horizon=horizon)
    for record in ("full", "summary"):
        res = petlab.simulate(system, x0, seed=2, record=record, **kw)
        ref = reference_simulate(system, x0, seed=2, **kw)
        dis = _pairmax(ref["x"])
        assert len(dis) in (11, 19) and dis[-2] != dis[-1]
        assert res.tail_disagreement == pytest.approx(dis[-1], rel=RTOL)
        assert res.final_disagreement == pytest.approx(dis[-1], rel=RTOL)


def test_a_coefficient_of_the_wrong_length_is_refused(three):
    system, x0 = three

    class Wrong(Strategy):
        name = "wrong"

        def delta_terms(self, ctx):
            return [quad("e", np.eye(ctx.n), [1.0, 2.0])]

    with pytest.raises(petlab.PetlabValueError, match=r"a coefficient has 2 values; expected 1 or N = 4"):
        petlab.simulate(system, x0, **dict(KW, strategy=Wrong()))


def test_a_delay_bound_of_too_many_periods_is_refused(three):
    from petlab.preflight import MAX_DELAY_STEPS

    system, x0 = three
    with pytest.raises(petlab.PetlabValueError, match="delay_bound / sampling_period"):
        petlab.simulate(system, x0, **dict(KW, delay_bound=2 * MAX_DELAY_STEPS * H))


def test_an_overflowing_trigger_names_its_agent(three):
    """Only agent 3's δ_i can overflow (its coefficient is 1e308): the error names agent 3 and the step."""
    system, x0 = three

    class Loud(Strategy):
        name = "loud"

        def delta_terms(self, ctx):
            return [quad("z", np.eye(ctx.n), [1.0, 1.0, 1e308, 1.0])]

    with pytest.raises(petlab.NonFiniteStateError, match=r"overflowed at step \d+ .* for agent 3 with strategy"):
        petlab.simulate(system, x0, **dict(KW, strategy=Loud()))


# -- results: the result objects ---------------------------------------------------------------------------
@pytest.fixture(scope="module")
def lossy(three):
    """A full run with losses and delays above the bound, and its oracle."""
    system, x0 = three
    kw = dict(KW, delays=petlab.RandomDelay([0.002, 0.004, 0.012], mode="per-neighbour"))
    res = petlab.simulate(system, x0, seed=6, faults={"loss_probability": 0.2, "allow_delay_above_bound": True}, **kw)
    ref = reference_simulate(system, x0, seed=6, loss_probability=0.2, **kw)
    return res, ref


def test_the_frames_of_a_run(lossy):
    res, ref = lossy
    _same(res, ref)
    m = _msgs(ref["messages"])  # sender, receiver, event step, delay steps, arrival step (-1: lost)
    ev = res.events_frame()
    got = np.column_stack([ev["sender"], ev["receiver"], np.rint(ev["event_time"] / H),
                           np.rint(ev["delay"] / H), np.where(ev["lost"], -1, np.rint(ev["arrival_time"] / H))])
    np.testing.assert_array_equal(got[np.lexsort(got.T[::-1])], m)
    assert ev["lost"].sum() == res.messages_lost == (m[:, 4] < 0).sum() > 0
    assert ev["arrival_time"].isna().sum() == res.messages_lost
    np.testing.assert_allclose(ev["event_time"] + ev["delay"], ev["arrival_time"].where(~ev["lost"],
                               ev["event_time"] + ev["delay"]), rtol=1e-12)
    sf = res.summary_frame()
    s = res.summary()
    trig = ref["triggered"]
    assert sf["agent"].tolist() == [1, 2, 3, 4]
    assert sf["broadcasts"].tolist() == trig.sum(axis=0).tolist() == s["broadcasts"]
    gaps = [np.diff(np.flatnonzero(trig[:, i])).min() * H for i in range(4)]
    np.testing.assert_allclose(sf["min_inter_event_time"], gaps, rtol=1e-12)
    dis = _pairmax(ref["x"])
    assert (sf["final_disagreement"] == s["final_disagreement"]).all()
    assert s["final_disagreement"] == pytest.approx(dis[-1], rel=RTOL)
    assert (sf["max_disagreement"] == s["max_disagreement"]).all() and (sf["strategy"] == "theorem3-state").all()


def test_the_states_between_samples_are_exact(lossy, three):
    """state_at and dense against e^{[[A, B], [0, 0]] τ} from the recorded x(t_μ) and u(t_μ)."""
    res, _ = lossy
    system, _ = three
    n, m = system.n, system.B.shape[1]
    aug = np.zeros((n + m, n + m))
    aug[:n, :n], aug[:n, n:] = system.A, system.B
    times = np.array([0.0, 0.0013, 0.002, 0.0517, 0.1, 0.2999, 0.3])
    got = res.state_at(times)
    for k, tk in enumerate(times):
        mu = min(int(np.floor(tk / H + 1e-9)), res.steps)
        tau = tk - mu * H
        if mu == res.steps or tau < 1e-15:
            want = res.x[mu]
        else:
            E = sla.expm(aug * tau)
            want = res.x[mu] @ E[:n, :n].T + res.u[mu] @ E[:n, n:].T
        assert _rel(got[k], want) < 1e-12
    t, xs = res.dense(4)
    np.testing.assert_allclose(t, np.r_[np.arange(4 * res.steps) * H / 4, res.steps * H], rtol=1e-12, atol=1e-15)
    np.testing.assert_array_equal(xs[::4], res.x)
    assert _rel(xs, res.state_at(t)) < 1e-12
    with pytest.raises(petlab.PetlabValueError, match=r"times must lie in \[0, 0.3\]"):
        res.state_at([0.31])
    with pytest.raises(petlab.PetlabValueError, match=r"times must lie in"):
        res.state_at([-0.001])


def test_the_continuous_states_between_samples(three):
    system, x0 = three
    N, n = x0.shape
    res = petlab.simulate(system, x0, sampling_period=0.01, horizon=0.2, strategy="continuous", eta=0.3)
    Acl = np.kron(np.eye(N), system.A) + system.c * np.kron(system.graph.laplacian, system.B @ system.F)
    times = np.array([0.0, 0.004, 0.0137, 0.2])
    want = np.stack([(sla.expm(Acl * tk) @ x0.ravel()).reshape(N, n) for tk in times])
    assert _rel(res.state_at(times), want) < RTOL
    t, xs = res.dense(3)
    np.testing.assert_allclose(t, np.r_[np.arange(3 * 20) * 0.01 / 3, 0.2], rtol=1e-12, atol=1e-15)
    assert _rel(xs, np.stack([(sla.expm(Acl * tk) @ x0.ravel()).reshape(N, n) for tk in t])) < RTOL


def test_a_batch_run_by_run(three):
    system, x0 = three
    x0s = np.stack([x0, -x0[::-1], 0.5 * x0 + 1])
    etas, seeds = [0.3, 0.6, 0.2], [3, 1, 2]
    batch = petlab.simulate_batch(system, x0s, seeds=seeds, eta=etas, record="full",
                                  faults={"loss_probability": 0.1},
                                  **{k: v for k, v in KW.items() if k != "eta"})
    assert len(batch) == batch.runs == 3 and batch.seeds.tolist() == seeds and batch.h == H and batch.steps == 150
    refs = [reference_simulate(system, x0s[r], seed=seeds[r], eta=etas[r], loss_probability=0.1,
                               **{k: v for k, v in KW.items() if k != "eta"}) for r in range(3)]
    for r, run in enumerate(batch):
        _same(run, refs[r])
        assert run.params["seed"] == seeds[r] and run.params["eta"] == etas[r]
        assert batch.summary(r) == run.summary() == batch[r - 3].summary()
        for agent in (1, 4):
            np.testing.assert_array_equal(batch.event_steps(r, agent), np.flatnonzero(refs[r]["triggered"][:, agent - 1]))
        assert run.messages_lost == sum(1 for msg in refs[r]["messages"] if msg[4] < 0)
    assert batch.summary(-1) == batch[2].summary()
    for bad in (3, -4):
        with pytest.raises(petlab.PetlabValueError, match="run"):
            batch[bad]
    with pytest.raises(petlab.PetlabValueError, match="run"):
        batch.event_steps(3, 1)
    with pytest.raises(petlab.PetlabValueError, match="agent"):
        batch.event_steps(0, 5)
    sf = batch.summary_frame()
    assert len(sf) == 12 and sf["run"].tolist() == np.repeat(np.arange(3), 4).tolist()
    assert sf["seed"].tolist() == np.repeat(seeds, 4).tolist() and sf["eta"].tolist() == np.repeat(etas, 4).tolist()
    assert sf["agent"].tolist() == [1, 2, 3, 4] * 3
    assert sf["broadcasts"].tolist() == np.concatenate([r["triggered"].sum(axis=0) for r in refs]).tolist()
    dis = [_pairmax(r["x"]) for r in refs]
    np.testing.assert_allclose(sf["final_disagreement"], np.repeat([d[-1] for d in dis], 4), rtol=RTOL)
    np.testing.assert_allclose(sf["max_disagreement"], np.repeat([d.max() for d in dis], 4), rtol=RTOL)
    ef = batch.events_frame()
    assert ef["run"].tolist() == sum(([r] * len(refs[r]["messages"]) for r in range(3)), [])


def test_states_decimated_and_the_lyapunov_function(three):
    """record='states', decimate=7: x, V = χᵀ(ℒ⊗P)χ (eq:LyapV) and the disagreement at every 7th instant and the
    last, equal to the full run's."""
    system, x0 = three
    full = petlab.simulate(system, x0, seed=2, **KW)
    st = petlab.simulate(system, x0, seed=2, record="states", decimate=7, **KW)
    keep = np.r_[np.arange(0, 151, 7), 150]
    np.testing.assert_array_equal(st.t, keep * H)
    np.testing.assert_array_equal(st.x, full.x[keep])
    Lhat = np.kron(system.graph.laplacian, system.P)
    V = np.array([c.ravel() @ Lhat @ c.ravel() for c in full.x])
    assert _rel(full.V, V) < 1e-12 and _rel(st.V, V[keep]) < 1e-12
    np.testing.assert_allclose(st.disagreement, _pairmax(full.x[keep]), rtol=1e-12)
    assert st.summary() == full.summary() and st.delta is None
    with pytest.raises(petlab.PetlabValueError, match=r"u was not recorded \(record='states'\); simulate with "
                                                      r"record='full'"):
        st.state_at([0.01])


def test_many_events_grow_the_event_list_and_the_message_log(three):
    """A periodic run broadcasts far more than the initial event list (64 + 16N) and message log hold: the driver
    grows them and every event and message is kept."""
    system, x0 = three
    kw = dict(KW, strategy="periodic", horizon=0.4)
    res = petlab.simulate(system, x0, seed=8, **kw)
    ref = reference_simulate(system, x0, seed=8, **kw)
    _same(res, ref)
    assert len(res.events) > 4 * (64 + 16 * 4)
    np.testing.assert_array_equal(res.events, np.argwhere(ref["triggered"]) + [0, 1])
    summ = petlab.simulate(system, x0, seed=8, record="summary", **kw)
    np.testing.assert_array_equal(summ.events, res.events)
    assert summ.summary() == res.summary()


def test_the_memory_limit_of_states_and_summary(three):
    """record='states' keeps the states at the recorded instants (their bytes are the estimate); 'summary' keeps
    no array, so a limit of one byte runs a batch of two."""
    system, x0 = three
    st = petlab.simulate(system, x0, seed=2, record="states", decimate=7, **KW)
    assert len(st.t) == 151 // 7 + 2
    petlab.simulate(system, x0, seed=2, record="states", decimate=7, memory_limit=st.x.nbytes, **KW)
    with pytest.raises(petlab.PetlabValueError, match="memory"):
        petlab.simulate(system, x0, seed=2, record="states", decimate=7, memory_limit=st.x.nbytes - 1, **KW)
    summ = petlab.simulate_batch(system, x0, seeds=[1, 2], memory_limit=1, **KW)
    assert summ.x is None and len(summ) == 2
    every = petlab.simulate(system, x0, seed=2, record="states", **KW)  # decimate 1: never below the states' bytes
    with pytest.raises(petlab.PetlabValueError, match="memory"):
        petlab.simulate(system, x0, seed=2, record="states", memory_limit=every.x.nbytes - 1, **KW)


def _scalar_ring(N):
    g = petlab.Graph.from_edges([[i, i % N + 1] for i in range(1, N + 1)])
    return petlab.MultiAgentSystem((np.array([[0.1]]), np.array([[1.0]])), g, P=np.array([[1.0]]))


def test_the_ultimate_bound_up_to_1000_states():
    """disagreement_bound: sqrt(N η / (β λ_min(P))) up to N·n = 1000, None above (and no verdict)."""
    for N in (1000, 1001):
        system = _scalar_ring(N)
        x0 = np.linspace(-1.0, 1.0, N)[:, None] ** 3
        res = petlab.simulate(system, x0, sampling_period=0.01, horizon=0.02, strategy="theorem2", eta=0.5,
                              allow_unstable=True)  # c = 1/λ₂ of a long ring is large: two steps only
        s = res.summary()
        if N == 1000:
            bound = np.sqrt(N * 0.5 / (system.beta * 1.0))
            assert s["disagreement_bound"] == pytest.approx(bound, rel=1e-10)
            assert s["consensus_kept"] == bool(res.tail_disagreement <= bound)
        else:
            assert s["disagreement_bound"] is None and s["consensus_kept"] is None


def test_dense_by_default_has_ten_points_per_interval(lossy):
    res, _ = lossy
    t, xs = res.dense()
    t10, xs10 = res.dense(10)
    np.testing.assert_array_equal(t, t10)
    np.testing.assert_array_equal(xs, xs10)
    assert len(t) == 10 * res.steps + 1


@pytest.mark.parametrize("eta", [10.0, 30.0])
def test_the_event_lists_of_agents_with_one_or_two_broadcasts(three, eta):
    """Agents with only the initial exchange (inf) or exactly one more broadcast (its gap): event_steps,
    event_times and min_inter_event_time per agent, from the oracle's triggers."""
    system, x0 = three
    kw = dict(KW, eta=eta, horizon=0.1)
    res = petlab.simulate(system, x0, seed=6, **kw)
    ref = reference_simulate(system, x0, seed=6, **kw)
    _same(res, ref)
    counts = ref["triggered"].sum(axis=0)
    assert 2 in counts.tolist() and (eta == 10.0 or 1 in counts.tolist())
    for i in range(4):
        ev = np.flatnonzero(ref["triggered"][:, i])
        np.testing.assert_array_equal(res.event_steps(i + 1), ev)
        np.testing.assert_allclose(res.event_times(i + 1), ev * H, rtol=1e-12)
        want = np.diff(ev).min() * H if len(ev) > 1 else np.inf
        assert res.min_inter_event_time[i] == pytest.approx(want, rel=1e-12)
        assert res.summary()["min_inter_event_time"][i] == pytest.approx(want, rel=1e-12)
    batch = petlab.simulate_batch(system, x0, seeds=[6, 6], record="full", **kw)
    ef = batch.events_frame()
    assert ef.index.tolist() == list(range(2 * len(ref["messages"])))
    assert ef["run"].tolist() == [0] * len(ref["messages"]) + [1] * len(ref["messages"])


# -- sweep: a grid's rows against the oracle ------------------------------------------------------------------
def test_a_sweep_batch_row_by_row_against_the_oracle():
    """A ring of 5 agents (initial states drawn from SeedSequence([seed, N])), η × σ × seed in batches: every
    row's metrics from the oracle's run of that configuration."""
    from petlab import sweep
    from petlab.config import config_from_dict
    from petlab.paths import PAPER_EXAMPLE

    raw = {"base": {"config": str(PAPER_EXAMPLE), "run": {"horizon": 0.4}},
           "grid": {"graph": ["ring"], "agents": [5], "delay_bound": [0.012], "eta": [2.0, 10.85],
                    "sigma": [0.3, 0.6], "seed": [0, 1]}}
    grid = sweep.grid_from_dict(raw)
    specs = grid.runs()
    assert [s["run"] for s in specs] == list(range(8))
    groups: dict = {}
    for s in specs:
        groups.setdefault(sweep.batch_key(s), []).append(s)
    assert len(groups) == 1
    rows = {s["run"]: row for batch in groups.values() for s, row in sweep.run_batch(batch)}
    base = grid.base
    lo, hi = float(base.x0.min()), float(base.x0.max())
    for s in specs:
        cfg = config_from_dict(s["config"])
        p = grid.points()[s["run"]]
        assert (cfg.eta, cfg.sigma, cfg.seed) == (p["eta"], p["sigma"], p["seed"])
        x0 = np.random.default_rng(np.random.SeedSequence([p["seed"], 5])).uniform(lo, hi, size=(5, base.x0.shape[1]))
        np.testing.assert_array_equal(cfg.x0, x0)
        assert cfg.delay_set == [round(v * 0.012 / base.delay_bound, 12) for v in base.delay_set]
        system = cfg.system()
        ref = reference_simulate(system, x0, sampling_period=cfg.sampling_period, horizon=cfg.horizon,
                                 strategy=cfg.strategy, eta=cfg.eta, sigma=cfg.sigma, b=cfg.b,
                                 delay_bound=cfg.delay_bound, delays=cfg.delay_model(), seed=cfg.seed)
        counts = ref["triggered"].sum(axis=0)
        gaps = [np.diff(np.flatnonzero(ref["triggered"][:, i])) for i in range(5)]
        miet = min(g.min() * cfg.sampling_period if len(g) else np.inf for g in gaps)
        dis = _pairmax(ref["x"])
        row = rows[s["run"]]
        assert row["status"] == "ok" and row["x0"] == "drawn" and row["graph"] == "ring" and row["agents"] == 5
        assert row["broadcasts_total"] == counts.sum() and row["broadcasts_max"] == counts.max()
        assert row["broadcasts_mean"] == pytest.approx(counts.mean(), rel=1e-12)
        assert row["min_inter_event_time"] == pytest.approx(miet, rel=1e-12)
        assert row["min_inter_event_above_d"] == bool(miet > cfg.delay_bound)
        assert row["final_disagreement"] == pytest.approx(dis[-1], rel=RTOL)
        assert row["max_disagreement"] == pytest.approx(dis.max(), rel=RTOL)
        bound = np.sqrt(5 * cfg.eta / (system.beta * np.linalg.eigvalsh(system.P)[0]))
        assert row["disagreement_bound"] == pytest.approx(bound, rel=1e-10)
        assert row["final_within_bound"] == bool(dis[-1] <= bound)
        assert row["delay_steps"] == 6 and row["eta"] == cfg.eta and row["seed"] == cfg.seed
