"""Issue 14: the pre-flight checks (sampled loop, counts, memory) and how the CLI reports them."""

import contextlib
import io
import math

import numpy as np
import pytest
import scipy.linalg as sla
from test_fuzz import to_toml  # the suite's small TOML writer (conftest puts tests/ on the path)

import petlab
from petlab import preflight
from petlab.cli import main
from petlab.config import config_from_dict, run_config
from petlab.system import c2d_zoh

VE = petlab.PetlabValueError


def ring_config(N=100, h=0.002, strategy="theorem2", **run):
    """The issue's new-user case: single integrators (A = 0, B = 1) on a ring, c = 1/λ₂ (the default)."""
    x0 = np.random.default_rng(0).normal(size=(N, 1)).tolist()
    return {
        "system": {"A": [[0.0]], "B": [[1.0]]},
        "graph": {"agents": N, "edges": [[k, k % N + 1] for k in range(1, N + 1)]},
        "trigger": {"sampling_period": h, "eta": 1.0, "delay_bound": 0.0},
        "initial": {"x0": x0},
        "run": {"strategy": strategy, "horizon": 0.1, **run},
    }


def write_toml(path, raw):
    path.write_text(to_toml(raw))
    return path


def run_cli(args):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main(args)
    return rc, out.getvalue(), err.getvalue()


@pytest.fixture(scope="module")
def ring100():
    return config_from_dict(ring_config(), source="ring.toml")


# -- the ring of 100 single integrators --------------------------------------------------------------
def test_ring_of_100_has_the_issue_numbers(ring100):
    system = ring100.system()
    assert system.c1 == pytest.approx(2 / system.graph.lambda2) and system.c1 == pytest.approx(506.77, abs=0.01)
    rep = preflight.sampled_loop(system, 0.002)
    assert rep.method == "dense" and not rep.stable
    # G = 1, Γ = h, F = -P (P = 1 up to the solver): the mode λ has 1 + h c1 λ F; the worst is λ_max = 4
    F = float(system.F[0, 0])
    assert F == pytest.approx(-1.0, rel=1e-6)
    assert rep.worst_lambda == pytest.approx(4.0)
    assert rep.worst_radius == pytest.approx(abs(1 + 0.002 * system.c1 * 4 * F), rel=1e-12)
    assert rep.worst_radius == pytest.approx(3.054, abs=1e-3)
    np.testing.assert_allclose(rep.radii, np.abs(1 + 0.002 * system.c1 * F * rep.lambdas), rtol=1e-12)
    h_max = preflight.largest_stable_sampling_period(system, 0.002)
    assert h_max == pytest.approx(2 / (system.c1 * 4), rel=2e-4)
    assert preflight.sampled_loop(system, h_max).stable
    assert not preflight.sampled_loop(system, h_max * 1.001).stable


def test_ring_of_100_is_refused_by_run_config_with_the_largest_stable_period(ring100):
    with pytest.raises(VE) as exc:
        run_config(ring100)
    msg = str(exc.value)
    assert "\n" not in msg
    assert "sampling_period = 0.002 is too large for this design: even periodic sampling diverges" in msg
    assert "(spectral radius 3.05 at λ = 4)" in msg
    assert "it is stable for sampling_period < 0.000986 (c₁ = 507)" in msg
    assert "allow_unstable" in msg
    # the number printed is rounded down: the loop is stable there
    assert preflight.sampled_loop(ring100.system(), 0.000986).stable


def test_ring_of_100_runs_with_allow_unstable_until_the_state_overflows(ring100):
    short = run_config(ring100, allow_unstable=True, horizon=0.02)  # 10 steps: runs, and diverges
    d = short.disagreement
    assert np.all(np.isfinite(d)) and d[-1] > 100 * d[0]
    with pytest.raises(petlab.NonFiniteStateError):
        run_config(ring100, allow_unstable=True, horizon=2.0)


