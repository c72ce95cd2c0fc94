"""``mlvq demo``: the README's main job; one material compressed at the default quality and seen as cloth.

What runs is :mod:`compressor.evaluate.demo` (a 32 x 32 wool, the encoder's
default scheme and quality, the scenes tiled so a texel covers about a pixel).
"""
from __future__ import annotations

from . import evaluate as _evaluate


def run(args) -> int:
    from btfcore.errors import ConfigError
    from ..evaluate import demo
    from ..vq.thresholds import DEFAULT_QUALITY

    cfg = _evaluate.config_from_args(args)
    if len(cfg.quality) != 1:
        raise ConfigError("mlvq demo takes one --quality (mlvq evaluate draws rate-distortion curves)")
    if cfg.quality == [None]:
        cfg.quality = [DEFAULT_QUALITY]  # the encoder's default, read now (it may change)
    print(f"mlvq demo: {', '.join(cfg.materials)} at {cfg.texels}x{cfg.texels} texels, quality {cfg.quality[0]:g}, "
          f"scheme {' '.join(f'{k}d' for k in cfg.schemes)}; renders {cfg.resolution}x{cfg.resolution} px at "
          f"{cfg.spp} spp -> {args.output}", flush=True)
    demo.report(cfg, demo.run(cfg, args.output))
    return 0


def register(subparsers) -> None:
    from ..evaluate import demo

    p = subparsers.add_parser("demo", help="compress the default material (wool 32 x 32) and render it as cloth",
                              description="Render wool (32 x 32 texels, cached), compress it at the encoder's default "
                                          "quality, render the sphere and the bunny from the uncompressed and the "
                                          "compressed data with the material tiled so a texel covers about a pixel, "
                                          "print the ratio, CIEDE2000 and MSSIM and where the figures are.")
    p.add_argument("--materials", nargs="+", default=[demo.MATERIAL], help="materials (default: %(default)s)")
    _evaluate.add_options(p, texels=demo.TEXELS, spp=demo.SPP, synth_spp=None, resolution=demo.RESOLUTION,
                          closeup=False)  # the demo's scenes are close-ups already (demo.tiling)
    p.set_defaults(func=run, schemes=[f"{demo.SCHEME}d"], baselines=False, cache=".cache/demo")
