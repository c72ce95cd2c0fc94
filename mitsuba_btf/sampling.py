"""Importance sampling of the light direction from the stored PDF chain (view fixed).

The MLVQ scale chain is a chain of marginals (mlvq-reference.md section 3), so
with the view fixed the sampler needs no tables beyond the codebooks:

1. pick one of the texel taps of the spatial filter
   (:func:`mitsuba_btf.filtering.taps`: one texel for ``nearest``, four for
   ``bilinear``, twice as many between two mip levels; the one drawn tap of
   a stochastic lookup) and one of the four ``(phi_v, theta_v)`` view
   corners (or the one drawn), the pair with probability proportional
   to the tap's weight times the corner's bilinear weight times its total
   luminance;
2. at that corner, sample ``alpha`` from the piecewise-linear density through the
   11 alpha masses (luminance summed over beta: the level-2 scales times the
   scales above them);
3. sample ``u = sin(beta)`` from the piecewise-linear density through the
   luminance row interpolated linearly in ``alpha`` between the two neighbouring
   alpha samples (the level-1 vectors);
4. map ``(alpha, u)`` to a direction with
   :func:`btfcore.parameterization.angles_to_view_light` (using the actual
   view azimuth).

The ``(alpha, u)`` map is equal-area, so the density over ``(alpha, u)`` is the
solid-angle density (no Jacobian).  :func:`pdf` evaluates the mixture over the
same (tap, corner) pairs of the same densities, so it is exactly the density
of :func:`sample`; and since ``eval`` sums the same taps with the same
weights, the mixture follows the filtered value's luminance.  A corner, or a row, whose luminance is zero falls back to the
uniform density over its domain, in both functions alike.

Reading the densities
---------------------
A piecewise-linear density is read lazily (:class:`_Table`, :class:`_Nodes`,
:class:`_Blend`): :func:`pl_pdf` needs the two nodes around the point and
the total, :func:`pl_sample` the total, the interval holding the target and
its two nodes.  For MLVQ tables the cumulative masses of every codebook
vector are precomputed at load (``S2_cdf``, ``P1_cdf``,
:func:`mitsuba_btf.tables.cumulative_trapezoid`), so a density costs three
gathers and a draw a four-step binary search (a blended row: two gathers a
step) instead of reading all 11 nodes.  The rows of an uncompressed tensor
have no such tables (they would be as large as the tensor); they are read
whole and searched in order.
"""
from __future__ import annotations

import math

import drjit as dr

from btfcore import parameterization as param

from . import interpolate

_ALPHA0 = -0.5 * math.pi
#: Intervals of both piecewise-linear densities (alpha and u = sin beta).
_N = param.N_ALPHA - 1
assert param.N_BETA - 1 == _N


# -------------------------------------------------- piecewise-linear densities on 11 nodes
class _Table:
    """Nodes ``factor * values[base + i]`` with cumulative masses ``factor * cdf[base + i]`` (gathered)."""

    searchable = True

    def __init__(self, values, cdf, base, factor=1.0, active=True):
        self.values, self.cdf_table, self.base, self.factor, self.active = values, cdf, base, factor, active

    def node(self, i):
        return interpolate._times(self.factor, interpolate.gather(self.values, self.base + i, self.active))

    def cdf(self, i):
        return interpolate._times(self.factor, interpolate.gather(self.cdf_table, self.base + i, self.active))

    def total(self):
        return self.cdf(_N)


class _Nodes:
    """Nodes held as a list of ``n + 1`` arrays (an uncompressed tensor's rows); searched in order."""

    searchable = False

    def __init__(self, values, dx):
        self.values, self.dx = values, dx

    def node(self, i):
        out = self.values[0]
        for j in range(1, len(self.values)):
            out = dr.select(i == j, self.values[j], out)
        return out

    def masses(self):
        return [0.5 * self.dx * (self.values[i] + self.values[i + 1]) for i in range(len(self.values) - 1)]

    def total(self):
        t = 0.0
        for m in self.masses():
            t = t + m
        return t


class _Blend:
    """``w0 * d0 + w1 * d1`` of two densities' nodes (the row interpolated in alpha)."""

    def __init__(self, d0, w0, d1, w1):
        self.parts = ((d0, w0), (d1, w1))
        self.searchable = d0.searchable and d1.searchable
        if not self.searchable:
            self.values, self.dx = [w0 * a + w1 * b for a, b in zip(d0.values, d1.values)], d0.dx

    def _sum(self, f):
        (d0, w0), (d1, w1) = self.parts
        return w0 * f(d0) + w1 * f(d1)

    def node(self, i):
        return self._sum(lambda d: d.node(i)) if self.searchable else _Nodes.node(self, i)

    def cdf(self, i):
        return self._sum(lambda d: d.cdf(i))

    def total(self):
        return self._sum(lambda d: d.total()) if self.searchable else _Nodes.total(self)

    def masses(self):
        return _Nodes.masses(self)


