"""petlab.explore without a browser: the widget's first picture is the run, a change redraws in place, the
latest control state wins, bad values are said under the controls; it takes a config, a file or a system.

The browser side (a person's clicks, the time to the picture on screen) is tests/test_browser.py.
"""

from __future__ import annotations

import io

import numpy as np
import pytest

import petlab
from petlab._validate import PetlabTypeError, PetlabValueError

pytest.importorskip("ipywidgets")
from petlab.explore import CONTROLS, Explorer, _grid_step, _nice_limits, _png  # noqa: E402


@pytest.fixture(scope="module")
def ex():
    # the runs and the picture (the certificates have their own tests below, with their worker process)
    return petlab.explore(horizon=2.0, certify=False)


def _image(png: bytes):
    from PIL import Image

    im = Image.open(io.BytesIO(png))
    im.load()
    return np.asarray(im)


def test_first_picture_is_the_configured_run(ex):
    cfg = petlab.load_paper_example()
    r = petlab.run_config(cfg, horizon=2.0)  # 1001 instants: recorded whole (at most 1500 are drawn)
    assert isinstance(ex, Explorer) and set(ex.controls) == set(CONTROLS)
    assert ex.redraws == 1 and ex.result.broadcast_counts.tolist() == r.broadcast_counts.tolist()
    np.testing.assert_allclose(ex.result.x, r.x, rtol=0, atol=0)
    img = _image(ex.image.value)
    assert img.ndim == 3 and img.shape[1] > 600 and (img < 250).any()  # something drawn on white
    assert "theorem3-state: broadcasts" in ex.status.value and "redraw 1 in" in ex.status.value
    assert ex.controls["eta"].value == 10.85 and ex.controls["d"].value == 0.014


