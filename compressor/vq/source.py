"""The encoder's input: resampled texels, how worker processes open them, and the key of a run.

Used by the single-process encoder (:mod:`compressor.vq.encode`), the row
bands (:mod:`compressor.vq.bands`) and ``--scheme best``
(:mod:`compressor.vq.driver`), so all of them read the input and refuse
another run's checkpoint the same way.
"""
from __future__ import annotations

import hashlib
import json

import numpy as np

from btfcore import parameterization as param
from btfcore.errors import ConfigError


def texels(btf) -> np.ndarray:
    """The resampled data as ``(N, 16, 7, 11, 11, 3)`` (a view of a memory map where possible)."""
    data = btf if isinstance(btf, np.ndarray) else btf.data
    if tuple(data.shape[-5:]) != (*param.GRID_SHAPE, 3) or data.ndim != 7:
        raise ConfigError(f"compress needs a resampled BTF (H, W, 16, 7, 11, 11, 3), got shape {tuple(data.shape)}")
    return data.reshape(-1, *param.GRID_SHAPE, 3)


def run_key(data, settings: dict) -> str:
    """The key a checkpoint or a saved band is stored under: a hash of ``settings`` and of a probe of ``data``.

    The probe (the sum of seven texels spread over the input, and the shape)
    is cheap on a memory-mapped 256 x 256 input and catches a different file
    under the same name; the settings are every argument the result depends on.

    Parameters
    ----------
    data : ndarray
        The input, whole texels ``(..., 16, 7, 11, 11, 3)``.
    settings : dict
        JSON-serializable settings.
    """
    flat = data.reshape(-1, int(np.prod(param.GRID_SHAPE)) * 3)
    n = flat.shape[0]
    probe = float(np.asarray(flat[:: max(1, n // 7)], np.float64).sum())
    text = json.dumps({"settings": settings, "shape": [int(s) for s in data.shape], "probe": probe}, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def worker_source(btf):
    """What to send a worker process: the path of a resampled ``.btfc`` (each worker memory-maps it) or the array."""
    path = getattr(btf, "path", None)
    if path and getattr(btf, "kind", None) == "resampled":
        return path
    return np.asarray(btf if isinstance(btf, np.ndarray) else btf.data)


def open_worker_source(source):
    """A :func:`worker_source` opened in the worker: the memory-mapped BTF (its path names the file in errors) or the array."""
    if isinstance(source, str):
        from btfcore.container import open_btf

        return open_btf(source)
    return source
