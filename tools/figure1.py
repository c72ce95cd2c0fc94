"""Renders like the paper's Figure 1: bunny and sphere, uncompressed beside compressed, a texel about a pixel.

::

    python tools/figure1.py --input /work/data/wool64r.btfc --mlvq wool64r-2d.mlvq -o docs/img/figure1/ \
        [--resolution 512] [--spp 64] [--seed 0] [--cache .cache/figure1]

Each scene (``scenes/sphere.xml``, ``scenes/bunny.xml``) under each light
(environment map, point light) is rendered from the uncompressed resampled
container (``--input``) and from the compressed file (``--mlvq``) with the
same sampler seed, the material tiled so that a texel covers about one pixel
at this resolution (:func:`compressor.evaluate.demo.tiling`: the demo's
tiling, from the scenes' cameras), so the renders show the material's
structure instead of magnified texels.  The render code is the evaluation's:
:func:`compressor.evaluate.pipeline.cached_render` with the demo's tiled
render stage, the object masks and :func:`~compressor.evaluate.pipeline.score`
(MSSIM over the image, CIEDE2000 over the object's pixels, the reference's
exposure for both).

Written to ``-o``: ``<scene>-<light>-uncompressed.png`` and
``<scene>-<light>-compressed.png`` (8-bit sRGB, both at the reference's
exposure) and ``figure1.png`` (all pairs side by side, one image pixel per
render pixel).  Every render is cached under ``--cache``, keyed on the
file's identity (path, size, modification time), the settings and the
plugin's source, so a rerun with another ``--mlvq`` renders only the
compressed side.  One progress bar covers the renders; the wall time is
printed at the end.
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from btfcore.llvm import configure as _wire_llvm  # noqa: E402
_wire_llvm()  # Dr.Jit's libLLVM before anything imports drjit


def texels_of(path) -> int:
    """Texels per side of a resampled ``.btfc`` or a ``.mlvq`` (square materials only)."""
    from btfcore.errors import ConfigError

    p = os.fspath(path)
    if p.endswith(".mlvq"):
        from compressor.mlvq_summary import describe

        h, w = describe(p)["texels"]
    else:
        from btfcore.container import open_btf

        b = open_btf(p)
        if b.kind != "resampled":
            raise ConfigError(f"{p}: the reference must be a resampled container (mlvq resample), "
                              f"this one is {b.kind!r}")
        h, w = b.data.shape[:2]
    if h != w:
        raise ConfigError(f"{p}: {h} x {w} texels; the scenes' tiling needs a square material")
    return int(h)


def save_png(path, img, exposure: float) -> None:
    """Linear RGB as 8-bit sRGB at ``exposure`` stops (the evaluation's tone mapping), atomically."""
    from PIL import Image

    from btfcore.atomic import atomic_path
    from compressor.metrics import tonemap_rgb8

    with atomic_path(path, suffix=".png") as tmp:
        Image.fromarray(tonemap_rgb8(img, exposure)).save(tmp, format="PNG")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--input", required=True, help="uncompressed resampled .btfc (the reference)")
    ap.add_argument("--mlvq", required=True, help="the compressed file (.mlvq) of the same material")
    ap.add_argument("-o", "--output", default=os.path.join(ROOT, "docs", "img", "figure1"))
    ap.add_argument("--resolution", type=int, default=512, help="width and height in pixels [%(default)s]")
    ap.add_argument("--spp", type=int, default=64, help="samples per pixel [%(default)s]")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--cache", default=os.path.join(ROOT, ".cache", "figure1"), help="render cache [%(default)s]")
    ap.add_argument("--variant", default=None, help="Mitsuba variant (default: the renderer's)")
    args = ap.parse_args(argv)

    from btfcore.errors import BTFFormatError, ConfigError
    from compressor.evaluate import demo, pipeline
    from compressor.evaluate.masks import stand_in_btf
    from compressor.evaluate.progress import Plan

    t0 = time.perf_counter()
    try:
        ref_file, test_file = Path(args.input), Path(args.mlvq)
        for f in (ref_file, test_file):
            if not f.is_file():
                raise ConfigError(f"{f}: no such file")
        n = texels_of(ref_file)
        if texels_of(test_file) != n:
            raise ConfigError(f"{test_file}: {texels_of(test_file)} texels, the reference {ref_file} has {n}")
    except (ConfigError, BTFFormatError) as e:
        print(f"figure1: error: {e}", file=sys.stderr)
        return 2
    cfg = pipeline.EvalConfig(materials=[ref_file.stem], texels=n, spp=args.spp, seed=args.seed,
                              resolution=args.resolution, cache_dir=args.cache, variant=args.variant)
    render = demo.TiledRender(n)
    stages = pipeline.Stages(render=render)
    images = [(s, l) for s in ("bunny", "sphere") for l in pipeline.LIGHTS]
    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    stand_in = stand_in_btf(Path(args.cache) / "materials")
    ref, test, masks = {}, {}, {}
    plan = Plan(desc="figure 1")
    plan.add("render", args.resolution ** 2 * args.spp, count=2 * len(images))
    plan.add("mask", args.resolution ** 2, count=len(images))
    plan.start()
    try:
        for scene, light in images:
            key = (scene, light)
            ref[key] = pipeline.cached_render(stages, cfg, ref_file, scene, light, args.seed, plan=plan,
                                              label="uncompressed")
            test[key] = pipeline.cached_render(stages, cfg, test_file, scene, light, args.seed, plan=plan,
                                               label="compressed")
            masks[key] = pipeline.cached_mask(stages, cfg, stand_in, scene, light, plan=plan)
    finally:
        plan.close()
    scores = pipeline.score(ref, test, masks)
    from compressor.metrics import auto_exposure

    rows = []
    for scene, light in images:
        key = (scene, light)
        e = auto_exposure(ref[key])
        save_png(out / f"{scene}-{light}-uncompressed.png", ref[key], e)
        save_png(out / f"{scene}-{light}-compressed.png", test[key], e)
        rows.append((f"{scene} / {light}", ref[key], test[key], e))
    demo.side_by_side(out / "figure1.png", rows)
    tiles = {s: demo.tiling(s, n, args.resolution) for s in ("bunny", "sphere")}
    print(f"{ref_file.name} ({n} x {n} texels) vs {test_file.name} ({os.path.getsize(test_file):,} bytes): "
          f"{args.resolution} x {args.resolution} px, {args.spp} spp, seed {args.seed}, tiling {tiles}")
    print("| scene / light | MSSIM | mean ΔE00 | p95 ΔE00 |\n|---|--:|--:|--:|")
    for scene, light in images:
        name = f"{scene}/{light}"
        d = scores["de_images"][name]
        print(f"| {name} | {scores['mssim_images'][name]:.4f} | {d['mean']:.2f} | {d['p95']:.2f} |")
    print(f"| mean | {scores['mssim']:.4f} | {scores['de_mean']:.2f} | {scores['de_p95']:.2f} |")
    print(f"figure: {out / 'figure1.png'} (uncompressed | compressed); pairs: {out}/<scene>-<light>-*.png")
    print(f"wall time: {time.perf_counter() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
