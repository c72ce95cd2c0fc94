"""``mlvq resample``: measured BTF (any supported input) -> resampled ``.btfc`` on the MLVQ grid."""
from __future__ import annotations

import argparse
import contextlib
import os
import tempfile


def register(subparsers) -> None:
    """Add the ``resample`` subcommand."""
    p = subparsers.add_parser(
        "resample", help="resample a measured BTF onto the 16 x 7 x 11 x 11 MLVQ grid",
        description="Barycentric interpolation over the triangulated view and light direction sets "
                    "(3 x 3 measured samples per grid value), clamped to the measured hull beyond 75 deg; "
                    "see docs/data.md. INPUT is a .btfc container, a UBO2014 .btf (FMF) file or a folder of "
                    "UBO2003/UTIA/ATRIUM images; FMF and image inputs are first decoded into a temporary "
                    "measured container beside OUT, so memory stays at one block of texels.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("input", metavar="INPUT", help="measured BTF: .btfc, .btf (FMF) or an image folder")
    p.add_argument("-o", "--output", required=True, metavar="OUT.btfc", help="resampled container to write")
    p.add_argument("--dtype", choices=("float16", "float32"), default="float16", help="output value type")
    p.add_argument("--block", type=int, default=512, metavar="TEXELS",
                   help="texels resampled per block (memory about TEXELS x 0.24 MB for 81 x 81 directions)")
    p.add_argument("--keep-measured", metavar="PATH.btfc", default=None,
                   help="for FMF and image inputs: keep the decoded measured container here")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bars")
    p.set_defaults(func=run)


def run(args) -> int:
    """Read, resample and write atomically; returns the exit status."""
    from ..errors import BTFFormatError, ConfigError
    from ..readers import detect, read_btf
    from ..resample import resample

    if args.block < 1:
        raise ConfigError(f"--block must be at least 1, got {args.block}")
    kind = detect(args.input)
    if kind == "mlvq":
        raise BTFFormatError(args.input, "input", "a measured BTF (.btfc, .btf or image folder)",
                             "a compressed .mlvq file (use mlvq decode)")
    progress = not args.no_progress
    with contextlib.ExitStack() as stack:
        if kind == "btfc":
            measured = read_btf(args.input)
        else:
            if args.keep_measured:
                tmp = args.keep_measured
            else:
                folder = os.path.dirname(os.path.abspath(args.output))
                os.makedirs(folder, exist_ok=True)
                fd, tmp = tempfile.mkstemp(prefix=".measured.", suffix=".btfc", dir=folder)
                os.close(fd)
                stack.callback(lambda: os.path.exists(tmp) and os.unlink(tmp))
            # float32 keeps the decoded values exactly as read; the file is memory-mapped, not loaded.
            measured = read_btf(args.input, tmp, dtype="float32", progress=progress)
        out = resample(measured, args.output, dtype=args.dtype, progress=progress, block_texels=args.block)
        del measured
    print(f"wrote {args.output}: {out.height} x {out.width} texels, {out.data.dtype.name}, "
          f"{os.path.getsize(args.output):,} bytes")
    return 0
