"""CIEDE2000 colour difference of two renders (and the Lab conversion the tensor measure shares).

Definition (every ΔE of the project):

1. **Tone map** both linear images with one exposure (the reference's,
   :func:`compressor.metrics.auto_exposure`): ``2 ** exposure``, clamp to
   ``[0, 1]``, sRGB curve (:func:`compressor.metrics.tonemap_srgb`), kept in
   floating point (no 8-bit rounding, which would turn sub-level differences
   into 0-or-0.5 noise).
2. **Lab**: :func:`skimage.color.rgb2lab` (sRGB, D65 white, CIE 1976 L*a*b*).
3. **ΔE**: :func:`skimage.color.deltaE_ciede2000` per pixel (``kL = kC = kH = 1``).
4. **Summary**: mean and 95th percentile of the ΔE map over the object's
   pixels (a boolean mask, e.g. :func:`compressor.evaluate.masks.object_mask`);
   the whole image without a mask.

No colour-difference formula is written here: scikit-image's is the one the
project uses, checked against the 34 pairs of Sharma, Wu and Dalal (2005) in
``tests/test_metrics.py``.  As a reading aid: ΔE about 1 is a just-noticeable
difference side by side, 2-3 is visible at a glance, above 5 the colours are
called different.
"""
from __future__ import annotations

import numpy as np

from ._tonemap import tonemap_srgb


def delta_e_lab(lab_a, lab_b) -> np.ndarray:
    """CIEDE2000 of Lab colours ``(..., 3)`` (scikit-image's implementation, the one the project uses)."""
    from skimage.color import deltaE_ciede2000

    return np.asarray(deltaE_ciede2000(lab_a, lab_b, channel_axis=-1), dtype=np.float64)


def to_lab(img, exposure: float = 0.0) -> np.ndarray:
    """Linear RGB ``(..., H, W, 3)`` to CIE L*a*b* after the display tone map (float64)."""
    from skimage.color import rgb2lab

    return np.asarray(rgb2lab(tonemap_srgb(img, exposure), channel_axis=-1), dtype=np.float64)


def delta_e_map(img_a, img_b, *, exposure: float = 0.0) -> np.ndarray:
    """Per-pixel CIEDE2000 of two linear RGB images after the common tone map.

    Parameters
    ----------
    img_a, img_b : array_like (H, W, 3)
        Linear RGB (grey ``(H, W)`` is repeated), same shape.
    exposure : float
        Stops applied to both images.

    Returns
    -------
    ndarray (H, W) float64
        0 where the displayed colours agree.

    Raises
    ------
    ValueError
        Shapes differ, or an image has NaN or infinite values.
    """
    a, b = np.asarray(img_a), np.asarray(img_b)
    if a.shape != b.shape:
        raise ValueError(f"images differ in shape: {a.shape} and {b.shape}")
    return delta_e_lab(to_lab(a, exposure), to_lab(b, exposure))


def summarize(de_map, mask=None) -> dict:
    """``{"mean", "p95", "pixels"}`` of a ΔE map over ``mask`` (all pixels when ``None``)."""
    d = np.asarray(de_map, dtype=np.float64)
    if mask is not None:
        m = np.asarray(mask, dtype=bool)
        if m.shape != d.shape:
            raise ValueError(f"mask of shape {m.shape} for a ΔE map of shape {d.shape}")
        d = d[m]
    else:
        d = d.ravel()
    if d.size == 0:
        raise ValueError("the mask selects no pixel: no object in the image")
    return {"mean": float(d.mean()), "p95": float(np.percentile(d, 95.0)), "pixels": int(d.size)}


def delta_e(img_a, img_b, *, exposure: float = 0.0, mask=None) -> dict:
    """Mean and 95th percentile of the CIEDE2000 map of two renders over the object's pixels.

    Parameters
    ----------
    img_a, img_b : array_like (H, W, 3)
        Linear RGB renders (reference first; the measure is symmetric).
    exposure : float
        Stops applied to both images (use the reference's
        :func:`~compressor.metrics.auto_exposure`).
    mask : array_like (H, W) of bool, optional
        The object's pixels; ``None``: every pixel.

    Returns
    -------
    dict
        ``mean``, ``p95`` (floats) and ``pixels`` (how many were summarized).

    Examples
    --------
    >>> import numpy as np
    >>> grey = np.full((4, 4, 3), 0.2)
    >>> delta_e(grey, grey)["mean"]
    0.0
    """
    return summarize(delta_e_map(img_a, img_b, exposure=exposure), mask)
