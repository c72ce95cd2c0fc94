"""Rate-distortion of encoder settings on renders: the measurements the default quality is chosen from.

For each resampled material and each encoder setting (a quality, and
optionally expert overrides given as a named variant), compress, render the
four images of the evaluation (sphere and bunny, environment map and point
light) from the file, and score them against the renders of the uncompressed
material with the evaluation's own measures (:func:`compressor.evaluate.pipeline.score`:
MSSIM as the paper's Table 1, CIEDE2000 mean and 95th percentile over the
object's pixels), beside the file's tensor errors
(:func:`compressor.metrics.tensor_errors`) and its sizes.  It prints one row
per run and a verdict against the faithfulness criterion (``--max-de``,
``--min-mssim``), and draws C.R.4 against MSSIM and against mean ΔE.

Usage::

    .venv/bin/python bench/calibrate.py --inputs wool64r.btfc metal64r.btfc --quality 0.95 0.9 0.85 0.8 \\
        --variant old='{"thresholds": {"1": 0.958, "2": 0.944, "3": 0.925}}' --png docs/img/calibration.png

Compressed files and renders are cached under ``--cache`` (keyed on the
material file, the settings and the encoder's source), so an interrupted
sweep resumes.  Nothing here is a test.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

import _record  # bench/_record.py: the figures kept as docs/results/NAME.json

ROOT = Path(__file__).resolve().parents[1]


#: The settings of the encoder as issue 15 found it (2026-12-13): per-level thresholds shrinking by 0.75
#: below the texel, chroma as the largest difference at 0.5 (1 - q) (``thresholds.CHROMA_PER_Q_OTHER["max"]``).
RULES = {"2026-12-13": lambda q: {"chroma_mode": "max",
                                  "thresholds": {lv: 1.0 - (1.0 - q) * 0.75 ** (4 - lv) for lv in (1, 2, 3)}}}


def _settings(kw: dict, q: float) -> dict:
    """compress() arguments of a variant at quality ``q`` (a ``"rule"`` expands into its settings)."""
    kw = dict(kw)
    rule = kw.pop("rule", None)
    if rule is not None:
        if rule not in RULES:
            raise SystemExit(f"calibrate: unknown rule {rule!r}; known: {', '.join(RULES)}")
        base = RULES[rule](q)
        kw = {**base, **kw, "thresholds": {**base.get("thresholds", {}), **kw.get("thresholds", {})}}
    return kw


def _overrides(d: dict) -> dict:
    out = dict(d)
    if "thresholds" in out:
        out["thresholds"] = {int(k) if str(k).isdigit() else k: v for k, v in out["thresholds"].items()}
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--inputs", nargs="+", default=[], help="resampled .btfc files")
    ap.add_argument("--from-json", nargs="+", default=[], metavar="ROWS.json",
                    help="draw --png from the rows of earlier runs (their --json) instead of measuring")
    ap.add_argument("--quality", type=float, nargs="+", default=[0.9])
    ap.add_argument("--scheme", type=int, nargs="+", default=[2])
    ap.add_argument("--variant", action="append", default=[], metavar="NAME=JSON",
                    help="named extra compress() arguments, e.g. max='{\"chroma_mode\": \"max\"}'; repeatable "
                         "(default: one variant, the encoder's defaults)")
    ap.add_argument("--spp", type=int, default=32)
    ap.add_argument("--resolution", type=int, default=128)
    ap.add_argument("--max-de", type=float, default=1.0, help="faithful: mean ΔE00 at most this (default 1)")
    ap.add_argument("--min-mssim", type=float, default=0.95, help="faithful: MSSIM at least this (default 0.95)")
    ap.add_argument("--no-noise-floor", action="store_true",
                    help="skip the second set of reference renders (seed + 1) that measures the renders' noise floor")
    ap.add_argument("--cache", default=str(ROOT / ".cache" / "calibrate"))
    ap.add_argument("--png", default=None)
    ap.add_argument("--json", default=None, help="write every row here")
    _record.add_option(ap, "calibrate")
    args = ap.parse_args(argv)
    started = _record.start()
    if args.from_json:
        rows = [r for f in args.from_json for r in json.load(open(f))]
        if args.png:
            _plot(rows, args)
        return 0
    if not args.inputs:
        ap.error("--inputs or --from-json is required")

    from btfcore.llvm import configure as _wire_llvm  # noqa: E402
    _wire_llvm()  # Dr.Jit's libLLVM before anything imports drjit
    from compressor import metrics
    from btfcore.container import open_btf
    from compressor.evaluate import pipeline
    from compressor.evaluate.masks import stand_in_btf
    from btfcore.mlvq_format import read_mlvq, write_mlvq
    from btfcore.sizes import size_report
    from compressor.vq import EncoderSettings, compress

    variants = [("default", {})]
    if args.variant:
        variants = []
        for spec in args.variant:
            name, _, js = spec.partition("=")
            variants.append((name, _overrides(json.loads(js) if js else {})))
    cache = Path(args.cache)
    (cache / "files").mkdir(parents=True, exist_ok=True)
    cfg = pipeline.EvalConfig(spp=args.spp, resolution=args.resolution, cache_dir=os.fspath(cache), baselines=False)
    stages = pipeline.Stages()
    imgs = pipeline._images(cfg)
    from compressor.evaluate.cache import encoder_digest

    digest = encoder_digest()[:12]  # the encoder's source and what it imports: files of another encoder miss
    rows = []
    for inp in args.inputs:
        res = open_btf(inp)
        name = Path(inp).stem
        ref = {k: pipeline.cached_render(stages, cfg, Path(inp), *k, seed=cfg.seed) for k in imgs}
        stand_in = stand_in_btf(cache / "materials")
        masks = {k: stages.mask(k[0], stand_in, light=k[1], resolution=cfg.resolution) for k in imgs}
        if not args.no_noise_floor:
            noise = {k: pipeline.cached_render(stages, cfg, Path(inp), *k, seed=cfg.seed + 1) for k in imgs}
            floor = pipeline.score(ref, noise, masks)
            print(f"{name}: noise floor MSSIM {floor['mssim']:.4f}, ΔE {floor['de_mean']:.2f} "
                  f"(two reference renders, seeds {cfg.seed} and {cfg.seed + 1}, {args.spp} spp)", flush=True)
            rows.append({"material": name, "variant": "noise floor", "scheme": None, "quality": None,
                         "mssim": floor["mssim"], "de_mean": floor["de_mean"], "de_p95": floor["de_p95"]})
        st = os.stat(inp)
        for vname, kw in variants:
            for k in args.scheme:
                for q in args.quality:
                    kwq = _overrides(_settings(kw, q))
                    kw_key = {**kwq, "thresholds": {str(a): v for a, v in kwq.get("thresholds", {}).items()}}
                    key = hashlib.sha256(json.dumps([os.path.abspath(inp), st.st_size, st.st_mtime_ns, k, q,
                                                     kw_key, digest], sort_keys=True, default=str).encode()).hexdigest()[:16]
                    path = cache / "files" / f"{name}-{vname}-{k}d-q{q:g}-{key}.mlvq"
                    if path.is_file():
                        m = read_mlvq(path)
                    else:
                        t0 = time.perf_counter()
                        m = compress(res, EncoderSettings(scheme=k, quality=q, **kwq), progress=False)
                        m.metadata["calibrate_time_s"] = time.perf_counter() - t0
                        write_mlvq(path, m)
                    rendered = {kk: pipeline.cached_render(stages, cfg, path, *kk, seed=cfg.seed) for kk in imgs}
                    sc = pipeline.score(ref, rendered, masks)
                    tens = metrics.tensor_errors(res, m)
                    rep = size_report(m)
                    row = {"material": name, "variant": vname, "scheme": k, "quality": q, "cr4": rep["cr4"],
                           "hc": rep["hc"], "stored": rep["stored"], "mssim": sc["mssim"], "de_mean": sc["de_mean"],
                           "de_p95": sc["de_p95"], "images": sc["mssim_images"], "de_images": sc["de_images"],
                           "tensor": tens, "time_s": m.metadata.get("calibrate_time_s", m.metadata.get("time_s")),
                           "books": m.codebook_sizes(), "fallbacks": m.metadata.get("fallbacks")}
                    row["faithful"] = bool(sc["de_mean"] <= args.max_de and sc["mssim"] >= args.min_mssim)
                    rows.append(row)
                    print(f"  {vname:>10s} {k}d q {q:<5g} C.R.4 1:{rep['cr4']:7.1f} HC 1:{rep['hc']:7.1f}  "
                          f"MSSIM {sc['mssim']:.4f}  ΔE {sc['de_mean']:.2f} (p95 {sc['de_p95']:.2f})  "
                          f"tensor: rel RMS {tens['rel_rmse']:.3f} SSIM {tens['ssim_mean']:.3f}/{tens['ssim_min']:.3f} "
                          f"chroma ΔE {tens['chroma_de_mean']:.2f}  {'faithful' if row['faithful'] else '-'}",
                          flush=True)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=1, default=float)
    _record.save(args.record, {"spp": args.spp, "resolution": args.resolution, "max_de": args.max_de,
                               "min_mssim": args.min_mssim, "rows": rows},
                 {"calibrate": _record.table(
                     ["material", "variant", "scheme", "q", "C.R.4", "HC", "MSSIM", "ΔE00 mean", "ΔE00 p95",
                      "tensor rel. RMS", "texel SSIM", "tensor chroma ΔE", "faithful"],
                     [(r["material"], r["variant"], f"{r['scheme']}d" if r["scheme"] else None, r["quality"],
                       _record.ratio(r.get("cr4")), _record.ratio(r.get("hc")), round(r["mssim"], 4),
                       round(r["de_mean"], 2), round(r["de_p95"], 2),
                       *((round(r["tensor"]["rel_rmse"], 3), round(r["tensor"]["ssim_mean"], 3),
                          round(r["tensor"]["chroma_de_mean"], 2)) if "tensor" in r else (None,) * 3),
                       ("yes" if r["faithful"] else "no") if "faithful" in r else None) for r in rows],
                     f"Renders {args.resolution} x {args.resolution} px, {args.spp} spp, sphere and bunny under "
                     f"the environment map and the point light; faithful: mean ΔE00 <= {args.max_de:g} and "
                     f"MSSIM >= {args.min_mssim:g}.")}, started)
    if args.png:
        _plot(rows, args)
    return 0


def _plot(rows, args):
    """One column per material: mean ΔE00 (top) and MSSIM (bottom) of the renders against C.R.4, a line per variant."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    mats = list(dict.fromkeys(r["material"] for r in rows))
    fig, axes = plt.subplots(2, len(mats), figsize=(4.2 * len(mats), 7.2), squeeze=False)
    for j, mat in enumerate(mats):
        a1, a2 = axes[0, j], axes[1, j]
        groups = {}
        for r in rows:
            if r["material"] != mat:
                continue
            if r["scheme"] is None:
                a1.axhline(r["de_mean"], ls=":", lw=0.8, color="grey", label="noise floor (seed + 1)")
                a2.axhline(r["mssim"], ls=":", lw=0.8, color="grey")
                continue
            groups.setdefault((r["variant"], r["scheme"]), []).append(r)
        for (var, k), pts in sorted(groups.items()):
            pts = sorted(pts, key=lambda r: r["cr4"])
            lab = f"{var} {k}d"
            a1.plot([p["cr4"] for p in pts], [p["de_mean"] for p in pts], "o-", label=lab)
            a2.plot([p["cr4"] for p in pts], [p["mssim"] for p in pts], "o-", label=lab)
            for p in pts:
                a1.annotate(f"{p['quality']:g}", (p["cr4"], p["de_mean"]), fontsize=7, xytext=(2, 2),
                            textcoords="offset points")
        a1.axhline(args.max_de, color="k", lw=0.8)
        a2.axhline(args.min_mssim, color="k", lw=0.8)
        a1.set_title(mat)
        for a, yl in ((a1, "mean CIEDE2000 of the renders"), (a2, "MSSIM of the renders")):
            a.set_xscale("log")
            a.set_xlabel("C.R.4 (1 : x)")
            a.set_ylabel(yl)
            a.grid(True, which="both", alpha=0.3)
        a1.legend(fontsize=7)
    fig.suptitle("rate-distortion on renders (labels: quality; solid black: the faithfulness bars)")
    fig.tight_layout()
    fig.savefig(args.png, dpi=110)
    print(f"wrote {args.png}")


if __name__ == "__main__":
    sys.exit(main())
