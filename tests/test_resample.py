"""Resampling measured directions onto the 16 x 7 x 11 x 11 grid, against analytic BTFs.

* A BTF bilinear in the disk coordinates ``(theta / 90 deg) (cos phi, sin phi)``
  (azimuthal equidistant) of view and light is
  reproduced exactly (float32 weights: 1e-6) wherever view and light lie in
  the measured hull, and equals the function at the nearest hull-boundary
  point outside it (the clamp).  The hull of both UBO sets is the regular
  24-gon of the 75 deg ring, so inside/outside and the nearest boundary point
  have a closed form here, independent of the triangulation code.
* A smooth lobe (Phong exponent 4 plus a diffuse term) is reproduced with the
  error stated in docs/data.md (bounds here with a 10 % margin).
"""
from __future__ import annotations

import math
import os
import tracemalloc

import numpy as np
import pytest

from btfcore import parameterization as param
from btfcore.container import BTF, open_btf, save_btf
from btfcore.errors import BTFFormatError
from compressor.resample import DiskInterpolator, resample, resampling_matrix

RING = 75.0 / 90.0                           # radius of the outer measured ring in the equidistant disk
N_RING = 24                                  # its azimuths (UBO2003 and UBO2014 alike)


def _clamp_to_24gon(p, ring=RING):
    """Closed-form projection of disk points (..., 2) onto the regular 24-gon of the 75 deg ring.

    A point in the wedge between vertices k and k + 1 is nearest to that edge
    (perpendicular foot) or, beyond the edge's ends, to one of its two vertices.
    """
    step = 2 * math.pi / N_RING
    ang = np.arctan2(p[..., 1], p[..., 0])
    k = np.floor(ang / step)
    mid = (k + 0.5) * step                                   # centre angle of the edge's wedge
    n = np.stack([np.cos(mid), np.sin(mid)], -1)             # outward normal
    t = np.stack([-np.sin(mid), np.cos(mid)], -1)            # edge direction
    apothem, half = ring * math.cos(step / 2), ring * math.sin(step / 2)
    d = (p * n).sum(-1) - apothem                            # > 0 outside that edge
    inside = d <= 1e-12
    along = np.clip((p * t).sum(-1), -half, half)            # foot clamped to the edge's ends
    proj = apothem * n + along[..., None] * t
    return np.where(inside[..., None], p, proj), inside


def _eq(v):
    """Equidistant disk coordinates of unit vectors (..., 3), from their spherical angles."""
    theta = np.arccos(np.clip(v[..., 2], -1, 1))
    phi = np.arctan2(v[..., 1], v[..., 0])
    return np.stack([np.cos(phi), np.sin(phi)], -1) * (theta / (math.pi / 2))[..., None]


def _bilinear(v, l, k=(1.0, 0.3, -0.2, 0.5, 0.4, 0.1)):
    return (k[0] + k[1] * v[..., 0] + k[2] * v[..., 1]) * (k[3] + k[4] * l[..., 0] + k[5] * l[..., 1])


def _lobe(v, l, n=4):
    mirror = np.stack([-v[..., 0], -v[..., 1], v[..., 2]], -1)
    c = np.clip((mirror * l).sum(-1), 0, None)
    return (c ** n + 0.1) * np.clip(l[..., 2], 0, None)


@pytest.mark.parametrize("dset", ["ubo2003", "ubo2014"])
def test01_bilinear_exact_inside_and_clamped_outside(dset):
    d = param.direction_set(dset)
    m = resampling_matrix(d, d)
    assert m.shape == (param.N_GRID, len(d) ** 2)
    np.testing.assert_allclose(np.asarray(m.sum(axis=1)).ravel(), 1.0, atol=1e-6)   # weights sum to one
    assert np.diff(m.indptr).max() <= 9                                            # 3 x 3 samples
    assert m.data.min() >= 0
    measured = _bilinear(_eq(d)[:, None], _eq(d)[None, :])
    got = (m @ measured.ravel()).reshape(param.GRID_SHAPE)
    wi, wo = param.grid_directions()
    pv, in_v = _clamp_to_24gon(_eq(wi))
    pl, in_l = _clamp_to_24gon(_eq(wo))
    inside = in_v & in_l
    assert 0.3 < inside.mean() < 0.7                                  # both cases really occur
    np.testing.assert_allclose(got[inside], _bilinear(_eq(wi), _eq(wo))[inside], atol=1e-6)
    np.testing.assert_allclose(got, _bilinear(pv, pl), atol=1e-6)    # the clamp, everywhere


