"""Decoding in Dr.Jit: the corner interpolator and the two fetchers behind it.

Conventions (mlvq-reference.md section 6)
-----------------------------------------
* Texels: a flat texel index (``y * W + x``, mip levels after level 0),
  chosen by :mod:`mitsuba_btf.filtering` (nearest, bilinear, mip levels);
  this module decodes one texel at a time.
* Linear interpolation in ``phi_v`` (periodic, 16 samples), ``theta_v``
  (clamped to ``[0, 90] deg``), ``alpha`` and ``u = sin beta`` (both clamped to
  their grid): ``2 x 2 x 2 x 2 = 16`` corners.  Every corner is decoded to RGB
  (luminance and chroma recombined in the file's colour model by
  :func:`btfcore.colour.lum_chroma_to_rgb`) before it is weighted, which is
  exactly a multilinear interpolation of the RGB tensor.
* The corners of a lookup come as ``{lv: [(index, weight), ...]}``
  (:func:`mitsuba_btf.filtering.corners`): two per axis for the exact
  interpolation, one (weight 1) where the filter drew it, so a fully drawn
  lookup is one codebook chain.

A *fetcher* decodes the corners of one lookup, ``fetch(tables, texel,
corners, active) -> {(bp, bt, ba, bb): (r, g, b)}`` (``b*`` the position in
each axis's list):

* :func:`mlvq_corners` walks the codebook chain as a tree: the level-4 entry is
  shared by all corners, level 3 by the two ``phi_v`` branches, and so on, so a
  lookup costs ``1 + 2 + 4 + 8 + 16`` dependent gathers per chain instead of
  ``16 x 5`` (one chain when every axis has one corner);
* :func:`dense_corners` reads the uncompressed tensor.

All code is written once for every variant: in JIT variants the arrays are
Dr.Jit arrays and :func:`gather` is ``dr.gather``; in scalar variants they are
Python numbers and lists.
"""
from __future__ import annotations

import itertools

import drjit as dr
import mitsuba as mi

from btfcore import colour
from btfcore import parameterization as param

DIMS = param.LEVEL_DIMS
_N_SAMPLES = param.N_GRID


# ------------------------------------------------------------------- gathers
def is_scalar() -> bool:
    """Whether the current variant is a scalar (one sample per call) variant."""
    return not dr.is_array_v(mi.Float)


class PairTable:
    """A device table of two fields per row (:class:`mitsuba_btf.tables.Pairs`), read by :func:`gather_pair`.

    ``words``: the interleaved 32-bit words (``mi.UInt32``, or ``mi.Float``
    when both fields are values); in scalar variants a list of the two
    fields' lists.  ``kinds``: ``"index"`` or ``"value"`` per field.
    """

    def __init__(self, words, kinds):
        self.words, self.kinds = words, tuple(kinds)

    def field(self, j: int) -> "Field":
        """Field ``j`` alone, for :func:`gather`."""
        return Field(self, j)


class Field:
    """One field of a :class:`PairTable` (word ``2 i + j`` of row ``i``), for readers that need only it."""

    def __init__(self, pairs: PairTable, j: int):
        self.pairs, self.j = pairs, j


def _as_kind(word, kind):
    """A gathered 32-bit word as the field's type (``mi.UInt32`` index or ``mi.Float`` value)."""
    if kind == "index":
        return word if isinstance(word, mi.UInt32) else dr.reinterpret_array(mi.UInt32, word)
    return word if isinstance(word, mi.Float) else dr.reinterpret_array(mi.Float, word)


def gather_pair(table: PairTable, index, active=True):
    """Both fields of row ``index`` of a :class:`PairTable`: one packet gather (8 consecutive bytes per lane).

    Dr.Jit's LLVM backend reads ``dr.gather(Array2x, ...)`` of a flat array
    as one vector load per lane and a shuffle (a "packet" gather), which
    costs about what one 32-bit gather does.
    """
    if is_scalar():
        a, b = table.words
        return (a[int(index)], b[int(index)]) if active else (a[0] * 0, b[0] * 0)
    floats = isinstance(table.words, mi.Float)
    v = dr.gather(mi.Array2f if floats else mi.Array2u, table.words, index, active)
    return _as_kind(v.x, table.kinds[0]), _as_kind(v.y, table.kinds[1])


def gather(table, index, active=True):
    """Read ``table[index]`` as ``mi.Float`` / ``mi.UInt32`` (0 where inactive).

    ``dr.gather`` of scalar types is unsupported in scalar variants, so there
    the table is a Python list and is indexed directly.  Half-float tables
    (uncompressed float16 containers) are :class:`mitsuba_btf.tables.HalfTable`:
    the 32-bit word holding the half is gathered and the half widened
    (:func:`half_to_float`).  A :class:`Field` reads one word of a pair row.
    """
    if isinstance(table, list):
        return table[int(index)] if active else table[0] * 0
    if isinstance(table, (mi.UInt32, mi.Float)):
        return dr.gather(type(table), table, index, active)
    if isinstance(table, Field):
        if is_scalar():
            return gather(table.pairs.words[table.j], index, active)
        word = dr.gather(type(table.pairs.words), table.pairs.words, index * 2 + table.j, active)
        return _as_kind(word, table.pairs.kinds[table.j])
    word = dr.gather(mi.UInt32, table.words, index >> 1, active)  # a HalfTable (mitsuba_btf.tables)
    return half_to_float(dr.select((index & 1) == 1, word >> 16, word & 0xFFFF))


