"""Mutators of UBO2014 FMF (``.btf``) files, field by field.

A base file is held as the list of its fields in file order (name, type,
value), following the layout of :mod:`fmf_writer`, so a mutation can set any
field of any type to a hostile value, keep the counts and the data they
describe consistent or not, add, drop or reorder blocks (views, channels,
rotations, the height map, components), and "repair" the one integrity field
the format has, the header's byte size, the way the ``.mlvq`` mutators re-sign
CRCs.  The file is the fields serialized back to back.
"""
from __future__ import annotations

import struct

import numpy as np

from fmf_writer import SIGNATURE, btf_matrix, factorize

from . import common, values

EXT = ".btf"
_DT = {2: "<f2", 4: "<f4", 8: "<f8"}
_FMT = {"u32": "<I", "u8": "<B", "f32": "<f", "c80": "80s"}


class F:
    """One field: ``kind`` is u32, u8, f32, c80, raw (bytes) or an array dtype (``<f2``, ``<f4``, ``<f8``)."""

    __slots__ = ("name", "kind", "value")

    def __init__(self, name, kind, value):
        self.name, self.kind, self.value = name, kind, value

    def pack(self) -> bytes:
        if self.kind in _FMT:
            v = self.value
            if self.kind == "c80":
                return struct.pack("80s", v)
            return struct.pack(_FMT[self.kind], v)
        if self.kind == "raw":
            return bytes(self.value)
        return np.asarray(self.value, dtype=self.kind).tobytes()

    def copy(self):
        v = self.value.copy() if isinstance(self.value, np.ndarray) else self.value
        return F(self.name, self.kind, v)


def build(views, lights, width, height, u, sv, sigma, *, scalar=4, drr=False, version=4, ext=2, height_map=None,
          rotations=None, channels=("R", "G", "B"), xml="<btf/>") -> list:
    dt = _DT[scalar]
    f = [F("signature", "raw", SIGNATURE + (b"R" if rotations is not None else b"")),
         F("header.size", "u32", 0), F("header.version", "u32", version)]
    f += [F(f"header.{n}", "c80", n.encode()) for n in ("setup", "sensor", "light source")]
    f += [F("header.ppmm", "f32", 100.0)] + [F(f"header.rgb{i}", "f32", 1.0) for i in range(3)]
    if version >= 2:
        f.append(F("header.cosine", "u32", 1))
    if version >= 3:
        f += [F("header.xml length", "u32", len(xml)), F("header.xml", "raw", xml.encode())]
    if version >= 4:
        f.append(F("header.channels", "u32", len(channels)))
        for i, ch in enumerate(channels):
            f += [F(f"header.channel{i} length", "u32", len(ch)), F(f"header.channel{i}", "raw", ch.encode())]
    f.append(F("views", "u32", len(views)))
    for v, (t, p) in enumerate(views):
        f += [F(f"view{v}.theta", "f32", float(t)), F(f"view{v}.phi", "f32", float(p)),
              F(f"view{v}.lights", "u32", len(lights)), F(f"view{v}.light directions", "<f4", np.asarray(lights))]
    f += [F("width", "u32", width), F("height", "u32", height)]
    if rotations is not None:
        f += [F("rotations", "u32", len(rotations)), F("rotation data", "<f4", np.asarray(rotations))]
    f.append(F("extension", "u8", ext))
    if ext >= 1:
        f.append(F("drr", "u32", int(drr)))
    if ext >= 2:
        hm = np.zeros((0, 0)) if height_map is None else np.asarray(height_map)
        f += [F("height map w", "u32", hm.shape[1]), F("height map h", "u32", hm.shape[0]),
              F("height map", "<f2", hm)]
    nc = u.shape[1]
    f += [F("components", "u32", nc), F("scalar size", "u8", scalar), F("components (second)", "u32", nc),
          F("rows", "u32", u.shape[0]), F("cols", "u32", sv.shape[0]),
          F("singular values", dt, np.asarray(sigma)), F("U", dt, u), F("SV", dt, sv)]
    repair_size(f)
    return f


