"""The standalone app (``make app``): Voilà serves app/explorer.ipynb; in Chromium a reader changes a control,
and reads the certificate of what is drawn.

Voilà pre-heats a kernel (``app/voila.json``): the notebook runs when the server starts, so the times are
taken as a reader arriving at a running server meets them: the server's start (until it answers), the wait
until its processes are quiet (the pre-heated kernel has run the notebook), then the first render (page
requested until the explorer's first picture is on the page).  They are printed and written to
``build/screenshots/app_timings.json``; screenshots go to ``build/screenshots/`` for a person to look at.

The certificate, as a reader meets it: the paper's four agents with their delays are ``not covered`` (the
method's reason is shown); the relative rule with models and no delays is certified at σ = 0.05 (the green
band appears on the states); η moved rescales the bound and starts no solve (the page's count of solves
stays); σ moved above σ_max (0.064 at h = 0.002) turns it infeasible and the band goes; a solve in flight
does not hold up a redraw; the design button moves σ and η to a certified setting.
"""

from __future__ import annotations

import io
import json
import time
import urllib.request

import numpy as np
import pytest
from browser_harness import (
    ROOT,
    SCREENSHOTS,
    ExplorerPage,
    launch_browser,
    new_page,
    require_chromium,
    voila_server,
    wait_quiet,
)

require_chromium()
pytest.importorskip("voila", reason="the app needs voila (the notebooks extra): run `make env`")
pytestmark = [pytest.mark.browser, pytest.mark.slow]

APP = ROOT / "app" / "explorer.ipynb"
#: the band's colour as drawn (#2e8b57 at alpha 0.16 over white), in RGB
BAND = np.array([222, 236, 228])


def test_make_app_serves_the_explorer():
    makefile = (ROOT / "Makefile").read_text()
    assert "explorer.ipynb" in makefile and "\napp:" in makefile and "cd app" in makefile  # reads app/voila.json
    config = json.loads((ROOT / "app" / "voila.json").read_text())["VoilaConfiguration"]
    assert config["preheat_kernel"] is True and config["default_pool_size"] == 1


