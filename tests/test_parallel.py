"""Issue 27: one way to start worker processes (petlab.parallel), safe once BLAS and numba threads exist."""

import subprocess
import sys
import textwrap

import pytest

from petlab import parallel
from petlab.paths import ROOT

# The parent starts OpenBLAS's thread pool (a large product) and runs the compiled kernel, then maps a
# function doing both through the helper: a forked child could wait for ever on a lock one of those
# threads held; spawned workers cannot.  Run in a fresh process, so that the parent's threads are the
# ones started here, under a timeout.
SCRIPT = textwrap.dedent("""
    import numpy as np
    import petlab
    from petlab.parallel import START_METHOD, map_cases
    from tests.test_parallel import work

    a = np.random.default_rng(0).normal(size=(400, 400))
    assert np.isfinite(np.linalg.eigvalsh(a @ a.T)).all()  # OpenBLAS's threads run
    here = [work(k) for k in range(4)]                        # and the compiled kernel
    there = map_cases(work, range(4), workers=2)
    assert there == here, (there, here)
    print(START_METHOD, there)
""")


def work(k: int) -> tuple:
    """A BLAS product and a simulation of the paper's example (a worker's job)."""
    import numpy as np

    import petlab

    m = np.random.default_rng(k).normal(size=(300, 300))
    cfg = petlab.load_paper_example()
    r = petlab.run_config(cfg, horizon=1.0, seed=k)
    return round(float(np.linalg.norm(m @ m.T)), 6), r.broadcast_counts.tolist()


def test_workers_are_spawned_never_forked():
    assert parallel.START_METHOD == "spawn"
    with parallel.process_pool(1) as ex:
        assert ex._mp_context.get_start_method() == "spawn"


@pytest.mark.slow
def test_mapping_after_blas_and_numba_threads_finishes():
    r = subprocess.run([sys.executable, "-c", SCRIPT], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.startswith("spawn [")


def _boom(k):
    if k == 2:
        import os

        os._exit(3)  # the worker dies
    return k


def test_a_dead_worker_is_one_clear_error():
    with pytest.raises(parallel.PetlabValueError, match="the jobs died"):
        list(parallel.as_completed(_boom, range(4), workers=2, died="the jobs died"))


def test_as_completed_in_this_process_and_in_workers_give_the_same_pairs():
    one = sorted(parallel.as_completed(abs, [-1, -2, -3], workers=1))
    two = sorted(parallel.as_completed(abs, [-1, -2, -3], workers=2))
    assert one == two == [(0, 1), (1, 2), (2, 3)]
