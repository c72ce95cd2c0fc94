"""Table 1 of Egert & Havran (2014) from our measurements: ``table1.md``, ``.csv`` and ``.json``.

Columns follow the paper's own ("our") columns, in its order::

    BTF | T | C.R.1 1D 2D 3D 4D | C.R.4 1D 2D 3D 4D | best | HC | best/2D | HC/2D | MSSIM | ΔE mean | ΔE p95

* ``T``: wall time of one compression (mean over the schemes run), in seconds
  for our rows and hours for the paper's.
* ``C.R.1`` / ``C.R.4`` per scheme, ``best`` = the largest C.R.4,
  ``HC`` = the Huffman-coded size of the best scheme
  (see :mod:`btfcore.sizes` for the byte accounting).
* ``best/2D`` = best / C.R.4(2D) - 1 and ``HC/2D`` = HC / C.R.4(2D) - 1 (the
  gain over HFM10's 2D separation).
* ``MSSIM`` of the best scheme's renders against the uncompressed renders
  (the paper's measure, luma only: :func:`compressor.metrics.mssim`).
* ``ΔE mean`` / ``ΔE p95``: CIEDE2000 of the same renders over the object's
  pixels (:func:`compressor.metrics.delta_e`), mean over the images of each
  image's mean and 95th percentile.  Not in the paper (its rows show "–").

Extra column groups (the baselines' FMF and PCA columns, issue 7) are appended
after ΔE through :class:`ColumnGroup`; the paper's columns stay first and
unchanged.

The CSV and JSON carry more columns than the Markdown's first table
(:data:`COLUMNS`): per scheme its MSSIM and ΔE (``mssim_2d``,
``de_mean_2d``, ...) and its tensor errors (``tensor_rel_rmse_2d``, ...),
and the best scheme's tensor errors (``tensor_rel_rmse``, ...); the Markdown
shows them in its second and third tables.

The average row averages every numeric column arithmetically and then forms
``best/2D`` and ``HC/2D`` from the averaged columns, as the paper's Avg rows
do (e.g. its 1:631 / 1:546 = +15 %).  The paper's average rows are read from
its text in ``shared/paper`` (:func:`read_paper_table`), never retyped.
"""
from __future__ import annotations

import csv
import io
import json
import math
import os
from pathlib import Path

from btfcore.atomic import atomic_open

SCHEMES = (1, 2, 3, 4)
#: Tensor errors (keys of :func:`compressor.metrics.tensor_errors`) the table carries, with their headers.
TENSOR_COLUMNS = (("rel_rmse", "rel. RMS"), ("ssim_mean", "SSIM mean"), ("ssim_min", "SSIM worst"),
                  ("chroma_de_mean", "chroma ΔE mean"), ("chroma_de_p95", "chroma ΔE p95"), ("de_mean", "ΔE mean"),
                  ("de_mean_dark", "ΔE -2 stops"), ("channel_bias_max", "channel bias"),
                  ("energy_mean", "energy err."), ("peak_ratio", "brightest 1 %"), ("max_abs", "max |d|"))
#: Render measures per scheme: the paper's scenes, then the close-up (a texel about a pixel).
RENDER_MEASURES = ("mssim", "de_mean", "de_p95", "close_mssim", "close_de_mean", "close_de_p95")
#: Columns of the Markdown's first table after the paper's: ours only.
MAIN_COLUMNS = (["time_s"] + [f"cr1_{k}d" for k in SCHEMES] + [f"cr4_{k}d" for k in SCHEMES]
                + ["best", "hc", "best_over_2d", "hc_over_2d", "mssim", "de_mean", "de_p95", "close_mssim",
                   "close_de_mean"])
#: Numeric columns of a row (keys of :func:`table_row`): the first table's, in the paper's order, then per
#: scheme MSSIM, ΔE and tensor errors, then the best scheme's tensor errors.
COLUMNS = (MAIN_COLUMNS
           + [f"{m}_{k}d" for m in RENDER_MEASURES for k in SCHEMES]
           + [f"tensor_{t}_{k}d" for t, _ in TENSOR_COLUMNS for k in SCHEMES]
           + [f"tensor_{t}" for t, _ in TENSOR_COLUMNS])
