"""The encoder engine's parts against independent expectations: sketches, search index, books, chroma error, compaction."""
import numpy as np
import pytest

from btf_fixtures import synthetic_btf
from btfcore import parameterization as param
from btfcore.codebooks import decode_texels
from compressor.vq import EncoderSettings, compress
from compressor.vq.chroma import ChromaCandidates, node_error, pairs
from compressor.vq.compact import compact
from compressor.vq.index import FLAT_LIMIT, SearchIndex
from compressor.vq.sketch import SHAPES, chroma_sketch, dct_matrix, lum_sketch, sketch_dim


@pytest.mark.parametrize("level", [1, 2, 3, 4])
def test01_sketch_is_a_truncated_orthonormal_transform(level):
    """Parseval: sketch distances never exceed the vectors' distances; the full DCT keeps them."""
    rng = np.random.default_rng(level)
    n = int(np.prod(SHAPES[level]))
    x = rng.uniform(0, 2, (6, n)).astype(np.float32)
    s = lum_sketch(level, x)
    assert s.shape == (6, sketch_dim(level))
    d_full = ((x[:, None] - x[None]) ** 2).sum(-1)
    d_sk = ((s[:, None] - s[None]) ** 2).sum(-1)
    assert (d_sk <= d_full * (1 + 1e-5) + 1e-5).all()
    for m in SHAPES[level]:
        full = dct_matrix(m, m).astype(np.float64)
        np.testing.assert_allclose(full @ full.T, np.eye(m), atol=1e-6)   # orthonormal
    # a smooth vector keeps most of its energy in the kept coefficients
    grids = np.meshgrid(*[np.linspace(0, 1, m) for m in SHAPES[level]], indexing="ij")
    smooth = (1 + sum(np.cos(np.pi * g) for g in grids)).reshape(1, -1).astype(np.float32)
    assert (lum_sketch(level, smooth) ** 2).sum() > 0.99 * (smooth ** 2).sum()
    c = rng.normal(0, 0.1, (3, n, 2)).astype(np.float32)
    assert chroma_sketch(level, c).shape == (3, sketch_dim(level, chroma=True))


def test02_index_flat_is_exact_and_hnsw_recalls():
    rng = np.random.default_rng(0)
    base = rng.normal(0, 1, (3 * FLAT_LIMIT, 16)).astype(np.float32)
    q = base[rng.integers(0, len(base), 300)] + rng.normal(0, 0.05, (300, 16)).astype(np.float32)
    flat = SearchIndex(16, "flat")
    auto = SearchIndex(16, "auto")
    for i in range(0, len(base), 1000):          # batches, as the encoder adds them
        flat.add(base[i:i + 1000])
        auto.add(base[i:i + 1000])
    d_true = ((q[:, None] - base[None]) ** 2).sum(-1)
    truth = np.argsort(d_true, axis=1)[:, :8]
    D, I = flat.search(q, 8)
    assert (I[:, 0] == truth[:, 0]).all()
    _, Ia = auto.search(q, 8)
    assert auto._hnsw
    recall = np.mean([len(set(a) & set(t)) / 8 for a, t in zip(Ia, truth)])
    assert recall > 0.9, recall
    # fewer vectors than asked for: -1 and inf
    small = SearchIndex(4, "flat")
    small.add(np.eye(4, dtype=np.float32)[:2])
    D, I = small.search(np.zeros((1, 4), np.float32), 3)
    assert I[0, 2] == -1 and np.isinf(D[0, 2])


