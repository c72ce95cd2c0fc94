"""What a chroma tolerance means in CIEDE2000: the basis of :data:`compressor.vq.chroma.UNIT`.

For a set of linear RGB colours (mid-grey, and the mean colour of each
resampled material given with ``--inputs``) it shifts the chroma by a fixed
amount in each colour model (``ycbcr-ratio`` by 0.01 along each chroma axis
and both diagonals, ``luv-ratio`` by 0.01 x UNIT), keeps the luminance, and
prints the CIEDE2000 ΔE of the shifted colour against the original
(:func:`compressor.metrics.delta_e_map`, the evaluation's own tone map at
exposure 0 applied to both).  One unit of the user's tolerance should mean
about the same ΔE in both models.

Usage::

    .venv/bin/python bench/chroma_unit.py --inputs wool64r.btfc metal64r.btfc fabric64r.btfc

Nothing here is a test.
"""
from __future__ import annotations

import argparse
import sys

import numpy as np

import _record  # bench/_record.py: the figures kept as docs/results/NAME.json


def main(argv=None) -> int:
    from btfcore import colour
    from btfcore.container import open_btf
    from compressor.metrics import delta_e_map
    from compressor.vq.chroma import UNIT

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--inputs", nargs="*", default=[], help="resampled .btfc files (their mean colour is used)")
    ap.add_argument("--shift", type=float, default=0.01, help="shift in user units (default 0.01)")
    _record.add_option(ap, "chroma-unit")
    args = ap.parse_args(argv)
    started = _record.start()
    colours = [("mid-grey", np.array([0.18, 0.18, 0.18]))]
    for p in args.inputs:
        b = open_btf(p)
        d = np.asarray(b.data[::8, ::8], np.float64).reshape(-1, 3)
        mean = d.mean(axis=0)
        colours.append((p.rsplit("/", 1)[-1], 0.18 * mean / max(mean.mean(), 1e-12)))  # the hue at mid exposure
    dirs = np.array([[1, 0], [0, 1], [-1, 0], [0, -1], [0.7071, 0.7071], [-0.7071, 0.7071]])
    print(f"ΔE00 of a chroma shift of {args.shift} user units (luminance kept), mean / max over 6 directions\n")
    print("| colour (linear RGB) | " + " | ".join(f"{m} (shift {args.shift * UNIT[m]:g})" for m in colour.MODELS) + " |")
    print("|---|" + "---|" * len(colour.MODELS))
    rows = []
    for name, rgb in colours:
        cells = []
        for m in colour.MODELS:
            y, c = colour.rgb_to_lum_chroma(rgb.reshape(1, 1, 3).astype(np.float32), m)
            c2 = c[None] + (args.shift * UNIT[m] * dirs)[:, None, None, :].astype(np.float32)
            out = colour.lum_chroma_to_rgb(np.repeat(y[None], len(dirs), 0), c2, m)
            a = np.repeat(rgb.reshape(1, 1, 3), len(dirs), 0).astype(np.float32)
            de = delta_e_map(a, np.asarray(out, np.float32).reshape(len(dirs), 1, 3)).ravel()
            cells.append(f"{de.mean():.2f} / {de.max():.2f}")
        print(f"| {name} ({', '.join(f'{v:.3f}' for v in rgb)}) | " + " | ".join(cells) + " |")
        rows.append((f"{name} ({', '.join(f'{v:.3f}' for v in rgb)})", *cells))
    _record.save(args.record, {"shift": args.shift, "unit": dict(UNIT), "rows": rows},
                 {"unit": _record.table(["colour (linear RGB)"] + [f"{m} (shift {args.shift * UNIT[m]:g})"
                                                                   for m in colour.MODELS], rows,
                                        f"ΔE00 of a chroma shift of {args.shift} user units (luminance kept), "
                                        "mean / max over 6 directions.")}, started)
    return 0


if __name__ == "__main__":
    sys.exit(main())
