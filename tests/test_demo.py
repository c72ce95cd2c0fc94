"""The demo's tiling (`compressor.evaluate.demo.tiling`): a texel covers about one pixel.

Measured 0.85 / 0.79 (sphere, along rows / columns) and 0.78 / 0.69 (bunny) texels per
pixel at 384 px.  Checked against the scenes themselves, not the formula's constants: primary
rays of each scene's own camera through neighbouring pixels near the middle
of the object, the texture coordinates Mitsuba finds at their hits, times the
tiling and the texel count, give texels per pixel.
"""
from __future__ import annotations

import numpy as np
import pytest

from btfcore.llvm import configure as _wire_llvm  # noqa: E402
_wire_llvm()  # Dr.Jit's libLLVM before anything imports drjit
from compressor.evaluate.demo import RESOLUTION, TEXELS, tiling


@pytest.mark.parametrize("scene_name, pixel", [("sphere", (0.5, 0.5)), ("bunny", (0.5, 0.55))])
def test01_a_texel_covers_about_a_pixel(tmp_path, scene_name, pixel):
    import mitsuba as mi

    from compressor.evaluate.masks import stand_in_btf
    from mitsuba_btf.scene_render import load_scene

    res = RESOLUTION
    params = tiling(scene_name, TEXELS, res)
    scene = load_scene(scene_name, stand_in_btf(tmp_path), light="envmap", spp=1, resolution=(res, res),
                       variant="llvm_ad_rgb", **params)
    sensor = scene.sensors()[0]
    # A 5 x 5 block of pixel centres around ``pixel`` (fractions of the image), one ray each.
    px = np.arange(-2, 3)
    gx, gy = np.meshgrid(px + round(pixel[0] * res) + 0.5, px + round(pixel[1] * res) + 0.5, indexing="xy")
    pos = mi.Point2f(mi.Float((gx / res).ravel()), mi.Float((gy / res).ravel()))
    ray, _ = sensor.sample_ray(0.0, 0.5, pos, mi.Point2f(0.5, 0.5))
    si = scene.ray_intersect(ray)
    assert np.all(np.asarray(si.is_valid())), f"{scene_name}: the test pixels must lie on the object"
    uv = np.stack([np.asarray(si.uv.x), np.asarray(si.uv.y)], -1).reshape(5, 5, 2)
    scale = np.array([params["tile_u"], params["tile_v"]]) if scene_name == "sphere" else params["tile"]
    tex = uv * scale * TEXELS  # texel coordinates of the hits
    # Texels crossed per pixel step, along the image's rows and columns (median over the block).
    step_x = np.median(np.linalg.norm(np.diff(tex, axis=1), axis=-1))
    step_y = np.median(np.linalg.norm(np.diff(tex, axis=0), axis=-1))
    for s in (step_x, step_y):
        assert 0.6 < s < 1.6, (scene_name, params, step_x, step_y)
