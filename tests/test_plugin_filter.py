"""Texel filtering of the ``btf`` plugin: ``filter_type`` (bilinear, nearest) and mip levels.

Expectations are independent of :mod:`mitsuba_btf.filtering`:

* bilinear = nearest at texel centres, = the mean of the four nearest lookups
  at texel corners (wrapping at the tile edge), and between them the weights
  of the textbook formula computed here in numpy;
* mip: at a footprint of ``2**k`` level-0 texels the lookup reads level ``k``,
  i.e. the numpy box filter of ``2**k x 2**k`` blocks of the tensor, and
  between two levels their linear blend; the footprint itself matches its
  closed form on a plane seen at an angle;
* a minified checkerboard rendered by Mitsuba: the aliasing energy with mip
  levels stays below a stated level and far below nearest's.

All of them check the exact filter (``stochastic="none"``); the stochastic
modes are checked against it in ``tests/test_plugin_stochastic.py``.
"""
from __future__ import annotations

import numpy as np
import pytest

from btfcore import codebooks, mip
from btfcore import parameterization as param
from plugin_variants import JIT_VARIANT

N_POINTS = 24


def _mi():
    import mitsuba as mi

    import mitsuba_btf  # noqa: F401

    return mi


def _directions(rng, n):
    wi = np.stack(param.spherical_to_local(rng.uniform(0.05, 1.3, n), rng.uniform(0, 6.28, n)), -1)
    wo = np.stack(param.spherical_to_local(rng.uniform(0.05, 1.3, n), rng.uniform(0, 6.28, n)), -1)
    return wi, wo


def _sources(h, w, seed):
    import mitsuba_btf
    from mitsuba_btf import batch

    btf = batch.analytic_btf(h, w, seed=seed)
    m = codebooks.build_exact(btf.data.reshape(h * w, *param.GRID_SHAPE, 3), h, w, scheme=2)
    return {"mlvq": mitsuba_btf.memory_source(m), "resampled": mitsuba_btf.memory_source(btf)}


@pytest.mark.parametrize("kind", ["mlvq", "resampled"])
def test01_bilinear_is_nearest_at_centres_and_the_mean_of_four_at_corners(variant, kind):
    mi = _mi()
    from mitsuba_btf import batch

    h, w = 3, 4
    fn = _sources(h, w, seed=1)[kind]
    bil = mi.load_dict({"type": "btf", "stochastic": "none", "filename": fn})  # bilinear is the default
    near = mi.load_dict({"type": "btf", "stochastic": "none", "filename": fn, "filter_type": "nearest"})
    assert "filter_type=bilinear" in str(bil) and "filter_type=nearest" in str(near)
    rng = np.random.default_rng(1)
    wi, wo = _directions(rng, N_POINTS)
    tex = rng.integers(0, h * w, N_POINTS)
    centres = batch.texel_centres(tex, h, w)
    np.testing.assert_allclose(batch.eval_batch(bil, centres, wi, wo), batch.eval_batch(near, centres, wi, wo),
                               rtol=1e-5, atol=1e-7)
    # The corner at the top-left of texel (x, y): x = 0 or y = 0 wraps to the last column or row.
    x, y = tex % w, tex // w
    corners = np.stack([x / w, y / h], -1)
    want = np.zeros((N_POINTS, 3))
    for dx, dy in ((-0.5, -0.5), (0.5, -0.5), (-0.5, 0.5), (0.5, 0.5)):
        want += batch.eval_batch(near, corners + [[dx / w, dy / h]], wi, wo) / 4
    assert np.any(x == 0) and np.any(y == 0)  # the wrap is exercised
    np.testing.assert_allclose(batch.eval_batch(bil, corners, wi, wo), want, rtol=1e-5, atol=1e-7)
    # The texels really differ: the corner value is not any single texel's.
    assert np.abs(want - batch.eval_batch(near, corners + [[0.5 / w, 0.5 / h]], wi, wo)).max() > 1e-3


