"""Mip levels: the pyramid (btfcore.mip), its encoding against level 0's codebooks, and the file's mip section.

* The pyramid equals an independent numpy box filter (``reshape`` + ``mean``)
  for power-of-two sizes, and the wrapping rule written out for odd sizes.
* Splitting an encoder run over all levels gives back level 0 and the coarse
  levels' texel tables; decoding a coarse level with the numpy decoder
  reproduces its box-filtered tensor (exact codebooks), and the real encoder
  (``mlvq compress --mip``) stays within its quality of it.
* The ``.mlvq`` file: a mip section round-trips (format version 2), a file
  without one is still version 1, and malformed mip data is refused with a
  :class:`BTFFormatError` naming the file and the field.
"""
from __future__ import annotations

import struct

import numpy as np
import pytest

from btfcore import codebooks as cbk
from btfcore import mip
from btfcore import mlvq_format as mf
from compressor import mlvq_summary as summary
from btfcore import parameterization as param
from btfcore.errors import BTFFormatError
from mlvq_samples import assert_same_mlvq, join_file, split_file
from test_format import _refused  # the same refusal check as the base format's tests


def _tensor(h, w, seed=0):
    rng = np.random.default_rng(seed)
    return rng.random((h, w, *param.GRID_SHAPE, 3)).astype(np.float32)


def exact_with_mip(data, scheme=2, hdr=False):
    """Exact codebooks of level 0 and its whole pyramid (every coarse texel its own chain)."""
    stacked, sizes, pos = mip.stack(data)
    m_all = cbk.build_exact(stacked, 1, stacked.shape[0], scheme, hdr)
    return mip.split(m_all, sizes, pos)


# ------------------------------------------------------------------ the pyramid
def test01_sizes_and_order():
    assert mip.level_sizes(8, 8) == [(8, 8), (4, 4), (2, 2), (1, 1)]
    assert mip.level_sizes(3, 5) == [(3, 5), (2, 3), (1, 2), (1, 1)]
    assert mip.level_sizes(8, 8, levels=1) == [(8, 8), (4, 4)]
    sizes = mip.level_sizes(4, 4)
    order = mip.row_order(sizes)
    assert sorted(order) == sorted((lv, r) for lv, (h, _) in enumerate(sizes) for r in range(h))
    # A coarse row comes right after the second of its two fine rows.
    assert order[:3] == [(0, 0), (0, 1), (1, 0)] and order.index((2, 0)) == order.index((1, 1)) + 1
    pos = mip.positions(sizes)
    assert sorted(np.concatenate(pos).tolist()) == list(range(16 + 4 + 1))


