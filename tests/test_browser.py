"""The notebooks in a real browser: JupyterLab in the system's Chromium, driven as a person would (issue 11).

Notebook 09: Run All, then η (typed into the slider's box, and dragged), σ (arrow keys on the slider) and the
strategy, changed one at a time and back to back over several rounds; every change must put new images
into the widget's own output area (not the Log Console, not elsewhere), with the printed counts of the
values the controls show, and no widget error, no "Loading widget", no JavaScript error.  Notebook 05
is opened without running: its stored Figures 5-7 must render.

JupyterLab runs on copies of the notebooks (its autosave cannot touch the tracked files).  Screenshots
go to ``build/screenshots/`` for a person to look at.  Without Chromium the module is skipped in one line.
"""

from __future__ import annotations

import re
import shutil
import time

import pytest
from browser_harness import (ROOT, SCREENSHOTS, jupyter_api, jupyterlab_server, launch_browser, new_page,
                             require_chromium)

require_chromium()
pytestmark = pytest.mark.browser

NOTEBOOKS = ROOT / "notebooks"
TIMEOUT = 30.0  # s, for one redraw or Run All on a loaded machine
#: the widget's status line (notebook 09, `draw`): summary, then the controls' values and the redraw count
STATUS = re.compile(r"(?P<strategy>[\w-]+): broadcasts \[(?P<counts>[\d, ]+)\].*final disagreement (?P<dis>[\d.]+)\n"
                    r"\[η = (?P<eta>[\d.]+), σ = (?P<sigma>[\d.]+), .*; redraw (?P<n>\d+) in (?P<secs>[\d.]+) s, "
                    r"simulation (?P<sim>[\d.]+) s\]")
OUTPUT = ".petlab-explore-output"
#: JS: the widget output's text, every image in it (a hash of its data, the mark set by _change), all output images
_READ = """() => {
  const out = document.querySelector('.petlab-explore-output');
  if (!out) return null;
  const hash = s => {
    let h = 2166136261;
    for (let i = 0; i < s.length; i++) h = Math.imul(h ^ s.charCodeAt(i), 16777619);
    return h >>> 0;
  };
  return {
    text: Array.from(out.querySelectorAll('pre')).map(p => p.textContent).join(''),
    images: Array.from(out.querySelectorAll('img')).map(i => ({hash: hash(i.src), old: i.dataset.petlabSeen === '1',
                                                              width: i.naturalWidth})),
    allImages: document.querySelectorAll('.jp-OutputArea-output img').length,
  };
}"""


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


def _read(page):
    state = page.evaluate(_READ)
    m = STATUS.search(state["text"]) if state else None
    if m is None:
        return None
    return {**state, **m.groupdict(), "counts": [int(c) for c in m["counts"].split(",")],
            "eta": float(m["eta"]), "sigma": float(m["sigma"]), "n": int(m["n"]), "secs": float(m["secs"]),
            "sim": float(m["sim"])}


def _wait(page, done, what):
    deadline = time.monotonic() + TIMEOUT
    while time.monotonic() < deadline:
        state = _read(page)
        if state is not None and done(state):
            return state
        page.wait_for_timeout(100)
    raise AssertionError(f"no redraw with {what} within {TIMEOUT:g} s; widget output: {page.evaluate(_READ)}")


def _change(page, prev, actions, expect):
    """Do ``actions`` back to back, wait for the redraw showing ``expect``; assert it drew new images in place."""
    page.evaluate("sel => document.querySelectorAll(sel + ' img').forEach(i => i.dataset.petlabSeen = '1')", OUTPUT)
    for act in actions:
        act()
    state = _wait(page, lambda s: s["n"] > prev["n"] and all(s[k] == v for k, v in expect.items())
                  and len(s["images"]) == 3 and not any(i["old"] for i in s["images"]), expect)
    assert len(state["images"]) == 3 and all(i["width"] > 0 for i in state["images"])
    assert [i["hash"] for i in state["images"]] != [i["hash"] for i in prev["images"]]
    assert state["allImages"] == 6, "images outside the widget: only the 3 static figures may be there"
    assert state["text"] != prev["text"]
    # the run drawn is the one the controls show
    assert float(_slider(page, "η").locator(".widget-readout").inner_text()) == state["eta"]
    assert float(_slider(page, "σ").locator(".widget-readout").inner_text()) == state["sigma"]
    assert page.locator(".widget-dropdown select").input_value() == state["strategy"]
    _page_is_clean(page)
    return state


def _slider(page, label):
    name = page.locator(".widget-label", has_text=re.compile(f"^{re.escape(label)}$"))
    return page.locator(".widget-slider", has=name)


