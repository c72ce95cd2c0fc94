"""Evaluate a BSDF on numpy batches in any variant, and a smooth analytic test BTF.

The JIT variants take whole arrays; the scalar variants are called once per
sample (Python per sample: cross-checks and small tests only).  The tests and
``bench/decode.py`` use these helpers so that every variant is driven the same way.
"""
from __future__ import annotations

import numpy as np

from compressor import container
from compressor import parameterization as param


def _is_scalar():
    import drjit as dr
    import mitsuba as mi

    return not dr.is_array_v(mi.Float)


def _si(uv, wi):
    import drjit as dr
    import mitsuba as mi

    n = len(uv)
    si = dr.zeros(mi.SurfaceInteraction3f, n)
    si.uv = mi.Point2f(mi.Float(uv[:, 0]), mi.Float(uv[:, 1]))
    si.wi = mi.Vector3f(*(mi.Float(wi[:, k]) for k in range(3)))
    return si


def eval_batch(bsdf, uv, wi, wo):
    """``bsdf.eval`` at ``n`` points: ``uv (n, 2)``, local ``wi, wo (n, 3)`` -> ``(n, 3)`` float64.

    Parameters
    ----------
    bsdf : mi.BSDF
    uv, wi, wo : array_like

    Returns
    -------
    ndarray (n, 3)
    """
    import mitsuba as mi

    uv, wi, wo = (np.ascontiguousarray(a, dtype=np.float32) for a in (uv, wi, wo))
    ctx = mi.BSDFContext()
    if _is_scalar():
        out = np.zeros((len(uv), 3))
        for k in range(len(uv)):
            si = mi.SurfaceInteraction3f()
            si.uv = mi.Point2f(*map(float, uv[k]))
            si.wi = mi.Vector3f(*map(float, wi[k]))
            out[k] = np.array(bsdf.eval(ctx, si, mi.Vector3f(*map(float, wo[k]))), dtype=np.float64).reshape(3)
        return out
    v = bsdf.eval(ctx, _si(uv, wi), mi.Vector3f(*(mi.Float(wo[:, k]) for k in range(3))))
    return np.stack([np.array(v[k], dtype=np.float64) for k in range(3)], axis=-1)


def pdf_batch(bsdf, uv, wi, wo):
    """``bsdf.pdf`` at ``n`` points -> ``(n,)`` float64 (see :func:`eval_batch`)."""
    import mitsuba as mi

    uv, wi, wo = (np.ascontiguousarray(a, dtype=np.float32) for a in (uv, wi, wo))
    ctx = mi.BSDFContext()
    if _is_scalar():
        out = np.zeros(len(uv))
        for k in range(len(uv)):
            si = mi.SurfaceInteraction3f()
            si.uv = mi.Point2f(*map(float, uv[k]))
            si.wi = mi.Vector3f(*map(float, wi[k]))
            out[k] = float(bsdf.pdf(ctx, si, mi.Vector3f(*map(float, wo[k]))))
        return out
    p = bsdf.pdf(ctx, _si(uv, wi), mi.Vector3f(*(mi.Float(wo[:, k]) for k in range(3))))
    return np.array(p, dtype=np.float64)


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
    """:func:`analytic_rgb` as a resampled :class:`compressor.container.BTF`."""
    rgb = analytic_rgb(height, width, seed, exponent).reshape(height, width, *param.GRID_SHAPE, 3)
    return container.BTF(data=rgb, kind="resampled", hdr=hdr, metadata={"material": "analytic-phong"})
