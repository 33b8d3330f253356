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
           "jupyterlab_server", "jupyter_api"]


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
        env = {**os.environ, "JUPYTER_CONFIG_DIR": str(home / "config"), "JUPYTER_RUNTIME_DIR": str(home / "runtime"),
               "JUPYTERLAB_SETTINGS_DIR": str(home / "settings"), "JUPYTERLAB_WORKSPACES_DIR": str(home / "workspaces"),
               "IPYTHONDIR": str(home / "ipython"), "JUPYTER_PLATFORM_DIRS": "1"}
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
