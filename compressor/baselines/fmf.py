"""FMF baseline: the truncated SVD that Bonn's UBO2014 ``.btf`` files store, on the resampled grid.

The matrix is the UBO2014 one, ``rows = directions x channels`` by
``cols = texels`` (mlvq-reference.md section 1), here with the 16 x 7 x 11 x 11
MLVQ grid as the directions (``rows = 13,552 x 3 = 40,656``), so the
reconstruction is a resampled ``.btfc`` that renders through exactly the same
interpolation path as MLVQ.  A value is
``unit * sum_k U[(direction) * 3 + c, k] * SV[y * W + x, k]``, with
``exp(v) - 1e-5`` applied afterwards when the dynamic-range reduction is on.

Byte accounting (the file written is exactly this long)::

    32 (header, see :mod:`.payload`) + nc * s (singular values, as FMF stores them)
       + rows * nc * s (U) + cols * nc * s (S V)           s = 2 (float16) or 4

Given a byte budget the codec takes the largest ``nc`` whose file fits.
"""
from __future__ import annotations

import os
import time
from dataclasses import dataclass, field

import numpy as np
from tqdm import tqdm

from btfcore.container import BTFWriter
from btfcore.errors import ConfigError
from . import lowrank, payload

MAGIC = b"FMFG"


def file_bytes(n_components: int, n_texels: int, scalar_size: int = 2, rows: int = lowrank.ROWS) -> int:
    """Exact size in bytes of an FMF file with ``n_components`` components."""
    return payload.HEADER.size + n_components * scalar_size * (1 + rows + n_texels)


def components_for_budget(byte_budget: int, n_texels: int, scalar_size: int = 2, rows: int = lowrank.ROWS) -> int:
    """The largest component count whose file is at most ``byte_budget`` bytes (0 if none fits)."""
    per = scalar_size * (1 + rows + n_texels)
    return max(0, (int(byte_budget) - payload.HEADER.size) // per)


@dataclass
class Encoded:
    """What :func:`encode` produced.

    Attributes
    ----------
    path : str
        The FMF payload file.
    n_components : int
    bytes : int
        Size of ``path`` (equal to :func:`file_bytes`).
    encode_s : float
        Wall time of the factorization (when computed here) plus fitting and writing.
    """

    path: str
    n_components: int
    bytes: int
    encode_s: float
    config: dict = field(default_factory=dict)


def encode(resampled, byte_budget: int | None = None, *, path, n_components: int | None = None,
           scalar_size: int = 2, drr: bool = False, factorization: lowrank.Factorization | None = None,
           progress: bool = True) -> Encoded:
    """Truncated SVD of a resampled BTF, written as an FMF payload.

    Parameters
    ----------
    resampled : btfcore.container.BTF
        Kind ``"resampled"``.
    byte_budget : int, optional
        Take the largest component count that fits (see :func:`components_for_budget`).
    path : str or os.PathLike
        Output payload file (written atomically).
    n_components : int, optional
        Exact component count instead of a budget.
    scalar_size : {2, 4}
        Bytes per stored value: 2 (float16, as Bonn) or 4.
    drr : bool
        Bonn's dynamic-range reduction: factor ``log(v + 1e-5)``.
    factorization : lowrank.Factorization, optional
        A precomputed factorization of the same data and ``drr`` (reused across budgets).
    progress : bool

    Returns
    -------
    Encoded

    Raises
    ------
    ConfigError
        The budget is too small for a single component, or bad options.
    """
    t_start = time.perf_counter()
    payload.check_input(resampled, scalar_size, "FMF")
    T = resampled.n_texels
    if n_components is None:
        if byte_budget is None:
            raise ConfigError("FMF encode needs byte_budget or n_components")
        n_components = components_for_budget(byte_budget, T, scalar_size)
        if n_components == 0:
            raise ConfigError(f"a byte budget of {byte_budget} bytes cannot hold one FMF component "
                              f"({file_bytes(1, T, scalar_size)} bytes)")
    n_components = int(n_components)
    if factorization is None or factorization.matrix.drr != drr:
        factorization = lowrank.factorize(lowrank.TexelMatrix(resampled, drr=drr), n_components, progress=progress)
    if factorization.rank < n_components and not factorization.exact:
        raise ConfigError(f"factorization holds {factorization.rank} components, {n_components} wanted")
    nc = min(n_components, factorization.rank)  # an exact factorization may have fewer (rank-deficient data)
    sv = factorization.coef[:, :nc]
    u = factorization.basis(np.eye(factorization.rank)[:, :nc], progress=progress)
    unit = payload.choose_unit(float(np.abs(sv).max(initial=0.0)), scalar_size)
    hd = payload.Header(MAGIC, scalar_size, resampled.hdr, drr, resampled.data.dtype == np.float32,
                        resampled.height, resampled.width, n_components, 0, lowrank.ROWS, unit)
    # Components the data does not have are stored as zeros, so the size is the one promised.
    pad = n_components - nc
    s_all = np.concatenate([factorization.s[:nc] / unit, np.zeros(pad)])
    u_all = np.concatenate([u, np.zeros((lowrank.ROWS, pad))], axis=1)
    sv_all = np.concatenate([sv / unit, np.zeros((T, pad))], axis=1)
    nbytes = payload.write(path, hd, [s_all, u_all, sv_all])
    assert nbytes == file_bytes(n_components, T, scalar_size)
    return Encoded(os.fspath(path), n_components, nbytes, time.perf_counter() - t_start,
                   {"n_components": n_components, "scalar_size": scalar_size, "drr": drr,
                    "svd": factorization.method})


def _sizes(h: payload.Header):
    T = h.height * h.width
    return [(h.a,), (h.rows, h.a), (T, h.a)]


def read(path):
    """``(header, s, U, SV)`` of an FMF payload (memory-mapped), validated."""
    hd, (s, u, sv) = payload.read(path, MAGIC, _sizes)
    if hd.rows != lowrank.ROWS:
        from btfcore.errors import BTFFormatError

        raise BTFFormatError(path, "rows", str(lowrank.ROWS), str(hd.rows))
    return hd, s, u, sv


def decode(path, out_path, *, block: int = 256, progress: bool = True, metadata: dict | None = None):
    """Reconstruct an FMF payload into a resampled ``.btfc`` (streamed, atomic).

    Negative reconstructions are clamped to zero (radiance cannot be negative).

    Returns
    -------
    btfcore.container.BTF
        The written file, opened read-only.
    """
    hd, _, u, sv = read(path)
    u32 = np.asarray(u, dtype=np.float32)
    T = hd.height * hd.width
    meta = {"baseline": "fmf", "source": os.fspath(path), "n_components": hd.a, **(metadata or {})}
    tmpl = payload.template_btf(hd.height, hd.width, hd.hdr, hd.out_float32, meta)
    with BTFWriter(out_path, tmpl) as out:
        flat = out.data.reshape(T, lowrank.ROWS)
        for t0 in tqdm(range(0, T, block), desc="FMF decode", unit="block", disable=not progress, leave=False):
            t1 = min(T, t0 + block)
            v = (np.asarray(sv[t0:t1], dtype=np.float32) @ u32.T) * np.float32(hd.unit)
            flat[t0:t1] = payload.finish_values(v, hd.drr, hd.out_float32)
    return out.btf
