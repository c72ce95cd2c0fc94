"""Candidate search over a codebook's entries: one small interface, exact and approximate behind it.

The shape is FAISS's ``Index``: vectors are added in batches (:meth:`SearchIndex.add`)
and searched in batches (:meth:`SearchIndex.search` returns the ``k`` nearest by
L2 and their distances).  The encoder asks for ``k`` candidates per node and
re-ranks them by the exact error (SSIM, chroma), FAISS's ``IndexRefineFlat``
pattern: the index proposes, the exact score decides, so an approximate index
can cost ratio (a missed match becomes a new entry) but never error.

Kinds
-----
``"flat"``
    FAISS ``IndexFlatL2``: exact k nearest, linear in the entries.
``"hnsw"``
    FAISS ``IndexHNSWFlat``: a navigable small-world graph, about logarithmic in
    the entries; entries can be added one batch at a time.
``"auto"`` (default)
    flat while the book is small (:data:`FLAT_LIMIT` entries: a linear scan is
    as fast there and exact), then the same vectors move into an HNSW graph.

Determinism
-----------
Adds run on one thread, and the HNSW level generator is re-seeded from the
number of entries before every add, so the graph depends only on the vectors
and the batches they came in: a run resumed from a checkpoint (which stores
:meth:`state`) builds the same graph, and so the same codebooks, as one that
was never interrupted.  Large searches use every core (queries are independent): in query
chunks on the encoder's threads (:mod:`compressor.vq.parallel`), or with OpenMP where the
encoder runs on one thread.
"""
from __future__ import annotations

import numpy as np

from . import parallel

#: Entries up to which ``"auto"`` searches exactly.
FLAT_LIMIT = 4096
#: HNSW graph degree (links per node at the upper layers; twice that at layer 0).
HNSW_M = 16
#: HNSW breadth while inserting and (at least) while searching.
EF_CONSTRUCTION = 40
EF_SEARCH = 48
#: Work (queries x vectors looked at x length) from which a search of a flat index uses every core.
PARALLEL_WORK = 1 << 22
#: Queries from which an HNSW search uses every core: each costs tens of microseconds (a walk of the graph of
#: random reads, however short the vectors), so a hundred of them outweigh waking a thread.
PARALLEL_QUERIES_HNSW = 2 * 64
#: Queries per chunk at least when a large search is split over the encoder's threads (a flat index computes
#: chunks of 20 queries or more with one BLAS product, as it does the whole search).
SEARCH_CHUNK = 64
#: Seed of the HNSW level generator (offset by the entries already in the graph).
SEED = 20141007


def _faiss():
    try:
        import faiss
    except ImportError as e:  # pragma: no cover - faiss-cpu is a dependency
        from btfcore.errors import ConfigError

        raise ConfigError(f"the encoder needs faiss-cpu ({e}); run `make venv`") from None
    return faiss