def test_ring_of_100_through_the_cli(tmp_path):
    cfg = write_toml(tmp_path / "ring.toml", ring_config())
    rc, out, err = run_cli(["simulate", "--config", str(cfg), "--out", str(tmp_path / "refused")])
    assert rc == 2 and out == ""
    assert err.count("\n") == 1 and err.startswith("petlab: error: ")
    assert "sampling_period = 0.002 is too large for this design" in err
    assert "stable for sampling_period < 0.000986" in err
    assert not (tmp_path / "refused").exists()

    rc, out, err = run_cli(["simulate", "--config", str(cfg), "--allow-unstable", "--horizon", "0.02",
                            "--out", str(tmp_path / "ran")])
    assert (rc, err) == (0, "")
    assert all((tmp_path / "ran" / f).is_file() for f in ("meta.json", "events.csv", "states.npz"))

    rc, out, err = run_cli(["simulate", "--config", str(cfg), "--allow-unstable", "--horizon", "2",
                            "--out", str(tmp_path / "diverged")])
    assert rc == 2 and err.count("\n") == 1 and err.startswith("petlab: error: ")
    assert "non-finite" in err or "overflow" in err
    assert not (tmp_path / "diverged" / "meta.json").exists()

    # [run] allow_unstable = true in the file does the same as the option
    cfg2 = write_toml(tmp_path / "ring2.toml", ring_config(allow_unstable=True))
    rc, _, err = run_cli(["simulate", "--config", str(cfg2), "--horizon", "0.02", "--out", str(tmp_path / "ran2")])
    assert (rc, err) == (0, "")


# -- the λ decoupling against the full closed loop -----------------------------------------------------
def random_case(rng):
    """A random connected graph, controllable (A, B), P from the Riccati route of eq:LMI, c >= 1/λ₂."""
    N, n, m = int(rng.integers(3, 7)), int(rng.integers(1, 4)), int(rng.integers(1, 3))
    edges = [[k, k + 1] for k in range(1, N)]  # a path keeps it connected; chords at random
    edges += [[i, j] for i in range(1, N + 1) for j in range(i + 2, N + 1) if rng.random() < 0.3]
    weights = rng.uniform(0.5, 2.0, size=len(edges)).tolist()
    graph = petlab.Graph.from_edges(edges, agents=N, weights=weights)
    A, B = rng.normal(size=(n, n)), rng.normal(size=(n, m))
    P = petlab.riccati_design(A, B, alpha=0.1).P
    c = float(rng.uniform(1.0, 3.0)) / graph.lambda2
    return petlab.MultiAgentSystem(petlab.AgentDynamics(A, B), graph, P=P, c=c)


def full_loop_disagreement_radius(system, h):
    """ρ of ``I_N ⊗ G + ℒ ⊗ c₁ΓF`` restricted to the disagreement subspace 1⊥ ⊗ Rⁿ, densely."""
    G, Gamma = c2d_zoh(system.A, system.B, h)
    L = system.graph.laplacian
    Phi = np.kron(np.eye(system.N), G) + np.kron(L, system.c1 * Gamma @ system.F)
    Q = sla.null_space(np.ones((1, system.N)))  # orthonormal basis of 1⊥
    T = np.kron(Q, np.eye(system.n))
    return float(np.max(np.abs(np.linalg.eigvals(T.T @ Phi @ T))))


@pytest.mark.parametrize("case", range(12))
def test_the_lambda_decoupling_matches_the_full_closed_loop(case):
    rng = np.random.default_rng(100 + case)
    system = random_case(rng)
    for h in (0.01, 0.1, 0.5):
        rep = preflight.sampled_loop(system, h)
        full = full_loop_disagreement_radius(system, h)
        assert rep.worst_radius == pytest.approx(full, rel=1e-8, abs=1e-10)
        assert rep.stable == (full < 1)


def small_unstable_or_stable_config(h, strategy="periodic"):
    raw = ring_config(N=6, h=h, strategy=strategy, allow_unstable=True)
    raw["run"]["horizon"] = 60 * h
    return config_from_dict(raw, source="ring6.toml")


@pytest.mark.parametrize("h", [0.1, 0.3, 0.45])
def test_the_periodic_strategy_grows_at_the_predicted_rate(h):
    """The simulated periodic run (no delay) contracts or grows per step by the worst spectral radius."""
    cfg = small_unstable_or_stable_config(h)
    system = cfg.system()
    rep = preflight.sampled_loop(system, h)
    res = run_config(cfg)
    d = res.disagreement
    k0, k1 = 30, 60  # the slower modes have died out relative to the worst one by then
    rate = math.exp((math.log(d[k1]) - math.log(d[k0])) / (k1 - k0))
    assert rate == pytest.approx(rep.worst_radius, rel=2e-2)
    assert (d[-1] > d[0]) == (not rep.stable)


