"""Compress-then-render evaluation: the measurements behind Table 1 (``mlvq evaluate``).

For every material the pipeline runs the project's stages in the order of the
data flow, each through the module that owns it:

1. render the material's BTF (:mod:`compressor.synth`, as ``mlvq synth`` does), cached
   under ``.cache/`` by name, texels, spp, seed and the renderer's source;
2. resample it onto the MLVQ grid (:func:`compressor.resample.resample`), cached;
3. compress it in every requested scheme (:func:`compressor.vq.compress`),
   write the ``.mlvq`` (:func:`btfcore.mlvq_format.write_mlvq`) and account
   its sizes (:func:`btfcore.sizes.size_report`);
4. render every scene (sphere, bunny) under every light (environment map,
   point light) from the uncompressed resampled container and from each
   ``.mlvq`` with the same sampler seed (:func:`mitsuba_btf.scene_render.render`);
   the reference is rendered once more with another seed, which gives the
   Monte Carlo noise floor of the MSSIM and the ΔE;
5. score each compressed render with :func:`compressor.metrics.mssim` and
   :func:`compressor.metrics.delta_e` (CIEDE2000 over the object's pixels,
   :func:`.masks.object_mask`; same exposure for both images, chosen from the
   reference), average over the images;
6. score each compressed *file* against the resampled tensor, independent of
   any render (:func:`compressor.metrics.tensor_errors`: relative RMS, texel
   luminance SSIM, chroma CIEDE2000);
7. optionally the baselines at the best file's byte sizes, and with several
   qualities at each quality's best C.R.4 size too
   (:func:`compressor.baselines.run`);
8. write Table 1 (:mod:`.table`), one comparison figure per material and, with
   several qualities, the rate-distortion figure (:mod:`.figures`).

Every piece of work is kept as it finishes (:mod:`.cache` names what each is
keyed on: a compression on its source, settings and the encoder's source
code), so a stopped run resumes where it was; one progress bar
(:mod:`.progress`) covers the whole plan with the time left.

With ``--cluster`` the same pieces of work run first as tasks of a Dask
cluster (:mod:`.graph` lists them with their dependencies, :mod:`.cluster`
runs them), each into the cache; this module then writes the table and the
figures from the cache as it does after a local run.  A new stage added here
adds its tasks' builder to :data:`.graph.MATERIAL_STAGES`.

The stages are plain callables in a :class:`Stages` record, bound by default
to the functions below, each a direct call of the module that owns the step;
a caller can substitute a stage (e.g. :func:`btfcore.codebooks.build_exact`
as a lossless encoder).
"""
from __future__ import annotations

import contextlib
import json
import math
import os
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from btfcore import mlvq_format, sizes
from btfcore.errors import BTFFormatError, ConfigError

from .. import metrics, vq
from ..resample import resample
from ..synth.capture import render_to_file
from . import cache, figures, table
from .masks import stand_in_btf
from .progress import Plan, Timer
from .views import CLOSEUP_MAX, CLOSEUP_MIN, CLOSEUP_SCENE, closeup_resolution, tiling  # noqa: F401

SCENES = ("sphere", "bunny")
LIGHTS = ("envmap", "point")
DEFAULT_MATERIALS = ("fabric", "wool", "wallpaper", "leather", "tiles", "metal")


# ----------------------------------------------------------------- settings
@dataclass
class EvalConfig:
    """Settings of one evaluation run (all shown above the table and kept in the JSON).

    Attributes
    ----------
    materials : list of str
        Names known to :mod:`compressor.synth`.
    texels : int
        Texels per side of each rendered material.
    quality : list of float or None
        Encoder ``--quality`` settings; the table uses the first, all of them
        feed the rate-quality figure.  ``None``: the encoder's default.
    spp : int
        Samples per pixel of the scene renders.
    synth_spp : int or None
        Samples per texel of the material renders (the BTF's own noise);
        ``None``: the material's default.
    seed : int
        Sampler seed of every scene render (the noise floor uses ``seed + 1``)
        and of the material renders.
    schemes : tuple of int
    resolution : int
        Width and height of the scene renders in pixels.
    scenes, lights : tuple of str
    baselines : bool
        Run :func:`compressor.baselines.run` when it is importable.
    cache_dir : str
        Where rendered and resampled materials are cached.
    variant : str or None
        Mitsuba variant for the scene renders (``None``: the renderer's default).
    jobs : int
        Processes compressing schemes side by side (default: up to 2 cores).
    closeup : bool
        Also render and score the close-up (:data:`CLOSEUP_SCENE` at one pixel per texel,
        :func:`closeup_resolution`) under every light of ``lights``.
    checkpoint_s : float
        Seconds between two checkpoints of a compression in progress (a stopped
        run or a killed cluster worker resumes from the last one); the codebooks
        do not depend on it.
    """

    materials: list = field(default_factory=lambda: ["wool"])
    texels: int = 32
    quality: list = field(default_factory=lambda: [None])
    spp: int = 16
    synth_spp: int | None = None
    seed: int = 0
    schemes: tuple = (1, 2, 3, 4)
    resolution: int = 96
    scenes: tuple = SCENES
    lights: tuple = LIGHTS
    baselines: bool = True
    cache_dir: str = ".cache"
    variant: str | None = None
    jobs: int = field(default_factory=lambda: min(2, os.cpu_count() or 1))
    closeup: bool = True
    checkpoint_s: float = 60.0

    def validate(self) -> None:
        """Raise :class:`ConfigError` for settings no stage could run with."""
        if not self.materials:
            raise ConfigError("evaluate: no materials given")
        if not self.checkpoint_s >= 0:
            raise ConfigError(f"evaluate: --checkpoint-every must be at least 0 seconds, got {self.checkpoint_s}")
        for name, v, lo in (("--texels", self.texels, 1), ("--spp", self.spp, 1),
                            ("--synth-spp", self.synth_spp, 1), ("--resolution", self.resolution, 11)):
            if v is not None and int(v) < lo:
                raise ConfigError(f"evaluate: {name} must be at least {lo}, got {v}")
        bad = [k for k in self.schemes if int(k) not in (1, 2, 3, 4)]
        if bad or not self.schemes:
            raise ConfigError(f"evaluate: schemes must be among 1 2 3 4, got {list(self.schemes)}")
        unknown_s = [s for s in self.scenes if s not in SCENES]
        unknown_l = [s for s in self.lights if s not in LIGHTS]
        if unknown_s or unknown_l:
            raise ConfigError(f"evaluate: unknown scene(s) {unknown_s} or light(s) {unknown_l}; "
                              f"known: scenes {list(SCENES)}, lights {list(LIGHTS)}")
        for q in self.quality:
            if q is not None and not (0.0 < float(q) <= 1.0):
                raise ConfigError(f"evaluate: --quality must lie in (0, 1], got {q}")
        names = [split_material(m)[0] for m in self.materials]
        if len(set(names)) < len(names):
            raise ConfigError(f"evaluate: material names must differ, got {names}")
        for m in self.materials:
            _, src = split_material(m)
            if src is not None and not src.exists():
                raise ConfigError(f"evaluate: material {m!r}: {src} does not exist")