def test02_smooth_lobe_error_as_documented():
    d = param.direction_set("ubo2003")
    m = resampling_matrix(d, d)
    got = (m @ _lobe(d[:, None], d[None, :]).ravel()).reshape(param.GRID_SHAPE)
    wi, wo = param.grid_directions()
    exact = _lobe(wi, wo)
    inside = _clamp_to_24gon(_eq(wi))[1] & _clamp_to_24gon(_eq(wo))[1]
    e = (got - exact)[inside]
    rel_rms = math.sqrt((e ** 2).mean() / (exact[inside] ** 2).mean())
    rel_max = np.abs(e).max() / exact.max()
    # Measured 0.0536 and 0.0975 (docs/data.md); a worse interpolator fails here (the
    # orthographic sin-theta disk gave 0.0635 and 0.149).
    assert rel_rms < 0.059 and rel_max < 0.108, (rel_rms, rel_max)


def _measured_btf(h=2, w=3, dset="ubo2003", seed=0):
    """Each texel and channel gets its own bilinear function; returns the BTF and the coefficients."""
    d = param.direction_set(dset)
    k = np.random.default_rng(seed).uniform(0.1, 0.3, size=(h, w, 3, 6)) * [4, 1, 1, 6, 1, 1]  # positive everywhere
    v, l = _eq(d)[:, None], _eq(d)[None, :]
    data = np.empty((h, w, len(d), len(d), 3), np.float32)
    for y in range(h):
        for x in range(w):
            for c in range(3):
                data[y, x, ..., c] = _bilinear(v, l, k[y, x, c])
    t, p = param.local_to_spherical(*d.T)
    dirs = np.stack([t, p], -1)
    return BTF(data=data, kind="measured", hdr=False, views=dirs, lights=dirs, metadata={"material": "t"}), k


def test03_resample_streams_into_container(tmp_path):
    btf, k = _measured_btf()
    mem = resample(btf, dtype="float32", progress=False)
    out = resample(btf, tmp_path / "r.btfc", dtype="float16", progress=False, block_texels=2)  # 3 blocks
    assert out.kind == "resampled" and out.data.shape == (2, 3, *param.GRID_SHAPE, 3)
    assert isinstance(out.data, np.memmap) and out.data.dtype == np.float16
    assert out.metadata["resampling"] == "barycentric-equidistant-disk-3x3" and out.metadata["material"] == "t"
    wi, wo = param.grid_directions()
    pv, pl = _clamp_to_24gon(_eq(wi))[0], _clamp_to_24gon(_eq(wo))[0]
    for y in range(2):
        for x in range(3):
            for c in range(3):
                want = _bilinear(pv, pl, k[y, x, c])
                np.testing.assert_allclose(mem.data[y, x, ..., c], want, rtol=1e-5, atol=1e-6)
                np.testing.assert_allclose(out.data[y, x, ..., c], want, rtol=1e-3, atol=1e-4)  # half floats
    again = open_btf(tmp_path / "r.btfc")
    np.testing.assert_array_equal(again.data, out.data)
    # A resampled input passes through unchanged (converted to the asked dtype).
    copy = resample(again, tmp_path / "c.btfc", dtype="float16", progress=False)
    np.testing.assert_array_equal(copy.data, out.data)


def test04_memory_stays_at_one_block(tmp_path):
    btf, _ = _measured_btf(16, 16, seed=4)
    src = save_btf(tmp_path / "m.btfc", BTF(data=btf.data.astype(np.float16), kind="measured",
                                            views=btf.views, lights=btf.lights))
    whole_f64 = src.data.size * 8                           # 40 MB: what a naive copy would take
    tracemalloc.start()
    resample(src, tmp_path / "r.btfc", progress=False, block_texels=16)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert peak < whole_f64 / 3, (peak, whole_f64)


def test05_untriangulable_directions():
    with pytest.raises(BTFFormatError, match="at least 3 directions") as e:
        DiskInterpolator(np.zeros((2, 2)), "views", "some.btfc")
    assert "some.btfc" in str(e.value)
    line = np.stack([np.linspace(0, 0.5, 5), np.zeros(5)], -1)
    with pytest.raises(BTFFormatError, match="not on one line"):
        DiskInterpolator(line, "lights", "x")


