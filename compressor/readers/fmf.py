"""UBO2014 ``.btf`` files (Bonn's "FMF" container: a truncated SVD of the BTF matrix).

Layout (little-endian, mlvq-reference.md section 1; the order is the one
Bonn's btflib and the public ``btf-extractor`` loader read)::

    "!FMF12FCE" ["R"]                       signature; "R": rotations follow the sizes
    header   u32 size, u32 version, char[80] x 3 (setup, sensor, light source),
             f32 ppmm, f32[3] rgb,
             version >= 2: u32 cosine flag
             version >= 3: u32 n, char[n] XML
             version >= 4: u32 channels, per channel u32 n, char[n] name
             ("size" counts every header byte, so it is checked)
    u32 n_views, per view: f32 theta, f32 phi, u32 n_lights, n_lights x (f32 theta, f32 phi)
    u32 width, u32 height
    ["R": u32 n, n x f32[3][3]]
    FMF1 extension: u8 version; >= 1: u32 dynamic range reduction;
             >= 2: u32 w, u32 h, w x h half-float height map
    u32 nc, u8 scalar size (2, 4, 8), u32 nc, u32 rows, u32 cols
    nc singular values, U (rows x nc), S.V (cols x nc), end of file

A value is ``sum_k U[(view * L + light) * C + c, k] * SV[j * W + x, k]``
with ``exp(v) - 1e-5`` applied under dynamic range reduction.  ``j`` is the
stored row: the matrix stores texel rows bottom first (both public loaders
flip them), so our texel row ``y`` is ``j = H - 1 - y`` and row 0 is the top
row, as in the image formats.  Angles are radians with the usual
counter-clockwise azimuth (the loaders build ``(cos phi sin theta, sin phi
sin theta, cos theta)``), i.e. already in the local frame.

The factors are memory-mapped, never read whole; the BTF is reconstructed in
texel blocks (``SV_block @ U.T``) into a ``.btfc`` or an in-memory array.
Truncated SVDs ring slightly below zero: negative reconstructions are clamped
to zero (counted in ``metadata["clamped_negative"]``).
"""
from __future__ import annotations

import os
import struct
from dataclasses import dataclass, field

import numpy as np
from tqdm import tqdm

from btfcore.container import BTF, BTFWriter, release_pages
from btfcore.errors import BTFFormatError

SIGNATURE = b"!FMF12FCE"
DRR_EPS = 1e-5
SCALAR_DTYPES = {2: np.dtype("<f2"), 4: np.dtype("<f4"), 8: np.dtype("<f8")}
#: Common header bytes before the version-dependent fields.
COMMON_HEADER = struct.Struct("<II80s80s80sf3f")
MAX_EXTENSION_VERSION = 2
#: Largest reconstruction built in memory: an SVD file is far smaller than the BTF it
#: describes (a 256 x 256 UBO2014 file is ~18 GB as float32), so bigger ones must stream (``out=``).
MAX_IN_MEMORY = 4 << 30


@dataclass
class FMFHeader:
    """Everything in an FMF file except the two factor matrices."""

    path: str
    version: int
    setup: str
    sensor: str
    light_source: str
    ppmm: float
    rgb: tuple
    cosine_flag: int
    xml: str
    channels: list
    views: np.ndarray          # (n_views, 2) theta, phi radians
    lights: np.ndarray         # (n_lights, 2)
    width: int
    height: int
    rotations: np.ndarray | None
    extension_version: int
    dynamic_range_reduction: bool
    height_map: np.ndarray | None
    n_components: int
    scalar_size: int
    rows: int
    cols: int
    singular_values: np.ndarray
    u_offset: int
    sv_offset: int
    metadata: dict = field(default_factory=dict)


class _Cursor:
    """Bounds-checked little-endian reads from a file of known size."""

    def __init__(self, f, path, size):
        self.f, self.path, self.size = f, path, size

    @property
    def pos(self):
        return self.f.tell()

    @property
    def left(self):
        return self.size - self.f.tell()

    def bytes(self, n: int, what: str) -> bytes:
        if n < 0 or n > self.left:
            raise BTFFormatError(self.path, what, f"{n} bytes", f"{self.left} bytes left (truncated file?)")
        return self.f.read(n)

    def unpack(self, fmt: str, what: str):
        s = struct.Struct("<" + fmt)
        return s.unpack(self.bytes(s.size, what))

    def u32(self, what):
        return self.unpack("I", what)[0]

    def u8(self, what):
        return self.unpack("B", what)[0]

    def array(self, dtype, count: int, what: str) -> np.ndarray:
        dtype = np.dtype(dtype)
        return np.frombuffer(self.bytes(count * dtype.itemsize, what), dtype=dtype, count=count)

    def counted(self, count: int, item_bytes: int, what: str) -> int:
        """Refuse a count whose items could not fit in what is left of the file."""
        if count * item_bytes > self.left:
            raise BTFFormatError(self.path, what, f"at most {self.left // max(1, item_bytes)} (what the file holds)",
                                 str(count))
        return count


