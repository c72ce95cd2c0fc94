"""Exact scores of (candidate, entry) pairs: the vector SSIM of luminance and the chroma error (numpy).

The search index proposes entries; these functions decide.  Both work on
*pairs*: a batch of candidates (the nodes of one level of a batch of texels)
and, per pair, the row of the candidate and the entry's reconstruction, so one
call scores thousands of pairs (numpy calls and OpenCL launches stay large).

* :meth:`NumpyScorer.ssim_pairs`: the SSIM of :mod:`compressor.ssim` (both
  vectors scaled to mean one in float32, windows of 11 along beta, constants
  from the candidate's data range), computed from window moments in float64:
  within 5e-6 of the definition (tests/test_ssim.py).
* :meth:`NumpyScorer.energy_pairs`: the energy error ``|1 - sum(xy) / sum(x^2)|``
  of the same mean-one vectors (:func:`compressor.metrics.energy_error`),
  the share of the candidate's highlight energy the entry loses or adds, which
  the SSIM barely sees: from the same window moments (``E[xy]`` per window).
  :meth:`NumpyScorer.ssim_energy_pairs` gives both from one pass.
* :meth:`NumpyScorer.chroma_pairs`: the chroma error of :mod:`compressor.vq.chroma`.
* :func:`ssim_bound`: an upper bound of a pair's SSIM from a few numbers per
  window, so that the walk scores exactly only the pairs that can pass
  (the same decisions at a fraction of the cost).

Scores are rounded to :data:`SCORE_DECIMALS` before any decision, so float32
(OpenCL) and float64 (numpy) scoring take the same decisions.
"""
from __future__ import annotations

import functools

import numpy as np

from ..ssim import K1, K2, WINDOW
from . import chroma as chroma_error
from .books import mean_one
from .parallel import parallel_chunks

#: Scores are rounded to this many decimals before choosing.
SCORE_DECIMALS = 6


def _wmean(a: np.ndarray) -> np.ndarray:
    """Mean over the last axis (a window of 11), as sum then divide (numpy's arithmetic, less overhead)."""
    return np.add.reduce(a, axis=-1) / a.shape[-1]


