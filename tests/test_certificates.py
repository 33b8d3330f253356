"""data/certificates (petlab.products.certificate_tables): the writer, the Makefile's cache, the report rows'
status logic.

The writer runs on two agents of the paper's dynamics on one edge (dim ξ = 6, four firing sets) with delays of
one step, so that its SDPs take a fraction of a second; the paper's example itself is ``make certify``.
"""

import hashlib
import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import petlab
from petlab import PetlabValueError
from petlab.products import certificate_claims as CC
from petlab.products import certificate_tables as C

ROOT = Path(__file__).resolve().parent.parent
FOLDER = ROOT / "data" / "certificates"


@pytest.fixture(scope="module")
def two_cfg():
    cfg = petlab.load_paper_example()
    return cfg.replace(agents=2, edges=[[1, 2]], x0=np.asarray(cfg.x0)[:2], horizon=0.4, delay_set=[0.002],
                       delay_bound=0.002)


#: The writer's delay settings in the test: the example's own (one step; not solved twice) and every delay of 0–1 steps.
SETTINGS = {"own": ((0.002, 0.002), "same"), "zero-to-one": (0.002, "same")}
EDGE = {"horizon": 4.0, "starts": 2, "seeds": (0,), "rtol": 1.0, "start": 1.0}


@pytest.fixture(scope="module")
def written(two_cfg, tmp_path_factory):
    out = tmp_path_factory.mktemp("certificates")
    meta = C.write_certificates(out, two_cfg, rules=("theorem2",), settings=SETTINGS, targets=(0.5,),
                                fractions=(C.SIGMA_REPORT_FRACTION,), seeds=(0, 1), attack_runs=2, tol=0.1, edge=EDGE,
                                workers=1)
    return out, meta


def test_rule_strategy():
    assert C.rule_strategy("relative", 0.0) == "relative:models=1"
    assert C.rule_strategy("relative", 2.5) == "relative:models=1,eta=2.5"
    assert C.rule_strategy("theorem2", 2.5) == "theorem2"
    with pytest.raises(PetlabValueError, match="rule must be one of"):
        C.rule_strategy("zoh", 1.0)


def test_the_writer_writes_its_tables_and_provenance(written):
    out, meta = written
    tables = C.read_certificates(out)
    t = tables["certificates"]
    assert list(t.columns) == list(C.CERTIFICATE_COLUMNS)
    assert list(t["case"]) == ["paper", "sigma_max", "sigma_fraction"] * 2 and set(t["rule"]) == {"theorem2"}
    assert list(t["delays"]) == ["none"] * 3 + ["paper"] * 3
    for dl, g in t.groupby("delays"):
        top = g.set_index("case").loc["sigma_max"]
        assert top["status"] == "certified", top["message"]
        assert 1 < top["sigma_max"] < top["sigma_bracket_high"] <= top["sigma_max"] * 1.1  # no cap at σ = 1
        frac = g.set_index("case").loc["sigma_fraction"]
        assert frac["sigma"] == pytest.approx(C.SIGMA_REPORT_FRACTION * top["sigma_max"], rel=1e-5)
        assert frac["ultimate_disagreement"] < top["ultimate_disagreement"]  # at σ_max the rate is at the floor
        assert (g["method"] == "exact").all()  # two agents with delays: the enumeration is small (method "auto")
    top = t.set_index(["delays", "case"]).loc[("none", "sigma_max")]
    assert top["margin_lmi"] >= top["margin_required"] > 0
    assert top["attack_runs"] > 0 and top["attack_max_ratio"] <= 1 + CC.RATIO_TOL
    assert top["ultimate_disagreement"] == pytest.approx(math.sqrt(top["intersample_bound"]), rel=1e-5)  # 6 digits
    # provenance: the files' hashes, no absolute path, no time stamp
    for name in C.TABLE_NAMES:
        assert meta["files"][f"{name}.csv"] == hashlib.sha256((out / f"{name}.csv").read_bytes()).hexdigest()
    text = (out / "meta.json").read_text()
    assert str(out) not in text and "/work" not in text and "date" not in json.loads(text)
    assert tables["meta"] == meta
    # the wall times are kept apart from the results (petlab.precision): timings.csv, joined back on reading
    for name in C.TABLE_NAMES:
        assert not set(C.TIMING_COLUMNS) & set(pd.read_csv(out / f"{name}.csv").columns), name
    timings = pd.read_csv(out / C.TIMINGS_FILE)
    assert list(timings.columns) == ["table", "row", *C.TIMING_COLUMNS]
    assert (timings[timings["table"] == "certificates"]["solve_s"].to_numpy() == t["solve_s"].to_numpy()).all()
    assert (t["solve_s"] > 0).all()


