"""The ``.mlvq`` file: quantized MLVQ codebooks, one checksummed section per stream.

Layout (little-endian; the full specification is ``docs/format.md``)::

    offset 0   char[4]  magic b"MLVQ"
           4   u16      version (1)
           6   u16      reserved (0)
           8   u32      header length in bytes (n)
          12   u32      CRC-32 of the header bytes
          16   n bytes  UTF-8 JSON header (self-describing, lists every section)
          16+n          sections, back to back, in the order the header lists them

Every section carries its own CRC-32 in the header.  The reader needs no
OpenCL and validates everything before it hands an :class:`MLVQ` to anyone:
sizes against the header before allocating, checksums, every index against
its child codebook, quantizer ranges, finite chroma points.

What is stored how (the lossy parts are applied by :func:`quantize_mlvq`, so
an encoder that calls it sees exactly what a reader will see):

* index streams: fixed width at ``index_bits(child codebook)``, canonical
  Huffman of the indices or of their differences (:mod:`btfcore.huffman`), or
  an adaptive range code of tokens predicted from the neighbours and the
  parent (:mod:`btfcore.context_coding`), whichever is smallest;
* scales of levels 2-4 and of the upper levels, and the level-1 luminance
  values (also conditional probabilities in [0, 1]): log-quantized codes of
  :func:`btfcore.quantize.entry_quantizer` (8 bits LDR, 16 bits HDR);
* texel scales: codes of :func:`btfcore.quantize.texel_quantizer`;
* chroma points: IEEE float16 (the chroma of both colour models is bounded,
  and float16 keeps about three significant digits).
"""
from __future__ import annotations

import json
import math
import os
import zlib
from dataclasses import replace

import numpy as np

from . import colour
from . import context_coding as cc
from . import huffman as hc
from . import mip
from . import parameterization as param
from .atomic import atomic_open
from .codebooks import DIMS, SCHEMES, MLVQ, Level
from .container import GRID_NAME
from .errors import BTFFormatError
from .prefix import PREFIX, pack_prefix, read_prefix
from .quantize import LogQuantizer, entry_quantizer, index_bits, scale_bits, texel_quantizer

MAGIC = b"MLVQ"
VERSION = 1
#: Version of files with a mip section (version 1 plus the optional block of :func:`_mip_header`).
MIP_VERSION = 2
#: Versions this reader understands.
VERSIONS = (VERSION, MIP_VERSION)
#: Largest header accepted, so a corrupt length cannot make the reader allocate gigabytes.
MAX_HEADER = 16 << 20
#: Section encodings.
INDEX, CODES, FLOAT16 = "index", "codes", "float16"
#: Index stream modes as the header names them (informative; the payload's mode byte decides).
MODE_NAMES = {**hc.MODE_NAMES, cc.MODE: "context"}
_F16_MAX = float(np.finfo(np.float16).max)


# ------------------------------------------------------------------ section list
def _section_specs(scheme: int, sizes: dict, height: int, width: int) -> list:
    """The sections a file of this shape holds, in file order.

    Each spec is ``(name, encoding, count, alphabet)``; ``alphabet`` is the
    child codebook's size for index streams and ``None`` otherwise.  Derived
    from the scheme and the codebook sizes alone, so the reader can check the
    header's section list against it.
    """
    k = scheme
    top = "M" if k == 4 else "U4"
    specs = [("texels.index", INDEX, height * width, sizes[top]),
             ("texels.scale", CODES, height * width, None)]
    for lv in range(4, k, -1):
        child = "M" if lv == k + 1 else f"U{lv - 1}"
        n = sizes[f"U{lv}"] * DIMS[lv]
        specs += [(f"U{lv}.index", INDEX, n, sizes[child]), (f"U{lv}.scale", CODES, n, None)]
    specs += [("M.lum", INDEX, sizes["M"], sizes["P1"] if k == 1 else sizes[f"P{k}"]),
              ("M.chroma", INDEX, sizes["M"], sizes[f"C{k}"])]
    for lv in range(k, 1, -1):
        n = sizes[f"P{lv}"] * DIMS[lv]
        specs += [(f"P{lv}.index", INDEX, n, sizes[f"P{lv - 1}"]), (f"P{lv}.scale", CODES, n, None)]
    specs.append(("P1.values", CODES, sizes["P1"] * DIMS[1], None))
    for lv in range(k, 0, -1):
        specs.append((f"C{lv}.index", INDEX, sizes[f"C{lv}"] * DIMS[lv], sizes[f"C{lv - 1}"]))
    specs.append(("C0.points", FLOAT16, sizes["C0"] * 2, None))
    return specs


