"""Equal-time error of the ``btf`` plugin's filter modes: the default is the one with the least error.

For each scene (bunny, sphere; envmap) and material (``--btf`` files, e.g. a
wool and a metal of the calibration set) a converged reference is rendered
with the exact filter (``filter_type=bilinear``, ``stochastic=none``, ``--ref-spp``
samples per pixel in two independent halves), then every mode

* ``exact``: bilinear, every tap and corner;
* ``texels``: bilinear, one texel tap drawn by its weight;
* ``texels+view``: also one view corner drawn;
* ``nearest``: one texel (it converges to another image: its error keeps
  the difference between nearest and bilinear filtering)

renders at each of ``--spp`` samples per pixel, timed (the first render of a
scene, with its kernel compilation, is made and discarded before).  The time
is the process's CPU seconds over the render (all of Dr.Jit's threads:
the work a mode costs, which other jobs on a shared machine do not inflate
the way they inflate wall time; ``--clock wall`` for wall time; both are
recorded).  The error
is the relative RMSE ``sqrt(mean((img - ref)^2) / mean(ref^2))`` over all
pixels and channels, with the reference's own noise removed: its variance is
estimated from the two halves (``mean((ref_a - ref_b)^2) / 4`` per pixel for
their mean) and subtracted from the squared error.

Equal time: the budgets are the exact filter's render times at 4, 16 and
64 spp (the sample counts people render at); at each budget every mode's
error is interpolated in log-log from its own (time, error) points (a mode
whose points do not span the budget is left out at that budget).  The
default is the mode with the least error at the most (scene, material,
budget) cases, ties broken by the mean log error.

    python bench/filter_error.py --btf wool32.mlvq metal32.mlvq [--res 128] [--spp 4 16 64 256]
                                 [--ref-spp 1024] [--plot docs/img/filter_equal_time.png] [--record NAME]

Writes a PNG plot (error against seconds, log-log, one panel per scene and
material, a line per mode) and, with ``--record``, ``docs/results/NAME.json``.
"""
from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from btfcore.llvm import configure as _wire_llvm  # noqa: E402
_wire_llvm()  # Dr.Jit's libLLVM before anything imports drjit

MODES = {
    "exact": ("bilinear", "none"),
    "texels": ("bilinear", "texels"),
    "texels+view": ("bilinear", "texels+view"),
    "nearest": ("nearest", "none"),
}
BUDGET_SPP = (4, 16, 64)
#: What a render's time is: ``cpu`` (the process's CPU seconds, all threads: the work done, robust to
#: other jobs on a shared machine) or ``wall``.  Set by ``--clock``.
CLOCK = "cpu"


def _render(scene, spp, seed):
    import drjit as dr
    import mitsuba as mi

    t0, c0 = time.perf_counter(), time.process_time()
    img = mi.render(scene, spp=spp, seed=seed)
    dr.eval(img)
    dr.sync_thread()
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    return np.array(img, dtype=np.float64)[..., :3], (cpu if CLOCK == "cpu" else wall, wall)


