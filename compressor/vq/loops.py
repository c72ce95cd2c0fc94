"""The inner loops of the walk's bounds and chroma error, compiled (numba): one pass per pair, no temporaries.

The walk bounds far more pairs than it scores exactly
(:func:`compressor.vq.score.ssim_bound`, :func:`compressor.vq.chroma.shift_bound`), and in numpy each bound, like
the chroma error (:func:`compressor.vq.chroma.pairs`), is a chain of gathers and elementwise passes over
``(pairs, samples)`` arrays: memory traffic, not arithmetic.  Here each pair reads its numbers once and keeps its
sums in registers.  The loops release the GIL, so the callers split them over the encoder's threads as they split
the numpy calls (:func:`compressor.vq.parallel.parallel_chunks`).

Each computes the formula of a numpy form beside it (``ssim_bound_numpy``, ``shift_bound_numpy``,
``chroma.pairs_numpy``, which the tests compare them with) in another order of summation.  The bounds sum in any
order (``fastmath``: vectorized float32 sums), a few float32 units from the numpy forms and inside the bounds'
slack; a bound decides only which pairs are scored exactly, never a score.  The chroma error decides: it keeps the
numpy form's float32 differences and squares and float64 sums, reassociated only, so it differs by about 1e-16,
far under the 6-decimal rounding of scores.
"""
from __future__ import annotations

import numba
import numpy as np

from ..ssim import K1, K2, WINDOW
from .parallel import chunk_bounds, parallel_chunks, run_chunks

_JIT = dict(nogil=True, fastmath=True, cache=True)


def over_pairs(loop, args, rows, cols, per_item: int, width: int | None = None) -> np.ndarray:
    """``(P,)`` float64 (``(P, width)`` with ``width``): ``loop(*args, rows, cols, out)`` over the pairs, in the
    chunks of :func:`~compressor.vq.parallel.parallel_chunks` (``per_item``: a pair's work, for where to split)."""
    rows = np.ascontiguousarray(rows, np.int64)
    cols = np.ascontiguousarray(cols, np.int64)
    row = () if width is None else (width,)

    def part(p0, p1):
        out = np.empty((p1 - p0, *row), np.float64)
        loop(*args, rows[p0:p1], cols[p0:p1], out)
        return out

    return parallel_chunks(part, len(rows), per_item, np.empty((len(rows), *row), np.float64))


def over_ids(loop, args, ids, outs, per_item: int):
    """``loop(*args, ids, *outs)`` in the chunks of :func:`~compressor.vq.parallel.chunk_bounds` (rows of ``ids``
    and of every array of ``outs``; ``per_item``: the elements of an id's output), on the encoder's threads for
    large calls; returns ``outs``."""
    ids = np.ascontiguousarray(ids, np.int64)

    def part(p0, p1):
        loop(*args, ids[p0:p1], *(o[p0:p1] for o in outs))

    run_chunks(part, chunk_bounds(len(ids), per_item))
    return outs


_R = np.float32(1.0 / np.sqrt(WINDOW))


@numba.njit(**_JIT)
def _ssim_window(mx, mx2, vx, ux0, ux1, ux2, my, my2, vy, uy0, uy1, uy2, c1, c2):
    """One window's term of :func:`compressor.vq.score.ssim_bound` (float32)."""
    cov = np.float32(2.0) * (ux0 * uy0 + ux1 * uy1 + ux2 * uy2) + c2
    return (np.float32(2.0) * mx * my + c1) * cov / ((mx2 + my2 + c1) * (vx + vy + c2))


@numba.njit(**_JIT)
def _constants(L):
    l = np.float32(L)
    c1 = np.float32(K1) * l
    c2 = np.float32(K2) * l
    return c1 * c1, c2 * c2


