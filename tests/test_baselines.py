"""Baselines at equal bytes (compressor.baselines): FMF truncated SVD and local PCA.

Independent expectations: numpy's own SVD of the dense texel matrix (Eckart-Young
optimum for FMF, centred SVD for global PCA), synthetic BTFs of known rank or of
known cluster structure, and exact byte counts from the documented layouts.

Float16 tolerance: every stored factor carries a relative rounding error of at
most 2**-11 (about 4.9e-4); a reconstruction sums ``nc`` such products, so its
error relative to the data's largest value stays below ``4 * 2**-11`` for the
well-conditioned synthetic BTFs used here (measured: about 1e-4).  Float32
storage must then be ~1000 times closer.
"""
from __future__ import annotations

import os

import numpy as np
import pytest

from btfcore.container import BTF, container_shape, open_btf
from btfcore.errors import BTFFormatError, ConfigError
from compressor import baselines
from compressor.baselines import fmf, lowrank, payload, pca

F16_REL = 4 * 2.0 ** -11
F32_REL = 1e-6
ROWS = lowrank.ROWS


def _low_rank_btf(h=4, w=4, rank=3, seed=0, hdr=False, dtype=np.float32) -> BTF:
    """A non-negative resampled BTF whose texel matrix has exactly ``rank``."""
    rng = np.random.default_rng(seed)
    shape = container_shape("resampled", h, w)
    basis = rng.random((rank,) + shape[2:]) + 0.05
    coef = rng.random((h, w, rank)) + 0.1
    data = np.einsum("hwk,k...->hw...", coef, basis)
    if hdr:
        data = data * np.exp(rng.normal(0, 2, shape[2:]))[None, None]
    return BTF(data=data.astype(dtype), kind="resampled", hdr=hdr)


def _noisy_btf(h=4, w=4, seed=1) -> BTF:
    """Full-rank data with a decaying spectrum (so every component matters a little)."""
    rng = np.random.default_rng(seed)
    shape = container_shape("resampled", h, w)
    T = h * w
    basis = rng.random((T, ROWS))
    coef = rng.random((T, T)) * (0.6 ** np.arange(T))[None, :]
    x = np.abs(coef @ basis)
    return BTF(data=x.reshape(shape).astype(np.float32), kind="resampled")


def _flat(btf) -> np.ndarray:
    return np.asarray(btf.data, dtype=np.float64).reshape(btf.n_texels, ROWS)


# --------------------------------------------------------------------------- FMF
@pytest.mark.parametrize("scalar_size,tol", [(2, F16_REL), (4, F32_REL)])
def test01_fmf_full_rank_reconstructs(tmp_path, scalar_size, tol):
    src = _noisy_btf()
    T = src.n_texels
    enc = fmf.encode(src, n_components=T, path=tmp_path / "a.fmf", scalar_size=scalar_size, progress=False)
    assert enc.bytes == os.path.getsize(tmp_path / "a.fmf") == fmf.file_bytes(T, T, scalar_size)
    rec = fmf.decode(enc.path, tmp_path / "a.btfc", progress=False)
    x = _flat(src)
    err = np.abs(_flat(rec) - x).max() / x.max()
    assert err < tol, err


def test02_fmf_truncation_is_the_eckart_young_optimum(tmp_path):
    """The truncated FMF equals numpy's rank-nc SVD truncation (float32 storage)."""
    src = _noisy_btf()
    x = _flat(src)
    u, s, vt = np.linalg.svd(x, full_matrices=False)
    for nc in (1, 3, 7):
        enc = fmf.encode(src, n_components=nc, path=tmp_path / f"{nc}.fmf", scalar_size=4, progress=False)
        rec = _flat(fmf.decode(enc.path, tmp_path / f"{nc}.btfc", progress=False))
        ref = np.maximum((u[:, :nc] * s[:nc]) @ vt[:nc], 0.0)   # the decoder clamps radiance at zero
        assert np.abs(rec - ref).max() < 1e-5 * x.max(), nc


