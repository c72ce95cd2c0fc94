"""Stochastic filtering of the ``btf`` plugin (``stochastic = texels | texels+view``).

The expectations do not use :mod:`mitsuba_btf.filtering`'s draw; they compare
against the exact filter (``stochastic = none``), which
``tests/test_plugin_filter.py`` checks against numpy:

* the mean of ``eval`` over many interactions (a different hit point per lane,
  so a different draw) is the exact filter's value, within 5 standard errors,
  on a lookup that blends eight taps of two mip levels;
* at one interaction ``sample``, ``pdf`` and ``eval`` read the same draw:
  ``bs.pdf == pdf()`` and the weight is ``eval / pdf``, every lane its own draw;
* Mitsuba's chi-square test of ``sample`` against ``pdf`` at fixed
  interactions.  What it can check: that, given the draw (a fixed
  interaction gives the same texel and view corner in every lane), the
  sampler draws from the density ``pdf`` reports and ``eval`` is positive
  wherever it samples (the adapter drops zero-weight samples).  What it
  cannot check: that the draw itself has the filter's probabilities, or that
  the average over draws is the exact lobe; the first test and the renders
  below check that;
* real renders: the root-mean-square difference between a stochastic render
  at ``N`` spp and a converged exact render falls as ``1 / sqrt(N)`` (a
  log-log slope within ``SLOPE``), and the image mean of the difference at
  the highest ``N`` is within 4 standard errors of zero (no bias).
"""
from __future__ import annotations

import numpy as np
import pytest

from btfcore import codebooks, mip
from btfcore import parameterization as param
from plugin_variants import JIT_VARIANT

MODES = ("texels", "texels+view")
#: Allowed log-log slope of the render error against spp (1/sqrt(spp) is -0.5).
SLOPE = (-0.62, -0.38)


def _mi():
    import mitsuba as mi

    mi.set_variant(JIT_VARIANT)
    import mitsuba_btf  # noqa: F401

    return mi


def _source(kind, seed=4, size=4):
    """An analytic material with mip levels: exact MLVQ codebooks (scheme 2) or the tensor with its pyramid."""
    import mitsuba_btf
    from mitsuba_btf import batch

    btf = batch.analytic_btf(size, size, seed=seed, exponent=12.0)
    if kind == "resampled":
        return mitsuba_btf.memory_source(btf, mipmap=True)
    stacked, sizes, pos = mip.stack(btf.data)
    return mitsuba_btf.memory_source(mip.split(codebooks.build_exact(stacked, 1, stacked.shape[0], 2), sizes, pos))


def _interactions(b, n, wi, uv, lod, points):
    """``n`` interactions on a unit plane at distance 1, footprint ``2**lod`` texels, hit points ``points (n, 3)``."""
    import drjit as dr
    import mitsuba as mi

    from mitsuba_btf import batch

    b.set_pixel_footprint(2.0 ** lod * wi[2] / b.host.width)
    si = dr.zeros(mi.SurfaceInteraction3f, n)
    si.wi = mi.Vector3f(*map(float, wi))
    si.uv = mi.Point2f(*map(float, uv))
    batch._plane(si, 1.0, 1.0)
    si.p = mi.Point3f(*(mi.Float(np.ascontiguousarray(points[:, k], dtype=np.float32)) for k in range(3)))
    return si


def _np3(v):
    return np.stack([np.array(v[k], dtype=np.float64) for k in range(3)], -1)


WI = np.stack(param.spherical_to_local(np.radians(35.0), np.radians(70.0)), -1)
WO = np.stack(param.spherical_to_local(np.radians(50.0), np.radians(230.0)), -1)