def stream_layout(name: str, scheme: int, width: int) -> tuple:
    """``(dims, parent)`` of an index stream: indices per row, and the stream that indexes its rows.

    The texel stream is the ``H x W`` grid (no parent); a codebook's stream has
    one row per entry of ``dims`` children and is indexed by the stream one
    level up (which the file holds before it).  Mode 3 predicts from these
    neighbours (:mod:`btfcore.context_coding`).

    Examples
    --------
    >>> stream_layout("texels.index", 4, 64), stream_layout("M.lum", 2, 64), stream_layout("C2.index", 2, 64)
    ((64, None), (1, 'U3.index'), (11, 'M.chroma'))
    """
    if name == "texels.index":
        return int(width), None
    top = "texels.index" if scheme == 4 else f"U{scheme + 1}.index"
    if name in ("M.lum", "M.chroma"):
        return 1, top
    kind, lv = name[0], int(name[1])
    if kind == "U":
        return DIMS[lv], "texels.index" if lv == 4 else f"U{lv + 1}.index"
    up = {"P": "M.lum", "C": "M.chroma"}[kind] if lv == scheme else f"{kind}{lv + 1}.index"
    return DIMS[lv], up


def stream_siblings(name: str, scheme: int, width: int, streams: dict, count: int):
    """``(dims, siblings)`` of index stream ``name`` of ``count`` indices (``streams``: its parent, flat, by name).

    ``siblings`` is :func:`btfcore.context_coding.sibling_rows`, ``None`` for the texel stream.
    """
    dims, parent = stream_layout(name, scheme, width)
    if parent is None:
        return dims, None
    pdims, _ = stream_layout(parent, scheme, width)
    return dims, cc.sibling_rows(streams[parent], pdims, count // dims)


def codebook_names(scheme: int) -> list:
    """Names of the codebooks a file of ``scheme`` holds (``P1..Pk``, ``C0..Ck``, ``M``, ``U(k+1)..U4``)."""
    return ([f"P{lv}" for lv in range(1, scheme + 1)] + [f"C{lv}" for lv in range(0, scheme + 1)]
            + ["M"] + [f"U{lv}" for lv in range(scheme + 1, 5)])


def _streams(m: MLVQ) -> dict:
    """Every stream of ``m`` as a flat array, by section name."""
    s = {"texels.index": m.texel_index, "texels.scale": m.texel_scale,
         "M.lum": m.M[:, 0], "M.chroma": m.M[:, 1], "P1.values": m.lum_values,
         "C0.points": m.chroma_points}
    for lv, L in m.upper.items():
        s[f"U{lv}.index"], s[f"U{lv}.scale"] = L.index, L.scale
    for lv, L in m.lum.items():
        s[f"P{lv}.index"], s[f"P{lv}.scale"] = L.index, L.scale
    for lv, L in m.chroma.items():
        s[f"C{lv}.index"] = L.index
    return {k: np.asarray(v).ravel() for k, v in s.items()}


def index_streams(m: MLVQ) -> dict:
    """The index streams of ``m`` as ``{name: (values, alphabet)}`` (what Huffman coding applies to)."""
    m.validate()
    streams = _streams(m)
    specs = _section_specs(m.scheme, m.codebook_sizes(), m.height, m.width)
    return {name: (streams[name], alphabet) for name, enc, _, alphabet in specs if enc == INDEX}


# ------------------------------------------------------------------ quantization
def check_shapes(m: MLVQ) -> None:
    """Shapes :meth:`MLVQ.validate` leaves out: scales beside their indices, level-1 values, chroma points.

    Raises
    ------
    ValueError
        Naming the array.
    """
    for group in ("lum", "upper"):
        for lv, L in getattr(m, group).items():
            if L.scale is None or np.shape(L.scale) != np.shape(L.index):
                raise ValueError(f"MLVQ.{group}[{lv}].scale: expected shape {np.shape(L.index)}, "
                                 f"found {None if L.scale is None else np.shape(L.scale)}")
    if np.ndim(m.lum_values) != 2 or np.shape(m.lum_values)[1] != DIMS[1]:
        raise ValueError(f"MLVQ.lum_values: expected shape (n, {DIMS[1]}), found {np.shape(m.lum_values)}")
    if np.ndim(m.chroma_points) != 2 or np.shape(m.chroma_points)[1] != 2:
        raise ValueError(f"MLVQ.chroma_points: expected shape (n, 2), found {np.shape(m.chroma_points)}")
    if np.shape(m.texel_scale) != (m.n_texels,):
        raise ValueError(f"MLVQ.texel_scale: expected {m.n_texels} values, found shape {np.shape(m.texel_scale)}")


def _check_values(m: MLVQ) -> None:
    """Refuse NaN, Inf or negative scales and values before they are quantized (garbage codes)."""
    check_shapes(m)
    arrays = {"texel_scale": m.texel_scale, "lum_values": m.lum_values, "chroma_points": m.chroma_points}
    arrays.update({f"P{lv}.scale": L.scale for lv, L in m.lum.items()})
    arrays.update({f"U{lv}.scale": L.scale for lv, L in m.upper.items()})
    for name, a in arrays.items():
        a = np.asarray(a)
        if a.size and not np.all(np.isfinite(a)):
            raise ValueError(f"MLVQ.{name}: expected finite values, found NaN or Inf")
        if name != "chroma_points" and a.size and float(a.min()) < 0:
            raise ValueError(f"MLVQ.{name}: expected non-negative values, found {float(a.min())}")


def quantizers(m: MLVQ) -> dict:
    """The entry and texel quantizers a file of ``m`` uses."""
    return {"entry": entry_quantizer(m.hdr), "texel": texel_quantizer(m.texel_scale, m.hdr)}


def quantize_mlvq(m: MLVQ) -> MLVQ:
    """``m`` as a reader of its ``.mlvq`` file will see it.

    Scales and level-1 values go through their log quantizers, chroma points
    through float16; indices are unchanged.  ``read_mlvq(p)`` equals
    ``quantize_mlvq(m)`` after ``write_mlvq(p, m)``, array for array, and
    quantizing twice changes nothing, so an encoder can build its
    reconstruction caches from the quantized codebooks.

    Parameters
    ----------
    m : MLVQ

    Returns
    -------
    MLVQ
        A new object; ``m`` is not modified.

    Raises
    ------
    ValueError
        A scale or value that is NaN, infinite or negative.
    """
    _check_values(m)
    q = quantizers(m)
    e = q["entry"]
    f16 = np.clip(np.asarray(m.chroma_points, dtype=np.float32), -_F16_MAX, _F16_MAX).astype(np.float16)
    return replace(
        m,
        texel_scale=q["texel"].roundtrip(m.texel_scale),
        lum_values=e.roundtrip(m.lum_values),
        lum={lv: Level(L.index.astype(np.uint32), e.roundtrip(L.scale)) for lv, L in m.lum.items()},
        upper={lv: Level(L.index.astype(np.uint32), e.roundtrip(L.scale)) for lv, L in m.upper.items()},
        chroma={lv: Level(L.index.astype(np.uint32)) for lv, L in m.chroma.items()},
        chroma_points=f16.astype(np.float32),
        texel_index=np.asarray(m.texel_index, dtype=np.uint32),
        M=np.asarray(m.M, dtype=np.uint32),
        metadata=dict(m.metadata),
        mip=_quantize_mip(m),
    )


def _json_default(x):
    """numpy scalars and arrays in an encoder's metadata, as plain JSON values."""
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, os.PathLike):
        return os.fspath(x)
    raise TypeError(f"metadata value of type {type(x).__name__} is not JSON serializable")