@numba.njit(**_JIT)
def ssim_bound_stats(cs, L, es, rows, cols, out):
    """``out[p]``: the SSIM bound of candidate ``rows[p]`` and entry ``cols[p]``, both sides as window statistics
    ``(6, k, W)`` (:func:`compressor.vq.score._window_stats`); ``L``: the candidates' data ranges."""
    W = cs.shape[2]
    for p in range(len(rows)):
        r, c = rows[p], cols[p]
        c1, c2 = _constants(L[r])
        acc = np.float32(0.0)
        for w in range(W):
            acc += _ssim_window(cs[0, r, w], cs[1, r, w], cs[2, r, w], cs[3, r, w], cs[4, r, w], cs[5, r, w],
                                es[0, c, w], es[1, c, w], es[2, c, w], es[3, c, w], es[4, c, w], es[5, c, w], c1, c2)
        out[p] = acc / W


@numba.njit(**_JIT)
def window_factors(e, s, m0, out):
    """``out[c]``: the mean-one factor of entry ``c`` from its windows (``n`` over the sum of ``s`` times the
    level-1 sums ``m0[e]``; 0 for an all-zero entry), as :class:`compressor.vq.score.WindowStats` computes it."""
    E, W = e.shape
    n = W * WINDOW
    for c in range(E):
        total = 0.0
        for w in range(W):
            total += np.float64(s[c, w]) * np.float64(m0[e[c, w]])
        out[c] = np.float32(n / total) if total > 0.0 else np.float32(0.0)


@numba.njit(**_JIT)
def ssim_bound_windows(cs, L, e, s, f, m, rows, cols, out):
    """:func:`ssim_bound_stats` with the entry side made on the fly from its windows: window ``w`` of entry
    ``c`` is ``f[c] s[c, w]`` times level-1 entry ``e[c, w]``, whose moments are ``m[:, e[c, w]]``
    (:func:`compressor.vq.score.value_moments`); an all-zero entry (``f = 0``) scores as all ones."""
    W = cs.shape[2]
    for p in range(len(rows)):
        r, c = rows[p], cols[p]
        c1, c2 = _constants(L[r])
        fc = f[c]
        acc = np.float32(0.0)
        for w in range(W):
            g = fc * s[c, w]
            i = e[c, w]
            my = g * m[0, i] * np.float32(1.0 / WINDOW) if fc > 0 else np.float32(1.0)
            gr = g * _R
            acc += _ssim_window(cs[0, r, w], cs[1, r, w], cs[2, r, w], cs[3, r, w], cs[4, r, w], cs[5, r, w],
                                my, my * my, g * g * m[1, i], gr * m[2, i], gr * m[3, i], gr * m[4, i], c1, c2)
        out[p] = acc / W


@numba.njit(**_JIT)
def shift_bound_pairs(w, wc, rc, eps, rows, cols, out):
    """``out[p]``: the shift bound of candidate ``rows[p]`` (weights ``w``, weighted means ``wc``) and chroma
    reconstruction ``rc[cols[p]]`` ``(E, n, 2)``, less ``eps`` times the largest ``|rc[cols[p]]|``, the float32
    sums' rounding (:func:`compressor.vq.chroma.shift_bound`)."""
    n = w.shape[1]
    for p in range(len(rows)):
        r, c = rows[p], cols[p]
        b0 = np.float32(0.0)
        b1 = np.float32(0.0)
        big = np.float32(0.0)
        for i in range(n):
            b0 += w[r, i] * rc[c, i, 0]
            b1 += w[r, i] * rc[c, i, 1]
            big = max(big, abs(rc[c, i, 0]), abs(rc[c, i, 1]))
        d0 = np.float64(b0) - wc[r, 0]
        d1 = np.float64(b1) - wc[r, 1]
        v = np.sqrt(d0 * d0 + d1 * d1) - eps * np.float64(big)
        out[p] = v if v > 0.0 else 0.0


