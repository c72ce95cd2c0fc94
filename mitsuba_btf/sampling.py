"""Importance sampling of the light direction from the stored PDF chain (view fixed).

The MLVQ scale chain is a chain of marginals (mlvq-reference.md section 3), so
with the view fixed the sampler needs no tables beyond the codebooks:

1. pick one of the texel taps of the spatial filter
   (:func:`mitsuba_btf.filtering.taps`: one texel for ``nearest``, four for
   ``bilinear``, twice as many between two mip levels) and one of the four
   ``(phi_v, theta_v)`` view corners, the pair with probability proportional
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
"""
from __future__ import annotations

import math

import drjit as dr

from btfcore import parameterization as param

from . import interpolate

_ALPHA0 = -0.5 * math.pi


# -------------------------------------------------- piecewise-linear 1D densities
def _nodes(v, dx):
    """Node values (uniform fallback when the total is zero) and the total integral."""
    total = 0.0
    for i in range(len(v) - 1):
        total = total + 0.5 * dx * (v[i] + v[i + 1])
    empty = total <= 0.0
    v = [dr.select(empty, 1.0, vi) for vi in v]
    total = dr.select(empty, dx * (len(v) - 1), total)
    return v, total


def pl_sample(v, x0: float, dx: float, xi):
    """Sample the piecewise-linear density through node values ``v`` (unnormalized).

    Parameters
    ----------
    v : list
        ``n + 1`` non-negative node values at ``x0 + i dx``.
    xi : float array in ``[0, 1)``

    Returns
    -------
    x : float array in ``[x0, x0 + n dx]``
    """
    v, total = _nodes(v, dx)
    target = xi * total
    acc = 0.0
    chosen, base, a, b = 0.0, 0.0, v[0], v[1]
    for i in range(len(v) - 1):
        m = 0.5 * dx * (v[i] + v[i + 1])
        take = (target >= acc) & (m > 0.0)
        chosen = dr.select(take, float(i), chosen)
        base = dr.select(take, acc, base)
        a = dr.select(take, v[i], a)
        b = dr.select(take, v[i + 1], b)
        acc = acc + m
    r = (target - base) * (1.0 / dx)
    # Solve (b - a)/2 t^2 + a t = r on [0, 1]; this form is stable for b == a and a == 0.
    den = a + dr.safe_sqrt(a * a + 2.0 * (b - a) * r)
    t = dr.select(den > 0.0, 2.0 * r / dr.select(den > 0.0, den, 1.0), 0.0)
    t = dr.clip(t, 0.0, 1.0)
    return x0 + (chosen + t) * dx


def pl_pdf(v, x0: float, dx: float, x):
    """Density at ``x`` of the distribution :func:`pl_sample` draws from."""
    v, total = _nodes(v, dx)
    n = len(v) - 1
    g = (x - x0) * (1.0 / dx)
    inside = (g >= 0.0) & (g <= n)
    i = dr.clip(dr.floor(g), 0.0, n - 1.0)
    f = g - i
    value = 0.0
    for j in range(n):
        value = dr.select(i == j, v[j] + f * (v[j + 1] - v[j]), value)
    return dr.select(inside, value / total, 0.0)


# ---------------------------------------------------------------- the mixture
def _view_corners(fetchers, t, taps, axes, active):
    """The (tap, view corner) pairs: their handles and selection probabilities.

    ``taps`` is ``[(texel, weight)]`` from :func:`mitsuba_btf.filtering.taps`.
    A tap of zero weight gets probability zero and reads nothing (masked gathers).
    """
    view = fetchers[1]
    ip0, ip1, wp = axes[4]
    it0, it1, wt = axes[3]
    out = []
    for texel, w_tap in taps:
        on = active & (w_tap > 0.0)
        for ip, w_p in ((ip0, 1.0 - wp), (ip1, wp)):
            for it, w_t in ((it0, 1.0 - wt), (it1, wt)):
                handle = view(t, texel, ip, it, on)
                w = w_tap * w_p * w_t
                out.append((handle, w, w * handle[1]))
    q_sum = 0.0
    for _, _, q in out:
        q_sum = q_sum + q
    use_lum = q_sum > 0.0
    # Fallback when every pair is black: the filter and bilinear weights alone.
    probs = [dr.select(use_lum, q / dr.select(use_lum, q_sum, 1.0), w) for _, w, q in out]
    return [h for h, _, _ in out], probs


def _corner_density(fetchers, t, handle, alpha, u, active):
    """Density over ``(alpha, u)`` of one view corner."""
    _, _, alpha_masses, beta_row = fetchers
    g = pl_pdf(alpha_masses(t, handle, active), _ALPHA0, param.D_ALPHA, alpha)
    a0, a1, fa = interpolate._clamped_axis((alpha - _ALPHA0) * (1.0 / param.D_ALPHA), param.N_ALPHA)
    r0 = beta_row(t, handle, a0, active)
    r1 = beta_row(t, handle, a1, active)
    row = [x0 + fa * (x1 - x0) for x0, x1 in zip(r0, r1)]
    return g * pl_pdf(row, -1.0, param.D_U, u)


def pdf(fetchers, t, taps, wi, wo, axes, active=True):
    """Solid-angle density of :func:`sample` at light direction ``wo`` (zero below the horizon).

    ``taps``: the filter's ``[(texel, weight)]`` (:func:`mitsuba_btf.filtering.taps`).
    """
    xp = param.drjit_ops()
    _, _, alpha, u = param.view_light_to_angles((wi.x, wi.y, wi.z), (wo.x, wo.y, wo.z), xp)
    handles, probs = _view_corners(fetchers, t, taps, axes, active)
    p = 0.0
    for h, q in zip(handles, probs):
        p = p + q * _corner_density(fetchers, t, h, alpha, u, active & (q > 0.0))
    return dr.select(active & (wi.z > 0.0) & (wo.z > 0.0), p, 0.0)


def sample(fetchers, t, taps, wi, axes, sample1, sample2, active=True):
    """Draw a light direction for view ``wi`` (``taps`` as in :func:`pdf`).

    Returns
    -------
    wo : tuple (x, y, z)
        Local light direction (always on or above the horizon).
    """
    _, _, alpha_masses, beta_row = fetchers
    handles, probs = _view_corners(fetchers, t, taps, axes, active)
    # Choose the (tap, corner) pair with sample1 (cumulative search).
    idx, s = handles[0]
    acc = probs[0]
    for h, q in zip(handles[1:], probs[1:]):
        take = (sample1 >= acc) & (q > 0.0)
        idx = dr.select(take, h[0], idx)
        s = dr.select(take, h[1], s)
        acc = acc + q
    handle = (idx, s)
    alpha = pl_sample(alpha_masses(t, handle, active), _ALPHA0, param.D_ALPHA, sample2[0])
    a0, a1, fa = interpolate._clamped_axis((alpha - _ALPHA0) * (1.0 / param.D_ALPHA), param.N_ALPHA)
    r0 = beta_row(t, handle, a0, active)
    r1 = beta_row(t, handle, a1, active)
    row = [x0 + fa * (x1 - x0) for x0, x1 in zip(r0, r1)]
    u = pl_sample(row, -1.0, param.D_U, sample2[1])
    xp = param.drjit_ops()
    theta_v, phi_v = param.local_to_spherical(wi.x, wi.y, wi.z, xp)
    _, wo = param.angles_to_view_light(phi_v, theta_v, alpha, u, xp)
    return wo