def test03_fmf_hdr_drr_full_rank(tmp_path):
    """Bonn's dynamic-range reduction: factor log(v + 1e-5), decode exp(.) - 1e-5."""
    src = _low_rank_btf(rank=2, hdr=True)
    T = src.n_texels
    enc = fmf.encode(src, n_components=T, path=tmp_path / "h.fmf", drr=True, scalar_size=4, progress=False)
    rec = _flat(fmf.decode(enc.path, tmp_path / "h.btfc", progress=False))
    x = _flat(src)
    assert np.abs(rec - x).max() / x.max() < 1e-4
    hd, *_ = fmf.read(enc.path)
    assert hd.drr and hd.hdr


def test04_budget_respected_and_quality_monotone(tmp_path):
    src = _noisy_btf()
    T = src.n_texels
    budgets = [fmf.file_bytes(n, T) + extra for n, extra in ((1, 0), (2, 999), (4, 5), (8, 0), (12, 77))]
    rows = baselines.run(src, budgets, tmp_path, ssim=False, progress=False)
    for method in baselines.METHODS:
        mine = [r for r in rows if r["method"] == method]
        assert [r["budget_bytes"] for r in mine] == budgets
        for r in mine:
            assert r["fits"]
            assert r["bytes"] <= r["budget_bytes"]
            assert os.path.getsize(r["payload"]) == r["bytes"]
            assert r["ratio"] == pytest.approx(r["raw_bytes"] / r["bytes"])
        errs = [r["rmse"] for r in mine]
        # SVD truncation is optimal for each rank; local PCA keeps its best (k, c) per budget.
        # 1e-3 relative slack covers the float16 rounding of two neighbouring fits.
        assert all(b <= a * (1 + 1e-3) for a, b in zip(errs, errs[1:])), (method, errs)
        assert errs[-1] < errs[0] / 10, (method, errs)
    fm = [r for r in rows if r["method"] == "fmf"]
    # FMF takes the largest component count that fits, so a budget a byte short drops one component.
    assert [r["config"]["n_components"] for r in fm] == [1, 2, 4, 8, 12]


def test05_budget_too_small(tmp_path):
    src = _low_rank_btf()
    with pytest.raises(ConfigError, match="cannot hold one FMF component"):
        fmf.encode(src, fmf.file_bytes(1, src.n_texels) - 1, path=tmp_path / "x.fmf", progress=False)
    with pytest.raises(ConfigError, match="mean"):
        pca.encode(src, 100, path=tmp_path / "x.lpca", progress=False)
    rows = baselines.run(src, {"tiny": 100}, tmp_path, ssim=False, progress=False)
    assert [r["fits"] for r in rows] == [False, False]
    assert rows[0]["min_bytes"] == fmf.file_bytes(1, src.n_texels)
    assert not any(p.suffix in (".fmf", ".lpca") for p in tmp_path.iterdir())


# --------------------------------------------------------------------------- PCA
def test06_global_pca_matches_numpy_reference(tmp_path):
    """k = 1: mean + top-c principal components of the centred texel matrix (numpy SVD)."""
    src = _noisy_btf()
    x = _flat(src)
    mu = x.mean(axis=0)
    _, _, vt = np.linalg.svd(x - mu, full_matrices=False)
    for c in (1, 4):
        enc = pca.encode(src, k=1, c=c, path=tmp_path / f"{c}.lpca", scalar_size=4, progress=False)
        rec = _flat(pca.decode(enc.path, tmp_path / f"{c}.btfc", progress=False))
        p = vt[:c]
        ref = np.maximum(mu + (x - mu) @ p.T @ p, 0.0)
        assert np.abs(rec - ref).max() < 1e-5 * x.max(), c


