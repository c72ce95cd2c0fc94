"""The MLVQ encoder: online threshold VQ with top-down pruning and bottom-up insertion.

One texel at a time (in batches of sibling texels), the encoder walks the
codebook hierarchy of :mod:`compressor.codebooks` from the top:

1. *Pruning, top-down.*  The whole 4D texel (luminance and chroma) is scored
   against the level-4 codebook (``U4``, or ``M`` in scheme 4).  A match
   (vector SSIM >= the level's threshold, chroma within tolerance) is reused:
   index + scale.  Only a texel that finds no match is split into its 16
   level-3 children, which are matched against level 3, and so on down.
2. *Insertion, bottom-up.*  An unmatched node becomes a new entry built from
   its already encoded children: their indices and their *quantized* scales
   (:func:`compressor.quantize.entry_quantizer`), and its reconstruction cache
   is exactly what a decoder will compute for it.  A new entry is checked
   against its own candidate; if it misses the level's threshold (errors of
   the children added up) its children are re-encoded without sharing, so
   every node keeps the promise of its level.
3. At the scheme's level ``k`` the node is split into luminance (``P_k``, a
   chain of normalized PDFs) and chroma (``C_k``, scale-free) which are
   encoded separately; codebook ``M`` holds the (luminance, chroma) pair.

Sibling candidates are scored in one call against the entries that existed
before the call (the expensive, parallel part: numpy or OpenCL, see
:mod:`compressor.vq_reference` and :mod:`compressor.vq_opencl`); they are then
resolved serially on the host, where entries inserted by earlier siblings of
the same call are scored with the numpy reference.  Both backends therefore
take exactly the same decisions as long as their scores agree.

Thresholds from ``quality`` (documented in docs/compressor.md)::

    t4 = quality                 (SSIM of a whole texel)
    t_l = 1 - (1 - quality) * SHRINK ** (4 - l)      l = 3, 2, 1
    chroma tolerance = CHROMA_TOL * (1 - quality)    (largest abs difference)
"""
from __future__ import annotations

import contextlib
import hashlib
import itertools
import json
import os
import time

import numpy as np

from . import codebooks as cbk
from . import colour
from . import parameterization as param
from .errors import ConfigError
from .quantize import entry_quantizer, texel_quantizer
from .ssim import vector_ssim
from .vq_reference import ATTRS, Book, NumpyCore, candidate_stats

DIMS = param.LEVEL_DIMS
#: Samples below a node of each level (level 0: one chroma point).
NVEC = {0: 1}
for _lv in (1, 2, 3, 4):
    NVEC[_lv] = NVEC[_lv - 1] * DIMS[_lv]
#: Default user quality.
DEFAULT_QUALITY = 0.9
#: Each level below is this much closer to SSIM 1 than the one above.
SHRINK = 0.75
#: Chroma tolerance per unit of (1 - quality).
CHROMA_TOL = 0.5
#: Default candidates kept by the L2 preselection before exact SSIM (0: exhaustive).
DEFAULT_PRESELECT = 16
#: Entries searched per codebook: the most recent this many (0: all).  A
#: texel's neighbours were encoded shortly before it (raster order), so its
#: matches are mostly among recent entries; bounding the search keeps the
#: cost per texel from growing with the codebooks (docs/compressor.md).
DEFAULT_WINDOW = 16384
#: Texels scored together at the top level.
TEXEL_BATCH = 16
#: Scores are rounded to this many decimals before choosing the best match, so
#: float32 (OpenCL) and float64 (numpy) scoring take the same decision.
SCORE_DECIMALS = 6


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


@contextlib.contextmanager
def single_thread_blas():
    """Run numpy's BLAS on one thread inside the block.

    The encoder makes many thousands of tiny matrix products; OpenBLAS starting
    its threads for each costs up to 30x their run time on a loaded 2-core
    machine (measured: 8 ms instead of 0.26 ms for an 11 x 11 by 11 x 4540
    product).  Uses the thread setter of numpy's bundled scipy-openblas; does
    nothing where that is not the BLAS.
    """
    import ctypes
    import glob

    lib = get = set_ = None
    libdir = os.path.join(os.path.dirname(np.__file__), os.pardir, "numpy.libs")
    for path in glob.glob(os.path.join(libdir, "libscipy_openblas*.so")):
        try:
            lib = ctypes.CDLL(path)
            get, set_ = lib.scipy_openblas_get_num_threads64_, lib.scipy_openblas_set_num_threads64_
        except (OSError, AttributeError):
            lib = None
    if lib is None:
        yield
        return
    before = get()
    set_(ctypes.c_int(1))
    try:
        yield
    finally:
        set_(ctypes.c_int(before))