def _moments(v: np.ndarray):
    """Rows ``(k, n)`` scaled to mean one and their window moments: ``(W, float32 rows, mean, E[v^2])`` (float64,
    summed from the float32 rows by :func:`compressor.vq.loops.window_moments`)."""
    from .loops import window_moments

    W = max(1, v.shape[1] // WINDOW)
    vn = mean_one(v)
    mu, ex2 = np.empty((len(v), W)), np.empty((len(v), W))
    window_moments(vn, mu, ex2)
    return W, vn, mu, ex2


def _dct_shapes(m: int) -> np.ndarray:
    """The orthonormal DCT-II vectors ``1..m`` of a window ``(m, WINDOW)`` (orthogonal to a constant)."""
    i = np.arange(WINDOW)
    b = np.cos(np.pi * (i[None, :] + 0.5) * np.arange(1, m + 1)[:, None] / WINDOW)
    return b / np.linalg.norm(b, axis=1, keepdims=True)


#: The window shapes :func:`ssim_bound` keeps exactly: the two smoothest (luminance varies smoothly along beta, so
#: they carry most of a window's variance and the bound is tight where it matters).
SHAPES = _dct_shapes(2)
#: :func:`ssim_bound` is this far above the exact SSIM at least, whatever the rounding of either (the exact score
#: is rounded to 6 decimals; the bound's own rounding error is below 1e-5 for mean-one rows).
BOUND_SLACK = 1e-3


def _window_shape(v: np.ndarray, mu: np.ndarray, ex2: np.ndarray):
    """Of windows ``v`` (``mu.shape + (WINDOW,)`` values, float32 or float64, their mean ``mu`` and mean square
    ``ex2``): the variance, the coefficients of :data:`SHAPES` ``(..., 2)`` (in float64) and the norm of the rest of
    the centered window."""
    var = np.maximum(ex2 - mu * mu, 0.0)
    X = (v.reshape(-1, WINDOW) @ SHAPES.T).reshape(*mu.shape, len(SHAPES))  # one product for every window
    return var, X, np.sqrt(np.maximum(WINDOW * var - (X * X).sum(axis=-1), 0.0))


def _window_stats(v: np.ndarray, mu: np.ndarray, ex2: np.ndarray) -> np.ndarray:
    """Per window, what :func:`ssim_bound` reads, ``(6, k, W)`` float32: mean, its square, variance, and the
    coefficients of :data:`SHAPES` and the norm of the rest over ``sqrt(WINDOW)`` (a dot product of these three
    bounds the covariance); one array, so that a pair's numbers come with one gather."""
    var, X, rest = _window_shape(v, mu, ex2)
    r = 1.0 / np.sqrt(WINDOW)
    return np.stack([mu, mu * mu, var, X[..., 0] * r, X[..., 1] * r, rest * r]).astype(np.float32)


def value_moments(v: np.ndarray) -> np.ndarray:
    """Rows of one window ``(k, WINDOW)``: ``(5, k)`` float32 sum, variance, the coefficients of :data:`SHAPES`
    and the norm of the rest (of the rows as they are, not scaled to mean one), each a contiguous row."""
    v64 = np.asarray(v, np.float64).reshape(len(v), WINDOW)
    total = v64.sum(axis=1)
    var, X, rest = _window_shape(v64, total / WINDOW, (v64 * v64).mean(axis=1))
    return np.stack([total, var, X[:, 0], X[:, 1], rest]).astype(np.float32)


class WindowStats:
    """What :func:`ssim_bound` reads of entries, made from their windows alone (no reconstruction decoded).

    ``(e, s)`` from :meth:`compressor.vq.books.Book.windows` (the level-1
    entry of each window and the product of the scales above it) and the
    level-1 entries' :func:`value_moments`: a window is ``s`` times its
    level-1 entry, so its mean, coefficients and rest scale with ``s`` and its
    variance with ``s**2``, and the mean-one factor ``f`` is ``n`` over the sum of
    ``s`` times the entries' sums.  :func:`ssim_bound` makes each window's
    numbers as it reads them (:func:`compressor.vq.loops.ssim_bound_windows`);
    :attr:`stats` holds them all, in numpy, as :class:`LumEntries` does (they
    agree up to float32 rounding, about 1e-6 of each, against the decoder's
    products).
    """

    def __init__(self, e: np.ndarray, s: np.ndarray, moments: np.ndarray):
        from .loops import window_factors

        self.e = np.ascontiguousarray(e, np.int64)
        self.s = np.ascontiguousarray(s, np.float32)
        self.m = np.ascontiguousarray(moments, np.float32)
        self.f = np.empty(len(self.e), np.float32)
        window_factors(self.e, self.s, self.m[0], self.f)

    @functools.cached_property
    def stats(self) -> np.ndarray:
        """The windows' numbers ``(6, E, W)`` float32 as :func:`_window_stats` lays them out (numpy)."""
        e, s = self.e, self.s
        m = self.m.take(e, axis=1)  # (5, E, W) float32
        total = np.einsum("ew,ew->e", s, m[0], dtype=np.float64)
        n = e.shape[1] * WINDOW
        zero = total <= 0  # an all-zero entry scores as all ones (mean_one): variance and shape stay 0
        f = (np.where(zero, 0.0, n / np.where(zero, 1.0, total)).astype(np.float32))[:, None] * s
        out = np.empty((6,) + e.shape, np.float32)
        np.multiply(f, m[0], out=out[0])
        out[0] *= np.float32(1.0 / WINDOW)
        out[0][zero] = 1.0
        np.multiply(out[0], out[0], out=out[1])
        np.multiply(f, f, out=out[2])
        out[2] *= m[1]
        f *= np.float32(1.0 / np.sqrt(WINDOW))
        np.multiply(f[None], m[2:], out=out[3:])
        return out


def ssim_bound(cand: "LumCandidates", rows, ent: "LumEntries", cols) -> np.ndarray:
    """An upper bound ``(P,)`` of the SSIM of candidate ``rows[p]`` and entry ``cols[p]`` (:func:`ssim_formula`).

    In a window, the covariance is the dot product of the centered vectors
    over ``WINDOW``; in the orthonormal DCT basis that is the sum of the
    coefficient products.  The two smoothest (:data:`SHAPES`) are kept
    exactly and the rest is bounded by Cauchy-Schwarz::

        cov <= (X1 Y1 + X2 Y2 + |X_rest| |Y_rest|) / WINDOW

    The window's SSIM grows with its covariance (its luminance term is
    positive for non-negative data), so the formula at that covariance bounds
    it, and the mean of the window bounds bounds the mean.  Reads 6 numbers
    a window per side (float32) instead of ``WINDOW`` (float64), in one
    compiled pass per pair (:mod:`compressor.vq.loops`; ``ent`` a
    :class:`WindowStats`: its numbers made as they are read); its rounding
    error is far below :data:`BOUND_SLACK`.
    """
    from . import loops

    cs, L = cand.stats, np.ascontiguousarray(cand.L, np.float64)
    if isinstance(ent, WindowStats):
        loop, args = loops.ssim_bound_windows, (cs, L, ent.e, ent.s, ent.f, ent.m)
    else:
        loop, args = loops.ssim_bound_stats, (cs, L, ent.stats)
    return loops.over_pairs(loop, args, rows, cols, cand.W)


def ssim_bound_numpy(cand: "LumCandidates", rows, ent: "LumEntries", cols) -> np.ndarray:
    """:func:`ssim_bound` in numpy (gathers and elementwise passes over the pairs' windows): the second form the
    tests compare (``ent``: anything with :attr:`LumEntries.stats`)."""
    rows = np.asarray(rows, np.int64)
    cols = np.asarray(cols, np.int64)

    def part(p0, p1):
        r, c = rows[p0:p1], cols[p0:p1]
        (mx, mx2, vx, *ux), (my, my2, vy, *uy) = (side.stats.take(i, axis=1) for side, i in ((cand, r), (ent, c)))
        L = cand.L.take(r).astype(np.float32)[:, None]
        c1 = (K1 * L) ** 2
        c2 = (K2 * L) ** 2
        cov = ux[0] * uy[0]
        cov += ux[1] * uy[1]
        cov += ux[2] * uy[2]
        cov *= 2
        cov += c2  # 2 cov + c2
        mx *= my
        mx *= 2
        mx += c1  # 2 mx my + c1
        mx *= cov
        mx2 += my2
        mx2 += c1
        vx += vy
        vx += c2
        mx2 *= vx
        mx /= mx2
        return np.add.reduce(mx, axis=-1, dtype=np.float64) / mx.shape[-1]

    return parallel_chunks(part, len(rows), 12 * cand.W, np.empty(len(rows), np.float64))


class LumCandidates:
    """Candidates ``(C, n)`` prepared once for many pairs: mean-one rows (float32; float64 when a numpy form asks),
    window moments, range."""

    def __init__(self, x: np.ndarray):
        x = np.asarray(x, np.float32)
        self.raw = x
        self.n = x.shape[1]
        self.W, self.xn, self.mu, self.ex2 = _moments(x)
        #: E[x^2] over the whole row (the energy error's denominator)
        self.e2 = self.ex2.mean(axis=1)
        s = x.sum(axis=1, dtype=np.float64)
        # the data range L: the largest value of the candidate scaled to mean one (1 for a zero candidate)
        self.L = np.where(s > 0, self.xn.max(axis=1), 1.0).astype(np.float64)

    def __len__(self):
        return len(self.raw)

    def take(self, rows) -> "LumCandidates":
        """The candidates ``rows`` (no statistics recomputed)."""
        out = object.__new__(LumCandidates)
        out.n, out.W = self.n, self.W
        for a in ("raw", "xn", "mu", "ex2", "e2", "L"):
            setattr(out, a, getattr(self, a)[rows])
        if "stats" in self.__dict__:
            out.stats = self.stats[:, rows]
        return out

    @functools.cached_property
    def x64(self) -> np.ndarray:
        """The mean-one rows in float64 (what the numpy forms read)."""
        return self.xn.astype(np.float64)

    @functools.cached_property
    def stats(self) -> np.ndarray:
        """Per-window statistics of :func:`ssim_bound` (made when a bound first asks)."""
        return _window_stats(self.xn, self.mu, self.ex2)


class LumEntries:
    """Reconstructions ``(E, n)`` of entries prepared once: mean-one rows and window moments."""

    def __init__(self, y: np.ndarray):
        y = np.asarray(y, np.float32)
        self.n = y.shape[1]
        self.W, self.yn, self.mu, self.ex2 = _moments(y)

    @functools.cached_property
    def y64(self) -> np.ndarray:
        """The mean-one rows in float64 (what the numpy forms read)."""
        return self.yn.astype(np.float64)

    @functools.cached_property
    def stats(self) -> np.ndarray:
        """Per-window statistics of :func:`ssim_bound` (made when a bound first asks: entries scored exactly
        after an earlier bound never need them)."""
        return _window_stats(self.yn, self.mu, self.ex2)


def energy_formula(e2x, exy_mean):
    """``|1 - E[xy] / E[x^2]|`` (a zero candidate: 0 against anything with ``E[xy] = 0``)."""
    return np.abs(1.0 - exy_mean / np.where(e2x > 0, e2x, 1.0)) * (e2x > 0)


def ssim_formula(mux, ex2x, muy, ex2y, exy, L):
    """The SSIM formula on window moments (float64, broadcasting); mean over the last (window) axis."""
    c1 = (K1 * L) ** 2
    c2 = (K2 * L) ** 2
    vx = ex2x - mux * mux
    vy = ex2y - muy * muy
    cxy = exy - mux * muy
    s = (2 * mux * muy + c1) * (2 * cxy + c2) / ((mux * mux + muy * muy + c1) * (vx + vy + c2))
    return _wmean(s)


class NumpyScorer:
    """The reference scoring backend (vectorized numpy, one core)."""

    name = "numpy"
    device = "host numpy"
    #: Stateless: two threads of the walk may score at once (:meth:`compressor.vq.walk.Walk._lum_and_chroma`).
    thread_safe = True

    def colour(self, rgb, model):
        """Luminance and chroma of RGB samples (:func:`btfcore.colour.rgb_to_lum_chroma`)."""
        from btfcore.colour import rgb_to_lum_chroma

        return rgb_to_lum_chroma(rgb, model)

    def ssim_energy_pairs(self, cand: LumCandidates, rows, ent: LumEntries, cols):
        """SSIM and energy error ``(P,)`` each of candidate ``rows[p]`` against entry ``cols[p]``, rounded (one
        compiled pass per pair, :func:`compressor.vq.loops.ssim_energy_pairs`)."""
        from . import loops

        args = (cand.xn, cand.mu, cand.ex2, np.ascontiguousarray(cand.e2, np.float64), np.ascontiguousarray(
            cand.L, np.float64), ent.yn, ent.mu, ent.ex2)
        out = np.round(loops.over_pairs(loops.ssim_energy_pairs, args, rows, cols, cand.n, width=2), SCORE_DECIMALS)
        return out[:, 0], out[:, 1]

    def ssim_energy_pairs_numpy(self, cand: LumCandidates, rows, ent: LumEntries, cols):
        """:meth:`ssim_energy_pairs` in numpy (gathers of the pairs' float64 windows, then the formula): the second
        form the tests compare."""
        rows = np.asarray(rows, np.int64)
        cols = np.asarray(cols, np.int64)
        P = len(rows)
        W = cand.W

        def part(p0, p1):
            r, c = rows[p0:p1], cols[p0:p1]
            xw = cand.x64[r].reshape(p1 - p0, W, WINDOW)
            yw = ent.y64[c].reshape(p1 - p0, W, WINDOW)
            exy = np.einsum("pwi,pwi->pw", xw, yw) / WINDOW
            return np.stack([ssim_formula(cand.mu[r], cand.ex2[r], ent.mu[c], ent.ex2[c], exy, cand.L[r][:, None]),
                             energy_formula(cand.e2[r], exy.mean(axis=1))], axis=1)

        out = parallel_chunks(part, P, cand.n, np.empty((P, 2), np.float64))
        out = np.round(out, SCORE_DECIMALS)
        return out[:, 0], out[:, 1]

    def ssim_pairs(self, cand: LumCandidates, rows, ent: LumEntries, cols) -> np.ndarray:
        """SSIM ``(P,)`` of candidate ``rows[p]`` against entry reconstruction ``cols[p]``, float64, rounded."""
        return self.ssim_energy_pairs(cand, rows, ent, cols)[0]

    def energy_pairs(self, cand: LumCandidates, rows, ent: LumEntries, cols) -> np.ndarray:
        """Energy error ``(P,)`` of candidate ``rows[p]`` against entry ``cols[p]`` (:func:`energy_formula`)."""
        return self.ssim_energy_pairs(cand, rows, ent, cols)[1]

    def chroma_pairs(self, cand, rows, rc: np.ndarray, cols) -> np.ndarray:
        """Chroma error ``(P,)`` of candidate ``rows[p]`` against chroma reconstruction ``rc[cols[p]]``, rounded."""
        return np.round(chroma_error.pairs(cand, rows, rc, cols), SCORE_DECIMALS)
