"""Local PCA baseline (Müller, Meseth & Klein 2003): cluster the texels, one affine PCA per cluster.

Each texel's 13,552 x 3 vector ``x_t`` is approximated as
``mean[j] + basis[j] @ coef[t]`` with ``j = label[t]`` one of ``k`` clusters
and ``c`` components per cluster.  ``k = 1`` is classic global PCA with a
mean; larger ``k`` trades texel coefficients for more (and more local) bases.
Why local PCA rather than per-view PCA (Sattler et al. 2003): per-view PCA
stores ``112 x c x (363 + T)`` values, so at equal bytes it always has fewer
components than local PCA at ``k = 1`` for the texel counts we can run; local
PCA is the stronger classic baseline.

Fitting (Kambhatla & Leen's iterative local PCA, as Müller et al.): k-means++
seeds, then alternate (a) PCA of each cluster and (b) reassigning every texel
to the cluster whose affine subspace reconstructs it best, until no label
changes (at most ``iters`` rounds).  All of it runs on the texels'
coordinates in the SVD basis of :mod:`.lowrank` (``T x r``), which is exact
when that basis spans the data (small BTFs, the Gram path) because the basis
is orthonormal; for large BTFs it is local PCA inside the top-``r`` subspace.

Byte accounting (the file written is exactly this long; ``s`` bytes per value)::

    32 (header) + k * (c + 1) * rows * s (means and bases) + T * c * s (coefficients)
       + ceil(T * b / 8) (labels, b = 0 for k = 1, else ceil(log2 k) bits)

Given a byte budget, every ``k`` in :data:`K_CANDIDATES` takes its largest
fitting ``c``; the pair with the lowest fitting error is kept.
"""
from __future__ import annotations

import os
import time
from dataclasses import dataclass, field

import numpy as np
from scipy.cluster.vq import kmeans2
from tqdm import tqdm

from btfcore.container import BTFWriter
from btfcore.errors import BTFFormatError, ConfigError
from btfcore.quantize import index_bits
from . import lowrank, payload

MAGIC = b"LPCA"
#: Cluster counts tried for a byte budget.
K_CANDIDATES = (1, 2, 4, 8, 16, 32, 64)


def label_bits(k: int) -> int:
    """Bits per texel label: none for one cluster, else ``ceil(log2 k)``."""
    return 0 if k <= 1 else index_bits(k)