def _band_pixels(page) -> int:
    """Pixels of the certified band's colour in the states' half of the picture on screen."""
    from PIL import Image

    png = page.locator("img.petlab-explore-image").screenshot()
    rgb = np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)
    left = rgb[:, : rgb.shape[1] // 2]
    return int((np.abs(left - BAND).max(axis=2) <= 3).sum())


def _table_row(name, **match) -> dict:
    """The first row of ``data/certificates/<name>.csv`` whose columns have the given values (as text)."""
    import csv

    with open(ROOT / "data" / "certificates" / f"{name}.csv", newline="", encoding="utf-8") as f:
        return next(r for r in csv.DictReader(f) if all(r[k] == v for k, v in match.items()))


def _sigma_max_shown(text: str) -> float | None:
    """The σ_max a certificate line states ("σmax = 0.06396 for this rule"), or None."""
    import re

    m = re.search(r"σmax = ([0-9.e+-]+) for this rule", text)
    return float(m.group(1)) if m else None


def _cert(ex, what, done, timeout=240.0):
    return ex.wait(lambda s: s["cert"] is not None and done(s["cert"]), what, timeout)


def test_app_redraws_and_shows_what_is_certified():
    with voila_server(APP) as (url, start_s, pid), launch_browser() as browser:
        preheat_s = wait_quiet(pid)
        page = new_page(browser, 1300, 1300)
        # Voila's page template asks a CDN for Font Awesome's style sheets (icons the explorer does not use):
        # answered here, so that the test needs no network (offline, a browser logs two failed loads)
        page.route("https://cdn.jsdelivr.net/npm/@fortawesome/**",
                   lambda route: route.fulfill(status=200, content_type="text/css", body="/* offline */"))
        t0 = time.perf_counter()
        page.goto(url, wait_until="commit", timeout=120_000)  # Voila streams the page while the kernel runs it
        ex = ExplorerPage(page, timeout=180.0)
        first = ex.first(timeout=300.0)
        first_render_s = time.perf_counter() - t0
        body = page.locator("body").inner_text()
        assert "import petlab" not in body and "computer-checked proof" in body  # no code; what certified means
        link = page.locator("a", has_text="Certify your own system")
        with urllib.request.urlopen(url + link.get_attribute("href"), timeout=10) as resp:
            assert b"# Certify your own system" in resp.read()
        assert first["strategy"] == "theorem3-state" and first["eta"] == 10.85
        SCREENSHOTS.mkdir(parents=True, exist_ok=True)
        page.screenshot(path=str(SCREENSHOTS / "app_first.png"))
        # the paper's four agents with their delays: not covered, and why
        s = _cert(ex, "the certificate of the paper's setting", lambda c: c["status"] == "not covered")
        assert "dead time" in s["cert"]["text"] and s["cert"]["bound"] == ""
        # the same rule with the dead time of the delays (7 samples): the paper's own setting, certified (the table
        # of make certify: no solve), the band drawn; then back (a σ change there would start a minute-long solve)
        s = ex.change(first, [ex.select("theorem3-state:dead_time=7")], {"strategy": "theorem3-state"})
        s = _cert(ex, "the paper's setting certified", lambda c: c["status"] == "certified" and c["source"] == "table")
        row = _table_row("certificates_delays", rule="theorem3-state", delays="paper")
        assert float(s["cert"]["bound"]) == pytest.approx(float(row["ultimate_disagreement"]), rel=1e-5)
        assert "dead_time=7" in s["cert"]["text"] and _band_pixels(page) > 1000
        page.screenshot(path=str(SCREENSHOTS / "app_delays_certified.png"))
        s = ex.change(s, [ex.select("theorem3-state")], {"strategy": "theorem3-state"})
        s = ex.change(s, [ex.keys("σ", "ArrowRight", 2)], {"sigma": 0.6})
        assert s["counts"] != first["counts"] or s["dis"] != first["dis"]
        # no delays, the relative rule with the paper's models, σ = 0.05: certified, the band drawn
        s = ex.change(s, [ex.keys("d (s)", "ArrowLeft", 2), ex.select("relative:models=1"), ex.type("σ", 0.05)],
                      {"strategy": "relative-model", "sigma": 0.05})
        s = _cert(ex, "certified at σ = 0.05", lambda c: c["status"] == "certified")
        # σ_max of the rule at h, searched in the background (tolerance 1 %): inside the bracket of make certify's
        # search (tolerance 0.1 %), [σ_max, σ_bracket_high), widened by the explorer's tolerance
        row = _table_row("certificates", rule="relative", delays="none", case="sigma_max")
        lo, hi = float(row["sigma_max"]), float(row["sigma_bracket_high"])
        shown = _sigma_max_shown(_cert(ex, "σ_max", lambda c: _sigma_max_shown(c["text"]) is not None)["cert"]["text"])
        assert lo * (1 - 0.011) <= shown <= hi, (shown, lo, hi)
        bound = float(s["cert"]["bound"])
        assert _band_pixels(page) > 1000
        page.screenshot(path=str(SCREENSHOTS / "app_certified.png"))
        # η: the bound rescales, no solve is started
        solves = _cert(ex, "no job running", lambda c: c["running"] == "" and "searching" not in c["text"])["cert"]["solves"]
        s = ex.change(s, [ex.type("η", 5)], {"eta": 5.0})
        s = _cert(ex, "the rescaled bound", lambda c: c["source"] == "rescaled", 30)
        assert s["cert"]["status"] == "certified" and s["cert"]["solves"] == solves
        assert float(s["cert"]["bound"]) == pytest.approx(bound * np.sqrt(5 / 10.85), rel=1e-5)
        # σ above σ_max: infeasible, the bound and the band gone
        s = ex.change(s, [ex.keys("σ", "ArrowRight", 1)], {"sigma": 0.1})
        s = _cert(ex, "infeasible at σ = 0.1", lambda c: c["status"] == "infeasible")
        assert s["cert"]["bound"] == "" and s["cert"]["solves"] > solves
        page.wait_for_timeout(300)
        assert _band_pixels(page) < 50
        page.screenshot(path=str(SCREENSHOTS / "app_infeasible.png"))
        # a job in flight does not hold up a redraw: the new rule starts the certificate at σ = 0.1 (not in the tables)
        # and then the rule's σ_max search (many solves); on a quiet machine the first can end before any redraw
        # shows it (CI saw that), so the test waits for either and draws η's picture while it runs
        s = ex.change(s, [ex.select("theorem2")], {"strategy": "theorem2", "sigma": 0.1})
        s = _cert(ex, "a solve running", lambda c: c["running"] in ("certificate", "sigma_max"), 60)
        s2 = ex.change(s, [ex.type("η", 10.85)], {"eta": 10.85})
        assert s2["cert"]["running"] in ("certificate", "sigma_max")  # drawn while a solve (or the σ_max after it) runs
        _cert(ex, "certified at σ = 0.1", lambda c: c["status"] == "certified")
        # the design for the target D = 1: the button moves σ and η to a certified setting that meets it
        page.locator("button.petlab-explore-apply").click()
        s = _cert(ex, "the design's certificate", lambda c: c["status"] == "certified" and c["bound"] != ""
                  and float(c["bound"]) <= 1.0, 120)
        # the design is make certify's for Theorem 2 and D = 1 (tradeoff.csv): σ past 1 (the slider widens to it)
        row = _table_row("tradeoff", rule="theorem2", delays="none", target="1")
        sigma, eta = float(row["sigma"]), float(row["eta"])
        s = ex.wait(lambda st: st["sigma"] == sigma and st["eta"] == eta, "the design's σ and η")
        assert ex.readout("σ") == sigma and ex.readout("η") == eta
        page.screenshot(path=str(SCREENSHOTS / "app_design.png"))
        # a σ not solved yet: the time from the key press to its certificate on the page (measured, not asserted)
        t1 = time.perf_counter()
        s = ex.change(s, [ex.type("σ", 0.7)], {"sigma": 0.7})
        picture_s = time.perf_counter() - t1
        s = _cert(ex, "certified at σ = 0.7", lambda c: c["status"] == "certified" and c["source"] != "table")
        sigma_to_certificate_s = time.perf_counter() - t1
        assert page.locator("text=Error").count() == 0
        assert page.console_errors == []
    (SCREENSHOTS / "app_timings.json").write_text(json.dumps(
        {"server_start_s": round(start_s, 2), "preheat_s": round(preheat_s, 2), "first_render_s": round(first_render_s, 2),
         "redraw_ms_in_kernel": s["ms"], "sigma_change_to_picture_s": round(picture_s, 2),
         "sigma_change_to_certificate_s": round(sigma_to_certificate_s, 2)}, indent=1) + "\n")
    print(f"\nVoila answered after {start_s:.1f} s, quiet (pre-heated) after {preheat_s:.1f} s more; first render "
          f"{first_render_s:.1f} s after the page was requested; a σ change: its picture after {picture_s:.2f} s, its "
          f"certificate after {sigma_to_certificate_s:.1f} s")
