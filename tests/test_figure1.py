"""tools/figure1.py: the Figure-1 renders, written as PNGs, cached so another compressed file re-renders only its side.

Tiny renders (24 px, 2 spp) of the stored 4 x 4 texel regression material:
the uncompressed side is its own decode (``mlvq decode``), so the pair
must agree closely (the plugin interpolates the same values; at 2 spp the
bound is loose).
"""
from __future__ import annotations

import importlib.util
import os
import shutil
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from btfcore.llvm import configure as _wire_llvm  # noqa: E402
_wire_llvm()  # Dr.Jit's libLLVM before anything imports drjit
from compressor.cli import main as mlvq

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "tests" / "data"


def _tool():
    spec = importlib.util.spec_from_file_location("figure1", ROOT / "tools" / "figure1.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("fig1")
    src = d / "wool.mlvq"
    shutil.copy(DATA / "regression_wool.mlvq", src)
    ref = d / "wool.resampled.btfc"
    assert mlvq(["decode", str(src), "-o", str(ref), "-q"]) == 0
    return d, ref, src


def test01_writes_pairs_and_reuses_the_uncompressed_renders(files, capsys):
    d, ref, src = files
    tool = _tool()
    out, cache = d / "out", d / "cache"
    args = ["--input", str(ref), "--mlvq", str(src), "-o", str(out), "--resolution", "24", "--spp", "2",
            "--cache", str(cache)]
    assert tool.main(args) == 0
    text = capsys.readouterr().out
    names = sorted(p.name for p in out.glob("*.png"))
    assert names == sorted(["figure1.png"] + [f"{s}-{l}-{w}.png" for s in ("bunny", "sphere")
                                              for l in ("envmap", "point") for w in ("uncompressed", "compressed")])
    img = np.asarray(Image.open(out / "sphere-point-compressed.png"))
    assert img.shape == (24, 24, 3) and img.max() > 0
    assert "wall time:" in text and "| mean |" in text
    renders = set(os.listdir(cache / "renders"))
    assert len(renders) == 8
    # Another compressed file (a copy: another identity): only its 4 renders are new.
    other = d / "other.mlvq"
    shutil.copy(src, other)
    assert tool.main(args[:2] + ["--mlvq", str(other)] + args[4:]) == 0
    again = set(os.listdir(cache / "renders"))
    assert renders < again and len(again) == 12
    # The decode of a file renders like the file itself (same seed): the figure compares like with like.
    mean = [line for line in capsys.readouterr().out.splitlines() if line.startswith("| mean |")][0]
    assert float(mean.split("|")[2]) > 0.9, mean  # 2 spp: a loose bound (not calibrated)


def test02_bad_inputs_are_named(files, capsys):
    d, ref, src = files
    tool = _tool()
    assert tool.main(["--input", str(d / "missing.btfc"), "--mlvq", str(src), "-o", str(d / "x")]) == 2
    assert "missing.btfc: no such file" in capsys.readouterr().err