def split_material(spec: str) -> tuple[str, Path | None]:
    """``NAME`` (rendered by ``mlvq synth``) or ``NAME=PATH`` (a BTF read as it is: a ``.btfc``, measured
    or resampled, a UBO2014 ``.btf`` or a folder of UBO2003 images) as ``(name, path or None)``."""
    name, eq, path = str(spec).partition("=")
    if not eq:
        return name, None
    if not name or not path or "/" in name:
        raise ConfigError(f"evaluate: material {spec!r}: expected NAME or NAME=PATH")
    return name, Path(path)


# ----------------------------------------------------------------- stages
def synth_material(name: str, out_path: Path, *, texels: int, spp: int, seed: int):
    """Render material ``name`` into ``out_path`` (:func:`compressor.synth.capture.render_to_file`)."""
    return render_to_file(out_path, name, texels, spp, seed, progress=True)


def resample_btf(measured, out_path: Path):
    """Resample onto the MLVQ grid into ``out_path`` (:func:`compressor.resample.resample`)."""
    return resample(measured, out_path, progress=True)


def compress_btf(resampled, *, scheme: int, quality, checkpoint=None, resume=False, checkpoint_every=60.0,
                 stop_after=None):
    """Build the MLVQ codebooks of one scheme at ``quality`` (``None``: the encoder's default), every other
    setting the encoder's default (:func:`compressor.vq.compress`; ``stop_after``: stop as Ctrl-C would after
    that many texels, for tests of the resume)."""
    return vq.compress(resampled, vq.EncoderSettings(scheme=scheme, quality=quality), progress=True,
                       checkpoint=checkpoint, resume=resume, checkpoint_every=checkpoint_every,
                       stop_after=stop_after)


def write_mlvq(m, path: Path):
    """Write a ``.mlvq`` file (:func:`btfcore.mlvq_format.write_mlvq`)."""
    return mlvq_format.write_mlvq(path, m)


def size_report(m) -> dict:
    """Byte accounting of ``m`` (:func:`btfcore.sizes.size_report`)."""
    return sizes.size_report(m)


def render_mask(scene: str, btf_file: Path, *, light: str, resolution: int, variant=None) -> np.ndarray:
    """The object's pixels in ``scenes/<scene>.xml`` (:func:`.masks.object_mask`), boolean ``(res, res)``."""
    from .masks import object_mask

    return object_mask(scene, btf_file, light=light, resolution=resolution, variant=variant)


def file_errors(resampled, path: Path) -> dict:
    """:func:`compressor.metrics.tensor_errors` of the ``.mlvq`` file as written (what the plugin renders)."""
    return metrics.tensor_errors(resampled, mlvq_format.read_mlvq(path))


def render_image(scene: str, btf_file: Path, *, light: str, spp: int, resolution: int, seed: int,
                 variant=None, **params) -> np.ndarray:
    """Render ``scenes/<scene>.xml`` with ``btf_file`` (:func:`mitsuba_btf.scene_render.render`) as linear RGB.

    ``params``: scene parameters (the close-up's ``tile_u`` and ``tile_v``)."""
    from mitsuba_btf.scene_render import render  # Mitsuba loads only when a render is asked for

    img = render(scene, os.fspath(btf_file), light=light, spp=spp, resolution=(resolution, resolution), seed=seed,
                 variant=variant, **params)
    a = np.asarray(img, dtype=np.float32)
    if a.ndim == 3 and a.shape[-1] > 3:
        a = a[..., :3]
    return a


def run_baselines(resampled, budgets: dict, out_dir: Path, prefix: str):
    """The baselines (:func:`compressor.baselines.run`) at the given byte budgets."""
    from .. import baselines

    return baselines.run(resampled, budgets, out_dir, prefix=prefix, progress=True)


@dataclass
class Stages:
    """The callables the pipeline runs; defaults are the project's modules."""

    synth: Callable = synth_material
    resample: Callable = resample_btf
    compress: Callable = compress_btf
    write: Callable = write_mlvq
    sizes: Callable = size_report
    render: Callable = render_image
    mask: Callable = render_mask
    tensor: Callable = file_errors
    baselines: Callable | None = run_baselines


# ----------------------------------------------------------------- sizes
def ratios(report: dict, n_texels: int, hdr: bool) -> dict:
    """``cr1``, ``cr4``, ``hc`` (the N of 1:N) and their byte counts from a size report.

    Accepts the ratios themselves (``cr1``, ``cr4``, ``hc``) or byte counts
    (``cr1_bytes``, ``cr4_bytes``, ``hc_bytes``, with ``raw_bytes`` or the
    notes' raw size: 81 x 81 x 3 bytes per texel, x 1.5 for HDR).
    """
    raw = report.get("raw_bytes") or 81 * 81 * 3 * n_texels * (1.5 if hdr else 1.0)
    out = {"raw_bytes": float(raw)}
    for key in ("cr1", "cr4", "hc"):
        b = report.get(f"{key}_bytes")
        r = report.get(key)
        if r is None and b:
            r = raw / b
        if b is None and r:
            b = raw / r
        if r is None:
            raise ConfigError(f"size report lacks {key!r} and {key + '_bytes'!r}: keys {sorted(report)}")
        out[key], out[f"{key}_bytes"] = float(r), float(b)
    if report.get("stored_bytes"):  # ours beyond the paper (mode 2 streams); optional in a report
        out["stored"], out["stored_bytes"] = raw / report["stored_bytes"], float(report["stored_bytes"])
    return out


# ----------------------------------------------------------------- caching
def cache_key(name: str, texels: int, spp, seed: int) -> str:
    """File stem of a cached material: everything its render depends on (``spp`` None: the material's)."""
    return f"{name}-t{texels}-spp{'default' if spp is None else spp}-s{seed}"


