"""Compress a BTF in parts on several cores, then merge their codebooks into one file.

One set of codebooks (:mod:`compressor.vq.encode`) is the default at any
size.  Bands are an option: ``--jobs N``
splits the texel rows into bands (``--bands``, default ``N``), encodes each
band with its own codebooks in ``N`` spawned processes, and concatenates the codebooks level by
level, offsetting every index by the entries of the bands before it.  The
merged file decodes every texel exactly as its band's codebooks did, so the
per-texel error promise of the thresholds holds unchanged; what it costs is
sharing across bands (entries that a later band would have reused are
repeated), measured in docs/compressor.md.

Each band checkpoints to ``CHECKPOINT.partP`` while it runs.  A finished band
is saved to ``CHECKPOINT.partP.done`` (its codebooks, a few hundred kB, in
place of the checkpoint with its caches), so ``--resume`` after an
interruption redoes only the bands that had not finished.
"""
from __future__ import annotations

import contextlib
import json
import os
import time

import numpy as np

from btfcore import codebooks as cbk
from btfcore.quantize import texel_quantizer


def bands(height: int, parts: int) -> list:
    """Row ranges ``[(r0, r1), ...]`` splitting ``height`` rows into ``parts`` near-equal bands (no empty ones)."""
    parts = max(1, min(int(parts), int(height)))
    edges = np.linspace(0, height, parts + 1).round().astype(int)
    return [(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:])]


def _offset(level: cbk.Level, by: int) -> cbk.Level:
    return cbk.Level(level.index + np.uint32(by), level.scale)


def merge(parts: list, raw_scales: list, metadata: dict | None = None) -> cbk.MLVQ:
    """One :class:`btfcore.codebooks.MLVQ` from the codebooks of row bands, in row order.

    Parameters
    ----------
    parts : list of MLVQ
        Same scheme, colour model and width; each band's own codebooks.
    raw_scales : list of ndarray
        Each band's texel scales before quantization (the merged file
        quantizes them over their joint range).
    metadata : dict, optional
        Metadata of the result (default: the first band's).
    """
    first = parts[0]
    k = first.scheme
    for p in parts[1:]:
        if (p.scheme, p.colour_model, p.width, p.hdr) != (k, first.colour_model, first.width, first.hdr):
            raise ValueError("bands differ in scheme, colour model, width or range")
    books = {"P1": [], "C0": [], "M": []}
    books.update({f"P{lv}": [] for lv in first.lum})
    books.update({f"C{lv}": [] for lv in first.chroma})
    books.update({f"U{lv}": [] for lv in first.upper})
    tex = []
    off = {name: 0 for name in books}
    top = "U4" if k < 4 else "M"
    lum_top = f"P{k}" if k > 1 else "P1"
    for p in parts:
        books["P1"].append(p.lum_values)
        books["C0"].append(p.chroma_points)
        for lv, L in p.lum.items():
            books[f"P{lv}"].append(_offset(L, off["P1" if lv == 2 else f"P{lv - 1}"]))
        for lv, L in p.chroma.items():
            books[f"C{lv}"].append(_offset(L, off["C0" if lv == 1 else f"C{lv - 1}"]))
        books["M"].append(p.M + np.array([off[lum_top], off[f"C{k}"]], np.uint32))
        for lv, L in p.upper.items():
            books[f"U{lv}"].append(_offset(L, off["M" if lv == k + 1 else f"U{lv - 1}"]))
        tex.append(p.texel_index + np.uint32(off[top]))
        for name, n in p.codebook_sizes().items():
            if name in off:
                off[name] += n

    def cat(levels):
        scale = None if levels[0].scale is None else np.concatenate([L.scale for L in levels])
        return cbk.Level(np.concatenate([L.index for L in levels]), scale)

    raw = np.concatenate([np.asarray(r, np.float64) for r in raw_scales])
    tq = texel_quantizer(raw, first.hdr)
    meta = dict(first.metadata if metadata is None else metadata)
    meta["texel_scale_range"] = [tq.lo, tq.hi]
    return cbk.MLVQ(
        scheme=k, hdr=first.hdr, colour_model=first.colour_model, height=sum(p.height for p in parts),
        width=first.width, texel_index=np.concatenate(tex), texel_scale=tq.roundtrip(raw).astype(np.float32),
        lum_values=np.concatenate(books["P1"]), lum={lv: cat(books[f"P{lv}"]) for lv in first.lum},
        chroma_points=np.concatenate(books["C0"]), chroma={lv: cat(books[f"C{lv}"]) for lv in first.chroma},
        M=np.concatenate(books["M"]), upper={lv: cat(books[f"U{lv}"]) for lv in first.upper}, metadata=meta)


