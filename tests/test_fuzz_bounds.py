"""Value bounds of the ``.mlvq`` format (issue 18): no file that loads decodes to Inf or NaN.

The reader refuses every file from which a decoder could compute a value
beyond float32 (:func:`btfcore.mlvq_format.check_bounds`; the argument is
in docs/format.md, "Value bounds").  Here:

* the case the header fuzzer found (texel quantizer ``hi = 1e308``, finite in
  JSON, beyond float32) and its neighbours just past each bound are refused,
  naming the file and the field;
* the most extreme file the bounds allow (every texel scale at 2**40, every
  entry scale and level-1 value 1, chroma points at the corners of the colour
  model's box) is written and read back, decoded by the numpy decoder without
  a floating-point warning, and reaches exactly the stated bound
  ``rgb_gain_bound(model) * 2**40`` (so the bound is tight, not a guess);
* the ``btf`` plugin loads it in scalar_rgb and llvm_ad_rgb, and its eval, pdf,
  sample weights and a small render are finite, eval equal to the numpy decoder.
"""
from __future__ import annotations

import numpy as np
import pytest

from btfcore import codebooks as cbk
from btfcore import colour
from btfcore import mlvq_format as mf
from btfcore.errors import BTFFormatError
from mlvq_samples import extreme_mlvq, join_file, patch_section, random_mlvq, section_bytes, split_file

T_MAX = mf.TEXEL_SCALE_MAX


@pytest.fixture(scope="module")
def extreme_files(tmp_path_factory):
    d = tmp_path_factory.mktemp("extreme")
    out = {}
    for scheme in (1, 2, 3, 4):
        for hdr in (False, True):
            p = d / f"extreme-{scheme}d-{'hdr' if hdr else 'ldr'}.mlvq"
            mf.write_mlvq(p, extreme_mlvq(scheme, hdr))
            out[scheme, hdr] = p
    return out


def _resigned(blob, edit):
    fields, h, body = split_file(blob)
    edit(h)
    return join_file(fields, h, body)


def _refused(tmp_path, blob, field):
    p = tmp_path / "bad.mlvq"
    p.write_bytes(blob)
    with pytest.raises(BTFFormatError) as e:
        mf.read_mlvq(p)
    assert e.value.path == str(p) and e.value.field == field, str(e.value)
    return str(e.value)


# ------------------------------------------------------------------ refused
def test01_the_1e308_case_is_refused_naming_the_field(tmp_path):
    """The fuzzer's find: texel quantizer hi = 1e308 behind a re-signed header CRC."""
    p = tmp_path / "good.mlvq"
    mf.write_mlvq(p, random_mlvq(1, 2, False, height=2, width=2))
    blob = p.read_bytes()
    msg = _refused(tmp_path, _resigned(blob, lambda h: h["quantizers"]["texel"].update(hi=1e308)),
                   "header.quantizers.texel.hi")
    assert "1e+308" in msg and "2**40" in msg
    # The edge: 2**40 itself loads, the next double above it does not.
    at = _resigned(blob, lambda h: h["quantizers"]["texel"].update(hi=T_MAX))
    (tmp_path / "at.mlvq").write_bytes(at)
    assert float(mf.read_mlvq(tmp_path / "at.mlvq").texel_scale.max()) <= T_MAX
    _refused(tmp_path, _resigned(blob, lambda h: h["quantizers"]["texel"].update(hi=float(np.nextafter(T_MAX, 2 * T_MAX)))),
             "header.quantizers.texel.hi")


@pytest.mark.parametrize("hdr", [False, True])
def test02_chroma_outside_the_model_range_is_refused(tmp_path, hdr):
    p = tmp_path / "good.mlvq"
    mf.write_mlvq(p, random_mlvq(2, 3, hdr, height=2, width=2))
    blob = p.read_bytes()
    (a0, a1), (b0, b1) = colour.chroma_range(colour.default_model(hdr))
    pts = np.frombuffer(section_bytes(blob, "C0.points"), dtype="<f2").copy()
    for j, edge, outwards in ((0, a1, np.inf), (1, b0, -np.inf)):
        beyond = np.nextafter(np.float16(edge), np.float16(outwards))  # one float16 step outside the box
        bad = pts.copy()
        bad[j] = beyond
        msg = _refused(tmp_path, patch_section(blob, "C0.points", bad.astype("<f2").tobytes()), "C0.points")
        assert f"coordinate {j + 1} of point 0" in msg
    for bad_value in (np.inf, np.nan, 65504.0):
        bad = pts.copy()
        bad[1] = bad_value
        _refused(tmp_path, patch_section(blob, "C0.points", bad.astype("<f2").tobytes()), "C0.points")


def test03_writer_refuses_what_the_reader_would(tmp_path):
    """No file is written that the reader refuses: a texel scale beyond 2**40, a scale above 1, chroma out of range."""
    for edit, field in ((lambda m: m.texel_scale.__setitem__(0, np.float32(2 * T_MAX)), "texels.scale"),
                        (lambda m: m.upper[4].scale.__setitem__((0, 0), 1.5), "U4.scale"),
                        (lambda m: m.lum_values.__setitem__((0, 0), 2.0), "P1.values"),
                        (lambda m: m.chroma_points.__setitem__((0, 0), 9.0), "C0.points")):
        m = random_mlvq(3, 2, False, height=2, width=2)
        edit(m)
        with pytest.raises(BTFFormatError) as e:
            mf.write_mlvq(tmp_path / "m.mlvq", m)
        assert e.value.field == field
    assert list(tmp_path.iterdir()) == []


