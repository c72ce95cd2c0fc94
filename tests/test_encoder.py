"""The MLVQ encoder: backends agree, decoding keeps the thresholds' promise, every scheme decodes."""
import os

import numpy as np
import pytest

from btf_fixtures import synthetic_btf
from btfcore import colour
from btfcore import parameterization as param
from btfcore.codebooks import decode_at, decode_texels
from compressor.vq import EncoderSettings, compress, parse_scheme, parse_threshold, thresholds_for
from btfcore.errors import ConfigError
from btfcore.mlvq_format import quantize_mlvq
from compressor.ssim import vector_ssim
from compressor.vq.chroma import node_error


@pytest.fixture(scope="module")
def small():
    return synthetic_btf(4, 4, seed=1, repeats=3)


def _texel_ssim(ref_rgb, m, mode=None):
    """Vector SSIM (up to scale) of each decoded texel's luminance, its largest chroma error, texel scale error.

    Chroma is compared as stored (decode_at), not re-derived from clamped RGB; the error is the
    encoder's (``mode``, default: the one the file was made with, and its RMS ratio), computed here per
    texel by :func:`compressor.vq.chroma.node_error`.
    """
    t = m.metadata.get("thresholds", {})
    mode = mode or m.metadata.get("chroma_mode", "wrms")
    ratio = t["chroma_rms"] / t["chroma"] if mode == "bias" else 1.0
    g = np.meshgrid(*[np.arange(n) for n in param.GRID_SHAPE], indexing="ij")
    y1, c1 = decode_at(m, np.arange(m.n_texels).reshape(-1, 1, 1, 1, 1), *g)
    y1, c1 = y1.reshape(m.n_texels, -1), c1.reshape(m.n_texels, -1, 2)
    y0, c0 = colour.rgb_to_lum_chroma(ref_rgb.reshape(m.n_texels, -1, 3), m.colour_model)
    s = np.array([vector_ssim(y0[i:i + 1], y1[i:i + 1])[0, 0] for i in range(m.n_texels)])
    scale_err = np.abs(y1.sum(1) / y0.sum(1) - 1)
    return s, node_error(c0, y0, c1, mode, ratio).max(), scale_err


def _assert_same_codebooks(a, b, tol):
    assert a.codebook_sizes() == b.codebook_sizes()
    np.testing.assert_array_equal(a.texel_index, b.texel_index)
    np.testing.assert_array_equal(a.M, b.M)
    for lv in a.lum:
        np.testing.assert_array_equal(a.lum[lv].index, b.lum[lv].index)
        np.testing.assert_allclose(a.lum[lv].scale, b.lum[lv].scale, rtol=tol)
    for lv in a.upper:
        np.testing.assert_array_equal(a.upper[lv].index, b.upper[lv].index)
        np.testing.assert_allclose(a.upper[lv].scale, b.upper[lv].scale, rtol=tol)
    for lv in a.chroma:
        np.testing.assert_array_equal(a.chroma[lv].index, b.chroma[lv].index)
    np.testing.assert_allclose(a.lum_values, b.lum_values, rtol=tol)
    np.testing.assert_allclose(a.chroma_points, b.chroma_points, rtol=tol)
    np.testing.assert_allclose(a.texel_scale, b.texel_scale, rtol=tol)


@pytest.mark.parametrize("scheme", [1, 2, 3, 4])
def test01_every_scheme_decodes_within_thresholds(small, scheme):
    q = 0.9
    m = compress(small, EncoderSettings(scheme=scheme, quality=q), backend="numpy", progress=False)
    m.validate()
    t = thresholds_for(q)
    s, cerr, serr = _texel_ssim(small, m)
    # promise: every node's reconstruction has SSIM >= its level's threshold; the texel is level 4
    assert s.min() >= t[4] - 1e-6, s.min()
    assert cerr <= t["chroma"] + 1e-3          # float16 chroma points add <= 5e-4
    assert serr.max() < 0.02                    # 8-bit texel scale quantization (about 1.8 % per step)
    # repeated texels are shared whole
    assert m.texel_index[0] == m.texel_index[-1]
    assert m.metadata["backend"] == "numpy" and m.metadata["thresholds"]["4"] == t[4]
    # the reconstruction caches were built from quantized values: writing the file changes nothing
    np.testing.assert_allclose(decode_texels(quantize_mlvq(m)), decode_texels(m), rtol=1e-5, atol=1e-7)