# ---------------------------------------------------------------------- finished bands
def _band_key(data, r0, r1, hdr, settings, chroma_noise) -> str:
    """What a finished band's result depends on: its rows, the settings and the input's chroma noise
    (:func:`~compressor.vq.source.run_key`)."""
    from .source import run_key

    return run_key(data, {"rows": [int(r0), int(r1)], "hdr": bool(hdr), "settings": settings.key(),
                          "chroma_noise": repr(chroma_noise)})


def save_band(path, key: str, m: cbk.MLVQ, raw) -> None:
    """Write a finished band (codebooks and unquantized texel scales) atomically to ``path`` (npz)."""
    from btfcore.atomic import atomic_path

    arrays = {"key": np.array(key), "raw": np.asarray(raw, np.float64),
              "head": np.array(json.dumps({"scheme": m.scheme, "hdr": bool(m.hdr), "colour_model": m.colour_model,
                                           "height": m.height, "width": m.width})),
              "meta": np.array(json.dumps(m.metadata)), "texel_index": m.texel_index, "texel_scale": m.texel_scale,
              "lum_values": m.lum_values, "chroma_points": m.chroma_points, "M": m.M}
    for group, levels in (("lum", m.lum), ("chroma", m.chroma), ("upper", m.upper)):
        for lv, L in levels.items():
            arrays[f"{group}{lv}_index"] = L.index
            if L.scale is not None:
                arrays[f"{group}{lv}_scale"] = L.scale
    with atomic_path(path, suffix=".npz") as tmp:
        np.savez(tmp, **arrays)


def load_band(path, key: str):
    """``(MLVQ, raw scales)`` of a band saved by :func:`save_band`; a clear error if it is another run's."""
    from btfcore.errors import NPZ_READ_ERRORS, BTFFormatError, ConfigError

    try:
        with np.load(path, allow_pickle=False) as z:
            a = {k: z[k] for k in z.files}
        head, meta = json.loads(str(a["head"])), json.loads(str(a["meta"]))
    except NPZ_READ_ERRORS as e:
        raise BTFFormatError(path, "finished band", "a band saved by mlvq compress --jobs", f"unreadable ({e})") from None
    if str(a["key"]) != key:
        raise ConfigError(f"{path}: this finished band was written for another input or other settings; "
                          "delete it or run without --resume")

    def levels(group):
        out = {}
        for name in a:
            if name.startswith(group) and name.endswith("_index") and name[len(group):-6].isdigit():
                lv = int(name[len(group):-6])
                out[lv] = cbk.Level(a[name], a.get(f"{group}{lv}_scale"))
        return dict(sorted(out.items()))

    m = cbk.MLVQ(scheme=head["scheme"], hdr=head["hdr"], colour_model=head["colour_model"], height=head["height"],
                 width=head["width"], texel_index=a["texel_index"], texel_scale=a["texel_scale"],
                 lum_values=a["lum_values"], lum=levels("lum"), chroma_points=a["chroma_points"],
                 chroma=levels("chroma"), M=a["M"], upper=levels("upper"), metadata=meta)
    return m, a["raw"]


def _band(args):
    """Worker: compress rows ``r0..r1`` of the input (memory-mapped from its file, or the band's own rows as an array).

    With a checkpoint, the finished band is saved beside it (:func:`save_band`)
    and its running checkpoint removed; with ``resume`` a saved band is loaded
    instead of encoded again.
    """
    source, r0, r1, hdr, settings, kw, status, p = args
    from .encode import compress_one
    from .source import open_worker_source

    src = open_worker_source(source)
    data = src if isinstance(src, np.ndarray) else src.data[r0:r1]
    ckpt = kw.get("checkpoint")
    done_file = key = None
    if ckpt:
        done_file, key = f"{ckpt}.done", _band_key(data, r0, r1, hdr, settings, kw.get("chroma_noise"))
        if kw.get("resume") and os.path.exists(done_file):
            m, raw = load_band(done_file, key)
            status[p] = m.n_texels
            return m, raw

    def report(done):
        status[p] = done

    m = compress_one(data, settings.replace(bands=1), hdr=hdr, progress=False, on_progress=report,
                     keep_raw_scales=True, **kw)
    raw = m.metadata.pop("texel_scale_raw")
    if done_file:
        save_band(done_file, key, m, raw)
        with contextlib.suppress(FileNotFoundError):
            os.unlink(ckpt)  # the caches are not needed any more (a large run's checkpoints add up to GBs)
    return m, raw


