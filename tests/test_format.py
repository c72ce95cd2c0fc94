"""The .mlvq format: lossless round trips w.r.t. the quantized codebooks, and every corruption refused."""
from __future__ import annotations

import os
import struct

import numpy as np
import pytest

from btfcore import codebooks as cbk
from btfcore import huffman
from btfcore import mlvq_format as mf
from compressor import mlvq_summary as summary
from btfcore.container import GRID_NAME
from btfcore.errors import BTFFormatError
from btfcore.quantize import entry_quantizer
from mlvq_samples import assert_same_mlvq, join_file, patch_section, random_mlvq, section_bytes, split_file

SCHEMES = (1, 2, 3, 4)


def _exact(scheme, hdr, seed=0):
    rng = np.random.default_rng(seed)
    rgb = rng.random((2 * 2, 16, 7, 11, 11, 3)).astype(np.float32) * (20.0 if hdr else 1.0)
    m = cbk.build_exact(rgb, 2, 2, scheme, hdr)
    m.metadata["quality"] = 1.0
    return rgb, m


# ------------------------------------------------------------------ round trips
@pytest.mark.parametrize("hdr", [False, True], ids=["ldr", "hdr"])
@pytest.mark.parametrize("scheme", SCHEMES)
def test01_exact_round_trip(tmp_path, scheme, hdr):
    rgb, m = _exact(scheme, hdr)
    p = tmp_path / "m.mlvq"
    sizes = mf.write_mlvq(p, m)
    assert sizes["total"] == p.stat().st_size
    back = mf.read_mlvq(p)
    assert_same_mlvq(back, mf.quantize_mlvq(m))
    # The quantized file still reconstructs the tensor: 8-bit log scales (LDR) chain 5 factors of
    # at most 1.8 % each; float16 chroma adds ~0.1 %.  An independent bound on the data itself.
    dec = cbk.decode_texels(back).reshape(rgb.shape)
    rel = np.abs(dec - rgb).max() / rgb.max()
    assert rel < (0.12 if not hdr else 0.01), rel


@pytest.mark.parametrize("hdr", [False, True], ids=["ldr", "hdr"])
@pytest.mark.parametrize("scheme", SCHEMES)
@pytest.mark.parametrize("use_huffman", [True, False], ids=["hc", "fixed"])
def test02_shared_round_trip(tmp_path, scheme, hdr, use_huffman):
    m = random_mlvq(10 * scheme + hdr, scheme, hdr, max_entries=40)
    p = tmp_path / "m.mlvq"
    mf.write_mlvq(p, m, huffman=use_huffman)
    back = mf.read_mlvq(p)
    assert_same_mlvq(back, mf.quantize_mlvq(m))
    np.testing.assert_array_equal(cbk.decode_texels(back), cbk.decode_texels(mf.quantize_mlvq(m)))
    modes = {s["mode"] for s in split_file(p.read_bytes())[1]["sections"] if s["encoding"] == "index"}
    assert modes == ({"fixed", "huffman"} if use_huffman else {"fixed"})


def test03_quantize_idempotent_and_close():
    m = random_mlvq(3, 2, False, max_entries=30)
    q = mf.quantize_mlvq(m)
    assert_same_mlvq(mf.quantize_mlvq(q), q)
    # 8-bit log quantizer over [1e-4, 1]: 254 steps of ratio 1e4**(1/254), so a kept value is off by at
    # most half a step in the log, a relative error <= 1e4**(1/508) - 1 (1.8 %)
    bound = (1e4) ** (1 / 508) - 1
    s, sq = m.lum[2].scale, q.lum[2].scale
    kept = s >= entry_quantizer(False).lo
    assert np.all(np.abs(sq[kept] / s[kept] - 1) <= bound + 1e-6)
    assert np.all(sq[s == 0] == 0)


def test04_huffman_smaller_than_fixed(tmp_path):
    m = random_mlvq(5, 3, False, height=16, width=16, max_entries=200)
    a, b = tmp_path / "hc.mlvq", tmp_path / "fixed.mlvq"
    sa, sb = mf.write_mlvq(a, m), mf.write_mlvq(b, m, huffman=False)
    assert sa["total"] < sb["total"]
    for name in sa:
        if name.endswith(".index") or name.startswith("M."):
            assert sa[name] <= sb[name], name


def test05_write_is_atomic_and_refuses_nan(tmp_path):
    m = random_mlvq(1, 2, False)
    p = tmp_path / "m.mlvq"
    mf.write_mlvq(p, m)
    before = p.read_bytes()
    m.lum[2].scale[0, 0] = np.nan
    with pytest.raises(ValueError, match="P2.scale"):
        mf.write_mlvq(p, m)
    assert p.read_bytes() == before
    assert sorted(x.name for x in tmp_path.iterdir()) == ["m.mlvq"]