PAPER_FILE = "egert-havran-2014-parallel-btf-mlvq.md"
#: The 18 numeric fields of a row of the paper's table, in its order.
_PAPER_FIELDS = (["time_h_ha10", "time_h", "cr1_ha10", "cr4_ha10"] + [f"cr1_{k}d" for k in SCHEMES]
                 + [f"cr4_{k}d" for k in SCHEMES]
                 + ["best", "hc", "best_over_2d", "hc_over_2d", "mssim_ha10", "mssim"])


# ----------------------------------------------------------------- extra columns
class ColumnGroup:
    """Extra columns appended after the paper's (e.g. a baseline at equal bytes).

    Parameters
    ----------
    title : str
        Group name, prefixed to each column header (``"FMF"``).
    columns : sequence of (key, header, kind)
        ``kind`` is ``"ratio"`` (shown ``1:N``), ``"pct"``, ``"time"`` (seconds),
        ``"float"`` (three decimals) or ``"de"`` (a ΔE, two decimals).
    values : dict
        Material name -> ``{key: number or None}``.

    Examples
    --------
    >>> g = ColumnGroup("FMF", [("ratio", "C.R.", "ratio"), ("mssim", "MSSIM", "float")],
    ...                 {"wool": {"ratio": 240.0, "mssim": 0.91}})
    >>> g.keys()
    ['fmf_ratio', 'fmf_mssim']
    """

    KINDS = ("ratio", "pct", "time", "float", "de")

    def __init__(self, title: str, columns, values: dict):
        self.title = str(title)
        self.columns = [(str(k), str(h), str(kind)) for k, h, kind in columns]
        for _, _, kind in self.columns:
            if kind not in self.KINDS:
                raise ValueError(f"column kind must be one of {self.KINDS}, got {kind!r}")
        self.values = {str(m): dict(v) for m, v in values.items()}

    def prefix(self) -> str:
        return "".join(c if c.isalnum() else "_" for c in self.title.lower()) + "_"

    def keys(self) -> list[str]:
        """Flat keys of this group's columns in rows, CSV and JSON (``<title>_<key>``)."""
        return [self.prefix() + k for k, _, _ in self.columns]

    def headers(self) -> list[str]:
        return [f"{self.title} {h}" for _, h, _ in self.columns]

    def fill(self, row: dict) -> None:
        """Add this group's values for ``row['material']`` to ``row`` (``None`` where missing)."""
        vals = self.values.get(row["material"], {})
        for (k, _, _), flat in zip(self.columns, self.keys()):
            v = vals.get(k)
            row[flat] = None if v is None else float(v)

    def cells(self, row: dict) -> list[str]:
        out = []
        for (_, _, kind), flat in zip(self.columns, self.keys()):
            v = row.get(flat)
            out.append(_ratio(v) if kind == "ratio" else _pct(v) if kind == "pct"
                       else _fmt_time(v, "s") if kind == "time" else _de(v) if kind == "de"
                       else ("–" if v is None else f"{v:.3f}"))
        return out


def _extra_keys(extra_columns) -> list[str]:
    return [k for g in (extra_columns or ()) for k in g.keys()]


# ----------------------------------------------------------------- the paper
def find_paper(start=None) -> Path | None:
    """Locate the paper's text: ``$MLVQ_PAPER``, else ``shared/paper`` beside or inside the checkout.

    ``$MLVQ_PAPER`` may name the text itself or the folder that holds it
    (:data:`PAPER_FILE`).
    """
    env = os.environ.get("MLVQ_PAPER")
    if env:
        p = Path(env)
        return p / PAPER_FILE if p.is_dir() else p
    here = Path(start or __file__).resolve()
    for parent in here.parents:
        for cand in (parent / "shared" / "paper" / PAPER_FILE, parent.parent / "shared" / "paper" / PAPER_FILE):
            if cand.is_file():
                return cand
    return None


def _number(cell: str):
    """``1:631`` -> 631.0, ``+15%`` -> 0.15, ``<b>1:485</b>`` -> 485.0, ``0.823`` -> 0.823."""
    s = cell.replace("<b>", "").replace("</b>", "").strip()
    if s.startswith("1:"):
        return float(s[2:])
    if s.endswith("%"):
        return float(s[:-1]) / 100.0
    return float(s)


