"""The README's main job (``make demo``, ``mlvq demo``): one material, compressed at the default quality, seen as cloth.

What it runs, through :func:`compressor.evaluate.pipeline.evaluate` (each
stage cached under ``.cache/demo/`` as the evaluation caches it):

1. ``mlvq synth wool --texels 32`` (the material render: about half a minute
   on 2 cores; cached, so a second demo skips it), resampled;
2. ``compress`` in the encoder's default scheme (``mlvq compress``: 2d) at
   the encoder's default quality (:data:`compressor.vq.thresholds.DEFAULT_QUALITY`,
   read when the demo runs, never copied here);
3. the sphere and the bunny under the environment map and the point light,
   from the uncompressed and the compressed data with the same sampler seed,
   **with the material tiled so that a texel covers about one pixel** at the
   demo's resolution (:func:`tiling`), so the renders show knitted wool, not
   magnified texels;
4. ratio (C.R.4, HC), CIEDE2000 and MSSIM of the renders (the evaluation's own
   measures, :mod:`compressor.metrics`), printed; the evaluation's table and
   comparison figure, plus ``demo.png``: uncompressed beside compressed at
   one image pixel per render pixel (the figure to look at).
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

#: The demo's material, its size and the scene renders (pixels, samples per pixel).
MATERIAL = "wool"
TEXELS = 32
RESOLUTION = 384
SPP = 16
#: ``mlvq compress``'s default scheme.
SCHEME = 2

from .views import tiling  # noqa: E402  (the demo's scenes are close-ups)


class TiledRender:
    """The evaluation's render stage with :func:`tiling` added; keeps the images of the compressed files.

    (The evaluation itself renders at the scenes' default tiling, which at
    its sizes magnifies texels; its shared code is left as it is.)
    """

    def __init__(self, texels: int):
        self.texels = int(texels)
        self.images = {}
        #: what instances differ in, for the render cache's key (:func:`pipeline._stage_name`)
        self.stage_key = f"{self.texels} texels, 1 px per texel"

    def __call__(self, scene, btf_file, *, light, spp, resolution, seed, variant=None, **params):
        from mitsuba_btf.scene_render import render

        kw = dict(light=light, spp=spp, resolution=(resolution, resolution), seed=seed, progress=False,
                  **(params or tiling(scene, self.texels, resolution)))
        if variant:
            kw["variant"] = variant
        img = np.asarray(render(scene, os.fspath(btf_file), **kw), np.float32)[..., :3]
        self.images[(os.fspath(btf_file), scene, light, seed)] = img
        return img


def side_by_side(path, rows: list) -> None:
    """``rows`` of ``(label, reference, compressed, exposure)`` as one PNG, one image pixel per render pixel."""
    from PIL import Image, ImageDraw

    from .. import metrics
    from btfcore.atomic import atomic_path

    h, w = rows[0][1].shape[:2]
    gap, head = 8, 18
    sheet = Image.new("RGB", (2 * w + 3 * gap, len(rows) * (h + head + gap) + gap), (255, 255, 255))
    draw = ImageDraw.Draw(sheet)
    for i, (label, ref, test, e) in enumerate(rows):
        y = gap + i * (h + head + gap)
        for j, (img, what) in enumerate(((ref, "uncompressed"), (test, "compressed"))):
            x = gap + j * (w + gap)
            draw.text((x, y + 2), f"{label}: {what}", fill=(0, 0, 0))
            sheet.paste(Image.fromarray(metrics.tonemap_rgb8(img, e)), (x, y + head))
    with atomic_path(path, suffix=".png") as tmp:
        sheet.save(tmp, format="PNG")


def run(cfg, output) -> dict:
    """Run the demo; returns the evaluation's output plus ``"demo_figure"`` and the best scheme's row."""
    from .. import metrics
    from . import pipeline

    out_dir = Path(output)
    render = TiledRender(cfg.texels)
    stages = pipeline.Stages(render=render)
    out = pipeline.evaluate(cfg, out_dir, stages)
    res = out["results"][0]
    row = res["schemes"][res["best_scheme"]]
    rows = []
    for scene, light in pipeline._images(cfg):
        ref = pipeline.cached_render(stages, cfg, Path(res["resampled"]), scene, light, cfg.seed)
        test = render.images[(row["file"], scene, light, cfg.seed)]
        rows.append((f"{scene} / {light}", ref, test, metrics.auto_exposure(ref)))
    fig = out_dir / "demo.png"
    side_by_side(fig, rows)
    out.update(demo_figure=os.fspath(fig), row=row, result=res)
    return out


def report(cfg, out: dict) -> None:
    """Print the ratio, the colour and luma errors and where the figures are."""
    from ..vq.thresholds import DEFAULT_QUALITY

    res, row = out["result"], out["row"]
    q = cfg.quality[0]
    which = "the encoder's default" if q == DEFAULT_QUALITY else f"default {DEFAULT_QUALITY:g}"
    if len(out["results"]) > 1:
        print(f"(the figure and the figures below are of {res['material']}, the first material)")
    print(f"{res['material']} {cfg.texels}x{cfg.texels} texels, scheme {res['best_scheme']}d, quality {q:g} "
          f"({which}): {os.path.getsize(row['file']):,} bytes in {row['file']}")
    print(f"  ratio   C.R.4 1:{row['cr4']:.1f}   HC 1:{row['hc']:.1f}   (C.R.1 1:{row['cr1']:.1f})")
    de = f"{row['de_mean']:.2f} (p95 {row['de_p95']:.2f})" if row.get("de_mean") is not None else "n/a"
    print(f"  renders ({cfg.resolution}x{cfg.resolution} px, {cfg.spp} spp, a texel about a pixel): "
          f"mean ΔE00 {de}, MSSIM {row['mssim']:.3f}; Monte Carlo noise floor MSSIM "
          f"{res['noise_floor_mssim']:.3f}, ΔE00 {res.get('noise_floor_de') or float('nan'):.2f}")
    print(f"figure:  {out['demo_figure']}  (uncompressed | compressed, one pixel per pixel)")
    print(f"also:    {out['figures'][0]} (differences, ΔE maps), table {out['table']['md']}")
    print(f"wall time: {out['wall_s']:.1f} s")
