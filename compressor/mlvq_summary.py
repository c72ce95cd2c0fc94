"""What ``mlvq info FILE.mlvq`` reports: the file's codebooks, sections and size accounting.

Kept apart from :mod:`btfcore.mlvq_format` (which reads and writes the
file) because it joins the format with the size accounting of
:mod:`btfcore.sizes`, which itself reads the format's stream table: here
both are imported one way, and the format imports neither.
"""
from __future__ import annotations

import os

from btfcore.mlvq_format import INDEX, MIP_VERSION, VERSION, codebook_names, read_header, read_mlvq
from btfcore.sizes import size_report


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
        (raw size over file size) and ``metadata``.
    """
    path = os.fspath(path)
    m = read_mlvq(path)
    h, data_start, blob = read_header(path)
    secs = {s["name"]: s for s in h["sections"] + (h["mip"]["sections"] if "mip" in h else [])}
    # "stored" counts each index stream's payload after its mode byte, as huffman.plan does.
    coded = {n: s["bytes"] - 1 for n, s in secs.items() if s["encoding"] == INDEX and not n.startswith("mip")}
    rep = size_report(m, stored_bytes=coded)
    return {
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
    return "\n".join(lines)