def test07_local_pca_recovers_clustered_rank_k(tmp_path):
    """Two clusters, each an affine rank-2 subspace: k = 2, c = 2 reconstructs them (float16)."""
    rng = np.random.default_rng(5)
    h, w, c = 4, 8, 2
    T = h * w
    labels = np.repeat([0, 1], T // 2)
    rng.shuffle(labels)
    means = rng.random((2, ROWS)) + 0.5
    bases = rng.uniform(-0.1, 0.1, (2, c, ROWS))
    coef = rng.uniform(-1, 1, (T, c))
    x = means[labels] + np.einsum("tc,tcr->tr", coef, bases[labels])
    assert x.min() > 0
    src = BTF(data=x.reshape(container_shape("resampled", h, w)).astype(np.float32), kind="resampled")
    # A single global PCA at the same c cannot: the data span rank 2 * (c + 1) - 1 = 5 around the mean.
    enc = pca.encode(src, k=2, c=c, path=tmp_path / "k2.lpca", progress=False)
    rec = _flat(pca.decode(enc.path, tmp_path / "k2.btfc", progress=False))
    assert np.abs(rec - x).max() / x.max() < F16_REL
    _, _, _, _, got = pca.read(enc.path)
    # the clusters are found up to a permutation of their numbers
    assert np.array_equal(got, labels) or np.array_equal(got, 1 - labels)
    enc1 = pca.encode(src, k=1, c=c, path=tmp_path / "k1.lpca", progress=False)
    rec1 = _flat(pca.decode(enc1.path, tmp_path / "k1.btfc", progress=False))
    assert np.abs(rec1 - x).max() / x.max() > 10 * F16_REL


def test08_pca_budget_picks_fitting_config(tmp_path):
    src = _noisy_btf(h=4, w=8)
    T = src.n_texels
    budget = pca.file_bytes(2, 3, T) + 10
    enc = pca.encode(src, budget, path=tmp_path / "b.lpca", progress=False)
    assert enc.bytes <= budget
    assert enc.bytes == pca.file_bytes(enc.k, enc.c, T)
    # every tried (k, c) is the largest c that fits for its k
    for k, c in enc.config["configs_tried"]:
        assert pca.file_bytes(k, c, T) <= budget < pca.file_bytes(k, c + 1, T)


# ----------------------------------------------------------------------- payload
def test09_label_packing_roundtrip():
    rng = np.random.default_rng(2)
    for bits in (0, 1, 3, 6, 7):
        n = 37
        lab = rng.integers(0, 1 << bits, n) if bits else np.zeros(n, dtype=np.int64)
        raw = payload.pack_labels(lab, bits)
        assert len(raw) == (n * bits + 7) // 8
        assert np.array_equal(payload.unpack_labels(raw, n, bits), lab)


def test10_payload_roundtrip_byte_exact(tmp_path):
    """The file is exactly header + arrays in the documented order, little-endian float16."""
    src = _low_rank_btf(h=2, w=3)
    enc = fmf.encode(src, n_components=2, path=tmp_path / "p.fmf", progress=False)
    hd, s, u, sv = fmf.read(enc.path)
    raw = open(enc.path, "rb").read()
    assert raw[:4] == b"FMFG"
    assert payload.HEADER.unpack(raw[:32])[4:9] == (2, 3, 2, 0, ROWS)
    vals = np.frombuffer(raw[32:], dtype="<f2")
    assert np.array_equal(vals, np.concatenate([np.ravel(s), np.ravel(u), np.ravel(sv)]))
    assert (hd.height, hd.width, hd.a, hd.rows, hd.scalar_size) == (2, 3, 2, ROWS, 2)
    # rewriting what was read gives the same bytes
    payload.write(tmp_path / "q.fmf", hd, [s, u, sv])
    assert open(tmp_path / "q.fmf", "rb").read() == raw


def test11_payload_unit_keeps_hdr_in_float16(tmp_path):
    src = _low_rank_btf(rank=2)
    big = BTF(data=(np.asarray(src.data) * 1e4).astype(np.float32), kind="resampled", hdr=True)
    enc = fmf.encode(big, n_components=2, path=tmp_path / "u.fmf", progress=False)
    hd, s, u, sv = fmf.read(enc.path)
    assert hd.unit > 1 and np.isfinite(np.asarray(sv, dtype=np.float64)).all()
    rec = _flat(fmf.decode(enc.path, tmp_path / "u.btfc", progress=False))
    x = _flat(big)
    assert np.abs(rec - x).max() / x.max() < F16_REL


@pytest.mark.parametrize("damage", ["truncate", "magic", "version", "size"])
def test12_bad_payload_names_file_and_field(tmp_path, damage):
    src = _low_rank_btf(h=2, w=2)
    enc = pca.encode(src, k=2, c=1, path=tmp_path / "d.lpca", progress=False)
    raw = bytearray(open(enc.path, "rb").read())
    field = {"truncate": "file size", "magic": "magic", "version": "version", "size": "file size"}[damage]
    if damage == "truncate":
        raw = raw[:20]
    elif damage == "magic":
        raw[:4] = b"NOPE"
    elif damage == "version":
        raw[4] = 9
    else:
        raw[16] = 3  # three clusters claimed, two stored
    bad = tmp_path / "bad.lpca"
    bad.write_bytes(bytes(raw))
    with pytest.raises(BTFFormatError) as e:
        pca.read(bad)
    assert str(bad) in str(e.value) and field in str(e.value)


def test13_out_of_range_label_rejected(tmp_path):
    src = _low_rank_btf(h=2, w=2)
    enc = pca.encode(src, k=3, c=1, path=tmp_path / "l.lpca", progress=False)
    raw = bytearray(open(enc.path, "rb").read())
    raw[-1] = 0xFF  # 4 labels x 2 bits: the last byte holds them all -> label 3 >= k
    (tmp_path / "l2.lpca").write_bytes(bytes(raw))
    with pytest.raises(BTFFormatError, match="labels"):
        pca.read(tmp_path / "l2.lpca")


# ------------------------------------------------------------------ decoded .btfc
@pytest.mark.parametrize("method", ["fmf", "pca"])
def test14_decoded_btfc_matches_in_memory_reconstruction(tmp_path, method):
    src = _noisy_btf(h=2, w=4)
    if method == "fmf":
        enc = fmf.encode(src, n_components=3, path=tmp_path / "m.fmf", progress=False)
        hd, s, u, sv = fmf.read(enc.path)
        mem = np.asarray(sv, np.float64) @ np.asarray(u, np.float64).T * hd.unit
        rec = fmf.decode(enc.path, tmp_path / "m.btfc", progress=False, block=3)
    else:
        enc = pca.encode(src, k=2, c=2, path=tmp_path / "m.lpca", progress=False)
        hd, means, bases, coef, lab = pca.read(enc.path)
        m64, b64, c64 = (np.asarray(a, np.float64) for a in (means, bases, coef))
        mem = (m64[lab] + np.einsum("trc,tc->tr", b64[lab], c64)) * hd.unit
        rec = pca.decode(enc.path, tmp_path / "m.btfc", progress=False, block=3)
    mem = np.maximum(mem, 0.0)
    again = open_btf(tmp_path / "m.btfc")
    assert again.kind == "resampled" and again.data.shape == src.data.shape
    assert again.data.dtype == np.float32
    assert again.metadata["baseline"] in ("fmf", "local-pca")
    assert np.allclose(_flat(again), mem, rtol=1e-5, atol=1e-6 * mem.max())
    assert np.array_equal(np.asarray(rec.data), np.asarray(again.data))


def test15_run_rows_and_table_columns(tmp_path):
    src = _noisy_btf()
    T = src.n_texels
    b_cr4, b_hc = fmf.file_bytes(3, T), fmf.file_bytes(2, T)
    rows = baselines.run(src, {"cr4": b_cr4, "hc": b_hc}, tmp_path, prefix="mat-", progress=False)
    assert {(r["method"], r["budget"]) for r in rows} == {(m, b) for m in ("fmf", "pca") for b in ("cr4", "hc")}
    for r in rows:
        assert os.path.basename(r["btfc"]) == f"mat-{r['method']}-{r['budget']}.btfc"
        assert 0 < r["ssim"] <= 1 and r["rmse"] >= 0 and r["encode_s"] > 0 and r["decode_s"] > 0
        assert open_btf(r["btfc"]).data.shape == src.data.shape
    cols = baselines.table_columns(rows)
    assert set(cols) == set(baselines.TABLE_COLUMNS)
    fm = {r["budget"]: r for r in rows if r["method"] == "fmf"}
    assert cols["fmf_cr4_ratio"] == pytest.approx(fm["cr4"]["ratio"])
    assert cols["fmf_hc_ssim"] == pytest.approx(fm["hc"]["ssim"])
    assert cols["fmf_cr4_mssim"] is None            # no renders yet: evaluate fills "mssim" in
    fm["cr4"]["mssim"] = 0.9
    assert baselines.table_columns(rows)["fmf_cr4_mssim"] == 0.9


def test16_run_refuses_measured(tmp_path):
    m = BTF(data=np.zeros((1, 1, 2, 2, 3), np.float32), kind="measured", views=np.zeros((2, 2)),
            lights=np.zeros((2, 2)))
    with pytest.raises(ConfigError, match="resampled"):
        baselines.run(m, [10_000], tmp_path, progress=False)


# ------------------------------------------------------------------ rate-quality
def test17_rate_quality_sweep_and_figure(tmp_path):
    from PIL import Image

    from compressor.baselines import rate_quality as rq

    src = _noisy_btf()
    T = src.n_texels
    for n in (16, 256, 65536):
        ncs = rq.default_components(n)
        assert ncs == sorted(set(ncs)) and ncs[0] == 1
        raw = baselines.raw_bytes(n, False)
        # the last count is the largest with ratio >= 2 (or 1 when even that is below 2)
        assert fmf.file_bytes(ncs[-1], n) * 2 <= raw or ncs == [1]
        assert fmf.file_bytes(ncs[-1] + 1, n) * 2 > raw
    png = tmp_path / "img" / "rate_quality_noisy.png"
    pts = rq.rate_quality(src, png, material="noisy", components=[1, 3, 8], mlvq=False, progress=False)
    assert {p["series"] for p in pts} == {"FMF", "PCA"}
    assert all(p["material"] == "noisy" for p in pts)
    for series in ("FMF", "PCA"):
        mine = sorted((p for p in pts if p["series"] == series), key=lambda p: -p["ratio"])
        assert len(mine) == 3
        # more bytes (lower ratio) never loses quality
        assert all(b["rmse"] <= a["rmse"] * (1 + 1e-3) for a, b in zip(mine, mine[1:]))
        for p, nc in zip(mine, (1, 3, 8)):
            assert p["bytes"] <= fmf.file_bytes(nc, T)
            assert p["ratio"] == pytest.approx(baselines.raw_bytes(T, False) / p["bytes"])
    im = Image.open(png)
    assert im.format == "PNG" and im.size == (540, 360)
    assert os.path.getsize(png) < 300_000
    assert [p.name for p in png.parent.iterdir()] == [png.name]     # atomic: no temporary left


def test18_rate_quality_refuses_measured(tmp_path):
    from compressor.baselines import rate_quality as rq

    m = BTF(data=np.zeros((1, 1, 2, 2, 3), np.float32), kind="measured", views=np.zeros((2, 2)),
            lights=np.zeros((2, 2)))
    with pytest.raises(ConfigError, match="resampled"):
        rq.rate_quality(m, tmp_path / "x.png", material="m", mlvq=False, progress=False)


def test19_rate_quality_command(tmp_path, capsys):
    from compressor.baselines import rate_quality as rq
    from btfcore.container import save_btf

    src = save_btf(tmp_path / "s.btfc", _low_rank_btf(h=2, w=4, rank=2))
    png, js = tmp_path / "rq.png", tmp_path / "rq.json"
    assert rq.main(["--input", str(src.path), "--material", "lr", "-o", str(png), "--json", str(js),
                    "--components", "1", "2", "--no-mlvq"]) == 0
    import json

    pts = json.loads(js.read_text())
    assert len(pts) == 4 and png.exists()
    # rank-2 data: two FMF components reconstruct it to float16 precision
    two = [p for p in pts if p["series"] == "FMF" and p["config"]["n_components"] == 2][0]
    assert two["rel_rmse"] < F16_REL and two["ssim"] > 0.999
    bad = tmp_path / "bad.btfc"
    bad.write_bytes(b"BTFC" + b"\0" * 4)
    assert rq.main(["--input", str(bad), "--no-mlvq", "-o", str(tmp_path / "x.png")]) == 2
    err = capsys.readouterr().err
    assert str(bad) in err and "error" in err and "Traceback" not in err


# ------------------------------------------------------------------ btf plugin
@pytest.mark.parametrize("method", ["fmf", "pca"])
def test20_btf_plugin_renders_decoded_baseline(variant, tmp_path, method):
    """The decoded .btfc goes through the plugin's uncompressed path: eval at grid points = the tensor."""
    import mitsuba as mi

    import mitsuba_btf  # noqa: F401  (registers btf)
    from mitsuba_btf import batch
    from btfcore import parameterization as param

    src = _noisy_btf(h=2, w=3)
    mod = fmf if method == "fmf" else pca
    kw = {"n_components": 2} if method == "fmf" else {"k": 2, "c": 1}
    enc = mod.encode(src, path=tmp_path / "b.pay", progress=False, **kw)
    rec = mod.decode(enc.path, tmp_path / "b.btfc", progress=False)
    b = mi.load_dict({"type": "btf", "filename": str(rec.path)})
    wi, wo = (a.reshape(-1, 3) for a in param.grid_directions())
    ok = np.flatnonzero((wi[:, 2] > 1e-3) & (wi[:, 2] < 1 - 1e-6) & (wo[:, 2] > 1e-3))
    rng = np.random.default_rng(4)
    flat = rng.choice(ok, 24, replace=False)
    tex = rng.integers(0, rec.n_texels, 24)
    want = np.asarray(rec.data, np.float64).reshape(rec.n_texels, -1, 3)[tex, flat]
    got = batch.eval_batch(b, batch.texel_centres(tex, rec.height, rec.width), wi[flat], wo[flat])
    np.testing.assert_allclose(got, want, rtol=2e-5, atol=1e-6)
    assert np.abs(want).max() > 0


def test21_rate_quality_with_mlvq(tmp_path):
    """MLVQ beside the baselines on a tiny analytic material (4 texels: fast in numpy)."""
    from compressor.baselines import analytic
    from compressor.baselines import rate_quality as rq

    src = analytic.tiles(2, noise=0.0)
    assert np.asarray(src.data).min() >= 0 and src.kind == "resampled"
    pts = rq.rate_quality(src, tmp_path / "rq.png", material="t2", qualities=(0.9,), schemes=(2, 4),
                          backend="numpy", components=[1], progress=False)
    series = {p["series"] for p in pts}
    assert series == {"FMF", "PCA", "MLVQ 2D", "MLVQ 4D", "MLVQ+HC"}
    raw = baselines.raw_bytes(src.n_texels, src.hdr)
    cr4 = {p["scheme"]: p for p in pts if p["series"].startswith("MLVQ ")}
    (hc,) = [p for p in pts if p["series"] == "MLVQ+HC"]
    for p in list(cr4.values()) + [hc]:
        assert p["ratio"] == pytest.approx(raw / p["bytes"])
        assert p["encode_s"] > 0 and p["decode_s"] > 0
    # HC never stores more than C.R.4; the HC point is one scheme's file, with that file's quality
    assert hc["bytes"] <= cr4[hc["scheme"]]["bytes"]
    assert hc["ssim"] == cr4[hc["scheme"]]["ssim"]
    # the encoder keeps every texel within its SSIM threshold (0.9); the per-channel score stays near it
    assert all(p["ssim"] > 0.85 for p in cr4.values())
