"""Small synthetic resampled BTFs for the encoder tests (until ``mlvq synth`` data is small enough).

Smooth lobes (a diffuse term with the light's cosine and a specular lobe
around the mirror direction) times a per-texel albedo; a few texels repeat
exactly, so codebook sharing must happen.
"""
from __future__ import annotations

import numpy as np

from btfcore import parameterization as param


def lobes():
    """(16, 7, 11, 11) diffuse and specular shapes on the grid."""
    phi, th, al, u = np.meshgrid(param.PHI_V, param.THETA_V, param.ALPHA, param.SIN_BETA, indexing="ij")
    cb = np.sqrt(np.clip(1 - u * u, 0, 1))
    cos_l = np.clip(np.cos(al) * cb, 0, 1)             # z of the light in the rotated frame
    diffuse = cos_l
    d2 = (al - th) ** 2 + (np.arcsin(u)) ** 2           # distance from the mirror direction
    spec = np.exp(-d2 / 0.08) * cos_l
    return diffuse.astype(np.float32), spec.astype(np.float32)


def synthetic_btf(height=4, width=4, seed=0, repeats=2, hdr=False, noise=0.0):
    """A resampled BTF ``(H, W, 16, 7, 11, 11, 3)`` float32.

    Parameters
    ----------
    repeats : int
        Texel ``i`` for ``i < repeats`` is copied to the last ``repeats`` texels.
    noise : float
        Relative multiplicative noise.
    """
    rng = np.random.default_rng(seed)
    diff, spec = lobes()
    N = height * width
    albedo = rng.uniform(0.2, 0.8, (N, 3)).astype(np.float32)
    gloss = rng.uniform(0.0, 0.6, (N, 1)).astype(np.float32)
    tilt = rng.uniform(0.8, 1.2, (N,)).astype(np.float32)
    out = (albedo[:, None, None, None, None, :] * diff[None, ..., None] ** tilt[:, None, None, None, None, None]
           + gloss[:, None, None, None, None, :] * spec[None, ..., None])
    if noise:
        out = out * (1 + noise * rng.standard_normal(out.shape).astype(np.float32))
    out = np.maximum(out, 0).astype(np.float32)
    if hdr:
        out *= 50.0
    for i in range(min(repeats, N // 2)):
        out[N - 1 - i] = out[i]
    return out.reshape(height, width, *param.GRID_SHAPE, 3)
