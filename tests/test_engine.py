"""The fast engine (petlab.engine) against the per-agent oracle tests/reference.py.

Contract (issue 6): same states, triggers, δ_i, thresholds and messages as the reference to
1e-10 relative (max |difference| / max |reference value|), for every strategy, both delay
modes, both engine paths, on the paper's system and on a random one.
"""

import json

import numpy as np
import pytest
from reference import reference_simulate

import petlab
from petlab.engine import _lambda_bar, diameter, simulate_batch, spectral_radius_sparse

STRATS = ["theorem2", "theorem3", "theorem3-state", "periodic", "zoh", "zoh-theorem2"]
RTOL = 1e-10


def _rel(a, b):
    scale = np.abs(b).max()
    return np.abs(a - b).max() / (scale if scale > 0 else 1.0)


def _msgs_sorted(m):
    m = np.asarray(m).reshape(-1, 5)
    return m[np.lexsort(m.T[::-1])]


@pytest.fixture(scope="module")
def random_system():
    rng = np.random.default_rng(7)
    A = rng.normal(size=(3, 3)) * 0.5
    B = rng.normal(size=(3, 1))
    g = petlab.Graph.from_edges([[1, 2], [2, 3], [3, 4], [4, 5], [5, 6], [1, 4], [2, 6]])
    return petlab.MultiAgentSystem((A, B), g, alpha=0.05), rng.uniform(-3, 3, size=(6, 3))


def _cases(paper_system, random_system):
    from conftest import PAPER_X0

    return {"paper": (paper_system, PAPER_X0, 10.85), "random": (random_system[0], random_system[1], 0.5)}


@pytest.mark.parametrize("which", ["paper", "random"])
@pytest.mark.parametrize("mode", ["same", "per-neighbour"])
@pytest.mark.parametrize("strategy", STRATS)
def test_engine_matches_reference(paper_system, random_system, which, mode, strategy):
    system, x0, eta = _cases(paper_system, random_system)[which]
    h = 0.002
    delays = petlab.RandomDelay([0.004, 0.006, 0.010], mode=mode)
    kw = dict(sampling_period=h, horizon=0.5, strategy=strategy, eta=eta, delay_bound=0.010, delays=delays)
    try:
        ref = reference_simulate(system, x0, seed=11, **kw)
    except petlab.PetlabValueError as exc:  # e.g. Theorem 3's condition fails on the random system
        with pytest.raises(petlab.PetlabValueError, match=str(exc)[:30].replace("(", r"\(")):
            simulate_batch(system, x0, seeds=11, **kw)
        return
    for method in ("jump", "step"):
        e = simulate_batch(system, x0, seeds=11, record="full", method=method, **kw)
        assert e.method == method
        assert _rel(e.x[0], ref["x"]) < RTOL
        assert _rel(e.delta[0], ref["delta"]) < RTOL
        assert _rel(e.threshold[0], ref["threshold"]) < RTOL
        np.testing.assert_array_equal(e.triggered[0], ref["triggered"])
        m = e.messages[0]
        got = np.column_stack([m[k] for k in ("sender", "receiver", "event_step", "delay_steps", "arrival_step")])
        np.testing.assert_array_equal(_msgs_sorted(got), _msgs_sorted(ref["messages"]))
        np.testing.assert_array_equal(e.broadcasts[0], ref["triggered"].sum(axis=0))
        assert e.final_disagreement[0] == pytest.approx(petlab.disagreement(ref["x"][-1]), rel=RTOL)
        assert e.max_disagreement[0] == pytest.approx(petlab.disagreement(ref["x"]).max(), rel=RTOL)


@pytest.mark.parametrize("delays", [None, 0.006, "trace"])
def test_engine_other_delay_models(paper_system, delays):
    from conftest import PAPER_X0

    if delays == "trace":
        delays = petlab.TraceDelay(lambda s, r, k, rng: 0.002 * (1 + (s + r + k) % 4), max_seconds=0.008)
    strategy = "theorem2" if delays is None else "theorem3-state"
    kw = dict(sampling_period=0.002, horizon=0.6, strategy=strategy, eta=10.85, delays=delays,
              delay_bound=None if delays is None else 0.008)
    ref = reference_simulate(paper_system, PAPER_X0, seed=3, **kw)
    for method in ("jump", "step"):
        e = simulate_batch(paper_system, PAPER_X0, seeds=3, record="full", method=method, **kw)
        assert _rel(e.x[0], ref["x"]) < RTOL
        np.testing.assert_array_equal(e.triggered[0], ref["triggered"])


