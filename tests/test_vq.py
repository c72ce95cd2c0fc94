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
