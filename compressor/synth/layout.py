"""Write a rendered BTF as an image folder in the UBO2003 layout (read back by :mod:`compressor.readers`).

One folder per view, one image per light::

    tv030_pv030/00008 tl000 pl000 tv030 pv030.png

(UBO degrees, clockwise azimuth, see :func:`btfcore.parameterization.local_to_ubo`).
LDR materials are written as 8-bit sRGB PNG (lossless) or, like the Bonn
UBO2003 files, 8-bit sRGB JPEG (``image_format="jpg"``, quality
:data:`JPEG_QUALITY`, 4:2:0 chroma subsampling); HDR materials as float32
OpenEXR.  Image row 0 is texel row ``y = 0``, the reader's convention, so
reading the folder gives back the container's layout.

JPEG of an HDR material is refused unless an exposure is given
(``jpeg_exposure``): an 8-bit image holds [0, 1], so the values are
multiplied by it and clipped, as one camera exposure records a shiny sample
(highlights above ``1 / exposure`` saturate, dark values fall into 8-bit
steps).  The folder then reads back as an LDR material whose reference is
``clip(exposure * values, 0, 1)``, not the HDR container.

:func:`write_folder` writes the images of an already rendered container
(``mlvq synth --from``): the same values in both forms, for comparing a
material stored as float with the same material stored as JPEG.
"""
from __future__ import annotations

import os
import shutil

import numpy as np

from btfcore import parameterization as param
from btfcore.atomic import make_temp
from btfcore.colour import linear_to_srgb8
from btfcore.errors import ConfigError
from .materials import get_material
from .capture import dtype_for, render

#: Image formats per dynamic range (the first is the default; JPEG of HDR data needs an exposure).
FORMATS = {False: ("png", "jpg"), True: ("exr", "jpg")}
#: Default JPEG quality (IJG scale, libjpeg through Pillow).  The quality of the Bonn
#: UBO2003 files is not published; 90 is a guess (docs/materials.md), which
#: :func:`jpeg_quality` can check against a real file's quantization tables.
JPEG_QUALITY = 90
#: Chroma subsampling of the JPEGs: 4:2:0, libjpeg's default (Pillow's ``subsampling=2``).
JPEG_SUBSAMPLING = 2


def _deg(x: float) -> str:
    r = round(float(x))
    return f"{r:03d}" if abs(x - r) < 1e-6 else f"{x:05.1f}"


def image_name(counter: int, view, light, ext: str) -> tuple[str, str]:
    """``(folder, file)`` names of one image; ``view``/``light`` are local unit vectors."""
    tv, pv = param.local_to_ubo(*param.local_to_spherical(*view))
    tl, pl = param.local_to_ubo(*param.local_to_spherical(*light))
    pv, pl = pv % 360.0, pl % 360.0
    folder = f"tv{_deg(tv)}_pv{_deg(pv)}"
    return folder, f"{counter:05d} tl{_deg(tl)} pl{_deg(pl)} tv{_deg(tv)} pv{_deg(pv)}{ext}"


def encode_jpeg(img8: np.ndarray, quality: int = JPEG_QUALITY) -> bytes:
    """An 8-bit sRGB image ``(H, W, 3)`` as JPEG bytes, the way the folder writer stores it."""
    import io

    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(img8).save(buf, format="JPEG", quality=int(quality), subsampling=JPEG_SUBSAMPLING,
                               optimize=True)
    return buf.getvalue()


def jpeg_quality(path) -> int:
    """The IJG quality whose scaled standard luminance table best matches a JPEG file's.

    For checking :data:`JPEG_QUALITY` against real files (e.g. a Bonn UBO2003
    image): libjpeg scales the standard table (ITU T.81 Annex K) by
    ``5000 / q`` below 50 and ``200 - 2 q`` from 50 on.
    """
    from PIL import Image

    with Image.open(path) as im:
        tables = getattr(im, "quantization", None)
        if not tables:
            raise ValueError(f"{path}: not a baseline JPEG with quantization tables")
        lum = np.asarray(tables[min(tables)], float)
    best, err = 0, np.inf
    for q in range(1, 101):
        scale = 5000 / q if q < 50 else 200 - 2 * q
        t = np.clip(np.floor((_STD_LUMINANCE * scale + 50) / 100), 1, 255)
        e = np.abs(np.sort(t.ravel()) - np.sort(lum.ravel())).sum()
        if e < err:
            best, err = q, e
    return best


