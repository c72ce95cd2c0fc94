"""Small, valid MLVQ codebooks for the format, size, fuzz and decode tests (no encoder needed).

Index streams are skewed (geometric) so that Huffman coding wins on some of
them and fixed width on others, and the texel indices run in a row, so the
Huffman code of their differences wins there; scales are normalized rows with
some zeros.
"""
from __future__ import annotations

import json
import struct
import zlib

import numpy as np

from btfcore import colour
from btfcore.codebooks import DIMS, MLVQ, Level


def _rows(rng, n, dim, zeros=0.1):
    x = rng.random((n, dim)) * (rng.random((n, dim)) > zeros)
    x[:, 0] += 1e-3  # no all-zero row
    return (x / x.sum(axis=1, keepdims=True)).astype(np.float32)


def _idx(rng, shape, alphabet, skew):
    if skew:
        v = rng.geometric(0.45, size=shape) - 1
        return np.minimum(v, alphabet - 1).astype(np.uint32)
    return rng.integers(0, alphabet, size=shape).astype(np.uint32)


def _texel_idx(rng, N, alphabet, skew):
    """Texel indices in a row, as the encoder writes them (texel after texel, new entries), so the
    difference code (mode 2) wins on that stream; skewed or uniform like the others when not skewed."""
    if not skew:
        return _idx(rng, N, alphabet, skew)
    return ((int(rng.integers(0, alphabet)) + np.arange(N)) % alphabet).astype(np.uint32)


def random_mlvq(seed: int, scheme: int, hdr: bool, height: int = 3, width: int = 4,
                max_entries: int = 9, skew: bool = True) -> MLVQ:
    """A random valid MLVQ: every index in range, scales in [0, 1], finite chroma."""
    rng = np.random.default_rng(seed)
    k = scheme
    size = lambda: int(rng.integers(1, max_entries + 1))  # noqa: E731
    lum_values = _rows(rng, size(), DIMS[1])
    lum, n_child = {}, lum_values.shape[0]
    for lv in range(2, k + 1):
        n = size()
        lum[lv] = Level(_idx(rng, (n, DIMS[lv]), n_child, skew), _rows(rng, n, DIMS[lv]))
        n_child = n
    n_lum = n_child
    model = colour.default_model(hdr)
    # Chroma of random colours: inside the colour model's range, as an encoder's points are.
    chroma_points = colour.rgb_to_lum_chroma(rng.random((size() + 2, 3)).astype(np.float32), model)[1]
    chroma, n_child = {}, chroma_points.shape[0]
    for lv in range(1, k + 1):
        n = size()
        chroma[lv] = Level(_idx(rng, (n, DIMS[lv]), n_child, skew))
        n_child = n
    nM = size()
    M = np.stack([_idx(rng, nM, n_lum, skew), _idx(rng, nM, n_child, skew)], axis=1)
    upper, n_child = {}, nM
    for lv in range(k + 1, 5):
        n = size()
        upper[lv] = Level(_idx(rng, (n, DIMS[lv]), n_child, skew), _rows(rng, n, DIMS[lv]))
        n_child = n
    N = height * width
    ts = (rng.lognormal(0.0, 2.0 if hdr else 0.7, N) * (rng.random(N) > 0.1)).astype(np.float32)
    return MLVQ(scheme=k, hdr=hdr, colour_model=model, height=height, width=width,
                texel_index=_texel_idx(rng, N, n_child, skew), texel_scale=ts, lum_values=lum_values, lum=lum,
                chroma_points=chroma_points, chroma=chroma, M=M, upper=upper,
                metadata={"quality": 0.9, "encoder": "random", "seed": seed})


