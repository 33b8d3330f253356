"""Survivors of the compiled kernel under mutation (data/mutation/kernel.csv, issue 30), killed through the public path.

The pruned exact diameter on clouds its two farthest-point sweeps do not solve, clouds smaller than 1 and near
consensus (all pairs with numpy); the summary numbers (max / tail / final disagreement over exactly the evaluated
instants, also above EXACT_DISAGREEMENT_N agents; counts, minimum gaps, lost messages, suppressed triggers) and V of
eq:LyapV against the oracle's run (tests/reference.py) and numpy; rules that read one discretisation error in δ_i
only or in the threshold only, quadratic forms of matrices that are not symmetric; draws refilled in small blocks
with one delay per broadcast; a pause asked at instant 0; a message whose loss draw equals the loss probability; a
blackout from an instant with a broadcast; non-finite states and trigger quantities named by instant and agent; the
recorded z against the recorded models, over a run long enough that carried sums would drift without their refresh.
"""

import numpy as np
import pytest
from reference import message_rows as _msgs
from reference import reference_simulate

import petlab
from petlab._kernel_codes import EXACT_DISAGREEMENT_N
from petlab.strategies import Strategy, const, quad


def _all_pairs(x):
    d = x[:, None, :] - x[None, :, :]
    return float(np.sqrt(np.max(np.sum(d * d, axis=-1))))


def _clouds():
    rng = np.random.default_rng(30)
    for N in (EXACT_DISAGREEMENT_N + 1, 100, 257):
        for n in (1, 2, 3):
            yield rng.standard_normal((N, n))  # round
            yield rng.uniform(-1, 1, (N, n)) * np.linspace(0.2, 3.0, n)  # a box, stretched
            yield 1e-3 * rng.standard_normal((N, n)) + 5.0  # small, far from the origin
    # a regular polygon (every vertex as far from the centroid; the sweeps start anywhere) and a Reuleaux-like
    # triangle of arcs, where a farthest-point sweep from the centroid's farthest point is not a diameter's end
    for N in (EXACT_DISAGREEMENT_N + 1, 99):
        a = 2 * np.pi * np.arange(N) / N
        yield np.column_stack([np.cos(a), np.sin(a)])
        c = np.array([[0.0, 0.0], [1.0, 0.0], [0.5, np.sqrt(3) / 2]])
        t = np.linspace(-np.pi / 6, np.pi / 6, N // 3 + 1)
        arcs = [c[k] + np.column_stack([np.cos(t + phi), np.sin(t + phi)])
                for k, phi in zip(range(3), (np.pi / 3, np.pi, -np.pi / 3))]
        yield np.vstack(arcs)[:N] + 1e-9 * rng.standard_normal((N, 2))


def test_the_diameter_above_the_exact_size_is_every_pairs_max():
    """Above EXACT_DISAGREEMENT_N agents the kernel prunes pairs with a farthest-point lower bound; on every cloud its
    diameter equals the largest distance over all pairs (to rounding), for clouds of diameter below 1 as well."""
    seen_small = seen_miss = 0
    for x in _clouds():
        assert x.shape[0] > EXACT_DISAGREEMENT_N
        want = _all_pairs(x)
        got = float(petlab.kernel.diameter(np.ascontiguousarray(x)))
        assert got == pytest.approx(want, rel=1e-13, abs=0), x.shape
        seen_small += want < 1
        # the two sweeps alone (from the point farthest from the centroid, then from the farthest from it)
        cen = x.mean(axis=0)
        a = int(np.argmax(np.linalg.norm(x - cen, axis=1)))
        b = int(np.argmax(np.linalg.norm(x - x[a], axis=1)))
        seen_miss += np.linalg.norm(x - x[b], axis=1).max() < want * (1 - 1e-12)
    assert seen_small >= 3
    assert seen_miss >= 1, "some cloud must need the pairs after the sweeps"


@pytest.mark.parametrize("N", [2, 5, EXACT_DISAGREEMENT_N])
def test_the_exact_diameter_of_a_small_cloud(N):
    """At or below EXACT_DISAGREEMENT_N agents every pair is compared; a cloud of diameter below 1 included."""
    rng = np.random.default_rng(N)
    for scale in (1e-4, 1.0, 1e3):
        x = scale * rng.standard_normal((N, 2))
        assert float(petlab.kernel.diameter(x)) == pytest.approx(_all_pairs(x), rel=1e-13, abs=0)


# -- the kernel's summaries, Lyapunov function and rule vectors against the oracle (tests/reference.py) ----------
RTOL = 1e-10
H = 0.002


def _diameters(X):
    """``max_ij ‖x_i − x_j‖`` at every instant of a (S, N, n) trajectory, all pairs, numpy."""
    d = X[:, :, None, :] - X[:, None, :, :]
    return np.sqrt(np.max(np.sum(d * d, axis=-1), axis=(-1, -2)))


def _tail_instants(steps):
    """The last 10 % of the instants 0 … steps (at least the last one)."""
    count = max(1, (steps + 1) // 10)
    return np.arange(steps + 1 - count, steps + 1)


def _events(ref):
    mu, agent = np.nonzero(ref["triggered"])
    return np.column_stack([mu, agent + 1])


def _min_gaps(ref, h):
    out = []
    for i in range(ref["triggered"].shape[1]):
        gaps = np.diff(np.flatnonzero(ref["triggered"][:, i]))
        out.append(gaps.min() * h if gaps.size else np.inf)
    return np.array(out)


def _laplacian(system):
    adj = np.asarray(system.graph.adjacency.todense() if hasattr(system.graph.adjacency, "todense")
                     else system.graph.adjacency, dtype=float)
    return np.diag(adj.sum(axis=1)) - adj


@pytest.fixture(scope="module")
def weighted_n3():
    """Six agents with n = 3 on a weighted graph; the disagreement peaks mid-run and decays over the tail."""
    rng = np.random.default_rng(11)
    A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-0.6, -1.2, -0.4]])
    B = np.array([[0.0], [0.3], [1.0]])
    g = petlab.Graph.from_edges([[1, 2], [2, 3], [3, 4], [4, 5], [5, 6], [6, 1], [1, 4], [2, 5]],
                                weights=[0.5, 1.5, 2.0, 0.75, 3.0, 1.25, 0.4, 2.5])
    return petlab.MultiAgentSystem((A, B), g, alpha=0.05), rng.uniform(-3, 3, size=(6, 3)) * np.arange(1, 7)[:, None]


