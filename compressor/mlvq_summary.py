"""What ``mlvq info FILE.mlvq`` reports: the file's codebooks, sections and size accounting.

Kept apart from :mod:`btfcore.mlvq_format` (which reads and writes the
file) because it joins the format with the size accounting of
:mod:`btfcore.sizes`, which itself reads the format's stream table: here
both are imported one way, and the format imports neither.
"""
from __future__ import annotations

import os

import math

from btfcore import entropy
from btfcore import huffman as hc
from btfcore.mlvq_format import (INDEX, MIP_VERSION, VERSION, _streams, codebook_names, read_header, read_mlvq,
                                 stream_layout)
from btfcore.sizes import size_report

#: The kinds of bytes :func:`breakdown` sorts a file into, in table order.
KINDS = ("index", "chroma index", "scales", "entry values", "chroma points", "header")


def section_kind(name: str) -> str:
    """What a section holds: one of :data:`KINDS` but ``header`` (the prefix and JSON header)."""
    if name == "M.chroma" or (name.startswith("C") and name.endswith(".index")):
        return "chroma index"
    if name.endswith(".index") or name == "M.lum":
        return "index"
    if name.endswith(".scale"):
        return "scales"
    if name == "P1.values":
        return "entry values"
    if name == "C0.points":
        return "chroma points"
    raise ValueError(f"unknown section {name!r}")


def section_level(name: str, scheme: int) -> str:
    """The level a section belongs to: ``texel``, ``4`` .. ``0`` (``M`` at the scheme's level), or ``mip``."""
    if name.startswith("mip"):
        return "mip"
    if name.startswith("texels."):
        return "texel"
    if name.startswith("M."):
        return str(scheme)
    return name[1]


def breakdown(h: dict, m, data_start: int) -> dict:
    """Where the bytes of a ``.mlvq`` file go: by level and kind, and per index stream its entropies.

    Parameters
    ----------
    h : dict
        The file's header (:func:`btfcore.mlvq_format.read_header`).
    m : MLVQ
        Its codebooks (:func:`btfcore.mlvq_format.read_mlvq`).
    data_start : int
        Bytes of the prefix and header.

    Returns
    -------
    dict
        ``by_level`` ``{level: {kind: bytes}}``, ``by_kind`` ``{kind: bytes}``
        (``header``: prefix and JSON header) and ``streams``: per base index
        stream ``count``, ``alphabet``, ``dims``, ``mode``, ``bytes`` (the
        section, mode byte included), ``fixed_bytes`` (C.R.4), ``hc_bytes``
        (the paper's HC), ``table_bytes`` (Huffman fields, tree and sync table
        of the stored code; 0 in modes 0 and 3), the entropies of
        :func:`btfcore.entropy.stream_entropies` in bits per index and, as
        ``*_bytes``, times the count over 8, ``headroom``: ``bytes`` minus
        the smaller of ``h0_bytes`` and ``h_delta_bytes`` (over a static code
        of the indices or their differences), and ``headroom_context``:
        ``bytes`` minus the smallest conditional figure (over a static code
        given the best single context; optimistic, see :mod:`btfcore.entropy`).
    """
    secs = h["sections"] + (h["mip"]["sections"] if "mip" in h else [])
    by_level, by_kind = {}, {k: 0 for k in KINDS}
    by_kind["header"] = data_start
    for s in secs:
        name = s["name"]
        if name.startswith("mip"):
            kind = "index" if s["encoding"] == INDEX else "scales"
        else:
            kind = section_kind(name)
        lvl = section_level(name, m.scheme)
        by_level.setdefault(lvl, {k: 0 for k in KINDS if k != "header"})[kind] += s["bytes"]
        by_kind[kind] += s["bytes"]
    flat = _streams(m)
    streams = {}
    for s in h["sections"]:
        if s["encoding"] != INDEX:
            continue
        name, values, alphabet = s["name"], flat[s["name"]], s["alphabet"]
        dims, parent = stream_layout(name, m.scheme, m.width)
        pdims = stream_layout(parent, m.scheme, m.width)[0] if parent else 1
        e = entropy.stream_entropies(values, alphabet, dims, flat[parent] if parent else None, pdims)
        p = hc.plan(values, alphabet) if values.size else None
        table = 0
        if p is not None and s.get("mode") in ("huffman", "delta-huffman"):
            table = hc.FIELD_BYTES + p.tree_bytes + p.sync_bytes
        row = {"count": int(values.size), "alphabet": int(alphabet), "dims": int(dims), "mode": s.get("mode"),
               "bytes": int(s["bytes"]), "fixed_bytes": hc.packed_bytes(values.size, hc.index_bits(alphabet)),
               "hc_bytes": int(p.hc_bytes) if p else 0, "table_bytes": int(table)}
        for k, v in e.items():
            row[k] = v
            if k.startswith("h") and v is not None:
                row[f"{k}_bytes"] = math.ceil(v * values.size / 8)
        row["headroom"] = row["bytes"] - min(row["h0_bytes"], row["h_delta_bytes"])
        row["headroom_context"] = row["bytes"] - min(row[k] for k in ("h_left_bytes", "h_up_bytes", "h_parent_bytes")
                                                      if row.get(k) is not None)
        streams[name] = row
    return {"by_level": by_level, "by_kind": by_kind, "streams": streams}


