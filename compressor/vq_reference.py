"""The numpy encoder core: codebooks with their reconstruction caches, and scoring.

The driver (:mod:`compressor.encoder`) walks the MLVQ hierarchy; this module
holds what it walks over and scores against:

* :class:`Book`: one codebook (``P1..P4`` luminance, ``C0..C4`` chroma,
  ``M``, ``U2..U4`` upper levels) with its entries (child indices, quantized
  scales) and the *reconstruction cache*: what a decoder will see for each
  entry, luminance normalized to sum ~1 and chroma, plus the per-window
  statistics SSIM needs.  Arrays grow geometrically.
* :class:`NumpyCore`: SSIM of candidates against a book's cache (vectorized:
  batched matrix products for the cross terms, cached window means and second
  moments for the rest), the L2 preselection, and chroma distances.  The
  OpenCL core (:mod:`compressor.vq_opencl`) has the same methods.

The SSIM is the one of :mod:`compressor.ssim`, computed differently (float32
products, float64 formula) and tested against it.
"""
from __future__ import annotations

import numpy as np

from .ssim import K1, K2, WINDOW

#: Elements per chunk of the (candidates x entries x window) temporaries.
CHUNK_ELEMENTS = 1 << 22


#: Chroma rows scored in stages: the first for every entry, the next only for entries still within tolerance.
PRUNE_ROWS = (8, 32)

#: The per-entry arrays of a :class:`Book` (saved in checkpoints).
ATTRS = ("index", "scale", "values", "rl", "f", "mu", "ex2", "nrm2", "rc", "cm")