@pytest.mark.parametrize("record", ["full", "summary"])
def test_summaries_and_V_of_a_long_weighted_run(weighted_n3, record):
    """500 instants, weighted graph, n = 3, per-neighbour delays of 1–5 steps, losses and a blackout: the summary
    numbers equal those computed from the oracle's run (max over all instants, tail over the last 10 %, final,
    counts, minimum gaps, lost messages, suppressed triggers) and the recorded V is eq:LyapV with Q = P,
    χᵀ(L ⊗ P)χ for the weighted Laplacian L."""
    system, x0 = weighted_n3
    kw = dict(sampling_period=H, horizon=1.0, strategy="theorem3-state", eta=0.3, delay_bound=0.010,
              delays=petlab.RandomDelay([0.002, 0.004, 0.010], mode="per-neighbour"))
    blackouts = [(2, 0.2, 0.5)]
    ref = reference_simulate(system, x0, seed=3, loss_probability=0.1, blackouts=blackouts, **kw)
    res = petlab.simulate(system, x0, seed=3, record=record,
                          faults={"loss_probability": 0.1, "blackouts": blackouts}, **kw)
    X = ref["x"]
    steps = X.shape[0] - 1
    d = _diameters(X)
    tail = _tail_instants(steps)
    # the case: the run's maximum lies before the tail, and the tail's maximum is its first instant
    assert d.argmax() < tail[0] and d[tail].argmax() == 0 and d[tail[0]] > d[tail[1]]
    assert res.max_disagreement == pytest.approx(d.max(), rel=RTOL)
    assert res.tail_disagreement == pytest.approx(d[tail].max(), rel=RTOL)
    assert res.final_disagreement == pytest.approx(d[-1], rel=RTOL)
    np.testing.assert_array_equal(res.events, _events(ref))
    np.testing.assert_array_equal(res.broadcast_counts, ref["triggered"].sum(axis=0))
    np.testing.assert_allclose(res.min_inter_event_time, _min_gaps(ref, H), rtol=RTOL)
    assert res.messages_lost == sum(1 for m in ref["messages"] if m[4] < 0) > 0
    a, t0, t1 = blackouts[0]
    mus = np.arange(1, steps + 1)
    held = mus[(t0 <= mus * H + 1e-12) & (mus * H < t1 - 1e-12)]
    want_supp = int(np.sum(ref["delta"][held, a - 1] > ref["threshold"][held, a - 1]))
    assert res.triggers_suppressed == want_supp > 0
    if record == "full":
        assert np.abs(res.x - X).max() < RTOL * np.abs(X).max()
        np.testing.assert_allclose(res.disagreement, d, rtol=RTOL)
        LP = np.kron(_laplacian(system), system.P)
        chi = X.reshape(steps + 1, -1)
        V = np.einsum("sk,kl,sl->s", chi, LP, chi)
        np.testing.assert_allclose(res.V, V, rtol=RTOL, atol=RTOL * V.max())


