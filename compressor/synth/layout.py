"""Write a rendered BTF as an image folder in the UBO2003 layout (read back by :mod:`compressor.readers`).

One folder per view, one image per light::

    tv030_pv030/00008 tl000 pl000 tv030 pv030.png

(UBO degrees, clockwise azimuth, see :func:`compressor.parameterization.local_to_ubo`).
LDR materials are written as 8-bit sRGB PNG (lossless, unlike Bonn's JPEGs),
HDR materials as float32 OpenEXR.  Image row 0 is texel row ``y = 0``, the
reader's convention, so reading the folder gives back the container's layout.
"""
from __future__ import annotations

import os
import shutil
import tempfile

import numpy as np

from .. import parameterization as param
from ..colour import linear_to_srgb8
from .materials import get_material
from .render import render


def _deg(x: float) -> str:
    r = round(float(x))
    return f"{r:03d}" if abs(x - r) < 1e-6 else f"{x:05.1f}"


def image_name(counter: int, view, light, ext: str) -> tuple[str, str]:
    """``(folder, file)`` names of one image; ``view``/``light`` are local unit vectors."""
    tv, pv = param.local_to_ubo(*param.local_to_spherical(*view))
    tl, pl = param.local_to_ubo(*param.local_to_spherical(*light))
    pv, pl = pv % 360.0, pl % 360.0
    folder = f"tv{_deg(tv)}_pv{_deg(pv)}"
    return folder, f"{counter:05d} tl{_deg(tl)} pl{_deg(pl)} tv{_deg(tv)} pv{_deg(pv)}{ext}"


class _FolderSink:
    """Array-like target for :func:`~compressor.synth.render.render`: each view written as images."""

    def __init__(self, root, shape, hdr, views, lights):
        self.root, self.shape, self.hdr = root, shape, hdr
        self.dtype = np.dtype(np.float32)
        self.views, self.lights = views, lights

    def __setitem__(self, key, value):
        v = key[2]
        ext = ".exr" if self.hdr else ".png"
        for l, light in enumerate(self.lights):
            folder, name = image_name(v * len(self.lights) + l, self.views[v], light, ext)
            os.makedirs(os.path.join(self.root, folder), exist_ok=True)
            path = os.path.join(self.root, folder, name)
            img = np.ascontiguousarray(value[:, :, l], np.float32)
            if self.hdr:
                import OpenEXR

                OpenEXR.File({"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage},
                             {"RGB": img}).write(path)
            else:
                from PIL import Image

                Image.fromarray(linear_to_srgb8(img)).save(path)


def render_to_folder(path, material="wool", texels: int = 32, spp: int | None = None, seed: int = 0, *,
                     views=None, lights=None, progress: bool = True, variant: str | None = None,
                     resolution: int | None = None, bounces: int | None = None) -> str:
    """Render a material into a UBO2003-layout image folder at ``path``.

    The images are written into a temporary folder beside ``path`` that
    replaces it only when the render is complete (an interrupted render leaves
    the old folder, or nothing).  Returns ``path``.
    """
    mat = get_material(material)
    views = param.direction_set("ubo2003") if views is None else np.asarray(views, float).reshape(-1, 3)
    lights = param.direction_set("ubo2003") if lights is None else np.asarray(lights, float).reshape(-1, 3)
    path = os.path.abspath(os.fspath(path))
    parent = os.path.dirname(path)
    os.makedirs(parent, exist_ok=True)
    tmp = tempfile.mkdtemp(prefix="." + os.path.basename(path) + ".", suffix=".part", dir=parent)
    try:
        sink = _FolderSink(tmp, (texels, texels, len(views), len(lights), 3), mat.hdr, views, lights)
        render(mat, texels, spp, seed, views=views, lights=lights, out=sink, progress=progress,
               variant=variant, resolution=resolution, bounces=bounces)
        old = None
        if os.path.exists(path):
            old = path + ".old"
            shutil.rmtree(old, ignore_errors=True)
            os.replace(path, old)
        os.replace(tmp, path)
        if old:
            shutil.rmtree(old, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return path
