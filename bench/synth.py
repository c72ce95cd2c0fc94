"""Rendered materials: time per material, Monte Carlo noise (two seeds), contact sheets, before/after.

Run::

    python bench/synth.py [--texels 32] [--materials wool,metal] [--sheets docs/img/materials] [--sheet-only]
    python bench/synth.py --texels 64 --materials wool --baseline 6eb9cd1 --baseline 9138646
    python bench/synth.py --folder-vs /work/data/wool64_jpg /work/data/wool64.btfc
    python bench/synth.py --texels 64 --materials lacquer,pebbles,studs,satin,brushed --record materials

For each material it renders the full UBO2003 81 x 81 set twice (seeds 0 and 1),
prints the render time and the relative RMS difference between the two seeds
divided by sqrt(2) (the noise of one render), and writes the contact sheet of
seed 0.  Times are wall clock and CPU seconds of the last seed's render (CPU
time is the fairer figure on a shared machine; the renderer uses every core,
so CPU seconds exceed the wall clock on an idle machine).

``--record NAME`` keeps the rows as ``docs/results/NAME.json``
(:func:`compressor.results.record`): ``figures`` maps each material to its
``texels``, ``spp``, ``bounces``, ``wall_s``, ``cpu_s``, ``noise`` (a
fraction), ``clipped`` (the share of seed 0's values at 1 for an LDR
material, above 1 for an HDR one), ``max`` and ``set`` (calibration or
held-out, :data:`compressor.synth.materials.CALIBRATION`); its table
``noise`` is the one docs/materials.md shows (``python tools/report.py``).

``--baseline REV`` (a commit: its ``compressor`` package is taken with
``git archive REV compressor`` into a temporary folder, as
``bench/encoder_speed.py`` does) or ``--baseline-src DIR`` (a folder holding
another tree's ``compressor`` package) measures a before/after side by side:
the same material, size, seeds, spp and bounces are rendered by the other
tree and by this one, each render in its own subprocess (the same cold start
for both: Dr.Jit's kernel compilation is in both times), one after the
other, and the bench prints both rows (wall, CPU, peak memory of the child,
noise) and their ratio.  ``--baseline`` repeats (one row and one ratio
per tree).  The materials of two trees need not be the same geometry
(6eb9cd1's are one tile per crop): where the shapes agree, the bench also
prints how far this tree's seed-0 render is from the other's (a faster
renderer of the same material should give the same values).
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

from btfcore.llvm import configure as _wire_llvm  # noqa: E402
_wire_llvm()  # Dr.Jit's libLLVM before anything imports drjit
from btfcore.container import open_btf
from btfcore.parameterization import direction_set, spherical_to_local, ubo_to_local
from compressor.synth.contact import SHEET_LIGHTS, SHEET_VIEWS, contact_sheet
from compressor.synth.materials import MATERIALS, get_material, material_set
from compressor.synth.capture import VISIBILITY, render_to_file


def sheet_directions(angles) -> np.ndarray:
    """Unit vectors of UBO (theta, phi) degree pairs."""
    theta, phi = ubo_to_local(*np.array(angles, float).T)
    return np.stack(spherical_to_local(theta, phi), axis=-1)


def noise_of(a, b) -> float:
    """Relative RMS difference of two renders over sqrt(2): the noise of one render."""
    a = np.asarray(a, np.float64)
    b = np.asarray(b, np.float64)
    return float(np.sqrt(np.mean((a - b) ** 2) / np.mean(0.5 * (a * a + b * b))) / np.sqrt(2))


_CHILD = """
import json, os, resource, sys, time
tree = os.environ["BENCH_TREE"]
sys.path.insert(0, tree)
import numpy as np
import compressor
assert compressor.__file__.startswith(tree), (compressor.__file__, tree)  # not the installed checkout
if os.path.isdir(os.path.join(tree, "btfcore")):
    from btfcore.llvm import configure
    configure()
    from compressor.synth.capture import render_to_file
