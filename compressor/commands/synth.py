"""``mlvq synth``: render one of the project's materials into a BTF."""
from __future__ import annotations

from btfcore.errors import ConfigError


def register(subparsers) -> None:
    """Add the ``synth`` subcommand."""
    from ..synth.layout import JPEG_QUALITY
    from ..synth.materials import DEFAULT, MATERIALS, REGISTRY, split_listing

    listing = "; ".join(f"{m.name}: {m.description}" for m in REGISTRY.values())
    p = subparsers.add_parser(
        "synth", help="render a tileable micro-geometry material into a BTF (81 x 81 UBO2003 directions)",
        description="Render a material with Mitsuba 3 at the UBO2003 81 views x 81 lights: directional light "
                    "of unit irradiance, rectified orthographic views of an N x N crop of the material's "
                    "surface (geometry continues beyond the crop); values are reflected radiance per unit "
                    "irradiance (light cosine included). Materials: " + listing + ". Sets (encoder defaults are tuned "
                    "on the calibration set only): " + split_listing() + ".")
    p.add_argument("name", nargs="?", default=DEFAULT, choices=MATERIALS, metavar="NAME",
                   help="material: " + ", ".join(MATERIALS) + " (default: %(default)s)")
    p.add_argument("-o", "--output", required=True, metavar="OUT",
                   help="output: a .btfc container, or a folder with --layout ubo2003")
    p.add_argument("--texels", type=int, default=32, help="texels per side of the BTF (default: %(default)s)")
    p.add_argument("--spp", type=int, default=None, help="samples per texel (default: the material's)")
    p.add_argument("--bounces", type=int, default=None,
                   help="indirect paths per sample (default: the material's; 0 = direct light only)")
    p.add_argument("--seed", type=int, default=0, help="render seed; the same seed gives identical output (default: %(default)s)")
    p.add_argument("--layout", choices=("btfc", "ubo2003"), default="btfc",
                   help="btfc: the native measured container; ubo2003: a folder of images per view "
                        "(see --format); default: %(default)s")
    p.add_argument("--format", choices=("png", "jpg", "exr"), default=None, dest="image_format",
                   help="image format of --layout ubo2003: png (default) or jpg (8-bit, like the Bonn files) "
                        "for LDR materials, exr for HDR ones")
    p.add_argument("--jpeg-quality", type=int, default=None, metavar="Q",
                   help=f"JPEG quality 1-100 of --format jpg (default {JPEG_QUALITY}, a guess at the Bonn files', "
                        "docs/data.md)")
    p.add_argument("--jpeg-exposure", type=float, default=None, metavar="E",
                   help="JPEG of an HDR material: store clip(E x value, 0, 1) (highlights above 1/E saturate, as "
                        "in one camera exposure); refused without it")
    p.add_argument("--from", dest="source", default=None, metavar="BTFC",
                   help="with --layout ubo2003: write the images of this already rendered measured container "
                        "instead of rendering (NAME and the render options are then ignored)")
    p.add_argument("--visibility", choices=("cached", "exact"), default="cached",
                   help="light visibility: cached per surface point and shared by the views (default), or one "
                        "shadow ray per sample and light (slower; the reference)")
    p.add_argument("--directions", type=int, default=None, metavar="N",
                   help="render only N of the 81 UBO2003 directions (evenly spread over the list) as views "
                        "and lights: quick looks and tests")
    p.add_argument("--variant", default=None, help="Mitsuba variant (default llvm_ad_rgb, else scalar_rgb)")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    p.set_defaults(func=run)


def run(args) -> int:
    """Render and write the BTF; returns the exit status."""
    import numpy as np

    from btfcore.parameterization import direction_set
    from ..synth.capture import render_to_file

    if args.texels < 1 or args.texels > 4096:
        raise ConfigError(f"--texels must be between 1 and 4096, got {args.texels}")
    if args.spp is not None and args.spp < 1:
        raise ConfigError(f"--spp must be at least 1, got {args.spp}")
    if args.bounces is not None and args.bounces < 0:
        raise ConfigError(f"--bounces must be 0 or more, got {args.bounces}")
    if args.layout != "ubo2003" and (args.image_format is not None or args.jpeg_quality is not None):
        raise ConfigError("--format and --jpeg-quality choose the images of --layout ubo2003; "
                          "a .btfc container stores the values themselves")
    if args.jpeg_exposure is not None and args.image_format != "jpg":
        raise ConfigError("--jpeg-exposure needs --format jpg")
    if args.source is not None and args.layout != "ubo2003":
        raise ConfigError("--from writes an existing container as an image folder: it needs --layout ubo2003")
    if args.jpeg_quality is not None:
        if args.image_format != "jpg":
            raise ConfigError("--jpeg-quality needs --format jpg")
        if not 1 <= args.jpeg_quality <= 100:
            raise ConfigError(f"--jpeg-quality must be between 1 and 100, got {args.jpeg_quality}")
    dirs = None
    if args.directions is not None:
        if not 1 <= args.directions <= 81:
            raise ConfigError(f"--directions must be between 1 and 81, got {args.directions}")
        full = direction_set("ubo2003")
        dirs = full[np.unique(np.round(np.linspace(0, len(full) - 1, args.directions)).astype(int))]
    kw = dict(views=dirs, lights=dirs, progress=not args.no_progress, variant=args.variant, bounces=args.bounces,
              visibility=args.visibility)
    if args.source is not None:
        from ..readers import read_btf
        from ..synth.layout import JPEG_QUALITY, write_folder

        write_folder(read_btf(args.source), args.output, image_format=args.image_format,
                     jpeg_quality=args.jpeg_quality or JPEG_QUALITY, jpeg_exposure=args.jpeg_exposure,
                     progress=not args.no_progress)
    elif args.layout == "ubo2003":
        from ..synth.layout import JPEG_QUALITY, check_format, render_to_folder

        fmt = check_format(args.name, args.image_format, args.jpeg_exposure)
        render_to_folder(args.output, args.name, args.texels, args.spp, args.seed, image_format=fmt,
                         jpeg_quality=args.jpeg_quality or JPEG_QUALITY, jpeg_exposure=args.jpeg_exposure, **kw)
    else:
        render_to_file(args.output, args.name, args.texels, args.spp, args.seed, **kw)
    print(f"wrote {args.output}")
    return 0
