"""Encode and decode time of the FMF and local-PCA baselines beside MLVQ's, measured in one run.

Usage::

    nice .venv/bin/python bench/baselines.py [--input X.resampled.btfc | --texels 8]
        [--scheme 2] [--quality 0.9] [--backend opencl] [--no-mlvq] [--crop N]
    nice .venv/bin/python bench/baselines.py --input X.resampled.btfc --points POINTS.json [--crop N]

MLVQ (:func:`compressor.vq.compress`, when importable) compresses the
material first; the baselines are then encoded at MLVQ's C.R.4 and HC byte
sizes (:func:`compressor.baselines.run`), so all rows store about the same
number of bytes.  Printed per row: bytes, ratio, encode and decode seconds, and
those times as multiples of MLVQ's from this same run, with the BTF-level SSIM
and relative RMSE.  MLVQ's decode is the numpy reference decoder of the whole
tensor (:func:`btfcore.codebooks.decode_texels`); the baselines' decode is
their streamed reconstruction into a ``.btfc``.  Without ``--input`` the
material is the analytic tiles BTF (:mod:`compressor.baselines.analytic`).

With ``--points`` (the JSON of ``python -m compressor.baselines.rate_quality``)
no MLVQ is run: the baselines are encoded at exactly the bytes of every MLVQ
point there and a markdown head-to-head table is printed (docs/baselines.md).
"""
from __future__ import annotations

import argparse
import os
import shlex
import sys
import tempfile
import time

import json

import numpy as np

from btfcore.llvm import configure as _wire_llvm  # noqa: E402
_wire_llvm()  # Dr.Jit's libLLVM before anything imports drjit
from compressor.baselines import analytic, fmf, run
from compressor.baselines.metrics import btf_errors, raw_bytes
from btfcore.container import BTF, open_btf

import _record  # noqa: E402  bench/_record.py: the figures kept as docs/results/NAME.json


def _mlvq(btf, scheme, quality, backend):
    try:
        from btfcore.codebooks import decode_texels
        from compressor.vq import EncoderSettings, compress
        from btfcore.sizes import size_report
    except ImportError as e:
        print(f"MLVQ encoder not importable ({e}); baselines only")
        return None
    t0 = time.perf_counter()
    m = compress(btf, EncoderSettings(scheme=scheme, quality=quality), backend=backend, progress=True)
    enc = time.perf_counter() - t0
    rep = size_report(m)
    t1 = time.perf_counter()
    rec = decode_texels(m).reshape(btf.data.shape)
    dec = time.perf_counter() - t1
    err = btf_errors(btf, BTF(data=rec, kind="resampled", hdr=btf.hdr))
    return {"method": f"mlvq-{scheme}d", "budget": "cr4", "bytes": rep["cr4_bytes"], "ratio": rep["cr4"],
            "hc_bytes": rep["hc_bytes"], "hc": rep["hc"], "encode_s": enc, "decode_s": dec, **err}


def _plain_rows(rows):
    """Rows without the paths of their temporary files (no path of this machine goes into docs/results)."""
    return [{k: v for k, v in r.items() if k not in ("payload", "btfc")} for r in rows]


