"""Worker processes for work that runs side by side (schemes, materials).

One place creates them, so every pool gets the same start method and the same
per-worker set-up.
"""
from __future__ import annotations

import multiprocessing as mp


def _init_worker() -> None:
    # tqdm guards its bars with a multiprocessing lock by default.  A pool
    # worker is stopped without running finalizers, so that lock's semaphore
    # is reported as "leaked" by the resource tracker at exit.  Each worker's
    # bars only need to be serialized within the worker: a thread lock will do.
    import threading

    from tqdm import tqdm

    tqdm.set_lock(threading.RLock())
    # Pool.terminate() (the parent interrupted) sends SIGTERM: unwind like the parent does, so a
    # worker's atomic writes delete their temporary files instead of leaving them behind.
    import signal

    from btfcore.atomic import terminate_as_interrupt

    signal.signal(signal.SIGTERM, terminate_as_interrupt)


def spawn_pool(processes: int, tasks_per_worker: int | None = None):
    """A ``multiprocessing`` pool of ``processes`` freshly spawned workers.

    ``spawn`` rather than ``fork``: the parent may hold OpenCL contexts and
    Dr.Jit state, which do not survive a fork.

    Parameters
    ----------
    processes : int
        Number of worker processes.
    tasks_per_worker : int, optional
        Replace a worker by a fresh one after this many tasks (memory-heavy
        tasks give their memory back to the system); default: never.

    Returns
    -------
    multiprocessing.pool.Pool
        Use it as a context manager.
    """
    return mp.get_context("spawn").Pool(processes, initializer=_init_worker, maxtasksperchild=tasks_per_worker)
