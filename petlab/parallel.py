"""Map a function over independent cases, in this process, in local worker processes, or on dask.

A generic helper (no petlab state): :func:`map_cases` returns the results in the order of the
cases whichever executor ran them, so a table built from them does not depend on scheduling.
"""

from __future__ import annotations

import os

from ._validate import PetlabValueError, as_int

__all__ = ["map_cases", "default_workers"]


def default_workers() -> int:
    """Worker processes to use by default: the CPUs this process may run on (at least 1)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


def _local_executor(workers: int):
    import multiprocessing as mp
    import threading
    from concurrent.futures import ProcessPoolExecutor

    # fork is cheap but unsafe once other threads exist (a dask client, a Jupyter kernel): spawn then
    method = "fork" if threading.active_count() == 1 and "fork" in mp.get_all_start_methods() else "spawn"
    return ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context(method))


def map_cases(func, cases, *, workers: int | None = None, scheduler=None) -> list:
    """``[func(case) for case in cases]``, possibly in parallel; results in the order of ``cases``.

    Parameters
    ----------
    func : callable
        A module-level function (it is pickled to the workers).
    cases : iterable
        Picklable arguments, one per call.
    workers : int, optional
        Local worker processes (default :func:`default_workers`); 1 runs in this process.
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
    if workers == 1 or len(cases) <= 1:
        return [func(c) for c in cases]
    ex = _local_executor(min(workers, len(cases)))
    try:
        return list(ex.map(func, cases))
    finally:
        ex.shutdown(wait=True, cancel_futures=True)
