"""No tracked text file holds a path of the machine it was made on (issue 13).

Committed artefacts must be the same bytes in any checkout: no absolute path of this checkout, of
another checkout of petlab (a folder, then ``data/paper_example.toml``), of the temporary folder or of a
home directory.  A path counts only where one starts (after a quote, a space, a bracket, ...), so
base64 images and URLs do not trip the test.
"""

import re
import subprocess
import tempfile
from pathlib import Path

import pytest

from petlab.paths import ROOT

_START = r"(?<![\w.+/:\\-])"  # not inside a word, a base64 run, a URL or a longer path
_END = r"(?![\w.-])"
_BINARY = {".png", ".pdf", ".npz", ".npy", ".zip", ".gz"}


def _patterns() -> dict[str, re.Pattern]:
    roots = {str(ROOT), str(ROOT.resolve())}
    tmps = {tempfile.gettempdir(), str(Path(tempfile.gettempdir()).resolve())}
    homes = {str(Path.home()), str(Path.home().resolve())}
    alt = lambda paths: "|".join(re.escape(p) for p in sorted(paths, key=len, reverse=True))  # noqa: E731
    return {
        "this checkout": re.compile(f"(?:{alt(roots)}){_END}"),
        "the temporary folder": re.compile(f"{_START}(?:{alt(tmps)}){_END}"),
        "the home directory": re.compile(f"{_START}(?:{alt(homes)}){_END}"),
        "a home directory": re.compile(_START + r"(?:/home|/Users)/[\w.-]+/|[A-Za-z]:\\\\?Users\\\\?"),
        "a file of a petlab checkout": re.compile(
            _START + r"(?:/[\w.-]+)+/(?:data|figures|notebooks|petlab|tests|docs)/[\w.-]+"),
    }


def _tracked_text_files():
    try:
        r = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, text=True, timeout=60)
    except (OSError, subprocess.SubprocessError):
        r = None
    if r is None or r.returncode:
        pytest.skip("not a git checkout (or no git): no list of tracked files")
    for name in filter(None, r.stdout.split("\0")):
        path = ROOT / name
        if path.suffix.lower() in _BINARY or not path.is_file():
            continue
        data = path.read_bytes()
        if b"\0" not in data[:8192]:
            yield name, data.decode("utf-8", errors="replace")


def test_no_tracked_file_holds_a_path_of_this_machine():
    patterns = _patterns()
    found = []
    for name, text in _tracked_text_files():
        for what, pattern in patterns.items():
            for m in pattern.finditer(text):
                line = text.count("\n", 0, m.start()) + 1
                found.append(f"{name}:{line}: {what}: {m.group(0)!r}")
    assert not found, "machine paths in tracked files:\n" + "\n".join(found[:40])


# the examples are put together at run time, so that this file does not hold what it looks for
@pytest.mark.parametrize("text, what", [
    ('"config": "' + "/".join(["", "work", "elsewhere", "data", "paper_example.toml"]) + '"', "a file of a petlab checkout"),
    ("written to " + "/".join(["", "home", "ada", "runs", "x"]), "a home directory"),
    (f"cache {tempfile.gettempdir()}/petlab-sweeps-1/", "the temporary folder"),
    (f"'{ROOT}/figures/fig5_states.pdf'", "this checkout"),
])
def test_the_patterns_catch_machine_paths(text, what):
    assert _patterns()[what].search(text)


@pytest.mark.parametrize("text", [
    '"image/png": "iVBORw0KGgo/' + 'tmp/data/xAAAb+/' + 'home/abc/AAA"',  # base64 may contain anything
    # (written in pieces so that this file holds no path-like text itself)
    "https://files.pythonhosted.org/packages/ab/cd/petlab/data/x.whl",
    "see `data/paper_example.toml` and notebooks/05_paper_example.ipynb",
])
def test_the_patterns_ignore_base64_urls_and_relative_paths(text):
    assert not any(p.search(text) for p in _patterns().values())
