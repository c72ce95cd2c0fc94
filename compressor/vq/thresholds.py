"""The one quality knob and what it sets: per-level SSIM thresholds and the chroma tolerance.

Thresholds from ``quality`` (measurements in docs/compressor.md, "Quality")::

    t_l = quality                                       every level l = 1..4 (vector SSIM)
    chroma tolerance = clip(CHROMA_PER_Q * (1 - quality), CHROMA_MIN, CHROMA_MAX)

Why one SSIM threshold for every level: the vector SSIM is a mean over
windows of 11 samples, and the windows of a node are its children's, so a
node built from children that each keep ``t`` keeps about ``t`` itself (the
walk checks it and re-encodes the rare node that falls short: the promise
holds exactly).  Stricter thresholds below (``t_l = 1 - (1 - q) 0.75^(4 - l)``
until 2026-12-14) bought texel SSIM far above the promise at twice the size;
looser ones below would break the promise at every level.

The chroma tolerance is a luminance-weighted RMS of the chroma difference
(:mod:`compressor.vq.chroma`), in units of the LDR model's ratios: 0.01 is
about one CIEDE2000 unit for a colour shifted by it everywhere.  It grows
with ``1 - quality`` but far slower than the luminance's freedom: on the
renders, chroma at 0.02 costs a tenth of what luminance costs in ΔE.
"""
from __future__ import annotations

from ..errors import ConfigError

#: Default user quality.
DEFAULT_QUALITY = 0.9
#: Chroma tolerance per unit of (1 - quality), and its bounds.
CHROMA_PER_Q = 0.2
CHROMA_MIN, CHROMA_MAX = 0.005, 0.05
#: Default candidates proposed by the search index per node before exact scoring (0: exhaustive).
DEFAULT_PRESELECT = 16
#: Texels encoded together (breadth-first: each level of the batch is scored in one call).
TEXEL_BATCH = 16


def thresholds_for(quality: float, overrides: dict | None = None) -> dict:
    """Per-level SSIM thresholds and the chroma tolerance of a ``quality`` in (0, 1].

    Parameters
    ----------
    quality : float
        Target vector SSIM of a whole texel (level 4).
    overrides : dict, optional
        ``{1..4: ssim, "chroma": tol}``: expert overrides.

    Returns
    -------
    dict
        Keys ``1, 2, 3, 4`` and ``"chroma"``.

    Examples
    --------
    >>> thresholds_for(0.9)[4], thresholds_for(0.9)[1], round(thresholds_for(0.9)["chroma"], 4)
    (0.9, 0.9, 0.02)
    """
    if not (0.0 < quality <= 1.0):
        raise ConfigError(f"--quality must be in (0, 1], got {quality}")
    t = {lv: float(quality) for lv in (1, 2, 3, 4)}
    t["chroma"] = float(min(CHROMA_MAX, max(CHROMA_MIN, CHROMA_PER_Q * (1.0 - quality))))
    for k, v in (overrides or {}).items():
        if k not in t:
            raise ConfigError(f"--threshold: unknown level {k!r}; use 1, 2, 3, 4 or chroma")
        t[k] = float(v)
    return t


def parse_threshold(spec: str):
    """Parse ``LEVEL=VALUE`` (``--threshold 2=0.99``, ``--threshold chroma=0.01``)."""
    try:
        k, v = spec.split("=", 1)
        k = k.strip().lower()
        key = k if k == "chroma" else int(k)
        return key, float(v)
    except ValueError:
        raise ConfigError(f"--threshold {spec!r}: expected LEVEL=VALUE with LEVEL 1-4 or chroma") from None


def parse_scheme(scheme) -> int:
    """``1..4`` from ``1``, ``"2"``, ``"3d"``, ...; ConfigError otherwise."""
    s = str(scheme).lower().rstrip("d")
    if s in ("1", "2", "3", "4"):
        return int(s)
    raise ConfigError(f"--scheme {scheme!r}: expected 1d, 2d, 3d, 4d or best")
