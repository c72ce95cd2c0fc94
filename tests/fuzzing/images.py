"""Mutators of the BTF image formats: Radiance RGBE (``.hdr``), OpenEXR, PNG and JPEG.

Each format is taken apart into its own structure (RGBE: header lines,
resolution line, run-length scanlines; EXR: typed header attributes, the
chunk offset table, chunks; PNG: chunks with their CRCs, the zlib stream of
the pixels; JPEG: marker segments and the entropy-coded scan), one part is
edited, and the file is put back together, with the CRCs and lengths the
format has repaired so that the decoders behind them are reached.
"""
from __future__ import annotations

import io
import os
import struct
import tempfile
import zlib

import numpy as np

from . import common, values


def robust(fn, rnd, blob: bytes) -> tuple[bytes, str]:
    """``fn(rnd, blob)``, or raw byte mutations where an earlier mutation left no structure to parse."""
    try:
        return fn(rnd, blob)
    except (ValueError, IndexError, KeyError, StopIteration, struct.error, ZeroDivisionError, zlib.error):
        return common.raw_bytes(rnd, blob)


def _smooth(rng, h, w, scale=1.0):
    y, x = np.mgrid[0:h, 0:w]
    base = 0.5 + 0.4 * np.sin(x[..., None] * 0.7 + y[..., None] * 0.3 + np.arange(3))
    return (base * scale * (1 + 0.05 * rng.random((h, w, 3)))).astype(np.float32)


# ================================================================== RGBE
def rgbe_bases() -> list:
    from compressor.readers.rgbe import write_rgbe

    rng = np.random.default_rng(1)
    out = []
    with tempfile.TemporaryDirectory() as d:
        p = os.path.join(d, "b.hdr")
        for name, shape, rle, scale in (("rle-9x3", (3, 9), True, 5.0), ("rle-32x4", (4, 32), True, 1e3),
                                        ("flat-4x2", (2, 4), False, 0.01), ("rle-8x1-dark", (1, 8), True, 1e-20)):
            img = _smooth(rng, *shape, scale)
            img[0, 0] = 0.0  # a black pixel (exponent 0)
            write_rgbe(p, img, rle=rle)
            out.append((name, {"case.hdr": open(p, "rb").read()}))
    blob = out[0][1]["case.hdr"]
    out.append(("rgbe-magic-exposure", {"case.hdr": blob.replace(b"#?RADIANCE\n", b"#?RGBE\nEXPOSURE=1.0\n", 1)}))
    return out


def _rgbe_split(blob: bytes):
    end = blob.find(b"\n\n")
    nl = blob.find(b"\n", end + 2)
    if end < 0 or nl < 0:
        raise ValueError("not an RGBE file")
    return blob[:end].split(b"\n"), blob[end + 2:nl], blob[nl + 1:]


def _rgbe_counts(data: bytes, width: int, height: int) -> list:
    """Positions of every scanline marker and run/literal count byte of new-style RLE rows."""
    out, pos = [], 0
    for _ in range(height):
        if pos >= len(data):
            break
        if not (8 <= width < 32768 and data[pos:pos + 2] == b"\x02\x02"):
            pos += 4 * width
            continue
        out.append(("marker", pos))
        pos += 4
        for _c in range(4):
            x = 0
            while x < width and pos < len(data):
                out.append(("count", pos))
                c = data[pos]
                if c > 128:
                    x, pos = x + c - 128, pos + 2
                else:
                    x, pos = x + max(c, 1), pos + 1 + c
    return out


