"""Refinement after the online pass: Lloyd moves and merges in the codebooks, keeping every promise.

The walk (:mod:`compressor.vq.walk`) is one online pass: an entry, once made,
never moves, and a node that no earlier entry fits makes a new one, so many
entries stand for a single node.  :func:`refine` revisits the finished
codebooks one book at a time, top-down over levels 3, 2, 1, for ``passes``
rounds.  The book of level ``L`` (:func:`book_name`: ``P_L`` below the
scheme's level ``k``, the pair book ``M`` at ``k``, ``U_L`` above) is
referenced by the child slots ``(entry, j)`` of the book of level ``L + 1``,
each with a scale; the *source nodes* of a slot are the level-``L`` nodes of
the input whose decomposition goes through it.

1. *Lloyd move.*  Each entry moves towards the mean of the source nodes it
   stands for, in the domain the error is measured in (every node scaled to
   mean one): a ``P1`` entry takes the mean's normalized values, log-quantized
   as the file stores them; a composite entry (``P_L``, ``U_L``) keeps its
   children and refits its scales to the mean's shares (the part of the mean
   it can represent); a pair (``M``) does not move.  A move is kept only where
   every node the entry stands for still keeps the level's promise (vector
   SSIM >= the threshold, energy error <= the bound) and the SSIM summed over
   those nodes rises.
2. *Merge.*  The slots of an entry used by at most ``max_uses`` slots re-pick
   among the ``candidates`` nearest other entries (by sketch, then exact
   scores on every source node of the slot; joint books also the chroma
   error); where every slot finds an entry that keeps its promise, they move
   (each scale rescaled so the child keeps its sum) and the entry is dropped
   with whatever only it reached (:func:`compressor.vq.compact.compact`).  An
   entry that receives a slot is kept for the rest of the round, so no slot
   moves onto a dropped entry.

Both steps change what texels decode to, so every texel a change reaches is
decoded again and checked against the texel level's luminance promise (SSIM
and energy bound; the SSIM of a texel is close to, but not exactly, the mean
of its children's); the changes reaching a texel that misses it are undone.
The chroma promise needs no texel check: chroma errors compose over levels
(a node whose children keep the tolerance keeps it, docs/compressor.md,
"Chroma error"), and a luminance-only change leaves chroma alone (its error
weighs samples by the source's luminance).  At the end the texel scales are
fitted again to the new reconstructions' sums and quantized over their range.
The file format is the same: only the tables' contents change.
"""
from __future__ import annotations

import time

import numpy as np

from btfcore import codebooks as cbk
from btfcore.quantize import entry_quantizer, texel_quantizer
from .books import DIMS, NVEC, mean_one
from .compact import compact
from .score import LumCandidates, LumEntries
from .sketch import lum_sketch

#: Other entries proposed (by sketch distance) to each slot of an entry being merged away.
CANDIDATES = 32
#: Entries used by at most this many slots may be merged away.
MAX_USES = 3
#: Rounds of undoing changes whose texels miss the texel promise.
UNDO_ROUNDS = 8


# ------------------------------------------------------------------ decoding
def book_name(k: int, lv: int) -> str:
    """The book whose entries stand for the nodes of level ``lv`` in scheme ``k``: ``P_lv`` below ``k``, ``M`` at
    ``k``, ``U_lv`` above."""
    return f"P{lv}" if lv < k else ("M" if lv == k else f"U{lv}")


def level_table(m: cbk.MLVQ, name: str):
    """The (index, scale) table of a composite book ``name``: ``P_L``, ``C_L`` or ``U_L`` (``L >= 2``, ``C_L >= 1``)."""
    return {"P": m.lum, "C": m.chroma, "U": m.upper}[name[0]][int(name[1:])]