def repair_size(fields) -> None:
    """Set ``header.size`` to the bytes of the header fields (the format's one integrity field)."""
    names = [x.name for x in fields]
    if "header.size" not in names:
        return
    i = names.index("header.size")
    j = i
    while j < len(fields) and fields[j].name.startswith("header."):
        j += 1
    fields[i].value = sum(len(x.pack()) for x in fields[i:j])


def serialize(fields) -> bytes:
    return b"".join(x.pack() for x in fields)


VIEWS = np.array([[0.0, 0.0], [0.4, 1.0], [0.8, 2.5]])
LIGHTS = np.array([[0.0, 0.0], [0.3, 0.5], [0.9, 3.0]])
SHAPE = (3, 2, 3, 3, 3)


def _base_fields():
    data = np.random.default_rng(0).random(SHAPE) + 0.1
    out = {}
    for name, scalar, drr, version, rot, ext in (("f4-v4", 4, False, 4, False, 2), ("f2-drr-v3-rot", 2, True, 3, True, 2),
                                                 ("f8-v1", 8, False, 1, False, 0), ("f4-drr-v2-ext1", 4, True, 2, False, 1)):
        sigma, u, sv = factorize(btf_matrix(data, drr), 3)
        out[name] = build(VIEWS, LIGHTS, SHAPE[1], SHAPE[0], u, sv, sigma, scalar=scalar, drr=drr, version=version,
                          ext=ext, rotations=np.eye(3)[None] if rot else None,
                          height_map=np.ones((2, 3)) if ext == 2 and version == 4 else None)
    return out


_FIELDS = None


def base_fields() -> dict:
    global _FIELDS
    if _FIELDS is None:
        _FIELDS = _base_fields()
    return _FIELDS


def bases() -> list:
    return [(name, {"case.btf": serialize(f)}) for name, f in base_fields().items()]


# ------------------------------------------------------------------ mutators on the field list
def scalar_field(rnd, f) -> str:
    x = rnd.choice([x for x in f if x.kind in _FMT])
    if x.kind == "u32":
        x.value = values.uint(rnd, x.value, 32)
    elif x.kind == "u8":
        x.value = values.uint(rnd, x.value, 8)
    elif x.kind == "f32":
        x.value = values.real(rnd, x.value, "f32")
    else:
        x.value = values.text(rnd, x.value.decode("latin-1")).encode("utf-8")[:80]
    return f"{x.name} = {x.value!r:.40}"


def array_values(rnd, f) -> str:
    x = rnd.choice([x for x in f if x.kind.startswith("<f") and np.size(x.value)])
    a = np.array(x.value, dtype=np.float64)
    kind = {"<f2": "f16", "<f4": "f32", "<f8": "f64"}[x.kind]
    flat = a.reshape(-1)
    for _ in range(rnd.choice([1, 1, 3, flat.size])):
        k = rnd.randrange(flat.size)
        flat[k] = values.real(rnd, flat[k], kind)
    with np.errstate(over="ignore"):
        x.value = a.astype(x.kind)
    return f"{x.name}: values"


def _index(f, name):
    return next(i for i, x in enumerate(f) if x.name == name)


