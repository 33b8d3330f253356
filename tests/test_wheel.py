"""petlab outside its repository: the wheel, installed into a new environment, works from any folder.

Steps (one module-scoped fixture, then one test each):

1. the package's sources (``petlab/``, ``pyproject.toml``, ``README.md``) are copied to a temporary
   folder and ``pip wheel --no-deps --no-build-isolation`` builds the wheel there (the work tree gets
   no ``build/`` or ``*.egg-info``);
2. a new virtual environment outside the repository gets the wheel with ``pip install --no-deps``; it
   sees the lock's packages through one ``.pth`` line naming this environment's site-packages (a plain
   path: the editable install's finder there is not run, so the source tree stays invisible);
3. from an empty temporary folder, with HOME and the caches pointed into it, that environment runs the
   README's Python blocks and the ``petlab`` command (``--version``; ``simulate --config paper``);
4. nothing was written outside that folder: the repository's ``git status --ignored``, this
   environment's site-packages and the new environment are as before, apart from ``__pycache__``
   folders of the installed package (Python's bytecode and numba's on-disk cache of the kernel).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest
from test_readme import python_blocks, run_blocks

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.slow


def _files(folder: Path) -> dict[str, tuple[int, int]]:
    """``{relative path: (size, mtime_ns)}`` of the files under ``folder``, ``__pycache__`` folders left out."""
    out = {}
    for dirpath, dirnames, filenames in os.walk(folder):
        dirnames[:] = [d for d in dirnames if d != "__pycache__"]
        for f in filenames:
            p = Path(dirpath, f)
            st = p.lstat()
            out[str(p.relative_to(folder))] = (st.st_size, st.st_mtime_ns)
    return out


def _git_status() -> str:
    return subprocess.run(["git", "status", "--porcelain", "--ignored", "--untracked-files=all"], cwd=ROOT,
                          capture_output=True, text=True, check=True).stdout


def _run(cmd, **kw) -> subprocess.CompletedProcess:
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=kw.pop("timeout", 600), **kw)
    assert r.returncode == 0, f"{' '.join(map(str, cmd))} failed:\n{r.stdout[-2000:]}\n{r.stderr[-3000:]}"
    return r


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """(python of the new environment, its bin folder, the empty work folder, the environment for its runs)."""
    if shutil.which("git") is None or not (ROOT / ".git").exists():
        pytest.skip("the wheel test compares git status before and after: needs a git checkout")
    top = tmp_path_factory.mktemp("wheel")
    assert ROOT not in top.parents
    src = top / "src"
    src.mkdir()
    shutil.copytree(ROOT / "petlab", src / "petlab", ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    for name in ("pyproject.toml", "README.md"):
        shutil.copy2(ROOT / name, src / name)
    dist = top / "dist"
    _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "--quiet", "-w", str(dist),
          str(src)], cwd=top)
    wheels = list(dist.glob("petlab-*.whl"))
    assert len(wheels) == 1, wheels

    venv = top / "venv"
    _run([sys.executable, "-m", "venv", str(venv)])
    py = venv / "bin" / "python"
    purelib = Path(_run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"]).stdout.strip())
    (purelib / "_petlab_lock_packages.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    _run([str(py), "-m", "pip", "install", "--no-deps", "--no-index", "--quiet", str(wheels[0])])

    work = top / "work"
    work.mkdir()
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PETLAB_", "PYTHON", "VIRTUAL_ENV", "NUMBA_"))}
    env.update(HOME=str(work / "home"), XDG_CACHE_HOME=str(work / "home" / ".cache"),
               MPLCONFIGDIR=str(work / "home" / "mpl"), TMPDIR=str(work / "home" / "tmp"),
               PATH=f"{venv / 'bin'}{os.pathsep}{os.environ.get('PATH', '')}", MPLBACKEND="agg")
    (work / "home" / "tmp").mkdir(parents=True)
    before = {"git": _git_status(), "lock packages": _files(Path(sysconfig.get_paths()["purelib"])),
              "new venv": _files(venv)}
    yield py, venv / "bin", work, env
    after = {"git": _git_status(), "lock packages": _files(Path(sysconfig.get_paths()["purelib"])),
             "new venv": _files(venv)}
    for where in before:
        assert after[where] == before[where], f"written outside the work folder: {where}"


def test_petlab_is_the_wheel_not_the_source_tree(installed):
    py, _, work, env = installed
    out = _run([str(py), "-c", "import petlab, petlab.paths as p; print(petlab.__file__); print(p.PAPER_EXAMPLE); "
                "print(p.checkout()); print(petlab.build_report.__module__, petlab.products.report.__file__)"],
               cwd=work, env=env).stdout.split("\n")
    venv = py.parent.parent
    assert venv in Path(out[0]).parents, out  # the installed copy, not the repository's
    assert venv in Path(out[1]).parents and Path(out[1]).is_file(), out  # the example ships as package data
    assert out[2] == "None", out  # no repository around the work folder
    module, path = out[3].split(" ", 1)  # the subpackage of the products ships too
    assert module == "petlab.products.report" and venv in Path(path).parents, out


def test_readme_use_it_runs_from_any_folder(installed):
    py, _, work, env = installed
    blocks = python_blocks((ROOT / "README.md").read_text())
    assert blocks
    r = run_blocks(str(py), blocks, work, env=env)
    assert r.returncode == 0, r.stderr[-3000:]


def test_cli_runs_from_any_folder(installed):
    _, bindir, work, env = installed
    version = _run([str(bindir / "petlab"), "--version"], cwd=work, env=env).stdout.strip()
    import petlab

    assert version == f"petlab {petlab.__version__}"
    r = _run([str(bindir / "petlab"), "simulate", "--config", "paper", "--horizon", "1", "--out", "run"],
             cwd=work, env=env)
    assert "theorem3-state: broadcasts" in r.stdout
    assert sorted(p.name for p in (work / "run").iterdir()) == ["events.csv", "meta.json", "states.npz"]
    # a repository folder the library would write into by default is an error, not a guess
    r = subprocess.run([str(bindir / "python"), "-c", "import petlab.paths as p; p.FIGURES"], cwd=work, env=env,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode != 0 and "not inside a petlab checkout" in r.stderr
    assert sorted(p.name for p in work.iterdir()) == ["home", "run"]
