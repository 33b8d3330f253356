"""What every browser test needs: the system's Chromium driven by Playwright, and a JupyterLab server.

Chromium comes from the system's packages (``apt-get install -y chromium``); Playwright's own browser
download (``playwright install``) is never used.  Without Chromium, :func:`require_chromium` skips the
calling test module with one line saying how to enable it::

    require_chromium()                       # at the top of a test module
    with launch_browser() as browser:
        page = new_page(browser)
        page.goto(url)
        assert not page.console_errors

:func:`jupyterlab_server` starts JupyterLab from this environment (``sys.executable -m jupyterlab``) on
127.0.0.1, a free port and a random token, with the settings ``make env`` installs into the venv
(``jupyter/overrides.json``: no news, no update check) and a throw-away user config, and stops the
server and the kernels it started, by their process ids.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
import urllib.error
import urllib.request
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: Screenshots for a person to look at (``build/`` is git-ignored).
SCREENSHOTS = ROOT / "build" / "screenshots"
#: The system's Chromium, or None.
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
CHROMIUM_ARGS = ("--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
                 "--disable-sync", "--no-first-run")
#: JupyterLab settings (overrides of its defaults), in the repository and as ``make env`` installs them.
LAB_OVERRIDES = ROOT / "jupyter" / "overrides.json"
VENV_LAB_OVERRIDES = Path(sys.prefix) / "share" / "jupyter" / "lab" / "settings" / "overrides.json"

__all__ = ["CHROMIUM", "SCREENSHOTS", "require_chromium", "launch_browser", "new_page", "free_port",
           "jupyterlab_server", "jupyter_api", "voila_server", "wait_quiet", "cpu_seconds", "ExplorerPage"]


def require_chromium() -> None:
    """Skip the calling test module, in one line saying how to enable it, when Chromium or Playwright is missing."""
    if CHROMIUM is None:
        pytest.skip("browser tests skipped: no chromium on PATH; enable them with `apt-get install -y chromium` "
                    "(as root; .ci/run does it)", allow_module_level=True)
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        pytest.skip("browser tests skipped: playwright is not installed; run `make env`", allow_module_level=True)


@contextlib.contextmanager
def launch_browser():
    """A headless Playwright ``Browser`` on the system's Chromium, closed at the end."""
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=list(CHROMIUM_ARGS), headless=True)
        try:
            yield browser
        finally:
            browser.close()


def new_page(browser, width: int = 1400, height: int = 1000):
    """A page whose ``page.console_errors`` collects JavaScript console errors and uncaught page errors."""
    page = browser.new_page(viewport={"width": width, "height": height})
    page.console_errors = []
    page.on("console", lambda msg: msg.type == "error" and page.console_errors.append(f"console: {msg.text}"))
    page.on("pageerror", lambda err: page.console_errors.append(f"page error: {err}"))
    return page


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on right now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _descendants(pid: int) -> list[int]:
    """Process ids of the children of ``pid``, recursively (Linux ``/proc``; empty elsewhere)."""
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        for children in Path(f"/proc/{p}/task").glob("*/children"):
            with contextlib.suppress(OSError):
                kids = [int(c) for c in children.read_text().split()]
                out += kids
                todo += kids
    return out


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    with contextlib.suppress(OSError):  # a zombie has exited
        return Path(f"/proc/{pid}/stat").read_text().split(") ")[-1][0] != "Z"
    return True


def _stop(pids: list[int], grace: float = 10.0) -> None:
    """SIGTERM, then SIGKILL after ``grace`` seconds, each process of ``pids`` that is still alive."""
    for sig in (signal.SIGTERM, signal.SIGKILL):
        for pid in pids:
            if _alive(pid):
                with contextlib.suppress(ProcessLookupError):
                    os.kill(pid, sig)
        deadline = time.monotonic() + grace
        while any(_alive(p) for p in pids) and time.monotonic() < deadline:
            time.sleep(0.1)


def jupyter_api(url: str, token: str, method: str = "GET", timeout: float = 5.0):
    """The JSON answer of a Jupyter server's REST ``url`` (e.g. ``url + "api/kernels"``), authenticated by ``token``."""
    req = urllib.request.Request(url, method=method, headers={"Authorization": f"token {token}"})
    with urllib.request.urlopen(req, timeout=timeout) as resp:
        return json.loads(resp.read() or b"null")


