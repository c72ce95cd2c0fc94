"""Image-diff regression: renders of a sphere from a checked-in .mlvq against checked-in references.

The data in ``tests/data/`` comes from ``tools/make_regression_data.py``: a
4 x 4 texel ``wool`` material compressed in the 2D scheme, and 64 x 64, 4 spp,
seed 0 renders of a sphere under a point light and an environment map, per
variant.  Rendering the same file with the same seed must reproduce them:

* MSSIM (compressor.metrics.mssim, exposure from the reference) at least
  ``MIN_MSSIM`` and
* the largest absolute difference of the linear images at most ``MAX_ERR``
  times the reference's 99th percentile.

Same variant, same seed and same file give the same samples, so the renders
agree up to floating-point reordering (measured: MSSIM 1.0, max error below
1e-4 relative); the tolerances leave room for other CPUs and compilers while
a decoder that reads the grid wrongly (e.g. two axes swapped) fails them by
far (measured in the closing note of the evaluation issue).
"""
from __future__ import annotations

import importlib.util
import sys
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


def compare(reference: np.ndarray, image: np.ndarray) -> tuple[float, float]:
    """(MSSIM, max |difference| relative to the reference's 99th percentile)."""
    score = M.mssim(reference, image, exposure=M.auto_exposure(reference))
    scale = float(np.percentile(reference, 99))
    return score, M.max_abs_error(reference, image) / scale


def test01_checked_in_data_is_small_and_valid():
    from compressor import mlvq_format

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
    img = REG.render_sphere(REG.MLVQ_FILE, light, variant)
    score, err = compare(ref, img)
    assert score >= MIN_MSSIM, f"MSSIM {score:.4f} below {MIN_MSSIM}"
    assert err <= MAX_ERR, f"max error {err:.4f} of the reference's 99th percentile, above {MAX_ERR}"


def test03_comparison_detects_a_different_material():
    # The same scene from the uncompressed-looking constant BTF must fail the
    # tolerances: they are tight enough to see a change of material.
    ref = np.load(REG.reference_path("point", "llvm_ad_rgb"))
    grey = ref.mean(axis=-1, keepdims=True) * np.ones((1, 1, 3), np.float32)
    flipped = ref[:, ::-1]
    for other in (grey, flipped):
        score, err = compare(ref, other)
        assert score < MIN_MSSIM or err > MAX_ERR
