"""The documentation site: ``make docs`` builds without a warning, its internal links resolve, and
in a real browser its pages render (figures loaded and visible, math typeset by MathJax).

The build writes only into the untracked ``build/docs``; screenshots go to ``build/screenshots``.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
from html.parser import HTMLParser
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SITE = ROOT / "build" / "docs"
sys.path.insert(0, str(ROOT / "docs"))

from browser_harness import SCREENSHOTS, launch_browser, new_page, require_chromium  # noqa: E402  (the shared harness)
from check_links import broken_links  # noqa: E402


def _build_site() -> subprocess.CompletedProcess:
    return subprocess.run(["make", "--no-print-directory", "docs"], cwd=ROOT, capture_output=True, text=True,
                          timeout=900)


@pytest.fixture(scope="module")
def site():
    """The site, built once per module by ``make docs`` (the same command a person runs)."""
    before = _git_status()
    proc = _build_site()
    assert proc.returncode == 0, f"make docs failed:\n{proc.stdout[-4000:]}\n{proc.stderr[-4000:]}"
    assert _git_status() == before, "make docs changed files of the work tree (it may write only into build/)"
    return proc


def _git_status() -> str | None:
    if shutil.which("git") is None or not (ROOT / ".git").exists():
        return None
    return subprocess.run(["git", "status", "--porcelain", "--untracked-files=all"], cwd=ROOT,
                          capture_output=True, text=True, check=True).stdout


@pytest.mark.docs
def test_make_docs_builds_without_warnings(site):
    # -W turns a warning into a failed build; --keep-going lists all of them, so none may be printed either
    log = site.stdout + site.stderr
    assert "WARNING" not in log and "ERROR" not in log, log[-4000:]
    assert "0 broken" in site.stdout
    for page in ("index.html", "docs/index.html", "docs/api/simulation-and-results.html",
                 "docs/paper-to-code.html", "docs/own-system.html", "figures/reproduction.html",
                 "notebooks/05_paper_example.html", "notebooks/11_faults.html"):
        assert (SITE / page).is_file(), page


@pytest.mark.docs
def test_every_notebook_is_a_page(site):
    for nb in sorted((ROOT / "notebooks").glob("[0-9][0-9]_*.ipynb")):
        assert (SITE / "notebooks" / f"{nb.stem}.html").is_file(), nb.name


@pytest.mark.docs
def test_paper_to_code_lists_the_labels_the_code_cites(site):
    html = (SITE / "docs" / "paper-to-code.html").read_text(encoding="utf-8")
    for label in ("eq:LMI", "eq:kekz", "eq:deltadel", "eq:etadel", "eq:disagreement"):
        assert f"<code class=\"docutils literal notranslate\"><span class=\"pre\">{label}</span></code>" in html, label
    # eq:LMI is implemented by lmi_design, linked to its API entry
    assert 'href="api/design.html#petlab.lmi_design"' in html


@pytest.mark.docs
def test_every_exported_name_has_an_api_entry(site):
    import petlab

    pages = "".join(p.read_text(encoding="utf-8") for p in (SITE / "docs" / "api").glob("*.html"))
    missing = [name for name in petlab.__all__ if name != "__version__" and f'id="petlab.{name}"' not in pages]
    assert not missing


class _Prose(HTMLParser):
    """The text of a page outside code, scripts and the math MathJax typesets."""

    SKIP = {"pre", "code", "script", "style", "textarea"}

    def __init__(self):
        super().__init__(convert_charrefs=True)
        self.depth, self.text = 0, []

    def handle_starttag(self, tag, attrs):
        classes = (dict(attrs).get("class") or "").split()
        if self.depth or tag in self.SKIP or "math" in classes:
            self.depth += tag not in ("br", "img", "hr", "input", "meta", "link")

    def handle_endtag(self, tag):
        if self.depth:
            self.depth -= 1

    def handle_data(self, data):
        if not self.depth:
            self.text.append(data)


@pytest.mark.docs
def test_no_page_shows_raw_tex(site):
    # LaTeX outside the math MathJax typesets (e.g. a text/markdown output holding $$...$$) is shown raw
    shown = []
    for page in sorted(SITE.rglob("*.html")):
        if "_static" in page.relative_to(SITE).parts:
            continue
        parser = _Prose()
        parser.feed(page.read_text(encoding="utf-8"))
        text = "".join(parser.text)
        for raw in ("$$", "\\begin{", "\\frac{", "\\hspace"):
            if raw in text:
                shown.append(f"{page.relative_to(SITE)}: {raw}")
    assert not shown


def test_link_checker_finds_a_broken_link_and_a_missing_fragment(tmp_path):
    (tmp_path / "a.html").write_text('<a href="b.html#there">b</a> <a href="c.html">c</a> <a id="x"></a>'
                                     '<a href="#x">self</a> <a href="https://example.org/">out</a>')
    (tmp_path / "b.html").write_text('<h1 id="here">b</h1>')
    assert broken_links(tmp_path) == [
        "a.html: b.html#there (no id 'there' in b.html)",
        "a.html: c.html (no such file)",
    ]


# ------------------------------------------------------------------------------------------------
# in a browser
# ------------------------------------------------------------------------------------------------
#: Debian's MathJax (``apt-get install -y libjs-mathjax``), served to the pages instead of the CDN copy
#: the site names, so that the check runs without network.
LOCAL_MATHJAX = Path("/usr/share/javascript/mathjax")
_MATHJAX_SHIM = """
// the classes Sphinx's own MathJax configuration processes (myst-nb marks notebook content tex2jax_ignore)
window.MathJax = {tex2jax: {inlineMath: [["\\\\(", "\\\\)"]], displayMath: [["\\\\[", "\\\\]"]],
                            processClass: "tex2jax_process|mathjax_process|math|output_area"},
                  messageStyle: "none", showMathMenu: false};
