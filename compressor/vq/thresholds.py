"""The one quality knob and what it sets: per-level SSIM thresholds and the chroma tolerance.

Thresholds from ``quality`` (documented in docs/compressor.md)::

    t4 = quality                 (SSIM of a whole texel)
    t_l = 1 - (1 - quality) * SHRINK ** (4 - l)      l = 3, 2, 1
    chroma tolerance = CHROMA_TOL * (1 - quality)
"""
from __future__ import annotations

from ..errors import ConfigError

#: Default user quality.
DEFAULT_QUALITY = 0.9
#: Each level below is this much closer to SSIM 1 than the one above.
SHRINK = 0.75
#: Chroma tolerance per unit of (1 - quality).
CHROMA_TOL = 0.5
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
    >>> thresholds_for(0.9)[4], round(thresholds_for(0.9)[1], 4), round(thresholds_for(0.9)["chroma"], 4)
    (0.9, 0.9578, 0.05)
    """
    if not (0.0 < quality <= 1.0):
        raise ConfigError(f"--quality must be in (0, 1], got {quality}")
    t = {lv: 1.0 - (1.0 - quality) * SHRINK ** (4 - lv) for lv in (1, 2, 3, 4)}
    t["chroma"] = CHROMA_TOL * (1.0 - quality)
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
