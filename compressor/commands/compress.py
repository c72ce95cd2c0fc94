"""``mlvq compress INPUT -o OUT.mlvq``: MLVQ-compress any supported BTF."""
from __future__ import annotations

import argparse
import contextlib
import os
import sys
import tempfile


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "compress", help="compress a BTF into a .mlvq file",
        description="Compress a BTF (.btfc, UBO2014 .btf, or a UBO2003/UTIA/ATRIUM image folder) with "
                    "multi-level vector quantization. Measured data is resampled onto the MLVQ grid first. "
                    "Checkpoints are written to OUT.ckpt while it runs; --resume continues from one.")
    p.add_argument("input", help="BTF file or image folder")
    p.add_argument("-o", "--output", required=True, help="output .mlvq file (written atomically)")
    p.add_argument("--scheme", default="2d", help="luminance/chroma separation level: 1d, 2d, 3d, 4d or best "
                                                  "(all four, the smallest file wins) [2d]")
    from ..vq.thresholds import DEFAULT_QUALITY

    p.add_argument("--quality", type=float, default=None,
                   help="the one quality knob in (0, 1]: the vector SSIM every node must keep at every level; "
                        "the chroma tolerance is derived from it (docs/compressor.md, 'Quality') "
                        f"[{DEFAULT_QUALITY}]")
    from ..vq.chroma import DEFAULT_MODE, MODES

    p.add_argument("--chroma-error", choices=MODES, default=DEFAULT_MODE,
                   help="chroma error: bias (the colour shift of a node within the tolerance, the RMS difference "
                        "within chroma_rms), wrms (luminance-weighted RMS) or max (largest difference) "
                        f"[{DEFAULT_MODE}]")
    p.add_argument("--threshold", action="append", default=[], metavar="LEVEL=V",
                   help="expert override of one threshold: LEVEL 1-4 (SSIM), chroma (tolerance) or chroma_rms "
                        "(RMS tolerance of --chroma-error bias); repeatable")
    p.add_argument("--backend", choices=("auto", "opencl", "numpy"), default="auto",
                   help="scoring backend; auto = opencl where a GPU exists (or MLVQ_OPENCL_DEVICE is set), "
                        "else numpy [auto]")
    from ..vq.thresholds import DEFAULT_PRESELECT

    p.add_argument("--preselect", type=int, default=None,
                   help="candidates the search index proposes per node before exact scoring; 0 = exhaustive "
                        f"[{DEFAULT_PRESELECT}]")
    p.add_argument("--refine", type=int, default=0, metavar="N",
                   help="refinement passes after the online pass (Lloyd moves and merges in the luminance "
                        "books, every node's promise kept; docs/compressor.md, 'Refinement'): time for ratio [0]")
    p.add_argument("--jobs", type=int, default=1, metavar="N",
                   help="encode N row bands in parallel processes, each with its own codebooks, "
                        "and merge them into one file [1: one codebook set for the whole input]")
    p.add_argument("--bands", type=int, default=None, metavar="N",
                   help="row bands encoded apart (default: --jobs); more bands than jobs bound the memory, "
                        "since a process holds one band's codebooks at a time")
    p.add_argument("--resume", action="store_true", help="continue from OUT.ckpt if it exists")
    p.add_argument("--checkpoint-every", type=float, default=60.0, metavar="S",
                   help="seconds between checkpoints at least [60]; more where writing one "
                        "would take over 2 %% of that")
    p.add_argument("--no-huffman", action="store_true", help="write every index stream fixed width (C.R.4)")
    p.add_argument("--context", action=argparse.BooleanOptionalAction, default=True,
                   help="also consider context-coded index streams (mode 3, docs/format.md: about a fifth fewer "
                        "index bytes); --no-context keeps to the Huffman modes [on]")
    p.add_argument("--mip", action="store_true",
                   help="also store mip levels (2 x 2 box-filtered pyramid down to 1 x 1, encoded against the same "
                        "codebooks; a third more texels to encode) for filtered rendering under minification")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


