"""Ratio against size at fixed quality: crops of one large material, one codebook set each.

Crops (the top-left N x N texels) keep the texel size fixed, so size is not
confounded with detail (``mlvq synth --texels N`` renders the same tile at
another resolution instead).  For every crop size and quality it prints
C.R.4, HC and the stored ratio, the codebook sizes, the time and texels/s,
and the encoder's memory (its books and indexes), and writes a PNG of
C.R.4 against texels.  With one codebook set the ratio should not fall as the
crop grows: entries found in one part of the material serve the rest.

Usage::

    .venv/bin/python bench/scaling.py --input wool256r.btfc --sizes 16 32 64 128 256 --quality 0.9 0.6 \\
        --png docs/img/scaling_wool.png

Each (size, quality) runs in its own process (so peak memory is per run) and
its result is kept in ``.cache/bench/scaling/`` (keyed on the input, the
settings and a digest of the encoder's source) so an interrupted run resumes
(``--fresh`` reruns).  ``--point N=FILE.mlvq`` adds a size measured elsewhere
(the whole 256 x 256 material compressed by ``mlvq compress`` under
``/usr/bin/time -v``), read from the file's sizes and metadata.  Nothing here
is a test.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import os
import subprocess
import sys
import time

import _record  # bench/_record.py: the figures kept as docs/results/NAME.json

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CACHE = os.path.join(ROOT, ".cache", "bench", "scaling")

CHILD = r"""
import sys, time, json, resource
import numpy as np
from btfcore.container import open_btf
from compressor.vq import EncoderSettings, compress
from btfcore.sizes import size_report
path, n, q, scheme = sys.argv[1], int(sys.argv[2]), float(sys.argv[3]), int(sys.argv[4])
extra = json.loads(sys.argv[5])
btf = open_btf(path)
data = btf.data[:n, :n]
t0 = time.perf_counter()
m = compress(data, EncoderSettings(scheme=scheme, quality=q, **extra), backend="numpy", progress=False, hdr=btf.hdr)
dt = time.perf_counter() - t0
rep = size_report(m)
print(json.dumps({"texels": n * n, "seconds": dt, "cr4": rep["cr4"], "hc": rep["hc"], "stored": rep["stored"],
                  "books": m.codebook_sizes(), "memory_bytes": m.metadata["memory_bytes"],
                  "peak_rss": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024,
                  "load": open("/proc/loadavg").read().split()[:3]}))