@pytest.mark.parametrize("scheme", [2, 4])
def test01b_energy_bound_is_kept_per_texel(scheme):
    """Every texel's luminance keeps the energy bound (the walk checks each node at every level), and a
    tighter bound keeps more of the highlights' energy at more bytes."""
    from compressor.metrics import energy_error

    btf = synthetic_btf(4, 4, seed=3, repeats=2)
    y0, _ = colour.rgb_to_lum_chroma(btf.reshape(16, -1, 3), "ycbcr-ratio")
    out = {}
    for eb in (np.inf, 0.01):
        m = compress(btf, EncoderSettings(scheme=scheme, quality=0.7, thresholds={"energy": eb}), backend="numpy",
                     progress=False)
        g = np.meshgrid(*[np.arange(n) for n in param.GRID_SHAPE], indexing="ij")
        y1, _ = decode_at(m, np.arange(16).reshape(-1, 1, 1, 1, 1), *g)
        out[eb] = (np.abs(energy_error(y0, y1.reshape(16, -1))), m)
    e, m = out[0.01]
    # the bound, plus the 8-bit texel scale and log-quantized values that no threshold checks
    assert e.max() <= 0.01 + 2e-3, e.max()
    assert m.metadata["thresholds"]["energy"] == 0.01
    loose, mi = out[np.inf]
    assert loose.max() > e.max()
    assert sum(mi.codebook_sizes().values()) <= sum(m.codebook_sizes().values())


@pytest.mark.parametrize("scheme", [1, 2, 4])
def test02_opencl_builds_the_same_codebooks(small, scheme, cl_ctx):
    """Identical indices; floats within 1e-6 relative (in practice bit-identical)."""
    from compressor.vq.opencl_scorer import OpenCLScorer

    a = compress(small, EncoderSettings(scheme=scheme, quality=0.9, preselect=4), backend="numpy", progress=False)
    b = compress(small, EncoderSettings(scheme=scheme, quality=0.9, preselect=4),
                 backend=OpenCLScorer(cl_ctx, min_work=0), progress=False)
    assert a.metadata["backend"] == "numpy" and b.metadata["backend"] == "opencl"
    _assert_same_codebooks(a, b, 1e-6)


def test03_quality_trades_size(small):
    lo = compress(small, EncoderSettings(scheme=2, quality=0.7), backend="numpy", progress=False)
    hi = compress(small, EncoderSettings(scheme=2, quality=0.99), backend="numpy", progress=False)
    n_lo = sum(v for k, v in lo.codebook_sizes().items() if k != "texels")
    n_hi = sum(v for k, v in hi.codebook_sizes().items() if k != "texels")
    assert n_lo < n_hi
    s_lo, _, _ = _texel_ssim(small, lo)
    s_hi, _, _ = _texel_ssim(small, hi)
    assert s_hi.min() >= 0.99 - 1e-6 and s_lo.min() >= 0.7 - 1e-6


def test03b_texel_chroma_of_4d_shares_within_its_own_rms(small):
    """Two texels whose chroma differs by 3x the shift tolerance, RMS, without a shift.

    The second texel has the first's luminance with a ramp across the 16 view azimuths (so the
    texel-level pair book ``M`` cannot match) and its chroma plus an alternating offset.  Every chroma node below the texel may share
    (RMS allowance 4x the shift); the 4d scheme's texel-level chroma book ``C4`` may not (2x)
    unless ``chroma_rms_4`` is raised to the others' allowance.
    """
    model = colour.default_model(False)
    y, c = colour.rgb_to_lum_chroma(small[:1, :1], model)
    sign = np.where(np.arange(y.size).reshape(y.shape) % 2 == 0, 1.0, -1.0)[..., None]
    ramp = np.linspace(0.2, 1.8, y.shape[2]).reshape(1, 1, -1, 1, 1, 1)
    t = thresholds_for(0.9)
    c_b = c + 3.0 * t["chroma"] / np.sqrt(2.0) * sign
    data = np.concatenate([small[:1, :1], colour.lum_chroma_to_rgb(y * ramp, c_b, model).astype(np.float32)], axis=1)
    for over, c4 in (({}, 2), ({"chroma_rms_4": t["chroma_rms"]}, 1)):
        m = compress(data, EncoderSettings(scheme=4, quality=0.9, thresholds=over or None),
                     backend="numpy", progress=False)
        sizes = m.codebook_sizes()
        assert sizes["M"] == 2 and sizes["C4"] == c4 and sizes["C3"] < 2 * 8, (over, sizes)


def test04_exhaustive_and_preselected_keep_the_promise(small):
    ex = compress(small, EncoderSettings(scheme=2, quality=0.95, preselect=0), backend="numpy", progress=False)
    pre = compress(small, EncoderSettings(scheme=2, quality=0.95, preselect=2), backend="numpy", progress=False)
    for m in (ex, pre):
        assert _texel_ssim(small, m)[0].min() >= 0.95 - 1e-6