def compress_parts(btf, settings, *, jobs: int = 1, progress=True, checkpoint=None, resume=False,
                   hdr=None, **kw) -> cbk.MLVQ:
    """:func:`compressor.vq.encode.compress_one` on ``settings.bands`` row bands in ``jobs`` parallel
    processes, merged by :func:`merge`.

    Parameters
    ----------
    settings : EncoderSettings
        Of one scheme; ``settings.bands`` row bands, each with codebooks of its own.
    jobs : int
        Processes encoding bands side by side.  More bands than processes
        bound the memory: a process holds one band's codebooks at a time
        (each band is encoded in a fresh process).
    kw
        The run keywords of :func:`compressor.vq.compress` (backend, checkpoint_every, chroma_noise).
    """
    import multiprocessing as mp

    from ..workers import spawn_pool
    from .source import worker_source

    data = btf if isinstance(btf, np.ndarray) else btf.data
    H, W = data.shape[:2]
    hdr = bool(getattr(btf, "hdr", False) if hdr is None else hdr)
    source = worker_source(btf)
    rows = bands(H, settings.bands)
    t0 = time.perf_counter()
    with mp.get_context("spawn").Manager() as manager:
        status = manager.list([0] * len(rows))
        jobs_args = []
        for p, (r0, r1) in enumerate(rows):
            pkw = dict(kw, checkpoint=f"{checkpoint}.part{p}" if checkpoint else None, resume=resume)
            # an array is sent band by band (each task pickles only its rows); a file is memory-mapped
            band_source = source[r0:r1] if isinstance(source, np.ndarray) else source
            jobs_args.append((band_source, r0, r1, hdr, settings, pkw, status, p))
        bar = None
        if progress:
            from tqdm import tqdm

            bar = tqdm(total=H * W, unit="texel", desc=f"mlvq {len(rows)} bands", smoothing=0.1)
        with spawn_pool(min(int(jobs), len(rows)), tasks_per_worker=1) as pool:
            pending = pool.map_async(_band, jobs_args, chunksize=1)
            while not pending.ready():
                pending.wait(0.5)
                if bar is not None:
                    bar.n = int(sum(status))
                    bar.refresh()
            results = pending.get()
        if bar is not None:
            bar.n = H * W
            bar.close()
    parts = [m for m, _ in results]
    meta = dict(parts[0].metadata)
    meta.update({"time_s": time.perf_counter() - t0, "jobs": min(int(jobs), len(rows)), "bands": len(rows),
                 "fallbacks": int(sum(m.metadata.get("fallbacks", 0) for m in parts)),
                 "band_time_s": [m.metadata["time_s"] for m in parts]})
    return merge(parts, [r for _, r in results], meta)


def checkpoint_files(checkpoint: str, parts: int) -> list:
    """The files a run may leave for ``--resume``: the checkpoint, per band a checkpoint or a finished
    band (:func:`compress_parts`), per scheme of ``--scheme best`` a checkpoint (``CHECKPOINT.kd``)."""
    per_band = [f"{checkpoint}.part{p}{end}" for p in range(max(1, parts)) for end in ("", ".done")]
    per_scheme = [f"{checkpoint}.{k}d" for k in (1, 2, 3, 4)]
    return [checkpoint] + per_band + per_scheme


# ---------------------------------------------------------------------- memory advice
#: Memory one set of codebooks with its search indexes and working arrays takes
#: per texel encoded into it.  Measured on the 256 x 256 wool (2d, q 0.9,
#: docs/compressor.md "Full size"): the books and indexes
#: (``metadata["memory_bytes"]``) 795 MB, 12 KB per texel; peak resident 7.0 GB of
#: which 5.3 GB are the memory-mapped input's pages (file-backed, reclaimable),
#: so about 26 KB per texel of the process's own memory.  Rounded up.  (The old
#: engine's reconstruction caches took 1.3 MB per texel.)
CACHE_BYTES_PER_TEXEL = 30e3


def memory_advice(height: int, width: int, jobs: int, bands: int | None, total_bytes: float) -> str | None:
    """A warning when the codebooks of a run would likely not fit into memory, else ``None``.

    ``jobs`` processes each hold the codebooks of one band of
    ``ceil(height / bands)`` rows; more than half of ``total_bytes`` for all of
    them is likely to end in swapping or an out-of-memory kill hours into the
    run.  The figure per texel depends on the material, so this is advice,
    not an error; the smallest band count that would fit is suggested.
    """
    jobs = max(1, int(jobs))
    bands = max(1, int(bands or jobs))
    need = min(jobs, bands) * -(-height // bands) * width * CACHE_BYTES_PER_TEXEL
    budget = 0.5 * total_bytes
    if need <= budget:
        return None
    procs = jobs if jobs > 1 else 2  # suggest the bands for at least two processes: they also save time
    rows = max(1, int(budget // (procs * width * CACHE_BYTES_PER_TEXEL)))
    suggest = -(-height // rows)
    return (f"{height} x {width} texels in {bands} band(s) on {jobs} process(es) may need about "
            f"{need / 1e9:.1f} GB for the codebooks (about {CACHE_BYTES_PER_TEXEL / 1e3:.0f} KB per texel held at "
            f"once), against {total_bytes / 1e9:.0f} GB of memory here; consider --jobs {procs} "
            f"--bands {suggest} or more (docs/compressor.md, 'Full size')")
