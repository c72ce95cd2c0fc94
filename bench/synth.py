"""Rendered materials: time per material, Monte Carlo noise (two seeds), contact sheets, before/after.

Run::

    python bench/synth.py [--texels 32] [--materials wool,metal] [--sheets docs/img/materials] [--sheet-only]
    python bench/synth.py --texels 64 --materials wool --baseline-src /tmp/synth-old

For each material it renders the full UBO2003 81 x 81 set twice (seeds 0 and 1),
prints the render time and the relative RMS difference between the two seeds
divided by sqrt(2) (the noise of one render), and writes the contact sheet of
seed 0.  Times are wall clock and CPU seconds of the last seed's render (CPU
time is the fairer figure on a shared machine; the renderer uses every core,
so CPU seconds exceed the wall clock on an idle machine).

``--baseline-src DIR`` first renders the same material, size, seeds, spp and
bounces with another source tree of the project (``DIR`` holds its
``compressor`` package, e.g. ``git archive <commit> compressor | tar -x -C DIR``)
in a subprocess, then with this one, and prints both and their ratio: a
before/after measured side by side on the same machine.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

import compressor  # noqa: F401  (wires Dr.Jit's libLLVM)
from compressor.container import open_btf
from compressor.parameterization import direction_set, spherical_to_local, ubo_to_local
from compressor.synth.contact import SHEET_LIGHTS, SHEET_VIEWS, contact_sheet
from compressor.synth.materials import MATERIALS
from compressor.synth.render import VISIBILITY, render_to_file


def sheet_directions(angles) -> np.ndarray:
    """Unit vectors of UBO (theta, phi) degree pairs."""
    theta, phi = ubo_to_local(*np.array(angles, float).T)
    return np.stack(spherical_to_local(theta, phi), axis=-1)


def noise_of(a, b) -> float:
    """Relative RMS difference of two renders over sqrt(2): the noise of one render."""
    a = np.asarray(a, np.float64)
    b = np.asarray(b, np.float64)
    return float(np.sqrt(np.mean((a - b) ** 2) / np.mean(0.5 * (a * a + b * b))) / np.sqrt(2))


_BASELINE = """
import json, os, sys, time
import numpy as np
import compressor
from compressor.synth.render import render_to_file
a = json.loads(sys.argv[1])
kw = dict(views=None if a["dirs"] is None else np.array(a["dirs"]), lights=None if a["dirs"] is None else np.array(a["dirs"]),
          progress=False, bounces=a["bounces"])