def _stage_name(fn) -> str:
    """A stage's name in cache keys: its module and qualified name; a callable object's class, and its
    ``stage_key`` (what its instances differ in), never its repr (which carries an address: every run
    would miss)."""
    if hasattr(fn, "__qualname__"):
        return f"{getattr(fn, '__module__', '?')}.{fn.__qualname__}"
    cls = type(fn)
    return f"{cls.__module__}.{cls.__qualname__}[{getattr(fn, 'stage_key', '')}]"


def _image_cache(cache_dir: Path, btf_path: Path, **settings) -> Path:
    # Keyed on the BTF file's identity (path, size, mtime), every render
    # setting and the plugin's source (cache.render_digest), so a re-rendered
    # material, a recompressed file, a changed setting or decoder misses.
    blob = {"btf": cache.identity(btf_path), "plugin": cache.render_digest(), **settings}
    return cache_dir / "renders" / (cache.key_hash(blob) + ".npy")


def _view(cfg: EvalConfig, scene: str, texels: int | None):
    """``(scene, resolution, scene parameters)`` of image ``scene`` (``"closeup"``: :data:`CLOSEUP_SCENE` tiled)."""
    if scene != "closeup":
        return scene, cfg.resolution, {}
    res = closeup_resolution(texels)
    return CLOSEUP_SCENE, res, tiling(CLOSEUP_SCENE, int(texels), res)


def cached_render(stages: Stages, cfg: EvalConfig, btf_path: Path, scene: str, light: str, seed: int,
                  use_cache: bool = True, plan: Plan | None = None, label: str = "",
                  texels: int | None = None) -> np.ndarray:
    """A render of ``btf_path``, cached under ``cache_dir/renders`` (every render is done once).

    ``scene`` ``"closeup"``: the close-up of a material of ``texels`` per side (:func:`_view`)."""
    real, res, params = _view(cfg, scene, texels)
    settings = dict(scene=real, light=light, spp=cfg.spp, res=res, seed=seed, variant=cfg.variant,
                    stage=_stage_name(stages.render), **params)
    path = _image_cache(Path(cfg.cache_dir), btf_path, **settings)
    units = res ** 2 * cfg.spp
    img = cache.load_npy(path) if use_cache else None
    if img is not None:
        if plan is not None:
            plan.finish("render", units, cached=True)
        return img
    if plan is not None:
        plan.note(f"render {label or Path(btf_path).name}: {scene}/{light}")
    with Timer() as t:
        img = stages.render(real, btf_path, light=light, spp=cfg.spp, resolution=res, seed=seed,
                            variant=cfg.variant, **params)
    if not np.all(np.isfinite(img)):
        raise ConfigError(f"render of {scene} ({light}) from {btf_path} contains NaN or Inf")
    if use_cache:
        cache.save_npy(path, img)
    if plan is not None:
        plan.finish("render", units, seconds=t.s)
    return img


def cached_mask(stages: Stages, cfg: EvalConfig, stand_in: Path, scene: str, light: str,
                plan: Plan | None = None, texels: int | None = None) -> np.ndarray:
    """:func:`render_mask` of one image, cached under ``cache_dir/masks`` (tiling moves no pixel of the object)."""
    real, res, _ = _view(cfg, scene, texels)
    key = {"scene": real, "light": light, "res": res, "variant": cfg.variant,
           "stand_in": cache.identity(stand_in), "plugin": cache.render_digest(), "stage": _stage_name(stages.mask)}
    path = Path(cfg.cache_dir) / "masks" / (cache.key_hash(key) + ".npy")
    m = cache.load_npy(path)
    if m is not None:
        if plan is not None:
            plan.finish("mask", res ** 2, cached=True)
        return m
    with Timer() as t:
        m = np.asarray(stages.mask(real, stand_in, light=light, resolution=res, variant=cfg.variant))
    cache.save_npy(path, m)
    if plan is not None:
        plan.finish("mask", res ** 2, seconds=t.s)
    return m


def _cached_record(cfg: EvalConfig, folder: str, key: dict, compute: Callable, *, plan: Plan | None, kind: str,
                   units: float, label: str, valid: Callable = lambda value: True):
    """``compute()``, or its JSON record under ``cache_dir/<folder>`` when one was stored for the same ``key``
    and ``valid(value)`` holds; the value returned is the JSON round trip, as a resumed run reads it back."""
    key = json.loads(json.dumps(key, default=cache._plain))
    store = Path(cfg.cache_dir) / folder / (cache.key_hash(key) + ".json")
    rec = cache.load_json(store)
    if rec is not None and rec.get("key") == key and valid(rec.get("value")):
        if plan is not None:
            plan.finish(kind, units, cached=True)
        return rec["value"]
    if plan is not None:
        plan.note(label)
    with Timer() as t:
        value = json.loads(json.dumps(compute(), default=cache._plain))
    if value is not None:
        cache.save_json(store, {"key": key, "value": value})
    if plan is not None:
        plan.finish(kind, units, seconds=t.s)
    return value


def cached_tensor_errors(stages: Stages, cfg: EvalConfig, resampled, res_path: Path, path: Path,
                         plan: Plan | None = None) -> dict:
    """The file's tensor errors (``stages.tensor``), cached under ``cache_dir/tensor`` by both files' identities."""
    key = {"file": cache.identity(path), "source": cache.identity(res_path), "stage": _stage_name(stages.tensor),
           "metrics": cache.package_digest("compressor.metrics", "btfcore.codebooks", "btfcore.mlvq_format")}
    return _cached_record(cfg, "tensor", key, lambda: stages.tensor(resampled, path), plan=plan, kind="tensor",
                          units=int(resampled.n_texels), label=f"tensor errors of {Path(path).name}")


def material_stem(stages: Stages, cfg: EvalConfig, name: str) -> str:
    """File stem of the cached material: :func:`cache_key`, and with the default renderer the digest of its source."""
    stem = cache_key(name, cfg.texels, cfg.synth_spp, cfg.seed)
    if stages.synth is synth_material and stages.resample is resample_btf:
        stem += "-" + cache.synth_digest()[:10]
    return stem


def _say(plan: Plan | None, message: str) -> None:
    if plan is not None:
        plan.say(message)
    else:
        print(message, file=sys.stderr, flush=True)


