"""Baselines at equal bytes beside MLVQ: FMF (truncated SVD, UBO2014's storage) and local PCA.

Both codecs (:mod:`.fmf`, :mod:`.pca`) encode a resampled BTF into a byte-exact
payload file and decode it back into a resampled ``.btfc``, which renders
through the ``btf`` plugin's uncompressed path exactly like the original.
:func:`run` is the entry point the evaluation calls: one row per (baseline,
byte budget) with sizes, ratio, times and BTF-level errors.

Examples
--------
Both baselines of a small analytic material (:func:`.analytic.tiles`) in 150,000 bytes:

>>> import os, tempfile
>>> from compressor.baselines.analytic import tiles
>>> out = tempfile.mkdtemp()
>>> rows = run(tiles(8), {"cr4": 150_000}, out, progress=False)
>>> [(r["method"], r["fits"], r["bytes"] <= 150_000, os.path.basename(r["btfc"])) for r in rows]
[('fmf', True, True, 'fmf-cr4.btfc'), ('pca', True, True, 'pca-cr4.btfc')]
"""
from __future__ import annotations

import os
import time

from btfcore.container import open_btf
from btfcore.errors import ConfigError
from . import fmf, lowrank, pca
from .metrics import btf_errors, raw_bytes

__all__ = ["run", "table_columns", "fmf", "pca", "lowrank", "btf_errors", "raw_bytes", "METHODS",
           "TABLE_COLUMNS"]

METHODS = ("fmf", "pca")
#: Budgets the table reports: the best MLVQ file's C.R.4 bytes and its Huffman-coded bytes.
TABLE_BUDGETS = ("cr4", "hc")
#: Per (method, budget) the ratio the baseline reached, its BTF-level SSIM and RMSE, and the
#: MSSIM of its renders (filled in by ``mlvq evaluate`` as ``row["mssim"]``).
TABLE_FIELDS = ("ratio", "ssim", "rmse", "mssim")
TABLE_COLUMNS = tuple(f"{m}_{b}_{f}" for m in METHODS for b in TABLE_BUDGETS for f in TABLE_FIELDS)


def _budgets(budgets) -> dict:
    if isinstance(budgets, dict):
        return {str(k): int(v) for k, v in budgets.items()}
    return {f"b{int(b)}": int(b) for b in budgets}


