"""Mutators of ``.btfc`` containers: header fields (re-signed), prefix, padding, data values, order.

The container has no checksum over its data, so hostile values there (NaN,
Inf, float32 beyond float16, negatives) reach the reader as they are; the
header is re-signed after an edit so the case gets past the header CRC.
"""
from __future__ import annotations

import json
import os
import tempfile
import zlib

import numpy as np

from btfcore import container

from . import common, values

EXT = ".btfc"
ALIGN = 64


def bases() -> list:
    rng = np.random.default_rng(18)
    specs = [
        ("measured-f16", container.BTF(data=(rng.random((2, 2, 3, 2, 3)) * 2).astype(np.float16), kind="measured",
                                       views=rng.random((3, 2)), lights=rng.random((2, 2)), metadata={"m": 1})),
        ("measured-f32-hdr", container.BTF(data=(rng.random((1, 3, 2, 3, 3)) * 1e3).astype(np.float32),
                                           kind="measured", hdr=True, views=rng.random((2, 2)),
                                           lights=rng.random((3, 2)))),
        ("resampled-f16", container.BTF(data=rng.random((1, 1, 16, 7, 11, 11, 3)).astype(np.float16),
                                        kind="resampled", metadata={"resampling": "x"})),
        ("resampled-f32", container.BTF(data=rng.random((1, 1, 16, 7, 11, 11, 3)).astype(np.float32),
                                        kind="resampled", hdr=True)),
    ]
    out = []
    with tempfile.TemporaryDirectory() as d:
        p = os.path.join(d, "b.btfc")
        for name, btf in specs:
            container.save_btf(p, btf)
            out.append((name, {"case.btfc": open(p, "rb").read()}))
    return out


class Parts:
    """Prefix fields, header dict and data bytes (the padding is redone on joining)."""

    def __init__(self, blob: bytes):
        magic, version, reserved, hlen, _ = common.PREFIX.unpack_from(blob)
        self.fields = (magic, version, reserved)
        self.header = json.loads(blob[16:16 + hlen])
        start = 16 + hlen
        start += (-start) % ALIGN
        self.data = bytearray(blob[start:])
        self.pad = 0

    def join(self) -> bytes:
        raw = json.dumps(self.header, separators=(",", ":")).encode()
        head = common.PREFIX.pack(*self.fields, len(raw), zlib.crc32(raw)) + raw
        return head + b"\0" * ((-len(head)) % ALIGN + self.pad) + bytes(self.data)


def header_leaf(rnd, p: Parts) -> str:
    path, new = common.edit_leaf(rnd, p.header)
    return f"header {'.'.join(map(str, path))} = {repr(new)[:60]}"


def header_key(rnd, p: Parts) -> str:
    return "header " + (common.edit_key(rnd, p.header) if rnd.random() < 0.8 else common.shuffle_keys(rnd, p.header))


def shape_claim(rnd, p: Parts) -> str:
    """A shape that claims far more (or less) data than the file holds, up to 2**40 texels."""
    shape = p.header.get("shape")
    if not isinstance(shape, list) or not shape:
        return "shape: not a list"
    i = rnd.randrange(len(shape))
    # (an earlier mutation may have left a string or a list there: a number is put back first)
    num = [v if isinstance(v, int) and not isinstance(v, bool) else 1 for v in shape]
    shape[i] = rnd.choice([0, 2, 2 ** 20, 2 ** 31, 2 ** 32, 2 ** 40, 2 ** 62, 2 ** 63, 2 ** 64 + 1,
                           num[i] + 1, num[i] * 2])
    if rnd.random() < 0.3 and len(shape) > 1:  # two factors whose product overflows int64 (test04 of
        # tests/test_fuzz_regressions.py has one that wraps to exactly the true size)
        shape[0], shape[1] = 2 ** 32 * num[0], 2 ** 32 * num[1]
    return f"header shape = {shape}"


def data_values(rnd, p: Parts) -> str:
    dt = np.dtype("<f2") if p.header.get("dtype") == "float16" else np.dtype("<f4")
    n = len(p.data) // dt.itemsize
    if not n:
        return "data: empty"
    a = np.frombuffer(bytes(p.data[:n * dt.itemsize]), dtype=dt).copy()
    op = rnd.choice(["one", "many", "all"])
    kind = "f16" if dt.itemsize == 2 else "f32"
    if op == "one":
        k = rnd.randrange(n)
        a[k] = values.real(rnd, float(a[k]), kind)
    elif op == "many":
        for _ in range(rnd.randint(2, 20)):
            a[rnd.randrange(n)] = values.real(rnd, 1.0, kind)
    else:
        a[:] = values.real(rnd, 1.0, kind)
    p.data[:n * dt.itemsize] = a.tobytes()
    return f"data values: {op}"


def layout(rnd, p: Parts) -> str:
    op = rnd.choice(["padding", "swap views and lights", "data first"])
    if op == "padding":
        p.pad = rnd.choice([1, 8, 63, 64, -1])
        if p.pad < 0:
            p.pad = 0
            del p.data[:1]
    elif op == "swap views and lights":
        if "views" in p.header and "lights" in p.header:
            p.header["views"], p.header["lights"] = p.header["lights"], p.header["views"]
    else:
        p.data[:0] = json.dumps(p.header).encode()
    return f"layout: {op}"


PART_MUTATORS = [(header_leaf, 30), (header_key, 6), (shape_claim, 8), (data_values, 18), (layout, 5)]
FILE_MUTATORS = [(common.prefix_field, 5), (lambda rnd, b: common.header_text(rnd, b, ALIGN), 6),
                 (common.raw_bytes, 7)]


def mutate(rnd, base: str, files: dict) -> tuple[dict, str]:
    blob, how = common.mutate_parts(rnd, files["case.btfc"], Parts, PART_MUTATORS, FILE_MUTATORS)
    return {"case.btfc": blob}, how


def load(path) -> dict:
    """Open the container and read every value through :func:`btfcore.container.check_data`."""
    btf = container.open_btf(path)
    container.check_data(btf)
    return {"data": (np.asarray(btf.data), None)}
