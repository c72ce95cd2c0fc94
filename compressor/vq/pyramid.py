"""Encoding a BTF together with its mip pyramid: all levels against one codebook set.

The pyramid's layout (level sizes, the row order, how a run's texel tables
split into levels) is :mod:`btfcore.mip`, which readers, the plugin and
the file format use; only this encoding step runs the encoder, so it lives
on the encoder's side and nothing that reads or renders a file imports it.
"""
from __future__ import annotations

import os
import tempfile

import numpy as np

from btfcore import mip
from btfcore import parameterization as param

#: Values per texel of the resampled tensor (16 x 7 x 11 x 11 x 3).
TEXEL_VALUES = int(np.prod(param.GRID_SHAPE)) * 3
#: Above this many bytes the stacked levels go to a temporary memory map instead of RAM.
STACK_IN_MEMORY = 512 << 20


def compress_mip(btf, settings=None, levels: int | None = None, workdir=None, **kwargs):
    """Compress a resampled BTF together with its mip pyramid, all levels against one codebook set.

    Parameters
    ----------
    btf : btfcore.container.BTF or ndarray (H, W, 16, 7, 11, 11, 3)
    settings : EncoderSettings, optional
        As for :func:`compressor.vq.compress` (default: the encoder's defaults).
    levels : int, optional
        Coarser levels (default: down to 1 x 1).
    workdir : str, optional
        Folder for the temporary memory map of large inputs (default: the system's).
    **kwargs
        The run keywords of :func:`compressor.vq.compress` (backend, jobs, checkpoint, ...).

    Returns
    -------
    btfcore.codebooks.MLVQ
        With ``mip`` holding the coarser levels (:func:`btfcore.mip.split`).
    """
    from .driver import compress
    from .settings import EncoderSettings

    settings = EncoderSettings() if settings is None else settings

    data = btf if isinstance(btf, np.ndarray) else btf.data
    hdr = kwargs.pop("hdr", None)
    if hdr is None:
        hdr = bool(getattr(btf, "hdr", False))
    H, W = data.shape[:2]
    sizes = mip.level_sizes(H, W, levels)
    n = sum(h * w for h, w in sizes)
    banded = settings.bands > 1
    with tempfile.TemporaryDirectory(prefix="mlvq-mip-", dir=workdir) as tmp:
        out = None
        if n * TEXEL_VALUES * 4 > STACK_IN_MEMORY:
            out = np.lib.format.open_memmap(os.path.join(tmp, "levels.npy"), mode="w+", dtype=np.float32,
                                            shape=(n, *param.GRID_SHAPE, 3))
        stacked, sizes, pos = mip.stack(data, levels, out)
        # The encoder takes a flat list of texels; its (rows, columns) only label the result.  Row bands
        # cut the list into contiguous runs, which row_order keeps local (a coarse row beside its fine rows).
        shaped = stacked.reshape(*((n, 1) if banded else (1, n)), *param.GRID_SHAPE, 3)
        m_all = compress(shaped, settings, hdr=hdr, keep_raw_scales=not banded, **kwargs)
        raw = m_all.metadata.get("texel_scale_raw")
        m = mip.split(m_all, sizes, pos, raw_scales=raw)
        del stacked, shaped, out
    return m
