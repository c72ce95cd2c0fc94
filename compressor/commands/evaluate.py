"""``mlvq evaluate``: reproduce the paper's Table 1 on the rendered materials."""
from __future__ import annotations

import argparse
import sys


def add_options(p: argparse.ArgumentParser, *, texels: int, spp: int, synth_spp: int, resolution: int,
                closeup: bool = True) -> None:
    """Options shared by ``evaluate`` and ``demo`` (only their defaults differ)."""
    p.add_argument("-o", "--output", default="results", help="output folder (default: %(default)s)")
    p.add_argument("--texels", type=int, default=texels, help="texels per side of each material (default: %(default)s)")
    p.add_argument("--quality", type=float, nargs="+", default=None, metavar="Q",
                   help="encoder quality in (0, 1]; several values add a rate-distortion figure, "
                        "the table uses the first (default: the encoder's)")
    p.add_argument("--spp", type=int, default=spp, help="samples per pixel of the scene renders (default: %(default)s)")
    p.add_argument("--synth-spp", type=int, default=synth_spp,
                   help="samples per texel of the material renders (default: the material's own)")
    p.add_argument("--resolution", type=int, default=resolution,
                   help="width = height of the scene renders in pixels (default: %(default)s)")
    p.add_argument("--seed", type=int, default=0, help="sampler seed of all renders (default: %(default)s)")
    p.add_argument("--schemes", nargs="+", default=["1d", "2d", "3d", "4d"], metavar="S",
                   help="separation schemes among 1d 2d 3d 4d (default: all four)")
    p.add_argument("--scenes", nargs="+", default=["sphere", "bunny"], help="scenes (default: sphere bunny)")
    p.add_argument("--lights", nargs="+", default=["envmap", "point"], help="lights (default: envmap point)")
    p.add_argument("--baselines", action=argparse.BooleanOptionalAction, default=True,
                   help="FMF and PCA at equal bytes when compressor.baselines is present (default: on)")
    p.add_argument("--cache", default=".cache", help="cache folder for rendered materials and reference renders")
    p.add_argument("--jobs", type=int, default=None,
                   help="processes compressing schemes side by side (default: min(2, cores))")
    p.add_argument("--variant", default=None, help="Mitsuba variant of the scene renders (default: the renderer's)")
    p.add_argument("--closeup", action=argparse.BooleanOptionalAction, default=closeup,
                   help="also render the sphere at about one pixel per texel under each light and score it "
                        "(the close-up columns; default: %(default)s)")
    p.add_argument("--checkpoint-every", type=float, default=60.0, metavar="SECONDS",
                   help="seconds between checkpoints of a compression in progress (default: %(default)s)")


def config_from_args(args):
    """An :class:`~compressor.evaluate.pipeline.EvalConfig` from parsed options (validated)."""
    from btfcore.errors import ConfigError
    from ..evaluate import pipeline

    schemes = []
    for s in args.schemes:
        t = str(s).lower().rstrip("d")
        if t not in ("1", "2", "3", "4"):
            raise ConfigError(f"--schemes: expected 1d, 2d, 3d or 4d, got {s!r}")
        schemes.append(int(t))
    cfg = pipeline.EvalConfig(materials=list(args.materials), texels=args.texels,
                              quality=pipeline.parse_quality(args.quality), spp=args.spp, synth_spp=args.synth_spp,
                              seed=args.seed, schemes=tuple(schemes), resolution=args.resolution,
                              scenes=tuple(args.scenes), lights=tuple(args.lights), baselines=args.baselines,
                              cache_dir=args.cache, variant=args.variant, closeup=args.closeup,
                              checkpoint_s=args.checkpoint_every)
    if args.jobs is not None:
        if args.jobs < 1:
            raise ConfigError(f"--jobs must be at least 1, got {args.jobs}")
        cfg.jobs = args.jobs
    cfg.validate()
    return cfg


def report(out: dict) -> None:
    """Print where the table and the images are."""
    print(f"table:   {out['table']['md']}  (also {out['table']['csv']}, {out['table']['json']})")
    for f in out["figures"]:
        print(f"figure:  {f}")
    if out.get("rate_quality"):
        print(f"rate-distortion: {out['rate_quality']}")
    if out.get("tasks") is not None:
        print(f"cluster: {out['workers']}; {_task_summary(out['tasks'])}")
    print(f"wall time: {out['wall_s']:.1f} s")


def _task_summary(records) -> str:
    """``42 tasks, 30 run (worker 0: 16, worker 1: 14), 12 from the cache``."""
    run = [r for r in records if r["worked"]]
    per = {}
    for r in run:
        per[r["worker"]] = per.get(r["worker"], 0) + 1
    who = ", ".join(f"worker {w}: {n}" for w, n in sorted(per.items()))
    return f"{len(records)} tasks, {len(run)} run{f' ({who})' if who else ''}, {len(records) - len(run)} from the cache"


def run(args) -> int:
    from ..evaluate import pipeline

    cfg = config_from_args(args)
    if args.cluster is not None:
        from ..evaluate.cluster import parse

        parse(args.cluster)  # a malformed address fails before any work
    try:
        runner = None
        if args.cluster:
            from ..evaluate.cluster import GraphRunner

            runner = GraphRunner(args.cluster)
        out = pipeline.evaluate(cfg, args.output, runner=runner)
    except KeyboardInterrupt:
        print(f"mlvq evaluate: stopped; the work finished so far is kept ({cfg.cache_dir}/, {args.output}/files/): "
              "the same command resumes from there", file=sys.stderr)
        raise
    report(out)
    return 0


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "evaluate", help="compress and render materials, write Table 1 and comparison figures",
        description="For each material: render it (cached), resample, compress in every scheme, render the sphere "
                    "and the bunny under an environment map and a point light from the uncompressed and the "
                    "compressed data with the same seeds, and write table1.md/.csv/.json and one figure per "
                    "material into the output folder.")
    from ..synth.materials import split_listing  # numpy only: the help needs no renderer

    p.add_argument("--materials", nargs="+", default=["fabric", "wool", "wallpaper", "leather", "tiles", "metal"],
                   help="materials (default: %(default)s): NAME renders the material with mlvq synth at --texels; "
                        "NAME=PATH evaluates a BTF file instead (a .btfc, measured or resampled, a UBO2014 .btf, "
                        "a folder of UBO2003 images). Sets, " + split_listing().replace("%", "%%")
                        + " (encoder defaults are tuned on the calibration set only and confirmed on the "
                          "held-out set)")
    add_options(p, texels=64, spp=16, synth_spp=None, resolution=128)
    p.add_argument("--cluster", default=None, metavar="ADDRESS",
                   help="run the stages as tasks of a Dask distributed cluster: a scheduler's address "
                        "(tcp://host:8786) or local:N (N local worker processes); the cache folder (--cache) and "
                        "the output folder must be shared by every worker at the same path (README, 'On a "
                        "cluster'). Default: this process, --jobs compressions side by side")
    p.set_defaults(func=run)