class Book:
    """One codebook and its reconstruction cache (host memory).

    Parameters
    ----------
    name : str
        ``"P1"``, ``"C0"``, ``"M"``, ``"U3"``, ...
    n : int
        Length of the vectors it reconstructs (11, 121, 847, 13552; 1 for chroma points).
    dim : int
        Children per entry (0 for ``P1`` and ``C0``, 2 for ``M``).
    lum, chroma : bool
        Which reconstructions it caches.
    scaled : bool
        Whether entries carry scales.
    """

    def __init__(self, name: str, n: int, dim: int, *, lum: bool, chroma: bool, scaled: bool):
        self.name, self.n, self.dim = name, n, dim
        self.has_lum, self.has_chroma, self.scaled = lum, chroma, scaled
        self.windows = max(1, n // WINDOW)
        self.count = 0
        self.cap = 0
        self.index = np.zeros((0, max(dim, 1)), np.uint32)
        self.scale = np.zeros((0, max(dim, 1)), np.float32)
        self.values = np.zeros((0, n if lum else 2), np.float32)  # P1 values / C0 points
        self.rl = np.zeros((0, n), np.float32) if lum else None
        self.f = np.zeros(0, np.float32)
        self.mu = np.zeros((0, self.windows), np.float32)
        self.ex2 = np.zeros((0, self.windows), np.float32)
        self.nrm2 = np.zeros(0, np.float32)
        self.rc = np.zeros((0, n, 2), np.float32) if chroma else None
        self.cm = np.zeros((0, 2), np.float32) if chroma else None  # chroma means: a cheap lower bound
        # derived caches, filled lazily from the arrays above (so checkpoints need not hold them)
        self._yn, self._yn_count = None, 0  # rl scaled to mean one (zero entries: ones), (cap, n)
        self._rct, self._rct_count = None, 0  # rc flattened and transposed, (2 n, cap), rows in chroma_perm order
        self._cmt = None  # cm transposed, (2, cap), filled with _rct
        self.chroma_perm = _spread_order(2 * n)

    # -------------------------------------------------------------- storage
    def _grow(self, need: int) -> None:
        if need <= self.cap:
            return
        cap = max(16, self.cap)
        while cap < need:
            cap *= 2

        def g(a):
            out = np.zeros((cap,) + a.shape[1:], a.dtype)
            out[: self.count] = a[: self.count]
            return out

        for attr in ATTRS:
            a = getattr(self, attr)
            if a is not None:
                setattr(self, attr, g(a))
        self.cap = cap

    def append(self, *, index=None, scale=None, values=None, rl=None, rc=None) -> int:
        """Add entries (rows); reconstructions must already be what a decoder sees.

        Returns the index of the first new entry.
        """
        rows = next(a for a in (index, values, rl, rc) if a is not None)
        k = len(rows)
        start = self.count
        self._grow(start + k)
        sl = slice(start, start + k)
        if index is not None:
            self.index[sl] = index
        if scale is not None:
            self.scale[sl] = scale
        if values is not None:
            self.values[sl] = values
        if rl is not None:
            self.rl[sl] = rl
            f, mu, ex2, nrm2 = lum_stats(rl)
            self.f[sl], self.mu[sl], self.ex2[sl], self.nrm2[sl] = f, mu, ex2, nrm2
        if rc is not None:
            self.rc[sl] = rc
            self.cm[sl] = _mean(np.asarray(rc, np.float32), 1)
        self.count = start + k
        return start

    def truncate(self, count: int) -> None:
        """Forget entries from ``count`` on (used when resuming)."""
        self.count = count
        self._yn_count = min(self._yn_count, count)
        self._rct_count = min(self._rct_count, count)

    def normalized(self) -> np.ndarray:
        """Entries ``0..count`` scaled to mean one, zero entries as ones: rows of a ``(cap, n)`` float32 matrix.

        The same values :func:`_scaled` computes, kept so that scoring does not
        rebuild them on every call.
        """
        n0, n1 = self._yn_count, self.count
        if self._yn is None or self._yn.shape[0] < n1:
            yn = np.empty((max(n1, self.cap), self.n), np.float32)
            if n0:
                yn[:n0] = self._yn[:n0]
            self._yn = yn
        if n1 > n0:
            self._yn[n0:n1] = _scaled(self.rl[n0:n1], self.f[n0:n1])
            self._yn_count = n1
        return self._yn

    def chroma_t(self) -> np.ndarray:
        """Chroma reconstructions of entries ``0..count`` flattened, as columns of a ``(2 n, cap)`` float32 matrix.

        Entries along the contiguous axis make the largest-difference reduction
        an elementwise maximum over rows (vectorized) instead of a reduction of
        many short rows.  Rows are in ``chroma_perm`` order (samples spread over
        the vector first), so that the first rows already give a tight lower bound.
        """
        n0, n1 = self._rct_count, self.count
        if self._rct is None or self._rct.shape[1] < n1:
            rct = np.empty((2 * self.n, max(n1, self.cap)), np.float32)
            if n0:
                rct[:, :n0] = self._rct[:, :n0]
            cmt = np.empty((2, rct.shape[1]), np.float32)
            if n0:
                cmt[:, :n0] = self._cmt[:, :n0]
            self._rct, self._cmt = rct, cmt
        if n1 > n0:
            self._rct[:, n0:n1] = self.rc[n0:n1].reshape(n1 - n0, -1).T[self.chroma_perm]
            self._cmt[:, n0:n1] = self.cm[n0:n1].T
            self._rct_count = n1
        return self._rct


def _mean(a: np.ndarray, axis: int) -> np.ndarray:
    """``a.mean(axis)`` computed the way numpy computes it (sum, then divide by the count as intp), without its overhead."""
    ret = np.add.reduce(a, axis=axis)
    return np.true_divide(ret, np.intp(a.shape[axis]), out=ret, casting="unsafe")


def _spread_order(m: int) -> np.ndarray:
    """Row order ``0, s, 2 s, ..., 1, 1 + s, ...`` (odd ``s`` about ``m / 8``) of ``m`` rows: a prefix samples the whole vector."""
    step = max(1, m // 8) | 1  # odd: alternates the two chroma channels
    return np.concatenate([np.arange(o, m, step) for o in range(step)])


def lum_stats(rl: np.ndarray):
    """Scale factor to mean 1 and per-window statistics of reconstructions ``(E, n)``.

    Returns ``f`` (E,), window means and second moments (E, W) of ``f * rl``,
    and the squared norm (E,) of ``f * rl``; all float32.
    """
    rl = np.asarray(rl, dtype=np.float32)
    n = rl.shape[1]
    s = rl.sum(axis=1, dtype=np.float64)
    f = np.where(s > 0, n / np.where(s > 0, s, 1.0), 0.0).astype(np.float32)
    y = rl * f[:, None]
    y[s <= 0] = 1.0
    yw = y.reshape(len(y), -1, WINDOW).astype(np.float64)
    mu = _mean(yw, -1)
    ex2 = _mean(yw * yw, -1)
    return f, mu.astype(np.float32), ex2.astype(np.float32), (yw * yw).sum((1, 2)).astype(np.float32)


def candidate_stats(cand: np.ndarray):
    """Scale factor ``a`` to mean 1 and data range ``L`` of candidate rows ``(C, n)`` (float32).

    A zero candidate gets ``a = 0`` and is scored as all ones (as in :func:`compressor.ssim.to_mean_one`).
    """
    cand = np.asarray(cand, dtype=np.float32)
    n = cand.shape[1]
    s = cand.sum(axis=1, dtype=np.float64)
    a = np.where(s > 0, n / np.where(s > 0, s, 1.0), 0.0).astype(np.float32)
    L = np.where(s > 0, cand.max(axis=1).astype(np.float64) * a, 1.0).astype(np.float32)
    return a, L


def _scaled(v, a):
    out = v * a[:, None]
    out[a == 0] = 1.0
    return out


def _ssim_from_moments(mux, ex2x, muy, ex2y, exy, L):
    """The SSIM formula on window moments (float64 broadcasting); mean over the last axis."""
    c1 = (K1 * L.astype(np.float64)) ** 2
    c2 = (K2 * L.astype(np.float64)) ** 2
    vx = ex2x - mux * mux
    vy = ex2y - muy * muy
    cxy = exy - mux * muy
    s = (2 * mux * muy + c1) * (2 * cxy + c2) / ((mux * mux + muy * muy + c1) * (vx + vy + c2))
    return _mean(s, -1)


class NumpyCore:
    """Scoring against host caches with vectorized numpy (the reference backend)."""

    name = "numpy"

    def colour(self, rgb, model):
        """Luminance and chroma of RGB samples (:func:`compressor.colour.rgb_to_lum_chroma`)."""
        from .colour import rgb_to_lum_chroma

        return rgb_to_lum_chroma(rgb, model)

    def commit(self, book: Book, start: int) -> None:
        """Entries ``start..count`` of ``book`` are final (nothing to mirror here)."""

    def rebuild(self, books) -> None:
        """Caches were rebuilt on the host after a resume (nothing to mirror here)."""

    def reconstruct(self, child: Book, idx, scale) -> np.ndarray:
        """Reconstruction ``(d * m,)`` of a new entry: ``scale[j] * child.rl[idx[j]]`` concatenated."""
        return (np.asarray(scale, np.float32)[:, None] * child.rl[np.asarray(idx, np.int64)]).reshape(-1)

    # -------------------------------------------------------------- scoring
    def prepare(self, book: Book, cand, a):
        """Candidates scaled to mean one ``(C, W, 11)`` float32 and their window means and second moments (float64).

        Computed once per batch for :meth:`ssim_range` (row by row the values
        :meth:`ssim` computes).
        """
        C = len(cand)
        x = _scaled(np.asarray(cand, np.float32), a).reshape(C, book.windows, WINDOW)
        x64 = x.astype(np.float64)
        return x, np.add.reduce(x64, -1) / WINDOW, np.add.reduce(x64 * x64, -1) / WINDOW

    def ssim_range(self, book: Book, prep, L, j: int, start: int, stop: int) -> np.ndarray:
        """SSIM (stop - start,) of candidate ``j`` of a :meth:`prepare`'d batch against entries ``start..stop``.

        The same values as ``ssim(..., ids=[range(start, stop)])`` for that one
        candidate, without recomputing its statistics: the encoder calls this
        once per sibling for the entries earlier siblings inserted.
        """
        x, mux, ex2x = prep
        W = book.windows
        y = book.normalized()[start:stop].reshape(1, stop - start, W, WINDOW)
        exy = np.einsum("cwi,ckwi->ckw", x[j][None], y, dtype=np.float64) / WINDOW
        return _ssim_from_moments(mux[j][None, None], ex2x[j][None, None],
                                  book.mu[start:stop].astype(np.float64)[None],
                                  book.ex2[start:stop].astype(np.float64)[None], exy, L[j:j + 1, None, None])[0]

    def ssim(self, book: Book, cand, a, L, stop: int, ids=None) -> np.ndarray:
        """SSIM of candidates against entries.

        Parameters
        ----------
        cand : ndarray (C, n) float32
            Candidate vectors, any scale; ``a`` and ``L`` from :func:`candidate_stats`.
        stop : int
            Score entries ``0 .. stop`` (when ``ids`` is None).
        ids : ndarray (C, K) int, optional
            Score only these entries per candidate.

        Returns
        -------
        ndarray (C, stop) or (C, K) float64
        """
        C = cand.shape[0]
        W = book.windows
        x = _scaled(np.asarray(cand, np.float32), a).reshape(C, W, WINDOW)
        x64 = x.astype(np.float64)
        mux, ex2x = np.add.reduce(x64, -1) / WINDOW, np.add.reduce(x64 * x64, -1) / WINDOW  # = mean(-1), less overhead
        if ids is not None:
            ids = np.asarray(ids, dtype=np.int64)
            y = book.normalized()[ids].reshape(C, ids.shape[1], W, WINDOW)
            exy = np.einsum("cwi,ckwi->ckw", x, y, dtype=np.float64) / WINDOW
            return _ssim_from_moments(mux[:, None], ex2x[:, None], book.mu[ids].astype(np.float64),
                                      book.ex2[ids].astype(np.float64), exy, L[:, None, None])
        out = np.empty((C, stop))
        step = max(1, CHUNK_ELEMENTS // max(1, C * W * WINDOW))
        xt = np.ascontiguousarray(x.transpose(1, 0, 2))  # (W, C, 11)
        for e0 in range(0, stop, step):
            e1 = min(stop, e0 + step)
            y = book.normalized()[e0:e1].reshape(e1 - e0, W, WINDOW)
            exy = np.matmul(xt, y.transpose(1, 2, 0)).transpose(1, 2, 0) / np.float32(WINDOW)  # (C, E, W)
            out[:, e0:e1] = _ssim_from_moments(mux[:, None], ex2x[:, None], book.mu[None, e0:e1].astype(np.float64),
                                               book.ex2[None, e0:e1].astype(np.float64), exy.astype(np.float64),
                                               L[:, None, None])
        return out

    def l2(self, book: Book, cand, a, stop: int, start: int = 0) -> np.ndarray:
        """Squared L2 distances (C, stop - start) between candidates and entries ``start..stop``, both scaled to mean 1."""
        x = _scaled(np.asarray(cand, np.float32), a)
        nx = (x.astype(np.float64) ** 2).sum(1)
        C = x.shape[0]
        out = np.empty((C, stop - start), np.float64)
        step = max(1, CHUNK_ELEMENTS // max(1, book.n))
        xsum = x.sum(1, dtype=np.float64)
        dot = np.empty((C, min(step, max(0, stop - start))), np.float64)
        for e0 in range(start, stop, step):
            e1 = min(stop, e0 + step)
            f = book.f[e0:e1]
            dt = dot[:, : e1 - e0]
            o = out[:, e0 - start:e1 - start]
            # (x . rl) * f instead of x . (rl * f): no copy of the entries; zero entries score as ones.
            # In place, the same operations in the same order as nx + nrm2 - 2 * dot.
            np.multiply((book.rl[e0:e1] @ x.T).T, f[None, :], out=dt, dtype=np.float64)
            (z,) = np.nonzero(f == 0)
            if len(z):
                dt[:, z] = xsum[:, None]
            np.multiply(dt, 2.0, out=dt)
            np.add(nx[:, None], book.nrm2[None, e0:e1], out=o)
            np.subtract(o, dt, out=o)
        return out

    def chroma_pairs(self, book: Book, cand, ci, ei) -> np.ndarray:
        """Largest absolute chroma difference of the pairs ``(cand[ci[p]], entry ei[p])`` (P,).

        Used where the luminance test already rejected most entries: only the
        survivors need their chroma compared (an exact result, the same on every backend).
        """
        cand = np.asarray(cand, np.float32).reshape(len(cand), -1)
        rc = book.rc.reshape(book.rc.shape[0], -1)
        out = np.empty(len(ci), np.float32)
        step = max(1, CHUNK_ELEMENTS // max(1, cand.shape[1]))
        for p0 in range(0, len(ci), step):
            c_, e_ = ci[p0:p0 + step], ei[p0:p0 + step]
            out[p0:p0 + step] = np.abs(cand[c_] - rc[e_]).max(-1)
        return out

    def chroma_dist(self, book: Book, cand, stop: int, start: int = 0, tol=None) -> np.ndarray:
        """Largest absolute chroma difference (C, stop - start) of candidates ``(C, n, 2)`` and entries ``start..stop``.

        With ``tol``, pairs whose chroma means already differ by more than
        ``tol`` (a lower bound of the largest difference) get that bound
        instead of the exact value: the match decision is the same.
        """
        cand = np.asarray(cand, np.float32)
        C = len(cand)
        if tol is not None:
            cm = _mean(cand.reshape(C, -1, 2), 1)
            book.chroma_t()
            cmt = book._cmt
            # = abs(cm - book.cm).max(-1), on contiguous rows
            bound = np.maximum(np.abs(cm[:, 0, None] - cmt[0, start:stop]), np.abs(cm[:, 1, None] - cmt[1, start:stop]))
            keep = bound <= tol
            if not keep.any():
                return bound
            return np.where(keep, self._chroma_pruned(book, cand.reshape(C, -1), stop, start, tol, keep), bound)
        return self._chroma_all(book, cand.reshape(C, -1), stop, start)

    def _chroma_pruned(self, book: Book, cand, stop: int, start: int, tol, keep) -> np.ndarray:
        """Largest absolute differences, exact where ``<= tol``; elsewhere some value ``> tol``.

        The maximum over a subset of samples is a lower bound of the maximum
        over all of them (exactly, in float32): rows (samples spread over the
        vector) are scored in the stages of ``PRUNE_ROWS``, the first for every
        entry, each next one only for the entries some candidate is still
        within ``tol`` of.  The rendered materials have few chroma points: most
        pairs pass the chroma-mean bound but miss the tolerance within the
        first few samples.
        """
        C, m = cand.shape
        rct = book.chroma_t()
        cand = cand[:, book.chroma_perm]
        r = min(m, PRUNE_ROWS[0])
        out = np.empty((C, stop - start), np.float32)
        step = max(1, CHUNK_ELEMENTS // max(1, C * r))
        for e0 in range(start, stop, step):
            e1 = min(stop, e0 + step)
            out[:, e0 - start:e1 - start] = np.abs(cand[:, :r, None] - rct[None, :r, e0:e1]).max(axis=1)
        if r == m:
            return out
        # later stages only for the (candidate, entry) pairs still within tol: each pair's rows gathered
        ci, ei = np.nonzero((out <= tol) & keep)
        for r1 in (*PRUNE_ROWS[1:], m):
            r1 = min(m, r1)
            if r1 <= r or not len(ci):
                continue
            step = max(1, CHUNK_ELEMENTS // max(1, r1 - r))
            part = np.empty(len(ci), np.float32)
            for p0 in range(0, len(ci), step):
                c_, e_ = ci[p0:p0 + step], ei[p0:p0 + step]
                part[p0:p0 + step] = np.abs(cand[c_, r:r1] - rct[r:r1, start + e_].T).max(axis=1)
            np.maximum(out[ci, ei], part, out=part)
            out[ci, ei] = part
            r = r1
            alive = part <= tol
            ci, ei = ci[alive], ei[alive]
        return out

    def _chroma_all(self, book: Book, cand, stop: int, start: int) -> np.ndarray:
        """Largest absolute difference (C, stop - start) of flat candidates ``(C, m)`` and entries ``start..stop``."""
        C, m = cand.shape
        rct = book.chroma_t()
        cand = cand[:, book.chroma_perm]
        out = np.empty((C, stop - start), np.float32)
        step = max(1, CHUNK_ELEMENTS // max(1, C * m))
        tmp = np.empty((C, m, min(step, stop - start)), np.float32)
        for e0 in range(start, stop, step):
            e1 = min(stop, e0 + step)
            t = tmp[:, :, : e1 - e0]
            np.subtract(cand[:, :, None], rct[None, :, e0:e1], out=t)
            np.abs(t, out=t)
            np.max(t, axis=1, out=out[:, e0 - start:e1 - start])
        return out
