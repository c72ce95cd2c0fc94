"""Codebooks under construction: their entries, decoding on demand, and their search indexes.

A book holds only what the file will hold (child indices, quantized scales,
the level-1 values, the chroma points) plus a :class:`~compressor.vq.index.SearchIndex`
over the sketches of its entries' reconstructions.  Reconstructions themselves
are not cached: an entry's reconstruction is decoded when it is scored, from
its children, exactly as a decoder computes it (one gather and one product
per level).  So memory grows with the codebooks' real size (a few bytes per
child index) and the index's short sketches, not with the 13,552 samples of a
level-4 reconstruction.

Reconstructions are relative: a luminance reconstruction sums to about one
(scales are conditional probabilities), chroma is stored without scales.

Kinds of book (scheme ``k``, see :mod:`btfcore.codebooks`):

========  ===========  ===================================================
kind      books        entry
========  ===========  ===================================================
values    P1           11 normalized luminance values (log-quantized)
lum       P2 .. Pk     ``d`` x (index into P(l-1), scale)
point     C0           one chroma point (float16-rounded)
chroma    C1 .. Ck     ``d`` x index into C(l-1)
pair      M            (index into Pk, index into Ck)
upper     U(k+1) .. U4 ``d`` x (index into M or U(l-1), scale)
========  ===========  ===================================================
"""
from __future__ import annotations

import numpy as np

from btfcore import parameterization as param
from .index import SearchIndex
from .sketch import chroma_sketch, lum_sketch, sketch_dim

DIMS = param.LEVEL_DIMS
#: Samples below a node of each level (level 0: one chroma point).
NVEC = {0: 1}
for _lv in (1, 2, 3, 4):
    NVEC[_lv] = NVEC[_lv - 1] * DIMS[_lv]

KINDS = ("values", "lum", "point", "chroma", "pair", "upper")
#: Per-entry arrays of each kind (saved in checkpoints).
ARRAYS = {"values": ("values",), "lum": ("index", "scale"), "point": ("values",), "chroma": ("index",),
          "pair": ("index",), "upper": ("index", "scale")}


def mean_one(v: np.ndarray) -> np.ndarray:
    """Rows scaled to mean one (float32); all-zero rows become ones (as :func:`compressor.ssim.to_mean_one`)."""
    v = np.asarray(v, np.float32)
    s = v.sum(axis=1, dtype=np.float64)
    f = np.where(s > 0, v.shape[1] / np.where(s > 0, s, 1.0), 0.0).astype(np.float32)
    out = v * f[:, None]
    out[s <= 0] = 1.0
    return out


def unique_inverse(ids, count: int):
    """``np.unique(ids, return_inverse=True)`` of entry ids in ``[0, count)``, flattened.

    Where the ids are many against the book's size, marking them in a table
    of ``count`` flags finds the same sorted unique ids and inverse as numpy's
    sort, in linear time (the scorers and decoders ask for millions of child
    ids of books of a few thousand entries); few ids are sorted.
    """
    ids = np.asarray(ids).ravel()
    if len(ids) < UNIQUE_BY_MARKS * count:
        return np.unique(ids, return_inverse=True)
    mark = np.zeros(count, np.bool_)
    mark[ids] = True
    u = np.flatnonzero(mark)
    pos = np.empty(count, np.intp)
    pos[u] = np.arange(len(u))
    return u.astype(ids.dtype, copy=False), pos[ids]


#: :func:`unique_inverse` marks where there are at least this many ids per entry of the book (else it sorts).
UNIQUE_BY_MARKS = 0.25


