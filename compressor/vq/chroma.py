"""The chroma error that decides whether a node's chroma may reuse an entry.

Chroma is stored without scales (:mod:`btfcore.colour`: ratios to the
luminance, or u'v'), so the same chroma difference weighs very differently
in a bright and in a dark sample: in a dark sample it changes the RGB (and
what a viewer sees) by almost nothing, and there chroma as a ratio is also
noisiest.  Two errors are defined:

``"wrms"``
    Luminance-weighted RMS of the chroma difference over the node's samples::

        e = sqrt( sum_i w_i |c_i - r_i|^2 / sum_i w_i ),   w_i = y_i

    with ``y`` the candidate's own luminance and ``|.|`` the Euclidean norm of
    the two chroma coordinates: the RMS chroma difference with every sample
    counted in proportion to the light it reflects, so a dark sample (where a
    ratio is noisiest and a difference least visible) counts little.  Weights
    ``y`` rather than ``y**2`` (the RMS of the absolute colour difference
    signal ``y_i |c_i - r_i|``) on purpose: ``y**2`` would let the chroma of
    the darker half of a node (still visible under a bright light) go almost
    unchecked.  A black node (all ``y = 0``)
    has no visible colour: its error is 0.  Because the weights of a node are
    the sum of its children's, a node built from children that each keep
    ``e <= t`` keeps ``e <= t`` itself: one tolerance serves every level.
``"bias"`` (default)
    Two conditions folded into one number::

        b = | sum_i w_i (c_i - r_i) |          (the weighted mean difference: a colour shift)
        e = max(b, wrms / RMS_RATIO)

    so ``e <= t`` asks for a shift of at most ``t`` and an RMS difference of
    at most ``RMS_RATIO * t``.  Why: what a viewer sees as wrong colour is a
    shift (a yellowed cloth), and that one is kept tight; sample-to-sample
    differences at the level of the material's own noise (a measured or
    rendered BTF has chroma noise of about 0.013 per sample, so two noisy
    copies of one node differ by about 0.019 RMS) average out over the
    directions a pixel integrates, and a tolerance below that noise keeps
    noisy nodes from ever sharing.  Both parts are weighted means over the
    samples, so, like ``"wrms"``, a node whose children each keep ``e <= t``
    keeps it itself (the shift by the triangle inequality).
``"max"``
    The largest absolute difference of a chroma coordinate over all samples:
    exact but blind to luminance, so
    noise in dark samples keeps chroma from being shared.

Both are given in the units of the colour model's chroma; :data:`UNIT`
converts the user's tolerance (in units of the LDR model) so that one value
means about the same visible difference in both models.
"""
from __future__ import annotations

import numpy as np

from .parallel import parallel_chunks

MODES = ("wrms", "max", "bias")
#: The default chroma error (chosen on the renders of three materials, docs/compressor.md "The default quality").
DEFAULT_MODE = "bias"
#: In mode ``"bias"``: the RMS difference allowed per unit of the allowed shift.
RMS_RATIO = 4.0
#: Chroma units per unit of the user's tolerance, per colour model, so that one
#: tolerance means about the same CIEDE2000 in both.  Measured with
#: ``bench/chroma_unit.py`` (docs/compressor.md, "Quality"): a shift of 0.01 in
#: a (Cb/Y, Cr/Y) ratio gives ΔE00 0.64-0.74 on mid-grey and on the materials'
#: colours, one of 0.004 in (u', v') 1.8-2.4 (a unit of 0.4 lets HDR chroma
#: err three times as visibly); 0.13 evens them.
UNIT = {"ycbcr-ratio": 1.0, "luv-ratio": 0.13}