def auto_backend() -> str:
    """``"opencl"`` where a GPU OpenCL device exists or ``MLVQ_OPENCL_DEVICE`` names one, else ``"numpy"``.

    On a CPU-only machine the OpenCL device (PoCL) shares the cores numpy uses
    and was measured slower than numpy (docs/compressor.md).
    """
    from . import opencl

    if os.environ.get(opencl.ENV_VAR, "").strip():
        return "opencl"
    try:
        import pyopencl as cl

        if any(d.type & cl.device_type.GPU for _, d in opencl.list_devices()):
            return "opencl"
    except Exception:  # no OpenCL at all: the reference backend still works
        pass
    return "numpy"


def make_core(backend: str):
    """The scoring backend: ``"auto"``, ``"numpy"``, ``"opencl"`` or ``"opencl-all"`` (every call on the device)."""
    if backend == "auto":
        backend = auto_backend()
    if backend == "numpy":
        return NumpyCore()
    if backend in ("opencl", "opencl-all"):
        from .vq_opencl import OpenCLCore

        return OpenCLCore(min_work=0) if backend == "opencl-all" else OpenCLCore()
    if hasattr(backend, "ssim"):
        return backend
    raise ConfigError(f"unknown backend {backend!r}; use numpy or opencl")


# ====================================================================== chroma tries
def _trie_insert(trie: dict, row, entry: int) -> None:
    """Add ``entry`` under its child-index tuple ``row``: nested dicts by position, a list of entries at the end."""
    row = [int(i) for i in row]
    node = trie
    for i in row[:-1]:
        node = node.setdefault(i, {})
    node.setdefault(row[-1], []).append(entry)


def _trie_matches(trie: dict, children: list) -> dict:
    """``{entry: distance}`` of the entries whose tuple takes, at every position, one of that child's matches.

    ``children[p]`` maps the child entries (or points) within the tolerance of
    child ``p`` to their distances; an entry's distance is the largest of its
    children's.  Only prefixes present in the trie are followed.
    """
    out = {}
    last = len(children) - 1
    stack = [(trie, 0, 0.0)]
    while stack:
        node, pos, dist = stack.pop()
        for cid, cd in children[pos].items():
            nxt = node.get(cid)
            if nxt is None:
                continue
            dd = cd if cd > dist else dist
            if pos == last:
                for e in nxt:
                    out[e] = dd
            else:
                stack.append((nxt, pos + 1, dd))
    return out


