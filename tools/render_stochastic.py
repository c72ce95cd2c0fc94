"""The demo's bunny with the exact and the stochastic filter, at 16 and 256 spp, side by side (one PNG).

    python tools/render_stochastic.py wool32.mlvq [-o docs/img/stochastic_bunny.png] [--res 384]

The demo's set-up (``compressor.evaluate.demo``: the bunny under the
environment map, 384 x 384, the material tiled so that a texel covers about
one pixel); columns: ``stochastic=none`` (the exact bilinear filter),
``texels`` and ``texels+view``; rows: 16 and 256 spp (the same seed in every
column).
"""
from __future__ import annotations

import argparse
import os
import sys

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from btfcore.llvm import configure as _wire_llvm  # noqa: E402
_wire_llvm()


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("btf", help="the demo's .mlvq (mlvq demo writes it; or mlvq synth + resample + compress)")
    ap.add_argument("-o", "--output", default=os.path.join(ROOT, "docs", "img", "stochastic_bunny.png"))
    ap.add_argument("--res", type=int, default=384)
    ap.add_argument("--texels", type=int, default=32)
    ap.add_argument("--spp", type=int, nargs=2, default=[16, 256])
    args = ap.parse_args(argv)
    if not os.path.isfile(args.btf):
        raise SystemExit(f"render_stochastic: {args.btf}: no such file")

    from PIL import Image, ImageDraw

    from btfcore.colour import linear_to_srgb8
    from compressor.evaluate.demo import tiling
    from mitsuba_btf import filtering, scene_render

    res = args.res
    cols = [("none", "exact bilinear (stochastic=none)")] + [
        (m, f"stochastic={m}" + (" (default)" if m == filtering.DEFAULT_STOCHASTIC else ""))
        for m in filtering.STOCHASTIC if m != "none"]
    pad, label = 4, 18
    W = len(cols) * (res + pad) + pad
    H = 2 * (res + label) + pad
    out = Image.new("RGB", (W, H), (255, 255, 255))
    draw = ImageDraw.Draw(out)
    for r, spp in enumerate(args.spp):
        for c, (st, name) in enumerate(cols):
            img = scene_render.render("bunny", args.btf, light="envmap", spp=spp, resolution=(res, res), seed=0,
                                      stochastic=st, **tiling("bunny", args.texels, res))
            x = pad + c * (res + pad)
            y = r * (res + label) + label
            out.paste(Image.fromarray(linear_to_srgb8(img), "RGB"), (x, y))
            draw.text((x + 2, y - label + 3), f"{name}, {spp} spp", fill=(0, 0, 0))
            print(f"rendered {name} at {spp} spp", flush=True)
    from btfcore.atomic import atomic_path

    with atomic_path(args.output, suffix=".png") as tmp:
        out.save(tmp, format="PNG")
    print(f"wrote {args.output}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