def _q_json(q: LogQuantizer) -> dict:
    return {"kind": "log", "lo": float(q.lo), "hi": float(q.hi), "bits": int(q.bits)}


# ------------------------------------------------------------------ value bounds
# Every value a decoder can compute from codebooks that pass check_bounds is
# finite and bounded, by construction (the argument: docs/format.md, "Value
# bounds"); the reader, the writer and the btf plugin all check here.
#: Largest texel scale (a texel's luminance summed over its 13,552 grid samples), 2**40 ~ 1.1e12:
#: about 8e7 per grid sample, far above any measured BTF, and low enough that even the sampler's
#: squared masses (at most 21 * 2**80) stay a factor 2**43 below float32's 3.4e38 = 2**128.
TEXEL_SCALE_MAX = 2.0 ** 40
#: Largest entry scale or level-1 value: they are conditional probabilities, stored at most 1
#: (the entry quantizer's hi); the slack admits unquantized codebooks held in memory.
ENTRY_MAX = 1.0 + 2.0 ** -10


def check_bounds(m: MLVQ, path=None) -> None:
    """Refuse codebooks from which a decoder could compute a value that is not finite and bounded.

    Texel scales in ``[0, TEXEL_SCALE_MAX]``, entry scales and level-1
    values in ``[0, ENTRY_MAX]``, chroma points finite and inside
    :func:`btfcore.colour.chroma_range` of the file's colour model.  Then
    every decoded luminance is at most ``TEXEL_SCALE_MAX * ENTRY_MAX**4`` and
    every RGB value at most :func:`btfcore.colour.rgb_gain_bound` times that.

    Raises
    ------
    BTFFormatError
        Naming ``path`` and the section (``texels.scale``, ``U4.scale``,
        ``P1.values``, ``C0.points``, ``mip1.scale``, ...), the bound, and the first value beyond it.
    """
    if m.colour_model not in colour.MODELS:
        raise BTFFormatError(path, "colour_model", " or ".join(colour.MODELS), repr(m.colour_model)[:60])
    scaled = {"texels.scale": (m.texel_scale, TEXEL_SCALE_MAX), "P1.values": (m.lum_values, ENTRY_MAX)}
    for group, prefix in ((m.upper, "U"), (m.lum, "P")):
        for lv, L in group.items():
            scaled[f"{prefix}{lv}.scale"] = (L.scale, ENTRY_MAX)
    for k, L in enumerate(getattr(m, "mip", None) or [], start=1):  # format version 2: the mip texel tables
        scaled[f"mip{k}.scale"] = (L.texel_scale, TEXEL_SCALE_MAX)
    for name, (a, top) in scaled.items():
        a = np.asarray(a).ravel()  # in its own precision: the writer quantizes what it is given
        bad = ~((a >= 0) & (a <= top))  # NaN fails both comparisons
        if bad.any():
            i = int(np.argmax(bad))
            raise BTFFormatError(path, name, f"finite values in [0, {top:.6g}]", f"{a[i]!r} at value {i}")
    pts = np.asarray(m.chroma_points).reshape(-1, 2)
    box = colour.chroma_range(m.colour_model)
    bad = ~((pts >= [lo for lo, _ in box]) & (pts <= [hi for _, hi in box]))  # NaN fails both comparisons
    if bad.any():
        i, j = (int(x) for x in np.argwhere(bad)[0])
        (a0, a1), (b0, b1) = box
        raise BTFFormatError(path, "C0.points", f"finite chroma within the {m.colour_model} range "
                             f"[{a0:.4g}, {a1:.4g}] x [{b0:.4g}, {b1:.4g}]",
                             f"{float(pts[i, j])!r} (coordinate {j + 1} of point {i})")