@contextlib.contextmanager
def jupyterlab_server(root_dir, timeout: float = 60.0):
    """Run JupyterLab on ``root_dir``; yields ``(url, token)`` (``url`` ends with ``/``).

    The user's own Jupyter config, settings and workspaces are replaced by a temporary folder; the
    application settings are the venv's (``make env`` copies ``jupyter/overrides.json`` there).  At
    the end the server is asked to shut down (it stops its kernels), then the server and every
    process it started are stopped by process id if still alive.
    """
    if not VENV_LAB_OVERRIDES.is_file() or VENV_LAB_OVERRIDES.read_bytes() != LAB_OVERRIDES.read_bytes():
        pytest.fail(f"JupyterLab settings missing or stale in {VENV_LAB_OVERRIDES.parent}: run `make env`")
    port, token = free_port(), secrets.token_hex(16)
    url = f"http://127.0.0.1:{port}/"
    with tempfile.TemporaryDirectory(prefix="petlab-lab-") as tmp:
        home = Path(tmp)
        env = _jupyter_home(home)
        cmd = [sys.executable, "-m", "jupyterlab", "--no-browser", "--ServerApp.ip=127.0.0.1",
               f"--ServerApp.port={port}", "--ServerApp.port_retries=0", f"--IdentityProvider.token={token}",
               f"--ServerApp.root_dir={root_dir}"]
        if os.geteuid() == 0:
            cmd.append("--allow-root")
        log_path = home / "server.log"
        with open(log_path, "w") as log:
            server = subprocess.Popen(cmd, env=env, cwd=root_dir, stdout=log, stderr=subprocess.STDOUT)
        started = []
        try:
            deadline = time.monotonic() + timeout
            while True:
                if server.poll() is not None:
                    raise RuntimeError(f"JupyterLab exited with {server.returncode}:\n{log_path.read_text()[-3000:]}")
                with contextlib.suppress(OSError):
                    jupyter_api(url + "api/status", token, timeout=2)
                    break
                if time.monotonic() > deadline:
                    raise RuntimeError(f"JupyterLab did not answer in {timeout:g} s:\n{log_path.read_text()[-3000:]}")
                time.sleep(0.2)
            yield url, token
        finally:
            started = _descendants(server.pid)  # the kernels (and anything they started)
            with contextlib.suppress(OSError, urllib.error.URLError):
                jupyter_api(url + "api/shutdown", token, method="POST", timeout=10)
            try:
                server.wait(timeout=15)
            except subprocess.TimeoutExpired:
                _stop([server.pid])
                server.wait(timeout=5)
            _stop(started)


def _jupyter_home(home: Path) -> dict:
    """The environment of a Jupyter process whose user config, settings and runtime files live in ``home``."""
    return {**os.environ, "JUPYTER_CONFIG_DIR": str(home / "config"), "JUPYTER_RUNTIME_DIR": str(home / "runtime"),
            "JUPYTERLAB_SETTINGS_DIR": str(home / "settings"), "JUPYTERLAB_WORKSPACES_DIR": str(home / "workspaces"),
            "IPYTHONDIR": str(home / "ipython"), "JUPYTER_PLATFORM_DIRS": "1"}


def cpu_seconds(pids) -> float:
    """User + system CPU seconds of ``pids`` (Linux ``/proc``; processes gone count 0)."""
    total = 0.0
    tick = os.sysconf("SC_CLK_TCK")
    for pid in pids:
        with contextlib.suppress(OSError, IndexError, ValueError):
            fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
            total += (int(fields[11]) + int(fields[12])) / tick
    return total


def wait_quiet(pid: int, quiet: float = 1.5, timeout: float = 180.0) -> float:
    """Wait until ``pid`` and its descendants used no CPU for ``quiet`` seconds; returns the seconds waited.

    A Voilà server with a pre-heated kernel runs the notebook before any page is requested: this waits for
    that to end (and for the kernel's own background work), as a reader arriving at a running server finds it.
    """
    t0 = time.monotonic()
    last, since = cpu_seconds([pid, *_descendants(pid)]), time.monotonic()
    while time.monotonic() - t0 < timeout:
        time.sleep(0.25)
        now = cpu_seconds([pid, *_descendants(pid)])
        if now - last > 0.02:
            last, since = now, time.monotonic()
        elif time.monotonic() - since >= quiet:
            break
    return time.monotonic() - t0


