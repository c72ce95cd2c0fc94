"""Size accounting (raw, C.R.1, C.R.4, HC) against hand-computed figures: the worked example of docs/format.md."""
from __future__ import annotations

import numpy as np
import pytest

from btfcore import mlvq_format as mf
from compressor import mlvq_summary as summary
from btfcore.codebooks import MLVQ, Level
from btfcore.sizes import raw_bytes, size_report
from mlvq_samples import split_file


def _example(hdr: bool) -> MLVQ:
    """Scheme 2, 2 x 2 texels; codebooks P1 5, P2 3, C0 6, C1 4, C2 3, M 2, U3 3, U4 2 (docs/format.md)."""
    rng = np.random.default_rng(0)

    def lvl(n, dim, child, scaled=True):
        idx = (np.arange(n * dim) % child).astype(np.uint32).reshape(n, dim)
        return Level(idx, rng.dirichlet(np.ones(dim), n).astype(np.float32) if scaled else None)

    return MLVQ(scheme=2, hdr=hdr, colour_model="luv-ratio" if hdr else "ycbcr-ratio", height=2, width=2,
                texel_index=np.array([0, 1, 1, 0], np.uint32), texel_scale=np.array([1, 2, 3, 4], np.float32),
                lum_values=rng.dirichlet(np.ones(11), 5).astype(np.float32), lum={2: lvl(3, 11, 5)},
                chroma_points=rng.random((6, 2)).astype(np.float32),
                chroma={1: lvl(4, 11, 6, False), 2: lvl(3, 11, 4, False)},
                M=np.array([[0, 1], [2, 2]], np.uint32), upper={3: lvl(3, 7, 2), 4: lvl(2, 16, 3)})


# (count, C.R.1 bytes, C.R.4 bytes LDR, C.R.4 bytes HDR), worked out by hand in docs/format.md
EXPECTED = {
    "texels.index": (4, 16, 1, 1),      # 4 x 1 bit (U4 has 2 entries)
    "texels.scale": (4, 16, 4, 8),
    "U4.index": (32, 128, 8, 8),        # 2 x 16 x 2 bits (U3 has 3)
    "U4.scale": (32, 128, 32, 64),
    "U3.index": (21, 84, 3, 3),         # 3 x 7 x 1 bit (M has 2) = 21 bits
    "U3.scale": (21, 84, 21, 42),
    "M.lum": (2, 8, 1, 1),              # 2 x 2 bits (P2 has 3)
    "M.chroma": (2, 8, 1, 1),           # 2 x 2 bits (C2 has 3)
    "P2.index": (33, 132, 13, 13),      # 3 x 11 x 3 bits (P1 has 5) = 99 bits
    "P2.scale": (33, 132, 33, 66),
    "P1.values": (55, 220, 55, 110),
    "C2.index": (33, 132, 9, 9),        # 3 x 11 x 2 bits (C1 has 4) = 66 bits
    "C1.index": (44, 176, 17, 17),      # 4 x 11 x 3 bits (C0 has 6) = 132 bits
    "C0.points": (12, 48, 24, 24),      # 6 x 2 float16
}


@pytest.mark.parametrize("hdr", [False, True], ids=["ldr", "hdr"])
def test01_worked_example(hdr):
    rep = size_report(_example(hdr))
    col = 3 if hdr else 2
    assert set(rep["streams"]) == set(EXPECTED)
    for name, row in EXPECTED.items():
        s = rep["streams"][name]
        assert (s["count"], s["cr1"], s["cr4"]) == (row[0], row[1], row[col]), name
    assert rep["cr1_bytes"] == 1312
    assert rep["cr4_bytes"] == (367 if hdr else 222)
    assert rep["raw_bytes"] == (118098 if hdr else 78732)     # 4 x 81 x 81 x 3 (x 1.5 for HDR)
    assert rep["cr4"] == pytest.approx(rep["raw_bytes"] / rep["cr4_bytes"])
    # streams this short never pay for a Huffman tree: HC keeps every fixed-width stream
    assert rep["hc_bytes"] == rep["cr4_bytes"]


def test02_raw():
    assert raw_bytes(256 * 256, False) == 256 * 256 * 19683
    assert raw_bytes(256 * 256, True) == 256 * 256 * 19683 * 3 // 2


