"""The project's uncompressed BTF container (``.btfc``): texels x directions x RGB.

One file, memory-mappable, little-endian::

    offset 0   char[4]  magic  b"BTFC"
           4   u16      version (1)
           6   u16      reserved (0)
           8   u32      header length in bytes (n)
          12   u32      CRC-32 of the header bytes
          16   n bytes  UTF-8 JSON header
               padding  zeros up to a multiple of 64
               data     C-ordered array, dtype and shape from the header

Two kinds share the format:

``measured``
    shape ``(H, W, n_views, n_lights, 3)``; the header lists the view and
    light directions as ``[theta, phi]`` pairs in radians, local frame
    (see :mod:`btfcore.parameterization`).
``resampled``
    shape ``(H, W, 16, 7, 11, 11, 3)`` on the MLVQ grid.

Values are linear RGB reflected radiance per unit beam irradiance (the light's
cosine included), float16 or float32.  ``hdr`` records whether the source was
high dynamic range (it sets the raw-size accounting and the scale quantizer).
Texel ``(y, x)`` is row ``y``, column ``x``; texture ``u`` runs along ``x``.
"""
from __future__ import annotations

import json
import math
import mmap
import os
import zlib
from dataclasses import dataclass, field

import numpy as np

from . import parameterization as param
from .atomic import atomic_path
from .errors import BTFFormatError
from .prefix import PREFIX, pack_prefix, read_prefix

MAGIC = b"BTFC"
VERSION = 1
_ALIGN = 64
KINDS = ("measured", "resampled")
DTYPES = ("float16", "float32")
#: Upper bound on a header, so a corrupt length cannot make us allocate gigabytes.
MAX_HEADER = 64 << 20


@dataclass
class BTF:
    """A BTF in memory or memory-mapped from a ``.btfc`` file.

    Attributes
    ----------
    data : ndarray
        ``(H, W, n_views, n_lights, 3)`` for measured data or
        ``(H, W, 16, 7, 11, 11, 3)`` for resampled data.
    kind : {"measured", "resampled"}
    hdr : bool
    views, lights : ndarray (N, 2) or None
        ``(theta, phi)`` in radians, local frame; measured data only.
    metadata : dict
        Free-form provenance (material name, source files, seed, ...).
    path : str or None
        The file it was opened from.
    """

    data: np.ndarray
    kind: str
    hdr: bool = False
    views: np.ndarray | None = None
    lights: np.ndarray | None = None
    metadata: dict = field(default_factory=dict)
    path: str | None = None

    @property
    def height(self) -> int:
        return int(self.data.shape[0])

    @property
    def width(self) -> int:
        return int(self.data.shape[1])

    @property
    def n_texels(self) -> int:
        return self.height * self.width

    def header(self) -> dict:
        """The JSON header describing this BTF (without data offsets)."""
        h = {
            "kind": self.kind,
            "shape": [int(s) for s in self.data.shape],
            "dtype": np.dtype(self.data.dtype).name,
            "hdr": bool(self.hdr),
            "colour": "linear-srgb",
            "metadata": self.metadata,
        }
        if self.kind == "measured":
            h["views"] = np.asarray(self.views, dtype=float).tolist()
            h["lights"] = np.asarray(self.lights, dtype=float).tolist()
        else:
            h["parameterization"] = GRID_NAME
        return h

    def view_vectors(self) -> np.ndarray:
        """Measured view directions as unit vectors (n_views, 3)."""
        return np.stack(param.spherical_to_local(self.views[:, 0], self.views[:, 1]), axis=-1)

    def light_vectors(self) -> np.ndarray:
        """Measured light directions as unit vectors (n_lights, 3)."""
        return np.stack(param.spherical_to_local(self.lights[:, 0], self.lights[:, 1]), axis=-1)


#: Name recorded for the 16 x 7 x 11 x 11 grid in every file that uses it.
GRID_NAME = "hfm10-16x7x11x11"