def test_engine_faults_match_reference(paper_system):
    from conftest import PAPER_X0

    kw = dict(sampling_period=0.002, horizon=1.0, strategy="theorem3-state", eta=10.85, delay_bound=0.014,
              delays=petlab.RandomDelay([0.010, 0.012, 0.014], mode="per-neighbour"))
    ref = reference_simulate(paper_system, PAPER_X0, seed=5, loss_probability=0.3, blackouts=[(2, 0.1, 0.5)], **kw)
    faults = petlab.Faults(loss_probability=0.3, blackouts=((2, 0.1, 0.5),))
    for method in ("jump", "step"):
        e = simulate_batch(paper_system, PAPER_X0, seeds=5, faults=faults, record="full", method=method, **kw)
        assert _rel(e.x[0], ref["x"]) < RTOL
        np.testing.assert_array_equal(e.triggered[0], ref["triggered"])
        assert not e.triggered[0, 50:250, 1].any()  # agent 2 is silent during its blackout
        assert int(np.sum(e.messages[0]["arrival_step"] < 0)) == sum(1 for m in ref["messages"] if m[4] < 0) > 0


def test_batch_equals_single_runs(paper_system):
    """One call with M runs (step path, seeds and initial states differ) = the runs one by one (jump path)."""
    from conftest import PAPER_X0

    kw = dict(sampling_period=0.002, horizon=1.0, strategy="theorem3", eta=10.85, delay_bound=0.014,
              delays=[0.010, 0.012, 0.014])
    x0s = np.stack([PAPER_X0 * s for s in (1.0, 0.5, 1.5, 0.8)])
    seeds = [0, 1, 2, 3]
    batch = simulate_batch(paper_system, x0s, seeds=seeds, decimate=10, method="step", **kw)
    assert batch.runs == 4 and batch.x.shape == (4, 51, 4, 2)
    for r in range(4):
        one = simulate_batch(paper_system, x0s[r], seeds=seeds[r], decimate=10, method="jump", **kw)
        np.testing.assert_array_equal(batch.broadcasts[r], one.broadcasts[0])
        np.testing.assert_array_equal(batch.events[r], one.events[0])
        assert _rel(batch.x[r], one.x[0]) < RTOL
        np.testing.assert_allclose(batch.min_inter_event_time[r], one.min_inter_event_time[0])
        assert batch.final_disagreement[r] == pytest.approx(one.final_disagreement[0], rel=RTOL)


def test_paper_example_known_counts(paper_config):
    """The known facts of the paper's example (20 s, seed 0, theorem3-state), from the engine."""
    cfg = paper_config
    e = simulate_batch(cfg.system(), cfg.x0, sampling_period=cfg.sampling_period, horizon=cfg.horizon,
                       strategy="theorem3-state", eta=cfg.eta, sigma=cfg.sigma, b=cfg.b, delay_bound=cfg.delay_bound,
                       delays=cfg.delay_model(), seeds=cfg.seed)
    assert e.method == "jump"
    assert e.broadcasts[0].tolist() == [16, 8, 10, 26]
    np.testing.assert_allclose(e.min_inter_event_time[0], [0.18, 0.33, 0.08, 0.094], atol=1e-12)
    assert e.final_disagreement[0] == pytest.approx(2.06, abs=0.005)
    assert e.event_steps(0, 1)[0] == 0 and len(e.event_steps(0, 4)) == 26


def test_nonfinite_state_raises():
    """ẋ = 5x from 1e307 with the agents in consensus: x(t_μ) = 1e307 e^{0.01 μ} exceeds the largest double
    at μ = 289, and sums like deg_i x_i (eq:zidelay) overflow from μ ≈ 220 on; the error names step and time."""
    system = petlab.MultiAgentSystem((np.array([[5.0]]), np.array([[1.0]])), petlab.path_graph(4), alpha=0.1)
    x0 = np.full((4, 1), 1e307)
    for method in ("jump", "step"):
        with pytest.raises(petlab.NonFiniteStateError, match=r"at step (\d+) \(t = ([0-9.]+) s\)") as info:
            simulate_batch(system, x0, sampling_period=0.002, horizon=1.0, eta=1.0, strategy="theorem2",
                           method=method)
        step = int(str(info.value).split("at step ")[1].split()[0])
        assert 215 <= step <= 289
        assert f"t = {step * 0.002:.6g} s" in str(info.value)