def test_a_change_redraws_the_same_artists(ex):
    lines = [ln for lines in ex._picture.lines for ln in lines]
    fig = ex._picture.fig
    before, n = ex.image.value, ex.redraws
    ex.controls["eta"].value = 5.0
    assert ex.wait(60)
    assert ex.redraws == n + 1 and ex.image.value != before
    assert ex._picture.fig is fig and [ln for lines in ex._picture.lines for ln in lines] == lines
    cfg = petlab.load_paper_example()
    r = petlab.run_config(cfg, horizon=2.0, eta=5.0)
    assert ex.result.broadcast_counts.tolist() == r.broadcast_counts.tolist()
    np.testing.assert_allclose(lines[0].get_ydata(), r.x[:: max(1, len(r.t) // 1500 + (len(r.t) % 1500 > 0)), 0, 0])
    ex.controls["eta"].value = 10.85
    assert ex.wait(60)


def test_the_latest_state_wins(ex):
    n = ex.redraws
    for sigma in (0.3, 0.35, 0.4, 0.45, 0.6):  # back to back, faster than a redraw
        ex.controls["sigma"].value = sigma
    ex.controls["strategy"].value = "zoh"
    assert ex.wait(60)
    assert n + 1 <= ex.redraws <= n + 6
    r = petlab.run_config(petlab.load_paper_example(), horizon=2.0, sigma=0.6, strategy="zoh")
    assert ex.result.strategy == "zoh" and ex.result.broadcast_counts.tolist() == r.broadcast_counts.tolist()
    assert "σ = 0.6" in ex.status.value
    ex.controls["strategy"].value = "theorem3-state"
    ex.controls["sigma"].value = 0.5
    assert ex.wait(60)


def test_a_refused_run_is_said_under_the_controls_and_the_next_one_draws(ex):
    h = ex.controls["h"]
    h.options = (*h.options, 0.5)  # periodic sampling of the example diverges at h = 0.5 s
    h.value = 0.002
    assert ex.wait(60)
    n, before = ex.redraws, ex.image.value
    h.value = 0.5
    assert ex.wait(60)
    assert ex.redraws == n and ex.image.value == before
    assert "petlab-explore-error" in ex.status.value and "sampling" in ex.status.value
    h.value = 0.002
    assert ex.wait(60)
    assert ex.redraws == n + 1 and ex.error is None


def test_d_scales_the_delay_set_and_zero_removes_it(ex):
    cfg = ex.configure({**ex.values(), "d": 0.028})
    assert cfg.delay_bound == 0.028 and np.allclose(cfg.delay_set, [0.02, 0.024, 0.028])
    cfg = ex.configure({**ex.values(), "d": 0.0})
    assert cfg.delay_bound == 0.0 and cfg.delay_set is None and cfg.delay_fixed is None


def test_explore_takes_a_system_or_a_file(tmp_path):
    cfg = petlab.load_paper_example()
    ex = petlab.explore(cfg.system(), x0=cfg.x0, sampling_period=0.002, eta=10.85, horizon=1.0, certify=False)
    assert ex.config.delay_bound == 0 and ex.controls["d"].value == 0.0 and ex.redraws == 1
    path = tmp_path / "ring.toml"
    path.write_text(petlab.paths.PAPER_EXAMPLE.read_text())
    assert petlab.explore(str(path), horizon=1.0, certify=False).redraws == 1
    with pytest.raises(PetlabValueError, match="needs x0, sampling_period, eta"):
        petlab.explore(cfg.system())
    with pytest.raises(PetlabTypeError, match="config_or_system"):
        petlab.explore(42)
    with pytest.raises(PetlabValueError, match=r"unknown explorer control\(s\) \['etta'\]"):
        petlab.explore(etta=3)


def test_widget_text_where_widgets_do_not_render(ex):
    assert "appear when the notebook is run" in ex._repr_mimebundle_()["text/plain"]


@pytest.mark.parametrize("values", [(10.85,), (0.002,), (7.3, 10.85), (3.0,), (1234.5,)])
def test_slider_step_has_every_value_on_its_grid(values):
    step = _grid_step(*values)
    assert all(abs(v / step - round(v / step)) < 1e-9 for v in values)


def test_nice_limits_contain_the_data_and_round():
    for lo, hi in [(-5.2, 12.9), (0.0, 0.0), (1e-3, 2e-3), (-1e6, 3e6)]:
        a, b = _nice_limits(lo, hi)
        assert a < lo <= hi < b
    assert _nice_limits(-5.2, 12.9) == _nice_limits(-5.0, 12.5)  # nearby runs share the background


def test_png_encoder_round_trips():
    rgba = np.random.default_rng(0).integers(0, 256, size=(7, 5, 4), dtype=np.uint8)
    assert np.array_equal(_image(_png(rgba)), rgba)


# ------------------------------------------------------------------------------------------------
# the certificates (petlab._certifier behind the explorer)
# ------------------------------------------------------------------------------------------------
from concurrent.futures import Future, ThreadPoolExecutor  # noqa: E402

from petlab import _certifier as cz  # noqa: E402
from petlab._certifier import NOT_COVERED, RELATIVE_MODELS, Certifier, LatestWins, Method, Outcome, Request, seed_rows  # noqa: E402
from petlab.explore import _fit  # noqa: E402
from petlab.paths import DATA  # noqa: E402

CERTS = DATA / "certificates"
H, ETA = 0.002, 10.85


@pytest.fixture(scope="module")
def paper():
    return petlab.load_paper_example()


@pytest.fixture(scope="module")
def method(paper):
    return Method(paper.system())


def _csv_row(rule, case="paper", delays="none"):
    return next(r for r in seed_rows(CERTS)["certificates"]
                if r["rule"] == rule and r["case"] == case and r["delays"] == delays)


def test_the_adapter_gives_what_certify_gives(method, paper):
    req = Request("theorem2", 0.5, ETA, 1.0, H, 0.0)
    out = method.certify(req)
    cert = petlab.certify(paper.system(), "theorem2", sampling_period=H, sigma=0.5, eta=ETA)
    assert out.status == cert.status == "certified" and out.source == "solved"
    np.testing.assert_allclose([out.V_inf, out.pair_bound, out.intersample_bound],
                               [cert.V_inf, cert.pair_bound, cert.intersample_bound], rtol=1e-12)
    assert out.ultimate == pytest.approx(np.sqrt(cert.intersample_bound), rel=1e-12)


@pytest.mark.parametrize("rule, delays, says", [
    ("zoh", False, "holds the last received values"),
    ("theorem3-state", True, "dead time of 0 steps"),
    ("theorem3:dead_time=7", True, "declares a 'norm' term"),  # four agents with delays: certified (decomposed)
])
def test_what_the_method_refuses_is_not_covered_with_its_reason(method, paper, rule, delays, says):
    model = paper.delay_model() if delays else None
    req = Request(rule, 0.5, ETA, 1.0, H, 0.014, delays=("paper",) if delays else None, model=model)
    out = method.certify(req)
    assert out.status == NOT_COVERED and says in out.message and "\n" not in out.message
    assert method.max_sigma(req).status == NOT_COVERED


def test_the_rules_own_forms_decide_whether_eta_only_scales(method):
    for rule, d in (("theorem2", 0.0), ("theorem3-state", 0.014), (RELATIVE_MODELS, 0.0)):
        prop, _ = method.scaling(Request(rule, 0.5, 3.7, 1.0, H, d))
        assert prop, rule
    # Theorem 2's rule does not read d: the same forms, one key; Theorem 3's does
    k0, _ = method.certificate_key(Request("theorem2", 0.5, 3.7, 1.0, H, 0.0))
    assert k0 == method.certificate_key(Request("theorem2", 0.5, 8.0, 1.0, H, 0.014))[0]
    assert (method.certificate_key(Request("theorem3-state", 0.5, 3.7, 1.0, H, 0.014))[0]
            != method.certificate_key(Request("theorem3-state", 0.5, 3.7, 1.0, H, 0.028))[0])


def test_a_constant_not_proportional_to_eta_is_solved_at_each_eta(method):
    from petlab.strategies import Theorem2, const

    class Offset(Theorem2):  # κ = η + 0.5: not η·κ(1)
        name = base_name = "theorem2-offset"

        def threshold_terms(self, ctx):
            return [*super().threshold_terms(ctx), const(0.5)]

    rule = Offset()  # an instance: registering a name would change STRATEGY_NAMES for the tests after this one
    a, b = Request(rule, 0.5, 3.0, 1.0, H, 0.0), Request(rule, 0.5, 6.0, 1.0, H, 0.0)
    assert method.scaling(a)[0] is False
    (ka, pa), (kb, _) = method.certificate_key(a), method.certificate_key(b)
    assert pa is False and ka != kb


def test_the_rescaled_bound_is_a_fresh_solve_at_another_eta(method):
    """c, V_inf and the bound at the samples to 1e-6; the bound between samples to 1e-4 (its factor is a grid
    maximum plus a Lipschitz term of P, and the two solves' P differ within the solver's tolerance)."""
    a = method.certify(Request("theorem3-state", 0.5, ETA, 1.0, H, 0.014))
    fresh = method.certify(Request("theorem3-state", 0.5, 2.0, 1.0, H, 0.014))
    scaled = a.at_eta(2.0)
    assert scaled.source == "rescaled" and scaled.eta == 2.0 and a.rate == fresh.rate
    np.testing.assert_allclose([scaled.V_inf, scaled.pair_bound], [fresh.V_inf, fresh.pair_bound], rtol=1e-6)
    np.testing.assert_allclose(scaled.intersample_bound, fresh.intersample_bound, rtol=1e-4)
    assert a.at_eta(ETA) is a


class _Gate:
    """An executor whose jobs finish when the test says so (``release(k)``), recording what it was given."""

    def __init__(self):
        self.jobs, self.futures = [], []

    def submit(self, fn, job):
        f = Future()
        self.jobs.append(job)
        self.futures.append((f, fn, job))
        return f

    def release(self, k, value=None):
        f, fn, job = self.futures[k]
        f.set_result(fn(job) if value is None else value)

    def shutdown(self, **kw):
        pass


def _until(cond, timeout=10.0):
    import time

    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(0.005)
    return False


def test_one_job_at_a_time_and_the_latest_pending_wins():
    gate, got = _Gate(), []
    q = LatestWins(lambda job: gate.submit(None, job), lambda kind, key, res: got.append((kind, key, res)))
    q.submit("certificate", "A", "job A")
    assert _until(lambda: q.running == ("certificate", "A"))
    for k in ("B", "C", "D"):  # while A runs: each replaces the pending one
        q.submit("certificate", k, f"job {k}")
    q.submit("certificate", "A", "job A")  # the running one is not asked twice, nor the pending one
    q.submit("certificate", "D", "job D")
    assert q.pending("certificate") == "D" and q.replaced == 2 and len(gate.jobs) == 1
    gate.release(0, "result A")
    assert _until(lambda: len(gate.jobs) == 2)
    gate.release(1, "result D")
    assert q.wait(10)
    assert [k for _, k in q.started] == ["A", "D"] and [g[1:] for g in got] == [("A", "result A"), ("D", "result D")]
    q.close()


def test_a_result_is_handed_over_when_its_job_no_longer_runs():
    """The callback (which asks for the redraw that shows the answer) sees no job running, and the same job is not
    asked again while its answer is handed over; wait() returns only after the hand-over."""
    import threading

    gate, seen, inside = _Gate(), [], threading.Event()
    release = threading.Event()

    def done(kind, key, res):
        seen.append((q.running, q.idle()))
        q.submit(kind, key, "again")  # a redraw during the hand-over asks for what it shows
        inside.set()
        release.wait(10)

    q = LatestWins(lambda job: gate.submit(None, job), done)
    q.submit("sigma_max", "s", "job")
    assert _until(lambda: q.running is not None)
    gate.release(0, "result")
    assert inside.wait(10) and not q.wait(0.2)  # handing over: not idle yet
    release.set()
    assert q.wait(10) and seen == [(None, False)] and len(gate.jobs) == 1
    q.close()


def test_the_certificate_comes_first_and_cancel_drops_what_waits():
    gate = _Gate()
    q = LatestWins(lambda job: gate.submit(None, job), lambda *a: None)
    q.submit("design", "x", "design job")
    assert _until(lambda: q.running is not None)
    q.submit("sigma_max", "s", "sigma job")
    q.submit("certificate", "c", "certificate job")
    gate.release(0, 1)
    assert _until(lambda: len(gate.jobs) == 2) and gate.jobs[1] == "certificate job"
    q.cancel()
    gate.release(1, 2)
    assert q.wait(10) and [k for k, _ in q.started] == ["design", "certificate"]
    q.close()


def test_a_result_for_a_stale_setting_is_cached_not_shown(paper):
    gate, shown = _Gate(), []
    c = Certifier(paper.system(), on_result=lambda kind, res: shown.append((kind, res)), executor=gate)
    old, new = Request("theorem2", 0.35, ETA, 1.0, H, 0.0), Request("theorem2", 0.45, ETA, 1.0, H, 0.0)
    assert c.certificate(old) is None
    assert _until(lambda: len(gate.jobs) == 1)
    assert c.certificate(new) is None  # the explorer moved on: `new` is what is shown now
    a = Outcome("certified", "stub", eta=ETA, V_inf=1.0, pair_bound=1.0, intersample_bound=4.0)
    gate.release(0, a)
    assert _until(lambda: len(gate.jobs) == 2)
    assert shown == [] and a in c.certificates.values()  # cached, not shown
    b = Outcome("infeasible", "stub", eta=ETA)
    gate.release(1, b)
    assert _until(lambda: shown != [])
    assert shown == [("certificate", b)]
    n = len(c.started)
    assert c.certificate(new) is b and c.certificate(old) is a and len(c.started) == n  # returning: instant
    c.close()


def test_moving_eta_rescales_without_a_solve(paper):
    c = Certifier(paper.system(), executor=ThreadPoolExecutor(1))
    req = Request("theorem2", 0.5, ETA, 1.0, H, 0.0)
    assert c.certificate(req) is None and c.queue.wait(120)
    n, first = len(c.started), c.certificate(req)
    for eta in (1.0, 5.0, 30.0):
        o = c.certificate(Request("theorem2", 0.5, eta, 1.0, H, 0.0))
        assert o.source == "rescaled" and o.ultimate == pytest.approx(first.ultimate * np.sqrt(eta / ETA), rel=1e-12)
    assert c.sigma_max(Request("theorem2", 0.5, 1.0, 1.0, H, 0.0)) is None  # σ_max is asked once …
    assert c.queue.wait(120) and c.sigma_max(Request("theorem2", 0.5, 30.0, 1.0, H, 0.0)).status == "found"
    assert len(c.started) == n + 1  # … for every η
    c.close()


def test_the_cache_is_seeded_from_the_tables_of_make_certify(paper):
    c = Certifier(paper.system(), seeds=CERTS, executor=_Gate())
    assert c.seeded > 0
    t2 = _csv_row("theorem2")
    o = c.certificate(Request("theorem2", 0.5, ETA, 1.0, H, 0.0))  # d = 0: Theorem 2's forms do not read d
    assert o.source == "table" and o.status == "certified"
    assert o.ultimate == pytest.approx(float(t2["ultimate_disagreement"]), rel=1e-5)
    rel = _csv_row("relative")  # its strategy column is the spec, with the table's η; the rule column names the rule
    assert rel["strategy"] == f"relative:models=1,eta={float(rel['eta'])!r}"
    o = c.certificate(Request(RELATIVE_MODELS, 0.5, float(rel["eta"]), 1.0, H, 0.0))
    assert o.status == "infeasible" and o.source == "table"
    assert c.started == []
    other = petlab.MultiAgentSystem((paper.A, paper.B), petlab.path_graph(4), P=paper.P)
    assert Certifier(other, seeds=CERTS, executor=_Gate()).seeded == 0


def test_the_design_for_a_target_is_the_trade_off_of_make_certify(paper):
    c = Certifier(paper.system(), seeds=CERTS, executor=_Gate())
    row = next(r for r in seed_rows(CERTS)["tradeoff"] if r["rule"] == "theorem2" and float(r["target"]) == 1.0)
    for d in (0.014, 0.0):
        des = c.design(paper, Request("theorem2", 0.5, ETA, 1.0, H, d), 1.0)
        assert des.status == "found" and des.source == "table"
        assert (des.sigma, des.eta) == (float(row["sigma"]), float(row["eta"])) and des.bound <= 1.0
    assert c.design(paper, Request("zoh", 0.5, ETA, 1.0, H, 0.0), 1.0).status == NOT_COVERED
    assert c.started == []
    assert c.design(paper, Request("theorem2", 0.5, ETA, 1.0, H, 0.0), 2.0) is None  # not in the table: a job
    assert _until(lambda: c.queue.running is not None) and c.queue.running[0] == "design"
    c.close()


def test_a_design_off_the_table_calls_the_trade_off_machinery(monkeypatch, method, paper):
    import pandas as pd

    calls = []

    def tradeoff_tables(table, cfg, *, rules, targets, **kw):
        calls.append((table.to_dict("records"), cfg, rules, targets))
        best = pd.DataFrame([{"rule": rules[0], "sigma": 0.4, "eta": 0.123, "ultimate_disagreement": 1.9,
                              "broadcasts_median": 77.0}])
        return best, best

    monkeypatch.setattr(cz.tables_module(), "tradeoff_tables", tradeoff_tables)
    des = method.design(paper, Request(RELATIVE_MODELS, 0.5, ETA, 1.0, H, 0.0), 2.0, 0.06)
    (table, cfg, rules, targets), = calls
    assert rules == ("relative",) and targets == (2.0,) and cfg is paper
    assert table == [{"rule": "relative", "case": "sigma_max", "status": "certified", "delays": "none",
                      "sigma_max": 0.06}]
    assert (des.status, des.sigma, des.eta, des.bound, des.broadcasts) == ("found", 0.4, 0.123, 1.9, 77.0)


def test_fit_puts_a_slider_exactly_on_a_value():
    import ipywidgets as w

    s = w.FloatSlider(value=0.5, min=0.05, max=0.95, step=0.05)
    _fit(s, 0.8955)
    assert s.value == 0.8955 and s.min <= 0.05 and abs(0.8955 / s.step - round(0.8955 / s.step)) < 1e-9
    _fit(s, 0.03198)
    assert s.value == 0.03198 and s.min <= 0.03198 and s.readout_format == ".5f"


def test_the_explorer_shows_the_certificate_and_eta_starts_no_solve(paper):
    ex = petlab.explore(horizon=2.0, d=0.0, strategy="theorem2", certificates=CERTS)
    try:
        assert ex.wait(120, certificates=True)
        html = ex.certificate_html
        assert 'data-status="certified"' in html and 'data-source="table"' in html
        bound = float(_csv_row("theorem2")["ultimate_disagreement"])
        pic = ex._picture
        assert pic.line_bound.get_visible() and pic.line_bound.get_ydata()[0] == pytest.approx(bound, rel=1e-5)
        band = pic.bands[0].get_xy()
        mean = ex.result.x[:, :, 0].mean(axis=1)
        np.testing.assert_allclose(band[: len(mean), 1] - mean, 0.75 * pic.line_bound.get_ydata()[0], rtol=1e-12)
        n = len(ex.certifier.started)
        ex.controls["eta"].value = 5.0
        assert ex.wait(60, certificates=True)
        assert len(ex.certifier.started) == n and 'data-source="rescaled"' in ex.certificate_html
        assert pic.line_bound.get_ydata()[0] == pytest.approx(bound * np.sqrt(5.0 / ETA), rel=1e-5)
        # a solve in flight (σ not cached) does not hold up a redraw
        ex.controls["sigma"].value = 0.35
        assert _until(lambda: ex.certifier.queue.running is not None and ex.certifier.queue.running[0] == "certificate",
                      60)
        drawn = ex.redraws
        ex.controls["seed"].value = 3
        assert _until(lambda: ex.redraws > drawn, 30) and ex.certifier.queue.running is not None
        assert 'data-status="certifying"' in ex.certificate_html and not pic.line_bound.get_visible()
        assert ex.wait(180, certificates=True) and 'data-status="certified"' in ex.certificate_html
        ex.controls["strategy"].value = "zoh-theorem2"  # held values: refused by the forms, in this process
        n = len(ex.certifier.started)
        assert ex.wait(60)
        assert 'data-status="not covered"' in ex.certificate_html and "last received values" in ex.certificate_html
        assert not pic.line_bound.get_visible() and len(ex.certifier.started) == n
    finally:
        ex.close()


def _delayed_row(rule):
    return next(r for r in seed_rows(CERTS)["certificates_delays"] if r["rule"] == rule and r["delays"] == "paper")


def test_the_papers_four_agents_with_their_delays_are_seeded_certificate_and_sigma_max(paper):
    """certificates_delays.csv's rows for the paper's delays: the rule with its dead time at the table's σ and η is
    certified from the table, with its σ_max with delays; the same rule without the dead time is not covered."""
    c = Certifier(paper.system(), seeds=CERTS, executor=_Gate())
    row = _delayed_row("theorem3-state")
    req = cz.with_delays(paper, row["strategy"], float(row["eta"]), float(row["sigma"]))
    assert row["strategy"] == "theorem3-state:dead_time=7" and req.delays is not None
    o = c.certificate(req)
    assert o.source == "table" and o.status == "certified"
    assert o.ultimate == pytest.approx(float(row["ultimate_disagreement"]), rel=1e-5)
    s = c.sigma_max(req)
    assert s.source == "table" and s.sigma_max == float(row["sigma_max_with_delays"]) and s.bracket_high is None
    o5 = c.certificate(cz.with_delays(paper, row["strategy"], 5.0, float(row["sigma"])))  # κ ∝ η: rescaled
    assert o5.source == "rescaled" and o5.ultimate == pytest.approx(o.ultimate * np.sqrt(5.0 / float(row["eta"])))
    assert c.started == []
    plain = cz.with_delays(paper, "theorem3-state", float(row["eta"]), float(row["sigma"]))
    assert Method(paper.system()).certify(plain).status == NOT_COVERED
    c.close()


def test_the_explorer_offers_the_rules_with_the_dead_time_of_its_delays_and_shows_their_certificate():
    ex = petlab.explore(horizon=2.0, certificates=CERTS)  # the paper's example, with its delays (d = 14 ms)
    try:
        options = ex.controls["strategy"].options
        assert "theorem3-state:dead_time=7" in options and "theorem2:dead_time=7" in options
        assert ex.wait(120, certificates=True)  # the paper's rule without a dead time: not covered (a job says so)
        assert 'data-status="not covered"' in ex.certificate_html and "dead time" in ex.certificate_html
        n = len(ex.certifier.started)
        ex.controls["strategy"].value = "theorem3-state:dead_time=7"
        assert ex.wait(120, certificates=True)
        html = ex.certificate_html
        row = _delayed_row("theorem3-state")
        assert 'data-status="certified"' in html and 'data-source="table"' in html, html
        assert f'data-bound="{float(row["ultimate_disagreement"]):.6g}"' in html
        assert f"= {float(row['sigma_max_with_delays']):.4g} for this rule, h and delays" in html
        assert ex.result.broadcast_counts.sum() > 0 and len(ex.certifier.started) == n  # no solve: the tables
    finally:
        ex.close()
