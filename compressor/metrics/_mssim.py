"""Mean structural similarity (MSSIM, Wang et al. 2004) of two rendered images.

The paper's Table 1 reports MSSIM "over the rendered images"; this module fixes
exactly what that means here, so every number in ``docs/results.md`` and every
regression tolerance is reproducible:

1. **Tone map** (:func:`compressor.metrics.tonemap_luma`, identical for both images): linear RGB is
   multiplied by ``2 ** exposure``, clamped to ``[0, 1]``, encoded with the
   sRGB transfer curve (IEC 61966-2-1), reduced to BT.709 luma
   ``Y' = 0.2126 R' + 0.7152 G' + 0.0722 B'`` of the encoded values (what a
   viewer sees on an sRGB display) and rounded to 8 bits.  A single-channel
   input is treated as grey (R = G = B).
2. **SSIM map** (:func:`ssim_map`): local statistics under an 11 x 11 Gaussian
   window with sigma 1.5 (normalised to sum one), ``K1 = 0.01``,
   ``K2 = 0.03``, dynamic range ``L = 255``; population (not sample)
   variances, as in Wang et al.
3. **MSSIM**: the mean of the map over the windows that lie entirely inside the
   image (the "valid" region, 5 pixels in from every edge), as in the authors'
   reference implementation, so no boundary padding enters the result.
"""
from __future__ import annotations

import numpy as np
from scipy import ndimage

from ._tonemap import tonemap_luma

#: Gaussian window: sigma and half-width (11 x 11 window).
SIGMA = 1.5
RADIUS = 5
#: Stabilising constants of Wang et al. (2004).
K1, K2 = 0.01, 0.03
#: Dynamic range of the 8-bit luma the metric is computed on.
DATA_RANGE = 255.0


def gaussian_window_1d(sigma: float = SIGMA, radius: int = RADIUS) -> np.ndarray:
    """The normalised 1D Gaussian; its outer product is the 2D window (separable)."""
    x = np.arange(-radius, radius + 1, dtype=np.float64)
    g = np.exp(-(x * x) / (2.0 * sigma * sigma))
    return g / g.sum()


def _blur(x: np.ndarray, g: np.ndarray) -> np.ndarray:
    # Separable weighting; the border mode is irrelevant because only windows
    # fully inside the image are kept (see ssim_map's crop).
    return ndimage.correlate1d(ndimage.correlate1d(x, g, axis=0, mode="reflect"), g, axis=1, mode="reflect")


def ssim_map(a, b, data_range: float = DATA_RANGE) -> np.ndarray:
    """SSIM at every window position lying entirely inside the images.

    Parameters
    ----------
    a, b : array_like (H, W)
        Grey images on the scale ``[0, data_range]`` (8-bit luma by default).
    data_range : float
        ``L`` in ``C1 = (K1 L)^2``, ``C2 = (K2 L)^2``.

    Returns
    -------
    ndarray (H - 10, W - 10) float64

    Raises
    ------
    ValueError
        Shapes differ or an image is smaller than the 11 x 11 window.
    """
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    if a.shape != b.shape or a.ndim != 2:
        raise ValueError(f"expected two grey images of one shape, got {a.shape} and {b.shape}")
    w = 2 * RADIUS + 1
    if min(a.shape) < w:
        raise ValueError(f"images must be at least {w} x {w} pixels for the SSIM window, got {a.shape}")
    g = gaussian_window_1d()
    mu_a, mu_b = _blur(a, g), _blur(b, g)
    # Population (co)variances under the window: E[xy] - E[x]E[y].
    var_a = _blur(a * a, g) - mu_a * mu_a
    var_b = _blur(b * b, g) - mu_b * mu_b
    cov = _blur(a * b, g) - mu_a * mu_b
    c1 = (K1 * data_range) ** 2
    c2 = (K2 * data_range) ** 2
    s = ((2 * mu_a * mu_b + c1) * (2 * cov + c2)) / ((mu_a ** 2 + mu_b ** 2 + c1) * (var_a + var_b + c2))
    return s[RADIUS:-RADIUS, RADIUS:-RADIUS]


def mssim(img_a, img_b, *, exposure: float = 0.0) -> float:
    """MSSIM of two linear renders after the common tone map.

    Parameters
    ----------
    img_a, img_b : array_like (H, W, 3) or (H, W)
        Linear RGB (or grey) images of the same shape, e.g. the output of
        :func:`mitsuba_btf.scene_render.render`.
    exposure : float
        Stops applied to both images before the tone map.

    Returns
    -------
    float
        In ``[-1, 1]``; 1 exactly when the tone-mapped lumas are identical.

    References
    ----------
    Z. Wang, A. C. Bovik, H. R. Sheikh, E. P. Simoncelli, "Image quality
    assessment: from error visibility to structural similarity", IEEE TIP
    13(4), 2004.

    Examples
    --------
    >>> import numpy as np
    >>> img = np.random.default_rng(0).random((32, 32, 3))
    >>> mssim(img, img)
    1.0
    """
    a, b = np.asarray(img_a), np.asarray(img_b)
    if a.shape != b.shape:
        raise ValueError(f"images differ in shape: {a.shape} and {b.shape}")
    return float(ssim_map(tonemap_luma(a, exposure), tonemap_luma(b, exposure)).mean())


def max_abs_error(img_a, img_b) -> float:
    """Largest absolute difference of two linear images (any shape), as a float."""
    a = np.asarray(img_a, dtype=np.float64)
    b = np.asarray(img_b, dtype=np.float64)
    if a.shape != b.shape:
        raise ValueError(f"images differ in shape: {a.shape} and {b.shape}")
    return float(np.max(np.abs(a - b))) if a.size else 0.0
