"""Refinement after the online pass: it drops entries, keeps every texel's promise, and changes no format."""
import functools
from pathlib import Path

import numpy as np
import pytest

from btfcore import colour
from btfcore import parameterization as param
from btfcore.codebooks import decode_at, decode_texels
from btfcore.errors import ConfigError
from btfcore.mlvq_format import quantize_mlvq, read_mlvq, write_mlvq
from compressor.metrics import energy_error
from compressor.vq import EncoderSettings, compress, thresholds_for
from test_encoder import _texel_ssim

Q = 0.85
WOOL = Path(__file__).parent / "data" / "regression_wool.mlvq"


@functools.lru_cache(maxsize=None)
def _pair(scheme):
    """Rendered wool, 4 x 4 texels (the decoded regression file: real structure, so the online pass leaves
    entries a refinement can merge), compressed online and with two refinement passes."""
    btf = decode_texels(read_mlvq(WOOL)).reshape(4, 4, *param.GRID_SHAPE, 3).astype(np.float32)
    a = compress(btf, EncoderSettings(scheme=scheme, quality=Q), backend="numpy", progress=False)
    b = compress(btf, EncoderSettings(scheme=scheme, quality=Q, refine=2), backend="numpy", progress=False)
    return btf, a, b


@pytest.mark.parametrize("scheme", [2, 4])
def test01_refinement_drops_entries_and_keeps_the_promise(scheme, tmp_path):
    """Scheme 4 refines the luminance books P3, P2, P1; scheme 2 the joint U3 and M (luminance and chroma
    promise) and P1."""
    btf, a, b = _pair(scheme)
    b.validate()
    r = b.metadata["refine"]
    merged = sum(v["merged"] for v in r["steps"].values())
    moved = sum(v["moved"] for v in r["steps"].values())
    assert merged > 0 and moved > 0, r["steps"]
    lum = lambda m: sum(n for k, n in m.codebook_sizes().items() if k.startswith("P"))  # noqa: E731
    assert lum(b) < lum(a)
    assert r["entries_before"] == a.codebook_sizes() and r["entries_after"] == b.codebook_sizes()
    # the promise, checked on the decoded tables with the reference SSIM (compressor.ssim) and energy error
    t = thresholds_for(Q)
    s, cerr, serr = _texel_ssim(btf, b)
    assert s.min() >= t[4] - 1e-6, s.min()
    assert cerr <= t["chroma"] + 1e-3
    assert serr.max() < 0.02                     # texel scales fitted again, 8 bits
    y0, _ = colour.rgb_to_lum_chroma(btf.reshape(16, -1, 3), "ycbcr-ratio")
    g = np.meshgrid(*[np.arange(n) for n in param.GRID_SHAPE], indexing="ij")
    y1, _ = decode_at(b, np.arange(16).reshape(-1, 1, 1, 1, 1), *g)
    assert np.abs(energy_error(y0, y1.reshape(16, -1))).max() <= t["energy"] + 2e-3
    if scheme == 4:  # only luminance books are refined: the chroma tables are the online pass's
        np.testing.assert_array_equal(b.chroma_points, a.chroma_points)
        np.testing.assert_array_equal(b.M[:, 1], a.M[:, 1])
        for lv in a.chroma:
            np.testing.assert_array_equal(b.chroma[lv].index, a.chroma[lv].index)
    # the same file format: what the file stores decodes to what the encoder holds
    np.testing.assert_allclose(decode_texels(quantize_mlvq(b)), decode_texels(b), rtol=1e-5, atol=1e-7)
    path = tmp_path / "refined.mlvq"
    write_mlvq(path, b)
    np.testing.assert_allclose(decode_texels(read_mlvq(path)), decode_texels(b), rtol=1e-5, atol=1e-7)


def test02_a_moved_level1_entry_is_the_mean_of_its_nodes():
    """Closed form of the Lloyd step on P1: an entry that moved holds the normalized mean of its nodes (each
    scaled to mean one), log-quantized, and the move kept every one of its nodes above the threshold."""
    from btfcore.quantize import entry_quantizer
    from compressor.ssim import vector_ssim
    from compressor.vq.refine import Refiner, node_entries

    btf, a, _ = _pair(4)
    y, _ = colour.rgb_to_lum_chroma(btf.reshape(16, -1, 3), "ycbcr-ratio")
    y = y.astype(np.float32)
    t = {int(k) if k.isdigit() else k: v for k, v in a.metadata["thresholds"].items()}
    from compressor.vq.refine import _copy
    from compressor.vq.score import NumpyScorer

    r = Refiner(_copy(a), y, t, NumpyScorer(), False)
    before = r.m.lum_values.copy()
    assert r.lloyd(1) > 0
    moved = np.nonzero(np.any(r.m.lum_values != before, axis=1))[0]
    ent = node_entries(a, 1)
    x = y.reshape(-1, param.LEVEL_DIMS[1])
    q = entry_quantizer(False)
    for e in moved[:20]:
        nodes = x[ent == e]
        mu = (nodes / nodes.mean(axis=1, keepdims=True)).mean(axis=0)
        np.testing.assert_allclose(r.m.lum_values[e], q.roundtrip(mu / mu.sum()), rtol=1e-5, atol=1e-7)
        s = vector_ssim(nodes, np.repeat(r.m.lum_values[e][None], len(nodes), 0))
        assert np.diag(s).min() >= t[1] - 1e-6


def test03_the_knob():
    s = EncoderSettings(refine=2)
    assert s.refine == 2 and s.key()["refine"] == 2
    assert "refine" not in EncoderSettings().key()   # files made before the knob keep their keys
    with pytest.raises(ConfigError, match="--refine"):
        EncoderSettings(refine=-1)


def test04_compress_refine_on_the_command_line(tmp_path, capsys):
    """`mlvq compress --refine 2` writes what the encoder builds with ``refine=2`` (the file's metadata says so)."""
    from btfcore.container import BTF, save_btf
    from compressor.cli import main

    btf, _, b = _pair(4)
    src = tmp_path / "wool.btfc"
    save_btf(src, BTF(data=btf, kind="resampled"))
    out = tmp_path / "o.mlvq"
    assert main(["compress", str(src), "-o", str(out), "--backend", "numpy", "--scheme", "4d", "--quality", str(Q),
                 "--refine", "2", "--quiet"]) == 0
    got = read_mlvq(out)
    assert got.metadata["refine"]["passes"] == 2
    assert got.codebook_sizes() == b.codebook_sizes()
    np.testing.assert_allclose(decode_texels(got), decode_texels(quantize_mlvq(b)), rtol=1e-5, atol=1e-7)