def _say_stale_materials(cache_dir: Path, base: str, digest: str, name: str, plan: Plan | None) -> None:
    """Name the cached renders of the same material, size, spp and seed (``base``) made by another
    renderer source than ``digest`` (their stems differ only in it), so a run resumed after a code change
    says why it renders again rather than appearing to ignore its cache."""
    for p in sorted(cache_dir.glob(f"{base}-*.resampled.btfc")):
        other = p.name[len(base) + 1:-len(".resampled.btfc")]
        if other != digest and "-" not in other:
            _say(plan, f"{p} is there but not reused: made by another material renderer or resampler "
                       f"source ({other}; this checkout: {digest}); rendering {name} again")


def prepare_material(stages: Stages, cfg: EvalConfig, name: str, plan: Plan | None = None):
    """The material's resampled BTF and its path, rendered and resampled on a cache miss.

    Both files are written atomically by their stages, so a file under its
    name is complete: a run stopped after the render resumes with the
    resampling.  ``name`` may be ``NAME=PATH`` (:func:`split_material`): a
    resampled ``.btfc`` is used in place, any other BTF is resampled into the
    cache, keyed on the file's identity.
    """
    from btfcore.container import open_btf

    cache_dir = Path(cfg.cache_dir) / "materials"
    cache_dir.mkdir(parents=True, exist_ok=True)
    name, src = split_material(name)
    if src is not None:
        return _given_material(stages, cfg, name, src, cache_dir, plan)
    stem = material_stem(stages, cfg, name)
    raw_path, res_path = cache_dir / f"{stem}.btfc", cache_dir / f"{stem}.resampled.btfc"
    texels = cfg.texels ** 2
    if res_path.is_file():
        if plan is not None:
            plan.finish("synth", texels, cached=True)
            plan.finish("resample", texels, cached=True)
        return open_btf(res_path), res_path
    base = cache_key(name, cfg.texels, cfg.synth_spp, cfg.seed)
    if stem != base:  # the default renderer: the stem ends in its source digest
        _say_stale_materials(cache_dir, base, stem[len(base) + 1:], name, plan)
    measured = None
    if raw_path.is_file():
        from ..readers import read_btf

        try:
            measured = read_btf(raw_path)
        except (BTFFormatError, OSError):  # unreadable (a damaged cache entry): rendered again
            measured = None
    if measured is not None:
        if plan is not None:
            plan.finish("synth", texels, cached=True)
    else:
        if plan is not None:
            plan.note(f"{name}: material render")
        with Timer() as t:
            measured = stages.synth(name, raw_path, texels=cfg.texels, spp=cfg.synth_spp, seed=cfg.seed)
        if plan is not None:
            plan.finish("synth", texels, seconds=t.s)
    if plan is not None:
        plan.note(f"{name}: resample")
    with Timer() as t:
        resampled = stages.resample(measured, res_path)
    if plan is not None:
        plan.finish("resample", texels, seconds=t.s)
    return resampled, res_path


def _given_material(stages: Stages, cfg: EvalConfig, name: str, src: Path, cache_dir: Path, plan):
    from btfcore.container import open_btf
    from ..readers import detect, read_btf

    stem = f"{name}-{cache.key_hash(cache.identity(src))}"
    res_path = cache_dir / f"{stem}.resampled.btfc"
    if detect(src) == "btfc":
        btf = open_btf(src)
        if btf.kind == "resampled":
            res_path, measured = src, None
        else:
            measured = btf
    else:
        measured = None if res_path.is_file() else read_btf(src, cache_dir / f"{stem}.btfc")
    texels = None
    if plan is not None:
        plan.finish("synth", None, cached=True)
    if measured is not None and not res_path.is_file():
        texels = int(measured.height) * int(measured.width)
        if plan is not None:
            plan.note(f"{name}: resample {src}")
        with Timer() as t:
            stages.resample(measured, res_path)
        if plan is not None:
            plan.finish("resample", texels, seconds=t.s)
    elif plan is not None:
        plan.finish("resample", None, cached=True)
    resampled = open_btf(res_path)
    if resampled.kind != "resampled":
        raise ConfigError(f"evaluate: material {name}={src}: expected a BTF, got a {resampled.kind!r} file")
    return resampled, res_path


# ----------------------------------------------------------------- one material
def _images(cfg: EvalConfig):
    return [(s, l) for s in cfg.scenes for l in cfg.lights]


def _closeups(cfg: EvalConfig):
    """The close-up images ``("closeup", light)`` of a run (none with ``closeup=False``)."""
    return [("closeup", l) for l in cfg.lights] if cfg.closeup else []


def score(reference: dict, test: dict, masks: dict | None = None) -> dict:
    """MSSIM and CIEDE2000 of each test image against its reference, and their means over the images.

    Both use the reference's exposure (:func:`compressor.metrics.auto_exposure`).
    MSSIM is the paper's, over the whole image; ΔE is summarized over the
    object's pixels (``masks[key]``; the whole image where a mask is missing).

    Returns
    -------
    dict
        ``mssim``, ``mssim_images`` and, with ``masks``, ``de_mean`` and
        ``de_p95`` (the means over the images of each image's mean and 95th
        percentile) and ``de_images`` (``{"scene/light": {"mean", "p95"}}``).
    """
    per, de = {}, {}
    for key, ref in reference.items():
        e = metrics.auto_exposure(ref)
        name = "/".join(key)
        per[name] = metrics.mssim(ref, test[key], exposure=e)
        if masks is not None:
            d = metrics.delta_e(ref, test[key], exposure=e, mask=masks.get(key))
            de[name] = {"mean": d["mean"], "p95": d["p95"]}
    out = {"mssim": float(np.mean(list(per.values()))), "mssim_images": per}
    if de:
        out.update(de_mean=float(np.mean([v["mean"] for v in de.values()])),
                   de_p95=float(np.mean([v["p95"] for v in de.values()])), de_images=de)
    return out


def _jobs(cfg: EvalConfig, files: Path, name: str) -> list:
    """``(quality index, quality, scheme, .mlvq path)`` of every compression of one material.

    The encoder's default quality, given or not, names no quality (:func:`.cache.name_quality`).
    """
    def path(q, k):
        nq = cache.name_quality(q)
        return files / f"{name}-{k}d{'' if nq is None else f'-q{nq:g}'}.mlvq"

    return [(qi, q, int(k), path(q, k)) for qi, q in enumerate(cfg.quality) for k in cfg.schemes]


