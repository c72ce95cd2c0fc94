"""Image-folder BTFs: UBO2003 (JPEG), UTIA (PNG/EXR) and ATRIUM (Radiance HDR).

All three name each image after its directions (mlvq-reference.md section 1)::

    tv030_pv030/00008 tl000 pl000 tv030 pv030.jpg     UBO2003 (spaces)
    tl000_pl000_tv030_pv030.png / .exr                UTIA (underscores)
    ... .hdr                                          ATRIUM (rows bottom first)

Angles are integer (or decimal) degrees, ``l`` = light, ``v`` = view, UBO
azimuths clockwise (converted with
:func:`btfcore.parameterization.ubo_to_local`).  Every view must hold the
same light set.  8-bit JPEG/PNG are sRGB-encoded and decoded to linear
(:func:`btfcore.colour.srgb_to_linear`); EXR and HDR are linear radiance
(``hdr=True``) and must be finite and non-negative.

The reader loads one view (all its light images) at a time and writes it into
the output, a :class:`~btfcore.container.BTFWriter` memory map or an
in-memory array, so a 256 x 256 UBO2003 folder (81 x 81 images) never needs
more than its output plus one view's float32 buffer (~64 MB).
"""
from __future__ import annotations

import os
import re

import numpy as np
from tqdm import tqdm

from btfcore import parameterization as param
from btfcore.colour import srgb_to_linear
from btfcore.container import BTF, BTFWriter, release_pages
from btfcore.errors import BTFFormatError

#: Image extensions and whether they hold linear HDR radiance.
EXTENSIONS = {".jpg": False, ".jpeg": False, ".png": False, ".exr": True, ".hdr": True}
_NUM = r"(\d+(?:\.\d+)?)"
_NAME = re.compile(rf"tl{_NUM}[ _]+pl{_NUM}[ _]+tv{_NUM}[ _]+pv{_NUM}", re.IGNORECASE)
_FOLDER = re.compile(rf"^tv{_NUM}[ _]+pv{_NUM}$", re.IGNORECASE)
PATTERN = "'[NNNNN ]tlTTT plPPP tvTTT pvPPP.<jpg|png|exr|hdr>' (spaces or underscores)"


def _angle_name(prefix, d):
    return f"t{prefix}{d[0]:03g} p{prefix}{d[1]:03g}"


def scan(folder) -> dict:
    """Index an image folder by direction, without reading any pixels.

    Returns
    -------
    dict
        ``views`` and ``lights``: sorted lists of UBO ``(theta, phi)`` degrees;
        ``files``: ``{(view, light): path}``; ``ext``; ``hdr``; ``format``
        (``"ubo2003"``, ``"utia"`` or ``"atrium"``).

    Raises
    ------
    BTFFormatError
        No matching images, mixed formats, duplicates, a folder name that
        disagrees with its files, or missing (view, light) pairs.
    """
    folder = os.fspath(folder)
    files: dict = {}
    exts = set()
    view_folders = False
    for root, dirs, names in os.walk(folder):
        dirs.sort()
        for name in sorted(names):
            stem, ext = os.path.splitext(name)
            if ext.lower() not in EXTENSIONS or name.startswith("."):
                continue
            m = _NAME.search(stem)
            if m is None:
                continue
            tl, pl, tv, pv = (float(g) for g in m.groups())
            path = os.path.join(root, name)
            fm = _FOLDER.match(os.path.basename(root))
            view_folders |= fm is not None
            if fm is not None and (float(fm.group(1)), float(fm.group(2))) != (tv, pv):
                raise BTFFormatError(path, "view folder", f"files of view tv{fm.group(1)} pv{fm.group(2)}",
                                     f"view tv{m.group(3)} pv{m.group(4)}")
            key = ((tv, pv % 360.0), (tl, pl % 360.0))
            if key in files:
                raise BTFFormatError(path, "direction", "one image per (view, light)",
                                     f"a duplicate of {files[key]}")
            files[key] = path
            exts.add(".jpg" if ext.lower() == ".jpeg" else ext.lower())
    if not files:
        raise BTFFormatError(folder, "images", f"images named {PATTERN}", "none")
    if len(exts) > 1:
        raise BTFFormatError(folder, "image format", "one image format", ", ".join(sorted(exts)))
    ext = exts.pop()
    views = sorted({v for v, _ in files})
    lights = sorted({l for _, l in files})
    missing = [(v, l) for v in views for l in lights if (v, l) not in files]
    if missing:
        shown = "; ".join(f"view {_angle_name('v', v)} light {_angle_name('l', l)}" for v, l in missing[:5])
        more = f" and {len(missing) - 5} more" if len(missing) > 5 else ""
        raise BTFFormatError(folder, "images", f"{len(views)} x {len(lights)} (view, light) images",
                             f"{len(missing)} missing: {shown}{more}")
    # One folder per view is the UBO2003 layout whatever the image type (our synth writes PNG/EXR there).
    fmt = "ubo2003" if view_folders else {".jpg": "ubo2003", ".png": "utia", ".exr": "utia", ".hdr": "atrium"}[ext]
    return {"views": views, "lights": lights, "files": files, "ext": ext, "hdr": EXTENSIONS[ext], "format": fmt}


