"""The encoder's threads: large pair-scoring calls split over the cores, and the walk's second thread.

Numpy releases the GIL inside its loops and FAISS inside its searches, so
threads of one process use several cores while one of them runs Python.
Nothing here changes a result: a split call computes every chunk as one
call would, and the side thread (:func:`side_thread`) runs work that shares
no state with its caller (:meth:`compressor.vq.walk.Walk._lum_and_chroma`).
"""
from __future__ import annotations

import os
import threading

import numpy as np

#: Elements per chunk of the pair temporaries (8 MB in float64: under glibc's largest mmap threshold, so the
#: temporaries come from the heap again instead of fresh zeroed pages each time).
CHUNK_ELEMENTS = 1 << 20
#: Pair samples from which a call is split into at least :data:`SPLIT` chunks (numpy releases the GIL in its loops).
PARALLEL_ELEMENTS = 1 << 18
#: Chunks a large call is split into at least, whatever the number of threads: the chunks, and so every
#: floating-point sum, depend only on the call, never on how many threads compute them.
SPLIT = 4


def threads() -> int:
    """Threads the scorers use: ``MLVQ_THREADS``, else the cores this process may run on (at most 8)."""
    env = os.environ.get("MLVQ_THREADS", "").strip()
    if env.isdigit() and int(env) > 0:
        return int(env)
    return max(1, min(8, len(os.sched_getaffinity(0))))


_POOLS: dict = {}
_LOCK = threading.Lock()


def _executor(name: str, workers: int):
    """The thread pool ``name``, created on first use (two walk threads may ask at once)."""
    with _LOCK:
        if name not in _POOLS:
            from concurrent.futures import ThreadPoolExecutor

            _POOLS[name] = ThreadPoolExecutor(workers, thread_name_prefix=name)
        return _POOLS[name]


def _pool():
    """The scoring threads."""
    return _executor("mlvq-score", threads())


def side_thread():
    """One thread beside the caller's for a second, independent part of the walk."""
    return _executor("mlvq-walk", 1)


def run_chunks(fn, bounds) -> list:
    """``[fn(p0, p1) for p0, p1 in bounds]``, the chunks taken in turn by the caller and the scoring threads.

    Whoever is free takes the next chunk (the caller too, so a call never
    waits on a pool that the other walk keeps busy), and every result goes to
    its chunk's place: the list is the same whoever computed what.
    """
    n_thr = threads()
    if n_thr <= 1 or len(bounds) <= 1:
        return [fn(p0, p1) for p0, p1 in bounds]
    out = [None] * len(bounds)
    todo = iter(range(len(bounds)))
    lock = threading.Lock()

    def work():
        while True:
            with lock:
                i = next(todo, None)
            if i is None:
                return
            out[i] = fn(*bounds[i])

    futs = [_pool().submit(work) for _ in range(min(n_thr, len(bounds) - 1))]
    try:
        work()
    finally:
        for f in futs:
            f.result()  # waited for even when a chunk failed: no chunk outlives the call
    return out


def chunk_bounds(P: int, per_item: int) -> list:
    """The chunks ``[(p0, p1)]`` of ``P`` items of ``per_item`` elements each: at most :data:`CHUNK_ELEMENTS` each,
    and at least :data:`SPLIT` of them from :data:`PARALLEL_ELEMENTS` elements in all; they depend only on ``P``
    and ``per_item``, never on the number of threads."""
    step = max(1, CHUNK_ELEMENTS // max(1, per_item))
    if P * per_item >= PARALLEL_ELEMENTS:
        step = min(step, -(-P // SPLIT))
    return [(p0, min(P, p0 + step)) for p0 in range(0, P, step)]


def parallel_chunks(fn, P: int, per_item: int, out: np.ndarray) -> np.ndarray:
    """Fill ``out[p0:p1] = fn(p0, p1)`` over chunks of pairs, on :func:`threads` threads for large calls.

    The chunk boundaries (:func:`chunk_bounds`) depend only on ``P`` and
    ``per_item``, so every chunk is the same numpy call whatever the number
    of threads, and so is the result to the last bit.
    """
    bounds = chunk_bounds(P, per_item)
    for (p0, p1), v in zip(bounds, run_chunks(fn, bounds)):
        out[p0:p1] = v
    return out
