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

How the neighbours' models are stored: agent i only ever uses the sum ``Σ_j a_ij y_ji``, and
``y_ji ← M y_ji`` is linear, so the kernel carries that sum per agent (one n×n product per agent
and step, not one per link) and keeps each link's model as it was sent, ``x_j(t_s)`` with its send
step s; a model's current value ``M^{μ−s} x_j(t_s)`` (from the table ``T[k] = M^k`` of
:func:`powers`) is formed only when a message replaces it, when the models are recorded, and every
``REFRESH_EVERY``-th instant, when the sums are formed afresh from the models (so that
rounding does not accumulate in them).  With M = I (zero-order hold) the sums are formed afresh
at every instant, as cheap as carrying them.  In exact arithmetic this is the same recursion; in
floating point the sums differ from sums of step-by-step propagated models in the last bits.

For n = 2 (the paper's agents) the per-agent arithmetic is unrolled with the matrices held in
registers, in the same order of operations as the general loops, so both paths give the same
bits.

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

# the status codes, constants and argument groups live in a module of their own, shared with the compiled
# functions (_jit); re-exported here for the driver
from ._kernel_codes import (
    DONE,
    EXACT_DISAGREEMENT_N,
    NEED_DRAWS,
    NEED_SPACE,
    NONFINITE_STATE,
    NONFINITE_TRIGGER,
    PAUSED,
    REFRESH_EVERY,
    STATE_ORDER,
    Channels,
    Draws,
    Model,
    Record,
    Rule,
    RunLimits,
    State,
    Terms,
    Topology,
)

__all__ = ["run", "powers", "allocate_state", "rebucket", "DONE", "NEED_DRAWS", "NEED_SPACE", "NONFINITE_STATE",
           "NONFINITE_TRIGGER", "PAUSED", "EXACT_DISAGREEMENT_N", "REFRESH_EVERY", "STATE_ORDER", "RunLimits", "Model",
           "Topology", "Terms", "Rule", "Channels", "Draws", "State", "Record"]


_compiled: dict = {}
_lock = threading.Lock()


def compiled() -> dict:
    """The compiled kernel functions (built on first use; numba caches them on disk)."""
    with _lock:
        if not _compiled:
            from . import _jit

            _compiled.update(one=_jit.run_one, diameter=_jit.diameter, powers=_jit.powers)
    return _compiled


def run(runs: np.ndarray, args: tuple, parallel: bool) -> None:
    """Advance the runs ``runs`` (indices into the leading axis of the state arrays in ``args``).

    ``args`` are the arguments of the compiled ``petlab._jit.run_one`` after the run index: ``mu_stop`` and the groups
    :class:`RunLimits`, :class:`Model`, :class:`Topology`, :class:`Rule`, :class:`Channels`, :class:`Draws`,
    :class:`State`, :class:`Record`.

    With ``parallel`` the runs are split over one thread per CPU; the compiled step loop releases
    the GIL (``nogil``) and the threads write disjoint runs of the same arrays.  Runs are called
    one by one from Python (a compiled loop over runs would cost two more seconds of compilation
    and saves nothing measurable: a call is microseconds, a run milliseconds).
    """
    one = compiled()["one"]
    runs = np.ascontiguousarray(runs, dtype=np.int64)

    def serial(part):
        for r in part:
            one(r, *args)

    workers = min(len(runs), os.cpu_count() or 1) if parallel else 1
    if workers <= 1:
        serial(runs)
        return
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(max_workers=workers) as pool:
        # contiguous blocks of runs: the per-run rows of the state arrays of two threads stay apart in
        # memory (interleaved runs share cache lines, and the threads then slow each other down)
        list(pool.map(serial, np.array_split(runs, workers)))


def diameter(x: np.ndarray) -> float:
    """``max_{i,j} ‖x_i − x_j‖`` of a point set (N, n), exact (the kernel's own routine)."""
    return float(compiled()["diameter"](np.ascontiguousarray(x, dtype=float)))


#: Floats in the table of model propagators ``M^k`` (n² per entry): 2¹⁵ floats, 256 KiB.
POWER_TABLE_FLOATS = 2**15


def powers(Mm: np.ndarray, at_least: int, steps: int) -> np.ndarray:
    """The table ``T[k] = M^k`` of model propagators (eq:yij_prop), at least ``at_least`` entries.

    It covers the longest delay (the arrival buckets) and, up to ``POWER_TABLE_FLOATS``
    floats, the run's steps; a longer gap between two messages on a link is bridged in
    table-sized strides.
    """
    n = len(Mm)
    count = max(int(at_least), min(int(steps) + 1, max(64, POWER_TABLE_FLOATS // (n * n))), 2)
    return compiled()["powers"](np.ascontiguousarray(Mm, dtype=float), count)


def allocate_state(x0s: np.ndarray, links, QB: int, xi0: np.ndarray) -> dict:
    """The kernel's state arrays of M runs (leading axis), at μ = 0 before anything happened.

    ``yn`` is each link's model as sent (the initial exchange: ``x_j(0)``) and ``last_send`` its
    send step; the arrival buckets ``bk_*`` are QB rings of dense message lists (``bk_slot`` maps
    a link to its place in a bucket, −1 when it has none).
    """
    M, N, n = x0s.shape
    E2 = links.E2
    z = np.zeros
    x = np.array(x0s, dtype=float)
    return dict(
        x=x, xprev=z((M, N, n)), ys=x.copy(), ysprev=z((M, N, n)),
        yn=np.ascontiguousarray(x[:, links.snd]), aggprev=z((M, N, n)), aggbuf=z((M, N, n)), zbuf=z((M, N, n)),
        last_send=z((M, E2), dtype=np.int64), bk_len=z((M, QB), dtype=np.int64),
        bk_link=z((M, QB, E2), dtype=np.int64), bk_slot=np.full((M, QB, E2), -1, dtype=np.int64),
        bk_sent=z((M, QB, E2), dtype=np.int64), bk_val=z((M, QB, E2, n)), inflight=z(M, dtype=np.int64),
        xi=np.ascontiguousarray(xi0, dtype=float), fire=z((M, N), dtype=np.uint8), mus=z(M, dtype=np.int64),
        phases=z(M, dtype=np.int64), status=z(M, dtype=np.int64), info=z((M, 4), dtype=np.int64),
        count=z((M, N), dtype=np.int64), last_ev=z((M, N), dtype=np.int64),
        min_gap=np.full((M, N), np.iinfo(np.int64).max, dtype=np.int64), n_lost=z(M, dtype=np.int64),
        n_above=z(M, dtype=np.int64), n_supp=z(M, dtype=np.int64), dfinal=z(M), dmax=z(M), dtail=z(M),
    )


def rebucket(st: dict, QB: int) -> None:
    """Grow the ring of arrival buckets to ``QB`` (a delay model gave a delay longer than any seen).

    Called between kernel calls: a run stopped at instant μ (before its arrivals, or at the start
    of its broadcasts) has its queued arrivals in ``[μ, μ + old QB)``, so each old bucket moves to
    one new bucket.
    """
    M, oldQB = st["bk_len"].shape
    E2, n = st["bk_val"].shape[2:]
    old = {k: st[k] for k in ("bk_len", "bk_link", "bk_sent", "bk_val")}
    new = dict(bk_len=np.zeros((M, QB), dtype=np.int64), bk_link=np.zeros((M, QB, E2), dtype=np.int64),
               bk_slot=np.full((M, QB, E2), -1, dtype=np.int64), bk_sent=np.zeros((M, QB, E2), dtype=np.int64),
               bk_val=np.zeros((M, QB, E2, n)))
    for r in range(M):
        mu = int(st["mus"][r])
        for b in range(oldQB):
            nb = (mu + ((b - mu) % oldQB)) % QB
            k = int(old["bk_len"][r, b])
            links = old["bk_link"][r, b, :k]
            new["bk_link"][r, nb, :k] = links
            new["bk_slot"][r, nb, links] = np.arange(k)
            new["bk_sent"][r, nb, :k] = old["bk_sent"][r, b, :k]
            new["bk_val"][r, nb, :k] = old["bk_val"][r, b, :k]
            new["bk_len"][r, nb] = k
    st.update(new)
