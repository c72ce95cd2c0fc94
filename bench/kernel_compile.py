"""Compile time of the reference decoder's gathers: float16 tables as ``Float16`` gathers or as 32-bit words.

An uncompressed (resampled) float16 ``.btfc`` stays float16 on the device.
Gathered as ``Float16`` arrays, every lookup becomes one branchy load per
lane in LLVM (no vector gather of 16-bit lanes), and the first render of a
scene took about 110 s to compile; :class:`mitsuba_btf.tables.HalfTable`
gathers the 32-bit word that holds the half and widens it with integer
arithmetic (:func:`mitsuba_btf.interpolate.half_to_float`).

Part 1 builds one kernel of ``--gathers`` random gathers (192: the 48 values
of one bilinear lookup, four taps) from a 1 M-entry half table both ways and
times its first evaluation (compile + run) in fresh processes, each with an
empty Dr.Jit kernel cache (``HOME`` set to a new folder), alternating
A B A B ``--pairs`` times, and prints the ratio of each pair.  Part 2 renders
the bunny (envmap, 384 px, 16 spp) from a float16 ``.btfc`` in one fresh
process with an empty cache, twice: the first render includes the compile,
the second does not.

Usage::

    .venv/bin/python bench/kernel_compile.py [--btfc FILE.btfc] [--pairs 2] [--gathers 192]

Without ``--btfc`` part 2 uses an analytic 8 x 8 material written as float16.
Nothing here is a test.
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

MICRO = r"""
import sys, time
import numpy as np
from btfcore.llvm import configure as _wire_llvm  # noqa: E402
_wire_llvm()  # Dr.Jit's libLLVM before anything imports drjit
import drjit as dr
import mitsuba as mi
mi.set_variant("llvm_ad_rgb")
from mitsuba_btf import interpolate, tables
mode, n = sys.argv[1], int(sys.argv[2])
N = 1 << 20
h = (np.random.default_rng(0).random(N, dtype=np.float32)).astype(np.float16)
tab = tables.HalfTable(h) if mode == "words" else dr.float16_array_t(mi.Float)(h)
idx = mi.UInt32(np.random.default_rng(1).integers(0, N, 1 << 16).astype(np.uint32))
dr.eval(idx)
t = time.perf_counter()
acc = mi.Float(0.0)
for k in range(n):
    i = (idx * (2 * k + 3) + k) % N
    acc += interpolate.gather(tab, i, (i & 1) == 0) if mode == "words" else mi.Float(dr.gather(type(tab), tab, i, (i & 1) == 0))
dr.eval(acc)
print(time.perf_counter() - t)
"""

RENDER = r"""
import sys, time
from btfcore.llvm import configure as _wire_llvm  # noqa: E402
_wire_llvm()  # Dr.Jit's libLLVM before anything imports drjit
from mitsuba_btf.scene_render import render
for _ in range(2):
    t = time.perf_counter()
    render("bunny", sys.argv[1], light="envmap", spp=16, resolution=(384, 384), seed=0)
    print(time.perf_counter() - t, flush=True)
"""


def _fresh(code, *args) -> list:
    """Run ``code`` in a new interpreter with an empty Dr.Jit kernel cache; its printed numbers."""
    with tempfile.TemporaryDirectory(prefix="kc-home-") as home:
        env = dict(os.environ, HOME=home, PYTHONPATH=ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""))
        r = subprocess.run([sys.executable, "-c", code, *map(str, args)], capture_output=True, text=True, env=env,
                           cwd=ROOT)
    if r.returncode:
        sys.stderr.write(r.stderr)
        raise SystemExit("kernel_compile: a child process failed")
    return [float(x) for x in r.stdout.split()]


def _analytic_btfc(folder) -> str:
    sys.path.insert(0, ROOT)
    from btfcore import container
    from mitsuba_btf import batch

    btf = batch.analytic_btf(8, 8, seed=3)
    btf.data = btf.data.astype("float16")
    path = os.path.join(folder, "analytic16.btfc")
    container.save_btf(path, btf)
    return path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--btfc", help="a resampled float16 .btfc for part 2 (default: analytic 8 x 8)")
    ap.add_argument("--pairs", type=int, default=2)
    ap.add_argument("--gathers", type=int, default=192)
    args = ap.parse_args(argv)
    print(f"load {open('/proc/loadavg').read().split()[:3]}")
    print(f"\n1. one kernel of {args.gathers} gathers from a 1 M-entry float16 table, first run (compile + run), "
          "empty kernel cache\n")
    print("| pair | Float16 gathers [s] | 32-bit words [s] | ratio |")
    print("|---|---|---|---|")
    for p in range(args.pairs):
        a = _fresh(MICRO, "float16", args.gathers)[0]
        b = _fresh(MICRO, "words", args.gathers)[0]
        print(f"| {p + 1} | {a:.2f} | {b:.2f} | {a / b:.1f}x |", flush=True)
    with tempfile.TemporaryDirectory(prefix="kc-btf-") as tmp:
        path = args.btfc or _analytic_btfc(tmp)
        t = time.perf_counter()
        first, second = _fresh(RENDER, path)
        print(f"\n2. bunny, envmap, 384 px, 16 spp from {os.path.basename(path)}, one fresh process, empty kernel "
              f"cache: first render {first:.1f} s (with the compile), second {second:.1f} s "
              f"(process {time.perf_counter() - t:.0f} s)")
    print(f"load {open('/proc/loadavg').read().split()[:3]}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
