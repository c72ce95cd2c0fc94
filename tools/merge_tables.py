"""One Table 1 from several ``mlvq evaluate`` runs' ``table1.json`` (for example one per material, each run
with its own schemes), written as ``table1.{md,csv,json}`` by the evaluation's own table writer::

    python tools/merge_tables.py merged/ wool/table1.json metal/table1.json

The average row averages whatever columns the rows hold; with rows of different schemes, read it with care.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

from btfcore.errors import ConfigError
from compressor.evaluate import table
from compressor.evaluate.pipeline import baseline_columns, stored_columns


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("output", type=Path, help="folder for table1.md, .csv, .json")
    ap.add_argument("tables", type=Path, nargs="+", help="table1.json files written by mlvq evaluate")
    a = ap.parse_args(argv)
    results, runs = [], []
    for p in a.tables:
        try:
            d = json.loads(p.read_text())
            results += d["results"]
        except (OSError, ValueError, KeyError) as e:
            raise SystemExit(f"{p}: not a table1.json of mlvq evaluate ({type(e).__name__}: {e})")
        m = d.get("meta") or {}
        runs.append(f"{m.get('materials', '?')} ({m.get('schemes', '?')}, {m.get('wall time', '?')})")
    if not results:
        raise ConfigError("no results in the tables given")
    meta = {"materials": ", ".join(r["material"] for r in results),
            "texels": ", ".join(sorted({str(r.get("texels")) for r in results})), "runs": " + ".join(runs)}
    paths = table.write_table(results, a.output, meta=meta,
                              extra_columns=stored_columns(results) + baseline_columns(results))
    for k, v in paths.items():
        print(f"{k}: {v}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
