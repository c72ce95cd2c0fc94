"""What ``mlvq info`` reports about a BTF input (container, FMF file or image folder)."""
from __future__ import annotations

import os

import numpy as np
from tqdm import tqdm

from btfcore.container import open_btf
from . import detect, fmf, ubo2003


class _Range:
    """Running min / max / mean over blocks, in float64 accumulators only."""

    def __init__(self):
        self.lo, self.hi, self.total, self.count = np.inf, -np.inf, 0.0, 0

    def add(self, block) -> None:
        block = np.asarray(block)
        if block.size:
            self.lo = min(self.lo, float(block.min()))
            self.hi = max(self.hi, float(block.max()))
            self.total += float(block.sum(dtype=np.float64))
            self.count += block.size

    def result(self) -> dict:
        return {"min": self.lo, "max": self.hi, "mean": self.total / max(1, self.count)}


def _rings(theta_rad) -> list:
    """Distinct polar angles in degrees (rounded to 0.1), the rings of a direction set."""
    return sorted({round(float(t), 1) for t in np.degrees(np.asarray(theta_rad))})


def _folder_bytes(files) -> int:
    return int(sum(os.path.getsize(p) for p in files))


def describe_btf(path, *, value_range: bool = True, progress: bool = True, block_texels: int = 1024) -> dict:
    """Describe a BTF input without loading it whole.

    Parameters
    ----------
    path : str or os.PathLike
        A ``.btfc`` container, a UBO2014 ``.btf`` or an image folder.
    value_range : bool
        Also stream through every value for its min, max and mean (reads the
        whole input: seconds for a container, longer for images or FMF).
    progress : bool
        tqdm bar while streaming.

    Returns
    -------
    dict
        ``file``, ``source`` (``"btfc"``, ``"fmf"`` or ``"images"``), ``kind``,
        ``shape``, ``texels`` (``[H, W]``), ``hdr``, ``dtype``, ``bytes`` (on disk),
        ``directions`` (counts and theta rings, or the grid name), ``values``
        (``min``/``max``/``mean`` or ``None``) and ``metadata``.

    Raises
    ------
    BTFFormatError
        Malformed input, as the readers raise it.
    """
    path = os.fspath(path)
    source = detect(path)
    rng = _Range()
    if source == "btfc":
        btf = open_btf(path)
        if value_range:
            rows = max(1, block_texels // btf.width)
            for y in tqdm(range(0, btf.height, rows), desc="scanning values", unit="block", disable=not progress):
                rng.add(btf.data[y:y + rows])
        if btf.kind == "measured":
            dirs = {"views": len(btf.views), "lights": len(btf.lights),
                    "view_theta_deg": _rings(btf.views[:, 0]), "light_theta_deg": _rings(btf.lights[:, 0])}
        else:
            from btfcore.container import GRID_NAME

            dirs = {"grid": GRID_NAME, "samples_per_texel": int(np.prod(btf.data.shape[2:6]))}
        d = {"kind": btf.kind, "shape": list(btf.data.shape), "hdr": btf.hdr, "dtype": btf.data.dtype.name,
             "bytes": os.path.getsize(path), "directions": dirs, "metadata": btf.metadata}
    elif source == "fmf":
        h = fmf.read_header(path)
        clamped = 0
        if value_range:
            for _, _, vals, n in fmf.iter_blocks(h, block_texels=block_texels, progress=progress):
                rng.add(vals)
                clamped += n
        d = {"kind": "measured", "shape": [h.height, h.width, len(h.views), len(h.lights), 3], "hdr": True,
             "dtype": {2: "float16", 4: "float32", 8: "float64"}[h.scalar_size] + " SVD factors",
             "bytes": os.path.getsize(path),
             "directions": {"views": len(h.views), "lights": len(h.lights),
                            "view_theta_deg": _rings(h.views[:, 0]), "light_theta_deg": _rings(h.lights[:, 0])},
             "metadata": {"format": "ubo2014-fmf", "version": h.version, "components": h.n_components,
                          "dynamic_range_reduction": h.dynamic_range_reduction, "setup": h.setup,
                          "sensor": h.sensor, "light_source": h.light_source, "ppmm": h.ppmm,
                          "height_map": list(h.height_map.shape) if h.height_map is not None else None,
                          **({"clamped_negative": clamped} if value_range else {})}}
    else:
        idx = ubo2003.scan(path)
        files = idx["files"]
        first = files[(idx["views"][0], idx["lights"][0])]
        img0 = ubo2003.read_image(first, idx["ext"])
        if value_range:
            for key in tqdm(sorted(files), desc="scanning images", unit="image", disable=not progress):
                img = img0 if files[key] == first else ubo2003.read_image(files[key], idx["ext"])
                rng.add(img)
        vt = [v[0] for v in idx["views"]]
        lt = [l[0] for l in idx["lights"]]
        d = {"kind": "measured", "shape": [*img0.shape[:2], len(idx["views"]), len(idx["lights"]), 3],
             "hdr": idx["hdr"], "dtype": f"{idx['ext'][1:]} images", "bytes": _folder_bytes(files.values()),
             "directions": {"views": len(idx["views"]), "lights": len(idx["lights"]),
                            "view_theta_deg": sorted(set(vt)), "light_theta_deg": sorted(set(lt))},
             "metadata": {"format": idx["format"], "files": len(files)}}
    d["texels"] = d["shape"][:2]
    d["values"] = rng.result() if value_range else None
    return {"file": path, "source": source, **d}


def format_btf_description(d: dict) -> str:
    """Human-readable text of :func:`describe_btf`'s dictionary."""
    h, w = d["texels"]
    dirs = d["directions"]
    lines = [f"{d['file']}: {d['kind']} BTF ({d['source']}), {h} x {w} texels, "
             f"{'HDR' if d['hdr'] else 'LDR'}, {d['dtype']}, {d['bytes']:,} bytes",
             f"  shape {tuple(d['shape'])}"]
    if "grid" in dirs:
        lines.append(f"  directions: grid {dirs['grid']} ({dirs['samples_per_texel']:,} samples per texel)")
    else:
        ring = lambda t: ", ".join(f"{x:g}" for x in t)  # noqa: E731
        lines.append(f"  directions: {dirs['views']} views (theta {ring(dirs['view_theta_deg'])} deg) x "
                     f"{dirs['lights']} lights (theta {ring(dirs['light_theta_deg'])} deg)")
    v = d["values"]
    if v is not None:
        lines.append(f"  values: min {v['min']:.6g}, max {v['max']:.6g}, mean {v['mean']:.6g}")
    meta = {k: val for k, val in d["metadata"].items() if k not in ("views", "lights")}
    if meta:
        shown = ", ".join(f"{k}={val}" for k, val in list(meta.items())[:12])
        lines.append(f"  metadata: {shown[:400]}")
    return "\n".join(lines)
