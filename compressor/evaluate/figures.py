"""Figures people look at (PNGs): per-material comparisons, contact sheets, rate-distortion plots.

All images go through :func:`compressor.metrics.tonemap_rgb8` with the exposure
chosen for the reference (:func:`compressor.metrics.auto_exposure`), so what is shown is what the
MSSIM compared.
"""
from __future__ import annotations

import math

import numpy as np

from .. import metrics as _m
from ..metrics import auto_exposure
from btfcore import parameterization as param
from btfcore.atomic import atomic_path

#: The difference heat map saturates at this many 8-bit luma levels (an
#: amplification of 255 / DIFF_VMAX over a full-scale map).
DIFF_VMAX = 32.0
#: The CIEDE2000 heat map saturates here (above 5 two colours are called different).
DE_VMAX = 10.0


def _plt():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path) -> None:
    with atomic_path(path, suffix=".png") as tmp:
        fig.savefig(tmp, format="png", dpi=110)
    _plt().close(fig)


def comparison_figure(path, title: str, panels: list[dict]) -> None:
    """Reference, compressed render, amplified luma difference and CIEDE2000 map, one row per image.

    Parameters
    ----------
    path : str or os.PathLike
        PNG to write (atomically).
    title : str
    panels : list of dict
        Each ``{"label", "reference", "test", "exposure", "mssim"}`` with
        linear ``(H, W, 3)`` images, optionally ``"mask"`` (the object's
        pixels: the ΔE map is shown there only, the background grey) and
        ``"de"`` (``{"mean", "p95"}`` for the title).
    """
    plt = _plt()
    n = len(panels)
    fig, axes = plt.subplots(n, 4, figsize=(11.0, 2.6 * n + 0.5), squeeze=False)
    im = im_de = None
    for i, p in enumerate(panels):
        e = p.get("exposure", 0.0)
        ref8 = _m.tonemap_rgb8(p["reference"], e)
        tst8 = _m.tonemap_rgb8(p["test"], e)
        diff = np.abs(_m.tonemap_luma(p["reference"], e).astype(np.int16)
                      - _m.tonemap_luma(p["test"], e).astype(np.int16))
        de = _m.delta_e_map(p["reference"], p["test"], exposure=e)
        mask = p.get("mask")
        de_shown = np.ma.masked_array(de, mask=None if mask is None else ~np.asarray(mask, bool))
        axes[i, 0].imshow(ref8)
        axes[i, 1].imshow(tst8)
        im = axes[i, 2].imshow(diff, cmap="inferno", vmin=0, vmax=DIFF_VMAX)
        cmap = plt.get_cmap("viridis").with_extremes(bad="0.8")
        im_de = axes[i, 3].imshow(de_shown, cmap=cmap, vmin=0, vmax=DE_VMAX)
        axes[i, 0].set_ylabel(p["label"], fontsize=8)
        axes[i, 0].set_title("uncompressed" if i == 0 else "", fontsize=9)
        axes[i, 1].set_title(f"compressed  MSSIM {p['mssim']:.3f}", fontsize=8)
        axes[i, 2].set_title(f"|dY'| x{255 / DIFF_VMAX:.0f}  (max {int(diff.max())})", fontsize=8)
        s = p.get("de") or (_m.summarize(de, mask) if mask is None or np.any(mask) else None)
        axes[i, 3].set_title("CIEDE2000" + (f"  mean {s['mean']:.2f}, p95 {s['p95']:.2f}" if s else ""), fontsize=8)
        for ax in axes[i]:
            ax.set_xticks([])
            ax.set_yticks([])
    fig.suptitle(title, fontsize=10)
    fig.tight_layout(rect=(0, 0.07, 1, 0.97))
    cax = fig.add_axes((0.27, 0.035, 0.2, 0.012))
    cb = fig.colorbar(im, cax=cax, orientation="horizontal")
    cb.set_label("|difference| of 8-bit display luma (saturates at %d)" % DIFF_VMAX, fontsize=7)
    cb.ax.tick_params(labelsize=7)
    cax2 = fig.add_axes((0.74, 0.035, 0.2, 0.012))
    cb2 = fig.colorbar(im_de, cax=cax2, orientation="horizontal")
    cb2.set_label(f"CIEDE2000 (saturates at {DE_VMAX:g}; grey: not the object)", fontsize=7)
    cb2.ax.tick_params(labelsize=7)
    _save(fig, path)