def head_to_head(btf, points_json, record_as="", started=None) -> int:
    """Baselines at exactly the bytes of every MLVQ point of a rate-quality JSON; a markdown table."""
    with open(points_json) as f:
        pts = [p for p in json.load(f) if p["series"].startswith("MLVQ")]
    budgets = {f"p{i}": int(np.floor(p["bytes"])) for i, p in enumerate(pts)}
    with tempfile.TemporaryDirectory(prefix="bench-baselines-") as tmp:
        rows = run(btf, budgets, tmp, progress=True)
    by = {(r["method"], r["budget"]): r for r in rows}

    def cell(r):
        if not r.get("fits"):
            return "does not fit"
        cfg = r["config"]
        what = f"nc={cfg['n_components']}" if r["method"] == "fmf" else f"k={cfg['k']}, c={cfg['c']}"
        return f"{r['ssim']:.4f} / {r['rel_rmse']:.3f} ({what})"

    cols = ["MLVQ", "quality", "bytes", "ratio", "MLVQ SSIM / rel. RMSE", "FMF SSIM / rel. RMSE",
            "PCA SSIM / rel. RMSE"]
    print("| " + " | ".join(cols) + " |")
    print("|---|---|---|---|---|---|---|")
    table = []
    for i, p in enumerate(pts):
        name = p["series"] + (f" ({p['scheme']}D)" if p["series"] == "MLVQ+HC" else "")
        table.append((name, p["quality"], budgets[f"p{i}"], round(p["ratio"], 1),
                      f"{p['ssim']:.4f} / {p['rel_rmse']:.3f}", cell(by[("fmf", f"p{i}")]),
                      cell(by[("pca", f"p{i}")])))
        print("| " + " | ".join(map(str, table[-1])) + " |")
    _record.save(record_as, {"points": os.path.basename(points_json), "rows": _plain_rows(rows)},
                 {"equal_bytes": _record.table(cols, table, "Each baseline at exactly the bytes of each MLVQ file; "
                                                            "SSIM: the texel vector SSIM of luminance.")}, started)
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--input", help="a resampled .btfc (default: analytic tiles)")
    ap.add_argument("--texels", type=int, default=8, help="texels per side of the analytic material")
    ap.add_argument("--scheme", type=int, default=2)
    ap.add_argument("--quality", type=float, default=0.9)
    ap.add_argument("--backend", default="opencl", choices=("opencl", "numpy"))
    ap.add_argument("--no-mlvq", action="store_true", help="baselines only (budgets: FMF with 2 and 4 components)")
    ap.add_argument("--crop", type=int, help="use only the top-left N x N texels")
    ap.add_argument("--points", help="MLVQ points (JSON of python -m compressor.baselines.rate_quality): "
                                     "print the baselines at each point's bytes as a markdown table instead")
    _record.add_option(ap, "baselines")
    a = ap.parse_args(argv)
    started = _record.start()
    print("command:", shlex.join([sys.executable, *sys.argv]))
    btf = open_btf(a.input) if a.input else analytic.tiles(a.texels)
    if a.crop:
        btf = BTF(data=np.array(btf.data[:a.crop, :a.crop]), kind=btf.kind, hdr=btf.hdr,
                  metadata={**btf.metadata, "crop": a.crop})
    if a.points:
        return head_to_head(btf, a.points, a.record, started)
    name = btf.metadata.get("material", "?")
    print(f"material: {name}, {btf.height} x {btf.width} texels, raw {raw_bytes(btf.n_texels, btf.hdr)} bytes")
    ml = None if a.no_mlvq else _mlvq(btf, a.scheme, a.quality, a.backend)
    if ml is not None:
        budgets = {"cr4": int(ml["bytes"]), "hc": int(ml["hc_bytes"])}
    else:
        budgets = {"nc2": fmf.file_bytes(2, btf.n_texels), "nc4": fmf.file_bytes(4, btf.n_texels)}
    with tempfile.TemporaryDirectory(prefix="bench-baselines-") as tmp:
        rows = run(btf, budgets, tmp, progress=True)
    hdr = (f"{'method':10} {'budget':6} {'bytes':>10} {'ratio':>8} {'enc s':>8} {'dec s':>8} "
           f"{'enc/MLVQ':>9} {'dec/MLVQ':>9} {'SSIM':>7} {'relRMSE':>8}")
    print(hdr)
    print("-" * len(hdr))
    for r in ([ml] if ml else []) + rows:
        if not r.get("fits", True):
            print(f"{r['method']:10} {r['budget']:6} does not fit (needs {r['min_bytes']} bytes)")
            continue
        er = f"{r['encode_s'] / ml['encode_s']:9.3f}" if ml else f"{'-':>9}"
        dr = f"{r['decode_s'] / ml['decode_s']:9.3f}" if ml else f"{'-':>9}"
        print(f"{r['method']:10} {r['budget']:6} {int(r['bytes']):10d} {r['ratio']:8.1f} {r['encode_s']:8.3f} "
              f"{r['decode_s']:8.3f} {er} {dr} {r['ssim']:7.4f} {r['rel_rmse']:8.4f}")
    if ml:
        print(f"MLVQ+HC: {int(ml['hc_bytes'])} bytes, ratio {ml['hc']:.1f}")
    done = [r for r in ([ml] if ml else []) + rows if r.get("fits", True)]
    _record.save(a.record, {"material": name, "texels": btf.n_texels, "rows": _plain_rows(([ml] if ml else []) + rows)},
                 {"speed": _record.table(
                     ["method", "budget", "bytes", "ratio", "encode s", "decode s", "SSIM", "rel. RMSE"],
                     [(r["method"], r["budget"], int(r["bytes"]), round(r["ratio"], 1), round(r["encode_s"], 3),
                       round(r["decode_s"], 3), round(r["ssim"], 4), round(r["rel_rmse"], 4)) for r in done],
                     "MLVQ and the baselines on the same input in one run.")}, started)
    return 0


if __name__ == "__main__":
    sys.exit(main())
