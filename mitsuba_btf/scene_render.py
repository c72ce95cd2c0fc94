"""Render the bundled scenes (``scenes/bunny.xml``, ``scenes/sphere.xml``) with a BTF file.

Used by ``mlvq render`` and by the evaluation (``mlvq evaluate``): reference
renders of the uncompressed container and renders of each ``.mlvq`` file go
through the same call with the same sampler seed.
"""
from __future__ import annotations

import os

import numpy as np

from btfcore.atomic import atomic_path
from btfcore.errors import ConfigError

#: The folder holding the bundled scenes.
SCENES = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "scenes")
LIGHTS = ("envmap", "point")
#: Samples per pixel rendered per pass at most; passes are averaged (a progress bar counts them).
PASS_SPP = 16
#: Paths traced per pass at most (a 256 x 256 image at 16 spp).  A Dr.Jit kernel cannot be stopped once
#: launched: Ctrl-C and SIGTERM take effect between passes, so a pass is kept to about a second here.
PASS_SAMPLES = 1 << 20


def pass_sizes(spp: int, pixels: int) -> list:
    """Samples per pixel of each pass: :data:`PASS_SPP` at most, and at most :data:`PASS_SAMPLES` paths.

    >>> pass_sizes(40, 128 * 128), pass_sizes(16, 512 * 512)
    ([16, 16, 8], [4, 4, 4, 4])
    """
    n = max(1, min(PASS_SPP, PASS_SAMPLES // max(1, int(pixels))))
    spp = int(spp)
    return [n] * (spp // n) + ([spp % n] if spp % n else [])


def scene_path(scene) -> str:
    """Resolve a scene name (``"bunny"``, ``"sphere"``) or an XML path."""
    s = os.fspath(scene)
    if not s.endswith(".xml") and os.sep not in s:
        s = os.path.join(SCENES, s + ".xml")
    if not os.path.isfile(s):
        known = sorted(f[:-4] for f in os.listdir(SCENES) if f.endswith(".xml")) if os.path.isdir(SCENES) else []
        raise ConfigError(f"{s}: no such scene (bundled: {', '.join(known)})")
    return s


def default_variant() -> str:
    """``cuda_ad_rgb`` where a CUDA device exists, else ``llvm_ad_rgb``."""
    import mitsuba as mi

    if "cuda_ad_rgb" in mi.variants():
        import drjit as dr

        if dr.has_backend(dr.JitBackend.CUDA):
            return "cuda_ad_rgb"
    return "llvm_ad_rgb"


def load_scene(scene, btf_file, *, light="envmap", spp=16, resolution=(256, 256), variant=None, **params):
    """Load a bundled scene with the ``btf`` material set to ``btf_file``.

    Parameters
    ----------
    scene : str
        ``"bunny"``, ``"sphere"`` or the path of a scene XML with a ``$btf`` parameter.
    btf_file : str or os.PathLike
        A ``.mlvq`` file or a resampled ``.btfc`` container.
    light : {"envmap", "point"}
    spp : int
    resolution : (int, int)
        ``(width, height)``.
    variant : str, optional
        Mitsuba variant; the current one if set, else :func:`default_variant`.
    **params
        Further scene parameters (``max_depth``, ``tile``, ``env_scale``, ...).

    Returns
    -------
    mi.Scene

    Raises
    ------
    BTFFormatError
        The BTF file is malformed or of a version or parameterization the plugin does not understand.
    ConfigError
        Unknown scene or light, bad resolution.
    """
    import mitsuba as mi

    if light not in LIGHTS:
        raise ConfigError(f"light must be one of {', '.join(LIGHTS)}, not {light!r}")
    w, h = (int(v) for v in resolution)
    if w <= 0 or h <= 0 or int(spp) <= 0:
        raise ConfigError(f"resolution and spp must be positive (got {w}x{h}, spp={spp})")
    path = scene_path(scene)
    if variant is not None:
        mi.set_variant(variant)
    elif mi.variant() is None or mi.variant().startswith("scalar"):
        mi.set_variant(default_variant())
    from . import bsdf

    bsdf.register()
    btf_file = os.fspath(btf_file)
    if not btf_file.startswith("memory:") and not os.path.exists(btf_file):
        raise FileNotFoundError(2, "No such file or directory", btf_file)
    kw = {k: str(v) for k, v in params.items()}
    bsdf.LAST_ERROR = None
    try:
        scene = mi.load_file(path, btf=os.path.abspath(btf_file) if not btf_file.startswith("memory:") else btf_file,
                             light=light, spp=str(int(spp)), width=str(w), height=str(h), **kw)
        bsdf.prepare(scene)  # the pixel footprint, for files with mip levels
        return scene
    except RuntimeError:
        # The plugin keeps the original error: re-raise it whole (the CLI prints one line).
        if bsdf.LAST_ERROR is not None:
            err, bsdf.LAST_ERROR = bsdf.LAST_ERROR, None
            raise err from None
        raise


def render(scene, btf_file, *, light="envmap", spp=16, resolution=(256, 256), variant=None, seed=0,
           progress=True, **params) -> np.ndarray:
    """Render a scene with a BTF: linear RGB ``(H, W, 3)`` float32.

    ``spp`` is rendered in passes (:func:`pass_sizes`: at most :data:`PASS_SPP`
    samples per pixel and :data:`PASS_SAMPLES` paths; seeds ``seed * 1000 +
    k``), averaged; a tqdm bar counts the passes.  The same arguments give the
    same image.  Ctrl-C (or SIGTERM, which ``mlvq`` turns into it) stops the
    render at the end of the running pass, so within about a second here.

    Parameters
    ----------
    scene, btf_file, light, spp, resolution, variant, **params
        As in :func:`load_scene`.
    seed : int
        Sampler seed.
    progress : bool
        Show the progress bar.

    Returns
    -------
    ndarray (H, W, 3) float32

    Examples
    --------
    >>> img = render("sphere", "wool.mlvq", light="point", spp=16, resolution=(128, 128))  # doctest: +SKIP
    >>> save_image("sphere.png", img)                                                      # doctest: +SKIP
    """
    import mitsuba as mi
    from tqdm import tqdm

    sc = load_scene(scene, btf_file, light=light, spp=spp, resolution=resolution, variant=variant, **params)
    spp = int(spp)
    passes = pass_sizes(spp, int(resolution[0]) * int(resolution[1]))
    acc = None
    name = os.path.splitext(os.path.basename(os.fspath(scene)))[0]
    for k, n in enumerate(tqdm(passes, desc=f"render {name} ({light})", unit="pass", leave=False,
                               disable=not progress or len(passes) < 2)):
        try:
            img = np.array(mi.render(sc, spp=n, seed=int(seed) * 1000 + k), dtype=np.float64)[..., :3]
        except RuntimeError as e:
            if _interrupted(e):  # Ctrl-C while Dr.Jit traced the plugin: it arrives wrapped
                raise KeyboardInterrupt from None
            raise
        acc = img * n if acc is None else acc + img * n
    return (acc / spp).astype(np.float32)


def _interrupted(e: BaseException) -> bool:
    """Whether ``e`` was caused by a :class:`KeyboardInterrupt` (Dr.Jit re-raises errors of Python callbacks
    traced into a kernel as a ``RuntimeError`` whose cause is the original)."""
    seen = set()
    while e is not None and id(e) not in seen:
        if isinstance(e, KeyboardInterrupt):
            return True
        seen.add(id(e))
        e = e.__cause__ or e.__context__
    return False


def save_image(path, img) -> None:
    """Write an image atomically: ``.exr`` linear float32, ``.png`` sRGB 8-bit (clipped to [0, 1]).

    Parameters
    ----------
    path : str or os.PathLike
    img : ndarray (H, W, 3)
        Linear RGB.
    """
    from btfcore.colour import linear_to_srgb8

    path = os.fspath(path)
    ext = os.path.splitext(path)[1].lower()
    img = np.ascontiguousarray(np.asarray(img, dtype=np.float32)[..., :3])
    if ext == ".exr":
        import mitsuba as mi

        if mi.variant() is None:
            mi.set_variant("scalar_rgb")
        with atomic_path(path, suffix=".exr") as tmp:
            mi.Bitmap(img, mi.Bitmap.PixelFormat.RGB).write(tmp)
    elif ext == ".png":
        from PIL import Image

        with atomic_path(path, suffix=".png") as tmp:
            Image.fromarray(linear_to_srgb8(img), "RGB").save(tmp, format="PNG")
    else:
        raise ConfigError(f"{path}: output must end in .png or .exr")
