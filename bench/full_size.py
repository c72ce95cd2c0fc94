"""One whole compression at full size under ``/usr/bin/time -v``: wall, CPU, system time, peak memory, ratio.

Runs ``mlvq compress INPUT --scheme S`` (default settings otherwise) for each
scheme asked for, in a subprocess timed by ``/usr/bin/time -v``, and records
what the issue of scaling out asks to see: wall time, user and system
seconds, the share of a core used, peak resident memory, texels per second,
the books' sizes and C.R.4 / HC of the file.  The earlier measurement the
docs kept (``docs/results/full-size.json``, transcribed) is printed beside
it as the "before" column; its quality was the default of its day.

Usage::

    .venv/bin/python bench/full_size.py --input wool256-res.btfc --schemes 4d

Run it with the machine to itself: the figures are whole-process timings.
"""
from __future__ import annotations

import argparse
import glob
import json
import os
import re
import subprocess
import sys
import tempfile

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import _record  # noqa: E402  bench/_record.py

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TIME_FIELDS = {"Elapsed (wall clock) time (h:mm:ss or m:ss)": "wall", "User time (seconds)": "user_s",
               "System time (seconds)": "system_s", "Percent of CPU this job got": "cpu_percent",
               "Maximum resident set size (kbytes)": "peak_kb"}


def parse_time_v(text: str) -> dict:
    """The fields of ``/usr/bin/time -v`` this bench reports (wall in seconds, peak in bytes)."""
    out = {}
    for line in text.splitlines():
        key, _, val = line.strip().rpartition(": ")
        if key in TIME_FIELDS:
            out[TIME_FIELDS[key]] = val.strip()
    parts = [float(p) for p in out["wall"].split(":")]
    wall = parts[-1] + 60 * parts[-2] + (3600 * parts[-3] if len(parts) > 2 else 0)
    return {"wall_s": wall, "user_s": float(out["user_s"]), "system_s": float(out["system_s"]),
            "cpu_percent": float(out["cpu_percent"].rstrip("%")), "peak_bytes": int(out["peak_kb"]) * 1024}


def minutes(s: float) -> str:
    return f"{int(s // 60)} min {int(round(s % 60))} s"


def scheme_rows(scheme: str, run: dict, before_rows: dict) -> list:
    """The table rows of one scheme's run, beside the earlier run's figure where it kept one (2d and 4d)."""
    col = {"2d": 0, "4d": 1}.get(scheme)

    def was(row):
        return before_rows[row][col] if col is not None and row in before_rows else None

    return [[f"{scheme}: wall", minutes(run["wall_s"]), was("wall")],
            [f"{scheme}: user / system", f"{run['user_s']:,.0f} s / {run['system_s']:,.0f} s", None],
            [f"{scheme}: CPU", f"{run['cpu_percent']:.0f} % of a core", None],
            [f"{scheme}: texels/s (encoder)", f"{run['texels_per_s']:.1f}", was("texels/s")],
            [f"{scheme}: peak resident", f"{run['peak_bytes'] / 1e9:.1f} GB", was("peak resident")],
            [f"{scheme}: C.R.4 / HC", f"{_record.ratio(run['cr4'])} / {_record.ratio(run['hc'])}",
             was("C.R.4 / HC / stored")],
            [f"{scheme}: books", ", ".join(f"{b} {n:,}" for b, n in run["books"].items()), was("books")],
            [f"{scheme}: quality", f"{run['quality']}", "0.875 (the default then)" if col is not None else None]]


def tables(H: int, W: int, rows: list) -> dict:
    """The docs' table of the runs."""
    note = (f"{H} x {W} texels, `mlvq compress --scheme S` at the default settings, numpy backend, one process, "
            "the machine to itself; before: docs/results/full-size.json (commit 5b7862c, one walk thread, "
            "transcribed; 2d and 4d only).")
    return {"wool256": _record.table(["", "now", "before (5b7862c)"], rows, note)}


