"""The encoder's one entry point: one codebook set, row bands, or all four schemes side by side."""
from __future__ import annotations

import os
import time

import numpy as np

from btfcore import codebooks as cbk
from btfcore.errors import ConfigError
from .encode import compress_one
from .settings import EncoderSettings
from .source import open_worker_source, texels, worker_source


def compress(btf, settings: EncoderSettings | None = None, *, backend="auto", jobs=1, progress=True,
             checkpoint=None, resume=False, checkpoint_every=60.0, hdr=None, stop_after=None, on_progress=None,
             keep_raw_scales=False, audit=0, chroma_noise=None) -> cbk.MLVQ:
    """Compress a resampled BTF into MLVQ codebooks.

    Parameters
    ----------
    btf : btfcore.container.BTF or ndarray
        Resampled data ``(H, W, 16, 7, 11, 11, 3)``.  The texels are encoded in
        raster order as one flat list; ``H`` and ``W`` only label the result.
    settings : EncoderSettings, optional
        Everything that shapes the codebooks (:class:`~compressor.vq.settings.EncoderSettings`:
        scheme, quality, threshold overrides, chroma error, candidates, batch, row bands);
        default: the encoder's defaults.  Scheme ``"best"`` runs all four and keeps the
        smallest C.R.4 size (see :func:`compress_best`).

    The keywords only say how the work is run; they build the same codebooks:

    backend : {"auto", "opencl", "numpy"}
        Exact scoring; ``"auto"``: OpenCL where there is a GPU, numpy otherwise.
    jobs : int
        Processes encoding the row bands of ``settings.bands`` side by side
        (:mod:`compressor.vq.bands`).
    progress : bool
        tqdm bar with texels/s and ETA.
    checkpoint : str, optional
        Path of a checkpoint file, rewritten atomically every ``checkpoint_every`` seconds.
    resume : bool
        Continue from ``checkpoint`` if it exists (must have the same input and settings).
    hdr : bool, optional
        Defaults to ``btf.hdr`` (False for a bare array).
    stop_after : int, optional
        Write a checkpoint and raise :class:`KeyboardInterrupt` once this many
        texels are encoded (a time-boxed run; the tests' interruption).
    on_progress : callable, optional
        Called with the number of texels done after every batch.
    keep_raw_scales : bool
        Keep the unquantized texel scales in ``metadata["texel_scale_raw"]``.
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
    s = EncoderSettings() if settings is None else settings
    if not isinstance(s, EncoderSettings):
        raise TypeError(f"compress: settings must be an EncoderSettings, not {type(s).__name__}")
    if int(jobs or 1) < 1:
        raise ConfigError(f"--jobs must be >= 1, got {jobs}")
    # The input's chroma noise sets the default RMS tolerance (thresholds_for): measured once on texels
    # spread over the whole input, so that bands and schemes use one value.
    from btfcore import colour

    from .chroma import input_noise

    h = bool(getattr(btf, "hdr", False) if hdr is None else hdr)
    noise = input_noise(texels(btf), colour.default_model(h)) if chroma_noise is None else float(chroma_noise)
    run = dict(backend=backend, progress=progress, checkpoint=checkpoint, resume=resume,
               checkpoint_every=checkpoint_every, hdr=hdr, chroma_noise=noise)
    if s.scheme == "best":
        return compress_best(btf, s, **run)
    if s.bands > 1:
        from .bands import compress_parts

        texels(btf)  # shape errors before any process starts
        return compress_parts(btf, s, jobs=int(jobs or 1), **run)
    return compress_one(btf, s, stop_after=stop_after, on_progress=on_progress, keep_raw_scales=keep_raw_scales,
                        audit=audit, **run)


def cr4_bytes(m: cbk.MLVQ) -> float:
    """Size in bytes with C.R.4 accounting (:func:`btfcore.sizes.size_report`)."""
    from btfcore.sizes import size_report

    return float(size_report(m)["cr4_bytes"])


def _compress_scheme(args):
    data, hdr, settings, kw = args
    return compress_one(open_worker_source(data), settings, hdr=hdr, progress=False, **kw)


def compress_best(btf, settings: EncoderSettings, progress=True, hdr=None, processes=None, checkpoint=None,
                  resume=False, **kw) -> cbk.MLVQ:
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

    jobs = [(data, hdr, settings.replace(scheme=k), per_scheme(k)) for k in cbk.SCHEMES]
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
