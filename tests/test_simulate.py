"""Issue 3: the simulator against exact integration, the per-agent oracle, and the paper's statements."""

import numpy as np
import pytest
import scipy.integrate as sint
from reference import reference_simulate

import petlab

#: The paper's rules and baselines (the rules of the literature are checked in tests/test_literature.py).
EVENT_STRATEGIES = ["theorem2", "theorem3", "theorem3-state", "periodic", "zoh", "zoh-theorem2"]


def _random_setup(seed, n=None, N=None):
    r = np.random.default_rng(seed)
    n = n or int(r.integers(1, 4))
    N = N or int(r.integers(3, 7))
    while True:
        A = r.normal(scale=0.6, size=(n, n))
        B = r.normal(size=(n, 1 if r.random() < 0.7 else 2))
        try:
            dyn = petlab.AgentDynamics(A, B)
        except petlab.PetlabValueError:
            continue
        if dyn.ctrb_singular_values[-1] > 1e-3 * dyn.ctrb_singular_values[0]:
            break
    edges = [[int(r.integers(1, k + 1)), k + 1] for k in range(1, N)]
    for _ in range(int(r.integers(0, N))):
        i, j = sorted(int(v) for v in r.choice(N, size=2, replace=False) + 1)
        if [i, j] not in [sorted(e) for e in edges]:
            edges.append([i, j])
    g = petlab.Graph.from_edges(edges, agents=N)
    P = petlab.riccati_design(A, B, alpha=0.1).P
    system = petlab.MultiAgentSystem(dyn, g, P=P, alpha=0.1)
    x0 = r.normal(scale=3.0, size=(N, n))
    return system, x0


def _assert_same(res, ref):
    np.testing.assert_array_equal(res.triggered, ref["triggered"])
    scale = max(1.0, float(np.max(np.abs(ref["x"]))))
    np.testing.assert_allclose(res.x, ref["x"], rtol=1e-10, atol=1e-10 * scale)
    np.testing.assert_allclose(res.delta, ref["delta"], rtol=1e-10, atol=1e-10 * max(1.0, np.max(np.abs(ref["delta"]))))
    np.testing.assert_allclose(res.threshold, ref["threshold"], rtol=1e-10)
    m = res.messages
    got = sorted(zip(m["sender"], m["receiver"], m["event_step"], m["delay_steps"], m["arrival_step"]))
    assert got == sorted(ref["messages"])


@pytest.mark.parametrize("strategy", EVENT_STRATEGIES)
@pytest.mark.parametrize("seed", [1, 2, 3])
@pytest.mark.parametrize("mode", ["same", "per-neighbour"])
def test_agrees_with_the_per_agent_reference(strategy, seed, mode):
    system, x0 = _random_setup(seed)
    kw = dict(sampling_period=0.01, horizon=0.8, strategy=strategy, eta=0.3, sigma=0.4, b=0.7,
              delay_bound=0.03, delays=petlab.RandomDelay([0.0, 0.01, 0.02, 0.03], mode=mode), seed=seed)
    if strategy == "theorem3":  # the printed rule needs Upsilon < 1/b_e: keep the delay bound short
        kw.update(sampling_period=0.002, delay_bound=0.004, delays=petlab.RandomDelay([0.002, 0.004], mode=mode))
    res = petlab.simulate(system, x0, **kw)
    ref = reference_simulate(system, x0, **kw)
    assert res.triggered[1:].sum() > 0, "the case must exercise events"
    _assert_same(res, ref)


def test_agrees_with_reference_under_faults():
    system, x0 = _random_setup(7, n=2, N=5)
    kw = dict(sampling_period=0.01, horizon=1.0, strategy="theorem3-state", eta=0.2, sigma=0.5, b=1.0,
              delay_bound=0.02, delays=petlab.RandomDelay([0.01, 0.02, 0.04], mode="per-neighbour"), seed=3)
    faults = petlab.Faults(loss_probability=0.3, blackouts=((2, 0.2, 0.5),), allow_delay_above_bound=True)
    res = petlab.simulate(system, x0, faults=faults, **kw)
    ref = reference_simulate(system, x0, loss_probability=0.3, blackouts=((2, 0.2, 0.5),), **kw)
    assert np.sum(res.messages["arrival_step"] < 0) > 0
    assert not res.triggered[20:50, 1].any()
    _assert_same(res, ref)