def half_to_float(bits):
    """``mi.Float`` of IEEE half-float bit patterns (the low 16 bits of ``bits``; finite values).

    Normal halves move their exponent from bias 15 to bias 127 (add 112 << 23
    to the shifted bits); subnormals (exponent 0) are their mantissa times
    2**-24, computed in float arithmetic (no float32 subnormal is formed, so
    flush-to-zero modes cannot lose them).
    """
    mag = bits & 0x7FFF
    normal = dr.reinterpret_array(mi.Float, (mag << 13) + 0x38000000)
    sub = mi.Float(mag) * (2.0 ** -24)
    f = dr.select(mag < 0x400, sub, normal)
    return dr.select((bits & 0x8000) != 0, -f, f)


def to_uint(x):
    """Convert a non-negative float (already floored and clamped above) to ``mi.UInt32``.

    NaN (from a NaN uv or direction) becomes 0, so no lane, active or not, can
    form an out-of-bounds index: every caller clamps the upper end already.
    """
    if is_scalar():
        return int(x) if x >= 0 else 0
    return mi.UInt32(dr.select(x >= 0, x, 0.0))


# ------------------------------------------------------------------- lookup
def _clamped_axis(g, n):
    """Two neighbours and the weight of the second, ``g`` clamped to ``[0, n - 1]``."""
    g = dr.clip(g, 0.0, n - 1.0)
    f0 = dr.minimum(dr.floor(g), n - 2.0)
    return to_uint(f0), to_uint(f0 + 1.0), g - f0


def grid_axes(wi, wo):
    """Corner indices and weights of a (view, light) pair on the grid.

    Parameters
    ----------
    wi, wo : mi.Vector3f
        Local view and light directions.

    Returns
    -------
    dict
        ``{lv: (i0, i1, w1)}`` for the axis of each level (4: ``phi_v``,
        3: ``theta_v``, 2: ``alpha``, 1: ``beta``); the corner weights are
        ``1 - w1`` and ``w1``.
    """
    xp = param.drjit_ops()
    gp, gt, ga, gb = param.view_light_to_grid((wi.x, wi.y, wi.z), (wo.x, wo.y, wo.z), xp)
    fp = dr.floor(gp)
    wp = gp - fp
    p0 = dr.select(fp >= param.N_PHI_V, fp - param.N_PHI_V, fp)
    p0 = dr.select(p0 < 0, p0 + param.N_PHI_V, p0)
    p1 = dr.select(p0 + 1.0 >= param.N_PHI_V, p0 + 1.0 - param.N_PHI_V, p0 + 1.0)
    return {
        4: (to_uint(p0), to_uint(p1), wp),
        3: _clamped_axis(gt, param.N_THETA_V),
        2: _clamped_axis(ga, param.N_ALPHA),
        1: _clamped_axis(gb, param.N_BETA),
    }


CORNERS = tuple(itertools.product((0, 1), repeat=4))
_AXES = (4, 3, 2, 1)


def exact_corners(axes):
    """Both neighbours of every axis of :func:`grid_axes`, weighted: ``{lv: [(i0, 1 - w1), (i1, w1)]}``."""
    return {lv: [(i0, 1.0 - w1), (i1, w1)] for lv, (i0, i1, w1) in axes.items()}


def _times(a, b):
    """``a * b``, skipping the Python ``1.0`` of a drawn corner (no multiply traced)."""
    if isinstance(b, float) and b == 1.0:
        return a
    if isinstance(a, float) and a == 1.0:
        return b
    return a * b


def corner_weights(corners):
    """``[(bits, weight)]`` of every corner of ``corners`` (the product of its axes' weights)."""
    out = []
    for bits in itertools.product(*(range(len(corners[lv])) for lv in _AXES)):
        w = 1.0
        for lv, bit in zip(_AXES, bits):
            w = _times(w, corners[lv][bit][1])
        out.append((bits, w))
    return out


def interpolate(fetch, tables, texel, corners, active=True):
    """Weighted sum of the corners decoded by ``fetch``: RGB as a tuple ``(r, g, b)``.

    ``corners``: ``{lv: [(index, weight), ...]}`` (:func:`exact_corners`,
    :func:`mitsuba_btf.filtering.corners`).
    """
    decoded = fetch(tables, texel, corners, active)
    r = g = b = None  # the first corner starts the sums (no traced 0 + x; a float test fails in scalar variants)
    for bits, w in corner_weights(corners):
        cr, cg, cb = decoded[bits]
        if r is None:
            r, g, b = _times(w, cr), _times(w, cg), _times(w, cb)
        else:
            r, g, b = r + _times(w, cr), g + _times(w, cg), b + _times(w, cb)
    return r, g, b