@contextlib.contextmanager
def _resampled(path, progress):
    """The input as a resampled BTF (measured data resampled into a temporary .btfc)."""
    from ..readers import read_btf

    btf = read_btf(path, progress=progress)
    if btf.kind == "resampled":
        yield btf
        return
    from ..resample import resample

    with tempfile.TemporaryDirectory(prefix="mlvq-compress-") as tmp:
        yield resample(btf, os.path.join(tmp, "resampled.btfc"), dtype="float32", progress=progress)


def run(args) -> int:
    from .. import vq
    from btfcore.mlvq_format import write_mlvq

    if args.jobs < 1 or (args.bands is not None and args.bands < 1):
        from btfcore.errors import ConfigError

        raise ConfigError("--preselect must be >= 0, --jobs and --bands >= 1")
    # Everything that shapes the codebooks, in one record (option errors here, before any work): the
    # encoder runs it, and the evaluation's cache compares it with its own.  --jobs alone cuts the input
    # into as many row bands as processes.
    settings = vq.EncoderSettings(
        scheme=args.scheme, quality=args.quality, thresholds=dict(vq.parse_threshold(t) for t in args.threshold),
        chroma_mode=args.chroma_error, preselect=args.preselect, refine=args.refine,
        bands=args.bands if args.bands is not None else args.jobs)
    ckpt = args.output + ".ckpt"
    best = settings.scheme == "best"
    with _resampled(args.input, not args.quiet) as btf:
        if not best:
            from ..vq.bands import memory_advice

            total = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
            advice = memory_advice(btf.data.shape[0], btf.data.shape[1], args.jobs, args.bands, total)
            if advice:
                print(f"mlvq compress: warning: {args.input}: {advice}", file=sys.stderr)
        run_encoder = vq.compress_mip if args.mip else vq.compress
        m = run_encoder(btf, settings, backend=args.backend, jobs=args.jobs, progress=not args.quiet,
                        checkpoint=ckpt, resume=args.resume, checkpoint_every=args.checkpoint_every)
        if not best and not args.mip and btf.kind == "resampled":
            # made as the evaluation makes its files: recorded so `mlvq evaluate` can reuse the file
            from ..evaluate import cache

            cache.tag_if_as_evaluated(m, args.input, settings, float(m.metadata.get("time_s") or 0.0))
    m.metadata["source"] = os.path.basename(os.fspath(args.input))
    sizes = write_mlvq(args.output, m, huffman=not args.no_huffman, context=args.context)
    from ..vq.bands import checkpoint_files

    for f in checkpoint_files(ckpt, max(args.jobs, settings.bands)):
        with contextlib.suppress(FileNotFoundError):
            os.unlink(f)
    if not args.quiet:
        from btfcore.sizes import size_report

        # "stored" as written: the index streams' payloads after their mode byte (context coding included)
        rep = size_report(m, stored_bytes={n: b - 1 for n, b in sizes.items() if n.endswith(".index") or
                                           n in ("M.lum", "M.chroma")})
        mip_note = f", {len(m.mip)} mip levels" if m.mip else ""
        print(f"{args.output}: scheme {m.scheme}d{mip_note}, {sizes['total']} bytes, C.R.4 1:{rep['cr4']:.0f}, "
              f"HC 1:{rep['hc']:.0f}, stored 1:{rep['stored']:.0f}, {m.metadata['time_s']:.1f} s on {m.metadata['device']}")
        t = m.metadata.get("thresholds", {})
        if "chroma_noise" in m.metadata and "chroma_rms" in t:
            # the input's noise can widen the RMS tolerance (compressor.vq.thresholds.NOISE_RMS): say so
            print(f"  chroma: input noise {m.metadata['chroma_noise']:.4f} per sample; tolerances shift "
                  f"{t['chroma']:.4f}, RMS {t['chroma_rms']:.4f}")
    return 0
