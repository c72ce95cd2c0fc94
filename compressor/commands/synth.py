"""``mlvq synth``: render one of the project's materials into a BTF."""
from __future__ import annotations

import argparse

from ..errors import ConfigError


def register(subparsers) -> None:
    """Add the ``synth`` subcommand."""
    from ..synth.materials import DEFAULT, MATERIALS, REGISTRY

    listing = "; ".join(f"{m.name}: {m.description}" for m in REGISTRY.values())
    p = subparsers.add_parser(
        "synth", help="render a tileable micro-geometry material into a BTF (81 x 81 UBO2003 directions)",
        description="Render a material with Mitsuba 3 at the UBO2003 81 views x 81 lights: directional light "
                    "of unit irradiance, rectified orthographic views, 3 x 3 neighbouring tiles; values are "
                    "reflected radiance per unit irradiance (light cosine included). Materials: " + listing,
        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("name", nargs="?", default=DEFAULT, choices=MATERIALS, metavar="NAME",
                   help="material: " + ", ".join(MATERIALS))
    p.add_argument("-o", "--output", required=True, metavar="OUT",
                   help="output: a .btfc container, or a folder with --layout ubo2003")
    p.add_argument("--texels", type=int, default=32, help="texels per side of the BTF")
    p.add_argument("--spp", type=int, default=None, help="samples per texel (default: the material's)")
    p.add_argument("--seed", type=int, default=0, help="render seed (same seed, identical output)")
    p.add_argument("--layout", choices=("btfc", "ubo2003"), default="btfc",
                   help="btfc: the native measured container; ubo2003: a folder of images per view "
                        "(PNG for LDR, EXR for HDR)")
    p.add_argument("--variant", default=None, help="Mitsuba variant (default llvm_ad_rgb, else scalar_rgb)")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    p.set_defaults(func=run)


def run(args) -> int:
    """Render and write the BTF; returns the exit status."""
    from ..synth.render import render_to_file

    if args.texels < 1 or args.texels > 4096:
        raise ConfigError(f"--texels must be between 1 and 4096, got {args.texels}")
    if args.spp is not None and args.spp < 1:
        raise ConfigError(f"--spp must be at least 1, got {args.spp}")
    if args.layout == "ubo2003":
        from ..synth.layout import render_to_folder

        render_to_folder(args.output, args.name, args.texels, args.spp, args.seed,
                         progress=not args.no_progress, variant=args.variant)
    else:
        render_to_file(args.output, args.name, args.texels, args.spp, args.seed,
                       progress=not args.no_progress, variant=args.variant)
    print(f"wrote {args.output}")
    return 0
