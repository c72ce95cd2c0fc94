"""Which pixels of a render show the BTF object: the mask the colour differences are summarized over.

The mask is geometry, not a guess from the image: primary rays of the scene's
own sensor, ``SUPERSAMPLE x SUPERSAMPLE`` per pixel on a regular grid, are
tested against the shapes whose BSDF is the ``btf`` plugin (every other shape,
and the environment, is background).  A pixel belongs to the object when at
least :data:`COVERAGE` of its rays hit one.  So the mask is the same for a
dark shadowed side under the point light as for the lit side, it does not
depend on the material, and renders of the uncompressed and compressed data
share it exactly (:func:`object_mask` of the reference scene).

Pixels at the silhouette are half object, half background; with the film's
reconstruction filter they blend both.  They are kept at >= 50 % coverage:
the background is identical in the two renders of a comparison, so what they
add to a ΔE is the object's difference, diluted.
"""
from __future__ import annotations

import numpy as np

from btfcore import llvm

llvm.configure()  # Dr.Jit's libLLVM before the functions below import Mitsuba

#: Rays per pixel side.
SUPERSAMPLE = 4
#: Fraction of a pixel's rays that must hit the object.
COVERAGE = 0.5


def stand_in_btf(folder):
    """A 1 x 1 texel grey resampled ``.btfc`` in ``folder`` (written once): the material the masks load.

    The mask is geometry only; loading the material under evaluation instead
    would read a 256 x 256 tensor (5 GB) once more per image for nothing.
    """
    from pathlib import Path

    from btfcore.container import BTF, container_shape, save_btf

    path = Path(folder) / "mask-stand-in.resampled.btfc"
    if not path.is_file():
        path.parent.mkdir(parents=True, exist_ok=True)
        save_btf(path, BTF(data=np.full(container_shape("resampled", 1, 1), 0.5, np.float32), kind="resampled"))
    return path


def _jit_variant(variant):
    """A vectorized variant for the rays (a scalar one would trace them one at a time)."""
    import mitsuba as mi

    v = variant or mi.variant()
    if v is None or v.startswith("scalar"):
        from mitsuba_btf.scene_render import default_variant

        v = default_variant()
    return v


def coverage(scene, supersample: int = SUPERSAMPLE, shapes=None) -> np.ndarray:
    """Fraction ``(H, W)`` of each pixel's primary rays that hit the object.

    Parameters
    ----------
    scene : mitsuba.Scene
        Loaded in a vectorized (LLVM or CUDA) variant.
    supersample : int
        Rays per pixel side, on a regular grid at the sub-pixel centres.
    shapes : list of mitsuba.Shape, optional
        The object; default every shape whose BSDF is the ``btf`` plugin
        (every shape when there is none).
    """
    import drjit as dr
    import mitsuba as mi

    sensor = scene.sensors()[0]
    w, h = (int(v) for v in sensor.film().crop_size())
    n = int(supersample)
    if shapes is None:
        shapes = [s for s in scene.shapes() if s.bsdf() is not None and "BTFBSDF" in str(type(s.bsdf()))] \
            or list(scene.shapes())
    idx = dr.arange(mi.UInt32, w * h * n * n)
    px, py = idx % (w * n), idx // (w * n)
    pos = mi.Point2f((mi.Float(px) + 0.5) / (w * n), (mi.Float(py) + 0.5) / (h * n))
    ray, _ = sensor.sample_ray(0.0, 0.5, pos, mi.Point2f(0.5, 0.5))
    pi = scene.ray_intersect_preliminary(ray)
    hit = mi.Bool(False)
    for s in shapes:
        hit |= pi.is_valid() & (pi.shape == mi.ShapePtr(s))
    cov = np.array(hit, dtype=np.float64).reshape(h, n, w, n).mean(axis=(1, 3))
    return cov


def object_mask(scene, btf_file, *, light: str = "envmap", resolution: int = 96, variant=None,
                supersample: int = SUPERSAMPLE, threshold: float = COVERAGE, **params) -> np.ndarray:
    """Boolean ``(resolution, resolution)`` mask of the BTF object in a bundled scene.

    Parameters
    ----------
    scene : str
        A bundled scene (``"sphere"``, ``"bunny"``) or a scene XML, loaded by
        :func:`mitsuba_btf.scene_render.load_scene` exactly as the renders are.
    btf_file : str or os.PathLike
        Any BTF file the scene can load (the mask does not depend on it; see
        :func:`stand_in_btf`).
    light, resolution, variant, **params
        As for the renders; a scalar variant is replaced by a vectorized one
        (the geometry, hence the mask, is the same in every variant).
    supersample, threshold
        Rays per pixel side and the coverage a pixel needs.

    Returns
    -------
    ndarray (H, W) bool
    """
    from mitsuba_btf.scene_render import load_scene

    sc = load_scene(scene, btf_file, light=light, spp=1, resolution=(resolution, resolution),
                    variant=_jit_variant(variant), **params)
    return coverage(sc, supersample) >= threshold