def check_mlvq(m: MLVQ, path=None) -> None:
    """Everything a decoder relies on, for codebooks read from a file or built in memory.

    :meth:`MLVQ.validate` (indices in range), :func:`check_shapes` and
    :func:`check_bounds`; the ``btf`` plugin calls this for in-memory codebooks
    (:func:`read_mlvq` has done it for a file).

    Raises
    ------
    BTFFormatError
        Naming ``path`` and the field.
    """
    m.validate(path)
    mip.validate(m, path)  # the mip levels' sizes and indices (their scales: check_bounds)
    try:
        check_shapes(m)
    except ValueError as e:
        raise BTFFormatError(path, "codebooks", "scales and values shaped like their indices", str(e)) from None
    check_bounds(m, path)


# ------------------------------------------------------------------ writer
def _payload(name: str, enc: str, values: np.ndarray, alphabet, q: dict, huff: bool, delta: bool,
             layout=None) -> bytes:
    """One section's bytes; ``layout`` ``(dims, siblings)`` also tries mode 3 for an index stream."""
    if enc == INDEX:
        p = hc.plan(values, alphabet, delta=delta)
        if not huff:
            p.mode = hc.FIXED
        data = hc.encode_stream(values, alphabet, p)
        if huff and layout is not None and values.size:
            ctx = cc.encode(values, alphabet, *layout)
            if len(ctx) < len(data):
                return ctx
        return data
    if enc == CODES:
        quant = q["texel"] if name == "texels.scale" else q["entry"]
        return quant.encode(values).astype("<u2" if quant.bits > 8 else "u1").tobytes()
    f16 = np.clip(values.astype(np.float32), -_F16_MAX, _F16_MAX).astype("<f2")
    return f16.tobytes()


def _section_entry(name: str, enc: str, count: int, alphabet, offset: int, data: bytes) -> dict:
    """The header's description of one section's payload ``data``."""
    entry = {"name": name, "encoding": enc, "count": int(count), "offset": offset,
             "bytes": len(data), "crc32": zlib.crc32(data)}
    if enc == INDEX:
        entry["alphabet"] = int(alphabet)
        entry["mode"] = MODE_NAMES[data[0]]
    return entry


def write_mlvq(path, m: MLVQ, *, huffman: bool = True, delta: bool = True, context: bool = True) -> dict:
    """Write ``m`` as a ``.mlvq`` file, atomically.

    Parameters
    ----------
    path : str or os.PathLike
    m : MLVQ
        Validated first (index ranges, shapes); scales are quantized on the
        way (see :func:`quantize_mlvq`).
    huffman : bool
        Huffman-code every index stream where that is smaller than the
        fixed-width stream; ``False`` writes every index fixed width (C.R.4).
    delta : bool
        Let a stream be the Huffman code of its differences where that is
        smaller still (mode 2); ``False`` keeps to the paper's two modes (HC).
    context : bool
        Let a stream be context coded (mode 3, :mod:`btfcore.context_coding`)
        where that is smaller than its Huffman or fixed-width stream (needs
        ``huffman``); ``False`` writes modes 0-2 only.

    Returns
    -------
    dict
        Bytes per section by name, plus ``"prefix+header"`` and ``"total"``.

    Raises
    ------
    BTFFormatError
        ``m`` has an index out of range or a wrong shape.
    ValueError
        A NaN, infinite or negative scale; a value beyond :func:`check_bounds`
        (a :class:`BTFFormatError`, so no file is written that the reader would refuse).
    """
    m.validate()
    _check_values(m)
    check_bounds(m)
    mip.validate(m)
    q = quantizers(m)
    sizes = m.codebook_sizes()
    streams = _streams(m)
    sections, payloads, offset = [], [], 0
    for name, enc, count, alphabet in _section_specs(m.scheme, sizes, m.height, m.width):
        layout = stream_siblings(name, m.scheme, m.width, streams, count) if context and enc == INDEX else None
        data = _payload(name, enc, streams[name], alphabet, q, huffman, delta, layout)
        sections.append(_section_entry(name, enc, count, alphabet, offset, data))
        payloads.append(data)
        offset += len(data)
    header = {
        "format": "mlvq",
        "parameterization": GRID_NAME,
        "grid_shape": list(param.GRID_SHAPE),
        "scheme": int(m.scheme),
        "hdr": bool(m.hdr),
        "colour_model": m.colour_model,
        "height": int(m.height),
        "width": int(m.width),
        "codebooks": {n: int(sizes[n]) for n in codebook_names(m.scheme)},
        "index_bits": {s["name"]: index_bits(s["alphabet"]) for s in sections if s["encoding"] == INDEX},
        "quantizers": {"entry": _q_json(q["entry"]), "texel": _q_json(q["texel"])},
        "chroma_points": "float16",
        "sections": sections,
        "metadata": m.metadata,
    }
    if m.mip:
        header["mip"], mip_payloads = _mip_header(m, offset, huffman, delta, context)
        payloads += mip_payloads
        sections = sections + header["mip"]["sections"]
        offset += sum(len(p) for p in mip_payloads)
    raw = json.dumps(header, separators=(",", ":"), default=_json_default).encode()
    with atomic_open(path) as f:
        f.write(pack_prefix(MAGIC, MIP_VERSION if m.mip else VERSION, raw))
        f.write(raw)
        for data in payloads:
            f.write(data)
    out = {s["name"]: s["bytes"] for s in sections}
    out["prefix+header"] = PREFIX.size + len(raw)
    out["total"] = out["prefix+header"] + offset
    return out



