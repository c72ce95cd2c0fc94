"""Every error measure of the project, defined once (one private module per measure).

Image measures (renders, linear RGB ``(H, W, 3)``), all after the same display
tone map (:mod:`._tonemap`: exposure, clamp, sRGB curve):

* :func:`tonemap_rgb8`, :func:`tonemap_luma`, :func:`tonemap_srgb`,
  :func:`auto_exposure`: the tone map and the exposure rule;
* :func:`mssim`, :func:`ssim_map`: the paper's MSSIM of display luma
  (:mod:`._mssim`, Wang et al. 2004), unchanged so Table 1 stays comparable;
  :func:`max_abs_error` of linear images;
* :func:`delta_e`, :func:`delta_e_map`: CIEDE2000 between renders, mean and
  95th percentile over the object's pixels (:mod:`._delta_e`, scikit-image's
  ``rgb2lab`` and ``deltaE_ciede2000``).

Tensor measures (a decoded BTF against its resampled original, streamed):

* :func:`tensor_errors`: relative RMS of RGB, per-texel luminance vector SSIM
  (mean, worst), CIEDE2000 chroma and colour error (:mod:`._tensor`);
  :func:`format_tensor_errors` prints them.
"""
from ._mssim import DATA_RANGE, K1, K2, RADIUS, SIGMA, gaussian_window_1d, max_abs_error, mssim, ssim_map
from ._delta_e import delta_e, delta_e_lab, delta_e_map, summarize, to_lab
from ._tensor import KEYS as TENSOR_KEYS
from ._tensor import energy_error, format_tensor_errors, tensor_errors
from ._tonemap import LUMA_709, auto_exposure, tonemap_luma, tonemap_rgb8, tonemap_srgb

__all__ = ["mssim", "ssim_map", "gaussian_window_1d", "max_abs_error", "SIGMA", "RADIUS", "K1", "K2", "DATA_RANGE",
           "delta_e", "delta_e_map", "delta_e_lab", "summarize", "to_lab",
           "tensor_errors", "format_tensor_errors", "TENSOR_KEYS", "energy_error",
           "tonemap_rgb8", "tonemap_luma", "tonemap_srgb", "auto_exposure", "LUMA_709"]
