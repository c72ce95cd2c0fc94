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


#: Measured with constriction 0.5.0 when mode 3 was made; equal since.
REFERENCE = (112, 36209077)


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
