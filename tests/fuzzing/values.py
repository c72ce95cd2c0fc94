"""Hostile values by type: integers of every width, floats of every precision, JSON values of every kind.

Each picker takes ``rnd`` (a :class:`random.Random`) and the field's current
value, and returns either an edge of the type (zero, one, the largest and
smallest values, powers of two either side, values that overflow the next
narrower type) or a small change of the current value, so that a case probes
both the extremes and the neighbourhood of what a valid file holds.
"""
from __future__ import annotations

import math
import struct

F32_MAX = 3.4028234663852886e38
F16_MAX = 65504.0


def _pick(rnd, options):
    return options[rnd.randrange(len(options))]


def uint(rnd, old: int, bits: int) -> int:
    """An unsigned ``bits``-bit value."""
    top = (1 << bits) - 1
    edges = [0, 1, 2, 3, 7, 8, 127, 128, 255, 256, 1023, 1024, 65535, 65536, 2 ** 24, 2 ** 31 - 1, 2 ** 31,
             2 ** 32 - 1, 2 ** 40, 2 ** 63, top, top - 1, top >> 1]
    near = [old + 1, old - 1, old * 2, old // 2, old + 8, old - 8, old << 8, old * 3 + 1, old ^ (1 << rnd.randrange(bits))]
    v = _pick(rnd, edges) if rnd.random() < 0.5 else _pick(rnd, near)
    if rnd.random() < 0.1:
        v = rnd.getrandbits(bits)
    return v & top


def sint(rnd, old: int, bits: int) -> int:
    """A signed ``bits``-bit value."""
    half = 1 << (bits - 1)
    v = uint(rnd, old & ((1 << bits) - 1), bits)
    if rnd.random() < 0.3:
        v = _pick(rnd, [-1, -2, -half, half - 1, -old, -(1 << 20)])
    v &= (1 << bits) - 1
    return v - (1 << bits) if v >= half else v


def real(rnd, old: float, kind: str = "f32") -> float:
    """A float for a field stored as ``f16``, ``f32``, ``f64`` or a JSON number."""
    edges = [0.0, -0.0, 1.0, -1.0, 0.5, 2.0, math.nan, math.inf, -math.inf, 1e-45, 1.2e-38, 5e-324, 1e-300,
             F16_MAX, 65520.0, -F16_MAX, 6e-8, F32_MAX, 3.5e38, -F32_MAX, 1e308, -1e308, 1.7976931348623157e308,
             2.0 ** 40, 2.0 ** 40 * (1 + 2 ** -20), 2.0 ** 64, 2.0 ** 128, 1e30, 1e-30, 0.1, 4.4, 0.6, 2.0 ** 24 + 1]
    try:
        old = float(old)
        near = [old * -1, old * 1e30, old * 1e-30, old * (1 + 1e-7), old * 2, old / 2, old + 1, old - 1, old * 1e5]
    except (TypeError, OverflowError):
        near = [1.0]
    v = _pick(rnd, edges) if rnd.random() < 0.6 else _pick(rnd, near)
    if kind == "f16":
        return _clip_to(v, "<e")
    if kind == "f32":
        return _clip_to(v, "<f")
    return v


def _clip_to(v, fmt):
    try:
        return struct.unpack(fmt, struct.pack(fmt, v))[0]
    except (OverflowError, struct.error):
        return math.inf if v > 0 else -math.inf


def text(rnd, old: str) -> str:
    """A string: empty, long, non-ASCII, numeric, or the old one changed by a character."""
    options = ["", "x", "0", "-1", "1e308", "NaN", "null", "\u00e9\u4e2d", "a" * rnd.choice([80, 81, 1000, 70000]),
               "\0", "../../etc", old + "x", old[:-1], old.upper(), old[::-1]]
    return _pick(rnd, options)


INT_EDGES_JSON = [0, 1, -1, 2, 3, 2 ** 7, 2 ** 8, 2 ** 15, 2 ** 16, 2 ** 16 + 1, 2 ** 24, 2 ** 31 - 1, 2 ** 31, 2 ** 32,
                  2 ** 32 + 1, 2 ** 40, 2 ** 53 + 1, 2 ** 63, 2 ** 64, 10 ** 18, 10 ** 30, 10 ** 300, -2 ** 31,
                  -2 ** 63]


def json_value(rnd, old):
    """Any JSON value, favouring values of the old one's type and its neighbours."""
    r = rnd.random()
    if isinstance(old, bool) and r < 0.5:
        return not old
    if isinstance(old, int) and not isinstance(old, bool) and r < 0.5:
        return _pick(rnd, INT_EDGES_JSON + [old + 1, old - 1, old * 2, old // 2, -old, old * 1000, old + 2 ** 32])
    if isinstance(old, float) and r < 0.5:
        return real(rnd, old, "json")
    if isinstance(old, str) and r < 0.5:
        return text(rnd, old)
    if isinstance(old, list) and r < 0.5:
        ops = [[], old[:-1], old + old[-1:], old[::-1], [old], old + [None], old * 2]
        return _pick(rnd, ops)
    if isinstance(old, dict) and r < 0.5:
        return _pick(rnd, [{}, {"x": 1}, dict(list(old.items())[:-1]), [old]])
    return _pick(rnd, [0, 1, -1, 2 ** 32, 2 ** 40, 10 ** 30, 0.5, -0.0, 1e308, math.nan, math.inf, -math.inf,
                       True, False, None, "", "x", [], [0], {}, {"a": 1}, [[[[]]]], "mlvq", 3.5e38])