(function () {
  var s = document.createElement("script");
  s.src = "https://mathjax.localhost/MathJax.js?config=TeX-AMS_CHTML";
  document.head.appendChild(s);
})();
"""


def _serve_local_mathjax(page) -> None:
    def cdn(route):
        route.fulfill(status=200, content_type="application/javascript", body=_MATHJAX_SHIM)

    def local(route):
        rel = route.request.url.split("://mathjax.localhost/", 1)[1].split("?", 1)[0]
        path = (LOCAL_MATHJAX / rel).resolve()
        if path.is_file() and LOCAL_MATHJAX.resolve() in path.parents:
            route.fulfill(status=200, path=str(path))
        else:
            route.fulfill(status=404, body="")

    page.route("https://cdn.jsdelivr.net/npm/mathjax*/**", cdn)
    page.route("https://mathjax.localhost/**", local)


_MATH_STATE = """() => {
  const maths = [...document.querySelectorAll("main span.math, main div.math")];
  const typeset = maths.filter(m => m.querySelector("mjx-container, .MathJax_CHTML, .MathJax"));
  const raw = maths.filter(m => /\\\\\\(|\\\\\\[/.test(m.innerText));
  return {total: maths.length, typeset: typeset.length, raw: raw.length};
}"""

_IMAGES = """() => [...document.querySelectorAll("main img")].map(img => {
  img.scrollIntoView();
  const r = img.getBoundingClientRect();
  return {src: img.getAttribute("src"), complete: img.complete, natural: img.naturalWidth,
          width: r.width, height: r.height, hidden: getComputedStyle(img).visibility === "hidden"};
})"""


def _answer_mathjax_cdn(page) -> None:
    """No local MathJax: the page's request for the CDN copy is answered here with an empty script (no network)."""
    page.route("https://cdn.jsdelivr.net/npm/mathjax*/**",
               lambda route: route.fulfill(status=200, content_type="application/javascript",
                                           body="/* MathJax: not available without network (answered by the test) */"))


def _has_local_mathjax() -> bool:
    return LOCAL_MATHJAX.joinpath("MathJax.js").is_file()


def _open(browser, url: str, shot: str, *, min_math: int, lands_on: str | None = None):
    page = new_page(browser)
    if _has_local_mathjax():
        _serve_local_mathjax(page)
    else:
        _answer_mathjax_cdn(page)
    page.goto(url)
    if lands_on:  # a page that forwards (meta refresh)
        page.wait_for_url(lambda now: now != url and now.endswith(lands_on), timeout=30_000)
    page.wait_for_load_state("load")
    if min_math and _has_local_mathjax():
        from playwright.sync_api import TimeoutError as PlaywrightTimeout

        try:
            page.wait_for_function(f"() => ({_MATH_STATE})().typeset >= {min_math}", timeout=30_000)
        except PlaywrightTimeout:  # only a timeout: the assertion below says what was found
            pass
    math = page.evaluate(_MATH_STATE)
    images = page.evaluate(_IMAGES)
    SCREENSHOTS.mkdir(parents=True, exist_ok=True)
    if images:  # one screenshot with the first figure in view, one of the page as it opens
        page.locator("main img").first.scroll_into_view_if_needed()
        page.screenshot(path=str(SCREENSHOTS / shot.replace(".png", "-figure.png")))
    fragment = url.partition("#")[2]
    if fragment:
        page.locator(f'[id="{fragment}"]').scroll_into_view_if_needed()
    else:
        page.evaluate("() => window.scrollTo(0, 0)")
    page.screenshot(path=str(SCREENSHOTS / shot))
    return page, math, images


#: page: (file, screenshot, least images, least typeset formulas)
PAGES = {
    "index": (("index.html",), "docs-index.png", 0, 0),
    "simulate": (("docs", "api", "simulation-and-results.html"), "docs-api-simulate.png", 0, 0),
    "notebook 05": (("notebooks", "05_paper_example.html"), "docs-notebook-05.png", 3, 5),
    "own system": (("docs", "own-system.html"), "docs-own-system.png", 2, 5),
}


@pytest.fixture(scope="module")
def rendered(site):
    """Each page of :data:`PAGES` opened in Chromium: its console errors, math, images and the checks of its kind."""
    require_chromium()
    out = {}
    with launch_browser() as browser:
        for what, (parts, shot, min_images, min_math) in PAGES.items():
            url = SITE.joinpath(*parts).as_uri() + ("#petlab.simulate" if what == "simulate" else "")
            page, math, images = _open(browser, url, shot, min_math=min_math,
                                       lands_on="docs/index.html" if what == "index" else None)
            seen = {"errors": list(page.console_errors), "math": math, "images": images}
            if what == "index":
                seen["h1"] = page.locator("h1").first.inner_text().strip()
            if what == "simulate":
                entry = page.locator('dt[id="petlab.simulate"]')
                seen["entry"] = (entry.is_visible(), entry.inner_text(),
                                 page.locator('dt[id="petlab.simulate"] + dd dl.field-list').first.is_visible())
            out[what] = seen
            page.close()
    return out


@pytest.mark.docs
@pytest.mark.browser
def test_site_renders_in_a_browser(rendered):
    for what, seen in rendered.items():
        min_images, min_math = PAGES[what][2:]
        assert not seen["errors"], (what, seen["errors"])
        assert seen["math"]["total"] >= min_math, (what, seen["math"])  # the formulas are on the page
        assert len(seen["images"]) >= min_images, (what, seen["images"])
        for img in seen["images"]:
            assert img["complete"] and img["natural"] > 0, (what, "image not loaded", img)
            assert img["width"] > 100 and img["height"] > 50 and not img["hidden"], (what, "not visible", img)
    assert rendered["index"]["h1"].startswith("petlab")
    visible, text, fields = rendered["simulate"]["entry"]
    assert visible and "sampling_period" in text and fields


@pytest.mark.docs
@pytest.mark.browser
def test_site_typesets_math_in_a_browser(rendered):
    if not _has_local_mathjax():
        pytest.skip("typeset math not checked: no local MathJax and no network (apt-get install -y libjs-mathjax)")
    for what, seen in rendered.items():
        math = seen["math"]
        assert math["typeset"] == math["total"] and math["raw"] == 0, (what, math)
