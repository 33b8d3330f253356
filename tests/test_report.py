"""Issue 4: the reproduction report (claims.csv, figures/reproduction.md, meta.json)."""

import csv
import io
import json
import re

import pytest

from petlab.products import report as R

REQUIRED_KEYS = {
    "eig_A", "ctrb", "lmi", "theorem1", "lemma2", "upsilon", "eta_etadel", "eta_eta", "remark_small_h",
    "constant_terms", "lambda_min_Lhat", "E_c_vs_c1", "tk_printed", "tk_state", "figures_certified",
    "disagreement_state", "Voft_state", "disagreement_printed", "Voft_printed", "pair_bound_any_pair", "sparser",
}
SMALL = dict(sensitivity=(("σ", "0.25", {"sigma": 0.25}),), eta_grid_h=(0.002, 0.0), eta_grid_b=(1.0,), substeps=4)


@pytest.fixture(scope="module")
def small_report(paper_config):
    return R.build_report(paper_config.replace(horizon=4.0), **SMALL)


def test_every_required_claim_is_present_with_a_valid_status(small_report):
    keys = [c.key for c in small_report.claims]
    assert REQUIRED_KEYS <= set(keys)
    assert len(keys) == len(set(keys))
    # (that each status is one of R.STATUSES is the Claim constructor's check, test_claim_rejects_unknown_status)
    assert {"match", "differs", "holds empirically", "not certified"} <= {c.status for c in small_report.claims}
    assert all(c.explanation and c.where and c.reproduced_value for c in small_report.claims)


def test_statuses_on_the_example(small_report):
    st = {c.key: c.status for c in small_report.claims}
    for key in ("ctrb", "lmi", "theorem1", "lemma2", "upsilon", "disagreement_printed", "Voft_printed"):
        assert st[key] == "match", key
    for key in ("eig_A", "eta_etadel", "eta_eta", "remark_small_h", "constant_terms", "lambda_min_Lhat",
                "E_c_vs_c1", "tk_printed", "pair_bound_any_pair"):
        assert st[key] == "differs", key
    assert st["tk_state"] == "holds empirically"
    assert st["figures_certified"] == "not certified"
    assert "0.125 ± 0.4499i" in small_report.claim("eig_A").reproduced_value
    assert "0.2438" in small_report.claim("lmi").reproduced_value
    v = small_report.values
    assert not v["eta_theorem3"].feasible and not v["eta_theorem2"].feasible
    assert v["slope_floor"] > 5e4
    for key in ("eta_eta", "eta_etadel"):  # the z̆ term dominates both right-hand sides
        share = float(re.search(r"the z̆ term carries ([\d.]+) % of K_i", small_report.claim(key).explanation)[1])
        assert share > 99, key
    r1, r2, n = v["one_step_error"]
    assert n > 10 and r1 == pytest.approx(1.0, rel=1e-6) and r2 < 1e-6  # e(t_k + h) = −2E z, not −E z


def test_a_status_follows_the_computation(paper_config):
    # a long delay bound breaks Υ < 1/b_e: the same row must then say 'differs'
    cfg = paper_config.replace(delay_bound=0.2, delay_set=[0.2], horizon=1.0)
    rep = R.build_report(cfg, printed_rule=False, sensitivity=(), eta_grid_h=(0.002,), eta_grid_b=(1.0,), substeps=1)
    assert rep.claim("upsilon").status == "differs"
    assert "tk_printed" not in {c.key for c in rep.claims}
    assert rep.claim("eta_etadel").status == "differs"


def test_csv_round_trip_and_markdown(small_report):
    data = small_report.to_csv()
    rows = list(csv.reader(io.StringIO(data.decode())))
    assert tuple(rows[0]) == R.CLAIMS_HEADER
    assert [tuple(r) for r in rows[1:]] == [c.row() for c in small_report.claims]
    md = small_report.to_markdown()
    assert md.count("\n| ") >= len(small_report.claims)
    for heading in ("## Claims", "## Assumptions", "## Sensitivity", "## The lower bounds on η"):
        assert heading in md
    assert not re.search(r"20\d\d-\d\d-\d\d", md)  # no dates: deterministic
    assert "| σ | 0.25 |" in md


