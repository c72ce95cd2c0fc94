"""Fuzzing the ``.mlvq`` reader with the shared structure-aware mutators (``tests/fuzzing/``).

The suite's share of ``bench/fuzz.py`` (which runs 100,000 cases per reader):
the same mutators (header fields of every type behind a re-signed CRC,
prefix fields, section payloads and Huffman stream fields with their CRCs
re-signed, codes and float16 chroma at their extremes, section reordering,
truncation, extension, raw bytes), the same judge and the same worker with a
deadline and a memory bound.  Every case must load (and decode, with the
numpy decoder, to finite values within the bound of docs/format.md) or be
refused with a ``BTFFormatError`` naming the file.

An in-process pass also checks the tracemalloc peak of reading against the
file size (docs/format.md, validation step 5).
"""
from __future__ import annotations

import tracemalloc

import pytest

import fuzzing
from btfcore import mlvq_format as mf
from btfcore.errors import BTFFormatError
from fuzzing import runner
from mlvq_samples import split_file

CASES = 600
#: Peak allocation allowed while reading, per byte of file.  A 1-bit Huffman code legitimately
#: expands a byte into 8 uint32 indices (32 bytes) plus int64 decoding temporaries; anything
#: beyond this bound would mean sizes from the header were trusted before being checked.
ALLOC_PER_BYTE = 160
ALLOC_SLACK = 2 << 20


def test00_bases_load_and_use_every_stream_mode(tmp_path):
    """The unmutated bases load and use all four stream modes, so every refusal below is a mutation's doing."""
    seen = set()
    for name, files in fuzzing.bases("mlvq"):
        p = tmp_path / f"{name}.mlvq"
        p.write_bytes(files["case.mlvq"])
        assert fuzzing.judge("mlvq", str(p))[0] == "loaded", name
        seen |= {s.get("mode") for s in split_file(files["case.mlvq"])[1]["sections"]}
    assert {"fixed", "huffman", "delta-huffman", "context"} <= seen


def test01_fuzz_cases_load_or_are_refused():
    with runner.Runner(["mlvq"]) as run:
        s = run.run("mlvq", range(CASES))
    print("\n" + s.line())
    s.assert_clean(min_fields=25)   # structure-aware: refusals from many checks, not from the CRC alone


@pytest.mark.parametrize("seeds", [range(0, 300)])
def test02_reading_allocates_no_more_than_the_file_justifies(tmp_path, seeds):
    for seed in seeds:
        c = fuzzing.make_case("mlvq", seed)
        path = c.write(str(tmp_path / "case"))
        tracemalloc.start()
        try:
            mf.read_mlvq(path)
        except BTFFormatError:
            pass
        finally:
            peak = tracemalloc.get_traced_memory()[1]
            tracemalloc.stop()
        assert peak <= ALLOC_PER_BYTE * c.nbytes + ALLOC_SLACK, (seed, c.how, peak, c.nbytes)
