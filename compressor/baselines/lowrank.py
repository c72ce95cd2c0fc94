"""The texels x (directions x channels) matrix of a resampled BTF, streamed, and its SVD.

Both baselines factor the same matrix: row ``t = y * W + x`` of ``X`` is texel
``t``'s resampled tensor ``(16, 7, 11, 11, 3)`` flattened in C order, so column
``(direction * 3 + channel)`` matches UBO2014's row index
``(view * L + light) * C + c`` (mlvq-reference.md section 1; FMF stores the
transpose, ``rows x cols``).  ``X`` is never held in memory as a whole for
large BTFs: it is read from the ``.btfc`` memory map in blocks of texels.

Two factorizations, chosen by size:

``gram`` (small BTFs, ``T * rows * 8`` bytes at most :data:`GRAM_LIMIT`)
    Eigen-decomposition of the ``T x T`` Gram matrix ``X X^T``: exact, every
    rank at once.  ``X = V S U^T`` with ``U = X^T V S^-1`` computed only for
    the columns that are asked for.
``randomized`` (large BTFs, e.g. 256 x 256 texels)
    Halko, Martinsson & Tropp (2011) randomized range finder with power
    iterations, each pass streaming texel blocks from the memory map: memory
    is ``O((T + rows) * l)`` for ``l = rank + oversampling``, never ``T^2``
    or ``rows^2``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from tqdm import tqdm

from btfcore import parameterization as param

#: Values per texel: 13,552 grid samples x 3 channels.
ROWS = param.N_GRID * 3
#: Largest dense ``T x rows`` float64 copy the exact Gram path may make.
GRAM_LIMIT = 1 << 30
#: Offset of Bonn's dynamic-range reduction, ``log(v + 1e-5)`` (mlvq-reference.md section 1).
DRR_EPS = 1e-5


def forward_drr(x: np.ndarray) -> np.ndarray:
    """Bonn's dynamic-range reduction ``log(v + 1e-5)`` (negative values clamped to zero first)."""
    return np.log(np.maximum(x, 0.0) + DRR_EPS)


def inverse_drr(v: np.ndarray) -> np.ndarray:
    """Inverse of :func:`forward_drr`: ``exp(v) - 1e-5``."""
    return np.exp(v) - DRR_EPS


class TexelMatrix:
    """Read-only view of a resampled BTF as the ``T x ROWS`` matrix ``X`` (float64 blocks).

    Parameters
    ----------
    btf : btfcore.container.BTF
        Kind ``"resampled"``; may be a memory map.
    drr : bool
        Apply :func:`forward_drr` to every value as it is read.
    block : int
        Texels per block (about ``block * ROWS * 8`` bytes per block in flight).
    """

    def __init__(self, btf, *, drr: bool = False, block: int = 256):
        self.btf = btf
        self.drr = bool(drr)
        self.block = max(1, int(block))
        self.flat = btf.data.reshape(btf.n_texels, ROWS)
        self.T = btf.n_texels

    def ranges(self):
        """``(t0, t1)`` texel ranges of the blocks."""
        return [(t0, min(self.T, t0 + self.block)) for t0 in range(0, self.T, self.block)]

    def read(self, t0: int, t1: int) -> np.ndarray:
        """Rows ``t0:t1`` of ``X`` as float64 (after the dynamic-range reduction, if any)."""
        x = np.asarray(self.flat[t0:t1], dtype=np.float64)
        return forward_drr(x) if self.drr else x

    def dense(self) -> np.ndarray:
        """All of ``X`` (small BTFs only)."""
        return self.read(0, self.T)

    def matmul(self, w: np.ndarray, progress=False, desc="X @ W") -> np.ndarray:
        """``X @ w`` for ``w`` of shape ``(ROWS, m)``, streamed: ``(T, m)``."""
        out = np.empty((self.T, w.shape[1]))
        for t0, t1 in tqdm(self.ranges(), desc=desc, unit="block", disable=not progress, leave=False):
            out[t0:t1] = self.read(t0, t1) @ w
        return out

    def rmatmul(self, q: np.ndarray, progress=False, desc="X^T @ Q") -> np.ndarray:
        """``X^T @ q`` for ``q`` of shape ``(T, m)``, streamed: ``(ROWS, m)``."""
        out = np.zeros((ROWS, q.shape[1]))
        for t0, t1 in tqdm(self.ranges(), desc=desc, unit="block", disable=not progress, leave=False):
            out += self.read(t0, t1).T @ q[t0:t1]
        return out