def _text(raw: bytes) -> str:
    return raw.split(b"\0", 1)[0].decode("latin-1")


def read_header(path) -> FMFHeader:
    """Parse and validate an FMF file's header, direction table and factor sizes.

    Reads no factor data beyond the singular values.

    Raises
    ------
    BTFFormatError
        Bad signature, truncation, a header size that disagrees with its
        fields, differing light lists, counts the file cannot hold, an
        unsupported scalar size or extension version, or factor sizes that
        disagree with the directions, texels or file size.
    """
    path = os.fspath(path)
    size = os.path.getsize(path)
    with open(path, "rb") as f:
        c = _Cursor(f, path, size)
        sig = f.read(len(SIGNATURE))
        if sig != SIGNATURE:
            raise BTFFormatError(path, "signature", repr(SIGNATURE), repr(sig))
        rotations_included = f.read(1) == b"R"
        if not rotations_included:
            f.seek(len(SIGNATURE))
        start = c.pos
        hsize, version, setup, sensor, lsrc, ppmm, *rgb = c.unpack(COMMON_HEADER.format[1:], "header")
        if not 1 <= version <= 4:
            raise BTFFormatError(path, "header.version", "1 to 4", str(version))
        cosine = c.u32("header.cosine flag") if version >= 2 else 0
        xml = ""
        if version >= 3:
            n = c.u32("header.xml length")
            xml = c.bytes(n, "header.xml").decode("utf-8", errors="replace")
        channels = ["R", "G", "B"]
        if version >= 4:
            nch = c.counted(c.u32("header.channels"), 4, "header.channels")
            channels = []
            for i in range(nch):
                n = c.u32(f"header.channel {i} name length")
                channels.append(c.bytes(n, f"header.channel {i} name").decode("latin-1"))
        if c.pos - start != hsize:
            raise BTFFormatError(path, "header.size", f"{c.pos - start} bytes (the fields read)", str(hsize))
        if len(channels) != 3:
            raise BTFFormatError(path, "header.channels", "3 (RGB)", f"{len(channels)}: {', '.join(channels)}")

        n_views = c.counted(c.u32("views"), 12, "views")
        if n_views == 0:
            raise BTFFormatError(path, "views", "at least 1", "0")
        views = np.empty((n_views, 2), dtype=np.float64)
        lights = None
        for v in range(n_views):
            views[v] = c.unpack("2f", f"view {v}")
            n_lights = c.counted(c.u32(f"view {v} lights"), 8, f"view {v} lights")
            with np.errstate(invalid="ignore"):  # a signalling NaN flags 'invalid' when widened; refused below
                these = c.array("<f4", 2 * n_lights, f"view {v} light directions").reshape(-1, 2).astype(np.float64)
            if lights is None:
                if n_lights == 0:
                    raise BTFFormatError(path, "view 0 lights", "at least 1", "0")
                lights = these
            elif these.shape != lights.shape or not np.array_equal(these, lights):
                raise BTFFormatError(path, f"view {v} lights", f"the light list of view 0 ({len(lights)} lights)",
                                     f"a different list of {n_lights}")
        for name, arr in (("views", views), ("lights", lights)):
            if not np.all(np.isfinite(arr)):
                raise BTFFormatError(path, name, "finite angles", "NaN or Inf")
            if np.any(arr[:, 0] < -1e-4) or np.any(arr[:, 0] > np.pi / 2 + 1e-4):
                raise BTFFormatError(path, name, "theta in [0, pi/2] radians",
                                     f"{arr[:, 0].min():.4g} .. {arr[:, 0].max():.4g}")
        width, height = c.unpack("2I", "width, height")
        if width == 0 or height == 0:
            raise BTFFormatError(path, "width, height", "positive sizes", f"{width} x {height}")
        rotations = None
        if rotations_included:
            n = c.counted(c.u32("rotations"), 36, "rotations")
            rotations = c.array("<f4", 9 * n, "rotations").reshape(n, 3, 3)
        ext = c.u8("FMF1 extension version")
        if ext > MAX_EXTENSION_VERSION:
            raise BTFFormatError(path, "FMF1 extension version", f"0 to {MAX_EXTENSION_VERSION}", str(ext))
        drr = c.u32("dynamic range reduction") if ext >= 1 else 0
        if drr not in (0, 1):
            raise BTFFormatError(path, "dynamic range reduction", "0 or 1", str(drr))
        height_map = None
        if ext >= 2:
            hw, hh = c.unpack("2I", "height map size")
            if hw and hh:
                c.counted(hw * hh, 2, "height map size")
                height_map = c.array("<f2", hw * hh, "height map").reshape(hh, hw)
        nc0 = c.u32("components")
        scalar = c.u8("scalar size")
        nc1 = c.u32("components (second)")
        if scalar not in SCALAR_DTYPES:
            raise BTFFormatError(path, "scalar size", "2, 4 or 8 bytes", str(scalar))
        if nc0 != nc1:
            raise BTFFormatError(path, "components", f"the same count twice ({nc0})", str(nc1))
        nc = nc0
        rows, cols = c.unpack("2I", "rows, cols")
        want_rows = n_views * len(lights) * 3
        if rows != want_rows:
            raise BTFFormatError(path, "rows", f"{want_rows} (views x lights x channels)", str(rows))
        if cols != width * height:
            raise BTFFormatError(path, "cols", f"{width * height} (width x height)", str(cols))
        if nc == 0:
            raise BTFFormatError(path, "components", "at least 1", "0")
        need = nc * scalar * (1 + rows + cols)
        if need != c.left:
            raise BTFFormatError(path, "file size", f"{c.pos + need} bytes for {nc} components of "
                                 f"{rows} x {cols}", f"{size} bytes")
        dt = SCALAR_DTYPES[scalar]
        with np.errstate(invalid="ignore"):  # (signalling NaNs, as above; the values are informative only)
            sigma = c.array(dt, nc, "singular values").astype(np.float64)
        u_offset = c.pos
        sv_offset = u_offset + rows * nc * scalar
    return FMFHeader(
        path=path, version=version, setup=_text(setup), sensor=_text(sensor), light_source=_text(lsrc),
        ppmm=float(ppmm), rgb=tuple(float(x) for x in rgb), cosine_flag=int(cosine), xml=xml, channels=channels,
        views=views, lights=lights, width=int(width), height=int(height), rotations=rotations,
        extension_version=int(ext), dynamic_range_reduction=bool(drr), height_map=height_map,
        n_components=int(nc), scalar_size=int(scalar), rows=int(rows), cols=int(cols), singular_values=sigma,
        u_offset=u_offset, sv_offset=sv_offset)


