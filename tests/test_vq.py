"""The OpenCL pair kernels (kernels/pairs.cl) against the numpy reference scorer, on every device."""
import numpy as np
import pytest

from compressor.vq.chroma import ChromaCandidates
from compressor.vq.score import LumCandidates, LumEntries, NumpyScorer


@pytest.fixture
def scorers(cl_ctx):
    from compressor.vq.opencl_scorer import OpenCLScorer

    return NumpyScorer(), OpenCLScorer(cl_ctx, min_work=0)


@pytest.mark.parametrize("n", [11, 121, 847, 13552])
def test01_ssim_pairs(scorers, n):
    ref, dev = scorers
    rng = np.random.default_rng(n)
    ent = rng.uniform(0, 1, (30, n)).astype(np.float32)
    ent[5] = 0
    cand = np.concatenate([rng.uniform(0, 1, (6, n)), ent[:2] * 4]).astype(np.float32)
    rows = rng.integers(0, len(cand), 200)
    cols = rng.integers(0, len(ent), 200)
    a = ref.ssim_pairs(LumCandidates(cand), rows, LumEntries(ent), cols)
    b = dev.ssim_pairs(LumCandidates(cand), rows, LumEntries(ent), cols)
    # float32 products, double sums and formula on both: the rounded scores agree (one step at most)
    np.testing.assert_allclose(b, a, atol=1.01e-6)
    assert (b == a).mean() > 0.95


@pytest.mark.parametrize("n", [11, 121, 847, 13552])
def test01b_energy_pairs(scorers, n):
    """The kernel's E[xy] gives the reference's energy error; both match metrics.energy_error (a second
    implementation, straight from the definition on the mean-one vectors)."""
    from compressor.metrics import energy_error

    ref, dev = scorers
    rng = np.random.default_rng(n + 7)
    ent = rng.gamma(0.5, 1.0, (20, n)).astype(np.float32)       # peaked, as highlights are
    ent[3] = 0
    cand = np.concatenate([rng.gamma(0.5, 1.0, (5, n)), 1 + 0.5 * (ent[:2] - ent[:2].mean(1, keepdims=True))])
    cand = cand.astype(np.float32)
    rows = rng.integers(0, len(cand), 150)
    cols = rng.integers(0, len(ent), 150)
    a = ref.energy_pairs(LumCandidates(cand), rows, LumEntries(ent), cols)
    b = dev.energy_pairs(LumCandidates(cand), rows, LumEntries(ent), cols)
    np.testing.assert_allclose(b, a, atol=1.01e-6)
    flat = np.where(ent.sum(1, keepdims=True) > 0, ent, 1.0)   # a zero entry scores as a flat one (as in SSIM)
    want = np.abs(energy_error(cand[rows], flat[cols]))
    np.testing.assert_allclose(a, want, atol=2e-6)
    s_only = ref.ssim_pairs(LumCandidates(cand), rows, LumEntries(ent), cols)
    s_both, _ = ref.ssim_energy_pairs(LumCandidates(cand), rows, LumEntries(ent), cols)
    np.testing.assert_array_equal(s_only, s_both)


@pytest.mark.parametrize("n,mode", [(1, "wrms"), (11, "wrms"), (121, "max"), (847, "wrms"), (121, "bias"), (847, "bias")])
def test02_chroma_pairs(scorers, n, mode):
    ref, dev = scorers
    rng = np.random.default_rng(n + 1)
    c = rng.normal(0, 0.1, (7, n, 2)).astype(np.float32)
    y = rng.uniform(0, 1, (7, n)).astype(np.float32)
    y[2] = 0                                              # a black candidate: error 0 in wrms
    rc = rng.normal(0, 0.1, (9, n, 2)).astype(np.float32)
    rows = rng.integers(0, 7, 120)
    cols = rng.integers(0, 9, 120)
    cand = ChromaCandidates(c, y, mode)
    a = ref.chroma_pairs(cand, rows, rc, cols)
    b = dev.chroma_pairs(cand, rows, rc, cols)
    np.testing.assert_allclose(b, a, atol=1.01e-6)
    if mode == "max":
        np.testing.assert_array_equal(b, a)                 # max |a - b| is exact


@pytest.mark.parametrize("n,mode", [(1, "wrms"), (11, "bias"), (121, "max"), (847, "wrms"), (13552, "bias")])
def test03_chroma_pairs_follow_the_definition(n, mode):
    """The numpy chroma error against its definition (compressor/vq/chroma.py) written out in float64 per pair."""
    rng = np.random.default_rng(n + 3)
    c = rng.normal(0.4, 0.1, (5, n, 2)).astype(np.float32)
    y = rng.uniform(0, 1, (5, n)).astype(np.float32)
    y[1] = 0
    rc = (c[rng.integers(0, 5, 8)] + rng.normal(0, 0.02, (8, n, 2))).astype(np.float32)
    rows = rng.integers(0, 5, 40)
    cols = rng.integers(0, 8, 40)
    got = NumpyScorer().chroma_pairs(ChromaCandidates(c, y, mode, 4.0), rows, rc, cols)
    want = []
    for r, k in zip(rows, cols):
        d = c[r].astype(np.float64) - rc[k].astype(np.float64)
        if mode == "max":
            want.append(np.abs(d).max())
            continue
        w = y[r].astype(np.float64) / y[r].sum() if y[r].sum() > 0 else np.zeros(n)
        rms = np.sqrt((w * (d * d).sum(1)).sum())
        want.append(rms if mode == "wrms" else max(np.linalg.norm((w[:, None] * d).sum(0)), rms / 4.0))
    np.testing.assert_allclose(got, want, atol=2e-6)