def describe(path) -> dict:
    """Everything ``mlvq info`` shows about a ``.mlvq`` file (the file is fully validated).

    Returns
    -------
    dict
        ``file``, ``file_bytes``, ``scheme``, ``hdr``, ``colour_model``,
        ``texels`` (``[H, W]``), ``quality`` (from the metadata, or ``None``),
        ``codebooks`` (entries per codebook), ``sections`` (bytes per section,
        with each index stream's mode), ``sizes`` (:func:`btfcore.sizes.size_report`
        with the file's actual index-stream bytes as "stored"), ``ratio_file``
        (raw size over file size), ``metadata`` and ``breakdown`` (:func:`breakdown`).
    """
    path = os.fspath(path)
    m = read_mlvq(path)
    h, data_start, blob = read_header(path)
    secs = {s["name"]: s for s in h["sections"] + (h["mip"]["sections"] if "mip" in h else [])}
    # "stored" counts each index stream's payload after its mode byte, as huffman.plan does.
    coded = {n: s["bytes"] - 1 for n, s in secs.items() if s["encoding"] == INDEX and not n.startswith("mip")}
    rep = size_report(m, stored_bytes=coded)
    return {
        "breakdown": breakdown(h, m, data_start),
        "file": path,
        "file_bytes": len(blob),
        "header_bytes": data_start,
        "format_version": MIP_VERSION if m.mip else VERSION,
        "parameterization": h["parameterization"],
        "scheme": m.scheme,
        "hdr": m.hdr,
        "colour_model": m.colour_model,
        "texels": [m.height, m.width],
        "quality": m.metadata.get("quality"),
        "codebooks": {n: int(h["codebooks"][n]) for n in codebook_names(m.scheme)},
        "sections": {n: {"bytes": s["bytes"], "encoding": s["encoding"], **({"mode": s.get("mode")}
                     if s["encoding"] == INDEX else {})} for n, s in secs.items()},
        "sizes": rep,
        "ratio_file": rep["raw_bytes"] / len(blob),
        "metadata": m.metadata,
        "mip": [[L.height, L.width] for L in m.mip],
        "mip_bytes": sum(s["bytes"] for s in h["mip"]["sections"]) if "mip" in h else 0,
    }


