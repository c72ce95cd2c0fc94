"""Structure-aware fuzzing of every reader (issue 18): base files, mutators and the judge.

One implementation, two users: the suite (``tests/test_fuzz_*.py``, a few
hundred cases per reader, seconds) and ``bench/fuzz.py`` (100,000 cases per
reader, each in a worker process with a deadline and a memory bound,
:mod:`fuzzing.runner`).

A case is ``(reader, seed)``: :func:`make_case` picks one of the reader's
valid base files and applies one to three mutations, all drawn from
``random.Random(f"{reader}:{seed}")``, so a case is regenerated exactly from
its two names.  :func:`judge` reads it the way the product does and returns
the outcome:

* ``loaded``: the reader returned, and every value it (and, for ``.mlvq``,
  the numpy decoder) produced is finite and within the stated bound;
* ``refused``: :class:`btfcore.errors.BTFFormatError` naming the case's
  file (or a file inside the case's folder) and a field;

or raises :class:`Failure` for anything else: another exception, a warning
(numpy's overflow warnings included), a refusal that names another file,
non-finite or out-of-bound values.  Deadlines and memory bounds are the
runner's business.
"""
from __future__ import annotations

import os
import random
import traceback
import types
import warnings

import numpy as np

from btfcore.errors import BTFFormatError

from . import btfc, fmf, folders, images, mlvq, selftest

FORMATS = {
    "mlvq": mlvq,
    "btfc": btfc,
    "fmf": fmf,
    "ubo2003": folders,
    "rgbe": types.SimpleNamespace(bases=images.rgbe_bases, load=images.rgbe_load,
                                  mutate=lambda rnd, base, files: _single(images.rgbe_mutate, rnd, files)),
    "exr": types.SimpleNamespace(bases=images.exr_bases, load=images.exr_load,
                                 mutate=lambda rnd, base, files: _single(images.exr_mutate, rnd, files)),
}
READERS = tuple(FORMATS)
FORMATS["selftest"] = selftest   # the harness's own test (tests/test_fuzz_runner.py), not a reader
#: What each reader is called as, for reports.
READER_NAMES = {"mlvq": "btfcore.mlvq_format.read_mlvq + codebooks.decode_texels",
                "btfc": "btfcore.container.open_btf + check_data",
                "fmf": "compressor.readers.read_btf (UBO2014 FMF)",
                "ubo2003": "compressor.readers.read_btf (image folder)",
                "rgbe": "compressor.readers.rgbe.read_rgbe",
                "exr": "compressor.readers.ubo2003.read_image (.exr)"}


def _single(fn, rnd, files):
    (key, blob), = files.items()
    out = blob
    how = []
    for _ in range(rnd.choice([1, 1, 1, 2, 3])):
        out, h = images.robust(fn, rnd, out)
        how.append(h)
    return {key: out}, "; ".join(how)


class Failure(Exception):
    """A case that neither loaded cleanly nor was refused with the documented error."""

    def __init__(self, kind: str, detail: str):
        self.kind, self.detail = kind, detail
        super().__init__(f"{kind}: {detail}")


_BASES: dict = {}


def bases(reader: str) -> list:
    """``[(name, files)]``: the reader's valid base files (built once per process)."""
    if reader not in _BASES:
        _BASES[reader] = FORMATS[reader].bases()
    return _BASES[reader]


class Case:
    """A mutated input: ``files`` maps relative paths to bytes (a path ending in ``/`` is a directory)."""

    def __init__(self, reader, seed, base, files, how):
        self.reader, self.seed, self.base, self.files, self.how = reader, seed, base, files, how

    @property
    def nbytes(self) -> int:
        return sum(len(b) for b in self.files.values())

    def write(self, root) -> str:
        """Write the case under ``root`` (emptied first); return the path to hand to the reader."""
        import shutil

        if os.path.isdir(root):
            shutil.rmtree(root)
        os.makedirs(root)
        for rel, data in self.files.items():
            p = os.path.join(root, rel)
            if rel.endswith("/"):
                os.makedirs(p, exist_ok=True)
                continue
            os.makedirs(os.path.dirname(p) or root, exist_ok=True)
            if os.path.isdir(p):
                continue
            with open(p, "wb") as f:
                f.write(data)
        if getattr(FORMATS[self.reader], "FOLDER", False):
            return root
        (rel,) = self.files
        return os.path.join(root, rel)


def make_case(reader: str, seed: int) -> Case:
    """The case ``seed`` of ``reader``: a base file and one to three mutations, reproducible."""
    if reader == "selftest":
        return Case(reader, seed, "selftest", selftest.case(seed), selftest.ACTIONS[seed % len(selftest.ACTIONS)])
    rnd = random.Random(f"{reader}:{seed}")
    name, files = rnd.choice(bases(reader))
    if seed < 0:  # negative seeds: the unmutated bases, in turn
        name, files = bases(reader)[(-seed - 1) % len(bases(reader))]
        return Case(reader, seed, name, dict(files), "unmutated")
    out, how = FORMATS[reader].mutate(rnd, name, dict(files))
    return Case(reader, seed, name, out, f"{name}: {how}")


def _names_case(e: BTFFormatError, path: str) -> bool:
    p = os.path.abspath(e.path)
    root = os.path.abspath(path)
    return p == root or p.startswith(root + os.sep)


def judge(reader: str, path: str) -> tuple:
    """Read ``path`` as ``reader`` does; ``("loaded", what)`` or ``("refused", field)``, else :class:`Failure`."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error")       # a numpy overflow warning is a silent wrong value
            with np.errstate(over="raise", invalid="raise", divide="raise"):
                out = FORMATS[reader].load(path)
    except BTFFormatError as e:
        if not _names_case(e, path):
            raise Failure("refusal names another file", str(e)[:300]) from None
        return "refused", e.field
    except MemoryError:
        raise Failure("memory", "MemoryError: " + traceback.format_exc(limit=-3)[-600:]) from None
    except Exception as e:  # noqa: BLE001  (anything else is what the fuzzer looks for)
        raise Failure("exception", f"{type(e).__name__}: {str(e)[:200]}\n" + traceback.format_exc(limit=-4)[-900:]) \
            from None
    for what, (arr, bound) in out.items():
        a = np.asarray(arr)
        if a.size and not np.all(np.isfinite(a)):
            raise Failure("non-finite", f"{what}: NaN or Inf")
        if bound is not None and a.size and float(a.max()) > bound:
            raise Failure("beyond the bound", f"{what}: {float(a.max())!r} > {bound!r}")
    return "loaded", ", ".join(f"{w} {np.shape(a)}" for w, (a, _) in out.items())
