"""The encoder's one entry point: one codebook set, row bands, or all four schemes side by side."""
from __future__ import annotations

import os
import time

import numpy as np

from btfcore import codebooks as cbk
from btfcore.errors import ConfigError
from .encode import compress_one
from .source import open_worker_source, texels, worker_source
from .chroma import DEFAULT_MODE
from .thresholds import DEFAULT_PRESELECT, DEFAULT_QUALITY, TEXEL_BATCH, parse_scheme


def compress(btf, scheme=2, quality=DEFAULT_QUALITY, backend="auto", progress=True, checkpoint=None,
             resume=False, preselect=DEFAULT_PRESELECT, thresholds=None, checkpoint_every=60.0,
             hdr=None, batch=TEXEL_BATCH, stop_after=None, jobs=1, bands=None,
             on_progress=None, keep_raw_scales=False, chroma_mode=DEFAULT_MODE, audit=0,
             chroma_noise=None) -> cbk.MLVQ:
    """Compress a resampled BTF into MLVQ codebooks.

    Parameters
    ----------
    btf : btfcore.container.BTF or ndarray
        Resampled data ``(H, W, 16, 7, 11, 11, 3)``.  The texels are encoded in
        raster order as one flat list; ``H`` and ``W`` only label the result.
    scheme : int or str
        1..4 (``"1d"`` .. ``"4d"`` accepted); ``"best"`` runs all four and keeps
        the smallest C.R.4 size (see :func:`compress_best`).
    quality : float
        The one knob, in (0, 1]; see :func:`compressor.vq.thresholds.thresholds_for`.
    backend : {"auto", "opencl", "numpy"}
        Exact scoring; ``"auto"``: OpenCL where there is a GPU, numpy otherwise.
    progress : bool
        tqdm bar with texels/s and ETA.
    checkpoint : str, optional
        Path of a checkpoint file, rewritten atomically every ``checkpoint_every`` seconds.
    resume : bool
        Continue from ``checkpoint`` if it exists (must have the same input and settings).
    preselect : int
        Candidates the search index proposes per node before exact scoring; 0 = exhaustive.
    thresholds : dict, optional
        Expert overrides (``{1..4: ssim, "chroma": tol}``).
    hdr : bool, optional
        Defaults to ``btf.hdr`` (False for a bare array).
    batch : int
        Texels encoded together (part of the result's definition).
    stop_after : int, optional
        Write a checkpoint and raise :class:`KeyboardInterrupt` once this many
        texels are encoded (a time-boxed run; the tests' interruption).
    jobs : int
        Processes encoding row bands side by side, each band with its own
        codebooks (:mod:`compressor.vq.bands`); 1 (default): one codebook set.
    bands : int, optional
        Row bands (default ``jobs``).
    on_progress : callable, optional
        Called with the number of texels done after every batch.
    keep_raw_scales : bool
        Keep the unquantized texel scales in ``metadata["texel_scale_raw"]``.
    chroma_mode : {"bias", "wrms", "max"}
        The chroma error (:mod:`compressor.vq.chroma`).
    chroma_noise : float, optional
        The input's chroma noise per sample (:func:`compressor.vq.chroma.input_noise`, which measures
        it when not given); it raises the default RMS tolerance of noisy inputs
        (:data:`compressor.vq.thresholds.NOISE_RMS`).
    audit : int
        Every ``audit``-th searched node is also scored exhaustively, and
        ``metadata["match_stats"]`` records how often the index's candidates
        found the exhaustive match (the search's recall); 0: off.  One codebook
        set only.

    Returns
    -------
    btfcore.codebooks.MLVQ
        With ``metadata`` holding quality, thresholds, time_s, backend, device.
    """
    banded = (jobs and int(jobs) > 1) or (bands and int(bands) > 1)
    # The input's chroma noise sets the default RMS tolerance (thresholds_for): measured once on texels
    # spread over the whole input, so that bands and schemes use one value.
    from btfcore import colour
    from .chroma import input_noise

    h = bool(getattr(btf, "hdr", False) if hdr is None else hdr)
    kw = dict(quality=quality, backend=backend, preselect=preselect, thresholds=thresholds,
              batch=batch, chroma_mode=chroma_mode,
              chroma_noise=(input_noise(texels(btf), colour.default_model(h)) if chroma_noise is None
                            else float(chroma_noise)))
    if str(scheme).lower() == "best":
        if banded:
            raise ConfigError("--scheme best already runs the four schemes in parallel processes; "
                              "use --jobs/--bands with one scheme")
        return compress_best(btf, progress=progress, hdr=hdr, checkpoint=checkpoint, resume=resume,
                             checkpoint_every=checkpoint_every, **kw)
    k = parse_scheme(scheme)
    if banded:
        from .bands import compress_parts

        texels(btf)  # shape errors before any process starts
        return compress_parts(btf, int(jobs or 1), bands_=bands, progress=progress, checkpoint=checkpoint,
                              resume=resume, hdr=hdr, scheme=k, checkpoint_every=checkpoint_every, **kw)
    return compress_one(btf, scheme=k, progress=progress, checkpoint=checkpoint, resume=resume,
                        checkpoint_every=checkpoint_every, hdr=hdr, stop_after=stop_after,
                        on_progress=on_progress, keep_raw_scales=keep_raw_scales, audit=audit, **kw)


def cr4_bytes(m: cbk.MLVQ) -> float:
    """Size in bytes with C.R.4 accounting (:func:`btfcore.sizes.size_report`)."""
    from btfcore.sizes import size_report

    return float(size_report(m)["cr4_bytes"])


def _compress_scheme(args):
    data, hdr, k, kw = args
    return compress_one(open_worker_source(data), scheme=k, hdr=hdr, progress=False, **kw)


def compress_best(btf, progress=True, hdr=None, processes=None, checkpoint=None, resume=False, **kw) -> cbk.MLVQ:
    """All four schemes at the same settings (side by side in processes where cores allow); the smallest C.R.4 wins.

    The winner's ``metadata["schemes"]`` records every scheme's C.R.4 bytes.
    With ``checkpoint``, scheme *k* keeps its own checkpoint ``CHECKPOINT.kd``
    (removed when that scheme finishes), so ``resume`` continues every
    unfinished scheme where it stopped.
    """
    hdr = bool(getattr(btf, "hdr", False) if hdr is None else hdr)
    data = worker_source(btf)

    def per_scheme(k):
        if checkpoint is None:
            return kw
        return dict(kw, checkpoint=f"{checkpoint}.{k}d", resume=resume)

    jobs = [(data, hdr, k, per_scheme(k)) for k in cbk.SCHEMES]
    procs = processes if processes is not None else min(4, os.cpu_count() or 1)
    t0 = time.perf_counter()
    if procs > 1:
        from ..workers import spawn_pool

        with spawn_pool(procs) as pool:
            it = pool.imap(_compress_scheme, jobs)
            if progress:
                from tqdm import tqdm

                it = tqdm(it, total=4, desc="schemes", unit="scheme")
            results = list(it)
    else:
        results = [_compress_scheme(j) for j in jobs]
    sizes = [cr4_bytes(m) for m in results]
    best = results[int(np.argmin(sizes))]
    best.metadata["schemes"] = {f"{m.scheme}d": s for m, s in zip(results, sizes)}
    best.metadata["scheme_choice"] = "best"
    best.metadata["time_s_all_schemes"] = time.perf_counter() - t0
    return best
