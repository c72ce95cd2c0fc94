"""Render the plugin gallery of docs/plugin.md: bunny and sphere, envmap and point light.

Renders each scene from an uncompressed resampled container (the reference)
and from a ``.mlvq`` file with the same sampler seed, writes
``docs/img/renders/<scene>-<light>-{reference,mlvq}.png`` and prints the
MSSIM (:func:`compressor.metrics.mssim`) and the largest absolute difference of
each pair::

    python tools/render_gallery.py REFERENCE.btfc COMPRESSED.mlvq [--spp 32] [--res 256]
"""
from __future__ import annotations

import argparse
import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from btfcore.llvm import configure as _wire_llvm  # noqa: E402
_wire_llvm()  # Dr.Jit's libLLVM before anything imports drjit


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("reference", help="resampled .btfc")
    ap.add_argument("compressed", help=".mlvq")
    ap.add_argument("--spp", type=int, default=32)
    ap.add_argument("--res", type=int, default=256)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("-o", "--out", default=os.path.join(ROOT, "docs", "img", "renders"))
    args = ap.parse_args(argv)

    from compressor.metrics import max_abs_error, mssim
    from mitsuba_btf.scene_render import render, save_image

    print("| scene | light | MSSIM | max abs error |\n|---|---|---|---|")
    for scene in ("sphere", "bunny"):
        for light in ("envmap", "point"):
            imgs = {}
            for tag, src in (("reference", args.reference), ("mlvq", args.compressed)):
                imgs[tag] = render(scene, src, light=light, spp=args.spp, resolution=(args.res, args.res),
                                   seed=args.seed, progress=False)
                save_image(os.path.join(args.out, f"{scene}-{light}-{tag}.png"), imgs[tag])
            print(f"| {scene} | {light} | {mssim(imgs['reference'], imgs['mlvq']):.4f} | "
                  f"{max_abs_error(imgs['reference'], imgs['mlvq']):.4f} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
