"""Build the scene assets in ``scenes/`` from npm packages: the bunny mesh with UVs and the envmap.

Inputs (fetched with ``npm pack``, nothing else is downloaded)::

    npm pack bunny@1.0.1 @pmndrs/assets@1.7.0
    tar xzf bunny-1.0.1.tgz                        # -> package/index.js
    tar xzf pmndrs-assets-1.7.0.tgz package/hdri   # -> package/hdri/*.exr.js
    python tools/make_scenes.py --bunny package/index.js --hdri package/hdri/apartment.exr.js

Outputs: ``scenes/bunny.ply`` and ``scenes/envmap.exr``.

Bunny UVs (the npm bunny, public domain, has positions and triangles only)
---------------------------------------------------------------------------
A *cylindrical projection with seam splitting*: the mesh is centred and scaled
to unit height; a vertex at azimuth ``phi`` around the vertical (``y``) axis
and height ``y`` gets ``u = phi / (2 pi)`` and ``v = y * h / c``, where ``c``
is the mean circumference of the mesh (``2 pi`` times the mean radius), so
one unit of ``u`` and one unit of ``v`` cover about the same length on the
surface and the BTF's texels stay roughly square.  A triangle whose vertices
straddle the seam (``u`` spread over more than one half) gets duplicated
vertices with ``u + 1``, so no triangle interpolates across the whole
texture.  The top and bottom (ears, base) are stretched, as any single
projection does; with a tiling BTF that shows as elongated texels there.
Normals are area-weighted vertex normals computed before the seam split, so
duplicated seam vertices share their normal and shading stays smooth.

Envmap
------
The base64 EXR of the chosen ``@pmndrs/assets`` HDRI is decoded, negative
pixels clamped to zero (some maps carry small negative values from their
encoder), box-downsampled to at most 512 x 256 and written as a half-float EXR.
"""
from __future__ import annotations

import argparse
import base64
import json
import os
import re
import sys
import tempfile

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from btfcore.atomic import atomic_path# noqa: E402


# ------------------------------------------------------------------ the bunny
def read_npm_bunny(path):
    """Positions ``(n, 3)`` and triangles ``(m, 3)`` of the npm ``bunny`` package's ``index.js``."""
    text = open(path, encoding="utf-8").read()
    arrays = {}
    for name in ("positions", "cells"):
        m = re.search(r"exports\." + name + r"\s*=\s*(\[.*?\]\])", text, re.S)
        if m is None:
            raise SystemExit(f"{path}: no exports.{name} array (is this the npm bunny@1.0.1 index.js?)")
        arrays[name] = np.array(json.loads(m.group(1)))
    return arrays["positions"].astype(np.float64), arrays["cells"].astype(np.int64)


def vertex_normals(p, f):
    """Area-weighted vertex normals."""
    fn = np.cross(p[f[:, 1]] - p[f[:, 0]], p[f[:, 2]] - p[f[:, 0]])
    n = np.zeros_like(p)
    for k in range(3):
        np.add.at(n, f[:, k], fn)
    return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)


def cylindrical_uv(p, f):
    """Cylindrical UVs with seam splitting; returns new positions, normals, uvs and faces."""
    nrm = vertex_normals(p, f)
    phi = np.arctan2(p[:, 2], p[:, 0])
    u = (phi + np.pi) / (2 * np.pi)
    radius = np.hypot(p[:, 0], p[:, 2]).mean()
    v = (p[:, 1] - p[:, 1].min()) / (2 * np.pi * radius)
    uf = u[f]
    straddle = (uf.max(axis=1) - uf.min(axis=1)) > 0.5
    pos, nor, uvs = [p], [nrm], [np.stack([u, v], 1)]
    f = f.copy()
    extra = {}
    n = len(p)
    for t in np.flatnonzero(straddle):
        for k in range(3):
            i = f[t, k]
            if u[i] < 0.5:  # move the small-u corners across the seam
                if i not in extra:
                    extra[i] = n + len(extra)
                f[t, k] = extra[i]
    if extra:
        src = np.array(list(extra.keys()))
        pos.append(p[src])
        nor.append(nrm[src])
        uvs.append(np.stack([u[src] + 1.0, v[src]], 1))
    return np.concatenate(pos), np.concatenate(nor), np.concatenate(uvs), f


