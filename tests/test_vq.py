"""The OpenCL core's kernels (ssim.cl, decode.cl) against the numpy reference core, on every device."""
import numpy as np
import pytest

from compressor.vq_reference import Book, NumpyCore, candidate_stats


def _books(rng, n):
    lum = Book("P", n, 0, lum=True, chroma=False, scaled=False)
    e = rng.uniform(0, 1, (70, n)).astype(np.float32)
    e[5] = 0
    lum.append(rl=e[:50])
    lum.append(rl=e[50:])          # two appends: the device copy grows and is patched
    chroma = Book("C", n, 0, lum=False, chroma=True, scaled=False)
    chroma.append(rc=rng.uniform(-0.3, 0.3, (33, n, 2)).astype(np.float32))
    return lum, chroma


@pytest.fixture
def cores(cl_ctx):
    from compressor.vq_opencl import OpenCLCore

    return NumpyCore(), OpenCLCore(cl_ctx, min_work=0)


@pytest.mark.parametrize("n", [11, 121, 847])
def test01_ssim_l2_chroma_reconstruct(cores, n):
    ref, dev = cores
    rng = np.random.default_rng(n)
    lum, chroma = _books(rng, n)
    dev.commit(lum, 0)
    dev.commit(chroma, 0)
    cand = np.concatenate([rng.uniform(0, 1, (6, n)), lum.rl[:2] * 4]).astype(np.float32)
    a, L = candidate_stats(cand)
    # SSIM: float32 window products in both; the formula in double: within 5e-6
    np.testing.assert_allclose(dev.ssim(lum, cand, a, L, lum.count), ref.ssim(lum, cand, a, L, lum.count), atol=5e-6)
    ids = rng.integers(0, lum.count, (len(cand), 9))
    np.testing.assert_allclose(dev.ssim(lum, cand, a, L, lum.count, ids=ids),
                               ref.ssim(lum, cand, a, L, lum.count, ids=ids), atol=5e-6)
    # L2 of mean-one vectors: float32 dot products of length n
    np.testing.assert_allclose(dev.l2(lum, cand, a, lum.count), ref.l2(lum, cand, a, lum.count),
                               rtol=1e-4, atol=1e-4 * n)
    cc = rng.uniform(-0.3, 0.3, (4, n, 2)).astype(np.float32)
    np.testing.assert_array_equal(dev.chroma_dist(chroma, cc, chroma.count),
                                  ref.chroma_dist(chroma, cc, chroma.count))   # max |a - b| is exact
    idx = np.array([3, 0, 69, 5])
    sc = np.array([0.1, 0.25, 0.5, 1.0], np.float32)
    np.testing.assert_array_equal(dev.reconstruct(lum, idx, sc), ref.reconstruct(lum, idx, sc))  # one multiply


def test02_rebuild_after_resume(cores):
    ref, dev = cores
    rng = np.random.default_rng(3)
    lum, _ = _books(rng, 121)
    dev.rebuild([lum])
    cand = rng.uniform(0, 1, (3, 121)).astype(np.float32)
    a, L = candidate_stats(cand)
    np.testing.assert_allclose(dev.ssim(lum, cand, a, L, lum.count), ref.ssim(lum, cand, a, L, lum.count), atol=5e-6)
