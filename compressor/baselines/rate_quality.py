"""Rate-quality sweep: BTF-level SSIM against compression ratio, MLVQ beside FMF and local PCA.

One material, one figure (``docs/img/baselines/rate_quality_<material>.png``):

* FMF and local PCA over a sweep of component counts: every count ``nc`` of
  :func:`default_components` gives a byte budget ``fmf.file_bytes(nc)``, and
  both baselines are encoded at that budget by :func:`compressor.baselines.run`
  (so the two curves are sampled at the same sizes);
* MLVQ, when the encoder (:func:`compressor.vq.compress`) is importable,
  over a few ``--quality`` values per scheme: C.R.4 per scheme, and MLVQ+HC
  (per quality, the scheme with the largest Huffman-coded ratio).

Every point is measured the same way (:func:`compressor.baselines.metrics.btf_errors`
against the resampled original): the compressor's vector SSIM, scale-invariant,
and RMSE.  Ratios are raw UBO2003 bytes (:func:`btfcore.sizes.raw_bytes`)
over the stored bytes: a baseline's whole payload file, MLVQ's C.R.4 or HC
accounting (:func:`btfcore.sizes.size_report`).
"""
from __future__ import annotations

import os
import tempfile
import time

import numpy as np
from tqdm import tqdm

from btfcore.atomic import atomic_path
from btfcore.container import BTF
from btfcore.errors import ConfigError
from . import fmf
from .metrics import btf_errors

#: ``--quality`` values swept for MLVQ by default.
DEFAULT_QUALITIES = (0.7, 0.8, 0.9, 0.95)
#: MLVQ schemes swept by default (1D..4D separation).
DEFAULT_SCHEMES = (1, 2, 3, 4)


def default_components(n_texels: int, hdr: bool = False, n_points: int = 6, min_ratio: float = 2.0) -> list[int]:
    """Geometric FMF component counts from 1 up to the largest whose ratio is still ``min_ratio``.

    Below a ratio of about 2 a factorization stores as many bytes as the raw
    data; no codec of interest works there.  At least ``[1]``.
    """
    from .metrics import raw_bytes

    top = 1
    while top < n_texels and fmf.file_bytes(top + 1, n_texels) * min_ratio <= raw_bytes(n_texels, hdr):
        top += 1
    ncs = np.unique(np.round(np.geomspace(1, top, n_points)).astype(int))
    return [int(n) for n in ncs]


def baseline_points(resampled, *, components=None, methods=("fmf", "pca"), out_dir=None,
                    progress: bool = True) -> list[dict]:
    """FMF and local PCA at the byte sizes of FMF with ``components`` components.

    Parameters
    ----------
    resampled : btfcore.container.BTF
    components : sequence of int, optional
        FMF component counts (default :func:`default_components`).
    methods : sequence of {"fmf", "pca"}
    out_dir : str, optional
        Where the decoded ``.btfc`` files go (a temporary folder, removed, if omitted).
    progress : bool

    Returns
    -------
    list of dict
        ``series`` (``"FMF"``, ``"PCA"``), ``ratio``, ``bytes``, ``ssim``,
        ``rmse``, ``rel_rmse``, ``encode_s``, ``decode_s``, ``config``.
    """
    from . import run

    T = resampled.n_texels
    components = list(components or default_components(T, resampled.hdr))
    budgets = {f"nc{n}": fmf.file_bytes(n, T) for n in components}
    with tempfile.TemporaryDirectory(prefix="rq-") as tmp:
        rows = run(resampled, budgets, out_dir or tmp, methods=methods, keep_payload=False, progress=progress)
    names = {"fmf": "FMF", "pca": "PCA"}
    return [{"series": names[r["method"]], **{k: r.get(k) for k in
             ("ratio", "bytes", "ssim", "rmse", "rel_rmse", "encode_s", "decode_s", "config")}}
            for r in rows if r.get("fits")]


