"""A deliberately broken "reader", so the suite can show the harness catches every kind of failure.

Not one of :data:`fuzzing.READERS` (the bench never runs it).  Seed ``k``
makes a case whose content tells :func:`load` what to do: load, refuse,
hang, allocate beyond the address-space cap, touch more memory than the
bound allows, crash the process, return NaN, raise a stray exception or
refuse naming another file.
"""
from __future__ import annotations

import os
import time

import numpy as np

from btfcore.errors import BTFFormatError

ACTIONS = ("ok", "refuse", "hang", "huge", "rss", "crash", "nan", "keyerror", "otherfile", "warning")


def bases() -> list:
    return [("selftest", {"case.bin": b"ok"})]


def mutate(rnd, base, files):
    raise AssertionError("selftest cases come from case(), not from mutations")


def case(seed: int) -> dict:
    return {"case.bin": (ACTIONS[seed % len(ACTIONS)] if seed >= 0 else "ok").encode()}


def load(path) -> dict:
    what = open(path, "rb").read().decode()
    if what == "refuse":
        raise BTFFormatError(path, "selftest", "ok", what)
    if what == "hang":
        time.sleep(3600)
    if what == "huge":
        np.ones(4 << 30, dtype=np.uint8)           # 4 GiB: beyond the worker's address-space cap
    if what == "rss":
        np.ones(160 << 20, dtype=np.uint8).sum()   # 160 MiB touched: beyond 64 MiB + 256 x 2 bytes
    if what == "crash":
        os._exit(3)
    if what == "nan":
        return {"values": (np.array([1.0, np.nan]), None)}
    if what == "keyerror":
        raise KeyError("stray")
    if what == "otherfile":
        raise BTFFormatError("/elsewhere/file", "selftest", "this file named", "another")
    if what == "warning":
        np.float32(3e38) * np.float32(10)          # overflow: a silent Inf without the judge's errstate
    return {"values": (np.ones(3), 1.0)}
