"""Map a function over independent cases, in this process, in local worker processes, or on dask.

The one way petlab starts worker processes (the sweeps, the comparison, the atlas and the certificates
all use it): a ``concurrent.futures.ProcessPoolExecutor`` whose workers are **spawned**
(:data:`START_METHOD`), never forked.  A fork copies the parent's memory but not its threads: once
OpenBLAS has started its thread pool, numba its threading layer, or a Jupyter kernel or dask client its
own threads, a lock one of them held at the fork stays locked in the child for ever (a child hung on a
futex so), and ``threading.active_count()`` cannot see BLAS or numba threads to decide when forking would
be safe.  A spawned worker starts a fresh interpreter and imports what it needs; the cost is that import
(about a second per worker, once per pool).

A generic helper (no petlab state): :func:`map_cases` returns the results in the order of the
cases whichever executor ran them, so a table built from them does not depend on scheduling;
:func:`as_completed` yields them as they finish, for progress bars and resumable runs.
"""

from __future__ import annotations

import os

from ._validate import PetlabValueError, as_int

__all__ = ["map_cases", "as_completed", "process_pool", "default_workers", "START_METHOD"]

#: How worker processes start: a fresh interpreter each (safe whatever threads this process runs).
START_METHOD = "spawn"


def default_workers() -> int:
    """Worker processes to use by default: the CPUs this process may run on (at least 1)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


def process_pool(workers: int, initializer=None):
    """A process pool of ``workers`` spawned workers (:data:`START_METHOD`); close it with ``shutdown``
    (or use it as a context manager).

    Parameters
    ----------
    workers : int
        Worker processes, at least 1.
    initializer : callable, optional
        A module-level function each worker runs first (e.g. to ignore SIGINT).

    Returns
    -------
    concurrent.futures.ProcessPoolExecutor
    """
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    return ProcessPoolExecutor(max_workers=as_int("workers", workers, low=1), mp_context=mp.get_context(START_METHOD),
                               initializer=initializer)


def as_completed(func, cases, *, workers: int, died: str = "a worker process died (killed, or out of memory)"):
    """Yield ``(index, func(cases[index]))`` as each finishes, in ``workers`` spawned processes (1: in this one).

    The pool is shut down when the generator is closed (also early, by ``close()`` or an exception in
    the caller's loop), cancelling what has not started.

    Parameters
    ----------
    func : callable
        A module-level function (it is pickled to the workers).
    cases : sequence
        Picklable arguments, one per call.
    workers : int
    died : str
        The message of the :class:`petlab.PetlabValueError` raised when a worker dies.
    """
    from concurrent import futures
    from concurrent.futures.process import BrokenProcessPool

    cases = list(cases)
    workers = as_int("workers", workers, low=1)
    if workers == 1 or len(cases) <= 1:
        for k, c in enumerate(cases):
            yield k, func(c)
        return
    ex = process_pool(min(workers, len(cases)))
    try:
        index = {ex.submit(func, c): k for k, c in enumerate(cases)}
        for fut in futures.as_completed(index):
            try:
                result = fut.result()
            except BrokenProcessPool:
                raise PetlabValueError(died) from None
            yield index[fut], result
    finally:
        ex.shutdown(wait=True, cancel_futures=True)


def map_cases(func, cases, *, workers: int | None = None, scheduler=None) -> list:
    """``[func(case) for case in cases]``, possibly in parallel; results in the order of ``cases``.

    Parameters
    ----------
    func : callable
        A module-level function (it is pickled to the workers).
    cases : iterable
        Picklable arguments, one per call.
    workers : int, optional
        Local worker processes, spawned (default :func:`default_workers`); 1 runs in this process.
    scheduler : str or distributed.Client, optional
        A dask scheduler address (``"tcp://host:port"``) or a connected client; overrides ``workers``.
    """
    cases = list(cases)
    if scheduler is not None:
        try:
            from distributed import Client
        except ImportError:  # pragma: no cover - dask is in the lock
            raise PetlabValueError("scheduler needs the 'distributed' package (dask)") from None
        if isinstance(scheduler, str):
            client, own = Client(scheduler), True
        elif isinstance(scheduler, Client):
            client, own = scheduler, False
        else:
            raise PetlabValueError(f"scheduler must be a dask scheduler address 'tcp://host:port' or a "
                                   f"distributed.Client; got {type(scheduler).__name__}")
        try:
            return client.gather(client.map(func, cases, pure=False))
        finally:
            if own:
                client.close()
    workers = default_workers() if workers is None else as_int("workers", workers, low=1)
    out = [None] * len(cases)
    for k, result in as_completed(func, cases, workers=workers):
        out[k] = result
    return out
