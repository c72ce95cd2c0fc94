"""Spatial filtering: which texels one lookup reads, and with what weights.

This is the one place that decides it.  :meth:`BTFBSDF.eval` sums the taps'
decoded values, and :mod:`mitsuba_btf.sampling` samples and evaluates the
mixture of the same taps, so ``eval``, ``sample`` and ``pdf`` always agree on
the filter (Mitsuba's chi-square test checks sample against pdf).

Filters (Mitsuba's ``filter_type`` names, as for the ``bitmap`` texture)
-----------------------------------------------------------------------
* ``nearest``: the texel under the point, ``x = floor(frac(u) w)``,
  ``y = floor(frac(v) h)``: one tap per level.
* ``bilinear`` (default): the four texels around the point, weighted by the
  distance to their centres (``x = frac(u) w - 1/2``), wrapping at the tile
  edge like ``nearest``: at a texel centre it equals ``nearest``, at a texel
  corner it is the mean of the four texels.

Mip levels (:mod:`btfcore.mip`)
----------------------------------
With a pyramid, a continuous level of detail ``lod = log2(F)`` from the
pixel's footprint ``F`` (in level-0 texels, one pixel step along the
footprint's longer axis) is clamped to
``[0, n - 1]`` and the two levels around it are filtered and blended
linearly (trilinear filtering with ``bilinear``): up to 8 taps.  Taps of
zero weight are masked, so a magnified lookup (``lod = 0``) reads level 0
only.  Level ``k`` has its own size (:func:`btfcore.mip.level_sizes`), so
the same ``(u, v)`` lands on the corresponding coarse texel.

The footprint (:func:`footprint`): Mitsuba 3's integrators do not compute
texture-coordinate differentials (``si.duv_dx`` stays zero in ``path`` and
``direct``), so where they are zero the footprint is estimated from the ray:
one pixel step is ``r = r0 + t * angle`` across the ray at distance ``t``
(``angle`` and ``r0`` from the sensor, :func:`mitsuba_btf.prepare`); the
steps across the ray are carried along it onto the tangent plane and mapped
into texels through ``dp_du``, ``dp_dv`` and the ``to_uv``/``tile``
transform, and ``F`` is the longest resulting step (the largest singular
value of that 2 x 2 map, so the choice of the two steps does not matter).  Where ``si.duv_dx`` / ``si.duv_dy`` are non-zero (an integrator
that computes ray differentials) they are used instead.
"""
from __future__ import annotations

import drjit as dr
import mitsuba as mi

from . import interpolate

FILTERS = ("bilinear", "nearest")


def _pick(lv, values, integer):
    """Per lane, ``values[lv]`` for an integer-valued level ``lv`` (a chain of selects; levels are few)."""
    cast = (lambda x: x) if interpolate.is_scalar() else (mi.UInt32 if integer else mi.Float)
    out = cast(values[0])
    for k in range(1, len(values)):
        out = dr.select(lv >= k, cast(values[k]), out)
    return out


def _index(offset, y, x, width):
    """Flat texel index ``offset + y * width + x`` (``x``, ``y``, ``width`` float, non-negative)."""
    return offset + interpolate.to_uint(y) * interpolate.to_uint(width) + interpolate.to_uint(x)


def _level_taps(fu, fv, level, filter_type, weight, active):
    """The taps of one level: ``[(texel, weight)]``; ``level = (offset, h, w)``, each scalar or per lane."""
    offset, h, w = level
    if filter_type == "nearest":
        x = dr.minimum(dr.floor(fu * w), w - 1.0)
        y = dr.minimum(dr.floor(fv * h), h - 1.0)
        return [(_index(offset, y, x, w), weight)]
    gx = fu * w - 0.5
    gy = fv * h - 0.5
    x0, y0 = dr.floor(gx), dr.floor(gy)
    tx, ty = gx - x0, gy - y0
    x0 = dr.select(x0 < 0.0, x0 + w, x0)
    y0 = dr.select(y0 < 0.0, y0 + h, y0)
    x1 = dr.select(x0 + 1.0 >= w, x0 + 1.0 - w, x0 + 1.0)
    y1 = dr.select(y0 + 1.0 >= h, y0 + 1.0 - h, y0 + 1.0)
    # A float u - floor(u) can round up to 1.0: x0 = w - 1 then, still a valid texel.
    x0, y0 = dr.minimum(x0, w - 1.0), dr.minimum(y0, h - 1.0)
    return [(_index(offset, y0, x0, w), weight * (1.0 - tx) * (1.0 - ty)),
            (_index(offset, y0, x1, w), weight * tx * (1.0 - ty)),
            (_index(offset, y1, x0, w), weight * (1.0 - tx) * ty),
            (_index(offset, y1, x1, w), weight * tx * ty)]