# ------------------------------------------------------------------ fetchers
def mlvq_corners(t, texel, corners, active=True):
    """Decode the corners from MLVQ tables (a dict from :meth:`MLVQTables.to_variant`).

    ``t`` also holds ``"scheme"`` and ``"model"``.  Every (index, scale) pair
    and chroma point is one packet gather (:func:`gather_pair`).
    """
    k = t["scheme"]
    xp = param.drjit_ops()
    states = [((), *gather_pair(t["tex"], texel, active))]
    for lv in range(4, k, -1):  # upper levels: (index into the level below, scale)
        dim, new = DIMS[lv], []
        for bits, idx, s in states:
            for bit, (pos, _) in enumerate(corners[lv]):
                i_next, s_next = gather_pair(t[f"U{lv}"], idx * dim + pos, active)
                new.append((bits + (bit,), i_next, s * s_next))
        states = new
    # Codebook M splits every chain into luminance and chroma at level k.
    states = [(bits, *gather_pair(t["M"], idx, active), s) for bits, idx, s in states]
    for lv in range(k, 0, -1):
        dim, new = DIMS[lv], []
        for bits, li, ci, s in states:
            for bit, (pos, _) in enumerate(corners[lv]):
                ol, oc = li * dim + pos, ci * dim + pos
                c_next = gather(t[f"C{lv}_idx"], oc, active)
                if lv > 1:
                    l_next, s_next = gather_pair(t[f"P{lv}"], ol, active)
                    new.append((bits + (bit,), l_next, c_next, s * s_next))
                else:
                    new.append((bits + (bit,), None, c_next, s * gather(t["P1"], ol, active)))
        states = new
    out = {}
    for bits, _, ci, y in states:
        out[bits] = colour.lum_chroma_to_rgb(y, gather_pair(t["C0"], ci, active), t["model"], xp=xp)
    return out


def _dense_offset(texel, ip, it, ia, ib):
    """Flat grid-sample index of the resampled tensor (one luminance per sample)."""
    return (((texel * param.N_PHI_V + ip) * param.N_THETA_V + it) * param.N_ALPHA + ia) * param.N_BETA + ib


def dense_corners(t, texel, corners, active=True):
    """Decode the corners from a resampled tensor (:class:`DenseTables`)."""
    out = {}
    for bits, _ in corner_weights(corners):
        ip, it, ia, ib = (corners[lv][bit][0] for lv, bit in zip(_AXES, bits))
        o = _dense_offset(texel, ip, it, ia, ib) * 3
        out[bits] = tuple(gather(t["rgb"], o + c, active) for c in range(3))
    return out


# ------------------------------------------- luminance tables for the sampler
def mlvq_view(t, texel, ip, it, active=True):
    """Walk the luminance chain to the level-2 entry of one view sample.

    Returns
    -------
    handle : tuple
        ``(entry, scale)``: the level-2 entry (``U2`` when the scheme is 1,
        else ``P2``) and the product of the scales above it, which is the
        view sample's total luminance (the sum of its 11 x 11 grid values).
    """
    k = t["scheme"]
    idx, s = gather_pair(t["tex"], texel, active)
    for lv, pos in ((4, ip), (3, it)):
        if lv == k:
            idx = gather(t["M"].field(0), idx, active)
        name = "U" if lv > k else "P"
        idx, s_next = gather_pair(t[f"{name}{lv}"], idx * DIMS[lv] + pos, active)
        s = s * s_next
    if k == 2:
        idx = gather(t["M"].field(0), idx, active)
    return idx, s


def dense_view(t, texel, ip, it, active=True):
    """Handle of a view sample in a resampled tensor: ``(view offset, total luminance)``."""
    ov = (texel * param.N_PHI_V + ip) * param.N_THETA_V + it
    return ov, gather(t["V"], ov, active)


#: The fetcher set of each table kind: (corners, view); the sampler's densities are in
#: :data:`mitsuba_btf.sampling.DENSITIES`.
FETCHERS = {
    "mlvq": (mlvq_corners, mlvq_view),
    "resampled": (dense_corners, dense_view),
}


def device_tables(host):
    """Arrays of the current variant for a :mod:`mitsuba_btf.tables` object, plus its metadata."""
    t = host.to_variant()
    t["model"] = host.colour_model
    t["kind"] = host.kind
    t["scheme"] = k = getattr(host, "scheme", 0)
    # The sampler's level-2 scales (alpha nodes) and the level-1 row of each of their components.
    if t["kind"] == "mlvq":
        level2 = t["U2" if k == 1 else "P2"]
        t["S2"] = level2.field(1)
        t["R2_row"] = t["R2"] if k == 1 else level2.field(0)
    return t


def evaluate(host_or_dev, kind, texel, wi, wo, active=True):
    """RGB BTF value at a texel for local directions (no horizon masking, no scale)."""
    fetch = FETCHERS[kind][0]
    return interpolate(fetch, host_or_dev, texel, exact_corners(grid_axes(wi, wo)), active)


__all__ = ["gather", "gather_pair", "PairTable", "Field", "grid_axes", "exact_corners", "corner_weights", "interpolate", "mlvq_corners",
           "dense_corners", "FETCHERS", "device_tables", "evaluate", "CORNERS"]
