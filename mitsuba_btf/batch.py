"""Evaluate a BSDF on numpy batches in any variant, and a smooth analytic test BTF.

The JIT variants take whole arrays; the scalar variants are called once per
sample (Python per sample: cross-checks and small tests only).  The tests and
``bench/decode.py`` use these helpers so that every variant is driven the same way.
"""
from __future__ import annotations

import numpy as np

from btfcore import container
from btfcore import parameterization as param


def _is_scalar():
    import drjit as dr
    import mitsuba as mi

    return not dr.is_array_v(mi.Float)


def _si(uv, wi, plane=None):
    import drjit as dr
    import mitsuba as mi

    n = len(uv)
    si = dr.zeros(mi.SurfaceInteraction3f, n)
    si.uv = mi.Point2f(mi.Float(uv[:, 0]), mi.Float(uv[:, 1]))
    si.wi = mi.Vector3f(*(mi.Float(wi[:, k]) for k in range(3)))
    if plane is not None:
        _plane(si, *plane)
    return si


def _plane(si, t, s):
    """The local geometry of a plane: normal ``z``, ``dp_du = (s, 0, 0)``, ``dp_dv = (0, s, 0)``, ray length ``t``."""
    import mitsuba as mi

    si.sh_frame = mi.Frame3f(mi.Vector3f(1, 0, 0), mi.Vector3f(0, 1, 0), mi.Vector3f(0, 0, 1))
    si.dp_du = mi.Vector3f(s, 0, 0)
    si.dp_dv = mi.Vector3f(0, s, 0)
    si.t = t


def _call(method, bsdf, uv, wi, wo, plane, width):
    """``bsdf.<method>(ctx, si, wo)`` on numpy batches, in JIT variants at once, in scalar ones per sample."""
    import mitsuba as mi

    uv, wi, wo = (np.ascontiguousarray(a, dtype=np.float32) for a in (uv, wi, wo))
    ctx = mi.BSDFContext()
    fn = getattr(bsdf, method)
    if _is_scalar():
        out = np.zeros((len(uv), width))
        for k in range(len(uv)):
            si = mi.SurfaceInteraction3f()
            si.uv = mi.Point2f(*map(float, uv[k]))
            si.wi = mi.Vector3f(*map(float, wi[k]))
            if plane is not None:
                _plane(si, *map(float, plane))
            out[k] = np.array(fn(ctx, si, mi.Vector3f(*map(float, wo[k]))), dtype=np.float64).reshape(width)
        return out if width > 1 else out[:, 0]
    v = fn(ctx, _si(uv, wi, plane), mi.Vector3f(*(mi.Float(wo[:, k]) for k in range(3))))
    if width == 1:
        return np.array(v, dtype=np.float64)
    return np.stack([np.array(v[k], dtype=np.float64) for k in range(3)], axis=-1)


def eval_batch(bsdf, uv, wi, wo, plane=None):
    """``bsdf.eval`` at ``n`` points: ``uv (n, 2)``, local ``wi, wo (n, 3)`` -> ``(n, 3)`` float64.

    Parameters
    ----------
    bsdf : mi.BSDF
    uv, wi, wo : array_like
    plane : (t, s), optional
        Give the points the geometry of a plane seen from distance ``t``
        (``dp_du = (s, 0, 0)``, ``dp_dv = (0, s, 0)``, shading frame = local
        frame), which the mip level selection reads; without it ``si`` is
        zero apart from ``uv`` and ``wi`` (no footprint: level 0).

    Returns
    -------
    ndarray (n, 3)
    """
    return _call("eval", bsdf, uv, wi, wo, plane, 3)


def pdf_batch(bsdf, uv, wi, wo, plane=None):
    """``bsdf.pdf`` at ``n`` points -> ``(n,)`` float64 (see :func:`eval_batch`)."""
    return _call("pdf", bsdf, uv, wi, wo, plane, 1)


def texel_centres(texels, height, width):
    """``uv (n, 2)`` at the centres of flat texel indices ``y * W + x``."""
    texels = np.asarray(texels)
    return np.stack([((texels % width) + 0.5) / width, ((texels // width) + 0.5) / height], axis=-1)


def analytic_rgb(height, width, seed=0, exponent=6.0):
    """A smooth analytic BTF on the grid: ``(H*W, 16, 7, 11, 11, 3)`` float32.

    Per texel a random RGB albedo times ``cos(theta_l) * (0.3 + lobe)``, with a
    Phong-like lobe ``exp(exponent (r . l - 1))`` around the view's mirror
    direction ``r``; zero where the light is below the horizon.  It has the
    structure of a glossy material (a peak along the alpha axis) and is smooth,
    so interpolation and sampling tests see realistic, well-conditioned data.
    """
    rng = np.random.default_rng(seed)
    wi, wo = param.grid_directions()
    mirror = wi * np.array([-1.0, -1.0, 1.0])
    lobe = np.exp(exponent * (np.sum(mirror * wo, axis=-1) - 1.0))
    albedo = rng.uniform(0.2, 0.9, size=(height * width, 3))
    # A per-texel variation of the lobe strength, so texels differ in shape, not only colour.
    k = rng.uniform(0.5, 1.5, size=height * width)
    shape = np.clip(wo[..., 2], 0.0, None)[None] * (0.3 + k[:, None, None, None, None] * lobe[None])
    return (shape[..., None] * albedo[:, None, None, None, None, :]).astype(np.float32)


def analytic_btf(height, width, seed=0, exponent=6.0, hdr=False) -> container.BTF:
    """:func:`analytic_rgb` as a resampled :class:`btfcore.container.BTF`."""
    rgb = analytic_rgb(height, width, seed, exponent).reshape(height, width, *param.GRID_SHAPE, 3)
    return container.BTF(data=rgb, kind="resampled", hdr=hdr, metadata={"material": "analytic-phong"})