# ------------------------------------------------------------------ reader
def _int(path, h, key, lo=0):
    v = h.get(key)
    if not isinstance(v, int) or isinstance(v, bool) or v < lo:
        raise BTFFormatError(path, f"header.{key}", f"an integer >= {lo}", repr(v)[:60])
    return v


def _quantizer(path, h, key, hdr) -> LogQuantizer:
    d = h.get("quantizers", {}).get(key) if isinstance(h.get("quantizers"), dict) else None
    field = f"header.quantizers.{key}"
    if not isinstance(d, dict):
        raise BTFFormatError(path, field, "an object {kind, lo, hi, bits}", repr(d)[:60])
    if d.get("kind") != "log":
        raise BTFFormatError(path, f"{field}.kind", "'log'", repr(d.get("kind"))[:60])
    if d.get("bits") != scale_bits(hdr) or isinstance(d.get("bits"), bool):
        raise BTFFormatError(path, f"{field}.bits", f"{scale_bits(hdr)} (hdr={hdr})", repr(d.get("bits"))[:60])
    lo, hi = d.get("lo"), d.get("hi")
    ok = all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in (lo, hi))
    if not ok or not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo <= hi):
        raise BTFFormatError(path, f"{field}.lo/hi", "finite scales with 0 < lo <= hi", f"lo={lo!r}, hi={hi!r}")
    if hi > TEXEL_SCALE_MAX:  # the bound of check_bounds, refused before any code is decoded
        raise BTFFormatError(path, f"{field}.hi", f"at most 2**40 = {TEXEL_SCALE_MAX:.6g} (the bound on texel "
                             "scales, docs/format.md 'Value bounds')", repr(hi))
    return LogQuantizer(float(lo), float(hi), scale_bits(hdr))


def read_header(path) -> tuple[dict, int, bytes]:
    """Read and validate a ``.mlvq`` prefix and header.

    Returns
    -------
    header : dict
    data_start : int
        File offset of the first section.
    blob : bytes
        The whole file (its size was checked against the header's sections).

    Raises
    ------
    BTFFormatError
        Truncation, wrong magic, an unknown version or parameterization (the
        message names both), a bad header checksum or an inconsistent header.
    """
    path = os.fspath(path)
    size = os.path.getsize(path)
    with open(path, "rb") as f:
        version, reserved, raw, crc = read_prefix(f, path, MAGIC, MAX_HEADER, size)
        hlen = len(raw)
        f.seek(0)
        blob = f.read()  # the whole file: section offsets count from its start
    h = None
    if zlib.crc32(raw) == crc:
        try:
            h = json.loads(raw)
        except (ValueError, RecursionError):  # RecursionError: arrays nested thousands deep
            h = None
    param_found = h.get("parameterization") if isinstance(h, dict) else None
    understood = f"version {' or '.join(map(str, VERSIONS))} with parameterization {GRID_NAME!r}"
    if version not in VERSIONS:
        raise BTFFormatError(path, "version", understood,
                             f"version {version} with parameterization {param_found!r}")
    if reserved != 0:
        raise BTFFormatError(path, "reserved", "0", str(reserved))
    if zlib.crc32(raw) != crc:
        raise BTFFormatError(path, "header checksum", f"CRC-32 {crc:08x}", f"{zlib.crc32(raw):08x}")
    if h is None:
        raise BTFFormatError(path, "header", "UTF-8 JSON", "unparseable bytes")
    if not isinstance(h, dict):
        raise BTFFormatError(path, "header", "a JSON object", type(h).__name__)
    if h.get("format") != "mlvq":
        raise BTFFormatError(path, "header.format", "'mlvq'", repr(h.get("format"))[:60])
    if param_found != GRID_NAME or h.get("grid_shape") != list(param.GRID_SHAPE):
        raise BTFFormatError(path, "header.parameterization", understood,
                             f"version {version} with parameterization {param_found!r}, "
                             f"grid {h.get('grid_shape')!r}"[:200])
    if (version == MIP_VERSION) != ("mip" in h):
        raise BTFFormatError(path, "header.mip", f"a mip section exactly in version {MIP_VERSION} files",
                             f"version {version} {'with' if 'mip' in h else 'without'} one")
    return h, PREFIX.size + hlen, blob