def file_bytes(k: int, c: int, n_texels: int, scalar_size: int = 2, rows: int = lowrank.ROWS) -> int:
    """Exact size in bytes of a local-PCA file with ``k`` clusters of ``c`` components."""
    return (payload.HEADER.size + k * (c + 1) * rows * scalar_size + n_texels * c * scalar_size
            + (n_texels * label_bits(k) + 7) // 8)


def components_for_budget(byte_budget: int, k: int, n_texels: int, scalar_size: int = 2,
                          rows: int = lowrank.ROWS) -> int:
    """Largest ``c`` with ``file_bytes(k, c) <= byte_budget``; -1 if not even the means fit."""
    fixed = payload.HEADER.size + k * rows * scalar_size + (n_texels * label_bits(k) + 7) // 8
    if byte_budget < fixed:
        return -1
    return int((byte_budget - fixed) // (scalar_size * (k * rows + n_texels)))


@dataclass
class Fit:
    """A local-PCA fit in the coordinates of a :class:`lowrank.Factorization`.

    Attributes
    ----------
    labels : ndarray (T,) int
    means : ndarray (k, r)
    bases : ndarray (k, r, c)  (orthonormal columns)
    coef : ndarray (T, c)
    sq_error : float
        Squared reconstruction error inside the factorization's subspace.
    """

    labels: np.ndarray
    means: np.ndarray
    bases: np.ndarray
    coef: np.ndarray
    sq_error: float


def _cluster_pca(y: np.ndarray, c: int):
    mu = y.mean(axis=0) if len(y) else np.zeros(y.shape[1])
    if c == 0 or len(y) == 0:
        return mu, np.zeros((y.shape[1], c))
    _, _, vt = np.linalg.svd(y - mu, full_matrices=False)
    w = np.zeros((y.shape[1], c))
    m = min(c, vt.shape[0])
    w[:, :m] = vt[:m].T
    return mu, w


def _residuals(y, mu, w):
    d = y - mu
    p = d @ w
    return np.einsum("ij,ij->i", d, d) - np.einsum("ij,ij->i", p, p)


def fit(coords: np.ndarray, k: int, c: int, *, iters: int = 8, seed: int = 0, labels=None) -> Fit:
    """Iterative local PCA of the rows of ``coords`` (``T x r``).

    Parameters
    ----------
    coords : ndarray (T, r)
    k, c : int
        Clusters and components per cluster.
    iters : int
        Reassignment rounds at most (0: keep the initial labels).
    seed : int
        k-means++ seed.
    labels : array of int, optional
        Initial labels instead of k-means++ (with ``iters=0``: fixed clusters).
    """
    T = coords.shape[0]
    k = max(1, min(int(k), T))
    if labels is None:
        if k == 1:
            labels = np.zeros(T, dtype=np.int64)
        else:
            _, labels = kmeans2(coords, k, minit="++", seed=np.random.default_rng(seed))
    labels = np.asarray(labels, dtype=np.int64).copy()
    for it in range(iters + 1):
        params = [_cluster_pca(coords[labels == j], c) for j in range(k)]
        if it == iters:
            break
        res = np.stack([_residuals(coords, mu, w) for mu, w in params], axis=1)
        new = res.argmin(axis=1)
        # A cluster left empty is re-seeded with the worst reconstructed texel.
        for j in range(k):
            if not np.any(new == j):
                worst = int(res[np.arange(T), new].argmax())
                new[worst] = j
        if np.array_equal(new, labels):
            break
        labels = new
    means = np.stack([p[0] for p in params])
    bases = np.stack([p[1] for p in params])
    coef = np.einsum("tr,trc->tc", coords - means[labels], bases[labels]) if c else np.zeros((T, 0))
    recon = means[labels] + (np.einsum("trc,tc->tr", bases[labels], coef) if c else 0.0)
    return Fit(labels, means, bases, coef, float(((coords - recon) ** 2).sum()))


@dataclass
class Encoded:
    """What :func:`encode` produced (see :class:`compressor.baselines.fmf.Encoded`)."""

    path: str
    k: int
    c: int
    bytes: int
    encode_s: float
    config: dict = field(default_factory=dict)
    labels: np.ndarray | None = None


def encode(resampled, byte_budget: int | None = None, *, path, k: int | None = None, c: int | None = None,
           scalar_size: int = 2, drr: bool = False, factorization: lowrank.Factorization | None = None,
           k_candidates=K_CANDIDATES, iters: int = 8, seed: int = 0, labels=None,
           progress: bool = True) -> Encoded:
    """Local PCA of a resampled BTF, written as an ``LPCA`` payload.

    Parameters
    ----------
    resampled : btfcore.container.BTF
    byte_budget : int, optional
        Choose ``(k, c)``: for each ``k`` in ``k_candidates`` its largest
        fitting ``c``, keeping the lowest fitting error.  With ``k`` given,
        only that ``k`` is tried.
    path : str or os.PathLike
        Output payload (atomic).
    k, c : int, optional
        An exact configuration instead of a budget.
    scalar_size : {2, 4}
    drr : bool
        Fit ``log(v + 1e-5)`` instead of ``v``.
    factorization : lowrank.Factorization, optional
        Precomputed, exact (Gram) or truncated; computed here otherwise.
    iters, seed, labels
        See :func:`fit`.
    progress : bool

    Raises
    ------
    ConfigError
        No configuration fits the budget, or bad options.
    """
    t_start = time.perf_counter()
    payload.check_input(resampled, scalar_size, "local PCA")
    T = resampled.n_texels
    if factorization is None or factorization.matrix.drr != drr:
        rank = None if T * lowrank.ROWS * 8 <= lowrank.GRAM_LIMIT else 256
        factorization = lowrank.factorize(lowrank.TexelMatrix(resampled, drr=drr), rank, progress=progress)
    coords = factorization.coef
    if c is not None:
        configs = [(int(k or 1), int(c))]
    else:
        if byte_budget is None:
            raise ConfigError("local PCA encode needs byte_budget or (k, c)")
        ks = [int(k)] if k is not None else list(k_candidates)
        configs = [(kk, components_for_budget(byte_budget, kk, T, scalar_size)) for kk in ks if kk <= T]
        configs = [(kk, cc) for kk, cc in configs if cc >= 0]
        if not configs:
            raise ConfigError(f"a byte budget of {byte_budget} bytes cannot hold local PCA's mean "
                              f"({file_bytes(1, 0, T, scalar_size)} bytes)")
    best = None
    for kk, cc in tqdm(configs, desc="local PCA (k, c)", unit="config", disable=not progress, leave=False):
        f = fit(coords, kk, cc, iters=iters, seed=seed, labels=labels)
        if best is None or f.sq_error < best[2].sq_error:
            best = (kk, cc, f)
    k, c, f = best
    # Means and bases back in direction space, in one streamed pass.
    w = np.concatenate([f.means.T, f.bases.transpose(1, 0, 2).reshape(coords.shape[1], k * c)], axis=1)
    v = factorization.basis(w, progress=progress)
    means, bases = v[:, :k].T, v[:, k:].reshape(lowrank.ROWS, k, c).transpose(1, 0, 2)
    unit = payload.choose_unit(max(float(np.abs(means).max(initial=0.0)),
                                   float(np.abs(f.coef).max(initial=0.0))), scalar_size)
    hd = payload.Header(MAGIC, scalar_size, resampled.hdr, drr, resampled.data.dtype == np.float32,
                        resampled.height, resampled.width, k, c, lowrank.ROWS, unit)
    nbytes = payload.write(path, hd, [means / unit, bases, f.coef / unit,
                                      payload.pack_labels(f.labels, label_bits(k))])
    assert nbytes == file_bytes(k, c, T, scalar_size)
    return Encoded(os.fspath(path), k, c, nbytes, time.perf_counter() - t_start,
                   {"k": k, "c": c, "scalar_size": scalar_size, "drr": drr, "svd": factorization.method,
                    "configs_tried": [list(x) for x in configs]}, f.labels)


def _sizes(h: payload.Header):
    T = h.height * h.width
    return [(h.a, h.rows), (h.a, h.rows, h.b), (T, h.b), (T * label_bits(h.a) + 7) // 8]


def read(path):
    """``(header, means, bases, coef, labels)`` of a local-PCA payload, validated."""
    hd, (means, bases, coef, raw) = payload.read(path, MAGIC, _sizes)
    if hd.rows != lowrank.ROWS:
        raise BTFFormatError(path, "rows", str(lowrank.ROWS), str(hd.rows))
    if hd.a < 1:
        raise BTFFormatError(path, "clusters", "at least 1", str(hd.a))
    labels = payload.unpack_labels(raw, hd.height * hd.width, label_bits(hd.a))
    if labels.size and int(labels.max()) >= hd.a:
        raise BTFFormatError(path, "labels", f"cluster indices below {hd.a}", f"index {int(labels.max())}")
    return hd, means, bases, coef, labels


def decode(path, out_path, *, block: int = 256, progress: bool = True, metadata: dict | None = None):
    """Reconstruct a local-PCA payload into a resampled ``.btfc`` (streamed, atomic, clamped at zero)."""
    hd, means, bases, coef, labels = read(path)
    T = hd.height * hd.width
    means32 = np.asarray(means, dtype=np.float32)
    bases32 = np.asarray(bases, dtype=np.float32)
    coef32 = np.asarray(coef, dtype=np.float32)
    unit = np.float32(hd.unit)
    meta = {"baseline": "local-pca", "source": os.fspath(path), "k": hd.a, "c": hd.b, **(metadata or {})}
    tmpl = payload.template_btf(hd.height, hd.width, hd.hdr, hd.out_float32, meta)
    with BTFWriter(out_path, tmpl) as out:
        flat = out.data.reshape(T, lowrank.ROWS)
        for t0 in tqdm(range(0, T, block), desc="local PCA decode", unit="block", disable=not progress,
                       leave=False):
            t1 = min(T, t0 + block)
            lab = labels[t0:t1]
            v = means32[lab] * unit
            for j in np.unique(lab):
                sel = lab == j
                v[sel] += (coef32[t0:t1][sel] @ bases32[j].T) * unit
            flat[t0:t1] = payload.finish_values(v, hd.drr, hd.out_float32)
    return out.btf