def read_image(path, ext: str | None = None) -> np.ndarray:
    """One BTF image as linear float32 RGB ``(H, W, 3)``, row 0 at the top.

    JPEG/PNG (8-bit, RGB or grey) are sRGB-decoded to ``[0, 1]``; EXR and
    Radiance HDR are returned as stored, except that ATRIUM's ``.hdr`` images
    are flipped vertically (stored rows bottom first).

    Raises
    ------
    BTFFormatError
        Unreadable file, unsupported channels, or NaN/Inf/negative radiance.
    """
    path = os.fspath(path)
    ext = (ext or os.path.splitext(path)[1]).lower()
    if ext in (".jpg", ".jpeg", ".png"):
        import warnings

        from PIL import Image, UnidentifiedImageError

        try:
            with warnings.catch_warnings():
                # Pillow's own bomb check warns above 89 M pixels; ours (below) is stricter.
                warnings.simplefilter("ignore", Image.DecompressionBombWarning)
                # PNG and JPEG decoders only, whatever the content claims to be.
                im = Image.open(path, formats=("PNG", "JPEG"))
            with im:
                _check_image_size(path, im.format, im.size)
                if im.format == "PNG":
                    _check_png_rows(path)
                if im.mode not in ("RGB", "RGBA", "L", "LA", "P"):
                    raise BTFFormatError(path, "image mode", "8-bit RGB or grey", im.mode)
                im.load()
                arr = np.asarray(im.convert("RGB"))
        except (OSError, UnidentifiedImageError, SyntaxError, ValueError, Image.DecompressionBombError) as e:
            if isinstance(e, BTFFormatError):
                raise
            raise BTFFormatError(path, "image", f"a readable {ext[1:].upper()} file", str(e) or type(e).__name__) \
                from None
        return srgb_to_linear(arr * np.float32(1 / 255))
    if ext == ".exr":
        import OpenEXR

        # What OpenEXR raises on a corrupt or unreadable file (RuntimeError from the C++ core, ValueError
        # and UnicodeDecodeError from the binding's parsing, OSError from the file system); anything else
        # is a bug of ours and propagates as one.
        library_errors = (RuntimeError, ValueError, OSError)
        try:
            with OpenEXR.File(path, header_only=True) as f:   # the sizes first, before any pixel buffer
                header = dict(f.header())      # (the file's own dict is emptied when it closes)
                tiles = header.get("tiles")
                tiles = None if tiles is None else (int(tiles.xSize), int(tiles.ySize))
                sampling = [(c.name, int(c.xSampling), int(c.ySampling)) for c in header.get("channels", [])]
        except library_errors as e:
            raise BTFFormatError(path, "image", "a readable OpenEXR file", str(e) or type(e).__name__) from None
        window = header.get("dataWindow")
        if window is None or len(window) != 2:
            raise BTFFormatError(path, "dataWindow", "a data window (min and max corners)", repr(window))
        lo, hi = (np.asarray(v, dtype=np.int64) for v in window)
        shape = tuple(int(v) for v in np.maximum(hi - lo + 1, 0)[::-1])
        _check_image_size(path, "EXR", shape[::-1])
        if tiles is not None:  # OpenEXR allocates a whole tile at a time
            _check_image_size(path, "EXR", tiles, "tile size")
        for name, xs, ys in sampling:
            if name in ("R", "G", "B", "Y") and (xs, ys) != (1, 1):
                raise BTFFormatError(path, "channels", f"{name} sampled at every pixel (sampling 1 x 1)",
                                     f"sampling {xs} x {ys}")
        try:
            with OpenEXR.File(path, separate_channels=True) as f:
                ch = {k: v.pixels for k, v in f.channels().items()}
        except library_errors as e:
            raise BTFFormatError(path, "image", "a readable OpenEXR file", str(e) or type(e).__name__) from None
        bad = [k for k in ("R", "G", "B", "Y") if k in ch and np.shape(ch[k]) != shape]
        if bad:
            raise BTFFormatError(path, f"channel {bad[0]}", f"{shape[1]} x {shape[0]} pixels (the data window)",
                                 f"shape {np.shape(ch[bad[0]])}")
        if all(c in ch for c in "RGB"):
            rgb = np.stack([ch["R"], ch["G"], ch["B"]], axis=-1)
        elif "Y" in ch:
            rgb = np.repeat(ch["Y"][..., None], 3, axis=-1)
        else:
            raise BTFFormatError(path, "channels", "R, G, B (or Y)", ", ".join(sorted(ch)) or "none")
        with np.errstate(invalid="ignore"):  # a signalling NaN flags 'invalid' when widened; refused below
            rgb = rgb.astype(np.float32)
    elif ext == ".hdr":
        from .rgbe import read_rgbe

        rgb = read_rgbe(path)[::-1]
    else:
        raise BTFFormatError(path, "image format", "jpg, png, exr or hdr", ext)
    _check_radiance(path, rgb)
    return np.ascontiguousarray(rgb)