@pytest.mark.parametrize("kind", ["mlvq", "resampled"])
@pytest.mark.parametrize("mode", MODES)
def test01_the_mean_over_draws_is_the_exact_filter(kind, mode):
    mi = _mi()
    n = 200_000
    fn = _source(kind)
    exact = mi.load_dict({"type": "btf", "filename": fn, "stochastic": "none"})
    b = mi.load_dict({"type": "btf", "filename": fn, "stochastic": mode})
    rng = np.random.default_rng(1)
    uv = [0.41, 0.13]  # between texel centres, lod 0.6: 8 taps of levels 0 and 1
    si = _interactions(b, n, WI, uv, 0.6, rng.random((n, 3)))
    wo = mi.Vector3f(*map(float, WO))
    v = _np3(b.eval(mi.BSDFContext(), si, wo))
    want = _np3(exact.eval(mi.BSDFContext(), _interactions(exact, 1, WI, uv, 0.6, np.zeros((1, 3))), wo))[0]
    se = v.std(axis=0) / np.sqrt(n)
    assert np.all(np.abs(v.mean(axis=0) - want) < 5 * se + 1e-7), (v.mean(axis=0), want, se)
    # The draws really vary: 8 taps (x 2 or 4 view corners) give distinct values, none of them almost always.
    values, counts = np.unique(v[:, 0].round(7), return_counts=True)
    assert len(values) >= 6 and counts.max() < 0.6 * n, (values, counts)