def test_the_grid_method_agrees_with_the_dense_one_on_the_ring(ring100, monkeypatch):
    system = ring100.system()
    dense = preflight.sampled_loop(system, 0.002)
    monkeypatch.setattr(preflight, "DENSE_SPECTRUM_MAX_N", 10)
    grid = preflight.sampled_loop(system, 0.002)
    assert grid.method == "grid" and len(grid.lambdas) >= preflight.SPECTRUM_GRID_POINTS
    assert grid.lambdas[0] == pytest.approx(system.graph.lambda2) and grid.lambdas[-1] == pytest.approx(4.0)
    assert grid.worst_radius == pytest.approx(dense.worst_radius, rel=1e-9)
    assert grid.stable == dense.stable


def test_the_paper_example_passes(paper_config, paper_system):
    rep = preflight.require_stable_sampled_loop(paper_system, paper_config.sampling_period)
    assert rep.stable and rep.method == "dense" and len(rep.lambdas) == 3
    assert 0.99 < rep.worst_radius < 1
    h_max = preflight.largest_stable_sampling_period(paper_system, 1.0)
    assert 0.1 < h_max < 0.2
    assert preflight.sampled_loop(paper_system, h_max).stable
    assert not preflight.sampled_loop(paper_system, h_max * 1.001).stable
    run_config(paper_config, horizon=0.1)  # not refused


def test_require_stable_sampled_loop_arguments(paper_system):
    with pytest.raises(petlab.PetlabTypeError, match="allow_unstable must be true or false"):
        preflight.require_stable_sampled_loop(paper_system, 0.002, allow_unstable="yes")
    with pytest.raises(petlab.PetlabTypeError, match="system must be a petlab.MultiAgentSystem"):
        preflight.sampled_loop("system", 0.002)
    with pytest.raises(VE, match="sampling_period = -1 is out of range"):
        preflight.sampled_loop(paper_system, -1)
    rep = preflight.require_stable_sampled_loop(paper_system, 5.0, allow_unstable=True)
    assert not rep.stable and rep.worst_radius > 1


def test_divergence_hint_names_the_suspect(ring100, paper_system):
    hint = preflight.divergence_hint(ring100.system(), 0.002)
    assert hint.startswith("the sampled loop is unstable") and "sampling_period < 0.000986" in hint
    hint = preflight.divergence_hint(paper_system, 0.002)
    assert hint.startswith("A is unstable (max Re λ(A) = 0.125)") and "eta" in hint
    lossy = petlab.Faults(loss_probability=0.5)
    assert preflight.divergence_hint(paper_system, 0.002, faults=lossy).startswith("loss of communication")
    integrators = ring100.system()
    assert "suspect the delays" in preflight.divergence_hint(integrators, 0.0005)


# -- counts -------------------------------------------------------------------------------------------
def test_check_count():
    assert preflight.check_count("d/h", 0.014 / 0.002, max_value=10) == 7
    assert preflight.check_count("T/h", 20 / 0.002, max_value=1e6) == 10000
    assert preflight.check_count("T/h", 0.0, max_value=1) == 0
    with pytest.raises(VE, match=r"T/h = inf is not a finite count; shorten it"):
        preflight.check_count("T/h", math.inf, max_value=10, hint="shorten it")
    with pytest.raises(VE, match="T/h = nan is not a finite count"):
        preflight.check_count("T/h", math.nan, max_value=10)
    with pytest.raises(VE, match=r"T/h = 5e\+11 is too large a count \(at most 1e\+10\)"):
        preflight.check_count("T/h", 1e9 / 0.002, max_value=preflight.MAX_STEPS)
    with pytest.raises(VE, match="is negative"):
        preflight.check_count("T/h", -1.0, max_value=10)
    with pytest.raises(petlab.PetlabTypeError, match="must be a number"):
        preflight.check_count("T/h", "many", max_value=10)


@pytest.mark.parametrize("changes, match", [
    ({"horizon": 1e9}, r"run.horizon / trigger.sampling_period \(the number of steps\) = 5e\+11 is too large"),
    ({"sampling_period": 1e-12, "delay_bound": 0.0, "delay_set": [0.0]}, r"number of steps\) = 2e\+13"),
    ({"delay_bound": 1e6}, r"trigger.delay_bound / trigger.sampling_period .* = 5e\+08 is too large a count"),
])
def test_absurd_counts_are_refused_before_allocating(paper_config, changes, match):
    cfg = paper_config.replace(**changes)  # the config itself is valid; the run it asks for is not
    with pytest.raises(VE, match=match):
        run_config(cfg)


def test_a_delay_bound_out_of_floating_point_range_names_delay_bound(paper_config):
    with pytest.raises(VE, match=r"delay_bound = 10000 s \(p = 5000000 sampling periods\) is too long"):
        run_config(paper_config, delay_bound=1e4, horizon=0.04)