def evaluate_material(name: str, cfg: EvalConfig, out_dir: Path, stages: Stages | None = None,
                      plan: Plan | None = None) -> dict:
    """Every measurement of one material (one entry of ``results`` for :func:`table.write_table`).

    Every piece of work is kept as it finishes (:mod:`.cache`): the material,
    each compression (its ``.mlvq`` in ``out_dir/files``), each render, mask
    and tensor error record and the baselines' rows, so a rerun after an
    interruption does only what is left.

    Returns
    -------
    dict
        ``material``, ``texels``, ``hdr``, ``noise_floor_mssim``,
        ``noise_floor_de``, ``schemes`` (per scheme: ``time_s``, ``cr1``,
        ``cr4``, ``hc``, the byte counts, ``mssim``, ``mssim_images``,
        ``de_mean``, ``de_p95``, ``de_images``, ``tensor`` (the file's
        :func:`compressor.metrics.tensor_errors`), ``file``, ``codebooks``),
        ``rate_quality`` points (one per scheme and quality, with the same
        measures), ``figure`` and (when run) ``baselines``.
    """
    stages = stages or Stages()
    out_dir = Path(out_dir)
    m = measure_material(name, cfg, out_dir, stages, plan)
    result, ref, masks, tests = m.result, m.ref, m.masks, m.tests
    name, imgs, best = result["material"], _images(cfg), result["best_scheme"]
    fig = out_dir / f"{name}.png"
    panels = _panels(imgs, ref, tests[best], masks, result["schemes"][best])
    figures.comparison_figure(fig, f"{name}: {best}D scheme, C.R.4 1:{result['schemes'][best]['cr4']:.0f} "
                                   f"({result['texels']} texels, {cfg.spp} spp)", panels)
    result["figure"] = os.fspath(fig)
    if cfg.baselines and stages.baselines is not None:
        # the baselines are rendered in the paper's scenes only (their rows compare with those columns)
        result["baselines"] = _baselines(stages, cfg, name, m.resampled, m.res_path, result, _only(ref, imgs), masks,
                                         out_dir,
                                         plan)
    return result


@dataclass
class Measured:
    """What :func:`measure_material` found: the result without figure and baselines, and the images behind it."""

    result: dict
    ref: dict
    masks: dict
    tests: dict
    resampled: object
    res_path: Path


def measure_material(name: str, cfg: EvalConfig, out_dir: Path, stages: Stages, plan: Plan | None = None) -> Measured:
    """The measurements of one material up to its best scheme (:func:`evaluate_material` without the figure and
    the baselines): material, reference renders, masks, compressions, their renders, scores and tensor errors,
    each from the cache where it is there."""
    out_dir = Path(out_dir)
    files = out_dir / "files"
    files.mkdir(parents=True, exist_ok=True)
    resampled, res_path = prepare_material(stages, cfg, name, plan)
    name = split_material(name)[0]
    hdr = bool(resampled.hdr)
    n_texels = int(resampled.n_texels)
    if plan is not None:  # sized for --texels; a material given as a file has its own size
        n_jobs = len(cfg.quality) * len(cfg.schemes)
        plan.resize("compress", n_jobs, n_texels)
        plan.resize("tensor", n_jobs, n_texels)
        plan.resize("baselines", 1, n_texels)
    imgs = _images(cfg)
    close = _closeups(cfg)
    side = int(resampled.width)
    ref = {k: cached_render(stages, cfg, res_path, *k, seed=cfg.seed, plan=plan, label=f"{name} reference",
                            texels=side) for k in imgs + close}
    noise = {k: cached_render(stages, cfg, res_path, *k, seed=cfg.seed + 1, plan=plan, label=f"{name} reference",
                              texels=side) for k in imgs + close}
    stand_in = stand_in_btf(Path(cfg.cache_dir) / "materials")
    masks = {k: cached_mask(stages, cfg, stand_in, *k, plan=plan, texels=side) for k in imgs + close}
    floor = score(_only(ref, imgs), _only(noise, imgs), masks)
    floor_close = score(_only(ref, close), _only(noise, close), masks) if close else {}
    result = {"material": name, "texels": f"{resampled.height}x{resampled.width}", "hdr": hdr,
              "resampled": os.fspath(res_path),
              "noise_floor_mssim": floor["mssim"], "noise_floor_images": floor["mssim_images"],
              "noise_floor_de": floor.get("de_mean"), "noise_floor_de_p95": floor.get("de_p95"),
              "noise_floor_close_mssim": floor_close.get("mssim"), "noise_floor_close_de": floor_close.get("de_mean"),
              "mask_pixels": {"/".join(k): int(np.count_nonzero(v)) for k, v in masks.items()},
              "schemes": {}, "rate_quality": []}
    tests = {}
    jobs = _jobs(cfg, files, name)
    compressed = _compress_all(stages, cfg, resampled, res_path, jobs, name, plan)
    for (qi, q, k, path), (m, t) in zip(jobs, compressed):
        sizes = ratios(stages.sizes(m), n_texels, hdr)
        rendered = {key: cached_render(stages, cfg, path, *key, seed=cfg.seed, plan=plan, label=path.name,
                                       texels=side) for key in imgs + close}
        sc = score(_only(ref, imgs), _only(rendered, imgs), masks)
        sc_close = _prefixed("close_", score(_only(ref, close), _only(rendered, close), masks)) if close else {}
        tens = cached_tensor_errors(stages, cfg, resampled, res_path, path, plan)
        entry = {"time_s": t, **sizes, **sc, **sc_close, "tensor": tens, "file": os.fspath(path), "quality": q,
                 "codebooks": _codebook_sizes(m)}
        result["rate_quality"].append({"material": name, "scheme": k, "quality": q, "cr4": sizes["cr4"],
                                       "cr4_bytes": sizes["cr4_bytes"], "hc": sizes["hc"], "mssim": sc["mssim"],
                                       "de_mean": sc.get("de_mean"), "de_p95": sc.get("de_p95"),
                                       "close_mssim": sc_close.get("close_mssim"),
                                       "close_de_mean": sc_close.get("close_de_mean"),
                                       "close_de_p95": sc_close.get("close_de_p95"), "tensor": tens})
        if qi == 0:
            result["schemes"][k] = entry
            tests[k] = rendered
            if close:
                _closeup_figure(out_dir / f"{name}-closeup-{k}d.png", name, k, ref, rendered, masks, close,
                                entry)
    result["best_scheme"] = table.table_row(result)["best_scheme"]
    return Measured(result, ref, masks, tests, resampled, res_path)


def _only(images: dict, keys) -> dict:
    return {k: images[k] for k in keys}


def _prefixed(prefix: str, d: dict) -> dict:
    return {prefix + k: v for k, v in d.items()}