def read_paper_table(path=None) -> dict:
    """Rows of the paper's Table 1, by BTF name (``"wool"``, ..., ``"Avg"``, ``"Avg(LDR)"``).

    Each row maps the field names of :data:`_PAPER_FIELDS` to numbers (ratios
    as the ``N`` of ``1:N``, percentages as fractions).  Returns ``{}`` when
    the paper's text is not found.
    """
    path = Path(path) if path else find_paper()
    if path is None or not path.is_file():
        return {}
    rows = {}
    for line in path.read_text(encoding="utf-8").splitlines():
        cells = line.split("\t")
        if len(cells) < 1 + len(_PAPER_FIELDS) or not cells[0].strip():
            continue
        name = cells[0].split("<sup>")[0].strip()
        try:
            values = [_number(c) for c in cells[1:1 + len(_PAPER_FIELDS)]]
        except ValueError:
            continue  # a header line
        rows[name] = dict(zip(_PAPER_FIELDS, values))
    return rows


# ----------------------------------------------------------------- our rows
def schemes_by_number(result: dict) -> dict[int, dict]:
    """A result's per-scheme records keyed by scheme number: ``int`` as the evaluation writes them,
    strings once read back from ``table1.json``."""
    return {int(k): v for k, v in (result.get("schemes") or {}).items()}


def table_row(result: dict) -> dict:
    """One table row from one material's measurements.

    Parameters
    ----------
    result : dict
        ``{"material": str, "schemes": {k: {"time_s", "cr1", "cr4", "hc", "mssim"}}}``
        for the schemes that were run (keys may be ``int`` or ``str``);
        optional per scheme: ``de_mean``, ``de_p95`` and ``tensor`` (a
        :func:`compressor.metrics.tensor_errors` result).

    Returns
    -------
    dict
        ``material``, ``best_scheme`` and every key of :data:`COLUMNS`
        (``None`` where a scheme was not run).
    """
    sch = schemes_by_number(result)
    row = {"material": result["material"]}
    times = [v["time_s"] for v in sch.values() if v.get("time_s") is not None]
    row["time_s"] = sum(times) / len(times) if times else None
    for k in SCHEMES:
        e = sch.get(k, {})
        row[f"cr1_{k}d"] = e.get("cr1")
        row[f"cr4_{k}d"] = e.get("cr4")
        for m in RENDER_MEASURES:
            row[f"{m}_{k}d"] = e.get(m)
        for t, _ in TENSOR_COLUMNS:
            row[f"tensor_{t}_{k}d"] = (e.get("tensor") or {}).get(t)
    if sch:
        best_k = max(sch, key=lambda k: (sch[k]["cr4"], -k))
        row["best_scheme"] = best_k
        row["best"] = sch[best_k]["cr4"]
        row["hc"] = sch[best_k]["hc"]
        for m in RENDER_MEASURES:
            row[m] = sch[best_k].get(m)
        for t, _ in TENSOR_COLUMNS:
            row[f"tensor_{t}"] = row[f"tensor_{t}_{best_k}d"]
    else:
        row.update(best_scheme=None, best=None, hc=None, **dict.fromkeys(RENDER_MEASURES))
        row.update({f"tensor_{t}": None for t, _ in TENSOR_COLUMNS})
    _gains(row)
    return row


def _gains(row: dict) -> None:
    two = row.get("cr4_2d")
    ok = two not in (None, 0)
    row["best_over_2d"] = row["best"] / two - 1.0 if ok and row.get("best") is not None else None
    row["hc_over_2d"] = row["hc"] / two - 1.0 if ok and row.get("hc") is not None else None


def average_row(rows: list[dict], name: str = "Avg", extra_keys=()) -> dict:
    """Arithmetic mean of every column over the rows that have it; gains from the means.

    ``extra_keys``: flat keys of extra column groups to average too.
    """
    avg = {"material": name, "best_scheme": None}
    for col in list(COLUMNS) + list(extra_keys):
        vals = [r[col] for r in rows if r.get(col) is not None]
        avg[col] = sum(vals) / len(vals) if vals else None
    _gains(avg)
    return avg


# ----------------------------------------------------------------- formatting
def _ratio(v):
    return "–" if v is None else f"1:{v:.0f}" if v >= 10 else f"1:{v:.1f}"


def _pct(v):
    return "–" if v is None else f"{100 * v:+.0f}%"


def _de(v):
    return "–" if v is None else f"{v:.2f}"


def _fmt_time(v, unit):
    if v is None:
        return "–"
    return f"{v:.1f} {unit}" if v >= 1 or unit == "h" else f"{v:.2f} {unit}"


