"""Render the bunny with each texel filter, magnified and minified, for docs/plugin.md ("Texel filtering").

For ``.mlvq`` files with mip levels (``mlvq compress --mip``) it renders
``scenes/bunny.xml`` under the environment map, all at the same spp and seed:

* ``nearest`` and ``bilinear`` from the file's codebooks without its mip
  levels, ``mip`` (bilinear, trilinear between levels) with them;
* two views: ``magnified`` (the ``--magnified`` material tiled
  ``--tile-mag`` times: a texel covers several pixels) and ``minified`` (the
  ``--minified`` material tiled ``--tile-min`` times: several texels per
  pixel), plus, for the minified view, a ``reference``: nearest at
  ``--ref-spp`` samples per pixel, i.e. the pixel filter's average of the
  texels, which the filters approximate with few samples.

Writes ``OUT/bunny-<view>-<filter>.png`` and one labelled sheet
``OUT/bunny-filters.png`` (rows: views; columns: filters; the magnified row
also as a 3x nearest-neighbour crop of the head so the texels are visible).
Usage::

    python tools/render_filters.py --magnified wool8-mip.mlvq --minified tiles32-mip.mlvq -o docs/img/filter
"""
from __future__ import annotations

import argparse
import os
import sys
from dataclasses import replace

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from btfcore.llvm import configure as _wire_llvm  # noqa: E402
_wire_llvm()  # Dr.Jit's libLLVM before anything imports drjit
import numpy as np  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--magnified", required=True, help="a .mlvq file with mip levels, for the magnified view")
    ap.add_argument("--minified", required=True, help="a .mlvq file with mip levels, for the minified view")
    ap.add_argument("-o", "--out", default=os.path.join(ROOT, "docs", "img", "filter"))
    ap.add_argument("--spp", type=int, default=16)
    ap.add_argument("--ref-spp", type=int, default=512)
    ap.add_argument("--res", type=int, default=256)
    ap.add_argument("--tile-mag", type=float, default=6.0)
    ap.add_argument("--tile-min", type=float, default=96.0)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)

    import mitsuba as mi

    mi.set_variant("llvm_ad_rgb")
    import mitsuba_btf
    from btfcore import mlvq_format
    from mitsuba_btf import scene_render

    def configs(path):
        m = mlvq_format.read_mlvq(path)
        if not m.mip:
            raise SystemExit(f"{path}: no mip levels (write it with mlvq compress --mip)")
        plain = mitsuba_btf.memory_source(replace(m, mip=[]))
        return {"nearest": (plain, "nearest"), "bilinear": (plain, "bilinear"),
                "mip": (mitsuba_btf.memory_source(m), "bilinear")}

    os.makedirs(args.out, exist_ok=True)
    images = {}
    for view, tile, path in (("magnified", args.tile_mag, args.magnified), ("minified", args.tile_min, args.minified)):
        runs = configs(path)
        if view == "minified":
            runs["reference"] = runs["nearest"]
        for name, (src, ft) in runs.items():
            spp = args.ref_spp if name == "reference" else args.spp
            img = scene_render.render("bunny", src, light="envmap", spp=spp, resolution=(args.res, args.res),
                                seed=args.seed, tile=tile, filter_type=ft, progress=False)
            images[view, name] = img
            path = os.path.join(args.out, f"bunny-{view}-{name}.png")
            scene_render.save_image(path, img)
            print(f"wrote {path} ({spp} spp, tile {tile:g})")
    # Minified: how far each 16-spp render is from the reference, and how much of that is noise (the
    # same render with another seed: RMS of the difference / sqrt 2) rather than a bias such as blur.
    ref = images["minified", "reference"]
    runs = configs(args.minified)
    for name in ("nearest", "bilinear", "mip"):
        img = images["minified", name]
        src, ft = runs[name]
        again = scene_render.render("bunny", src, light="envmap", spp=args.spp, resolution=(args.res, args.res),
                              seed=args.seed + 1, tile=args.tile_min, filter_type=ft, progress=False)
        err = np.sqrt(np.mean((img - ref) ** 2)) / ref.mean()
        noise = np.sqrt(np.mean((img - again) ** 2) / 2.0) / ref.mean()
        print(f"minified {name}: relative RMS difference from the {args.ref_spp}-spp reference {err:.4f}, "
              f"of which noise (seed to seed) {noise:.4f}, the rest (bias) {np.sqrt(max(err ** 2 - noise ** 2, 0)):.4f}")
    sheet(images, args, os.path.join(args.out, "bunny-filters.png"))
    return 0


def sheet(images, args, path):
    """One PNG: the views as rows, the filters as columns, with labels."""
    from PIL import Image, ImageDraw

    from btfcore.colour import linear_to_srgb8

    res = args.res
    cols = ["nearest", "bilinear", "mip", "reference"]
    label_h = 18
    crop = res // 3  # a third of the image around the head, scaled 3x with nearest neighbours
    rows = [("magnified", f"{os.path.basename(args.magnified)}, tile {args.tile_mag:g}"),
            ("magnified-crop", "the same, head x3"),
            ("minified", f"{os.path.basename(args.minified)}, tile {args.tile_min:g}")]
    W, H = len(cols) * res, len(rows) * (res + label_h)
    out = Image.new("RGB", (W, H), (255, 255, 255))
    draw = ImageDraw.Draw(out)
    for r, (key, title) in enumerate(rows):
        for c, name in enumerate(cols):
            view = "magnified" if key.startswith("magnified") else key
            img = images.get((view, name))
            x, y = c * res, r * (res + label_h)
            spp = args.ref_spp if name == "reference" else args.spp
            text = f"{title}: {name}, {spp} spp" if img is not None else ""
            draw.text((x + 4, y + 3), text, fill=(0, 0, 0))
            if img is None:
                continue
            pic = Image.fromarray(linear_to_srgb8(img), "RGB")
            if key == "magnified-crop":
                x0, y0 = int(res * 0.30), int(res * 0.12)
                pic = pic.crop((x0, y0, x0 + crop, y0 + crop)).resize((res, res), Image.NEAREST)
            out.paste(pic, (x, y + label_h))
    from btfcore.atomic import atomic_path

    with atomic_path(path, suffix=".png") as tmp:
        out.save(tmp, format="PNG")
    print(f"wrote {path}")


if __name__ == "__main__":
    sys.exit(main())