def mlvq_points(resampled, *, qualities=DEFAULT_QUALITIES, schemes=DEFAULT_SCHEMES, backend: str = "opencl",
                progress: bool = True) -> list[dict]:
    """MLVQ per scheme and quality: C.R.4 points, and per quality the best HC point.

    Returns an empty list when :mod:`compressor.vq` or :mod:`btfcore.sizes`
    is not importable (the baselines work without the encoder).

    Returns
    -------
    list of dict
        ``series`` (``"MLVQ 1D"`` .. ``"MLVQ 4D"``, ``"MLVQ+HC"``), ``quality``,
        ``scheme``, ``ratio``, ``bytes``, ``ssim``, ``rmse``, ``rel_rmse``,
        ``encode_s``, ``decode_s``.
    """
    try:
        from btfcore.codebooks import decode_texels
        from ..vq import EncoderSettings, compress
        from btfcore.sizes import size_report
    except ImportError:
        return []
    shape = resampled.data.shape
    pts = []
    jobs = [(q, k) for q in qualities for k in schemes]
    for q, k in tqdm(jobs, desc="MLVQ sweep", unit="run", disable=not progress):
        t0 = time.perf_counter()
        m = compress(resampled, EncoderSettings(scheme=k, quality=q), backend=backend, progress=progress)
        enc_s = time.perf_counter() - t0
        rep = size_report(m)
        t1 = time.perf_counter()
        rec = decode_texels(m).reshape(shape)
        dec_s = time.perf_counter() - t1
        err = btf_errors(resampled, BTF(data=rec, kind="resampled", hdr=resampled.hdr))
        base = {"quality": q, "scheme": k, "encode_s": enc_s, "decode_s": dec_s, **err}
        pts.append({"series": f"MLVQ {k}D", "ratio": rep["cr4"], "bytes": rep["cr4_bytes"], **base})
        pts.append({"series": "_hc", "ratio": rep["hc"], "bytes": rep["hc_bytes"], **base})
    hc = [p for p in pts if p["series"] == "_hc"]
    pts = [p for p in pts if p["series"] != "_hc"]
    for q in qualities:
        mine = [p for p in hc if p["quality"] == q]
        if mine:
            pts.append({**max(mine, key=lambda p: p["ratio"]), "series": "MLVQ+HC"})
    return pts


_STYLE = {"FMF": ("tab:red", "s", "-"), "PCA": ("tab:purple", "D", "-"),
          "MLVQ 1D": ("tab:blue", "o", ":"), "MLVQ 2D": ("tab:cyan", "o", ":"),
          "MLVQ 3D": ("tab:green", "o", ":"), "MLVQ 4D": ("tab:olive", "o", ":"),
          "MLVQ+HC": ("black", "*", "--")}