def test_the_tradeoff_off_the_table_for_the_explorer(written, two_cfg):
    """``tradeoff_tables`` (what the explorer asks for a target off the tables): from a σ_max row, a certificate at
    half of it, η for the target, the candidate simulated; the same candidate as the writer's at that fraction."""
    out, _ = written
    t = C.read_certificates(out)["certificates"]
    pts, best = C.tradeoff_tables(t, two_cfg, rules=("theorem2",), targets=(0.5,), fractions=(0.5,), seeds=(0, 1))
    smax = t.set_index(["delays", "case"]).loc[("none", "sigma_max"), "sigma_max"]
    assert len(pts) == 1 and len(best) == 1 and pts.iloc[0]["delays"] == "none"
    row = best.iloc[0]
    assert row["sigma"] == pytest.approx(0.5 * smax, rel=1e-12) and row["meets_target"] and row["strategy"] == "theorem2"
    assert 0.9 * math.sqrt(C.ETA_SAFETY) * 0.5 <= row["ultimate_disagreement"] <= 0.5
    assert C.tradeoff_tables(t, two_cfg, rules=("relative",), targets=(0.5,))[0].empty  # no σ_max row: no candidate


def test_every_row_re_runs_from_its_table(written, two_cfg):
    """The ``strategy`` column is a spec ``get_strategy`` accepts (η and the dead time in it where the rule takes them):
    certified again from the row's own σ, η and rate, with its bound."""
    from petlab.strategies import get_strategy

    out, _ = written
    t = C.read_certificates(out)["certificates"]
    assert set(t["strategy"]) == {"theorem2", "theorem2:dead_time=1"}
    for _, r in t[t["case"] == "sigma_fraction"].iterrows():
        assert get_strategy(r["strategy"]).dead_time == (1 if r["delays"] == "paper" else 0)
        again = petlab.certify(two_cfg.system(), r["strategy"], sampling_period=r["sampling_period"], sigma=r["sigma"],
                               eta=r["eta"], b=r["b"], delay_bound=r["delay_bound"], rate=r["rate"],
                               delays=two_cfg.delay_model() if r["delays"] == "paper" else None)
        assert again.status == r["status"] == "certified"
        assert again.V_inf == pytest.approx(r["V_inf"], rel=1e-3)
    assert C.rule_strategy("relative", 10.85) == "relative:models=1,eta=10.85"
    assert get_strategy(C._with_dead_time("relative:models=1,eta=10.85", two_cfg, "paper")).dead_time == 1


def test_the_edge_and_the_steady_disagreement_beside_the_certificates(written):
    """σ_edge is the largest bounded σ of the edge search (edges.csv), the conservatism σ_max/σ_edge, and the
    steady-state disagreement is beside each certified bound."""
    out, _ = written
    tables = C.read_certificates(out)
    t, edges = tables["certificates"], tables["edges"]
    assert list(edges.columns) == list(C.EDGE_COLUMNS)
    for dl, g in t.groupby("delays"):
        e = edges[edges["delays"] == dl]
        assert e["bounded"].any() and not e["bounded"].all()
        assert (g["sigma_edge"] == e[e["bounded"]]["sigma"].max()).all()
        assert (g["sigma_edge_high"] == e[~e["bounded"]]["sigma"].min()).all()
        top = g.set_index("case").loc["sigma_max"]
        assert top["conservatism"] == pytest.approx(top["sigma_max"] / top["sigma_edge"], rel=1e-5)
        ok = g[g["status"] == "certified"]
        assert (ok["steady_disagreement"] > 0).all()
        np.testing.assert_allclose(ok["bound_over_steady"], ok["ultimate_disagreement"] / ok["steady_disagreement"],
                                   rtol=1e-5)


