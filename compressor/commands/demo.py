"""``mlvq demo``: the README's main job, ``mlvq evaluate`` on the default material at demo size."""
from __future__ import annotations

from . import evaluate as _evaluate

#: Demo size: small enough for a few minutes on 2 cores.
DEMO = dict(texels=8, spp=16, synth_spp=None, resolution=64)


def run(args) -> int:
    from ..evaluate import pipeline

    cfg = _evaluate.config_from_args(args)
    print(f"mlvq demo: material {', '.join(cfg.materials)} at {cfg.texels}x{cfg.texels} texels, "
          f"renders {cfg.resolution}x{cfg.resolution} at {cfg.spp} spp -> {args.output}")
    _evaluate.report(pipeline.evaluate(cfg, args.output))
    return 0


def register(subparsers) -> None:
    p = subparsers.add_parser("demo", help="evaluate the default material (wool) at demo size",
                              description="Render, compress (all four schemes) and re-render the default material "
                                          "at demo size, then print where Table 1 and the figures are.")
    p.add_argument("--materials", nargs="+", default=["wool"], help="materials (default: %(default)s)")
    _evaluate.add_options(p, **DEMO)
    p.set_defaults(func=run)
