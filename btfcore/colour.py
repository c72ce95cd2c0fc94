"""The luminance + chroma colour model, defined once (numpy here; the OpenCL
twin in ``kernels/colour.cl`` implements the same formulas and is tested
against this module).

MLVQ stores luminance as a chain of normalized PDFs with scales, and chroma as
scale-free codebooks (mlvq-reference.md section 4).  Because chroma carries no
scale, it must be *intensity-independent*: we store chromaticity ratios, never
absolute colour differences.  Two models:

``ycbcr-ratio`` (LDR, the default for 8-bit sources)
    ``Y = 0.299 R + 0.587 G + 0.114 B`` (BT.601, as the authors' decoder), and
    chroma ``(Cb / Y, Cr / Y)`` with the BT.601 ``Cb = (B - Y) / 1.772`` and
    ``Cr = (R - Y) / 1.402``.  Bounded for the colours LDR data reaches and
    cheap to invert.
``luv-ratio`` (HDR)
    ``Y`` is CIE luminance of linear sRGB; chroma is the CIE 1976 ``(u', v')``
    chromaticity that LogLuv encodes.  LogLuv's log-luminance part is not
    needed: the scale chain with 16-bit log-quantized scales already covers
    the dynamic range.  ``(u', v')`` lies in a bounded region whatever the
    intensity, so one chroma threshold means the same at 1e-3 and at 1e3.

A black sample (``Y <= 0``) gets the neutral chroma of its model.
"""
from __future__ import annotations

import numpy as np

MODELS = ("ycbcr-ratio", "luv-ratio")

_BT601 = np.array([0.299, 0.587, 0.114])
_SRGB_TO_XYZ = np.array([
    [0.4124564, 0.3575761, 0.1804375],
    [0.2126729, 0.7151522, 0.0721750],
    [0.0193339, 0.1191920, 0.9503041],
])
_XYZ_TO_SRGB = np.linalg.inv(_SRGB_TO_XYZ)
#: D65 white in (u', v').
D65_UV = (4 * 0.95047 / (0.95047 + 15 + 3 * 1.08883), 9 / (0.95047 + 15 + 3 * 1.08883))
NEUTRAL = {"ycbcr-ratio": (0.0, 0.0), "luv-ratio": D65_UV}


def default_model(hdr: bool) -> str:
    """The colour model used for LDR (``False``) or HDR (``True``) data."""
    return "luv-ratio" if hdr else "ycbcr-ratio"


def _check(model):
    if model not in MODELS:
        raise ValueError(f"unknown colour model {model!r}; known: {', '.join(MODELS)}")


def rgb_to_lum_chroma(rgb, model: str):
    """Split linear RGB ``(..., 3)`` into luminance ``(...)`` and chroma ``(..., 2)``.

    Negative input is clamped to zero first.  Output is float32.
    """
    _check(model)
    rgb = np.maximum(np.asarray(rgb, dtype=np.float32), 0.0)
    r, g, b = rgb[..., 0], rgb[..., 1], rgb[..., 2]
    if model == "ycbcr-ratio":
        y = (np.float32(_BT601[0]) * r + np.float32(_BT601[1]) * g + np.float32(_BT601[2]) * b)
        ok = y > 0
        inv = np.where(ok, 1.0 / np.where(ok, y, 1.0), 0.0).astype(np.float32)
        c1 = (b - y) * np.float32(1 / 1.772) * inv
        c2 = (r - y) * np.float32(1 / 1.402) * inv
    else:
        m = _SRGB_TO_XYZ.astype(np.float32)
        X = m[0, 0] * r + m[0, 1] * g + m[0, 2] * b
        y = m[1, 0] * r + m[1, 1] * g + m[1, 2] * b
        Z = m[2, 0] * r + m[2, 1] * g + m[2, 2] * b
        d = X + 15 * y + 3 * Z
        ok = (y > 0) & (d > 0)
        inv = np.where(ok, 1.0 / np.where(ok, d, 1.0), 0.0).astype(np.float32)
        c1 = np.where(ok, 4 * X * inv, np.float32(D65_UV[0]))
        c2 = np.where(ok, 9 * y * inv, np.float32(D65_UV[1]))
    return y.astype(np.float32), np.stack([c1, c2], axis=-1).astype(np.float32)


def lum_chroma_to_rgb(y, chroma, model: str, xp=None):
    """Inverse of :func:`rgb_to_lum_chroma`; negative RGB is clamped to zero.

    ``xp`` may be ``None`` (numpy, arrays ``(...)`` and ``(..., 2)``) or the
    Dr.Jit namespace of :func:`btfcore.parameterization.drjit_ops`, in
    which case ``chroma`` is a pair ``(c1, c2)`` of Dr.Jit arrays and a tuple
    ``(r, g, b)`` is returned: the plugin decodes with this same function.
    """
    _check(model)
    if xp is None:
        c1, c2 = chroma[..., 0], chroma[..., 1]
        y = np.asarray(y, dtype=np.float32)
        maxz = lambda v: np.maximum(v, 0.0)  # noqa: E731
    else:
        c1, c2 = chroma
        maxz = lambda v: xp.where(v > 0, v, 0.0)  # noqa: E731
    if model == "ycbcr-ratio":
        b = y * (1.0 + 1.772 * c1)
        r = y * (1.0 + 1.402 * c2)
        g = (y - 0.299 * r - 0.114 * b) * (1.0 / 0.587)
    else:
        # X = Y 9u' / (4v'), Z = Y (12 - 3u' - 20v') / (4v')
        v4 = 4.0 * c2 + 1e-12  # v' > 0.01 for any real colour; guards a corrupt chroma point
        X = y * 9.0 * c1 / v4
        Z = y * (12.0 - 3.0 * c1 - 20.0 * c2) / v4
        # Python floats, not numpy scalars: a numpy scalar times a Dr.Jit array
        # converts the array through __array__, which evaluates it (not
        # permitted while Mitsuba traces a render loop).
        m = _XYZ_TO_SRGB.tolist()
        m = {(i, j): float(m[i][j]) for i in range(3) for j in range(3)}
        r = m[0, 0] * X + m[0, 1] * y + m[0, 2] * Z
        g = m[1, 0] * X + m[1, 1] * y + m[1, 2] * Z
        b = m[2, 0] * X + m[2, 1] * y + m[2, 2] * Z
    if xp is None:
        return np.stack([maxz(r), maxz(g), maxz(b)], axis=-1).astype(np.float32)
    return maxz(r), maxz(g), maxz(b)