class Book:
    """One codebook: entries, decoding, and a search index over its reconstructions.

    Parameters
    ----------
    name : str
        ``"P1"``, ``"C0"``, ``"M"``, ``"U3"``, ...
    kind : str
        One of :data:`KINDS`.
    level : int
        Level of the nodes it encodes (0 for chroma points).
    child, chroma_child : Book, optional
        The book its indices point into (for ``pair``: the luminance book and
        ``chroma_child`` the chroma book).
    index_kind : str or None
        :class:`SearchIndex` kind, ``None`` for no index (exhaustive search).
    """

    def __init__(self, name: str, kind: str, level: int, child=None, chroma_child=None, index_kind="auto",
                 chroma_weight: float = 0.0):
        assert kind in KINDS
        self.name, self.kind, self.level = name, kind, level
        self.child, self.chroma_child = child, chroma_child
        self.n = NVEC[level]
        self.dim = {"values": 0, "point": 0, "pair": 2}.get(kind, DIMS.get(level, 0))
        self.has_lum = kind in ("values", "lum", "pair", "upper")
        self.has_chroma = kind in ("point", "chroma", "pair", "upper")
        self.count = 0
        self.cap = 0
        width = {"values": NVEC[1], "point": 2}.get(kind, self.dim)
        self.arrays = {}
        for a in ARRAYS[kind]:
            dt = np.uint32 if a == "index" else np.float32
            self.arrays[a] = np.zeros((0, width), dt)
        #: The nearest-neighbour index over the entries' sketches (None: exhaustive search).
        #: What it holds: the luminance sketch (luminance books), the chroma sketch (chroma books), or
        #: both side by side, the chroma part times ``chroma_weight`` (joint books, see
        #: :func:`compressor.vq.sketch.joint_weight`; 0: the luminance sketch alone).
        self.index_chroma = not self.has_lum
        self.chroma_weight = float(chroma_weight) if (self.has_lum and self.has_chroma) else 0.0
        self.index_kind = index_kind
        self.sketch_d = sketch_dim(level, self.index_chroma)
        if self.chroma_weight > 0:
            self.sketch_d += sketch_dim(level, True)
        self.nn = SearchIndex(self.sketch_d, index_kind) if index_kind else None

    # -------------------------------------------------------------- storage
    def _grow(self, need: int) -> None:
        if need <= self.cap:
            return
        cap = max(64, self.cap)
        while cap < need:
            cap *= 2
        for a, arr in self.arrays.items():
            out = np.zeros((cap,) + arr.shape[1:], arr.dtype)
            out[: self.count] = arr[: self.count]
            self.arrays[a] = out
        self.cap = cap

    def __getattr__(self, name):
        arrays = self.__dict__.get("arrays")
        if arrays is not None and name in arrays:
            return arrays[name]
        raise AttributeError(name)

    def append(self, rec_lum=None, rec_chroma=None, **rows) -> int:
        """Add entries (rows of :data:`ARRAYS`) and index their reconstructions; returns the first new id.

        ``rec_lum`` / ``rec_chroma`` are the new entries' reconstructions (what
        :meth:`decode_lum` / :meth:`decode_chroma` will return for them): the
        search index stores their sketches.
        """
        k = len(next(iter(rows.values())))
        start = self.count
        if k == 0:
            return start
        self._grow(start + k)
        for a, v in rows.items():
            self.arrays[a][start:start + k] = v
        self.count = start + k
        if self.nn is not None:
            self.nn.add(self.sketch(rec_lum, rec_chroma))
        return start

    def sketch(self, lum=None, chroma=None) -> np.ndarray:
        """The index vectors of reconstructions (or of candidates: the same map)."""
        if self.index_chroma:
            return chroma_sketch(self.level, chroma)
        return self._joint(lum_sketch(self.level, mean_one(lum)), chroma)

    def query(self, lum=None, chroma=None) -> np.ndarray:
        """Index vectors of candidates: :class:`~compressor.vq.score.LumCandidates` (already mean one) or chroma ones."""
        if self.index_chroma:
            return chroma_sketch(self.level, chroma.c)
        return self._joint(lum_sketch(self.level, lum.xn), None if chroma is None else chroma.c)

    def _joint(self, lum_sketch_rows: np.ndarray, chroma) -> np.ndarray:
        """A luminance sketch, with the weighted chroma sketch of ``chroma`` beside it in joint books."""
        if self.chroma_weight <= 0:
            return lum_sketch_rows
        return np.concatenate([lum_sketch_rows, self.chroma_weight * chroma_sketch(self.level, chroma)], axis=1)

    def truncate(self, count: int) -> None:
        self.count = int(count)
        self.__dict__.pop("_vm", None)  # entries past count may be made again, differently

    # -------------------------------------------------------------- decoding
    def chain(self, lum: bool):
        """The levels from this book down to its level-1 values (``lum``) or its chroma points, as
        :func:`compressor.vq.loops.walk_chain` reads them, ``[(index, scale or None, col, dim)]`` (``col``: the
        fixed column of a pair, else -1), and the values at the bottom."""
        levels = []
        b = self
        while b.kind not in ("values", "point"):
            pair = b.kind == "pair"
            levels.append((b.arrays["index"], b.arrays["scale"] if lum and "scale" in b.arrays else None,
                           (0 if lum else 1) if pair else -1, 1 if pair else b.dim))
            b = b.chroma_child if (pair and not lum) else b.child
        return levels, b.arrays["values"]

    def decode_lum(self, ids) -> np.ndarray:
        """Luminance reconstructions ``(len(ids), n)`` float32 of entries ``ids``, as a decoder computes them
        (one compiled pass down the chain, :func:`compressor.vq.loops.chain_decode`)."""
        ids = np.asarray(ids, np.int64)
        levels, values = self.chain(True)
        if not levels:
            return values[ids]
        from .loops import chain_decode, over_ids

        out = np.empty((len(ids), self.n), np.float32)
        return over_ids(chain_decode, (levels, values), ids, (out,), self.n)[0]

    def decode_chroma(self, ids) -> np.ndarray:
        """Chroma reconstructions ``(len(ids), n, 2)`` float32 of entries ``ids``."""
        ids = np.asarray(ids, np.int64)
        levels, values = self.chain(False)
        if not levels:
            return values[ids].reshape(len(ids), 1, 2)
        from .loops import chain_decode, over_ids

        out = np.empty((len(ids), 2 * self.n), np.float32)
        return over_ids(chain_decode, (levels, values), ids, (out,), 2 * self.n)[0].reshape(len(ids), self.n, 2)

    def windows(self, ids):
        """Each window (11 samples along beta) of the luminance reconstructions of entries ``ids``: which
        level-1 entry it is and the product of the scales above it (lowest first), two ``(len(ids), W)`` arrays.

        The chain of :meth:`decode_lum` at one value per window instead of eleven.
        """
        ids = np.asarray(ids, np.int64)
        levels, _ = self.chain(True)
        if not levels:
            return ids[:, None], np.ones((len(ids), 1), np.float32)
        from .loops import chain_windows, over_ids

        W = self.n // NVEC[1]
        e, f = np.empty((len(ids), W), np.int64), np.empty((len(ids), W), np.float32)
        return over_ids(chain_windows, (levels,), ids, (e, f), W)

    # the same three level by level in numpy: the second implementation the tests compare with
    def decode_lum_numpy(self, ids) -> np.ndarray:
        """:meth:`decode_lum` level by level in numpy (each level's distinct children decoded once)."""
        ids = np.asarray(ids, np.int64)
        if len(ids) == 0:
            return np.zeros((0, self.n), np.float32)
        if self.kind == "values":
            return self.arrays["values"][ids]
        if self.kind == "pair":
            return self.child.decode_lum_numpy(self.arrays["index"][ids, 0])
        idx = self.arrays["index"][ids]
        u, inv = unique_inverse(idx, self.child.count)
        ch = self.child.decode_lum_numpy(u)[inv].reshape(len(ids), self.dim, -1)
        ch *= self.arrays["scale"][ids][:, :, None]
        return ch.reshape(len(ids), -1)

    def decode_chroma_numpy(self, ids) -> np.ndarray:
        """:meth:`decode_chroma` level by level in numpy."""
        ids = np.asarray(ids, np.int64)
        if len(ids) == 0:
            return np.zeros((0, self.n, 2), np.float32)
        if self.kind == "point":
            return self.arrays["values"][ids].reshape(len(ids), 1, 2)
        if self.kind == "pair":
            return self.chroma_child.decode_chroma_numpy(self.arrays["index"][ids, 1])
        idx = self.arrays["index"][ids]
        u, inv = unique_inverse(idx, self.child.count)
        return self.child.decode_chroma_numpy(u)[inv].reshape(len(ids), -1, 2)

    def windows_numpy(self, ids):
        """:meth:`windows` level by level in numpy."""
        ids = np.asarray(ids, np.int64)
        if self.kind == "values" or len(ids) == 0:
            return ids[:, None], np.ones((len(ids), 1), np.float32)
        if self.kind == "pair":
            return self.child.windows_numpy(self.arrays["index"][ids, 0])
        u, inv = unique_inverse(self.arrays["index"][ids], self.child.count)
        e, sc = self.child.windows_numpy(u)
        sc = sc[inv].reshape(len(ids), self.dim, -1) * self.arrays["scale"][ids][:, :, None]
        return e[inv].reshape(len(ids), -1), sc.reshape(len(ids), -1)

    def values_book(self) -> "Book":
        """The level-1 book this luminance book's entries end in (``P1``)."""
        b = self
        while b.kind != "values":
            b = b.child
        return b

    def value_moments(self) -> np.ndarray:
        """Of every level-1 entry (``values`` books): ``(5, count)`` float32, what
        :class:`compressor.vq.score.WindowStats` reads (:func:`compressor.vq.score.value_moments`).

        Entries never change once made, so each is computed once, when first asked for.
        """
        have = self.__dict__.get("_vm")
        done = 0 if have is None else have.shape[1]
        if done < self.count:
            from .score import value_moments

            new = value_moments(self.arrays["values"][done: self.count])
            self._vm = new if have is None else np.concatenate([have, new], axis=1)
        return self._vm[:, : self.count]

    def decode(self, ids):
        """``(luminance or None, chroma or None)`` reconstructions of entries ``ids``."""
        return (self.decode_lum(ids) if self.has_lum else None,
                self.decode_chroma(ids) if self.has_chroma else None)

    # -------------------------------------------------------------- checkpoints
    def state(self) -> dict:
        out = {f"{self.name}.count": np.array(self.count)}
        for a, arr in self.arrays.items():
            out[f"{self.name}.{a}"] = arr[: self.count]
        if self.nn is not None:
            out[f"{self.name}.nn_state"] = self.nn.state()
        return out

    def load_state(self, st) -> None:
        n = int(st[f"{self.name}.count"])
        self.count = 0
        self.__dict__.pop("_vm", None)
        self._grow(n)
        for a in self.arrays:
            self.arrays[a][:n] = st[f"{self.name}.{a}"]
        self.count = n
        if self.nn is not None:
            self.nn = SearchIndex.from_state(self.sketch_d, self.index_kind, st[f"{self.name}.nn_state"])

    def nbytes(self) -> int:
        """Memory of the entries (at their current capacity) and the index."""
        return sum(a.nbytes for a in self.arrays.values()) + (self.nn.nbytes() if self.nn is not None else 0)


