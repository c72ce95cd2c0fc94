"""Byte-exact little-endian payload files shared by the baseline codecs.

Every baseline file starts with the same 32-byte header, then the method's
arrays in a fixed order, all stored with ``scalar_size`` bytes per value
(2: float16, as Bonn stores FMF; 4: float32)::

    offset 0   char[4]  magic (b"FMFG" or b"LPCA")
           4   u16      version (1)
           6   u8       scalar size (2 or 4)
           7   u8       flags: 1 = HDR source, 2 = dynamic-range reduction (log),
                        4 = float32 reconstruction (else float16)
           8   u32      height
          12   u32      width
          16   u32      a     (FMF: components; local PCA: clusters)
          20   u32      b     (FMF: 0;          local PCA: components per cluster)
          24   u32      rows  (values per texel, 13,552 x 3)
          28   f32      unit  (every stored non-basis value is multiplied by it,
                               so float16 cannot overflow on HDR data)

The file size is therefore known before anything is written, which is what
lets a codec pick the largest configuration that fits a byte budget exactly.
"""
from __future__ import annotations

import os
import struct
from dataclasses import dataclass

import numpy as np

from btfcore.atomic import atomic_open
from btfcore.errors import BTFFormatError, ConfigError

HEADER = struct.Struct("<4sHBBIIIIIf")
assert HEADER.size == 32
VERSION = 1
FLAG_HDR, FLAG_DRR, FLAG_F32 = 1, 2, 4
SCALARS = {2: np.dtype("<f2"), 4: np.dtype("<f4")}
#: Largest magnitude a stored non-basis float16 value is allowed to reach.
F16_HEADROOM = 16384.0


@dataclass
class Header:
    """The decoded 32-byte header."""

    magic: bytes
    scalar_size: int
    hdr: bool
    drr: bool
    out_float32: bool
    height: int
    width: int
    a: int
    b: int
    rows: int
    unit: float

    def pack(self) -> bytes:
        flags = (FLAG_HDR if self.hdr else 0) | (FLAG_DRR if self.drr else 0) | (FLAG_F32 if self.out_float32 else 0)
        return HEADER.pack(self.magic, VERSION, self.scalar_size, flags, self.height, self.width,
                           self.a, self.b, self.rows, self.unit)


def check_input(resampled, scalar_size: int, codec: str) -> None:
    """Refuse what neither codec can encode: a non-resampled BTF or an unknown scalar size.

    Raises
    ------
    ConfigError
        Naming ``codec`` and what was found.
    """
    if resampled.kind != "resampled":
        raise ConfigError(f"{codec} baseline needs a resampled BTF, got kind {resampled.kind!r}")
    if scalar_size not in SCALARS:
        raise ConfigError(f"scalar_size must be 2 or 4, got {scalar_size}")


def choose_unit(max_abs: float, scalar_size: int) -> float:
    """A power of two that keeps ``max_abs / unit`` well inside float16's range (1 for float32)."""
    if scalar_size != 2 or not np.isfinite(max_abs) or max_abs <= F16_HEADROOM:
        return 1.0
    return float(2.0 ** np.ceil(np.log2(max_abs / F16_HEADROOM)))


def write(path, header: Header, arrays) -> int:
    """Write the header and the arrays (converted to the scalar type) atomically; return the byte count."""
    dt = SCALARS[header.scalar_size]
    with atomic_open(path) as f:
        f.write(header.pack())
        for a in arrays:
            if isinstance(a, (bytes, bytearray)):
                f.write(a)
            else:
                f.write(np.ascontiguousarray(a, dtype=dt).tobytes())
    return os.path.getsize(path)


def read(path, magic: bytes, sizes) -> tuple[Header, list]:
    """Read and validate a payload; ``sizes(header)`` gives the arrays' ``(shape or byte count)`` list.

    Entries of ``sizes`` that are tuples are read as arrays of the scalar type
    (memory-mapped), integers as raw bytes.

    Raises
    ------
    BTFFormatError
        Wrong magic, version, scalar size, or a size that disagrees with the header.
    """
    path = os.fspath(path)
    size = os.path.getsize(path)
    with open(path, "rb") as f:
        raw = f.read(HEADER.size)
    if len(raw) < HEADER.size:
        raise BTFFormatError(path, "file size", f"at least {HEADER.size} bytes", f"{len(raw)} bytes")
    mg, version, ss, flags, h, w, a, b, rows, unit = HEADER.unpack(raw)
    if mg != magic:
        raise BTFFormatError(path, "magic", repr(magic), repr(mg))
    if version != VERSION:
        raise BTFFormatError(path, "version", str(VERSION), str(version))
    if ss not in SCALARS:
        raise BTFFormatError(path, "scalar size", "2 or 4", str(ss))
    if not (np.isfinite(unit) and unit > 0):
        raise BTFFormatError(path, "unit", "a positive finite float", repr(unit))
    hd = Header(mg, ss, bool(flags & FLAG_HDR), bool(flags & FLAG_DRR), bool(flags & FLAG_F32), h, w, a, b, rows,
                float(unit))
    parts = sizes(hd)
    want = HEADER.size + sum(int(np.prod(p)) * ss if isinstance(p, tuple) else int(p) for p in parts)
    if size != want:
        raise BTFFormatError(path, "file size", f"{want} bytes for the header's sizes", f"{size} bytes")
    out, off = [], HEADER.size
    for p in parts:
        if isinstance(p, tuple):
            n = int(np.prod(p))
            out.append(np.memmap(path, dtype=SCALARS[ss], mode="r", offset=off, shape=p) if n else
                       np.zeros(p, SCALARS[ss]))
            off += n * ss
        else:
            with open(path, "rb") as f:
                f.seek(off)
                out.append(f.read(int(p)))
            off += int(p)
    return hd, out


def pack_labels(labels: np.ndarray, bits: int) -> bytes:
    """Pack non-negative integers into ``ceil(n * bits / 8)`` bytes, most significant bit first."""
    if bits == 0:
        return b""
    labels = np.asarray(labels, dtype=np.uint64)
    shifts = np.arange(bits - 1, -1, -1, dtype=np.uint64)
    bitarr = ((labels[:, None] >> shifts[None, :]) & np.uint64(1)).astype(np.uint8).ravel()
    return np.packbits(bitarr).tobytes()


def unpack_labels(raw: bytes, n: int, bits: int) -> np.ndarray:
    """Inverse of :func:`pack_labels`."""
    if bits == 0:
        return np.zeros(n, dtype=np.int64)
    bitarr = np.unpackbits(np.frombuffer(raw, dtype=np.uint8))[: n * bits].reshape(n, bits).astype(np.int64)
    return bitarr @ (1 << np.arange(bits - 1, -1, -1, dtype=np.int64))


def template_btf(height: int, width: int, hdr: bool, out_float32: bool, metadata: dict):
    """A zero-memory resampled :class:`~btfcore.container.BTF` to hand to ``BTFWriter`` as template."""
    from btfcore.container import BTF, container_shape

    dtype = np.float32 if out_float32 else np.float16
    data = np.broadcast_to(np.zeros((), dtype), container_shape("resampled", height, width))
    return BTF(data=data, kind="resampled", hdr=hdr, metadata=metadata)


def finish_values(v: np.ndarray, drr: bool, out_float32: bool) -> np.ndarray:
    """Decoder's last step: undo the log, clamp to non-negative radiance, keep float16 finite."""
    if drr:
        from .lowrank import inverse_drr

        v = inverse_drr(v)
    v = np.maximum(v, 0.0)
    if not out_float32:
        v = np.minimum(v, np.finfo(np.float16).max)
    return v
