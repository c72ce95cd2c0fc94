"""Fuzzing the ``.btfc``, image-folder, RGBE and OpenEXR readers with the shared mutators (``tests/fuzzing/``).

* ``btfc``: header fields of every type behind a re-signed CRC, shapes
  claiming up to 2**40 texels, hostile data values (the container has no
  data checksum: :func:`btfcore.container.check_data` reads them), padding,
  prefix fields, raw bytes;
* ``ubo2003``: UBO2003, UTIA and ATRIUM folders (JPEG, PNG, EXR, RGBE):
  images dropped, duplicated under equivalent names, renamed to hostile
  angles, moved between view folders, mixed formats and sizes, stray files,
  and each image's own structure (PNG chunks with CRCs re-signed and zlib
  streams rebuilt, JPEG segments, EXR attributes and chunk tables, RGBE
  lines and run lengths);
* ``rgbe`` and ``exr``: the single-image readers on their own.

Every case must load (finite values) or be refused with a ``BTFFormatError``
naming the file or a file inside the folder, within the worker's deadline and
memory bound.  The suite's share of ``bench/fuzz.py``.
"""
from __future__ import annotations

import pytest

import fuzzing
from fuzzing import runner

CASES = {"btfc": 800, "ubo2003": 400, "rgbe": 800, "exr": 800}
MIN_FIELDS = {"btfc": 12, "ubo2003": 8, "rgbe": 5, "exr": 2}


@pytest.fixture(scope="module")
def run():
    with runner.Runner(sorted(CASES)) as r:
        yield r


@pytest.mark.parametrize("reader", sorted(CASES))
def test01_bases_load(tmp_path, reader):
    for name, _ in fuzzing.bases(reader):
        seed = -1 - [n for n, _ in fuzzing.bases(reader)].index(name)
        c = fuzzing.make_case(reader, seed)
        assert c.base == name
        assert fuzzing.judge(reader, c.write(str(tmp_path / name)))[0] == "loaded", name


@pytest.mark.parametrize("reader", sorted(CASES))
def test02_fuzz_cases_load_or_are_refused(run, reader):
    s = run.run(reader, range(CASES[reader]))
    print("\n" + s.line())
    s.assert_clean(MIN_FIELDS[reader])
