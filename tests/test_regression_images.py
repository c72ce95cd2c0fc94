"""Image-diff regression: renders of a sphere from a checked-in .mlvq against checked-in references.

The data in ``tests/data/`` comes from ``tools/make_regression_data.py``: a
4 x 4 texel ``wool`` material compressed in the 2D scheme, and 64 x 64, 4 spp,
seed 0 renders of a sphere under a point light and an environment map, per
variant.  Rendering the same file with the same seed must reproduce them:

* MSSIM (compressor.metrics.mssim, exposure from the reference) at least
  ``MIN_MSSIM``,
* the largest absolute difference of the linear images at most ``MAX_ERR``
  times the reference's 99th percentile, and
* CIEDE2000 (compressor.metrics.delta_e) over the sphere's pixels
  (:func:`sphere_mask`, from the geometry) at most ``MAX_DE_MEAN`` on average
  and ``MAX_DE_P95`` at the 95th percentile.

Same variant, same seed and same file give the same samples, so the renders
agree up to floating-point reordering (measured: bit-identical here; MSSIM
1.0, max error below 1e-4 relative elsewhere); the tolerances leave room for
other CPUs and compilers while a decoder that reads the grid wrongly (e.g.
two axes swapped) fails them by far (``tools/broken_decoder.py``).

The ΔE tolerances (0.1 mean, 0.3 p95; a just-noticeable difference is about
1) are what catches a decoder that keeps luminance and breaks colour, which
the luma MSSIM cannot see (test04): chroma collapsed to the file's mean chroma
scores ΔE mean 0.37-0.38 and p95 0.45 (MSSIM 0.9998), the two chroma
coordinates swapped 21 and 25 (MSSIM 0.9995), against 0.000 for the intact
decoder.  Numerical noise stays far inside (test05): 1e-4 relative noise on
every value, the bound of float reordering, gives ΔE mean 0.006, and even
1e-3 gives 0.06.
"""
from __future__ import annotations

import importlib.util
import sys
from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest

from compressor import metrics as M

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("make_regression_data", ROOT / "tools" / "make_regression_data.py")
REG = importlib.util.module_from_spec(_spec)
sys.modules.setdefault("make_regression_data", REG)
_spec.loader.exec_module(REG)

MIN_MSSIM = 0.99
MAX_ERR = 0.05
MAX_DE_MEAN = 0.1
MAX_DE_P95 = 0.3


def tolerances() -> str:
    return (f"MSSIM >= {MIN_MSSIM}, max err <= {MAX_ERR}, ΔE mean <= {MAX_DE_MEAN}, "
            f"ΔE p95 <= {MAX_DE_P95}")


@lru_cache(maxsize=None)
def sphere_mask() -> np.ndarray:
    """The sphere's pixels in the regression scene (geometry only: the same for both lights and variants)."""
    import mitsuba as mi

    from compressor.evaluate.masks import coverage

    mi.set_variant("llvm_ad_rgb")
    import mitsuba_btf

    mitsuba_btf.register()
    scene = mi.load_dict(REG.sphere_scene(REG.MLVQ_FILE, "point"))
    return coverage(scene) >= 0.5


def compare(reference: np.ndarray, image: np.ndarray, mask=None) -> dict:
    """MSSIM, max |difference| relative to the reference's 99th percentile, CIEDE2000 mean and p95 over ``mask``."""
    e = M.auto_exposure(reference)
    de = M.delta_e(reference, image, exposure=e, mask=mask)
    return {"mssim": M.mssim(reference, image, exposure=e),
            "max_err": M.max_abs_error(reference, image) / float(np.percentile(reference, 99)),
            "de_mean": de["mean"], "de_p95": de["p95"]}


def failures(d: dict) -> list[str]:
    """The tolerances that ``d`` (from :func:`compare`) breaks."""
    return ([f"MSSIM {d['mssim']:.4f} < {MIN_MSSIM}"] * (d["mssim"] < MIN_MSSIM)
            + [f"max err {d['max_err']:.4f} > {MAX_ERR}"] * (d["max_err"] > MAX_ERR)
            + [f"ΔE mean {d['de_mean']:.3f} > {MAX_DE_MEAN}"] * (d["de_mean"] > MAX_DE_MEAN)
            + [f"ΔE p95 {d['de_p95']:.3f} > {MAX_DE_P95}"] * (d["de_p95"] > MAX_DE_P95))


