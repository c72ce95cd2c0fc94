"""The MLVQ walk, breadth-first over a batch of texels: pruning top-down, insertion bottom-up.

A batch of texels is encoded one level at a time, every level's nodes in one
call (so numpy calls and kernel launches are large).  At each level, for the
nodes handed down from the level above:

1. *Match.*  The book's search index proposes ``preselect`` candidates per
   node; the exact scores decide (:mod:`compressor.vq.score`): luminance SSIM
   >= the level's threshold, the luminance energy error <= the energy bound
   (``thresholds["energy"]``: the highlights' share of the node's energy kept)
   and, in joint books, chroma error <= the tolerance; the best SSIM wins
   (ties: the lowest index).  A match stores
   (index, scale) and the node is done.
2. *Leaders and followers.*  Among the unmatched nodes, in order, a node whose
   data is close to an earlier unmatched node's data (a stricter threshold,
   :data:`GROUP_MARGIN`) *follows* it: it is not split.  The others lead.
3. *Split and recurse.*  The leaders' children (at the scheme's level ``k``:
   their luminance and chroma, apart) go one level down, all in one call.
4. *Build.*  With the children encoded, each leader becomes an entry: child
   indices, quantized scales, and the reconstruction a decoder computes.  A
   leader may still reuse the would-be entry of an earlier leader of the
   batch (scored exactly against it, resolved in node order), as a
   node-by-node encoder would have found it.  New entries are appended and
   indexed.
5. *The promise.*  A new entry's reconstruction is scored against its own
   node; below the level's threshold (scale quantization on top of the
   children's errors) the node's children are encoded again with thresholds
   :data:`FALLBACK_TIGHTEN` closer to a perfect score, and if that is still
   short, without sharing (:meth:`Walk._exact_lum`, :meth:`Walk._exact_joint`);
   ``fallbacks`` and ``exact_fallbacks`` count them.  So every node that
   shares or is checked keeps its level's threshold; a node that falls back
   to no sharing is not scored again (its children are exact up to the scale
   and float16 quantization of level-1 values and ``C0`` points, which no
   threshold checks).
6. *Followers* are scored exactly against their leader's entry; those that
   pass reuse it, the rest are encoded on their own (the same steps again,
   without followers), now seeing every entry of the batch.

Node order (which fixes every decision and the order of the entries): texels
in raster order; within a level, the children of the first leader, then those
of the second, ...  A leader that reuses an earlier one may leave entries
below it that nothing references; :func:`compressor.vq.compact.compact`
removes them when the file is built (``metadata["removed_entries"]``).
"""
from __future__ import annotations

import contextlib
import functools
import threading

import numpy as np

from btfcore.quantize import entry_quantizer
from .books import DIMS, NVEC, BookSet, unique_inverse
from .chroma import BOUND_SLACK as CHROMA_SLACK, RMS_RATIO, UNIT, ChromaCandidates, shift_bound
from .parallel import side_thread, threads
from .score import BOUND_SLACK, LumCandidates, LumEntries, WindowStats, ssim_bound
from .sketch import joint_weight
from .thresholds import CHROMA_RMS_LEVELS

#: Neighbours looked at when a new node searches the entries earlier nodes of its batch created.
INTRA_K = 8
#: Node samples per chunk of a batch's new nodes resolved together (see :func:`intra_chunk`).
INTRA_CHUNK_SAMPLES = 1 << 14