def _panels(keys, ref: dict, test: dict, masks: dict, entry: dict, prefix: str = "") -> list:
    """:func:`.figures.comparison_figure` panels of images ``keys`` (``(scene, light)``), scored in ``entry``
    under ``prefix`` (``"close_"``: the close-up's measures)."""
    return [{"label": f"{'close-up' if s == 'closeup' else s} / {l}", "reference": ref[(s, l)], "test": test[(s, l)],
             "exposure": metrics.auto_exposure(ref[(s, l)]), "mask": masks[(s, l)],
             "mssim": entry[f"{prefix}mssim_images"][f"{s}/{l}"],
             "de": entry.get(f"{prefix}de_images", {}).get(f"{s}/{l}")} for s, l in keys]


def _closeup_figure(path: Path, name: str, k: int, ref: dict, test: dict, masks: dict, close, entry) -> None:
    """The close-ups of one compression beside the uncompressed ones, with their difference (PNG)."""
    panels = _panels(close, ref, test, masks, entry, prefix="close_")
    figures.comparison_figure(path, f"{name}: {k}D scheme close-up (a texel about a pixel), "
                                    f"C.R.4 1:{entry['cr4']:.0f}", panels)


# Kept under their old names for scripts that precompressed files for the evaluation.
_identity = cache.identity
_tag = cache.tag
_reusable = cache.reusable


def _compress_job(job):
    """One (scheme, quality) compression in a worker process: default stages, file written there.

    The encoder checkpoints every minute beside the file (named by the whole
    key, :func:`.cache.checkpoint_path`), so a run stopped inside a long
    compression resumes from its last checkpoint; the checkpoint goes once
    the file is written.
    """
    res_path, k, q, path, *every = job
    from btfcore.container import open_btf

    ckpt = cache.checkpoint_path(path, res_path, k, q)
    ckpt.parent.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    m = compress_btf(open_btf(res_path), scheme=k, quality=q, checkpoint=os.fspath(ckpt), resume=True,
                     checkpoint_every=float(every[0]) if every else 60.0)
    t = max(time.perf_counter() - t0, float((m.metadata or {}).get("time_s") or 0.0))  # checkpointed time counts
    cache.tag(m, res_path, k, q, t)
    write_mlvq(m, path)
    with contextlib.suppress(FileNotFoundError):
        ckpt.unlink()
    return m, t


def _compress_all(stages: Stages, cfg: EvalConfig, resampled, res_path, jobs, name, plan: Plan | None = None) -> list:
    """``(codebooks, seconds)`` per job, in ``cfg.jobs`` processes when the default stages are used.

    Schemes are independent, so on a multi-core machine they run side by
    side; each one's time is its own wall time (longer than alone, since the
    processes share the cores).  With the default stages a file left by an
    earlier run for the same resampled source, scheme, quality, encoder
    settings and encoder source (:func:`.cache.reusable`) is reused, its
    recorded time kept, so a stopped run resumes where it was.
    """
    default = stages.compress is compress_btf and stages.write is write_mlvq
    units = int(resampled.n_texels)
    checked = [(cache.reuse(res_path, k, q, path) if default else (None, None)) for _, q, k, path in jobs]
    out = [found for found, _ in checked]
    for (_, why), (_, _, _, path) in zip(checked, jobs):
        if why is not None:
            _say(plan, f"{path} is there but not reused: {why}; compressing it again")
    todo = [i for i, r in enumerate(out) if r is None]
    if plan is not None:
        for _ in range(len(jobs) - len(todo)):
            plan.finish("compress", units, cached=True)
    if default and cfg.jobs > 1 and len(todo) > 1:
        from ..workers import spawn_pool

        work = [(os.fspath(res_path), jobs[i][2], jobs[i][1], os.fspath(jobs[i][3]), cfg.checkpoint_s) for i in todo]
        if plan is not None:
            plan.note(f"{name}: {len(work)} compressions in {min(cfg.jobs, len(work))} processes")
        with spawn_pool(min(cfg.jobs, len(work))) as pool:
            for i, r in zip(todo, pool.imap(_compress_job, work)):
                out[i] = r
                if plan is not None:
                    # side by side: each took its own wall time on a shared machine
                    plan.finish("compress", units, seconds=r[1] / min(cfg.jobs, len(work)))
        return out
    for i in todo:
        _, q, k, path = jobs[i]
        if plan is not None:
            plan.note(f"compress {path.name}")
        if default:
            out[i] = _compress_job((os.fspath(res_path), k, q, os.fspath(path), cfg.checkpoint_s))
        else:
            t0 = time.perf_counter()
            m = stages.compress(resampled, scheme=k, quality=q)
            t = time.perf_counter() - t0
            stages.write(m, path)
            out[i] = (m, t)
        if plan is not None:
            plan.finish("compress", units, seconds=out[i][1])
    return out


def _codebook_sizes(m) -> dict | None:
    try:
        return {k: int(v) for k, v in m.codebook_sizes().items()}
    except AttributeError:
        return None


def _baseline_rows(stages, cfg, name, resampled, res_path, budgets, out_dir, plan):
    """``stages.baselines`` at ``budgets``, its rows cached under ``cache_dir/baselines`` (JSON) by the
    resampled file's identity, the budgets and the baselines' source; ``None`` when they do not run."""
    key = {"source": cache.identity(res_path), "budgets": budgets, "stage": _stage_name(stages.baselines),
           "out": os.fspath((out_dir / "baselines").resolve()), "code": cache.package_digest("compressor.baselines")}

    def files_there(rows):  # the reconstructions the rows name are rendered next
        return rows is not None and all(Path(r["btfc"]).is_file() for r in rows if r.get("fits") and r.get("btfc"))

    return _cached_record(cfg, "baselines", key,
                          lambda: stages.baselines(resampled, budgets, out_dir / "baselines", f"{name}-"),
                          plan=plan, kind="baselines", units=int(resampled.n_texels), label=f"{name}: baselines",
                          valid=files_there)


def baseline_budgets(cfg: EvalConfig, result: dict) -> dict:
    """The byte budgets of the baselines: the best scheme's C.R.4 and HC sizes (``cr4``, ``hc``) and, for the
    rate-distortion figure, the best C.R.4 size of every further quality (``q<quality>``)."""
    best = result["schemes"][result["best_scheme"]]
    budgets = {"cr4": int(best["cr4_bytes"]), "hc": int(best["hc_bytes"])}
    for q in cfg.quality[1:]:
        pts = [p for p in result["rate_quality"] if p["quality"] == q]
        if pts:
            budgets[f"q{q:g}"] = int(max(pts, key=lambda p: p["cr4"])["cr4_bytes"])
    return budgets


