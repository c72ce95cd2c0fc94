"""Show that the image-diff regression tolerances catch a broken decoder (not part of the suite).

Renders the regression sphere (tests/test_regression_images.py) in llvm_ad_rgb
with the intact decoder and with ``mitsuba_btf.decode.grid_axes`` monkeypatched
to (a) swap the alpha and beta axes, (b) mirror the beta axis, and prints MSSIM
and relative max error against the stored references::

    .venv/bin/python tools/broken_decoder.py
"""
from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT / "tests"), str(ROOT / "tools")]

import compressor  # noqa: E402,F401  (LLVM wiring before mitsuba)
import numpy as np  # noqa: E402

import test_regression_images as T  # noqa: E402
from mitsuba_btf import decode  # noqa: E402

ORIGINAL = decode.grid_axes


def _swap_alpha_beta(wi, wo):
    a = ORIGINAL(wi, wo)
    return {**a, 2: a[1], 1: a[2]}


def _mirror_beta(wi, wo):
    a = ORIGINAL(wi, wo)
    i0, i1, w1 = a[1]
    return {**a, 1: (10 - i1, 10 - i0, w1)}


BREAKS = {"intact decoder": ORIGINAL, "swap alpha<->beta": _swap_alpha_beta, "mirror beta": _mirror_beta}


def main(variant: str = "llvm_ad_rgb") -> int:
    for light in T.REG.LIGHTS:
        ref = np.load(T.REG.reference_path(light, variant))
        for name, fn in BREAKS.items():
            decode.grid_axes = fn
            try:
                s, e = T.compare(ref, T.REG.render_sphere(T.REG.MLVQ_FILE, light, variant))
            finally:
                decode.grid_axes = ORIGINAL
            verdict = "fails" if (s < T.MIN_MSSIM or e > T.MAX_ERR) else "passes"
            print(f"{light:6s} {name:18s} MSSIM {s:.4f}  max err {e:.4f}  -> {verdict} "
                  f"(tolerances MSSIM >= {T.MIN_MSSIM}, max err <= {T.MAX_ERR})")
    return 0


if __name__ == "__main__":
    sys.exit(main(*sys.argv[1:]))
