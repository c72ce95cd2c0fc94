"""Context-coded index streams (mode 3) and the entropy figures of ``mlvq info``.

Round trips run on the index streams of real compressions: the committed
rendered wool (``tests/data/regression_wool.mlvq``, 4 x 4 texels, 2D, written
before mode 3 existed) and a fresh 4D compression of a synthetic BTF.  The
entropy figures are checked against closed forms of streams built with exact
counts.
"""
from __future__ import annotations

import math
import shutil
import zlib
from pathlib import Path

import numpy as np
import pytest

from btf_fixtures import synthetic_btf
from btfcore import context_coding as cc
from btfcore import entropy
from btfcore import mlvq_format as mf
from btfcore.errors import BTFFormatError
from compressor import mlvq_summary as summary
from mlvq_samples import assert_same_mlvq, patch_section, section_bytes, split_file

DATA = Path(__file__).resolve().parent / "data"
OLD_FILE = DATA / "regression_wool.mlvq"


@pytest.fixture(scope="module")
def real4d():
    """A real 4D compression (the encoder on a small synthetic BTF), quantized as a reader sees it."""
    from compressor.vq import EncoderSettings, compress

    m = compress(synthetic_btf(6, 6, seed=3, repeats=3), EncoderSettings(scheme=4, quality=0.9),
                 backend="numpy", progress=False)
    return mf.quantize_mlvq(m)


def _layouts(m):
    streams = {k: v.ravel() for k, (v, _) in mf.index_streams(m).items()}
    return {name: (values, alphabet, *mf.stream_siblings(name, m.scheme, m.width, streams, values.size))
            for name, (values, alphabet) in mf.index_streams(m).items()}


# ------------------------------------------------------------------ entropy, closed forms
def test01_entropy_of_known_distributions():
    # Dyadic distribution 1/2, 1/4, 1/8, 1/16, 1/16 with exact counts: H = 1.875 bits.
    x = np.repeat(np.arange(5), [8, 4, 2, 1, 1])
    assert entropy.h0(x) == pytest.approx(1.875, abs=1e-12)
    # A binary symmetric channel with crossover 1/4 (exact counts): H(X | C) = h(1/4).
    c = np.repeat([0, 1], 400)
    x = c.copy()
    x[::4] ^= 1
    h = -(0.25 * math.log2(0.25) + 0.75 * math.log2(0.75))
    assert entropy.conditional(x, c) == pytest.approx(h, abs=1e-12)
    # A function of the context has none left; an independent one keeps all of it.
    assert entropy.conditional(c, c) == 0.0
    u = np.tile([0, 1, 2, 3], 200)
    assert entropy.conditional(u, c) == pytest.approx(2.0, abs=1e-12)


def test02_stream_contexts_are_the_neighbours():
    x = np.arange(12).reshape(3, 4)
    ctx = entropy.contexts(x, 4, sib=np.array([-1, 0, 0]))
    assert ctx["left"].reshape(3, 4)[1].tolist() == [-1, 4, 5, 6]
    assert ctx["up"].reshape(3, 4)[2].tolist() == [4, 5, 6, 7]
    assert ctx["parent"].reshape(3, 4)[2].tolist() == [0, 1, 2, 3]
    # A stream that repeats its left neighbour costs nothing given it, 1 bit alone (half zeros, half ones).
    # One row of 50 zeros then 50 ones: given the left index only the context "0" (50 times, one 1) is uncertain.
    e = entropy.stream_entropies(np.repeat([0, 1], 50), 2, 100)
    h = lambda q: -(q * math.log2(q) + (1 - q) * math.log2(1 - q))  # noqa: E731
    assert e["h0"] == pytest.approx(1.0, abs=1e-12) and e["h_left"] == pytest.approx(0.5 * h(1 / 50), abs=1e-12)
    assert e["h_parent"] is None and e["distinct"] == 2