def _validate_header(path, h: dict) -> None:
    def need(key, typ):
        if key not in h:
            raise BTFFormatError(path, f"header.{key}", "a value", "nothing")
        if not isinstance(h[key], typ):
            raise BTFFormatError(path, f"header.{key}", typ.__name__, repr(h[key])[:60])

    need("kind", str)
    need("shape", list)
    need("dtype", str)
    need("hdr", bool)
    if not isinstance(h.get("metadata", {}), dict):
        raise BTFFormatError(path, "header.metadata", "an object", repr(h["metadata"])[:60])
    if h["kind"] not in KINDS:
        raise BTFFormatError(path, "header.kind", " or ".join(KINDS), repr(h["kind"]))
    if h["dtype"] not in DTYPES:
        raise BTFFormatError(path, "header.dtype", " or ".join(DTYPES), repr(h["dtype"]))
    shape = h["shape"]
    if not all(isinstance(s, int) and not isinstance(s, bool) and s > 0 for s in shape):
        raise BTFFormatError(path, "header.shape", "positive integers", repr(shape)[:80])
    if h["kind"] == "resampled":
        want = [*param.GRID_SHAPE, 3]
        if len(shape) != 7 or shape[2:] != want:
            raise BTFFormatError(path, "header.shape", f"[H, W, {', '.join(map(str, want))}]", repr(shape))
        if h.get("parameterization") != GRID_NAME:
            raise BTFFormatError(path, "header.parameterization", GRID_NAME, repr(h.get("parameterization")))
    else:
        if len(shape) != 5 or shape[4] != 3:
            raise BTFFormatError(path, "header.shape", "[H, W, n_views, n_lights, 3]", repr(shape))
        for key, n in (("views", shape[2]), ("lights", shape[3])):
            need(key, list)
            pairs = h[key]
            # Checked element by element before numpy sees them: a ragged or non-numeric list
            # would otherwise surface as numpy's own ValueError.
            number = lambda v: isinstance(v, (int, float)) and not isinstance(v, bool)  # noqa: E731
            if len(pairs) != n or not all(isinstance(p, list) and len(p) == 2 and all(map(number, p))
                                          for p in pairs):
                raise BTFFormatError(path, f"header.{key}", f"{n} (theta, phi) pairs of numbers", repr(pairs)[:80])
            if not all(math.isfinite(float(v)) for p in pairs for v in p):
                raise BTFFormatError(path, f"header.{key}", "finite angles", "NaN or Inf")


def _encode_header(btf_header: dict) -> tuple[bytes, int]:
    raw = json.dumps(btf_header, separators=(",", ":")).encode()
    offset = PREFIX.size + len(raw)
    offset += (-offset) % _ALIGN
    return raw, offset


def open_btf(path, mode: str = "r") -> BTF:
    """Memory-map a ``.btfc`` file.

    Parameters
    ----------
    path : str or os.PathLike
    mode : {"r", "r+", "c"}
        As for :class:`numpy.memmap`.

    Raises
    ------
    BTFFormatError
        Wrong magic or version, corrupt header, or a size that disagrees with it.
    """
    path = os.fspath(path)
    size = os.path.getsize(path)
    with open(path, "rb") as f:
        version, _, raw, crc = read_prefix(f, path, MAGIC, MAX_HEADER, size)
    if version != VERSION:
        raise BTFFormatError(path, "version", str(VERSION), str(version))
    if zlib.crc32(raw) != crc:
        raise BTFFormatError(path, "header checksum", f"CRC-32 {crc:08x}", f"{zlib.crc32(raw):08x}")
    try:
        h = json.loads(raw)
    except (ValueError, RecursionError) as e:  # RecursionError: arrays nested thousands deep
        raise BTFFormatError(path, "header", "JSON", str(e)[:200]) from None
    if not isinstance(h, dict):
        raise BTFFormatError(path, "header", "a JSON object", type(h).__name__)
    _validate_header(path, h)
    offset = PREFIX.size + len(raw)
    offset += (-offset) % _ALIGN
    dtype = np.dtype(h["dtype"]).newbyteorder("<")
    nbytes = math.prod(h["shape"]) * dtype.itemsize  # Python integers: a shape cannot wrap around int64
    if size != offset + nbytes:
        raise BTFFormatError(path, "file size", f"{offset + nbytes} bytes for shape {h['shape']}", f"{size} bytes")
    data = np.memmap(path, dtype=dtype, mode=mode, offset=offset, shape=tuple(h["shape"]))
    return BTF(
        data=data,
        kind=h["kind"],
        hdr=h["hdr"],
        views=np.asarray(h["views"], dtype=float).reshape(-1, 2) if h["kind"] == "measured" else None,
        lights=np.asarray(h["lights"], dtype=float).reshape(-1, 2) if h["kind"] == "measured" else None,
        metadata=h.get("metadata", {}),
        path=path,
    )


