"""Where the evaluation's images look from: the close-up's size, and the tiling that makes a texel a pixel.

Shared by the evaluation (:mod:`.pipeline`, the close-up) and the demo (:mod:`.demo`, whose scenes are
close-ups).
"""
from __future__ import annotations

import math

#: The close-up's scene: the sphere with the material tiled so that a texel covers about one pixel
#: (:func:`tiling`), under each of the run's lights.  Why: the paper's scenes
#: minify a large material several texels to a pixel, so their ΔE averages texels; the close-up resolves
#: them, and the faithful line is judged on it.
CLOSEUP_SCENE = "sphere"
#: Close-up width and height: 4 pixels per texel of the material's side, within these bounds.
CLOSEUP_MIN, CLOSEUP_MAX = 128, 384


def closeup_resolution(texels: int) -> int:
    """Width and height in pixels of the close-up of an ``N x N`` material.

    Examples
    --------
    >>> closeup_resolution(8), closeup_resolution(64), closeup_resolution(256)
    (128, 256, 384)
    """
    return int(min(CLOSEUP_MAX, max(CLOSEUP_MIN, 4 * int(texels))))


# Texel footprint in pixels, from the scenes' cameras (scenes/*.xml):
# * sphere: a unit sphere 4.75 from the camera, field of view 28 deg, so its
#   radius spans 0.432 of the image width; ``u`` runs once around it
#   (2 pi radii) and repeats the material ``tile_u`` times, so at the centre
#   of the disc a texel is 2 pi 0.432 W / (tile_u N) pixels (``tile_v`` half
#   of ``tile_u``: ``v`` spans half a turn, texels stay square);
# * bunny: unit height, ``u`` runs once around its mean circumference (1.99,
#   tools/make_scenes.py), the camera 2.6 away with a 30 deg field of view
#   sees 1.39 units across, so a texel is 1.99 W / (1.39 tile N) pixels.
_SPHERE_PX = 2 * math.pi * 0.432
_BUNNY_PX = 1.99 / 1.39


def tiling(scene: str, texels: int, resolution: int, pixels_per_texel: float = 1.0) -> dict:
    """Scene parameters that tile an ``N x N`` material so a texel covers about ``pixels_per_texel`` pixels.

    Examples
    --------
    >>> tiling("sphere", 32, 384), tiling("bunny", 32, 384)
    ({'tile_u': 33, 'tile_v': 16}, {'tile': 17})
    """
    if scene == "sphere":
        u = max(1, round(_SPHERE_PX * resolution / (texels * pixels_per_texel)))
        return {"tile_u": u, "tile_v": max(1, u // 2)}
    if scene == "bunny":
        return {"tile": max(1, round(_BUNNY_PX * resolution / (texels * pixels_per_texel)))}
    return {}