def factors(h: FMFHeader) -> tuple[np.memmap, np.memmap]:
    """Memory maps of ``U`` (rows x nc) and ``S.V`` (cols x nc) in their stored precision."""
    dt = SCALAR_DTYPES[h.scalar_size]
    u = np.memmap(h.path, dtype=dt, mode="r", offset=h.u_offset, shape=(h.rows, h.n_components))
    sv = np.memmap(h.path, dtype=dt, mode="r", offset=h.sv_offset, shape=(h.cols, h.n_components))
    return u, sv


def read_fmf(path, out=None, *, dtype: str = "float32", progress: bool = True,
             block_texels: int = 256) -> BTF:
    """Reconstruct a UBO2014 FMF file into a measured :class:`~btfcore.container.BTF`.

    Parameters
    ----------
    path : str or os.PathLike
    out : str or os.PathLike, optional
        Stream into this ``.btfc`` file (atomic) and return it memory-mapped;
        by default the BTF is built in memory.
    dtype : {"float32", "float16"}
    progress : bool
        tqdm bar over texel blocks.
    block_texels : int
        Texels reconstructed per block (memory: ``block x rows x 4`` bytes).

    Raises
    ------
    BTFFormatError
        Any header problem (:func:`read_header`), or factors that reconstruct
        to NaN/Inf or beyond the output dtype's range.
    """
    h = read_header(path)
    nv, nl = len(h.views), len(h.lights)
    shape = (h.height, h.width, nv, nl, 3)
    meta = {"source": os.path.abspath(h.path), "format": "ubo2014-fmf", "setup": h.setup, "sensor": h.sensor,
            "light_source": h.light_source, "ppmm": h.ppmm, "components": h.n_components,
            "scalar_size": h.scalar_size, "dynamic_range_reduction": h.dynamic_range_reduction,
            "height_map": list(h.height_map.shape) if h.height_map is not None else None}
    nbytes = int(np.prod(shape, dtype=np.int64)) * np.dtype(dtype).itemsize
    if out is None and nbytes > MAX_IN_MEMORY:
        raise BTFFormatError(h.path, "reconstructed size", f"at most {MAX_IN_MEMORY:,} bytes in memory "
                             "(pass out= to stream into a .btfc)", f"{nbytes:,} bytes for shape {shape}")
    if out is None:
        data = np.empty(shape, dtype=np.dtype(dtype))
    else:
        data = np.lib.stride_tricks.as_strided(np.zeros((), dtype=np.dtype(dtype)), shape, (0,) * 5)
    btf = BTF(data=data, kind="measured", hdr=True, views=h.views, lights=h.lights, metadata=meta)
    if out is None:
        _reconstruct(h, data, progress, block_texels, meta)
        return btf
    with BTFWriter(out, btf) as w:
        _reconstruct(h, w.data, progress, block_texels, meta)
    # The clamp count is only known after the data; it is reported, not stored in the file.
    w.btf.metadata["clamped_negative"] = meta.get("clamped_negative", 0)
    return w.btf


