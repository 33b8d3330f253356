import os
import sys
from pathlib import Path

import numpy as np
import pytest

os.environ.setdefault("MPLBACKEND", "agg")
# before numpy is imported: the suite's matrices are small, and OpenBLAS's spinning threads on a shared
# 2-core machine made one 2x2 expm take 2 ms instead of 16 µs (the fuzz test runs thousands)
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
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


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    if "matplotlib.pyplot" in sys.modules:
        import matplotlib.pyplot as plt

        plt.close("all")
