"""Measurements kept as data: compressor.results writes them, tools/report.py turns them into the docs' tables.

Real files throughout: a result is written to disk and read back, a Markdown
block is regenerated from it, and the repository's own docs are checked to be
in step with their JSON files (a table typed by hand, or a JSON file changed
without regenerating, fails here).
"""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from compressor import results

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tools"))
import report  # noqa: E402


def test01_record_keeps_provenance_and_plain_figures(tmp_path):
    figs = {"ratio": np.float32(1.5), "rows": np.arange(3), "nested": {"t": (1, 2.5)}, "nan": float("nan")}
    path = results.record("demo-figs", figs, command=["bench/x.py", "--n", "3"], folder=tmp_path)
    doc = json.loads(path.read_text())
    assert doc["name"] == "demo-figs"
    assert doc["command"] == "bench/x.py --n 3"
    assert doc["figures"] == {"ratio": 1.5, "rows": [0, 1, 2], "nested": {"t": [1, 2.5]}, "nan": None}
    assert doc["machine"]["cpus"] >= 1 and len(doc["load"]) == 3
    assert doc["commit"] is None or len(doc["commit"]) >= 7
    assert [p.name for p in tmp_path.iterdir()] == ["demo-figs.json"]   # no temporary left beside it
    table = {"columns": ["a"], "rows": [[np.float64(0.5)]]}
    doc = json.loads(results.record("with-table", figs, folder=tmp_path, tables={"t": table}).read_text())
    assert doc["tables"] == {"t": {"columns": ["a"], "rows": [[0.5]]}} and "tables" not in doc["figures"]
    assert report.render_table(doc, "t").startswith("| a |\n|---|\n| 0.5 |\n")   # what the docs' blocks read
    with pytest.raises(ValueError, match="result name"):
        results.record("../escape", figs, folder=tmp_path)


def test02_report_regenerates_only_inside_markers(tmp_path):
    doc = {"name": "m", "command": "python bench/m.py", "commit": "abc1234", "dirty": False,
           "date": "2026-12-21T00:00:00Z", "machine": {"cpus": 2}, "load": [1.25, 1.0, 1.0],
           "figures": {}, "tables": {"t": {"columns": ["a", "b"], "rows": [["x", 0.123456], ["y", None]],
                                              "note": "A note."}}}
    (tmp_path / "m.json").write_text(json.dumps(doc))
    text = "before\n<!-- report: m/t -->\nstale | table\n<!-- /report -->\nafter\n"
    out = report.regenerate(text, results=tmp_path)
    assert out.startswith("before\n<!-- report: m/t -->\n| a | b |\n|---|--:|\n| x | 0.1235 |\n| y | – |\n")
    assert "`python bench/m.py` at abc1234, 2026-12-21, 2 cores, load 1.2" in out
    assert out.endswith("A note.\n<!-- /report -->\nafter\n")
    assert report.regenerate(out, results=tmp_path) == out          # idempotent


def test03_docs_tables_match_their_json():
    r = subprocess.run([sys.executable, str(ROOT / "tools" / "report.py"), "--check"], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr
