"""Which encoder error predicts what a render shows, and the energy bound's calibration.

Two steps, each a subcommand:

``run``
    One evaluation (:func:`compressor.evaluate.pipeline.evaluate`: the
    material render, the resample, the compressions of every ``--quality``,
    the paper's sphere and the close-up at about one pixel per texel, the
    tensor errors) with the encoder's energy bound set by ``--energy``
    (``off``: no bound, the paper's SSIM alone; ``default``: the encoder's
    default; a number: that bound).  Its table lands in ``OUT/LABEL/``.
``report``
    Reads the rate-quality points of one or more runs and, for each
    candidate encoder error (aggregated over the texels of a file:
    ``1 - SSIM``, the energy error, the relative RMS, the luminance-weighted
    channel bias, the loss of the brightest 1 %), its Pearson and Spearman
    correlation with the close-up's mean CIEDE2000 across materials and
    qualities; a scatter PNG per candidate, the rate-distortion curves (C.R.4
    against close-up ΔE00) of every run per material, and the figures as
    ``docs/results/criterion.json`` (tables for ``tools/report.py``).

Example (the calibration materials at 32 x 32, the paper's criterion alone,
then the default)::

    python bench/criterion.py run --label ssim-only --energy off \\
        --materials wool metal fabric tiles lacquer brushed --quality 0.95 0.9 0.875 0.8 0.7
    python bench/criterion.py run --label energy-default --energy default \\
        --materials wool metal fabric tiles lacquer brushed --quality 0.95 0.9 0.875 0.8 0.7
    python bench/criterion.py report bench-out/criterion/ssim-only bench-out/criterion/energy-default
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
from pathlib import Path

import numpy as np

from btfcore.llvm import configure as _wire_llvm  # noqa: E402

_wire_llvm()  # Dr.Jit's libLLVM before anything imports drjit

#: Candidate encoder errors: (key, label, value from a point's tensor errors).
CANDIDATES = (
    ("ssim", "1 - vector SSIM (mean over texels)", lambda t: 1.0 - t["ssim_mean"]),
    ("energy", "energy error |1 - sum xy / sum x^2| (mean over texels)", lambda t: t["energy_mean"]),
    ("rel_rmse", "relative RMS of RGB", lambda t: t["rel_rmse"]),
    ("channel_bias", "|luminance-weighted channel bias| (largest channel)", lambda t: abs(t["channel_bias_max"])),
    ("peak", "1 - decoded/original of the brightest 1 %", lambda t: abs(1.0 - t["peak_ratio"])),
)


class OverrideCompress:
    """The evaluation's compression stage with an energy bound: fixed (``energy``) or per unit of
    ``1 - quality`` (``per_q``, as :data:`compressor.vq.thresholds.ENERGY_PER_Q` sets the default)."""

    def __init__(self, energy: float | None = None, per_q: float | None = None, refine: int = 0):
        self.energy, self.per_q, self.refine = energy, per_q, int(refine)
        #: what instances differ in, for the render cache's key
        key = {"energy": energy, "per_q": per_q}
        if self.refine:
            key["refine"] = self.refine
        self.stage_key = json.dumps(key)

    def __call__(self, resampled, *, scheme, quality, checkpoint=None, resume=False):
        from compressor import vq

        q = vq.EncoderSettings(quality=quality).quality
        if self.energy is None and self.per_q is None:  # the encoder's default bound
            over = {}
        else:
            over = {"energy": self.energy if self.per_q is None else self.per_q * (1.0 - q)}
        settings = vq.EncoderSettings(scheme=scheme, quality=q, thresholds=over, refine=self.refine)
        return vq.compress(resampled, settings, progress=True)


def cmd_run(a) -> int:
    from compressor.evaluate import pipeline

    if a.energy_per_q is not None:
        stages = pipeline.Stages(compress=OverrideCompress(per_q=float(a.energy_per_q), refine=a.refine))
    elif a.refine:
        energy = None if a.energy == "default" else (math.inf if a.energy == "off" else float(a.energy))
        stages = pipeline.Stages(compress=OverrideCompress(energy, refine=a.refine))
    elif a.energy == "default":
        stages = pipeline.Stages()
    else:
        stages = pipeline.Stages(compress=OverrideCompress(math.inf if a.energy == "off" else float(a.energy)))
    cfg = pipeline.EvalConfig(materials=list(a.materials), texels=a.texels, quality=[float(q) for q in a.quality],
                              spp=a.spp, schemes=tuple(int(str(s).rstrip("d")) for s in a.schemes),
                              resolution=a.resolution, scenes=("sphere",), lights=("point", "envmap"),
                              baselines=False, cache_dir=a.cache, jobs=a.jobs, closeup=True)
    out = pipeline.evaluate(cfg, Path(a.output) / a.label, stages)
    doc = json.loads(Path(out["table"]["json"]).read_text())
    doc.setdefault("criterion", {}).update(energy=a.energy, energy_per_q=a.energy_per_q, refine=a.refine)
    Path(out["table"]["json"]).write_text(json.dumps(doc, indent=1))
    print(f"{a.label}: {out['table']['md']}")
    return 0


def _rank(v):
    order = np.argsort(v, kind="stable")
    r = np.empty(len(v))
    r[order] = np.arange(len(v))
    return r


def correlations(x, y) -> dict:
    """Pearson ``r`` and Spearman ``rho`` of ``y`` on ``x``.

    Examples
    --------
    >>> c = correlations([1, 2, 3, 4], [2, 4, 6, 9])
    >>> round(c["pearson"], 3), c["spearman"]
    (0.991, 1.0)
    """
    x, y = np.asarray(x, float), np.asarray(y, float)
    if len(x) < 3 or np.std(x) == 0 or np.std(y) == 0:
        return {"pearson": None, "spearman": None, "n": len(x)}
    return {"pearson": float(np.corrcoef(x, y)[0, 1]), "spearman": float(np.corrcoef(_rank(x), _rank(y))[0, 1]),
            "n": len(x)}


def _points(run_dir: Path) -> list:
    doc = json.loads((run_dir / "table1.json").read_text())
    label = run_dir.name
    out = []
    for p in doc.get("rate_quality", []):
        if p.get("close_de_mean") is None or not p.get("tensor"):
            continue
        out.append(dict(p, run=label))
    return out


def cmd_report(a) -> int:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from compressor.results import record

    runs = [Path(r) for r in a.runs]
    pts = [p for r in runs for p in _points(r)]
    if not pts:
        print("criterion report: no points with close-up and tensor errors in " + ", ".join(map(str, runs)),
              file=sys.stderr)
        return 2
    y = np.array([p["close_de_mean"] for p in pts])
    figdir = Path(a.figures)
    figdir.mkdir(parents=True, exist_ok=True)
    mats = sorted({p["material"] for p in pts})
    colours = {m: plt.get_cmap("tab10")(i % 10) for i, m in enumerate(mats)}
    markers = {r.name: mk for r, mk in zip(runs, "os^Dv<>")}
    corr_rows, corr = [], {}
    fig, axes = plt.subplots(1, len(CANDIDATES), figsize=(4.0 * len(CANDIDATES), 3.8), squeeze=False)
    for ax, (key, label, fn) in zip(axes[0], CANDIDATES):
        x = np.array([fn(p["tensor"]) for p in pts])
        c = correlations(x, y)
        corr[key] = c
        per_run = {r.name: correlations([fn(p["tensor"]) for p in pts if p["run"] == r.name],
                                        [p["close_de_mean"] for p in pts if p["run"] == r.name]) for r in runs}
        corr_rows.append([label, f"{c['pearson']:.3f}" if c["pearson"] is not None else "–",
                          f"{c['spearman']:.3f}" if c["spearman"] is not None else "–", str(c["n"])]
                         + [f"{per_run[r.name]['pearson']:.3f}" if per_run[r.name]["pearson"] is not None else "–"
                            for r in runs])
        for p, xv in zip(pts, x):
            ax.scatter(xv, p["close_de_mean"], color=colours[p["material"]], marker=markers[p["run"]], s=28)
        ax.set_xlabel(label, fontsize=8)
        ax.set_title(f"r {c['pearson']:.2f}, rho {c['spearman']:.2f}" if c["pearson"] is not None else key,
                     fontsize=9)
        ax.axhline(1.0, color="0.6", lw=0.8, ls="--")
    axes[0][0].set_ylabel("close-up mean CIEDE2000")
    handles = [plt.Line2D([], [], color=colours[m], marker="o", ls="", label=m) for m in mats]
    handles += [plt.Line2D([], [], color="k", marker=markers[r.name], ls="", label=r.name) for r in runs]
    fig.legend(handles=handles, loc="lower center", ncol=min(8, len(handles)), fontsize=8)
    fig.tight_layout(rect=(0, 0.12, 1, 1))
    scatter = figdir / f"{a.name}_scatter.png"
    fig.savefig(scatter, dpi=90)
    plt.close(fig)
    # rate-distortion: C.R.4 against close-up ΔE00, one panel per material, one line per run
    fig, axes = plt.subplots(1, len(mats), figsize=(3.6 * len(mats), 3.4), squeeze=False)
    for ax, m in zip(axes[0], mats):
        for r in runs:
            q = sorted([p for p in pts if p["material"] == m and p["run"] == r.name], key=lambda p: p["cr4"])
            if q:
                ax.plot([p["close_de_mean"] for p in q], [p["cr4"] for p in q], marker=markers[r.name], label=r.name)
        ax.axvline(1.0, color="0.6", lw=0.8, ls="--")
        ax.set_title(m, fontsize=9)
        ax.set_xlabel("close-up mean CIEDE2000", fontsize=8)
    axes[0][0].set_ylabel("C.R.4 (1:N)")
    axes[0][0].legend(fontsize=7)
    fig.tight_layout()
    rd = figdir / f"{a.name}_rate_distortion.png"
    fig.savefig(rd, dpi=90)
    plt.close(fig)
    point_rows = [[p["run"], p["material"], f"{p['scheme']}D", f"{p['quality']:g}", f"1:{p['cr4']:.1f}",
                   f"{p['close_de_mean']:.2f}", f"{p['close_mssim']:.3f}", f"{p['de_mean']:.2f}",
                   f"{p['tensor']['ssim_mean']:.4f}", f"{p['tensor']['energy_mean']:.4f}",
                   f"{100 * p['tensor']['channel_bias_max']:+.1f} %", f"{p['tensor']['peak_ratio']:.3f}",
                   f"{p['tensor']['max_abs']:.3f}"]
                  for p in sorted(pts, key=lambda p: (p["run"], p["material"], -p["quality"]))]
    tables = {
        "correlation": {"columns": ["encoder error", "Pearson r", "Spearman rho", "points"]
                        + [f"r ({r.name})" for r in runs], "rows": corr_rows,
                        "note": "Correlation of each candidate encoder error (the file's tensor, aggregated over "
                                "texels) with the close-up's mean CIEDE2000, over every material and quality of "
                                "the runs."},
        "points": {"columns": ["run", "material", "scheme", "quality", "C.R.4", "close ΔE", "close MSSIM",
                               "sphere ΔE", "tensor SSIM", "energy err.", "channel bias", "brightest 1 %",
                               "max |d|"], "rows": point_rows},
    }
    path = record(a.name, {"correlation": corr, "points": pts, "runs": [r.name for r in runs],
                           "figures": [os.fspath(scatter), os.fspath(rd)], "tables": tables},
                  command="python bench/criterion.py report " + " ".join(a.runs))
    for row in corr_rows:
        print(" | ".join(row))
    print(f"figures: {scatter}, {rd}\nresults: {path}")
    return 0


def _material_set(name: str) -> str:
    """``calibration`` or ``held-out`` (:func:`compressor.synth.materials.material_set`; ``pebbles_jpg``: its
    material's), ``other`` for a material of neither set."""
    from btfcore.errors import ConfigError
    from compressor.synth import materials

    try:
        return materials.material_set(name.replace("_", "-"))
    except (ConfigError, ValueError, KeyError):
        return "other"


def _pick(spec: str):
    """``RUN_DIR:QUALITY`` -> (label, points of that quality by material)."""
    run, _, q = spec.rpartition(":")
    pts = _points(Path(run))
    q = float(q)
    return Path(run).name, {p["material"]: p for p in pts if abs(float(p["quality"]) - q) < 1e-9}


def cmd_compare(a) -> int:
    """Per material, before and after: ratio, renders, tensor errors (docs/results/NAME.json)."""
    from compressor.results import record

    sides = [_pick(x) for x in a.sides]
    mats = sorted({m for _, by in sides for m in by}, key=lambda m: (_material_set(m), m))
    rows = []
    for m in mats:
        for label, by in sides:
            p = by.get(m)
            if p is None:
                continue
            t = p["tensor"]
            rows.append([m, _material_set(m), label, f"{p['quality']:g}", f"1:{p['cr4']:.1f}", f"1:{p['hc']:.1f}",
                         f"{p['close_de_mean']:.2f}", f"{p['close_mssim']:.3f}", f"{p['de_mean']:.2f}",
                         f"{p['mssim']:.3f}", " / ".join(f"{100 * v:+.1f}" for v in t["channel_bias"]) + " %",
                         f"{t['rel_rmse']:.3f}", f"{t['max_abs']:.3f}", f"{t['energy_mean']:.4f}",
                         f"{t['peak_ratio']:.3f}"])
    table = {"columns": ["material", "set", "run", "quality", "C.R.4", "HC", "close ΔE", "close MSSIM", "sphere ΔE",
                         "sphere MSSIM", "channel bias R / G / B", "rel. RMS", "max |d|", "energy err.",
                         "brightest 1 %"], "rows": rows,
             "note": "Close: the sphere at about one pixel per texel under a point light and the environment map; "
                     "sphere: the paper's sphere at the run's resolution; tensor errors of the file against its "
                     "resampled source (docs/fidelity.md)."}
    path = record(a.name, {"sides": a.sides, "tables": {"materials": table},
                           "points": {label: by for label, by in sides}},
                  command="python bench/criterion.py compare " + " ".join(a.sides) + f" --name {a.name}")
    for r in rows:
        print(" | ".join(r))
    print(f"results: {path}")
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run", help="one evaluation with an energy bound")
    r.add_argument("--label", required=True)
    r.add_argument("--refine", type=int, default=0, help="refinement passes of every compression (default: 0)")
    r.add_argument("--energy", default="default", help="off, default or a bound (default: %(default)s)")
    r.add_argument("--energy-per-q", type=float, default=None,
                   help="the bound per unit of 1 - quality instead of --energy (the default's form)")
    r.add_argument("--materials", nargs="+", default=["wool", "metal", "fabric", "tiles"])
    r.add_argument("--quality", nargs="+", default=["0.95", "0.9", "0.875", "0.8", "0.7"])
    r.add_argument("--schemes", nargs="+", default=["2d"])
    r.add_argument("--texels", type=int, default=32)
    r.add_argument("--spp", type=int, default=16)
    r.add_argument("--resolution", type=int, default=96)
    r.add_argument("--cache", default=".cache")
    r.add_argument("--jobs", type=int, default=1)
    r.add_argument("-o", "--output", default="bench-out/criterion")
    r.set_defaults(func=cmd_run)
    p = sub.add_parser("report", help="correlations, scatter and rate-distortion figures of runs")
    p.add_argument("runs", nargs="+")
    p.add_argument("--name", default="criterion", help="docs/results/NAME.json (default: %(default)s)")
    p.add_argument("--figures", default="docs/img")
    p.set_defaults(func=cmd_report)
    c = sub.add_parser("compare", help="per material, before and after (RUN_DIR:QUALITY each)")
    c.add_argument("sides", nargs="+")
    c.add_argument("--name", default="fidelity", help="docs/results/NAME.json (default: %(default)s)")
    c.set_defaults(func=cmd_compare)
    a = ap.parse_args(argv)
    return a.func(a)


if __name__ == "__main__":
    sys.exit(main())