def _md_cells(row: dict, time_unit: str, time_key: str = "time_s", bold_best: bool = True) -> list[str]:
    cells = [row["material"], _fmt_time(row.get(time_key), time_unit)]
    cells += [_ratio(row.get(f"cr1_{k}d")) for k in SCHEMES]
    for k in SCHEMES:
        c = _ratio(row.get(f"cr4_{k}d"))
        if bold_best and row.get("best_scheme") == k:
            c = f"**{c}**"
        cells.append(c)
    cells += [_ratio(row.get("best")), _ratio(row.get("hc")), _pct(row.get("best_over_2d")),
              _pct(row.get("hc_over_2d"))]
    m = row.get("mssim")
    cells.append("–" if m is None else f"{m:.3f}")
    cells += [_de(row.get("de_mean")), _de(row.get("de_p95"))]
    m = row.get("close_mssim")
    cells += ["–" if m is None else f"{m:.3f}", _de(row.get("close_de_mean"))]
    return cells


HEADER = (["BTF", "T", "C.R.1 1D", "C.R.1 2D", "C.R.1 3D", "C.R.1 4D", "C.R.4 1D", "C.R.4 2D", "C.R.4 3D",
           "C.R.4 4D", "C.R.4 best", "C.R.4 HC", "best/2D", "HC/2D", "MSSIM", "ΔE mean", "ΔE p95", "close MSSIM",
           "close ΔE"])


def _md_table(lines: list[list[str]], header=HEADER) -> str:
    out = ["| " + " | ".join(header) + " |", "|" + "|".join(["---"] + ["--:"] * (len(header) - 1)) + "|"]
    out += ["| " + " | ".join(c) + " |" for c in lines]
    return "\n".join(out)


def _tensor_cell(key: str, v) -> str:
    if v is None:
        return "–"
    if key == "channel_bias_max":
        return f"{100 * v:+.1f} %"
    if key in ("rel_rmse", "ssim_mean", "ssim_min", "energy_mean"):
        return f"{v:.4f}"
    if key in ("peak_ratio", "max_abs"):
        return f"{v:.3f}"
    return _de(v)