#: Largest BTF image read (4096 x 4096 pixels, 201 MB as float32 RGB): every published BTF
#: database has images of at most about 1000 x 1000, and a folder holds one view's images at once.
MAX_IMAGE_PIXELS = 1 << 24
#: Most pixels one byte of a compressed image can hold: deflate expands at most 1032:1 (a 1-bit PNG
#: has 8 pixels a byte; EXR's zip, the strongest of its lossless codecs on BTF data, at least 2 bytes
#: a pixel), and a JPEG spends at least one bit on every 8 x 8 block.
PIXELS_PER_BYTE = {"PNG": 8 * 1032, "JPEG": 64 * 8, "EXR": 1032}


def _check_image_size(path, fmt: str, size, field: str = "image size") -> None:
    """Refuse an image (or tile) whose header claims more pixels than the bound, or than its file can hold.

    Checked from the header, before any pixel buffer is allocated.
    """
    w, h = (int(v) for v in size)
    nbytes = os.path.getsize(path)
    limit = min(MAX_IMAGE_PIXELS, int(PIXELS_PER_BYTE[fmt] * nbytes) + 64)
    if w * h > limit:
        raise BTFFormatError(path, field, f"at most {limit:,} pixels ({MAX_IMAGE_PIXELS:,} at most, "
                             f"{PIXELS_PER_BYTE[fmt]:g} per byte of a {nbytes:,}-byte {fmt} file)", f"{w} x {h}")


#: PNG channels per colour type, and the Adam7 passes (x0, y0, dx, dy).
_PNG_CHANNELS = {0: 1, 2: 3, 3: 1, 4: 2, 6: 4}
_ADAM7 = ((0, 0, 8, 8), (4, 0, 8, 8), (0, 4, 4, 8), (2, 0, 4, 4), (0, 2, 2, 4), (1, 0, 2, 2), (0, 1, 1, 2))