@pytest.fixture(scope="module")
def seventy():
    """N = 70 > EXACT_DISAGREEMENT_N on a weighted ring with chords; an oscillator whose disagreement rises to a peak
    between two evaluated instants (the 63rd) and decays over the tail."""
    A = np.array([[0.0, 40.0], [-2.5, 0.0]])
    B = np.array([[1.0], [0.0]])
    g0 = petlab.ring_with_chords(70, 5.0, seed=3)
    edges = [[int(a) + 1, int(b) + 1] for a, b in g0.edges]
    w = np.random.default_rng(5).uniform(0.5, 2.0, len(edges))
    system = petlab.MultiAgentSystem((A, B), petlab.Graph.from_edges(edges, weights=w.tolist()), alpha=0.05)
    x0 = np.random.default_rng(8).uniform(-1, 1, size=(70, 2)) * np.array([0.1, 1.0])
    kw = dict(sampling_period=H, horizon=0.2, strategy="theorem2", eta=1.0, delay_bound=0.006,
              delays=petlab.RandomDelay([0.002, 0.004, 0.006], mode="same"))
    return system, x0, kw, reference_simulate(system, x0, seed=4, **kw)


@pytest.mark.parametrize("record,decimate", [("summary", None), ("states", 5)])
def test_above_64_agents_the_summaries_are_over_the_evaluated_instants(seventy, record, decimate):
    """Above EXACT_DISAGREEMENT_N agents the disagreement is evaluated every ``disagreement_every``-th instant, at the
    recorded instants and at the last: the max, tail and final disagreement are the exact diameters' max over exactly
    those instants (not over all instants), and the recorded disagreement is the exact diameter."""
    system, x0, kw, ref = seventy
    res = petlab.simulate(system, x0, seed=4, record=record, decimate=decimate, **kw)
    X = ref["x"]
    steps = X.shape[0] - 1
    d = _diameters(X)
    every = res.params.get("disagreement_every") if "disagreement_every" in res.params else None
    if every is None:  # simulate() keeps the single run's keys; the batch says the stride
        every = petlab.simulate_batch(system, x0, seeds=4, record=record, decimate=decimate, **kw).params[
            "disagreement_every"]
    assert every > 1
    mu = np.arange(steps + 1)
    seen = (mu % every == 0) | (mu == steps)
    if decimate:
        seen |= mu % decimate == 0
        np.testing.assert_allclose(res.disagreement, d[np.flatnonzero(mu % decimate == 0)].tolist() + (
            [d[-1]] if steps % decimate else []), rtol=RTOL)
    tail = np.zeros(steps + 1, dtype=bool)
    tail[_tail_instants(steps)] = True
    # the case: the peak and the tail's first instant are not evaluated, so all instants would give other numbers
    assert d.max() > d[seen].max() * (1 + 1e-6) and d[tail].max() > d[tail & seen].max() * (1 + 1e-6)
    assert res.max_disagreement == pytest.approx(d[seen].max(), rel=RTOL)
    assert res.tail_disagreement == pytest.approx(d[tail & seen].max(), rel=RTOL)
    assert res.final_disagreement == pytest.approx(d[-1], rel=RTOL)
    np.testing.assert_array_equal(res.events, _events(ref))