def iter_blocks(h: FMFHeader, *, block_texels: int = 256, progress: bool = False, limit: float = np.inf):
    """Reconstruct an FMF file's values in blocks of texel rows, top row first.

    Yields
    ------
    y0, y1, values, clamped : int, int, ndarray, int
        Texel rows ``y0 .. y1 - 1`` as ``(y1 - y0, W, n_views, n_lights, 3)``
        (float32, or float64 for 8-byte factors), negatives clamped to zero;
        ``clamped`` counts the clamped values of the block.

    Raises
    ------
    BTFFormatError
        Factors that are or reconstruct to NaN/Inf, or values above ``limit``.
    """
    u, sv = factors(h)
    work = np.float64 if h.scalar_size == 8 else np.float32
    with np.errstate(invalid="ignore"):                   # signalling NaNs are refused by name below
        ut = np.ascontiguousarray(u.T, dtype=work)          # nc x rows, the small factor
    if not np.all(np.isfinite(ut)):
        raise BTFFormatError(h.path, "U", "finite values", "NaN or Inf")
    H, W = h.height, h.width
    rows_per_block = max(1, block_texels // W)
    for y0 in tqdm(range(0, H, rows_per_block), desc="reconstructing FMF", unit="block", disable=not progress):
        y1 = min(H, y0 + rows_per_block)
        # Stored rows are bottom first: texel row y is stored row H - 1 - y.
        j0, j1 = H - y1, H - y0
        # Non-finite factors are reported below, by name, instead of as numpy warnings.
        with np.errstate(over="ignore", invalid="ignore"):
            block = np.asarray(sv[j0 * W:j1 * W], dtype=work)
            vals = block @ ut                                # (texels, rows)
            if h.dynamic_range_reduction:
                vals = np.exp(vals) - DRR_EPS
        if not np.all(np.isfinite(vals)):
            raise BTFFormatError(h.path, "S.V", "factors that reconstruct to finite values",
                                 f"NaN or Inf in texel rows {y0}..{y1 - 1}")
        peak = float(vals.max())
        if peak > limit:
            raise BTFFormatError(h.path, "values", f"at most {limit:g}", f"{peak:g}")
        neg = vals < 0
        clamped = int(neg.sum())
        vals[neg] = 0
        yield y0, y1, vals.reshape(j1 - j0, W, len(h.views), len(h.lights), 3)[::-1], clamped


def _reconstruct(h, dst, progress, block_texels, meta):
    limit = float(np.finfo(dst.dtype).max)
    clamped = 0
    for y0, y1, vals, n in iter_blocks(h, block_texels=block_texels, progress=progress, limit=limit):
        dst[y0:y1] = vals
        release_pages(dst)
        clamped += n
    meta["clamped_negative"] = clamped