def child_book(k: int, name: str) -> str:
    """The book the entries of ``name`` (``P_L``, ``C_L``, ``U_L``) index: ``C_(L-1)`` under a chroma book,
    else the book of level ``L - 1`` (:func:`book_name`: ``P``, ``M`` at ``k``, ``U``)."""
    lv = int(name[1:])
    return f"C{lv - 1}" if name[0] == "C" else book_name(k, lv - 1)


def decode_lum(m: cbk.MLVQ, name: str, ids) -> np.ndarray:
    """Luminance reconstructions ``(len(ids), n)`` float32 of entries ``ids`` of book ``name`` (``P1..Pk``,
    ``M``, ``U(k+1)..U4``), as a decoder computes them (without the texel scale)."""
    ids = np.asarray(ids, np.int64)
    k = m.scheme
    if name == "P1":
        return np.asarray(m.lum_values[ids], np.float32)
    if name == "M":
        return decode_lum(m, f"P{k}", m.M[ids, 0])
    lv = int(name[1:])
    L = level_table(m, name)
    u, inv = np.unique(L.index[ids].ravel(), return_inverse=True)
    ch = decode_lum(m, child_book(k, name), u)[inv.reshape(-1)].reshape(len(ids), DIMS[lv], -1)
    ch *= np.asarray(L.scale[ids], np.float32)[:, :, None]
    return ch.reshape(len(ids), -1)


def decode_chroma(m: cbk.MLVQ, name: str, ids) -> np.ndarray:
    """Chroma reconstructions ``(len(ids), n, 2)`` float32 of entries ``ids`` of book ``name`` (``C0..Ck``,
    ``M``, ``U(k+1)..U4``)."""
    ids = np.asarray(ids, np.int64)
    k = m.scheme
    if name == "C0":
        return np.asarray(m.chroma_points[ids], np.float32).reshape(len(ids), 1, 2)
    if name == "M":
        return decode_chroma(m, f"C{k}", m.M[ids, 1])
    u, inv = np.unique(level_table(m, name).index[ids].ravel(), return_inverse=True)
    return decode_chroma(m, child_book(k, name), u)[inv.reshape(-1)].reshape(len(ids), -1, 2)


def texel_lum(m: cbk.MLVQ, texels) -> np.ndarray:
    """Decoded luminance ``(len(texels), 13552)`` of texels, without the texel scale (what the SSIM sees)."""
    top = "U4" if m.scheme < 4 else "M"
    return decode_lum(m, top, m.texel_index[np.asarray(texels, np.int64)])


def node_entries(m: cbk.MLVQ, lv: int, lum: bool = True) -> np.ndarray:
    """The entry of every source node of level ``lv``, texel by texel in sample order: in ``P_lv`` (``lum``,
    ``lv <= k``) or in the joint book of the level (``M`` at ``k``, ``U_lv`` above)."""
    k = m.scheme
    idx = np.asarray(m.texel_index, np.int64)
    for l in range(4, max(k, lv), -1):
        idx = m.upper[l].index[idx].ravel().astype(np.int64)
    if lv > k or not lum:
        return idx
    idx = m.M[idx, 0].astype(np.int64)
    for l in range(k, lv, -1):
        idx = m.lum[l].index[idx].ravel().astype(np.int64)
    return idx