class _BreveOnly(Strategy):
    """A user's rule that reads one discretisation error (z̆ or ĕ, eq:DExiyj, of the order of h) in δ_i only or in
    the threshold only, scaled by 1/h²."""

    def __init__(self, vector, where):
        self.vector, self.where = vector, where
        self.name = f"{vector}-in-{where}"

    def delta_terms(self, ctx):
        if self.where == "delta":
            return [quad(self.vector, np.eye(ctx.n), 0.01 / ctx.h**2)]
        return [quad("e", np.eye(ctx.n))]

    def threshold_terms(self, ctx):
        if self.where == "delta":
            return [quad("z", np.eye(ctx.n), ctx.sigma), const(ctx.eta)]
        return [quad(self.vector, np.eye(ctx.n), 0.001 / ctx.h**2), const(ctx.eta)]


@pytest.mark.parametrize("where", ["delta", "threshold"])
@pytest.mark.parametrize("vector", ["z_breve", "e_breve"])
@pytest.mark.parametrize("which", ["paper", "n3"])
def test_a_rule_reading_one_discretisation_error(paper_system, weighted_n3, which, vector, where):
    """A rule whose only use of z̆_i or ĕ_i (eq:DExiyj) is in δ_i, or only in its threshold, with propagated models
    (M = G, where the errors are not zero): δ_i, the thresholds and the events equal the oracle's."""
    from conftest import PAPER_X0

    system, x0 = (paper_system, PAPER_X0) if which == "paper" else weighted_n3
    rule = _BreveOnly(vector, where)
    kw = dict(sampling_period=H, horizon=0.4, strategy=rule, eta=0.02, sigma=0.05, delay_bound=0.006,
              delays=petlab.RandomDelay([0.002, 0.006], mode="per-neighbour"))
    res = petlab.simulate(system, x0, seed=6, **kw)
    ref = reference_simulate(system, x0, seed=6, **kw)
    np.testing.assert_array_equal(res.triggered, ref["triggered"])
    assert 0 < ref["triggered"][1:].sum() < ref["triggered"][1:].size, "the case must exercise events"
    for got, want in ((res.delta, ref["delta"]), (res.threshold, ref["threshold"]), (res.x, ref["x"])):
        assert np.abs(got - want).max() <= RTOL * np.abs(want).max()