def run(resampled, budgets, out_dir, *, methods=METHODS, drr: bool = False, scalar_size: int = 2,
        ssim: bool = True, prefix: str = "", keep_payload: bool = True, progress: bool = True) -> list[dict]:
    """Encode, decode and score every baseline at every byte budget.

    Parameters
    ----------
    resampled : btfcore.container.BTF or path
        Kind ``"resampled"``.
    budgets : dict[str, int] or sequence of int
        Byte budgets, e.g. ``{"cr4": size_report(m)["cr4_bytes"], "hc": ...["hc_bytes"]}``.
    out_dir : str or os.PathLike
        Where ``<prefix><method>-<label>.{fmf,lpca,btfc}`` are written.
    methods : sequence of {"fmf", "pca"}
    drr : bool
        Fit ``log(v + 1e-5)`` (Bonn's HDR option) instead of the values.
    scalar_size : {2, 4}
        Bytes per stored value (2 = float16, as Bonn).
    ssim : bool
        Compute the vector SSIM (slower than the RMSE).
    prefix : str
        File-name prefix (e.g. the material name).
    keep_payload : bool
        Keep the payload files (else only the ``.btfc`` reconstructions).
    progress : bool

    Returns
    -------
    list of dict
        Per (method, budget): ``method``, ``budget``, ``budget_bytes``, ``fits``,
        ``bytes``, ``ratio`` (raw / bytes), ``config``, ``encode_s`` (includes
        the shared SVD's time), ``decode_s``, ``rmse``, ``rel_rmse``,
        ``max_abs``, ``ssim``, ``payload`` and ``btfc`` (the reconstruction's
        path).  A budget too small for a method gives ``fits=False`` and
        ``min_bytes``, the smallest file that method can write.
    """
    if isinstance(resampled, (str, os.PathLike)):
        resampled = open_btf(resampled)
    if resampled.kind != "resampled":
        raise ConfigError(f"baselines need a resampled BTF, got kind {resampled.kind!r}")
    os.makedirs(out_dir, exist_ok=True)
    budgets = _budgets(budgets)
    T = resampled.n_texels
    raw = raw_bytes(T, resampled.hdr)
    matrix = lowrank.TexelMatrix(resampled, drr=drr)
    t0 = time.perf_counter()
    # One factorization serves every budget and both methods: exact for small
    # BTFs; for large ones the largest rank any budget needs (FMF) or 256 (PCA).
    need = max([fmf.components_for_budget(b, T, scalar_size) for b in budgets.values()] + [1])
    exact_ok = T * lowrank.ROWS * 8 <= lowrank.GRAM_LIMIT
    fac = lowrank.factorize(matrix, None if exact_ok else max(need, 256 if "pca" in methods else 0),
                            progress=progress)
    svd_s = time.perf_counter() - t0
    rows = []
    for label, budget in budgets.items():
        for method in methods:
            ext = {"fmf": "fmf", "pca": "lpca"}[method]
            stem = os.path.join(os.fspath(out_dir), f"{prefix}{method}-{label}")
            row = {"method": method, "budget": label, "budget_bytes": budget, "raw_bytes": raw,
                   "svd_s": svd_s, "drr": drr}
            mod = fmf if method == "fmf" else pca
            try:
                enc = mod.encode(resampled, budget, path=f"{stem}.{ext}", scalar_size=scalar_size, drr=drr,
                                 factorization=fac, progress=progress)
            except ConfigError:
                row["fits"] = False
                row["min_bytes"] = (fmf.file_bytes(1, T, scalar_size) if method == "fmf"
                                    else pca.file_bytes(1, 0, T, scalar_size))
                rows.append(row)
                continue
            t1 = time.perf_counter()
            rec = mod.decode(enc.path, f"{stem}.btfc", progress=progress,
                             metadata={"of": resampled.path, "budget": budget})
            decode_s = time.perf_counter() - t1
            row.update(fits=True, bytes=enc.bytes, ratio=raw / enc.bytes, config=enc.config,
                       encode_s=enc.encode_s + svd_s, decode_s=decode_s, payload=enc.path, btfc=rec.path)
            row.update(btf_errors(resampled, rec, ssim=ssim, progress=progress))
            if not keep_payload:
                os.unlink(enc.path)
                row["payload"] = None
            rows.append(row)
    return rows


def table_columns(rows: list[dict]) -> dict:
    """The baseline columns of one material's Table 1 row, from :func:`run`'s rows.

    Call :func:`run` with ``budgets={"cr4": best_bytes, "hc": hc_bytes}`` (the
    best MLVQ scheme's C.R.4 size and its Huffman-coded size), optionally add
    ``row["mssim"]`` from renders of ``row["btfc"]``, then merge the result
    into the table row.

    Parameters
    ----------
    rows : list of dict
        As returned by :func:`run`.

    Returns
    -------
    dict
        One value per name in :data:`TABLE_COLUMNS`, e.g. ``fmf_cr4_ratio``,
        ``pca_hc_ssim``, ``fmf_hc_mssim``; ``None`` where the baseline did not
        fit the budget or the field was not measured.
    """
    out = dict.fromkeys(TABLE_COLUMNS)
    for r in rows:
        if r.get("method") not in METHODS or r.get("budget") not in TABLE_BUDGETS or not r.get("fits"):
            continue
        for f in TABLE_FIELDS:
            out[f"{r['method']}_{r['budget']}_{f}"] = r.get(f)
    return out
