import hashlib
import os
import subprocess
import sys
from pathlib import Path

os.environ.setdefault("MPLBACKEND", "agg")
os.environ["PETLAB_SAVE"] = "0"  # the notebooks nbval runs in this session (and their kernels) write no file
# before numpy is imported: the suite's matrices are small, and OpenBLAS's spinning threads on a shared
# 2-core machine made one 2x2 expm take 2 ms instead of 16 µs (the fuzz test runs thousands)
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

sys.path.insert(0, str(Path(__file__).parent))  # for `import reference`

from hypothesis import settings  # noqa: E402

settings.register_profile("petlab", max_examples=25, deadline=None, derandomize=True)
settings.load_profile("petlab")

import petlab  # noqa: E402

PAPER_A = np.array([[0.2, -0.8], [0.26, 0.05]])
PAPER_B = np.array([[0.7], [-1.1]])
PAPER_P = np.array([[0.5859, -0.1575], [-0.1575, 0.4274]])
PAPER_X0 = np.array([[-5.5, -6.1], [-1.6, -1.5], [5.9, 2.5], [12.35, 15.1]])


@pytest.fixture(scope="session")
def paper_config():
    return petlab.load_paper_example()


@pytest.fixture(scope="session")
def paper_system(paper_config):
    return paper_config.system()


@pytest.fixture(scope="session")
def two_agents(paper_system):
    """Two agents of the paper's example: its A, B, P and α on a path of 2 (where every certificate is cheap)."""
    import petlab

    return petlab.MultiAgentSystem((paper_system.A, paper_system.B), petlab.path_graph(2), P=paper_system.P,
                                   alpha=paper_system.alpha)


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    if "matplotlib.pyplot" in sys.modules:
        import matplotlib.pyplot as plt

        plt.close("all")


# -- the suite leaves the checkout as it found it ----------------------------------------------------------------
_GIT_AT_START = pytest.StashKey()


def git_state():
    """``{git status --porcelain line: sha256 of the file}`` of the checkout, or None outside a git checkout.

    Untracked files count (a test that writes into the checkout is caught); ignored ones do not.
    """
    from petlab.paths import ROOT

    def git(*args):
        return subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True, timeout=60)

    try:
        top = git("rev-parse", "--show-toplevel")
    except (OSError, subprocess.SubprocessError):
        return None
    if top.returncode or Path(top.stdout.strip()).resolve() != ROOT.resolve():
        return None
    state = {}
    for line in git("status", "--porcelain", "--untracked-files=all").stdout.splitlines():
        f = ROOT / line[3:].strip('"')
        state[line] = hashlib.sha256(f.read_bytes()).hexdigest() if f.is_file() else None
    return state


def pytest_configure(config):
    config.stash[_GIT_AT_START] = git_state()  # before any test runs (and before nbval starts a kernel)


@pytest.fixture(scope="session")
def git_state_at_start(pytestconfig):
    return pytestconfig.stash[_GIT_AT_START]


def pytest_collection_modifyitems(config, items):
    """nbval's cells get the ``notebooks`` marker; tests/test_tree_clean.py runs after everything else."""
    for item in items:
        if item.path.suffix == ".ipynb":
            item.add_marker(pytest.mark.notebooks)
    last = [item for item in items if item.path.name == "test_tree_clean.py"]
    items[:] = [item for item in items if item.path.name != "test_tree_clean.py"] + last
