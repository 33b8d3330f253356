"""The notebooks in a real browser: JupyterLab in the system's Chromium, driven as a person would (issues 11, 21).

Notebook 09 (the explorer, ``petlab.explore``): Run All, then η (typed into the slider's box, and dragged),
σ (arrow keys on the slider) and the strategy, changed one at a time and back to back over several rounds;
every change must put a new picture into the explorer's own image (not the Log Console, not elsewhere), with the
printed counts of the values the controls show, and no widget error, no "Loading widget", no JavaScript error.
Then the time from a control change (Enter in η's box, between two values) to its new picture on screen is
measured over 21 changes and written to ``build/screenshots/09_redraw_latency.json`` with its median (the goal
is 100 ms at the paper example's 10 s horizon, simulation included; a time is measured, not asserted: the house
keeps time-based goals out of pass/fail tests).  Notebook 05 is opened without running: its stored Figures 5-7
must render.

JupyterLab runs on copies of the notebooks (its autosave cannot touch the tracked files).  Screenshots
go to ``build/screenshots/`` for a person to look at.  Without Chromium the module is skipped in one line.
"""

from __future__ import annotations

import json
import shutil
import statistics
import time

import pytest
from browser_harness import (
    ROOT,
    SCREENSHOTS,
    ExplorerPage,
    jupyter_api,
    jupyterlab_server,
    launch_browser,
    new_page,
    require_chromium,
)

require_chromium()
pytestmark = pytest.mark.browser

NOTEBOOKS = ROOT / "notebooks"
TIMEOUT = 30.0  # s, for one redraw or Run All on a loaded machine
#: the goal: median time from a control change to the new picture on screen (reported, not asserted)
REDRAW_GOAL_MS = 100.0


@pytest.fixture(scope="module")
def lab(tmp_path_factory):
    """JupyterLab on a copy of the notebooks; yields (url, token)."""
    root = tmp_path_factory.mktemp("notebooks")
    for nb in NOTEBOOKS.glob("*.ipynb"):
        shutil.copy2(nb, root / nb.name)
    t0 = time.perf_counter()
    with jupyterlab_server(root) as (url, token):
        print(f"\nJupyterLab answered after {time.perf_counter() - t0:.1f} s")
        yield url, token


@pytest.fixture(scope="module", autouse=True)
def _fresh_screenshots():
    for old in SCREENSHOTS.glob("0[59]_*.png"):  # this module's, from an earlier run
        old.unlink()


@pytest.fixture(scope="module")
def browser():
    with launch_browser() as b:
        yield b


@pytest.fixture
def page(browser):
    p = new_page(browser)
    yield p
    p.close()


@pytest.fixture(scope="module", autouse=True)
def _tracked_notebooks_untouched():
    before = {p.name: p.read_bytes() for p in NOTEBOOKS.glob("*.ipynb")}
    yield
    assert {p.name: p.read_bytes() for p in NOTEBOOKS.glob("*.ipynb")} == before


def _shot(page, name, locator=None):
    SCREENSHOTS.mkdir(parents=True, exist_ok=True)
    (locator or page).screenshot(path=str(SCREENSHOTS / f"{name}.png"))


def _open(page, url, token, notebook):
    page.goto(f"{url}lab/tree/{notebook}?token={token}&reset")
    page.wait_for_selector(".jp-Notebook .jp-Cell", timeout=TIMEOUT * 1000)
    # the notebook's own kernel starts, with no kernel chooser and no news pop-up
    page.wait_for_function("() => document.querySelector('.jp-StatusBar-Widget')?.innerText"
                           ".includes('Python (petlab) | Idle')", timeout=TIMEOUT * 1000)
    assert page.locator(".jp-KernelName").inner_text() == "Python (petlab)"
    assert page.locator(".jp-Dialog").count() == 0, page.locator(".jp-Dialog").all_inner_texts()
    assert page.locator(".Toastify__toast").count() == 0, page.locator(".Toastify__toast").all_inner_texts()


def _page_is_clean(page):
    text = page.locator(".jp-Notebook").text_content()  # offscreen cells too (content-visibility)
    assert "Error displaying widget" not in text and "Loading widget" not in text
    # JupyterLab's Log Console counter (empty while nothing was logged): no output went there
    assert page.locator(".jp-LogConsoleStatusItem").inner_text().strip() == ""
    assert page.console_errors == []


