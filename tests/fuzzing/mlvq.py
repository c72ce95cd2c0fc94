"""Mutators of ``.mlvq`` files: header fields, prefix fields, section payloads, stream fields, order.

A file is taken apart into its prefix fields, its JSON header and its section
payloads (:func:`mlvq_samples.split_file`); a mutation edits one of them and
the file is put back together, usually with every checksum, offset and size
re-signed so that the case reaches the parsers behind the CRCs (the way the
1e308 texel quantizer was found).
"""
from __future__ import annotations

import os
import struct
import tempfile
import zlib

import numpy as np

from btfcore import mlvq_format as mf
from mlvq_samples import extreme_mlvq, join_file, random_mlvq, split_file

from . import common, values

EXT = ".mlvq"


def bases() -> list:
    """Valid files: every scheme, LDR and HDR, all four stream modes, the extreme file, one with mip levels."""
    out = []
    with tempfile.TemporaryDirectory() as d:
        p = os.path.join(d, "b.mlvq")
        for scheme in (1, 2, 3, 4):
            for hdr in (False, True):
                for huff in (True, False):
                    h, w = (2, 3) if huff else (1, 2)
                    mf.write_mlvq(p, random_mlvq(40 + 10 * scheme + hdr, scheme, hdr, height=h, width=w,
                                                 max_entries=12), huffman=huff)
                    out.append((f"s{scheme}-{'hdr' if hdr else 'ldr'}-{'huff' if huff else 'fixed'}",
                                {"case.mlvq": open(p, "rb").read()}))
            mf.write_mlvq(p, extreme_mlvq(scheme, scheme % 2 == 0))
            out.append((f"s{scheme}-extreme", {"case.mlvq": open(p, "rb").read()}))
        # one longer file, so that Huffman streams have several sync chunks, and the same context coded
        for context in (False, True):
            mf.write_mlvq(p, random_mlvq(7, 2, False, height=48, width=48, max_entries=40), context=context)
            out.append((f"s2-ldr-48x48{'-context' if context else ''}", {"case.mlvq": open(p, "rb").read()}))
        # format version 2: a file with mip levels (its mip header, quantizer and texel tables)
        mf.write_mlvq(p, _with_mip(random_mlvq(9, 3, False, height=4, width=4, max_entries=12)))
        out.append(("s3-ldr-mip", {"case.mlvq": open(p, "rb").read()}))
    return out


def _with_mip(m):
    """``m`` with every mip level of its size, texels drawn from its own top codebook (a valid version-2 file)."""
    from btfcore import mip

    rng = np.random.default_rng(m.n_texels)
    top = mip.top_codebook_size(m)
    m.mip = [mip.MipLevel(h, w, rng.integers(0, top, h * w).astype(np.uint32),
                          rng.uniform(0.5, 50.0, h * w).astype(np.float32))
             for h, w in mip.level_sizes(m.height, m.width)[1:]]
    return m


# ------------------------------------------------------------------ file parts
class Parts:
    """A ``.mlvq`` file as prefix fields, header dict and section payloads."""

    def __init__(self, blob: bytes):
        self.fields, self.header, body = split_file(blob)
        self.payloads = [bytearray(body[s["offset"]:s["offset"] + s["bytes"]]) for s in self.header["sections"]]
        # A version-2 file's mip sections follow the base sections; carried along and re-signed after them.
        msecs = self.header["mip"]["sections"] if "mip" in self.header else []
        self.mip_payloads = [bytes(body[s["offset"]:s["offset"] + s["bytes"]]) for s in msecs]
        self.resign_sections = True

    def join(self) -> bytes:
        secs = self.header.get("sections")
        if self.resign_sections and isinstance(secs, list):
            offset = 0
            for s, data in zip(secs, self.payloads):
                if isinstance(s, dict):
                    s["offset"], s["bytes"], s["crc32"] = offset, len(data), zlib.crc32(data)
                offset += len(data)
            mip = self.header.get("mip")
            msecs = mip.get("sections") if isinstance(mip, dict) else None
            if isinstance(msecs, list):
                for s, data in zip(msecs, self.mip_payloads):
                    if isinstance(s, dict):
                        s["offset"], s["bytes"], s["crc32"] = offset, len(data), zlib.crc32(data)
                    offset += len(data)
        body = b"".join(bytes(p) for p in self.payloads) + b"".join(self.mip_payloads)
        return join_file(self.fields, self.header, body)


