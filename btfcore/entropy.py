"""Empirical entropies of index streams: how many bits the indices need, alone and given a neighbour.

For a stream laid out as ``rows x dims`` (:mod:`btfcore.context_coding`):
the zeroth-order entropy ``H(X)`` of its indices, ``H(D)`` of the
differences mode 2 codes, and the conditional entropies ``H(X | C)`` given
one context ``C``: the left neighbour ``x[r, j - 1]``, the upper neighbour
``x[r - 1, j]``, or the parent's sibling ``x[s, j]`` (:func:`btfcore.context_coding.sibling_rows`);
a missing context (first column, first row, no sibling) is a context value
of its own.

These are plug-in estimates from the stream's own counts, with no cost for
describing the distribution.  ``H(X)`` times the count is what an ideal
static code of the indices needs beyond its table; ``H(X | C)`` is lower
than anything a decoder that learns the distribution can reach when the
contexts take many values seen once or twice each (a context seen once has
conditional entropy 0), so the conditional figures show which context
carries information, and the context-coded size is the achievable figure.
"""
from __future__ import annotations

import numpy as np

from .context_coding import sibling_rows


def entropy(counts) -> float:
    """Shannon entropy in bits of a distribution given by non-negative counts.

    Examples
    --------
    >>> entropy([1, 1, 1, 1]), entropy([5, 0]), round(entropy([3, 1]), 4)
    (2.0, 0.0, 0.8113)
    """
    c = np.asarray(counts, dtype=np.float64).ravel()
    c = c[c > 0]
    if c.size == 0:
        return 0.0
    p = c / c.sum()
    return float(-(p * np.log2(p)).sum()) + 0.0


def _joint_codes(*arrays) -> np.ndarray:
    """One int64 code per position for the tuple of the arrays' values (shifted by one: -1 is 'missing')."""
    code = np.zeros(np.asarray(arrays[0]).size, dtype=np.int64)
    for a in arrays:
        a = np.asarray(a, dtype=np.int64).ravel() + 1
        code = code * (int(a.max()) + 1 if a.size else 1) + a
    return code


def h0(values) -> float:
    """Zeroth-order entropy of a stream, bits per symbol (0 for an empty stream)."""
    v = np.asarray(values).ravel()
    if v.size == 0:
        return 0.0
    return entropy(np.unique(v, return_counts=True)[1])


def conditional(values, context) -> float:
    """``H(X | C)`` in bits per symbol: the plug-in ``H(X, C) - H(C)`` over the stream's positions."""
    v = np.asarray(values).ravel()
    if v.size == 0:
        return 0.0
    joint = _joint_codes(context, v)
    return max(0.0, h0(joint) - h0(np.asarray(context).ravel()))


def contexts(values, dims: int, sib=None) -> dict:
    """The left, upper and parent's-sibling neighbour of every index (-1 where there is none)."""
    x = np.asarray(values, dtype=np.int64).reshape(-1, dims)
    left = np.full_like(x, -1)
    left[:, 1:] = x[:, :-1]
    up = np.full_like(x, -1)
    up[1:] = x[:-1]
    parent = np.full_like(x, -1)
    if sib is not None:
        s = np.asarray(sib, dtype=np.int64)
        has = s >= 0
        parent[has] = x[s[has]]
    return {"left": left.ravel(), "up": up.ravel(), "parent": parent.ravel()}


def stream_entropies(values, alphabet: int, dims: int, parent=None, parent_dims: int = 1) -> dict:
    """Entropy figures of one index stream, bits per symbol.

    Parameters
    ----------
    values : array_like of int
    alphabet : int
        Size of the child codebook (for the differences, taken modulo it).
    dims : int
        Indices per row.
    parent, parent_dims
        The stream that indexes this stream's rows, for the parent's-sibling
        context (``None``: none, e.g. the texel stream).

    Returns
    -------
    dict
        ``h0`` (``H(X)``), ``h_delta`` (``H(D)`` of the mode-2 differences),
        ``h_left``, ``h_up``, ``h_parent`` (``H(X | C)``; ``h_parent`` is
        ``None`` without a parent stream), ``distinct`` (indices used).
    """
    from .huffman import deltas

    v = np.asarray(values, dtype=np.int64).ravel()
    rows = v.size // dims if dims else 0
    sib = sibling_rows(parent, parent_dims, rows) if parent is not None else None
    ctx = contexts(v, dims, sib)
    return {"h0": h0(v), "h_delta": h0(deltas(v, alphabet)) if v.size else 0.0,
            "h_left": conditional(v, ctx["left"]), "h_up": conditional(v, ctx["up"]),
            "h_parent": conditional(v, ctx["parent"]) if parent is not None else None,
            "distinct": int(np.unique(v).size)}