def test03_hc_matches_file_and_entropy(tmp_path):
    m = _example(False)
    m.height, m.width = 64, 64
    rng = np.random.default_rng(1)
    m.texel_index = (rng.random(64 * 64) < 0.05).astype(np.uint32)   # p(1) = 0.05
    m.texel_scale = rng.random(64 * 64).astype(np.float32)
    rep = size_report(m)
    s = rep["streams"]["texels.index"]
    assert s["cr4"] == 512   # 4096 x 1 bit
    # binary alphabet: Huffman cannot go below one bit per symbol, so fixed width wins
    assert s["hc"] == s["cr4"]
    # a 7-symbol skewed stream (3-bit fixed): Huffman codes it below 3 bits, above the entropy
    m.upper[4] = Level(np.zeros((7, 16), np.uint32), m.upper[4].scale[[0, 1, 0, 1, 0, 1, 0]])
    m.texel_index = np.minimum(rng.geometric(0.5, 64 * 64) - 1, 6).astype(np.uint32)
    rep = size_report(m)
    s = rep["streams"]["texels.index"]
    p = np.bincount(m.texel_index, minlength=7) / m.texel_index.size
    entropy_bytes = -(p[p > 0] * np.log2(p[p > 0])).sum() * m.texel_index.size / 8
    assert entropy_bytes < s["hc"] < s["cr4"] == 4096 * 3 // 8
    path = tmp_path / "m.mlvq"
    mf.write_mlvq(path, m, context=False)  # the Huffman modes this accounting plans
    secs = {x["name"]: x for x in split_file(path.read_bytes())[1]["sections"]}
    assert secs["texels.index"]["mode"] == "huffman" and secs["texels.index"]["bytes"] == 1 + s["hc"]
    assert summary.describe(path)["sizes"] == rep


def test04_stored_takes_differences_where_smaller(tmp_path):
    """Consecutive indices: the paper's HC is the fixed width, "stored" the Huffman code of the differences."""
    m = _example(False)
    m.height, m.width = 64, 64
    n = 1024                                           # U4 entries: 10-bit indices
    m.upper[4] = Level(np.zeros((n, 16), np.uint32), np.full((n, 16), 1 / 16, np.float32))
    m.texel_index = (np.arange(64 * 64) % n).astype(np.uint32)   # every entry 4 times, in a row
    m.texel_scale = np.ones(64 * 64, np.float32)
    s = size_report(m)["streams"]["texels.index"]
    # values: all 1024 symbols equally often, Huffman cannot beat 10 bits, so HC is fixed width
    assert s["cr4"] == s["hc"] == 4096 * 10 // 8
    # differences: one 0 (the first index) and 4095 ones, one bit each; by hand:
    # 12 bytes of fields + sparse tree (4 + 2 x 10 bits + 2 x 5 bits, each part padded) = 9
    # + 3 sync offsets (4 chunks of 1024) x 4 = 12 + 4096 bits = 512
    assert s["stored"] == 12 + 9 + 12 + 512
    path = tmp_path / "d.mlvq"
    mf.write_mlvq(path, m, context=False)
    secs = {x["name"]: x for x in split_file(path.read_bytes())[1]["sections"]}
    assert secs["texels.index"]["mode"] == "delta-huffman" and secs["texels.index"]["bytes"] == 1 + s["stored"]
    np.testing.assert_array_equal(mf.read_mlvq(path).texel_index, m.texel_index)
    rep = summary.describe(path)["sizes"]
    assert rep["streams"]["texels.index"] == s and rep["stored_bytes"] < rep["hc_bytes"]
    # the paper's modes only: the file holds the HC stream
    mf.write_mlvq(path, m, delta=False, context=False)
    assert summary.describe(path)["sizes"]["stored_bytes"] == rep["hc_bytes"]
    # context coded (asked for): mostly "next" tokens, far below half a bit each, so the stream sits at
    # mode 3's floor of one byte per 16 indices (btfcore.context_coding.SYMBOLS_PER_BYTE), padded
    mf.write_mlvq(path, m, context=True)
    secs = {x["name"]: x for x in split_file(path.read_bytes())[1]["sections"]}
    assert secs["texels.index"]["mode"] == "context" and secs["texels.index"]["bytes"] == 4096 // 16
    np.testing.assert_array_equal(mf.read_mlvq(path).texel_index, m.texel_index)
