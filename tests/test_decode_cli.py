"""`mlvq decode`: the written container equals the numpy decoder of the file, texel for texel."""
from __future__ import annotations

import numpy as np
import pytest

from btfcore import codebooks as cbk
from btfcore import mlvq_format as mf
from btfcore import parameterization as param
from compressor.cli import main
from btfcore.container import GRID_NAME, open_btf
from mlvq_samples import random_mlvq


@pytest.mark.parametrize("scheme, hdr", [(1, False), (2, True), (4, False)])
def test01_decode_equals_decode_texels(tmp_path, scheme, hdr, capsys):
    m = random_mlvq(20 + scheme, scheme, hdr, height=3, width=5)
    src, out = tmp_path / "m.mlvq", tmp_path / "out.btfc"
    mf.write_mlvq(src, m)
    # --chunk 4 does not divide 15 texels: the last, partial chunk is exercised too
    assert main(["decode", str(src), "-o", str(out), "--chunk", "4"]) == 0
    btf = open_btf(out)
    assert btf.kind == "resampled" and btf.hdr is hdr and btf.data.dtype == np.float32
    assert btf.data.shape == (3, 5, *param.GRID_SHAPE, 3)
    # independent expectation: the reference decoder on the codebooks the file holds
    want = cbk.decode_texels(mf.quantize_mlvq(m)).reshape(btf.data.shape)
    np.testing.assert_array_equal(np.asarray(btf.data), want)
    assert btf.metadata["decoded_from"] == str(src) and btf.metadata["scheme"] == scheme
    assert "texel" in capsys.readouterr().err  # the tqdm bar reports texels


def test02_decode_float16_and_exact_data(tmp_path):
    rng = np.random.default_rng(0)
    rgb = rng.random((2, 16, 7, 11, 11, 3)).astype(np.float32)
    m = cbk.build_exact(rgb, 1, 2, 2)
    src, out = tmp_path / "m.mlvq", tmp_path / "out.btfc"
    mf.write_mlvq(src, m)
    assert main(["decode", str(src), "-o", str(out), "--dtype", "float16", "-q"]) == 0
    btf = open_btf(out)
    assert btf.data.dtype == np.float16
    got = np.asarray(btf.data, dtype=np.float32).reshape(rgb.shape)
    # 8-bit log scales over 5 levels (1.8 % each) and float16: near the source data
    assert np.abs(got - rgb).max() < 0.1 * rgb.max()
    assert GRID_NAME in out.read_bytes()[:4096].decode("latin-1")


def test03_decode_missing_file(tmp_path, capsys):
    rc = main(["decode", str(tmp_path / "nope.mlvq"), "-o", str(tmp_path / "o.btfc")])
    assert rc == 2 and "nope.mlvq" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


def test04_failed_decode_leaves_no_file(tmp_path):
    """A decode that dies after some chunks were written leaves neither the target nor a temporary file."""
    from compressor.commands.decode import decode_to_btfc

    m = random_mlvq(5, 3, False, height=4, width=4)
    m.texel_index = m.texel_index.copy()
    m.texel_index[-1] = 10 ** 6          # unvalidated in-memory codebooks: the last chunk cannot decode
    out = tmp_path / "out.btfc"
    with pytest.raises(IndexError):
        decode_to_btfc(m, out, chunk=4, progress=False)
    assert list(tmp_path.iterdir()) == []


def test05_info_into_a_closed_pipe_is_quiet():
    """``mlvq info f.mlvq | head -1``: a reader that goes away stops the output without a traceback."""
    import os
    import subprocess
    import sys

    src = os.path.join(os.path.dirname(__file__), "data", "regression_wool.mlvq")
    r, w = os.pipe()
    os.close(r)  # nobody reads: the first write fails with EPIPE
    proc = subprocess.run([sys.executable, "-m", "compressor.cli", "info", src], stdout=w, stderr=subprocess.PIPE,
                          timeout=120)
    os.close(w)
    assert proc.returncode == 141, proc.stderr
    assert b"Traceback" not in proc.stderr and b"Exception ignored" not in proc.stderr
