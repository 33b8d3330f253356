"""data/certificates (petlab.products.certificate_tables): the writer, the Makefile's cache, the report rows'
status logic.

The writer runs on two agents of the paper's dynamics on one edge (dim ξ = 6, four firing sets),
so that its SDPs take a fraction of a second; the paper's example itself is ``make certify``.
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
    return cfg.replace(agents=2, edges=[[1, 2]], x0=np.asarray(cfg.x0)[:2], horizon=0.4)


@pytest.fixture(scope="module")
def written(two_cfg, tmp_path_factory):
    out = tmp_path_factory.mktemp("certificates")
    meta = C.write_certificates(out, two_cfg, rules=("theorem2",), delays=("none",), targets=(0.5,), fractions=(0.5,),
                                seeds=(0, 1), attack_runs=2)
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
    assert list(t["case"]) == ["paper", "sigma_max"] and set(t["rule"]) == {"theorem2"}
    top = t.set_index("case").loc["sigma_max"]
    assert top["status"] == "certified", top["message"]
    assert 0 < top["sigma_max"] < top["sigma_bracket_high"] <= C.SIGMA_HI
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


def test_the_tradeoff_meets_its_target_with_a_certificate(written):
    out, _ = written
    tables = C.read_certificates(out)
    pts, best = tables["tradeoff_points"], tables["tradeoff"]
    assert len(pts) == 1 and len(best) == 1
    row = best.iloc[0]
    assert row["status"] == "certified" and row["meets_target"]
    assert row["ultimate_disagreement"] <= row["target"] == 0.5
    # η was chosen from the bound's linearity in η: the certificate's own bound is close to the target
    assert row["ultimate_disagreement"] >= 0.9 * math.sqrt(C.ETA_SAFETY) * row["target"]
    assert row["broadcasts_q10"] <= row["broadcasts_median"] <= row["broadcasts_q90"]
    assert row["broadcasts_median"] >= 2  # the initial exchange of both agents


def test_the_paper_example_with_its_delays_is_a_row_that_says_why_not():
    """N = 4 with the paper's delays is beyond the method's reach (petlab.certificates.MAX_LMIS): the row says so, with the
    count, and never solves anything."""
    cfg = petlab.load_paper_example()
    t = C.certificate_table(cfg, rules=("theorem2",), delays=("paper",), attack_runs=1)
    assert set(t["status"]) == {"not covered"}
    assert t["message"].str.contains("38416 storages and 104976 LMIs").all()
    assert set(t["strategy"]) == {"theorem2:dead_time=7"}
    rows = CC.certificate_claims(t)
    assert [r[5] for r in rows] == ["not certified"] and "not computed" in rows[0][4]


def test_the_two_agent_table_with_delays(two_cfg):
    """certificates_delays.csv on a short delay (p = 1): the rule without delays, then with the delays at the rate found
    without them; re-checked, attacked, and read by the report (status computed)."""
    t = C.delayed_table(two_cfg, rules=("theorem3-state",), settings={"short": 0.002}, attack_starts=1, attack_seeds=1)
    assert list(t.columns) == list(C.DELAYED_COLUMNS) and list(t["delays"]) == ["none", "short"]
    r = t.iloc[1]
    assert r["status"] == "certified", r["message"]
    assert (r["p_min"], r["p_max"], r["dead_time"], r["modes"], r["lmis"]) == (0, 1, 1, 4, 36)
    assert r["strategy"] == "theorem3-state:dead_time=1" and r["rate"] == t.iloc[0]["rate"]
    assert r["margin_lmi"] >= r["margin_required"] > 0 and r["attack_runs"] > 0 and r["attack_max_ratio"] <= 1 + 1e-9
    assert r["sigma_max_no_delays"] > 0 and r["sigma_max_with_delays"] in (r["sigma_max_no_delays"],) or \
        math.isnan(r["sigma_max_with_delays"])
    (row,) = CC.delayed_claims(t)
    assert row[0] == "certificate_two_agents_theorem3-state_short" and row[5] == "certified"
    broken = t.copy()
    broken.loc[1, "attack_max_ratio"] = 1.01
    assert CC.delayed_claims(broken)[0][5] == "not certified"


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
    assert [r[5] for r in ok] == ["certified"]
    bad = certify(two_cfg.system(), "theorem2", sampling_period=1.0, sigma=0.3, eta=1.0, rate=RATE_FLOOR)
    assert bad.status == "infeasible"
    t = pd.DataFrame([C.certificate_row(bad, rule="theorem2", delays="none", case=case) for case in ("paper", "sigma_max")])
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
