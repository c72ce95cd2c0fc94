"""Spatial and directional filtering: which texels and grid corners one lookup reads, and with what weights.

This is the one place that decides it.  :meth:`BTFBSDF.eval` sums the
decoded values of the taps and corners it returns, and
:mod:`mitsuba_btf.sampling` samples and evaluates the mixture of the same
taps and view corners, so ``eval``, ``sample`` and ``pdf`` always agree on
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

Stochastic filtering (``stochastic``)
-------------------------------------
The filtered value is a weighted sum ``sum_k w_k B_k`` with weights that sum
to one: over the texel taps (bilinear, the mip blend) and over the
``(phi_v, theta_v)`` corners of the view grid.  Drawing one term with
probability ``w_k`` and returning ``B_k`` has expectation ``sum_k w_k B_k``,
the filtered value, at the cost of one unfiltered lookup (Pharr, Wronski,
Salvi and Fajardo, *Filtering After Shading With Stochastic Texture
Filtering*, I3D 2024); averaging the samples of a pixel then filters the
texture after shading.

* ``none``: every tap and corner is decoded and weighted (the exact filter).
* ``texels``: one texel tap, drawn with probability equal to its weight
  (:func:`draw_tap`): the level with probability equal to its blend weight,
  then ``x1`` with probability ``tx`` and ``y1`` with probability ``ty``
  (independent, so each of the four taps has its bilinear weight); its 16
  direction corners are decoded exactly.
* ``texels+view``: also one of the four view corners, ``phi_v``'s and
  ``theta_v``'s upper neighbour each with probability equal to its linear
  weight (:func:`corners`), so each corner has its bilinear weight: one
  codebook chain from the texel down to level 2, where the four light
  corners (``alpha`` x ``sin beta``) branch.

The light's corners stay exact in every mode.  Drawn, they make ``eval`` a
step function of ``wo`` (the upper node where ``xi < w1(wo)``) that the
sampler's piecewise-linear density does not follow: ``eval`` is then zero
near the horizon where the pdf is positive, which costs samples and fails
Mitsuba's chi-square test (its adapter drops zero-weight samples; that was
the histogram with holes).  With the light exact, a drawn lookup is an
ordinary BSDF whose sampler is the plugin's usual one (``eval``, ``sample``
and ``pdf`` of one (texel, view corner) pair).

The random numbers (:func:`lookup_random`) are a hash of the interaction:
the bits of the hit point ``si.p``, of its ``si.uv`` and of the view
``si.wi`` -- never of ``wo``, which ``sample`` does not know yet.
Mitsuba's ``eval`` and ``pdf`` get no sample, and the calls of one path
vertex (``eval_pdf`` for the emitter sample, ``sample`` for the
continuation with the ``pdf`` it returns for the next vertex's MIS) must
read the same texel and corners: the hash sees the same interaction in all
of them, so they agree.  Given that choice the plugin is an ordinary BSDF
whose sampling, evaluation and MIS weights are consistent, so the estimator
is unbiased for the chosen lookup's value; since the choice has
probability ``w_k``, averaging over it gives the filtered value.  It is
uncorrelated with the path's other decisions: the dimensions the sampler
draws *at* the vertex (the BSDF sample, the emitter sample) are not its
input at all, and its input, the hit point, is a continuous function of the
sampler's earlier dimensions (pixel position, lens, earlier bounces) that
no two samples share; the input words are folded by bijective
multiply-xor steps, so a change in the last bit of ``p`` changes the folded
word, and a full-avalanche integer mixer (``lowbias32``, every output bit
depends on every input bit) turns that change into an independent 32-bit
word, while the filter weights and the
BTF vary over whole texels.  So within a pixel the draws behave as
independent uniforms per sample, and the pixel's average converges to the
filtered image like any Monte Carlo estimate (``tests/test_plugin_stochastic.py``
checks the 1/sqrt(spp) convergence to the exact filter in real renders).
What it cannot do is vary for the same interaction: two calls with the same
``p``, ``uv`` and ``wi`` (the chi-square test's lanes, a batch of
``eval`` at one point) read the same texel; that is what keeps ``eval``,
``sample`` and ``pdf`` consistent.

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

import struct

import drjit as dr
import mitsuba as mi

from . import interpolate

FILTERS = ("bilinear", "nearest")
#: Values of the plugin's ``stochastic`` parameter (see the module docstring).
STOCHASTIC = ("none", "texels", "texels+view")
#: The default, chosen by equal-time error (``bench/filter_error.py``, docs/plugin.md "Stochastic filtering").
DEFAULT_STOCHASTIC = "texels+view"
#: Random numbers per lookup: mip level, texel x, texel y, then the view axes phi_v, theta_v.
N_RANDOM = 5
#: The view's axes (levels 4 and 3 of the grid), the ones ``texels+view`` draws.
VIEW_AXES = (4, 3)
_AXES = (4, 3, 2, 1)


# ------------------------------------------------------------------ random numbers of one interaction
def _mix(x):
    """``lowbias32`` (C. Wellons): a 32-bit integer mixer with full avalanche."""
    x = x ^ (x >> 16)
    x = x * 0x7FEB352D
    x = x ^ (x >> 15)
    x = x * 0x846CA68B
    return x ^ (x >> 16)


def _mix_int(x):
    """:func:`_mix` on Python ints (scalar variants)."""
    m = 0xFFFFFFFF
    x ^= x >> 16
    x = (x * 0x7FEB352D) & m
    x ^= x >> 15
    x = (x * 0x846CA68B) & m
    return x ^ (x >> 16)


def _float_bits(x):
    return struct.unpack("<I", struct.pack("<f", float(x)))[0]


#: The hash's start, its fold multiplier (odd) and the step between its numbers (odd).
_SEED, _FOLD, _STEP = 0x9E3779B9, 0x2C1B3C6D, 0x85EBCA6B


def lookup_random(si, n=N_RANDOM):
    """``n`` uniform numbers in ``[0, 1)``, a function of the interaction ``si`` (its ``p``, ``uv`` and ``wi``).

    ``eval``, ``pdf`` and ``sample`` at the same interaction get the same
    numbers (see the module docstring for why they are unbiased and
    uncorrelated with the path's other decisions).  The eight words are
    folded into one by ``h = (h ^ w) * K`` (``K`` odd: each step is a
    bijection of ``h`` and of ``w``, so a change of any input bit changes
    ``h``), and the ``k``-th number is the top 24 bits of the full-avalanche
    mixer of ``h + (k + 1) C``, so the numbers of one lookup are independent
    words.  Numbers the lookup does not use cost nothing (the JIT drops them).
    """
    words = (si.p.x, si.p.y, si.p.z, si.uv.x, si.uv.y, si.wi.x, si.wi.y, si.wi.z)
    if interpolate.is_scalar():
        h = _SEED
        for w in words:
            h = ((h ^ _float_bits(w)) * _FOLD) & 0xFFFFFFFF
        return [(_mix_int((h + _STEP * (k + 1)) & 0xFFFFFFFF) >> 8) * 2.0 ** -24 for k in range(n)]
    h = mi.UInt32(_SEED)
    for w in words:
        h = (h ^ dr.reinterpret_array(mi.UInt32, mi.Float(w))) * _FOLD
    return [mi.Float(_mix(h + (_STEP * (k + 1)) % 2 ** 32) >> 8) * (2.0 ** -24) for k in range(n)]


# ------------------------------------------------------------------ texel taps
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


def _neighbourhood(fu, fv, h, w, filter_type):
    """``(x0, x1, tx), (y0, y1, ty)``: the texels around ``(fu, fv)`` and the weights of ``x1``, ``y1``.

    ``nearest`` gives ``x1 = x0``, ``tx = 0`` (one texel).
    """
    if filter_type == "nearest":
        x = dr.minimum(dr.floor(fu * w), w - 1.0)
        y = dr.minimum(dr.floor(fv * h), h - 1.0)
        return (x, x, 0.0), (y, y, 0.0)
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
    return (x0, x1, tx), (y0, y1, ty)


def _level_taps(fu, fv, level, filter_type, weight, active):
    """The taps of one level: ``[(texel, weight)]``; ``level = (offset, h, w)``, each scalar or per lane."""
    offset, h, w = level
    (x0, x1, tx), (y0, y1, ty) = _neighbourhood(fu, fv, h, w, filter_type)
    if filter_type == "nearest":
        return [(_index(offset, y0, x0, w), weight)]
    return [(_index(offset, y0, x0, w), weight * (1.0 - tx) * (1.0 - ty)),
            (_index(offset, y0, x1, w), weight * tx * (1.0 - ty)),
            (_index(offset, y1, x0, w), weight * (1.0 - tx) * ty),
            (_index(offset, y1, x1, w), weight * tx * ty)]


def _wrapped(uv):
    fu = uv[0] - dr.floor(uv[0])
    fv = uv[1] - dr.floor(uv[1])
    # NaN or infinite coordinates read texel 0 with finite weights (never NaN radiance, never out of range).
    return dr.select(dr.isfinite(fu), fu, 0.0), dr.select(dr.isfinite(fv), fv, 0.0)


def _level_pair(levels, lod):
    """The two levels around ``lod`` as per-lane ``(offset, h, w)`` and the weight of the second."""
    n = len(levels)
    lod = dr.clip(dr.select(dr.isnan(lod), 0.0, lod), 0.0, n - 1.0)
    lv0 = dr.minimum(dr.floor(lod), n - 2.0)
    t = lod - lv0

    def level(lv):
        return (_pick(lv, [o for o, _, _ in levels], True),
                _pick(lv, [float(h) for _, h, _ in levels], False),
                _pick(lv, [float(w) for _, _, w in levels], False))

    return level(lv0), level(lv0 + 1.0), t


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
    fu, fv = _wrapped(uv)
    if len(levels) == 1 or lod is None:
        o, h, w = levels[0]
        return _level_taps(fu, fv, (o, float(h), float(w)), filter_type, 1.0, active)
    level0, level1, t = _level_pair(levels, lod)
    return (_level_taps(fu, fv, level0, filter_type, 1.0 - t, active)
            + _level_taps(fu, fv, level1, filter_type, t, active))


def draw_tap(uv, levels, filter_type, lod, xi):
    """One of the taps of :func:`taps`, drawn with probability equal to its weight: ``[(texel, 1.0)]``.

    ``xi``: three uniform numbers (level, ``x``, ``y``).  The second level is
    taken where ``xi[0] < t`` (its blend weight), ``x1`` where ``xi[1] < tx``
    and ``y1`` where ``xi[2] < ty``; the three are independent, so a tap's
    probability is the product, its weight in :func:`taps`.
    """
    fu, fv = _wrapped(uv)
    if len(levels) == 1 or lod is None:
        o, h, w = levels[0]
        level = (o, float(h), float(w))
    else:
        level0, level1, t = _level_pair(levels, lod)
        up = xi[0] < t
        level = tuple(dr.select(up, b, a) for a, b in zip(level0, level1))
    offset, h, w = level
    (x0, x1, tx), (y0, y1, ty) = _neighbourhood(fu, fv, h, w, filter_type)
    if filter_type != "nearest":
        x0 = dr.select(xi[1] < tx, x1, x0)
        y0 = dr.select(xi[2] < ty, y1, y0)
    return [(_index(offset, y0, x0, w), 1.0)]


# ------------------------------------------------------------------ direction corners
def corners(axes, xi=None, levels=_AXES):
    """The grid corners of a lookup per axis: ``{lv: [(index, weight), ...]}``.

    Parameters
    ----------
    axes : dict
        :func:`mitsuba_btf.interpolate.grid_axes`: ``{lv: (i0, i1, w1)}``.
    xi : dict, optional
        ``{lv: uniform}`` for the axes to draw: one neighbour, ``i1`` with
        probability ``w1`` (weight 1); the other axes (and all without
        ``xi``) give both, weighted ``1 - w1`` and ``w1`` (the exact
        multilinear interpolation).
    levels : tuple
        The axes to return (4, 3: the view's; 2, 1: the light's).
    """
    out = {}
    for lv in levels:
        i0, i1, w1 = axes[lv]
        if xi is not None and lv in xi:
            out[lv] = [(dr.select(xi[lv] < w1, i1, i0), 1.0)]
        else:
            out[lv] = [(i0, 1.0 - w1), (i1, w1)]
    return out


class Lookup:
    """What one interaction reads: its texel taps and how it takes the direction corners.

    Built once per ``eval``, ``pdf``, ``eval_pdf`` and ``sample`` call by
    :func:`lookup`; the same interaction gives the same lookup in every call.

    Attributes
    ----------
    taps : list of (texel, weight)
        The exact filter's taps, or one tap of weight 1 when they are drawn.
    view_xi : dict or None
        ``{4: uniform, 3: uniform}`` when the view corners are drawn, else ``None``.
    """

    def __init__(self, taps, view_xi=None):
        self.taps = taps
        self.view_xi = view_xi

    def corners(self, axes, levels=_AXES):
        """:func:`corners` of ``axes`` with this lookup's random numbers."""
        return corners(axes, self.view_xi, levels)


def lookup(si, uv, levels, filter_type="bilinear", lod=None, stochastic="none", active=True):
    """The :class:`Lookup` at interaction ``si`` (texture coordinates ``uv`` after ``to_uv``/``tile``).

    ``stochastic``: one of :data:`STOCHASTIC`.  A lookup with a single tap
    (``nearest`` on one level) draws no texel: it is already one.
    """
    if stochastic not in STOCHASTIC:
        raise ValueError(f"stochastic must be one of {STOCHASTIC}, not {stochastic!r}")
    if stochastic == "none":
        return Lookup(taps(uv, levels, filter_type, lod, active))
    xi = lookup_random(si)
    single = filter_type == "nearest" and (len(levels) == 1 or lod is None)
    if single:
        tp = [(taps(uv, levels, filter_type, lod, active)[0][0], 1.0)]
    else:
        tp = draw_tap(uv, levels, filter_type, lod, xi[:3])
    view_xi = dict(zip(VIEW_AXES, xi[3:5])) if stochastic == "texels+view" else None
    return Lookup(tp, view_xi)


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