def normalize_mesh(p):
    """Centre on the base's middle, unit height, ``y`` up."""
    lo, hi = p.min(0), p.max(0)
    c = 0.5 * (lo + hi)
    c[1] = lo[1]
    return (p - c) / (hi[1] - lo[1])


def write_ply(path, pos, nor, uv, faces):
    """Binary little-endian PLY with positions, normals, ``u, v`` and triangles (atomic)."""
    header = (
        "ply\nformat binary_little_endian 1.0\n"
        "comment bunny@1.0.1 (Stanford), cylindrical UVs by tools/make_scenes.py\n"
        f"element vertex {len(pos)}\n"
        "property float x\nproperty float y\nproperty float z\n"
        "property float nx\nproperty float ny\nproperty float nz\n"
        "property float u\nproperty float v\n"
        f"element face {len(faces)}\nproperty list uchar int vertex_indices\nend_header\n"
    ).encode()
    verts = np.concatenate([pos, nor, uv], axis=1).astype("<f4")
    tri = np.empty(len(faces), dtype=[("n", "u1"), ("i", "<i4", (3,))])
    tri["n"] = 3
    tri["i"] = faces
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            fh.write(header)
            fh.write(verts.tobytes())
            fh.write(tri.tobytes())


# ------------------------------------------------------------------ envmap
def read_exr_js(path):
    """Decode the base64 EXR of a ``@pmndrs/assets`` ``hdri/*.exr.js`` module to ``(H, W, 3)`` float32."""
    text = open(path, encoding="utf-8").read()
    m = re.search(r"base64,([A-Za-z0-9+/=]+)", text)
    if m is None:
        raise SystemExit(f"{path}: no base64 data URI")
    raw = base64.b64decode(m.group(1))
    import mitsuba as mi

    if mi.variant() is None:
        mi.set_variant("scalar_rgb")
    with tempfile.NamedTemporaryFile(suffix=".exr", delete=False) as fh:
        fh.write(raw)
        name = fh.name
    try:
        bmp = mi.Bitmap(name).convert(mi.Bitmap.PixelFormat.RGB, mi.Struct.Type.Float32, srgb_gamma=False)
        return np.array(bmp, dtype=np.float32)
    finally:
        os.unlink(name)


def downsample(img, max_w=512, max_h=256):
    """Box-filter by an integer factor until the image fits ``max_w x max_h``."""
    h, w = img.shape[:2]
    k = 1
    while w // k > max_w or h // k > max_h:
        k += 1
    h2, w2 = h // k, w // k
    return img[:h2 * k, :w2 * k].reshape(h2, k, w2, k, -1).mean(axis=(1, 3))


def write_exr(path, img):
    import mitsuba as mi

    if mi.variant() is None:
        mi.set_variant("scalar_rgb")
    bmp = mi.Bitmap(np.ascontiguousarray(img, dtype=np.float32), mi.Bitmap.PixelFormat.RGB)
    # Half floats: plenty for lighting and half the bytes in the repository.
    bmp = bmp.convert(mi.Bitmap.PixelFormat.RGB, mi.Struct.Type.Float16, srgb_gamma=False)
    with atomic_path(path, suffix=".exr") as tmp:
        bmp.write(str(tmp))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--bunny", required=True, help="index.js of npm bunny@1.0.1")
    ap.add_argument("--hdri", required=True, help="hdri/<name>.exr.js of npm @pmndrs/assets")
    ap.add_argument("-o", "--out", default=os.path.join(ROOT, "scenes"))
    args = ap.parse_args(argv)
    os.makedirs(args.out, exist_ok=True)
    p, f = read_npm_bunny(args.bunny)
    pos, nor, uv, faces = cylindrical_uv(normalize_mesh(p), f)
    write_ply(os.path.join(args.out, "bunny.ply"), pos, nor, uv, faces)
    print(f"bunny.ply: {len(p)} -> {len(pos)} vertices (seam split), {len(faces)} triangles")
    env = downsample(np.maximum(read_exr_js(args.hdri), 0.0))
    write_exr(os.path.join(args.out, "envmap.exr"), env)
    print(f"envmap.exr: {env.shape[1]} x {env.shape[0]} from {os.path.basename(args.hdri)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