def render_markdown(rows: list[dict], *, paper: dict | None = None, meta: dict | None = None,
                    results: list[dict] | None = None, extra_columns=None) -> str:
    """The Markdown document: our rows, our average, the paper's averages beside them, notes.

    ``extra_columns``: :class:`ColumnGroup` s appended after MSSIM (their
    values must already be in ``rows``, see :meth:`ColumnGroup.fill`).
    """
    meta = meta or {}
    groups = list(extra_columns or ())
    avg = average_row(rows, extra_keys=_extra_keys(groups)) if rows else None

    def cells(r, unit, **kw):
        return _md_cells(r, unit, **kw) + [c for g in groups for c in g.cells(r)]

    lines = [cells(r, "s") for r in rows]
    if avg is not None and len(rows) > 1:
        lines.append(cells(avg, "s", bold_best=False))
    paper = paper or {}
    for name in ("Avg(LDR)", "Avg(HDR)", "Avg"):
        if name in paper:
            pr = dict(paper[name], material=f"paper {name}")
            lines.append(cells(pr, "h", time_key="time_h", bold_best=False))
    parts = ["# Table 1: compression time, ratio, MSSIM and ΔE", ""]
    if meta:
        parts.append(" ".join(f"{k}: {v};" for k, v in meta.items()).rstrip(";") + ".")
        parts.append("")
    parts.append(_md_table(lines, HEADER + [h for g in groups for h in g.headers()]))
    parts.append("")
    parts.append("T: wall time of one compression, mean over the schemes run (ours in seconds on this "
                 "machine, the paper's in hours for 256 x 256 texels on a GTX 780 Ti). "
                 "Bold: the best C.R.4; HC: Huffman-coded index streams of the best scheme; "
                 "best/2D and HC/2D: gain over the 2D separation of HFM10; MSSIM: the best scheme's "
                 "renders (every scene and light of the settings above) against the "
                 "uncompressed renders with the same sampler seed, averaged over the images (the paper's "
                 "measure: display luma only); ΔE: CIEDE2000 of the same renders over the object's pixels "
                 "(the mean and the 95th percentile of each image, averaged over the images; about 1 is "
                 "a just-noticeable difference, above 5 a different colour; not in the paper); close MSSIM and "
                 "close ΔE: the same measures on the close-up (the sphere with a texel about a pixel, under every "
                 "light; the faithful line is judged on it). "
                 "Average rows: arithmetic mean "
                 "of each column, gains formed from the averaged columns (as the paper's Avg rows). "
                 "Paper rows: read from shared/paper (10 Bonn BTFs at 256 x 256 texels)."
                 if paper else
                 "T: wall time of one compression, mean over the schemes run. (The paper's text was "
                 "not found, so its averages are not shown; set MLVQ_PAPER to its path.)")
    if any(g.title == "Ours" for g in groups):
        parts.append("")
        parts.append("Ours stored: the best scheme's file as written, its index streams in the smallest of "
                     "fixed width, Huffman and Huffman of differences (not in the paper; docs/format.md, mode 2).")
    if results:
        parts += ["", "## MSSIM and ΔE per scheme, and the Monte Carlo noise floor", "",
                  "| BTF | " + " | ".join(f"MSSIM {k}D" for k in SCHEMES) + " | "
                  + " | ".join(f"ΔE {k}D" for k in SCHEMES) + " | noise floor MSSIM | noise floor ΔE | "
                  "compress time per scheme [s] |",
                  "|---|" + "--:|" * (2 * len(SCHEMES) + 3)]
        for res in results:
            sch = schemes_by_number(res)
            ms = [f"{sch[k]['mssim']:.3f}" if k in sch and sch[k].get("mssim") is not None else "–"
                  for k in SCHEMES]
            de = [_de(sch[k].get("de_mean")) if k in sch else "–" for k in SCHEMES]
            nf = res.get("noise_floor_mssim")
            ts = ", ".join(f"{k}D {sch[k]['time_s']:.1f}" for k in sorted(sch) if sch[k].get("time_s") is not None)
            parts.append(f"| {res['material']} | " + " | ".join(ms + de)
                         + f" | {'–' if nf is None else f'{nf:.3f}'} | {_de(res.get('noise_floor_de'))} | {ts or '–'} |")
        parts += ["", "Noise floor: MSSIM and ΔE of two renders of the uncompressed BTF with different sampler "
                  "seeds at the same spp: the scale of the Monte Carlo noise. Compressed renders share the "
                  "reference's seed, so their noise is correlated with it and their MSSIM and ΔE measure the "
                  "BTF's difference; they can lie beyond this value."]
        sweep = [p for res in results for p in res.get("rate_quality") or ()]
        if len({p.get("quality") for p in sweep}) > 1:
            parts += ["", "## Every file: rate and distortion per scheme and quality", "",
                      "| BTF | scheme | quality | C.R.4 | HC | MSSIM | ΔE mean | ΔE p95 | tensor rel. RMS | "
                      "tensor SSIM mean | tensor chroma ΔE |",
                      "|---|---|--:|--:|--:|--:|--:|--:|--:|--:|--:|"]
            for p in sorted(sweep, key=lambda p: (p["material"], p["scheme"], -(p.get("quality") or 0))):
                t = p.get("tensor") or {}
                q = p.get("quality")
                parts.append(f"| {p['material']} | {p['scheme']}D | {'default' if q is None else f'{q:g}'} | "
                             f"{_ratio(p.get('cr4'))} | {_ratio(p.get('hc'))} | "
                             f"{'–' if p.get('mssim') is None else format(p['mssim'], '.3f')} | "
                             f"{_de(p.get('de_mean'))} | {_de(p.get('de_p95'))} | "
                             f"{'–' if t.get('rel_rmse') is None else format(t['rel_rmse'], '.4f')} | "
                             f"{'–' if t.get('ssim_mean') is None else format(t['ssim_mean'], '.4f')} | "
                             f"{_de(t.get('chroma_de_mean'))} |")
            parts += ["", "The first table shows the first quality; this one every file of the sweep (the points "
                      "of `rate_distortion.png`)."]
        tens = [(res["material"], k, v["tensor"]) for res in results
                for k, v in sorted(schemes_by_number(res).items()) if v.get("tensor")]
        if tens:
            parts += ["", "## Errors of the BTF tensor per scheme (no render)", "",
                      "| BTF | scheme | " + " | ".join(h for _, h in TENSOR_COLUMNS) + " |",
                      "|---|---|" + "--:|" * len(TENSOR_COLUMNS)]
            for mat, k, e in tens:
                cells = [_tensor_cell(t, e.get(t)) for t, _ in TENSOR_COLUMNS]
                parts.append(f"| {mat} | {k}D | " + " | ".join(cells) + " |")
            parts += ["", "Each `.mlvq` file decoded as the plugin decodes it, against the resampled tensor "
                      "(`compressor.metrics.tensor_errors`, also `mlvq info FILE --against RESAMPLED.btfc`): "
                      "relative RMS of the RGB values; per-texel vector SSIM of luminance (the encoder's SSIM), "
                      "mean and worst texel; chroma ΔE: CIEDE2000 of each sample against the decoded sample "
                      "scaled to the original's luminance (only chromaticity counts), mean and 95th percentile; "
                      "ΔE: the same without the rescaling; ΔE -2 stops: the same two stops darker (the highlights "
                      "seen); channel bias: the luminance-weighted mean of the channel that moved most, decoded "
                      "over original, minus one; energy err.: per-texel 1 - sum(xy)/sum(x^2) of the luminance "
                      "(mean magnitude; positive: highlights flattened); brightest 1 %: the decoded luminance of "
                      "each texel's brightest 1 % of samples over the original's; max |d|: the largest error of "
                      "a sample."]
    return "\n".join(parts) + "\n"


