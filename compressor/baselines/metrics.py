"""BTF-level error of a reconstruction against its resampled original: RMSE and vector SSIM.

* RMSE over every value (linear radiance units), and relative RMSE
  (RMSE / RMS of the original), streamed over texel blocks.
* SSIM: the compressor's own vector SSIM (:func:`compressor.ssim.vector_ssim`,
  windows of 11 along beta, scale factored out), computed per texel and per
  RGB channel between the original 13,552-sample vector and its
  reconstruction, averaged.  Because it is scale-invariant it judges the
  *shape* of each texel's reflectance; RMSE judges the intensities.
"""
from __future__ import annotations

import numpy as np
from tqdm import tqdm

from ..ssim import vector_ssim
from .lowrank import ROWS

#: Raw UBO2003 bytes per texel: 81 x 81 directions x 3 channels x 1 byte (mlvq-reference.md section 7).
RAW_BYTES_PER_TEXEL = 81 * 81 * 3


def raw_bytes(n_texels: int, hdr: bool) -> int:
    """Raw size the compression ratios refer to: 81 x 81 x 3 bytes per texel, x 1.5 for HDR."""
    try:  # one source of truth once the format engineer's module provides it
        from ..sizes import raw_bytes as shared  # type: ignore[attr-defined]

        return int(shared(n_texels, hdr))
    except (ImportError, AttributeError, TypeError):
        return int(RAW_BYTES_PER_TEXEL * n_texels * (1.5 if hdr else 1.0))


def btf_errors(reference, test, *, block: int = 128, ssim: bool = True, progress: bool = False) -> dict:
    """Errors of ``test`` against ``reference`` (both resampled BTFs of one shape).

    Returns
    -------
    dict
        ``rmse``, ``rel_rmse``, ``max_abs`` and (with ``ssim``) ``ssim``.
    """
    if tuple(reference.data.shape) != tuple(test.data.shape):
        raise ValueError(f"shapes differ: {reference.data.shape} vs {test.data.shape}")
    T = reference.n_texels
    a_all = reference.data.reshape(T, ROWS)
    b_all = test.data.reshape(T, ROWS)
    se = sr = 0.0
    mx = 0.0
    ss = []
    for t0 in tqdm(range(0, T, block), desc="BTF error", unit="block", disable=not progress, leave=False):
        a = np.asarray(a_all[t0:t0 + block], dtype=np.float64)
        b = np.asarray(b_all[t0:t0 + block], dtype=np.float64)
        d = a - b
        se += float((d * d).sum())
        sr += float((a * a).sum())
        mx = max(mx, float(np.abs(d).max(initial=0.0)))
        if ssim:
            # per texel: the 3 channels' vectors (3, 13552); diagonal of the 3 x 3 SSIM matrix
            ac = a.reshape(len(a), -1, 3).transpose(0, 2, 1)
            bc = b.reshape(len(b), -1, 3).transpose(0, 2, 1)
            for x, y in zip(ac, bc):
                ss.append(np.diag(vector_ssim(x, y)))
    n = T * ROWS
    rmse = float(np.sqrt(se / n))
    out = {"rmse": rmse, "rel_rmse": float(np.sqrt(se / sr)) if sr > 0 else 0.0, "max_abs": mx}
    if ssim:
        out["ssim"] = float(np.mean(ss))
    return out