class SearchIndex:
    """The k nearest vectors (squared L2) among those added so far.

    Parameters
    ----------
    d : int
        Vector length.
    kind : {"auto", "flat", "hnsw"}
    ef_search : int
        HNSW search breadth (raised to ``k`` when a search asks for more).

    Examples
    --------
    >>> ix = SearchIndex(2, "flat")
    >>> ix.add(np.array([[0, 0], [1, 0], [5, 5]], np.float32))
    >>> D, I = ix.search(np.array([[0.9, 0.1]], np.float32), 2)
    >>> I.tolist()
    [[1, 0]]
    """

    def __init__(self, d: int, kind: str = "auto", ef_search: int = EF_SEARCH):
        if kind not in ("auto", "flat", "hnsw"):
            raise ValueError(f"unknown index kind {kind!r}")
        self.d, self.kind, self.ef_search = int(d), kind, int(ef_search)
        self._ix = None
        self._hnsw = False

    # ------------------------------------------------------------------ build
    def _new(self, hnsw: bool):
        faiss = _faiss()
        if hnsw:
            ix = faiss.IndexHNSWFlat(self.d, HNSW_M)
            ix.hnsw.efConstruction = EF_CONSTRUCTION
            ix.hnsw.efSearch = self.ef_search
        else:
            ix = faiss.IndexFlatL2(self.d)
        return ix

    @property
    def ntotal(self) -> int:
        return 0 if self._ix is None else int(self._ix.ntotal)

    def add(self, x: np.ndarray) -> None:
        """Append rows ``x`` ``(n, d)``; they get the ids ``ntotal .. ntotal + n - 1``."""
        x = np.ascontiguousarray(x, dtype=np.float32)
        if len(x) == 0:
            return
        if x.ndim != 2 or x.shape[1] != self.d:
            raise ValueError(f"expected vectors of length {self.d}, got shape {x.shape}")
        faiss = _faiss()
        if self._ix is None:
            self._hnsw = self.kind == "hnsw"
            self._ix = self._new(self._hnsw)
        if self.kind == "auto" and not self._hnsw and self.ntotal + len(x) > FLAT_LIMIT:
            old = self._ix.reconstruct_n(0, self.ntotal) if self.ntotal else np.zeros((0, self.d), np.float32)
            self._ix, self._hnsw = self._new(True), True
            self._add(faiss, old)
        self._add(faiss, x)

    def _add(self, faiss, x) -> None:
        if len(x) == 0:
            return
        threads = faiss.omp_get_max_threads()
        faiss.omp_set_num_threads(1)
        try:
            if self._hnsw:
                self._ix.hnsw.rng = faiss.RandomGenerator(SEED + self.ntotal)
            self._ix.add(x)
        finally:
            faiss.omp_set_num_threads(threads)

    # ------------------------------------------------------------------ search
    def search(self, q: np.ndarray, k: int):
        """The ``k`` nearest added vectors of every query row (searches of :data:`PARALLEL_WORK` or more on
        every core; the result is the same for any number of threads).

        Returns
        -------
        D : ndarray (n, k) float32
            Squared distances (``inf`` where fewer than ``k`` vectors exist).
        I : ndarray (n, k) int64
            Their ids, ``-1`` where missing; sorted by distance.
        """
        q = np.ascontiguousarray(q, dtype=np.float32)
        n = len(q)
        k = int(k)
        if self.ntotal == 0 or n == 0 or k <= 0:
            return np.full((n, max(k, 0)), np.inf, np.float32), np.full((n, max(k, 0)), -1, np.int64)
        if self._hnsw:
            self._ix.hnsw.efSearch = max(self.ef_search, k)
        faiss = _faiss()
        # threads pay only for large searches (waking them costs more than a small scan on a busy machine)
        if self._hnsw:
            large = n >= PARALLEL_QUERIES_HNSW
        else:
            large = n * min(self.ntotal, 4 * self.ef_search) * self.d >= PARALLEL_WORK
        omp = faiss.omp_get_max_threads()
        if large and omp > 1 and parallel.threads() > 1 and n >= 2 * SEARCH_CHUNK:
            # queries in chunks on the encoder's threads, one OpenMP thread each: a flat index's product runs on
            # numpy's single-threaded BLAS (encode.single_thread_blas), so OpenMP alone would leave it on one core
            step = max(SEARCH_CHUNK, -(-n // parallel.SPLIT))
            bounds = [(i0, min(n, i0 + step)) for i0 in range(0, n, step)]
            parts = parallel.run_chunks(lambda i0, i1: self._search(faiss, q[i0:i1], k, 1), bounds)
            D, I = np.concatenate([d for d, _ in parts]), np.concatenate([i for _, i in parts])
        else:
            D, I = self._search(faiss, q, k, omp if large else 1)
        D = np.where(I >= 0, D, np.inf).astype(np.float32)
        return D, I.astype(np.int64)

    def _search(self, faiss, q, k, threads):
        """One FAISS search on ``threads`` OpenMP threads (the setting is per calling thread)."""
        before = faiss.omp_get_max_threads()
        faiss.omp_set_num_threads(threads)
        try:
            return self._ix.search(q, k)
        finally:
            faiss.omp_set_num_threads(before)

    # ------------------------------------------------------------------ state
    def state(self) -> np.ndarray:
        """The index as bytes (uint8), for a checkpoint; :meth:`from_state` restores it."""
        if self._ix is None:
            return np.zeros(0, np.uint8)
        return _faiss().serialize_index(self._ix)

    @classmethod
    def from_state(cls, d: int, kind: str, state: np.ndarray, ef_search: int = EF_SEARCH) -> "SearchIndex":
        """An index restored from :meth:`state`."""
        out = cls(d, kind, ef_search)
        state = np.asarray(state, np.uint8)
        if state.size:
            faiss = _faiss()
            out._ix = faiss.deserialize_index(state)
            out._hnsw = isinstance(out._ix, faiss.IndexHNSW)
        return out

    def nbytes(self) -> int:
        """Approximate memory of the index: the vectors and, for HNSW, the graph's links."""
        n = self.ntotal
        links = 3 * HNSW_M * 4 if self._hnsw else 0  # 2M links at layer 0, about M/ (M-1) more above
        return n * (4 * self.d + links)