def test_write_report_is_atomic_and_deterministic(small_report, tmp_path):
    paths = [tmp_path / "claims.csv", tmp_path / "reproduction.md", tmp_path / "meta.json"]
    meta = R.write_report(small_report, *paths)
    first = [p.read_bytes() for p in paths]
    R.write_report(small_report, *paths)
    assert [p.read_bytes() for p in paths] == first
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(p.name for p in paths)  # no temp files left
    import hashlib

    stored = json.loads(paths[2].read_text())
    assert stored == json.loads(json.dumps(meta))
    assert sorted(stored["files"].values()) == sorted(hashlib.sha256(b).hexdigest() for b in first[:2])
    assert stored["claims"] == len(small_report.claims)
    assert sum(stored["status_counts"].values()) == len(small_report.claims)


def test_build_is_deterministic(paper_config):
    cfg = paper_config.replace(horizon=1.0)
    kw = dict(printed_rule=False, sensitivity=(), eta_grid_h=(0.002,), eta_grid_b=(1.0,), substeps=2)
    a, b = R.build_report(cfg, **kw), R.build_report(cfg, **kw)
    assert a.to_csv() == b.to_csv()
    assert a.to_markdown() == b.to_markdown()


def test_claim_rejects_unknown_status():
    with pytest.raises(ValueError, match=r"status 'ok' is not one of"):
        R.Claim("k", "c", "w", "p", "r", "ok", "e")


@pytest.mark.parametrize("x, text", [(0.0257038, "0.0257"), (278286.9, "2.783e5"), (1.1e-16, "1.1e-16"),
                                     (float("nan"), "nan"), (float("inf"), "inf"), (10.85, "10.85")])
def test_number_format(x, text):
    assert R._g(x) == text


# -- the registry of claims (petlab.products.claims) --------------------------------------------------------------
def test_every_claim_is_declared_once_with_its_place_and_statuses():
    from petlab.products import claims

    specs = claims.registered(R.claim_modules())
    keys = [s.key for s in specs]
    assert len(keys) == len(set(keys))
    assert REQUIRED_KEYS <= set(keys)
    assert {s.module for s in specs} == set(R.claim_modules())
    for s in specs:
        assert s.statuses and set(s.statuses) <= set(R.STATUSES), s.key
        assert s.group or (s.where and s.claim), s.key


def test_the_report_follows_the_registry_order(small_report):
    from petlab.products import claims

    order = {s.key: k for k, s in enumerate(claims.registered(R.claim_modules()))}
    # the rows of a group carry their own keys: the certificate group's start with "certificate_", the atlas's do not
    ranks = [order.get(c.key, order["certificates" if c.key.startswith("certificate_") else "atlas"])
             for c in small_report.claims]
    assert ranks == sorted(ranks)


def test_a_status_outside_the_declaration_is_an_error():
    from petlab.products import claims

    @claims.claim("test_only", claim="c", where="w", statuses=("match",), module="tests.not_collected")
    def _says_differs(ctx):
        return claims.Outcome("p", "r", "differs", "e")

    with pytest.raises(ValueError, match=r"claim 'test_only' .* gave status 'differs', which its declaration"):
        _says_differs.spec.evaluate(None)
    assert _says_differs.spec not in claims.registered(R.claim_modules())  # its module is not one the report collects
    with pytest.raises(ValueError, match="statuses must be some of"):
        claims.claim("bad", claim="c", where="w", statuses=("fine",), module="tests.not_collected")(lambda ctx: None)


def test_a_claim_that_does_not_apply_gives_no_row():
    from petlab.products import claims

    @claims.claim("test_none", claim="c", where="w", module="tests.not_collected")
    def _absent(ctx):
        return None

    assert _absent.spec.evaluate(None) == []


def test_every_status_in_the_committed_claims_is_in_the_legend():
    from petlab.products.claims import STATUS_LEGEND

    with open(R.CLAIMS_CSV, newline="", encoding="utf-8") as f:
        used = {row["status"] for row in csv.DictReader(f)}
    assert used and used <= set(STATUS_LEGEND)
    md = R.REPORT_MD.read_text(encoding="utf-8")
    legend = next(line for line in md.splitlines() if line.startswith("Statuses:"))
    for status in used:
        assert f"**{status}** ({STATUS_LEGEND[status]})" in legend, status
