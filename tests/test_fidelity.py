"""The fidelity measures: the tensor's channel bias, energy error, highlight and shadow ratios, the darker
exposure, against closed forms; the close-up's size and tiling."""
import numpy as np
import pytest

from compressor.metrics import energy_error, tensor_errors
from compressor.evaluate import pipeline as P
from compressor.evaluate.demo import tiling


@pytest.fixture(scope="module")
def tensor():
    rng = np.random.default_rng(5)
    a = rng.gamma(0.6, 0.2, (2, 2, 16, 7, 11, 11, 3))       # peaked values, as a glossy BTF's
    return a


def test01_channel_bias_of_a_scaled_channel(tensor):
    b = tensor.copy()
    b[..., 0] *= 0.9
    b[..., 2] *= 1.05
    e = tensor_errors(tensor, b, hdr=False)
    np.testing.assert_allclose(e["channel_bias"], [-0.1, 0.0, 0.05], atol=1e-9)
    assert e["channel_bias_max"] == pytest.approx(-0.1)


def test02_energy_error_of_flattened_contrast(tensor):
    # each texel's values pulled halfway to their mean, the mean kept: the energy lost is
    # (1 - b) var(x) / E[x^2] of the mean-one luminance, b = 0.5 (closed form, per texel)
    from btfcore.colour import rgb_to_lum_chroma

    a = tensor.reshape(4, -1, 3)
    m = a.mean(axis=1, keepdims=True)
    b = m + 0.5 * (a - m)
    e = tensor_errors(a, b, hdr=False)
    y, _ = rgb_to_lum_chroma(a, "ycbcr-ratio")
    yb, _ = rgb_to_lum_chroma(b, "ycbcr-ratio")
    x = y / y.mean(1, keepdims=True)
    want = 0.5 * x.var(1) / (x ** 2).mean(1)
    # the colour model's luminance is linear, so the flattened RGB flattens luminance alike
    np.testing.assert_allclose(np.abs(energy_error(y, yb)), want, rtol=1e-6)  # float32 luminance
    assert e["energy_mean"] == pytest.approx(want.mean(), rel=1e-6)
    assert e["energy_max"] == pytest.approx(want.max(), rel=1e-6)
    assert e["peak_ratio"] < 0.8 and e["dark_ratio"] > 1.1          # highlights flattened, shadows lifted
    assert abs(e["channel_bias_max"]) > 0.05                        # brighter samples weigh more


def test03_exact_copy_and_the_darker_exposure(tensor):
    e = tensor_errors(tensor, tensor, hdr=False)
    assert e["energy_mean"] == 0 and e["peak_ratio"] == 1 and e["dark_ratio"] == 1
    assert e["de_mean_dark"] == 0 and e["channel_bias"] == [0.0, 0.0, 0.0]
    b = tensor * 0.97
    e = tensor_errors(tensor, b, hdr=False)
    # the second exposure is the first one moved two stops down (a second path: the exposure given)
    dark = tensor_errors(tensor, b, hdr=False, exposure=e["exposure"] - 2.0)
    assert e["de_mean_dark"] == pytest.approx(dark["de_mean"], rel=1e-12)
    # (luminance in float32: ratios to 1e-6)
    assert e["peak_ratio"] == pytest.approx(0.97, rel=1e-6) and e["energy_mean"] == pytest.approx(0.0, abs=1e-7)


@pytest.mark.parametrize("texels", [8, 32, 64, 256])
def test04_closeup_shows_a_texel_about_a_pixel(texels):
    res = P.closeup_resolution(texels)
    assert 128 <= res <= 384
    t = tiling("sphere", texels, res)
    # at the centre of the disc a texel spans 2 pi 0.432 res / (tile_u N) pixels (scenes/sphere.xml)
    px = 2 * np.pi * 0.432 * res / (t["tile_u"] * texels)
    assert 0.7 < px < 1.5, px