class BookSet:
    """The books of one scheme ``k`` (1..4), wired to their children.

    Attributes
    ----------
    P : dict[int, Book]
        Luminance ``P1..Pk``.
    C : dict[int, Book]
        Chroma ``C0..Ck``.
    M : Book
    U : dict[int, Book]
        ``U(k+1)..U4``.
    """

    def __init__(self, scheme: int, index_kind="auto", chroma_weight: float = 0.0):
        k = self.k = int(scheme)
        self.P = {1: Book("P1", "values", 1, index_kind=index_kind)}
        for lv in range(2, k + 1):
            self.P[lv] = Book(f"P{lv}", "lum", lv, child=self.P[lv - 1], index_kind=index_kind)
        self.C = {0: Book("C0", "point", 0, index_kind=index_kind)}
        for lv in range(1, k + 1):
            self.C[lv] = Book(f"C{lv}", "chroma", lv, child=self.C[lv - 1], index_kind=index_kind)
        self.M = Book("M", "pair", k, child=self.P[k], chroma_child=self.C[k], index_kind=index_kind,
                      chroma_weight=chroma_weight)
        self.U = {}
        below = self.M
        for lv in range(k + 1, 5):
            self.U[lv] = below = Book(f"U{lv}", "upper", lv, child=below, index_kind=index_kind,
                                      chroma_weight=chroma_weight)

    def joint(self, lv: int) -> Book:
        """The joint (luminance and chroma) book of level ``lv >= k``: ``M`` or ``U_lv``."""
        return self.M if lv == self.k else self.U[lv]

    def all(self) -> list:
        return [*self.P.values(), *self.C.values(), self.M, *self.U.values()]

    def sizes(self) -> dict:
        return {b.name: b.count for b in self.all()}

    def nbytes(self) -> int:
        return sum(b.nbytes() for b in self.all())