def _find(d, target):
    """The interval ``i`` of ``d`` holding ``target`` (cumulative mass) and the mass before it.

    The largest ``i`` with ``cdf(i) <= target``; since ``target`` is below the
    total, that interval's mass is positive (empty intervals are never chosen).
    Tables: a binary search (four gathers); node lists: a scan in order.
    """
    scalar = interpolate.is_scalar()
    if d.searchable:
        lo, base = _uint(0), 0.0
        for step in (8, 4, 2, 1):
            cand = lo + step
            c = d.cdf(dr.minimum(cand, _N - 1))
            take = (cand <= _N - 1) & (c <= target)
            lo = (cand if take else lo) if scalar else dr.select(take, cand, lo)
            base = dr.select(take, c, base)
        return lo, base
    acc, chosen, base = 0.0, _uint(0), 0.0
    for i, m in enumerate(d.masses()):
        take = (target >= acc) & (m > 0.0)
        chosen = (i if take else chosen) if scalar else dr.select(take, _uint(i), chosen)
        base = dr.select(take, acc, base)
        acc = acc + m
    return chosen, base


def _uint(x):
    import mitsuba as mi

    return int(x) if interpolate.is_scalar() else mi.UInt32(x)


def pl_sample(d, x0: float, dx: float, xi):
    """Sample the piecewise-linear density ``d`` (unnormalized) on ``[x0, x0 + 10 dx]`` with ``xi`` in ``[0, 1)``.

    Where its total is zero the density is uniform.
    """
    total = d.total()
    empty = total <= 0.0
    target = xi * dr.select(empty, 1.0, total)
    i, base = _find(d, target)
    a, b = d.node(i), d.node(i + 1)
    r = (target - base) * (1.0 / dx)
    # Solve (b - a)/2 t^2 + a t = r on [0, 1]; this form is stable for b == a and a == 0.
    den = a + dr.safe_sqrt(a * a + 2.0 * (b - a) * r)
    t = dr.select(den > 0.0, 2.0 * r / dr.select(den > 0.0, den, 1.0), 0.0)
    t = dr.clip(t, 0.0, 1.0)
    x = x0 + (_to_float(i) + t) * dx
    return dr.select(empty, x0 + xi * (_N * dx), x)


def _to_float(i):
    import mitsuba as mi

    return float(i) if interpolate.is_scalar() else mi.Float(i)


def _cell(x, x0, dx):
    """``(i, f, inside)``: the interval of ``x`` (clamped), the position in it, and whether ``x`` is in the domain."""
    g = (x - x0) * (1.0 / dx)
    inside = (g >= 0.0) & (g <= _N)
    i = dr.clip(dr.floor(g), 0.0, _N - 1.0)
    return interpolate.to_uint(i), g - i, inside


def pl_pdf(d, x0: float, dx: float, x, cell=None):
    """Density at ``x`` of the distribution :func:`pl_sample` draws from (``cell``: :func:`_cell` of ``x``)."""
    i, f, inside = cell if cell is not None else _cell(x, x0, dx)
    total = d.total()
    empty = total <= 0.0
    a, b = d.node(i), d.node(i + 1)
    value = dr.select(empty, 1.0 / (_N * dx), (a + f * (b - a)) / dr.select(empty, 1.0, total))
    return dr.select(inside, value, 0.0)


# -------------------------------------------------- the densities of one view corner, per table kind
def _mlvq_alpha(t, handle, active):
    e, s = handle
    return _Table(t["S2"], t["S2_cdf"], e * param.N_ALPHA, s, active)


def _mlvq_row(t, handle, ia, active):
    """The beta row of alpha sample ``ia`` and its weight (its alpha node: the row holds level-1 values)."""
    e, s = handle
    o = e * param.N_ALPHA + ia
    if t["scheme"] == 1:
        row, s2 = interpolate.gather(t["R2_row"], o, active), interpolate.gather(t["S2"], o, active)
    else:  # the row and the scale are the two fields of one P2 pair: one packet
        row, s2 = interpolate.gather_pair(t["P2"], o, active)
    return _Table(t["P1"], t["P1_cdf"], row * param.N_BETA, 1.0, active), s * s2


def _dense_alpha(t, handle, active):
    ov, _ = handle
    return _Table(t["A"], t["A_cdf"], ov * param.N_ALPHA, 1.0, active)


def _dense_row(t, handle, ia, active):
    ov, _ = handle
    o = (ov * param.N_ALPHA + ia) * param.N_BETA
    return _Nodes([interpolate.gather(t["Y"], o + b, active) for b in range(param.N_BETA)], param.D_U), 1.0


#: The densities of each table kind: (alpha, row).
DENSITIES = {"mlvq": (_mlvq_alpha, _mlvq_row), "resampled": (_dense_alpha, _dense_row)}


