"""The vector SSIM (compressor.ssim) and its fast pair form (compressor.vq.score) against a loop implementation."""
import numpy as np
import pytest

from compressor.ssim import K1, K2, WINDOW, data_range, to_mean_one, vector_ssim
from compressor.vq.score import BOUND_SLACK, SHAPES, LumCandidates, LumEntries, NumpyScorer, ssim_bound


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


@pytest.mark.parametrize("n", [121, 847, 13552])
def test05_bound_is_above_every_exact_score(n):
    """ssim_bound never falls below the exact score (so a pair it rules out fails exactly too), and it rules out."""
    rng = np.random.default_rng(11 + n)
    t = np.linspace(0, 1, n, dtype=np.float32)
    smooth = 1.0 + np.sin(2 * np.pi * (t[None] * rng.integers(1, 40, (24, 1)) + rng.random((24, 1))))
    noisy = rng.gamma(0.5, 1.0, (24, n))
    cand = np.concatenate([smooth, noisy, np.zeros((1, n))]).astype(np.float32)
    entries = np.concatenate([smooth[::2] * 1.05 + 0.02, noisy[:6] ** 1.3, cand[:3] * 2.0,
                              np.zeros((1, n))]).astype(np.float32)
    rows, cols = (a.ravel() for a in np.meshgrid(np.arange(len(cand)), np.arange(len(entries)), indexing="ij"))
    lc, le = LumCandidates(cand), LumEntries(entries)
    exact = NumpyScorer().ssim_pairs(lc, rows, le, cols)
    bound = ssim_bound(lc, rows, le, cols)
    assert (bound >= exact - 1e-5).all(), float((exact - bound).max())
    assert (bound < 0.9 - BOUND_SLACK).mean() > 0.3          # many pairs ruled out at a threshold of 0.9
    same = (rows < 3) & (cols == len(entries) - 4 + rows)   # a candidate against twice itself: SSIM 1
    assert exact[same] == pytest.approx(1.0) and bound[same] == pytest.approx(1.0, abs=1e-5)


def test06_bound_is_exact_on_the_kept_shapes():
    """Windows that vary only along the two shapes the bound keeps: the bound is the exact SSIM (closed form)."""
    rng = np.random.default_rng(3)
    W = 40
    x = (2.0 + rng.normal(0, 0.3, (4, W, 1)) + rng.normal(0, 0.2, (4, W, 2)) @ SHAPES).reshape(4, -1)
    y = (2.0 + rng.normal(0, 0.3, (5, W, 1)) + rng.normal(0, 0.2, (5, W, 2)) @ SHAPES).reshape(5, -1)
    rows, cols = (a.ravel() for a in np.meshgrid(np.arange(4), np.arange(5), indexing="ij"))
    lc, le = LumCandidates(x.astype(np.float32)), LumEntries(y.astype(np.float32))
    np.testing.assert_allclose(ssim_bound(lc, rows, le, cols), vector_ssim(x, y).ravel(), atol=2e-5)


@pytest.mark.parametrize("n", [121, 847, 13552])
def test07_compiled_bound_equals_numpy_form(n):
    """ssim_bound's compiled loops (compressor.vq.loops) against ssim_bound_numpy, on entries given as
    reconstructions (LumEntries) and as windows of level-1 entries times scales (WindowStats, made on the fly by
    the loop, all at once by numpy); an all-zero entry among them; float32 rounding apart."""
    from compressor.vq.score import WindowStats, ssim_bound_numpy, value_moments

    rng = np.random.default_rng(n)
    W = n // WINDOW
    level1 = np.concatenate([rng.gamma(0.8, 1.0, (30, WINDOW)), np.zeros((1, WINDOW))]).astype(np.float32)
    e = rng.integers(0, 30, (9, W))
    e[4] = 30                                                 # an entry made only of the zero window
    s = rng.uniform(0.2, 3.0, (9, W)).astype(np.float32)
    cand = LumCandidates((level1[e[:6]] * s[:6, :, None] * rng.uniform(0.8, 1.2, (6, W, WINDOW)))
                         .reshape(6, -1).astype(np.float32))
    rows, cols = (a.ravel() for a in np.meshgrid(np.arange(6), np.arange(9), indexing="ij"))
    ws = WindowStats(e, s, value_moments(level1))
    le = LumEntries((level1[e] * s[:, :, None]).reshape(9, -1))
    for ent in (ws, le):
        fast, ref = ssim_bound(cand, rows, ent, cols), ssim_bound_numpy(cand, rows, ent, cols)
        np.testing.assert_allclose(fast, ref, rtol=0, atol=2e-6)
    zero = cols == 4  # candidate 4 is made of the zero window too: 1 against it, the others score low
    assert np.ptp(ref) > 0.2 and (ref[zero & (rows != 4)] < 0.5).all() and ref[zero & (rows == 4)] == pytest.approx(1)


@pytest.mark.parametrize("n", [11, 847, 13552])
def test08_compiled_exact_scores_equal_numpy_form(n):
    """The exact SSIM and energy error as one compiled pass per pair (compressor.vq.loops.ssim_energy_pairs)
    against the numpy form (float64 windows gathered, then the formula): equal after the 6-decimal rounding, and
    unrounded within float64 summation order of the loop definition above."""
    from compressor.metrics import energy_error
    from compressor.vq import loops

    rng = np.random.default_rng(n + 3)
    ent = rng.gamma(0.6, 1.0, (10, n)).astype(np.float32)
    ent[2] = 0.0                                              # an all-zero entry
    cand = np.concatenate([rng.gamma(0.6, 1.0, (4, n)), ent[:3] * 2]).astype(np.float32)
    rows, cols = (a.ravel() for a in np.meshgrid(np.arange(len(cand)), np.arange(len(ent)), indexing="ij"))
    lc, le = LumCandidates(cand), LumEntries(ent)
    sc = NumpyScorer()
    got, ref = sc.ssim_energy_pairs(lc, rows, le, cols), sc.ssim_energy_pairs_numpy(lc, rows, le, cols)
    np.testing.assert_array_equal(got[0], ref[0])
    np.testing.assert_array_equal(got[1], ref[1])
    raw = np.empty((len(rows), 2))
    loops.ssim_energy_pairs(lc.xn, lc.mu, lc.ex2, lc.e2, lc.L, le.yn, le.mu, le.ex2, rows, cols, raw)
    want = [loop_ssim(cand[r], ent[e]) for r, e in zip(rows[::7], cols[::7])]
    np.testing.assert_allclose(raw[::7, 0], want, rtol=0, atol=5e-6)   # float32 mean-one rows, as test04
    flat_e, flat_c = (np.where(v.sum(1, keepdims=True) > 0, v, 1.0) for v in (ent, cand))  # zero: all ones
    np.testing.assert_allclose(raw[:, 1], np.abs(energy_error(flat_c[rows], flat_e[cols])), atol=2e-6)
    assert np.ptp(raw[:, 0]) > 0.3 and (got[0][(rows == 4 + 1) & (cols == 1)] == 1.0).all()