def test04_chunks_do_not_depend_on_threads(monkeypatch):
    """A split call is cut at the same pairs whatever MLVQ_THREADS says (so every sum is the same numpy call)."""
    from compressor.vq import parallel

    def cuts(threads, P, per_item):
        monkeypatch.setenv("MLVQ_THREADS", str(threads))
        seen = []

        def fn(p0, p1):
            seen.append((p0, p1))
            return np.arange(p0, p1, dtype=np.float64)

        out = parallel.parallel_chunks(fn, P, per_item, np.empty(P))
        np.testing.assert_array_equal(out, np.arange(P))
        return sorted(seen)

    for P, per_item in ((3, 13552), (155, 2 * 13552), (1000, 11), (40000, 121), (7, 1)):
        one = cuts(1, P, per_item)
        assert one == cuts(2, P, per_item) == cuts(3, P, per_item)
        if P * per_item >= parallel.PARALLEL_ELEMENTS:
            assert len(one) >= parallel.SPLIT


@pytest.mark.parametrize("n,mode", [(11, "bias"), (121, "wrms"), (847, "bias"), (13552, "bias")])
def test05_shift_bound_is_below_every_exact_error(n, mode):
    """chroma.shift_bound never exceeds the exact error (so a pair it rules out fails exactly too); on an entry
    that is the candidate shifted by a constant it is that shift (closed form: the weights sum to one)."""
    from compressor.vq.chroma import BOUND_SLACK, EPS32, shift_bound

    rng = np.random.default_rng(n + 5)
    c = (rng.normal(0.4, 0.05, (6, 1, 2)) + rng.normal(0, 0.02, (6, n, 2))).astype(np.float32)  # 6 colours
    y = rng.gamma(0.7, 1.0, (6, n)).astype(np.float32)
    y[4] = 0                                              # a black candidate: bound and error 0
    shift = np.array([0.03, -0.04], np.float32)
    rc = np.concatenate([c[rng.integers(0, 6, 6)] + rng.normal(0, 0.02, (6, n, 2)),
                         c[:2] + shift]).astype(np.float32)
    rows, cols = (a.ravel() for a in np.meshgrid(np.arange(6), np.arange(8), indexing="ij"))
    cand = ChromaCandidates(c, y, mode, 4.0)
    exact = NumpyScorer().chroma_pairs(cand, rows, rc, cols)
    bound = shift_bound(cand, rows, rc, cols)
    assert (bound <= exact + BOUND_SLACK / 10).all(), float((bound - exact).max())
    assert (bound > 0.02).mean() > 0.3                      # the shift alone rules out many pairs
    shifted = (rows < 2) & (cols == 6 + rows)
    # less at most its float32 sum's rounding, 2 n eps |r|max per channel
    margin = 2 * n * EPS32 * np.sqrt(2) * np.abs(rc[6:]).max() + 1e-6
    assert (bound[shifted] <= np.linalg.norm(shift) + 1e-6).all()
    assert (bound[shifted] >= np.linalg.norm(shift) - margin).all()
    assert (bound[rows == 4] == 0).all()


def test06_unique_by_marks_equals_numpy():
    """books.unique_inverse gives np.unique's sorted ids and inverse, by marks (many ids) and by sorting (few)."""
    from compressor.vq.books import unique_inverse

    rng = np.random.default_rng(2)
    for count, n in ((50, 4000), (5000, 300), (1, 7), (10, 0)):
        ids = rng.integers(0, count, (n, 3)).astype(np.uint32)
        u, inv = unique_inverse(ids, count)
        ref_u, ref_inv = np.unique(ids.ravel(), return_inverse=True)
        np.testing.assert_array_equal(u, ref_u)
        np.testing.assert_array_equal(inv, ref_inv)
        assert u.dtype == ids.dtype and inv.shape == (ids.size,)


@pytest.mark.parametrize("n", [1, 11, 847, 13552])
@pytest.mark.parametrize("mode", ["wrms", "bias"])
def test07_compiled_chroma_loops_equal_numpy_forms(n, mode):
    """The chroma error and its shift bound as compiled loops (compressor.vq.loops) against their numpy forms:
    the error to float64 rounding (it decides: scores are rounded to 6 decimals), the bound to its float32 sums'
    rounding, and the bound below the error."""
    from compressor.vq.chroma import EPS32, pairs, pairs_numpy, shift_bound, shift_bound_numpy

    rng = np.random.default_rng(n + 17)
    c = (rng.normal(0.4, 0.05, (5, 1, 2)) + rng.normal(0, 0.03, (5, n, 2))).astype(np.float32)
    y = rng.gamma(0.7, 1.0, (5, n)).astype(np.float32)
    y[2] = 0                                              # a black candidate: weights all zero
    rc = (c[rng.integers(0, 5, 7)] + rng.normal(0, 0.03, (7, n, 2))).astype(np.float32)
    rows, cols = (a.ravel() for a in np.meshgrid(np.arange(5), np.arange(7), indexing="ij"))
    cand = ChromaCandidates(c, y, mode, 3.0)
    err = pairs(cand, rows, rc, cols)
    np.testing.assert_allclose(err, pairs_numpy(cand, rows, rc, cols), rtol=1e-12, atol=1e-15)
    assert np.ptp(err) > 0.01 and (err[rows == 2] == 0).all()
    # both are float32 sums less their worst-case rounding: apart by at most twice that rounding
    slack = 2 * n * EPS32 * np.sqrt(2) * np.abs(rc).max()
    fast, ref = shift_bound(cand, rows, rc, cols), shift_bound_numpy(cand, rows, rc, cols)
    np.testing.assert_allclose(fast, ref, rtol=0, atol=2 * slack + 1e-12)
    assert (fast <= err + 1e-12).all() and (fast > 0.01).mean() > 0.3