def test_the_table_with_delays_reuses_the_examples_own_and_solves_the_others(written):
    """certificates_delays.csv: the setting equal to the example's delays is the certificate of certificates.csv (same
    rate and bound, σ_max with delays beside it); every delay of 0–1 steps is solved, re-checked and attacked."""
    out, _ = written
    tables = C.read_certificates(out)
    d, t = tables["certificates_delays"], tables["certificates"]
    assert list(d.columns) == list(C.DELAYED_COLUMNS) and list(d["delays"]) == list(SETTINGS)
    own, every = d.iloc[0], d.iloc[1]
    paper = t.set_index(["delays", "case"]).loc[("paper", "paper")]
    assert (own["rate"], own["V_inf"]) == (paper["rate"], paper["V_inf"])
    top = t.set_index(["delays", "case"]).loc[("paper", "sigma_max")]
    assert own["sigma_max_with_delays"] == top["sigma_max"] and math.isnan(every["sigma_max_with_delays"])
    assert (own["p_min"], own["p_max"], every["p_min"], every["p_max"]) == (1, 1, 0, 1)
    assert every["status"] == "certified", every["message"]
    assert every["strategy"] == "theorem2:dead_time=1" and every["attack_runs"] > 0
    assert every["attack_max_ratio"] <= 1 + CC.RATIO_TOL and every["margin_lmi"] >= every["margin_required"]
    rows = CC.delayed_claims(d)
    assert [r[0] for r in rows] == ["certificate_four_agents_theorem2_own", "certificate_four_agents_theorem2_zero-to-one"]
    assert [r[5] for r in rows] == ["certified", "certified"] and "Theorem 2" in rows[0][3] and "without delays" in rows[0][3]
    broken = d.copy()
    broken.loc[1, "attack_max_ratio"] = 1.01
    assert CC.delayed_claims(broken)[1][5] == "not certified"


def test_the_tradeoff_meets_its_target_with_a_certificate(written):
    out, _ = written
    tables = C.read_certificates(out)
    pts, best = tables["tradeoff_points"], tables["tradeoff"]
    assert len(pts) == 2 and list(best["delays"]) == ["none", "paper"]  # one candidate per setting
    assert list(best["strategy"]) == ["theorem2", "theorem2:dead_time=1"]  # with the delays: the rule's dead time
    row = best.iloc[1]
    assert row["status"] == "certified" and row["meets_target"]
    assert row["ultimate_disagreement"] <= row["target"] == 0.5
    # η was chosen from the bound's linearity in η: the certificate's own bound is close to the target
    assert row["ultimate_disagreement"] >= 0.9 * math.sqrt(C.ETA_SAFETY) * row["target"]
    assert row["broadcasts_q10"] <= row["broadcasts_median"] <= row["broadcasts_q90"]
    assert row["broadcasts_median"] >= 2  # the initial exchange of both agents


# -- the report's rows: statuses from comparisons -------------------------------------------------------------------
def _row(**changes):
    row = {k: math.nan for k in C.CERTIFICATE_COLUMNS}
    row.update(rule="theorem2", strategy="theorem2", delays="none", case="sigma_max", sigma=0.3, eta=10.85,
               status="certified", sigma_max=0.3, sigma_bracket_high=0.31, rate=0.1, ultimate_disagreement=2.0,
               margin_lmi=1e-6, margin_P=1e-5, margin_bound=1e-6, margin_required=1e-9, attack_runs=48,
               attack_max_ratio=0.5, attack_max_pair_ratio=0.4, message="certified: …")
    row.update(changes)
    return row


def _status(**changes):
    table = pd.DataFrame([_row(case="paper"), _row(**changes)])
    (row,) = CC.certificate_claims(table)
    return row[5], row[4]


def test_report_status_certified_when_every_check_passes():
    status, value = _status()
    assert status == "certified" and "σ_max = 0.3" in value


@pytest.mark.parametrize("changes", [
    {"status": "infeasible", "message": "infeasible: the LMIs have no solution"},
    {"status": "inconclusive", "message": "the solver did not answer"},
    {"attack_max_ratio": 1.01},  # a simulation broke the envelope
    {"attack_max_pair_ratio": 1.2},  # ... or the pairwise bound between samples
    {"margin_lmi": 1e-12},  # the re-check's margin below the required one
    {"margin_bound": math.nan},
    {"attack_max_ratio": math.nan},  # never attacked
])
def test_report_status_flips_when_a_check_fails(changes):
    status, _ = _status(**changes)
    assert status == "not certified"