@pytest.mark.parametrize("per_agent", [0, 4])
def test_a_same_delay_batch_resuming_after_every_draw(weighted_n3, monkeypatch, per_agent):
    """One delay per broadcast (mode "same") and one loss draw per message, refilled one broadcast's worth at a time
    (blocks of 1) or in blocks of 4 per agent (the loss draws, used 2–4 times faster than the delays, then run out
    alone): the kernel stops for draws and resumes; every run equals the oracle's."""
    import importlib

    driver = importlib.import_module("petlab.simulate")  # the module (petlab.simulate is also the function's name)
    monkeypatch.setattr(driver, "BLOCK", 1)
    monkeypatch.setattr(driver, "BLOCK_PER_AGENT", per_agent)
    system, x0 = weighted_n3
    x0s = np.stack([x0, -x0[::-1], 0.5 * x0 + 1, x0 * np.array([1, -1, 2])])
    kw = dict(sampling_period=H, horizon=0.3, strategy="theorem3-state", sigma=0.5, delay_bound=0.008,
              delays=petlab.RandomDelay([0.002, 0.004, 0.008], mode="same"))
    etas = [0.3, 0.6, 0.3, 1.0]
    batch = petlab.simulate_batch(system, x0s, seeds=[1, 2, 3, 4], eta=etas, record="full",
                                  faults={"loss_probability": 0.1}, **kw)
    for r in range(4):
        ref = reference_simulate(system, x0s[r], seed=r + 1, eta=etas[r], loss_probability=0.1, **kw)
        np.testing.assert_array_equal(batch[r].triggered, ref["triggered"])
        assert np.abs(batch[r].x - ref["x"]).max() <= RTOL * np.abs(ref["x"]).max()
        assert batch[r].messages_lost == sum(1 for m in ref["messages"] if m[4] < 0)
    assert sum(batch[r].triggered[1:].sum() for r in range(4)) > 20


def test_a_pause_asked_at_instant_0_runs_instant_0(weighted_n3, monkeypatch):
    """``mu_stop`` of the kernel (petlab.kernel.run): a pause is at the start of an instant, never at instant 0;
    asked for 0, the run does instant 0 and pauses at the start of instant 1; resumed, it ends as an
    uninterrupted run."""
    import petlab.kernel as kernel

    system, x0 = weighted_n3
    kw = dict(sampling_period=H, horizon=0.2, strategy="theorem3-state", eta=0.3, delay_bound=0.006,
              delays=petlab.RandomDelay([0.002, 0.006], mode="per-neighbour"))
    plain = petlab.simulate(system, x0, seed=2, **kw)
    real, first = kernel.run, []

    def pause_at_zero(runs, args, parallel):
        if first:
            return real(runs, args, parallel)
        args = (0, *args[1:])
        real(runs, args, parallel)
        st = next(a for a in args if isinstance(a, kernel.State))
        first.append((st.mus.copy(), st.status.copy()))

    monkeypatch.setattr(kernel, "run", pause_at_zero)
    res = petlab.simulate(system, x0, seed=2, **kw)
    mus, status = first[0]
    assert mus.tolist() == [1] and status.tolist() == [kernel.PAUSED]
    np.testing.assert_array_equal(res.triggered, plain.triggered)
    np.testing.assert_array_equal(res.x, plain.x)
    ref = reference_simulate(system, x0, seed=2, **kw)
    np.testing.assert_array_equal(res.triggered, ref["triggered"])


def _sweep_missing_cloud(scale):
    """70 points (> EXACT_DISAGREEMENT_N): five spread points and a tight cluster of 65; the two farthest-point
    sweeps of the pruned diameter find a pair 38 % shorter than the diameter, so the pairs among the candidates
    decide it."""
    pts = np.array([[-0.02, 0.45], [-0.68, 0.42], [-0.22, -0.66], [0.94, -0.59], [0.49, -0.69]])
    cluster = np.array([0.373, 0.33]) + 0.01 * np.random.default_rng(4).standard_normal((65, 2))
    return scale * np.vstack([pts, cluster])


@pytest.mark.parametrize("scale", [1e-13, 1e-9, 1.0, 1e6])
def test_the_pruned_diameter_when_the_sweeps_miss(scale):
    """The exact diameter above EXACT_DISAGREEMENT_N agents on a cloud whose farthest-point sweeps miss the
    diameter, at every scale (near consensus the cloud is far below 1, where the rounding slack is absolute)."""
    x = _sweep_missing_cloud(scale)
    want = _all_pairs(x)
    cen = x.mean(axis=0)
    a = int(np.argmax(np.linalg.norm(x - cen, axis=1)))
    b = int(np.argmax(np.linalg.norm(x - x[a], axis=1)))
    sweeps = max(np.linalg.norm(x - x[a], axis=1).max(), np.linalg.norm(x - x[b], axis=1).max())
    assert sweeps < 0.7 * want  # the case
    assert float(petlab.kernel.diameter(x)) == pytest.approx(want, rel=1e-13, abs=0)


