"""Mip levels of a BTF: a box-filtered pyramid, encoded against the codebooks of level 0.

Under minification (a texel smaller than a pixel) a nearest or bilinear
lookup reads a few texels out of many under the pixel and aliases.  A mip
pyramid stores averages: level ``L + 1`` is the 2 x 2 box filter of level
``L`` (in linear RGB, every grid sample alike), so a lookup at the level
whose texels match the pixel's footprint reads the footprint's average.

Layout
------
* Level ``L + 1`` has ``ceil(h / 2) x ceil(w / 2)`` texels; the pyramid ends
  at 1 x 1 (or after ``levels`` levels).  Coarse texel ``(i, j)`` averages the
  fine texels ``(2i, 2j)``, ``(2i + 1, 2j)``, ``(2i, 2j + 1)``,
  ``(2i + 1, 2j + 1)``, indices wrapping (the material tiles), so a dimension
  of odd size pairs its last texel with its first.  For power-of-two sizes
  this is exactly the mean of the 2 x 2 block.
* All levels are encoded in **one** encoder run
  (:func:`compressor.vq.compress_mip`, on the encoder's side, so nothing that
  reads or renders a file imports the encoder): their texels are handed over as
  one flat list, so the coarse texels share the codebooks of level 0 (a
  coarse texel adds only its texel-table entry where it matches existing
  entries) and the file needs one codebook set.  The encoder sees a coarse
  row right after the fine rows it averages (:func:`row_order`), so a
  coarse row lands in the same batch, and with ``--bands`` in the same
  band, as the texels it resembles most.
* The texel tables are split afterwards: level 0 becomes the ``MLVQ``'s own
  ``texel_index``/``texel_scale``, the coarser levels its ``mip`` list of
  :class:`MipLevel`.  The ``.mlvq`` file stores them in an optional mip
  section (format version 2, docs/format.md).

The plugin (:mod:`mitsuba_btf.filtering`) picks a level from the pixel's
footprint and blends the two nearest levels (trilinear filtering).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import parameterization as param
from .errors import BTFFormatError, ConfigError



@dataclass
class MipLevel:
    """The texel table of one coarser level (``height x width`` texels).

    Attributes
    ----------
    height, width : int
    texel_index : ndarray (height * width,) uint32
        Into the top codebook of the file (``U4``, ``M`` in scheme 4), like
        the level-0 table.
    texel_scale : ndarray (height * width,) float32
        Total luminance of each texel.
    """

    height: int
    width: int
    texel_index: np.ndarray
    texel_scale: np.ndarray

    @property
    def n_texels(self) -> int:
        return self.height * self.width


# ------------------------------------------------------------------ layout
def level_sizes(height: int, width: int, levels: int | None = None) -> list:
    """``[(h, w)]`` of level 0 and every coarser level, halving (rounded up) down to 1 x 1.

    Parameters
    ----------
    height, width : int
        Level 0.
    levels : int, optional
        Coarser levels to keep at most (default: all, down to 1 x 1).

    Examples
    --------
    >>> level_sizes(4, 6)
    [(4, 6), (2, 3), (1, 2), (1, 1)]
    """
    sizes = [(int(height), int(width))]
    while sizes[-1] != (1, 1) and (levels is None or len(sizes) <= levels):
        h, w = sizes[-1]
        sizes.append(((h + 1) // 2, (w + 1) // 2))
    return sizes


def row_order(sizes: list) -> list:
    """The order ``[(level, row)]`` in which the texel rows of all levels are encoded.

    A coarse row follows the fine rows it averages (rows ``2r`` and ``2r + 1``,
    wrapping), recursively, so rows that resemble each other are encoded close
    together.
    """
    order = []

    def emit(lv, r):
        order.append((lv, r))
        if lv + 1 < len(sizes):
            h = sizes[lv][0]
            if r % 2 == 1 or r == h - 1:
                emit(lv + 1, r // 2)

    for r in range(sizes[0][0]):
        emit(0, r)
    return order


def positions(sizes: list) -> list:
    """Per level, the flat positions of its texels (row-major) in the encoding order of :func:`row_order`."""
    pos = [np.empty(h * w, np.int64) for h, w in sizes]
    cursor = 0
    for lv, r in row_order(sizes):
        w = sizes[lv][1]
        pos[lv][r * w:(r + 1) * w] = np.arange(cursor, cursor + w)
        cursor += w
    return pos


# ------------------------------------------------------------------ the pyramid
def _coarse_row(fine_row_a: np.ndarray, fine_row_b: np.ndarray, width: int) -> np.ndarray:
    """Box filter of two fine rows ``(w_fine, ...)`` into one coarse row ``(width, ...)`` (columns wrap)."""
    rows = 0.5 * (np.asarray(fine_row_a, np.float32) + np.asarray(fine_row_b, np.float32))
    wf = rows.shape[0]
    j = np.arange(width)
    return 0.5 * (rows[2 * j] + rows[(2 * j + 1) % wf])


def stack(data, levels: int | None = None, out=None):
    """Level 0 and its pyramid as one flat texel list, in encoding order.

    Parameters
    ----------
    data : ndarray (H, W, 16, 7, 11, 11, 3)
        The resampled tensor (a memory map is read row by row).
    levels : int, optional
        Coarser levels (default: down to 1 x 1).
    out : ndarray (N_total, 16, 7, 11, 11, 3) float32, optional
        Where to write (e.g. a memory map); allocated when omitted.

    Returns
    -------
    stacked : ndarray (N_total, 16, 7, 11, 11, 3) float32
    sizes : list of (h, w)
        Of every level, level 0 first.
    pos : list of ndarray
        :func:`positions`: where each level's texels lie in ``stacked``.
    """
    H, W = data.shape[:2]
    if tuple(data.shape[2:]) != (*param.GRID_SHAPE, 3):
        raise ConfigError(f"mip levels need a resampled BTF (H, W, 16, 7, 11, 11, 3), got shape {tuple(data.shape)}")
    sizes = level_sizes(H, W, levels)
    pos = positions(sizes)
    n = sum(h * w for h, w in sizes)
    if out is None:
        out = np.empty((n, *param.GRID_SHAPE, 3), np.float32)
    for lv, r in row_order(sizes):
        h, w = sizes[lv]
        dst = pos[lv][r * w:(r + 1) * w]
        if lv == 0:
            out[dst[0]:dst[-1] + 1] = np.asarray(data[r], np.float32)
            continue
        hf, wf = sizes[lv - 1]
        pf = pos[lv - 1]
        a = out[pf[2 * r * wf]:pf[2 * r * wf] + wf]
        rb = (2 * r + 1) % hf
        b = out[pf[rb * wf]:pf[rb * wf] + wf]
        out[dst[0]:dst[-1] + 1] = _coarse_row(a, b, w)
    return out, sizes, pos


def pyramid(data, levels: int | None = None) -> list:
    """The coarser levels of ``data`` as arrays ``(h, w, 16, 7, 11, 11, 3)`` float32 (level 1 first)."""
    stacked, sizes, pos = stack(data, levels)
    return [stacked[p].reshape(h, w, *param.GRID_SHAPE, 3) for (h, w), p in zip(sizes[1:], pos[1:])]


# ------------------------------------------------------------------ levels of an encoder run
def split(m_all, sizes: list, pos: list, raw_scales=None):
    """Split the texel tables of an encoder run over :func:`stack`'s texels into level 0 and its mip levels.

    Parameters
    ----------
    m_all : btfcore.codebooks.MLVQ
        The codebooks of all levels' texels (its height and width only label the flat list).
    sizes, pos : list
        From :func:`stack`.
    raw_scales : ndarray, optional
        The unquantized texel scales of the run (``keep_raw_scales``); each
        level is then quantized over its own range (as a file stores it), not
        over the range of all levels.

    Returns
    -------
    btfcore.codebooks.MLVQ
        Level 0 as ``texel_index``/``texel_scale`` (``height x width`` of
        level 0) and the coarser levels in ``mip``.
    """
    from dataclasses import replace

    from .quantize import texel_quantizer

    idx = np.asarray(m_all.texel_index, np.uint32)
    meta = dict(m_all.metadata)
    meta.pop("texel_scale_raw", None)
    meta["mip_levels"] = len(sizes) - 1
    if raw_scales is None:
        # Scales kept as the run produced them (exact codebooks stay exact).
        scales = [np.asarray(m_all.texel_scale, np.float32)[p] for p in pos]
    else:
        # Each of level 0 and the mip block quantized over its own range, as the file stores them.
        raw = np.asarray(raw_scales, np.float64)
        q0 = texel_quantizer(raw[pos[0]], m_all.hdr)
        meta["texel_scale_range"] = [q0.lo, q0.hi]
        scales = [q0.roundtrip(raw[pos[0]])]
        if len(sizes) > 1:
            qm = texel_quantizer(np.concatenate([raw[p] for p in pos[1:]]), m_all.hdr)
            scales += [qm.roundtrip(raw[p]) for p in pos[1:]]
    levels = [MipLevel(h, w, idx[p].copy(), sc.astype(np.float32))
              for (h, w), p, sc in zip(sizes[1:], pos[1:], scales[1:])]
    H, W = sizes[0]
    return replace(m_all, height=H, width=W, texel_index=idx[pos[0]].copy(),
                   texel_scale=scales[0].astype(np.float32), metadata=meta, mip=levels)


# ------------------------------------------------------------------ validation
def top_codebook_size(m) -> int:
    """Entries of the codebook the texel tables index (``U4``, or ``M`` in scheme 4)."""
    return int(m.M.shape[0]) if m.scheme == 4 else int(m.upper[4].n)


def validate(m, path=None) -> None:
    """Check ``m.mip``: level sizes as :func:`level_sizes` implies, shapes, index ranges, finite scales.

    Raises
    ------
    BTFFormatError
        Naming the level and the field (``mip level 2.texel_index`` ...).
    """
    levels = list(getattr(m, "mip", None) or [])
    if not levels:
        return
    want = level_sizes(m.height, m.width)[1:]
    if len(levels) > len(want):
        raise BTFFormatError(path, "mip levels", f"at most {len(want)} for {m.height} x {m.width} texels",
                             str(len(levels)))
    bound = top_codebook_size(m)
    for k, (L, (h, w)) in enumerate(zip(levels, want), start=1):
        f = f"mip level {k}"
        if not isinstance(L, MipLevel):
            raise BTFFormatError(path, f, "a btfcore.mip.MipLevel", type(L).__name__)
        if (L.height, L.width) != (h, w):
            raise BTFFormatError(path, f"{f}.size", f"{h} x {w} (half of the level above, rounded up)",
                                 f"{L.height} x {L.width}")
        idx, sc = np.asarray(L.texel_index), np.asarray(L.texel_scale)
        if idx.shape != (h * w,):
            raise BTFFormatError(path, f"{f}.texel_index", f"{h * w} entries", f"shape {idx.shape}")
        if sc.shape != (h * w,):
            raise BTFFormatError(path, f"{f}.texel_scale", f"{h * w} entries", f"shape {sc.shape}")
        if idx.size and int(idx.max()) >= bound:
            raise BTFFormatError(path, f"{f}.texel_index", f"indices below {bound}", f"index {int(idx.max())}")
        if sc.size and not (np.all(np.isfinite(sc)) and float(sc.min()) >= 0):
            raise BTFFormatError(path, f"{f}.texel_scale", "finite, non-negative values",
                                 "NaN, Inf or negative values")