def _check_png_rows(path) -> None:
    """Refuse a PNG whose pixel stream ends before the last row its header claims.

    Pillow pads such an image with black rows and says nothing, a silent wrong
    image; here the stream is inflated (a megabyte at a time, counting only) and
    its length compared with the header's.  A PNG this parser cannot follow is
    left to Pillow, which refuses it.
    """
    import struct
    import zlib

    with open(path, "rb") as f:
        blob = f.read()
    pos, ihdr, idat = 8, None, []
    while pos + 12 <= len(blob):
        n, typ = struct.unpack_from(">I4s", blob, pos)
        if typ == b"IHDR" and n >= 13:
            ihdr = struct.unpack_from(">IIBBBBB", blob, pos + 8)
        elif typ == b"IDAT":
            idat.append(blob[pos + 8:pos + 8 + n])
        pos += 12 + n
    if ihdr is None or ihdr[3] not in _PNG_CHANNELS:
        return
    w, h, depth, ctype, _, _, interlace = ihdr
    bits = depth * _PNG_CHANNELS[ctype]
    passes = _ADAM7 if interlace == 1 else ((0, 0, 1, 1),)
    want = 0
    for x0, y0, dx, dy in passes:
        pw, ph = max(0, -(-(w - x0) // dx)), max(0, -(-(h - y0) // dy))
        if pw and ph:
            want += ph * (1 + -(-(pw * bits) // 8))
    d, got, data = zlib.decompressobj(), 0, b"".join(idat)
    try:
        while data and got < want:
            got += len(d.decompress(data, 1 << 20))
            data = d.unconsumed_tail
    except zlib.error:
        return
    if got < want:
        raise BTFFormatError(path, "pixel data", f"{want:,} bytes of rows for {w} x {h} pixels",
                             f"{got:,} bytes (the image would be padded with black)")


def _check_radiance(path, rgb: np.ndarray) -> None:
    bad = ~np.isfinite(rgb)
    if bad.any():
        y, x, c = np.argwhere(bad)[0]
        raise BTFFormatError(path, "pixel values", "finite radiance", f"{rgb[y, x, c]} at row {y}, column {x}")
    neg = rgb < 0
    if neg.any():
        y, x, c = np.argwhere(neg)[0]
        raise BTFFormatError(path, "pixel values", "non-negative radiance", f"{rgb[y, x, c]} at row {y}, column {x}")


def read_folder(folder, out=None, *, dtype: str = "float32", progress: bool = True) -> BTF:
    """Read an image-folder BTF into a measured :class:`~btfcore.container.BTF`.

    Parameters
    ----------
    folder : str or os.PathLike
    out : str or os.PathLike, optional
        Stream into this ``.btfc`` file (atomic) and return it memory-mapped;
        by default the BTF is built in memory.
    dtype : {"float32", "float16"}
    progress : bool
        Show a tqdm bar over the views.

    Returns
    -------
    BTF
        kind ``"measured"``, data ``(H, W, n_views, n_lights, 3)``, directions in
        the local frame (radians).
    """
    folder = os.fspath(folder)
    idx = scan(folder)
    views, lights, files, ext = idx["views"], idx["lights"], idx["files"], idx["ext"]
    first = files[(views[0], lights[0])]
    img0 = read_image(first, ext)
    height, width = img0.shape[:2]
    vt, vp = param.ubo_to_local(*np.array(views).T)
    lt, lp = param.ubo_to_local(*np.array(lights).T)
    meta = {"source": os.path.abspath(folder), "format": idx["format"], "image_format": ext[1:],
            "files": len(files), "azimuth": "converted from UBO clockwise"}
    shape = (height, width, len(views), len(lights), 3)
    if out is None:
        data = np.empty(shape, dtype=np.dtype(dtype))
    else:
        # BTFWriter only needs the shape and dtype: a zero-stride view allocates nothing.
        data = np.lib.stride_tricks.as_strided(np.zeros((), dtype=np.dtype(dtype)), shape, (0,) * 5)
    template = BTF(data=data, kind="measured", hdr=idx["hdr"], views=np.stack([vt, vp], -1),
                   lights=np.stack([lt, lp], -1), metadata=meta)
    if out is None:
        _fill(template.data, idx, img0, progress, folder)
        return template
    with BTFWriter(out, template) as w:
        _fill(w.data, idx, img0, progress, folder)
    return w.btf


def _fill(dst, idx, img0, progress, folder):
    views, lights, files, ext = idx["views"], idx["lights"], idx["files"], idx["ext"]
    height, width = img0.shape[:2]
    limit = np.finfo(dst.dtype).max
    buf = np.empty((height, width, len(lights), 3), dtype=np.float32)
    for v, view in enumerate(tqdm(views, desc="reading views", unit="view", disable=not progress)):
        for l, light in enumerate(lights):
            path = files[(view, light)]
            img = img0 if (v, l) == (0, 0) else read_image(path, ext)
            if img.shape != img0.shape:
                raise BTFFormatError(path, "image size", f"{width} x {height} like {files[(views[0], lights[0])]}",
                                     f"{img.shape[1]} x {img.shape[0]}")
            buf[:, :, l] = img
        peak = float(buf.max())
        if peak > limit:
            raise BTFFormatError(folder, "pixel values", f"at most {limit:g} for {dst.dtype.name} output",
                                 f"{peak:g} in view {_angle_name('v', view)}")
        dst[:, :, v] = buf
        release_pages(dst)
