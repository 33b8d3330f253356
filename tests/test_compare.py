"""The comparison driver (petlab.products.compare): fronts, levels, resume, dask, the claim row."""

import numpy as np
import pandas as pd
import pytest

import petlab
from petlab.products import compare as C
from petlab.products.report import CLAIMS_HEADER


def test_pareto_front_keeps_the_non_dominated_points_cheapest_first():
    cost = [10, 20, 15, 40, 5, np.nan, 30]
    quality = [5.0, 2.0, 6.0, 1.0, 9.0, 0.1, 2.0]
    np.testing.assert_array_equal(C.pareto_front(cost, quality), [4, 0, 1, 3])
    assert len(C.pareto_front([1, 2], [np.inf, np.inf])) == 0


def test_interpolation_on_a_front_is_log_log():
    b, edge = C._interpolate_front(np.array([10.0, 100.0]), np.array([4.0, 1.0]), 2.0)
    assert b == pytest.approx(10 ** 1.5) and not edge
    assert np.isnan(C._interpolate_front(np.array([10.0]), np.array([4.0]), 2.0)[0])
    assert C._interpolate_front(np.array([10.0, 20.0]), np.array([1.0, 0.5]), 2.0) == (10.0, True)


def test_broadcasts_at_level_mean_and_t_interval_over_seeds():
    rows = []
    for s, scale in enumerate([1.0, 2.0, 3.0]):  # per seed, the level is reached at 100·scale broadcasts
        rows += [{"seed": s, "broadcasts": 100 * scale * f, "mean_disagreement": 2.0 / f} for f in (0.5, 1.0, 2.0)]
    out = C.broadcasts_at_level(pd.DataFrame(rows), "mean_disagreement", 2.0)
    assert out["reached"] == 3 and out["broadcasts_mean"] == pytest.approx(200.0)
    from scipy import stats

    half = stats.t.ppf(0.975, 2) * 100.0 / np.sqrt(3)
    assert (out["ci_low"], out["ci_high"]) == (pytest.approx(200 - half), pytest.approx(200 + half))
    assert C.broadcasts_at_level(pd.DataFrame(rows), "mean_disagreement", 0.1)["reached"] == 0


def test_random_connected_graph_is_connected_and_seeded():
    g = C.random_connected_graph(20, 0.2, seed=3)
    assert g.N == 20 and g.lambda2 > 0
    assert np.array_equal(g.adjacency, C.random_connected_graph(20, 0.2, seed=3).adjacency)
    with pytest.raises(petlab.PetlabValueError, match="no connected"):
        C.random_connected_graph(30, 0.0, seed=0)


def test_every_system_and_rule_is_declared():
    assert {"paper", "double-integrator", "unstable-3", "single-integrator"} == set(C.SYSTEMS)
    assert C.get_setup("unstable-3").system.N >= 20 and np.max(np.linalg.eigvals(C.UNSTABLE_A).real) > 0
    batches = C.comparison_batches()
    assert {b.rule for b in batches} == set(C.RULES)
    assert all(b.system == "single-integrator" for b in batches if b.rule == "dfj")
    assert len({b.key for b in batches}) == len(batches)
    with pytest.raises(petlab.PetlabValueError, match="unknown comparison rule 'nope'"):
        C.comparison_batches(rules=["nope"])


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    """Two rules on the paper's example, 2 seeds: a comparison small enough to run in a test."""
    tmp = tmp_path_factory.mktemp("cmp")
    kw = dict(batch_dir=tmp / "batches", systems=["paper"], rules=["periodic", "zoh-exp"], seeds=(0, 1), workers=1)
    first = C.run_comparison(tmp / "out", **kw)
    return tmp, kw, first


