"""The colour model: numpy round trip, and the OpenCL kernel (kernels/colour.cl) equal to numpy."""
import numpy as np
import pytest

from btfcore import colour


def _rgb(n=4000, seed=0, hdr=False):
    rng = np.random.default_rng(seed)
    rgb = rng.uniform(0, 1, (n, 3)).astype(np.float32)
    if hdr:
        rgb *= np.exp(rng.uniform(-8, 8, (n, 1))).astype(np.float32)
    rgb[:5] = 0.0                                       # black: neutral chroma
    rgb[5] = (1.0, 0.0, 0.0)
    rgb[6] = (-0.1, 0.5, 0.2)                            # negative input is clamped
    return rgb


@pytest.mark.parametrize("model,hdr", [("ycbcr-ratio", False), ("luv-ratio", True)])
def test01_round_trip(model, hdr):
    rgb = np.maximum(_rgb(hdr=hdr), 0)
    y, c = colour.rgb_to_lum_chroma(rgb, model)
    back = colour.lum_chroma_to_rgb(y, c, model)
    np.testing.assert_allclose(back, rgb, rtol=2e-4, atol=1e-6 * max(1.0, float(rgb.max())))
    np.testing.assert_array_equal(c[:5], np.broadcast_to(np.float32(colour.NEUTRAL[model]), (5, 2)))


@pytest.mark.parametrize("model,hdr", [("ycbcr-ratio", False), ("luv-ratio", True)])
def test02_opencl_kernel_equals_numpy(cl_ctx, model, hdr):
    from compressor.vq.opencl_scorer import OpenCLScorer

    core = OpenCLScorer(cl_ctx, min_work=0)
    rgb = _rgb(seed=1, hdr=hdr).reshape(40, 100, 3)
    y0, c0 = colour.rgb_to_lum_chroma(rgb, model)
    y1, c1 = core.colour(rgb, model)
    assert y1.shape == y0.shape and c1.shape == c0.shape
    # same operation order, contraction off, correctly rounded division: identical bits on PoCL;
    # allow 1 ulp for devices that round division differently
    np.testing.assert_array_max_ulp(y1, y0, maxulp=1)
    np.testing.assert_allclose(c1, c0, rtol=3e-7, atol=1e-7)


def test03_unknown_model():
    with pytest.raises(ValueError, match="unknown colour model"):
        colour.rgb_to_lum_chroma(np.ones((1, 3)), "hsv")
