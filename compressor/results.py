"""Measurements kept as data: one JSON file per measurement under ``docs/results/``.

Every ``bench/`` script and ``mlvq evaluate`` (``--record NAME``) writes what it
measured through :func:`record`: the figures themselves and what is needed to
judge and regenerate them (the command line, the commit and whether the tree
had local changes, the machine, its load before the run, the date).  The
tables that docs and README show are generated from these files by
``tools/report.py``, so a figure is rerun by its ``command`` and compared by
diffing its file.

File layout (``docs/results/NAME.json``)::

    {"name": NAME, "command": "python bench/decode.py --btf ...", "commit": "9c8a2ad", "dirty": false,
     "date": "2026-12-21T10:55:00Z", "machine": {"cpus": 2, "cpu": "...", "platform": "...", "gpu": null},
     "load": [1.1, 0.7, 0.3], "figures": {...}}

``figures`` is whatever the script measured (numbers, lists, nested
dictionaries of plain JSON types); its keys are the script's own and are
documented where the script is.
"""
from __future__ import annotations

import datetime
import json
import os
import platform
import shlex
import subprocess
import sys
from pathlib import Path

#: The folder measurements are kept in, relative to the repository root.
RESULTS_DIR = Path("docs") / "results"


def repo_root() -> Path:
    """The checkout this module lives in (results go under its ``docs/results``)."""
    return Path(__file__).resolve().parent.parent


def _git(*args) -> str | None:
    try:
        out = subprocess.run(["git", *args], cwd=repo_root(), capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() if out.returncode == 0 else None


def _cpu_name() -> str:
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def machine() -> dict:
    """What the figures were measured on: cores, CPU model, OS, and the GPU where one is visible."""
    gpu = None
    if os.path.exists("/proc/driver/nvidia/gpus"):
        gpu = ", ".join(sorted(os.listdir("/proc/driver/nvidia/gpus"))) or "nvidia"
    return {"cpus": os.cpu_count(), "cpu": _cpu_name(), "platform": platform.platform(terse=True),
            "python": platform.python_version(), "gpu": gpu}


def provenance(command=None) -> dict:
    """Command, commit, machine, load and date of a measurement about to be recorded."""
    argv = sys.argv if command is None else command
    cmd = argv if isinstance(argv, str) else " ".join(shlex.quote(str(a)) for a in argv)
    root = str(repo_root())
    cmd = cmd.replace(root + os.sep, "")  # no path of this machine in a committed file
    # ... nor one outside the checkout (input files in a scratch folder): their names are what matters.
    cmd = " ".join(os.path.basename(w) if os.path.isabs(w) and len(w) > 1 else w for w in cmd.split(" "))
    try:
        load = [round(x, 2) for x in os.getloadavg()]
    except OSError:
        load = None
    status = _git("status", "--porcelain", "--untracked-files=no")
    return {"command": cmd, "commit": _git("rev-parse", "--short", "HEAD"),
            "dirty": bool(status) if status is not None else None,
            "date": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
            "machine": machine(), "load": load}


def record(name: str, figures: dict, *, command=None, folder=None, started: dict | None = None,
           tables: dict | None = None) -> Path:
    """Write ``figures`` as ``docs/results/NAME.json`` (atomically) with their provenance; returns the path.

    Parameters
    ----------
    name : str
        File name without ``.json``; letters, digits, ``-``, ``_`` and ``.``.
    figures : dict
        The measurements (plain JSON types; numpy scalars and arrays are converted).
    command : str or list, optional
        The command that measured them (default: this process's ``sys.argv``).
    folder : path, optional
        Another folder than the checkout's ``docs/results`` (tests).
    started : dict, optional
        :func:`provenance` taken when the measurement began (so ``load`` is the load before it).
    tables : dict, optional
        Tables for the docs, ``{TABLE: {"columns": [...], "rows": [[...], ...], "note": "..."}}``,
        made from ``figures`` by the script; ``tools/report.py`` writes them between
        ``<!-- report: NAME/TABLE -->`` markers.
    """
    import re

    from btfcore.atomic import atomic_path

    if not re.fullmatch(r"[A-Za-z0-9_.-]+", name):
        raise ValueError(f"result name {name!r}: use letters, digits, '-', '_' and '.'")
    out = Path(folder) if folder is not None else repo_root() / RESULTS_DIR
    out.mkdir(parents=True, exist_ok=True)
    doc = {"name": name, **(started or provenance(command)), "figures": _plain(figures)}
    if tables is not None:
        doc["tables"] = _plain(tables)
    path = out / f"{name}.json"
    with atomic_path(path, suffix=".json") as tmp:
        Path(tmp).write_text(json.dumps(doc, indent=1, sort_keys=False) + "\n", encoding="utf-8")
    return path


def load(name: str, folder=None) -> dict:
    """The recorded measurement ``NAME`` (the whole document: provenance and ``figures``)."""
    base = Path(folder) if folder is not None else repo_root() / RESULTS_DIR
    return json.loads((base / f"{name}.json").read_text(encoding="utf-8"))


def _plain(x):
    """``x`` with numpy types, tuples and paths made plain JSON."""
    import numpy as np

    if isinstance(x, dict):
        return {str(k): _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if isinstance(x, np.ndarray):
        return _plain(x.tolist())
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, Path):
        return str(x)
    if isinstance(x, float) and (x != x or x in (float("inf"), float("-inf"))):
        return None
    return x
