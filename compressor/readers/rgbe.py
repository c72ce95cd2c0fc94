"""Radiance RGBE (``.hdr``) images, as the ATRIUM BTF database stores them.

Neither Pillow nor our other dependencies decode RGBE, and the format is
small: a text header ending in an empty line, a resolution line
(``-Y H +X W``, rows top to bottom), then one scanline per row, either flat
(4 bytes per pixel) or "new" run-length encoded (``2 2 hi lo`` then each of
the four byte planes as runs).  A pixel ``(r, g, b, e)`` with ``e > 0`` is
``(c + 0.5) * 2**(e - 136)`` per channel (Radiance's ``colr_color``), black
for ``e == 0``.
"""
from __future__ import annotations

import os

import numpy as np

from btfcore.errors import BTFFormatError

_MAGICS = (b"#?RADIANCE", b"#?RGBE")
#: Largest image side we accept; a corrupt resolution line must not allocate gigabytes.
MAX_SIDE = 1 << 15


def _rle_row(buf: bytes, pos: int, width: int, path) -> tuple[np.ndarray, int]:
    """Decode one new-style RLE scanline starting after its 4-byte marker."""
    planes = np.empty((4, width), dtype=np.uint8)
    n = len(buf)
    for c in range(4):
        x = 0
        while x < width:
            if pos >= n:
                raise BTFFormatError(path, "scanline", "more run-length data", "end of file")
            count = buf[pos]
            pos += 1
            if count > 128:
                count -= 128
                if x + count > width or pos >= n:
                    raise BTFFormatError(path, "scanline", f"a run within {width} pixels", f"run of {count} at {x}")
                planes[c, x:x + count] = buf[pos]
                pos += 1
            else:
                if count == 0 or x + count > width or pos + count > n:
                    raise BTFFormatError(path, "scanline", f"a literal within {width} pixels",
                                         f"literal of {count} at {x}")
                planes[c, x:x + count] = np.frombuffer(buf, np.uint8, count, pos)
                pos += count
            x += count
    return planes.T, pos


def read_rgbe(path) -> np.ndarray:
    """Read a Radiance ``.hdr`` file as linear float32 RGB ``(H, W, 3)``, rows top first.

    Raises
    ------
    BTFFormatError
        Not an RGBE file, an unsupported orientation or format, or truncated data.
    """
    path = os.fspath(path)
    with open(path, "rb") as f:
        buf = f.read()
    if not buf.startswith(_MAGICS):
        raise BTFFormatError(path, "signature", "#?RADIANCE or #?RGBE", repr(buf[:10]))
    end = buf.find(b"\n\n")
    if end < 0:
        raise BTFFormatError(path, "header", "a header ending in an empty line", "no empty line")
    for line in buf[:end].split(b"\n")[1:]:
        if line.startswith(b"FORMAT=") and line.strip() != b"FORMAT=32-bit_rle_rgbe":
            raise BTFFormatError(path, "FORMAT", "32-bit_rle_rgbe", line[7:].decode(errors="replace"))
    nl = buf.find(b"\n", end + 2)
    if nl < 0:
        raise BTFFormatError(path, "resolution", "a line '-Y H +X W'", "end of file")
    parts = buf[end + 2:nl].split()
    if len(parts) != 4 or parts[0] != b"-Y" or parts[2] != b"+X" or not (parts[1].isdigit() and parts[3].isdigit()):
        raise BTFFormatError(path, "resolution", "'-Y H +X W'", repr(buf[end + 2:nl][:40]))
    height, width = int(parts[1]), int(parts[3])
    if not (0 < height <= MAX_SIDE and 0 < width <= MAX_SIDE):
        raise BTFFormatError(path, "resolution", f"sides in 1..{MAX_SIDE}", f"{width} x {height}")
    pos = nl + 1
    n = len(buf)
    # The fewest bytes a row can take: 4 a pixel flat; new-style RLE, a 4-byte marker and, for each
    # of the 4 planes, one 2-byte run per 127 pixels.  Checked before the image is allocated.
    row = 4 * width
    if 8 <= width < 32768:
        row = min(row, 4 + 4 * 2 * -(-width // 127))
    if n - pos < height * row:
        raise BTFFormatError(path, "pixel data", f"at least {height * row} bytes for {height} rows of {width} pixels",
                             f"{n - pos} bytes")
    out = np.empty((height, width, 4), dtype=np.uint8)
    for y in range(height):
        if 8 <= width < 32768 and buf[pos:pos + 2] == b"\x02\x02" and pos + 4 <= n \
                and (buf[pos + 2] << 8 | buf[pos + 3]) == width:
            out[y], pos = _rle_row(buf, pos + 4, width, path)
        else:
            if pos + 4 * width > n:
                raise BTFFormatError(path, "pixel data", f"{4 * width} bytes for row {y}", "end of file")
            out[y] = np.frombuffer(buf, np.uint8, 4 * width, pos).reshape(width, 4)
            pos += 4 * width
    e = out[..., 3].astype(np.int32)
    scale = np.where(e > 0, np.ldexp(np.float32(1.0), e - 136), 0.0).astype(np.float32)
    return ((out[..., :3].astype(np.float32) + 0.5) * scale[..., None]).astype(np.float32)


def write_rgbe(path, rgb: np.ndarray, *, rle: bool = True) -> None:
    """Write linear RGB ``(H, W, 3)`` as a Radiance ``.hdr`` file (used by tests and tools).

    ``rle`` selects new-style run-length scanlines (what Radiance writes for
    widths 8..32767); otherwise the rows are flat.  Written atomically.
    """
    from btfcore.atomic import atomic_open

    rgb = np.asarray(rgb, dtype=np.float64)
    height, width = rgb.shape[:2]
    peak = rgb.max(axis=-1)
    mant, exp = np.frexp(peak)
    ok = peak > 1e-32
    # Truncating (Radiance's setcolr) so that the +0.5 of the decoder centres the bin.
    m = np.where(ok[..., None], np.floor(rgb * (256.0 / np.where(ok, peak, 1.0))[..., None]
                                         * mant[..., None]), 0)
    pix = np.zeros((height, width, 4), dtype=np.uint8)
    pix[..., :3] = np.clip(m, 0, 255)
    pix[..., 3] = np.where(ok, exp + 128, 0)
    chunks = [b"#?RADIANCE\nFORMAT=32-bit_rle_rgbe\n\n", f"-Y {height} +X {width}\n".encode()]
    for y in range(height):
        if rle and 8 <= width < 32768:
            chunks.append(bytes([2, 2, width >> 8, width & 255]))
            for c in range(4):
                row = pix[y, :, c]
                x = 0
                while x < width:
                    run = 1
                    while x + run < width and run < 127 and row[x + run] == row[x]:
                        run += 1
                    if run >= 3:
                        chunks.append(bytes([128 + run, row[x]]))
                        x += run
                    else:
                        lit = min(128, width - x)
                        chunks.append(bytes([lit]) + row[x:x + lit].tobytes())
                        x += lit
        else:
            chunks.append(pix[y].tobytes())
    with atomic_open(path) as f:
        f.write(b"".join(chunks))