def render_csv(rows: list[dict], extra_columns=None) -> str:
    """CSV with the numeric columns (ratios as the N of 1:N, gains as fractions), extra groups last."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    ek = _extra_keys(extra_columns)
    keys = ["material", "best_scheme", *COLUMNS, *ek]
    w.writerow(keys)
    body = list(rows) + ([average_row(rows, extra_keys=ek)] if len(rows) > 1 else [])
    for r in body:
        w.writerow(["" if r.get(k) is None else (repr(float(r[k])) if isinstance(r[k], float) else r[k])
                    for k in keys])
    return buf.getvalue()


def read_csv(path) -> list[dict]:
    """Read a ``table1.csv`` back (numbers as floats, empty cells as ``None``)."""
    with open(path, newline="") as f:
        out = []
        for rec in csv.DictReader(f):
            row = {}
            for k, v in rec.items():
                if k == "material":
                    row[k] = v
                elif v == "":
                    row[k] = None
                else:
                    row[k] = int(v) if k == "best_scheme" else float(v)
            out.append(row)
    return out


def _json_safe(x):
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {str(k): _json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_json_safe(v) for v in x]
    return x


def write_table(results: list[dict], out_dir, *, meta: dict | None = None, paper_path=None,
                extra: dict | None = None, extra_columns=None) -> dict:
    """Write ``table1.md``, ``table1.csv`` and ``table1.json`` atomically into ``out_dir``.

    Parameters
    ----------
    results : list of dict
        One per material (see :func:`table_row`); may carry more keys
        (``noise_floor_mssim``, per-image MSSIM, files), kept in the JSON.
    meta : dict, optional
        Run settings shown above the table and stored in the JSON.
    extra : dict, optional
        More top-level JSON content (e.g. rate-quality points).
    extra_columns : list of ColumnGroup, optional
        Column groups appended after MSSIM in all three files (the baselines).

    Returns
    -------
    dict
        The paths written, by extension.
    """
    out_dir = Path(out_dir)
    groups = list(extra_columns or ())
    rows = [table_row(r) for r in results]
    for r in rows:
        for g in groups:
            g.fill(r)
    ek = _extra_keys(groups)
    paper = read_paper_table(paper_path)
    paths = {ext: out_dir / f"table1.{ext}" for ext in ("md", "csv", "json")}
    out_dir.mkdir(parents=True, exist_ok=True)
    with atomic_open(paths["md"], "w") as f:
        f.write(render_markdown(rows, paper=paper, meta=meta, results=results, extra_columns=groups))
    with atomic_open(paths["csv"], "w") as f:
        f.write(render_csv(rows, groups))
    doc = {"meta": meta or {}, "columns": list(COLUMNS) + ek, "rows": rows,
           "average": average_row(rows, extra_keys=ek) if rows else None,
           "paper": {k: v for k, v in paper.items() if k.startswith("Avg")},
           "results": results}
    doc.update(extra or {})
    with atomic_open(paths["json"], "w") as f:
        json.dump(_json_safe(doc), f, indent=1)
    return paths