def rgbe_mutate(rnd, blob: bytes) -> tuple[bytes, str]:
    try:
        lines, res, data = _rgbe_split(blob)
    except ValueError:
        return common.raw_bytes(rnd, blob)
    part = common.weighted(rnd, [("header", 15), ("resolution", 20), ("scanlines", 30), ("pixels", 15),
                                 ("rows", 5), ("raw", 15)])
    if part == "header":
        op = rnd.choice(["magic", "format", "line", "no blank line", "crlf"])
        if op == "magic":
            lines[0] = rnd.choice([b"#?RADIANC", b"#?rgbe", b"", b"#?RADIANCE\r", b"RADIANCE"])
        elif op == "format":
            lines.append(b"FORMAT=" + rnd.choice([b"32-bit_rle_xyze", b"", b"32-bit_rle_rgbe ", b"\xff" * 9]))
        elif op == "line":
            lines.insert(rnd.randint(1, len(lines)), rnd.choice([b"EXPOSURE=nan", b"EXPOSURE=0", b"GAMMA=1e308",
                                                                 b"x" * 70000, b"PRIMARIES=1 2 3"]))
        elif op == "no blank line":
            return b"\n".join(lines) + b"\n" + res + b"\n" + data, "rgbe header: no blank line"
        else:
            return b"\r\n".join(lines) + b"\r\n\r\n" + res + b"\r\n" + data, "rgbe header: CRLF"
        how = f"rgbe header: {op}"
    elif part == "resolution":
        toks = res.split()
        if len(toks) != 4:
            toks = [b"-Y", b"1", b"+X", b"1"]
        op = rnd.choice(["orientation", "height", "width", "tokens"])
        if op == "orientation":
            toks[rnd.choice([0, 2])] = rnd.choice([b"+Y", b"-X", b"+X", b"-Y", b"Y", b"-Z"])
        elif op in ("height", "width"):
            k = 1 if op == "height" else 3
            old = int(toks[k]) if toks[k].isdigit() else 1
            toks[k] = rnd.choice([str(values.uint(rnd, old, 32)).encode(), b"0", b"-3", b"007", b"1e3", b"9" * 40,
                                  b"32767", b"32768", b"65536", str(old + 1).encode(), str(old * 1000).encode()])
        else:
            toks = rnd.choice([toks[:3], toks + [b"1"], toks[::-1], [b"-Y", toks[1] + b"x", b"+X", toks[3]]])
        res = b" ".join(toks)
        how = f"rgbe resolution: {res[:40]!r}"
    elif part == "scanlines":
        toks = res.split()
        try:
            h, w = int(toks[1]), int(toks[3])
            spots = _rgbe_counts(data, w, h)
        except (ValueError, IndexError):
            spots = []
        b = bytearray(data)
        if not spots:
            return common.raw_bytes(rnd, blob)
        kind, pos = rnd.choice(spots)
        if kind == "marker":
            j = pos + rnd.randrange(4)
            b[j] = rnd.choice([0, 1, 2, 0x7F, 0x80, 0xFF, b[j] ^ 1])
        else:
            b[pos] = rnd.choice([0, 1, 2, 127, 128, 129, 130, 200, 255])
        data = bytes(b)
        how = f"rgbe scanline {kind} at {pos}"
    elif part == "pixels":
        b = bytearray(data)
        if b:
            for _ in range(rnd.randint(1, 4)):
                b[rnd.randrange(len(b))] = rnd.choice([0, 1, 128, 136, 200, 254, 255])
        data = bytes(b)
        how = "rgbe pixel bytes"
    elif part == "rows":
        k = rnd.randint(1, max(1, len(data) // 2))
        data = data[k:] + data[:k]
        how = "rgbe rows rotated"
    else:
        return common.raw_bytes(rnd, blob)
    return b"\n".join(lines) + b"\n\n" + res + b"\n" + data, how


def rgbe_load(path) -> dict:
    from compressor.readers.rgbe import read_rgbe

    return {"pixels": (read_rgbe(path), None)}


# ================================================================== OpenEXR
def exr_bases() -> list:
    import OpenEXR

    rng = np.random.default_rng(2)
    out = []
    specs = [("half-zip-16x12", "ZIP_COMPRESSION", np.float16, (12, 16), "RGB", "scanline"),
             ("float-none-5x3", "NO_COMPRESSION", np.float32, (3, 5), "RGB", "scanline"),
             ("half-piz-16x16", "PIZ_COMPRESSION", np.float16, (16, 16), "RGB", "scanline"),
             ("half-rle-8x8", "RLE_COMPRESSION", np.float16, (8, 8), "RGB", "scanline"),
             ("float-pxr24-9x7", "PXR24_COMPRESSION", np.float32, (7, 9), "RGB", "scanline"),
             ("half-b44-8x8", "B44_COMPRESSION", np.float16, (8, 8), "RGB", "scanline"),
             ("half-dwaa-16x16", "DWAA_COMPRESSION", np.float16, (16, 16), "RGB", "scanline"),
             ("float-zips-y-6x4", "ZIPS_COMPRESSION", np.float32, (4, 6), "Y", "scanline"),
             ("half-zip-tiled-20x10", "ZIP_COMPRESSION", np.float16, (10, 20), "RGB", "tiled")]
    with tempfile.TemporaryDirectory() as d:
        p = os.path.join(d, "b.exr")
        for name, comp, dt, shape, chans, kind in specs:
            img = _smooth(rng, *shape, 40.0).astype(dt)
            header = {"compression": getattr(OpenEXR, comp),
                      "type": OpenEXR.tiledimage if kind == "tiled" else OpenEXR.scanlineimage}
            if kind == "tiled":
                tiles = OpenEXR.TileDescription()
                tiles.xSize, tiles.ySize, tiles.mode = 8, 8, OpenEXR.ONE_LEVEL
                header["tiles"] = tiles
            ch = {"RGB": img} if chans == "RGB" else {"Y": img[..., 0].copy()}
            OpenEXR.File(header, ch).write(p)
            out.append((name, {"case.exr": open(p, "rb").read()}))
    return out


_LINES = {0: 1, 1: 1, 2: 1, 3: 16, 4: 32, 5: 16, 6: 32, 7: 32, 8: 32, 9: 256}


def _exr_parse(blob: bytes):
    """``(attributes, header_end, table_start, n_chunks)``; attributes are ``[name, type, start, size]``."""
    if blob[:4] != b"\x76\x2f\x31\x01":
        raise ValueError("not EXR")
    pos, attrs = 8, []
    while blob[pos] != 0:
        e1 = blob.index(b"\0", pos)
        e2 = blob.index(b"\0", e1 + 1)
        size = struct.unpack_from("<i", blob, e2 + 1)[0]
        attrs.append([blob[pos:e1], blob[e1 + 1:e2], e2 + 5, size])
        pos = e2 + 5 + size
        if size < 0 or pos > len(blob):
            raise ValueError("bad attribute")
    table = pos + 1
    info = {a[0]: blob[a[2]:a[2] + a[3]] for a in attrs}
    xmin, ymin, xmax, ymax = struct.unpack("<4i", info[b"dataWindow"])
    comp = info.get(b"compression", b"\0")[0]
    if b"tiles" in info:
        tw, th = struct.unpack_from("<II", info[b"tiles"])
        n = -(-(xmax - xmin + 1) // tw) * -(-(ymax - ymin + 1) // th)
    else:
        n = -(-(ymax - ymin + 1) // _LINES.get(comp, 1))
    return attrs, pos, table, n


def _attr_value(rnd, typ: bytes, raw: bytes) -> bytes:
    """A hostile value of an EXR attribute type."""
    if typ == b"box2i" and len(raw) == 16:
        v = list(struct.unpack("<4i", raw))
        k = rnd.randrange(4)
        v[k] = values.sint(rnd, v[k], 32)
        if rnd.random() < 0.2:
            v = [0, 0, rnd.choice([2 ** 16, 2 ** 20, 2 ** 31 - 1]), rnd.choice([2 ** 16, 2 ** 20, 2 ** 31 - 1])]
        return struct.pack("<4i", *v)
    if typ == b"chlist":
        # name\0, i32 pixel type, u8 pLinear, 3 reserved, i32 xSampling, i32 ySampling; ends with \0
        b = bytearray(raw)
        starts, pos = [], 0
        while pos < len(b) and b[pos] != 0:
            e = b.index(b"\0", pos)
            starts.append(e + 1)
            pos = e + 17
        if not starts:
            return raw
        s = rnd.choice(starts)
        field = rnd.choice([(0, 32), (4, 8), (8, 32), (12, 32)])
        off, bits = field
        if bits == 32:
            old = struct.unpack_from("<i", b, s + off)[0]
            struct.pack_into("<i", b, s + off, values.sint(rnd, old, 32))
        else:
            b[s + off] = values.uint(rnd, b[s + off], 8)
        if rnd.random() < 0.2:  # a channel more (a copy of this one's fields), or the first one dropped
            if rnd.random() < 0.5:
                b = b[:-1] + b"Z\0" + b[s:s + 16] + b"\0"
            else:
                b = b[starts[0] + 16:]
        return bytes(b)
    if typ in (b"compression", b"lineOrder") and raw:
        return bytes([rnd.choice([0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 99, 255])])
    if typ == b"float" and len(raw) == 4:
        return struct.pack("<f", values.real(rnd, struct.unpack("<f", raw)[0], "f32"))
    if typ in (b"v2f", b"v2i") and len(raw) == 8:
        fmt = "<2f" if typ == b"v2f" else "<2i"
        v = list(struct.unpack(fmt, raw))
        v[rnd.randrange(2)] = values.real(rnd, 1.0, "f32") if typ == b"v2f" else values.sint(rnd, 1, 32)
        return struct.pack(fmt, *v)
    if typ == b"tiledesc" and len(raw) == 9:
        tw, th, mode = struct.unpack("<IIB", raw)
        return struct.pack("<IIB", values.uint(rnd, tw, 32), values.uint(rnd, th, 32), rnd.choice([0, 1, 2, 3, 0x10, 255]))
    b = bytearray(raw)
    if b:
        b[rnd.randrange(len(b))] ^= rnd.randint(1, 255)
    return bytes(b)


def exr_mutate(rnd, blob: bytes) -> tuple[bytes, str]:
    try:
        attrs, hend, table, n = _exr_parse(blob)
    except (ValueError, IndexError, KeyError, struct.error, ZeroDivisionError):
        return common.raw_bytes(rnd, blob)
    part = common.weighted(rnd, [("attribute", 35), ("attribute size", 6), ("attribute list", 8), ("version", 5),
                                 ("offsets", 15), ("chunks", 15), ("raw", 12)])
    b = bytearray(blob)
    if part == "attribute":
        name, typ, start, size = rnd.choice(attrs)
        new = _attr_value(rnd, typ, blob[start:start + size])
        b[start - 4:start + size] = struct.pack("<i", len(new)) + new
        return bytes(b), f"exr attribute {name.decode()} ({typ.decode()})"
    if part == "attribute size":
        name, typ, start, size = rnd.choice(attrs)
        struct.pack_into("<i", b, start - 4, values.sint(rnd, size, 32))
        return bytes(b), f"exr attribute {name.decode()} size"
    if part == "attribute list":
        i = rnd.randrange(len(attrs))
        name, typ, start, size = attrs[i]
        whole = blob[start - 4 - len(name) - len(typ) - 2:start + size]
        op = rnd.choice(["drop", "duplicate", "move", "unknown", "huge string"])
        lo, hi = start - 4 - len(name) - len(typ) - 2, start + size
        if op == "drop":
            del b[lo:hi]
        elif op == "duplicate":
            b[hi:hi] = whole
        elif op == "move":
            del b[lo:hi]
            b[8:8] = whole
        elif op == "unknown":
            b[8:8] = b"fuzz\0unknownType\0" + struct.pack("<i", 3) + b"abc"
        else:
            b[8:8] = b"comments\0string\0" + struct.pack("<i", 1 << 20) + b"x" * 16
        return bytes(b), f"exr attribute list: {op} {name.decode()}"
    if part == "version":
        v = struct.unpack_from("<I", b, 4)[0]
        v = rnd.choice([v ^ 0x200, v ^ 0x400, v ^ 0x800, v ^ 0x1000, 1, 3, v | 0xFFFF00, values.uint(rnd, v, 32)])
        struct.pack_into("<I", b, 4, v)
        return bytes(b), f"exr version field {v:#x}"
    if part == "offsets" and n > 0 and table + 8 * n <= len(b):
        k = rnd.randrange(n)
        old = struct.unpack_from("<Q", b, table + 8 * k)[0]
        new = rnd.choice([0, 1, 8, hend, table, len(b), len(b) - 1, 2 ** 63, 2 ** 64 - 1, old + 1, old - 4,
                          struct.unpack_from("<Q", b, table)[0]])
        struct.pack_into("<Q", b, table + 8 * k, new % 2 ** 64)
        if rnd.random() < 0.3:  # reversed chunk order, offsets kept consistent
            offs = list(struct.unpack_from(f"<{n}Q", blob, table))
            struct.pack_into(f"<{n}Q", b, table, *offs[::-1])
        return bytes(b), f"exr offset {k} = {new}"
    if part == "chunks" and n > 0 and table + 8 * n <= len(b):
        offs = struct.unpack_from(f"<{n}Q", blob, table)
        k = rnd.randrange(n)
        o = offs[k]
        if o + 8 > len(b):
            return common.raw_bytes(rnd, blob)
        op = rnd.choice(["y", "size", "payload"])
        tiled = any(a[0] == b"tiles" for a in attrs)
        head = 20 if tiled else 8            # tiles: 4 x i32 coordinates, then the size
        if op == "y":
            struct.pack_into("<i", b, o, values.sint(rnd, struct.unpack_from("<i", b, o)[0], 32))
        elif op == "size":
            s = o + head - 4
            struct.pack_into("<i", b, s, values.sint(rnd, struct.unpack_from("<i", b, s)[0], 32))
        else:
            end = offs[k + 1] if k + 1 < n else len(b)
            for _ in range(rnd.randint(1, 6)):
                j = rnd.randrange(o + head, max(o + head + 1, end))
                if j < len(b):
                    b[j] = rnd.choice([0, 0xFF, b[j] ^ rnd.randint(1, 255)])
        return bytes(b), f"exr chunk {k}: {op}"
    return common.raw_bytes(rnd, blob)


def exr_load(path) -> dict:
    from compressor.readers.ubo2003 import read_image

    return {"pixels": (read_image(path, ".exr"), None)}


# ================================================================== PNG
def png_chunks(blob: bytes) -> list:
    """``[type, data]`` of every chunk (after the signature); raises ValueError on a broken layout."""
    if blob[:8] != b"\x89PNG\r\n\x1a\n":
        raise ValueError("not PNG")
    pos, out = 8, []
    while pos + 12 <= len(blob):
        n, typ = struct.unpack_from(">I4s", blob, pos)
        out.append([typ, bytearray(blob[pos + 8:pos + 8 + n])])
        pos += 12 + n
    return out


def png_join(chunks, crc=True) -> bytes:
    out = [b"\x89PNG\r\n\x1a\n"]
    for typ, data in chunks:
        c = zlib.crc32(typ + bytes(data)) if crc else 0
        out.append(struct.pack(">I4s", len(data), typ) + bytes(data) + struct.pack(">I", c))
    return b"".join(out)


def png_mutate(rnd, blob: bytes) -> tuple[bytes, str]:
    try:
        chunks = png_chunks(blob)
    except (ValueError, struct.error):
        return common.raw_bytes(rnd, blob)
    part = common.weighted(rnd, [("IHDR", 30), ("pixels", 25), ("IDAT bytes", 10), ("chunks", 15), ("raw", 10)])
    crc = rnd.random() < 0.9
    if part == "IHDR":
        ih = next(d for t, d in chunks if t == b"IHDR")
        field = rnd.choice([(0, ">I", "width"), (4, ">I", "height"), (8, "B", "bit depth"), (9, "B", "colour type"),
                            (10, "B", "compression"), (11, "B", "filter"), (12, "B", "interlace")])
        off, fmt, what = field
        old = struct.unpack_from(fmt, ih, off)[0]
        new = values.uint(rnd, old, 8 * struct.calcsize(fmt))
        if what in ("width", "height") and rnd.random() < 0.5:
            new = rnd.choice([0, 1, old + 1, 2 ** 14, 2 ** 16, 2 ** 24, 2 ** 31 - 1, 2 ** 31])
        struct.pack_into(fmt, ih, off, new)
        how = f"png IHDR {what} = {new}"
    elif part == "pixels":
        data = b"".join(bytes(d) for t, d in chunks if t == b"IDAT")
        try:
            raw = bytearray(zlib.decompress(data))
        except zlib.error:
            return common.raw_bytes(rnd, blob)
        op = rnd.choice(["filter byte", "bytes", "cut", "grow", "huge"])
        if op == "filter byte" and raw:
            raw[0] = rnd.choice([0, 1, 2, 3, 4, 5, 255])
        elif op == "bytes" and raw:
            for _ in range(rnd.randint(1, 8)):
                raw[rnd.randrange(len(raw))] = rnd.getrandbits(8)
        elif op == "cut":
            del raw[rnd.randrange(len(raw) + 1):]
        elif op == "grow":
            raw += bytes(rnd.randint(1, 64))
        else:
            raw += bytes(rnd.choice([1 << 20, 1 << 24]))  # a zlib bomb: megabytes from a few kilobytes
        new = zlib.compress(bytes(raw), 9)
        chunks = [c for c in chunks if c[0] != b"IDAT"]
        chunks.insert(next(i for i, c in enumerate(chunks) if c[0] == b"IEND"), [b"IDAT", bytearray(new)])
        how = f"png pixels: {op}"
    elif part == "IDAT bytes":
        d = next(d for t, d in chunks if t == b"IDAT")
        for _ in range(rnd.randint(1, 4)):
            if d:
                d[rnd.randrange(len(d))] ^= rnd.randint(1, 255)
        how = "png IDAT bytes"
    elif part == "chunks":
        op = rnd.choice(["swap", "drop", "duplicate", "unknown critical", "unknown ancillary", "PLTE", "empty IDAT"])
        i = rnd.randrange(len(chunks))
        if op == "swap" and len(chunks) > 1:
            j = rnd.randrange(len(chunks))
            chunks[i], chunks[j] = chunks[j], chunks[i]
        elif op == "drop":
            del chunks[i]
        elif op == "duplicate":
            chunks.insert(i, [chunks[i][0], bytearray(chunks[i][1])])
        elif op == "unknown critical":
            chunks.insert(1, [b"ZZZZ", bytearray(b"abc")])
        elif op == "unknown ancillary":
            chunks.insert(1, [b"zzZz", bytearray(b"abc" * 100)])
        elif op == "PLTE":
            chunks.insert(1, [b"PLTE", bytearray(bytes(range(256)) * 3)[:rnd.choice([0, 3, 768, 769])]])
        else:
            chunks.insert(1, [b"IDAT", bytearray()])
        how = f"png chunks: {op}"
    else:
        return common.raw_bytes(rnd, blob)
    return png_join(chunks, crc), how + ("" if crc else " (CRCs left wrong)")


# ================================================================== JPEG
def jpeg_segments(blob: bytes) -> list:
    """``[marker, payload]`` of the segments before the scan, then ``[0xDA, header + entropy data]``."""
    if blob[:2] != b"\xff\xd8":
        raise ValueError("not JPEG")
    pos, out = 2, []
    while pos + 4 <= len(blob):
        if blob[pos] != 0xFF:
            raise ValueError("marker expected")
        m = blob[pos + 1]
        n = struct.unpack_from(">H", blob, pos + 2)[0]
        if m == 0xDA:
            out.append([m, bytearray(blob[pos + 4:])])    # SOS header, scan data and EOI
            return out
        out.append([m, bytearray(blob[pos + 4:pos + 2 + n])])
        pos += 2 + n
    raise ValueError("no scan")


def jpeg_join(segs) -> bytes:
    out = [b"\xff\xd8"]
    for m, data in segs:
        if m == 0xDA:
            n = 2 + data[0] * 2 + 4 if data else 2     # the SOS header length, the scan follows unframed
            out.append(bytes([0xFF, m]) + struct.pack(">H", n) + bytes(data))
        else:
            out.append(bytes([0xFF, m]) + struct.pack(">H", (len(data) + 2) & 0xFFFF) + bytes(data))
    return b"".join(out)


def jpeg_mutate(rnd, blob: bytes) -> tuple[bytes, str]:
    try:
        segs = jpeg_segments(blob)
    except (ValueError, struct.error):
        return common.raw_bytes(rnd, blob)
    part = common.weighted(rnd, [("SOF", 30), ("tables", 15), ("scan", 20), ("segments", 10), ("raw", 10)])
    if part == "SOF":
        sof = next((d for m, d in segs if m in (0xC0, 0xC1, 0xC2)), None)
        if sof is None or len(sof) < 6:
            return common.raw_bytes(rnd, blob)
        field = rnd.choice([(0, "B", "precision"), (1, ">H", "height"), (3, ">H", "width"), (5, "B", "components"),
                            (7, "B", "sampling"), (8, "B", "quant table")])
        off, fmt, what = field
        if off + struct.calcsize(fmt) > len(sof):
            return common.raw_bytes(rnd, blob)
        old = struct.unpack_from(fmt, sof, off)[0]
        new = values.uint(rnd, old, 8 * struct.calcsize(fmt))
        struct.pack_into(fmt, sof, off, new)
        how = f"jpeg SOF {what} = {new}"
    elif part == "tables":
        tabs = [d for m, d in segs if m in (0xDB, 0xC4, 0xDD)]
        if not tabs:
            return common.raw_bytes(rnd, blob)
        d = rnd.choice(tabs)
        for _ in range(rnd.randint(1, 3)):
            if d:
                d[rnd.randrange(len(d))] = rnd.choice([0, 1, 16, 0x7F, 0xFF, rnd.getrandbits(8)])
        how = "jpeg tables"
    elif part == "scan":
        d = segs[-1][1]
        op = rnd.choice(["header", "data", "cut", "restart", "no EOI"])
        if op == "header" and len(d) > 4:
            d[rnd.randrange(min(len(d), 1 + 2 * d[0] + 3))] = rnd.getrandbits(8)
        elif op == "data" and len(d) > 12:
            for _ in range(rnd.randint(1, 6)):
                d[rnd.randrange(10, len(d))] = rnd.getrandbits(8)
        elif op == "cut":
            del d[rnd.randrange(len(d) + 1):]
        elif op == "restart":
            j = rnd.randrange(len(d) + 1)
            d[j:j] = b"\xff\xd0"
        else:
            del d[-2:]
        how = f"jpeg scan: {op}"
    elif part == "segments":
        op = rnd.choice(["swap", "drop", "duplicate", "length"])
        i = rnd.randrange(len(segs) - 1) if len(segs) > 1 else 0
        if op == "swap" and len(segs) > 2:
            segs[i], segs[i + 1] = segs[i + 1], segs[i]
        elif op == "drop":
            del segs[i]
        elif op == "duplicate":
            segs.insert(i, [segs[i][0], bytearray(segs[i][1])])
        else:
            segs[i][1] = segs[i][1][:-1]
        how = f"jpeg segments: {op}"
    else:
        return common.raw_bytes(rnd, blob)
    return jpeg_join(segs), how


def image_bytes(kind: str, img8: np.ndarray) -> bytes:
    """An 8-bit image as PNG or JPEG bytes (PIL)."""
    from PIL import Image

    buf = io.BytesIO()
    if kind == ".png":
        Image.fromarray(img8).save(buf, format="PNG")
    else:
        Image.fromarray(img8).save(buf, format="JPEG", quality=90)
    return buf.getvalue()
