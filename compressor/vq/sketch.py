"""Short vectors that stand for long ones in the candidate search: truncated separable DCTs.

The search index (:mod:`compressor.vq.index`) proposes candidates by L2
distance; exact SSIM (or the chroma error) decides among them.  A level-4
node has 13,552 samples and a level-3 node 847, too long to index as they
are, so each node is indexed by a *sketch*: its samples arranged on the
node's own axes (``phi_v x theta_v x alpha x beta`` below the level), an
orthonormal DCT-II along every axis, and only the lowest ``keep`` coefficients
of each axis.

Why a truncated DCT:

* it is orthonormal, so the L2 distance of two sketches is a lower bound of
  the L2 distance of the vectors (Parseval): a pair the sketch calls far is
  far;
* BTF slices are smooth along every axis, so most of their energy lies in
  the low coefficients, while Monte Carlo and camera noise (which SSIM and the
  renders forgive most) is spread over all of them;
* it is fixed (no training on the data), deterministic and costs a few small
  matrix products.

Which coefficients are kept, per level, is :data:`LUM_KEEP` and
:data:`CHROMA_KEEP`; the recall they give against exhaustive search is
measured in docs/compressor.md ("Candidate search").
"""
from __future__ import annotations

import functools

import numpy as np

from btfcore import parameterization as param

#: Axis lengths below a node of each level (outermost first).
SHAPES = {1: (param.N_BETA,), 2: (param.N_ALPHA, param.N_BETA),
          3: (param.N_THETA_V, param.N_ALPHA, param.N_BETA),
          4: (param.N_PHI_V, param.N_THETA_V, param.N_ALPHA, param.N_BETA)}
#: Coefficients kept per axis for luminance (``None``: the vector itself).
LUM_KEEP = {1: None, 2: (6, 6), 3: (4, 4, 4), 4: (6, 3, 3, 3)}
#: Coefficients kept per axis for each of the two chroma channels.
CHROMA_KEEP = {0: None, 1: (4,), 2: (4, 4), 3: (3, 3, 3), 4: (4, 2, 2, 2)}
#: Joint books (``M``, ``U``): the relative luminance RMS that counts as much, in the sketch, as a
#: chroma RMS at the tolerance (0: index the luminance alone).  See :func:`joint_weight`.
JOINT_LUM_RMS = 0.2


def joint_weight(chroma_rms_tolerance: float) -> float:
    """Weight of the chroma sketch beside the luminance sketch in the index of a joint book.

    A joint node matches when its luminance SSIM reaches the threshold *and*
    its chroma error stays within the tolerance; indexed by luminance alone,
    the nearest entries are often chroma-invalid (the recall of ``M`` was
    0.67 at a chroma tolerance of 0.015).  Both sketches are orthonormal
    transforms of the samples, so their distances are RMS differences times
    the square root of the length: weighting chroma by
    ``JOINT_LUM_RMS / tolerance`` makes a chroma difference at the tolerance
    as far as a relative luminance difference of :data:`JOINT_LUM_RMS`
    (roughly where the vector SSIM of mean-one BTF slices reaches 0.9).
    """
    t = float(chroma_rms_tolerance)
    return JOINT_LUM_RMS / t if (JOINT_LUM_RMS > 0 and t > 0) else 0.0


@functools.lru_cache(maxsize=None)
def dct_matrix(n: int, keep: int) -> np.ndarray:
    """The first ``keep`` rows of the orthonormal DCT-II matrix of size ``n`` (float32, ``(keep, n)``)."""
    k = np.arange(keep)[:, None]
    i = np.arange(n)[None, :]
    m = np.sqrt(2.0 / n) * np.cos(np.pi * (i + 0.5) * k / n)
    m[0] *= np.sqrt(0.5)
    return m.astype(np.float32)


def sketch_dim(level: int, chroma: bool = False) -> int:
    """Length of the sketch of a level-``level`` node (luminance, or chroma with both channels)."""
    keep = (CHROMA_KEEP if chroma else LUM_KEEP)[level]
    if chroma:
        return 2 * (int(np.prod(keep)) if keep else 1 if level == 0 else int(np.prod(SHAPES[level])))
    return int(np.prod(keep)) if keep else int(np.prod(SHAPES[level]))


def _dct_nd(x: np.ndarray, shape: tuple, keep: tuple) -> np.ndarray:
    """Truncated separable DCT of rows ``x`` ``(n, prod(shape))`` -> ``(n, prod(keep))`` float32."""
    y = np.asarray(x, np.float32).reshape(len(x), *shape)
    for ax, (m, k) in enumerate(zip(shape, keep)):
        y = np.moveaxis(np.tensordot(y, dct_matrix(m, k), axes=([1 + ax], [1])), -1, 1 + ax)
    return np.ascontiguousarray(y.reshape(len(x), -1), dtype=np.float32)


def lum_sketch(level: int, xn: np.ndarray) -> np.ndarray:
    """Sketch of luminance rows already scaled to mean one, ``(n, NVEC[level])`` -> ``(n, sketch_dim)``."""
    keep = LUM_KEEP[level]
    if keep is None:
        return np.ascontiguousarray(xn, dtype=np.float32)
    return _dct_nd(xn, SHAPES[level], keep)


def chroma_sketch(level: int, c: np.ndarray) -> np.ndarray:
    """Sketch of chroma rows ``(n, NVEC[level], 2)`` -> ``(n, sketch_dim(level, True))`` (channels side by side)."""
    c = np.asarray(c, np.float32)
    n = len(c)
    keep = CHROMA_KEEP[level]
    if keep is None:
        return np.ascontiguousarray(c.reshape(n, -1), dtype=np.float32)
    parts = [_dct_nd(c[..., ch].reshape(n, -1), SHAPES[level], keep) for ch in (0, 1)]
    return np.ascontiguousarray(np.concatenate(parts, axis=1))
