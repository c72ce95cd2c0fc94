"""The MLVQ codebook structure in memory, the PDF decomposition, and the numpy decoder.

This is the contract between the encoder (:mod:`compressor.vq`), the file format (:mod:`btfcore.mlvq_format`)
and the plugin (:mod:`mitsuba_btf`).

Levels (mlvq-reference.md section 3)
------------------------------------
Level 1 spans beta (11), level 2 alpha (11), level 3 theta_v (7), level 4
phi_v (16).  Luminance is decomposed into normalized conditional PDFs::

    Y[t, phi, theta, alpha, beta] = s_t * p4[phi] * p3[theta] * p2[alpha] * p1[beta]

where each level's vector sums to one and its sum is handed to the parent as
a scale.  So an entry of a luminance level ``l >= 2`` holds ``dim_l`` pairs
(child index, scale) and its scales sum to one; level-1 entries hold 11
normalized values.  Chroma is scale-free: chroma points ``(c1, c2)``, level-1
entries of 11 point indices, level-2 entries of 11 level-1 indices, ...

Scheme ``k`` (the paper's "separation in kD") places codebook ``M`` of
(luminance index, chroma index) pairs at level ``k``; levels above ``k``
(``upper``) hold (M-or-upper index, scale) pairs and no chroma.  The texel
table holds (index into level 4, scale).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import colour
from . import parameterization as param

SCHEMES = (1, 2, 3, 4)
DIMS = param.LEVEL_DIMS


@dataclass
class Level:
    """One codebook level: ``n`` entries of ``dim`` (index[, scale]) pairs.

    Attributes
    ----------
    index : ndarray (n, dim) uint32
        Indices into the child codebook.
    scale : ndarray (n, dim) float32 or None
        Scales (luminance and upper levels); ``None`` for chroma levels.
    """

    index: np.ndarray
    scale: np.ndarray | None = None

    @property
    def n(self) -> int:
        return int(self.index.shape[0])


@dataclass
class MLVQ:
    """A complete set of MLVQ codebooks for one material.

    Attributes
    ----------
    scheme : int
        Level (1-4) of codebook ``M``.
    hdr : bool
    colour_model : str
        One of :data:`btfcore.colour.MODELS`.
    height, width : int
        Texels.
    texel_index : ndarray (H*W,) uint32
        Index into level 4 (``upper[4]``, or ``M`` when ``scheme == 4``).
    texel_scale : ndarray (H*W,) float32
    lum_values : ndarray (n1, 11) float32
        Level-1 luminance vectors (normalized PDFs over beta).
    lum : dict[int, Level]
        Luminance levels ``2..scheme``; level 2 indexes ``lum_values``.
    chroma_points : ndarray (n0, 2) float32
    chroma : dict[int, Level]
        Chroma levels ``1..scheme`` (no scales); level 1 indexes ``chroma_points``.
    M : ndarray (nM, 2) uint32
        ``M[:, 0]`` indexes luminance level ``scheme`` (``lum_values`` when
        scheme is 1), ``M[:, 1]`` chroma level ``scheme``.
    upper : dict[int, Level]
        Levels ``scheme+1..4`` with scales; level ``scheme+1`` indexes ``M``.
    metadata : dict
        Quality, thresholds, provenance.
    mip : list of btfcore.mip.MipLevel
        Coarser levels of a mip pyramid (texel tables into the same codebooks,
        see :mod:`btfcore.mip`); empty when the material has none.
    """

    scheme: int
    hdr: bool
    colour_model: str
    height: int
    width: int
    texel_index: np.ndarray
    texel_scale: np.ndarray
    lum_values: np.ndarray
    lum: dict
    chroma_points: np.ndarray
    chroma: dict
    M: np.ndarray
    upper: dict
    metadata: dict = field(default_factory=dict)
    mip: list = field(default_factory=list)

    @property
    def n_texels(self) -> int:
        return self.height * self.width

    def codebook_sizes(self) -> dict:
        """Entry count of every codebook, by name (``P1..P4``, ``C0..C4``, ``M``, ``U2..U4``)."""
        sizes = {"P1": int(self.lum_values.shape[0]), "C0": int(self.chroma_points.shape[0]),
                 "M": int(self.M.shape[0]), "texels": self.n_texels}
        for lv, L in self.lum.items():
            sizes[f"P{lv}"] = L.n
        for lv, L in self.chroma.items():
            sizes[f"C{lv}"] = L.n
        for lv, L in self.upper.items():
            sizes[f"U{lv}"] = L.n
        return sizes

    def validate(self, path=None) -> None:
        """Check shapes and that every index is in range of its child codebook.

        Raises :class:`btfcore.errors.BTFFormatError` naming the codebook.
        """
        from .errors import BTFFormatError

        def check(name, arr, shape_tail, bound):
            if arr.ndim != 1 + len(shape_tail) or tuple(arr.shape[1:]) != tuple(shape_tail):
                raise BTFFormatError(path, name, f"shape (n, {', '.join(map(str, shape_tail))})", f"shape {arr.shape}")
            if arr.size and (int(arr.max()) >= bound):
                raise BTFFormatError(path, name, f"indices below {bound}", f"index {int(arr.max())}")

        if self.scheme not in SCHEMES:
            raise BTFFormatError(path, "scheme", "1, 2, 3 or 4", str(self.scheme))
        k = self.scheme
        n_lum = {1: self.lum_values.shape[0]}
        for lv in range(2, k + 1):
            check(f"P{lv}.index", self.lum[lv].index, (DIMS[lv],), n_lum[lv - 1])
            n_lum[lv] = self.lum[lv].n
        n_chr = {0: self.chroma_points.shape[0]}
        for lv in range(1, k + 1):
            check(f"C{lv}.index", self.chroma[lv].index, (DIMS[lv],), n_chr[lv - 1])
            n_chr[lv] = self.chroma[lv].n
        check("M.lum", self.M[:, :1], (1,), n_lum[k])
        check("M.chroma", self.M[:, 1:], (1,), n_chr[k])
        n_up = self.M.shape[0]
        for lv in range(k + 1, 5):
            check(f"U{lv}.index", self.upper[lv].index, (DIMS[lv],), n_up)
            n_up = self.upper[lv].n
        if self.texel_index.shape != (self.n_texels,):
            raise BTFFormatError(path, "texels.index", f"{self.n_texels} entries", f"shape {self.texel_index.shape}")
        check("texels.index", self.texel_index[:, None], (1,), n_up)


# ------------------------------------------------------------------ decomposition
def normalize_last(x: np.ndarray):
    """Normalize the last axis to sum one; return ``(pdf, sum)``.

    An all-zero vector becomes the uniform PDF with sum 0 (it decodes to zero
    and is never sampled, since its parent scale is zero).
    """
    s = x.sum(axis=-1, dtype=np.float64).astype(np.float32)
    n = x.shape[-1]
    safe = np.where(s > 0, s, 1.0)[..., None]
    p = np.where(s[..., None] > 0, x / safe, np.float32(1.0 / n)).astype(np.float32)
    return p, s


def decompose(lum: np.ndarray):
    """Hierarchical decomposition of luminance ``(N, 16, 7, 11, 11)`` into PDFs and scales.

    Returns
    -------
    pdfs : dict[int, ndarray]
        ``pdfs[1]`` is ``(N, 16, 7, 11, 11)`` (normalized over beta), ``pdfs[2]``
        ``(N, 16, 7, 11)`` over alpha, ``pdfs[3]`` ``(N, 16, 7)``, ``pdfs[4]`` ``(N, 16)``.
    texel_scale : ndarray (N,)
        The texel's total luminance (the sum of all its samples).
    """
    pdfs = {}
    x = np.asarray(lum, dtype=np.float32)
    for lv in (1, 2, 3, 4):
        pdfs[lv], x = normalize_last(x)
    return pdfs, x


# ------------------------------------------------------------------ exact builder
def build_exact(rgb: np.ndarray, height: int, width: int, scheme: int, hdr: bool = False,
                model: str | None = None) -> MLVQ:
    """Codebooks with no sharing at all: every vector is its own entry.

    A lossless (up to float32) MLVQ of a resampled tensor ``(N, 16, 7, 11, 11, 3)``.
    Used as an oracle in tests and as the ``--quality 1`` limit of the encoder.
    """
    model = model or colour.default_model(hdr)
    rgb = np.asarray(rgb, dtype=np.float32).reshape(height * width, *param.GRID_SHAPE, 3)
    y, chroma = colour.rgb_to_lum_chroma(rgb, model)
    pdfs, ts = decompose(y)
    N = rgb.shape[0]
    k = scheme

    def rows(a, dim):
        return a.reshape(-1, dim)

    lum_values = rows(pdfs[1], 11)
    lum = {}
    for lv in range(2, k + 1):
        sc = rows(pdfs[lv], DIMS[lv])
        lum[lv] = Level(np.arange(sc.size, dtype=np.uint32).reshape(sc.shape), sc.copy())
    chroma_points = chroma.reshape(-1, 2).copy()
    chr_levels = {}
    n_child = chroma_points.shape[0]
    for lv in range(1, k + 1):
        chr_levels[lv] = Level(np.arange(n_child, dtype=np.uint32).reshape(-1, DIMS[lv]))
        n_child = chr_levels[lv].n
    nM = n_child
    M = np.stack([np.arange(nM), np.arange(nM)], axis=1).astype(np.uint32)
    upper = {}
    for lv in range(k + 1, 5):
        sc = rows(pdfs[lv], DIMS[lv])
        upper[lv] = Level(np.arange(sc.size, dtype=np.uint32).reshape(sc.shape), sc.copy())
    tex_index = np.arange(N, dtype=np.uint32)
    return MLVQ(scheme=k, hdr=hdr, colour_model=model, height=height, width=width,
                texel_index=tex_index, texel_scale=ts.astype(np.float32), lum_values=lum_values,
                lum=lum, chroma_points=chroma_points, chroma=chr_levels, M=M, upper=upper,
                metadata={"encoder": "exact"})


# ------------------------------------------------------------------ numpy decoder
def decode_at(m: MLVQ, texel, i_phi, i_theta, i_alpha, i_beta):
    """Decode luminance and chroma at integer grid samples (broadcasting arrays).

    Returns
    -------
    y : ndarray float32
    chroma : ndarray (..., 2) float32
    """
    texel, i_phi, i_theta, i_alpha, i_beta = np.broadcast_arrays(
        np.asarray(texel), np.asarray(i_phi), np.asarray(i_theta), np.asarray(i_alpha), np.asarray(i_beta))
    pos = {4: i_phi, 3: i_theta, 2: i_alpha, 1: i_beta}
    idx = m.texel_index[texel].astype(np.int64)
    s = m.texel_scale[texel].astype(np.float32)
    for lv in range(4, m.scheme, -1):
        L = m.upper[lv]
        s = s * L.scale[idx, pos[lv]]
        idx = L.index[idx, pos[lv]].astype(np.int64)
    li = m.M[idx, 0].astype(np.int64)
    ci = m.M[idx, 1].astype(np.int64)
    for lv in range(m.scheme, 1, -1):
        L = m.lum[lv]
        s = s * L.scale[li, pos[lv]]
        li = L.index[li, pos[lv]].astype(np.int64)
    y = s * m.lum_values[li, i_beta]
    for lv in range(m.scheme, 0, -1):
        ci = m.chroma[lv].index[ci, pos[lv]].astype(np.int64)
    return y.astype(np.float32), m.chroma_points[ci]


def decode_texels(m: MLVQ, texels=None) -> np.ndarray:
    """Reconstruct the resampled RGB tensor ``(n, 16, 7, 11, 11, 3)`` of some texels.

    Parameters
    ----------
    texels : array of int, optional
        Flat texel indices (``y * width + x``); all texels by default.
    """
    if texels is None:
        texels = np.arange(m.n_texels)
    texels = np.asarray(texels)
    grids = np.meshgrid(*[np.arange(n) for n in param.GRID_SHAPE], indexing="ij")
    t = texels.reshape(-1, 1, 1, 1, 1)
    y, c = decode_at(m, t, *grids)
    return colour.lum_chroma_to_rgb(y, c, m.colour_model)
