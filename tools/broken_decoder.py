"""Show that the image-diff regression tolerances catch a broken decoder (not part of the suite).

Renders the regression sphere (tests/test_regression_images.py) with the
intact decoder and with a deliberately broken one, and prints MSSIM, relative
max error and CIEDE2000 (mean and 95th percentile over the sphere's pixels)
against the stored references, and whether the tests' tolerances fail it.
The breaks, each a context manager over ``mitsuba_btf.interpolate``:

* ``swap alpha<->beta`` and ``mirror beta``: ``interpolate.grid_axes`` reads the
  grid wrongly (a geometric error: luma sees it);
* ``chroma to its mean``: every decoded chroma point replaced by the mean
  chroma of the file's tensor (the material loses its colour variation, its
  luminance is intact);
* ``swap chroma coordinates``: the two chroma coordinates exchanged
  (``Cb/Y`` read as ``Cr/Y``: a hue shift at intact luminance).

Usage::

    .venv/bin/python tools/broken_decoder.py                 # the table, llvm_ad_rgb
    .venv/bin/python tools/broken_decoder.py --variant scalar_rgb
    .venv/bin/python tools/broken_decoder.py --run-tests "swap chroma coordinates"
        # runs tests/test_regression_images.py with that break installed: they must fail
"""
from __future__ import annotations

import argparse
import contextlib
import sys
import types
from functools import lru_cache
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT / "tests"), str(ROOT / "tools")]

from btfcore.llvm import configure as _wire_llvm  # noqa: E402
_wire_llvm()  # Dr.Jit's libLLVM before anything imports drjit
import numpy as np  # noqa: E402

from btfcore import colour# noqa: E402
from mitsuba_btf import interpolate  # noqa: E402

ORIGINAL_AXES = interpolate.grid_axes
ORIGINAL_COLOUR = interpolate.colour


def _swap_alpha_beta(wi, wo):
    a = ORIGINAL_AXES(wi, wo)
    return {**a, 2: a[1], 1: a[2]}


def _mirror_beta(wi, wo):
    a = ORIGINAL_AXES(wi, wo)
    i0, i1, w1 = a[1]
    return {**a, 1: (10 - i1, 10 - i0, w1)}


@contextlib.contextmanager
def _axes(fn):
    interpolate.grid_axes = fn
    try:
        yield
    finally:
        interpolate.grid_axes = ORIGINAL_AXES


@lru_cache(maxsize=None)
def mean_chroma(mlvq_file) -> tuple:
    """The mean of the decoded chroma over every grid sample of every texel of ``mlvq_file``."""
    from btfcore import parameterization as param
    from btfcore.codebooks import decode_at
    from btfcore.mlvq_format import read_mlvq

    m = read_mlvq(mlvq_file)
    g = np.meshgrid(*[np.arange(n) for n in param.GRID_SHAPE], indexing="ij")
    _, c = decode_at(m, np.arange(m.n_texels).reshape(-1, 1, 1, 1, 1), *g)
    return tuple(float(v) for v in c.reshape(-1, 2).mean(axis=0))


@contextlib.contextmanager
def _chroma(transform):
    """Decode with ``transform((c1, c2))`` in place of the chroma the file holds."""
    def lum_chroma_to_rgb(y, chroma, model, xp=None):
        if xp is None:  # numpy call: chroma is an (..., 2) array
            c = transform((chroma[..., 0], chroma[..., 1]))
            return ORIGINAL_COLOUR.lum_chroma_to_rgb(y, np.stack(np.broadcast_arrays(*c), axis=-1), model)
        return ORIGINAL_COLOUR.lum_chroma_to_rgb(y, transform(chroma), model, xp=xp)

    interpolate.colour = types.SimpleNamespace(lum_chroma_to_rgb=lum_chroma_to_rgb)
    try:
        yield
    finally:
        interpolate.colour = ORIGINAL_COLOUR


def broken(name: str, mlvq_file):
    """A context manager installing the break ``name`` (a key of :data:`BREAKS`) for ``mlvq_file``."""
    if name == "intact decoder":
        return contextlib.nullcontext()
    if name == "swap alpha<->beta":
        return _axes(_swap_alpha_beta)
    if name == "mirror beta":
        return _axes(_mirror_beta)
    if name == "chroma to its mean":
        c1, c2 = mean_chroma(str(mlvq_file))
        return _chroma(lambda c: (c[0] * 0.0 + c1, c[1] * 0.0 + c2))
    if name == "swap chroma coordinates":
        return _chroma(lambda c: (c[1], c[0]))
    raise KeyError(f"unknown break {name!r}; known: {', '.join(BREAKS)}")


BREAKS = ("intact decoder", "swap alpha<->beta", "mirror beta", "chroma to its mean", "swap chroma coordinates")
#: The two that only colour can catch (issue 13).
COLOUR_BREAKS = ("chroma to its mean", "swap chroma coordinates")


def table(variant: str = "llvm_ad_rgb") -> int:
    import test_regression_images as T

    mask = T.sphere_mask()
    print(f"variant {variant}; tolerances: {T.tolerances()}")
    for light in T.REG.LIGHTS:
        ref = np.load(T.REG.reference_path(light, variant))
        for name in BREAKS:
            with broken(name, T.REG.MLVQ_FILE):
                d = T.compare(ref, T.REG.render_sphere(T.REG.MLVQ_FILE, light, variant), mask)
            bad = T.failures(d)
            print(f"{light:6s} {name:24s} MSSIM {d['mssim']:.4f}  max err {d['max_err']:.4f}  "
                  f"ΔE mean {d['de_mean']:.4f}  p95 {d['de_p95']:.4f}  -> "
                  + (f"fails ({', '.join(bad)})" if bad else "passes"))
    return 0


def run_tests(name: str, extra=()) -> int:
    """pytest on tests/test_regression_images.py (the stored-reference tests) with break ``name`` installed."""
    import pytest

    import make_regression_data as REG  # noqa: F401  (same module object as the tests use)

    class Plugin:
        @pytest.hookimpl(hookwrapper=True)
        def pytest_runtest_call(self, item):
            with broken(name, ROOT / "tests" / "data" / "regression_wool.mlvq"):
                yield

    return int(pytest.main([str(ROOT / "tests" / "test_regression_images.py"), "-q", "-k", "test02",
                            "-p", "no:cacheprovider", *extra], plugins=[Plugin()]))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--variant", default="llvm_ad_rgb")
    ap.add_argument("--run-tests", metavar="BREAK", choices=BREAKS,
                    help="run the stored-reference tests with this break installed (exit status 1: they failed)")
    args, extra = ap.parse_known_args(argv)
    if args.run_tests:
        return run_tests(args.run_tests, extra)
    return table(args.variant)


if __name__ == "__main__":
    sys.exit(main())