# -- memory -------------------------------------------------------------------------------------------
def test_memory_helpers(monkeypatch):
    avail = preflight.estimate_available_memory()
    assert avail is None or avail > 0
    assert preflight.parse_memory_limit("m", "2 GiB") == 2 * 2**30
    assert preflight.parse_memory_limit("m", "500MB") == 500 * 10**6
    assert preflight.parse_memory_limit("m", 1e9) == 10**9
    assert preflight.parse_memory_limit("m", None) is None
    with pytest.raises(VE, match="is not a memory size"):
        preflight.parse_memory_limit("m", "lots")
    with pytest.raises(VE, match="m = 0 is out of range"):
        preflight.parse_memory_limit("m", 0)
    assert preflight.format_bytes(1.82 * 2**40) == "1.82 TiB" and preflight.format_bytes(512) == "512 B"
    assert preflight.check_memory(1000, limit_bytes="1 kB") == 1000
    with pytest.raises(VE) as exc:
        preflight.check_memory(2.0 * 2**40, limit_bytes="1 GiB", what="recording 5e11 samples")
    msg = str(exc.value)
    assert msg.startswith("recording 5e11 samples needs about 2 TiB, above the memory limit of 1 GiB (memory_limit)")
    assert 'record="summary"' in msg and "decimation" in msg and "shorter horizon" in msg
    with pytest.raises(VE, match="more memory than can be counted"):
        preflight.check_memory(math.inf)
    if avail:  # MemAvailable moves between two reads of /proc/meminfo: the limit is computed from this one
        monkeypatch.setattr(preflight, "estimate_available_memory", lambda: avail)
        assert preflight.memory_limit_bytes() == int(preflight.MEMORY_FRACTION * avail)


def test_memory_limit_in_the_config_and_on_the_command_line(tmp_path, paper_config):
    with pytest.raises(VE, match=r"^recording .* needs about .* above the memory limit of 1000 B \(memory_limit\)"):
        run_config(paper_config, horizon=0.05, memory_limit="1 kB")
    run_config(paper_config, horizon=0.05, memory_limit="1 MiB")
    assert paper_config.replace(memory_limit="1 MiB").to_dict()["run"]["memory_limit"] == 2**20
    from petlab.paths import PAPER_EXAMPLE

    args = ["simulate", "--config", str(PAPER_EXAMPLE), "--horizon", "0.05"]
    rc, _, err = run_cli(args + ["--memory-limit", "1 kB", "--out", str(tmp_path / "a")])
    assert rc == 2 and err.count("\n") == 1 and "above the memory limit of 1000 B" in err
    rc, _, err = run_cli(args + ["--memory-limit", "plenty", "--out", str(tmp_path / "b")])
    assert rc == 2 and err.startswith("petlab: error: --memory-limit = 'plenty' is not a memory size")
    rc, _, err = run_cli(args + ["--memory-limit", "1 GiB", "--out", str(tmp_path / "c")])
    assert (rc, err) == (0, "")


@pytest.mark.parametrize("key, value, match", [
    ("allow_unstable", 1, "run.allow_unstable must be true or false"),
    ("memory_limit", "-3 GB", "run.memory_limit = '-3 GB' is not a memory size"),
    ("memory_limit", [], "run.memory_limit must be a real number"),
])
def test_run_table_keys_are_validated(paper_config, key, value, match):
    raw = paper_config.to_dict()
    raw["run"][key] = value
    with pytest.raises((VE, petlab.PetlabTypeError), match=match):
        config_from_dict(raw)


# -- the last resort of cli.main ----------------------------------------------------------------------
@pytest.mark.parametrize("exc, match", [
    (np.linalg.LinAlgError("SVD did not converge"), "simulate failed in a numerical routine (LinAlgError: SVD did"),
    (OverflowError("cannot convert float infinity to integer"), "(OverflowError: cannot convert float infinity"),
    (MemoryError("Unable to allocate 1.82 TiB"), "simulate ran out of memory (Unable to allocate 1.82 TiB)"),
])
def test_an_unconverted_numerical_failure_is_one_line_naming_the_command(tmp_path, monkeypatch, exc, match):
    import petlab.config

    def boom(*a, **k):
        raise exc

    monkeypatch.setattr(petlab.config, "run_config", boom)
    from petlab.paths import PAPER_EXAMPLE

    rc, out, err = run_cli(["simulate", "--config", str(PAPER_EXAMPLE), "--out", str(tmp_path / "o")])
    assert rc == 2 and out == "" and err.count("\n") == 1
    assert err.startswith("petlab: error: ") and match in err
