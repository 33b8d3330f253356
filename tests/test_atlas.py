"""Issue 15: the certificate atlas (petlab.products.atlas) and the slope formulas it uses (petlab.bounds)."""

import numpy as np
import pytest

from petlab import Graph, MultiAgentSystem, bounds
from petlab._validate import PetlabValueError
from petlab.design import riccati_design
from petlab.parallel import map_cases
from petlab.products import atlas


def _graph_case(g):
    return atlas.GraphCase.from_graph("test", "test", g)


def test_slopes_match_the_report_on_the_paper_example(paper_config, paper_system):
    s, x0 = paper_system, paper_config.x0
    g = _graph_case(s.graph)
    assert bounds.beta_from_blocks(s.A, s.B, s.P, s.c, g.lambda2, g.lambda_max) == pytest.approx(s.beta, rel=1e-10)
    floor = bounds.slope_graph_factor(s.N, g.lambda2, g.lambda_max) * bounds.slope_design_factor(
        s.A, s.B, s.P, s.c * g.lambda2)
    assert floor == pytest.approx(bounds.eta_slope_floor(s), rel=1e-10)
    assert floor == pytest.approx(5.422e4, rel=1e-3)  # the report's floor
    norms = bounds.slope_norms(s.A, s.B, s.P, [0.002, 0.01], [1, 7])
    kw = dict(c=s.c, beta=s.beta, N=s.N, lambda2=g.lambda2, lambda_max=g.lambda_max, max_degree=g.max_degree,
              rho_adjacency=g.rho_adjacency)
    s2, s3 = bounds.eta_slopes(norms, [1.0, 0.5], **kw)
    for i, h in enumerate((0.002, 0.01)):
        for k, b in enumerate((1.0, 0.5)):
            assert s2[i, k] == pytest.approx(bounds.eta_condition_theorem2(s, x0, h, b).slope, rel=1e-9)
            for j, p in enumerate((1, 7)):
                ref = bounds.eta_condition_theorem3(s, x0, h, p * h, b)
                assert s3[i, j, k] == pytest.approx(ref.slope if ref.upsilon_ok else np.inf, rel=1e-9)
    assert s2[0, 0] == pytest.approx(2.76e5, rel=1e-3) and s3[0, 1, 0] == pytest.approx(2.783e5, rel=1e-3)
    c2, c3 = bounds.eta_slopes(norms, [1.0], corrected=True, **kw)
    assert np.all(c2 > s2[:, :1]) and np.all(c3[np.isfinite(s3[..., :1])] > s3[..., :1][np.isfinite(s3[..., :1])])
    # the quadrature of the norm integrals against quad
    assert norms.ups[0, 1] * s.c == pytest.approx(bounds.upsilon(s, 0.014).value, rel=1e-10)


@pytest.mark.parametrize("seed", range(4))
def test_slopes_match_the_dense_formulas_on_random_cases(seed):
    rng = np.random.default_rng(seed)
    n, m, N = rng.integers(1, 4), 1, int(rng.integers(3, 7))
    A, B = rng.standard_normal((n, n)), rng.standard_normal((n, m))
    upper = np.triu(rng.random((N, N)) < 0.6, 1)
    adj = (upper | upper.T).astype(float)
    adj[np.arange(N - 1), np.arange(1, N)] = adj[np.arange(1, N), np.arange(N - 1)] = 1  # connected
    graph = Graph(adj)
    P = riccati_design(A, B, 0.05).P
    c = 1.7 / graph.lambda2
    s = MultiAgentSystem((A, B), graph, P=P, c=c)
    g = _graph_case(graph)
    assert bounds.beta_from_blocks(A, B, P, c, g.lambda2, g.lambda_max) == pytest.approx(s.beta, rel=1e-8)
    x0 = rng.standard_normal((N, n))
    h, p, b = 0.003, 3, 0.7
    s2, s3 = bounds.eta_slopes(bounds.slope_norms(A, B, P, [h], [p]), [b], c=c, beta=s.beta, N=N, lambda2=g.lambda2,
                               lambda_max=g.lambda_max, max_degree=g.max_degree, rho_adjacency=g.rho_adjacency)
    assert s2[0, 0] == pytest.approx(bounds.eta_condition_theorem2(s, x0, h, b).slope, rel=1e-8)
    ref = bounds.eta_condition_theorem3(s, x0, h, p * h, b)
    assert s3[0, 0, 0] == pytest.approx(ref.slope if ref.upsilon_ok else np.inf, rel=1e-8)


@pytest.fixture(scope="module")
def paper_design():
    case = next(c for c in atlas.system_cases() if c.name == "paper")
    return atlas.design_system(case)


def test_the_optimiser_is_never_worse_than_the_papers_choices(paper_design, paper_config, paper_system):
    s, x0 = paper_system, paper_config.x0
    g = _graph_case(s.graph)
    [row] = atlas.atlas_rows(paper_design, [g])
    assert row["slope_min"] <= bounds.eta_slope_floor(s)  # the floor of the printed P, c = 1/λ2
    assert row["slope_eta_printed"] <= bounds.eta_condition_theorem2(s, x0, 0.002, 1.0).slope
    assert row["slope_etadel_printed"] <= bounds.eta_condition_theorem3(s, x0, 0.002, 0.014, 1.0).slope
    assert row["slope_etadel_corrected"] <= bounds.eta_condition_theorem3(
        s, x0, 0.002, 0.014, 1.0, include_lambda_bar=True).slope * 1.5  # corrected also doubles E, Υ
    # and the bounds are below the minimum: 4N(λmax/λ2)^3 <= 4N(λmax/λ2)^3 κ_LMI <= s_min
    assert row["slope_P_free_bound"] <= row["slope_lower_bound"] * (1 + 1e-6) <= row["slope_min"] * (1 + 1e-6)
    assert not row["eta_exists"] and not row["eta_exists_finite"]