@dataclass
class Factorization:
    """``X ~= coef @ basis.T`` with ``coef = V S`` (``T x r``) and orthonormal ``basis = U`` (``ROWS x r``).

    Attributes
    ----------
    s : ndarray (r,)
        Singular values, decreasing.
    coef : ndarray (T, r)
        ``V S``: each texel's coordinates in the basis (FMF's ``S V``).
    method : {"gram", "randomized"}
    exact : bool
        Whether the ``r`` components span ``X``'s whole row space (then any
        projection computed on ``coef`` is exact).
    """

    matrix: TexelMatrix
    s: np.ndarray
    coef: np.ndarray
    method: str
    exact: bool
    _basis: np.ndarray | None = None

    @property
    def rank(self) -> int:
        return int(self.s.size)

    def basis(self, w: np.ndarray, progress=False) -> np.ndarray:
        """Direction-space vectors ``U @ w`` for ``w`` of shape ``(r, m)``: ``(ROWS, m)``.

        On the Gram path ``U`` is never formed: ``U @ w = X^T (V S^-1 w)``, one
        streamed pass over the data.
        """
        w = np.asarray(w, dtype=np.float64).reshape(self.rank, -1)
        if self._basis is not None:
            return self._basis @ w
        v_scaled = self.coef / (self.s ** 2)[None, :]          # V S^-1 = (V S) S^-2
        return self.matrix.rmatmul(v_scaled @ w, progress=progress, desc="basis")


def _orthonormal(a: np.ndarray) -> np.ndarray:
    return np.linalg.qr(a, mode="reduced")[0]


def factorize(matrix: TexelMatrix, rank: int | None = None, *, oversample: int = 10, power_iters: int = 2,
              seed: int = 0, method: str = "auto", progress: bool = False) -> Factorization:
    """SVD of ``X`` (exact, or randomized and streamed), dropping numerically zero components.

    Parameters
    ----------
    matrix : TexelMatrix
    rank : int, optional
        Components wanted (``None``: all; forces the exact path).
    oversample, power_iters, seed
        Randomized range finder settings (Halko et al. 2011, algorithms 4.4 and 5.1).
    method : {"auto", "gram", "randomized"}
        ``auto`` takes ``gram`` when the dense copy fits :data:`GRAM_LIMIT` or
        the wanted rank is a sizeable part of ``T``.
    progress : bool
        Show a tqdm bar over the passes.

    Returns
    -------
    Factorization
    """
    T = matrix.T
    full = min(T, ROWS)
    if method == "auto":
        small = T * ROWS * 8 <= GRAM_LIMIT
        method = "gram" if (small or rank is None or rank + oversample >= full) else "randomized"
    if method == "gram":
        g = np.zeros((T, T))
        rng = matrix.ranges()
        with tqdm(total=len(rng) * (len(rng) + 1) // 2, desc="Gram matrix", unit="block",
                  disable=not progress, leave=False) as bar:
            for i, (a0, a1) in enumerate(rng):
                xa = matrix.read(a0, a1)
                for b0, b1 in rng[i:]:
                    xb = xa if b0 == a0 else matrix.read(b0, b1)
                    g[a0:a1, b0:b1] = xa @ xb.T
                    g[b0:b1, a0:a1] = g[a0:a1, b0:b1].T
                    bar.update()
        lam, v = np.linalg.eigh(g)
        lam, v = lam[::-1], v[:, ::-1]
        keep = lam > max(lam[0], 0.0) * (np.finfo(np.float64).eps * T * 16)
        s = np.sqrt(lam[keep])
        v = v[:, keep]
        exact = True
        if rank is not None and rank < s.size:
            s, v, exact = s[:rank], v[:, :rank], False
        return Factorization(matrix, s, v * s[None, :], "gram", exact)
    if method != "randomized":
        raise ValueError(f"unknown method {method!r}")
    l = min(full, (rank or full) + oversample)
    rs = np.random.default_rng(seed)
    passes = 2 + 2 * power_iters
    with tqdm(total=passes, desc="randomized SVD", unit="pass", disable=not progress, leave=False) as bar:
        q = _orthonormal(matrix.matmul(rs.standard_normal((ROWS, l))))
        bar.update()
        for _ in range(power_iters):
            z = _orthonormal(matrix.rmatmul(q))
            bar.update()
            q = _orthonormal(matrix.matmul(z))
            bar.update()
        bt = matrix.rmatmul(q)          # B^T = X^T Q, (ROWS, l)
        bar.update()
    ub, s, vbt = np.linalg.svd(bt, full_matrices=False)   # B^T = ub s vbt  ->  X = Q vbt^T s ub^T
    keep = s > s[0] * np.finfo(np.float64).eps * full
    r = int(keep.sum()) if rank is None else min(rank, int(keep.sum()))
    coef = (q @ vbt.T[:, :r]) * s[None, :r]
    return Factorization(matrix, s[:r], coef, "randomized", l >= full and r == int(keep.sum()), ub[:, :r])