def test02_bilinear_weights_between_centres(variant):
    mi = _mi()
    from mitsuba_btf import batch

    h, w = 2, 3
    fn = _sources(h, w, seed=2)["mlvq"]
    bil = mi.load_dict({"type": "btf", "stochastic": "none", "filename": fn, "tile": 2.0})
    near = mi.load_dict({"type": "btf", "stochastic": "none", "filename": fn, "filter_type": "nearest", "tile": 2.0})
    rng = np.random.default_rng(2)
    n = 12
    wi, wo = _directions(rng, n)
    uv = rng.uniform(-1.0, 1.0, (n, 2))  # negative and beyond one tile: wraps
    # Textbook bilinear in numpy on tiled coordinates.
    gx = (uv[:, 0] * 2.0 % 1.0) * w - 0.5
    gy = (uv[:, 1] * 2.0 % 1.0) * h - 0.5
    x0, y0 = np.floor(gx), np.floor(gy)
    tx, ty = gx - x0, gy - y0
    want = np.zeros((n, 3))
    for ox, oy, wt in ((0, 0, (1 - tx) * (1 - ty)), (1, 0, tx * (1 - ty)), (0, 1, (1 - tx) * ty), (1, 1, tx * ty)):
        xi, yi = (x0 + ox) % w, (y0 + oy) % h
        centre = np.stack([(xi + 0.5) / w / 2.0, (yi + 0.5) / h / 2.0], -1)
        want += wt[:, None] * batch.eval_batch(near, centre, wi, wo)
    np.testing.assert_allclose(batch.eval_batch(bil, uv, wi, wo), want, rtol=2e-5, atol=1e-6)


def test03_bad_filter_type_is_refused():
    import mitsuba as mi

    mi.set_variant("scalar_rgb")
    import mitsuba_btf  # noqa: F401

    fn = _sources(1, 1, seed=0)["resampled"]
    with pytest.raises(RuntimeError) as e:
        mi.load_dict({"type": "btf", "stochastic": "none", "filename": fn, "filter_type": "ewa"})
    assert "filter_type" in str(e.value) and "'bilinear' or 'nearest'" in str(e.value)


