"""``mlvq render``: render a scene (bunny, sphere, or any XML with ``$btf``) with a BTF file."""
from __future__ import annotations

import re
import time


def register(subparsers) -> None:
    """Add the ``render`` subcommand."""
    p = subparsers.add_parser(
        "render", help="render a scene with a .mlvq or resampled .btfc BTF (Mitsuba 3, btf plugin)",
        description="Render SCENE (scenes/bunny.xml, scenes/sphere.xml, a bundled name like 'bunny', or any "
                    "scene XML whose material reads the parameter $btf) with the btf plugin. Writes a linear "
                    ".exr or an sRGB .png (clipped to [0, 1]), atomically.")
    p.add_argument("scene", metavar="SCENE", help="scene XML or bundled scene name (bunny, sphere)")
    p.add_argument("--btf", required=True, metavar="FILE", help="a .mlvq file or a resampled .btfc container")
    p.add_argument("-o", "--output", required=True, metavar="OUT", help="output image, .png or .exr")
    p.add_argument("--spp", type=int, default=16, help="samples per pixel (default 16)")
    p.add_argument("--res", default="256x256", metavar="WxH", help="resolution (default 256x256)")
    p.add_argument("--variant", default=None,
                   help="Mitsuba variant (default: cuda_ad_rgb if a GPU is present, else llvm_ad_rgb)")
    p.add_argument("--light", default="envmap", choices=("envmap", "point"), help="lighting (default envmap)")
    p.add_argument("--seed", type=int, default=0, help="sampler seed (default 0)")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    p.set_defaults(func=run)


def parse_resolution(text):
    """``"WxH"`` -> ``(W, H)``; raises ConfigError on anything else."""
    from btfcore.errors import ConfigError

    m = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", text)
    if not m or int(m.group(1)) == 0 or int(m.group(2)) == 0:
        raise ConfigError(f"--res must look like 256x256 (positive width x height), not {text!r}")
    return int(m.group(1)), int(m.group(2))


def run(args) -> int:
    """Render and write the image; returns the exit status."""
    import os

    from btfcore.errors import ConfigError

    res = parse_resolution(args.res)
    if os.path.splitext(args.output)[1].lower() not in (".png", ".exr"):
        raise ConfigError(f"{args.output}: output must end in .png or .exr")
    if args.spp <= 0:
        raise ConfigError(f"--spp must be positive, not {args.spp}")
    from mitsuba_btf import scene_render

    t0 = time.perf_counter()
    img = scene_render.render(args.scene, args.btf, light=args.light, spp=args.spp, resolution=res,
                              variant=args.variant, seed=args.seed, progress=not args.no_progress)
    scene_render.save_image(args.output, img)
    import mitsuba as mi

    print(f"{args.output}: {res[0]}x{res[1]}, {args.spp} spp, {args.light}, {mi.variant()}, "
          f"{time.perf_counter() - t0:.1f} s")
    return 0