#: Contact-sheet light directions: (alpha index, beta index) on the grid.
CONTACT_LIGHTS = ((5, 5), (7, 5), (2, 5), (5, 8), (9, 5))
CONTACT_VIEWS = ((0, 0), (0, 2), (4, 4), (8, 5))  # (phi_v index, theta_v index)


def contact_sheet(path, resampled, title: str = "") -> None:
    """A grid of texel images of a resampled BTF at a few view and light directions.

    Rows are views ``(phi_v, theta_v)``, columns light directions ``(alpha, beta)``
    of the MLVQ grid (the mirror direction of a view is ``alpha = theta_v, beta = 0``).
    """
    plt = _plt()
    data = resampled.data
    tiles = [[np.asarray(data[:, :, iv, it, ia, ib, :], dtype=np.float32) for ia, ib in CONTACT_LIGHTS]
             for iv, it in CONTACT_VIEWS]
    e = auto_exposure(np.concatenate([t for row in tiles for t in row], axis=0))
    fig, axes = plt.subplots(len(CONTACT_VIEWS), len(CONTACT_LIGHTS),
                             figsize=(1.7 * len(CONTACT_LIGHTS), 1.8 * len(CONTACT_VIEWS) + 0.4), squeeze=False)
    for r, (iv, it) in enumerate(CONTACT_VIEWS):
        for c, (ia, ib) in enumerate(CONTACT_LIGHTS):
            ax = axes[r, c]
            ax.imshow(_m.tonemap_rgb8(tiles[r][c], e), interpolation="nearest")
            ax.set_xticks([])
            ax.set_yticks([])
            if r == 0:
                ax.set_title(f"a={math.degrees(param.ALPHA[ia]):.0f} b={math.degrees(param.BETA[ib]):.0f}",
                             fontsize=7)
            if c == 0:
                ax.set_ylabel(f"pv={math.degrees(param.PHI_V[iv]):.0f} tv={math.degrees(param.THETA_V[it]):.0f}",
                              fontsize=7)
    fig.suptitle(f"{title}  (exposure {e:+.1f} stops)", fontsize=9)
    fig.tight_layout(rect=(0, 0, 1, 0.95))
    _save(fig, path)


def _log_ratio_axis(ax) -> None:
    # Plain 1:N labels; log minor ticks would print 2x10^0 ... over each other.
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

    ax.set_xscale("log")
    ax.xaxis.set_major_locator(LogLocator(base=10, subs=(1.0, 2.0, 5.0)))
    ax.xaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
    ax.xaxis.set_minor_formatter(NullFormatter())
    ax.set_xlabel("C.R.4 (1:N, log scale)")
    ax.grid(True, which="both", alpha=0.3)


