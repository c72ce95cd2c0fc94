"""Size cost of mip levels: one material compressed without and with its pyramid, side by side.

Compresses the top-left ``--crop`` x ``--crop`` texels of a resampled
``.btfc`` twice with the same encoder settings, once alone
(:func:`compressor.vq.compress`) and once with all its mip levels
(:func:`compressor.vq.compress_mip`: the 2 x 2 box pyramid down to 1 x 1, all
levels in one encoder run against one codebook set), writes both ``.mlvq``
files and prints their bytes, the codebook sizes, the bytes of the mip
section alone and the encoding times::

    python bench/mip_size.py /work/data/wool64r.btfc --crop 32 [--scheme 2] [--quality 0.9] [--out DIR]

docs/plugin.md ("Size cost of the mip levels") quotes its output.
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import _record  # noqa: E402  bench/_record.py: the figures kept as docs/results/NAME.json


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("input", help="resampled .btfc")
    ap.add_argument("--crop", type=int, default=32, help="texels per side, from the top-left corner [32]")
    ap.add_argument("--scheme", default="2")
    ap.add_argument("--quality", type=float, default=0.9)
    ap.add_argument("--backend", default="numpy")
    ap.add_argument("--out", help="folder for the two .mlvq files (default: a temporary one)")
    _record.add_option(ap, "mip-size")
    args = ap.parse_args(argv)
    started = _record.start()

    import numpy as np

    from btfcore import mlvq_format
    from compressor import mlvq_summary, vq
    from btfcore.container import open_btf

    btf = open_btf(args.input)
    n = args.crop
    data = np.ascontiguousarray(btf.data[:n, :n], np.float32)
    settings = vq.EncoderSettings(scheme=args.scheme, quality=args.quality)
    kw = dict(backend=args.backend, progress=False, hdr=btf.hdr)
    out = Path(args.out or tempfile.mkdtemp(prefix="mip-size-"))
    out.mkdir(parents=True, exist_ok=True)
    rows = {}
    for name, fn in (("without mip", vq.compress), ("with mip", vq.compress_mip)):
        t0 = time.perf_counter()
        m = fn(data, settings, **kw)
        dt = time.perf_counter() - t0
        path = out / f"{Path(args.input).stem}-{n}-{'mip' if m.mip else 'plain'}.mlvq"
        mlvq_format.write_mlvq(path, m)
        d = mlvq_summary.describe(path)
        rows[name] = (os.path.getsize(path), d["mip_bytes"], sum(d["codebooks"].values()), dt, d["codebooks"],
                      len(m.mip), sum(L.n_texels for L in m.mip))
    print(f"{args.input}: {n} x {n} texels, scheme {args.scheme}, quality {args.quality}, {args.backend} backend; "
          f"load {open('/proc/loadavg').read().split()[:3]}")
    base = rows["without mip"][0]
    for name, (size, mip_b, entries, dt, books, levels, extra) in rows.items():
        more = f", {levels} levels, {extra} more texels (+{100 * extra / (n * n):.1f} %)" if levels else ""
        print(f"  {name:<12}: {size:>11,} B ({100 * (size / base - 1):+.1f} %), mip section {mip_b:,} B, "
              f"{entries:,} codebook entries {books}, encoded in {dt:.0f} s{more}")
    t_plain, t_mip = rows["without mip"][3], rows["with mip"][3]
    print(f"  size with / without mip: {rows['with mip'][0] / base:.3f}; encoding time ratio {t_mip / t_plain:.2f}")
    keys = ("bytes", "mip_bytes", "entries", "seconds", "books", "levels", "extra_texels")
    wo, wi = rows["without mip"], rows["with mip"]
    _record.save(args.record, {"input": Path(args.input).name, "crop": n, "scheme": args.scheme,
                               "quality": args.quality, "rows": {k: dict(zip(keys, v)) for k, v in rows.items()}},
                 {"mip": _record.table(
                     ["crop", "without mip", "with mip", "cost", "mip section", "codebook entries", "encoding time"],
                     [(f"{n} x {n} ({wi[5]} levels, {wi[6]} more texels)", f"{wo[0]:,} B", f"{wi[0]:,} B",
                       f"{100 * (wi[0] / wo[0] - 1):+.1f} %", f"{wi[1]:,} B", f"{wo[2]:,} -> {wi[2]:,}",
                       f"{wo[3]:.0f} s vs {wi[3]:.0f} s")],
                     f"Scheme {args.scheme}, quality {args.quality}, {args.backend} backend, both files in one run.")},
                 started)
    return 0


if __name__ == "__main__":
    sys.exit(main())