def _validate_sections(path, h: dict, data_start: int, file_size: int) -> list:
    """Check the header's section list against what the scheme and sizes imply, and against the file size."""
    scheme = h.get("scheme")
    if scheme not in SCHEMES or isinstance(scheme, bool):
        raise BTFFormatError(path, "header.scheme", "1, 2, 3 or 4", repr(scheme)[:60])
    if not isinstance(h.get("hdr"), bool):
        raise BTFFormatError(path, "header.hdr", "true or false", repr(h.get("hdr"))[:60])
    if h.get("colour_model") not in colour.MODELS:
        raise BTFFormatError(path, "header.colour_model", " or ".join(colour.MODELS), repr(h.get("colour_model"))[:60])
    if h.get("chroma_points") != "float16":
        raise BTFFormatError(path, "header.chroma_points", "'float16'", repr(h.get("chroma_points"))[:60])
    if not isinstance(h.get("metadata", {}), dict):
        raise BTFFormatError(path, "header.metadata", "an object", repr(h.get("metadata"))[:60])
    height, width = _int(path, h, "height", 1), _int(path, h, "width", 1)
    if height * width > file_size:  # every texel stores at least one byte (its scale code)
        raise BTFFormatError(path, "header.height x header.width", f"at most {file_size:,} texels (one scale code "
                             f"each in a {file_size:,}-byte file)", f"{height} x {width}")
    cb = h.get("codebooks")
    names = codebook_names(scheme)
    if not isinstance(cb, dict) or sorted(cb) != sorted(names):
        raise BTFFormatError(path, "header.codebooks", f"sizes of {', '.join(names)}",
                             repr(sorted(cb) if isinstance(cb, dict) else cb)[:120])
    for n in names:
        _int(path, cb, n)
    specs = _section_specs(scheme, cb, height, width)
    secs = h.get("sections")
    if not isinstance(secs, list) or len(secs) != len(specs):
        raise BTFFormatError(path, "header.sections", f"{len(specs)} sections for scheme {scheme}",
                             f"{len(secs) if isinstance(secs, list) else repr(secs)[:40]}")
    bits = scale_bits(h["hdr"])
    offset = 0
    out = []
    for s, (name, enc, count, alphabet) in zip(secs, specs):
        if not isinstance(s, dict) or s.get("name") != name:
            raise BTFFormatError(path, "header.sections", f"section {name!r} here", repr(s)[:80])
        f = f"section {name}"
        if s.get("encoding") != enc:
            raise BTFFormatError(path, f"{f}.encoding", repr(enc), repr(s.get("encoding"))[:40])
        if s.get("count") != count:
            raise BTFFormatError(path, f"{f}.count", f"{count} (from the codebook sizes)", repr(s.get("count"))[:40])
        if enc == INDEX and s.get("alphabet") != alphabet:
            raise BTFFormatError(path, f"{f}.alphabet", f"{alphabet} (child codebook size)",
                                 repr(s.get("alphabet"))[:40])
        nbytes, crc = _int(path, s, "bytes"), _int(path, s, "crc32")
        if s.get("offset") != offset:
            raise BTFFormatError(path, f"{f}.offset", f"{offset} (sections back to back)", repr(s.get("offset"))[:40])
        # Size bounds from the count, checked before anything is allocated.
        if enc == CODES:
            want = count * (2 if bits > 8 else 1)
            if nbytes != want:
                raise BTFFormatError(path, f"{f}.bytes", f"{want} ({count} codes of {bits} bits)", str(nbytes))
        elif enc == FLOAT16:
            if nbytes != 2 * count:
                raise BTFFormatError(path, f"{f}.bytes", f"{2 * count} ({count} float16 values)", str(nbytes))
        else:
            if nbytes < 1:
                raise BTFFormatError(path, f"{f}.bytes", "at least 1 (the mode byte)", str(nbytes))
            if count > cc.SYMBOLS_PER_BYTE * nbytes:
                raise BTFFormatError(path, f"{f}.bytes", f"at least {-(-count // cc.SYMBOLS_PER_BYTE)} for "
                                     f"{count} indices", str(nbytes))
            if count and alphabet == 0:
                raise BTFFormatError(path, f"{f}.alphabet", "a non-empty child codebook", "0 entries")
        out.append((name, enc, count, alphabet, offset, nbytes, crc))
        offset += nbytes
    if data_start + offset != file_size:
        raise BTFFormatError(path, "file size", f"{data_start + offset} bytes (header + sections)",
                             f"{file_size} bytes")
    return out


def _decode_index(buf, name: str, count: int, alphabet: int, scheme: int, width: int, arrays: dict, path,
                  layout=None) -> np.ndarray:
    """Decode one index stream payload, Huffman modes or mode 3 (whose parent stream ``arrays`` already holds)."""
    field = f"section {name}"
    if len(buf) and buf[0] == cc.MODE:
        if layout is None:
            layout = stream_siblings(name, scheme, width, arrays, count)
        dims, sib = layout
        return cc.decode(buf, count, alphabet, dims, sib, path=path, field=field)
    if len(buf) and buf[0] not in hc.MODE_NAMES:
        raise BTFFormatError(path, f"{field}.mode", "0 (fixed width), 1 (Huffman), 2 (Huffman of differences) or "
                             "3 (context coded)", str(buf[0]))
    return hc.decode_stream(buf, count, alphabet, path=path, field=field)


