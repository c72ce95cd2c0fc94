"""Regenerate the image-diff regression data in ``tests/data/`` (see tests/test_regression_images.py).

What it writes, and how:

* ``regression_wool.mlvq``: the ``wool`` material rendered at 4 x 4 texels
  (``mlvq synth``, seed 0), resampled onto the MLVQ grid and compressed with
  the default encoder in the 2D scheme at quality 0.9 (the whole chain of the
  project, so the file is a real one);
* ``regression_sphere_<light>_<variant>.npy``: linear RGB float32 renders of
  the sphere scene of :func:`sphere_scene` (64 x 64 pixels, 4 spp, sampler
  seed 0) from that file, under a point light and under a small synthetic
  environment map, in ``scalar_rgb`` and ``llvm_ad_rgb`` (the two variants
  draw different sample sequences, so each has its own reference).

Run it only when a change in the decoder *should* change the images (then
say why in the commit)::

    .venv/bin/python tools/make_regression_data.py
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
from pathlib import Path

import numpy as np

from btfcore.llvm import configure as _wire_llvm  # noqa: E402
_wire_llvm()  # Dr.Jit's libLLVM before anything imports drjit

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "tests" / "data"
MLVQ_FILE = DATA / "regression_wool.mlvq"
LIGHTS = ("point", "envmap")
VARIANTS = ("scalar_rgb", "llvm_ad_rgb")
RESOLUTION = 64
SPP = 4
SEED = 0
TEXELS = 4
#: The material repeats this many times across the sphere's uv square.
TILE = 8.0


def reference_path(light: str, variant: str, data: Path = DATA) -> Path:
    """The stored reference image of one light and variant (CUDA uses the LLVM one)."""
    v = "llvm_ad_rgb" if variant.startswith("cuda") else variant
    return Path(data) / f"regression_sphere_{light}_{v}.npy"


def environment(width: int = 32, height: int = 16) -> np.ndarray:
    """A small synthetic sky: a blue-white gradient with a warm sun, linear RGB float32 (H, W, 3)."""
    v = (np.arange(height) + 0.5) / height  # 0 at the zenith
    u = (np.arange(width) + 0.5) / width
    sky = np.stack([0.25 + 0.5 * v, 0.35 + 0.45 * v, 0.6 + 0.3 * v], axis=-1)[:, None, :] * np.ones((1, width, 1))
    du = np.minimum(np.abs(u - 0.3), 1 - np.abs(u - 0.3))[None, :]
    sun = np.exp(-((v[:, None] - 0.3) ** 2 + du ** 2) / (2 * 0.06 ** 2))
    sky = sky + 12.0 * sun[..., None] * np.array([1.0, 0.85, 0.6])
    sky[v > 0.5] *= 0.2  # a darker ground half
    return sky.astype(np.float32)


def sphere_scene(btf_file, light: str, *, resolution: int = RESOLUTION, spp: int = SPP, tile: float = TILE):
    """A Mitsuba scene dict: a unit sphere with the ``btf`` BSDF, seen from the front at 45 deg elevation.

    ``light`` is ``"point"`` (a point light above right of the camera) or
    ``"envmap"`` (:func:`environment`).  Direct lighting only (``max_depth`` 2),
    so every pixel is one BTF lookup per sample.
    """
    import mitsuba as mi

    import mitsuba_btf  # noqa: F401  (registers "btf" for the current variant)

    if light == "point":
        emitter = {"type": "point", "position": [2.5, 3.0, 3.0], "intensity": {"type": "rgb", "value": 30.0}}
    elif light == "envmap":
        emitter = {"type": "envmap", "bitmap": mi.Bitmap(environment()), "scale": 1.0}
    else:
        raise ValueError(f"light must be 'point' or 'envmap', got {light!r}")
    return {
        "type": "scene",
        "integrator": {"type": "path", "max_depth": 2},
        "sensor": {"type": "perspective", "fov": 38,
                   "to_world": mi.ScalarTransform4f().look_at(origin=[0, 2.4, 2.4], target=[0, 0, 0], up=[0, 1, 0]),
                   "sampler": {"type": "independent", "sample_count": spp},
                   "film": {"type": "hdrfilm", "width": resolution, "height": resolution,
                            "rfilter": {"type": "box"}, "pixel_format": "rgb"}},
        # The exact filter: the references check the decoder, not the stochastic draw (which renders the same
        # image in expectation, tests/test_plugin_stochastic.py).
        "sphere": {"type": "sphere", "bsdf": {"type": "btf", "filename": os.fspath(btf_file), "tile": tile,
                                              "stochastic": "none"}},
        "light": emitter,
    }


def render_sphere(btf_file, light: str, variant: str, *, seed: int = SEED, **kw) -> np.ndarray:
    """Render :func:`sphere_scene` in ``variant``; linear RGB float32 (H, W, 3)."""
    import mitsuba as mi

    mi.set_variant(variant)
    import mitsuba_btf

    mitsuba_btf.register()  # explicit: after other stages switched variants in this process
    scene = mi.load_dict(sphere_scene(btf_file, light, **kw))
    img = mi.render(scene, seed=seed)
    return np.array(img, dtype=np.float32)[..., :3]


def make_mlvq(out: Path) -> dict:
    """Synthesize, resample and compress the regression material into ``out``; returns its size report."""
    from compressor import cli, resample, vq
    from btfcore import mlvq_format, sizes
    from compressor.readers import read_btf

    with tempfile.TemporaryDirectory() as tmp:
        measured_path = Path(tmp) / "wool.btfc"
        if cli.main(["synth", "wool", "-o", os.fspath(measured_path), "--texels", str(TEXELS),
                     "--seed", "0", "--no-progress"]):
            raise SystemExit("mlvq synth failed")
        res = resample.resample(read_btf(measured_path), Path(tmp) / "wool.resampled.btfc", progress=False)
        m = vq.compress(res, vq.EncoderSettings(scheme=2, quality=0.9), progress=False)
    # Huffman modes only: the file is also the suite's file of the format before mode 3
    # (tests/test_context_coding.py reads it as an old-format file)
    mlvq_format.write_mlvq(out, m, context=False)
    return sizes.size_report(m)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--keep-mlvq", action="store_true", help="reuse the existing .mlvq, re-render the references")
    ap.add_argument("--out", type=Path, default=DATA,
                    help="folder to write into (default: tests/data; another folder for a trial run)")
    args = ap.parse_args(argv)
    data = args.out
    data.mkdir(parents=True, exist_ok=True)
    mlvq_file = data / MLVQ_FILE.name
    if not (args.keep_mlvq and mlvq_file.is_file()):
        rep = make_mlvq(mlvq_file)
        print(f"wrote {mlvq_file} ({mlvq_file.stat().st_size} bytes, C.R.4 1:{rep['cr4']:.1f})")
    import mitsuba as mi

    from btfcore.atomic import atomic_path

    for variant in VARIANTS:
        if variant not in mi.variants():
            print(f"skipping {variant}: not in this Mitsuba build", file=sys.stderr)
            continue
        for light in LIGHTS:
            img = render_sphere(mlvq_file, light, variant)
            path = reference_path(light, variant, data)
            with atomic_path(path, suffix=".npy") as tmp:
                np.save(tmp, img)
            print(f"wrote {path}  mean {img.mean():.4f}  max {img.max():.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