# ITU T.81 Annex K.1, the standard luminance quantization table (row order; compared as a multiset
# above, so the zigzag order in which a file stores it does not matter).
_STD_LUMINANCE = np.array([
    16, 11, 10, 16, 24, 40, 51, 61, 12, 12, 14, 19, 26, 58, 60, 55, 14, 13, 16, 24, 40, 57, 69, 56,
    14, 17, 22, 29, 51, 87, 80, 62, 18, 22, 37, 56, 68, 109, 103, 77, 24, 35, 55, 64, 81, 104, 113, 92,
    49, 64, 78, 87, 103, 121, 120, 101, 72, 92, 95, 98, 112, 100, 103, 99], float)


class _FolderSink:
    """Array-like target for :func:`~compressor.synth.capture.render`: each view written as images."""

    def __init__(self, root, shape, views, lights, image_format, quality, exposure=None, store=np.float32):
        self.root, self.shape = root, shape
        self.store = np.dtype(store)  # the container's value type: a folder holds the container's values
        self.dtype = np.dtype(np.float32)
        self.views, self.lights = views, lights
        self.image_format, self.quality, self.exposure = image_format, quality, exposure

    def __setitem__(self, key, value):
        v = key[2]
        ext = "." + self.image_format
        for l, light in enumerate(self.lights):
            folder, name = image_name(v * len(self.lights) + l, self.views[v], light, ext)
            os.makedirs(os.path.join(self.root, folder), exist_ok=True)
            path = os.path.join(self.root, folder, name)
            img = np.ascontiguousarray(np.asarray(value[:, :, l], self.store), np.float32)
            if self.exposure is not None:  # HDR values as one camera exposure records them
                img = np.clip(img * np.float32(self.exposure), 0.0, 1.0)
            if self.image_format == "exr":
                import OpenEXR

                OpenEXR.File({"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage},
                             {"RGB": img}).write(path)
            elif self.image_format == "jpg":
                with open(path, "wb") as f:
                    f.write(encode_jpeg(linear_to_srgb8(img), self.quality))
            else:
                from PIL import Image

                Image.fromarray(linear_to_srgb8(img)).save(path)


def check_format(material, image_format: str | None, jpeg_exposure: float | None = None, *,
                 hdr: bool | None = None) -> str:
    """The image format for a material: ``image_format`` if it suits the material's range, else a ConfigError.

    ``hdr`` overrides the material's own flag (a container being written by
    :func:`write_folder`).  JPEG of HDR data needs ``jpeg_exposure``; an
    exposure for anything else is refused (LDR values are already exposed).
    """
    mat = get_material(material) if material is not None else None
    hdr = mat.hdr if hdr is None else bool(hdr)
    name = repr(mat.name) if mat is not None else "this container"
    allowed = FORMATS[hdr]
    fmt = allowed[0] if image_format is None else image_format.lower().lstrip(".").replace("jpeg", "jpg")
    if fmt not in allowed:
        kind = "HDR (linear float radiance)" if hdr else "LDR (8-bit sRGB)"
        raise ConfigError(f"material {name} is {kind}: its images can be {' or '.join(allowed)}, "
                          f"not {image_format!r}")
    if jpeg_exposure is not None and not (hdr and fmt == "jpg"):
        raise ConfigError("--jpeg-exposure is for JPEG images of an HDR material "
                          f"(material {name} is {'HDR' if hdr else 'LDR'}, format {fmt})")
    if hdr and fmt == "jpg":
        if jpeg_exposure is None:
            raise ConfigError(f"material {name} is HDR (values above 1): an 8-bit JPEG holds [0, 1], so its "
                              "highlights would be lost. Use --format exr, or --jpeg-exposure E to store "
                              "clip(E x value, 0, 1) as one camera exposure would (E = 1 keeps the units; "
                              "the folder then reads back as an LDR material)")
        if not (np.isfinite(jpeg_exposure) and jpeg_exposure > 0):
            raise ConfigError(f"--jpeg-exposure must be a positive number, got {jpeg_exposure}")
    return fmt


def _into_folder(path, fill) -> str:
    """Call ``fill(tmp)`` on a fresh temporary folder beside ``path``, which replaces ``path`` when it returns.

    An interrupted or failed write leaves the old folder, or nothing.
    """
    path = os.path.abspath(os.fspath(path))
    parent = os.path.dirname(path)
    os.makedirs(parent, exist_ok=True)
    tmp = make_temp(parent, path, directory=True)
    try:
        fill(tmp)
        old = None
        if os.path.exists(path):
            old = path + ".old"
            shutil.rmtree(old, ignore_errors=True)
            os.replace(path, old)
        os.replace(tmp, path)
        if old:
            shutil.rmtree(old, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return path


def _check_quality(q) -> int:
    if not 1 <= int(q) <= 100:
        raise ConfigError(f"JPEG quality must be between 1 and 100, got {q}")
    return int(q)


def render_to_folder(path, material="wool", texels: int = 32, spp: int | None = None, seed: int = 0, *,
                     views=None, lights=None, progress: bool = True, variant: str | None = None,
                     detail: int | None = None, bounces: int | None = None, image_format: str | None = None,
                     jpeg_quality: int = JPEG_QUALITY, jpeg_exposure: float | None = None,
                     visibility: str = "cached") -> str:
    """Render a material into a UBO2003-layout image folder at ``path``.

    ``image_format``: ``"png"`` (default) or ``"jpg"`` for LDR materials
    (``jpeg_quality`` 1-100, IJG scale), ``"exr"`` for HDR ones (or ``"jpg"``
    with ``jpeg_exposure``, see the module docstring).  The images are
    written into a temporary folder beside ``path`` that replaces it only
    when the render is complete (an interrupted render leaves the old
    folder, or nothing).  Returns ``path``.
    """
    mat = get_material(material)
    fmt = check_format(mat, image_format, jpeg_exposure)
    quality = _check_quality(jpeg_quality)
    views = param.direction_set("ubo2003") if views is None else np.asarray(views, float).reshape(-1, 3)
    lights = param.direction_set("ubo2003") if lights is None else np.asarray(lights, float).reshape(-1, 3)

    def fill(tmp):
        sink = _FolderSink(tmp, (texels, texels, len(views), len(lights), 3), views, lights, fmt, quality,
                           jpeg_exposure, store=dtype_for(mat))
        render(mat, texels, spp, seed, views=views, lights=lights, out=sink, progress=progress,
               variant=variant, detail=detail, bounces=bounces, visibility=visibility)

    return _into_folder(path, fill)


def write_folder(btf, path, *, image_format: str | None = None, jpeg_quality: int = JPEG_QUALITY,
                 jpeg_exposure: float | None = None, progress: bool = True) -> str:
    """Write the images of a measured container ``btf`` (:class:`~btfcore.container.BTF`) as a UBO2003 folder.

    The same values as the container (rounded to the image format), the same
    views and lights; ``image_format`` and the JPEG options as in
    :func:`render_to_folder`, checked against the container's ``hdr`` flag.
    Written atomically like :func:`render_to_folder`.  Returns ``path``.
    """
    from tqdm import tqdm

    if getattr(btf, "kind", "measured") != "measured":
        raise ConfigError(f"{getattr(btf, 'path', 'the container')}: kind {btf.kind!r}; an image folder holds "
                          "measured images (views x lights), not the resampled parameterization")
    fmt = check_format(None, image_format, jpeg_exposure, hdr=btf.hdr)
    quality = _check_quality(jpeg_quality)
    views = np.stack(param.spherical_to_local(*np.asarray(btf.views, float).T), axis=-1)
    lights = np.stack(param.spherical_to_local(*np.asarray(btf.lights, float).T), axis=-1)
    data = btf.data

    def fill(tmp):
        sink = _FolderSink(tmp, tuple(data.shape), views, lights, fmt, quality, jpeg_exposure)
        for v in tqdm(range(len(views)), desc="images", unit="view", disable=not progress):
            sink[:, :, v] = np.asarray(data[:, :, v], np.float32)

    return _into_folder(path, fill)