@numba.njit(nogil=True, cache=True, fastmath={"reassoc"})
def chroma_error_pairs(c, w, rc, ratio, bias, rows, cols, out):
    """``out[p]``: the chroma error of candidate ``rows[p]`` (chroma ``c`` ``(C, n, 2)``, weights ``w``) against
    ``rc[cols[p]]``, modes ``"wrms"`` and ``"bias"`` (:func:`compressor.vq.chroma.pairs`): float32 differences and
    squares, float64 weighted sums, as the numpy form computes them (summed in another order)."""
    n = w.shape[1]
    for p in range(len(rows)):
        r, e = rows[p], cols[p]
        s2 = 0.0
        b0 = 0.0
        b1 = 0.0
        for i in range(n):
            d0 = c[r, i, 0] - rc[e, i, 0]
            d1 = c[r, i, 1] - rc[e, i, 1]
            wi = np.float64(w[r, i])
            s2 += wi * (np.float64(d0 * d0) + np.float64(d1 * d1))
            b0 += wi * np.float64(d0)
            b1 += wi * np.float64(d1)
        rms = np.sqrt(s2)
        if bias:
            shift = np.sqrt(b0 * b0 + b1 * b1)
            out[p] = max(shift, rms / ratio)
        else:
            out[p] = rms


# ------------------------------------------------------------------------------------------------ exact SSIM
@numba.njit(nogil=True, cache=True, fastmath={"reassoc"})
def window_moments(v, mu, ex2):
    """``mu[k, w]``, ``ex2[k, w]``: the mean and mean square (float64) of window ``w`` of row ``v[k]`` (float32,
    ``W`` windows of :data:`~compressor.ssim.WINDOW`), as :func:`compressor.vq.score._moments` computes them."""
    W = mu.shape[1]
    for k in range(v.shape[0]):
        for w in range(W):
            a = 0.0
            b = 0.0
            for i in range(w * WINDOW, (w + 1) * WINDOW):
                x = np.float64(v[k, i])
                a += x
                b += x * x
            mu[k, w] = a / WINDOW
            ex2[k, w] = b / WINDOW


@numba.njit(nogil=True, cache=True, fastmath={"reassoc"})
def ssim_energy_pairs(xn, mux, ex2x, e2x, L, yn, muy, ex2y, rows, cols, out):
    """``out[p]``: the SSIM and the energy error of candidate ``rows[p]`` (mean-one rows ``xn``, window moments,
    ``E[x^2]``, data range ``L``) and entry ``cols[p]`` (``yn`` and its moments), unrounded: the float64 formula
    of :meth:`compressor.vq.score.NumpyScorer.ssim_energy_pairs_numpy`, each window's ``E[xy]`` summed from the
    float32 rows as it is read (summed in another order, about 1e-16 from the numpy form)."""
    W = mux.shape[1]
    for p in range(len(rows)):
        r, c = rows[p], cols[p]
        c1 = (K1 * L[r]) ** 2
        c2 = (K2 * L[r]) ** 2
        acc = 0.0
        exys = 0.0
        for w in range(W):
            d = 0.0
            for i in range(w * WINDOW, (w + 1) * WINDOW):
                d += np.float64(xn[r, i]) * np.float64(yn[c, i])
            exy = d / WINDOW
            mx = mux[r, w]
            my = muy[c, w]
            vx = ex2x[r, w] - mx * mx
            vy = ex2y[c, w] - my * my
            cxy = exy - mx * my
            acc += (2 * mx * my + c1) * (2 * cxy + c2) / ((mx * mx + my * my + c1) * (vx + vy + c2))
            exys += exy
        out[p, 0] = acc / W
        e2 = e2x[r]
        out[p, 1] = abs(1.0 - (exys / W) / e2) if e2 > 0 else 0.0


# ---------------------------------------------------------------------------------------------- decoding chains
# No fastmath below: each product is the decoder's, factor by factor, to the last bit.
@numba.njit(nogil=True, cache=True)
def chain_step(index, col, dim, nodes, child):
    """``child``: the children of ``nodes`` one level down, ``index[node, c]`` for the ``dim`` digits ``c`` of a
    tree level (``col < 0``) or the fixed column ``col`` of a pair (one child); with a level's ``scale`` as
    ``index``, the scales of those children, laid out alike."""
    if col >= 0:
        for q in range(len(nodes)):
            child[q] = index[nodes[q], col]
    else:
        for q in range(len(nodes)):
            nd = nodes[q]
            for c in range(dim):
                child[q * dim + c] = index[nd, c]