class BTFWriter:
    """Stream a ``.btfc`` file to disk without holding it in memory.

    The data array is a writable memory map of a temporary file beside the
    target; :meth:`close` flushes it and renames it into place, so an
    interrupted write leaves nothing under the target name.

    Examples
    --------
    >>> with BTFWriter("m.btfc", template) as out:    # doctest: +SKIP
    ...     out.data[y] = row
    """

    def __init__(self, path, template: BTF):
        self.path = os.fspath(path)
        self._ctx = atomic_path(self.path)
        self._tmp = self._ctx.__enter__()
        header = template.header()
        raw, offset = _encode_header(header)
        with open(self._tmp, "wb") as f:
            f.write(pack_prefix(MAGIC, VERSION, raw))
            f.write(raw)
            f.write(b"\0" * (offset - PREFIX.size - len(raw)))
            nbytes = int(np.prod(header["shape"], dtype=np.int64)) * np.dtype(header["dtype"]).itemsize
            f.truncate(offset + nbytes)
        self.data = np.memmap(self._tmp, dtype=np.dtype(header["dtype"]).newbyteorder("<"), mode="r+",
                              offset=offset, shape=tuple(header["shape"]))
        self.btf = BTF(data=self.data, kind=template.kind, hdr=template.hdr, views=template.views,
                       lights=template.lights, metadata=template.metadata, path=self.path)

    def close(self) -> BTF:
        """Flush, rename into place and return the file opened read-only."""
        self.data.flush()
        del self.data
        self._ctx.__exit__(None, None, None)
        return open_btf(self.path)

    def abort(self, exc=None) -> None:
        """Drop the temporary file (``exc``: the exception that stopped the write, re-raised by the caller)."""
        if hasattr(self, "data"):
            del self.data
        # The atomic write removes its temporary and re-raises what it is handed (a full disk as the
        # DiskFullError it causes); only that is expected back here, anything else propagates.
        exc = exc if isinstance(exc, BaseException) else KeyboardInterrupt()
        try:
            self._ctx.__exit__(type(exc), exc, None)
        except BaseException as raised:
            if raised is not exc and raised.__cause__ is not exc:
                raise

    def __enter__(self):
        return self

    def __exit__(self, et, ev, tb):
        if et is None:
            self.btf = self.close()
        else:
            self.abort(ev)
        return False


def container_shape(kind: str, height: int, width: int, *, n_views=None, n_lights=None) -> tuple:
    """Shape tuple for a container of the given kind."""
    if kind == "resampled":
        return (height, width, *param.GRID_SHAPE, 3)
    return (height, width, n_views, n_lights, 3)


def save_btf(path, btf: BTF, chunk_texels: int = 4096) -> BTF:
    """Write a BTF to ``path`` atomically, copying rows in chunks (works for memmaps)."""
    with BTFWriter(path, btf) as out:
        rows = max(1, chunk_texels // max(1, btf.width))
        for y in range(0, btf.height, rows):
            out.data[y:y + rows] = btf.data[y:y + rows]
    return out.btf


def release_pages(arr) -> None:
    """Drop the resident pages of a memory-mapped array (no-op for other arrays).

    Streaming writers and readers call this after each block, so resident
    memory stays at one block instead of growing with every page of the file
    touched.  The data is not lost: for a shared file mapping the kernel
    keeps (and writes back) the page cache, and a later access reads it again.
    """
    if getattr(arr, "mode", None) in ("c", "copyonwrite"):
        return                                   # private pages: dropping them would lose writes
    mm = getattr(arr, "_mmap", None)
    madvise = getattr(mm, "madvise", None)
    if madvise is None or not hasattr(mmap, "MADV_DONTNEED"):
        return
    try:
        madvise(mmap.MADV_DONTNEED)
    except (OSError, ValueError):
        pass


def check_data(btf: BTF, block_bytes: int = 64 << 20) -> None:
    """Read every value of ``btf`` once, a block of texel rows at a time, and refuse NaN or Inf.

    A ``.btfc`` has no checksum over its data, and :func:`open_btf` only maps
    it; this is the check for consumers that do not look at every value
    themselves (the fuzzer, ``mlvq info``), at the cost of one read of the file.

    Raises
    ------
    BTFFormatError
        Naming the file and the first texel row holding a NaN or Inf.
    """
    row_bytes = max(1, int(np.prod(btf.data.shape[1:], dtype=np.int64)) * btf.data.dtype.itemsize)
    rows = max(1, block_bytes // row_bytes)
    for y0 in range(0, btf.height, rows):
        block = np.asarray(btf.data[y0:y0 + rows])
        if not np.all(np.isfinite(block)):
            bad = y0 + int(np.nonzero(~np.isfinite(block).reshape(len(block), -1).all(axis=1))[0][0])
            raise BTFFormatError(btf.path, "data", "finite values", f"NaN or Inf in texel row {bad}")
        release_pages(btf.data)
