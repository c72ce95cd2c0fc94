"""The numpy core's derived caches and pruned chroma search against plain computations.

The encoder takes its decisions from these scores, so the fast paths must give
the same decisions as the direct formulas: exact values wherever a pair is
within tolerance, and a value above the tolerance wherever it is not.
"""
import numpy as np
import pytest

from compressor.vq_reference import Book, NumpyCore, _mean, _spread_order, lum_stats


def _chroma_book(rng, n, count, points):
    b = Book("C", n, 11, lum=False, chroma=True, scaled=False)
    # appended in several pieces, so the lazily grown transposed cache is extended, not rebuilt
    for k in np.array_split(np.arange(count), 3):
        b.append(index=np.zeros((len(k), 11), np.uint32), rc=points[rng.integers(0, len(points), (len(k), n))])
    return b


@pytest.mark.parametrize("n,C", [(1, 3), (11, 11), (121, 1), (121, 4)])
def test_chroma_dist_matches_brute_force(n, C):
    rng = np.random.default_rng(n + C)
    points = rng.normal(0.0, 0.03, (6, 2)).astype(np.float32)
    book = _chroma_book(rng, n, 400, points)
    cand = points[rng.integers(0, len(points), (C, n))]
    cand[0] = book.rc[123]  # one exact match at least
    tol = 0.05
    for start in (0, 250):
        brute = np.abs(cand.reshape(C, 1, -1) - book.rc[None, start:book.count].reshape(1, -1, 2 * n)).max(-1)
        got = NumpyCore().chroma_dist(book, cand, book.count, start, tol)
        within = brute <= tol
        assert within.any() or start
        np.testing.assert_array_equal(got <= tol, within)
        np.testing.assert_array_equal(got[within], brute[within])  # exact (float32 max of abs differences)
        np.testing.assert_array_equal(NumpyCore().chroma_dist(book, cand, book.count, start), brute)


def test_truncate_refreshes_derived_caches():
    rng = np.random.default_rng(3)
    b = Book("U", 22, 2, lum=True, chroma=True, scaled=True)
    rl = rng.random((40, 22)).astype(np.float32)
    rl[5] = 0.0
    rc = rng.random((40, 22, 2)).astype(np.float32)
    b.append(index=np.zeros((40, 2), np.uint32), rl=rl, rc=rc)
    b.normalized(), b.chroma_t()
    b.truncate(10)  # a resume overwrites entries from here on
    rl2, rc2 = rng.random((30, 22)).astype(np.float32), rng.random((30, 22, 2)).astype(np.float32)
    b.append(index=np.zeros((30, 2), np.uint32), rl=rl2, rc=rc2)
    want_rl = np.concatenate([rl[:10], rl2])
    f = lum_stats(want_rl)[0]
    y = want_rl * f[:, None]
    y[f == 0] = 1.0
    np.testing.assert_array_equal(b.normalized()[: b.count], y)
    flat = np.concatenate([rc[:10], rc2]).reshape(b.count, -1)
    np.testing.assert_array_equal(b.chroma_t()[:, : b.count], flat.T[b.chroma_perm])
    np.testing.assert_array_equal(b._cmt[:, : b.count], np.concatenate([rc[:10], rc2]).mean(axis=1).T)


def test_mean_is_numpys_mean_bitwise():
    rng = np.random.default_rng(4)
    for dt in (np.float32, np.float64):
        for shape, axis in (((9, 121, 2), 1), ((7, 11, 11), -1)):
            a = (rng.random(shape) * 10.0 ** rng.integers(-3, 4, shape)).astype(dt)
            m = _mean(a, axis)
            assert m.dtype == a.mean(axis).dtype
            np.testing.assert_array_equal(m, a.mean(axis))


def test_spread_order_is_a_permutation():
    for m in (2, 22, 242, 1694):
        assert sorted(_spread_order(m)) == list(range(m))