def _type(page, label, value):
    """Type ``value`` into the box of slider ``label`` and press Enter."""
    def act():
        _slider(page, label).locator(".widget-readout").click()
        page.keyboard.press("Control+A")
        page.keyboard.type(str(value))
        page.keyboard.press("Enter")
    return act


def _keys(page, label, key, times):
    def act():
        _slider(page, label).locator(".noUi-handle").focus()
        for _ in range(times):
            page.keyboard.press(key)
    return act


def _drag(page, label, dx):
    def act():
        box = _slider(page, label).locator(".noUi-handle").bounding_box()
        x, y = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
        page.mouse.move(x, y)
        page.mouse.down()
        page.mouse.move(x + dx, y, steps=10)
        page.mouse.up()
    return act


def _select(page, value):
    return lambda: page.locator(".widget-dropdown select").select_option(value)


def test_interactive_notebook_redraws_in_place(lab, page):
    url, token = lab
    page.set_viewport_size({"width": 1400, "height": 1700})
    _open(page, url, token, "09_interactive.ipynb")
    widget_cell = page.locator(".jp-CodeCell").last
    assert "appear when the notebook is run" in widget_cell.locator(".jp-OutputArea").text_content()
    page.get_by_role("menuitem", name="View", exact=True).click()
    page.get_by_role("menuitem", name="Collapse All Code", exact=True).click()  # screenshots: outputs
    outputs = widget_cell.locator(".jp-Cell-outputWrapper")
    outputs.scroll_into_view_if_needed()
    _shot(page, "09_opened")

    t0 = time.perf_counter()
    page.get_by_role("menuitem", name="Run", exact=True).click()
    page.get_by_role("menuitem", name="Run All Cells", exact=True).click()
    first = _wait(page, lambda s: len(s["images"]) == 3, "the first plots")
    page.wait_for_selector(".jp-Notebook-ExecutionIndicator[data-status='idle']", timeout=TIMEOUT * 1000)
    print(f"Run All: {time.perf_counter() - t0:.1f} s; first redraw {first['secs']:.2f} s")
    static = page.locator(".jp-OutputArea-output pre", has_text="broadcasts [").first  # the static cell's print
    assert static.locator("xpath=ancestor::*[contains(@class, 'petlab-explore-output')]").count() == 0
    static = static.text_content()
    assert first["text"].startswith(static.strip()), "the first redraw must reproduce the static cell"
    assert first["n"] == 1 and first["eta"] == 10.85 and first["sigma"] == 0.5  # no redraw from rendering
    assert _slider(page, "η").locator(".widget-readout").inner_text() == "10.85"
    _page_is_clean(page)
    _shot(page, "09_run_all", outputs)

    back = {"strategy": "theorem3-state", "sigma": 0.5, "eta": 10.85}
    defaults = [_select(page, back["strategy"]), _type(page, "σ", back["sigma"]), _type(page, "η", back["eta"])]
    # round 1: one control at a time (typed η, σ by arrow keys, strategy), then back to the defaults back to
    # back, which must reproduce the static counts
    s = _change(page, first, [_type(page, "η", 5)], {"eta": 5.0})
    assert s["counts"] != first["counts"]
    s = _change(page, s, [_keys(page, "σ", "ArrowLeft", 2)], {"sigma": 0.4})
    s2 = _change(page, s, [_select(page, "zoh")], {"strategy": "zoh"})
    assert s2["counts"] != s["counts"]
    _shot(page, "09_round1_zoh", outputs)
    single = [s["secs"], s2["secs"]]
    s2 = _change(page, s2, defaults, back)
    assert s2["counts"] == first["counts"]
    # round 2: three controls back to back, then back to the defaults back to back
    s = _change(page, s2, [_type(page, "η", 20), _type(page, "σ", 0.3), _select(page, "zoh")],
                {"eta": 20.0, "sigma": 0.3, "strategy": "zoh"})
    assert s["counts"] != first["counts"]
    _shot(page, "09_round2_back_to_back", outputs)
    s2 = _change(page, s, defaults, back)
    assert s2["counts"] == first["counts"]
    # round 3: drag the η slider; then σ (arrow keys) and the strategy back to back
    s = _change(page, s2, [_drag(page, "η", 80)], {"strategy": "theorem3-state"})
    readout = float(_slider(page, "η").locator(".widget-readout").inner_text())
    assert s["eta"] == readout > 10.85 and s["counts"] != first["counts"]
    single.append(s["secs"])
    s = _change(page, s, [_keys(page, "σ", "ArrowRight", 3), _select(page, "theorem2")],
                {"sigma": 0.65, "strategy": "theorem2", "eta": readout})
    _shot(page, "09_round3_dragged", outputs)
    print(f"{s['n']} redraws; one control changed: redraw {min(single):.2f}-{max(single):.2f} s in the kernel, "
          f"of which simulation {s['sim']:.2f} s in the last")
    _page_is_clean(page)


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