def structure(rnd, f) -> str:
    """Blocks added, dropped or changed with their counts kept consistent (or not)."""
    op = rnd.choice(["add view", "drop view", "change a light list", "xml", "channel", "components", "scalar size",
                     "swap width and height", "swap U and SV", "rotations", "height map", "swap blocks"])
    consistent = rnd.random() < 0.7
    if op in ("add view", "drop view"):
        n = f[_index(f, "views")]
        i = _index(f, "view0.theta")
        block = [x.copy() for x in f[i:i + 4]]
        if op == "add view":
            f[i:i] = block
            n.value += 1 if consistent else 0
        elif n.value > 0:
            del f[i:i + 4]
            n.value -= 1 if consistent else 0
    elif op == "change a light list":
        x = rnd.choice([x for x in f if x.name.endswith("light directions")])
        k = x.name.split(".")[0]
        if rnd.random() < 0.5:
            x.value = x.value[:-1]
            f[_index(f, f"{k}.lights")].value -= 1 if consistent else 0
        else:
            x.value = np.array(x.value)
            x.value[0, 0] += 0.01
    elif op == "xml" and any(x.name == "header.xml" for x in f):
        x = f[_index(f, "header.xml")]
        x.value = rnd.choice([b"", b"<a>" * 1000, b"\xff\xfe", bytes(70000)])
        f[_index(f, "header.xml length")].value = len(x.value) if consistent else len(x.value) + 1
    elif op == "channel" and any(x.name == "header.channels" for x in f):
        n = f[_index(f, "header.channels")]
        i = _index(f, "header.channel0 length")
        f[i:i] = [F("header.channelA length", "u32", 1), F("header.channelA", "raw", b"A")]
        n.value += 1 if consistent else 0
    elif op == "components":
        k = rnd.choice([1, 2, 4])
        for name in ("singular values",):
            x = f[_index(f, name)]
            x.value = np.resize(x.value, k)
        for name in ("U", "SV"):
            x = f[_index(f, name)]
            x.value = np.resize(x.value, (x.value.shape[0], k)) if consistent else x.value[:, :1]
        for name in ("components", "components (second)"):
            f[_index(f, name)].value = k
    elif op == "scalar size":
        s = rnd.choice([2, 4, 8])
        f[_index(f, "scalar size")].value = s
        if consistent:
            for name in ("singular values", "U", "SV"):
                x = f[_index(f, name)]
                with np.errstate(over="ignore"):
                    x.value = np.asarray(x.value, dtype=np.float64).astype(_DT[s])
                x.kind = _DT[s]
    elif op == "swap width and height":
        a, b = f[_index(f, "width")], f[_index(f, "height")]
        a.value, b.value = b.value, a.value
    elif op == "swap U and SV":
        a, b = f[_index(f, "U")], f[_index(f, "SV")]
        a.value, b.value = b.value, a.value
    elif op == "rotations":
        if any(x.name == "rotations" for x in f):
            r = f[_index(f, "rotation data")]
            r.value = np.concatenate([r.value, r.value]) if rnd.random() < 0.5 else r.value[:0]
            f[_index(f, "rotations")].value = len(r.value) if consistent else 1
        else:
            f[_index(f, "signature")].value = SIGNATURE + b"R"     # claims rotations that are not there
    elif op == "height map" and any(x.name == "height map" for x in f):
        hm = f[_index(f, "height map")]
        hm.value = np.ones((rnd.choice([0, 1, 300]), rnd.choice([0, 2, 300])))
        f[_index(f, "height map w")].value = hm.value.shape[1] if consistent else 2 ** 31
        f[_index(f, "height map h")].value = hm.value.shape[0]
    else:
        i = rnd.randrange(len(f) - 1)
        f[i], f[i + 1] = f[i + 1], f[i]
        return f"swap fields {f[i + 1].name} and {f[i].name}"
    return f"{op} ({'consistent' if consistent else 'inconsistent'})"


FIELD_MUTATORS = [(scalar_field, 40), (array_values, 20), (structure, 25)]


def mutate(rnd, base: str, files: dict) -> tuple[dict, str]:
    f = [x.copy() for x in base_fields()[base]]
    how = []
    for _ in range(rnd.choice([1, 1, 1, 2, 3])):
        fn = common.weighted(rnd, FIELD_MUTATORS)
        try:
            how.append(fn(rnd, f))
        except (IndexError, StopIteration, ValueError, TypeError, OverflowError, struct.error):
            how.append(f"{fn.__name__}: not applicable")
    if rnd.random() < 0.8:
        repair_size(f)
    try:
        blob = serialize(f)
    except (struct.error, OverflowError, ValueError):
        blob = files["case.btf"]
        how.append("unserializable: base kept")
    if rnd.random() < 0.25:
        blob, h = common.raw_bytes(rnd, blob)
        how.append(h)
    return {"case.btf": blob}, "; ".join(how)


def load(path) -> dict:
    from compressor.readers import read_btf

    btf = read_btf(path, progress=False)
    return {"data": (np.asarray(btf.data), None)}
