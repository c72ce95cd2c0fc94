"""Mutators of image-folder BTFs (UBO2003, UTIA, ATRIUM): names, layout, and the images themselves.

A folder is a dict ``{relative path: bytes}`` (a path ending in ``/`` is an
empty directory).  A mutation drops, duplicates, renames or moves images,
adds stray files, mixes formats or sizes, or hands one image to the mutators
of its own format (:mod:`fuzzing.images`).
"""
from __future__ import annotations

import os
import re

import numpy as np

from . import common, images

FOLDER = True
VIEWS = [(0, 0), (30, 90)]
LIGHTS = [(0, 0), (30, 60), (60, 180)]


def _name(i, light, view, ext, sep=" ", number=True):
    stem = sep.join([f"tl{light[0]:03d}", f"pl{light[1]:03d}", f"tv{view[0]:03d}", f"pv{view[1]:03d}"])
    return (f"{i:05d}{sep}" if number else "") + stem + ext


def _encode(ext, img):
    """Image bytes of float RGB in [0, 1.x] for every folder format."""
    import tempfile

    if ext in (".png", ".jpg"):
        return images.image_bytes(ext, np.clip(img * 255, 0, 255).astype(np.uint8))
    with tempfile.TemporaryDirectory() as d:
        p = os.path.join(d, "x" + ext)
        if ext == ".hdr":
            from compressor.readers.rgbe import write_rgbe

            write_rgbe(p, img, rle=img.shape[1] >= 8)
        else:
            import OpenEXR

            OpenEXR.File({"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage},
                         {"RGB": img.astype(np.float16)}).write(p)
        return open(p, "rb").read()


def _folder(ext, layout, shape=(8, 8), seed=0):
    rng = np.random.default_rng(seed)
    out, i = {}, 0
    for view in VIEWS:
        for light in LIGHTS:
            img = images._smooth(rng, *shape, 0.9)
            if layout == "ubo2003":
                key = f"tv{view[0]:03d}_pv{view[1]:03d}/" + _name(i, light, view, ext)
            else:
                key = _name(i, light, view, ext, "_", False)
            out[key] = _encode(ext, img)
            i += 1
    return out


def bases() -> list:
    return [("ubo2003-jpg", _folder(".jpg", "ubo2003")), ("ubo2003-png", _folder(".png", "ubo2003", (6, 5))),
            ("utia-png", _folder(".png", "utia", (4, 3))), ("utia-exr", _folder(".exr", "utia", (5, 9))),
            ("atrium-hdr", _folder(".hdr", "atrium", (3, 9)))]


_ANGLE = re.compile(r"(t[lv]|p[lv])(\d+(?:\.\d+)?)", re.IGNORECASE)


def _image_keys(files):
    return [k for k in files if not k.endswith("/") and os.path.splitext(k)[1].lower() in images_ext()]


def images_ext():
    return (".jpg", ".jpeg", ".png", ".exr", ".hdr")


def _mutate_image(rnd, files) -> str:
    key = rnd.choice(_image_keys(files))
    ext = os.path.splitext(key)[1].lower()
    fn = {".png": images.png_mutate, ".jpg": images.jpeg_mutate, ".jpeg": images.jpeg_mutate,
          ".exr": images.exr_mutate, ".hdr": images.rgbe_mutate}[ext]
    files[key], how = images.robust(fn, rnd, files[key])
    return f"{os.path.basename(key)}: {how}"


def _names(rnd, files) -> str:
    keys = _image_keys(files)
    key = rnd.choice(keys)
    d, base = os.path.split(key)
    stem, ext = os.path.splitext(base)
    op = common.weighted(rnd, [("remove", 10), ("duplicate as equivalent", 10), ("angle", 15), ("separator", 4),
                               ("extension case", 4), ("move to other view", 6), ("flatten", 3), ("nest", 3),
                               ("empty", 2), ("stray", 8), ("other format", 6), ("other size", 8)])
    data = files[key]
    if op == "remove":
        del files[key]
    elif op == "duplicate as equivalent":
        alt = rnd.choice([stem.replace("pl000", "pl360"), stem.replace("tl000", "tl000.0"),
                          re.sub(r"^\d{5}", "99999", stem), stem.replace(" ", "_"), "x" + stem])
        files[os.path.join(d, alt + ext)] = data
    elif op == "angle":
        matches = list(_ANGLE.finditer(stem))
        m = rnd.choice(matches)
        new = rnd.choice(["999", "090.5", "9" * 200, "0" * 30, "045", "1.5", "360", "720", "91", "00"])
        files[os.path.join(d, stem[:m.start(2)] + new + stem[m.end(2):] + ext)] = files.pop(key)
    elif op == "separator":
        files[os.path.join(d, stem.replace(" ", rnd.choice(["  ", "-", "", "\t"])) + ext)] = files.pop(key)
    elif op == "extension case":
        files[os.path.join(d, stem + rnd.choice([ext.upper(), ".jpeg", ".JPEG", ext + ".bak", ""]))] = files.pop(key)
    elif op == "move to other view":
        dirs = sorted({os.path.dirname(k) for k in keys} - {d})
        target = rnd.choice(dirs) if dirs else "tv099_pv000"
        files[os.path.join(target, base)] = files.pop(key)
    elif op == "flatten":
        for k in list(files):
            files[os.path.basename(k.rstrip("/"))] = files.pop(k)
    elif op == "nest":
        for k in list(files):
            files["deep/er/" + k] = files.pop(k)
    elif op == "empty":
        files.clear()
        files["sub/"] = b""
    elif op == "stray":
        files[rnd.choice(["notes.txt", ".hidden " + base, stem + ".tif", "thumbs.db",
                          os.path.join(d, "x " + base + "/"), os.path.join(d, "zero " + stem + ext)])] = \
            b"" if rnd.random() < 0.5 else data[:10]
    elif op == "other format":
        other = rnd.choice([e for e in (".png", ".jpg", ".exr", ".hdr") if e != ext])
        img = images._smooth(np.random.default_rng(len(files)), 4, 8, 0.9)
        del files[key]
        files[os.path.join(d, stem + other)] = _encode(other, img)
    else:
        img = images._smooth(np.random.default_rng(3), rnd.choice([1, 2, 9]), rnd.choice([8, 16]), 0.9)
        files[key] = _encode(ext if ext in images_ext() else ".png", img)
    return f"folder: {op} {base}"


def mutate(rnd, base: str, files: dict) -> tuple[dict, str]:
    files = dict(files)
    how = []
    for _ in range(rnd.choice([1, 1, 1, 2, 3])):
        if not _image_keys(files):
            break
        if rnd.random() < 0.55:
            how.append(_mutate_image(rnd, files))
        else:
            how.append(_names(rnd, files))
    return files, "; ".join(how)


def load(path) -> dict:
    from compressor.readers import read_btf

    btf = read_btf(path, progress=False)
    return {"data": (np.asarray(btf.data), None)}