"""


def from_file(path: str, n: int) -> dict:
    """A row of the table from a finished ``.mlvq`` of ``n x n`` texels (its sizes and its metadata)."""
    sys.path.insert(0, ROOT)
    from btfcore.mlvq_format import read_mlvq
    from btfcore.sizes import size_report

    m = read_mlvq(path)
    if m.height != n or m.width != n:
        raise SystemExit(f"scaling: {path} has {m.height} x {m.width} texels, not {n} x {n}")
    rep = size_report(m)
    md = m.metadata
    return {"texels": n * n, "seconds": float(md.get("time_s", float("nan"))), "cr4": rep["cr4"], "hc": rep["hc"],
            "stored": rep["stored"], "books": m.codebook_sizes(), "memory_bytes": md.get("memory_bytes", 0),
            "peak_rss": float("nan"), "load": ["-", "-", "-"], "quality": md.get("quality")}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--input", required=True, help="resampled .btfc (e.g. 256 x 256 texels)")
    ap.add_argument("--sizes", type=int, nargs="+", default=[16, 32, 64, 128, 256])
    ap.add_argument("--quality", type=float, nargs="+", default=[0.9])
    ap.add_argument("--scheme", type=int, default=2)
    ap.add_argument("--extra", default="{}", help="JSON of further EncoderSettings fields")
    ap.add_argument("--png", default=None, help="write C.R.4 against texels here")
    ap.add_argument("--point", action="append", default=[], metavar="N=FILE.mlvq",
                    help="add the N x N point from a file compressed elsewhere (at the quality it was made with)")
    ap.add_argument("--only-cached", action="store_true",
                    help="measure nothing new: table and PNG from the cached results (and --point) only")
    ap.add_argument("--fresh", action="store_true")
    _record.add_option(ap, "scaling")
    args = ap.parse_args(argv)
    started = _record.start()
    os.makedirs(CACHE, exist_ok=True)
    st = os.stat(args.input)
    from compressor.evaluate.cache import encoder_digest

    digest = encoder_digest()[:12]  # the encoder's source and what it imports: results of another encoder miss
    rows = []
    for q in args.quality:
        for n in args.sizes:
            key = hashlib.sha256(json.dumps([os.path.abspath(args.input), st.st_size, int(st.st_mtime), n, q,
                                             args.scheme, args.extra, digest]).encode()).hexdigest()[:16]
            cfile = os.path.join(CACHE, key + ".json")
            if os.path.exists(cfile) and not args.fresh:
                r = json.load(open(cfile))
            elif args.only_cached:
                continue
            else:
                t = time.perf_counter()
                res = subprocess.run([sys.executable, "-c", CHILD, args.input, str(n), str(q), str(args.scheme),
                                      args.extra], capture_output=True, text=True)
                if res.returncode:
                    sys.stderr.write(res.stderr)
                    return 1
                r = json.loads(res.stdout.strip().splitlines()[-1])
                r["when"] = time.strftime("%Y-%m-%d %H:%M")
                json.dump(r, open(cfile, "w"))
                print(f"  {n} x {n}, q {q}: {time.perf_counter() - t:.0f} s", file=sys.stderr, flush=True)
            rows.append((q, n, r))
    for spec in args.point:
        n, _, path = spec.partition("=")
        r = from_file(path, int(n))
        q = float(r["quality"]) if r["quality"] is not None else args.quality[0]
        if q not in args.quality:
            raise SystemExit(f"scaling: {path} was compressed at quality {q}, not one of --quality")
        rows.append((q, int(n), r))
    rows.sort(key=lambda t: (args.quality.index(t[0]) if t[0] in args.quality else 99, t[1]))
    print(f"{args.input}, scheme {args.scheme}d, one codebook set, crops of the top-left N x N texels\n")
    print("| quality | crop | C.R.4 | HC | stored | time | texels/s | books (P1 / M / U3 / U4) | memory | peak RSS | load |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for q, n, r in rows:
        b = r["books"]
        print(f"| {q} | {n} x {n} | 1:{r['cr4']:.1f} | 1:{r['hc']:.1f} | 1:{r['stored']:.1f} | {r['seconds']:.0f} s | "
              f"{r['texels'] / r['seconds']:.1f} | {b.get('P1')} / {b.get('M')} / {b.get('U3', '-')} / "
              f"{b.get('U4', b.get('M'))} | {r['memory_bytes'] / 1e6:.0f} MB | "
              f"{'(time -v)' if r['peak_rss'] != r['peak_rss'] else format(r['peak_rss'] / 1e9, '.2f') + ' GB'} | "
              f"{' '.join(r['load'])} |")
    def rss(r):
        return None if r["peak_rss"] != r["peak_rss"] else round(r["peak_rss"] / 1e9, 2)

    _record.save(args.record, {"input": os.path.basename(args.input), "scheme": args.scheme,
                               "rows": [{"quality": q, "crop": n, **r} for q, n, r in rows]},
                 {"scaling": _record.table(
                     ["quality", "crop", "C.R.4", "HC", "stored", "seconds", "texels/s", "P1 / M / U3 / U4",
                      "peak RSS (GB)"],
                     [(q, f"{n} x {n}", _record.ratio(r["cr4"]), _record.ratio(r["hc"]), _record.ratio(r["stored"]),
                       round(r["seconds"]), round(r["texels"] / r["seconds"], 1),
                       f"{r['books'].get('P1')} / {r['books'].get('M')} / {r['books'].get('U3', '-')} / "
                       f"{r['books'].get('U4', r['books'].get('M'))}", rss(r)) for q, n, r in rows],
                     f"Crops of the top-left N x N texels of one material, scheme {args.scheme}d, one codebook "
                     "set each; peak RSS includes the pages of the memory-mapped input the crop reads.")},
                 started)
    if args.png:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(6, 4))
        for q in args.quality:
            pts = [(n * n, r["cr4"], r["hc"]) for qq, n, r in rows if qq == q]
            ax.plot([p[0] for p in pts], [p[1] for p in pts], "o-", label=f"C.R.4, q {q}")
            ax.plot([p[0] for p in pts], [p[2] for p in pts], "s--", label=f"HC, q {q}")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("texels in the crop")
        ax.set_ylabel("compression ratio (1 : x)")
        ax.set_title(f"{os.path.basename(args.input)}: one codebook set, scheme {args.scheme}d")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend()
        fig.tight_layout()
        fig.savefig(args.png, dpi=120)
        print(f"\nwrote {args.png}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
