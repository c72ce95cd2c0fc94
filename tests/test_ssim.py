"""The vector SSIM (compressor.ssim) and its fast pair form (compressor.vq.score) against a loop implementation."""
import numpy as np
import pytest

from compressor.ssim import K1, K2, WINDOW, data_range, to_mean_one, vector_ssim
from compressor.vq.score import LumCandidates, LumEntries, NumpyScorer


def loop_ssim(x, y):
    """Second implementation: plain Python loops over the definition in docs/compressor.md."""
    x = np.asarray(x, float)
    y = np.asarray(y, float)
    x = x * len(x) / x.sum() if x.sum() > 0 else np.ones_like(x)
    y = y * len(y) / y.sum() if y.sum() > 0 else np.ones_like(y)
    L = x.max()
    c1, c2 = (K1 * L) ** 2, (K2 * L) ** 2
    vals = []
    for w in range(len(x) // WINDOW):
        a, b = x[w * WINDOW:(w + 1) * WINDOW], y[w * WINDOW:(w + 1) * WINDOW]
        ma, mb = sum(a) / WINDOW, sum(b) / WINDOW
        va = sum((t - ma) ** 2 for t in a) / WINDOW
        vb = sum((t - mb) ** 2 for t in b) / WINDOW
        cab = sum((s - ma) * (t - mb) for s, t in zip(a, b)) / WINDOW
        vals.append((2 * ma * mb + c1) * (2 * cab + c2) / ((ma ** 2 + mb ** 2 + c1) * (va + vb + c2)))
    return sum(vals) / len(vals)


@pytest.mark.parametrize("n", [11, 121, 847])
def test01_matches_loop_definition(n):
    rng = np.random.default_rng(n)
    x = rng.uniform(0, 1, (3, n))
    y = np.concatenate([x[:1] * 5.0, rng.uniform(0, 1, (2, n))])
    got = vector_ssim(x, y)
    for i in range(3):
        for j in range(3):
            assert got[i, j] == pytest.approx(loop_ssim(x[i], y[j]), abs=1e-12)


def test02_closed_forms():
    x = np.arange(1.0, 23.0)[None]
    assert vector_ssim(x, 7.5 * x)[0, 0] == pytest.approx(1.0, abs=1e-15)   # up to a scale factor
    zero = np.zeros((1, 11))
    assert vector_ssim(zero, np.ones((1, 11)))[0, 0] == pytest.approx(1.0)   # zero is scored as flat
    # a constant candidate against a vector of variance v, means equal (1), L = 1:
    # SSIM = C2 / (v + C2) exactly
    y = np.array([[0.5, 1.5] * 5 + [1.0]])
    v = y.var()
    c2 = (K2 * 1.0) ** 2
    assert vector_ssim(np.ones((1, 11)), y)[0, 0] == pytest.approx(c2 / (v + c2), rel=1e-12)
    assert data_range(y)[0] == pytest.approx(1.5)
    np.testing.assert_allclose(to_mean_one(3 * y), y)


def test03_rejects_mismatched_lengths():
    with pytest.raises(ValueError, match="multiples of 11"):
        vector_ssim(np.ones((1, 11)), np.ones((1, 22)))


@pytest.mark.parametrize("n", [11, 121, 847, 13552])
def test04_pair_scores_equal_reference(n):
    """float32 window products, float64 sums: within 5e-6 of the float64 definition, rounded to 6 decimals."""
    rng = np.random.default_rng(7 + n)
    entries = rng.uniform(0, 1, (12, n)).astype(np.float32)
    entries[3] = 0.0                                       # an all-zero entry
    cand = np.concatenate([rng.uniform(0, 2, (5, n)), entries[:2] * 3, np.zeros((1, n))]).astype(np.float32)
    ref = vector_ssim(cand, entries)
    rows, cols = np.meshgrid(np.arange(len(cand)), np.arange(len(entries)), indexing="ij")
    got = NumpyScorer().ssim_pairs(LumCandidates(cand), rows.ravel(), LumEntries(entries), cols.ravel())
    np.testing.assert_allclose(got.reshape(ref.shape), ref, atol=5e-6)
    assert np.array_equal(got, np.round(got, 6))