def test_run_comparison_writes_tables_and_resumes(small):
    tmp, kw, first = small
    assert first["ran"] == first["batches"] == 1 + len(C.RULES["zoh-exp"][0])
    tables = C.read_comparison(tmp / "out")
    assert len(tables["runs"]) == 2 * first["batches"]
    assert set(tables["levels"]["rule"]) == {"periodic", "zoh-exp"}
    assert "/" not in tables["meta"]["what"] and str(tmp) not in (tmp / "out" / "meta.json").read_text()
    before = {p.name: p.read_bytes() for p in (tmp / "out").iterdir()}
    again = C.run_comparison(tmp / "out", **kw)
    assert again["ran"] == 0 and again["skipped"] == first["batches"]
    assert {p.name: p.read_bytes() for p in (tmp / "out").iterdir()} == before


def test_dask_client_gives_the_same_runs(small):
    distributed = pytest.importorskip("distributed")
    tmp, kw, _ = small
    with distributed.LocalCluster(n_workers=1, processes=False, dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        out = C.run_comparison(tmp / "dask", **dict(kw, batch_dir=tmp / "dask-batches", rules=["zoh-exp"],
                                                     workers=1), client=client)
    assert out["ran"] == len(C.RULES["zoh-exp"][0])
    a = pd.read_csv(tmp / "dask" / "runs.csv")
    b = pd.read_csv(tmp / "out" / "runs.csv")
    pd.testing.assert_frame_equal(a, b[b["rule"] == "zoh-exp"].reset_index(drop=True))


def _levels(pairs):
    rows = []
    for system, vals in pairs.items():
        for rule, m in vals.items():
            rows.append({"system": system, "rule": rule, "measure": "mean_disagreement", "level": 1.0, "seeds": 10,
                         "reached": 10, "at_grid_edge": False, "broadcasts_mean": m, "ci_low": m - 5,
                         "ci_high": m + 5})
    return pd.DataFrame(rows)


def test_claim_row_status_follows_the_fronts():
    fewer = {"theorem3-state": 50, "zoh": 100, "relative-model": 50, "relative": 100}
    more = {"theorem3-state": 150, "zoh": 100, "relative-model": 150, "relative": 100}
    row = C.model_based_claim_row(_levels({"a": fewer, "b": fewer}))
    assert tuple(row) == CLAIMS_HEADER and row["status"] == "holds empirically"
    assert C.model_based_claim_row(_levels({"a": more, "b": more}))["status"] == "differs"
    mixed = C.model_based_claim_row(_levels({"a": fewer, "b": more}))
    assert mixed["status"] == "depends on the system" and "2 of 4" in mixed["explanation"]


def test_committed_tables_give_a_claim_row():
    tables = C.read_comparison()
    row = C.model_based_claim_row(tables["levels"])
    assert tuple(row) == CLAIMS_HEADER
    assert row["status"] in ("holds empirically", "differs", "depends on the system")
    assert set(tables["runs"]["system"]) == set(C.SYSTEMS)
    assert tables["runs"].groupby(["system", "rule", "point"]).size().min() >= 10


def test_progress_bar_counts_the_batches_and_is_quiet_by_default(tmp_path, capsys):
    kw = dict(batch_dir=tmp_path / "b", systems=["paper"], rules=["periodic"], seeds=(0,), workers=1)
    C.run_comparison(tmp_path / "quiet", **kw)
    assert capsys.readouterr().err == ""
    C.run_comparison(tmp_path / "bar", **dict(kw, batch_dir=tmp_path / "b2"), progress=True)
    err = capsys.readouterr().err
    assert "compare" in err and "1/1" in err


def test_zoh_exp_runs_held_and_modelled_and_is_judged_as_a_pair():
    assert ("zoh-exp-model", "zoh-exp") in C.MODEL_PAIRS
    specs = {spec for spec, *_ in C.RULES["zoh-exp-model"][0]}
    assert all("models=1" in s for s in specs) and not any("models=1" in s for s, *_ in C.RULES["zoh-exp"][0])
    assert "single-integrator" not in C.RULES["zoh-exp-model"][1]  # G = I there: the same rule
