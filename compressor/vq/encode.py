"""One set of codebooks for a whole input: batches of texels through the walk, progress, checkpoints.

:func:`compress_one` is what every other way of running the encoder calls
(row bands, ``--scheme best``); :func:`compressor.vq.compress` is the public
entry point that picks among them.
"""
from __future__ import annotations

import contextlib
import os
import time

import numpy as np

from btfcore import codebooks as cbk
from btfcore import colour
from btfcore.errors import ConfigError
from btfcore.quantize import texel_quantizer
from .compact import compact
from .source import run_key, texels
from .chroma import input_noise
from .settings import EncoderSettings
from .walk import Walk

#: Largest share of the run spent writing checkpoints: after one that took ``t`` seconds the next waits at least
#: ``t / CHECKPOINT_SHARE`` (and at least ``checkpoint_every``).  A 256 x 256 run's state reaches 1 GB, several
#: seconds to write.
CHECKPOINT_SHARE = 0.02


@contextlib.contextmanager
def single_thread_blas():
    """Run numpy's BLAS on one thread inside the block.

    The encoder makes many small matrix products; OpenBLAS starting its
    threads for each costs more than the product on a loaded 2-core machine
    (measured: 8 ms instead of 0.26 ms for an 11 x 11 by 11 x 4540 product).
    The cores are used by the search index's threads instead.  Uses the thread
    setter of numpy's bundled scipy-openblas; does nothing where that is not the BLAS.
    """
    import ctypes
    import glob

    lib = get = set_ = None
    libdir = os.path.join(os.path.dirname(np.__file__), os.pardir, "numpy.libs")
    for path in glob.glob(os.path.join(libdir, "libscipy_openblas*.so")):
        try:
            lib = ctypes.CDLL(path)
            get, set_ = lib.scipy_openblas_get_num_threads64_, lib.scipy_openblas_set_num_threads64_
        except (OSError, AttributeError):
            lib = None
    if lib is None:
        yield
        return
    before = get()
    set_(ctypes.c_int(1))
    try:
        yield
    finally:
        set_(ctypes.c_int(before))


def auto_backend() -> str:
    """``"opencl"`` where a GPU OpenCL device exists or ``MLVQ_OPENCL_DEVICE`` names one, else ``"numpy"``.

    Where OpenCL cannot be queried at all, :func:`compressor.opencl_device.list_devices` warns with
    the driver's error, and the numpy backend (which builds the same codebooks) is used.
    """
    import pyopencl as cl

    from .. import opencl_device

    if os.environ.get(opencl_device.ENV_VAR, "").strip():
        return "opencl"
    if any(d.type & cl.device_type.GPU for _, d in opencl_device.list_devices()):
        return "opencl"
    return "numpy"


def make_scorer(backend):
    """The scoring backend: ``"auto"``, ``"numpy"``, ``"opencl"`` or ``"opencl-all"`` (every call on the device)."""
    if backend == "auto":
        backend = auto_backend()
    if backend == "numpy":
        from .score import NumpyScorer

        return NumpyScorer()
    if backend in ("opencl", "opencl-all"):
        from .opencl_scorer import OpenCLScorer

        return OpenCLScorer(min_work=0) if backend == "opencl-all" else OpenCLScorer()
    if hasattr(backend, "ssim_pairs"):
        return backend
    raise ConfigError(f"unknown backend {backend!r}; use numpy or opencl")


def to_mlvq(walk: Walk, height, width, texel_index, texel_scale_raw, metadata) -> cbk.MLVQ:
    """The finished codebooks of a walk (entry scales already quantized; texel scales quantized here)."""
    tq = texel_quantizer(texel_scale_raw, walk.hdr)
    B = walk.books
    k = walk.k

    def lvl(book, scaled=True):
        n = book.count
        return cbk.Level(book.index[:n].astype(np.uint32).copy(),
                         book.scale[:n].astype(np.float32).copy() if scaled else None)

    m = cbk.MLVQ(
        scheme=k, hdr=walk.hdr, colour_model=walk.model, height=int(height), width=int(width),
        texel_index=np.asarray(texel_index, np.uint32), texel_scale=tq.roundtrip(texel_scale_raw),
        lum_values=B.P[1].values[: B.P[1].count].copy(),
        lum={lv: lvl(B.P[lv]) for lv in range(2, k + 1)},
        chroma_points=B.C[0].values[: B.C[0].count].copy(),
        chroma={lv: lvl(B.C[lv], False) for lv in range(1, k + 1)},
        M=B.M.index[: B.M.count].astype(np.uint32).copy(),
        upper={lv: lvl(B.U[lv]) for lv in range(k + 1, 5)},
        metadata=metadata)
    m.metadata["texel_scale_range"] = [tq.lo, tq.hi]
    return m


