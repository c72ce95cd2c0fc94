"""compressor.metrics: CIEDE2000 against the published test pairs, and the streamed tensor errors.

Independent expectations: the 34 pairs of Sharma, Wu and Dalal (2005), an
sRGB decoding curve written out here, closed forms (a scaled tensor has
relative RMS error equal to the scale change, vector SSIM 1 and chroma error
0), the result computed in one chunk against many, and the peak of Python's
allocation tracer while a memory-mapped container is streamed.
"""
from __future__ import annotations

import tracemalloc

import numpy as np
import pytest

from btfcore import codebooks, colour
from compressor import metrics
from btfcore.container import BTF, open_btf, save_btf

# Sharma, Wu and Dalal, "The CIEDE2000 color-difference formula: implementation
# notes, supplementary test data, and mathematical observations", Color Res.
# Appl. 30(1), 2005, Table 1: L1 a1 b1 L2 a2 b2 and the expected ΔE00.
SHARMA_2005 = [
    (50.0000, 2.6772, -79.7751, 50.0000, 0.0000, -82.7485, 2.0425),
    (50.0000, 3.1571, -77.2803, 50.0000, 0.0000, -82.7485, 2.8615),
    (50.0000, 2.8361, -74.0200, 50.0000, 0.0000, -82.7485, 3.4412),
    (50.0000, -1.3802, -84.2814, 50.0000, 0.0000, -82.7485, 1.0000),
    (50.0000, -1.1848, -84.8006, 50.0000, 0.0000, -82.7485, 1.0000),
    (50.0000, -0.9009, -85.5211, 50.0000, 0.0000, -82.7485, 1.0000),
    (50.0000, 0.0000, 0.0000, 50.0000, -1.0000, 2.0000, 2.3669),
    (50.0000, -1.0000, 2.0000, 50.0000, 0.0000, 0.0000, 2.3669),
    (50.0000, 2.4900, -0.0010, 50.0000, -2.4900, 0.0009, 7.1792),
    (50.0000, 2.4900, -0.0010, 50.0000, -2.4900, 0.0010, 7.1792),
    (50.0000, 2.4900, -0.0010, 50.0000, -2.4900, 0.0011, 7.2195),
    (50.0000, 2.4900, -0.0010, 50.0000, -2.4900, 0.0012, 7.2195),
    (50.0000, -0.0010, 2.4900, 50.0000, 0.0009, -2.4900, 4.8045),
    (50.0000, -0.0010, 2.4900, 50.0000, 0.0010, -2.4900, 4.8045),
    (50.0000, -0.0010, 2.4900, 50.0000, 0.0011, -2.4900, 4.7461),
    (50.0000, 2.5000, 0.0000, 50.0000, 0.0000, -2.5000, 4.3065),
    (50.0000, 2.5000, 0.0000, 73.0000, 25.0000, -18.0000, 27.1492),
    (50.0000, 2.5000, 0.0000, 61.0000, -5.0000, 29.0000, 22.8977),
    (50.0000, 2.5000, 0.0000, 56.0000, -27.0000, -3.0000, 31.9030),
    (50.0000, 2.5000, 0.0000, 58.0000, 24.0000, 15.0000, 19.4535),
    (50.0000, 2.5000, 0.0000, 50.0000, 3.1736, 0.5854, 1.0000),
    (50.0000, 2.5000, 0.0000, 50.0000, 3.2972, 0.0000, 1.0000),
    (50.0000, 2.5000, 0.0000, 50.0000, 1.8634, 0.5757, 1.0000),
    (50.0000, 2.5000, 0.0000, 50.0000, 3.2592, 0.3350, 1.0000),
    (60.2574, -34.0099, 36.2677, 60.4626, -34.1751, 39.4387, 1.2644),
    (63.0109, -31.0961, -5.8663, 62.8187, -29.7946, -4.0864, 1.2630),
    (61.2901, 3.7196, -5.3901, 61.4292, 2.2480, -4.9620, 1.8731),
    (35.0831, -44.1164, 3.7933, 35.0232, -40.0716, 1.5901, 1.8645),
    (22.7233, 20.0904, -46.6940, 23.0331, 14.9730, -42.5619, 2.0373),
    (36.4612, 47.8580, 18.3852, 36.2715, 50.5065, 21.2231, 1.4146),
    (90.8027, -2.0831, 1.4410, 91.1528, -1.6435, 0.0447, 1.4441),
    (90.9257, -0.5406, -0.9208, 88.6381, -0.8985, -0.7239, 1.5381),
    (6.7747, -0.2908, -2.4247, 5.8714, -0.0985, -2.2286, 0.6377),
    (2.0776, 0.0795, -1.1350, 0.9033, -0.0636, -0.5514, 0.9082),
]
#: The table gives four decimals.
SHARMA_TOL = 1e-4