# ------------------------------------------------------------------ round trips on real streams
def test03_round_trip_real_streams_old_file():
    m = mf.read_mlvq(OLD_FILE)
    for name, (values, alphabet, dims, sib) in _layouts(m).items():
        data = cc.encode(values, alphabet, dims, sib)
        back = cc.decode(data, values.size, alphabet, dims, sib, path="x", field=name)
        np.testing.assert_array_equal(back, values, err_msg=name)
        assert back.dtype == np.uint32


def test04_round_trip_real_4d_compression(real4d, tmp_path):
    for name, (values, alphabet, dims, sib) in _layouts(real4d).items():
        data = cc.encode(values, alphabet, dims, sib)
        np.testing.assert_array_equal(cc.decode(data, values.size, alphabet, dims, sib), values, err_msg=name)
    p = tmp_path / "c.mlvq"
    mf.write_mlvq(p, real4d, context=True)
    assert_same_mlvq(mf.read_mlvq(p), real4d)


def test05_writer_keeps_the_smaller_of_huffman_and_context(real4d, tmp_path):
    ph, pc = tmp_path / "h.mlvq", tmp_path / "c.mlvq"
    mf.write_mlvq(ph, real4d, context=False)
    mf.write_mlvq(pc, real4d, context=True)
    bh, bc = ph.read_bytes(), pc.read_bytes()
    _, hh, _ = split_file(bh)
    _, hc_, _ = split_file(bc)
    assert {s.get("mode") for s in hh["sections"]} <= {None, "fixed", "huffman", "delta-huffman"}
    modes = {s["name"]: s.get("mode") for s in hc_["sections"]}
    assert "context" in modes.values()
    layouts = _layouts(real4d)
    for s_h, s_c in zip(hh["sections"], hc_["sections"]):
        if s_h["encoding"] != mf.INDEX:
            assert section_bytes(bh, s_h["name"]) == section_bytes(bc, s_c["name"])
            continue
        values, alphabet, dims, sib = layouts[s_h["name"]]
        ctx = cc.encode(values, alphabet, dims, sib)
        assert s_c["bytes"] == min(s_h["bytes"], len(ctx)), s_h["name"]
        assert (s_c["mode"] == "context") == (len(ctx) < s_h["bytes"])
    assert len(bc) < len(bh)


def test06_old_format_files_still_read(tmp_path):
    _, h, _ = split_file(OLD_FILE.read_bytes())
    assert "context" not in {s.get("mode") for s in h["sections"]}
    old = mf.read_mlvq(OLD_FILE)
    p = tmp_path / "new.mlvq"
    mf.write_mlvq(p, old, context=True)
    assert "context" in {s.get("mode") for s in split_file(p.read_bytes())[1]["sections"]}
    assert_same_mlvq(mf.read_mlvq(p), old)


# ------------------------------------------------------------------ corrupt data
def _context_section(blob):
    _, h, _ = split_file(blob)
    return max((s for s in h["sections"] if s.get("mode") == "context"), key=lambda s: s["bytes"])["name"]


@pytest.mark.parametrize("where", ["code", "model", "crc", "padding", "truncated"])
def test07_corrupt_context_stream_names_the_file(real4d, tmp_path, where):
    p = tmp_path / "c.mlvq"
    mf.write_mlvq(p, real4d, context=True)
    blob = p.read_bytes()
    name = _context_section(blob)
    sec = bytearray(section_bytes(blob, name))
    if where == "code":
        sec[cc.HEAD_BYTES + 1] ^= 0x5A
    elif where == "model":
        sec[1] = 7
    elif where == "crc":
        sec[4] ^= 1
    elif where == "padding":
        sec += b"\1"
    else:
        sec = sec[:-4]
    bad = tmp_path / f"bad-{where}.mlvq"
    bad.write_bytes(patch_section(blob, name, bytes(sec)))  # offsets and section CRC fixed: only mode 3 checks
    with pytest.raises(BTFFormatError) as e:
        mf.read_mlvq(bad)
    assert str(bad) in str(e.value) and f"section {name}" in str(e.value)


