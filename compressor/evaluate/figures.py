"""Figures people look at (PNGs): per-material comparisons, contact sheets, rate-quality plots.

All images go through :func:`compressor.metrics.tonemap_rgb8` with the exposure
chosen for the reference (:func:`compressor.metrics.auto_exposure`), so what is shown is what the
MSSIM compared.
"""
from __future__ import annotations

import math

import numpy as np

from .. import metrics as _m
from ..metrics import auto_exposure
from .. import parameterization as param
from ..atomic import atomic_path

#: The difference heat map saturates at this many 8-bit luma levels (an
#: amplification of 255 / DIFF_VMAX over a full-scale map).
DIFF_VMAX = 32.0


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
    """Reference, compressed render and amplified luma difference, one row per image.

    Parameters
    ----------
    path : str or os.PathLike
        PNG to write (atomically).
    title : str
    panels : list of dict
        Each ``{"label", "reference", "test", "exposure", "mssim"}`` with
        linear ``(H, W, 3)`` images.
    """
    plt = _plt()
    n = len(panels)
    fig, axes = plt.subplots(n, 3, figsize=(8.4, 2.6 * n + 0.4), squeeze=False)
    im = None
    for i, p in enumerate(panels):
        e = p.get("exposure", 0.0)
        ref8 = _m.tonemap_rgb8(p["reference"], e)
        tst8 = _m.tonemap_rgb8(p["test"], e)
        diff = np.abs(_m.tonemap_luma(p["reference"], e).astype(np.int16)
                      - _m.tonemap_luma(p["test"], e).astype(np.int16))
        axes[i, 0].imshow(ref8)
        axes[i, 1].imshow(tst8)
        im = axes[i, 2].imshow(diff, cmap="inferno", vmin=0, vmax=DIFF_VMAX)
        axes[i, 0].set_ylabel(p["label"], fontsize=8)
        axes[i, 0].set_title("uncompressed" if i == 0 else "", fontsize=9)
        axes[i, 1].set_title(f"compressed  MSSIM {p['mssim']:.3f}", fontsize=8)
        axes[i, 2].set_title(f"|dY'| x{255 / DIFF_VMAX:.0f}  (max {int(diff.max())})", fontsize=8)
        for ax in axes[i]:
            ax.set_xticks([])
            ax.set_yticks([])
    fig.suptitle(title, fontsize=10)
    fig.tight_layout(rect=(0, 0, 0.9, 0.97))
    cax = fig.add_axes((0.91, 0.1, 0.02, 0.8))
    cb = fig.colorbar(im, cax=cax)
    cb.set_label("|difference| of 8-bit display luma (saturates at %d)" % DIFF_VMAX, fontsize=8)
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


def render_grid(path, title: str, images: list[tuple[str, np.ndarray, float]]) -> None:
    """A row of renders, each ``(label, linear image, exposure)``."""
    plt = _plt()
    fig, axes = plt.subplots(1, len(images), figsize=(2.4 * len(images), 2.8), squeeze=False)
    for ax, (label, img, e) in zip(axes[0], images):
        ax.imshow(_m.tonemap_rgb8(img, e))
        ax.set_title(label, fontsize=8)
        ax.set_xticks([])
        ax.set_yticks([])
    fig.suptitle(title, fontsize=9)
    fig.tight_layout(rect=(0, 0, 1, 0.92))
    _save(fig, path)


def rate_quality(path, points: list[dict], noise_floor: dict | None = None) -> None:
    """C.R.4 against MSSIM, one line per (material, scheme) over the quality settings.

    Parameters
    ----------
    points : list of dict
        ``{"material", "scheme", "quality", "cr4", "mssim"}``.
    noise_floor : dict, optional
        Material -> MSSIM of two uncompressed renders with different seeds
        (a dotted line: the scale of the Monte Carlo noise at this spp).
    """
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    colours = {1: "tab:blue", 2: "tab:orange", 3: "tab:green", 4: "tab:red"}
    markers = "osD^vP*X"
    mats = sorted({p["material"] for p in points})
    for mi_, mat in enumerate(mats):
        for k in sorted({p["scheme"] for p in points if p["material"] == mat}):
            pts = sorted((p for p in points if p["material"] == mat and p["scheme"] == k), key=lambda p: p["cr4"])
            ax.plot([p["cr4"] for p in pts], [p["mssim"] for p in pts], marker=markers[mi_ % len(markers)],
                    color=colours.get(k, "k"), label=f"{mat} {k}D", lw=1, ms=4)
            for p in pts:
                ax.annotate(f"q{p['quality']:g}", (p["cr4"], p["mssim"]), fontsize=6, alpha=0.7,
                            xytext=(2, 2), textcoords="offset points")
    ax.set_xscale("log")
    # Plain 1:N labels; log minor ticks would print 2x10^0 ... over each other.
    from matplotlib.ticker import LogLocator, NullFormatter, ScalarFormatter

    ax.xaxis.set_major_locator(LogLocator(base=10, subs=(1.0, 2.0, 5.0)))
    ax.xaxis.set_major_formatter(ScalarFormatter())
    ax.xaxis.set_minor_formatter(NullFormatter())
    for mat, v in (noise_floor or {}).items():
        if v is not None:
            ax.axhline(v, ls=":", color="grey", lw=1)
            ax.annotate(f"{mat}: two seeds of the uncompressed render", (0.01, v), xycoords=("axes fraction", "data"),
                        fontsize=6, color="grey", xytext=(2, 2), textcoords="offset points")
    ax.set_xlabel("C.R.4 (1:N, log scale)")
    ax.set_ylabel("MSSIM of renders")
    ax.set_title("Rate against quality (--quality sweep)", fontsize=10)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=6, ncol=2)
    fig.tight_layout()
    _save(fig, path)