def _row_density(t, handle, cell_alpha, active):
    """The beta row at ``alpha``: the two neighbouring alpha rows blended linearly (``cell_alpha`` of alpha)."""
    row = DENSITIES[t["kind"]][1]
    a0, fa, _ = cell_alpha
    d0, w0 = row(t, handle, a0, active)
    d1, w1 = row(t, handle, a0 + 1, active)
    return _Blend(d0, (1.0 - fa) * w0, d1, fa * w1)


# ---------------------------------------------------------------- the mixture
def _view_corners(fetchers, t, taps, view, active):
    """The (tap, view corner) pairs: their handles and selection probabilities.

    ``taps`` is ``[(texel, weight)]`` from :func:`mitsuba_btf.filtering.taps`
    (or the one drawn tap), ``view`` the view's corners ``{4: [(ip, w)], 3:
    [(it, w)]}`` (:func:`mitsuba_btf.filtering.corners`: two each, or the
    drawn one).  A tap of zero weight gets probability zero and reads nothing
    (masked gathers).  A single pair has probability 1 (Python ``1.0``).
    """
    fetch_view = fetchers[1]
    out = []
    for texel, w_tap in taps:
        on = active & (w_tap > 0.0) if not isinstance(w_tap, float) else active
        for ip, w_p in view[4]:
            for it, w_t in view[3]:
                handle = fetch_view(t, texel, ip, it, on)
                w = interpolate._times(interpolate._times(w_tap, w_p), w_t)
                out.append((handle, w, interpolate._times(w, handle[1])))
    if len(out) == 1:
        return [out[0][0]], [1.0]
    q_sum = 0.0
    for _, _, q in out:
        q_sum = q_sum + q
    use_lum = q_sum > 0.0
    # Fallback when every pair is black: the filter and bilinear weights alone.
    probs = [dr.select(use_lum, q / dr.select(use_lum, q_sum, 1.0), w) for _, w, q in out]
    return [h for h, _, _ in out], probs


def _corner_density(t, handle, alpha, u, active):
    """Density over ``(alpha, u)`` of one view corner."""
    cell = _cell(alpha, _ALPHA0, param.D_ALPHA)
    g = pl_pdf(DENSITIES[t["kind"]][0](t, handle, active), _ALPHA0, param.D_ALPHA, alpha, cell)
    return g * pl_pdf(_row_density(t, handle, cell, active), -1.0, param.D_U, u)


def pdf(fetchers, t, taps, view, wi, wo, active=True):
    """Solid-angle density of :func:`sample` at light direction ``wo`` (zero below the horizon).

    ``taps``: the filter's ``[(texel, weight)]`` (:func:`mitsuba_btf.filtering.taps`);
    ``view``: the view's corners (see :func:`_view_corners`).
    """
    xp = param.drjit_ops()
    _, _, alpha, u = param.view_light_to_angles((wi.x, wi.y, wi.z), (wo.x, wo.y, wo.z), xp)
    handles, probs = _view_corners(fetchers, t, taps, view, active)
    p = None  # the first term starts the sum (no traced 0 + x); a Python float test would fail in scalar variants
    for h, q in zip(handles, probs):
        on = active & (q > 0.0) if not isinstance(q, float) else active
        d = interpolate._times(q, _corner_density(t, h, alpha, u, on))
        p = d if p is None else p + d
    return dr.select(active & (wi.z > 0.0) & (wo.z > 0.0), p, 0.0)


def sample(fetchers, t, taps, view, wi, sample1, sample2, active=True):
    """Draw a light direction for view ``wi`` (``taps`` and ``view`` as in :func:`pdf`).

    Returns
    -------
    wo : tuple (x, y, z)
        Local light direction (always on or above the horizon).
    """
    handles, probs = _view_corners(fetchers, t, taps, view, active)
    # Choose the (tap, corner) pair with sample1 (cumulative search).
    idx, s = handles[0]
    acc = probs[0]
    for h, q in zip(handles[1:], probs[1:]):
        take = (sample1 >= acc) & (q > 0.0)
        idx = dr.select(take, h[0], idx)
        s = dr.select(take, h[1], s)
        acc = acc + q
    handle = (idx, s)
    alpha = pl_sample(DENSITIES[t["kind"]][0](t, handle, active), _ALPHA0, param.D_ALPHA, sample2[0])
    cell = _cell(alpha, _ALPHA0, param.D_ALPHA)
    u = pl_sample(_row_density(t, handle, cell, active), -1.0, param.D_U, sample2[1])
    xp = param.drjit_ops()
    theta_v, phi_v = param.local_to_spherical(wi.x, wi.y, wi.z, xp)
    _, wo = param.angles_to_view_light(phi_v, theta_v, alpha, u, xp)
    return wo