def test06_describe(tmp_path):
    m = random_mlvq(2, 4, True, max_entries=20)
    p = tmp_path / "m.mlvq"
    written = mf.write_mlvq(p, m)
    d = summary.describe(p)
    assert d["scheme"] == 4 and d["hdr"] is True and d["colour_model"] == "luv-ratio"
    assert d["texels"] == [3, 4] and d["quality"] == 0.9
    assert d["codebooks"] == {k: v for k, v in m.codebook_sizes().items() if k != "texels"}
    assert {k: v["bytes"] for k, v in d["sections"].items()} == {
        k: v for k, v in written.items() if k not in ("prefix+header", "total")}
    assert d["file_bytes"] == written["total"]
    s = d["sizes"]
    assert s["raw_bytes"] == int(12 * 81 * 81 * 3 * 1.5)
    assert s["hc_bytes"] <= s["cr4_bytes"] < s["cr1_bytes"]
    text = summary.format_description(d)
    assert str(p) in text and "C.R.4" in text and "HC" in text and "luv-ratio" in text


# ------------------------------------------------------------------ corruption
@pytest.fixture
def good(tmp_path):
    m = random_mlvq(7, 2, False, max_entries=30)
    p = tmp_path / "good.mlvq"
    mf.write_mlvq(p, m)
    return p, p.read_bytes()


def _refused(tmp_path, blob, *words):
    bad = tmp_path / "bad.mlvq"
    bad.write_bytes(blob)
    with pytest.raises(BTFFormatError) as e:
        mf.read_mlvq(bad)
    msg = str(e.value)
    assert str(bad) in msg
    for w in words:
        assert w in msg, (w, msg)
    return msg


def _header_edit(blob, edit):
    fields, h, body = split_file(blob)
    edit(h)
    return join_file(fields, h, body)