def compress_one(btf, settings: EncoderSettings, *, backend="auto", progress=True, checkpoint=None, resume=False,
                 checkpoint_every=60.0, hdr=None, stop_after=None, on_progress=None, keep_raw_scales=False,
                 audit=0, chroma_noise=None) -> cbk.MLVQ:
    """Compress a resampled BTF into one set of MLVQ codebooks (one process) with ``settings`` of one scheme.

    See :func:`compressor.vq.compress` for the keywords.
    """
    s = settings
    k = s.scheme
    hdr = bool(getattr(btf, "hdr", False) if hdr is None else hdr)
    data = texels(btf)
    H, W = (btf if isinstance(btf, np.ndarray) else btf.data).shape[:2]
    N = data.shape[0]
    model = colour.default_model(hdr)
    if chroma_noise is None:  # the driver measures it once on the whole input (bands share it)
        chroma_noise = input_noise(data, model)
    t = s.resolved(hdr, noise=chroma_noise)
    scorer = make_scorer(backend)
    walk = Walk(s, hdr, model, t, scorer, audit)
    cfg = {"scheme": k, "quality": s.quality, "thresholds": {str(a): b for a, b in t.items()},
           "preselect": s.preselect, "hdr": hdr, "batch": s.batch, "chroma_mode": s.chroma_mode,
           "chroma_noise": round(float(chroma_noise), 6), "engine": "vq-bfs-1"}
    key = run_key(data, cfg)
    tex_idx = np.zeros(N, np.int64)
    tex_scale = np.zeros(N, np.float64)
    done = 0
    elapsed0 = 0.0
    if resume and checkpoint and os.path.exists(checkpoint):
        done, elapsed0 = _load_checkpoint(checkpoint, key, walk, tex_idx, tex_scale)
    t0 = time.perf_counter()
    last_ckpt = time.monotonic()
    wait = checkpoint_every
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=N, initial=done, unit="texel", desc=f"mlvq {k}d", smoothing=0.1)
    try:
        with single_thread_blas():
            for b0 in range(done, N, s.batch):
                b1 = min(N, b0 + s.batch)
                rgb = np.asarray(data[b0:b1], dtype=np.float32).reshape(b1 - b0, -1, 3)
                if not np.isfinite(rgb).all():
                    from btfcore.errors import BTFFormatError

                    bad = b0 + int(np.nonzero(~np.isfinite(rgb).all(axis=(1, 2)))[0][0])
                    raise BTFFormatError(getattr(btf, "path", None), "data", "finite radiance values",
                                         f"NaN or Inf in texel {bad} (row {bad // W}, column {bad % W})")
                y, c = scorer.colour(rgb, model)
                _check_scale(btf, y, b0, W)
                idx, ts = walk.encode(y, c)
                tex_idx[b0:b1], tex_scale[b0:b1] = idx, ts
                done = b1
                if bar is not None:
                    bar.update(b1 - b0)
                    bar.set_postfix_str(_book_summary(walk), refresh=False)
                if on_progress is not None:
                    on_progress(done)
                if stop_after is not None and done >= stop_after and done < N:
                    if checkpoint:
                        _save_checkpoint(checkpoint, key, walk, tex_idx, tex_scale, done,
                                         elapsed0 + time.perf_counter() - t0)
                    raise KeyboardInterrupt(f"stopped after {done} texels")
                if checkpoint and done < N and time.monotonic() - last_ckpt >= wait:
                    t_save = time.monotonic()
                    _save_checkpoint(checkpoint, key, walk, tex_idx, tex_scale, done,
                                     elapsed0 + time.perf_counter() - t0)
                    last_ckpt = time.monotonic()
                    # the state grows with the books (their search graphs most): space the checkpoints so
                    # that writing them stays a small share of the run
                    wait = max(checkpoint_every, (last_ckpt - t_save) / CHECKPOINT_SHARE)
    finally:
        if bar is not None:
            bar.close()
    meta = {"encoder": "mlvq-online-vq", "engine": cfg["engine"], "quality": s.quality,
            "thresholds": cfg["thresholds"], "chroma_mode": s.chroma_mode, "chroma_noise": cfg["chroma_noise"],
            "time_s": elapsed0 + time.perf_counter() - t0, "backend": scorer.name,
            "device": getattr(scorer, "device", "host numpy"), "preselect": s.preselect, "batch": s.batch,
            "threads": 2 if walk.side_by_side else 1, "fallbacks": walk.fallbacks, "exact_fallbacks": walk.exact_fallbacks, "memory_bytes": walk.books.nbytes(), "match_stats": walk.stats}
    m = compact(to_mlvq(walk, H, W, tex_idx, tex_scale, meta))
    if s.refine > 0:
        from .refine import refine

        # the source as the errors see it: luminance (54 kB a texel, float32) and, where joint books are
        # refined (schemes below 4d), chroma (108 kB)
        n = int(np.prod(data.shape[1:-1]))
        y = np.empty((N, n), np.float32)
        c = np.empty((N, n, 2), np.float32) if k < 4 else None
        for b0 in range(0, N, 256):
            b1 = min(N, b0 + 256)
            yb, cb = scorer.colour(np.asarray(data[b0:b1], np.float32).reshape(b1 - b0, -1, 3), model)
            y[b0:b1] = yb
            if c is not None:
                c[b0:b1] = cb
        m = refine(m, y, t, s.refine, c=c, hdr=hdr, progress=progress, keep_raw_scales=keep_raw_scales)
        m.metadata["time_s_online"] = m.metadata["time_s"]
        m.metadata["time_s"] = m.metadata["time_s"] + m.metadata["refine"]["time_s"]
    if keep_raw_scales and "texel_scale_raw" not in m.metadata:  # refinement keeps its own, refitted
        m.metadata["texel_scale_raw"] = tex_scale
    return m