class ChromaCandidates:
    """Chroma candidates ``(C, n, 2)`` with the luminance ``(C, n)`` that weighs their samples."""

    def __init__(self, c: np.ndarray, y: np.ndarray, mode: str = DEFAULT_MODE, ratio: float = RMS_RATIO):
        if mode not in MODES:
            raise ValueError(f"unknown chroma error {mode!r}; use {' or '.join(MODES)}")
        c = np.asarray(c, np.float32)
        self.c = c.reshape(len(c), c.size // (2 * len(c)) if len(c) else (c.shape[1] if c.ndim == 3 else 1), 2)
        self.mode = mode
        #: mode ``"bias"``: RMS allowed per unit of shift
        self.ratio = float(ratio)
        self.n = self.c.shape[1]
        if mode in ("wrms", "bias"):
            y = np.maximum(np.asarray(y, np.float64).reshape(len(c), -1), 0.0)
            s = y.sum(axis=1)
            self.w = np.where(s[:, None] > 0, y / np.where(s > 0, s, 1.0)[:, None], 0.0).astype(np.float32)
            #: the weights as the errors sum them (float64 of the float32 weights), cast once for every pair
            self.w64 = self.w.astype(np.float64)
            #: the weighted mean chroma ``sum_i w_i c_i`` (:func:`shift_bound`)
            self.wc = np.einsum("ni,nic->nc", self.w64, self.c.astype(np.float64))

    def __len__(self):
        return len(self.c)

    @property
    def shift_bounded(self) -> bool:
        """Whether :func:`shift_bound` bounds the error (modes ``"wrms"`` and ``"bias"``, nodes of more than one
        sample: a single point is as quick to score exactly)."""
        return self.mode != "max" and self.n > 1

    def take(self, rows) -> "ChromaCandidates":
        """The candidates ``rows``."""
        out = object.__new__(ChromaCandidates)
        out.mode, out.n, out.c, out.ratio = self.mode, self.n, self.c[rows], self.ratio
        if self.mode != "max":
            out.w, out.w64, out.wc = self.w[rows], self.w64[rows], self.wc[rows]
        return out


def pairs(cand: ChromaCandidates, rows, rc: np.ndarray, cols=None) -> np.ndarray:
    """Error ``(P,)`` float64 of candidate ``rows[p]`` against chroma reconstruction ``rc[cols[p]]``.

    ``rc`` is ``(E, n, 2)``; ``cols`` defaults to ``arange(P)`` (one reconstruction per pair).  Modes
    ``"wrms"`` and ``"bias"`` run as one compiled pass per pair (:func:`compressor.vq.loops.chroma_error_pairs`).
    """
    if cand.mode == "max":
        return pairs_numpy(cand, rows, rc, cols)
    from .loops import chroma_error_pairs, over_pairs

    rows, cols, rc = _pair_args(rows, rc, cols)
    c, w = np.ascontiguousarray(cand.c, np.float32), np.ascontiguousarray(cand.w, np.float32)
    return over_pairs(chroma_error_pairs, (c, w, rc, cand.ratio, cand.mode == "bias"), rows, cols, cand.n)


def _pair_args(rows, rc, cols):
    """Pairs and reconstructions ``(E, n, 2)`` as the compiled loops and the numpy forms read them."""
    rows = np.ascontiguousarray(rows, np.int64)
    cols = np.arange(len(rows)) if cols is None else np.ascontiguousarray(cols, np.int64)
    return rows, cols, np.ascontiguousarray(rc, np.float32).reshape(len(rc), -1, 2)


def pairs_numpy(cand: ChromaCandidates, rows, rc: np.ndarray, cols=None) -> np.ndarray:
    """:func:`pairs` in numpy (gathers and passes over the pairs' samples): mode ``"max"``, and the second form
    the tests compare the compiled loop of the others with."""
    rows, cols, rc = _pair_args(rows, rc, cols)
    P = len(rows)

    def part(p0, p1):
        r = rows[p0:p1]
        d = cand.c[r]
        d -= rc[cols[p0:p1]]
        if cand.mode == "max":
            return np.abs(d).max(axis=(1, 2))
        w = cand.w64.take(r, axis=0)
        # |d|^2 per sample in float64 from the two float32 squares (a reduction over an axis of two with a cast
        # is numpy's slowest loop; this is the same sum)
        dd = d * d
        e2 = dd[:, :, 0].astype(np.float64)
        e2 += dd[:, :, 1]
        rms = np.sqrt(np.einsum("pi,pi->p", w, e2))
        if cand.mode == "wrms":
            return rms
        d64 = d.astype(np.float64)
        b = np.stack([np.einsum("pi,pi->p", w, d64[:, :, 0]), np.einsum("pi,pi->p", w, d64[:, :, 1])], axis=1)
        return np.maximum(np.sqrt((b * b).sum(axis=1)), rms / cand.ratio)

    return parallel_chunks(part, P, 2 * cand.n, np.empty(P, np.float64))


#: :func:`shift_bound` is at most this far above the exact error besides the rounding of its own float32 sum (the
#: exact error is rounded to 6 decimals; the two differ by the float32 rounding of the differences, below 1e-7).
BOUND_SLACK = 1e-5
#: The unit roundoff of float32: a float32 sum of ``n`` products is within ``n * EPS32 / (1 - n * EPS32) * sum |terms|``
#: of exact, which ``2 n EPS32`` covers for any ``n`` below ``1 / (2 EPS32)``.
EPS32 = float(np.finfo(np.float32).eps) / 2


def shift_bound(cand: ChromaCandidates, rows, rc: np.ndarray, cols=None) -> np.ndarray:
    """A lower bound ``(P,)`` of the error (modes ``"wrms"`` and ``"bias"``) of the pairs of :func:`pairs`.

    The shift ``b = |sum_i w_i (c_i - r_i)|`` is itself the error of mode
    ``"bias"`` or below it, and below the weighted RMS by Jensen's
    inequality (the weights sum to one or are all zero).  Here it is computed
    as ``|sum_i w_i c_i - sum_i w_i r_i|``: the first sum once per candidate
    (:attr:`ChromaCandidates.wc`, float64), the second one float32 sum of
    products per pair (no differences, squares or RMS; the compiled loop
    :func:`compressor.vq.loops.shift_bound_pairs`), less that sum's worst-case
    rounding in any order, ``2 n EPS32 max_i |r_i|`` per channel (the weights
    sum to one).  Most pairs that fail, fail on the shift.
    """
    from .loops import over_pairs, shift_bound_pairs

    rows, cols, rc = _pair_args(rows, rc, cols)
    w = np.ascontiguousarray(cand.w, np.float32)
    wc = np.ascontiguousarray(cand.wc, np.float64)
    return over_pairs(shift_bound_pairs, (w, wc, rc, _rounding(rc.shape[1])), rows, cols, cand.n)


def _rounding(n: int) -> float:
    """The worst-case rounding of a float32 weighted sum of ``n`` samples over both channels, per unit of the
    largest ``|r_i|``: ``2 n EPS32 sqrt(2)`` (the weights sum to one)."""
    return 2 * n * EPS32 * np.sqrt(2.0)


def shift_bound_numpy(cand: ChromaCandidates, rows, rc: np.ndarray, cols=None) -> np.ndarray:
    """:func:`shift_bound` in numpy (a batched float32 product per pair): the second form the tests compare."""
    rows, cols, rc = _pair_args(rows, rc, cols)
    slack = _rounding(rc.shape[1]) * (np.abs(rc).max(axis=(1, 2)) if rc.shape[1] else np.zeros(len(rc)))
    rcT = np.ascontiguousarray(rc.transpose(0, 2, 1))  # (E, 2, n): one contiguous row per channel

    def part(p0, p1):
        r, c = rows[p0:p1], cols[p0:p1]
        b = np.matmul(rcT.take(c, axis=0), cand.w.take(r, axis=0)[:, :, None])[:, :, 0].astype(np.float64)
        b -= cand.wc.take(r, axis=0)
        return np.maximum(np.sqrt((b * b).sum(axis=1)) - slack.take(c), 0.0)

    return parallel_chunks(part, len(rows), 3 * cand.n, np.empty(len(rows), np.float64))


def node_error(c: np.ndarray, y: np.ndarray, rc: np.ndarray, mode: str = DEFAULT_MODE, ratio: float = RMS_RATIO) -> np.ndarray:
    """Error of each node ``c[i]`` (weights ``y[i]``) against its own reconstruction ``rc[i]`` (a reference loop-free form)."""
    cand = ChromaCandidates(c, y, mode, ratio)
    return pairs(cand, np.arange(len(cand)), rc)


def input_noise(data: np.ndarray, model: str, max_texels: int = 256) -> float:
    """The input's chroma noise per sample, in the units of the chroma tolerance (LDR model units).

    Estimated from the second difference along beta (the innermost grid axis,
    11 samples), where a chroma function that varies smoothly with the light
    direction contributes little and independent noise of RMS ``s`` per sample
    contributes ``6 s**2`` to the mean square (``|c[b-1] - 2 c[b] + c[b+1]|**2``)::

        s = sqrt( sum w |d2|^2 / (6 sum w) ),   w = the sample's luminance

    weighted by luminance like the chroma errors above, over up to
    ``max_texels`` texels spread evenly over the input (so a 256 x 256 memory
    map is read only there).  Curvature of the signal itself counts as noise,
    so this is an upper bound.  Measured (``bench/calibrate.py`` materials,
    64 x 64): rendered wool 0.0106, fabric 0.0306, metal 0.0059; the same stored
    as quality-95 JPEG (UBO2003 folders) wool 0.0317, metal 0.0393, fabric 0.0432
    (docs/compressor.md, "Noisy inputs").

    Parameters
    ----------
    data : ndarray
        ``(N, 16, 7, 11, 11, 3)`` resampled RGB texels.
    model : str
        Colour model (:data:`btfcore.colour.MODELS`).
    """
    from btfcore import colour

    n = len(data)
    if n == 0:
        return 0.0
    pick = np.unique(np.linspace(0, n - 1, min(n, int(max_texels))).astype(np.int64))
    num = den = 0.0
    for i in pick:  # texel by texel: a memory map is read only at the picked texels
        y, c = colour.rgb_to_lum_chroma(np.maximum(np.asarray(data[i], np.float32), 0.0), model)
        d2 = c[..., :-2, :] - 2.0 * c[..., 1:-1, :] + c[..., 2:, :]
        w = np.maximum(y[..., 1:-1], 0.0).astype(np.float64)
        num += float((w * (d2.astype(np.float64) ** 2).sum(axis=-1)).sum())
        den += float(w.sum())
    return float(np.sqrt(num / (6.0 * den)) / UNIT[model]) if den > 0 else 0.0
