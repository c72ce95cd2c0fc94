"""Encoder speed of the working tree against an earlier commit, measured side by side in one run.

Both encoders compress the same resampled input with the same settings, each
in its own subprocess (the old one from ``git archive REV compressor``),
alternating ``--repeat`` times so that a change of machine load hits both.
Prints texels/s of each run, the median ratio, and whether the codebooks are
identical (indices exactly, floats within 1e-6).

Usage::

    POCL_MAX_PTHREAD_COUNT=1 nice .venv/bin/python bench/encoder_speed.py --input w8r.btfc --rev f448080

Nothing here is a test: numbers depend on the machine and its load.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

#: Run in a subprocess with the tree to test first on sys.path.
CHILD = r"""
import sys, time, json
sys.path.insert(0, sys.argv[1])
import numpy as np
import compressor
assert compressor.__file__.startswith(sys.argv[1]), compressor.__file__
from compressor.container import open_btf
from compressor.encoder import compress
btf = open_btf(sys.argv[2])
data = np.asarray(btf.data)
crop = int(sys.argv[5])
if crop:
    data = data[:crop, :crop]
t = time.perf_counter()
m = compress(data, scheme=int(sys.argv[4]), backend="numpy", progress=False, hdr=btf.hdr)
dt = time.perf_counter() - t
d = {"texel_index": m.texel_index, "texel_scale": m.texel_scale, "lum_values": m.lum_values,
     "chroma_points": m.chroma_points, "M": m.M}
for lv, L in m.lum.items():
    d[f"lum{lv}.index"], d[f"lum{lv}.scale"] = L.index, L.scale
for lv, L in m.chroma.items():
    d[f"chroma{lv}.index"] = L.index
for lv, L in m.upper.items():
    d[f"U{lv}.index"], d[f"U{lv}.scale"] = L.index, L.scale
np.savez(sys.argv[3], **d)
print(json.dumps({"seconds": dt, "texels": int(data.shape[0] * data.shape[1])}))
"""


def same_codebooks(a_path, b_path) -> list:
    """Names of arrays that differ (indices exactly, floats beyond 1e-6); empty when identical."""
    a, b = np.load(a_path), np.load(b_path)
    bad = sorted(set(a.files) ^ set(b.files))
    for k in sorted(set(a.files) & set(b.files)):
        x, y = a[k], b[k]
        if x.shape != y.shape:
            bad.append(k)
        elif x.dtype.kind in "uib":
            if not np.array_equal(x, y):
                bad.append(k)
        elif not np.allclose(x, y, rtol=0, atol=1e-6):
            bad.append(k)
    return bad


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--input", required=True, help="resampled .btfc")
    ap.add_argument("--rev", default="f448080", help="git revision to compare against (default: before the speed-ups)")
    ap.add_argument("--new", default=None, help="git revision to measure instead of the working tree")
    ap.add_argument("--scheme", type=int, default=2)
    ap.add_argument("--crop", type=int, default=0, help="use the top-left CROP x CROP texels (0: all)")
    ap.add_argument("--repeat", type=int, default=2)
    args = ap.parse_args(argv)
    tmp = tempfile.mkdtemp(prefix="bench-encoder-speed-")
    def tree(rev, name):
        path = os.path.join(tmp, name)
        os.makedirs(path)
        arch = subprocess.run(["git", "-C", ROOT, "archive", rev, "compressor"], check=True, capture_output=True).stdout
        subprocess.run(["tar", "-x", "-C", path], input=arch, check=True)
        return path

    old = tree(args.rev, "old")
    new = tree(args.new, "new") if args.new else ROOT
    new_name = args.new or "working tree"
    rates = {"old": [], "new": []}
    outs = {}
    for r in range(args.repeat):
        for name, path in (("old", old), ("new", new)):
            out = os.path.join(tmp, f"{name}{r}.npz")
            res = subprocess.run([sys.executable, "-c", CHILD, path, args.input, out, str(args.scheme), str(args.crop)],
                                 check=True, capture_output=True, text=True, cwd=tmp)
            info = json.loads(res.stdout.strip().splitlines()[-1])
            rate = info["texels"] / info["seconds"]
            rates[name].append(rate)
            outs[name] = out
            print(f"run {r + 1} {name:3s} ({args.rev if name == 'old' else new_name}): "
                  f"{info['seconds']:7.1f} s  {rate:6.2f} texels/s", flush=True)
    bad = same_codebooks(outs["old"], outs["new"])
    ratio = statistics.median(n / o for n, o in zip(rates["new"], rates["old"]))
    print(f"median speed-up new / old: {ratio:.2f}x; codebooks identical: {'yes' if not bad else 'NO: ' + ', '.join(bad)}")
    return 0 if not bad else 1


if __name__ == "__main__":
    sys.exit(main())