def test_report_rows_on_a_real_pair_certified_and_not(two_cfg, written):
    """A configuration where a certificate exists (h = 0.002) and one where none does (h = 1 s, infeasible at the
    rate floor): the rows' statuses flip.  (The infeasible one is certified directly: ``max_sigma`` has no lower
    end to stop at when no σ is certified.)"""
    from petlab.certificates import RATE_FLOOR, certify

    out, _ = written
    ok = CC.certificate_claims(C.read_certificates(out)["certificates"])
    assert [r[5] for r in ok] == ["certified", "certified"]
    assert "Theorem 2 (eq:DecCond, eq:eta) is stated without delays" in ok[1][3] and "etadel" not in ok[1][3]
    (edge,) = [r for r in CC.conservatism_claims(C.read_certificates(out)["certificates"]) if r[0].endswith("_none")]
    assert edge[5] == "holds empirically" and "σ_max/σ_edge" in edge[4]
    bad = certify(two_cfg.system(), "theorem2", sampling_period=1.0, sigma=0.3, eta=1.0, rate=RATE_FLOOR)
    assert bad.status == "infeasible"
    t = pd.DataFrame([C.certificate_row(bad, rule="theorem2", delays="none", case=case, strategy="theorem2")
                      for case in ("paper", "sigma_max")])
    (row,) = CC.certificate_claims(t)
    assert row[5] == "not certified" and row[4].startswith("infeasible")


# -- the committed tables --------------------------------------------------------------------------------------------
def test_make_certify_records_its_inputs_from_the_import_closure():
    """data/certificates/inputs.json names what the tables are made from: the module's import closure
    (bounds.py among it: lambda_bar enters every rule's context), the example and the lock."""
    from petlab.products import pipeline

    recorded = pipeline.recorded_inputs(FOLDER)
    for f in ("petlab/products/certificate_tables.py", "petlab/bounds.py", "petlab/parallel.py",
              "petlab/data/paper_example.toml", "environment.lock"):
        assert f in recorded, f
    closure = {p.relative_to(ROOT).as_posix() for p in pipeline.library_modules("petlab.products.certificate_tables")}
    assert {k for k in recorded if k.endswith(".py")} == closure


def test_committed_tables_are_consistent():
    tables = C.read_certificates(FOLDER)
    t = tables["certificates"]
    assert set(t["rule"]) == set(C.RULES) and set(t["delays"]) == {"none", "paper"}
    # the paper's four agents with the paper's delays: certified for the paper's two rules, every transition re-checked
    for rule in ("theorem2", "theorem3-state"):
        r = t.set_index(["rule", "delays", "case"]).loc[(rule, "paper", "paper")]
        assert CC.certificate_holds(r) and r["method"] == "decomposed" and r["lmis"] == 104976, r["message"]
        assert r["strategy"] == f"{rule}:dead_time=7"
    d = tables["certificates_delays"]
    assert set(d["delays"]) == set(C.DELAY_SETTINGS) and set(d["rule"]) == set(C.RULES)
    for name in C.TABLE_NAMES:
        assert tables["meta"]["files"][f"{name}.csv"] == hashlib.sha256((FOLDER / f"{name}.csv").read_bytes()).hexdigest()
    best = tables["tradeoff"]
    assert best["meets_target"].all() and (best["ultimate_disagreement"] <= best["target"]).all()


def test_the_tradeoff_figure_draws_the_certified_curve_over_the_fronts():
    import matplotlib

    matplotlib.use("agg")
    from petlab.plotting import plot_certificate_tradeoff

    fronts = pd.DataFrame({"system": "paper", "rule": "zoh", "measure": "final_disagreement", "order": [0, 1],
                           "broadcasts_median": [10.0, 100.0], "quality_median": [1.0, 0.1]})
    trade = pd.DataFrame({"rule": "theorem2", "target": [0.3, 1.0], "ultimate_disagreement": [0.29, 0.97],
                          "broadcasts_q10": [300, 90], "broadcasts_median": [310, 95], "broadcasts_q90": [320, 99],
                          "final_median": [0.05, 0.2], "mean_median": [1.0, 2.0]})
    fig = plot_certificate_tradeoff(trade, fronts)
    ax, ax2 = fig.axes
    assert ax.get_xscale() == "log" and ax.get_yscale() == "log"
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert "zoh (empirical)" in labels and "theorem2 certified (bound)" in labels
    np.testing.assert_allclose(np.asarray(ax2.lines[0].get_xdata(), dtype=float), [0.3, 1.0])
    with pytest.raises(PetlabValueError, match="measure"):
        plot_certificate_tradeoff(trade, fronts, measure="tail")
    import matplotlib.pyplot as plt

    plt.close("all")