# ------------------------------------------------------------------ mip levels
def _mip_source(h, w, seed=3):
    """An analytic BTF with texel-varying albedo, its exact MLVQ with mip levels, and the numpy pyramid."""
    import mitsuba_btf
    from mitsuba_btf import batch

    data = batch.analytic_rgb(h, w, seed=seed).reshape(h, w, *param.GRID_SHAPE, 3)
    stacked, sizes, pos = mip.stack(data)
    m = mip.split(codebooks.build_exact(stacked, 1, stacked.shape[0], 2), sizes, pos)
    want = [data.astype(np.float64)]
    while want[-1].shape[0] > 1:
        a = want[-1]
        want.append(a.reshape(a.shape[0] // 2, 2, a.shape[1] // 2, 2, *a.shape[2:]).mean(axis=(1, 3)))
    return mitsuba_btf.memory_source(m), want


def _grid_lookup(level, uv, flat):
    """Nearest texel of ``level`` (h, w, 16, 7, 11, 11, 3) at ``uv``, grid sample ``flat``."""
    h, w = level.shape[:2]
    x = np.minimum(np.floor(uv[:, 0] % 1.0 * w), w - 1).astype(int)
    y = np.minimum(np.floor(uv[:, 1] % 1.0 * h), h - 1).astype(int)
    return level.reshape(h, w, -1, 3)[y, x, flat]


def _grid_points(rng, n):
    wi, wo = param.grid_directions()
    wi, wo = wi.reshape(-1, 3), wo.reshape(-1, 3)
    ok = np.flatnonzero((wi[:, 2] > 0.2) & (wi[:, 2] < 1 - 1e-6) & (wo[:, 2] > 1e-3))
    flat = rng.choice(ok, n, replace=False)
    return flat, wi[flat], wo[flat]


@pytest.mark.parametrize("filter_type", ["nearest", "bilinear"])
def test04_mip_level_k_at_a_footprint_of_2_to_the_k_texels(variant, filter_type):
    """A plane seen from distance t with pixel angle a: footprint F = t a cos(theta)^-1 / s * W texels."""
    mi = _mi()
    from mitsuba_btf import batch

    H = W = 8
    fn, want = _mip_source(H, W)
    b = mi.load_dict({"type": "btf", "stochastic": "none", "filename": fn, "filter_type": filter_type})
    assert "mip_levels=3" in str(b)
    rng = np.random.default_rng(4)
    flat, wi, wo = _grid_points(rng, N_POINTS)
    s, t = 1.0, 1.0  # dp_du = (1, 0, 0): one uv unit per scene unit; W texels across it
    for k in (0, 1, 2, 3):
        # F = 2**k texels along the major axis r / (s cos theta) * W.
        angle = (2.0 ** k) * s * wi[:, 2] / (t * W)
        lvl = want[k]
        hk = lvl.shape[0]
        # Texel centres of level k (where its bilinear lookup equals its nearest one).
        tex = rng.integers(0, hk * hk, N_POINTS)
        uv = batch.texel_centres(tex, hk, hk)
        got = np.zeros((N_POINTS, 3))
        for i in range(N_POINTS):  # one pixel angle per point (a view angle each)
            b.set_pixel_footprint(float(angle[i]))
            got[i] = batch.eval_batch(b, uv[i:i + 1], wi[i:i + 1], wo[i:i + 1], plane=(t, s))[0]
        np.testing.assert_allclose(got, _grid_lookup(lvl, uv, flat), rtol=3e-4, atol=1e-6, err_msg=f"level {k}")


def test04b_between_two_levels_the_lookup_blends_them_linearly(variant):
    mi = _mi()
    from mitsuba_btf import batch

    H = W = 8
    fn, want = _mip_source(H, W, seed=7)
    b = mi.load_dict({"type": "btf", "stochastic": "none", "filename": fn, "filter_type": "nearest"})
    rng = np.random.default_rng(7)
    flat, wi, wo = _grid_points(rng, 1)
    view, light = np.repeat(wi, N_POINTS, 0), np.repeat(wo, N_POINTS, 0)
    uv = rng.random((N_POINTS, 2))
    s, t = 1.0, 1.0
    # lod = 1.25: three quarters of level 1, one quarter of level 2, each nearest.
    b.set_pixel_footprint(2.0 ** 1.25 * s * view[0, 2] / (t * W))
    got = batch.eval_batch(b, uv, view, light, plane=(t, s))
    flat = np.repeat(flat, N_POINTS)
    expected = 0.75 * _grid_lookup(want[1], uv, flat) + 0.25 * _grid_lookup(want[2], uv, flat)
    np.testing.assert_allclose(got, expected, rtol=3e-4, atol=1e-6)
    assert np.abs(_grid_lookup(want[1], uv, flat) - _grid_lookup(want[2], uv, flat)).max() > 1e-3


def test05_magnified_lookups_read_level_0_only(variant):
    mi = _mi()
    from mitsuba_btf import batch

    fn, _ = _mip_source(4, 4, seed=5)
    with_mip = mi.load_dict({"type": "btf", "stochastic": "none", "filename": fn})
    without = mi.load_dict({"type": "btf", "stochastic": "none", "filename": fn, "mipmap": False})
    assert "mip_levels=0" in str(without)
    rng = np.random.default_rng(5)
    wi, wo = _directions(rng, N_POINTS)
    uv = rng.random((N_POINTS, 2))
    with_mip.set_pixel_footprint(1e-3)  # a pixel of a thousandth of a scene unit: texels are magnified
    np.testing.assert_array_equal(batch.eval_batch(with_mip, uv, wi, wo, plane=(1.0, 1.0)),
                                  batch.eval_batch(without, uv, wi, wo, plane=(1.0, 1.0)))
    # No footprint known (no prepare, no ray differentials): level 0 as well.
    with_mip.set_pixel_footprint(0.0)
    np.testing.assert_array_equal(batch.eval_batch(with_mip, uv, wi, wo, plane=(1.0, 1.0)),
                                  batch.eval_batch(without, uv, wi, wo, plane=(1.0, 1.0)))


def test06_footprint_closed_form_on_a_tilted_view_and_from_ray_differentials():
    mi = _mi()
    mi.set_variant(JIT_VARIANT)
    import drjit as dr

    from mitsuba_btf import filtering

    theta = np.radians([0.0, 30.0, 60.0, 75.0])
    phi = np.radians([0.0, 40.0, 200.0, 310.0])
    wi = np.stack(param.spherical_to_local(theta, phi), -1)
    n = len(theta)
    si = dr.zeros(mi.SurfaceInteraction3f, n)
    si.wi = mi.Vector3f(*(mi.Float(wi[:, k]) for k in range(3)))
    s, t, angle, H, W = 2.0, 3.0, 0.01, 16, 16
    from mitsuba_btf import batch

    batch._plane(si, t, s)
    tile = [[2.0, 0.0, 0.0], [0.0, 2.0, 0.0]]  # tile = 2
    f = np.array(filtering.footprint(si, tile, H, W, pixel_angle=angle))
    want = t * angle / np.cos(theta) / s * 2.0 * W
    np.testing.assert_allclose(f, want, rtol=1e-5)
    # Anisotropic uv (dp_dv twice as long): the longer axis is still the tilt's, where it is longer.
    # And ray differentials, where present, are used as they are (one pixel step in uv).
    si.duv_dx = mi.Vector2f(0.01, 0.0)
    si.duv_dy = mi.Vector2f(0.0, 0.03)
    f = np.array(filtering.footprint(si, tile, H, W, pixel_angle=angle))
    np.testing.assert_allclose(f, 0.03 * 2.0 * H, rtol=1e-5)


def test07_prepare_takes_the_pixel_angle_from_the_sensor():
    mi = _mi()
    mi.set_variant(JIT_VARIANT)
    import mitsuba_btf

    fn, _ = _mip_source(2, 2, seed=6)
    fov, width = 40.0, 64
    scene = mi.load_dict({
        "type": "scene",
        "sensor": {"type": "perspective", "fov": fov, "film": {"type": "hdrfilm", "width": width, "height": 32}},
        "plane": {"type": "rectangle", "bsdf": {"type": "btf", "stochastic": "none", "filename": fn}},
    })
    assert mitsuba_btf.prepare(scene) == 1
    b = scene.shapes()[0].bsdf()
    want = 2.0 * np.tan(np.radians(fov) / 2.0) / width  # one pixel step at the image centre
    assert abs(b.pixel_angle - want) / want < 0.02, (b.pixel_angle, want)
    assert b.pixel_offset < 1e-6


# ------------------------------------------------------------------ aliasing of a minified checkerboard
def checkerboard_btf(n=8, bright=0.9, dark=0.1):
    """A Lambertian checkerboard BTF of ``n x n`` texels: ``rho / pi * cos(theta_l)``, zero below the horizon."""
    from btfcore import container

    _, wo = param.grid_directions()
    cos_l = np.clip(wo[..., 2], 0.0, None) / np.pi
    y, x = np.mgrid[:n, :n]
    rho = np.where((x + y) % 2 == 0, bright, dark).astype(np.float32)
    data = rho[:, :, None, None, None, None, None] * cos_l[None, None, ..., None] * np.ones(3, np.float32)
    return container.BTF(data=data.astype(np.float32), kind="resampled", metadata={"material": "checkerboard"})


def render_checkerboard(filter_type, mipmap, *, tile=26.4, res=48, spp=8, seed=0, bright=0.9, dark=0.1):
    """A fronto-parallel plane under a white sky, the 8 x 8 checkerboard tiled ``tile`` times across it.

    The plane fills the image; a pixel spans ``2 / res`` scene units and a
    texel ``2 / (8 tile)``, so one pixel covers ``8 tile / res`` texels
    (4.4 at the defaults).  Returns the linear luminance image.
    """
    mi = _mi()
    import mitsuba_btf

    btf = checkerboard_btf(bright=bright, dark=dark)
    stacked, sizes, pos = mip.stack(btf.data)
    m = mip.split(codebooks.build_exact(stacked, 1, stacked.shape[0], 2), sizes, pos)
    fn = mitsuba_btf.memory_source(m)
    d = 2.0
    scene = mi.load_dict({
        "type": "scene",
        "integrator": {"type": "path", "max_depth": 2},
        "sensor": {"type": "perspective", "fov": float(np.degrees(2 * np.arctan(1.0 / d))),
                   "to_world": mi.ScalarTransform4f().look_at(origin=[0, 0, d], target=[0, 0, 0], up=[0, 1, 0]),
                   "sampler": {"type": "independent", "sample_count": spp},
                   "film": {"type": "hdrfilm", "width": res, "height": res, "rfilter": {"type": "box"}}},
        "plane": {"type": "rectangle",
                  "bsdf": {"type": "btf", "stochastic": "none", "filename": fn, "tile": tile, "filter_type": filter_type,
                           "mipmap": mipmap}},
        "sky": {"type": "constant"},
    })
    mitsuba_btf.prepare(scene)
    return np.array(mi.render(scene, seed=seed), dtype=np.float64)[..., :3].mean(axis=-1)


def aliasing_energy(img, flat):
    """Energy of what the checkerboard adds to the render of its average material, relative to the mean's.

    ``flat`` is the same scene with the checkerboard replaced by a uniform
    material of its mean albedo, rendered with the same samples: the Monte
    Carlo noise of the lighting is common to both and cancels, and what is
    left is the texture's pattern as the pixels sampled it.  A minified
    checkerboard should average to the flat render (0); a pattern that
    survives is aliasing (Parseval: the sum of its power spectrum over the
    mean's DC power).
    """
    return float(np.mean((img - flat) ** 2) / flat.mean() ** 2)


#: The stated level: with mip levels the minified checkerboard's aliasing energy stays below this.
MAX_ALIASING_ENERGY = 1e-4


@pytest.mark.parametrize("tile", [26.4, 12.0], ids=["4.4-texels-per-pixel", "2.0-texels-per-pixel"])
def test08_minified_checkerboard_aliases_with_nearest_and_not_with_mip(tile):
    mi = _mi()
    mi.set_variant(JIT_VARIANT)
    flat = render_checkerboard("nearest", False, tile=tile, bright=0.5, dark=0.5)
    energies, means = {}, {}
    for name, ft, mm in (("nearest", "nearest", False), ("bilinear", "bilinear", False),
                         ("mip", "bilinear", True), ("mip-nearest", "nearest", True)):
        img = render_checkerboard(ft, mm, tile=tile)
        energies[name], means[name] = aliasing_energy(img, flat), img.mean()
    # All four see the same average (the checkerboard's mean albedo): filtering moves no energy.
    assert max(means.values()) / min(means.values()) < 1.02, means
    assert energies["mip"] < MAX_ALIASING_ENERGY, energies
    assert energies["mip-nearest"] < MAX_ALIASING_ENERGY, energies
    assert energies["nearest"] > 100 * MAX_ALIASING_ENERGY, energies
    assert energies["bilinear"] > 10 * MAX_ALIASING_ENERGY, energies