def test10_truncated(tmp_path, good):
    _, blob = good
    for n in (0, 3, 15, 40, len(blob) // 2, len(blob) - 1):
        _refused(tmp_path, blob[:n])
    _refused(tmp_path, blob[:len(blob) - 1], "file size")


def test11_trailing_bytes(tmp_path, good):
    _refused(tmp_path, good[1] + b"\0", "file size")


def test12_bad_magic(tmp_path, good):
    _refused(tmp_path, b"MLVX" + good[1][4:], "magic")


def test13_unknown_version_names_version_and_parameterization(tmp_path, good):
    blob = good[1]
    msg = _refused(tmp_path, blob[:4] + struct.pack("<H", 7) + blob[6:], "version 7", GRID_NAME, "version 1")
    assert msg.count(GRID_NAME) == 2  # what the reader understands and what the file says


def test14_unknown_parameterization(tmp_path, good):
    blob = _header_edit(good[1], lambda h: h.update(parameterization="utia-6x6"))
    _refused(tmp_path, blob, "parameterization", "utia-6x6", GRID_NAME, "version 1")


def test15_header_checksum(tmp_path, good):
    blob = bytearray(good[1])
    blob[20] ^= 0x01
    _refused(tmp_path, bytes(blob), "header checksum")


def test16_section_checksum(tmp_path, good):
    blob = bytearray(good[1])
    blob[-3] ^= 0x40
    _refused(tmp_path, bytes(blob), "crc32", "C0.points")


@pytest.mark.parametrize("edit, words", [
    (lambda h: h["codebooks"].update(P1=h["codebooks"]["P1"] + 1), ("P2.index.alphabet", "(child codebook size)")),
    (lambda h: h["codebooks"].update(M=10 ** 12), ("1000000000000",)),
    (lambda h: h["sections"][3].update(bytes=h["sections"][3]["bytes"] + 1), ()),
    (lambda h: h["sections"][1].update(offset=5), ("offset",)),
    (lambda h: h.update(height=-1), ("height",)),
    (lambda h: h.update(scheme=5), ("scheme",)),
    (lambda h: h.update(scheme=3), ()),
    (lambda h: h.update(colour_model="xyz"), ("colour_model",)),
    (lambda h: h.update(hdr=True), ()),
    (lambda h: h["sections"].pop(), ("sections",)),
    (lambda h: h.pop("codebooks"), ("codebooks",)),
    (lambda h: h.update(metadata=[1]), ("metadata",)),
], ids=["P1-size", "huge-M", "section-bytes", "offset", "height", "scheme5", "scheme3", "colour", "hdr",
        "missing-section", "no-codebooks", "metadata"])
def test17_header_size_mismatch(tmp_path, good, edit, words):
    _refused(tmp_path, _header_edit(good[1], edit), *words)


def test18_out_of_range_index(tmp_path):
    m = random_mlvq(11, 1, False, max_entries=5)
    m.lum_values = np.full((5, 11), 1 / 11, dtype=np.float32)   # P1 has 5 entries: 3-bit indices
    m.M[:, 0] = 4
    p = tmp_path / "m.mlvq"
    mf.write_mlvq(p, m, huffman=False)
    blob = p.read_bytes()
    n = m.M.shape[0]
    evil = bytes([huffman.FIXED]) + huffman.pack_bits(np.full(n, 7), 3)   # index 7 >= 5, CRC re-signed
    assert len(evil) == len(section_bytes(blob, "M.lum"))
    _refused(tmp_path, patch_section(blob, "M.lum", evil), "M.lum", "below 5", "index 7")


def test19_nan_scale_range_and_chroma(tmp_path, good):
    blob = good[1]
    _refused(tmp_path, _header_edit(blob, lambda h: h["quantizers"]["texel"].update(lo=float("nan"))),
             "quantizers.texel")
    _refused(tmp_path, _header_edit(blob, lambda h: h["quantizers"]["texel"].update(lo=-1.0)), "quantizers.texel")
    _refused(tmp_path, _header_edit(blob, lambda h: h["quantizers"]["entry"].update(bits=16)), "bits")
    pts = bytearray(section_bytes(blob, "C0.points"))
    pts[0:2] = np.array([np.nan], dtype="<f2").tobytes()
    _refused(tmp_path, patch_section(blob, "C0.points", bytes(pts)), "C0.points", "finite")


def test20_corrupt_huffman_stream(tmp_path):
    m = random_mlvq(4, 4, False, height=8, width=8, max_entries=60)
    p = tmp_path / "m.mlvq"
    mf.write_mlvq(p, m)
    blob = p.read_bytes()
    _, h, _ = split_file(blob)
    name = next(s["name"] for s in h["sections"] if s.get("mode") == "huffman")
    sec = bytearray(section_bytes(blob, name))
    sec[2] = 99   # tree mode
    _refused(tmp_path, patch_section(blob, name, bytes(sec)), name)
    sec = section_bytes(blob, name)
    _refused(tmp_path, patch_section(blob, name, sec[:-1]), name)


def test21_cli_decode_reports_error(tmp_path, good, capsys):
    from compressor.cli import main

    bad = tmp_path / "bad.mlvq"
    bad.write_bytes(good[1][:30])
    rc = main(["decode", str(bad), "-o", str(tmp_path / "out.btfc")])
    err = capsys.readouterr().err
    assert rc == 2 and err.startswith("mlvq: error: ") and str(bad) in err and "Traceback" not in err
    assert not (tmp_path / "out.btfc").exists()


@pytest.mark.parametrize("what", ["version", "parameterization"])
def test22_plugin_refuses_unknown_version_or_parameterization(tmp_path, good, what):
    """Issue 6 item 6: the `btf` plugin loads through read_mlvq and names both version and parameterization."""
    mi = pytest.importorskip("mitsuba")
    mi.set_variant("scalar_rgb")
    import mitsuba_btf  # noqa: F401  (registers `btf`)

    blob = good[1]
    if what == "version":
        blob = blob[:4] + struct.pack("<H", 9) + blob[6:]
    else:
        blob = _header_edit(blob, lambda h: h.update(parameterization="ubo2014-151x151"))
    bad = tmp_path / "bad.mlvq"
    bad.write_bytes(blob)
    with pytest.raises(Exception) as e:
        mi.load_dict({"type": "btf", "filename": str(bad)})
    msg = str(e.value)
    assert str(bad) in msg and GRID_NAME in msg and "version 1" in msg
    assert ("version 9" if what == "version" else "ubo2014-151x151") in msg


def test23_numpy_metadata(tmp_path):
    m = random_mlvq(8, 1, False)
    m.metadata.update(time_s=np.float64(1.5), n=np.int64(3), thresholds=np.array([0.9, 0.8]))
    p = tmp_path / "m.mlvq"
    mf.write_mlvq(p, m)
    assert mf.read_mlvq(p).metadata == {**m.metadata, "time_s": 1.5, "n": 3, "thresholds": [0.9, 0.8]}


def test24_writer_refuses_bad_shapes(tmp_path):
    m = random_mlvq(9, 3, False)
    m.upper[4].scale = m.upper[4].scale[:, :-1]
    with pytest.raises(ValueError, match=r"upper\[4\].scale"):
        mf.write_mlvq(tmp_path / "m.mlvq", m)
    m = random_mlvq(9, 3, False)
    m.texel_scale = m.texel_scale[:-1]
    with pytest.raises(ValueError, match="texel_scale"):
        mf.write_mlvq(tmp_path / "m.mlvq", m)
    assert list(tmp_path.iterdir()) == []


def test25_reader_needs_no_opencl(tmp_path, good):
    """The plugin's reader path never imports pyopencl (a fresh interpreter, so other tests cannot mask it)."""
    import subprocess
    import sys

    code = ("import sys; from btfcore import mlvq_format as mf; from compressor import mlvq_summary as summary; "
            "mf.read_mlvq(sys.argv[1]); summary.describe(sys.argv[1]); print('pyopencl' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code, str(good[0])], capture_output=True, text=True,
                         cwd=os.path.dirname(os.path.dirname(os.path.abspath(__file__))), check=True)
    assert out.stdout.strip().splitlines()[-1] == "False"
