"""Regenerate every table in README.md and docs/*.md from the measurements in docs/results/*.json.

A table in a Markdown file is a block between two markers::

    <!-- report: NAME/TABLE -->
    | ... generated ... |
    <!-- /report -->

``NAME`` is a measurement (``docs/results/NAME.json``, written by
:func:`compressor.results.record`) and ``TABLE`` one of the tables it carries
under ``"tables"`` (``{"columns": [...], "rows": [[...], ...], "note": "..."}``,
made by the script that measured it from its own figures; a script writing
through ``record`` puts them under ``figures["tables"]``).  The block is
replaced by the table, a line naming the command, commit and date it came from
(and the measurement's ``provenance`` where it has one, e.g. figures transcribed
from earlier docs rather than re-run), and the table's note.  Nothing outside the markers is touched.

    python tools/report.py           # rewrite the blocks in place
    python tools/report.py --check   # exit 1 if any block differs from its JSON (the test suite runs this)
"""
from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "docs" / "results"
BLOCK = re.compile(r"(<!-- report: (?P<ref>[A-Za-z0-9_.-]+/[A-Za-z0-9_.-]+) -->\n)(?P<body>.*?)(<!-- /report -->)",
                   re.S)


def _cell(v) -> str:
    if v is None:
        return "–"
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v).replace("|", "\\|")


def tables_of(doc: dict) -> dict:
    """The tables a measurement carries: top-level ``tables``, or ``figures["tables"]``.

    Scripts that write through :func:`compressor.results.record` put their tables
    among the figures (``record(name, {..., "tables": {...}})``); both places are read.
    """
    return doc.get("tables") or (doc.get("figures") or {}).get("tables") or {}


def render_table(doc: dict, table: str) -> str:
    """The Markdown of ``doc["tables"][table]`` followed by its provenance line."""
    tables = tables_of(doc)
    try:
        t = tables[table]
    except KeyError:
        raise SystemExit(f"report: {doc.get('name')}.json has no table {table!r} "
                         f"(it has: {', '.join(tables) or 'none'})") from None
    cols = t["columns"]
    align = t.get("align") or ["---" if i == 0 else "--:" for i in range(len(cols))]
    lines = ["| " + " | ".join(cols) + " |", "|" + "|".join(align) + "|"]
    lines += ["| " + " | ".join(_cell(v) for v in row) + " |" for row in t["rows"]]
    src = f"`{doc['command']}` at {doc['commit']}{' (local changes)' if doc.get('dirty') else ''}, {doc['date'][:10]}"
    load = doc.get("load")
    where = f"{doc['machine'].get('cpus')} cores" + (f", load {load[0]:.1f}" if load else "")
    how = f" {doc['provenance'][0].upper()}{doc['provenance'][1:]}." if doc.get("provenance") else ""
    lines += ["", f"<sub>From `docs/results/{doc['name']}.json`: {src}, {where}.{how}</sub>"]
    if t.get("note"):
        lines += ["", t["note"]]
    return "\n".join(lines) + "\n"


def regenerate(text: str, results=RESULTS) -> str:
    """``text`` with every report block rebuilt from its JSON."""
    cache = {}

    def sub(m):
        name, table = m.group("ref").split("/", 1)
        if name not in cache:
            path = Path(results) / f"{name}.json"
            if not path.exists():
                raise SystemExit(f"report: {path.relative_to(ROOT) if path.is_relative_to(ROOT) else path}: "
                                 "no such measurement (run the command that writes it)")
            cache[name] = json.loads(path.read_text(encoding="utf-8"))
        return m.group(1) + render_table(cache[name], table) + m.group(4)

    return BLOCK.sub(sub, text)


def documents(root=ROOT):
    """README.md and every Markdown file under docs/."""
    return [root / "README.md", *sorted((root / "docs").glob("*.md"))]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="report stale blocks, change nothing")
    args = ap.parse_args(argv)
    stale = []
    for path in documents():
        if not path.exists():
            continue
        old = path.read_text(encoding="utf-8")
        new = regenerate(old)
        if new != old:
            stale.append(path.relative_to(ROOT))
            if not args.check:
                path.write_text(new, encoding="utf-8")
    if args.check and stale:
        print("report: stale tables in " + ", ".join(map(str, stale)) + " (run python tools/report.py)")
        return 1
    print(("report: rewrote " + ", ".join(map(str, stale))) if stale and not args.check else "report: up to date")
    return 0


if __name__ == "__main__":
    sys.exit(main())