@numba.njit(nogil=True, cache=True)
def chain_leaves(values, leaves, s1, s2, s3, d1, d12, ns, out):
    """``out[j]``: ``values[leaves[j]]`` times the scales of its path, lowest first, in float32 as the decoder
    multiplies them level by level: ``s1[j]`` (the lowest scaled level, one per leaf), then ``s2[j // d1]``, then
    ``s3[j // d12]``; ``ns`` of them (0 to 3)."""
    width = values.shape[1]
    for j in range(len(leaves)):
        e = leaves[j]
        a = s1[j] if ns > 0 else np.float32(1.0)
        b = s2[j // d1] if ns > 1 else np.float32(1.0)
        c = s3[j // d12] if ns > 2 else np.float32(1.0)
        for t in range(width):
            x = values[e, t]
            if ns > 0:
                x = x * a
            if ns > 1:
                x = x * b
            if ns > 2:
                x = x * c
            out[j, t] = x


@numba.njit(nogil=True, cache=True)
def chain_factors(s1, s2, s3, d1, d12, ns, out):
    """``out[j]``: the product of leaf ``j``'s scales, lowest first (:func:`chain_leaves`'s factors, from 1)."""
    for j in range(len(out)):
        x = np.float32(1.0)
        if ns > 0:
            x = x * s1[j]
        if ns > 1:
            x = x * s2[j // d1]
        if ns > 2:
            x = x * s3[j // d12]
        out[j] = x


_ONE = np.ones(1, np.float32)


def walk_chain(levels, ids):
    """The leaves of entries ``ids`` down a chain (:meth:`compressor.vq.books.Book.chain`) and the scales on their
    paths: ``(leaves, scales, divisors)`` for :func:`chain_leaves` / :func:`chain_factors`."""
    nodes = np.ascontiguousarray(ids, np.int64)
    found = []  # (flat scales, dim) of each scaled level, top first
    for index, scale, col, dim in levels:  # a pair: one child, no scale (Book.chain)
        dim = int(dim)
        if scale is not None:
            sc = np.empty(len(nodes) * dim, np.float32)
            chain_step(scale, -1, dim, nodes, sc)
            found.append((sc, dim))
        child = np.empty(len(nodes) * dim, np.int64)
        chain_step(index, int(col), dim, nodes, child)
        nodes = child
    found.reverse()  # lowest first
    if len(found) > 3:
        raise ValueError("a chain of more than three scaled levels")
    sc = [f[0] for f in found] + [_ONE] * (3 - len(found))
    d1 = found[0][1] if found else 1
    d12 = d1 * (found[1][1] if len(found) > 1 else 1)
    return nodes, sc, (d1, d12, len(found))


def chain_decode(levels, values, ids, out):
    """``out[i]`` ``(len(ids), leaves * width)``: entry ``ids[i]`` decoded down its chain, its leaves'
    ``values`` rows side by side, each times the scales on its path (:func:`chain_leaves`)."""
    leaves, sc, (d1, d12, ns) = walk_chain(levels, ids)
    chain_leaves(values, leaves, sc[0], sc[1], sc[2], d1, d12, ns, out.reshape(len(leaves), values.shape[1]))


def chain_windows(levels, ids, e, f):
    """``e[i]``, ``f[i]``: the leaves of entry ``ids[i]`` (its level-1 entries) and the products of the scales on
    their paths, lowest first (:func:`chain_factors`)."""
    leaves, sc, (d1, d12, ns) = walk_chain(levels, ids)
    e.reshape(-1)[:] = leaves
    chain_factors(sc[0], sc[1], sc[2], d1, d12, ns, f.reshape(-1))