def _baselines(stages, cfg, name, resampled, res_path, result, ref, masks, out_dir, plan=None) -> list | None:
    """Baseline rows at the table's budgets (``cr4``, ``hc``) and, for the rate-distortion figure, at the
    best C.R.4 size of every further quality (budget ``q<quality>``), each rendered and scored like MLVQ."""
    rows = _baseline_rows(stages, cfg, name, resampled, res_path, baseline_budgets(cfg, result), out_dir, plan)
    if rows is None:
        if plan is not None:
            for _ in range(_baseline_images(cfg)):
                plan.finish("render", cfg.resolution ** 2 * cfg.spp, cached=True)
        return None
    fitting = [r for r in rows if r.get("fits") and r.get("btfc")]
    if plan is not None:  # the plan reserved renders for every budget of both methods; skip those not needed
        for _ in range(_baseline_images(cfg) - len(fitting) * len(_images(cfg))):
            plan.finish("render", cfg.resolution ** 2 * cfg.spp, cached=True)
    for row in fitting:
        rendered = {key: cached_render(stages, cfg, Path(row["btfc"]), *key, seed=cfg.seed, plan=plan,
                                       label=f"{name} {row['method']} @ {row['budget']}")
                    for key in _images(cfg)}
        row.update(score(ref, rendered, masks))
    return rows


def _baseline_images(cfg: EvalConfig) -> int:
    """Renders the plan reserves for the baselines of one material: two methods, every budget, every image."""
    return 2 * (1 + len(cfg.quality)) * len(_images(cfg))


def stored_columns(results: list[dict]) -> list:
    """The column group ``Ours``: the best scheme's file as stored, with the difference-coded streams (mode 2)."""
    vals = {}
    for res in results:
        best = table.schemes_by_number(res).get(res.get("best_scheme"))
        if best and best.get("stored") is not None:
            vals[res["material"]] = {"stored": best["stored"]}
    return [table.ColumnGroup("Ours", [("stored", "stored", "ratio")], vals)] if vals else []


def baseline_columns(results: list[dict]) -> list:
    """Table column groups ``FMF@cr4``, ``FMF@hc``, ``PCA@cr4``, ``PCA@hc`` from the baselines' rows.

    Their flat keys (``fmf_cr4_ratio``, ``fmf_cr4_mssim``, ...) are the names
    of :data:`compressor.baselines.TABLE_COLUMNS`.
    """
    groups = {}
    for res in results:
        for row in res.get("baselines") or ():
            if not row.get("fits") or row.get("budget") not in ("cr4", "hc"):
                continue  # the other budgets are points of the rate-distortion figure
            title = f"{row['method'].upper()}@{row['budget']}"
            groups.setdefault(title, {})[res["material"]] = {"ratio": row.get("ratio"), "mssim": row.get("mssim"),
                                                            "de_mean": row.get("de_mean")}
    cols = [("ratio", "C.R.", "ratio"), ("mssim", "MSSIM", "float"), ("de_mean", "ΔE", "de")]
    return [table.ColumnGroup(t, cols, v) for t, v in sorted(groups.items())]


# ----------------------------------------------------------------- the run
def make_plan(cfg: EvalConfig, stages: Stages, progress: bool = True) -> Plan:
    """Every step of the run (:class:`.progress.Plan`), sized for the time-left estimate."""
    plan = Plan(enabled=progress, desc=f"evaluate {len(cfg.materials)} material(s)")
    texels = cfg.texels ** 2
    n_img = len(_images(cfg))
    n_jobs = len(cfg.quality) * len(cfg.schemes)
    pixels = cfg.resolution ** 2 * cfg.spp
    n_close = len(_closeups(cfg))
    close_px = closeup_resolution(cfg.texels) ** 2
    for _ in cfg.materials:
        plan.add("synth", texels)
        plan.add("resample", texels)
        plan.add("render", pixels, 2 * n_img)
        plan.add("mask", cfg.resolution ** 2, n_img)
        if n_close:
            plan.add("render", close_px * cfg.spp, (2 + n_jobs) * n_close)
            plan.add("mask", close_px, n_close)
        plan.add("compress", texels, n_jobs)
        plan.add("render", pixels, n_jobs * n_img)
        plan.add("tensor", texels, n_jobs)
        if cfg.baselines and stages.baselines is not None:
            plan.add("baselines", texels)
            plan.add("render", pixels, _baseline_images(cfg))
    return plan


def evaluate(cfg: EvalConfig, out_dir, stages: Stages | None = None, progress: bool = True,
             runner: Callable | None = None) -> dict:
    """Run every material and write ``table1.{md,csv,json}``, the figures and the rate-quality plot.

    Resumable: every finished piece of work is kept (:mod:`.cache`), so the
    same command after an interruption (Ctrl-C, a killed process, a crash)
    redoes only what had not finished, and writes the same table.  One
    progress bar covers the whole plan, with the time left.

    With ``runner`` (:class:`.cluster.GraphRunner`, ``mlvq evaluate --cluster``,
    called as ``runner(cfg, out_dir, stages, progress)``) every piece of work
    runs first elsewhere, each into the cache (:mod:`.graph`, on a Dask
    cluster's workers); the table and figures are then written here from the
    cache by the same code as without, so they are the same.

    Returns
    -------
    dict
        ``{"table": {ext: path}, "figures": [paths], "rate_quality": path or None,
        "results": [...], "wall_s": float}``; with ``runner`` also ``"tasks"``
        (:func:`.cluster.run_graph`'s records), ``"workers"`` and ``"assembled_here"`` (the kinds of the steps
        the assembly found missing from the cache and did here: none when the graph covers the pipeline).
    """
    cfg.validate()
    stages = stages or Stages()
    if stages.synth is synth_material:
        _check_materials([m for m in cfg.materials if split_material(m)[1] is None])
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    _sweep_killed_runs(cfg, out_dir)
    t0 = time.perf_counter()
    results, extra, meta = [], {}, {}
    if runner is not None:
        extra = runner(cfg, out_dir, stages, progress)
        meta = {"cluster": extra["workers"]}
        plan = _AssemblyLog()
    else:
        plan = make_plan(cfg, stages, progress).start()
    try:
        for name in cfg.materials:
            results.append(evaluate_material(name, cfg, out_dir, stages, plan))
            if len(results) < len(cfg.materials):  # a long run keeps its finished rows if stopped
                _write(cfg, out_dir, results, time.perf_counter() - t0, meta)
    finally:
        plan.close()
    if runner is not None:
        extra["assembled_here"] = plan.did
    if runner is not None and plan.did:
        _say(None, f"{len(plan.did)} step(s) were not on the cluster's task graph and ran here: "
                   f"{', '.join(sorted(set(plan.did)))} (compressor/evaluate/graph.py, MATERIAL_STAGES)")
    wall = time.perf_counter() - t0
    paths, rq, points = _write(cfg, out_dir, results, wall, meta)
    return {"table": {k: os.fspath(v) for k, v in paths.items()}, "figures": [r["figure"] for r in results],
            "rate_quality": None if rq is None else os.fspath(rq), "results": results, "wall_s": wall, **extra}