else:  # a tree from before the format core moved out (importing compressor wired Dr.Jit's libLLVM)
    from compressor.synth.render import render_to_file
a = json.loads(sys.argv[1])
d = None if a["dirs"] is None else np.array(a["dirs"])
kw = dict(views=d, lights=d, progress=False, bounces=a["bounces"])
if a["visibility"] is not None:
    kw["visibility"] = a["visibility"]
t0, c0 = time.perf_counter(), time.process_time()
render_to_file(a["out"], a["name"], a["texels"], a["spp"], a["seed"], **kw)
print(json.dumps({"wall": time.perf_counter() - t0, "cpu": time.process_time() - c0,
                  "peak_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))
"""


def export_tree(rev: str, tmp: str) -> str:
    """The ``compressor`` package of commit ``rev`` (``git archive``) unpacked under ``tmp``; returns the folder."""
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    arch = subprocess.run(["git", "-C", root, "archive", rev, "compressor"], check=True, capture_output=True).stdout
    tree = os.path.join(tmp, f"tree-{rev}")
    os.makedirs(tree)
    subprocess.run(["tar", "-x", "-C", tree], input=arch, check=True)
    return tree


def child_renders(src, tmp, tag, name, texels, spp, bounces, seeds, dirs, visibility=None):
    """Render with the tree ``src`` in one subprocess per seed; returns (outputs, wall, cpu, peak MB) of the last."""
    env = dict(os.environ, BENCH_TREE=os.path.abspath(src))
    outs, t = [], {}
    for seed in range(seeds):
        out = os.path.join(tmp, f"{tag}-{name}{seed}.btfc")
        arg = json.dumps({"out": out, "name": name, "texels": texels, "spp": spp, "seed": seed, "bounces": bounces,
                          "dirs": None if dirs is None else dirs.tolist(), "visibility": visibility})
        res = subprocess.run([sys.executable, "-c", _CHILD, arg], env=env, cwd=tmp, capture_output=True, text=True)
        if res.returncode:
            raise SystemExit(f"{tag} render failed:\n{res.stderr[-2000:]}")
        t = json.loads(res.stdout.strip().splitlines()[-1])
        outs.append(open_btf(out))
    return outs, t["wall"], t["cpu"], t["peak_mb"]


def folder_vs(folder, btfc) -> str:
    """A Markdown row: an image folder read back through the UBO2003 reader against the container it was written from.

    Mean and 99th percentile of the absolute difference in 8-bit sRGB codes
    over every value, relative RMS of the linear values, share of the
    container's values above 1 (an HDR container is compared clipped at 1,
    as an 8-bit folder stores it).
    """
    import subprocess

    from btfcore.colour import linear_to_srgb8
    from compressor.readers.ubo2003 import read_folder

    ref = open_btf(btfc)
    back = read_folder(folder, progress=False)
    if back.data.shape != ref.data.shape or not np.allclose(back.views, ref.views, atol=1e-9) \
            or not np.allclose(back.lights, ref.lights, atol=1e-9):
        raise SystemExit(f"{folder} does not hold the views, lights and texels of {btfc}")
    hist = np.zeros(256, np.int64)
    se = ss = 0.0
    above = 0
    for v in range(ref.data.shape[2]):
        r = np.asarray(ref.data[:, :, v], np.float32)
        above += int((r > 1).sum())
        r = np.clip(r, 0, 1)
        b = np.asarray(back.data[:, :, v], np.float32)
        d = np.abs(linear_to_srgb8(b).astype(np.int16) - linear_to_srgb8(r).astype(np.int16))
        hist += np.bincount(d.ravel(), minlength=256)[:256]
        se += float(((b.astype(np.float64) - r) ** 2).sum())
        ss += float((r.astype(np.float64) ** 2).sum())
    mean = float((hist * np.arange(256)).sum() / hist.sum())
    p99 = int(np.searchsorted(np.cumsum(hist), 0.99 * hist.sum()))
    size = subprocess.run(["du", "-sh", folder], capture_output=True, text=True).stdout.split()[0]
    return (f"| `{os.path.basename(os.path.normpath(folder))}` | {size} | {mean:.2f} | {p99} | "
            f"{100 * np.sqrt(se / ss):.2f} % | {100 * above / ref.data.size:.2f} % |")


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
    ap.add_argument("--baseline", action="append", default=None, metavar="REV",
                    help="also render with commit REV's compressor package (git archive), side by side; "
                         "repeatable (each gets its row and its speed-up)")
    ap.add_argument("--baseline-src", default=None, metavar="DIR",
                    help="also render with the project tree in DIR (its compressor package), side by side")
    ap.add_argument("--cell", type=int, default=96, help="pixels per contact-sheet image")
    ap.add_argument("--record", default=None, metavar="NAME",
                    help="keep the rows (time, noise, clipped share) as docs/results/NAME.json with a table 'noise'")
    ap.add_argument("--folder-vs", nargs=2, metavar=("FOLDER", "BTFC"), action="append", default=None,
                    help="only compare an image folder (e.g. JPEG, from mlvq synth --from) with its container; "
                         "repeatable")
    args = ap.parse_args(argv)
    if args.folder_vs:
        print("| folder | size | mean abs error (sRGB codes) | 99th percentile | rel. RMS (linear) | values above 1 |")
        print("|---|--:|--:|--:|--:|--:|")
        for folder, btfc in args.folder_vs:
            print(folder_vs(folder, btfc), flush=True)
        return 0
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
    if args.sheet_only and (args.baseline or args.baseline_src):
        raise SystemExit("--sheet-only renders different view and light sets; not with --baseline")
    if args.record and (args.seeds != 2 or args.sheet_only or args.baseline or args.baseline_src):
        raise SystemExit("--record keeps the noise of two seeds: not with --seeds 1, --sheet-only or --baseline")
    started = None
    if args.record:
        from compressor.results import provenance

        started = provenance()  # the load before the renders
    rows = {}
    print(f"load average at start: {open('/proc/loadavg').read().split()[0]}" if os.path.exists("/proc/loadavg")
          else "", flush=True)
    print(f"{'material':10s} {'renderer':16s} {'texels':>6s} {'spp':>4s} {'bounces':>7s} {'seconds':>8s} "
          f"{'CPU s':>7s} {'peak MB':>7s} {'noise (rel. RMS)':>17s}", flush=True)
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    with tempfile.TemporaryDirectory() as tmp:
        others = []  # (tree, tag) of each "before"
        if args.baseline_src:
            others.append((os.path.abspath(args.baseline_src), f"before ({args.baseline_src})"))
        for rev in args.baseline or ():
            others.append((export_tree(rev, tmp), f"before ({rev})"))
        for name in args.materials.split(","):
            if others:
                # Before/after: every tree in the same kind of child process, one after the other.
                befores = []
                for other, other_tag in others:
                    b = child_renders(other, tmp, f"before{len(befores)}", name, args.texels, args.spp,
                                      args.bounces, args.seeds, dirs)
                    _row(name, other_tag, args, *b)
                    befores.append((other_tag, b[1], b[2], b[0][0]))
                    del b
                out, dt, cpu, peak = child_renders(root, tmp, "after", name, args.texels, args.spp, args.bounces,
                                                   args.seeds, dirs, visibility=args.visibility)
                _row(name, f"after ({args.visibility})", args, out, dt, cpu, peak)
                for other_tag, bw, bc, first in befores:
                    print(f"{name:10s} speed-up over {other_tag}: {bw / dt:5.2f}x wall, {bc / cpu:5.2f}x CPU "
                          f"(load average now {open('/proc/loadavg').read().split()[0]})", flush=True)
                    if first.data.shape == out[0].data.shape:
                        # Same material geometry: the same seed should give the same values (rounding aside).
                        a = np.asarray(first.data, np.float64)
                        c = np.asarray(out[0].data, np.float64)
                        print(f"{name:10s} seed 0 vs {other_tag}: max abs difference {np.abs(a - c).max():.3g}, "
                              f"rel. RMS {np.sqrt(np.mean((a - c) ** 2) / np.mean(a * a)):.3g}", flush=True)
            else:
                out = []
                for seed in range(args.seeds):
                    t0, c0 = time.perf_counter(), time.process_time()
                    btf = render_to_file(os.path.join(tmp, f"{name}{seed}.btfc"), name, args.texels, args.spp,
                                         seed, views=views, lights=lights, progress=False, bounces=args.bounces,
                                         visibility=args.visibility)
                    dt, cpu = time.perf_counter() - t0, time.process_time() - c0
                    out.append(btf)
                rows[name] = _row(name, "this", args, out, dt, cpu, float("nan"))
            if args.sheets and dirs is None:
                what = "4 x 4 directions" if args.sheet_only else "81 x 81"
                contact_sheet(out[0], os.path.join(args.sheets, f"{name}.png"), cell=args.cell,
                              title=f"{name}: {args.texels} texels, {out[0].metadata['spp']} spp, "
                                    f"{out[0].metadata['bounces']} bounces, seed 0 ({what} rendered)")
            del out
    if args.record:
        _record(args, rows, started)
    return 0


def _row(name, who, args, out, dt, cpu, peak) -> dict:
    noise = noise_of(out[0].data, out[1].data) if len(out) == 2 else float("nan")
    print(f"{name:10s} {who:16s} {args.texels:6d} {out[0].metadata['spp']:4d} {out[0].metadata['bounces']:7d} "
          f"{dt:8.1f} {cpu:7.1f} {peak:7.0f} {100 * noise:16.2f}%", flush=True)
    first = np.asarray(out[0].data, np.float32)
    # LDR values are clamped at 1 (a saturated camera pixel); HDR ones may exceed it.
    clipped = float(np.mean(first > 1.0) if out[0].hdr else np.mean(first >= 1.0))
    return {"texels": args.texels, "spp": out[0].metadata["spp"], "bounces": out[0].metadata["bounces"],
            "wall_s": dt, "cpu_s": cpu, "noise": noise, "hdr": bool(out[0].hdr), "clipped": clipped,
            "max": float(first.max()), "set": material_set(name)}


def _record(args, rows: dict, started: dict):
    """``docs/results/NAME.json``: the rows and the table ``noise`` of docs/materials.md."""
    from compressor.results import record

    table = {"columns": ["material", "set", "texels", "spp", "bounces", "wall (s)", "CPU (s)", "noise (rel. RMS)",
                         "values clipped (LDR: at 1) or above 1 (HDR)", "largest value"],
             "align": ["---", "---", "--:", "--:", "--:", "--:", "--:", "--:", "--:", "--:"],
             "rows": [[f"`{n}`" + (" (HDR)" if r["hdr"] else ""), r["set"], r["texels"], r["spp"], r["bounces"],
                       round(r["wall_s"], 1), round(r["cpu_s"], 1), f"{100 * r['noise']:.2f} %",
                       f"{100 * r['clipped']:.2f} %", round(r["max"], 3)] for n, r in rows.items()],
             "note": "Noise: relative RMS difference of the renders with seeds 0 and 1 over sqrt(2) (the noise "
                     "of one render), every value of the 81 x 81 directions. Time: wall clock and CPU seconds "
                     "of the seed-1 render, in this process (Dr.Jit's kernels of the seed-0 render compiled "
                     "and cached). Clipped: share of seed 0's stored values."}
    path = record(args.record, rows, started=started, tables={"noise": table})
    print(f"recorded {path}", flush=True)


if __name__ == "__main__":
    sys.exit(main())