def test05_resume_equals_uninterrupted(small, tmp_path):
    data = np.concatenate([small, synthetic_btf(4, 4, seed=2)], axis=0)   # 32 texels = 2 batches
    full = compress(data, EncoderSettings(scheme=2), backend="numpy", progress=False)
    ck = tmp_path / "x.ckpt"
    with pytest.raises(KeyboardInterrupt):
        compress(data, EncoderSettings(scheme=2), backend="numpy", progress=False, checkpoint=str(ck), stop_after=16)
    assert ck.exists()
    res = compress(data, EncoderSettings(scheme=2), backend="numpy", progress=False, checkpoint=str(ck), resume=True)
    _assert_same_codebooks(full, res, 0)
    with pytest.raises(ConfigError, match="another input or other settings"):
        compress(data, EncoderSettings(scheme=2, quality=0.8),
                 backend="numpy", progress=False, checkpoint=str(ck), resume=True)
    with pytest.raises(ConfigError, match="another input or other settings"):   # same shape, other data
        compress(data * 0.5, EncoderSettings(scheme=2),
                 backend="numpy", progress=False, checkpoint=str(ck), resume=True)


def test06_options():
    assert thresholds_for(0.9)[4] == 0.9
    t = thresholds_for(0.9, {2: 0.5, "chroma": 0.1})
    assert t[2] == 0.5 and t["chroma"] == 0.1 and t[1] == t[3] == t[4] == 0.9
    # the chroma tolerance moves with the quality, within its bounds
    # (default error "bias": shift 0.06 (1 - q), RMS four times that; "wrms": 0.15 (1 - q))
    assert thresholds_for(0.9)["chroma"] == pytest.approx(0.006) and thresholds_for(0.8)["chroma"] == pytest.approx(0.012)
    assert thresholds_for(0.8)["chroma_rms"] == pytest.approx(0.048)
    assert thresholds_for(0.8, {"chroma": 0.01})["chroma_rms"] == pytest.approx(0.04)      # moves with the shift
    assert thresholds_for(0.8, {"chroma_rms": 0.1})["chroma_rms"] == 0.1
    # the texel-level chroma book of the 4d scheme: RMS twice the shift, not four times; overridable alone
    assert thresholds_for(0.8)["chroma_rms_4"] == pytest.approx(0.024)
    assert thresholds_for(0.8, {"chroma": 0.01})["chroma_rms_4"] == pytest.approx(0.02)
    t = thresholds_for(0.8, {"chroma_rms_4": 0.03, "chroma_rms_3": 0.05})
    assert (t["chroma_rms_4"], t["chroma_rms_3"], t["chroma_rms"]) == (0.03, 0.05, pytest.approx(0.048))
    assert parse_threshold("chroma_rms_4=0.02") == ("chroma_rms_4", 0.02)
    assert thresholds_for(0.9, chroma_mode="wrms")["chroma"] == pytest.approx(0.015)
    assert "chroma_rms" not in thresholds_for(0.9, chroma_mode="wrms")
    assert thresholds_for(1.0)["chroma"] == 0.002 and thresholds_for(0.1)["chroma"] == 0.05
    with pytest.raises(ConfigError, match="chroma_rms applies to --chroma-error bias only"):
        thresholds_for(0.9, {"chroma_rms": 0.1}, chroma_mode="wrms")
    assert parse_threshold("chroma_rms=0.03") == ("chroma_rms", 0.03)
    assert parse_threshold("chroma=0.01") == ("chroma", 0.01) and parse_threshold("3=0.9") == (3, 0.9)
    assert parse_scheme("3d") == 3
    for bad in (lambda: thresholds_for(1.5), lambda: parse_threshold("x"), lambda: parse_scheme("5d"),
                lambda: thresholds_for(0.9, {7: 1})):
        with pytest.raises(ConfigError):
            bad()
    with pytest.raises(ConfigError, match="resampled BTF"):
        compress(np.zeros((2, 2, 3)), EncoderSettings(), backend="numpy", progress=False)
    from btfcore.errors import BTFFormatError

    huge = synthetic_btf(1, 2, seed=3) * np.float32(1e9)        # luminance sums of about 1e12 > 2**40
    with pytest.raises(BTFFormatError, match=r"data: expected texels whose luminance sums to at most 2\*\*40"):
        compress(huge, EncoderSettings(), backend="numpy", progress=False)


