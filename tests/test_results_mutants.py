"""The summary numbers of a run (petlab.results, petlab.simulate) against the recorded arrays (issue 30).

Every field of ``summary()`` a table or a claim uses — broadcasts, minimum inter-event times, the final,
largest and tail disagreement, lost / late messages, suppressed triggers, the ultimate bound and the
consensus verdict — is recomputed here from the full record (states, triggers, messages) by its definition,
on a weighted graph, per-neighbour delays with p_min ≥ 1, losses, a blackout and delays above the bound; the
exact states between samples against the augmented matrix exponential; a batch run by run; N > 64 (the
disagreement's stride).
"""

import numpy as np
import pytest
import scipy.linalg as sla

import petlab

H = 0.002
A = np.array([[0.2, -0.8], [0.26, 0.05]])
B = np.array([[0.7], [-1.1]])
P = np.array([[0.5859, -0.1575], [-0.1575, 0.4274]])


@pytest.fixture(scope="module")
def system():
    g = petlab.Graph.from_edges([[1, 2], [2, 3], [3, 4], [4, 5], [5, 1], [1, 3]],
                                weights=[0.5, 2.0, 1.0, 3.0, 0.25, 1.5])
    return petlab.MultiAgentSystem((A, B), g, P=P)


@pytest.fixture(scope="module")
def x0():
    return np.random.default_rng(3).uniform(-2, 2, size=(5, 2)) * np.arange(1, 6)[:, None]


KW = dict(sampling_period=H, horizon=0.8, strategy="theorem3-state", eta=0.5, delay_bound=0.006,
          delays=petlab.RandomDelay([0.002, 0.004, 0.010], mode="per-neighbour"))
FAULTS = petlab.Faults(loss_probability=0.2, blackouts=((2, 0.1, 0.3),), allow_delay_above_bound=True)


@pytest.fixture(scope="module")
def run(system, x0):
    return petlab.simulate(system, x0, seed=7, faults=FAULTS, **KW)


def _pairmax(x):
    d = x[..., :, None, :] - x[..., None, :, :]
    return np.sqrt((d ** 2).sum(-1).max(axis=(-1, -2)))