# ------------------------------------------------------- sRGB transfer function
# Added by the readers engineer: 8-bit JPEG/PNG BTF images are sRGB-encoded and
# the readers decode them here; image writers (synth, tone-mapped PNGs) encode
# with the inverse, so the curve exists once.
def srgb_to_linear(v):
    """Decode sRGB-encoded values in ``[0, 1]`` to linear (IEC 61966-2-1 curve).

    Parameters
    ----------
    v : array_like
        Encoded values, e.g. ``uint8 / 255``.

    Returns
    -------
    ndarray, float32
    """
    v = np.asarray(v, dtype=np.float32)
    return np.where(v <= 0.04045, v * np.float32(1 / 12.92),
                    ((v + np.float32(0.055)) * np.float32(1 / 1.055)) ** np.float32(2.4)).astype(np.float32)


def linear_to_srgb(v):
    """Encode linear values with the sRGB curve (inverse of :func:`srgb_to_linear`).

    Input is clipped to ``[0, 1]``.  Returns float64 for float64 input (the
    image metrics want full precision) and float32 otherwise, in ``[0, 1]``.
    """
    v = np.asarray(v)
    dt = np.float64 if v.dtype == np.float64 else np.float32
    v = np.clip(v.astype(dt, copy=False), 0.0, 1.0)
    return np.where(v <= dt(0.0031308), v * dt(12.92),
                    dt(1.055) * v ** dt(1 / 2.4) - dt(0.055)).astype(dt)


def linear_to_srgb8(v) -> np.ndarray:
    """Linear values to 8-bit sRGB codes (clipped to ``[0, 1]``, rounded to nearest), uint8."""
    return np.rint(linear_to_srgb(v) * 255.0).astype(np.uint8)


# ------------------------------------------------------- bounds of the chroma
# Added for issue 18 (the .mlvq reader refuses chroma points outside this box,
# so that no file that loads can decode to a runaway colour).
def chroma_range(model: str) -> tuple:
    """Box that holds the chroma of every colour :func:`rgb_to_lum_chroma` can return, with slack.

    Both models' chroma is a central projection of linear RGB (``(B/Y, R/Y)``
    up to an affine map for ``ycbcr-ratio``; ``(X, Y)`` over ``X + 15 Y + 3 Z``
    for ``luv-ratio``), so the chroma of non-negative RGB is the triangle of
    the three primaries, and averages of chroma points (an encoder's codebook
    entries) stay inside it; black gets the neutral chroma, which lies inside
    too.  The box around that triangle is widened by a tenth of its extent on
    every side (rounding, encoders that leave the hull a little) and its
    edges are rounded outwards to float16 values, so that a value inside it
    stays inside once stored as float16.

    Returns
    -------
    ((lo1, hi1), (lo2, hi2)) : floats
        ``ycbcr-ratio`` about ``((-1.06, 4.88), (-0.95, 1.91))``, ``luv-ratio``
        about ``((0.092, 0.484), (0.117, 0.603))``.
    """
    _check(model)
    c = rgb_to_lum_chroma(np.eye(3, dtype=np.float32), model)[1].astype(np.float64)
    lo, hi = c.min(axis=0), c.max(axis=0)
    pad = 0.1 * (hi - lo)
    out = []
    for a, b in zip(lo - pad, hi + pad):
        a16, b16 = np.float16(a), np.float16(b)
        a16 = a16 if a16 <= a else np.nextafter(a16, np.float16(-np.inf))
        b16 = b16 if b16 >= b else np.nextafter(b16, np.float16(np.inf))
        out.append((float(a16), float(b16)))
    return tuple(out)


def rgb_gain_bound(model: str) -> float:
    """Largest RGB value per unit luminance :func:`lum_chroma_to_rgb` returns for chroma in :func:`chroma_range`.

    Each channel over ``Y`` is linear in the chroma (``ycbcr-ratio``) or a
    ratio of linear functions with a positive denominator (``luv-ratio``:
    ``4 v'`` is at least 0.47 on the box), so its maximum over the box lies at
    one of the four corners; clamping negatives to zero never raises it.
    About 9.65 for ``ycbcr-ratio`` and 21.0 for ``luv-ratio``.
    """
    (a0, a1), (b0, b1) = chroma_range(model)
    corners = np.array([[a0, b0], [a0, b1], [a1, b0], [a1, b1]], dtype=np.float64)
    return float(lum_chroma_to_rgb(np.ones(4), corners, model).max())