def test01_ciede2000_reproduces_the_34_published_pairs():
    pairs = np.array(SHARMA_2005)
    assert len(pairs) == 34
    got = metrics.delta_e_lab(pairs[:, 0:3], pairs[:, 3:6])
    assert np.abs(got - pairs[:, 6]).max() < SHARMA_TOL
    # symmetric, as the formula is (the published pairs 7 and 8 are one pair both ways)
    assert np.allclose(metrics.delta_e_lab(pairs[:, 3:6], pairs[:, 0:3]), got, rtol=0, atol=1e-12)


def _srgb_decode(v):
    # IEC 61966-2-1, written out independently of btfcore.colour.
    v = np.asarray(v, dtype=np.float64)
    return np.where(v <= 0.04045, v / 12.92, ((v + 0.055) / 1.055) ** 2.4)


def test02_render_measure_reproduces_the_pairs_inside_the_srgb_gamut():
    # Each pair becomes two pixels of linear RGB images; delta_e_map (tone map
    # at exposure 0, rgb2lab, CIEDE2000) must give the published value.
    from skimage.color import lab2rgb, rgb2lab

    pairs = np.array(SHARMA_2005)
    lab1, lab2 = pairs[:, 0:3], pairs[:, 3:6]
    srgb1, srgb2 = lab2rgb(lab1[None])[0], lab2rgb(lab2[None])[0]
    inside = ((np.abs(rgb2lab(srgb1[None])[0] - lab1).max(-1) < 1e-6)
              & (np.abs(rgb2lab(srgb2[None])[0] - lab2).max(-1) < 1e-6))
    # Pairs 9-15 sit on the hue discontinuity on purpose (a* or b* of +-0.001):
    # a round-off of 1e-5 in any RGB round trip flips their branch.
    ab = np.abs(pairs[:, [1, 2, 4, 5]])
    inside &= ~((ab > 0) & (ab < 0.01)).any(-1)
    assert inside.sum() >= 18  # most other pairs are displayable colours (the blues of 1-6 are not)
    a = _srgb_decode(srgb1[inside])[None]
    b = _srgb_decode(srgb2[inside])[None]
    de = metrics.delta_e_map(a, b, exposure=0.0)[0]
    assert np.abs(de - pairs[inside, 6]).max() < SHARMA_TOL
    s = metrics.delta_e(a, b)
    assert s["mean"] == pytest.approx(pairs[inside, 6].mean(), abs=SHARMA_TOL)
    assert s["p95"] == pytest.approx(np.percentile(pairs[inside, 6], 95), abs=SHARMA_TOL)
    # exposure is a stop on both images alike
    assert np.allclose(metrics.delta_e_map(a / 4, b / 4, exposure=2.0)[0], de, atol=1e-9)


def test03_mask_selects_the_object_pixels():
    rng = np.random.default_rng(3)
    a = rng.random((20, 30, 3)) * 0.5
    b = a.copy()
    b[:, 15:] *= np.array([1.0, 1.0, 0.5])  # right half: blue halved (a visible shift)
    mask = np.zeros((20, 30), bool)
    mask[:, :15] = True
    assert metrics.delta_e(a, b, mask=mask) == {"mean": 0.0, "p95": 0.0, "pixels": 300}
    right = metrics.delta_e(a, b, mask=~mask)
    whole = metrics.delta_e(a, b)
    assert right["mean"] > 3.0 and whole["mean"] == pytest.approx(right["mean"] / 2)
    with pytest.raises(ValueError, match="no pixel"):
        metrics.delta_e(a, b, mask=np.zeros((20, 30), bool))
    with pytest.raises(ValueError, match="shape"):
        metrics.delta_e(a, b, mask=mask[:, :10])
    with pytest.raises(ValueError, match="shape"):
        metrics.delta_e_map(a, b[:, :10])


