"""Splitting large pair-scoring calls over the cores (numpy releases the GIL inside its loops)."""
from __future__ import annotations

import os

import numpy as np

#: Elements per chunk of the pair temporaries.
CHUNK_ELEMENTS = 1 << 22
#: Pair samples from which a call is split over the cores (numpy releases the GIL in its loops).
PARALLEL_ELEMENTS = 1 << 18


def threads() -> int:
    """Threads the scorers use: ``MLVQ_THREADS``, else the cores this process may run on (at most 8)."""
    env = os.environ.get("MLVQ_THREADS", "").strip()
    if env.isdigit() and int(env) > 0:
        return int(env)
    return max(1, min(8, len(os.sched_getaffinity(0))))


_POOL = None


def parallel_chunks(fn, P: int, per_item: int, out: np.ndarray) -> np.ndarray:
    """Fill ``out[p0:p1] = fn(p0, p1)`` over chunks of pairs, on :func:`threads` threads for large calls.

    Chunks are independent and each is computed exactly as one call would,
    so the result does not depend on the number of threads.
    """
    global _POOL
    step = max(1, CHUNK_ELEMENTS // max(1, per_item))
    n_thr = threads()
    if n_thr > 1 and P * per_item >= PARALLEL_ELEMENTS:
        step = min(step, -(-P // n_thr))
    bounds = [(p0, min(P, p0 + step)) for p0 in range(0, P, step)]
    if n_thr > 1 and len(bounds) > 1:
        if _POOL is None:
            from concurrent.futures import ThreadPoolExecutor

            _POOL = ThreadPoolExecutor(n_thr, thread_name_prefix="mlvq-score")
        for (p0, p1), v in zip(bounds, _POOL.map(lambda b: fn(*b), bounds)):
            out[p0:p1] = v
    else:
        for p0, p1 in bounds:
            out[p0:p1] = fn(p0, p1)
    return out
