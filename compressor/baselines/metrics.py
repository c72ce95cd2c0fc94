"""BTF-level error of a reconstruction against its resampled original (the project's one definition).

:func:`btf_errors` is :func:`compressor.metrics.tensor_errors` (relative RMS
of RGB, per-texel vector SSIM of luminance, CIEDE2000 chroma error) with the
keys the baselines' rows and tables have always used: ``rmse``, ``rel_rmse``,
``max_abs`` and ``ssim`` (the mean per-texel luminance SSIM).  The vector
SSIM is scale-invariant, so it judges the *shape* of each texel's
reflectance; RMSE judges the intensities and the chroma error the colour.
"""
from __future__ import annotations

from ..metrics import tensor_errors

#: Raw UBO2003 bytes per texel: 81 x 81 directions x 3 channels x 1 byte (mlvq-reference.md section 7).
RAW_BYTES_PER_TEXEL = 81 * 81 * 3


def raw_bytes(n_texels: int, hdr: bool) -> int:
    """Raw size the compression ratios refer to: 81 x 81 x 3 bytes per texel, x 1.5 for HDR."""
    try:  # one source of truth once the format engineer's module provides it
        from btfcore.sizes import raw_bytes as shared# type: ignore[attr-defined]

        return int(shared(n_texels, hdr))
    except (ImportError, AttributeError, TypeError):
        return int(RAW_BYTES_PER_TEXEL * n_texels * (1.5 if hdr else 1.0))


def btf_errors(reference, test, *, block: int = 64, ssim: bool = True, progress: bool = False) -> dict:
    """Errors of ``test`` against ``reference`` (both resampled BTFs of one shape).

    Parameters
    ----------
    reference, test : btfcore.container.BTF
    block : int
        Texels per chunk of the streamed pass.
    ssim : bool
        Report ``ssim`` and the other texel and colour figures (they come
        from the same pass either way).
    progress : bool

    Returns
    -------
    dict
        ``rmse``, ``rel_rmse``, ``max_abs`` and (with ``ssim``) ``ssim`` (=
        ``ssim_mean``) and every other key of
        :data:`compressor.metrics.TENSOR_KEYS`.
    """
    if tuple(reference.data.shape) != tuple(test.data.shape):
        raise ValueError(f"shapes differ: {reference.data.shape} vs {test.data.shape}")
    e = tensor_errors(reference, test, hdr=bool(reference.hdr), chunk=block, progress=progress)
    if not ssim:
        return {k: e[k] for k in ("rmse", "rel_rmse", "max_abs")}
    return {**e, "ssim": e["ssim_mean"]}
