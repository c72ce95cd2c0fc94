"""MSSIM (compressor.metrics.mssim) against scikit-image, closed forms and an independent sRGB curve."""
from __future__ import annotations

import numpy as np
import pytest
from scipy import signal
from skimage.metrics import structural_similarity

from compressor import metrics as M

# Both implementations evaluate the same float64 formula on the same windows;
# they differ only in summation order (separable filters), so agreement is at
# round-off level.  1e-9 is many orders above round-off and far below the
# third decimal that Table 1 reports.
SKIMAGE_TOL = 1e-9


def _skimage(a8, b8):
    return structural_similarity(a8, b8, gaussian_weights=True, sigma=1.5, use_sample_covariance=False,
                                 data_range=255, win_size=11)


def _pairs():
    rng = np.random.default_rng(1)
    yy, xx = np.mgrid[0:40, 0:48]
    smooth = 128 + 100 * np.sin(xx / 5.0) * np.cos(yy / 7.0)
    noise = rng.normal(0, 12, smooth.shape)
    yield "random", rng.integers(0, 256, (32, 32)), rng.integers(0, 256, (32, 32))
    yield "smooth+noise", smooth, np.clip(smooth + noise, 0, 255)
    yield "blurred", smooth, np.clip(np.roll(smooth, 2, axis=1) * 0.8 + 10, 0, 255)
    yield "small-11x13", rng.integers(0, 256, (11, 13)), rng.integers(0, 256, (11, 13))


@pytest.mark.parametrize("name,a,b", list(_pairs()), ids=[p[0] for p in _pairs()])
def test01_matches_skimage(name, a, b):
    a8 = np.rint(a).astype(np.uint8)
    b8 = np.rint(b).astype(np.uint8)
    ours = float(M.ssim_map(a8, b8).mean())
    assert abs(ours - _skimage(a8, b8)) < SKIMAGE_TOL


def test02_mssim_of_renders_matches_skimage_on_tonemapped_luma():
    rng = np.random.default_rng(2)
    a = rng.gamma(2.0, 0.2, (24, 30, 3))
    b = a * rng.uniform(0.8, 1.2, a.shape)
    ref = _skimage(M.tonemap_luma(a), M.tonemap_luma(b))
    assert abs(M.mssim(a, b) - ref) < SKIMAGE_TOL
    assert M.mssim(a, b) < 0.999  # the perturbation is visible


def test03_identical_images_give_exactly_one():
    rng = np.random.default_rng(3)
    img = rng.random((20, 25, 3)) * 3.0  # includes clamped highlights
    assert M.mssim(img, img) == 1.0
    assert M.mssim(img, img.copy(), exposure=-2.0) == 1.0


def test04_constant_images_closed_form():
    # var = cov = 0, so SSIM = (2 a b + C1) / (a^2 + b^2 + C1) everywhere.
    c1 = (0.01 * 255) ** 2
    for va, vb in [(0, 255), (40, 200), (100, 101), (7, 7)]:
        a = np.full((16, 16), va, np.uint8)
        b = np.full((16, 16), vb, np.uint8)
        expect = (2.0 * va * vb + c1) / (va * va + vb * vb + c1)
        assert np.allclose(M.ssim_map(a, b), expect, rtol=0, atol=1e-12)
    # Through the tone map: black against a clamped white render.
    black, white = np.zeros((12, 12, 3)), np.full((12, 12, 3), 5.0)
    assert abs(M.mssim(black, white) - c1 / (255.0 ** 2 + c1)) < 1e-12


def test05_constant_offset_closed_form():
    # b = a + d leaves variance and covariance unchanged: the contrast-structure
    # term is exactly one and SSIM reduces to the luminance term, computed here
    # with an independent 2D 'valid' convolution for the local means.
    rng = np.random.default_rng(5)
    a = rng.integers(20, 200, (30, 30)).astype(np.float64)
    d = 30.0
    x = np.arange(-5, 6)
    g = np.exp(-x ** 2 / (2 * 1.5 ** 2))
    w2 = np.outer(g, g) / np.outer(g, g).sum()
    mu = signal.convolve2d(a, w2, mode="valid")
    c1 = (0.01 * 255) ** 2
    expect = (2 * mu * (mu + d) + c1) / (mu ** 2 + (mu + d) ** 2 + c1)
    assert np.allclose(M.ssim_map(a, a + d), expect, rtol=0, atol=1e-9)


def test06_tonemap_against_independent_srgb():
    # An independent statement of the sRGB curve and the BT.709 luma weights.
    vals = np.linspace(0, 1.2, 61)
    img = np.stack([vals, vals[::-1], np.full_like(vals, 0.25)], axis=-1)[None]

    def enc(v):
        v = min(max(v, 0.0), 1.0)
        return 12.92 * v if v <= 0.0031308 else 1.055 * v ** (1 / 2.4) - 0.055

    want = [round((0.2126 * enc(r) + 0.7152 * enc(g) + 0.0722 * enc(b)) * 255) for r, g, b in img[0]]
    got = M.tonemap_luma(img)[0].astype(int)
    # Python's round() is half-to-even like numpy's rint, so ties agree too.
    assert np.array_equal(got, np.array(want))
    # Exposure is a stop: +1 on half the radiance equals 0 on the full radiance.
    assert np.array_equal(M.tonemap_luma(img * 0.5, exposure=1.0), M.tonemap_luma(img))


def test07_bad_input_is_rejected():
    a = np.zeros((16, 16, 3))
    with pytest.raises(ValueError, match="shape"):
        M.mssim(a, np.zeros((16, 17, 3)))
    with pytest.raises(ValueError, match="11 x 11"):
        M.mssim(np.zeros((8, 16, 3)), np.zeros((8, 16, 3)))
    bad = a.copy()
    bad[3, 3, 1] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        M.mssim(a, bad)


def test08_more_noise_means_lower_mssim():
    rng = np.random.default_rng(8)
    yy, xx = np.mgrid[0:32, 0:32]
    img = 0.3 + 0.2 * np.sin(xx / 3.0)[..., None] * np.ones(3)
    scores = [M.mssim(img, np.clip(img + rng.normal(0, s, img.shape), 0, None)) for s in (0.005, 0.02, 0.08)]
    assert scores[0] > scores[1] > scores[2]