def taps(uv, levels, filter_type="bilinear", lod=None, active=True):
    """The texels a lookup reads and their weights (summing to one).

    Parameters
    ----------
    uv : (u, v)
        Texture coordinates after ``to_uv`` and ``tile`` (any real: they wrap).
    levels : list of (offset, height, width)
        Level 0 first; ``offset`` is the level's first texel in the tables.
    filter_type : {"bilinear", "nearest"}
    lod : float array, optional
        Continuous level of detail (``log2`` of the footprint in level-0
        texels); ignored with one level.

    Returns
    -------
    list of (texel, weight)
        Flat texel indices (``mi.UInt32``) and weights (``mi.Float``).
    """
    fu = uv[0] - dr.floor(uv[0])
    fv = uv[1] - dr.floor(uv[1])
    # NaN or infinite coordinates read texel 0 with finite weights (never NaN radiance, never out of range).
    fu = dr.select(dr.isfinite(fu), fu, 0.0)
    fv = dr.select(dr.isfinite(fv), fv, 0.0)
    if len(levels) == 1 or lod is None:
        o, h, w = levels[0]
        return _level_taps(fu, fv, (o, float(h), float(w)), filter_type, 1.0, active)
    n = len(levels)
    lod = dr.clip(dr.select(dr.isnan(lod), 0.0, lod), 0.0, n - 1.0)
    lv0 = dr.minimum(dr.floor(lod), n - 2.0)
    t = lod - lv0
    lv1 = lv0 + 1.0
    out = []
    for lv, wgt in ((lv0, 1.0 - t), (lv1, t)):
        level = (_pick(lv, [o for o, _, _ in levels], True),
                 _pick(lv, [float(h) for _, h, _ in levels], False),
                 _pick(lv, [float(w) for _, _, w in levels], False))
        out += _level_taps(fu, fv, level, filter_type, wgt, active)
    return out


def _longest_axis(ax, ay, bx, by):
    """Largest singular value of the 2 x 2 map with columns ``(ax, ay)``, ``(bx, by)`` (its longest image of a unit step)."""
    fro = ax * ax + ay * ay + bx * bx + by * by
    det = ax * by - ay * bx
    return dr.sqrt(0.5 * (fro + dr.safe_sqrt(fro * fro - 4.0 * det * det)))


def footprint(si, uv_matrix, height, width, pixel_angle=0.0, pixel_offset=0.0):
    """The pixel footprint at ``si`` in level-0 texels: one pixel step along the footprint's longer axis.

    Parameters
    ----------
    si : mi.SurfaceInteraction3f
        Uses ``duv_dx``/``duv_dy`` where non-zero, else ``t``, ``wi``,
        ``dp_du``, ``dp_dv`` and ``sh_frame``.
    uv_matrix : 2 x 3 nested list
        The ``to_uv`` and ``tile`` transform (only its 2 x 2 part matters).
    height, width : int
        Level-0 texels.
    pixel_angle, pixel_offset : float
        A pixel spans ``pixel_offset + t * pixel_angle`` across the ray
        (:func:`mitsuba_btf.prepare` takes them from the sensor).

    Returns
    -------
    mi.Float
        0 where nothing is known (no differentials, no pixel angle, degenerate ``uv``).

    Notes
    -----
    For a plane with ``|dp_du| = |dp_dv| = s`` seen at ``theta`` from its
    normal this is ``r / (s cos theta) * W`` with ``r = pixel_offset + t *
    pixel_angle`` (tested in closed form).
    """
    a = uv_matrix

    def texel_vector(du, dv):
        return (a[0][0] * du + a[0][1] * dv) * width, (a[1][0] * du + a[1][1] * dv) * height

    # Ray differentials, where the integrator provided them (one pixel step in x and in y).
    f_rd = _longest_axis(*texel_vector(si.duv_dx.x, si.duv_dx.y), *texel_vector(si.duv_dy.x, si.duv_dy.y))
    if not pixel_angle and not pixel_offset:
        return f_rd
    # Otherwise a disc of radius r across the ray, carried along the ray onto the tangent plane
    # (e - wi e.z / wi.z for the disc's two axes e) and mapped into uv by the inverse of (dp_du, dp_dv).
    r = pixel_offset + si.t * pixel_angle
    wi = si.wi
    du = si.sh_frame.to_local(si.dp_du)
    dv = si.sh_frame.to_local(si.dp_dv)
    det = du.x * dv.y - du.y * dv.x
    ok = (dr.abs(det) > 1e-12) & (wi.z > 0.0) & dr.isfinite(r)
    inv = dr.select(ok, 1.0 / dr.select(ok, det, 1.0), 0.0)
    wz = dr.maximum(wi.z, 1e-4)
    cols = []
    for e in mi.coordinate_system(wi):
        ox = e.x - wi.x * (e.z / wz)
        oy = e.y - wi.y * (e.z / wz)
        s = (ox * dv.y - oy * dv.x) * inv  # u per unit offset
        q = (du.x * oy - du.y * ox) * inv  # v per unit offset
        tx, ty = texel_vector(s, q)
        cols += [tx * r, ty * r]
    f = dr.select(ok, _longest_axis(*cols), 0.0)
    return dr.select(f_rd > 0.0, f_rd, f)


def lod_of(footprint_texels):
    """``log2`` of a footprint in texels (``-inf`` for 0, which clamps to level 0)."""
    return dr.log2(dr.maximum(footprint_texels, 1e-30))