@contextlib.contextmanager
def voila_server(notebook, timeout: float = 60.0):
    """Serve ``notebook`` with Voilà (``sys.executable -m voila``) on 127.0.0.1 and a free port.

    Voilà runs in the notebook's folder, so that it reads the ``voila.json`` there (``make app`` does the
    same).  Yields ``(url, seconds until the server answered, the server's process id)``; stops the server
    and the kernels it started by process id at the end.
    """
    port = free_port()
    url = f"http://127.0.0.1:{port}/"
    with tempfile.TemporaryDirectory(prefix="petlab-voila-") as tmp:
        home = Path(tmp)
        cmd = [sys.executable, "-m", "voila", str(notebook), "--no-browser", f"--port={port}", "--Voila.ip=127.0.0.1"]
        log_path = home / "server.log"
        t0 = time.perf_counter()
        with open(log_path, "w") as log:
            server = subprocess.Popen(cmd, env=_jupyter_home(home), cwd=Path(notebook).parent, stdout=log,
                                      stderr=subprocess.STDOUT)
        try:
            deadline = time.monotonic() + timeout
            while True:
                if server.poll() is not None:
                    raise RuntimeError(f"Voila exited with {server.returncode}:\n{log_path.read_text()[-3000:]}")
                try:
                    with urllib.request.urlopen(url + "voila/static/", timeout=2):
                        pass
                    break
                except urllib.error.HTTPError:  # it answers (a 404 for the folder is an answer)
                    break
                except OSError:
                    pass
                if time.monotonic() > deadline:
                    raise RuntimeError(f"Voila did not answer in {timeout:g} s:\n{log_path.read_text()[-3000:]}")
                time.sleep(0.1)
            yield url, time.perf_counter() - t0, server.pid
        finally:
            started = _descendants(server.pid)
            _stop([server.pid], grace=5)
            _stop(started, grace=5)


#: JS: when the explorer's picture changes, the time it is decoded and on screen (next animation frame)
_WATCH_PICTURE = """() => {
  const img = document.querySelector('img.petlab-explore-image');
  if (!img || window.__petlabShown) return !!img;
  window.__petlabShown = [];
  new MutationObserver(() => {
    const src = img.src, set = performance.now();
    img.decode().then(() => requestAnimationFrame(() => window.__petlabShown.push({t: performance.now(), src, set})))
       .catch(() => {});
  }).observe(img, {attributes: true, attributeFilter: ['src']});
  return true;
}"""
_READ_EXPLORER = """() => {
  const img = document.querySelector('img.petlab-explore-image');
  const status = document.querySelector('.petlab-explore-status');
  const cert = document.querySelector('.petlab-cert');
  return {status: status ? status.innerText : null, src: img ? img.src : null,
          cert: cert ? {status: cert.dataset.status, bound: cert.dataset.bound, source: cert.dataset.source,
                        solves: Number(cert.dataset.solves), running: cert.dataset.running, text: cert.innerText} : null,
          width: img ? img.naturalWidth : 0, height: img ? img.naturalHeight : 0,
          shown: (window.__petlabShown || []).length, images: document.querySelectorAll('img.petlab-explore-image').length};
}"""