# ------------------------------------------------------------------ the refinement
class _Level:
    """The book of level ``L < 4`` (``P_L``, ``M`` or ``U_L``, :func:`book_name`) with its source nodes and the
    slots of the parent book that reference it."""

    def __init__(self, m, y, c, L):
        self.m, self.L = m, L
        k = m.scheme
        self.name = book_name(k, L)
        self.joint = L >= k
        self.d = DIMS[L + 1]
        self.parent = m.lum[L + 1] if L < k else m.upper[L + 1]
        per_texel = NVEC[4] // NVEC[L]
        a = node_entries(m, L + 1, lum=L < k)          # parent entry of every level-(L+1) node
        g = np.arange(len(a) * self.d)
        self.slot_of = a[g // self.d] * self.d + g % self.d   # slot (parent entry, child) of every level-L node
        self.texel_of = g // per_texel
        self.x = y.reshape(-1, NVEC[L])                 # a view: source nodes of level L
        self.c = c.reshape(-1, NVEC[L], 2) if self.joint else None
        self.n_entries = {"P1": m.lum_values.shape[0], "M": m.M.shape[0]}.get(self.name) or (
            level_table(m, self.name).n)
        # the nodes of every slot, grouped (slots no node reaches have none)
        order = np.argsort(self.slot_of, kind="stable")
        self.by_slot = order
        n_slots = self.parent.n * self.d
        self.slot_start = np.searchsorted(self.slot_of[order], np.arange(n_slots + 1))

    def slot_entry(self):
        return self.parent.index.reshape(-1)

    def nodes(self, slots):
        """Source nodes of ``slots`` and, per node, which of ``slots`` it belongs to."""
        s0, s1 = self.slot_start[slots], self.slot_start[np.asarray(slots) + 1]
        cnt = s1 - s0
        owner = np.repeat(np.arange(len(slots)), cnt)
        pos = np.arange(cnt.sum()) - np.repeat(np.cumsum(cnt) - cnt, cnt) + np.repeat(s0, cnt)
        return self.by_slot[pos], owner

    def recs(self, ids=None):
        ids = np.arange(self.n_entries) if ids is None else ids
        return decode_lum(self.m, self.name, ids)

    def chroma_recs(self):
        return decode_chroma(self.m, self.name, np.arange(self.n_entries))

    def table(self):
        """The book's own (index, scale) table (composite books)."""
        return level_table(self.m, self.name)

    def child_name(self):
        return child_book(self.m.scheme, self.name)


class Refiner:
    """State and steps of :func:`refine` (see the module docstring)."""

    def __init__(self, m, y, thresholds, scorer, hdr, candidates=CANDIDATES, max_uses=MAX_USES, c=None,
                 chroma_mode=None):
        from .chroma import DEFAULT_MODE, RMS_RATIO, UNIT

        self.m, self.y, self.c, self.t, self.scorer = m, y, c, thresholds, scorer
        self.chroma_mode = chroma_mode or m.metadata.get("chroma_mode", DEFAULT_MODE)
        self.tol = float(thresholds.get("chroma", 0.0)) * UNIT[m.colour_model]
        # joint books' RMS allowance per unit of shift, as the walk's (mode "bias")
        self.ratio = (float(thresholds["chroma_rms"]) / float(thresholds["chroma"])
                      if self.chroma_mode == "bias" and thresholds.get("chroma_rms") and thresholds.get("chroma")
                      else RMS_RATIO)
        self.eb = float(thresholds.get("energy", np.inf))
        self.q = entry_quantizer(hdr)
        self.hdr = hdr
        self.K, self.max_uses = int(candidates), int(max_uses)
        self.stats = {}

    # ---------------------------------------------------------- scoring
    def _scores(self, x_rows, rec, cols, rows=None):
        """SSIM and energy error of source rows ``x_rows[rows[p]]`` (default: row ``p``) against
        reconstructions ``rec[cols[p]]``, in chunks (the window moments of long lists are large)."""
        cols = np.asarray(cols, np.int64)
        rows = np.arange(len(cols)) if rows is None else np.asarray(rows, np.int64)
        s = np.empty(len(cols))
        e = np.empty(len(cols))
        step = max(1, (1 << 24) // x_rows.shape[1])
        for c0 in range(0, len(cols), step):
            r, c = rows[c0:c0 + step], cols[c0:c0 + step]
            ur, ir = np.unique(r, return_inverse=True)
            uc, ic = np.unique(c, return_inverse=True)
            s[c0:c0 + step], e[c0:c0 + step] = self.scorer.ssim_energy_pairs(
                LumCandidates(np.asarray(x_rows[ur], np.float32)), ir.reshape(-1), LumEntries(rec[uc]), ic.reshape(-1))
        return s, e

    def _chroma(self, lev, rc, cols, rows):
        """Chroma error of source nodes ``rows[p]`` of ``lev`` against chroma reconstructions ``rc[cols[p]]``."""
        from .chroma import ChromaCandidates

        out = np.empty(len(cols))
        step = max(1, (1 << 23) // lev.c.shape[1])
        for c0 in range(0, len(cols), step):
            r, c = rows[c0:c0 + step], cols[c0:c0 + step]
            ur, ir = np.unique(r, return_inverse=True)
            uc, ic = np.unique(c, return_inverse=True)
            cand = ChromaCandidates(np.asarray(lev.c[ur], np.float32), np.asarray(lev.x[ur], np.float32),
                                    self.chroma_mode, self.ratio)
            out[c0:c0 + step] = self.scorer.chroma_pairs(cand, ir.reshape(-1), rc[uc], ic.reshape(-1))
        return out

    def _texels_ok(self, texels):
        """Mask of ``texels`` whose decoded luminance keeps the texel level's promise."""
        texels = np.asarray(texels, np.int64)
        ok = np.ones(len(texels), bool)
        for c0 in range(0, len(texels), 256):
            tt = texels[c0:c0 + 256]
            s, e = self._scores(np.asarray(self.y[tt], np.float32), texel_lum(self.m, tt), np.arange(len(tt)))
            ok[c0:c0 + 256] = (s >= self.t[4]) & (e <= self.eb)
        return ok

    def _guard(self, lev, groups, apply, undo):
        """Apply changes (``groups``: per change, the slots whose nodes it affects), check the texels they
        reach, undo those reaching a failing texel; returns the mask of changes kept."""
        kept = np.ones(len(groups), bool)
        if not len(groups):
            return kept
        apply(np.arange(len(groups)))
        tex_of_change = []
        for sl in groups:
            nodes, _ = lev.nodes(np.asarray(sl, np.int64))
            tex_of_change.append(np.unique(lev.texel_of[nodes]))
        ch = np.repeat(np.arange(len(groups)), [len(t) for t in tex_of_change])
        tx = np.concatenate(tex_of_change) if tex_of_change else np.zeros(0, np.int64)
        for _ in range(UNDO_ROUNDS):
            live = kept[ch]
            todo = np.unique(tx[live])
            if not len(todo):
                break
            bad = todo[~self._texels_ok(todo)]
            if not len(bad):
                break
            gone = np.unique(ch[live & np.isin(tx, bad)])
            undo(gone)
            kept[gone] = False
        else:  # still failing after every round: undo everything that reaches a texel not yet rechecked
            todo = np.unique(tx[kept[ch]])
            bad = todo[~self._texels_ok(todo)]
            gone = np.unique(ch[kept[ch] & np.isin(tx, bad)])
            undo(gone)
            kept[gone] = False
        return kept

    # ---------------------------------------------------------- Lloyd move
    def lloyd(self, L):
        """Move every entry of ``P_L`` to the mean of its source nodes where the promise allows."""
        lev = _Level(self.m, self.y, self.c, L)
        if lev.name == "M":  # a pair has no values or scales of its own to move
            return 0
        ent = lev.slot_entry()[lev.slot_of]               # entry of every source node
        n = lev.n_entries
        order = np.argsort(ent, kind="stable")
        cnt = np.bincount(ent, minlength=n)
        mu = np.zeros((n, NVEC[L]), np.float64)
        for c0 in range(0, len(order), 1 << 16):
            o = order[c0:c0 + (1 << 16)]
            np.add.at(mu, ent[o], mean_one(lev.x[o]))
        used = np.nonzero(cnt > 0)[0]
        mu[used] /= cnt[used, None]
        old = lev.recs()
        if lev.name == "P1":
            s = mu.sum(axis=1)
            new = np.where(s[:, None] > 0, mu / np.where(s > 0, s, 1.0)[:, None], 1.0 / NVEC[1])
            new = self.q.roundtrip(new.astype(np.float32)).astype(np.float32)
        else:
            P = lev.table()
            d = DIMS[L]
            child = decode_lum(self.m, lev.child_name(), P.index.ravel()).reshape(n, d, -1)
            share = mu.reshape(n, d, -1).sum(axis=2)
            share /= np.maximum(share.sum(axis=1, keepdims=True), 1e-300)
            rho = child.sum(axis=2, dtype=np.float64)
            sc = self.q.roundtrip(np.where(rho > 0, share / np.where(rho > 0, rho, 1.0), 0.0)).astype(np.float32)
            new = (sc[:, :, None] * child).reshape(n, -1)
        # the promise of every node, before and after
        s_old, _ = self._scores(lev.x, old, ent[order], order)
        s_new, e_new = self._scores(lev.x, new, ent[order], order)
        bad = np.zeros(n, bool)
        np.logical_or.at(bad, ent[order], (s_new < self.t[L]) | (e_new > self.eb))
        gain = np.zeros(n)
        np.add.at(gain, ent[order], s_new - s_old)
        moved = np.nonzero((cnt > 0) & ~bad & (gain > 0) & np.any(new != old, axis=1))[0]
        saved = {}

        def apply(ii):
            for e in moved[ii]:
                if lev.name == "P1":
                    saved[e] = self.m.lum_values[e].copy()
                    self.m.lum_values[e] = new[e]
                else:
                    saved[e] = P.scale[e].copy()
                    P.scale[e] = sc[e]

        def undo(ii):
            for e in moved[ii]:
                if lev.name == "P1":
                    self.m.lum_values[e] = saved[e]
                else:
                    P.scale[e] = saved[e]

        # the slots of each moved entry (the nodes it stands for)
        slots_of = self._slots_by_entry(lev, n)
        kept = self._guard(lev, [slots_of[e] for e in moved], apply, undo)
        st = self.stats.setdefault(lev.name, {"moved": 0, "merged": 0})
        st["moved"] += int(kept.sum())
        return int(kept.sum())

    @staticmethod
    def _slots_by_entry(lev, n):
        se = lev.slot_entry().astype(np.int64)
        order = np.argsort(se, kind="stable")
        starts = np.searchsorted(se[order], np.arange(n + 1))
        return [order[starts[e]:starts[e + 1]] for e in range(n)]

    # ---------------------------------------------------------- merge
    def merge(self, L):
        """Move the slots of rarely used entries of ``P_L`` onto other entries that keep their promise."""
        from .index import SearchIndex

        lev = _Level(self.m, self.y, self.c, L)
        se = lev.slot_entry().astype(np.int64)
        n = lev.n_entries
        use = np.bincount(se, minlength=n)
        rare = np.nonzero((use > 0) & (use <= self.max_uses))[0]
        if not len(rare) or n < 2:
            return 0
        rec = lev.recs()
        sk = lum_sketch(L, mean_one(rec))
        nn = SearchIndex(sk.shape[1], "flat")
        nn.add(sk)
        slots_of = self._slots_by_entry(lev, n)
        slots = np.concatenate([slots_of[e] for e in rare])
        slot_owner = np.repeat(np.arange(len(rare)), use[rare])
        nodes, node_slot = lev.nodes(slots)
        # query: the mean (mean-one) of each slot's nodes
        q = np.zeros((len(slots), NVEC[L]), np.float64)
        np.add.at(q, node_slot, mean_one(lev.x[nodes]))
        q /= np.maximum(np.bincount(node_slot, minlength=len(slots)), 1)[:, None]
        K = min(self.K + 1, n)
        _, I = nn.search(lum_sketch(L, q.astype(np.float32)), K)
        own = rare[slot_owner]
        I = np.where(I == own[:, None], -1, I)
        # exact scores of every node of a slot against each of its slot's candidates
        cnt_nodes = np.bincount(node_slot, minlength=len(slots))
        rows = np.repeat(np.arange(len(nodes)), K)
        cand = I[node_slot].ravel()
        ok = cand >= 0
        rows, cand = rows[ok], cand[ok]
        s, e = self._scores(lev.x, rec, cand, nodes[rows])
        valid = (s >= self.t[L]) & (e <= self.eb)
        if lev.joint:  # joint books: the chroma error too (luminance first: fewer pairs to score)
            v = np.nonzero(valid)[0]
            valid[v] = self._chroma(lev, lev.chroma_recs(), cand[v], nodes[rows[v]]) <= self.tol
        # per (slot, candidate): valid on all of the slot's nodes, score the least SSIM
        key = node_slot[rows] * np.int64(n) + cand
        uk, inv = np.unique(key, return_inverse=True)
        nval = np.bincount(inv, weights=valid.astype(np.float64))
        nall = np.bincount(inv)
        smin = np.full(len(uk), np.inf)
        np.minimum.at(smin, inv, s)
        ks, kc = uk // n, uk % n
        good = (nval == nall) & (nall == cnt_nodes[ks])
        ks, kc, smin = ks[good], kc[good], smin[good]
        o = np.lexsort((kc, -smin, ks))
        ks, kc = ks[o], kc[o]
        start = np.searchsorted(ks, np.arange(len(slots) + 1))
        dropped = np.zeros(n, bool)
        keep = np.zeros(n, bool)
        plan = []                                             # (entry, slots, targets)
        pos = 0
        for r, eid in enumerate(rare.tolist()):
            nsl = int(use[eid])
            my = range(pos, pos + nsl)
            pos += nsl
            if keep[eid]:
                continue
            tg = []
            for si in my:
                c = kc[start[si]:start[si + 1]]
                c = c[~dropped[c]]
                if not len(c):
                    break
                tg.append(int(c[0]))
            if len(tg) < nsl:
                continue
            dropped[eid] = True
            keep[tg] = True
            plan.append((eid, slots[list(my)], np.array(tg, np.int64)))
        P = lev.parent
        idx, scl = P.index.reshape(-1), P.scale.reshape(-1)
        rsum = rec.sum(axis=1, dtype=np.float64)
        saved = {}

        def apply(ii):
            for i in ii:
                eid, sl, tg = plan[i]
                saved[i] = (idx[sl].copy(), scl[sl].copy())
                idx[sl] = tg
                scl[sl] = self.q.roundtrip(scl[sl] * rsum[eid] / np.maximum(rsum[tg], 1e-30)).astype(np.float32)

        def undo(ii):
            for i in ii:
                _, sl, _ = plan[i]
                idx[sl], scl[sl] = saved[i]

        kept = self._guard(lev, [p[1] for p in plan], apply, undo)
        st = self.stats.setdefault(lev.name, {"moved": 0, "merged": 0})
        st["merged"] += int(kept.sum())
        st["rare"] = st.get("rare", 0) + len(rare)
        return int(kept.sum())

    def refit_texel_scales(self):
        """Texel scales fitted to the refined reconstructions' sums, quantized over their range."""
        N = self.m.n_texels
        raw = np.zeros(N, np.float64)
        for c0 in range(0, N, 256):
            tt = np.arange(c0, min(N, c0 + 256))
            S = np.asarray(self.y[tt], np.float64).sum(axis=1)
            rho = texel_lum(self.m, tt).sum(axis=1, dtype=np.float64)
            raw[tt] = np.where(rho > 0, S / np.where(rho > 0, rho, 1.0), 0.0)
        tq = texel_quantizer(raw, self.hdr)
        self.m.texel_scale = tq.roundtrip(raw).astype(np.float32)
        self.m.metadata["texel_scale_range"] = [tq.lo, tq.hi]
        return raw


def refine(m: cbk.MLVQ, y: np.ndarray, thresholds: dict, passes: int, *, c: np.ndarray | None = None,
           scorer=None, hdr=False, levels=None, lloyd=True, merge=True, candidates=CANDIDATES, max_uses=MAX_USES,
           progress=False, keep_raw_scales=False) -> cbk.MLVQ:
    """Refine a compacted set of codebooks for ``passes`` rounds (see the module docstring).

    Parameters
    ----------
    m : btfcore.codebooks.MLVQ
        The online pass's result (compacted); not modified.
    y : ndarray (N, 13552)
        The source luminance of every texel (the colour model's), in texel order.
    c : ndarray (N, 13552, 2), optional
        The source chroma, needed where a joint book (``M``, ``U``) is refined (scheme ``k < 4``).
    thresholds : dict
        The thresholds the codebooks were built with (``1..4``, ``"energy"``).
    passes : int
        Rounds over the levels; 0 returns ``m`` unchanged.
    levels : sequence of int, optional
        Levels refined, top-down (default: ``3 .. 1``, without the joint ones when ``c`` is not given); the
        book of level ``L`` is ``P_L`` below ``k``, ``M`` at ``k``, ``U_L`` above (:func:`book_name`).
    lloyd, merge : bool
        Which steps run (measurement).
    candidates, max_uses : int
        :data:`CANDIDATES`, :data:`MAX_USES`.
    keep_raw_scales : bool
        Keep the refitted texel scales, unquantized, in ``metadata["texel_scale_raw"]`` (a mip pyramid's
        split quantizes them per level).

    Returns
    -------
    btfcore.codebooks.MLVQ
        Compacted again; ``metadata["refine"]`` records the passes, what each level moved and merged,
        the entries before and after, and the time.
    """
    if passes <= 0:
        return m
    from .score import NumpyScorer

    t0 = time.perf_counter()
    scorer = scorer or NumpyScorer()
    m = compact(_copy(m))
    before = m.codebook_sizes()
    r = Refiner(m, y, thresholds, scorer, hdr, candidates, max_uses, c=c)
    levels = list(levels) if levels is not None else [L for L in (3, 2, 1) if c is not None or L < m.scheme]
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=passes * len(levels), desc="refine", unit="level")
    for _ in range(passes):
        for L in levels:
            if lloyd:
                r.lloyd(L)
            if merge:
                r.merge(L)
            r.m = compact(r.m)
            if bar is not None:
                bar.update(1)
    if bar is not None:
        bar.close()
    raw = r.refit_texel_scales()
    out = r.m
    out.metadata = dict(out.metadata)
    if keep_raw_scales:
        out.metadata["texel_scale_raw"] = raw
    out.metadata["refine"] = {"passes": int(passes), "levels": levels, "lloyd": bool(lloyd), "merge": bool(merge),
                              "candidates": int(candidates), "max_uses": int(max_uses), "steps": r.stats,
                              "entries_before": before, "entries_after": out.codebook_sizes(),
                              "time_s": time.perf_counter() - t0}
    return out


def _copy(m: cbk.MLVQ) -> cbk.MLVQ:
    """A deep copy of the tables (refinement edits them in place)."""
    cp = lambda L: cbk.Level(L.index.copy(), None if L.scale is None else L.scale.copy())  # noqa: E731
    return cbk.MLVQ(scheme=m.scheme, hdr=m.hdr, colour_model=m.colour_model, height=m.height, width=m.width,
                    texel_index=m.texel_index.copy(), texel_scale=m.texel_scale.copy(),
                    lum_values=m.lum_values.copy(), lum={k: cp(v) for k, v in m.lum.items()},
                    chroma_points=m.chroma_points.copy(), chroma={k: cp(v) for k, v in m.chroma.items()},
                    M=m.M.copy(), upper={k: cp(v) for k, v in m.upper.items()}, metadata=dict(m.metadata))