t0, c0 = time.perf_counter(), time.process_time()
render_to_file(a["out"], a["name"], a["texels"], a["spp"], a["seed"], **kw)
print(json.dumps({"wall": time.perf_counter() - t0, "cpu": time.process_time() - c0}))
"""


def baseline(src, tmp, name, texels, spp, bounces, seeds, dirs):
    """Render with the source tree ``src`` in a subprocess; returns (outputs, wall, cpu) of the last seed."""
    env = dict(os.environ, PYTHONPATH=os.path.abspath(src))
    outs, wall, cpu = [], float("nan"), float("nan")
    for seed in range(seeds):
        out = os.path.join(tmp, f"base-{name}{seed}.btfc")
        arg = json.dumps({"out": out, "name": name, "texels": texels, "spp": spp, "seed": seed, "bounces": bounces,
                          "dirs": None if dirs is None else dirs.tolist()})
        res = subprocess.run([sys.executable, "-c", _BASELINE, arg], env=env, cwd=tmp, capture_output=True, text=True)
        if res.returncode:
            raise SystemExit(f"baseline render failed:\n{res.stderr[-2000:]}")
        t = json.loads(res.stdout.strip().splitlines()[-1])
        wall, cpu = t["wall"], t["cpu"]
        outs.append(open_btf(out))
    return outs, wall, cpu


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--texels", type=int, default=32)
    ap.add_argument("--spp", type=int, default=None)
    ap.add_argument("--materials", default=",".join(MATERIALS))
    ap.add_argument("--sheets", default=None, help="folder for the contact-sheet PNGs")
    ap.add_argument("--bounces", type=int, default=None, help="indirect paths per sample (default: the material's)")
    ap.add_argument("--seeds", type=int, default=2, help="1: time only; 2: also the noise")
    ap.add_argument("--directions", type=int, default=None,
                    help="use N of the 81 directions (evenly spread) for views and lights: a cheaper noise estimate")
    ap.add_argument("--sheet-only", action="store_true",
                    help="render only the contact sheet's 4 views x 4 lights (implies --seeds 1)")
    ap.add_argument("--visibility", choices=VISIBILITY, default="cached")
    ap.add_argument("--baseline-src", default=None, metavar="DIR",
                    help="also render with the project tree in DIR (its compressor package), side by side")
    ap.add_argument("--cell", type=int, default=96, help="pixels per contact-sheet image")
    args = ap.parse_args(argv)
    dirs = None
    views = lights = None
    if args.sheet_only:
        args.seeds = 1
        views = sheet_directions(SHEET_VIEWS)
        lights = sheet_directions(SHEET_LIGHTS)
    if args.directions:
        full = direction_set("ubo2003")
        dirs = full[np.unique(np.round(np.linspace(0, len(full) - 1, args.directions)).astype(int))]
        views = lights = dirs
    print(f"load average at start: {open('/proc/loadavg').read().split()[0]}" if os.path.exists("/proc/loadavg")
          else "", flush=True)
    print(f"{'material':10s} {'renderer':9s} {'texels':>6s} {'spp':>4s} {'bounces':>7s} {'seconds':>8s} {'CPU s':>7s} "
          f"{'noise (rel. RMS)':>17s}", flush=True)
    with tempfile.TemporaryDirectory() as tmp:
        for name in args.materials.split(","):
            rows = {}
            if args.baseline_src:
                outs, dt, cpu = baseline(args.baseline_src, tmp, name, args.texels, args.spp, args.bounces,
                                         args.seeds, views if args.sheet_only or dirs is not None else None)
                rows["baseline"] = (outs, dt, cpu)
                _row(name, "baseline", args, outs, dt, cpu)
                del outs
            out = []
            for seed in range(args.seeds):
                t0, c0 = time.perf_counter(), time.process_time()
                btf = render_to_file(os.path.join(tmp, f"{name}{seed}.btfc"), name, args.texels, args.spp, seed,
                                     views=views, lights=lights, progress=False, bounces=args.bounces,
                                     visibility=args.visibility)
                dt, cpu = time.perf_counter() - t0, time.process_time() - c0
                out.append(btf)
            _row(name, "this", args, out, dt, cpu)
            if "baseline" in rows:
                b = rows["baseline"]
                print(f"{name:10s} speed-up {b[1] / dt:5.2f}x wall, {b[2] / cpu:5.2f}x CPU", flush=True)
            if args.sheets and dirs is None:
                what = "4 x 4 directions" if args.sheet_only else "81 x 81"
                contact_sheet(out[0], os.path.join(args.sheets, f"{name}.png"), cell=args.cell,
                              title=f"{name}: {args.texels} texels, {out[0].metadata['spp']} spp, "
                                    f"{out[0].metadata['bounces']} bounces, seed 0 ({what} rendered)")
            del out
    return 0


def _row(name, who, args, out, dt, cpu):
    noise = noise_of(out[0].data, out[1].data) if len(out) == 2 else float("nan")
    print(f"{name:10s} {who:9s} {args.texels:6d} {out[0].metadata['spp']:4d} {out[0].metadata['bounces']:7d} "
          f"{dt:8.1f} {cpu:7.1f} {100 * noise:16.2f}%", flush=True)


if __name__ == "__main__":
    sys.exit(main())