def test_exact_step_matches_solve_ivp(paper_config):
    res = petlab.run_config(paper_config, horizon=0.4)
    A, B = res.system.A, res.system.B
    for mu in range(0, res.steps, 17):
        sol = sint.solve_ivp(lambda t, x, u=res.u[mu]: (A @ x.reshape(4, 2).T + B @ u.T).T.ravel(),
                             (0, res.h), res.x[mu].ravel(), method="DOP853", rtol=1e-13, atol=1e-13)
        np.testing.assert_allclose(res.x[mu + 1].ravel(), sol.y[:, -1], rtol=1e-8, atol=1e-12)
        # and between samples (the bound eq:disagreement is claimed for every t)
        tm = res.t[mu] + 0.37 * res.h
        sol_mid = sint.solve_ivp(lambda t, x, u=res.u[mu]: (A @ x.reshape(4, 2).T + B @ u.T).T.ravel(),
                                 (0, 0.37 * res.h), res.x[mu].ravel(), method="DOP853", rtol=1e-13, atol=1e-13)
        np.testing.assert_allclose(res.state_at([tm])[0].ravel(), sol_mid.y[:, -1], rtol=1e-8, atol=1e-12)


def test_dense_agrees_with_state_at(paper_config):
    res = petlab.run_config(paper_config, horizon=0.1)
    t, x = res.dense(5)
    assert len(t) == res.steps * 5 + 1
    np.testing.assert_allclose(x[::5], res.x, rtol=1e-12)
    np.testing.assert_allclose(x[7], res.state_at([t[7]])[0], rtol=1e-12)


def test_zero_delay_models_equal_and_delayed_models_agree_after_arrival(paper_config):
    res = petlab.run_config(paper_config, strategy="theorem2", delay_set=None, delay_fixed=0.0,
                            delay_bound=0.0, horizon=3.0, record_models=True)
    snd, rcv = res.neighbor_links
    np.testing.assert_allclose(res.y_neighbors, res.y_self[:, snd, :], rtol=1e-13, atol=1e-13)

    res = petlab.run_config(paper_config, horizon=3.0, record_models=True)
    snd, rcv = res.neighbor_links
    m = res.messages
    checked = 0
    for k, (s, r) in enumerate(zip(snd, rcv)):
        rows = np.flatnonzero((m["sender"] == s + 1) & (m["receiver"] == r + 1))
        ev = m["event_step"][rows]
        arr = m["arrival_step"][rows]
        for j in range(len(rows)):
            nxt = ev[j + 1] if j + 1 < len(rows) else res.steps + 1
            if arr[j] < nxt:  # the paper's assumption d < t_{k+1} - t_k
                seg = slice(arr[j], nxt)
                np.testing.assert_allclose(res.y_neighbors[seg, k], res.y_self[seg, s], rtol=1e-10, atol=1e-10)
                checked += 1
            if arr[j] > ev[j]:  # before the arrival the neighbour's model is the old one
                assert not np.allclose(res.y_neighbors[arr[j] - 1, k], res.y_self[arr[j] - 1, s])
    assert checked > 20


def test_newest_message_wins_when_messages_arrive_out_of_order(paper_system):
    # agent 1 broadcasts at every step (periodic); the first message after t=0 is slow, the next fast
    def trace(sender, receivers, step, rng):
        return np.full(len(receivers), 0.010 if step == 1 else 0.002)

    res = petlab.simulate(paper_system, np.eye(4, 2), sampling_period=0.002, horizon=0.03, strategy="periodic",
                          eta=1.0, delays=petlab.TraceDelay(trace, max_seconds=0.010), delay_bound=0.010,
                          record_models=True)
    snd, rcv = res.neighbor_links
    k = int(np.flatnonzero((snd == 0) & (rcv == 1))[0])
    G, _ = petlab.c2d_zoh(paper_system.A, paper_system.B, 0.002)
    # message sent at step 1 arrives at 6, the ones sent at steps 2..5 arrive at 3..6: at step 6 the
    # newest (sent at 5) must be the one in the model, not the stale one from step 1
    np.testing.assert_allclose(res.y_neighbors[6, k], G @ res.x[5, 0], rtol=1e-12)


def test_infinite_eta_gives_only_the_initial_exchange(paper_config):
    for strategy in ("theorem2", "theorem3-state", "zoh"):
        res = petlab.run_config(paper_config, strategy=strategy, eta=1e15, horizon=2.0)
        assert res.broadcast_counts.tolist() == [1, 1, 1, 1]
        assert np.all(res.messages["event_step"] == 0)


def test_periodic_broadcasts_every_step(paper_config):
    res = petlab.run_config(paper_config, strategy="periodic", horizon=1.0)
    assert res.triggered.all()
    np.testing.assert_allclose(res.min_inter_event_time, 0.002)