def test_interactive_notebook_redraws_in_place(lab, page):
    url, token = lab
    page.set_viewport_size({"width": 1400, "height": 1500})
    _open(page, url, token, "09_interactive.ipynb")
    widget_cell = page.locator(".jp-CodeCell").last
    assert "appear when the notebook is run" in widget_cell.locator(".jp-OutputArea").text_content()
    page.get_by_role("menuitem", name="View", exact=True).click()
    page.get_by_role("menuitem", name="Collapse All Code", exact=True).click()  # screenshots: outputs
    outputs = widget_cell.locator(".jp-Cell-outputWrapper")
    outputs.scroll_into_view_if_needed()
    _shot(page, "09_opened")

    ex = ExplorerPage(page, TIMEOUT)
    t0 = time.perf_counter()
    page.get_by_role("menuitem", name="Run", exact=True).click()
    page.get_by_role("menuitem", name="Run All Cells", exact=True).click()
    first = ex.first()
    page.wait_for_selector(".jp-Notebook-ExecutionIndicator[data-status='idle']", timeout=180_000)
    print(f"Run All: {time.perf_counter() - t0:.1f} s; first picture {first['ms']} ms")
    static = page.locator(".jp-OutputArea-output pre", has_text="broadcasts [").first  # the static cell's print
    assert static.locator("xpath=ancestor::*[contains(@class, 'petlab-explore')]").count() == 0
    assert first["status"].startswith(static.text_content().strip()), "the first picture must be the static run"
    # no redraw from rendering: a second picture, if any, is the certificate's (the run reused, no simulation)
    assert (first["n"] == 1 or first["sim"] == 0) and first["eta"] == 10.85 and first["sigma"] == 0.5
    assert ex.readout("η") == 10.85
    assert first["images"] == 1 and page.locator(".jp-OutputArea-output img").count() == 2  # static + explorer
    _page_is_clean(page)
    # the certificate of the paper's setting (four agents with delays): not covered, the method's reason shown
    cert = ex.wait(lambda s: s["cert"] is not None and s["cert"]["status"] == "not covered", "the certificate", 120)
    assert "dead time" in cert["cert"]["text"] and cert["cert"]["bound"] == ""
    outputs.scroll_into_view_if_needed()
    _shot(page, "09_run_all", outputs)

    back = {"strategy": "theorem3-state", "sigma": 0.5, "eta": 10.85}
    defaults = [ex.select(back["strategy"]), ex.type("σ", back["sigma"]), ex.type("η", back["eta"])]
    # round 1: one control at a time (typed η, σ by arrow keys, strategy), then back to the defaults back to
    # back, which must reproduce the static counts
    s = ex.change(cert, [ex.type("η", 5)], {"eta": 5.0})
    assert s["counts"] != first["counts"]
    s = ex.change(s, [ex.keys("σ", "ArrowLeft", 2)], {"sigma": 0.4})
    s2 = ex.change(s, [ex.select("zoh")], {"strategy": "zoh"})
    assert s2["counts"] != s["counts"]
    _page_is_clean(page)
    _shot(page, "09_round1_zoh", outputs)
    s2 = ex.change(s2, defaults, back)
    assert s2["counts"] == first["counts"]
    # round 2: three controls back to back (the latest state wins), then back to the defaults
    s = ex.change(s2, [ex.type("η", 20), ex.type("σ", 0.3), ex.select("zoh")],
                  {"eta": 20.0, "sigma": 0.3, "strategy": "zoh"})
    assert s["counts"] != first["counts"]
    _shot(page, "09_round2_back_to_back", outputs)
    s2 = ex.change(s, defaults, back)
    assert s2["counts"] == first["counts"] and s2["src"] != first["src"]  # a new picture of the same run
    # round 3: drag the η slider; then σ (arrow keys) and the strategy back to back
    s = ex.change(s2, [ex.drag("η", 80)], {"strategy": "theorem3-state"})
    readout = ex.readout("η")
    assert s["eta"] == readout > 10.85 and s["counts"] != first["counts"]
    s = ex.change(s, [ex.keys("σ", "ArrowRight", 3), ex.select("theorem2")],
                  {"sigma": 0.65, "strategy": "theorem2", "eta": readout})
    _shot(page, "09_round3_dragged", outputs)
    _page_is_clean(page)

    # the goal: a control change to the new picture on screen, at the paper example's 10 s horizon
    s = ex.change(s, defaults, back)
    ms = ex.latencies("η", (5, 10.85), 21)
    median = statistics.median(ms)
    last = ex.read()
    _shot(page, "09_after_latency", outputs)
    _page_is_clean(page)
    split = _split(page, ex.marks)  # (adds a cell under the explorer: after the screenshots)
    SCREENSHOTS.mkdir(parents=True, exist_ok=True)
    (SCREENSHOTS / "09_redraw_latency.json").write_text(json.dumps(
        {"median_ms": median, "ms": ms, "split_median_ms": split, "last_status": last["status"]}, indent=1) + "\n")
    print(f"{last['n']} redraws; control change to picture on screen: median {median:.0f} ms (goal "
          f"{REDRAW_GOAL_MS:g} ms; min {min(ms):.0f}, max {max(ms):.0f}, n = {len(ms)}); in the kernel the last took "
          f"{last['ms']} ms, simulation {last['sim']} ms")
    print("split (medians, ms):", split)
    assert len(ms) == 21 and all(m > 0 for m in ms)