def test_a_message_is_lost_only_below_the_loss_probability(weighted_n3):
    """A message is lost when its uniform draw is *below* the loss probability (petlab.links: the run's loss stream,
    ``SeedSequence(seed).spawn(2)[1]``): with the probability set to the first message's own draw, that message
    arrives; every message equals the oracle's."""
    system, x0 = weighted_n3
    seed = 3
    q = float(np.random.default_rng(np.random.SeedSequence(seed).spawn(2)[1]).random())
    assert 0.05 < q < 0.5
    kw = dict(sampling_period=H, horizon=0.3, strategy="theorem3-state", eta=0.3, delay_bound=0.006,
              delays=petlab.RandomDelay([0.002, 0.006], mode="per-neighbour"))
    res = petlab.simulate(system, x0, seed=seed, faults={"loss_probability": q}, **kw)
    ref = reference_simulate(system, x0, seed=seed, loss_probability=q, **kw)
    E2 = 2 * len(system.graph.edges)
    first = res.messages["arrival_step"][E2]  # the first message after the initial exchange, drawn exactly q
    assert first >= res.messages["event_step"][E2] > 0
    np.testing.assert_array_equal(_msgs(res.messages), _msgs(ref["messages"]))
    assert res.messages_lost == sum(1 for m in ref["messages"] if m[4] < 0) > 0


class _AlwaysBroadcast(Strategy):
    """Every agent broadcasts at every instant; a constant threshold (no quadratic form that could overflow)."""

    name = "always-const"
    always = True

    def delta_terms(self, ctx):
        return []

    def threshold_terms(self, ctx):
        return [const(ctx.eta)]


@pytest.mark.parametrize("n", [1, 2])
def test_a_diverging_state_names_its_first_non_finite_instant(n):
    """Two agents in consensus from 1e307 (z_i = 0 exactly, u_i = 0), ẋ = 5x (n = 1, the general loops) or
    ẋ = diag(5, 0)x (n = 2, the unrolled path: one component overflows, the other stays finite): the state overflows
    where the oracle's does, and the error names that instant (and its time) and the first agent whose state is not
    finite."""
    import re
    import warnings

    A = np.array([[5.0]]) if n == 1 else np.diag([5.0, 0.0])
    B = np.ones((n, 1))
    system = petlab.MultiAgentSystem((A, B), petlab.path_graph(2), alpha=0.1)
    x0 = np.full((2, n), 1e307)
    kw = dict(sampling_period=H, horizon=1.0, eta=1.0, strategy=_AlwaysBroadcast())
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # the oracle's overflow
        ref = reference_simulate(system, x0, **kw)
    finite = np.isfinite(ref["x"])
    bad = ~np.all(finite, axis=2)
    mu = int(np.flatnonzero(bad.any(axis=1))[0])
    assert 1 < mu < ref["x"].shape[0] - 1
    assert n == 1 or finite[mu, :, 1].all()  # the case: one component only
    with pytest.raises(petlab.NonFiniteStateError, match="state became non-finite") as info:
        petlab.simulate(system, x0, allow_unstable=True, **kw)
    m = re.search(r"at step (\d+) \(t = ([0-9.]+) s\) for agent (\d+)", str(info.value))
    assert m is not None
    assert int(m.group(1)) == mu and m.group(2) == f"{mu * H:.6g}"
    assert int(m.group(3)) == int(np.flatnonzero(bad[mu])[0]) + 1


class _HugeDelta(Strategy):
    """δ_i = 1e306‖z_i‖² against a constant threshold: δ_i overflows where ‖z_i‖² > 180, the threshold never."""

    name = "huge-delta"

    def delta_terms(self, ctx):
        return [quad("z", np.eye(ctx.n), 1e306)]

    def threshold_terms(self, ctx):
        return [const(ctx.eta)]


