"""The chroma error that decides whether a node's chroma may reuse an entry.

Chroma is stored without scales (:mod:`compressor.colour`: ratios to the
luminance, or u'v'), so the same chroma difference weighs very differently
in a bright and in a dark sample: in a dark sample it changes the RGB (and
what a viewer sees) by almost nothing, and there chroma as a ratio is also
noisiest.  Two errors are defined:

``"wrms"`` (default)
    Luminance-weighted RMS of the chroma difference over the node's samples::

        e = sqrt( sum_i w_i |c_i - r_i|^2 / sum_i w_i ),   w_i = y_i

    with ``y`` the candidate's own luminance and ``|.|`` the Euclidean norm of
    the two chroma coordinates.  ``y_i |c_i - r_i|`` is (up to a constant per
    model) the error of the absolute colour difference signal of sample
    ``i``, so ``e`` is the colour error of the node relative to its mean
    luminance, the quantity a render integrates.  A black node (all ``y = 0``)
    has no visible colour: its error is 0.  Because the weights of a node are
    the sum of its children's, a node built from children that each keep
    ``e <= t`` keeps ``e <= t`` itself: one tolerance serves every level.
``"max"``
    The largest absolute difference of a chroma coordinate over all samples
    (the encoder of 2026-12-13 and earlier): exact but blind to luminance, so
    noise in dark samples keeps chroma from being shared.

Both are given in the units of the colour model's chroma; :data:`UNIT`
converts the user's tolerance (in units of the LDR model) so that one value
means about the same visible difference in both models.
"""
from __future__ import annotations

import numpy as np

from .parallel import parallel_chunks

MODES = ("wrms", "max")
#: Chroma units per unit of the user's tolerance, per colour model.  A change of
#: 0.01 in a (Cb/Y, Cr/Y) ratio and of 0.004 in (u', v') are about equally
#: visible on mid-grey colours (CIEDE2000 about 1; docs/compressor.md).
UNIT = {"ycbcr-ratio": 1.0, "luv-ratio": 0.4}


class ChromaCandidates:
    """Chroma candidates ``(C, n, 2)`` with the luminance ``(C, n)`` that weighs their samples."""

    def __init__(self, c: np.ndarray, y: np.ndarray, mode: str = "wrms"):
        if mode not in MODES:
            raise ValueError(f"unknown chroma error {mode!r}; use {' or '.join(MODES)}")
        c = np.asarray(c, np.float32)
        self.c = c.reshape(len(c), c.size // (2 * len(c)) if len(c) else (c.shape[1] if c.ndim == 3 else 1), 2)
        self.mode = mode
        self.n = self.c.shape[1]
        if mode == "wrms":
            y = np.maximum(np.asarray(y, np.float64).reshape(len(c), -1), 0.0)
            s = y.sum(axis=1)
            self.w = np.where(s[:, None] > 0, y / np.where(s > 0, s, 1.0)[:, None], 0.0).astype(np.float32)

    def __len__(self):
        return len(self.c)

    def take(self, rows) -> "ChromaCandidates":
        """The candidates ``rows``."""
        out = object.__new__(ChromaCandidates)
        out.mode, out.n, out.c = self.mode, self.n, self.c[rows]
        if self.mode == "wrms":
            out.w = self.w[rows]
        return out


def pairs(cand: ChromaCandidates, rows, rc: np.ndarray, cols=None) -> np.ndarray:
    """Error ``(P,)`` float64 of candidate ``rows[p]`` against chroma reconstruction ``rc[cols[p]]``.

    ``rc`` is ``(E, n, 2)``; ``cols`` defaults to ``arange(P)`` (one reconstruction per pair).
    """
    rows = np.asarray(rows, np.int64)
    P = len(rows)
    cols = np.arange(P) if cols is None else np.asarray(cols, np.int64)
    rc = np.asarray(rc, np.float32).reshape(len(rc), -1, 2)

    def part(p0, p1):
        r = rows[p0:p1]
        d = cand.c[r] - rc[cols[p0:p1]]
        if cand.mode == "max":
            return np.abs(d).max(axis=(1, 2))
        e2 = (d * d).sum(axis=2, dtype=np.float64)
        return np.sqrt(np.einsum("pi,pi->p", cand.w[r].astype(np.float64), e2))

    return parallel_chunks(part, P, 2 * cand.n, np.empty(P, np.float64))


def node_error(c: np.ndarray, y: np.ndarray, rc: np.ndarray, mode: str = "wrms") -> np.ndarray:
    """Error of each node ``c[i]`` (weights ``y[i]``) against its own reconstruction ``rc[i]`` (a reference loop-free form)."""
    cand = ChromaCandidates(c, y, mode)
    return pairs(cand, np.arange(len(cand)), rc)