def history(name: str, runs: dict, started: dict) -> dict:
    """The table of every full-size run recorded with its runs (``docs/results/full-size*.json``), scheme by scheme
    and oldest first, this record's runs (``runs``, made at ``started``) included."""
    found = []
    for path in sorted(glob.glob(os.path.join(ROOT, "docs", "results", "full-size*.json"))):
        rec = os.path.basename(path)[:-len(".json")]
        if rec == name:
            continue
        doc = json.load(open(path))
        for scheme, run in doc["figures"].get("runs", {}).items():
            found.append((scheme, doc["date"], f"{rec} ({doc['commit']})", run))
    found += [(scheme, started["date"], f"{name} ({started['commit']})", run) for scheme, run in runs.items()]
    rows = [[scheme, label, minutes(run["wall_s"]), f"{run['user_s']:,.0f} s / {run['system_s']:,.0f} s",
             f"{run['cpu_percent']:.0f} %", f"{run['texels_per_s']:.1f}", _record.ratio(run["cr4"])]
            for scheme, _, label, run in sorted(found, key=lambda f: (f[0], f[1]))]
    note = ("Every run of this bench kept in docs/results (record and commit), oldest first per scheme: the same "
            "input and default settings, each with the machine to itself.")
    return _record.table(["scheme", "run", "wall", "user / system", "CPU", "texels/s", "C.R.4"], rows, note)


def before_rows() -> dict:
    """The rows of the earlier runs the docs kept (docs/results/full-size.json), by row name."""
    before = json.load(open(os.path.join(ROOT, "docs", "results", "full-size.json")))
    return {r[0]: r[1:] for r in before["figures"]["tables"]["wool256"]["rows"]}


def retable(name: str) -> int:
    """Rebuild the tables of record ``name`` from its runs, keeping its provenance (nothing is run again)."""
    doc = json.load(open(os.path.join(ROOT, "docs", "results", f"{name}.json")))
    fig = {k: v for k, v in doc["figures"].items() if k != "tables"}
    side = int(round(fig["texels"] ** 0.5))
    rows = [r for scheme, run in fig["runs"].items() for r in scheme_rows(scheme, run, before_rows())]
    started = {k: doc[k] for k in ("command", "commit", "dirty", "date", "machine", "load")}
    _record.save(name, fig, {**tables(side, side, rows), "history": history(name, fig["runs"], started)}, started)
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--input", help="resampled .btfc (e.g. the 256 x 256 wool); needed unless --retable")
    ap.add_argument("--schemes", nargs="+", default=["4d"])
    ap.add_argument("--keep", metavar="DIR", help="keep the .mlvq files in DIR (default: a temporary folder)")
    ap.add_argument("--retable", action="store_true",
                    help="rebuild the tables of --record NAME from its runs (no compression is run)")
    _record.add_option(ap, "full-size-threads")
    a = ap.parse_args(argv)
    if a.retable:
        return retable(a.record)
    if not a.input:
        ap.error("--input is required")
    if not os.path.exists("/usr/bin/time"):
        raise SystemExit("full_size: needs /usr/bin/time (GNU time, Debian package 'time')")

    from btfcore.container import open_btf
    from btfcore.mlvq_format import read_mlvq
    from btfcore.sizes import size_report

    started = _record.start()
    btf = open_btf(a.input)
    H, W = btf.data.shape[:2]
    mlvq = os.path.join(os.path.dirname(sys.executable), "mlvq")
    before = before_rows()
    runs, rows = {}, []
    with tempfile.TemporaryDirectory() as tmp:
        out_dir = a.keep or tmp
        os.makedirs(out_dir, exist_ok=True)
        for scheme in a.schemes:
            out = os.path.join(out_dir, f"full_{scheme}.mlvq")
            cmd = ["/usr/bin/time", "-v", mlvq, "compress", a.input, "-o", out, "--scheme", scheme]
            print(" ".join(cmd[2:]), flush=True)
            p = subprocess.run(cmd, stderr=subprocess.PIPE, text=True)
            if p.returncode != 0:
                raise SystemExit(f"full_size: mlvq compress failed ({p.returncode}):\n{p.stderr[-2000:]}")
            t = parse_time_v(p.stderr)
            m = read_mlvq(out)
            rep = size_report(m)
            books = {"P1": len(m.lum_values), **{f"P{lv}": len(L.index) for lv, L in m.lum.items()},
                     "C0": len(m.chroma_points), **{f"C{lv}": len(L.index) for lv, L in m.chroma.items()},
                     "M": len(m.M), **{f"U{lv}": len(L.index) for lv, L in m.upper.items()}}
            enc = float(m.metadata["time_s"])
            run = {**t, "encoder_s": enc, "texels_per_s": H * W / enc, "cr4": rep["cr4"], "hc": rep["hc"],
                   "quality": m.metadata["quality"], "threads": m.metadata.get("threads"), "books": books}
            runs[scheme] = run
            print(json.dumps(run, indent=1))
            rows += scheme_rows(scheme, run, before)
            # saved after every scheme: a run of four stopped in its third keeps the first two
            _record.save(a.record, {"input": os.path.basename(a.input), "texels": H * W, "runs": runs},
                         {**tables(H, W, rows), "history": history(a.record, runs, started)}, started)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
