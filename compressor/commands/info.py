"""``mlvq info``: describe a BTF input (container, FMF, image folder) or a ``.mlvq`` file."""
from __future__ import annotations

import json


def register(subparsers) -> None:
    """Add the ``info`` subcommand."""
    p = subparsers.add_parser(
        "info", help="describe a BTF (.btfc, UBO2014 .btf, image folder) or a compressed .mlvq file",
        description="For a BTF: kind (measured or resampled), shape, HDR flag, directions, size on disk and "
                    "value range (min, max, mean; streamed, never loaded whole). For a .mlvq file: codebook "
                    "sizes, bytes per section, C.R.1, C.R.4 and Huffman ratios, scheme, quality, where the bytes go (by level "
                    "and kind: index streams, chroma, scales, entry values, header) and for each index stream its "
                    "entropy alone and given its left, upper or parent's-sibling index beside its coded size; "
                    "with --against, "
                    "the errors of its decoded tensor against the resampled original (relative RMS of RGB, "
                    "per-texel luminance vector SSIM mean and worst, chroma CIEDE2000).")
    p.add_argument("file", metavar="FILE", help="a .btfc, .btf (FMF), .mlvq file or a folder of BTF images")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of text")
    p.add_argument("--no-range", action="store_true",
                   help="skip the value range (it reads every value: slow for large image folders)")
    p.add_argument("--against", metavar="RESAMPLED.btfc",
                   help="for a .mlvq file: also print the errors of its decoded tensor against this resampled "
                        "BTF (the one it was compressed from), streamed texel chunk by texel chunk")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    p.set_defaults(func=run)


def _jsonable(o):
    """numpy scalars and arrays in ``describe`` dictionaries, for json.dumps."""
    import numpy as np

    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    return str(o)


def run(args) -> int:
    """Print the description; returns the exit status."""
    from btfcore.errors import ConfigError
    from ..readers import detect

    if args.against and detect(args.file) != "mlvq":
        raise ConfigError(f"{args.file}: --against compares a compressed .mlvq file with its resampled original; "
                          "this is not a .mlvq file")
    if detect(args.file) == "mlvq":
        from ..mlvq_summary import describe, format_description

        d = describe(args.file)
        text = format_description(d)
        if args.against:
            d["tensor_errors"] = against(args.file, args.against, progress=not args.no_progress)
            from ..metrics import format_tensor_errors

            text += "\n" + format_tensor_errors(d["tensor_errors"]) + f"\n  (against {args.against})"
    else:
        from ..readers.summary import describe_btf, format_btf_description

        d = describe_btf(args.file, value_range=not args.no_range, progress=not args.no_progress)
        text = format_btf_description(d)
    print(json.dumps(d, indent=2, default=_jsonable) if args.json else text)
    return 0


def against(mlvq_path, resampled_path, progress: bool = True) -> dict:
    """:func:`compressor.metrics.tensor_errors` of a ``.mlvq`` file against a resampled ``.btfc``.

    Raises :class:`~btfcore.errors.ConfigError` naming the files when the
    second is not a resampled BTF of the same texel count.
    """
    from btfcore.errors import ConfigError
    from ..metrics import tensor_errors
    from btfcore.mlvq_format import read_mlvq
    from ..readers import read_btf

    m = read_mlvq(mlvq_path)
    ref = read_btf(resampled_path, progress=False)
    if ref.kind != "resampled":
        raise ConfigError(f"{resampled_path}: --against needs the resampled BTF the file was compressed from "
                          f"(mlvq resample), not a {ref.kind} one")
    if (ref.height, ref.width) != (m.height, m.width):
        raise ConfigError(f"{resampled_path}: {ref.height} x {ref.width} texels, but {mlvq_path} holds "
                          f"{m.height} x {m.width}")
    return tensor_errors(ref, m, progress=progress)