@pytest.mark.parametrize("which", ["paper", "n3"])
def test_an_overflowing_delta_with_a_finite_threshold_is_an_error(paper_system, weighted_n3, which):
    """A trigger quantity that is not finite stops the run with NonFiniteStateError naming the instant and the agent,
    also when only one of δ_i and the threshold overflowed (here δ_i, at the oracle's first non-finite δ_i)."""
    import re
    import warnings

    from conftest import PAPER_X0

    system, x0 = (paper_system, PAPER_X0) if which == "paper" else weighted_n3
    kw = dict(sampling_period=H, horizon=0.4, strategy=_HugeDelta(), eta=1.0, delay_bound=0.004,
              delays=petlab.RandomDelay([0.002, 0.004], mode="per-neighbour"))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        ref = reference_simulate(system, x0, **kw)
    over = ~np.isfinite(ref["delta"])
    assert over.any() and np.isfinite(ref["threshold"]).all()
    mu = int(np.flatnonzero(over.any(axis=1))[0])
    with pytest.raises(petlab.NonFiniteStateError, match="trigger quantities") as info:
        petlab.simulate(system, x0, **kw)
    m = re.search(r"at step (\d+) \(t = [0-9.]+ s\) for agent (\d+)", str(info.value))
    assert m is not None and int(m.group(1)) == mu and int(m.group(2)) == int(np.flatnonzero(over[mu])[0]) + 1


@pytest.mark.parametrize("which", ["paper", "n3"])
def test_a_blackout_from_an_instant_the_agent_would_broadcast(paper_system, weighted_n3, which):
    """A blackout [t_start, t_end) holds the trigger from its first instant on: starting it exactly at an instant
    where the agent broadcasts without it suppresses that broadcast; events and counts equal the oracle's."""
    from conftest import PAPER_X0

    system, x0 = (paper_system, PAPER_X0) if which == "paper" else weighted_n3
    kw = dict(sampling_period=H, horizon=0.4, strategy="theorem3-state", eta=10.85 if which == "paper" else 0.3,
              delay_bound=0.006, delays=petlab.RandomDelay([0.002, 0.006], mode="per-neighbour"))
    free = reference_simulate(system, x0, seed=8, **kw)
    mu0, agent = (int(v) for v in np.argwhere(free["triggered"][20:-50])[0])  # the first broadcast after μ = 19
    mu0, agent = mu0 + 20, agent + 1
    blackouts = [(agent, mu0 * H, (mu0 + 40) * H)]
    ref = reference_simulate(system, x0, seed=8, blackouts=blackouts, **kw)
    res = petlab.simulate(system, x0, seed=8, faults={"blackouts": blackouts}, **kw)
    assert not ref["triggered"][mu0, agent - 1]  # the case: the blackout's first instant holds a broadcast
    np.testing.assert_array_equal(res.triggered, ref["triggered"])
    np.testing.assert_array_equal(res.broadcast_counts, ref["triggered"].sum(axis=0))
    assert res.suppressed[mu0, agent - 1] and res.triggers_suppressed >= 1
    assert np.abs(res.x - ref["x"]).max() <= RTOL * np.abs(ref["x"]).max()