# ------------------------------------------------------------------ the extreme file
@pytest.mark.parametrize("scheme", [1, 2, 3, 4])
@pytest.mark.parametrize("hdr", [False, True], ids=["ycbcr-ratio", "luv-ratio"])
def test04_extreme_file_decodes_finite_and_reaches_the_bound(extreme_files, scheme, hdr):
    m = mf.read_mlvq(extreme_files[scheme, hdr])
    assert float(m.texel_scale.max()) == T_MAX and float(m.lum_values.min()) == 1.0
    with np.errstate(all="raise"):  # an overflow anywhere in the chain would raise here
        rgb = cbk.decode_texels(m)
    assert np.all(np.isfinite(rgb))
    bound = colour.rgb_gain_bound(m.colour_model) * T_MAX
    assert rgb.max() <= bound * (1 + 1e-6)
    assert rgb.max() >= bound * (1 - 1e-6)   # attained: the bound is the real maximum
    # each texel is one colour: the decoded tensor is constant per texel
    assert np.all(rgb.max(axis=(1, 2, 3, 4)) == rgb.min(axis=(1, 2, 3, 4)))


def test05_bound_figures():
    """The figures docs/format.md quotes, and the float32 headroom along the longest chain."""
    k = {mod: colour.rgb_gain_bound(mod) for mod in colour.MODELS}
    assert 9.6 < k["ycbcr-ratio"] < 9.7 and 20.9 < k["luv-ratio"] < 21.1
    f32 = float(np.finfo(np.float32).max)
    chain = T_MAX * mf.ENTRY_MAX ** 4                 # texel scale x 3 scales x level-1 value
    assert max(k.values()) < 64
    assert 64 * chain < f32 / 2 ** 80                 # decoded RGB and the colour conversion's terms (< 64 y)
    assert 21 * chain ** 2 < f32 / 2 ** 43            # the sampler's a^2 + 2 (b - a) r


def _directions(rng, n):
    wi = rng.normal(size=(n, 3))
    wo = rng.normal(size=(n, 3))
    wi[:, 2], wo[:, 2] = np.abs(wi[:, 2]) + 0.05, np.abs(wo[:, 2]) + 0.05
    return wi / np.linalg.norm(wi, axis=1, keepdims=True), wo / np.linalg.norm(wo, axis=1, keepdims=True)


@pytest.mark.parametrize("hdr", [False, True], ids=["ycbcr-ratio", "luv-ratio"])
def test06_plugin_evaluates_samples_and_renders_the_extreme_file_finite(variant, extreme_files, hdr):
    import drjit as dr
    import mitsuba as mi

    import mitsuba_btf  # noqa: F401  (registers btf)
    from mitsuba_btf import batch, scene_render

    p = extreme_files[2, hdr]
    m = mf.read_mlvq(p)
    bsdf = mi.load_dict({"type": "btf", "filename": str(p)})
    rng = np.random.default_rng(4)
    n = 16 if variant.startswith("scalar") else 256
    tex = np.arange(n) % m.n_texels            # every texel (every chroma corner) several times
    uv = batch.texel_centres(tex, m.height, m.width)
    wi, wo = _directions(rng, n)
    value = batch.eval_batch(bsdf, uv, wi, wo)
    pdf = batch.pdf_batch(bsdf, uv, wi, wo)
    assert np.all(np.isfinite(value)) and np.all(np.isfinite(pdf)) and np.all(pdf > 0)
    # every texel is one colour, so eval equals the numpy decoder's value of that texel anywhere
    want = cbk.decode_texels(m, tex)[:, 0, 0, 0, 0].astype(np.float64)
    np.testing.assert_allclose(value, want, rtol=1e-5)
    assert value.max() >= colour.rgb_gain_bound(m.colour_model) * T_MAX * (1 - 1e-5)  # the bound, reached

    # sample(): the weight value / pdf of the sampled direction
    ctx = mi.BSDFContext()
    if variant.startswith("scalar"):
        weights = []
        for k in range(n):
            si = mi.SurfaceInteraction3f()
            si.uv, si.wi = mi.Point2f(*map(float, uv[k])), mi.Vector3f(*map(float, wi[k]))
            bs, w = bsdf.sample(ctx, si, float(rng.random()), mi.Point2f(*map(float, rng.random(2))))
            weights.append(np.array(w, dtype=np.float64).reshape(3))
            assert np.isfinite(float(bs.pdf))
        weights = np.array(weights)
    else:
        si = dr.zeros(mi.SurfaceInteraction3f, n)
        si.uv = mi.Point2f(mi.Float(uv[:, 0].astype(np.float32)), mi.Float(uv[:, 1].astype(np.float32)))
        si.wi = mi.Vector3f(*(mi.Float(wi[:, j].astype(np.float32)) for j in range(3)))
        bs, w = bsdf.sample(ctx, si, mi.Float(rng.random(n).astype(np.float32)),
                            mi.Point2f(*(mi.Float(rng.random(n).astype(np.float32)) for _ in range(2))))
        weights = np.stack([np.array(w[j], dtype=np.float64) for j in range(3)], axis=-1)
        assert np.all(np.isfinite(np.array(bs.pdf)))
    assert np.all(np.isfinite(weights)) and weights.max() > 0

    img = scene_render.render("sphere", p, light="point", spp=2, resolution=(8, 8), variant=variant, progress=False)
    assert np.all(np.isfinite(img)) and img.max() > 0