def test01_checked_in_data_is_small_and_valid():
    from btfcore import mlvq_format

    assert REG.MLVQ_FILE.is_file(), "run tools/make_regression_data.py"
    assert REG.MLVQ_FILE.stat().st_size < 200_000
    m = mlvq_format.read_mlvq(REG.MLVQ_FILE)
    assert (m.height, m.width, m.scheme) == (REG.TEXELS, REG.TEXELS, 2)
    for light in REG.LIGHTS:
        for v in REG.VARIANTS:
            ref = np.load(REG.reference_path(light, v))
            assert ref.shape == (REG.RESOLUTION, REG.RESOLUTION, 3) and ref.dtype == np.float32
            # The sphere is lit and not saturated: the comparison has something to see.
            assert np.isfinite(ref).all() and ref.mean() > 1e-3 and (ref > 0).mean() > 0.2


@pytest.mark.parametrize("light", REG.LIGHTS)
def test02_sphere_render_matches_reference(variant, light):
    ref = np.load(REG.reference_path(light, variant))
    mask = sphere_mask()
    img = REG.render_sphere(REG.MLVQ_FILE, light, variant)
    bad = failures(compare(ref, img, mask))
    assert not bad, "; ".join(bad)


def test03_comparison_detects_a_different_material():
    # The same scene from the uncompressed-looking constant BTF must fail the
    # tolerances: they are tight enough to see a change of material.
    ref = np.load(REG.reference_path("point", "llvm_ad_rgb"))
    grey = ref.mean(axis=-1, keepdims=True) * np.ones((1, 1, 3), np.float32)
    flipped = ref[:, ::-1]
    for other in (grey, flipped):
        assert failures(compare(ref, other, sphere_mask()))


_bspec = importlib.util.spec_from_file_location("broken_decoder", ROOT / "tools" / "broken_decoder.py")


@pytest.mark.parametrize("light", REG.LIGHTS)
def test04_colour_breaks_fail_on_colour_alone(light):
    # The decoders of tools/broken_decoder.py that keep luminance and break
    # chroma (collapsed to its mean; the two coordinates swapped) must fail:
    # MSSIM, computed on luma, passes them, so the ΔE tolerances must catch them.
    B = sys.modules.get("broken_decoder")
    if B is None:
        B = importlib.util.module_from_spec(_bspec)
        sys.modules["broken_decoder"] = B
        _bspec.loader.exec_module(B)
    variant = "llvm_ad_rgb"
    ref = np.load(REG.reference_path(light, variant))
    for name in B.COLOUR_BREAKS:
        with B.broken(name, REG.MLVQ_FILE):
            d = compare(ref, REG.render_sphere(REG.MLVQ_FILE, light, variant), sphere_mask())
        assert d["mssim"] >= MIN_MSSIM, f"{name}: MSSIM {d['mssim']:.4f} (expected luma to be blind to it)"
        assert d["de_mean"] > 2 * MAX_DE_MEAN and d["de_p95"] > MAX_DE_P95, f"{name}: {d}"
    # and the decoder is intact again afterwards
    assert not failures(compare(ref, REG.render_sphere(REG.MLVQ_FILE, light, variant), sphere_mask()))


def test05_colour_tolerance_leaves_room_for_numerical_noise():
    # Relative noise of 1e-3 on every value (ten times the float-reordering
    # differences measured between runs) passes every tolerance; 1e-2 fails
    # on colour although MSSIM and max error still pass it.
    rng = np.random.default_rng(5)
    for light in REG.LIGHTS:
        ref = np.load(REG.reference_path(light, "llvm_ad_rgb"))
        small = ref * (1 + 1e-3 * rng.standard_normal(ref.shape)).astype(np.float32)
        assert not failures(compare(ref, small, sphere_mask()))
        large = compare(ref, ref * (1 + 1e-2 * rng.standard_normal(ref.shape)).astype(np.float32), sphere_mask())
        assert large["mssim"] >= MIN_MSSIM and large["max_err"] <= MAX_ERR and large["de_mean"] > MAX_DE_MEAN