def test_every_summary_field_from_the_record(run, system):
    s = run.summary()
    trig = run.triggered
    steps = run.steps
    assert steps == 400 and trig.shape == (401, 5) and trig[0].all()  # the initial exchange
    assert s["strategy"] == "theorem3-state"
    assert s["broadcasts"] == trig.sum(axis=0).tolist()
    for i in range(5):
        ev = np.flatnonzero(trig[:, i])
        np.testing.assert_array_equal(run.event_steps(i + 1), ev)
        np.testing.assert_allclose(run.event_times(i + 1), ev * H)
        gap = np.diff(ev).min() * H if len(ev) > 1 else np.inf
        assert s["min_inter_event_time"][i] == pytest.approx(gap, rel=1e-12)
    dis = _pairmax(run.x)
    assert s["final_disagreement"] == pytest.approx(dis[-1], rel=1e-12)
    assert s["max_disagreement"] == pytest.approx(dis.max(), rel=1e-12)
    tail = max(1, (steps + 1) // 10)
    assert run.tail_disagreement == pytest.approx(dis[-tail:].max(), rel=1e-12)
    assert run.tail_disagreement != pytest.approx(dis[-tail - 1:].max(), rel=1e-12) or \
        dis[-tail - 1] <= dis[-tail:].max()
    m = run.messages
    assert s["messages_lost"] == int((m["arrival_step"] < 0).sum()) > 0
    p_bound = 3
    assert s["messages_above_bound"] == int((m["delay_steps"] > p_bound).sum()) > 0
    assert s["triggers_suppressed"] == int(run.suppressed.sum()) > 0
    assert not trig[51:151, 1].any() and run.suppressed[51:151, 1].any()  # agent 2 is silent in its blackout
    # the ultimate bound of eq:disagreement, sqrt(N η / (β λ_min(P))), and the verdict on the tail
    bound = np.sqrt(5 * 0.5 / (system.beta * np.linalg.eigvalsh(P)[0]))
    assert s["disagreement_bound"] == pytest.approx(bound, rel=1e-12)
    assert s["consensus_kept"] == bool(run.tail_disagreement <= bound)
    # V and the disagreement as recorded
    np.testing.assert_allclose(run.V, system.V(run.x), rtol=1e-12)
    np.testing.assert_allclose(run.disagreement, dis, rtol=1e-12)
    # messages: one per (broadcast, neighbour), arrival = event + delay unless lost
    ok = m["arrival_step"] >= 0
    np.testing.assert_array_equal(m["arrival_step"][ok], m["event_step"][ok] + m["delay_steps"][ok])
    sent = sum(int(trig[:, i].sum()) * len(system.graph.neighbors(i + 1)) for i in range(5))
    assert len(m["sender"]) == sent
    ev = run.events_frame()
    assert ev["lost"].sum() == s["messages_lost"]
    np.testing.assert_allclose(ev["arrival_time"][~ev["lost"]], (ev["event_time"] + ev["delay"])[~ev["lost"]])
    frame = run.summary_frame()
    assert frame["broadcasts"].tolist() == s["broadcasts"] and frame["agent"].tolist() == [1, 2, 3, 4, 5]


def test_the_events_are_ordered_by_step_then_agent(run):
    ev = run.events
    assert ev.shape[1] == 2 and ev[:5].tolist() == [[0, 1], [0, 2], [0, 3], [0, 4], [0, 5]]
    order = np.lexsort((ev[:, 1], ev[:, 0]))
    np.testing.assert_array_equal(order, np.arange(len(ev)))
    np.testing.assert_array_equal(np.sort(ev[:, 0] * 10 + ev[:, 1]), np.flatnonzero(run.triggered.ravel()) // 5 * 10
                                  + np.flatnonzero(run.triggered.ravel()) % 5 + 1)


def test_the_states_between_samples_are_the_plants_flow(run, system):
    """x(t_μ + τ) = e^{Aτ}x(t_μ) + ∫₀^τ e^{As}ds B u(t_μ) (eq:agents), by the augmented matrix exponential."""
    n, m = 2, 1
    times = np.array([0.0, 0.0013, 0.1, 0.4567, 0.7999, 0.8])
    got = run.state_at(times)
    for t, xs in zip(times, got):
        mu = min(int(np.floor(t / H + 1e-9)), run.steps)
        tau = t - mu * H
        E = sla.expm(np.block([[A, B], [np.zeros((m, n + m))]]) * tau)
        want = run.x[mu] @ E[:n, :n].T + (run.u[mu] @ E[:n, n:].T if mu < run.steps else 0)
        np.testing.assert_allclose(xs, want, rtol=1e-10, atol=1e-12)
    t, xd = run.dense(4)
    assert len(t) == 4 * run.steps + 1
    np.testing.assert_allclose(xd[::4], run.x, rtol=1e-12, atol=0)
    np.testing.assert_allclose(xd[1:40], run.state_at(t[1:40]), rtol=1e-10, atol=1e-12)
    with pytest.raises(petlab.PetlabValueError, match=r"times must lie in \[0, 0.8\]"):
        run.state_at([0.81])
    with pytest.raises(petlab.PetlabValueError, match="times must lie"):
        run.state_at([-1e-6])


def test_the_record_modes_give_the_same_summary(system, x0, run):
    states = petlab.simulate(system, x0, seed=7, faults=FAULTS, record="states", decimate=7, **KW)
    summ = petlab.simulate(system, x0, seed=7, faults=FAULTS, record="summary", **KW)
    for r in (states, summ):
        assert r.summary() == run.summary()
        np.testing.assert_array_equal(r.events, run.events)
    idx = np.r_[np.arange(0, run.steps + 1, 7), run.steps]
    np.testing.assert_array_equal(states.x, run.x[idx])
    np.testing.assert_allclose(states.t, idx * H)
    with pytest.raises(petlab.PetlabValueError, match="x was not recorded"):
        summ.state_at([0.1])


def test_a_batch_is_its_runs(system, x0):
    x0s = np.stack([x0, -0.5 * x0[::-1], 2 * x0, x0 + 1])
    batch = petlab.simulate_batch(system, x0s, seeds=[1, 2, 3, 4], eta=[0.5, 1.0, 0.25, 0.5], faults=FAULTS,
                                  record="full", **{k: v for k, v in KW.items() if k != "eta"})
    assert len(batch) == batch.runs == 4 and batch.seeds.tolist() == [1, 2, 3, 4]
    for r, res in enumerate(batch):
        one = petlab.simulate(system, x0s[r], seed=r + 1, faults=FAULTS, **{**KW, "eta": [0.5, 1.0, 0.25, 0.5][r]})
        assert res.summary() == one.summary() == batch.summary(r)
        np.testing.assert_array_equal(batch.event_steps(r, 3), one.event_steps(3))
        np.testing.assert_allclose(res.x, one.x, rtol=0, atol=0)
    assert batch.summary(-1) == batch.summary(3)
    frame = batch.summary_frame()
    assert len(frame) == 20 and frame.groupby("run")["broadcasts"].sum().tolist() == batch.broadcast_counts.sum(1).tolist()
    assert frame["eta"].tolist() == np.repeat([0.5, 1.0, 0.25, 0.5], 5).tolist()
    with pytest.raises(petlab.PetlabValueError, match="run"):
        batch[4]


def test_above_64_agents_the_disagreement_is_taken_every_kth_instant():
    """N = 80 (> EXACT_DISAGREEMENT_N): max and tail over every (N // 16)-th instant and the last one."""
    from petlab._kernel_codes import EXACT_DISAGREEMENT_N

    N = 80
    assert N > EXACT_DISAGREEMENT_N
    system = petlab.MultiAgentSystem((A, B), petlab.ring_graph(N), P=P)
    x0 = np.random.default_rng(1).uniform(-3, 3, size=(N, 2))
    kw = dict(sampling_period=0.0005, horizon=0.05, strategy="theorem2", eta=1.0, seeds=0)
    full = petlab.simulate_batch(system, x0, record="full", **kw)[0]
    summ = petlab.simulate_batch(system, x0, record="summary", **kw)
    every = summ.params["disagreement_every"]
    assert every == N // 16
    res = summ[0]
    dis = _pairmax(full.x)
    kept = np.r_[np.arange(0, res.steps + 1, every), res.steps]
    assert res.final_disagreement == pytest.approx(dis[-1], rel=1e-12)
    assert res.max_disagreement == pytest.approx(dis[kept].max(), rel=1e-12)
    tail = res.steps - max(1, (res.steps + 1) // 10) + 1
    assert res.tail_disagreement == pytest.approx(dis[kept[kept >= tail]].max(), rel=1e-12)
    # with every state recorded, every instant counts
    assert full.max_disagreement == pytest.approx(dis.max(), rel=1e-12)
    assert res.summary()["disagreement_bound"] is not None  # N n = 160 ≤ 1000