def test02_pyramid_is_the_2x2_box_filter():
    data = _tensor(8, 4, seed=1)
    levels = mip.pyramid(data)
    assert [lv.shape[:2] for lv in levels] == [(4, 2), (2, 1), (1, 1)]
    want = data.astype(np.float64)
    for lv in levels[:2]:
        want = want.reshape(want.shape[0] // 2, 2, want.shape[1] // 2, 2, *want.shape[2:]).mean(axis=(1, 3))
        np.testing.assert_allclose(lv, want, rtol=1e-5, atol=1e-7)
    # 2 x 1 -> 1 x 1: the single column pairs with itself (wrapping), so it is the mean of the two rows.
    np.testing.assert_allclose(levels[2][0, 0], levels[1][:, 0].mean(axis=0), rtol=1e-5)
    # The mean of all level-0 texels is kept at every power-of-two level.
    np.testing.assert_allclose(levels[2][0, 0], data.mean(axis=(0, 1)), rtol=1e-4)


def test03_odd_sizes_wrap():
    data = _tensor(3, 3, seed=2)
    lv1 = mip.pyramid(data, levels=1)[0]
    assert lv1.shape[:2] == (2, 2)
    # Coarse (1, 1) averages fine rows 2 and 0 (wrapping) and columns 2 and 0.
    want = data[np.ix_([2, 0], [2, 0])].mean(axis=(0, 1))
    np.testing.assert_allclose(lv1[1, 1], want, rtol=1e-5)


def test04_split_gives_level_0_and_coarse_levels_that_decode_to_the_pyramid():
    data = _tensor(4, 4, seed=3)
    m = exact_with_mip(data)
    assert (m.height, m.width, [(L.height, L.width) for L in m.mip]) == (4, 4, [(2, 2), (1, 1)])
    np.testing.assert_allclose(cbk.decode_texels(m).reshape(data.shape), data, rtol=2e-5, atol=1e-6)
    levels = mip.pyramid(data)
    for L, want in zip(m.mip, levels):
        lvm = cbk.MLVQ(**{**m.__dict__, "height": L.height, "width": L.width, "texel_index": L.texel_index,
                          "texel_scale": L.texel_scale, "mip": []})
        np.testing.assert_allclose(cbk.decode_texels(lvm).reshape(want.shape), want, rtol=2e-4, atol=1e-6)


# ------------------------------------------------------------------ the file
def test05_round_trip_version_2_and_version_1_without_mip(tmp_path):
    m = exact_with_mip(_tensor(4, 4, seed=4))
    p = tmp_path / "mip.mlvq"
    sizes = mf.write_mlvq(p, m)
    blob = p.read_bytes()
    assert struct.unpack_from("<H", blob, 4)[0] == mf.MIP_VERSION and sizes["total"] == len(blob)
    back = mf.read_mlvq(p)
    q = mf.quantize_mlvq(m)
    assert_same_mlvq(back, q)
    assert len(back.mip) == 2
    for a, b in zip(back.mip, q.mip):
        assert (a.height, a.width) == (b.height, b.width)
        np.testing.assert_array_equal(a.texel_index, b.texel_index)
        np.testing.assert_array_equal(a.texel_scale, b.texel_scale)
    # Quantized once is quantized for good (the encoder can build caches from what the file holds).
    for a, b in zip(mf.quantize_mlvq(q).mip, q.mip):
        np.testing.assert_array_equal(a.texel_scale, b.texel_scale)
    d = summary.describe(p)
    assert d["format_version"] == 2 and d["mip"] == [[2, 2], [1, 1]] and d["mip_bytes"] > 0
    assert "mip levels: 2 (2 x 2, 1 x 1)" in summary.format_description(d)
    # Without the mip levels: version 1, the same bytes as before the mip section existed.
    m.mip = []
    p1 = tmp_path / "plain.mlvq"
    mf.write_mlvq(p1, m)
    assert struct.unpack_from("<H", p1.read_bytes(), 4)[0] == 1
    assert "mip" not in split_file(p1.read_bytes())[1] and mf.read_mlvq(p1).mip == []


def test06_checked_in_version_1_file_still_reads():
    from pathlib import Path

    m = mf.read_mlvq(Path(__file__).parent / "data" / "regression_wool.mlvq")
    assert m.mip == [] and m.n_texels == 16


def _mip_file(tmp_path):
    m = exact_with_mip(_tensor(4, 4, seed=5), scheme=3)
    p = tmp_path / "good.mlvq"
    mf.write_mlvq(p, m)
    return p.read_bytes()


def test07_malformed_mip_sections_are_refused_naming_file_and_field(tmp_path):
    blob = _mip_file(tmp_path)
    fields, h, body = split_file(blob)
    # A version-1 file may not carry a mip block, a version-2 file must.
    _refused(tmp_path, join_file((fields[0], 1, fields[2]), h, body), "header.mip", "version 1 with one")
    h2 = {k: v for k, v in h.items() if k != "mip"}
    _refused(tmp_path, join_file(fields, h2, body[:h["mip"]["sections"][0]["offset"]]), "header.mip",
             "version 2 without one")

    def change(fn):
        _, hh, bb = split_file(blob)
        bb = fn(hh, bb) or bb
        return join_file(fields, hh, bb)

    # Level sizes that are not halves of the level above.
    _refused(tmp_path, change(lambda hh, bb: hh["mip"].__setitem__("levels", [[2, 3], [1, 1]])),
             "header.mip.levels", "[2, 2]")
    _refused(tmp_path, change(lambda hh, bb: hh["mip"].__setitem__("levels", "many")), "header.mip.levels")
    # A wrong section count, name, count of values, alphabet, offset or byte size.
    _refused(tmp_path, change(lambda hh, bb: hh["mip"]["sections"][2].__setitem__("count", 7)),
             "section mip2.index.count")
    _refused(tmp_path, change(lambda hh, bb: hh["mip"]["sections"][0].__setitem__("alphabet", 10 ** 6)),
             "section mip1.index.alphabet")
    _refused(tmp_path, change(lambda hh, bb: hh["mip"]["sections"][1].__setitem__("name", "texels.scale")),
             "header.mip.sections", "mip1.scale")
    _refused(tmp_path, change(lambda hh, bb: hh["mip"]["sections"][1].__setitem__("bytes", -1)),
             "bytes", "integer")
    _refused(tmp_path, change(lambda hh, bb: hh["mip"].__setitem__("quantizer", {"kind": "linear"})),
             "header.mip.quantizer")
    _refused(tmp_path, change(lambda hh, bb: hh["mip"].__setitem__("sections", hh["mip"]["sections"][:2])),
             "file size")
    # A flipped byte in a mip payload: its checksum.
    last = h["mip"]["sections"][-1]
    flipped = bytearray(blob)
    flipped[len(blob) - last["bytes"]] ^= 0x55
    _refused(tmp_path, bytes(flipped), "section mip2.scale.crc32")


def test08_out_of_range_mip_index_behind_a_valid_checksum_is_refused(tmp_path):
    import zlib

    from btfcore import huffman as hc

    m = exact_with_mip(_tensor(4, 4, seed=6))
    p = tmp_path / "m.mlvq"
    mf.write_mlvq(p, m, huffman=False)
    fields, h, body = split_file(p.read_bytes())
    s = h["mip"]["sections"][0]
    alphabet = s["alphabet"]
    # Re-encode the stream with an alphabet one larger, holding the index `alphabet`.
    values = np.array([alphabet] + [0] * (s["count"] - 1))
    plan = hc.plan(values, alphabet + 1, delta=False)
    plan.mode = hc.FIXED
    data = hc.encode_stream(values, alphabet + 1, plan)
    if len(data) != s["bytes"]:
        pytest.skip("index width changed; covered by the fixed-width bound")
    start = s["offset"]
    body = body[:start] + data + body[start + s["bytes"]:]
    s["crc32"] = zlib.crc32(data)
    _refused(tmp_path, join_file(fields, h, body), "mip1", str(alphabet))


def test09_writer_refuses_inconsistent_mip_levels(tmp_path):
    m = exact_with_mip(_tensor(4, 4, seed=7))
    m.mip[0].texel_index = m.mip[0].texel_index[:3]
    with pytest.raises(BTFFormatError, match="mip level 1.texel_index"):
        mf.write_mlvq(tmp_path / "x.mlvq", m)
    m = exact_with_mip(_tensor(4, 4, seed=7))
    m.mip[1].texel_scale = np.array([np.nan], np.float32)
    with pytest.raises(BTFFormatError, match="mip level 2.texel_scale"):
        mip.validate(m)
    m = exact_with_mip(_tensor(4, 4, seed=7))
    m.mip = [m.mip[1]]
    with pytest.raises(BTFFormatError, match="mip level 1.size"):
        mip.validate(m)


def test09b_mip_texel_tables_pass_the_value_bounds_of_check_bounds(tmp_path):
    """A version-2 file's mip tables are bounded like level 0's (issue 18's ``check_bounds``, docs/format.md)."""
    from mitsuba_btf.tables import MLVQTables

    # In memory: a coarse texel scale beyond TEXEL_SCALE_MAX (or NaN, or negative) is refused by the
    # bounds check itself, by the writer and by the plugin's tables, naming the mip section.
    for bad in (2.0 * mf.TEXEL_SCALE_MAX, np.nan, -1.0):
        m = exact_with_mip(_tensor(4, 4, seed=8))
        m.mip[0].texel_scale = m.mip[0].texel_scale.copy()
        m.mip[0].texel_scale[2] = bad
        for check in (mf.check_bounds, mf.check_mlvq, lambda mm, path: MLVQTables(mm, path)):
            with pytest.raises(BTFFormatError, match="mip1.scale|mip level 1.texel_scale") as e:
                check(m, "mem.mlvq")
            assert "mem.mlvq" in str(e.value)
        with pytest.raises(BTFFormatError, match="mip1.scale|mip level 1.texel_scale"):
            mf.write_mlvq(tmp_path / "never.mlvq", m)
        assert not (tmp_path / "never.mlvq").exists()
    # At the bound itself it passes.
    m = exact_with_mip(_tensor(4, 4, seed=8))
    m.mip[1].texel_scale = np.array([mf.TEXEL_SCALE_MAX], np.float32)
    mf.check_mlvq(m, "mem.mlvq")
    # In a file: a mip quantizer whose range exceeds the bound is refused before any code is decoded,
    # so every decoded coarse scale lies in [lo, hi] within the bound.
    blob = _mip_file(tmp_path)
    fields, h, body = split_file(blob)
    h["mip"]["quantizer"]["hi"] = 4.0 * mf.TEXEL_SCALE_MAX
    _refused(tmp_path, join_file(fields, h, body), "header.mip.quantizer")
    # And what a valid file's mip tables decode to passes check_bounds (the reader ran it on them).
    back = mf.read_mlvq(tmp_path / "good.mlvq")
    assert back.mip and all(float(L.texel_scale.max()) <= mf.TEXEL_SCALE_MAX for L in back.mip)


# ------------------------------------------------------------------ the real encoder, through the CLI
def test10_mlvq_compress_mip_end_to_end(tmp_path, capsys):
    """``mlvq compress --mip`` on a 4 x 4 rendered-like material: the coarse levels decode close to
    the box-filtered tensor, and the file states its mip levels."""
    from btf_fixtures import synthetic_btf
    from compressor.cli import main
    from btfcore.container import BTF, save_btf

    data = synthetic_btf(4, 4, seed=3)
    src = tmp_path / "s.btfc"
    save_btf(src, BTF(data=data, kind="resampled"))
    out = tmp_path / "s.mlvq"
    assert main(["compress", str(src), "-o", str(out), "--backend", "numpy", "--mip", "--quality", "0.9"]) == 0
    assert "2 mip levels" in capsys.readouterr().out
    m = mf.read_mlvq(out)
    assert [(L.height, L.width) for L in m.mip] == [(2, 2), (1, 1)]
    assert m.metadata["mip_levels"] == 2
    # Sharing one codebook set keeps the encoder's promise at every level: each texel of each level
    # decodes with vector SSIM >= q against its box-filtered tensor (the same bound a level compressed
    # alone has; a mean absolute error is not what the encoder bounds, so it is only checked loosely).
    from btfcore import colour
    from compressor.ssim import vector_ssim

    ref = np.asarray(data, np.float32)
    for L, want in zip([None] + m.mip, [ref] + mip.pyramid(ref)):
        lvm = m if L is None else cbk.MLVQ(**{**m.__dict__, "height": L.height, "width": L.width,
                                              "texel_index": L.texel_index, "texel_scale": L.texel_scale,
                                              "mip": []})
        got = cbk.decode_texels(lvm).reshape(want.shape)
        n = want.shape[0] * want.shape[1]
        y0, _ = colour.rgb_to_lum_chroma(want.reshape(n, -1, 3), m.colour_model)
        y1, _ = colour.rgb_to_lum_chroma(got.reshape(n, -1, 3), m.colour_model)
        s = np.array([vector_ssim(y0[i:i + 1], y1[i:i + 1])[0, 0] for i in range(n)])
        assert s.min() >= 0.9 - 1e-4, (want.shape, s.min())
        assert float(np.abs(got - want).mean() / np.abs(want).mean()) < 0.25
    assert "mip levels: 2" in summary.format_description(summary.describe(out))