def format_description(d: dict) -> str:
    """Human-readable text of :func:`describe`'s dictionary (what ``mlvq info FILE.mlvq`` prints)."""
    s = d["sizes"]
    lines = [
        f"{d['file']}: MLVQ v{d['format_version']}, {d['parameterization']}",
        f"  scheme {d['scheme']}D separation, {'HDR' if d['hdr'] else 'LDR'}, colour model {d['colour_model']}, "
        f"{d['texels'][0]} x {d['texels'][1]} texels, quality {d['quality'] if d['quality'] is not None else '-'}",
        "  codebooks: " + ", ".join(f"{n} {v}" for n, v in d["codebooks"].items()),
        f"  raw {s['raw_bytes']:,} B | C.R.1 {s['cr1_bytes']:,} B = 1:{s['cr1']:.1f} | "
        f"C.R.4 {s['cr4_bytes']:,} B = 1:{s['cr4']:.1f} | HC {s['hc_bytes']:,} B = 1:{s['hc']:.1f} | "
        f"stored {s['stored_bytes']:,} B = 1:{s['stored']:.1f}",
        f"  file {d['file_bytes']:,} B (header {d['header_bytes']:,} B) = 1:{d['ratio_file']:.1f}",
    ]
    if d.get("mip"):
        lines.append(f"  mip levels: {len(d['mip'])} ({', '.join(f'{h} x {w}' for h, w in d['mip'])}), "
                     f"{d['mip_bytes']:,} B of texel tables")
    lines += [
        "  sections:",
    ]
    for n, sec in d["sections"].items():
        mode = f" ({sec['mode']})" if "mode" in sec else ""
        lines.append(f"    {n:<14} {sec['bytes']:>12,} B  {sec['encoding']}{mode}")
    if "breakdown" in d:
        lines.append(format_breakdown(d["breakdown"]))
    return "\n".join(lines)


def format_breakdown(b: dict) -> str:
    """Text tables of :func:`breakdown`: bytes by level and kind, then the index streams' entropies."""
    kinds = [k for k in KINDS if k != "header"]
    total = sum(b["by_kind"].values())
    lines = ["  bytes by level and kind:",
             "    " + f"{'level':<6}" + "".join(f"{k:>14}" for k in kinds) + f"{'total':>12}{'share':>8}"]
    for lvl, row in b["by_level"].items():
        t = sum(row.values())
        lines.append("    " + f"{lvl:<6}" + "".join(f"{row[k]:>14,}" for k in kinds) + f"{t:>12,}{t / total:>8.1%}")
    lines.append("    " + f"{'all':<6}" + "".join(f"{b['by_kind'][k]:>14,}" for k in kinds)
                 + f"{total - b['by_kind']['header']:>12,}")
    lines.append(f"    header {b['by_kind']['header']:,} B ({b['by_kind']['header'] / total:.1%}); file {total:,} B")
    lines.append("  index streams (bytes; H = entropy x count / 8, plug-in; H|c: given the left, upper or "
                 "parent's-sibling index; headroom = stored - min(H(X), H(D)), and - min(H|c)):")
    lines.append("    " + f"{'stream':<13}{'count':>9}{'alphabet':>9}  {'mode':<14}{'stored':>9}{'C.R.4':>9}"
                 f"{'HC':>9}{'H(X)':>9}{'H(D)':>9}{'H|left':>9}{'H|up':>9}{'H|par':>9}{'headroom':>10}{'|c':>8}")
    for n, r in b["streams"].items():
        par = f"{r['h_parent_bytes']:>9,}" if r.get("h_parent") is not None else f"{'-':>9}"
        lines.append("    " + f"{n:<13}{r['count']:>9,}{r['alphabet']:>9,}  {str(r['mode']):<14}{r['bytes']:>9,}"
                     f"{r['fixed_bytes']:>9,}{r['hc_bytes']:>9,}{r['h0_bytes']:>9,}{r['h_delta_bytes']:>9,}"
                     f"{r['h_left_bytes']:>9,}{r['h_up_bytes']:>9,}{par}{r['headroom']:>10,}{r['headroom_context']:>8,}")
    return "\n".join(lines)