@pytest.mark.parametrize("mode", MODES)
def test02_sample_pdf_and_eval_read_the_same_draw(mode):
    import drjit as dr

    mi = _mi()
    n = 8192
    b = mi.load_dict({"type": "btf", "filename": _source("mlvq", seed=5), "stochastic": mode})
    rng = np.random.default_rng(6)
    si = _interactions(b, n, WI, [0.41, 0.13], 1.3, rng.random((n, 3)))
    bs, weight = b.sample(mi.BSDFContext(), si, mi.Float(rng.random(n)), mi.Point2f(rng.random((2, n))))
    dr.eval(bs, weight)
    value, pdf_ep = b.eval_pdf(mi.BSDFContext(), si, bs.wo)
    pdf = np.array(b.pdf(mi.BSDFContext(), si, bs.wo))
    value = _np3(value)
    np.testing.assert_allclose(np.array(bs.pdf), pdf, rtol=1e-4, atol=1e-6)
    np.testing.assert_allclose(np.array(pdf_ep), pdf, rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(_np3(b.eval(mi.BSDFContext(), si, bs.wo)), value, rtol=1e-5, atol=1e-7)
    ok = pdf > 1e-3
    assert ok.mean() > 0.9
    np.testing.assert_allclose(_np3(weight)[ok], value[ok] / pdf[ok, None], rtol=1e-4, atol=1e-5)


def _adapter(props, wi, uv, lod, point):
    """Mitsuba's BSDFAdapter with a plane's geometry (two mip levels read) and a fixed hit point (one draw)."""
    import drjit as dr
    import mitsuba as mi

    def make(n):
        b = mi.load_dict(props)
        return b, _interactions(b, n, wi, uv, lod, np.repeat(np.asarray(point, np.float32)[None], n, 0))

    from plugin_variants import chi2_adapters

    return chi2_adapters(make)


POINTS = [(0.1, 0.2, 0.3), (0.7, 0.05, 0.9), (0.35, 0.8, 0.45)]


@pytest.mark.parametrize("kind", ["mlvq", "resampled"])
@pytest.mark.parametrize("mode", MODES)
def test03_chi2_of_drawn_lookups(kind, mode):
    from mitsuba.chi2 import ChiSquareTest, SphericalDomain

    mi = _mi()
    props = {"type": "btf", "filename": _source(kind), "stochastic": mode}
    lobes = []
    for k, point in enumerate(POINTS):
        sample_func, pdf_func = _adapter(props, WI, [0.33, 0.71], 0.6, point)
        chi2 = ChiSquareTest(domain=SphericalDomain(), sample_func=sample_func, pdf_func=pdf_func,
                             sample_dim=3, sample_count=200_000, res=48, ires=8, seed=3 + k)
        assert chi2.run(), chi2.messages
        lobes.append(np.array(chi2.pdf))
    # The points drew different lookups (else the test saw one lobe three times).
    assert max(np.abs(a - lobes[0]).max() for a in lobes[1:]) > 1e-3 * lobes[0].max()
    assert mi.variant() == JIT_VARIANT


def test04_bad_values_are_refused_and_the_scenes_follow_the_default():
    import re

    mi = _mi()
    from mitsuba_btf import filtering, scene_render

    with pytest.raises(Exception) as e:
        mi.load_dict({"type": "btf", "filename": _source("mlvq"), "stochastic": "all"})
    assert "stochastic" in str(e.value) and "'texels'" in str(e.value) and "'none'" in str(e.value)
    b = mi.load_dict({"type": "btf", "filename": _source("mlvq")})
    assert f"stochastic={filtering.DEFAULT_STOCHASTIC}" in str(b)
    for name in ("bunny", "sphere"):
        text = open(scene_render.scene_path(name), encoding="utf-8").read()
        assert re.search(r'<default name="stochastic" value="([^"]+)"/>', text).group(1) == filtering.DEFAULT_STOCHASTIC


# ------------------------------------------------------------------ renders: the expected value
RES = 24
REF_PASSES, REF_SPP = 256, 16   # the converged exact render: 4096 spp
SPPS = (4, 16, 64, 256)


def _render_mean(scene, spp, passes, seed0):
    import mitsuba as mi

    acc = 0.0
    for k in range(passes):
        acc = acc + np.array(mi.render(scene, spp=spp, seed=seed0 + k), dtype=np.float64)[..., :3]
    return acc / passes


@pytest.mark.parametrize("mode", MODES)
def test05_stochastic_renders_converge_to_the_exact_filter_as_one_over_sqrt_spp(mode):
    """A sphere (direct light, point emitter) of an 8 x 8 analytic material, 24 x 24 pixels, texels magnified
    (bilinear blends visible): RMS(stochastic at N spp - exact at 4096 spp) against N = 4 .. 256."""
    mi = _mi()
    from mitsuba_btf import scene_render

    fn = _source("mlvq", seed=7, size=8)

    def scene(stochastic, spp):
        return scene_render.load_scene("sphere", fn, light="point", spp=spp, resolution=(RES, RES),
                                       variant=JIT_VARIANT, stochastic=stochastic, max_depth=2,
                                       tile_u=2, tile_v=1)

    ref = _render_mean(scene("none", REF_SPP), REF_SPP, REF_PASSES, 10_000)
    sc = scene(mode, 4)
    err, diffs = [], []
    for n in SPPS:
        img = _render_mean(sc, 4, n // 4, 1000 * n)
        d = (img - ref).mean(axis=-1)
        diffs.append(d)
        err.append(np.sqrt(np.mean(d ** 2)))
    slope = np.polyfit(np.log(SPPS), np.log(err), 1)[0]
    assert SLOPE[0] < slope < SLOPE[1], (slope, err)
    d = diffs[-1]
    assert abs(d.mean()) < 4 * d.std() / np.sqrt(d.size), (d.mean(), d.std())


def test06_scalar_variant_draws_and_evaluates_like_llvm():
    """The hash is written twice (Python ints for scalar variants, Dr.Jit integers for JIT ones): the same
    interactions draw the same lookups, so ``eval`` and ``pdf`` agree between scalar_rgb and llvm_ad_rgb."""
    import mitsuba as mi

    from mitsuba_btf import batch

    rng = np.random.default_rng(9)
    n = 12
    uv = rng.random((n, 2))
    wi = np.stack(param.spherical_to_local(rng.uniform(0.1, 1.2, n), rng.uniform(0, 6.2, n)), -1)
    wo = np.stack(param.spherical_to_local(rng.uniform(0.1, 1.2, n), rng.uniform(0, 6.2, n)), -1)
    out = {}
    for v in ("scalar_rgb", JIT_VARIANT):
        mi.set_variant(v)
        import mitsuba_btf

        mitsuba_btf.register()
        fn = _source("mlvq", seed=8)
        for mode in ("none",) + MODES:
            b = mi.load_dict({"type": "btf", "filename": fn, "stochastic": mode})
            out[v, mode] = batch.eval_batch(b, uv, wi, wo), batch.pdf_batch(b, uv, wi, wo)
    for mode in ("none",) + MODES:
        for a, b in zip(out["scalar_rgb", mode], out[JIT_VARIANT, mode]):
            np.testing.assert_allclose(a, b, rtol=2e-4, atol=1e-6, err_msg=mode)
    # The draws differ from the exact filter somewhere (else the comparison saw no draw).
    assert np.abs(out[JIT_VARIANT, "texels"][0] - out[JIT_VARIANT, "none"][0]).max() > 1e-3