def test07_best_keeps_the_smallest(small):
    from btfcore.sizes import size_report

    best = compress(small[:2], EncoderSettings(scheme="best", quality=0.9), backend="numpy", progress=False)
    sizes = best.metadata["schemes"]
    assert set(sizes) == {"1d", "2d", "3d", "4d"}
    assert size_report(best)["cr4_bytes"] == min(sizes.values())


def test08_hdr_uses_its_colour_model_and_keeps_the_promise():
    data = synthetic_btf(2, 4, seed=6, hdr=True)
    m = compress(data, EncoderSettings(scheme=2, quality=0.9), backend="numpy", progress=False, hdr=True)
    assert m.hdr and m.colour_model == "luv-ratio"
    s, cerr, serr = _texel_ssim(data, m)
    assert s.min() >= 0.9 - 1e-6 and cerr <= thresholds_for(0.9)["chroma"] + 1e-3
    assert serr.max() < 1e-3                    # 16-bit scales
    np.testing.assert_allclose(decode_texels(quantize_mlvq(m)), decode_texels(m), rtol=1e-5, atol=1e-6)


def test09_backends_agree_with_large_codebooks(cl_ctx):
    """Noisy data and strict low-level thresholds: thousands of P1 entries, preselection active."""
    from compressor.vq.opencl_scorer import OpenCLScorer

    data = synthetic_btf(1, 2, seed=9, repeats=0, noise=0.15)
    s = EncoderSettings(scheme=2, preselect=4, thresholds={1: 0.998, 2: 0.99, "chroma": 0.1})
    a = compress(data, s, backend="numpy", progress=False)
    b = compress(data, s, backend=OpenCLScorer(cl_ctx, min_work=0), progress=False)
    assert 200 < a.codebook_sizes()["P1"] < 2464          # some sharing, far from none or all
    _assert_same_codebooks(a, b, 1e-6)


def test10_auto_backend_picks_opencl_only_with_a_gpu(monkeypatch):
    from compressor import opencl_device
    from compressor.vq import auto_backend, make_scorer

    monkeypatch.delenv(opencl_device.ENV_VAR, raising=False)
    import pyopencl as cl

    has_gpu = any(d.type & cl.device_type.GPU for _, d in opencl_device.list_devices())
    assert auto_backend() == ("opencl" if has_gpu else "numpy")
    assert make_scorer("auto").name == auto_backend()
    monkeypatch.setenv(opencl_device.ENV_VAR, "cpu")
    assert auto_backend() == "opencl"


def test12_bands_merge_into_one_file(small):
    """--jobs: row bands encoded apart and merged decode texel by texel as each band alone."""
    from compressor.vq.bands import bands

    assert bands(5, 2) == [(0, 2), (2, 5)] and bands(1, 4) == [(0, 1)]
    m = compress(small, EncoderSettings(scheme=3, bands=2), backend="numpy", progress=False, jobs=2)
    m.validate()
    # the bands share the chroma noise measured on the whole input (it sets the RMS tolerance)
    noise = m.metadata["chroma_noise"]
    top = compress(small[:2], EncoderSettings(scheme=3), backend="numpy", progress=False, chroma_noise=noise)
    bottom = compress(small[2:], EncoderSettings(scheme=3), backend="numpy", progress=False, chroma_noise=noise)
    sizes = {k: v for k, v in m.codebook_sizes().items() if k != "texels"}
    assert sizes == {k: top.codebook_sizes()[k] + bottom.codebook_sizes()[k] for k in sizes}
    assert m.metadata["jobs"] == 2 and m.metadata["bands"] == 2 and len(m.metadata["band_time_s"]) == 2
    # more bands than processes: each band in a fresh process, the same merged file as one process per band
    m3 = compress(small, EncoderSettings(scheme=3, bands=2), backend="numpy", progress=False, jobs=1)
    _assert_same_codebooks(m, m3, 0)

    def shapes(x):  # decoded texels scaled to sum 1: the merged file requantizes texel scales jointly
        d = decode_texels(x).reshape(x.n_texels, -1)
        return d / d.sum(1, keepdims=True)

    np.testing.assert_allclose(shapes(m), np.concatenate([shapes(top), shapes(bottom)]), rtol=1e-5, atol=1e-9)
    assert _texel_ssim(small, m)[0].min() >= 0.9 - 1e-6