def test08_section_checksum_still_guards_context_streams(real4d, tmp_path):
    p = tmp_path / "c.mlvq"
    mf.write_mlvq(p, real4d, context=True)
    blob = bytearray(p.read_bytes())
    name = _context_section(bytes(blob))
    _, h, _ = split_file(bytes(blob))
    s = next(s for s in h["sections"] if s["name"] == name)
    blob[len(blob) - sum(x["bytes"] for x in h["sections"]) + s["offset"] + cc.HEAD_BYTES] ^= 1
    p.write_bytes(bytes(blob))
    with pytest.raises(BTFFormatError, match=f"{p}: section {name}.crc32"):
        mf.read_mlvq(p)


def test09_stored_reference_payload():
    """A fixed stream's payload is pinned: a coder or library change that alters files fails here."""
    rng = np.random.default_rng(5)
    x = np.minimum(rng.geometric(0.3, size=(40, 7)) - 1, 30).astype(np.uint32)
    x[::3] = np.arange(7)[None, :] + 3
    sib = np.where(np.arange(40) % 2 == 1, np.arange(40) - 2, -1).astype(np.int32)
    x[3::4] = x[1::4]
    assert min(cc.token_counts(x, 31, 7, sib).values()) > 0  # every token, so every path of the coder
    data = cc.encode(x, 31, 7, sib)
    assert (len(data), zlib.crc32(data)) == REFERENCE
    np.testing.assert_array_equal(cc.decode(data, x.size, 31, 7, sib), x.ravel())


#: Measured when model 1 (the compiled range coder) was made; equal since.
REFERENCE = (116, 2370958936)


