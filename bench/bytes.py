"""Where the bytes of a ``.mlvq`` file go, and what context coding of the index streams gains.

For each compressed file given (``LABEL=FILE.mlvq``): the breakdown of
``mlvq info`` (bytes by level and kind, and per index stream its entropies
beside its coded size), then the same codebooks rewritten twice, with the
Huffman modes only (modes 0-2, what files held before mode 3) and with
context coding allowed (mode 3, :mod:`btfcore.context_coding`); per index
stream the bytes of both and the gain, and the ratios HC (the paper's),
stored with Huffman, stored with context coding, and of the whole files::

    python bench/bytes.py wool64-4d=.cache/bytes/wool64-4d.mlvq metal32-4d=.cache/bytes/metal32-4d.mlvq \\
        [--record bytes]

The files come from the real pipeline (``mlvq synth NAME --texels N``, then
``mlvq compress --scheme 4d``; see docs/format.md, "Where the bytes go").
With ``--record NAME`` the figures go to ``docs/results/NAME.json``
(:func:`compressor.results.record`), with the tables docs/format.md shows.
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def measure(label: str, path: str, tmp: Path) -> dict:
    """The breakdown of ``path`` and its index streams' bytes with Huffman only and with context coding."""
    from btfcore import mlvq_format as mf
    from btfcore.sizes import raw_bytes, size_report
    from compressor import mlvq_summary

    d = mlvq_summary.describe(path)
    m = mf.read_mlvq(path)
    out = {"file": os.path.basename(path), "texels": d["texels"], "scheme": d["scheme"], "hdr": d["hdr"],
           "codebooks": d["codebooks"], "breakdown": d["breakdown"], "file_bytes": d["file_bytes"]}
    written = {}
    for name, context in (("huffman", False), ("context", True)):
        p = tmp / f"{label}-{name}.mlvq"
        t0 = time.perf_counter()
        mf.write_mlvq(p, m, context=context)
        t_write = time.perf_counter() - t0
        t0 = time.perf_counter()
        back = mf.read_mlvq(p)
        t_read = time.perf_counter() - t0
        assert all((a == b).all() for (a, _), (b, _) in zip(mf.index_streams(m).values(),
                                                            mf.index_streams(back).values()))
        h, start, blob = mf.read_header(p)
        written[name] = {"file_bytes": len(blob), "header_bytes": start, "write_s": t_write, "read_s": t_read,
                         "sections": {s["name"]: (s["bytes"], s.get("mode")) for s in h["sections"]}}
    rep = size_report(m)
    raw = raw_bytes(m.n_texels, m.hdr)
    streams = {}
    for name, row in d["breakdown"]["streams"].items():
        hb, _ = written["huffman"]["sections"][name]
        cb, mode = written["context"]["sections"][name]
        streams[name] = {"count": row["count"], "alphabet": row["alphabet"], "hc": row["hc_bytes"] + 1,
                         "huffman": hb, "context": cb, "context_mode": mode,
                         "gain": 1 - cb / hb, "h0_bytes": row["h0_bytes"], "h_delta_bytes": row["h_delta_bytes"],
                         "h_left_bytes": row["h_left_bytes"], "h_up_bytes": row["h_up_bytes"],
                         "h_parent_bytes": row.get("h_parent_bytes")}
    idx_h = sum(s["huffman"] for s in streams.values())
    idx_c = sum(s["context"] for s in streams.values())
    # Ratios over the section bytes (mode bytes included) and over the whole file.
    sec_h = sum(b for b, _ in written["huffman"]["sections"].values())
    sec_c = sum(b for b, _ in written["context"]["sections"].values())
    out.update({
        "raw_bytes": raw, "cr4": rep["cr4"], "hc": rep["hc"],
        "stored_huffman": raw / sec_h, "stored_context": raw / sec_c,
        "file_huffman": raw / written["huffman"]["file_bytes"], "file_context": raw / written["context"]["file_bytes"],
        "index_bytes_huffman": idx_h, "index_bytes_context": idx_c, "index_gain": 1 - idx_c / idx_h,
        "file_bytes_huffman": written["huffman"]["file_bytes"], "file_bytes_context": written["context"]["file_bytes"],
        "write_s": {k: v["write_s"] for k, v in written.items()}, "read_s": {k: v["read_s"] for k, v in written.items()},
        "streams": streams,
    })
    return out