# ------------------------------------------------------------------ mutators on parts
def header_leaf(rnd, p: Parts) -> str:
    path, new = common.edit_leaf(rnd, p.header)
    # Re-signing the sections would undo an edit of an offset, a size or a CRC: let those stand.
    if len(path) >= 3 and path[0] == "sections" and path[-1] in ("offset", "bytes", "crc32"):
        p.resign_sections = False
    return f"header {'.'.join(map(str, path))} = {repr(new)[:60]}"


def header_key(rnd, p: Parts) -> str:
    return "header " + (common.edit_key(rnd, p.header) if rnd.random() < 0.9 else common.shuffle_keys(rnd, p.header))


def section_bytes(rnd, p: Parts) -> str:
    i = rnd.randrange(len(p.payloads))
    sec = p.payloads[i]
    name = p.header["sections"][i]["name"]
    op = rnd.choice(["flip", "set", "cut", "grow", "zero", "ones", "random"])
    if op == "flip" and sec:
        for _ in range(rnd.randint(1, 4)):
            sec[rnd.randrange(len(sec))] ^= rnd.randint(1, 255)
    elif op == "set" and sec:
        sec[rnd.randrange(len(sec))] = rnd.choice([0, 1, 0x7F, 0x80, 0xFE, 0xFF])
    elif op == "cut":
        del sec[rnd.randrange(len(sec) + 1):]
    elif op == "grow":
        sec += bytes(rnd.getrandbits(8) for _ in range(rnd.randint(1, 16)))
    elif op in ("zero", "ones"):
        a = rnd.randrange(len(sec) + 1)
        b = min(len(sec), a + rnd.randint(1, 64))
        sec[a:b] = (b"\0" if op == "zero" else b"\xff") * (b - a)
    else:
        sec[:] = bytes(rnd.getrandbits(8) for _ in range(len(sec)))
    if rnd.random() < 0.15:
        p.resign_sections = False   # sizes kept, CRC left wrong
    return f"section {name}: {op}"


#: Typed fields of a Huffman stream payload (mode 1 and 2): offset, struct format.
_STREAM_FIELDS = {"mode": (0, "B"), "max_len": (1, "B"), "tree_mode": (2, "B"), "reserved": (3, "H"),
                  "sync": (5, "I"), "tree_bytes": (9, "I")}
#: Typed fields of a context-coded stream payload (mode 3, btfcore/context_coding.py).
_CONTEXT_FIELDS = {"mode": (0, "B"), "model": (1, "B"), "reserved": (2, "H"), "crc32": (4, "I"), "n_words": (8, "I")}


def stream_field(rnd, p: Parts) -> str:
    idx = [i for i, s in enumerate(p.header["sections"]) if s.get("encoding") == "index"]
    i = rnd.choice(idx)
    sec = p.payloads[i]
    name = p.header["sections"][i]["name"]
    if sec[0] == 0 or len(sec) < 13 or rnd.random() < 0.15:
        sec[0] = values.uint(rnd, sec[0], 8) % 5 if rnd.random() < 0.8 else values.uint(rnd, sec[0], 8)
        return f"section {name}: mode byte = {sec[0]}"
    if sec[0] == 3:  # context coded: its fields, or a word of the range code
        if rnd.random() < 0.4 and len(sec) >= 16:
            j = rnd.randrange(12, len(sec) - 3)
            struct.pack_into("<I", sec, j, values.uint(rnd, struct.unpack_from("<I", sec, j)[0], 32))
            return f"section {name}: context code u32 at byte {j}"
        field = rnd.choice(sorted(_CONTEXT_FIELDS))
        off, fmt = _CONTEXT_FIELDS[field]
        new = values.uint(rnd, struct.unpack_from("<" + fmt, sec, off)[0], struct.calcsize(fmt) * 8)
        struct.pack_into("<" + fmt, sec, off, new)
        return f"section {name}: context {field} = {new}"
    if rnd.random() < 0.3:  # a chunk offset or a tree byte after the fixed fields
        j = rnd.randrange(13, len(sec) - 3)
        old = struct.unpack_from("<I", sec, j)[0]
        struct.pack_into("<I", sec, j, values.uint(rnd, old, 32))
        return f"section {name}: u32 at byte {j}"
    field = rnd.choice(sorted(_STREAM_FIELDS))
    off, fmt = _STREAM_FIELDS[field]
    old = struct.unpack_from("<" + fmt, sec, off)[0]
    new = values.uint(rnd, old, struct.calcsize(fmt) * 8)
    struct.pack_into("<" + fmt, sec, off, new)
    return f"section {name}: {field} = {new}"


