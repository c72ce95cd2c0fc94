"""Fuzzing the .mlvq reader: random byte flips, truncations and re-signed edits.

Every case must either load a valid MLVQ (every index in range, so decoding
cannot gather out of bounds) or raise :class:`BTFFormatError` naming the
file; never another exception, never a hang (hypothesis deadline), never an
allocation beyond what the file's size justifies (tracemalloc peak).

Case counts (``max_examples``) are fixed so the whole file runs in well under
30 s on one core: 5 strategies x 200 examples = 1000 cases per run.
"""
from __future__ import annotations

import os
import tracemalloc

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from compressor import codebooks as cbk
from compressor import mlvq_format as mf
from compressor.errors import BTFFormatError
from mlvq_samples import join_file, patch_section, random_mlvq, split_file

EXAMPLES = 200
FUZZ = settings(max_examples=EXAMPLES, deadline=2000, derandomize=True,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                       HealthCheck.function_scoped_fixture])
#: Peak allocation allowed while reading, per byte of file.  A 1-bit Huffman code legitimately
#: expands a byte into 8 uint32 indices (32 bytes) plus int64 decoding temporaries; anything
#: beyond this bound would mean sizes from the header were trusted before being checked.
ALLOC_PER_BYTE = 160
ALLOC_SLACK = 2 << 20


def _build(scheme):
    import tempfile

    m = random_mlvq(100 + scheme, scheme, scheme % 2 == 0, height=8, width=8, max_entries=40)
    with tempfile.TemporaryDirectory() as d:
        p = os.path.join(d, "s.mlvq")
        mf.write_mlvq(p, m)
        with open(p, "rb") as f:
            return f.read()


SAMPLES = {k: _build(k) for k in (1, 2, 3, 4)}
COUNTER = {"cases": 0, "loaded": 0, "refused": 0}


def _check(tmp_path, blob: bytes):
    p = tmp_path / "fuzz.mlvq"
    p.write_bytes(blob)
    COUNTER["cases"] += 1
    tracemalloc.start()
    try:
        m = mf.read_mlvq(p)
    except BTFFormatError as e:
        assert str(p) in str(e)
        COUNTER["refused"] += 1
        return
    finally:
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        assert peak <= ALLOC_PER_BYTE * len(blob) + ALLOC_SLACK, (peak, len(blob))
    COUNTER["loaded"] += 1
    m.validate()
    # the loaded codebooks decode without any out-of-range gather
    rgb = cbk.decode_texels(m, [0, m.n_texels - 1])
    assert rgb.shape[-1] == 3


schemes = st.sampled_from([1, 2, 3, 4])


@FUZZ
@given(schemes, st.lists(st.tuples(st.integers(0, 10 ** 9), st.integers(1, 255)), min_size=1, max_size=8))
def test01_byte_flips(tmp_path, scheme, flips):
    blob = bytearray(SAMPLES[scheme])
    for pos, x in flips:
        blob[pos % len(blob)] ^= x
    _check(tmp_path, bytes(blob))


@FUZZ
@given(schemes, st.integers(0, 10 ** 9), st.binary(max_size=40))
def test02_truncate_or_extend(tmp_path, scheme, cut, tail):
    blob = SAMPLES[scheme]
    _check(tmp_path, blob[:cut % (len(blob) + 1)] + tail)


@FUZZ
@given(schemes, st.data())
def test03_section_edits_resigned(tmp_path, scheme, data):
    """Payload damage behind a valid checksum: only the decoders' own checks stand in the way."""
    blob = SAMPLES[scheme]
    _, h, body = split_file(blob)
    s = data.draw(st.sampled_from(h["sections"]))
    sec = bytearray(body[s["offset"]:s["offset"] + s["bytes"]])
    op = data.draw(st.sampled_from(["flip", "cut", "grow"]))
    if op == "flip" and sec:
        for _ in range(data.draw(st.integers(1, 4))):
            sec[data.draw(st.integers(0, len(sec) - 1))] ^= data.draw(st.integers(1, 255))
    elif op == "cut":
        sec = sec[:data.draw(st.integers(0, len(sec)))]
    else:
        sec += data.draw(st.binary(min_size=1, max_size=16))
    _check(tmp_path, patch_section(blob, s["name"], bytes(sec)))


def _leaves(obj, path=()):
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield from _leaves(v, path + (k,))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            yield from _leaves(v, path + (i,))
    else:
        yield path


NASTY = st.one_of(st.sampled_from([0, 1, -1, 2, 2 ** 31, 2 ** 32 + 1, 2 ** 40, 10 ** 18, 10 ** 30, 0.5, -0.0,
                                   float("nan"), float("inf"), True, None, "x", [], {}]),
                  st.integers(-10 ** 6, 10 ** 6))


@FUZZ
@given(schemes, st.data())
def test04_header_edits_resigned(tmp_path, scheme, data):
    """Header fields set to hostile values behind a valid header checksum."""
    fields, h, body = split_file(SAMPLES[scheme])
    leaves = list(_leaves(h))
    for _ in range(data.draw(st.integers(1, 3))):
        path = data.draw(st.sampled_from(leaves))
        node = h
        for k in path[:-1]:
            node = node[k]
        old = node[path[-1]]
        new = data.draw(st.one_of(NASTY, st.just(old + 1 if isinstance(old, int) else old)))
        node[path[-1]] = new
    _check(tmp_path, join_file(fields, h, body))


@FUZZ
@given(schemes, st.integers(0, 10 ** 9), st.binary(min_size=1, max_size=12), st.booleans())
def test05_insert_delete(tmp_path, scheme, pos, chunk, delete):
    blob = SAMPLES[scheme]
    i = pos % len(blob)
    _check(tmp_path, blob[:i] + blob[i + len(chunk):] if delete else blob[:i] + chunk + blob[i:])


def test00_samples_load(tmp_path):
    """The unmodified samples load and use all three stream modes, so every refusal below is the mutation's doing."""
    seen = set()
    for k, blob in SAMPLES.items():
        p = tmp_path / f"s{k}.mlvq"
        p.write_bytes(blob)
        assert mf.read_mlvq(p).scheme == k
        modes = {s.get("mode") for s in split_file(blob)[1]["sections"]}
        assert {"fixed", "huffman"} <= modes
        seen |= modes
    assert "delta-huffman" in seen


def test99_report_case_count(capsys):
    """Prints how many fuzz cases ran in this process (run with ``-s`` to see it)."""
    with capsys.disabled():
        print(f"\nfuzz cases: {COUNTER['cases']} ({COUNTER['loaded']} loaded, {COUNTER['refused']} refused)")
    assert COUNTER["cases"] == 0 or COUNTER["loaded"] + COUNTER["refused"] == COUNTER["cases"]