def test_errors_name_the_parameter(paper_system):
    from conftest import PAPER_X0

    kw = dict(sampling_period=0.002, horizon=0.1, eta=1.0, strategy="theorem2")
    with pytest.raises(petlab.PetlabValueError, match="seeds gives 3 runs but x0 gives 2"):
        simulate_batch(paper_system, np.stack([PAPER_X0, PAPER_X0]), seeds=[1, 2, 3], **kw)
    with pytest.raises(petlab.PetlabValueError, match="method"):
        simulate_batch(paper_system, PAPER_X0, method="fastest", **kw)
    with pytest.raises(petlab.PetlabValueError, match="continuous"):
        simulate_batch(paper_system, PAPER_X0, **dict(kw, strategy="continuous"))
    with pytest.raises(petlab.PetlabValueError, match="above delay_bound"):
        simulate_batch(paper_system, PAPER_X0, delays=0.01, delay_bound=0.004, **kw)


def test_large_graph_step_path_matches_reference():
    """N = 1050 (> DENSE_MAX_N: sparse λ̄ branch, sparse aggregation), a few steps, against the oracle."""
    from conftest import PAPER_A, PAPER_B, PAPER_P

    g = petlab.ring_with_chords(1050, 4.0, seed=2)
    system = petlab.MultiAgentSystem((PAPER_A, PAPER_B), g, P=PAPER_P, alpha=0.1)
    x0 = np.random.default_rng(0).uniform(-5, 5, size=(1050, 2))
    kw = dict(sampling_period=0.002, horizon=0.02, strategy="zoh", eta=40.0, delay_bound=0.006,
              delays=petlab.RandomDelay([0.002, 0.004, 0.006], mode="per-neighbour"))
    e = simulate_batch(system, x0, seeds=4, record="full", **kw)
    assert e.method == "step"
    ref = reference_simulate(system, x0, seed=4, **kw)
    assert _rel(e.x[0], ref["x"]) < RTOL
    np.testing.assert_array_equal(e.triggered[0], ref["triggered"])
    assert 0 < e.triggered[0, 1:].sum() < e.triggered[0, 1:].size  # events happen, not at every sample
    assert e.max_disagreement[0] == pytest.approx(petlab.disagreement(ref["x"]).max(), rel=RTOL)


def test_sparse_spectral_radius_and_diameter(rng):
    g = petlab.ring_with_chords(300, 4.0, seed=1)
    dense = float(np.max(np.abs(np.linalg.eigvalsh(g.adjacency))))
    assert spectral_radius_sparse(g.adjacency_sparse) == pytest.approx(dense, rel=1e-10)
    assert spectral_radius_sparse(petlab.ring_graph(5000).adjacency_sparse) == pytest.approx(2.0, rel=1e-10)
    big = petlab.ring_graph(1002)  # above DENSE_MAX_N: λ̄ = ρ² λmax(PBBᵀP) with ρ = 2 exactly
    from conftest import PAPER_A, PAPER_B, PAPER_P

    s = petlab.MultiAgentSystem((PAPER_A, PAPER_B), big, P=PAPER_P, alpha=0.1)
    assert _lambda_bar(s) == pytest.approx(4.0 * np.linalg.eigvalsh(s.PBBP)[-1], rel=1e-10)
    for pts in (rng.normal(size=(700, 2)), rng.uniform(size=(900, 3)), np.r_[np.zeros((200, 2)), [[5.0, 5.0]]]):
        assert diameter(pts) == pytest.approx(float(petlab.disagreement(pts)), rel=1e-14)


def test_quick_bench_writes_json(tmp_path):
    from petlab.bench import format_table, run_bench

    out = tmp_path / "bench.json"
    res = run_bench(quick=True, repeats=1, out=out, log=lambda s: None)
    data = json.loads(out.read_text())
    for key in ("reference_s", "fast_s", "solve_ivp_s"):
        assert data["paper_example"][key] > 0
    assert data["paper_example"]["fast_max_rel_err_vs_reference"] < RTOL
    assert data["paper_example"]["solve_ivp_same_events_as_reference"]
    assert data["ensemble"]["runs"] == 20 and data["ensemble"]["wall_s"] > 0
    assert [r["N"] for r in data["scaling"]] == [10, 100]
    assert all(r["peak_mib"] > 0 and r["steps"] == 50 for r in data["scaling"])
    assert "case 3/4" in format_table(res)