# ----------------------------------------------------------------- tensors
def _tensor(h=2, w=3, seed=0):
    """A smooth, coloured resampled tensor (H, W, 16, 7, 11, 11, 3) float32 with per-texel tints."""
    rng = np.random.default_rng(seed)
    g = np.meshgrid(*[np.linspace(0, 1, n) for n in (16, 7, 11, 11)], indexing="ij")
    lobe = 0.05 + 0.6 * np.exp(-((g[2] - 0.3) ** 2 + (g[3] - 0.5) ** 2) / 0.05) * (1 - 0.5 * g[1])
    tint = rng.uniform(0.4, 1.0, (h, w, 3))
    return (lobe[None, None, ..., None] * tint[:, :, None, None, None, None, :]).astype(np.float32)


def test04_identical_tensors_have_no_error():
    a = _tensor()
    e = metrics.tensor_errors(a, a.copy(), hdr=False, de_stride=1)
    assert e["rel_rmse"] == 0.0 and e["rmse"] == 0.0 and e["max_abs"] == 0.0
    assert e["ssim_mean"] == 1.0 and e["ssim_min"] == 1.0
    assert e["de_mean"] == 0.0 and e["chroma_de_mean"] == 0.0 and e["chroma_de_p95"] == 0.0
    assert e["de_samples"] == 6 * metrics._tensor.SAMPLES and e["n_texels"] == 6
    assert set(e) == set(metrics.TENSOR_KEYS)


def test05_a_scale_error_is_luminance_only():
    # b = 1.25 a: relative RMS exactly 0.25, vector SSIM 1 (it factors scale
    # out), chroma error 0 (the decoded sample is rescaled to the original's
    # luminance), while the whole ΔE sees the brighter display.
    a = _tensor(seed=1)
    e = metrics.tensor_errors(a, a * np.float32(1.25), hdr=False, exposure=0.0, de_stride=1)
    assert e["rel_rmse"] == pytest.approx(0.25, rel=1e-6)
    assert e["ssim_min"] == pytest.approx(1.0, abs=1e-9)
    assert e["chroma_de_mean"] < 1e-6 and e["de_mean"] > 2.0


def test06_a_chroma_shift_is_seen_by_the_chroma_error_only():
    # The material's chroma replaced by its mean (luminance kept): luminance
    # SSIM stays 1, the chroma error is large: what a luma-only metric misses.
    a = _tensor(seed=2)
    y, c = colour.rgb_to_lum_chroma(a, "ycbcr-ratio")
    flat = colour.lum_chroma_to_rgb(y, np.broadcast_to(c.reshape(-1, 2).mean(0), c.shape), "ycbcr-ratio")
    e = metrics.tensor_errors(a, flat, hdr=False, de_stride=1)
    assert e["ssim_min"] > 0.9999
    assert e["chroma_de_mean"] > 5.0 and e["chroma_de_p95"] > e["chroma_de_mean"]
    # ... and the same figure from the 1/16 subset the default uses
    e16 = metrics.tensor_errors(a, flat, hdr=False)
    assert e16["de_samples"] == e["de_samples"] // 16
    assert e16["chroma_de_mean"] == pytest.approx(e["chroma_de_mean"], rel=0.05)


def test07_chunking_does_not_change_the_result():
    a = _tensor(h=3, w=3, seed=4)
    b = (a * np.random.default_rng(5).uniform(0.8, 1.2, a.shape)).astype(np.float32)
    whole = metrics.tensor_errors(a, b, hdr=True, chunk=1000, de_stride=3)
    for chunk in (1, 4):
        part = metrics.tensor_errors(a, b, hdr=True, chunk=chunk, de_stride=3)
        for k, v in whole.items():
            assert part[k] == (pytest.approx(v, rel=1e-12) if isinstance(v, (float, list)) else v), k
    assert whole["colour_model"] == "luv-ratio"
    # the worst texel is the one whose own SSIM is lowest
    from compressor.ssim import vector_ssim

    ya = colour.rgb_to_lum_chroma(a.reshape(9, -1, 3), "luv-ratio")[0]
    yb = colour.rgb_to_lum_chroma(b.reshape(9, -1, 3), "luv-ratio")[0]
    s = [vector_ssim(ya[i:i + 1], yb[i:i + 1])[0, 0] for i in range(9)]
    assert whole["ssim_min_texel"] == int(np.argmin(s)) and whole["ssim_min"] == pytest.approx(min(s))
    assert whole["ssim_mean"] == pytest.approx(np.mean(s))


