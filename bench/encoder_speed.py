"""Encoder speed of the working tree against an earlier commit, on the same input, in one run.

Both encoders compress the same resampled input with their default settings
(one codebook set, scheme ``--scheme``), each in its own subprocess (the old
one from ``git archive REV compressor``).  For every quality it prints the
texels/s of each, the rate over the first and the last tenth of the texels
(does the cost per texel grow with the codebooks?), the encoder's CPU time in %
of one core (how much of the machine it keeps busy), the ratio new / old, and
C.R.4 / HC of both files.  ``--rev`` takes several revisions.

The old encoder can take hours at 64 x 64; its result (timings and sizes) is
kept in ``.cache/bench/encoder_speed/`` under a key of the revision, the input
file (size and modification time) and the settings, so a rerun measures only
the new encoder unless ``--fresh`` is given.  The printout says which figures
came from the cache and when they were measured.

Usage::

    .venv/bin/python bench/encoder_speed.py --input wool64r.btfc --quality 0.9 0.6

Nothing here is a test: numbers depend on the machine and its load
(the load average is printed with every run).
"""
from __future__ import annotations

import argparse
import hashlib
import json
import os
import subprocess
import sys
import tempfile
import time

import _record  # bench/_record.py: the figures kept as docs/results/NAME.json

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CACHE = os.path.join(ROOT, ".cache", "bench", "encoder_speed")

#: Run in a subprocess with the tree to measure first on sys.path.
CHILD = r"""
import sys, time, json
tree, path, scheme, crop, quality, marks_file = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4]), float(sys.argv[5]), sys.argv[6]
sys.path.insert(0, tree)
import numpy as np
import os
import compressor
assert compressor.__file__.startswith(tree), compressor.__file__
if os.path.isdir(os.path.join(tree, "btfcore")):
    from btfcore.container import open_btf
    from btfcore.sizes import size_report
else:  # a tree from before the format core moved out of compressor
    from compressor.container import open_btf
    from compressor.sizes import size_report
if os.path.isdir(os.path.join(tree, "compressor", "vq")):
    from compressor.vq import compress
else:  # before the engine moved into compressor/vq
    from compressor.encoder import compress
assert compress.__module__.startswith("compressor"), compress.__module__
import inspect
assert inspect.getsourcefile(compress).startswith(tree), inspect.getsourcefile(compress)
btf = open_btf(path)
data = btf.data
if crop:
    data = data[:crop, :crop]
N = data.shape[0] * data.shape[1]
marks = []
mf = open(marks_file, "w")
def mark(done):
    marks.append((done, time.perf_counter() - t0))
    mf.write(f"{done} {marks[-1][1]}\n"); mf.flush()  # kept if the run is stopped at --old-limit
t0 = time.perf_counter()
c0 = os.times()
try:  # a tree with the settings record, or one from before it
    from compressor.vq import EncoderSettings
except ImportError:
    m = compress(data, scheme=scheme, quality=quality, backend="numpy", progress=False, hdr=btf.hdr,
                 on_progress=mark)
else:
    m = compress(data, EncoderSettings(scheme=scheme, quality=quality), backend="numpy", progress=False,
                 hdr=btf.hdr, on_progress=mark)
dt = time.perf_counter() - t0
c1 = os.times()
cpu = 100 * ((c1.user - c0.user) + (c1.system - c0.system)) / dt
rep = size_report(m)
print(json.dumps({"seconds": dt, "texels": N, "marks": marks, "cr4": rep["cr4"], "hc": rep["hc"],
                  "cr4_bytes": rep["cr4_bytes"], "books": m.codebook_sizes(), "cpu_percent": cpu,
                  "load": open("/proc/loadavg").read().split()[:3]}))
"""


