"""Codebooks without unreferenced entries.

The breadth-first walk (:mod:`compressor.vq.walk`) may leave entries that no
texel reaches: the children of a node that, once built, reused an earlier
node of its batch, and the entries a fallback replaced.  :func:`compact`
keeps the entries reachable from the texels, in their order (so the
difference coding of index streams, :mod:`btfcore.huffman`, still sees
consecutive indices), and renumbers every index.  Decoding is unchanged.
"""
from __future__ import annotations

import numpy as np

from btfcore.codebooks import MLVQ, Level


def _keep(n: int, used: np.ndarray):
    """Mask of the used entries of a book of ``n`` and the old -> new index map."""
    mask = np.zeros(n, bool)
    mask[np.asarray(used, np.int64).ravel()] = True
    remap = np.cumsum(mask) - 1
    return mask, remap.astype(np.uint32)


def compact(m: MLVQ) -> MLVQ:
    """The same codebooks with the entries no texel reaches removed (indices renumbered).

    Returns
    -------
    MLVQ
        A new object; ``metadata["removed_entries"]`` counts what went, per book.
    """
    k = m.scheme
    removed = {}
    # top-down: mark, then rewrite each level's indices into its child
    used = m.texel_index
    upper = {}
    tex_index = m.texel_index
    child_maps = {}
    masks = {}
    for lv in range(4, k, -1):
        L = m.upper[lv]
        mask, remap = _keep(L.n, used)
        masks[f"U{lv}"] = mask
        child_maps[f"U{lv}"] = remap
        used = L.index[mask]
    mask, remap = _keep(m.M.shape[0], used)
    masks["M"], child_maps["M"] = mask, remap
    M = m.M[mask]
    lum_used, chr_used = M[:, 0], M[:, 1]
    def chain(prefix, levels, lowest, leaf_count, used):
        """Walk one separated chain (P_k .. P2 then P1, or C_k .. C1 then C0) down from the used entries."""
        for lv in range(k, lowest, -1):
            L = levels[lv]
            mask, remap = _keep(L.n, used)
            masks[f"{prefix}{lv}"], child_maps[f"{prefix}{lv}"] = mask, remap
            used = L.index[mask]
        mask, remap = _keep(leaf_count, used)
        masks[f"{prefix}{lowest}"], child_maps[f"{prefix}{lowest}"] = mask, remap

    chain("P", m.lum, 1, m.lum_values.shape[0], lum_used)
    chain("C", m.chroma, 0, m.chroma_points.shape[0], chr_used)

    def child_of(name):
        if name.startswith("U"):
            lv = int(name[1:])
            return "M" if lv - 1 == k else f"U{lv - 1}"
        if name.startswith("P"):
            return f"P{int(name[1:]) - 1}"
        return f"C{int(name[1:]) - 1}"

    for lv in range(k + 1, 5):
        name = f"U{lv}"
        L = m.upper[lv]
        mk = masks[name]
        upper[lv] = Level(child_maps[child_of(name)][L.index[mk]], L.scale[mk])
    lum = {lv: Level(child_maps[f"P{lv - 1}"][m.lum[lv].index[masks[f"P{lv}"]]], m.lum[lv].scale[masks[f"P{lv}"]])
           for lv in range(2, k + 1)}
    chroma = {lv: Level(child_maps[f"C{lv - 1}"][m.chroma[lv].index[masks[f"C{lv}"]]])
              for lv in range(1, k + 1)}
    lum_top = f"P{k}" if k > 1 else "P1"
    M = np.stack([child_maps[lum_top][M[:, 0]], child_maps[f"C{k}"][M[:, 1]]], axis=1).astype(np.uint32)
    top = "U4" if k < 4 else "M"
    tex_index = child_maps[top][tex_index]
    for name, mk in masks.items():
        if (~mk).any():
            removed[name] = int((~mk).sum())
    meta = dict(m.metadata)
    meta["removed_entries"] = removed
    return MLVQ(scheme=k, hdr=m.hdr, colour_model=m.colour_model, height=m.height, width=m.width,
                texel_index=tex_index.astype(np.uint32), texel_scale=m.texel_scale,
                lum_values=m.lum_values[masks["P1"]], lum=lum, chroma_points=m.chroma_points[masks["C0"]],
                chroma=chroma, M=M, upper=upper, metadata=meta)