# ====================================================================== encoder
class Encoder:
    """Codebooks under construction for one scheme, and the walk that fills them.

    Parameters
    ----------
    scheme : int
        1..4, the level of codebook ``M``.
    hdr : bool
    model : str
        Colour model (:data:`compressor.colour.MODELS`).
    thresholds : dict
        From :func:`thresholds_for`.
    core : NumpyCore or OpenCLCore
    preselect : int
        Candidates kept by the L2 preselection (0 = exhaustive SSIM).
    window : int
        Only the most recent ``window`` entries of a codebook are searched
        (0 = all of them).  Exhaustive search (``preselect`` 0) searches all.
    """

    def __init__(self, scheme, hdr, model, thresholds, core, preselect=DEFAULT_PRESELECT, window=DEFAULT_WINDOW):
        self.k, self.hdr, self.model = int(scheme), bool(hdr), model
        self.t = thresholds
        self.core = core
        self.host = NumpyCore()
        self.preselect = int(preselect or 0)
        self.window = int(window or 0)
        self.q = entry_quantizer(self.hdr)
        k = self.k
        self.P = {1: Book("P1", 11, 0, lum=True, chroma=False, scaled=False)}
        for lv in range(2, k + 1):
            self.P[lv] = Book(f"P{lv}", NVEC[lv], DIMS[lv], lum=True, chroma=False, scaled=True)
        self.C = {0: Book("C0", 1, 0, lum=False, chroma=True, scaled=False)}
        for lv in range(1, k + 1):
            self.C[lv] = Book(f"C{lv}", NVEC[lv], DIMS[lv], lum=False, chroma=True, scaled=False)
        self.M = Book("M", NVEC[k], 2, lum=True, chroma=True, scaled=False)
        self.U = {lv: Book(f"U{lv}", NVEC[lv], DIMS[lv], lum=True, chroma=True, scaled=True)
                  for lv in range(k + 1, 5)}
        self.pairs: dict = {}
        self.fallbacks = 0
        #: per chroma level >= 1: a trie of the entries' child-index tuples (see _trie_insert)
        self.chroma_trie = {lv: {} for lv in range(1, k + 1)}

    def books(self) -> list:
        return [*self.P.values(), *self.C.values(), self.M, *self.U.values()]

    # ---------------------------------------------------------------- scoring
    def _first(self, book) -> int:
        """The first entry of ``book`` a search looks at (:attr:`window`)."""
        if self.window and self.preselect:
            return max(0, book.count - self.window)
        return 0

    def _lum_scores(self, book, x, a, L):
        """Rounded SSIM (B, count) of candidates against a book's existing entries (-inf where pruned)."""
        stop = book.count
        if stop == 0:
            return np.zeros((len(x), 0))
        lo = self._first(book)
        if self.preselect and stop > self.preselect:
            if lo + self.preselect >= stop:
                ids = np.broadcast_to(np.arange(lo, stop), (len(x), stop - lo))
            else:
                d = self.core.l2(book, x, a, stop, start=lo)
                ids = lo + np.sort(np.argpartition(d, self.preselect - 1, axis=1)[:, : self.preselect], axis=1)
            s = self.core.ssim(book, x, a, L, stop, ids=ids)
            out = np.full((len(x), stop), -np.inf)
            np.put_along_axis(out, ids, s, axis=1)
            return np.round(out, SCORE_DECIMALS)
        return np.round(self.core.ssim(book, x, a, L, stop), SCORE_DECIMALS)

    def _host_lum(self, book, prep, L, j, start):
        """Rounded SSIM of candidate ``j`` of a prepared batch against entries ``start..count`` (host, numpy)."""
        return np.round(self.host.ssim_range(book, prep, L, j, start, book.count), SCORE_DECIMALS)

    def _best(self, ok, score):
        """Index of the best valid score (ties: lowest index), or -1."""
        s = np.where(ok, score, -np.inf)
        i = int(np.argmax(s))
        if s[i] == -np.inf:  # no valid score (valid ones are finite)
            return -1, -np.inf
        return i, s[i]

    @staticmethod
    def _best_rows(ok, score):
        """:meth:`_best` of every row: indices (B,) (-1 where none) and scores (B,)."""
        B = len(ok)
        if ok.shape[1] == 0:
            return np.full(B, -1, np.int64), np.full(B, -np.inf)
        s = np.where(ok, score, -np.inf)
        i = np.argmax(s, axis=1)
        sc = s[np.arange(B), i]
        i[sc == -np.inf] = -1
        return i, sc

    # ---------------------------------------------------------------- levels
    def _child_scales(self, x, children_rl, lv):
        """Quantized scales of children so that the node's reconstruction keeps each child's sum."""
        d = DIMS[lv]
        xs = x.reshape(d, -1).sum(axis=1, dtype=np.float64)
        S = xs.sum()
        rho = children_rl.sum(axis=1, dtype=np.float64)
        raw = np.where((S > 0) & (rho > 0), xs / np.where(S > 0, S, 1.0) / np.where(rho > 0, rho, 1.0), 0.0)
        return self.q.roundtrip(raw)

    def encode_lum(self, lv, x, exact=False):
        """Encode luminance nodes ``x`` (B, NVEC[lv]) into ``P_lv``; return indices and reconstructions."""
        book = self.P[lv]
        B = len(x)
        start = book.count
        thr = self.t[lv]
        if not exact:
            a, L = candidate_stats(x)
            pre = self._lum_scores(book, x, a, L)
            pe, psc = self._best_rows(pre >= thr, pre)
            prep = None
        idx = np.empty(B, np.int64)
        rec = np.empty((B, NVEC[lv]), np.float32)
        for j in range(B):
            e = -1
            if not exact:
                e, sc = int(pe[j]), psc[j]
                if book.count > start:
                    if prep is None:
                        prep = self.host.prepare(book, x, a)
                    s2 = self._host_lum(book, prep, L, j, start)
                    e2, sc2 = self._best(s2 >= thr, s2)
                    if e2 >= 0 and sc2 > sc:
                        e = start + e2
            if e < 0:
                e = self._insert_lum(lv, x[j], exact)
            idx[j] = e
            rec[j] = book.rl[e]
        self.core.commit(book, start)
        return idx, rec

    def _insert_lum(self, lv, x, exact):
        book = self.P[lv]
        if lv == 1:
            s = float(x.sum(dtype=np.float64))
            v = (x / s).astype(np.float32) if s > 0 else np.full(11, 1.0 / 11, np.float32)
            v = self.q.roundtrip(v)  # the file stores level-1 values log-quantized like scales
            return book.append(values=v[None], rl=v[None])
        ch = x.reshape(DIMS[lv], NVEC[lv - 1])
        ci, crl = self.encode_lum(lv - 1, ch, exact)
        sc = self._child_scales(x, crl, lv)
        rl = self.core.reconstruct(self.P[lv - 1], ci, sc)
        if not exact and vector_ssim(x[None], rl[None])[0, 0] < self.t[lv]:
            self.fallbacks += 1
            ci, crl = self.encode_lum(lv - 1, ch, True)
            sc = self._child_scales(x, crl, lv)
            rl = self.core.reconstruct(self.P[lv - 1], ci, sc)
        return book.append(index=ci[None], scale=sc[None], rl=rl[None])

    def encode_chroma(self, lv, c, exact=False):
        """Encode chroma nodes ``c`` (B, NVEC[lv], 2) into ``C_lv``; return indices and reconstructions."""
        book = self.C[lv]
        B = len(c)
        start = book.count
        tol = self.t["chroma"]
        lo = self._first(book)
        pe = None
        if not exact and book.count and lv >= 1:
            pe = self._chroma_lookup(lv, c, lo)
        elif not exact and book.count:
            d = self.core.chroma_dist(book, c, book.count, start=lo, tol=tol)
            pe, _ = self._best_rows(d <= tol, -d)
            pe[pe >= 0] += lo
        idx = np.empty(B, np.int64)
        rec = np.empty((B, NVEC[lv], 2), np.float32)
        for j in range(B):
            e = -1
            if not exact:
                if pe is not None:
                    e = int(pe[j])
                if e < 0 and book.count > start:
                    d2 = self.host.chroma_dist(book, c[j:j + 1], book.count, start, tol)[0]
                    e2, _ = self._best(d2 <= tol, -d2)
                    if e2 >= 0:
                        e = start + e2
            if e < 0:
                e = self._insert_chroma(lv, c[j], exact)
            idx[j] = e
            rec[j] = book.rc[e]
        self.core.commit(book, start)
        return idx, rec

    def _insert_chroma(self, lv, c, exact):
        book = self.C[lv]
        if lv == 0:
            p = c.reshape(1, 2).astype(np.float16).astype(np.float32)  # the file stores chroma points as float16
            return book.append(values=p, rc=p.reshape(1, 1, 2))
        ci, crc = self.encode_chroma(lv - 1, c.reshape(DIMS[lv], NVEC[lv - 1], 2), exact)
        e = book.append(index=ci[None], rc=crc.reshape(1, -1, 2))
        _trie_insert(self.chroma_trie[lv], ci, e)
        return e

    # ---------------------------------------------------------------- chroma by index
    def _chroma_lookup(self, lv, c, lo):
        """The match :meth:`encode_chroma`'s scan by value would find, found through child-index tuples.

        An entry of ``C_lv`` reconstructs the chroma points its index chain
        ends in, so a node is within the tolerance of it exactly when every
        sample is within the tolerance of the entry's point for it.  Each
        sample's points within the tolerance (usually one: the rendered
        materials have 4-12 points) give the child tuples a matching entry can
        have, level by level; the tries of :attr:`chroma_trie` turn tuples
        into entries.  Same distances (float32 largest differences), same
        choice (nearest among entries ``lo..count``, ties to the lowest index)
        as the scan, for a few table lookups instead of a pass over the book.

        Returns
        -------
        ndarray (B,) int64
            The entry, -1 where none is within the tolerance.
        """
        tol = self.t["chroma"]
        P = self.C[0]
        s = np.asarray(c, np.float32).reshape(-1, 2)
        d = np.abs(s[:, None, :] - P.values[None, : P.count]).max(-1)
        rr, cc = np.nonzero(d <= tol)
        opts = [{} for _ in range(len(s))]
        for r, p, v in zip(rr.tolist(), cc.tolist(), d[rr, cc].tolist()):
            opts[r][p] = v
        for level in range(1, lv + 1):
            trie, dd = self.chroma_trie[level], DIMS[level]
            opts = [_trie_matches(trie, opts[n0:n0 + dd]) for n0 in range(0, len(opts), dd)]
        stop = self.C[lv].count
        out = np.full(len(c), -1, np.int64)
        for j, o in enumerate(opts):
            best = min(((dist, e) for e, dist in o.items() if lo <= e < stop), default=None)
            if best is not None:
                out[j] = best[1]
        return out

    def encode_upper(self, lv, x, c, exact=False):
        """Encode joint (luminance, chroma) nodes at level ``lv >= k`` (``U_lv`` or ``M``)."""
        book = self.M if lv == self.k else self.U[lv]
        B = len(x)
        start = book.count
        thr, tol = self.t[lv], self.t["chroma"]
        pre = prep = None
        if not exact:
            a, L = candidate_stats(x)
        if not exact and book.count:
            pre = self._lum_scores(book, x, a, L)
            # chroma only where the luminance already matches (most pairs fail there first)
            ok = pre >= thr
            ci, ei = np.nonzero(ok)
            if len(ci):
                ok[ci, ei] = self.host.chroma_pairs(book, c, ci, ei) <= tol
            pe, psc = self._best_rows(ok, pre)
        idx = np.empty(B, np.int64)
        rec = np.empty((B, NVEC[lv]), np.float32)
        rc = np.empty((B, NVEC[lv], 2), np.float32)
        for j in range(B):
            e, sc = -1, -np.inf
            if pre is not None:
                e, sc = int(pe[j]), psc[j]
            if not exact and book.count > start:
                if prep is None:
                    prep = self.host.prepare(book, x, a)
                s2 = self._host_lum(book, prep, L, j, start)
                ok2 = s2 >= thr
                (e_,) = np.nonzero(ok2)
                if len(e_):
                    ok2[e_] = self.host.chroma_pairs(book, c[j:j + 1], np.zeros_like(e_), start + e_) <= tol
                e2, sc2 = self._best(ok2, s2)
                if e2 >= 0 and sc2 > sc:
                    e = start + e2
            if e < 0:
                e = self._insert_upper(lv, x[j], c[j], exact)
            idx[j] = e
            rec[j] = book.rl[e]
            rc[j] = book.rc[e]
        self.core.commit(book, start)
        return idx, rec, rc

    def _insert_upper(self, lv, x, c, exact):
        if lv == self.k:
            li, rl = self.encode_lum(lv, x[None], exact)
            ci, rcc = self.encode_chroma(lv, c[None], exact)
            key = (int(li[0]), int(ci[0]))
            if key in self.pairs:
                return self.pairs[key]
            e = self.M.append(index=np.array([key], np.uint32), rl=rl, rc=rcc)
            self.pairs[key] = e
            return e
        book = self.U[lv]
        d, n = DIMS[lv], NVEC[lv - 1]
        ch, cc = x.reshape(d, n), c.reshape(d, n, 2)
        child = self.M if lv - 1 == self.k else self.U[lv - 1]
        ci, crl, crc = self.encode_upper(lv - 1, ch, cc, exact)
        sc = self._child_scales(x, crl, lv)
        rl = self.core.reconstruct(child, ci, sc)
        if not exact and vector_ssim(x[None], rl[None])[0, 0] < self.t[lv]:
            self.fallbacks += 1
            ci, crl, crc = self.encode_upper(lv - 1, ch, cc, True)
            sc = self._child_scales(x, crl, lv)
            rl = self.core.reconstruct(child, ci, sc)
        return book.append(index=ci[None], scale=sc[None], rl=rl[None], rc=crc.reshape(1, -1, 2))

    def encode_texels(self, y, chroma):
        """Encode texels: luminance (B, 13552), chroma (B, 13552, 2); return indices and raw texel scales."""
        idx, rec, _ = self.encode_upper(4, y, chroma)
        S = y.sum(axis=1, dtype=np.float64)
        rho = rec.sum(axis=1, dtype=np.float64)
        ts = np.where(rho > 0, S / np.where(rho > 0, rho, 1.0), 0.0)
        return idx, ts

    # ---------------------------------------------------------------- output
    def to_mlvq(self, height, width, texel_index, texel_scale_raw, metadata) -> cbk.MLVQ:
        """The finished codebooks (entry scales already quantized; texel scales quantized here)."""
        tq = texel_quantizer(texel_scale_raw, self.hdr)
        k = self.k

        def lvl(book, scaled=True):
            n = book.count
            return cbk.Level(book.index[:n].astype(np.uint32).copy(),
                             book.scale[:n].astype(np.float32).copy() if scaled else None)

        m = cbk.MLVQ(
            scheme=k, hdr=self.hdr, colour_model=self.model, height=height, width=width,
            texel_index=np.asarray(texel_index, np.uint32), texel_scale=tq.roundtrip(texel_scale_raw),
            lum_values=self.P[1].values[: self.P[1].count].copy(),
            lum={lv: lvl(self.P[lv]) for lv in range(2, k + 1)},
            chroma_points=self.C[0].values[: self.C[0].count].copy(),
            chroma={lv: lvl(self.C[lv], False) for lv in range(1, k + 1)},
            M=self.M.index[: self.M.count, :2].astype(np.uint32).copy(),
            upper={lv: lvl(self.U[lv]) for lv in range(k + 1, 5)},
            metadata=metadata)
        m.metadata["texel_scale_range"] = [tq.lo, tq.hi]
        return m

    # ---------------------------------------------------------------- checkpoints
    _ATTRS = ATTRS

    def state(self) -> dict:
        """All books as arrays (for a checkpoint)."""
        out = {}
        for b in self.books():
            out[f"{b.name}.count"] = np.array(b.count)
            for a in self._ATTRS:
                v = getattr(b, a)
                if v is not None:
                    out[f"{b.name}.{a}"] = v[: b.count]
        out["pairs"] = np.array([(a, b, e) for (a, b), e in self.pairs.items()], np.int64).reshape(-1, 3)
        out["fallbacks"] = np.array(self.fallbacks)
        return out

    def load_state(self, st) -> None:
        """Restore books saved by :meth:`state`."""
        for b in self.books():
            n = int(st[f"{b.name}.count"])
            b.truncate(0)
            b._grow(n)
            for a in self._ATTRS:
                if getattr(b, a) is not None:
                    getattr(b, a)[:n] = st[f"{b.name}.{a}"]
            b.count = n
        self.pairs = {(int(r[0]), int(r[1])): int(r[2]) for r in st["pairs"]}
        for lv, trie in self.chroma_trie.items():
            trie.clear()
            book = self.C[lv]
            for e, row in enumerate(book.index[: book.count]):
                _trie_insert(trie, row, e)
        self.fallbacks = int(st["fallbacks"])
        self.core.rebuild(self.books())