def test13_finished_bands_are_kept_for_resume(small, tmp_path):
    """A finished band is saved in place of its checkpoint; --resume loads it instead of encoding it again."""
    ck = str(tmp_path / "o.mlvq.ckpt")
    s = EncoderSettings(scheme=2, bands=2)
    kw = dict(backend="numpy", progress=False, jobs=1, checkpoint=ck, checkpoint_every=0)
    first = compress(small, s, **kw)
    left = sorted(os.listdir(tmp_path))
    assert left == ["o.mlvq.ckpt.part0.done", "o.mlvq.ckpt.part1.done"]  # the checkpoints with caches are gone
    again = compress(small, s, resume=True, **kw)
    _assert_same_codebooks(first, again, 0)
    # loaded, not encoded again: the bands' own timings come back unchanged
    assert again.metadata["band_time_s"] == first.metadata["band_time_s"]
    os.unlink(tmp_path / "o.mlvq.ckpt.part1.done")
    redone = compress(small, s, resume=True, **kw)
    _assert_same_codebooks(first, redone, 0)
    assert redone.metadata["band_time_s"][0] == first.metadata["band_time_s"][0]
    assert redone.metadata["band_time_s"][1] != first.metadata["band_time_s"][1]
    with pytest.raises(ConfigError, match="part0.done: this finished band was written for another input"):
        compress(small, s.replace(quality=0.8), resume=True, **kw)
    with pytest.raises(ConfigError, match="part0.done: this finished band was written for another input"):
        compress(small * 0.5, s, resume=True, **kw)   # same shape and settings, other data


def test14_damaged_band_or_checkpoint_is_a_clear_error(small, tmp_path):
    """A truncated saved band or checkpoint is refused naming the file, not a zipfile traceback."""
    from btfcore.errors import BTFFormatError

    ck = str(tmp_path / "o.mlvq.ckpt")
    s = EncoderSettings(scheme=2, bands=2)
    kw = dict(backend="numpy", progress=False, jobs=1, checkpoint=ck)
    compress(small, s, **kw)
    done = tmp_path / "o.mlvq.ckpt.part1.done"
    done.write_bytes(done.read_bytes()[:100])
    with pytest.raises(BTFFormatError, match="part1.done"):
        compress(small, s, resume=True, **kw)
    bad = tmp_path / "one.ckpt"
    bad.write_bytes(b"PK\x03\x04 not a whole zip file")
    with pytest.raises(BTFFormatError, match="one.ckpt"):
        compress(small[:1], EncoderSettings(scheme=2),
                 backend="numpy", progress=False, checkpoint=str(bad), resume=True)


def test15_memory_advice_closed_form():
    """The warning of mlvq compress: codebooks held at once against half the memory, and a band count that fits."""
    from compressor.vq.bands import CACHE_BYTES_PER_TEXEL as C
    from compressor.vq.bands import memory_advice

    gib24, gib2 = 24 * 2 ** 30, 2 * 2 ** 30
    assert memory_advice(256, 256, 1, None, gib24) is None        # one set at full size fits here (issue 14)
    # on a 2 GiB machine: 65,536 texels x 30 KB = 2.0 GB > 1 GiB -> 69 rows per band for 2 processes -> 4 bands
    msg = memory_advice(256, 256, 1, None, gib2)
    assert f"about {256 * 256 * C / 1e9:.1f} GB" in msg and "--jobs 2 --bands 4" in msg and "30 KB per texel" in msg
    rows = -(-256 // 4)
    assert 2 * 69 * 256 * C <= 0.5 * gib2 < 2 * 70 * 256 * C and rows <= 69
    assert memory_advice(256, 256, 2, 4, gib2) is None            # the suggestion itself fits
    assert memory_advice(256, 256, 2, 3, gib2) is not None        # 86 rows x 2 processes does not
    assert "--jobs 3" in memory_advice(256, 256, 3, 3, gib2)      # keeps the user's process count


@pytest.mark.parametrize("scheme", [2, 4])
def test16_one_or_two_threads_build_identical_codebooks(monkeypatch, scheme):
    """MLVQ_THREADS=2 (luminance and chroma subtrees side by side, split scoring calls) and MLVQ_THREADS=1
    build the same file to the last bit; noisy texels so that books fill and fallbacks happen."""
    data = synthetic_btf(2, 4, seed=5, repeats=2, noise=0.05)
    s = EncoderSettings(scheme=scheme, quality=0.9, preselect=8)
    out = {}
    for n in (1, 2):
        monkeypatch.setenv("MLVQ_THREADS", str(n))
        out[n] = compress(data, s, backend="numpy", progress=False)
    a, b = out[1], out[2]
    assert (a.metadata["threads"], b.metadata["threads"]) == (1, 2)
    assert 0 < a.codebook_sizes()["P1"] < 8 * param.N_GRID // 11     # shared, not one entry per node
    assert b.metadata["fallbacks"] == a.metadata["fallbacks"]
    _assert_same_codebooks(a, b, 0)
    np.testing.assert_array_equal(a.texel_scale, b.texel_scale)
