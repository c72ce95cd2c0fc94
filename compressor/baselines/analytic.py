"""A small analytic resampled BTF for benchmarks and sweeps when no rendered material is at hand.

"Glossy tiles with grout": per texel an albedo (two tile colours, darker
grout lines), a bump-mapped normal (periodic sine bumps, grout recessed),
Lambert plus a normalized Blinn-Phong lobe, evaluated at every grid
direction of :func:`btfcore.parameterization.grid_directions`.  The value
contains the light's cosine like every BTF here (reflected radiance per unit
beam irradiance).  Optional multiplicative Gaussian noise stands in for the
camera or Monte Carlo noise of real data (mlvq-reference.md section 1).

It has no shadowing or inter-reflection: it is easier to compress than a
rendered or measured material and is labelled as such wherever it is used.
"""
from __future__ import annotations

import numpy as np

from btfcore import parameterization as param
from btfcore.container import BTF


def tiles(n: int = 8, *, noise: float = 0.01, seed: int = 0, exponent: float = 40.0) -> BTF:
    """An ``n x n`` texel analytic "tiles" BTF, float32, LDR.

    Parameters
    ----------
    n : int
        Texels per side (the pattern has two tiles per side).
    noise : float
        Relative RMS of the multiplicative noise (0 for none).
    seed : int
    exponent : float
        Blinn-Phong exponent of the glossy lobe.
    """
    rng = np.random.default_rng(seed)
    yy, xx = (np.mgrid[0:n, 0:n] + 0.5) / n
    tile = ((np.floor(xx * 2) + np.floor(yy * 2)) % 2).astype(int)
    fx, fy = (xx * 2) % 1.0, (yy * 2) % 1.0
    grout = (np.minimum(np.minimum(fx, 1 - fx), np.minimum(fy, 1 - fy)) < 0.08)
    albedo = np.where(tile[..., None] == 0, [0.7, 0.25, 0.15], [0.2, 0.35, 0.6])
    albedo = np.where(grout[..., None], [0.3, 0.3, 0.28], albedo)
    ks = np.where(grout, 0.02, 0.25)
    # bump normals: slopes of a periodic height field
    gx = 0.25 * np.cos(2 * np.pi * 2 * xx) * np.sin(2 * np.pi * 2 * yy)
    gy = 0.25 * np.sin(2 * np.pi * 2 * xx) * np.cos(2 * np.pi * 2 * yy)
    nrm = np.stack([-gx, -gy, np.ones_like(gx)], axis=-1)
    nrm /= np.linalg.norm(nrm, axis=-1, keepdims=True)
    wi, wo = param.grid_directions()                       # (16, 7, 11, 11, 3)
    h = wi + wo
    h /= np.maximum(np.linalg.norm(h, axis=-1, keepdims=True), 1e-12)
    above = (wi[..., 2] > 1e-6) & (wo[..., 2] > 1e-6)
    n_flat = nrm.reshape(-1, 3)
    cos_l = np.clip(np.einsum("tc,...c->t...", n_flat, wo), 0.0, None)
    cos_h = np.clip(np.einsum("tc,...c->t...", n_flat, h), 0.0, None)
    spec = ks.reshape(-1)[:, None, None, None, None] * (exponent + 2) / (2 * np.pi) * cos_h ** exponent
    val = (albedo.reshape(-1, 1, 1, 1, 1, 3) / np.pi + spec[..., None]) * (cos_l * above)[..., None]
    if noise > 0:
        val = val * np.clip(1.0 + noise * rng.standard_normal(val.shape), 0.0, None)
    data = val.reshape(n, n, *param.GRID_SHAPE, 3).astype(np.float32)
    return BTF(data=data, kind="resampled", hdr=False,
               metadata={"material": "analytic-tiles", "noise": noise, "seed": seed, "texels": n})
