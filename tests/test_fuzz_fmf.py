"""Fuzzing the UBO2014 FMF reader (hypothesis): byte flips and truncations of valid files.

Every mutated file must either load (finite, non-negative values of the
header's shape) or raise :class:`BTFFormatError` naming the file; never
another exception, never a hang (hypothesis deadline), never a large
allocation (tracemalloc peak bounded by a small multiple of the file size).
Examples are capped and derandomized so the module runs in seconds.
"""
from __future__ import annotations

import os
import tempfile
import tracemalloc

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from compressor.errors import BTFFormatError
from compressor.readers import read_btf
from fmf_writer import btf_matrix, factorize, fmf_bytes

VIEWS = np.array([[0.0, 0.0], [0.4, 1.0], [0.8, 2.5]])
LIGHTS = np.array([[0.0, 0.0], [0.3, 0.5], [0.9, 3.0]])
SHAPE = (3, 2, 3, 3, 3)


def _base(scalar_size, drr, version, rotations):
    data = np.random.default_rng(0).random(SHAPE) + 0.1
    sigma, u, sv = factorize(btf_matrix(data, drr), 3)
    return fmf_bytes(VIEWS, LIGHTS, SHAPE[1], SHAPE[0], u, sv, sigma=sigma, scalar_size=scalar_size, drr=drr,
                     version=version, rotations=np.eye(3)[None] if rotations else None,
                     height_map=np.ones((2, 2)) if version == 4 else None)


BASES = {"f4-v4": _base(4, False, 4, False), "f2-drr-v3-rot": _base(2, True, 3, True),
         "f8-v1": _base(8, False, 1, False)}
_DIR = tempfile.mkdtemp(prefix="fuzz-fmf-")
COUNT = {"loaded": 0, "rejected": 0}


def _check(blob: bytes) -> None:
    path = os.path.join(_DIR, "case.btf")
    with open(path, "wb") as f:
        f.write(blob)
    tracemalloc.start()
    try:
        btf = read_btf(path, progress=False)
    except BTFFormatError as e:
        assert path in str(e)
        COUNT["rejected"] += 1
        return
    finally:
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        # Interpreter overhead plus a few temporaries of the (tiny) output and factors; a count
        # read from a corrupt header that drove an allocation would be far above this.
        assert peak < (1 << 20) + 64 * len(blob), peak
    COUNT["loaded"] += 1
    assert btf.data.ndim == 5 and btf.data.shape[4] == 3
    assert np.all(np.isfinite(btf.data)) and btf.data.min() >= 0


def _flips(n):
    return st.lists(st.tuples(st.integers(0, n - 1), st.integers(1, 255)), min_size=1, max_size=6)


FUZZ = settings(max_examples=150, deadline=2000, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.too_slow])


@pytest.mark.parametrize("name", sorted(BASES))
def test01_unmutated_bases_load(name):
    _check(BASES[name])
    assert COUNT["loaded"] >= 1


@pytest.mark.parametrize("name", sorted(BASES))
@FUZZ
@given(data=st.data())
def test02_byte_flips(name, data):
    blob = bytearray(BASES[name])
    for pos, x in data.draw(_flips(len(blob))):
        blob[pos] ^= x
    _check(bytes(blob))


@pytest.mark.parametrize("name", sorted(BASES))
@FUZZ
@given(data=st.data())
def test03_truncations_and_appends(name, data):
    blob = BASES[name]
    cut = data.draw(st.integers(0, len(blob)))
    tail = data.draw(st.binary(max_size=16))
    mutated = blob[:cut] + tail
    if mutated == blob:
        return
    _check(mutated)


@FUZZ
@given(data=st.data())
def test04_header_region_flips(data):
    # Most flips above land in factor bytes; concentrate on the header, direction table and sizes.
    blob = bytearray(BASES["f4-v4"])
    header_end = len(blob) - 4 * 3 * (1 + 27 + 6)
    for pos, x in data.draw(st.lists(st.tuples(st.integers(0, header_end - 1), st.integers(1, 255)),
                                     min_size=1, max_size=3)):
        blob[pos] ^= x
    _check(bytes(blob))