def stored_values(rnd, p: Parts) -> str:
    """Codes at their extremes, chroma points at hostile float16 values (checksums re-signed)."""
    idx = [i for i, s in enumerate(p.header["sections"]) if s.get("encoding") in ("codes", "float16")]
    i = rnd.choice(idx)
    s, sec = p.header["sections"][i], p.payloads[i]
    if s["encoding"] == "float16":
        a = np.frombuffer(bytes(sec), dtype="<f2").copy()
        if a.size:
            k = rnd.randrange(a.size)
            a[k] = np.float16(values.real(rnd, float(a[k]), "f16"))
        sec[:] = a.astype("<f2").tobytes()
        return f"section {s['name']}: float16 value"
    wide = p.header.get("hdr") is True
    a = np.frombuffer(bytes(sec), dtype="<u2" if wide else "u1").copy()
    if a.size:
        top = 65535 if wide else 255
        if rnd.random() < 0.5:
            a[:] = rnd.choice([0, 1, top])
        else:
            a[rnd.randrange(a.size)] = rnd.choice([0, 1, top, top - 1])
    sec[:] = a.tobytes()
    return f"section {s['name']}: codes"


def reorder(rnd, p: Parts) -> str:
    n = len(p.payloads)
    i, j = rnd.sample(range(n), 2)
    secs = p.header["sections"]
    op = rnd.choice(["swap", "swap payloads", "rotate", "drop", "duplicate"])
    if op == "swap":
        secs[i], secs[j] = secs[j], secs[i]
        p.payloads[i], p.payloads[j] = p.payloads[j], p.payloads[i]
    elif op == "swap payloads":
        p.payloads[i], p.payloads[j] = p.payloads[j], p.payloads[i]
    elif op == "rotate":
        secs.append(secs.pop(0))
        p.payloads.append(p.payloads.pop(0))
    elif op == "drop":
        del secs[i], p.payloads[i]
    else:
        secs.insert(i, dict(secs[i]))
        p.payloads.insert(i, bytearray(p.payloads[i]))
    return f"sections: {op} {i}, {j}"


PART_MUTATORS = [(header_leaf, 30), (header_key, 6), (section_bytes, 18), (stream_field, 12),
                 (stored_values, 10), (reorder, 6)]


FILE_MUTATORS = [(common.prefix_field, 5), (common.header_text, 6), (common.raw_bytes, 7)]


def mutate(rnd, base: str, files: dict) -> tuple[dict, str]:
    """One case: one to three mutations of one valid file."""
    blob, how = common.mutate_parts(rnd, files["case.mlvq"], Parts, PART_MUTATORS, FILE_MUTATORS)
    return {"case.mlvq": blob}, how


def load(path) -> dict:
    """Read with :func:`read_mlvq` and decode with the numpy decoder: ``{what: (values, bound)}``.

    Every texel of a small file is decoded (four of a larger one); the bound is
    the one docs/format.md states for every decoded RGB value.
    """
    from btfcore import codebooks as cbk
    from btfcore import colour

    m = mf.read_mlvq(path)
    n = m.n_texels
    texels = np.arange(n) if n <= 8 else np.array([0, n // 3, 2 * n // 3, n - 1])
    rgb = cbk.decode_texels(m, texels)
    bound = colour.rgb_gain_bound(m.colour_model) * mf.TEXEL_SCALE_MAX * mf.ENTRY_MAX ** 4
    return {"decoded RGB": (rgb, bound)}