def _model_bits(x, alphabet, dims, sib):
    """Second implementation of model 1's probabilities (plain Python, from docs/format.md): the ideal code length
    in bits of stream ``x``, what a perfect coder of the same adaptive frequencies would spend."""
    x = [int(v) for v in np.asarray(x).ravel()]
    width = max(1, (alphabet - 1).bit_length())
    depth = min(width, cc.TREE_DEPTH)
    low = width - depth
    counts = [[0] * 7 for _ in range(128)]
    n0, n1 = {}, {}
    tokens, hi, bits = [], -1, 0.0
    for i, v in enumerate(x):
        r, j = divmod(i, dims)
        L = x[i - 1] if j else -1
        U = x[i - dims] if r else -1
        s = int(sib[r]) if sib is not None else -1
        S = x[s * dims + j] if s >= 0 else -1
        ctx = ((tokens[i - 1] if j else 7) * 8 + (tokens[i - dims] if r else 7)) * 2 + (S >= 0)
        valid = [L >= 0, U >= 0 and U != L, S >= 0 and S not in (L, U),
                 L >= 0 and L + 1 <= hi and L + 1 not in (U, S), hi + 1 < alphabet, hi >= 0, hi + 2 < alphabet]
        preds = [(0, L), (1, U), (2, S), (3, L + 1)]
        t = next((t for t, p in preds if valid[t] and v == p), 4 if v == hi + 1 else 5 if v <= hi else 6)
        f = [4 * counts[ctx][u] + 1 if valid[u] else 0 for u in range(7)]
        bits -= math.log2(f[t] / sum(f))
        if t == 5:
            node, lo = 1, 0
            for k in range(width - 1, low - 1, -1):
                bit = (v >> k) & 1
                if lo + (1 << k) <= hi:
                    a, b = n0.get(node, 0), n1.get(node, 0)
                    f1 = min(max((2 * b + 1) * cc.BIT_TOTAL // (2 * (a + b) + 2), 1), cc.BIT_TOTAL - 1)
                    bits -= math.log2((f1 if bit else cc.BIT_TOTAL - f1) / cc.BIT_TOTAL)
                lo += bit << k
                node = 2 * node + bit
            if low:
                bits += math.log2(min(hi - lo + 1, 1 << low))
        elif t == 6:
            bits += math.log2(alphabet - hi - 2)
        tokens.append(t)
        counts[ctx][t] += 1
        if sum(4 * c + 1 for c in counts[ctx]) > cc.TOKEN_TOTAL:
            counts[ctx] = [c >> 1 for c in counts[ctx]]
        node = 1
        for k in range(width - 1, low - 1, -1):
            d = n1 if (v >> k) & 1 else n0
            d[node] = d.get(node, 0) + 1
            node = 2 * node + ((v >> k) & 1)
        hi = max(hi, v)
    return bits


def test13_code_length_is_the_models_information(real4d):
    """The compiled coder spends what the model's probabilities say (a second implementation of the model in
    plain Python gives the ideal code length): within 1 % and a few bytes of flush on every real stream, and the
    tokens it counts are the ones that model picks."""
    rng = np.random.default_rng(11)  # and a long stream: runs of new entries, a fifth of them old ones, 11 per row
    v = np.cumsum(rng.random(21989) < 0.6)
    long_stream = np.where(rng.random(v.size) < 0.2, rng.integers(0, v.max() + 1, v.size), v)
    streams = {**_layouts(real4d), "long": (long_stream, int(v.max()) + 1, 11, None)}
    for name, (values, alphabet, dims, sib) in streams.items():
        if values.size < 50:
            continue
        ideal = _model_bits(values, alphabet, dims, sib) / 8
        code = cc.encode(values, alphabet, dims, sib)
        _, _, _, n_words = cc._HEAD.unpack_from(code, 1)
        coded = 4 * n_words
        assert ideal * 0.99 - 4 <= coded <= ideal * 1.01 + 9, (name, coded, ideal)


# ------------------------------------------------------------------ mlvq info
def test10_info_breakdown_adds_up(tmp_path):
    p = tmp_path / "w.mlvq"
    shutil.copy(OLD_FILE, p)
    d = summary.describe(p)
    b = d["breakdown"]
    assert sum(b["by_kind"].values()) == d["file_bytes"]
    assert sum(sum(r.values()) for r in b["by_level"].values()) + b["by_kind"]["header"] == d["file_bytes"]
    for name, r in b["streams"].items():
        assert r["bytes"] == d["sections"][name]["bytes"]
        assert r["h0_bytes"] == math.ceil(entropy.h0(mf.index_streams(mf.read_mlvq(p))[name][0]) * r["count"] / 8)
        assert r["h_left"] <= r["h0"] + 1e-9 and r["h_up"] <= r["h0"] + 1e-9
    text = summary.format_description(d)
    assert "bytes by level and kind" in text and "headroom" in text


# ------------------------------------------------------------------ the plugin
def test11_plugin_loads_and_renders_a_context_coded_file_identically(real4d, tmp_path):
    import mitsuba as mi

    from plugin_variants import JIT_VARIANT

    mi.set_variant(JIT_VARIANT)
    import mitsuba_btf  # noqa: F401
    from mitsuba_btf import scene_render, tables

    ph, pc = tmp_path / "h.mlvq", tmp_path / "c.mlvq"
    mf.write_mlvq(ph, real4d, context=False)
    mf.write_mlvq(pc, real4d, context=True)
    assert pc.stat().st_size < ph.stat().st_size
    th, tc = tables.load(ph).host, tables.load(pc).host
    assert th.keys() == tc.keys()
    for k in th:  # a paired table (tables.Pairs) compares by its interleaved words
        np.testing.assert_array_equal(getattr(tc[k], "words", tc[k]), getattr(th[k], "words", th[k]), err_msg=k)
    kw = dict(light="point", spp=4, resolution=(24, 24), seed=3, progress=False)
    a = scene_render.render("sphere", ph, **kw)
    b = scene_render.render("sphere", pc, **kw)
    assert a.mean() > 0
    # Identical tables render identically up to the film's accumulation order (as two renders of one file:
    # test_render.test01), about 1e-7 relative here.
    np.testing.assert_allclose(b, a, rtol=1e-5, atol=1e-6)


def test12_info_json_carries_the_breakdown(tmp_path, capsys):
    import json

    from compressor.cli import main

    assert main(["info", str(OLD_FILE), "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    b = d["breakdown"]
    assert set(b["by_kind"]) == set(summary.KINDS)
    assert b["streams"]["P2.index"]["mode"] == "huffman" and b["streams"]["P2.index"]["h_up"] > 0