# ====================================================================== driver
def _texels(btf):
    """The resampled data as ``(N, 16, 7, 11, 11, 3)`` (a view of a memory map where possible)."""
    data = btf if isinstance(btf, np.ndarray) else btf.data
    if tuple(data.shape[-5:]) != (*param.GRID_SHAPE, 3):
        raise ConfigError(f"compress needs a resampled BTF (H, W, 16, 7, 11, 11, 3), got shape {tuple(data.shape)}")
    return data.reshape(-1, *param.GRID_SHAPE, 3)


def run_key(data, settings: dict) -> str:
    """The key a checkpoint or a saved band is stored under: a hash of ``settings`` and of a probe of ``data``.

    Used by the checkpoints here and by the finished bands of
    :mod:`compressor.parts`, so that both refuse another run's file the same
    way.  The probe (the sum of seven texels spread over the input, and the
    shape) is cheap on a memory-mapped 256 x 256 input and catches a different
    file under the same name; the settings are every argument the result
    depends on.

    Parameters
    ----------
    data : ndarray
        The input, whole texels ``(..., 16, 7, 11, 11, 3)``.
    settings : dict
        JSON-serializable settings.
    """
    flat = data.reshape(-1, int(np.prod(param.GRID_SHAPE)) * 3)
    n = flat.shape[0]
    probe = float(np.asarray(flat[:: max(1, n // 7)], np.float64).sum())
    text = json.dumps({"settings": settings, "shape": [int(s) for s in data.shape], "probe": probe}, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def compress(btf, scheme=2, quality=DEFAULT_QUALITY, backend="auto", progress=True, checkpoint=None,
             resume=False, preselect=DEFAULT_PRESELECT, thresholds=None, checkpoint_every=60.0,
             hdr=None, batch=TEXEL_BATCH, stop_after=None, window=DEFAULT_WINDOW, jobs=1, bands=None,
             on_progress=None, keep_raw_scales=False) -> cbk.MLVQ:
    """Compress a resampled BTF into MLVQ codebooks.

    Parameters
    ----------
    btf : compressor.container.BTF or ndarray
        Resampled data ``(H, W, 16, 7, 11, 11, 3)``.
    scheme : int or str
        1..4 (``"1d"`` .. ``"4d"`` accepted); ``"best"`` runs all four and keeps
        the smallest C.R.4 size (see :func:`compress_best`).
    quality : float
        The one knob, in (0, 1]; see :func:`thresholds_for`.
    backend : {"auto", "opencl", "numpy"}
        ``"auto"``: :func:`auto_backend` (OpenCL where there is a GPU, numpy otherwise).
    progress : bool
        tqdm bar with texels/s and ETA.
    checkpoint : str, optional
        Path of a checkpoint file, rewritten atomically every ``checkpoint_every`` seconds.
    resume : bool
        Continue from ``checkpoint`` if it exists (must have the same input and settings).
    preselect : int
        L2 preselection size before exact SSIM; 0 = exhaustive.
    window : int
        Search only the most recent ``window`` entries of each codebook (0: all;
        ignored by exhaustive search).
    thresholds : dict, optional
        Expert overrides for :func:`thresholds_for`.
    hdr : bool, optional
        Defaults to ``btf.hdr`` (False for a bare array).
    batch : int
        Texels scored together at the top level (part of the result's definition).
    stop_after : int, optional
        Write a checkpoint and raise :class:`KeyboardInterrupt` once this many
        texels are encoded (a time-boxed run; the tests' interruption).
    jobs : int
        Processes: encode row bands side by side, each band with its own
        codebooks, and merge them (:mod:`compressor.parts`); 1: one process.
    bands : int, optional
        Row bands (default ``jobs``); more bands than jobs bound the memory.
    on_progress : callable, optional
        Called with the number of texels done after every batch.
    keep_raw_scales : bool
        Keep the unquantized texel scales in ``metadata["texel_scale_raw"]``
        (for :func:`compressor.parts.merge`).

    Returns
    -------
    compressor.codebooks.MLVQ
        With ``metadata`` holding quality, thresholds, time_s, backend, device.
    """
    banded = (jobs and int(jobs) > 1) or (bands and int(bands) > 1)
    if str(scheme).lower() == "best":
        if banded:
            raise ConfigError("--scheme best already runs the four schemes in parallel processes; "
                              "use --jobs/--bands with one scheme")
        return compress_best(btf, quality=quality, backend=backend, progress=progress, preselect=preselect,
                             thresholds=thresholds, hdr=hdr, window=window)
    k = parse_scheme(scheme)
    if banded:
        from .parts import compress_parts

        _texels(btf)  # shape errors before any process starts
        return compress_parts(btf, int(jobs or 1), bands_=bands, progress=progress, checkpoint=checkpoint,
                              resume=resume, hdr=hdr, scheme=k, quality=quality, backend=backend, preselect=preselect, window=window,
                              thresholds=thresholds, checkpoint_every=checkpoint_every, batch=batch)
    hdr = bool(getattr(btf, "hdr", False) if hdr is None else hdr)
    data = _texels(btf)
    H, W = (btf if isinstance(btf, np.ndarray) else btf.data).shape[:2]
    N = data.shape[0]
    model = colour.default_model(hdr)
    t = thresholds_for(quality, thresholds)
    core = make_core(backend)
    enc = Encoder(k, hdr, model, t, core, preselect, window)
    cfg = {"scheme": k, "quality": quality, "thresholds": {str(a): b for a, b in t.items()}, "preselect": int(preselect),
           "window": int(window or 0) if preselect else 0,
           "hdr": hdr, "batch": batch}
    key = run_key(data, cfg)
    tex_idx = np.zeros(N, np.int64)
    tex_scale = np.zeros(N, np.float64)
    done = 0
    elapsed0 = 0.0
    if resume and checkpoint and os.path.exists(checkpoint):
        done, elapsed0 = _load_checkpoint(checkpoint, key, enc, tex_idx, tex_scale)
    t0 = time.perf_counter()
    last_ckpt = time.monotonic()
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=N, initial=done, unit="texel", desc=f"mlvq {k}d", smoothing=0.1)
    blas = contextlib.ExitStack()
    try:
        blas.enter_context(single_thread_blas())
        for b0 in range(done, N, batch):
            b1 = min(N, b0 + batch)
            rgb = np.asarray(data[b0:b1], dtype=np.float32).reshape(b1 - b0, -1, 3)
            if not np.isfinite(rgb).all():
                from .errors import BTFFormatError

                bad = b0 + int(np.nonzero(~np.isfinite(rgb).all(axis=(1, 2)))[0][0])
                raise BTFFormatError(getattr(btf, "path", None), "data", "finite radiance values",
                                     f"NaN or Inf in texel {bad} (row {bad // W}, column {bad % W})")
            y, c = core.colour(rgb, model)
            idx, ts = enc.encode_texels(np.ascontiguousarray(y), np.ascontiguousarray(c))
            tex_idx[b0:b1], tex_scale[b0:b1] = idx, ts
            done = b1
            if bar is not None:
                bar.update(b1 - b0)
            if on_progress is not None:
                on_progress(done)
            if stop_after is not None and done >= stop_after and done < N:
                if checkpoint:
                    _save_checkpoint(checkpoint, key, enc, tex_idx, tex_scale, done,
                                     elapsed0 + time.perf_counter() - t0)
                raise KeyboardInterrupt(f"stopped after {done} texels")
            if checkpoint and done < N and time.monotonic() - last_ckpt >= checkpoint_every:
                _save_checkpoint(checkpoint, key, enc, tex_idx, tex_scale, done,
                                 elapsed0 + time.perf_counter() - t0)
                last_ckpt = time.monotonic()
    finally:
        blas.close()
        if bar is not None:
            bar.close()
    meta = {"encoder": "mlvq-online-vq", "quality": float(quality), "thresholds": cfg["thresholds"],
            "time_s": elapsed0 + time.perf_counter() - t0, "backend": core.name,
            "device": getattr(core, "device", "host numpy"), "preselect": int(preselect),
            "window": cfg["window"],
            "fallbacks": enc.fallbacks}
    m = enc.to_mlvq(int(H), int(W), tex_idx, tex_scale, meta)
    if keep_raw_scales:
        m.metadata["texel_scale_raw"] = tex_scale
    return m


def parse_scheme(scheme) -> int:
    """``1..4`` from ``1``, ``"2"``, ``"3d"``, ...; ConfigError otherwise."""
    s = str(scheme).lower().rstrip("d")
    if s in ("1", "2", "3", "4"):
        return int(s)
    raise ConfigError(f"--scheme {scheme!r}: expected 1d, 2d, 3d, 4d or best")


def _save_checkpoint(path, key, enc, tex_idx, tex_scale, done, elapsed):
    from .atomic import atomic_path

    st = enc.state()
    st.update({"key": np.array(key), "tex_idx": tex_idx[:done], "tex_scale": tex_scale[:done],
               "done": np.array(done), "elapsed": np.array(elapsed)})
    with atomic_path(path, suffix=".npz") as tmp:
        np.savez(tmp, **st)


def _load_checkpoint(path, key, enc, tex_idx, tex_scale):
    from .errors import NPZ_READ_ERRORS, BTFFormatError

    try:
        with np.load(path, allow_pickle=False) as z:
            st = {k: z[k] for k in z.files}
    except NPZ_READ_ERRORS as e:
        raise BTFFormatError(path, "checkpoint", "a checkpoint written by mlvq compress", f"unreadable ({e})") from None
    if str(st.get("key")) != key:
        raise ConfigError(f"{path}: checkpoint was written for another input or other settings; "
                          "delete it or run without --resume")
    done = int(st["done"])
    enc.load_state(st)
    tex_idx[:done] = st["tex_idx"]
    tex_scale[:done] = st["tex_scale"]
    return done, float(st["elapsed"])


# ====================================================================== sizes and best
def cr4_bytes(m: cbk.MLVQ) -> float:
    """Size in bytes with C.R.4 accounting (:func:`compressor.sizes.size_report`)."""
    from .sizes import size_report

    return float(size_report(m)["cr4_bytes"])


def worker_source(btf):
    """What to send a worker process: the path of a resampled ``.btfc`` (each worker memory-maps it) or the array."""
    path = getattr(btf, "path", None)
    if path and getattr(btf, "kind", None) == "resampled":
        return path
    return np.asarray(btf if isinstance(btf, np.ndarray) else btf.data)


def open_worker_source(source):
    """A :func:`worker_source` opened in the worker: the memory-mapped BTF (its path names the file in errors) or the array."""
    if isinstance(source, str):
        from .container import open_btf

        return open_btf(source)
    return source


def _compress_one(args):
    data, hdr, k, kw = args
    return compress(open_worker_source(data), scheme=k, hdr=hdr, progress=False, **kw)


def compress_best(btf, quality=DEFAULT_QUALITY, backend="auto", progress=True, preselect=DEFAULT_PRESELECT,
                  thresholds=None, hdr=None, processes=None, window=DEFAULT_WINDOW) -> cbk.MLVQ:
    """All four schemes at the same thresholds (in parallel processes where cores allow); the smallest C.R.4 wins.

    The winner's ``metadata["schemes"]`` records every scheme's C.R.4 bytes.
    """
    hdr = bool(getattr(btf, "hdr", False) if hdr is None else hdr)
    data = worker_source(btf)
    kw = dict(quality=quality, backend=backend, preselect=preselect, thresholds=thresholds, window=window)
    jobs = [(data, hdr, k, kw) for k in cbk.SCHEMES]
    procs = processes if processes is not None else min(4, os.cpu_count() or 1)
    t0 = time.perf_counter()
    if procs > 1:
        from .workers import spawn_pool

        with spawn_pool(procs) as pool:
            it = pool.imap(_compress_one, jobs)
            if progress:
                from tqdm import tqdm

                it = tqdm(it, total=4, desc="schemes", unit="scheme")
            results = list(it)
    else:
        results = [_compress_one(j) for j in jobs]
    sizes = [cr4_bytes(m) for m in results]
    best = results[int(np.argmin(sizes))]
    best.metadata["schemes"] = {f"{m.scheme}d": s for m, s in zip(results, sizes)}
    best.metadata["scheme_choice"] = "best"
    best.metadata["time_s_all_schemes"] = time.perf_counter() - t0
    return best
