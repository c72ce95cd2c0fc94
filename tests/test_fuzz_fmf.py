"""Fuzzing the UBO2014 FMF reader with the shared field-level mutators (``tests/fuzzing/fmf.py``).

A base file is held as its list of fields (following the layout of
:mod:`fmf_writer`); a case sets any field to a hostile value of its type,
adds, drops or reorders blocks (views, channels, rotations, height map,
components, scalar size) with their counts kept consistent or not, repairs
the header's byte size (the format's only integrity field) or not, and may
add raw byte damage.  Every case must load (finite, non-negative values) or
be refused with a ``BTFFormatError`` naming the file, within the worker's
deadline and memory bound.  The suite's share of ``bench/fuzz.py``.
"""
from __future__ import annotations

import numpy as np

import fuzzing
from compressor.readers import read_btf
from fmf_writer import expected_values
from fuzzing import fmf, runner

CASES = 800


def test00_bases_load_as_the_documented_formula_says(tmp_path):
    for name, files in fuzzing.bases("fmf"):
        p = tmp_path / f"{name}.btf"
        p.write_bytes(files["case.btf"])
        f = {x.name: x for x in fmf.base_fields()[name]}
        drr = f["drr"].value if "drr" in f else False
        u = np.asarray(f["U"].value, dtype=f["U"].kind).astype(np.float64)
        sv = np.asarray(f["SV"].value, dtype=f["SV"].kind).astype(np.float64)
        want = np.maximum(expected_values(u, sv, fmf.SHAPE, bool(drr)), 0)
        got = read_btf(str(p), progress=False).data
        np.testing.assert_allclose(got, want, rtol=2e-3 if f["U"].kind == "<f2" else 1e-5, atol=1e-6, err_msg=name)


def test01_fuzz_cases_load_or_are_refused():
    with runner.Runner(["fmf"]) as run:
        s = run.run("fmf", range(CASES))
    print("\n" + s.line())
    s.assert_clean(min_fields=20)
