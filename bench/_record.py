"""What every bench script shares for keeping its figures as data (``docs/results/NAME.json``).

A bench adds ``--record NAME`` (its own default name; ``--record ''`` keeps
nothing), takes :func:`start` before measuring (so the recorded load is the
load before the run), collects its rows, and ends with :func:`save`, which
writes the figures and the tables that ``tools/report.py`` turns into the docs'
tables through :func:`compressor.results.record`.
"""
from __future__ import annotations


def add_option(ap, default: str) -> None:
    """``--record NAME``: where the figures go (``docs/results/NAME.json``); ``''`` writes nothing."""
    ap.add_argument("--record", default=default, metavar="NAME",
                    help=f"write the figures to docs/results/NAME.json (default {default}; '' writes nothing)")


def start() -> dict:
    """Provenance taken before the measurement (command, commit, machine, load before the run)."""
    from compressor.results import provenance

    return provenance()


def table(columns, rows, note: str | None = None) -> dict:
    """One table as ``tools/report.py`` renders it: column names, rows of plain values, a note under it."""
    t = {"columns": list(columns), "rows": [list(r) for r in rows]}
    if note:
        t["note"] = note
    return t


def ratio(x) -> str | None:
    """A compression ratio as the docs print it (``1:55.7``); ``None`` where there is none."""
    if x is None or x != x:
        return None
    return f"1:{x:,.1f}" if x < 1000 else f"1:{x:,.0f}"


def save(name: str, figures: dict, tables: dict, started: dict) -> None:
    """Write ``figures`` and ``tables`` as ``docs/results/NAME.json`` (nothing when ``name`` is empty)."""
    if not name:
        return
    from compressor.results import record

    path = record(name, {**figures, "tables": tables}, started=started)
    print(f"recorded {path}")