def rate_distortion(path, points: list[dict], noise_floor: dict | None = None, baselines: list[dict] | None = None,
                    paper=None, title: str = "") -> dict:
    """Rate against distortion: C.R.4 (log) against MSSIM and against mean ΔE, side by side.

    Parameters
    ----------
    points : list of dict
        MLVQ, one per file: ``{"material", "scheme", "quality", "cr4", "mssim", "de_mean"}``;
        one line per (material, scheme) over the qualities.
    noise_floor : dict, optional
        Material -> ``(mssim, de_mean)`` of two uncompressed renders with
        different seeds: a dotted line on each panel, the scale of the Monte
        Carlo noise at this spp.
    baselines : list of dict, optional
        ``{"material", "method", "ratio", "mssim", "de_mean"}``: FMF and local
        PCA at MLVQ's byte sizes, one line per (material, method).
    paper : list of (name, ratio, mssim), optional
        The paper's Table 1 rows (best C.R.4 and MSSIM at 256 x 256 texels):
        markers on the MSSIM panel.
    title : str

    Returns
    -------
    dict
        What was drawn: ``{("mssim" | "de", label): [(x, y), ...]}`` per line
        (points in plotting order), the paper's markers under
        ``("mssim", "paper")`` and the noise floors under ``(panel, "floor <material>")``.
    """
    plt = _plt()
    fig, (ax_m, ax_d) = plt.subplots(1, 2, figsize=(11.5, 4.8), sharex=True)
    drawn: dict = {}
    panel = {id(ax_m): "mssim", id(ax_d): "de"}
    colours = {1: "tab:blue", 2: "tab:orange", 3: "tab:green", 4: "tab:red"}
    markers = "osD^vP*X"
    mats = sorted({p["material"] for p in points} | {b["material"] for b in (baselines or ())})
    for mi_, mat in enumerate(mats):
        mk = markers[mi_ % len(markers)]
        for k in sorted({p["scheme"] for p in points if p["material"] == mat}):
            pts = sorted((p for p in points if p["material"] == mat and p["scheme"] == k), key=lambda p: p["cr4"])
            label = f"{mat} MLVQ {k}D" if len(mats) > 1 else f"MLVQ {k}D"
            for ax, key in ((ax_m, "mssim"), (ax_d, "de_mean")):
                xy = [(p["cr4"], p[key]) for p in pts if p.get(key) is not None]
                if not xy:
                    continue
                ax.plot(*zip(*xy), marker=mk, color=colours.get(k, "k"), label=label, lw=1.2, ms=4)
                drawn[(panel[id(ax)], label)] = xy
            if k == min(p["scheme"] for p in points if p["material"] == mat):
                for p in pts:  # quality labels once per material (the other schemes follow the same order)
                    for ax, key in ((ax_m, "mssim"), (ax_d, "de_mean")):
                        if p.get(key) is not None:
                            ax.annotate(f"q{p['quality']:g}", (p["cr4"], p[key]), fontsize=6, alpha=0.7,
                                        xytext=(2, 3), textcoords="offset points")
        for meth, colour in (("fmf", "tab:purple"), ("pca", "tab:brown")):
            bs = sorted((b for b in (baselines or ()) if b["material"] == mat and b["method"] == meth),
                        key=lambda b: b["ratio"])
            label = f"{mat} {meth.upper()}" if len(mats) > 1 else f"{meth.upper()} (same bytes)"
            for ax, key in ((ax_m, "mssim"), (ax_d, "de_mean")):
                xy = [(b["ratio"], b[key]) for b in bs if b.get(key) is not None]
                if xy:
                    ax.plot(*zip(*xy), marker=mk, color=colour, ls="--", label=label, lw=1, ms=4, mfc="none")
                    drawn[(panel[id(ax)], label)] = xy
    if paper:
        ax_m.scatter([r for _, r, _ in paper], [m for _, _, m in paper], marker="*", s=45, color="k", zorder=5,
                     label="paper Table 1 (Bonn, 256x256)")
        drawn[("mssim", "paper")] = [(r, m) for _, r, m in paper]
        for n, r, m in paper:
            ax_m.annotate(n, (r, m), fontsize=5.5, alpha=0.8, xytext=(3, -6), textcoords="offset points")
    for mat, (nf_m, nf_d) in (noise_floor or {}).items():
        for ax, v in ((ax_m, nf_m), (ax_d, nf_d)):
            if v is not None:
                ax.axhline(v, ls=":", color="grey", lw=1.2)
                drawn[(panel[id(ax)], f"floor {mat}")] = [(None, v)]
                ax.annotate(f"{mat}: noise floor (two seeds, uncompressed)", (0.01, v),
                            xycoords=("axes fraction", "data"), fontsize=6, color="grey", xytext=(2, 2),
                            textcoords="offset points")
    _log_ratio_axis(ax_m)
    _log_ratio_axis(ax_d)
    ax_m.set_ylabel("MSSIM of renders (display luma; higher is better)")
    ax_d.set_ylabel("mean CIEDE2000 over the object (lower is better)")
    ax_d.set_ylim(bottom=0)
    ax_m.set_title("rate against MSSIM (the paper's measure)", fontsize=9)
    ax_d.set_title("rate against colour difference", fontsize=9)
    ax_m.legend(fontsize=6, ncol=2, loc="best")
    ax_d.legend(fontsize=6, ncol=2, loc="best")
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    _save(fig, path)
    return drawn