def extreme_mlvq(scheme: int, hdr: bool, height: int = 2, width: int = 2) -> MLVQ:
    """Codebooks at the edge of every value bound (:func:`btfcore.mlvq_format.check_bounds`).

    Texel scales 2**40, every entry scale and level-1 value 1, chroma points at
    the four corners of the colour model's box; texel ``t`` uses corner ``t % 4``
    and every chain has one entry per corner, so each texel decodes to one
    colour, ``y = 2**40``, at every grid sample.
    """
    from btfcore.mlvq_format import TEXEL_SCALE_MAX

    model = colour.default_model(hdr)
    (a0, a1), (b0, b1) = colour.chroma_range(model)
    corners = np.array([[a0, b0], [a0, b1], [a1, b0], [a1, b1]], dtype=np.float32)
    n, k = len(corners), scheme

    def chain(lv):  # entry e points at child e everywhere
        return np.repeat(np.arange(n, dtype=np.uint32)[:, None], DIMS[lv], axis=1)

    lum = {lv: Level(np.zeros((1, DIMS[lv]), dtype=np.uint32), np.ones((1, DIMS[lv]), dtype=np.float32))
           for lv in range(2, k + 1)}
    N = height * width
    return MLVQ(scheme=k, hdr=hdr, colour_model=model, height=height, width=width,
                texel_index=(np.arange(N) % n).astype(np.uint32),
                texel_scale=np.full(N, TEXEL_SCALE_MAX, dtype=np.float32),
                lum_values=np.ones((1, DIMS[1]), dtype=np.float32), lum=lum, chroma_points=corners,
                chroma={lv: Level(chain(lv)) for lv in range(1, k + 1)},
                M=np.stack([np.zeros(n), np.arange(n)], axis=1).astype(np.uint32),
                upper={lv: Level(chain(lv), np.ones((n, DIMS[lv]), dtype=np.float32)) for lv in range(k + 1, 5)},
                metadata={"encoder": "mlvq_samples.extreme_mlvq"})


def mlvq_arrays(m: MLVQ) -> dict:
    """Every array of ``m`` by a stable name, for equality checks."""
    out = {"texel_index": m.texel_index, "texel_scale": m.texel_scale, "lum_values": m.lum_values,
           "chroma_points": m.chroma_points, "M": m.M}
    for group in ("lum", "chroma", "upper"):
        for lv, L in getattr(m, group).items():
            out[f"{group}{lv}.index"] = L.index
            if L.scale is not None:
                out[f"{group}{lv}.scale"] = L.scale
    return out


def assert_same_mlvq(a: MLVQ, b: MLVQ) -> None:
    """Exact equality of structure, scalars and every array (dtype-insensitive)."""
    for key in ("scheme", "hdr", "colour_model", "height", "width", "metadata"):
        assert getattr(a, key) == getattr(b, key), key
    xa, xb = mlvq_arrays(a), mlvq_arrays(b)
    assert sorted(xa) == sorted(xb)
    for k in xa:
        assert xa[k].shape == xb[k].shape, k
        np.testing.assert_array_equal(xa[k], xb[k], err_msg=k)


# ------------------------------------------------------------------ file surgery (re-signed checksums)
_PREFIX = struct.Struct("<4sHHII")


def split_file(blob: bytes):
    """``(prefix fields, header dict, section bytes)`` of a valid ``.mlvq`` file."""
    magic, version, reserved, hlen, crc = _PREFIX.unpack_from(blob)
    header = json.loads(blob[_PREFIX.size:_PREFIX.size + hlen])
    return (magic, version, reserved), header, blob[_PREFIX.size + hlen:]


def join_file(fields, header: dict, body: bytes) -> bytes:
    """Reassemble a file with a freshly computed header CRC."""
    raw = json.dumps(header, separators=(",", ":")).encode()
    magic, version, reserved = fields
    return _PREFIX.pack(magic, version, reserved, len(raw), zlib.crc32(raw)) + raw + body


def patch_section(blob: bytes, name: str, new: bytes) -> bytes:
    """Replace one section's payload, fixing offsets, sizes and its CRC so only deeper checks can fail."""
    fields, h, body = split_file(blob)
    parts, out = [], []
    for s in h["sections"]:
        parts.append(body[s["offset"]:s["offset"] + s["bytes"]])
    offset = 0
    for s, data in zip(h["sections"], parts):
        if s["name"] == name:
            data = new
        s["offset"], s["bytes"], s["crc32"] = offset, len(data), zlib.crc32(data)
        out.append(data)
        offset += len(data)
    return join_file(fields, h, b"".join(out))


def section_bytes(blob: bytes, name: str) -> bytes:
    _, h, body = split_file(blob)
    s = next(s for s in h["sections"] if s["name"] == name)
    return body[s["offset"]:s["offset"] + s["bytes"]]
