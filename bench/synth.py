"""Rendered materials: time per material, Monte Carlo noise (two seeds), contact sheets.

Run::

    python bench/synth.py [--texels 32] [--materials wool,metal] [--sheets docs/img/materials] [--sheet-only]

For each material it renders the full UBO2003 81 x 81 set twice (seeds 0 and 1),
prints the render time and the relative RMS difference between the two seeds
divided by sqrt(2) (the noise of one render), and writes the contact sheet of
seed 0.  Times are wall clock and CPU seconds of the last seed's render (CPU
time is the fairer figure on a shared machine).
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time

import numpy as np

import compressor  # noqa: F401  (wires Dr.Jit's libLLVM)
from compressor.parameterization import direction_set, spherical_to_local, ubo_to_local
from compressor.synth.contact import SHEET_LIGHTS, SHEET_VIEWS, contact_sheet
from compressor.synth.materials import MATERIALS
from compressor.synth.render import render_to_file


def sheet_directions(angles) -> np.ndarray:
    """Unit vectors of UBO (theta, phi) degree pairs."""
    theta, phi = ubo_to_local(*np.array(angles, float).T)
    return np.stack(spherical_to_local(theta, phi), axis=-1)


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
    print(f"{'material':10s} {'texels':>6s} {'spp':>4s} {'bounces':>7s} {'seconds':>8s} {'CPU s':>7s} "
          f"{'noise (rel. RMS)':>17s}")
    with tempfile.TemporaryDirectory() as tmp:
        for name in args.materials.split(","):
            out = []
            for seed in range(args.seeds):
                t0, c0 = time.perf_counter(), time.process_time()
                btf = render_to_file(os.path.join(tmp, f"{name}{seed}.btfc"), name, args.texels, args.spp, seed,
                                     views=views, lights=lights, progress=False, bounces=args.bounces)
                dt, cpu = time.perf_counter() - t0, time.process_time() - c0
                out.append(btf)
            noise = float("nan")
            if len(out) == 2:
                a = np.asarray(out[0].data, np.float64)
                b = np.asarray(out[1].data, np.float64)
                noise = float(np.sqrt(np.mean((a - b) ** 2) / np.mean(0.5 * (a * a + b * b))) / np.sqrt(2))
            print(f"{name:10s} {args.texels:6d} {out[0].metadata['spp']:4d} {out[0].metadata['bounces']:7d} "
                  f"{dt:8.1f} {cpu:7.1f} {100 * noise:16.2f}%",
                  flush=True)
            if args.sheets and dirs is None:
                what = "4 x 4 directions" if args.sheet_only else "81 x 81"
                contact_sheet(out[0], os.path.join(args.sheets, f"{name}.png"),
                              title=f"{name}: {args.texels} texels, {out[0].metadata['spp']} spp, "
                                    f"{out[0].metadata['bounces']} bounces, seed 0 ({what} rendered)")
            del out
    return 0


if __name__ == "__main__":
    sys.exit(main())
