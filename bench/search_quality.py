"""Search quality: the candidate index against exhaustive search, on the same input, in one run.

For each crop size it compresses the top-left N x N texels twice with one
codebook set, once with the index proposing ``--preselect`` candidates per node
(the default) and once exhaustively (``preselect=0``: exact SSIM against every
entry, the reference), and prints C.R.4, HC, the codebook sizes, the tensor
errors of the fidelity measures (:func:`compressor.metrics.tensor_errors`:
relative RMS, mean and worst texel SSIM, chroma ΔE) and the time of each, then
the C.R.4 difference in percent.  With ``--audit N`` the indexed run also
scores every N-th searched node exhaustively and prints, per codebook, how often
the index's candidates contained the exhaustive match (recall), which is
affordable where the whole exhaustive run is not.

Usage::

    .venv/bin/python bench/search_quality.py --input wool64r.btfc --sizes 32 64 --quality 0.9

Every run is cached under ``.cache/bench/search_quality/`` (key: input file,
crop, settings, a digest of the encoder source), and each compression
checkpoints there every two minutes (``KEY.ckpt``), so an interrupted sweep,
or an exhaustive run at 64 x 64 that takes hours, resumes where it was
stopped when the same command is run again.  Nothing here is a test.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import os
import subprocess
import sys
import time

import _record  # bench/_record.py: the figures kept as docs/results/NAME.json

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CACHE = os.path.join(ROOT, ".cache", "bench", "search_quality")

CHILD = r"""
import sys, time, json
import numpy as np
from btfcore.container import open_btf
from compressor.vq import EncoderSettings, compress
from btfcore.sizes import size_report
from compressor.metrics import tensor_errors
path, n, q, scheme, preselect, audit = sys.argv[1], int(sys.argv[2]), float(sys.argv[3]), int(sys.argv[4]), int(sys.argv[5]), int(sys.argv[6])
extra = json.loads(sys.argv[7])
from compressor.vq import sketch
if extra.get("joint_lum_rms") is not None:
    sketch.JOINT_LUM_RMS = float(extra["joint_lum_rms"])
btf = open_btf(path)
data = np.asarray(btf.data[:n, :n], np.float32)
t0 = time.perf_counter()
ckpt = extra.get("checkpoint")
settings = EncoderSettings(scheme=scheme, quality=q, preselect=preselect, chroma_mode=extra.get("chroma_mode", "bias"),
                           thresholds={(int(k) if k.isdigit() else k): v for k, v in extra.get("thresholds", {}).items()})
m = compress(data, settings, backend="numpy", progress=False, hdr=btf.hdr, checkpoint=ckpt, resume=bool(ckpt),
             checkpoint_every=120.0, audit=audit)
# a run resumed from its checkpoint: the encoder's time_s adds the checkpointed sittings' time
dt = max(time.perf_counter() - t0, float(m.metadata.get("time_s") or 0.0))
rep = size_report(m)
err = tensor_errors(data, m, hdr=btf.hdr)
keep = {k: float(v) for k, v in err.items() if isinstance(v, (int, float))}
print(json.dumps({"seconds": dt, "cr4": rep["cr4"], "hc": rep["hc"], "books": m.codebook_sizes(),
                  "errors": keep, "match_stats": m.metadata.get("match_stats", {}),
                  "load": open("/proc/loadavg").read().split()[:3]}))