def print_result(label: str, r: dict, text: str) -> None:
    print(f"== {label}: {r['file']}, {r['texels'][0]} x {r['texels'][1]} texels, scheme {r['scheme']}d, "
          f"{'HDR' if r['hdr'] else 'LDR'}")
    print(text)
    print("  index streams, Huffman (modes 0-2) against context coded (mode 3), bytes with the mode byte:")
    print(f"    {'stream':<13}{'count':>9}{'HC':>9}{'Huffman':>9}{'context':>9}{'gain':>8}   mode")
    for n, s in r["streams"].items():
        print(f"    {n:<13}{s['count']:>9,}{s['hc']:>9,}{s['huffman']:>9,}{s['context']:>9,}{s['gain']:>8.1%}"
              f"   {s['context_mode']}")
    print(f"    {'all':<13}{'':>9}{'':>9}{r['index_bytes_huffman']:>9,}{r['index_bytes_context']:>9,}"
          f"{r['index_gain']:>8.1%}")
    print(f"  C.R.4 1:{r['cr4']:.1f} | HC 1:{r['hc']:.1f} | stored, Huffman 1:{r['stored_huffman']:.1f} | "
          f"stored, context 1:{r['stored_context']:.1f} ({r['stored_context'] / r['stored_huffman']:.3f}x)")
    print(f"  file {r['file_bytes_huffman']:,} B = 1:{r['file_huffman']:.1f} (Huffman) -> "
          f"{r['file_bytes_context']:,} B = 1:{r['file_context']:.1f} (context); write "
          f"{r['write_s']['huffman']:.1f} -> {r['write_s']['context']:.1f} s, read "
          f"{r['read_s']['huffman']:.2f} -> {r['read_s']['context']:.2f} s")


def tables(results: dict) -> dict:
    """The Markdown tables docs/format.md shows (tools/report.py)."""
    kinds = ["index", "chroma index", "scales", "entry values", "chroma points"]
    out = {}
    for label, r in results.items():
        b = r["breakdown"]
        total = sum(b["by_kind"].values())
        rows = [[lvl, *[row[k] for k in kinds], sum(row.values()), f"{sum(row.values()) / total:.1%}"]
                for lvl, row in b["by_level"].items()]
        rows.append(["header", *[""] * len(kinds), b["by_kind"]["header"], f"{b['by_kind']['header'] / total:.1%}"])
        out[f"{label}-levels"] = {"columns": ["level", *kinds, "bytes", "share"], "rows": rows,
                                  "note": f"{r['file']}: {total:,} bytes in all, as stored by the pipeline's writer."}
        rows = []
        for n, s in r["streams"].items():
            rows.append([n, s["count"], s["alphabet"], s["hc"], s["huffman"], s["context"], f"{s['gain']:.1%}",
                         s["h0_bytes"], s["h_delta_bytes"], s["h_left_bytes"], s["h_up_bytes"],
                         s["h_parent_bytes"] if s["h_parent_bytes"] is not None else "–"])
        rows.append(["all", "", "", sum(s["hc"] for s in r["streams"].values()), r["index_bytes_huffman"],
                     r["index_bytes_context"], f"{r['index_gain']:.1%}", "", "", "", "", ""])
        out[f"{label}-streams"] = {
            "columns": ["stream", "count", "alphabet", "HC", "Huffman", "context", "gain", "H(X)", "H(D)",
                        "H(X|left)", "H(X|up)", "H(X|parent)"], "rows": rows,
            "note": f"C.R.4 1:{r['cr4']:.1f}, HC 1:{r['hc']:.1f}, stored with Huffman 1:{r['stored_huffman']:.1f}, "
                    f"with context coding 1:{r['stored_context']:.1f}; whole file 1:{r['file_huffman']:.1f} -> "
                    f"1:{r['file_context']:.1f}; writing the file {r['write_s']['huffman']:.1f} s -> "
                    f"{r['write_s']['context']:.1f} s, reading it {r['read_s']['huffman']:.1f} s -> "
                    f"{r['read_s']['context']:.1f} s. Bytes of each section (mode byte included); H columns: "
                    f"plug-in entropy x count / 8."}
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("files", nargs="+", metavar="LABEL=FILE.mlvq", help="compressed files, each with a label")
    ap.add_argument("--record", metavar="NAME", help="write the figures to docs/results/NAME.json")
    args = ap.parse_args(argv)

    from btfcore.errors import ConfigError
    from compressor import mlvq_summary, results

    started = results.provenance()
    res = {}
    with tempfile.TemporaryDirectory(prefix="bytes-") as tmp:
        for spec in args.files:
            label, sep, path = spec.partition("=")
            if not sep or not os.path.isfile(path):
                raise ConfigError(f"{spec}: expected LABEL=FILE.mlvq with an existing file")
            res[label] = measure(label, path, Path(tmp))
            print_result(label, res[label], mlvq_summary.format_breakdown(res[label]["breakdown"]))
    if args.record:
        print(f"recorded {results.record(args.record, res, started=started, tables=tables(res))}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