@pytest.mark.parametrize("pair", [("theorem3-state", "zoh"), ("theorem2", "zoh-theorem2")])
def test_single_integrators_model_based_equals_zoh(pair):
    g = petlab.Graph.from_edges([[1, 2], [2, 3], [3, 4], [1, 3]])
    system = petlab.MultiAgentSystem((np.zeros((2, 2)), np.eye(2)), g, alpha=0.1)
    x0 = np.array([[1.0, 2.0], [-1.0, 0.5], [3.0, -2.0], [0.0, 4.0]])
    kw = dict(sampling_period=0.01, horizon=3.0, eta=0.05, delay_bound=0.03, delays=[0.01, 0.02, 0.03], seed=5)
    a = petlab.simulate(system, x0, strategy=pair[0], **kw)
    b = petlab.simulate(system, x0, strategy=pair[1], **kw)
    assert a.triggered[1:].sum() > 5
    np.testing.assert_array_equal(a.triggered, b.triggered)
    np.testing.assert_allclose(a.x, b.x, rtol=1e-12, atol=1e-12)


def test_paper_example_theorem3_state(paper_config):
    res = petlab.run_config(paper_config)  # theorem3-state, 20 s, seed 0
    assert res.strategy == "theorem3-state"
    # synchronisation: the disagreement falls by more than an order of magnitude and stays within the bound
    assert res.disagreement[-1] < 0.1 * res.disagreement[0]
    s = res.system
    bound = np.sqrt(s.N * paper_config.eta / (s.beta * np.linalg.eigvalsh(s.P)[0]))
    assert np.all(res.disagreement <= bound)
    # the inter-event times exceed d = 0.014 s for every agent (observed; the rule does not certify it)
    assert np.all(res.min_inter_event_time > paper_config.delay_bound)
    # broadcasts are denser in the first 3 s than afterwards (per unit time), as the paper says under Fig. 6
    early = np.array([np.sum(res.event_times(i) < 3.0) for i in range(1, 5)]) / 3.0
    late = np.array([np.sum(res.event_times(i) >= 3.0) for i in range(1, 5)]) / 17.0
    assert np.all(early > late)


def test_paper_example_printed_theorem3_rule_broadcasts_at_every_sample(paper_config):
    # eq:deltadel as printed: its constant terms (~640-690) exceed eta = 10.85, so delta_i > threshold at
    # every sample; the inter-event time is h < d, contrary to eq:tkdelay (see the reproduction report)
    res = petlab.run_config(paper_config, strategy="theorem3", horizon=1.0)
    k = res.theorem3
    assert np.all(k.constant_terms(res.system.c1) > 50 * paper_config.eta)
    assert res.triggered.all()


def test_summary_and_events_are_consistent(paper_config):
    res = petlab.run_config(paper_config, horizon=5.0)
    m = res.messages
    for i in range(1, 5):
        sent = np.unique(m["event_step"][m["sender"] == i])
        np.testing.assert_array_equal(sent, res.event_steps(i))
    Ni = res.system.graph.neighbor_counts
    assert len(m["sender"]) == int(np.sum(res.broadcast_counts * Ni))
    ok = m["arrival_step"] >= 0
    np.testing.assert_array_equal(m["arrival_step"][ok], m["event_step"][ok] + m["delay_steps"][ok])
    assert set(np.unique(m["delay_steps"][m["event_step"] > 0])) <= {5, 6, 7}


def test_continuous_baseline_matches_lemma2(paper_system, paper_config):
    res = petlab.simulate(paper_system, paper_config.x0, sampling_period=0.01, horizon=2.0,
                          strategy="continuous", eta=1.0)
    ref = petlab.simulate_continuous(paper_system, paper_config.x0, res.t)
    np.testing.assert_allclose(res.x, ref.x, rtol=1e-12)
    assert res.broadcast_counts.sum() == 0
    np.testing.assert_allclose(res.state_at([0.005])[0], petlab.simulate_continuous(
        paper_system, paper_config.x0, np.array([0.0, 0.005])).x[1], rtol=1e-10)


def test_recorded_delay_trace_is_replayed(paper_system, paper_config):
    trace = [0.010, 0.014, 0.012] * 200
    res = petlab.simulate(paper_system, paper_config.x0, sampling_period=0.002, horizon=3.0, eta=10.85,
                          delays=petlab.TraceDelay.from_sequence(trace), delay_bound=0.014)
    m = res.messages
    later = m["event_step"] > 0
    # one draw per broadcast, the same to all neighbours, in simulation order
    per_event = [m["delay_steps"][later & (m["event_step"] == e) & (m["sender"] == s)][0]
                 for e, s in sorted(set(zip(m["event_step"][later], m["sender"][later])))]
    np.testing.assert_array_equal(per_event, (np.array(trace[: len(per_event)]) / 0.002).round().astype(int))