def tenth_rates(marks, n):
    """Texels/s over the first and the last tenth of the texels, from ``(texels done, seconds)`` marks."""
    def at(k):  # seconds when k texels were done (first mark at or after k)
        for done, s in marks:
            if done >= k:
                return done, s
        return marks[-1]
    a, ta = at(n // 10)
    b, tb = at(n - n // 10)
    first = a / ta if ta > 0 else float("nan")
    last = (marks[-1][0] - b) / (marks[-1][1] - tb) if marks[-1][1] > tb else float("nan")
    return first, last


def run_child(tree, args, quality, limit=None):
    """Run one encoder; with ``limit`` (seconds) stop it there and report the part it did.

    A stopped run has ``"stopped": True``, ``texels`` = texels done, ``seconds`` = the limit,
    and no sizes (its codebooks are not finished).  Its rate is an upper bound on its
    whole-run rate when the cost per texel grows, so a speed-up against it is a lower bound.
    """
    marks_file = os.path.join(tempfile.mkdtemp(prefix="bench-marks-"), "marks")
    cmd = [sys.executable, "-c", CHILD, tree, args.input, str(args.scheme), str(args.crop), str(quality), marks_file]
    try:
        res = subprocess.run(cmd, capture_output=True, text=True, cwd=tempfile.gettempdir(), timeout=limit)
    except subprocess.TimeoutExpired:
        marks = [(int(a), float(b)) for a, b in (ln.split() for ln in open(marks_file) if ln.strip())]
        done = marks[-1][0] if marks else 0
        return {"seconds": float(limit), "texels": done, "total_texels": None, "marks": marks, "cr4": float("nan"),
                "hc": float("nan"), "stopped": True, "load": open("/proc/loadavg").read().split()[:3]}
    if res.returncode:
        sys.stderr.write(res.stderr)
        raise SystemExit(f"encoder in {tree} failed")
    return json.loads(res.stdout.strip().splitlines()[-1])


def _pct(cpu) -> str:
    """User and system time over wall time of the encoder, in % of one core ("-" for a result cached without it)."""
    return "-" if cpu is None else f"{cpu:.0f} %"


def cache_key(args, rev, quality):
    st = os.stat(args.input)
    text = json.dumps([rev, os.path.abspath(args.input), st.st_size, int(st.st_mtime), args.scheme, args.crop, quality])
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--input", required=True, help="resampled .btfc")
    ap.add_argument("--rev", nargs="+", default=["6eb9cd1"],
                    help="git revisions to compare against, each in its own subprocess (default: the last banded encoder)")
    ap.add_argument("--scheme", type=int, default=2)
    ap.add_argument("--quality", type=float, nargs="+", default=[0.9])
    ap.add_argument("--crop", type=int, default=0, help="use the top-left CROP x CROP texels (0: all)")
    ap.add_argument("--fresh", action="store_true", help="rerun the old encoder even if its result is cached")
    ap.add_argument("--only-old", action="store_true", help="run (and cache) the old encoder only")
    ap.add_argument("--old-limit", type=float, default=None, metavar="SECONDS",
                    help="stop the old encoder after SECONDS and report the part it did (its rate then bounds the "
                         "speed-up from below; the table marks it 'stopped')")
    _record.add_option(ap, "encoder-speed")
    args = ap.parse_args(argv)
    started = _record.start()
    tmp = tempfile.mkdtemp(prefix="bench-encoder-speed-")
    old_trees = {}
    for rev in args.rev:
        # the encoder, and the format core where the revision has one (it moved out of compressor)
        core = subprocess.run(["git", "-C", ROOT, "cat-file", "-e", f"{rev}:btfcore"], capture_output=True).returncode == 0
        arch = subprocess.run(["git", "-C", ROOT, "archive", rev, "compressor"] + (["btfcore"] if core else []),
                              check=True, capture_output=True).stdout
        old_trees[rev] = os.path.join(tmp, rev)
        os.makedirs(old_trees[rev])
        subprocess.run(["tar", "-x", "-C", old_trees[rev]], input=arch, check=True)
    os.makedirs(CACHE, exist_ok=True)
    rows = []
    for q in args.quality:
        olds = []
        for rev in args.rev:
            cfile = os.path.join(CACHE, cache_key(args, rev, q) + ".json")
            if os.path.exists(cfile) and not args.fresh:
                old = json.load(open(cfile))
                old_note = f"cached, measured {old['when']}"
            else:
                old = run_child(old_trees[rev], args, q, limit=args.old_limit)
                old["when"] = time.strftime("%Y-%m-%d %H:%M")
                json.dump(old, open(cfile, "w"))
                old_note = "measured now"
            if old.get("stopped"):
                old_note += f"; stopped at the {old['seconds']:.0f} s limit after {old['texels']} texels"
            if args.only_old:
                print(f"q {q}, {rev}: old {old['texels'] / old['seconds']:.2f} texels/s ({old['seconds']:.0f} s), "
                      f"C.R.4 1:{old['cr4']:.1f}")
            olds.append((f"old ({rev})", old, old_note))
        if args.only_old:
            continue
        new = run_child(ROOT, args, q)
        for name, r, note in olds + [("new", new, "measured now")]:
            f, last = tenth_rates(r["marks"], r["texels"])
            rows.append((q, name, r["texels"] / r["seconds"], f, last, r["seconds"], r.get("cpu_percent"), r["cr4"],
                         r["hc"], note, " ".join(r["load"])))
        for name, old, _ in olds:
            print(f"q {q}: new / {name} texels/s = "
                  f"{(new['texels'] / new['seconds']) / (old['texels'] / old['seconds']):.2f}x", flush=True)
    if rows:
        print(f"\n{args.input}, scheme {args.scheme}d, old = {' '.join(args.rev)}, new = working tree\n")
        print("| quality | encoder | texels/s | first tenth | last tenth | seconds | % CPU | C.R.4 | HC | load (1, 5, 15 min) | note |")
        print("|---|---|---|---|---|---|---|---|---|---|---|")
        for q, name, rate, f, last, s, cpu, cr4, hc, note, load in rows:
            print(f"| {q} | {name} | {rate:.2f} | {f:.2f} | {last:.2f} | {s:.0f} | {_pct(cpu)} | 1:{cr4:.1f} | 1:{hc:.1f} | {load} | {note} |")
        cols = ["quality", "encoder", "texels/s", "first tenth", "last tenth", "seconds", "% CPU", "C.R.4", "HC", "note"]
        keys = ["quality", "encoder", "texels_per_s", "first_tenth", "last_tenth", "seconds", "cpu_percent", "cr4", "hc",
                "note", "load"]
        _record.save(args.record, {"input": os.path.basename(args.input), "scheme": args.scheme, "old": args.rev,
                                   "threads": os.environ.get("MLVQ_THREADS") or "all cores",
                                   "rows": [dict(zip(keys, r)) for r in rows]},
                     {"speed": _record.table(cols, [(q, name, round(rate, 2),
                                                     round(f, 2), round(last, 2), round(s), _pct(cpu), _record.ratio(cr4),
                                                     _record.ratio(hc), note)
                                                    for q, name, rate, f, last, s, cpu, cr4, hc, note, _ in rows],
                                            "Old and new encoder in subprocesses on the same input, one after "
                                            "the other in one run: compare within the table.")}, started)
    return 0


if __name__ == "__main__":
    sys.exit(main())