def intra_chunk(level: int) -> int:
    """New nodes of one level resolved per chunk: many short vectors, few long ones (16 to 1024)."""
    return int(np.clip(INTRA_CHUNK_SAMPLES // NVEC[level], 16, 1024))


def _sqdist(q, b):
    """Squared L2 distances ``(len(q), len(b))`` (float32; small sets, plain numpy)."""
    q = np.asarray(q, np.float32)
    b = np.asarray(b, np.float32)
    d = (q * q).sum(1)[:, None] + (b * b).sum(1)[None, :] - 2.0 * (q @ b.T)
    return np.maximum(d, 0.0)


@functools.lru_cache(maxsize=16)  # at most 16 MB: the full chunks of each level and recent last ones
def _not_earlier(m: int) -> np.ndarray:
    """``(m, m)`` mask of the pairs (node ``j``, node ``i``) with ``i >= j`` (a node may reuse only earlier ones)."""
    return np.triu(np.ones((m, m), bool))


def _resolve(target, rows, ids, score):
    """Greedy in node order: node ``j`` takes its best valid earlier node ``i`` that is itself new.

    ``target`` (-1: new) is updated in place.  Pairs are visited by node, best
    score first, ties to the lowest ``i``; a node stops at its first new candidate.
    """
    if len(rows) == 0:
        return
    order = np.lexsort((ids, -score, rows))
    r, i = rows[order], ids[order]
    starts = np.flatnonzero(np.r_[True, r[1:] != r[:-1]])
    ends = np.r_[starts[1:], len(r)]
    rl, il = r.tolist(), i.tolist()
    for s0, s1 in zip(starts.tolist(), ends.tolist()):
        j = rl[s0]
        for p in range(s0, s1):
            if target[il[p]] < 0:
                target[j] = il[p]
                break
#: The bound from an entry's windows (:class:`~compressor.vq.score.WindowStats`) rules a pair out only this far below
#: the score it must reach: its products of scales round differently from the decoder's (a few 1e-7 of each value,
#: which moves an SSIM by about 1e-6).
WINDOW_SLACK = 1e-3
#: A follower's data must be this much closer to its leader's than the level's threshold asks
#: (in units of 1 - threshold, and of the chroma tolerance).
GROUP_MARGIN = 0.5
#: A fallback re-encodes a node's children with thresholds this much closer to a perfect score.
FALLBACK_TIGHTEN = 0.5
#: Entries scored per chunk in exhaustive search.
EXHAUSTIVE_CHUNK = 2048


class Walk:
    """Codebooks under construction for one scheme, and the breadth-first walk that fills them.

    Parameters
    ----------
    settings : EncoderSettings
        Of one scheme: ``scheme`` (1..4, the level of codebook ``M``), ``preselect`` (candidates per
        node proposed by the search index; 0: exhaustive, every entry scored) and ``chroma_mode``
        (:data:`compressor.vq.chroma.MODES`) are read here.
    hdr : bool
    model : str
        Colour model (:data:`btfcore.colour.MODELS`).
    thresholds : dict
        What ``settings`` resolve to for this input (:meth:`EncoderSettings.resolved`).
    scorer : NumpyScorer or OpenCLScorer
    audit : int
        Every ``audit``-th node searched is also searched exhaustively (0: never).
    """

    def __init__(self, settings, hdr, model, thresholds, scorer, audit=0):
        chroma_mode = settings.chroma_mode
        self.k, self.hdr, self.model = int(settings.scheme), bool(hdr), model
        #: the thresholds in force, per thread (:meth:`_stricter` tightens them in the thread that asks)
        self._local = threading.local()
        self._t = thresholds
        self.tol = float(thresholds["chroma"]) * UNIT[model]
        self.scorer = scorer
        self.preselect = int(settings.preselect or 0)
        self.exhaustive = self.preselect == 0
        #: Every ``audit``-th node searched is also searched exhaustively (recall of the index; 0: never).
        self.audit = int(audit or 0)
        self.chroma_mode = chroma_mode
        #: mode "bias": RMS allowed per unit of shift (``thresholds["chroma_rms"]`` over ``["chroma"]``)
        self.chroma_ratio = (float(thresholds["chroma_rms"]) / float(thresholds["chroma"])
                             if thresholds.get("chroma_rms") and thresholds["chroma"] > 0 else RMS_RATIO)
        #: chroma-only books with their own RMS allowance (``thresholds["chroma_rms_L"]``; mode "bias")
        self.chroma_ratio_level = {lv: float(thresholds[f"chroma_rms_{lv}"]) / float(thresholds["chroma"])
                                   for lv in CHROMA_RMS_LEVELS if f"chroma_rms_{lv}" in thresholds
                                   and chroma_mode == "bias" and thresholds["chroma"] > 0}
        rms_tol = self.tol * (self.chroma_ratio if chroma_mode == "bias" else 1.0)
        self.books = BookSet(self.k, index_kind=None if self.exhaustive else "auto",
                             chroma_weight=0.0 if chroma_mode == "max" else joint_weight(rms_tol))
        self.q = entry_quantizer(self.hdr)
        self.pairs: dict = {}
        #: nodes whose reconstruction missed the level's threshold, and those of them still short after
        #: their children were re-encoded more strictly (then encoded without sharing)
        self.fallbacks = 0
        self.exact_fallbacks = 0
        #: per book: nodes searched, matched an entry, followed a leader, reused a batch entry, pairs scored,
        #: pairs of any kind (match, group, dedup, verify) that met a bound and those it ruled out;
        #: with ``audit``: audited nodes, those exhaustive search matched, those the index also matched, same entry
        keys = ("searched", "matched", "followed", "reused", "pairs", "bounded", "ruled_out", "audited",
                "exh_matched", "ann_matched", "same")
        self.stats = {b.name: dict.fromkeys(keys, 0) for b in self.books.all()}
        #: Encode a joint node's luminance and chroma subtrees side by side (:meth:`_lum_and_chroma`): with
        #: more than one thread and a scorer that may be called from two threads at once.
        self.side_by_side = threads() > 1 and bool(getattr(scorer, "thread_safe", False))

    @property
    def t(self) -> dict:
        """The thresholds in force in the calling thread (the resolved ones, or :meth:`_stricter`'s)."""
        return getattr(self._local, "t", self._t)

    def _lum_and_chroma(self, lum, chroma):
        """``(lum(), chroma())``: the two subtrees of joint nodes at level ``k``, side by side where allowed.

        The luminance walk touches only the books ``P1..Pk`` (and the fallback
        counters), the chroma walk only ``C0..Ck``, and neither reads what the
        other writes, so running the chroma walk in a second thread builds the
        very entries, in the very order, that running it after the luminance
        walk does.  The chroma thread sees the thresholds in force in the
        caller (a fallback's stricter ones included).  Numpy's loops and
        FAISS release the GIL, so the second core works while the first
        holds it.
        """
        if not self.side_by_side:
            return lum(), chroma()
        t = self.t

        def run():
            self._local.t = t
            try:
                return chroma()
            finally:
                del self._local.t

        fut = side_thread().submit(run)
        try:
            a = lum()
        finally:
            b = fut.result()  # waited for even when the luminance walk failed: no walk outlives the call
        return a, b

    # ================================================================ scoring
    def _pairs(self, book, lum, chroma, rows, ids, thr):
        """Scores of pairs (node ``rows[p]``, entry ``ids[p]``) enough to find each node's winner:
        ``(valid, score, uniq, inv, recs)``.

        ``score`` is the SSIM (luminance and joint books) or minus the chroma
        error (chroma books); ``recs`` the decoded reconstructions of the
        entries ``uniq``, pair ``p`` being ``recs[.][inv[p]]``.  In luminance
        and joint books of more than one window, a pair whose SSIM bound is
        below the threshold, or below the exact score of an already valid
        pair of its node (the pair of highest bound is scored first), cannot
        win: it is left invalid, its bound as its score, and ``inv[p] = -1``.
        So the winners (:meth:`_best`) are those of exact scores for all.
        """
        uniq, inv = unique_inverse(ids, book.count)
        if not book.has_lum and chroma.shift_bounded:
            return self._chroma_pairs(book, chroma, rows, uniq, inv)
        if not (book.has_lum and lum.W > 1):
            rl, rc = book.decode(uniq)
            valid, score = self._pairs_local(book, lum, chroma, rows, inv, thr, self.tol, rl, rc)
            return valid, score, uniq, inv, (rl, rc)
        # the SSIM bound from the entries' windows alone: no reconstruction is decoded for it
        ws = WindowStats(*book.windows(uniq), book.values_book().value_moments())
        bound = ssim_bound(lum, rows, ws, inv)
        score, valid = bound.copy(), np.zeros(len(rows), bool)
        out_inv = np.full(len(rows), -1, np.int64)
        parts = []

        def exact(p):  # decode the entries of pairs p, score them exactly
            u2, inv2 = unique_inverse(inv[p], len(uniq))
            rl, rc = book.decode(uniq[u2])
            valid[p], score[p] = self._pairs_local(book, lum, chroma, rows[p], inv2, thr, self.tol, rl, rc,
                                                   bound=False)
            out_inv[p] = sum(len(u) for u, _, _ in parts) + inv2
            parts.append((uniq[u2], rl, rc))

        self._prune(book, rows, bound, thr, WINDOW_SLACK, exact, valid, score)
        u = np.concatenate([a for a, _, _ in parts])
        rl = np.concatenate([b for _, b, _ in parts])
        rc = np.concatenate([c for _, _, c in parts]) if book.has_chroma else None
        return valid, score, u, out_inv, (rl, rc)

    def _chroma_pairs(self, book, chroma, rows, uniq, inv):
        """:meth:`_pairs` of a chroma book: the same pruning, on the shift bound (a lower bound of the error)."""
        _, rc = book.decode(uniq)
        bound = shift_bound(chroma, rows, rc, inv)
        score, valid = -bound, np.zeros(len(rows), bool)

        def exact(p):
            err = self.scorer.chroma_pairs(chroma, rows[p], rc, inv[p])
            valid[p], score[p] = err <= self.tol, -err

        self._prune(book, rows, -bound, -self.tol, CHROMA_SLACK, exact, valid, score)
        return valid, score, uniq, inv, (None, rc)

    def _prune(self, book, rows, key, limit, slack, exact, valid, score) -> None:
        """Score exactly (``exact(pairs)`` fills ``valid`` and ``score``) only the pairs that can win their node.

        ``key`` bounds each pair's score from above (higher wins).  A pair
        needs ``key >= limit - slack`` to be valid at all.  First the pair of
        highest key of each node is scored; where it is valid, its score is
        what the node's other pairs must be able to reach (``slack`` covers
        both the bound's rounding and a tie, which the lowest id wins).
        """
        (live,) = np.nonzero(key >= limit - slack)
        order = live[np.lexsort((-key[live], rows[live]))]
        head = np.ones(len(order), bool)
        head[1:] = rows[order][1:] != rows[order][:-1]
        first = order[head]
        exact(first)
        floor = np.full(int(rows.max(initial=-1)) + 1, limit, np.float64)
        ok = first[valid[first]]
        floor[rows[ok]] = score[ok]
        rest = order[~head]
        rest = rest[key[rest] >= floor[rows[rest]] - slack]
        exact(rest)
        self._ruled_out(book, len(rows), len(first) + len(rest))

    @staticmethod
    def _best(n, rows, ids, valid, score):
        """Per node: the valid pair of highest score (ties: lowest id); ``(winner pair index or -1,)`` (n,)."""
        out = np.full(n, -1, np.int64)
        (p,) = np.nonzero(valid)
        if len(p) == 0:
            return out
        order = np.lexsort((ids[p], -score[p], rows[p]))
        p = p[order]
        r = rows[p]
        first = np.ones(len(p), bool)
        first[1:] = r[1:] != r[:-1]
        out[r[first]] = p[first]
        return out

    def _match(self, book, lv, lum=None, chroma=None):
        """Existing entries matching nodes: ``entry (n,)`` (-1: none) and the winners' reconstructions."""
        n = len(lum if lum is not None else chroma)
        entry = np.full(n, -1, np.int64)
        rec_l = np.zeros((n, NVEC[lv]), np.float32) if book.has_lum else None
        rec_c = np.zeros((n, NVEC[lv], 2), np.float32) if book.has_chroma else None
        st = self.stats[book.name]
        st["searched"] += n
        if book.count == 0 or n == 0:
            return entry, rec_l, rec_c
        thr = self.t.get(max(lv, 1))
        if self.exhaustive:
            entry, rl, rc = self._match_all(book, lv, lum, chroma)
            st["matched"] += int((entry >= 0).sum())
            st["pairs"] += n * book.count
            return entry, (rl if rec_l is not None else None), (rc if rec_c is not None else None)
        _, I = book.nn.search(book.query(lum, chroma), self.preselect)
        rows = np.repeat(np.arange(n), I.shape[1])
        ids = I.ravel()
        ok = ids >= 0
        rows, ids = rows[ok], ids[ok]
        valid, score, uniq, inv, recs = self._pairs(book, lum, chroma, rows, ids, thr)
        win = self._best(n, rows, ids, valid, score)
        r = np.nonzero(win >= 0)[0]
        st["matched"] += len(r)
        st["pairs"] += len(rows)
        entry[r] = ids[win[r]]
        if rec_l is not None:
            rec_l[r] = recs[0][inv[win[r]]]
        if rec_c is not None:
            rec_c[r] = recs[1][inv[win[r]]]
        if self.audit:
            a = np.arange(0, n, self.audit)
            ex, _, _ = self._match_all(book, lv, None if lum is None else lum.take(a),
                                       None if chroma is None else chroma.take(a))
            st["audited"] += len(a)
            st["exh_matched"] += int((ex >= 0).sum())
            st["ann_matched"] += int(((ex >= 0) & (entry[a] >= 0)).sum())
            st["same"] += int(((ex >= 0) & (entry[a] == ex)).sum())
        return entry, rec_l, rec_c

    def _match_all(self, book, lv, lum, chroma):
        """:meth:`_match` by scoring every entry (exhaustive search, and the audit of the index)."""
        n = len(lum if lum is not None else chroma)
        thr = self.t.get(max(lv, 1))
        entry = np.full(n, -1, np.int64)
        rec_l = np.zeros((n, NVEC[lv]), np.float32)
        rec_c = np.zeros((n, NVEC[lv], 2), np.float32)
        best = np.full(n, -np.inf)
        step = max(1, EXHAUSTIVE_CHUNK * 1024 // max(1, n * NVEC[lv]))
        for e0 in range(0, book.count, step):
            e1 = min(book.count, e0 + step)
            rows = np.repeat(np.arange(n), e1 - e0)
            ids = np.tile(np.arange(e0, e1), n)
            valid, score, uniq, inv, recs = self._pairs(book, lum, chroma, rows, ids, thr)
            win = self._best(n, rows, ids, valid, score)
            r = np.nonzero(win >= 0)[0]
            better = r[score[win[r]] > best[r]]  # strictly better: ties keep the lower (earlier) index
            w = win[better]
            best[better] = score[w]
            entry[better] = ids[w]
            if book.has_lum:
                rec_l[better] = recs[0][inv[w]]
            if book.has_chroma:
                rec_c[better] = recs[1][inv[w]]
        return entry, rec_l, rec_c

    def _dedup(self, book, lv, lum, chroma, rec_l, rec_c, thr=None, tol=None, eb=None):
        """Among new nodes (in order): the earlier new node each one reuses, or -1 (it becomes an entry).

        Node ``j`` is scored against the would-be entries of earlier nodes that
        became entries, as a node-by-node encoder would have scored it against
        the entries they inserted.  Candidates: the :data:`INTRA_K` nearest
        (by sketch) among the entries committed by earlier chunks of
        :func:`intra_chunk` nodes, and among the earlier nodes of its own chunk
        (in exhaustive mode: every earlier node).  The best valid score wins
        (ties: the lowest node).
        """
        n = len(lum if lum is not None else chroma)
        target = np.full(n, -1, np.int64)
        if n < 2:
            return target
        thr = self.t.get(max(lv, 1)) if thr is None else thr
        tol = self.tol if tol is None else tol
        C = intra_chunk(lv)
        ent = None
        if not self.exhaustive:
            base = book.sketch(rec_l, rec_c)
            q = book.query(lum, chroma)
            committed = np.zeros(0, np.int64)  # nodes that became entries, in earlier chunks
        for c0 in range(0, n, C):
            c1 = min(n, c0 + C)
            m = c1 - c0
            if self.exhaustive:
                ii, jj = np.triu_indices(m, 1)
                earlier = np.nonzero(target[:c0] < 0)[0]
                rows = np.concatenate([c0 + jj, np.repeat(np.arange(c0, c1), len(earlier))])
                ids = np.concatenate([c0 + ii, np.tile(earlier, m)])
            else:
                # nearest earlier nodes of the chunk, and nearest committed entries of earlier chunks
                d_in = _sqdist(q[c0:c1], base[c0:c1])
                np.copyto(d_in, np.inf, where=_not_earlier(m))  # only i < j
                kk = min(INTRA_K, m - 1)
                near = np.argpartition(d_in, kk - 1, axis=1)[:, :kk] if kk > 0 else np.zeros((m, 0), np.int64)
                ok = np.take_along_axis(d_in, near, 1) < np.inf
                rows = [np.repeat(np.arange(c0, c1), kk)[ok.ravel()]]
                ids = [c0 + near.ravel()[ok.ravel()]]
                if len(committed):
                    d_c = _sqdist(q[c0:c1], base[committed])
                    kc = min(INTRA_K, len(committed))
                    nc = np.argpartition(d_c, kc - 1, axis=1)[:, :kc]
                    rows.append(np.repeat(np.arange(c0, c1), kc))
                    ids.append(committed[nc.ravel()])
                rows, ids = np.concatenate(rows), np.concatenate(ids)
            if len(rows):
                if ent is None:  # prepared once for every chunk (the same reconstructions)
                    ent = LumEntries(rec_l) if book.has_lum else rec_l
                valid, score = self._pairs_local(book, lum, chroma, rows, ids, thr, tol, ent, rec_c, eb)
                _resolve(target, rows[valid], ids[valid], score[valid])
            if not self.exhaustive:
                committed = np.concatenate([committed, c0 + np.nonzero(target[c0:c1] < 0)[0]])
        return target

    @property
    def energy(self) -> float:
        """The energy bound in force (``thresholds["energy"]``; no bound when absent)."""
        return float(self.t.get("energy", np.inf))

    def _pairs_local(self, book, lum, chroma, rows, ids, thr, tol, rec_l, rec_c, eb=None, bound=True):
        """:meth:`_pairs` against reconstructions given as arrays (the would-be entries of a batch).

        ``rec_l`` may come prepared (:class:`~compressor.vq.score.LumEntries`, where many calls score against the
        same reconstructions); ``eb``: the energy bound (default :attr:`energy`); ``bound``: rule pairs out by
        :func:`~compressor.vq.score.ssim_bound` first (False where a bound already did)."""
        if book.has_lum:
            ent = rec_l if isinstance(rec_l, LumEntries) else LumEntries(rec_l)
            if lum.W > 1 and bound:
                # only pairs whose SSIM can reach the threshold are scored; the others fail as the exact score would
                score = ssim_bound(lum, rows, ent, ids)
                en = np.full(len(rows), np.inf)
                (p,) = np.nonzero(score >= thr - BOUND_SLACK)
                self._ruled_out(book, len(rows), len(p))
                if len(p):
                    score[p], en[p] = self.scorer.ssim_energy_pairs(lum, rows[p], ent, ids[p])
            else:
                score, en = self.scorer.ssim_energy_pairs(lum, rows, ent, ids)
            valid = (score >= thr) & (en <= (self.energy if eb is None else eb))
            if book.has_chroma:
                (p,) = np.nonzero(valid)
                if len(p):
                    valid[p] = self.scorer.chroma_pairs(chroma, rows[p], rec_c, ids[p]) <= tol
        elif chroma.shift_bounded:
            # only pairs whose shift is within the tolerance are scored; the others fail as the exact error would
            err = shift_bound(chroma, rows, rec_c, ids)
            (p,) = np.nonzero(err <= tol + CHROMA_SLACK)
            self._ruled_out(book, len(rows), len(p))
            if len(p):
                err[p] = self.scorer.chroma_pairs(chroma, rows[p], rec_c, ids[p])
            valid = err <= tol
            score = -err
        else:
            err = self.scorer.chroma_pairs(chroma, rows, rec_c, ids)
            valid = err <= tol
            score = -err
        return valid, score

    def _ruled_out(self, book, pairs: int, kept: int) -> None:
        st = self.stats[book.name]
        st["bounded"] += pairs
        st["ruled_out"] += pairs - kept

    def _group(self, book, lv, lum, chroma, x, c):
        """Leaders and followers among unmatched nodes: for each, the earlier leader it follows, or -1.

        Data against data, with thresholds :data:`GROUP_MARGIN` closer to a
        perfect score than the level's, so that a follower is likely to pass
        against its leader's entry once that is built.
        """
        thr = 1.0 - GROUP_MARGIN * (1.0 - self.t.get(max(lv, 1)))
        return self._dedup(book, lv, lum, chroma, x, c, thr=thr, tol=GROUP_MARGIN * self.tol,
                           eb=GROUP_MARGIN * self.energy)

    def _verify(self, book, lum, chroma, rows, rec_l, rec_c, lv):
        """Whether node ``rows[p]`` passes against reconstruction ``p`` (its leader's entry)."""
        thr = self.t.get(max(lv, 1))
        valid, _ = self._pairs_local(book, lum, chroma, rows, np.arange(len(rows)), thr, self.tol, rec_l, rec_c)
        return valid

    # ================================================================ building entries
    def _child_scales(self, x, crl, d):
        """Quantized scales ``(u, d)`` so that each child keeps its share of the node's sum."""
        xs = x.reshape(len(x), d, -1).sum(axis=2, dtype=np.float64)
        S = xs.sum(axis=1, keepdims=True)
        rho = crl.sum(axis=2, dtype=np.float64)
        raw = np.where((S > 0) & (rho > 0), xs / np.where(S > 0, S, 1.0) / np.where(rho > 0, rho, 1.0), 0.0)
        return self.q.roundtrip(raw)

    def _level1_values(self, x):
        """Level-1 entries of luminance rows: normalized, log-quantized as the file stores them."""
        s = x.sum(axis=1, dtype=np.float64)
        v = np.where(s[:, None] > 0, x / np.where(s > 0, s, 1.0)[:, None], 1.0 / NVEC[1]).astype(np.float32)
        return self.q.roundtrip(v)

    @staticmethod
    def _points(c):
        """Chroma points as the file stores them (float16)."""
        return np.asarray(c, np.float32).reshape(-1, 2).astype(np.float16).astype(np.float32)

    def _commit(self, book, target, rec_l, rec_c, rows):
        """Append the nodes with ``target == -1`` (``rows``: their entry arrays); return every node's entry."""
        new = target < 0
        start = book.append(rec_lum=None if rec_l is None else rec_l[new],
                            rec_chroma=None if rec_c is None else rec_c[new],
                            **{a: v[new] for a, v in rows.items()})
        entry = np.empty(len(target), np.int64)
        entry[new] = start + np.arange(int(new.sum()))
        entry[~new] = entry[target[~new]]  # targets are earlier new nodes: already numbered
        return entry

    def _exact_lum(self, lv, x):
        """Encode luminance nodes with no sharing at all (the fallback): entries and reconstructions."""
        book = self.books.P[lv]
        if lv == 1:
            rec = self._level1_values(x)
            start = book.append(rec_lum=rec, values=rec)
            return start + np.arange(len(x)), rec
        d = DIMS[lv]
        ce, cr = self._exact_lum(lv - 1, x.reshape(len(x) * d, -1))
        cr = cr.reshape(len(x), d, -1)
        sc = self._child_scales(x, cr, d)
        rec = (sc[:, :, None] * cr).reshape(len(x), -1)
        start = book.append(rec_lum=rec, index=ce.reshape(len(x), d), scale=sc)
        return start + np.arange(len(x)), rec

    def _exact_chroma(self, lv, c):
        book = self.books.C[lv]
        if lv == 0:
            p = self._points(c)
            start = book.append(rec_chroma=p.reshape(-1, 1, 2), values=p)
            return start + np.arange(len(p)), p.reshape(-1, 1, 2)
        d = DIMS[lv]
        ce, cr = self._exact_chroma(lv - 1, c.reshape(len(c) * d, -1, 2))
        rec = cr.reshape(len(c), -1, 2)
        start = book.append(rec_chroma=rec, index=ce.reshape(len(c), d))
        return start + np.arange(len(c)), rec

    def _exact_joint(self, lv, x, c):
        """Encode joint nodes of level ``lv >= k`` with no sharing: entries, luminance and chroma reconstructions."""
        if lv == self.k:
            (li, rl), (ci, rc) = self._lum_and_chroma(lambda: self._exact_lum(lv, x), lambda: self._exact_chroma(lv, c))
            start = self.books.M.append(rec_lum=rl, rec_chroma=rc, index=np.stack([li, ci], 1))
            e = start + np.arange(len(x))
            for a, b, ee in zip(li.tolist(), ci.tolist(), e.tolist()):
                self.pairs.setdefault((a, b), ee)
            return e, rl, rc
        d = DIMS[lv]
        ce, crl, crc = self._exact_joint(lv - 1, x.reshape(len(x) * d, -1), c.reshape(len(x) * d, -1, 2))
        crl = crl.reshape(len(x), d, -1)
        sc = self._child_scales(x, crl, d)
        rl = (sc[:, :, None] * crl).reshape(len(x), -1)
        rc = crc.reshape(len(x), -1, 2)
        start = self.books.U[lv].append(rec_lum=rl, rec_chroma=rc, index=ce.reshape(len(x), d), scale=sc)
        return start + np.arange(len(x)), rl, rc

    @contextlib.contextmanager
    def _stricter(self, top: int):
        """Thresholds of levels ``<= top`` and the energy bound halfway closer to a perfect score (a fallback's
        second try)."""
        had = hasattr(self._local, "t")
        saved = self.t
        self._local.t = {k: (1.0 - FALLBACK_TIGHTEN * (1.0 - v) if isinstance(k, int) and k <= top
                             else FALLBACK_TIGHTEN * v if k == "energy" else v)
                         for k, v in saved.items()}
        try:
            yield
        finally:
            if had:
                self._local.t = saved
            else:
                del self._local.t

    def _promise(self, lv, lum, rec):
        """Nodes whose would-be reconstruction misses the level's threshold or the energy bound (they fall
        back to exact)."""
        s, en = self.scorer.ssim_energy_pairs(lum, np.arange(len(lum)), LumEntries(rec), np.arange(len(lum)))
        return np.nonzero((s < self.t[lv]) | (en > self.energy))[0]

    # ================================================================ the walk
    def _count(self, book, target, fol):
        st = self.stats[book.name]
        st["followed"] += len(fol)
        st["reused"] += int((target >= 0).sum())

    def _followers(self, target, n):
        """Split a :meth:`_group` result: leaders' positions, followers' positions and their leaders."""
        lead = np.nonzero(target < 0)[0]
        fol = np.nonzero(target >= 0)[0]
        return lead, fol, target[fol]

    def _build(self, lv, xl, ll, children, exact):
        """Build new entries of level ``lv >= 2`` from their children, keeping the promise.

        ``children(i, group=True)`` encodes the children of leaders ``i`` (an index array)
        and returns ``(entries, luminance reconstructions, chroma reconstructions or None)``;
        ``exact(b)`` does the same for leader ``b`` without sharing.  A node whose
        reconstruction misses the level's threshold has its children encoded again with
        stricter thresholds, then (if still short) without sharing.  Returns the child
        indices ``(n, d)``, the scales ``(n, d)`` and the node reconstructions (luminance,
        chroma or None).
        """
        d, n = DIMS[lv], len(xl)
        ce, cl, cc = children(np.arange(n))
        ce, cl = ce.reshape(n, d), cl.reshape(n, d, NVEC[lv - 1])
        rec_c = None if cc is None else cc.reshape(n, NVEC[lv], 2)
        sc = self._child_scales(xl, cl, d)
        rec_l = (sc[:, :, None] * cl).reshape(n, -1)
        bad = self._promise(lv, ll, rec_l)
        if len(bad):  # re-encode these nodes' children more strictly, then (if still short) without sharing
            self.fallbacks += len(bad)
            with self._stricter(lv - 1):
                ce_b, cl_b, cc_b = children(bad, group=False)
            ce[bad], cl_b = ce_b.reshape(len(bad), d), cl_b.reshape(len(bad), d, -1)
            sc[bad] = self._child_scales(xl[bad], cl_b, d)
            rec_l[bad] = (sc[bad][:, :, None] * cl_b).reshape(len(bad), -1)
            if rec_c is not None:
                rec_c[bad] = cc_b.reshape(len(bad), -1, 2)
            for b in bad[self._promise(lv, ll.take(bad), rec_l[bad])]:
                self.exact_fallbacks += 1
                ce[b], cl_b, cc_b = exact(b)
                sc[b] = self._child_scales(xl[b:b + 1], cl_b.reshape(1, d, -1), d)[0]
                rec_l[b] = (sc[b][:, None] * cl_b.reshape(d, -1)).reshape(-1)
                if rec_c is not None:
                    rec_c[b] = cc_b.reshape(-1, 2)
        return ce, sc, rec_l, rec_c

    def _lum(self, lv, x, group=True):
        """Encode luminance nodes ``(n, NVEC[lv])`` into ``P_lv``: entries ``(n,)`` and reconstructions."""
        book = self.books.P[lv]
        x = np.ascontiguousarray(x, np.float32)
        lum = LumCandidates(x)
        entry, rl, _ = self._match(book, lv, lum=lum)
        um = np.nonzero(entry < 0)[0]
        if len(um) == 0:
            return entry, rl
        lu = lum.take(um)
        t = self._group(book, lv, lu, None, x[um], None) if group else np.full(len(um), -1, np.int64)
        lead, fol, of = self._followers(t, len(um))
        L = um[lead]
        xl, ll = x[L], lum.take(L)
        if lv == 1:
            rec = self._level1_values(xl)
            rows = {"values": rec}
        else:
            def children(i, group=True):  # children of leaders i: (entries, luminance, no chroma)
                return (*self._lum(lv - 1, xl[i].reshape(-1, NVEC[lv - 1]), group=group), None)

            def exact(b):
                return (*self._exact_lum(lv - 1, xl[b].reshape(DIMS[lv], NVEC[lv - 1])), None)

            ce, sc, rec, _ = self._build(lv, xl, ll, children, exact)
            rows = {"index": ce, "scale": sc}
        target = self._dedup(book, lv, ll, None, rec, None)
        self._count(book, target, fol)
        entry[L] = self._commit(book, target, rec, None, rows)
        rl[L] = rec[np.where(target < 0, np.arange(len(L)), target)]
        if len(fol):
            F, leader = um[fol], um[of]
            ok = self._verify(book, lum.take(F), None, np.arange(len(F)), rl[leader], None, lv)
            entry[F[ok]], rl[F[ok]] = entry[leader[ok]], rl[leader[ok]]
            S = F[~ok]
            if len(S):
                entry[S], rl[S] = self._lum(lv, x[S], group=False)
        return entry, rl

    def _chroma(self, lv, c, w, group=True):
        """Encode chroma nodes ``(n, NVEC[lv], 2)`` (weights: luminance ``w``) into ``C_lv``."""
        book = self.books.C[lv]
        chroma = ChromaCandidates(c, w, self.chroma_mode, self.chroma_ratio_level.get(lv, self.chroma_ratio))
        entry, _, rc = self._match(book, lv, chroma=chroma)
        um = np.nonzero(entry < 0)[0]
        if len(um) == 0:
            return entry, rc
        cu = chroma.take(um)
        t = self._group(book, lv, None, cu, None, c[um]) if group else np.full(len(um), -1, np.int64)
        lead, fol, of = self._followers(t, len(um))
        L = um[lead]
        cl = chroma.take(L)
        if lv == 0:
            p = self._points(c[L])
            rec = p.reshape(-1, 1, 2)
            rows = {"values": p}
        else:
            d = DIMS[lv]
            ce, cr = self._chroma(lv - 1, c[L].reshape(len(L) * d, NVEC[lv - 1], 2),
                                  w[L].reshape(len(L) * d, NVEC[lv - 1]))
            rec = cr.reshape(len(L), NVEC[lv], 2)
            rows = {"index": ce.reshape(len(L), d)}
        target = self._dedup(book, lv, None, cl, None, rec)
        self._count(book, target, fol)
        entry[L] = self._commit(book, target, None, rec, rows)
        rc[L] = rec[np.where(target < 0, np.arange(len(L)), target)]
        if len(fol):
            F, leader = um[fol], um[of]
            ok = self._verify(book, None, chroma.take(F), np.arange(len(F)), None, rc[leader], lv)
            entry[F[ok]], rc[F[ok]] = entry[leader[ok]], rc[leader[ok]]
            S = F[~ok]
            if len(S):
                entry[S], rc[S] = self._chroma(lv, c[S], w[S], group=False)
        return entry, rc

    def _joint(self, lv, x, c, group=True):
        """Encode joint nodes of level ``lv >= k`` (``U_lv``, or ``M`` at ``k``): entries and reconstructions."""
        k, book = self.k, self.books.joint(lv)
        x = np.ascontiguousarray(x, np.float32)
        lum, chroma = LumCandidates(x), ChromaCandidates(c, x, self.chroma_mode, self.chroma_ratio)
        entry, rl, rc = self._match(book, lv, lum, chroma)
        um = np.nonzero(entry < 0)[0]
        if len(um) == 0:
            return entry, rl, rc
        t = self._group(book, lv, lum.take(um), chroma.take(um), x[um], c[um]) if group \
            else np.full(len(um), -1, np.int64)
        lead, fol, of = self._followers(t, len(um))
        L = um[lead]
        xl, ll, cl = x[L], lum.take(L), chroma.take(L)
        if lv == k:
            cL = c[L]
            (li, rec_l), (ci, rec_c) = self._lum_and_chroma(lambda: self._lum(k, xl), lambda: self._chroma(k, cL, xl))
            keys = np.stack([li, ci], 1)
            # a pair seen before is that entry; identical new pairs are one entry; the rest may reuse an earlier one
            known = np.array([self.pairs.get(kk, -1) for kk in zip(li.tolist(), ci.tolist())], np.int64)
            _, first, inv = np.unique(keys, axis=0, return_index=True, return_inverse=True)
            first = first[inv.reshape(-1)]
            target = np.where(first == np.arange(len(L)), -1, first)
            fresh = np.nonzero((known < 0) & (target < 0))[0]
            t2 = self._dedup(book, lv, ll.take(fresh), cl.take(fresh), rec_l[fresh], rec_c[fresh])
            target[fresh] = np.where(t2 < 0, -1, fresh[np.maximum(t2, 0)])
            target[(known >= 0)] = -2  # already an entry
            # follow repeated pairs to the node that owns the entry
            root = np.where(target >= 0, target, np.arange(len(L)))
            root = np.where(target[root] >= 0, target[root], root)
            own = np.where(known >= 0, -2, np.where(root == np.arange(len(L)), -1, root))
            new = own == -1
            self._count(book, np.where(own == -2, 0, own), fol)
            e = np.empty(len(L), np.int64)
            start = book.append(rec_lum=rec_l[new], rec_chroma=rec_c[new], index=keys[new])
            e[new] = start + np.arange(int(new.sum()))
            e[known >= 0] = known[known >= 0]
            rest = own >= 0
            e[rest] = e[own[rest]]
            # only an entry made of exactly this pair is registered under it: a node that reused
            # another pair's entry (the dedup) must not make its own key point there, or a later node
            # with that key would take the entry but keep its own (different) reconstruction
            for (a, b), ee in zip(keys[new].tolist(), e[new].tolist()):
                self.pairs.setdefault((a, b), ee)
            src = np.where(own >= 0, own, np.arange(len(L)))
            rec_l, rec_c = rec_l[src], rec_c[src]
            entry[L] = e
        else:
            cL = c[L]

            def children(i, group=True):  # children of leaders i: entries, luminance, chroma
                return self._joint(lv - 1, xl[i].reshape(-1, NVEC[lv - 1]),
                                   cL[i].reshape(-1, NVEC[lv - 1], 2), group=group)

            def exact(b):
                d = DIMS[lv]
                return self._exact_joint(lv - 1, xl[b].reshape(d, NVEC[lv - 1]), cL[b].reshape(d, NVEC[lv - 1], 2))

            ce, sc, rec_l, rec_c = self._build(lv, xl, ll, children, exact)
            target = self._dedup(book, lv, ll, cl, rec_l, rec_c)
            self._count(book, target, fol)
            entry[L] = self._commit(book, target, rec_l, rec_c, {"index": ce, "scale": sc})
            src = np.where(target < 0, np.arange(len(L)), target)
            rec_l, rec_c = rec_l[src], rec_c[src]
        rl[L], rc[L] = rec_l, rec_c
        if len(fol):
            F, leader = um[fol], um[of]
            ok = self._verify(book, lum.take(F), chroma.take(F), np.arange(len(F)), rl[leader], rc[leader], lv)
            entry[F[ok]], rl[F[ok]], rc[F[ok]] = entry[leader[ok]], rl[leader[ok]], rc[leader[ok]]
            S = F[~ok]
            if len(S):
                entry[S], rl[S], rc[S] = self._joint(lv, x[S], c[S], group=False)
        return entry, rl, rc

    def encode(self, y, c):
        """Encode a batch of texels: luminance ``(B, 13552)``, chroma ``(B, 13552, 2)``.

        Returns
        -------
        index : ndarray (B,) int64
            Entries of the top book (``U4``, or ``M`` in scheme 4).
        scale : ndarray (B,) float64
            Raw texel scales (sum of the data over the sum of the reconstruction).
        """
        y = np.ascontiguousarray(y, np.float32)
        entry, rl, _ = self._joint(4, y, np.ascontiguousarray(c, np.float32))
        S = y.sum(axis=1, dtype=np.float64)
        rho = rl.sum(axis=1, dtype=np.float64)
        ts = np.where(rho > 0, S / np.where(rho > 0, rho, 1.0), 0.0)
        return entry, ts

    # ================================================================ checkpoints
    def state(self) -> dict:
        out = {}
        for b in self.books.all():
            out.update(b.state())
        out["pairs"] = np.array([(a, b, e) for (a, b), e in self.pairs.items()], np.int64).reshape(-1, 3)
        out["fallbacks"] = np.array([self.fallbacks, self.exact_fallbacks])
        return out

    def load_state(self, st) -> None:
        for b in self.books.all():
            b.load_state(st)
        self.pairs = {(int(r[0]), int(r[1])): int(r[2]) for r in st["pairs"]}
        self.fallbacks, self.exact_fallbacks = (int(v) for v in np.asarray(st["fallbacks"]).reshape(-1)[:2])
