"""How many candidate pairs the encoder's bounds rule out before the exact score, per book.

The walk (:mod:`compressor.vq.walk`) scores a pair exactly only where its
SSIM bound (:func:`compressor.vq.score.ssim_bound`) reaches the level's
threshold, or, in a chroma book, where its colour shift
(:func:`compressor.vq.chroma.shift_bound`) is within the tolerance.  This
compresses a crop of a resampled input in each scheme asked for, with the
default settings, and prints for every book the pairs that met a bound, the
share it ruled out, and the share of matched nodes (what passes the exact
score).  The bounds never change a decision (tests/test_ssim.py,
tests/test_vq.py); this says how much work they save.

Usage::

    .venv/bin/python bench/bounds.py --input wool64-res.btfc --crop 32 --schemes 4d 2d
"""
from __future__ import annotations

import argparse
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import _record  # noqa: E402  bench/_record.py


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--input", required=True, help="resampled .btfc")
    ap.add_argument("--crop", type=int, default=32, help="top-left crop of CROP x CROP texels (default 32)")
    ap.add_argument("--schemes", nargs="+", default=["4d", "2d"])
    _record.add_option(ap, "bounds")
    a = ap.parse_args(argv)

    from btfcore.container import open_btf
    from btfcore.errors import BTFFormatError
    from compressor.vq import EncoderSettings, compress

    started = _record.start()
    try:
        btf = open_btf(a.input)
    except (BTFFormatError, OSError) as e:
        raise SystemExit(f"bounds: {e}") from None
    data = np.asarray(btf.data[: a.crop, : a.crop])
    rows, figures = [], {"input": os.path.basename(a.input), "crop": a.crop, "schemes": {}}
    for scheme in a.schemes:
        k = int(scheme.rstrip("d"))
        m = compress(data, EncoderSettings(scheme=k), backend="numpy", hdr=btf.hdr)
        st = m.metadata["match_stats"]
        figures["schemes"][scheme] = st
        print(f"{scheme}  {m.metadata['time_s']:.1f} s")
        print(f"{'book':>5} {'pairs bounded':>14} {'ruled out':>10} {'nodes matched':>14}")
        for book, s in st.items():
            if not s.get("bounded"):
                continue
            out = s["ruled_out"] / s["bounded"]
            matched = s["matched"] / s["searched"] if s["searched"] else float("nan")
            print(f"{book:>5} {s['bounded']:>14,} {100 * out:>9.1f}% {100 * matched:>13.1f}%")
            rows.append([scheme, book, f"{s['bounded']:,}", f"{100 * out:.1f} %", f"{100 * matched:.1f} %"])
    note = (f"Top-left {a.crop} x {a.crop} texels of {figures['input']}, default settings, numpy backend. "
            "Pairs bounded: every pair a bound applies to (match, group, dedup, follower check); ruled out: "
            "those scored no further; nodes matched: searched nodes that an existing entry passed.")
    _record.save(a.record, figures, {"bounds": _record.table(
        ["scheme", "book", "pairs bounded", "ruled out", "nodes matched"], rows, note)}, started)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