def _reference(scene, spp, seed, chunk=64):
    """Two independent halves of a ``spp`` render (in chunks of ``chunk`` spp): ``(mean, noise variance of the mean)``."""
    halves = []
    for h in range(2):
        acc, n = 0.0, 0
        for k in range(max(1, spp // 2 // chunk)):
            img, _ = _render(scene, chunk, seed + 1000 * h + k)
            acc, n = acc + img, n + 1
        halves.append(acc / n)
    ref = 0.5 * (halves[0] + halves[1])
    return ref, np.mean((halves[0] - halves[1]) ** 2) / 4.0


def rel_error(img, ref, ref_var):
    """Relative RMSE with the reference's noise variance removed (clamped at zero)."""
    return float(np.sqrt(max(np.mean((img - ref) ** 2) - ref_var, 0.0) / np.mean(ref ** 2)))


def equal_time(curves, budgets):
    """``{budget: {mode: error}}``: each mode's log-log interpolated error at each budget it spans."""
    out = {}
    for b in budgets:
        row = {}
        for mode, pts in curves.items():
            t = np.log([p["time"] for p in pts])
            e = np.log([max(p["error"], 1e-12) for p in pts])
            order = np.argsort(t)
            t, e = t[order], e[order]
            if t[0] <= np.log(b) <= t[-1]:
                row[mode] = float(np.exp(np.interp(np.log(b), t, e)))
        out[b] = row
    return out


def run_case(scene_name, btf, args):
    import mitsuba as mi

    from compressor.evaluate.demo import tiling
    from mitsuba_btf import scene_render

    def load(ft, st, spp):
        return scene_render.load_scene(scene_name, btf, light="envmap", spp=spp, resolution=(args.res, args.res),
                                       variant=mi.variant(), filter_type=ft, stochastic=st,
                                       **tiling(scene_name, args.texels, args.res, args.pixels_per_texel))

    ref, ref_var = _reference(load("bilinear", "none", 64), args.ref_spp, 7_000_000)
    curves = {}
    for mode, (ft, st) in MODES.items():
        pts = []
        for spp in args.spp:
            sc = load(ft, st, spp)
            _render(sc, spp, 1)  # compile and warm up
            img, (t, wall) = _render(sc, spp, 2 + spp)
            pts.append({"spp": spp, "time": t, "wall": wall, "error": rel_error(img, ref, ref_var)})
            print(f"  {scene_name:<6} {os.path.basename(btf):<14} {mode:<12} {spp:4d} spp  {t:7.3f} s "
                  f"({CLOCK}; wall {wall:.3f} s)  "
                  f"rel. RMSE {pts[-1]['error']:.4f}", flush=True)
        curves[mode] = pts
    budgets = [p["time"] for p in curves["exact"] if p["spp"] in BUDGET_SPP]
    return {"curves": curves, "reference_rel_noise": float(np.sqrt(ref_var / np.mean(ref ** 2))),
            "budgets": {str(s): b for s, b in zip([p["spp"] for p in curves["exact"] if p["spp"] in BUDGET_SPP],
                                                 budgets)},
            "equal_time": {str(k): v for k, v in zip(BUDGET_SPP, equal_time(curves, budgets).values())}}


def choose(cases):
    """The mode with the least error at the most (case, budget) points; ties: the least mean log error."""
    wins, logs = {m: 0 for m in MODES}, {m: [] for m in MODES}
    for c in cases.values():
        for row in c["equal_time"].values():
            if not row:
                continue
            best = min(row, key=row.get)
            wins[best] += 1
            for m, e in row.items():
                logs[m].append(np.log(e))
    mean_log = {m: float(np.mean(v)) if v else float("inf") for m, v in logs.items()}
    default = max(MODES, key=lambda m: (wins[m], -mean_log[m]))
    return default, wins, mean_log


def plot(cases, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keys = list(cases)
    fig, axs = plt.subplots(1, len(keys), figsize=(4.2 * len(keys), 3.8), squeeze=False)
    for ax, key in zip(axs[0], keys):
        c = cases[key]
        for mode, pts in c["curves"].items():
            ax.loglog([p["time"] for p in pts], [p["error"] for p in pts], "o-", label=mode, ms=4)
            for p in pts:
                ax.annotate(str(p["spp"]), (p["time"], p["error"]), fontsize=6, xytext=(2, 2),
                            textcoords="offset points")
        for b in c["budgets"].values():
            ax.axvline(b, color="0.85", lw=0.8, zorder=0)
        ax.set_title(key, fontsize=9)
        ax.set_xlabel(f"render time ({CLOCK} s)")
        ax.grid(True, which="both", lw=0.3)
    axs[0][0].set_ylabel("relative RMSE against the converged exact render")
    axs[0][0].legend(fontsize=8)
    fig.suptitle("Equal-time error of the filter modes (labels: spp; grey lines: exact at 4, 16, 64 spp)",
                 fontsize=10)
    fig.tight_layout()
    from btfcore.atomic import atomic_path

    with atomic_path(path, suffix=".png") as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--btf", nargs="+", required=True, help=".mlvq files (two materials)")
    ap.add_argument("--scenes", nargs="+", default=["bunny", "sphere"])
    ap.add_argument("--res", type=int, default=128)
    ap.add_argument("--texels", type=int, default=32, help="texels per side of the files (for the tiling)")
    ap.add_argument("--pixels-per-texel", type=float, default=1.0,
                    help="tile so a texel covers about this many pixels (default 1, as the demo)")
    ap.add_argument("--spp", type=int, nargs="+", default=[4, 16, 64, 256])
    ap.add_argument("--ref-spp", type=int, default=1024)
    ap.add_argument("--plot", default=os.path.join(ROOT, "docs", "img", "filter_equal_time.png"))
    ap.add_argument("--record", metavar="NAME")
    ap.add_argument("--variant", default="llvm_ad_rgb")
    ap.add_argument("--clock", choices=("cpu", "wall"), default="cpu",
                    help="render time as the process's CPU seconds (default; fair on a shared machine) or wall time")
    args = ap.parse_args(argv)
    global CLOCK
    CLOCK = args.clock
    missing = [f for f in args.btf if not os.path.isfile(f)]
    if missing:
        raise SystemExit(f"filter_error: {missing[0]}: no such file")

    import mitsuba as mi

    from compressor import results

    started = results.provenance()
    mi.set_variant(args.variant)
    import mitsuba_btf  # noqa: F401

    cases = {}
    for btf in args.btf:
        for scene in args.scenes:
            cases[f"{scene}, {os.path.splitext(os.path.basename(btf))[0]}"] = run_case(scene, btf, args)
    default, wins, mean_log = choose(cases)
    plot(cases, args.plot)
    print(f"wrote {args.plot}")
    print("least error at equal time (cases x budgets won): " + ", ".join(f"{m} {w}" for m, w in wins.items()))
    print(f"default by equal-time error: {default}")
    if args.record:
        rows = []
        for key, c in cases.items():
            for spp, row in c["equal_time"].items():
                best = min(row, key=row.get) if row else None
                rows.append([key, f"{spp} spp ({c['budgets'][spp]:.2f} s)"]
                            + [(f"**{row[m]:.4f}**" if m == best else round(row[m], 4)) if m in row else None
                               for m in MODES])
        tables = {"equal_time": {
            "columns": ["scene, material", "budget: exact at"] + [f"`{m}`" for m in MODES],
            "rows": rows,
            "note": (f"Relative RMSE against a converged exact render ({args.ref_spp} spp, its noise removed), "
                     f"render time in {CLOCK} seconds, "
                     f"{args.res} x {args.res}, envmap, a texel about {args.pixels_per_texel:g} pixel, "
                     f"{args.variant}; each mode's error interpolated (log-log) at the exact filter's time for "
                     f"4, 16, 64 spp from its renders at {', '.join(map(str, args.spp))} spp; – where a mode's "
                     f"renders do not span the budget. Least error (bold) at most budgets: `{default}` "
                     f"({', '.join(f'{m} {w}' for m, w in wins.items())}).")}}
        path = results.record(args.record, {"cases": cases, "default": default, "wins": wins,
                                            "mean_log_error": mean_log, "res": args.res, "spp": args.spp,
                                            "ref_spp": args.ref_spp}, started=started, tables=tables)
        print(f"recorded {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