# ------------------------------------------------------------------------ mlvq resample
def test06_cli_resample_container_fmf_and_folder(tmp_path, capsys):
    from compressor.cli import main
    from fmf_writer import write_fmf

    btf, k = _measured_btf(2, 2, seed=6)
    save_btf(tmp_path / "m.btfc", btf)
    assert main(["resample", str(tmp_path / "m.btfc"), "-o", str(tmp_path / "r.btfc"), "--no-progress",
                 "--dtype", "float32"]) == 0
    assert "wrote" in capsys.readouterr().out
    ref = resample(btf, dtype="float32", progress=False)
    np.testing.assert_array_equal(open_btf(tmp_path / "r.btfc").data, ref.data)
    # FMF input: decoded into a temporary measured container beside OUT, removed afterwards.
    write_fmf(tmp_path / "f.btf", btf.data.astype(np.float64), btf.views, btf.lights, nc=None, scalar_size=8)
    out = tmp_path / "sub" / "rf.btfc"
    assert main(["resample", str(tmp_path / "f.btf"), "-o", str(out), "--no-progress", "--dtype", "float32"]) == 0
    assert sorted(os.listdir(out.parent)) == ["rf.btfc"]
    np.testing.assert_allclose(open_btf(out).data, ref.data, rtol=1e-5, atol=1e-6)
    assert open_btf(out).metadata["format"] == "ubo2014-fmf"
    # Image folder: decoded into a temporary container (removed), or kept with --keep-measured.
    from PIL import Image

    folder = tmp_path / "imgs"
    folder.mkdir()
    rng = np.random.default_rng(6)
    for tv, pv in ((0, 0), (30, 0), (30, 120), (60, 240)):
        for tl, pl in ((0, 0), (15, 60), (45, 180), (75, 300)):
            Image.fromarray(rng.integers(0, 256, (2, 3, 3), dtype=np.uint8)).save(
                folder / f"tl{tl:03d}_pl{pl:03d}_tv{tv:03d}_pv{pv:03d}.png")
    from compressor.readers import read_btf

    want = resample(read_btf(folder, progress=False), dtype="float32", progress=False).data
    out = tmp_path / "img" / "ri.btfc"
    assert main(["resample", str(folder), "-o", str(out), "--no-progress", "--dtype", "float32"]) == 0
    assert sorted(os.listdir(out.parent)) == ["ri.btfc"]
    np.testing.assert_array_equal(open_btf(out).data, want)
    assert open_btf(out).metadata["resampled_from"] == str(folder)
    keep = tmp_path / "img" / "measured.btfc"
    assert main(["resample", str(folder), "-o", str(out), "--no-progress", "--keep-measured", str(keep)]) == 0
    assert open_btf(keep).data.shape == (2, 3, 4, 4, 3)
    # mlvq info on the resampled result.
    import json

    capsys.readouterr()
    assert main(["info", str(out), "--json", "--no-progress"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["kind"] == "resampled" and d["directions"] == {"grid": "hfm10-16x7x11x11", "samples_per_texel": 13552}
    assert d["values"]["max"] == pytest.approx(float(open_btf(out).data.max()))


def test07_cli_resample_bad_input_exits_2_without_traceback(tmp_path, capsys):
    from compressor.cli import main

    bad = tmp_path / "bad.btfc"
    bad.write_bytes(b"BTFC\x07\x00" + b"\0" * 40)
    assert main(["resample", str(bad), "-o", str(tmp_path / "r.btfc")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("mlvq: error: ") and str(bad) in err and "version" in err and "Traceback" not in err
    assert not (tmp_path / "r.btfc").exists()
    assert main(["resample", str(tmp_path / "missing.btf"), "-o", str(tmp_path / "r.btfc")]) == 2
    assert "No such file" in capsys.readouterr().err
    assert main(["resample", str(bad), "-o", str(tmp_path / "r.btfc"), "--block", "0"]) == 2


def test08_failed_resample_leaves_no_file(tmp_path):
    btf, _ = _measured_btf(3, 2, seed=8)
    btf.data[2, 1] = 1e6                                     # beyond float16 in the last block only
    with pytest.raises(BTFFormatError, match="at most 65504") as e:
        resample(btf, tmp_path / "r.btfc", dtype="float16", progress=False, block_texels=2)
    assert "values" in str(e.value)
    assert os.listdir(tmp_path) == []                        # no output, no temporary


def error_table(projection: str = "equidistant"):
    """Resampling error of analytic BTFs at the grid samples inside the measured hull (docs/data.md).

    ``projection="orthographic"`` swaps the resampler's disk for ``(sin theta cos phi,
    sin theta sin phi)``, the alternative docs/data.md compares against.
    """
    import compressor.resample as rs

    d = param.direction_set("ubo2003")
    wi, wo = param.grid_directions()
    if projection == "orthographic":
        saved, rs.disk = rs.disk, (lambda v: np.asarray(v, dtype=np.float64)[..., :2])
        ring, to_disk = math.sin(math.radians(75.0)), (lambda v: v[..., :2])
    else:
        saved, ring, to_disk = rs.disk, RING, _eq
    try:
        m = rs.resampling_matrix(d, d)
    finally:
        rs.disk = saved
    inside = _clamp_to_24gon(to_disk(wi), ring)[1] & _clamp_to_24gon(to_disk(wo), ring)[1]
    cases = [("bilinear in disk coordinates", lambda v, l: _bilinear(to_disk(v), to_disk(l))),
             ("diffuse: cos theta_l", lambda v, l: np.clip(l[..., 2], 0, None))]
    cases += [(f"Phong lobe n={n} + 0.1 diffuse", lambda v, l, n=n: _lobe(v, l, n)) for n in (1, 4, 16, 64)]
    print(f"{projection} disk; grid samples inside the hull: {inside.mean():.1%}")
    print(f"{'BTF':<32} {'rel. RMS':>9} {'max / peak':>11}")
    for name, f in cases:
        measured = np.broadcast_to(f(d[:, None], d[None, :]), (len(d), len(d)))
        got = (m @ measured.ravel()).reshape(param.GRID_SHAPE)
        exact = np.broadcast_to(f(wi, wo), got.shape)
        e = (got - exact)[inside]
        print(f"{name:<32} {math.sqrt((e ** 2).mean() / (exact[inside] ** 2).mean()):>9.4f} "
              f"{np.abs(e).max() / exact.max():>11.4f}")


def figure(path):
    """Plot the n = 4 lobe through the specular peak (u = 0): exact, interpolated, grid samples."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from btfcore.atomic import atomic_path
    from compressor.resample import disk

    d = param.direction_set("ubo2003")
    measured = _lobe(d[:, None], d[None, :])
    di = DiskInterpolator(disk(d))
    m = resampling_matrix(d, d)
    grid = (m @ measured.ravel()).reshape(param.GRID_SHAPE)
    alpha = np.radians(np.linspace(-90, 90, 361))
    fig, axes = plt.subplots(1, 4, figsize=(12, 2.8), sharey=True)
    for ax, k in zip(axes, (0, 2, 4, 6)):
        tv = param.THETA_V[k]
        wi, wo = param.angles_to_view_light(np.zeros_like(alpha), np.full_like(alpha, tv), alpha, np.zeros_like(alpha))
        wi, wo = np.stack(wi, -1), np.stack(wo, -1)
        vi, vw = di.weights(disk(wi))
        li, lw = di.weights(disk(wo))
        interp = sum(vw[:, a] * lw[:, b] * measured[vi[:, a], li[:, b]] for a in range(3) for b in range(3))
        deg = np.degrees(alpha)
        ax.plot(deg, _lobe(wi, wo), "k-", lw=1, label="exact")
        ax.plot(deg, interp, "C0-", lw=1, label="interpolated (3 x 3)")
        ax.plot(np.degrees(param.ALPHA), grid[0, k, :, 5], "C1o", ms=4, label="grid samples")
        ax.axvspan(75, 90, color="0.9")
        ax.axvspan(-90, -75, color="0.9")
        ax.set_title(f"theta_v = {np.degrees(tv):.0f} deg, u = 0", fontsize=9)
        ax.set_xlabel("alpha (deg)")
    axes[0].set_ylabel("B (Phong n=4 + 0.1) cos")
    axes[0].legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=80)
    plt.close(fig)


if __name__ == "__main__":
    import sys

    if len(sys.argv) > 2 and sys.argv[1] == "--figure":
        figure(sys.argv[2])
    elif len(sys.argv) > 1 and sys.argv[1] == "--orthographic":
        error_table("orthographic")
    else:
        error_table()
