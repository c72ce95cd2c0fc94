"""Benchmark of the MLVQ encoder on a rendered material, all figures from one run.

* texels/s of the OpenCL encoder beside the numpy reference (same input, same
  settings, run one after the other in this process): the ratio;
* per scheme: C.R.4, HC, stored (the file's size, mode 2 included), texel vector SSIM (mean, min) and relative RMS error
  of the decoded RGB;
* preselected (L2 top-K) against exhaustive search: ratio and error;
* one codebook set against row bands merged (``--bands-list``, scheme 2d):
  ratio, error and time side by side;
* a rate-quality plot (C.R.4 against mean texel SSIM over several --quality
  values) written to docs/img/rate_quality.png;
* ``--compare A.mlvq B.mlvq ...``: instead of all that, the same sizes and
  errors of files already written by ``mlvq compress`` from ``--input`` (for
  runs too long to repeat here, such as exhaustive search at 64 x 64).

Usage::

    POCL_MAX_PTHREAD_COUNT=1 nice .venv/bin/python bench/compress.py --material wool --texels 8 [--crop 4]
    .venv/bin/python bench/compress.py --input some.resampled.btfc
    .venv/bin/python bench/compress.py --input some.resampled.btfc --compare exhaustive.mlvq pruned.mlvq

Nothing here is a test: numbers depend on the machine and its load.
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

import _record  # bench/_record.py: the figures kept as docs/results/NAME.json
from compressor.metrics import tensor_errors
from compressor.vq import DEFAULT_QUALITY, EncoderSettings, compress
from btfcore.sizes import size_report


def load(args):
    """The resampled tensor (H, W, 16, 7, 11, 11, 3) float32 and its HDR flag."""
    from compressor.readers import read_btf
    from compressor.resample import resample

    path = args.input
    tmp = None
    if path is None:
        tmp = tempfile.mkdtemp(prefix="bench-compress-")
        path = os.path.join(tmp, f"{args.material}.btfc")
        subprocess.run([sys.executable, "-m", "compressor.cli", "synth", args.material, "--texels", str(args.texels),
                        "-o", path, "--no-progress"], check=True)
    btf = read_btf(path, progress=False)
    if btf.kind != "resampled":
        btf = resample(btf, None, dtype="float32", progress=False)
    data = btf.data  # crop first: a 256 x 256 float16 file is 5.3 GB mapped, 10.7 GB as float32
    if args.crop:
        data = data[: args.crop, : args.crop]
    if args.rows_every > 1:
        data = data[:: args.rows_every]
    if args.rows:
        data = data[: args.rows]
    return np.ascontiguousarray(data, dtype=np.float32), bool(btf.hdr)


def errors(data, m):
    """Mean and min texel vector SSIM of the luminance, and relative RMS error of the RGB.

    All three from :func:`compressor.metrics.tensor_errors`, the project's one
    definition (it also gives the chroma error: ``mlvq info FILE --against``).
    """
    e = tensor_errors(data, m)
    return e["ssim_mean"], e["ssim_min"], e["rel_rmse"]


#: The keywords of :func:`run` that are encoder settings (the rest say how the encoder runs).
SETTINGS = ("scheme", "quality", "preselect", "bands", "thresholds", "chroma_mode")


def run(data, hdr, **kw):
    """Compress ``data`` with ``kw`` (settings and run keywords together); ``(codebooks, seconds)``."""
    settings = EncoderSettings(**{k: v for k, v in kw.items() if k in SETTINGS})
    t = time.perf_counter()
    m = compress(data, settings, hdr=hdr, progress=False, **{k: v for k, v in kw.items() if k not in SETTINGS})
    return m, time.perf_counter() - t


def compare(data, files, record_as="", started=None):
    """Sizes, errors and recorded encoder settings of ``.mlvq`` files compressed from ``data``."""
    from btfcore.mlvq_format import read_mlvq

    print("file                 C.R.4     HC       stored   SSIM mean  SSIM min  rel.RMS   preselect  encode s")
    rows = []
    for f in files:
        m = read_mlvq(f)
        if (m.height, m.width) != data.shape[:2]:
            sys.exit(f"{f}: {m.height} x {m.width} texels, but the input has {data.shape[0]} x {data.shape[1]}")
        rep = size_report(m)
        s_mean, s_min, rel = errors(data, m)
        md = m.metadata
        print(f"{os.path.basename(f):<20} 1:{rep['cr4']:<7.2f} 1:{rep['hc']:<6.2f} 1:{rep['stored']:<6.2f} "
              f"{s_mean:.4f}     {s_min:.4f}    {rel:.4f}    {md.get('preselect', '?'):<10} "
              f"{md.get('time_s', float('nan')):.1f}", flush=True)
        rows.append((os.path.basename(f), _record.ratio(rep["cr4"]), _record.ratio(rep["hc"]),
                     _record.ratio(rep["stored"]), round(s_mean, 4), round(s_min, 4), round(rel, 4),
                     md.get("preselect"), md.get("time_s")))
    _record.save(record_as, {"files": rows},
                 {"compare": _record.table(["file", "C.R.4", "HC", "stored", "SSIM mean", "SSIM min", "rel. RMS",
                                            "preselect", "encode s"], rows)}, started)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--material", default="wool")
    ap.add_argument("--texels", type=int, default=8, help="rendered size (texels per side)")
    ap.add_argument("--input", help="use this BTF instead of rendering")
    ap.add_argument("--crop", type=int, default=0, help="use only the top-left CROP x CROP texels")
    ap.add_argument("--rows", type=int, default=0, help="use only the top ROWS rows (full width)")
    ap.add_argument("--rows-every", type=int, default=1, metavar="K",
                    help="use every K-th row (before --rows): a sample spread over a large material")
    ap.add_argument("--quality", type=float, default=DEFAULT_QUALITY)
    ap.add_argument("--sweep", default="0.7,0.8,0.9,0.95", help="qualities of the rate-quality plot")
    ap.add_argument("--plot", default=os.path.join(os.path.dirname(__file__), "..", "docs", "img", "rate_quality.png"))
    ap.add_argument("--bands-list", default="1,4", help="band counts compared side by side (scheme 2d)")
    ap.add_argument("--jobs", type=int, default=1, help="processes for the band runs")
    ap.add_argument("--bands", type=int, default=1,
                    help="row bands (in --jobs processes) for the schemes and preselect parts, both sides alike")
    ap.add_argument("--skip", default="", help="comma list of parts to skip: backends,schemes,preselect,bands,sweep")
    ap.add_argument("--compare", nargs="+", metavar="FILE.mlvq",
                    help="only report sizes and errors of these files, compressed from --input")
    _record.add_option(ap, "compress")
    args = ap.parse_args(argv)
    started = _record.start()
    skip = set(filter(None, args.skip.split(",")))
    data, hdr = load(args)
    if args.compare:
        return compare(data, args.compare, args.record, started)
    figures, tables = {"input": os.path.basename(args.input) if args.input else args.material,
                       "texels": list(data.shape[:2]), "hdr": hdr, "quality": args.quality}, {}
    cols = ["C.R.4", "HC", "stored", "SSIM mean", "SSIM min", "rel. RMS", "seconds"]

    def cells(m, t):
        rep = size_report(m)
        s_mean, s_min, rel = errors(data, m)
        return [_record.ratio(rep["cr4"]), _record.ratio(rep["hc"]), _record.ratio(rep["stored"]), round(s_mean, 4),
                round(s_min, 4), round(rel, 4), round(t, 1)]
    N = data.shape[0] * data.shape[1]
    print(f"input: {args.input or args.material} {data.shape[0]}x{data.shape[1]} texels, hdr={hdr}, "
          f"quality {args.quality}")

    if "backends" not in skip:
        m_np, t_np = run(data, hdr, scheme=2, quality=args.quality, backend="numpy")
        m_cl, t_cl = run(data, hdr, scheme=2, quality=args.quality, backend="opencl")
        same = bool(np.array_equal(m_np.texel_index, m_cl.texel_index)
                    and m_np.codebook_sizes() == m_cl.codebook_sizes())
        print(f"backends (scheme 2d): numpy {N / t_np:.2f} texels/s, opencl {N / t_cl:.2f} texels/s "
              f"({m_cl.metadata['device']}), ratio opencl/numpy {t_np / t_cl:.2f}x, same codebooks: {same}")
        figures["backends"] = {"numpy_texels_per_s": N / t_np, "opencl_texels_per_s": N / t_cl,
                               "device": m_cl.metadata["device"], "same_codebooks": same}
        tables["backends"] = _record.table(
            ["backend", "texels/s", "time / numpy's", "same codebooks"],
            [("numpy", round(N / t_np, 2), 1.0, "–"), (f"opencl ({m_cl.metadata['device']})", round(N / t_cl, 2),
                                                       round(t_cl / t_np, 2), "yes" if same else "no")],
            "Scheme 2d, one after the other in one process on the same input.")

    if "schemes" not in skip:
        print("scheme  C.R.4     HC       stored   SSIM mean  SSIM min  rel.RMS   time s")
        tables["schemes"] = _record.table(["scheme"] + cols, [])
        for k in (1, 2, 3, 4):
            m, t = run(data, hdr, scheme=k, quality=args.quality, backend="numpy", bands=args.bands, jobs=args.jobs)
            rep = size_report(m)
            s_mean, s_min, rel = errors(data, m)
            print(f"{k}d      1:{rep['cr4']:<7.1f} 1:{rep['hc']:<6.1f} 1:{rep['stored']:<6.1f} {s_mean:.4f}     {s_min:.4f}    "
                  f"{rel:.4f}    {t:.1f}")
            tables["schemes"]["rows"].append([f"{k}d"] + cells(m, t))

    if "preselect" not in skip:
        print("search       C.R.4     HC       stored   SSIM mean  SSIM min  rel.RMS   time s")
        tables["preselect"] = _record.table(["search"] + cols, [])
        for name, pre in (("exhaustive", 0), ("L2 top-16", 16)):
            m, t = run(data, hdr, scheme=2, quality=args.quality, backend="numpy", preselect=pre, bands=args.bands,
                       jobs=args.jobs)
            rep = size_report(m)
            s_mean, s_min, rel = errors(data, m)
            print(f"{name:<12} 1:{rep['cr4']:<7.2f} 1:{rep['hc']:<6.2f} 1:{rep['stored']:<6.2f} {s_mean:.4f}     "
                  f"{s_min:.4f}    {rel:.4f}    {t:.1f}", flush=True)
            tables["preselect"]["rows"].append([name] + cells(m, t))

    if "bands" not in skip:
        print("bands  C.R.4     HC       stored   SSIM mean  rel.RMS   time s   biggest book")
        tables["bands"] = _record.table(["bands"] + cols + ["biggest book"], [])
        for nb in (int(b) for b in args.bands_list.split(",")):
            m, t = run(data, hdr, scheme=2, quality=args.quality, backend="numpy", bands=nb, jobs=args.jobs)
            rep = size_report(m)
            s_mean, _, rel = errors(data, m)
            big = max((v, k) for k, v in m.codebook_sizes().items() if k != "texels")
            print(f"{nb:<6} 1:{rep['cr4']:<7.1f} 1:{rep['hc']:<6.1f} 1:{rep['stored']:<6.1f} {s_mean:.4f}     {rel:.4f}    {t:<8.1f} "
                  f"{big[1]} {big[0]}")
            tables["bands"]["rows"].append([nb] + cells(m, t) + [f"{big[1]} {big[0]}"])

    if "sweep" not in skip:
        qs = [float(q) for q in args.sweep.split(",")]
        pts = {}
        for k in (1, 2, 3, 4):
            for q in qs:
                m, _ = run(data, hdr, scheme=k, quality=q, backend="numpy")
                pts.setdefault(k, []).append((size_report(m)["cr4"], errors(data, m)[0], q))
                print(f"sweep {k}d quality {q}: C.R.4 1:{pts[k][-1][0]:.0f}, SSIM {pts[k][-1][1]:.4f}")
        figures["sweep"] = {f"{k}d": [{"cr4": a, "ssim_mean": b, "quality": q} for a, b, q in p] for k, p in pts.items()}
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        from btfcore.atomic import atomic_path

        fig, ax = plt.subplots(figsize=(5, 3.4), dpi=100)
        for k, p in pts.items():
            ax.plot([a for a, _, _ in p], [b for _, b, _ in p], "o-", label=f"{k}D")
        for a, b, q in pts[2]:
            ax.annotate(f"q={q}", (a, b), fontsize=7, textcoords="offset points", xytext=(3, -9))
        ax.set_xscale("log")
        # plain ratios on the log axis; the default labels (4 x 10^0 ...) run into each other
        from matplotlib.ticker import FuncFormatter, LogLocator

        ax.xaxis.set_major_locator(LogLocator(subs=(1.0, 2.0, 5.0)))
        ax.xaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
        ax.xaxis.set_minor_formatter(FuncFormatter(lambda v, _: ""))
        ax.set_xlabel("compression ratio C.R.4 (1:x)")
        ax.set_ylabel("mean texel vector SSIM")
        ax.set_title(f"{args.input and os.path.basename(args.input) or args.material}, "
                     f"{data.shape[0]}x{data.shape[1]} texels", fontsize=9)
        ax.grid(True, alpha=0.3)
        ax.legend(title="scheme", fontsize=8)
        fig.tight_layout()
        with atomic_path(args.plot) as tmp:
            fig.savefig(tmp)
        print(f"wrote {os.path.normpath(args.plot)}")
    _record.save(args.record, figures, tables, started)


if __name__ == "__main__":
    main()