class _AssemblyLog(Plan):
    """The plan of a cluster run's assembly: no bar (the cluster's covered the run), the steps done here kept."""

    def __init__(self):
        super().__init__(enabled=False)
        self.did: list[str] = []

    def finish(self, kind, units=None, seconds=None, cached=False, label=None):
        if not cached:
            self.did.append(kind)
        super().finish(kind, units, seconds=seconds, cached=cached, label=label)


def _sweep_killed_runs(cfg: EvalConfig, out_dir: Path) -> None:
    """Remove the temporary files that killed runs left in the cache and output folders (their writer's
    process gone: :func:`btfcore.atomic.sweep`), and say how much: at 256 x 256 one is a 5 GB material."""
    from btfcore.atomic import sweep

    cache_dir = Path(cfg.cache_dir)
    folders = [cache_dir / d for d in ("materials", "renders", "masks", "tensor", "baselines")]
    folders += [out_dir, out_dir / "files", out_dir / "files" / ".checkpoints", out_dir / "baselines"]
    n = size = 0
    for f in folders:
        a, b = sweep(f)
        n, size = n + a, size + b
    if n:
        _say(None, f"removed {n} temporary file(s) of killed runs ({size / 1e9:.2f} GB) from {cache_dir} and "
                   f"{out_dir}")


def _check_materials(names) -> None:
    """Unknown material names fail before any work, listing the known ones."""
    try:
        from ..synth.materials import MATERIALS
    except ImportError:
        return  # synth_material itself reports the missing stage
    unknown = [n for n in names if n not in MATERIALS]
    if unknown:
        raise ConfigError(f"evaluate: unknown material(s) {', '.join(unknown)}; known: {', '.join(MATERIALS)}")


def _rate_distortion_figures(cfg: EvalConfig, out_dir: Path, results: list, points: list):
    """``rate_distortion.png`` (every material) and, with several materials, one
    ``rate_distortion_<material>.png`` each, where one material's schemes and
    baselines are not lost among the others' lines.  Returns ``{None: (path, drawn), material: (path, drawn)}``
    (``drawn``: :func:`.figures.rate_distortion`'s record of the lines)."""
    base = [{"material": r["material"], "method": b["method"], "budget": b["budget"], "ratio": b["ratio"],
             "mssim": b.get("mssim"), "de_mean": b.get("de_mean")}
            for r in results for b in (r.get("baselines") or ()) if b.get("fits") and b.get("mssim") is not None]
    from .table import read_paper_table

    paper = [(k, v["best"], v["mssim"]) for k, v in read_paper_table().items() if not k.startswith("Avg")]
    floors = {r["material"]: (r["noise_floor_mssim"], r.get("noise_floor_de")) for r in results}
    view = f"{cfg.resolution}x{cfg.resolution} px, {cfg.spp} spp"
    rq = out_dir / "rate_distortion.png"
    out = {None: (rq, figures.rate_distortion(
        rq, points, noise_floor=floors, baselines=base, paper=paper,
        title=f"{', '.join(r['material'] for r in results)}, "
              f"{', '.join(sorted({str(r.get('texels')) for r in results}))} texels, {view}"))}
    if len(results) > 1:
        for r in results:
            mat = r["material"]
            path = out_dir / f"rate_distortion_{mat}.png"
            out[mat] = (path, figures.rate_distortion(
                path, [p for p in points if p["material"] == mat], noise_floor={mat: floors[mat]},
                baselines=[b for b in base if b["material"] == mat], paper=paper,
                title=f"{mat}, {r.get('texels')} texels, {view}"))
    return out


def _write(cfg: EvalConfig, out_dir: Path, results: list, wall: float, extra_meta: dict | None = None):
    points = [p for r in results for p in r["rate_quality"]]
    rq = None
    if len(cfg.quality) > 1:
        rq = _rate_distortion_figures(cfg, out_dir, results, points)[None][0]
    sizes = sorted({str(r.get("texels")) for r in results}) or [f"{cfg.texels}x{cfg.texels}"]
    meta = {"materials": ", ".join(cfg.materials), "texels": ", ".join(sizes),
            "material spp": "default" if cfg.synth_spp is None else cfg.synth_spp, "render spp": cfg.spp, "resolution": f"{cfg.resolution}x{cfg.resolution}",
            "seed": cfg.seed, "quality": ", ".join("default" if q is None else f"{q:g}" for q in cfg.quality),
            "schemes": " ".join(f"{k}D" for k in cfg.schemes),
            "images": ", ".join(f"{sc}/{li}" for sc, li in _images(cfg) + _closeups(cfg)),
            "compression processes": cfg.jobs,
            "wall time": f"{wall:.0f} s"}
    if extra_meta and "cluster" in extra_meta:  # each compression is a task of its own there
        del meta["compression processes"]
    meta.update(extra_meta or {})
    meta["materials done"] = f"{len(results)} of {len(cfg.materials)}"
    paths = table.write_table(results, out_dir, meta=meta, extra={"config": _json_cfg(cfg), "rate_quality": points},
                              extra_columns=stored_columns(results) + baseline_columns(results))
    return paths, rq, points


def _json_cfg(cfg: EvalConfig) -> dict:
    d = asdict(cfg)
    d["schemes"] = list(d["schemes"])
    return {k: (list(v) if isinstance(v, tuple) else v) for k, v in d.items()}


def parse_quality(values) -> list:
    """``--quality`` values (``None`` or a list of strings/floats) as a list, ``[None]`` by default."""
    if not values:
        return [None]
    out = []
    for v in values:
        try:
            f = float(v)
        except (TypeError, ValueError):
            raise ConfigError(f"--quality expects numbers, got {v!r}") from None
        if not math.isfinite(f):
            raise ConfigError(f"--quality expects finite numbers, got {v!r}")
        out.append(f)
    return out