def test03_index_state_resumes_the_same_graph():
    """An index restored from its state and grown further equals one never interrupted (resume determinism)."""
    rng = np.random.default_rng(1)
    x = rng.normal(0, 1, (3 * FLAT_LIMIT, 8)).astype(np.float32)
    a = SearchIndex(8)
    for i in range(0, len(x), 700):
        a.add(x[i:i + 700])
    # stop half way, restore from the state, continue with the same batches
    b2 = SearchIndex(8)
    starts = list(range(0, len(x), 700))
    cut = starts[len(starts) // 2]
    for i in starts:
        if i < cut:
            b2.add(x[i:i + 700])
    b2 = SearchIndex.from_state(8, "auto", b2.state())
    for i in starts:
        if i >= cut:
            b2.add(x[i:i + 700])
    np.testing.assert_array_equal(a.state(), b2.state())


def test04_chroma_error_closed_forms_and_averaging():
    rng = np.random.default_rng(2)
    c = rng.normal(0, 0.1, (1, 121, 2)).astype(np.float32)
    y = rng.uniform(0, 1, (1, 121)).astype(np.float32)
    r = c + np.float32(0.03) * np.array([0.6, 0.8], np.float32)      # a constant shift of norm 0.03
    assert node_error(c, y, r, "wrms")[0] == pytest.approx(0.03, rel=1e-5)
    assert node_error(c, y, r, "max")[0] == pytest.approx(0.024, rel=1e-5)
    assert node_error(c, np.zeros_like(y), r + 5, "wrms")[0] == 0.0            # black: no visible colour
    # a node's error is a weighted mean of its children's: never above the largest
    r2 = c + rng.normal(0, 0.02, c.shape).astype(np.float32)
    kids = [node_error(c[:, s:s + 11], y[:, s:s + 11], r2[:, s:s + 11], "wrms")[0] for s in range(0, 121, 11)]
    parent = node_error(c, y, r2, "wrms")[0]
    assert min(kids) - 1e-9 <= parent <= max(kids) + 1e-9
    w = y[0].reshape(11, 11).sum(1)
    assert parent ** 2 == pytest.approx(np.dot(w, np.square(kids)) / w.sum(), rel=1e-5)
    # a dark sample's error weighs little: the same difference there is far below the tolerance
    y3 = np.ones((1, 11), np.float32)
    y3[0, 4] = 0.001
    c3 = np.zeros((1, 11, 2), np.float32)
    r3 = c3.copy()
    r3[0, 4] = 0.5
    assert node_error(c3, y3, r3, "wrms")[0] < 0.02 < node_error(c3, y3, r3, "max")[0]
    cand = ChromaCandidates(c3, y3, "wrms")
    assert pairs(cand, [0, 0], np.concatenate([c3, r3]), [0, 1]).tolist()[0] == 0.0


def test04b_chroma_bias_error_separates_a_shift_from_noise():
    """Mode "bias": max(|weighted mean difference|, weighted RMS / ratio), closed forms."""
    rng = np.random.default_rng(5)
    c = rng.normal(0, 0.1, (1, 121, 2)).astype(np.float32)
    y = rng.uniform(0.1, 1, (1, 121)).astype(np.float32)
    shift = np.float32(0.01) * np.array([0.6, 0.8], np.float32)
    # a constant shift: mean difference = RMS = 0.01, the shift decides
    assert node_error(c, y, c + shift, "bias", ratio=2.5)[0] == pytest.approx(0.01, rel=1e-5)
    # +-0.03 alternating over pairs of samples of equal weight: no shift, RMS 0.03, error 0.03 / ratio
    d = np.zeros((1, 121, 2), np.float32)
    d[0, :120:2, 0], d[0, 1:120:2, 0] = 0.03, -0.03
    yy = np.ones((1, 121), np.float32)
    yy[0, 120] = 0.0                                       # the odd sample out weighs nothing
    e = node_error(c, yy, c + d, "bias", ratio=2.5)[0]
    assert e == pytest.approx(0.03 * np.sqrt(120 / 120) / 2.5, rel=1e-5)
    assert node_error(c, yy, c + d, "wrms")[0] == pytest.approx(0.03, rel=1e-5)
    # the same noise with a shift on top: the shift shows once it exceeds RMS / ratio
    e2 = node_error(c, yy, c + d + 2 * shift, "bias", ratio=2.5)[0]
    assert e2 == pytest.approx(0.02, rel=1e-4)
    # a parent keeps the largest error of its children (both parts are weighted means)
    r2 = c + rng.normal(0.003, 0.02, c.shape).astype(np.float32)
    kids = [node_error(c[:, s:s + 11], y[:, s:s + 11], r2[:, s:s + 11], "bias")[0] for s in range(0, 121, 11)]
    assert node_error(c, y, r2, "bias")[0] <= max(kids) + 1e-9


def test05_compaction_keeps_the_decode_and_drops_only_unreferenced_entries():
    data = synthetic_btf(2, 4, seed=5, repeats=0, noise=0.05)
    m = compress(data, EncoderSettings(scheme=3, quality=0.8), backend="numpy", progress=False)
    again = compact(m)
    assert again.codebook_sizes() == m.codebook_sizes()          # already compact: nothing to drop
    np.testing.assert_array_equal(decode_texels(again), decode_texels(m))
    # an entry nobody references is dropped and indices are renumbered
    import dataclasses

    from btfcore.codebooks import Level
    extra = dataclasses.replace(m, lum_values=np.concatenate([np.full((1, 11), 1 / 11, np.float32), m.lum_values]),
                                lum={**m.lum, 2: Level(m.lum[2].index + 1, m.lum[2].scale)})
    c = compact(extra)
    assert c.codebook_sizes()["P1"] == m.codebook_sizes()["P1"] and c.metadata["removed_entries"] == {"P1": 1}
    np.testing.assert_array_equal(decode_texels(c), decode_texels(m))


def test06_every_entry_is_referenced_and_nodes_were_searched():
    data = synthetic_btf(2, 4, seed=6, repeats=2, noise=0.05)
    m = compress(data, EncoderSettings(scheme=2, quality=0.85), backend="numpy", progress=False)
    # the compacted file references each entry of each book at least once
    for lv in (3, 4):
        child = m.M if lv == 3 else m.upper[3].index
        n_child = len(child)
        assert np.unique(m.upper[lv].index).size == n_child
    assert np.unique(m.texel_index).size == m.upper[4].n
    st = m.metadata["match_stats"]
    assert st["U4"]["searched"] == m.n_texels
    assert m.texel_index[6] == m.texel_index[1] and m.texel_index[7] == m.texel_index[0]   # repeated texels
    assert st["U4"]["followed"] + st["U4"]["reused"] >= 2          # ... found within their batch
    assert sum(s["pairs"] for s in st.values()) > 0


@pytest.mark.parametrize("seed, quality", [(2, 0.6)])
def test07_every_known_pair_is_an_entry_of_exactly_that_pair(seed, quality):
    """The walk's pair table (luminance entry, chroma entry) -> M entry must name an entry made of that pair.

    A node whose pair is known takes the entry and keeps its own pair's reconstruction for its
    parent's scales and promise; if the key pointed at an entry of another pair (one a node reused
    through the in-batch dedup), the encoder's reconstruction would differ from the decoder's.
    """
    from btfcore import colour
    from compressor.vq.encode import make_scorer
    from compressor.vq.thresholds import thresholds_for
    from compressor.vq.walk import Walk

    # 16 similar texels with little noise: the dedup merges pairs (47 of 96 keys pointed at another pair's
    # entry before the fix, 2026-12-15)
    data = synthetic_btf(2, 8, seed=seed, repeats=0, noise=0.02).reshape(16, -1, 3)
    model = colour.default_model(False)
    scorer = make_scorer("numpy")
    walk = Walk(EncoderSettings(scheme=2, quality=quality), False, model, thresholds_for(quality), scorer)
    for b0 in range(0, 16, 8):
        y, c = scorer.colour(np.asarray(data[b0:b0 + 8], np.float32), model)
        walk.encode(y, c)
    M = walk.books.M
    assert len(walk.pairs) > 0 and M.count > 0
    keys = np.array(list(walk.pairs.keys()), np.int64)
    ents = np.array(list(walk.pairs.values()), np.int64)
    np.testing.assert_array_equal(M.index[ents].astype(np.int64), keys)


def test20_pruned_match_finds_the_exact_winners():
    """Walk._pairs (bound from the entries' windows, best-bound pair first, the rest only where they can still win)
    picks every node's winner, with its exact score, as scoring every pair exactly does; and WindowStats gives the
    statistics LumEntries computes from the decoded reconstructions."""
    from btfcore import colour
    from compressor.vq.books import NVEC
    from compressor.vq.score import LumCandidates, LumEntries, NumpyScorer, WindowStats
    from compressor.vq.walk import Walk

    data = synthetic_btf(6, 6, seed=4, noise=0.05).reshape(36, -1, 3)
    s = EncoderSettings(scheme=4, quality=0.8)
    model = colour.default_model(False)
    walk = Walk(s, False, model, s.resolved(False, noise=0.01), NumpyScorer())
    y, c = walk.scorer.colour(data, model)
    for b0 in range(0, 24, 8):  # books from two thirds of the texels; nodes from the rest
        walk.encode(y[b0:b0 + 8], c[b0:b0 + 8])
    rng = np.random.default_rng(1)
    for lv in (2, 3):
        book = walk.books.P[lv]
        x = np.ascontiguousarray(y[24:].reshape(-1, NVEC[lv])[::3])
        lum = LumCandidates(x)
        rows = np.repeat(np.arange(len(x)), 12)
        ids = rng.integers(0, book.count, len(rows))
        ids[::12] = ids[1::12]  # a node offered one entry twice
        thr = walk.t[lv]
        valid, score, _, inv, recs = walk._pairs(book, lum, None, rows, ids, thr)
        win = walk._best(len(x), rows, ids, valid, score)
        uniq, full_inv = np.unique(ids, return_inverse=True)
        rl, _ = book.decode(uniq)
        ev, es = walk._pairs_local(book, lum, None, rows, full_inv, thr, walk.tol, rl, None, bound=False)
        want = walk._best(len(x), rows, ids, ev, es)
        assert (want >= 0).sum() > 3 and (want < 0).sum() > 3  # some nodes match, some do not
        np.testing.assert_array_equal(win, want)
        got = win >= 0
        np.testing.assert_array_equal(score[win[got]], es[want[got]])
        np.testing.assert_array_equal(recs[0][inv[win[got]]], rl[full_inv[want[got]]])
        ws = WindowStats(*book.windows(uniq), book.values_book().value_moments())
        np.testing.assert_allclose(ws.stats, LumEntries(rl).stats, rtol=1e-4, atol=1e-5)


@pytest.mark.parametrize("scheme", [1, 2, 3, 4])
def test21_compiled_chains_decode_as_the_numpy_levels(scheme):
    """Book.decode_lum, decode_chroma and windows (one compiled pass down the chain, compressor.vq.loops) give,
    bit for bit, what the level-by-level numpy forms give, for every book of every scheme, on ids with repeats
    and the last entry; and the decoded luminance is the windows' level-1 entries times their scales."""
    from btfcore import colour
    from compressor.vq.books import NVEC
    from compressor.vq.score import NumpyScorer
    from compressor.vq.walk import Walk

    data = synthetic_btf(4, 4, seed=scheme, noise=0.05).reshape(16, -1, 3)
    s = EncoderSettings(scheme=scheme, quality=0.8)
    model = colour.default_model(False)
    walk = Walk(s, False, model, s.resolved(False, noise=0.01), NumpyScorer())
    y, c = walk.scorer.colour(data, model)
    for b0 in range(0, 16, 8):
        walk.encode(y[b0:b0 + 8], c[b0:b0 + 8])
    rng = np.random.default_rng(scheme)
    seen = 0
    for book in walk.books.all():
        if book.count == 0:
            continue
        ids = np.concatenate([rng.integers(0, book.count, 40), [book.count - 1] * 3, [0]])
        if book.has_lum:
            lum = book.decode_lum(ids)
            np.testing.assert_array_equal(lum, book.decode_lum_numpy(ids))
            e, f = book.windows(ids)
            e2, f2 = book.windows_numpy(ids)
            np.testing.assert_array_equal(e, e2)
            np.testing.assert_array_equal(f, f2)
            values = book.values_book().values[: book.values_book().count]
            np.testing.assert_allclose(lum, (values[e] * f[:, :, None]).reshape(len(ids), -1), rtol=1e-5)
            seen += 1
        if book.has_chroma:
            ch = book.decode_chroma(ids)
            assert ch.shape == (len(ids), NVEC[book.level], 2)
            np.testing.assert_array_equal(ch, book.decode_chroma_numpy(ids))
            seen += 1
    assert seen >= 2 * scheme + 3
