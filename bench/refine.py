"""What refinement after the online pass buys: C.R.4, entries and time per variant, the promise checked.

Each input is compressed once by the online pass (``EncoderSettings(refine=0)``); every variant then
refines that same result (:func:`compressor.vq.refine.refine`), so the figures differ only by the
refinement.  Per variant: C.R.4, HC, the entries of every luminance book, the refinement's time beside
the online pass's, and the texel promise re-checked independently (vector SSIM of
:mod:`compressor.ssim` and the energy error of :mod:`compressor.metrics` on the decoded file, as
tests/test_encoder.py does).  ``--save DIR`` writes each variant's ``.mlvq`` (for ``mlvq evaluate``).

Example::

    python bench/refine.py --inputs wool=wool32r.btfc metal=metal32r.btfc --scheme 4d --quality 0.9 \\
        --variants none merge1 lloyd+merge1 lloyd+merge2 --save bench-out/refine
"""
from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
import _record  # noqa: E402

#: Variants: (passes, lloyd, merge, max_uses); "lloyd+mergeN" is what ``refine=N`` runs.
VARIANTS = {
    "none": (0, False, False, 3),
    "merge1-u1": (1, False, True, 1),
    "merge1": (1, False, True, 3),
    "lloyd1": (1, True, False, 3),
    "lloyd+merge1": (1, True, True, 3),
    "lloyd+merge2": (2, True, True, 3),
    "lloyd+merge3": (3, True, True, 3),
}


def promise(m, y):
    """Least texel SSIM and largest energy error of the decoded luminance (independent of the encoder)."""
    from btfcore import parameterization as param
    from btfcore.codebooks import decode_at
    from compressor.metrics import energy_error
    from compressor.ssim import vector_ssim

    g = np.meshgrid(*[np.arange(n) for n in param.GRID_SHAPE], indexing="ij")
    smin, emax = 1.0, 0.0
    for t0 in range(0, m.n_texels, 64):
        tt = np.arange(t0, min(m.n_texels, t0 + 64))
        y1, _ = decode_at(m, tt.reshape(-1, 1, 1, 1, 1), *g)
        y1 = y1.reshape(len(tt), -1)
        s = np.array([vector_ssim(y[i:i + 1], y1[j:j + 1])[0, 0] for j, i in enumerate(tt)])
        smin = min(smin, float(s.min()))
        emax = max(emax, float(np.abs(energy_error(y[tt], y1)).max()))
    return smin, emax


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--inputs", nargs="+", required=True, metavar="NAME=PATH", help="resampled .btfc inputs")
    ap.add_argument("--scheme", default="4d")
    ap.add_argument("--quality", type=float, nargs="+", default=[0.9])
    ap.add_argument("--variants", nargs="+", default=["none", "merge1", "lloyd+merge1", "lloyd+merge2"],
                    choices=sorted(VARIANTS))
    ap.add_argument("--save", default=None, metavar="DIR", help="write every variant's .mlvq here")
    _record.add_option(ap, "")
    a = ap.parse_args(argv)
    from btfcore import colour
    from btfcore.mlvq_format import write_mlvq
    from btfcore.sizes import size_report
    from compressor.readers import read_btf
    from compressor.vq import EncoderSettings, compress
    from compressor.vq.refine import refine
    from compressor.vq.source import texels

    started = _record.start()
    rows, figs = [], []
    for spec in a.inputs:
        name, path = spec.split("=", 1)
        btf = read_btf(path)
        data = texels(btf)
        model = colour.default_model(btf.hdr)
        y = np.concatenate([colour.rgb_to_lum_chroma(np.asarray(data[i:i + 256], np.float32).reshape(
            len(data[i:i + 256]), -1, 3), model)[0] for i in range(0, len(data), 256)]).astype(np.float32)
        for q in a.quality:
            s = EncoderSettings(scheme=a.scheme, quality=q)
            m0 = compress(btf, s, backend="numpy", progress=False)
            t = {int(k) if k.isdigit() else k: v for k, v in m0.metadata["thresholds"].items()}
            for v in a.variants:
                passes, lloyd, merge, uses = VARIANTS[v]
                t0 = time.perf_counter()
                m = refine(m0, y, t, passes, hdr=btf.hdr, lloyd=lloyd, merge=merge, max_uses=uses)
                dt = time.perf_counter() - t0
                r = size_report(m)
                smin, emax = promise(m, y)
                sizes = m.codebook_sizes()
                f = {"material": name, "scheme": s.scheme, "quality": q, "variant": v, "cr4": r["cr4"],
                     "hc": r["hc"], "cr4_bytes": r["cr4_bytes"], "sizes": sizes,
                     "online_s": m0.metadata["time_s"], "refine_s": dt, "texel_ssim_min": smin,
                     "energy_max": emax, "threshold": t[4], "energy_bound": t["energy"],
                     "steps": m.metadata.get("refine", {}).get("steps")}
                figs.append(f)
                lum = " / ".join(str(sizes.get(f"P{lv}", "")) for lv in range(1, s.scheme + 1))
                rows.append([name, f"{s.scheme}D", f"{q:g}", v, _record.ratio(r["cr4"]),
                             _record.ratio(r["hc"]), lum, f"{m0.metadata['time_s']:.0f} s",
                             f"{dt:.1f} s", f"{smin:.4f}", f"{emax:.4f}"])
                print(" | ".join(rows[-1]), flush=True)
                if a.save:
                    os.makedirs(a.save, exist_ok=True)
                    write_mlvq(os.path.join(a.save, f"{name}_{s.scheme}d_q{q:g}_{v}.mlvq"), m)
    if a.record:
        tab = _record.table(["material", "scheme", "q", "refinement", "C.R.4", "HC", "P1 / .. / Pk entries",
                             "online pass", "refinement", "least texel SSIM", "largest energy error"], rows,
                            "Each input compressed once by the online pass; every variant refines that result. "
                            "The promise re-checked on the decoded file (compressor.ssim, compressor.metrics).")
        _record.save(a.record, {"points": figs}, {"refine": tab}, started)
    return 0


if __name__ == "__main__":
    sys.exit(main())