class ExplorerPage:
    """The explorer widget (petlab.explore) on a page: read it, change its controls, time its redraws."""

    STATUS = re.compile(r"(?P<strategy>[\w-]+): broadcasts \[(?P<counts>[\d, ]+)\].*final disagreement "
                         r"(?P<dis>[\d.]+)\s*\[η = (?P<eta>[\d.]+), σ = (?P<sigma>[\d.]+), .*; redraw (?P<n>\d+) in "
                         r"(?P<ms>\d+) ms, simulation (?P<sim>\d+) ms\]", re.S)

    #: dropdown entries whose run carries another name (the relative rule with the paper's models)
    DROPDOWN_NAMES = {"relative:models=1": "relative-model",  # and the rules with the dead time of the delays
                      "theorem3-state:dead_time=7": "theorem3-state", "theorem2:dead_time=7": "theorem2"}

    def __init__(self, page, timeout: float = 30.0):
        self.page, self.timeout = page, timeout

    def read(self) -> dict | None:
        state = self.page.evaluate(_READ_EXPLORER)
        m = self.STATUS.search(state["status"] or "")
        if m is None:
            return None
        return {**state, **m.groupdict(), "counts": [int(c) for c in m["counts"].split(",")], "eta": float(m["eta"]),
                "sigma": float(m["sigma"]), "n": int(m["n"]), "ms": int(m["ms"]), "sim": int(m["sim"])}

    def wait(self, done, what: str, timeout: float | None = None) -> dict:
        timeout = self.timeout if timeout is None else timeout
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            state = self.read()
            if state is not None and done(state):
                return state
            self.page.wait_for_timeout(20)
        raise AssertionError(f"no redraw with {what} within {timeout:g} s: {self.page.evaluate(_READ_EXPLORER)}")

    def first(self, timeout: float = 180.0) -> dict:
        """The first picture (a kernel's start, imports and first run: minutes on a loaded machine)."""
        state = self.wait(lambda s: s["width"] > 0, "the first picture", timeout)
        assert self.page.evaluate(_WATCH_PICTURE)
        return state

    def slider(self, label):
        name = self.page.locator(".widget-label", has_text=re.compile(f"^{re.escape(label)}$"))
        return self.page.locator(".widget-slider", has=name)

    def readout(self, label) -> float:
        return float(self.slider(label).locator(".widget-readout").inner_text())

    def type(self, label, value):
        def act():
            self.slider(label).locator(".widget-readout").click()
            self.page.keyboard.press("Control+A")
            self.page.keyboard.type(str(value))
            self.page.keyboard.press("Enter")
        return act

    def keys(self, label, key, times=1):
        def act():
            self.slider(label).locator(".noUi-handle").focus()
            for _ in range(times):
                self.page.keyboard.press(key)
        return act

    def drag(self, label, dx):
        def act():
            box = self.slider(label).locator(".noUi-handle").bounding_box()
            x, y = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
            self.page.mouse.move(x, y)
            self.page.mouse.down()
            self.page.mouse.move(x + dx, y, steps=10)
            self.page.mouse.up()
        return act

    def select(self, value):
        return lambda: self.page.locator(".widget-dropdown select").select_option(value)

    def change(self, prev, actions, expect) -> dict:
        """Do ``actions`` back to back; wait for the redraw showing ``expect``; assert a new picture in place."""
        for act in actions:
            act()
        # a new src is decoded a moment later (naturalWidth 0 until then): wait for the decoded picture, then
        # assert that it replaced the old one in place
        state = self.wait(lambda s: s["n"] > prev["n"] and all(s[k] == v for k, v in expect.items())
                          and s["src"] != prev["src"] and s["width"] > 0, expect)
        assert state["images"] == 1
        assert self.readout("η") == state["eta"] and self.readout("σ") == state["sigma"]  # the run drawn is shown
        chosen = self.page.locator(".widget-dropdown select").input_value()
        assert chosen == state["strategy"] or self.DROPDOWN_NAMES.get(chosen) == state["strategy"]
        return state

    def latencies(self, label: str, values, rounds: int) -> list[float]:
        """Milliseconds from Enter in slider ``label``'s box to its new picture on screen, one change at a time.

        The values typed alternate between ``values`` (two values whose runs differ, so that each change
        draws a new picture); the time runs from the key press to the animation frame after the new
        picture is decoded.  ``self.marks`` keeps, per change, the key press in epoch seconds
        (``pressed``) and the milliseconds after it when the picture's ``src`` was set and when it was shown.
        """
        out, self.marks = [], []
        origin = self.page.evaluate("() => performance.timeOrigin")
        state = self.read()
        for k in range(rounds):
            box = self.slider(label).locator(".widget-readout")
            box.click()
            self.page.keyboard.press("Control+A")
            self.page.keyboard.type(str(values[k % 2]))
            shown = self.page.evaluate("() => window.__petlabShown.length")
            t0 = self.page.evaluate("() => performance.now()")
            self.page.keyboard.press("Enter")
            self.page.wait_for_function(f"() => window.__petlabShown.length > {shown}", timeout=self.timeout * 1000)
            mark = self.page.evaluate(f"() => window.__petlabShown[{shown}]")
            out.append(mark["t"] - t0)
            self.marks.append({"pressed": (origin + t0) / 1000, "src_set_ms": mark["set"] - t0, "shown_ms": mark["t"] - t0})
            state = self.wait(lambda s, n=state["n"]: s["n"] == n + 1, "the measured change")  # drawn, none pending
        return out
