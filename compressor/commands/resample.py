"""``mlvq resample``: measured BTF (any supported input) -> resampled ``.btfc`` on the MLVQ grid."""
from __future__ import annotations

import argparse
import os


def register(subparsers) -> None:
    """Add the ``resample`` subcommand."""
    p = subparsers.add_parser(
        "resample", help="resample a measured BTF onto the 16 x 7 x 11 x 11 MLVQ grid",
        description="Barycentric interpolation over the triangulated view and light direction sets "
                    "(3 x 3 measured samples per grid value), clamped to the measured hull beyond 75 deg; "
                    "see docs/data.md. INPUT is a .btfc container, a UBO2014 .btf (FMF) file or a folder of "
                    "UBO2003/UTIA/ATRIUM images. FMF files are reconstructed block by block straight into "
                    "the resampler; image folders are first decoded into a temporary measured container "
                    "beside OUT (removed afterwards); memory stays at one block of texels.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("input", metavar="INPUT", help="measured BTF: .btfc, .btf (FMF) or an image folder")
    p.add_argument("-o", "--output", required=True, metavar="OUT.btfc", help="resampled container to write")
    p.add_argument("--dtype", choices=("float16", "float32"), default="float16", help="output value type")
    p.add_argument("--block", type=int, default=512, metavar="TEXELS",
                   help="texels resampled per block (memory about TEXELS x 0.24 MB for 81 x 81 directions)")
    p.add_argument("--keep-measured", metavar="PATH.btfc", default=None,
                   help="keep the decoded measured container here (FMF and image inputs)")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bars")
    p.set_defaults(func=run)


def run(args) -> int:
    """Read, resample and write atomically; returns the exit status."""
    from btfcore.errors import ConfigError
    from ..resample import resample_file

    if args.block < 1:
        raise ConfigError(f"--block must be at least 1, got {args.block}")
    out = resample_file(args.input, args.output, dtype=args.dtype, progress=not args.no_progress,
                        block_texels=args.block, keep_measured=args.keep_measured)
    print(f"wrote {args.output}: {out.height} x {out.width} texels, {out.data.dtype.name}, "
          f"{os.path.getsize(args.output):,} bytes")
    return 0
