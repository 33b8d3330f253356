"""The stepping kernel: the per-agent loop of one sampling instant after another, compiled by numba.

This is the only implementation of the scheme's dynamics in the library; everything that
simulates (:func:`petlab.simulate`, :func:`petlab.simulate_batch`, sweeps, the CLI, notebooks,
the report, the bench) runs it.  The order of operations within an instant is fixed in the
docstring of :mod:`petlab.simulate`; the kernel follows it step by step:

1. (μ ≥ 1) apply the messages whose arrival step is μ, ``y_ji ← M^{μ−s} x_j(t_s)`` (eq:yij_prop;
   a message older than the one last applied on its link is dropped);
2. form, per agent, the vectors of :data:`petlab.strategies.VECTORS` (``e``, ``z``, ``z̆``, ``ĕ``:
   eq:eii, eq:zidelay, eq:curzidelay, eq:DExiyj) and evaluate the declared terms of δ_i and of
   the threshold; fire where ``δ_i > threshold_i`` (eq:CondDelay), unless blacked out;
3. broadcast: ``y_ii ← x_i``; one delay (or one per neighbour) and one loss draw per message,
   consumed from per-run buffers the Python driver fills from the run's seeded streams; a zero
   delay is applied at once, others are queued in a ring of buckets indexed by arrival step
   (one slot per link and bucket: of two messages arriving at the same step the newer is kept);
4. inputs ``u_i = c₁F Σ_j a_ij (x_i − y_ji)`` (eq:newinputs) with the models after step 3, and
   the rule's internal variable (if any) is advanced;
5. exact step ``x ← G x + Γ u`` (G = e^{Ah}), models ``y ← M y`` (eq:models, M = G, or I for ZOH).

The kernel never allocates per step and never calls Python.  When a run needs draws that its
buffers do not hold, or its event/message buffers are full, it stops at the start of step 3
with a status code, and the driver refills (or grows) the buffers and calls it again: a run is
resumable at the instant and phase it stopped.

Rule terms are data (codes, vectors, matrices, coefficients per run and agent), so the kernel
serves every rule without knowing any by name.
"""

from __future__ import annotations

import os
import threading

import numpy as np

__all__ = ["run", "DONE", "NEED_DRAWS", "NEED_SPACE", "NONFINITE_STATE", "NONFINITE_TRIGGER", "PAUSED"]

DONE, NEED_DRAWS, NEED_SPACE, NONFINITE_STATE, NONFINITE_TRIGGER, PAUSED = 0, 1, 2, 3, 4, 5
#: Above this many agents the disagreement is evaluated every ``dis_every``-th instant only.
EXACT_DISAGREEMENT_N = 64

_compiled: dict = {}
_lock = threading.Lock()


def compiled() -> dict:
    """The compiled kernel functions (built on first use; numba caches them on disk)."""
    with _lock:
        if not _compiled:
            from . import _jit

            _compiled.update(serial=_jit.run_serial, diameter=_jit.diameter)
    return _compiled


def run(runs: np.ndarray, args: tuple, parallel: bool) -> None:
    """Advance the runs ``runs`` (indices into the leading axis of the state arrays in ``args``).

    With ``parallel`` the runs are split over one thread per CPU; the compiled loop releases the
    GIL (``nogil``) and the threads write disjoint runs of the same arrays.
    """
    fn = compiled()["serial"]
    runs = np.ascontiguousarray(runs, dtype=np.int64)
    workers = min(len(runs), os.cpu_count() or 1) if parallel else 1
    if workers <= 1:
        fn(runs, *args)
        return
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(max_workers=workers) as pool:
        # contiguous blocks of runs: the per-run rows of the state arrays of two threads stay apart in
        # memory (interleaved runs share cache lines, and the threads then slow each other down)
        list(pool.map(lambda part: fn(part, *args), np.array_split(runs, workers)))


def diameter(x: np.ndarray) -> float:
    """``max_{i,j} ‖x_i − x_j‖`` of a point set (N, n), exact (the kernel's own routine)."""
    return float(compiled()["diameter"](np.ascontiguousarray(x, dtype=float)))