def plot(points: list[dict], path, title: str) -> str:
    """SSIM against compression ratio (log axis), one line per series; written atomically as PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.0, 4.0), dpi=90)
    for name in _STYLE:
        pts = sorted((p for p in points if p["series"] == name and p.get("ssim") is not None),
                     key=lambda p: p["ratio"])
        if not pts:
            continue
        colour, marker, ls = _STYLE[name]
        ax.plot([p["ratio"] for p in pts], [p["ssim"] for p in pts], marker=marker, ls=ls, color=colour,
                label=name, ms=5 if marker != "*" else 9)
    ax.set_xscale("log")
    from matplotlib.ticker import FixedLocator, FuncFormatter, NullFormatter

    ax.xaxis.set_major_locator(FixedLocator([m * 10.0 ** e for e in range(-1, 6) for m in (1, 2, 5)]))
    ax.xaxis.set_major_formatter(FuncFormatter(lambda x, _: f"{x:g}"))
    ax.xaxis.set_minor_formatter(NullFormatter())
    ax.set_xlabel("compression ratio (raw UBO2003 bytes / stored bytes)")
    ax.set_ylabel("BTF-level SSIM (vector SSIM, scale-invariant)")
    ax.set_title(title, fontsize=10)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8, loc="lower left")
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)
    return os.fspath(path)


def rate_quality(resampled, out_png, *, material: str, components=None, qualities=DEFAULT_QUALITIES,
                 schemes=DEFAULT_SCHEMES, mlvq: bool = True, backend: str = "opencl",
                 progress: bool = True) -> list[dict]:
    """Sweep the baselines (and MLVQ, if available) on one material and plot the figure.

    Parameters
    ----------
    resampled : btfcore.container.BTF
        Kind ``"resampled"``.
    out_png : str or os.PathLike
        The figure, e.g. ``docs/img/baselines/rate_quality_<material>.png``.
    material : str
        Name for the title and the rows.
    components, qualities, schemes
        Sweep settings (see :func:`baseline_points`, :func:`mlvq_points`).
    mlvq : bool
        Include MLVQ (skipped silently when the encoder is not importable).
    backend : {"opencl", "numpy"}
        MLVQ encoder backend.

    Returns
    -------
    list of dict
        Every point, with ``material`` added.
    """
    if resampled.kind != "resampled":
        raise ConfigError(f"rate-quality needs a resampled BTF, got kind {resampled.kind!r}")
    pts = baseline_points(resampled, components=components, progress=progress)
    if mlvq:
        pts += mlvq_points(resampled, qualities=qualities, schemes=schemes, backend=backend, progress=progress)
    size = f"{resampled.height} x {resampled.width}"
    for p in pts:
        p["material"] = material
        p["texels"] = size
    plot(pts, out_png, f"{material}: {size} texels")
    return pts


def main(argv=None) -> int:
    """``python -m compressor.baselines.rate_quality``: one material's sweep, figure and JSON points.

    Bad input prints ``rate_quality: error: <message>`` and exits with status 2.
    """
    import argparse
    import json
    import sys

    from btfcore.container import open_btf
    from btfcore.errors import BTFFormatError
    from . import analytic

    ap = argparse.ArgumentParser(prog="python -m compressor.baselines.rate_quality",
                                 description="BTF-level SSIM vs compression ratio: MLVQ, FMF, local PCA.")
    ap.add_argument("--input", help="a resampled .btfc (default: the analytic tiles material)")
    ap.add_argument("--texels", type=int, default=8, help="texels per side of the analytic material")
    ap.add_argument("--crop", type=int, help="use only the top-left N x N texels (a smaller, faster sweep)")
    ap.add_argument("--material", help="name in the title and file name (default: from the file's metadata)")
    ap.add_argument("-o", "--output", help="PNG (default docs/img/baselines/rate_quality_<material>.png)")
    ap.add_argument("--json", help="also write the points here")
    ap.add_argument("--components", type=int, nargs="+", help="FMF component counts (default: geometric)")
    ap.add_argument("--qualities", type=float, nargs="+", default=list(DEFAULT_QUALITIES))
    ap.add_argument("--schemes", type=int, nargs="+", default=list(DEFAULT_SCHEMES))
    ap.add_argument("--backend", default="opencl", choices=("opencl", "numpy"))
    ap.add_argument("--no-mlvq", action="store_true")
    ap.add_argument("--replot", metavar="JSON", help="only redraw the figure from the points of an earlier --json")
    a = ap.parse_args(argv)
    if a.replot:
        with open(a.replot) as f:
            pts = json.load(f)
        name = a.material or (pts[0]["material"] if pts else "material")
        out = a.output or os.path.join("docs", "img", "baselines", f"rate_quality_{name}.png")
        title = f"{name}: {pts[0].get('texels', '?')} texels" if pts and "texels" in pts[0] else name
        print(plot(pts, out, title))
        return 0
    try:
        btf = open_btf(a.input) if a.input else analytic.tiles(a.texels)
        if a.crop:
            btf = BTF(data=np.array(btf.data[:a.crop, :a.crop]), kind=btf.kind, hdr=btf.hdr,
                      metadata={**btf.metadata, "crop": a.crop}, path=btf.path)
        name = a.material or btf.metadata.get("material") or "material"
        out = a.output or os.path.join("docs", "img", "baselines", f"rate_quality_{name}.png")
        pts = rate_quality(btf, out, material=name, components=a.components, qualities=a.qualities,
                           schemes=a.schemes, mlvq=not a.no_mlvq, backend=a.backend)
    except (BTFFormatError, ConfigError, FileNotFoundError) as e:
        print(f"rate_quality: error: {e}", file=sys.stderr)
        return 2
    if a.json:
        with atomic_path(a.json) as tmp, open(tmp, "w") as f:
            json.dump(pts, f, indent=1, default=float)
    print(f"{out}: {len(pts)} points")
    for p in sorted(pts, key=lambda p: (p["series"], -p["ratio"])):
        print(f"  {p['series']:8} ratio {p['ratio']:9.2f}  SSIM {p['ssim']:.4f}  relRMSE {p['rel_rmse']:.4f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