def test08_an_mlvq_is_decoded_chunk_by_chunk():
    a = _tensor(seed=6)
    m = codebooks.build_exact(a.reshape(6, -1, 3), 2, 3, scheme=2, hdr=False)
    from_m = metrics.tensor_errors(a, m, chunk=4)
    from_rgb = metrics.tensor_errors(a, codebooks.decode_texels(m).reshape(a.shape), hdr=False, chunk=4)
    assert from_m == from_rgb
    assert from_m["rel_rmse"] < 1e-5 and from_m["colour_model"] == m.colour_model
    with pytest.raises(ValueError, match="texels"):
        metrics.tensor_errors(a[:1], m)
    with pytest.raises(ValueError, match="resampled"):
        metrics.tensor_errors(a.reshape(-1, 3)[:100], a.reshape(-1, 3)[:100], hdr=False)
    with pytest.raises(ValueError, match="hdr"):
        metrics.tensor_errors(a, a)


def _peak_bytes(path, **kw):
    ref, dec = open_btf(path), open_btf(path)
    assert isinstance(ref.data, np.memmap)
    tracemalloc.start()
    try:
        e = metrics.tensor_errors(ref, dec, **kw)
        return tracemalloc.get_traced_memory()[1], e
    finally:
        tracemalloc.stop()


def test09_a_memory_mapped_container_is_streamed_in_bounded_memory(tmp_path):
    # 64 and 256 texels (the larger is 42 MB as float32, 83 MB as float64)
    # read in chunks of 8: the allocations do not grow with the tensor.
    peaks = []
    for side in (8, 16):
        a = np.broadcast_to(_tensor(h=1, w=1, seed=7), (side, side, 16, 7, 11, 11, 3))
        path = tmp_path / f"t{side}.resampled.btfc"
        save_btf(path, BTF(data=np.ascontiguousarray(a), kind="resampled", hdr=False))
        peak, e = _peak_bytes(path, chunk=8, de_stride=64)
        assert e["rel_rmse"] == 0.0 and e["n_texels"] == side * side
        peaks.append(peak)
    assert peaks[1] < 1.2 * peaks[0] and peaks[1] < 0.5 * a.size * 8, f"peaks {peaks} bytes"


def test10_mlvq_info_against_prints_the_tensor_errors(tmp_path, capsys):
    # The checked-in 4 x 4 wool file against its own decoded tensor (so every
    # error is zero but the float16 storage of the container) and against a
    # copy with blue halved (a chroma error; luminance SSIM barely moves).
    import json

    from compressor import cli
    from btfcore import mlvq_format

    f = "tests/data/regression_wool.mlvq"
    m = mlvq_format.read_mlvq(f)
    rgb = codebooks.decode_texels(m).reshape(m.height, m.width, 16, 7, 11, 11, 3)
    same, blue = tmp_path / "same.btfc", tmp_path / "blue.btfc"
    save_btf(same, BTF(data=rgb, kind="resampled", hdr=m.hdr))
    save_btf(blue, BTF(data=rgb * np.array([1, 1, 0.5], np.float32), kind="resampled", hdr=m.hdr))
    assert cli.main(["info", f, "--against", str(same), "--no-progress"]) == 0
    text = capsys.readouterr().out
    assert "relative RMS of RGB      0.0000" in text and "mean 1.0000, worst 1.0000" in text
    assert cli.main(["info", f, "--against", str(blue), "--json", "--no-progress"]) == 0
    e = json.loads(capsys.readouterr().out)["tensor_errors"]
    assert e == metrics.tensor_errors(open_btf(blue), m)
    assert e["chroma_de_mean"] > 5.0 and e["ssim_mean"] > 0.99
    # wrong inputs: one line naming the file, exit status 2
    assert cli.main(["info", str(same), "--against", str(same), "--no-range"]) == 2
    assert "not a .mlvq file" in capsys.readouterr().err
    small = tmp_path / "small.btfc"
    save_btf(small, BTF(data=rgb[:2], kind="resampled", hdr=m.hdr))
    assert cli.main(["info", f, "--against", str(small)]) == 2
    assert "2 x 4 texels, but" in capsys.readouterr().err