def read_mlvq(path) -> MLVQ:
    """Load and validate a ``.mlvq`` file (no OpenCL needed).

    Parameters
    ----------
    path : str or os.PathLike

    Returns
    -------
    MLVQ
        Equal to ``quantize_mlvq(m)`` for the ``m`` that was written; every
        index is in range of its child codebook, every scale finite and
        non-negative.

    Raises
    ------
    BTFFormatError
        Naming the file, the field, what was expected and what was found:
        truncation, magic, version, parameterization, scheme, colour model,
        header or section checksum, sizes that disagree with the header,
        out-of-range indices, bad quantizer ranges, non-finite chroma points.
    """
    path = os.fspath(path)
    h, data_start, blob = read_header(path)
    mip_bytes = _mip_declared_bytes(path, h)
    secs = _validate_sections(path, h, data_start, len(blob) - mip_bytes)
    hdr, scheme = h["hdr"], h["scheme"]
    q = {"entry": _quantizer(path, h, "entry", hdr), "texel": _quantizer(path, h, "texel", hdr)}
    if q["entry"] != entry_quantizer(hdr):
        raise BTFFormatError(path, "header.quantizers.entry", repr(_q_json(entry_quantizer(hdr))),
                             repr(_q_json(q["entry"])))
    view = memoryview(blob)
    arrays = {}
    for name, enc, count, alphabet, offset, nbytes, crc in secs:
        buf = view[data_start + offset:data_start + offset + nbytes]
        if zlib.crc32(buf) != crc:
            raise BTFFormatError(path, f"section {name}.crc32", f"{crc:08x}", f"{zlib.crc32(buf):08x}")
        if enc == INDEX:
            arrays[name] = _decode_index(buf, name, count, alphabet, scheme, h["width"], arrays, path)
        elif enc == CODES:
            quant = q["texel"] if name == "texels.scale" else q["entry"]
            codes = np.frombuffer(buf, dtype="<u2" if quant.bits > 8 else "u1", count=count)
            arrays[name] = quant.decode(codes)
        else:
            arrays[name] = np.frombuffer(buf, dtype="<f2", count=count).astype(np.float32)  # check_bounds below
    cb = h["codebooks"]

    def level(name, lv, scaled=True):
        idx = arrays[f"{name}.index"].reshape(-1, DIMS[lv])
        return Level(idx, arrays[f"{name}.scale"].reshape(-1, DIMS[lv]) if scaled else None)

    m = MLVQ(
        scheme=scheme, hdr=hdr, colour_model=h["colour_model"], height=h["height"], width=h["width"],
        texel_index=arrays["texels.index"], texel_scale=arrays["texels.scale"],
        lum_values=arrays["P1.values"].reshape(cb["P1"], DIMS[1]),
        lum={lv: level(f"P{lv}", lv) for lv in range(2, scheme + 1)},
        chroma_points=arrays["C0.points"].reshape(cb["C0"], 2),
        chroma={lv: level(f"C{lv}", lv, scaled=False) for lv in range(1, scheme + 1)},
        M=np.stack([arrays["M.lum"], arrays["M.chroma"]], axis=1).astype(np.uint32).reshape(-1, 2),
        upper={lv: level(f"U{lv}", lv) for lv in range(scheme + 1, 5)},
        metadata=h.get("metadata", {}),
    )
    m.validate(path)
    if "mip" in h:
        m.mip = _read_mip(path, h, m, view[data_start:], len(blob) - data_start - mip_bytes)
    check_bounds(m, path)  # the mip texel tables too
    return m


# ------------------------------------------------------------------ mip section (version 2)
# One block, kept apart from the base format: a version-2 file is a version-1
# file whose header adds "mip" = {"levels": [[h, w], ...], "quantizer": {...},
# "sections": [...]} and whose payload ends with the mip sections, two per
# level (``mip<k>.index``: texel indices into the top codebook, an index
# stream; ``mip<k>.scale``: texel scales, codes of the block's own texel
# quantizer).  Offsets continue after the base sections.  docs/format.md.

def _mip_quantizer(levels, hdr: bool) -> LogQuantizer:
    """The texel quantizer of the mip levels (their own range: a coarse texel can be darker than any fine one)."""
    return texel_quantizer(np.concatenate([np.asarray(L.texel_scale).ravel() for L in levels]), hdr)


def _quantize_mip(m: MLVQ) -> list:
    if not m.mip:
        return []
    q = _mip_quantizer(m.mip, m.hdr)
    return [mip.MipLevel(L.height, L.width, np.asarray(L.texel_index, np.uint32).copy(),
                         q.roundtrip(L.texel_scale)) for L in m.mip]


def _mip_specs(levels: list, alphabet: int) -> list:
    """``(name, encoding, count, alphabet)`` of the mip sections of ``levels`` ``[(h, w)]``."""
    out = []
    for k, (h, w) in enumerate(levels, start=1):
        out += [(f"mip{k}.index", INDEX, h * w, alphabet), (f"mip{k}.scale", CODES, h * w, None)]
    return out