def _split(page, marks) -> dict:
    """Where the time of each measured change went (medians, ms), from the kernel's own clock: a cell added
    under the explorer prints ``ex.timings`` (epoch seconds of the change's arrival and of the hand-over)."""
    page.keyboard.press("Escape")
    page.locator(".jp-CodeCell").last.click()
    page.keyboard.press("Escape")
    page.keyboard.press("b")
    page.keyboard.press("Enter")
    page.keyboard.type(f"import json; print('TIMINGS' + json.dumps(ex.timings[-{len(marks)}:]))")
    page.keyboard.press("Shift+Enter")
    out = page.locator(".jp-OutputArea-output", has_text="TIMINGS").last
    out.wait_for(timeout=TIMEOUT * 1000)
    timings = json.loads(out.inner_text().split("TIMINGS", 1)[1].strip())
    rows = []
    for m, t in zip(marks, timings):
        to_kernel = (t["changed_at"] - m["pressed"]) * 1e3
        handed = (t["sent_at"] - m["pressed"]) * 1e3
        rows.append({"press_to_kernel": to_kernel, "simulation": t["simulation_s"] * 1e3,
                     "certificate_lookup": t["certificate_s"] * 1e3, "artists": t["artists_s"] * 1e3,
                     "render_and_png": t["render_png_s"] * 1e3, "kernel_total": t["sent_s"] * 1e3,
                     "kernel_cpu": t["cpu_s"] * 1e3, "kernel_to_src_set": m["src_set_ms"] - handed,
                     "decode_and_frame": m["shown_ms"] - m["src_set_ms"], "total": m["shown_ms"]})
    return {k: round(statistics.median(r[k] for r in rows), 1) for k in rows[0]}


def test_lab_uses_the_venv_settings(lab):
    """``make env`` copied jupyter/overrides.json into the venv, and this JupyterLab applies it (no news pop-up)."""
    url, token = lab
    schema = jupyter_api(url + "lab/api/settings/@jupyterlab/apputils-extension:notification", token)["schema"]
    assert schema["properties"]["fetchNews"]["default"] == "false"
    assert schema["properties"]["checkForUpdates"]["default"] is False


def test_paper_example_shows_stored_figures(lab, page):
    url, token = lab
    page.set_viewport_size({"width": 1400, "height": 2400})
    _open(page, url, token, "05_paper_example.ipynb")
    cell = page.locator(".jp-CodeCell", has_text="plotting.example_figures(")
    cell.scroll_into_view_if_needed()
    images = cell.locator(".jp-OutputArea-output img")
    assert images.count() == 3  # Figures 5, 6, 7
    for k in range(3):
        images.nth(k).scroll_into_view_if_needed()
        assert images.nth(k).evaluate("i => i.complete && i.naturalWidth > 300 && i.naturalHeight > 150")
    _shot(page, "05_stored_figures", cell.locator(".jp-Cell-outputWrapper"))
    _page_is_clean(page)