@pytest.mark.parametrize("which,horizon", [("paper", 0.4), ("n3", 0.4), ("paper", 400.0)])
def test_the_recorded_z_is_formed_from_the_recorded_models(paper_system, weighted_n3, which, horizon):
    """``z`` of a full recording is eq:zidelay, z_i = Σ_j a_ij (x_i − y_ji) with the models after the instant's
    arrivals: at every instant without a broadcast these are the recorded models ``y_neighbors`` (record_models).
    The kernel carries the sums Σ_j a_ij y_ji from step to step and forms them afresh every REFRESH_EVERY-th
    instant "so that rounding cannot accumulate in them": over 200 000 instants (400 s) z stays within 1e-13 of
    the sum formed from the models, relative to the states at that instant (the paper's agents are unstable: the
    consensus trajectory grows by e^{50}; the unmutated kernel stays below 4e-15)."""
    from conftest import PAPER_X0

    system, x0 = (paper_system, PAPER_X0) if which == "paper" else weighted_n3
    kw = dict(sampling_period=H, horizon=horizon, strategy="theorem3-state", eta=10.85 if which == "paper" else 0.3,
              delay_bound=0.006, delays=petlab.RandomDelay([0.002, 0.006], mode="per-neighbour"))
    res = petlab.simulate(system, x0, seed=8, record_models=True, **kw)
    if horizon < 1:
        ref = reference_simulate(system, x0, seed=8, **kw)
        np.testing.assert_array_equal(res.triggered, ref["triggered"])
        assert np.abs(res.x - ref["x"]).max() <= RTOL * np.abs(ref["x"]).max()
    snd, rcv = res.neighbor_links
    adj = system.graph.adjacency
    w = np.asarray(adj.todense() if hasattr(adj, "todense") else adj, dtype=float)[rcv, snd]
    quiet = np.flatnonzero(~res.triggered.any(axis=1))
    assert len(quiet) > 50
    X, Y = res.x[quiet], res.y_neighbors[quiet]
    z = np.zeros((len(quiet), system.N, system.n))
    np.add.at(z, (slice(None), rcv), w[None, :, None] * (X[:, rcv] - Y))
    scale = (np.abs(X).max(axis=(1, 2)) + np.abs(Y).max(axis=(1, 2))) * w.max()
    assert np.max(np.abs(res.z[quiet] - z).max(axis=(1, 2)) / scale) < 1e-13


class _Skewed(Strategy):
    """Quadratic forms with matrices that are not symmetric (vᵀQv reads every entry of Q), two terms in δ_i."""

    name = "skewed"

    def delta_terms(self, ctx):
        n = ctx.n
        Q1 = np.eye(n) + np.triu(np.full((n, n), 0.8), 1) - np.tril(np.full((n, n), 0.3), -1)
        Q2 = np.diag(np.arange(1.0, n + 1)[::-1] * 2e4) + np.triu(np.full((n, n), 5e3), 1)
        return [quad("e", Q1), quad("z_breve", Q2)]

    def threshold_terms(self, ctx):
        n = ctx.n
        S = np.diag(np.linspace(0.5, 1.5, n)) + np.triu(np.full((n, n), 0.4), 1)
        return [quad("z", S, ctx.sigma), const(ctx.eta)]


@pytest.mark.parametrize("which", ["paper", "n3"])
def test_quadratic_forms_of_matrices_that_are_not_symmetric(paper_system, weighted_n3, which):
    """A user's quad term vᵀQv with Q not symmetric (allowed: Term asks a square matrix), two terms of different
    matrices in δ_i: δ_i, thresholds and events equal the oracle's (n = 2: the unrolled path; n = 3: the loops)."""
    from conftest import PAPER_X0

    system, x0 = (paper_system, PAPER_X0) if which == "paper" else weighted_n3
    kw = dict(sampling_period=H, horizon=0.4, strategy=_Skewed(), eta=0.05, sigma=0.05, delay_bound=0.006,
              delays=petlab.RandomDelay([0.002, 0.006], mode="per-neighbour"))
    res = petlab.simulate(system, x0, seed=6, **kw)
    ref = reference_simulate(system, x0, seed=6, **kw)
    assert 0 < ref["triggered"][1:].sum() < ref["triggered"][1:].size, "the case must exercise events"
    np.testing.assert_array_equal(res.triggered, ref["triggered"])
    for got, want in ((res.delta, ref["delta"]), (res.threshold, ref["threshold"]), (res.x, ref["x"])):
        assert np.abs(got - want).max() <= RTOL * np.abs(want).max()
