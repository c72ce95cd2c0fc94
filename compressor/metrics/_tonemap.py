"""The display tone map shared by every image and tensor measure (and by the figures).

Linear RGB is multiplied by ``2 ** exposure``, clamped to ``[0, 1]`` and
encoded with the sRGB transfer curve (IEC 61966-2-1,
:func:`btfcore.colour.linear_to_srgb`).  Both images (or tensors) of a
comparison go through the same call with the same exposure, chosen from the
reference by :func:`auto_exposure`.
"""
from __future__ import annotations

import math

import numpy as np

from btfcore.colour import linear_to_srgb, linear_to_srgb8

#: BT.709 luma weights, applied to sRGB-encoded values (MSSIM) and, by
#: :func:`auto_exposure`, to linear values (a luminance for the exposure only).
LUMA_709 = (0.2126, 0.7152, 0.0722)
#: :func:`auto_exposure` maps the reference's ``PERCENTILE`` luminance to ``TARGET``.
TARGET, PERCENTILE = 0.8, 99.0


def linear_rgb(img) -> np.ndarray:
    """``img`` as float64 ``(..., 3)`` (2D grey images repeated), refusing bad shapes and non-finite values."""
    a = np.asarray(img, dtype=np.float64)
    if a.ndim == 2:
        a = np.repeat(a[..., None], 3, axis=-1)
    if a.ndim < 2 or a.shape[-1] < 3:
        raise ValueError(f"expected an image of shape (H, W, 3) or (H, W), got {a.shape}")
    a = a[..., :3]
    if not np.all(np.isfinite(a)):
        raise ValueError("image contains NaN or infinite values")
    return a


def tonemap_srgb(img, exposure: float = 0.0) -> np.ndarray:
    """Linear RGB ``(..., 3)`` to sRGB-encoded float64 in ``[0, 1]`` (no rounding).

    The input of :func:`skimage.color.rgb2lab` for the tensor's colour error.
    """
    return linear_to_srgb(linear_rgb(img) * (2.0 ** exposure))


def tonemap_rgb8(img, exposure: float = 0.0) -> np.ndarray:
    """Linear RGB ``(H, W, 3)`` (or grey ``(H, W)``) to 8-bit sRGB ``(H, W, 3)`` uint8.

    Parameters
    ----------
    img : array_like
        Linear radiance; NaN or infinite values are an error.
    exposure : float
        Stops: the image is multiplied by ``2 ** exposure`` before clamping.

    Raises
    ------
    ValueError
        Wrong shape or non-finite values.
    """
    return linear_to_srgb8(linear_rgb(img) * (2.0 ** exposure))


def tonemap_luma(img, exposure: float = 0.0) -> np.ndarray:
    """Linear RGB ``(H, W, 3)`` (or grey ``(H, W)``) to 8-bit display luma ``(H, W)`` uint8.

    BT.709 luma ``Y' = 0.2126 R' + 0.7152 G' + 0.0722 B'`` of the sRGB-encoded
    values, rounded to 8 bits: what MSSIM compares.
    """
    luma = linear_to_srgb(linear_rgb(img) * (2.0 ** exposure)) @ np.asarray(LUMA_709)
    return np.rint(np.clip(luma, 0.0, 1.0) * 255.0).astype(np.uint8)


def auto_exposure(reference, target: float = TARGET, percentile: float = PERCENTILE) -> float:
    """Exposure in stops that maps the reference's bright end to ``target`` (half stops).

    The ``percentile`` of the linear BT.709 luminance of ``reference`` (any
    shape ``(..., 3)``, or grey) is brought to ``target``; the result is
    rounded to half stops so that near-identical references share one
    exposure.  A black reference gets 0.  The same exposure is applied to
    both sides of a comparison.
    """
    ref = np.asarray(reference, dtype=np.float64)
    lum = ref[..., :3] @ np.asarray(LUMA_709) if ref.ndim >= 3 else ref
    hi = float(np.percentile(lum, percentile)) if lum.size else 0.0
    if not math.isfinite(hi) or hi <= 0:
        return 0.0
    return round(2.0 * math.log2(target / hi)) / 2.0
