"""The vector SSIM that decides MLVQ matches: its one definition, in plain numpy.

The 2014 paper compares a candidate with each codebook entry's reconstruction
by SSIM [WBSS04] "up to a scale factor".  Our definition (docs/compressor.md):

1. Both vectors are scaled to mean 1 (``v * n / sum(v)``; an all-zero vector
   becomes all ones), which factors the scale out: a match reuses the shape
   and the candidate keeps its own scale.
2. The vector of ``n = 11 * W`` values is cut into ``W`` windows: the rows of
   11 along the innermost (beta) axis of the sub-tensor, i.e. consecutive runs
   of 11 in C order.  A 1D vector is one window, a 4D texel has 1232.
3. Per window: means, population variances and covariance.  The constants
   are ``C1 = (0.01 L)**2`` and ``C2 = (0.03 L)**2`` with ``L`` the largest
   value of the scaled *candidate* (the data range of what is being encoded).
4. SSIM is the mean over the windows of
   ``(2 mx my + C1)(2 cxy + C2) / ((mx**2 + my**2 + C1)(vx + vy + C2))``.

A candidate matches an entry when SSIM >= the level's threshold; among
several, the largest SSIM wins, ties going to the lowest index.

This module is the reference the fast paths are tested against:
:mod:`compressor.vq.score` (vectorized numpy with cached window
statistics) and ``kernels/ssim.cl`` (OpenCL).

References
----------
.. [WBSS04] Z. Wang, A. Bovik, H. Sheikh, E. Simoncelli, "Image quality
   assessment: from error visibility to structural similarity", IEEE TIP 13(4), 2004.
"""
from __future__ import annotations

import numpy as np

#: Window length: the beta axis.
WINDOW = 11
#: SSIM constants relative to the data range ``L``.
K1, K2 = 0.01, 0.03


def to_mean_one(v) -> np.ndarray:
    """Scale each row of ``v`` (``(..., n)``) to mean 1 (float64); all-zero rows become ones."""
    v = np.asarray(v, dtype=np.float64)
    s = v.sum(axis=-1, keepdims=True)
    n = v.shape[-1]
    return np.where(s > 0, v * (n / np.where(s > 0, s, 1.0)), 1.0)


def data_range(candidate) -> np.ndarray:
    """``L`` of each candidate row: its largest value after scaling to mean 1."""
    return to_mean_one(candidate).max(axis=-1)


def vector_ssim(candidates, entries) -> np.ndarray:
    """SSIM of every candidate against every entry, up to a scale factor.

    Parameters
    ----------
    candidates : array_like (C, n)
        Vectors being encoded (any positive scale), ``n`` a multiple of 11.
    entries : array_like (E, n)
        Reconstructions of codebook entries.

    Returns
    -------
    ndarray (C, E) float64
        Values in [-1, 1]; 1 for vectors equal up to scale.

    Examples
    --------
    >>> x = np.arange(1.0, 23.0)[None]
    >>> float(vector_ssim(x, 3 * x)[0, 0])
    1.0
    """
    x = to_mean_one(candidates)
    y = to_mean_one(entries)
    if x.shape[-1] != y.shape[-1] or x.shape[-1] % WINDOW:
        raise ValueError(f"vectors of length {x.shape[-1]} and {y.shape[-1]}: need equal multiples of {WINDOW}")
    L = x.max(axis=-1)
    c1 = ((K1 * L) ** 2)[:, None, None]
    c2 = ((K2 * L) ** 2)[:, None, None]
    xw = x.reshape(x.shape[0], 1, -1, WINDOW)
    yw = y.reshape(1, y.shape[0], -1, WINDOW)
    mx, my = xw.mean(-1), yw.mean(-1)
    vx, vy = xw.var(-1), yw.var(-1)
    cxy = ((xw - mx[..., None]) * (yw - my[..., None])).mean(-1)
    s = (2 * mx * my + c1) * (2 * cxy + c2) / ((mx ** 2 + my ** 2 + c1) * (vx + vy + c2))
    return s.mean(-1)
