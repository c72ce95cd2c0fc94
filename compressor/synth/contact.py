"""Contact sheets: a grid of a BTF's images at chosen (view, light) pairs, tone-mapped to a PNG."""
from __future__ import annotations

import numpy as np

from btfcore import parameterization as param
from btfcore.atomic import atomic_path
from btfcore.colour import linear_to_srgb8

#: Rows: views (UBO degrees theta, phi); columns: lights.  Light azimuth 180 deg
#: from the view's puts the mirror direction in reach (highlights); the last
#: column is a grazing light from the side (long shadows).  The last row is the
#: second row turned by 90 deg about the normal: an isotropic material looks
#: alike in both rows under the overhead light, an anisotropic one (brushed,
#: satin) does not.
SHEET_VIEWS = ((0, 0), (30, 0), (60, 0), (75, 0), (30, 90))
SHEET_LIGHTS = ((0, 0), (45, 180), (60, 180), (75, 90))


def nearest(dirs_angles: np.ndarray, theta_deg: float, phi_deg: float) -> int:
    """Index of the stored direction nearest to UBO angles ``(theta_deg, phi_deg)``.

    ``dirs_angles`` holds ``(theta, phi)`` radians in the local frame, as a
    measured container stores them.
    """
    target = np.stack(param.spherical_to_local(*param.ubo_to_local(theta_deg, phi_deg)))
    vec = np.stack(param.spherical_to_local(dirs_angles[:, 0], dirs_angles[:, 1]), axis=-1)
    return int(np.argmax(vec @ target))


def tone_map(rgb: np.ndarray, hdr: bool, white: float = 1.0) -> np.ndarray:
    """Linear RGB to 8-bit sRGB; HDR values are divided by ``white`` and Reinhard-compressed."""
    v = np.maximum(np.asarray(rgb, np.float64), 0.0)
    if hdr:
        v = v / white
        v = v / (1.0 + v)
    return linear_to_srgb8(v)


def contact_sheet(btf, path, *, views=SHEET_VIEWS, lights=SHEET_LIGHTS, cell: int = 96, gap: int = 4,
                  title: str | None = None) -> np.ndarray:
    """Write a PNG grid (rows = views, columns = lights) of a measured BTF.

    Parameters
    ----------
    btf : btfcore.container.BTF
        Kind ``measured``.
    path : str
        Output PNG, written atomically.
    views, lights : sequence of (theta, phi)
        UBO degrees; the nearest stored direction is shown.
    cell : int
        Pixel size of each image (nearest-neighbour upscaling keeps texels sharp).
    title : str, optional
        Caption above the grid.

    Returns
    -------
    ndarray (H, W, 3) uint8
        The sheet.
    """
    from PIL import Image, ImageDraw

    vi = [nearest(btf.views, *v) for v in views]
    li = [nearest(btf.lights, *l) for l in lights]
    white = 1.0
    if btf.hdr:
        # Middle grey of the sheet at the median lit value keeps highlights and shadows readable.
        sample = np.asarray(btf.data[:, :, vi][:, :, :, li], np.float64)
        lum = sample.mean(-1)
        white = float(np.percentile(lum[lum > 0], 90)) if np.any(lum > 0) else 1.0
    top, left = (18 if title else 0) + 14, 58
    h = top + len(vi) * (cell + gap)
    w = left + len(li) * (cell + gap)
    sheet = Image.new("RGB", (w, h), (255, 255, 255))
    draw = ImageDraw.Draw(sheet)
    if title:
        draw.text((4, 2), title, fill=(0, 0, 0))
    for c, l in enumerate(lights):
        draw.text((left + c * (cell + gap) + 2, top - 13), f"L {l[0]}/{l[1]}", fill=(0, 0, 0))
    for r, (v, vidx) in enumerate(zip(views, vi)):
        y0 = top + r * (cell + gap)
        draw.text((2, y0 + cell // 2 - 6), f"V {v[0]}/{v[1]}", fill=(0, 0, 0))
        for c, lidx in enumerate(li):
            img = tone_map(btf.data[:, :, vidx, lidx], btf.hdr, white)
            tile = Image.fromarray(img[::-1]).resize((cell, cell), Image.NEAREST)
            sheet.paste(tile, (left + c * (cell + gap), y0))
    with atomic_path(path, suffix=".png") as tmp:
        sheet.save(tmp, format="PNG", optimize=True)
    return np.asarray(sheet)
