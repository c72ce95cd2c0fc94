"""Scalar quantization of scales (C.R.4): 8 bits for LDR, 16 bits for HDR.

Scales are positive and span decades, so they are quantized in the log
domain: code 0 is exactly zero, codes ``1 .. 2**bits - 1`` are log-uniform
over ``[lo, hi]``.  A value below half of ``lo`` maps to zero.

* Entry scales (levels 2-4 and upper levels) are conditional probabilities in
  ``[0, 1]``: one range per file, ``hi = 1``, ``lo`` = :data:`ENTRY_FLOOR`.
* Texel scales (absolute luminance sums) get ``[min, max]`` of the file's
  non-zero texel scales.

With 8 bits the relative error of a non-zero entry scale is at most
``(hi / lo) ** (1 / 508) - 1`` (about 1.8 % for LDR's ``lo = 1e-4``).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Smallest non-zero entry scale kept, by dynamic range.
ENTRY_FLOOR = {False: 1e-4, True: 1e-7}


def scale_bits(hdr: bool) -> int:
    """Bits per scale: 8 for LDR, 16 for HDR (paper, section 3)."""
    return 16 if hdr else 8


@dataclass(frozen=True)
class LogQuantizer:
    """Log-uniform quantizer with an exact zero.

    Attributes
    ----------
    lo, hi : float
        Range of non-zero values (``0 < lo <= hi``).
    bits : int
    """

    lo: float
    hi: float
    bits: int

    @property
    def levels(self) -> int:
        return (1 << self.bits) - 1  # non-zero codes

    def encode(self, x) -> np.ndarray:
        """Codes (uint8 or uint16) of non-negative values."""
        x = np.asarray(x, dtype=np.float64)
        dtype = np.uint8 if self.bits <= 8 else np.uint16
        if self.hi <= self.lo:
            return np.where(x >= 0.5 * self.lo, 1, 0).astype(dtype)
        t = (np.log(np.maximum(x, self.lo)) - np.log(self.lo)) / (np.log(self.hi) - np.log(self.lo))
        code = 1 + np.rint(np.clip(t, 0.0, 1.0) * (self.levels - 1))
        return np.where(x >= 0.5 * self.lo, code, 0).astype(dtype)

    def decode(self, code) -> np.ndarray:
        """Float32 values of codes."""
        code = np.asarray(code, dtype=np.float64)
        if self.hi <= self.lo:
            v = np.full(code.shape, self.lo)
        else:
            t = (code - 1) / max(1, self.levels - 1)
            v = np.exp(np.log(self.lo) + t * (np.log(self.hi) - np.log(self.lo)))
        return np.where(code > 0, v, 0.0).astype(np.float32)

    def roundtrip(self, x) -> np.ndarray:
        """``decode(encode(x))``: what a decoder will see."""
        return self.decode(self.encode(x))


def entry_quantizer(hdr: bool) -> LogQuantizer:
    """The quantizer of all entry scales (conditional probabilities in [0, 1])."""
    return LogQuantizer(ENTRY_FLOOR[hdr], 1.0, scale_bits(hdr))


def texel_quantizer(texel_scale, hdr: bool) -> LogQuantizer:
    """The quantizer of a file's texel scales, spanning their non-zero range."""
    ts = np.asarray(texel_scale, dtype=np.float64)
    nz = ts[ts > 0]
    if nz.size == 0:
        return LogQuantizer(1.0, 1.0, scale_bits(hdr))
    return LogQuantizer(float(nz.min()), float(nz.max()), scale_bits(hdr))


def index_bits(n_entries: int) -> int:
    """Fixed-width bits of an index into a codebook of ``n_entries`` (C.R.4): ``ceil(log2 n)``, at least 1."""
    return max(1, int(np.ceil(np.log2(max(2, n_entries)))))