def _check_scale(btf, y, b0, W) -> None:
    """Refuse texels whose luminance sum exceeds the format's bound (docs/format.md, 'Value bounds') before encoding."""
    from btfcore.mlvq_format import TEXEL_SCALE_MAX

    S = y.sum(axis=1, dtype=np.float64)
    if (S > TEXEL_SCALE_MAX).any():
        from btfcore.errors import BTFFormatError

        i = int(np.argmax(S > TEXEL_SCALE_MAX))
        bad = b0 + i
        raise BTFFormatError(getattr(btf, "path", None), "data",
                             f"texels whose luminance sums to at most 2**40 = {TEXEL_SCALE_MAX:.4g} (docs/format.md, "
                             "'Value bounds')", f"{S[i]:.4g} in texel {bad} (row {bad // W}, column {bad % W})")


def _book_summary(walk) -> str:
    s = walk.books.sizes()
    top = ("U4", "U3", "M", "P1", "C0")
    return " ".join(f"{n}={s[n]}" for n in top if n in s)


def _save_checkpoint(path, key, walk, tex_idx, tex_scale, done, elapsed):
    from btfcore.atomic import atomic_path

    st = walk.state()
    st.update({"key": np.array(key), "tex_idx": tex_idx[:done], "tex_scale": tex_scale[:done],
               "done": np.array(done), "elapsed": np.array(elapsed)})
    with atomic_path(path, suffix=".npz") as tmp:
        np.savez(tmp, **st)


def _load_checkpoint(path, key, walk, tex_idx, tex_scale):
    from btfcore.errors import NPZ_READ_ERRORS, BTFFormatError

    try:
        with np.load(path, allow_pickle=False) as z:
            st = {k: z[k] for k in z.files}
    except NPZ_READ_ERRORS as e:
        raise BTFFormatError(path, "checkpoint", "a checkpoint written by mlvq compress", f"unreadable ({e})") from None
    if str(st.get("key")) != key:
        raise ConfigError(f"{path}: checkpoint was written for another input or other settings; "
                          "delete it or run without --resume")
    done = int(st["done"])
    walk.load_state(st)
    tex_idx[:done] = st["tex_idx"]
    tex_scale[:done] = st["tex_scale"]
    return done, float(st["elapsed"])