def _mip_header(m: MLVQ, offset: int, huff: bool, delta: bool, context: bool = True):
    """The header's ``mip`` block and the payloads of its sections (written after the base sections)."""
    q = _mip_quantizer(m.mip, m.hdr)
    alphabet = mip.top_codebook_size(m)
    sections, payloads = [], []
    for name, enc, count, a in _mip_specs([(L.height, L.width) for L in m.mip], alphabet):
        L = m.mip[int(name[3:].split(".")[0]) - 1]
        values = np.asarray(L.texel_index if enc == INDEX else L.texel_scale).ravel()
        layout = (L.width, None) if context and enc == INDEX else None
        data = _payload("texels.scale" if enc == CODES else name, enc, values, a, {"texel": q}, huff, delta, layout)
        sections.append(_section_entry(name, enc, count, a, offset, data))
        payloads.append(data)
        offset += len(data)
    block = {"levels": [[L.height, L.width] for L in m.mip], "quantizer": _q_json(q), "sections": sections}
    return block, payloads


def _mip_declared_bytes(path, h: dict) -> int:
    """Bytes the header's mip sections claim (0 without a mip block), checked to be non-negative integers."""
    if "mip" not in h:
        return 0
    b = h["mip"]
    if not isinstance(b, dict) or not isinstance(b.get("sections"), list):
        raise BTFFormatError(path, "header.mip", "an object {levels, quantizer, sections}", repr(b)[:80])
    total = 0
    for s in b["sections"]:
        if not isinstance(s, dict):
            raise BTFFormatError(path, "header.mip.sections", "objects", repr(s)[:60])
        total += _int(path, s, "bytes")
    return total


def _read_mip(path, h: dict, m: MLVQ, data, base_bytes: int) -> list:
    """Validate the header's mip block against ``m`` and decode its sections (``data``: the payload)."""
    b = h["mip"]
    want = mip.level_sizes(m.height, m.width)[1:]
    levels = b.get("levels")
    ok = (isinstance(levels, list) and 0 < len(levels) <= len(want)
          and all(isinstance(x, list) and x == list(s) for x, s in zip(levels, want)))
    if not ok:
        raise BTFFormatError(path, "header.mip.levels",
                             f"1 to {len(want)} sizes {[list(s) for s in want]} for {m.height} x {m.width} texels "
                             "(each half of the level above, rounded up)", repr(levels)[:120])
    try:
        q = _quantizer(path, {"quantizers": {"mip": b.get("quantizer")}}, "mip", m.hdr)
    except BTFFormatError as e:
        raise BTFFormatError(path, e.field.replace("header.quantizers.mip", "header.mip.quantizer"),
                             e.expected, e.found) from None
    specs = _mip_specs([tuple(x) for x in levels], mip.top_codebook_size(m))
    secs = b["sections"]
    if len(secs) != len(specs):
        raise BTFFormatError(path, "header.mip.sections", f"{len(specs)} sections for {len(levels)} levels",
                             str(len(secs)))
    offset, arrays = base_bytes, {}
    for s, (name, enc, count, alphabet) in zip(secs, specs):
        f = f"section {name}"
        if s.get("name") != name:
            raise BTFFormatError(path, "header.mip.sections", f"section {name!r} here", repr(s.get("name"))[:60])
        if s.get("encoding") != enc:
            raise BTFFormatError(path, f"{f}.encoding", repr(enc), repr(s.get("encoding"))[:40])
        if s.get("count") != count:
            raise BTFFormatError(path, f"{f}.count", f"{count} (from the level size)", repr(s.get("count"))[:40])
        if s.get("offset") != offset:
            raise BTFFormatError(path, f"{f}.offset", f"{offset} (sections back to back)", repr(s.get("offset"))[:40])
        nbytes, crc = _int(path, s, "bytes"), _int(path, s, "crc32")
        buf = data[offset:offset + nbytes]
        offset += nbytes
        if enc == INDEX:
            if s.get("alphabet") != alphabet:
                raise BTFFormatError(path, f"{f}.alphabet", f"{alphabet} (top codebook size)",
                                     repr(s.get("alphabet"))[:40])
            if nbytes < 1 or count > cc.SYMBOLS_PER_BYTE * nbytes:
                raise BTFFormatError(path, f"{f}.bytes", f"at least {max(1, -(-count // cc.SYMBOLS_PER_BYTE))} "
                                     f"for {count} indices", str(nbytes))
        elif nbytes != count * (2 if q.bits > 8 else 1):
            raise BTFFormatError(path, f"{f}.bytes", f"{count * (2 if q.bits > 8 else 1)} ({count} codes)", str(nbytes))
        if zlib.crc32(buf) != crc:
            raise BTFFormatError(path, f"{f}.crc32", f"{crc:08x}", f"{zlib.crc32(buf):08x}")
        if enc == INDEX:
            w = levels[int(name[3:].split(".")[0]) - 1][1]
            arrays[name] = _decode_index(buf, name, count, alphabet, m.scheme, w, arrays, path, layout=(w, None))
        else:
            arrays[name] = q.decode(np.frombuffer(buf, dtype="<u2" if q.bits > 8 else "u1", count=count))
    out = [mip.MipLevel(hh, ww, np.asarray(arrays[f"mip{k}.index"], np.uint32), arrays[f"mip{k}.scale"])
           for k, (hh, ww) in enumerate(levels, start=1)]
    probe = replace(m, mip=out)
    mip.validate(probe, path)
    return out