@pytest.mark.parametrize("seed", range(6))
def test_the_analytic_bound_is_below_the_slope_for_non_hurwitz_A(seed):
    # Φ(P, γ) ≥ κ(P) for every admissible P and γ ≥ 1 when A has an eigenvalue with Re λ ≥ 0
    rng = np.random.default_rng(100 + seed)
    n, m = int(rng.integers(1, 5)), 1
    A = rng.standard_normal((n, n))
    A = A - (np.max(np.linalg.eigvals(A).real) - rng.uniform(0, 1)) * np.eye(n)  # max Re λ in [0, 1]
    B = rng.standard_normal((n, m))
    for q in (0.01, 1.0, 100.0):
        P = riccati_design(A, B, 0.01, q=q).P
        for gamma in (1.0, 3.0):
            phi = bounds.slope_design_factor(A, B, P, gamma)
            w = np.linalg.eigvalsh(P)
            assert phi >= w[-1] / w[0] * (1 - 1e-9)
    N = int(rng.integers(2, 12))
    graph = Graph(np.ones((N, N)) - np.eye(N)) if seed % 2 else Graph(np.diag(np.ones(N - 1), 1) + np.diag(np.ones(N - 1), -1))
    d = atlas.design_system(atlas.SystemCase("random", "r", A, B))
    [row] = atlas.atlas_rows(d, [_graph_case(graph)])
    assert row["slope_P_free_bound"] <= row["slope_lower_bound"] * (1 + 1e-5) <= row["slope_min"] * (1 + 1e-5)
    assert row["slope_min"] <= min(row[f"slope_{e}_{r}"] for e in ("eta", "etadel") for r in ("printed", "corrected"))
    assert row["slope_min"] > 1 and not row["eta_exists"]


def test_hurwitz_A_has_slopes_linear_in_the_scale_of_P():
    case = next(c for c in atlas.system_cases() if c.name == "paper-shift-margin0.1")
    d = atlas.design_system(case)
    g = _graph_case(Graph(np.diag(np.ones(9), 1) + np.diag(np.ones(9), -1)))
    c = 1 / g.lambda2
    floors = [bounds.slope_design_factor(case.A, case.B, e * d.P, 1.0) for e in (1e-6, 1e-7)]
    assert floors[0] / floors[1] == pytest.approx(10, rel=1e-3)
    [row] = atlas.atlas_rows(d, [g])
    assert row["eta_exists"] and row["eta_exists_finite"]
    assert max(row[f"slope_{e}_{r}"] for e in ("eta", "etadel") for r in ("printed", "corrected")) <= 0.5 + 1e-12
    assert 0 < row["beta_over_open_loop"] < 1 and row["c"] == pytest.approx(c)


def test_a_certified_run_passes_every_certified_check():
    run = atlas.certified_run(horizon=2.0)
    assert max(run.slopes.values()) < 1
    rows = run.claims()
    assert len(rows) == 6 and all(r[5] == "match" for r in rows), [r for r in rows if r[5] != "match"]
    for res in run.results.values():
        assert np.all(res.min_inter_event_time > run.d)


def _square(x):
    return x * x


def test_map_cases_keeps_the_order():
    assert map_cases(_square, range(7), workers=2) == map_cases(_square, range(7), workers=1) == [i * i for i in range(7)]


def test_the_committed_atlas():
    df = atlas.read_atlas()
    assert len(df) >= 2000
    for col in ("family", "n", "m", "N", "graph", "max_re_eig_A", "lambda2", "lambda_max", "c", "kappa_P", "P",
                "slope_min", "slope_eta_printed", "slope_eta_corrected", "slope_etadel_printed",
                "slope_etadel_corrected", "eta_exists"):
        assert col in df.columns, col
    assert set(df.family) >= {"paper", "single-integrator", "double-integrator", "oscillator", "hurwitz", "unstable",
                              "random", "random-hurwitz"}
    assert df.N.min() == 2 and df.N.max() == 50
    s = atlas.atlas_summary(df)
    assert s["bound_violations"] == 0
    assert s["non_hurwitz_feasible"] == 0 and s["non_hurwitz_min_slope"] >= 8
    assert s["hurwitz_finite_feasible"] == s["hurwitz_rows"] > 0


def test_the_atlas_is_deterministic_whoever_runs_it(tmp_path):
    systems = [c for c in atlas.system_cases() if c.name in ("single-integrator", "paper-shift-margin1")]
    graphs = atlas.graph_cases()[:3]
    out = []
    for k, workers in enumerate((1, 2)):
        df, _ = atlas.build_atlas(systems=systems, graphs=graphs, workers=workers)
        atlas.write_atlas(df, tmp_path / f"a{k}.csv", tmp_path / f"m{k}.json")
        out.append((tmp_path / f"a{k}.csv").read_bytes())
    assert out[0] == out[1] and out[0].count(b"\n") == 1 + len(systems) * len(graphs)


def test_map_cases_on_a_dask_client():
    distributed = pytest.importorskip("distributed")
    with distributed.Client(processes=False, n_workers=1, threads_per_worker=2, dashboard_address=None) as client:
        assert map_cases(_square, range(5), scheduler=client) == [0, 1, 4, 9, 16]
    with pytest.raises(PetlabValueError, match="scheduler must be a dask scheduler address"):
        map_cases(_square, range(2), scheduler=3)