"""


def _extra(args) -> dict:
    """Encoder settings beyond quality and scheme, as the child reads them."""
    out = {"chroma_mode": args.chroma_error, "joint_lum_rms": args.joint_lum_rms, "thresholds": {}}
    for spec in args.threshold:
        k, v = spec.split("=", 1)
        out["thresholds"][k.strip()] = float(v)
    return out


def run(args, n, preselect, audit, digest):
    st = os.stat(args.input)
    extra = _extra(args)
    key = hashlib.sha256(json.dumps([os.path.abspath(args.input), st.st_size, int(st.st_mtime), n, args.quality,
                                     args.scheme, preselect, audit, digest, extra]).encode()).hexdigest()[:16]
    cfile = os.path.join(CACHE, key + ".json")
    # a checkpoint beside the result, so an exhaustive run of hours resumes where it was stopped
    extra = dict(extra, checkpoint=os.path.join(CACHE, key + ".ckpt"))
    if os.path.exists(cfile) and not args.fresh:
        r = json.load(open(cfile))
        r["note"] = f"cached {r['when']}"
        return r
    env = dict(os.environ, PYTHONPATH=ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""))
    res = subprocess.run([sys.executable, "-c", CHILD, args.input, str(n), str(args.quality), str(args.scheme),
                          str(preselect), str(audit), json.dumps(extra)], capture_output=True, text=True, env=env, cwd=ROOT)
    if res.returncode:
        sys.stderr.write(res.stderr)
        raise SystemExit(f"search_quality: the run at {n} x {n}, preselect {preselect} failed")
    r = json.loads(res.stdout.strip().splitlines()[-1])
    r["when"] = time.strftime("%Y-%m-%d %H:%M")
    tmp = cfile + ".tmp"
    json.dump(r, open(tmp, "w"))
    os.replace(tmp, cfile)
    r["note"] = "measured now"
    return r


def main(argv=None) -> int:
    from compressor.vq.thresholds import DEFAULT_PRESELECT, DEFAULT_QUALITY

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--input", required=True, help="resampled .btfc")
    ap.add_argument("--sizes", type=int, nargs="+", default=[32])
    ap.add_argument("--quality", type=float, default=DEFAULT_QUALITY)
    ap.add_argument("--scheme", type=int, default=2)
    ap.add_argument("--preselect", type=int, default=DEFAULT_PRESELECT)
    ap.add_argument("--audit", type=int, default=0, help="indexed run: audit every N-th node exhaustively")
    ap.add_argument("--no-exhaustive", action="store_true", help="skip the exhaustive run (audit only)")
    ap.add_argument("--chroma-error", default="bias", help="chroma error (compressor.vq.chroma.MODES)")
    ap.add_argument("--threshold", action="append", default=[], metavar="KEY=V",
                    help="expert override as `mlvq compress --threshold` (1-4, chroma, chroma_rms)")
    ap.add_argument("--joint-lum-rms", type=float, default=None,
                    help="sketch.JOINT_LUM_RMS for the run (0: joint books indexed by luminance alone)")
    ap.add_argument("--fresh", action="store_true")
    _record.add_option(ap, "search-quality")
    args = ap.parse_args(argv)
    started = _record.start()
    os.makedirs(CACHE, exist_ok=True)
    from compressor.evaluate.cache import encoder_digest

    digest = encoder_digest()[:12]  # the encoder's source and what it imports: results of another encoder miss
    print(f"{args.input}, scheme {args.scheme}d, q {args.quality}, {_extra(args)}, encoder {digest}", flush=True)
    kept, table_rows, recall_rows = [], [], []
    for n in args.sizes:
        rows = [("index", run(args, n, args.preselect, args.audit, digest))]
        if not args.no_exhaustive:
            rows.append(("exhaustive", run(args, n, 0, 0, digest)))
        print(f"\n{n} x {n} texels\n")
        print("| search | seconds | C.R.4 | HC | rel. RMS | texel SSIM mean / min | chroma ΔE mean | books | load | note |")
        print("|---|---|---|---|---|---|---|---|---|---|")
        for name, r in rows:
            e = r["errors"]
            kept.append({"crop": n, "search": name, **r})
            table_rows.append((f"{n} x {n}", f"index (K {args.preselect})" if name == "index" else name,
                               round(r["seconds"]), _record.ratio(r["cr4"]), _record.ratio(r["hc"]),
                               e.get("rel_rmse"), e.get("ssim_mean"), e.get("ssim_min"), e.get("chroma_de_mean")))
            books = " ".join(f"{k} {v}" for k, v in r["books"].items() if k != "texels")
            print(f"| {name} | {r['seconds']:.0f} | 1:{r['cr4']:.2f} | 1:{r['hc']:.2f} | {e.get('rel_rmse', float('nan')):.4f} "
                  f"| {e.get('ssim_mean', float('nan')):.4f} / {e.get('ssim_min', float('nan')):.4f} "
                  f"| {e.get('chroma_de_mean', float('nan')):.3f} | {books} | {' '.join(r['load'])} | {r['note']} |")
        if len(rows) == 2:
            a, b = rows[0][1]["cr4"], rows[1][1]["cr4"]
            print(f"\nC.R.4 index / exhaustive - 1 = {100 * (a / b - 1):+.2f} %; time exhaustive / index = "
                  f"{rows[1][1]['seconds'] / rows[0][1]['seconds']:.1f}x")
        st = rows[0][1].get("match_stats", {})
        if args.audit and st:
            print("\nrecall of the index (audited nodes: the exhaustive match was among the candidates)")
            for book, s in st.items():
                if s.get("audited"):
                    em = s.get("exh_matched", 0)
                    rec = s.get("ann_matched", 0) / em if em else float("nan")
                    recall_rows.append((f"{n} x {n}", book, s["audited"], em, s.get("ann_matched", 0), rec))
                    print(f"  {book}: audited {s['audited']}, exhaustive matched {em}, index matched {s.get('ann_matched', 0)}"
                          f" (recall {rec:.3f}), same entry {s.get('same', 0)}")
    tables = {"search": _record.table(
        ["crop", "search", "seconds", "C.R.4", "HC", "rel. RMS", "texel SSIM mean", "texel SSIM min", "chroma ΔE"],
        table_rows, f"Scheme {args.scheme}d, q {args.quality}, {_extra(args)}; the index and exhaustive search "
                    "(preselect 0) on the same crop in one run.")}
    if recall_rows:
        tables["recall"] = _record.table(["crop", "book", "audited", "exhaustive matched", "index matched", "recall"],
                                         recall_rows, f"Every {args.audit}-th searched node also scored against "
                                                      "every entry.")
    _record.save(args.record, {"input": os.path.basename(args.input), "scheme": args.scheme, "quality": args.quality,
                               "preselect": args.preselect, "runs": kept}, tables, started)
    return 0


if __name__ == "__main__":
    sys.exit(main())
