"""Rendered materials (`mlvq synth`): closed forms, rectification, tiling, shadows, determinism.

Everything renders a handful of texels with a few samples at a reduced
direction subset (``views=`` / ``lights=``), so the whole file runs in seconds.
"""
from __future__ import annotations

import hashlib
import math

import numpy as np
import pytest

from btfcore.llvm import configure as _wire_llvm  # noqa: E402
_wire_llvm()  # Dr.Jit's libLLVM before anything imports drjit
from btfcore import parameterization as param
from compressor.cli import main as mlvq
from btfcore.container import open_btf
from compressor.synth.geometry import Window, grid, normals, periodic_noise
from compressor.synth.materials import MATERIALS, flat, get_material, periodic
from compressor.synth.capture import render, render_to_file

D = param.direction_set("ubo2003")
TH, PH = param.UBO2003_THETA_DEG, param.UBO2003_PHI_DEG


def idx(theta, phi):
    """Index of a UBO2003 direction given in UBO degrees."""
    hit = np.flatnonzero((TH == theta) & (np.isclose(PH, phi)))
    assert len(hit) == 1, (theta, phi)
    return int(hit[0])


VIEWS = D[[idx(0, 0), idx(45, 40), idx(75, 0), idx(75, 105)]]
LIGHTS = D[[idx(0, 0), idx(30, 60), idx(60, 180), idx(75, 195)]]


def sha(path):
    with open(path, "rb") as f:
        return hashlib.sha256(f.read()).hexdigest()


# ----------------------------------------------------------------- closed forms
def test01_flat_diffuse_closed_form():
    """A flat Lambertian of albedo a: a cos(theta_l) / pi at every texel and every view."""
    a = np.array([0.2, 0.5, 0.8])
    v = render(flat(a), texels=4, spp=2, views=VIEWS, lights=LIGHTS, progress=False)
    want = a[None, :] * LIGHTS[:, 2:3] / math.pi  # (lights, 3)
    # No noise: the plane is uniform and a bounce from it never hits anything.
    np.testing.assert_allclose(v, np.broadcast_to(want, v.shape), rtol=2e-5, atol=1e-7)


def _pattern_material(texels):
    """Flat plane with albedo varying smoothly in u (red) and v (green), one period per crop."""
    x, y = grid(64)
    a = np.stack([0.5 + 0.3 * np.sin(2 * np.pi * x), 0.5 + 0.3 * np.cos(2 * np.pi * y), np.full_like(x, 0.4)], -1)
    return periodic(np.zeros((64, 64)), texels, colour=a, spp=16)


def test02_rectified_views_see_the_same_point():
    """Texel (y, x) is the same surface point in every view: a flat textured plane
    gives the texel's mean albedo (closed form) x cos / pi, whatever the view."""
    n = 4
    v = render(_pattern_material(n), texels=n, spp=16, views=VIEWS, lights=LIGHTS[:1], progress=False)
    x0 = np.arange(n) / n
    x1 = x0 + 1 / n
    # Mean of 0.5 + 0.3 sin(2 pi x) and 0.5 + 0.3 cos(2 pi y) over a texel.
    mean_sin = 0.5 + 0.3 * (np.cos(2 * np.pi * x0) - np.cos(2 * np.pi * x1)) / (2 * np.pi / n)
    mean_cos = 0.5 + 0.3 * (np.sin(2 * np.pi * x1) - np.sin(2 * np.pi * x0)) / (2 * np.pi / n)
    red = np.broadcast_to(mean_sin[None, :], (n, n)) / math.pi     # varies along columns (u = x)
    green = np.broadcast_to(mean_cos[:, None], (n, n)) / math.pi   # varies along rows (v = y)
    for k in range(len(VIEWS)):
        # 16 stratified samples per texel: about 0.5 % noise; 2 % is a 4-sigma bound.
        np.testing.assert_allclose(v[:, :, k, 0, 0], red, rtol=0.02, err_msg=f"view {k}")
        np.testing.assert_allclose(v[:, :, k, 0, 1], green, rtol=0.02, err_msg=f"view {k}")


# ------------------------------------------------------------------ geometry
def _bumps(n=32, amp=0.08, shift=0, noise=0.3):
    x, y = grid(n)
    h = amp * (np.cos(2 * np.pi * x) + 0.5 * np.sin(4 * np.pi * y)) + noise * amp * periodic_noise(n, 0.15, 5)
    return np.roll(h, shift, axis=(0, 1))


def test03_tiles_join_without_edge():
    """A crop of a whole period of a periodic surface is surrounded by its own continuation:
    shifting the height field by half a tile shifts the BTF by half its texels.  Missing
    geometry around the crop would blacken oblique views at the edge texels, which the
    half-tile shift moves to the centre.  Tolerance: the difference between two seeds of
    the same render (pure noise), times 3."""
    n, spp = 8, 8
    kw = dict(texels=n, spp=spp, views=VIEWS, lights=LIGHTS, progress=False)
    base = render(periodic(_bumps(), n), seed=1, **kw)
    base2 = render(periodic(_bumps(), n), seed=2, **kw)
    moved = render(periodic(_bumps(shift=16), n), seed=1, **kw)
    rolled = np.roll(moved, -n // 2, axis=(0, 1))
    noise = np.sqrt(np.mean((base - base2) ** 2))
    err = np.sqrt(np.mean((base - rolled) ** 2))
    assert noise > 0
    assert err < 3 * noise, (err, noise)
    # Edge texels at the most oblique views are as bright as the interior ones.
    oblique = base[:, :, 2:]
    assert oblique[[0, -1]].mean() > 0.6 * oblique[2:-2].mean()


def test04_bumps_cast_shadows_at_grazing_light():
    """Under a 75 deg light a bumpy Lambertian is darker than the flat closed form,
    although without shadows it would be brighter (its slopes facing the light
    catch more); at normal light (no cast shadows) it matches the unshadowed
    integral within the inter-reflection it adds."""
    a = 0.3
    res = 64
    h = _bumps(res, amp=0.12, noise=0.0)  # slopes up to 37 deg; the light is 15 deg above the plane
    vl = [D[idx(0, 0)]]
    lights = D[[idx(0, 0), idx(75, 0)]]
    v = render(periodic(h, 4, (a, a, a)), texels=4, spp=16, views=vl, lights=lights, progress=False)
    mean = v[..., 0].mean(axis=(0, 1))[0]  # per light, red channel
    # Unshadowed direct light from the same height field, averaged over the tile (numpy).
    nrm = normals(h).reshape(-1, 3)
    unshadowed = a / math.pi * np.maximum(nrm @ lights.T, 0.0).mean(axis=0)
    flat_cf = a / math.pi * lights[:, 2]
    # Measured here: unshadowed 1.16 x flat, rendered 0.84 x flat.
    assert unshadowed[1] > 1.1 * flat_cf[1]
    assert mean[1] < 0.9 * flat_cf[1], (mean[1], flat_cf[1])
    # Overhead light: no cast shadows; one bounce adds about 6 % at albedo 0.3
    # (the direct term alone, at albedo 0.05, is within 1 % of the numpy integral).
    assert unshadowed[0] * 0.99 < mean[0] < unshadowed[0] * 1.10, (mean[0], unshadowed[0])


def test05_interreflection_brightens_a_white_trench():
    """One indirect bounce: a white relief gets more light than its direct term alone,
    a black one does not (same geometry, albedo 0.95 vs 0.05, ratio of values per albedo)."""
    x, y = grid(32)
    h = 0.25 * np.abs(np.sin(2 * np.pi * x))  # two steep V-shaped grooves along y (slopes up to 57 deg)
    kw = dict(texels=4, spp=16, views=[D[idx(0, 0)]], lights=[D[idx(30, 0)]], progress=False)
    white = render(periodic(h, 4, (0.95,) * 3), **kw)[..., 0].mean() / 0.95
    black = render(periodic(h, 4, (0.05,) * 3), **kw)[..., 0].mean() / 0.05
    assert white > 1.03 * black, (white, black)


# ------------------------------------------------------------ output and flags
def test06_deterministic_bytes(tmp_path):
    """Same seed, identical file; another seed differs (Monte Carlo noise only)."""
    kw = dict(texels=4, spp=2, views=VIEWS[:2], lights=LIGHTS[:3], progress=False)
    a = render_to_file(tmp_path / "a.btfc", "wool", seed=3, **kw)
    b = render_to_file(tmp_path / "b.btfc", "wool", seed=3, **kw)
    c = render_to_file(tmp_path / "c.btfc", "wool", seed=4, **kw)
    assert sha(a.path) == sha(b.path)
    assert not np.array_equal(np.asarray(a.data), np.asarray(c.data))
    assert a.kind == "measured" and a.data.shape == (4, 4, 2, 3, 3)
    assert a.metadata["material"] == "wool" and a.metadata["seed"] == 3 and a.metadata["spp"] == 2
    np.testing.assert_allclose(a.view_vectors(), VIEWS[:2], atol=1e-6)
    np.testing.assert_allclose(a.light_vectors(), LIGHTS[:3], atol=1e-6)


def test07_hdr_flag_and_ldr_clamp(tmp_path):
    """metal is HDR (float32, values above 1 in the highlight); LDR materials stay in [0, 1]."""
    spec = dict(texels=4, spp=2, views=[D[idx(0, 0)]], lights=[D[idx(0, 0)], D[idx(15, 0)]], progress=False)
    m = render_to_file(tmp_path / "m.btfc", "metal", **spec)
    assert get_material("metal").hdr and m.hdr and m.data.dtype == np.float32
    assert float(np.max(m.data)) > 1.0
    w = render_to_file(tmp_path / "w.btfc", "tiles", **spec)
    assert not w.hdr and w.data.dtype == np.float16
    assert 0.0 <= float(np.min(w.data)) and float(np.max(w.data)) <= 1.0


@pytest.mark.parametrize("name", MATERIALS)
def test08_every_material_renders(name):
    """Each named material renders finite, non-negative, non-constant values."""
    v = render(name, texels=4, spp=1, views=VIEWS[:2], lights=LIGHTS[:2], progress=False, detail=2)
    assert np.all(np.isfinite(v)) and v.min() >= 0
    assert v[:, :, 0, 0].std() > 0 and v.max() > 0


def test09_scalar_variant_agrees_with_llvm():
    """The scalar fallback traces the same physics with the same random numbers."""
    import mitsuba as mi

    if "llvm_ad_rgb" not in mi.variants():
        pytest.skip("llvm_ad_rgb not available")
    kw = dict(texels=2, spp=1, views=VIEWS[1:3], lights=LIGHTS[1:3], progress=False)
    mat = periodic(_bumps(16), 2)
    a = render(mat, variant="llvm_ad_rgb", visibility="exact", **kw)
    b = render(mat, variant="scalar_rgb", **kw)
    mi.set_variant("llvm_ad_rgb")
    np.testing.assert_allclose(a, b, rtol=1e-3, atol=1e-5)


# ------------------------------------------------------------------------ CLI
def test10_cli_writes_a_container(tmp_path, capsys):
    out = tmp_path / "f.btfc"
    assert mlvq(["synth", "fabric", "-o", str(out), "--texels", "2", "--spp", "1", "--seed", "5",
                 "--no-progress", "--directions", "8"]) == 0
    b = open_btf(out)
    assert b.data.shape == (2, 2, 8, 8, 3) and b.metadata["material"] == "fabric" and b.metadata["seed"] == 5


def test11_cli_rejects_bad_arguments(tmp_path, capsys):
    assert mlvq(["synth", "wool", "-o", str(tmp_path / "x.btfc"), "--texels", "0"]) == 2
    assert "--texels" in capsys.readouterr().err
    with pytest.raises(SystemExit) as e:
        mlvq(["synth", "velvet", "-o", str(tmp_path / "x.btfc")])
    assert e.value.code == 2
    assert "velvet" in capsys.readouterr().err
    assert not (tmp_path / "x.btfc").exists()


def test12_ubo2003_folder_reads_back(tmp_path):
    """`--layout ubo2003` goes through the real reader: same values as the container
    (exact for HDR EXR; within 8-bit sRGB rounding for LDR PNG)."""
    from compressor.readers.ubo2003 import read_folder
    from compressor.synth.layout import render_to_folder

    kw = dict(texels=4, spp=1, views=VIEWS[:2], lights=LIGHTS[:3], progress=False, seed=2)
    for name, atol in (("metal", 0.0), ("leather", 0.5 / 255 * 12.92 * 1.01)):
        ref = render_to_file(tmp_path / f"{name}.btfc", name, **kw)
        folder = render_to_folder(tmp_path / name, name, **kw)
        back = read_folder(folder, progress=False)
        assert back.hdr == ref.hdr
        np.testing.assert_allclose(back.views, ref.views, atol=1e-9)
        np.testing.assert_allclose(back.lights, ref.lights, atol=1e-9)
        # float16 storage of LDR values adds up to 2^-11 relative.
        np.testing.assert_allclose(back.data, np.asarray(ref.data, np.float32), atol=atol, rtol=1e-3 if atol else 0)


def test13_failed_render_leaves_no_file(tmp_path, capsys):
    """A render that fails (here: an unusable variant) leaves neither the output nor a temporary file."""
    out = tmp_path / "w.btfc"
    assert mlvq(["synth", "wool", "-o", str(out), "--texels", "2", "--spp", "1", "--directions", "2",
                 "--variant", "scalar_spectral", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("mlvq: error:") and "scalar_spectral" in err
    assert list(tmp_path.iterdir()) == []


def test14_ubo2003_jpeg_reads_back(tmp_path):
    """`--format jpg` writes 8-bit JPEGs that the UBO2003 reader reads back: exactly the
    decode of the container's values encoded at the stated quality and subsampling (an
    independent Pillow round trip), and within JPEG error of the float container."""
    from PIL import Image

    from btfcore.colour import linear_to_srgb8, srgb_to_linear
    from compressor.readers.ubo2003 import read_folder, scan
    from compressor.synth.layout import encode_jpeg, jpeg_quality, render_to_folder

    kw = dict(texels=8, spp=1, views=VIEWS[:2], lights=LIGHTS[:3], progress=False, seed=2)
    ref = np.asarray(render_to_file(tmp_path / "l.btfc", "leather", **kw).data, np.float32)
    for q in (95, 60):
        folder = render_to_folder(tmp_path / f"l{q}", "leather", image_format="jpg", jpeg_quality=q, **kw)
        idx = scan(folder)
        assert idx["ext"] == ".jpg" and idx["format"] == "ubo2003" and not idx["hdr"]
        assert jpeg_quality(next(iter(idx["files"].values()))) == q
        back = read_folder(folder, progress=False)
        assert back.data.shape == ref.shape and not back.hdr
        import io

        for v in range(2):
            for l in range(3):
                dec = np.asarray(Image.open(io.BytesIO(encode_jpeg(linear_to_srgb8(ref[:, :, v, l]), q))))
                np.testing.assert_array_equal(back.data[:, :, v, l], srgb_to_linear(dec * np.float32(1 / 255)))
        # JPEG error, in 8-bit sRGB codes: small on average, larger at the lower quality.
        err = np.abs(linear_to_srgb8(back.data).astype(float) - linear_to_srgb8(ref).astype(float))
        assert err.mean() < (4.5 if q == 95 else 14.0), (q, err.mean())  # measured 3.2 and 10.2
        if q == 95:
            e95 = err.mean()
    assert err.mean() > e95


def test15_jpeg_options_checked(tmp_path, capsys):
    """JPEG is for LDR image folders: asking it of a container or an HDR material is a clear error."""
    out = tmp_path / "x"
    base = ["synth", "--texels", "2", "--spp", "1", "--directions", "2", "--no-progress"]
    assert mlvq(base + ["metal", "-o", str(out), "--layout", "ubo2003", "--format", "jpg"]) == 2
    err = capsys.readouterr().err
    assert "metal" in err and "HDR" in err and "--jpeg-exposure" in err
    assert mlvq(base + ["wool", "-o", str(out), "--layout", "ubo2003", "--format", "jpg", "--jpeg-exposure", "2"]) == 2
    assert "--jpeg-exposure" in capsys.readouterr().err
    assert mlvq(base + ["metal", "-o", str(out), "--layout", "ubo2003", "--format", "jpg",
                        "--jpeg-exposure", "-1"]) == 2
    assert "positive" in capsys.readouterr().err
    assert mlvq(base + ["wool", "-o", str(out), "--from", str(tmp_path / "none.btfc")]) == 2
    assert "--layout ubo2003" in capsys.readouterr().err
    assert mlvq(base + ["wool", "-o", str(tmp_path / "x.btfc"), "--format", "jpg"]) == 2
    assert "--layout ubo2003" in capsys.readouterr().err
    assert mlvq(base + ["wool", "-o", str(out), "--layout", "ubo2003", "--format", "jpg", "--jpeg-quality", "101"]) == 2
    assert "--jpeg-quality" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


# ------------------------------------------------------------ materials as samples
@pytest.mark.parametrize("name", MATERIALS)
def test16_periods_repeat_with_variation(name):
    """Each material's pattern repeats with its period, never as an exact copy: two
    neighbouring periods of the surface are strongly correlated (same pattern) but differ
    by a visible fraction of the relief (the slowly varying fields)."""
    mat = get_material(name)
    q = mat.period * 2  # 2 vertices per texel: enough to see the pattern
    s = mat.build(Window(start=0, count=2 * q, detail=2, world=mat.world))
    relief = np.ptp(s.height)
    a = s.height[:q, :q]
    for b in (s.height[:q, q:], s.height[q:, :q]):
        assert np.abs(a - b).max() > 0.05 * relief
        assert np.corrcoef(a.ravel(), b.ravel())[0, 1] > 0.3
    assert np.abs(s.colour[:q, :q] - s.colour[:q, q:]).max() > 0.02


@pytest.mark.parametrize("name", MATERIALS)
def test17_one_surface_repeating_with_its_world(name):
    """A window is a cut of one surface: the same texels in two windows have the same
    heights, labels and colours, and the surface repeats after its world (256 texels)."""
    mat = get_material(name)
    d = mat.detail
    small = mat.build(Window(start=0, count=24, detail=d, world=mat.world))
    big = mat.build(Window(start=-16, count=64, detail=d, world=mat.world))
    far = mat.build(Window(start=mat.world * d, count=24, detail=d, world=mat.world))
    for s in (big, far):
        o = 16 if s is big else 0
        np.testing.assert_allclose(s.height[o:o + 24, o:o + 24], small.height, atol=1e-9)
        np.testing.assert_array_equal(s.labels[o:o + 24, o:o + 24], small.labels)
        np.testing.assert_allclose(s.colour[o:o + 24, o:o + 24], small.colour, atol=1e-9)


def test18_a_crop_is_measured_like_the_same_texels_of_a_larger_crop():
    """Direct light only (no random bounce): the 4 x 4 BTF is the corner of the 8 x 8 one,
    geometry beyond the crop included (a crop is a window of the sample, not a tile)."""
    kw = dict(spp=2, bounces=0, views=VIEWS, lights=LIGHTS[1:], progress=False, detail=2)
    small = render("fabric", texels=4, **kw)
    big = render("fabric", texels=8, **kw)
    np.testing.assert_allclose(small, big[:4, :4], rtol=1e-5, atol=1e-6)


def test19_cached_visibility_close_to_exact():
    """The cached visibility (shared by the views) against a shadow ray per lane: same seed,
    so only visibility differs.  Measured on wool 64 x 64 at 16 spp: 0.46 % relative RMS;
    here 8 x 8 texels at 4 spp, grazing lights included, the bound is 1.5 % (the texel
    quadrature alone moves values by 8 %, docs/materials.md)."""
    kw = dict(texels=8, spp=4, views=VIEWS, lights=LIGHTS, progress=False, seed=3)
    exact = render("wool", visibility="exact", **kw).astype(np.float64)
    cached = render("wool", visibility="cached", **kw).astype(np.float64)
    assert not np.array_equal(exact, cached)  # the modes really differ in how they find V
    rel = np.sqrt(np.mean((cached - exact) ** 2) / np.mean(exact ** 2))
    assert rel < 0.015, rel
    assert abs(cached.mean() / exact.mean() - 1) < 0.005


def test20_from_container_writes_its_values(tmp_path, capsys):
    """`--from` writes an already rendered container as a UBO2003 folder: PNG reads back as
    exactly the container's 8-bit sRGB codes; JPEG of the HDR metal needs --jpeg-exposure E
    and then reads back as an LDR material close to clip(E x value, 0, 1), highlights saturated."""
    from btfcore.colour import linear_to_srgb8, srgb_to_linear
    from compressor.readers.ubo2003 import read_folder

    base = ["synth", "--texels", "4", "--spp", "1", "--directions", "5", "--no-progress"]
    assert mlvq(base + ["leather", "-o", str(tmp_path / "l.btfc")]) == 0
    assert mlvq(["synth", "--from", str(tmp_path / "l.btfc"), "--layout", "ubo2003", "-o", str(tmp_path / "lp"),
                 "--no-progress"]) == 0
    ref = open_btf(tmp_path / "l.btfc")
    back = read_folder(tmp_path / "lp", progress=False)
    np.testing.assert_allclose(back.views, ref.views, atol=1e-9)
    np.testing.assert_allclose(back.lights, ref.lights, atol=1e-9)
    want = srgb_to_linear(linear_to_srgb8(np.asarray(ref.data, np.float32)) * np.float32(1 / 255))
    np.testing.assert_array_equal(back.data, want)

    assert mlvq(base + ["metal", "-o", str(tmp_path / "m.btfc")]) == 0
    cmd = ["synth", "--from", str(tmp_path / "m.btfc"), "--layout", "ubo2003", "--format", "jpg", "--no-progress",
           "-o", str(tmp_path / "mj")]
    assert mlvq(cmd) == 2
    err = capsys.readouterr().err
    assert "HDR" in err and "--jpeg-exposure" in err
    assert not (tmp_path / "mj").exists()
    e = 4.0
    assert mlvq(cmd + ["--jpeg-exposure", str(e)]) == 0
    back = read_folder(tmp_path / "mj", progress=False)
    assert not back.hdr
    hdr = np.asarray(open_btf(tmp_path / "m.btfc").data, np.float32)
    assert (hdr * e > 1.2).any()  # the exposure does clip here
    clipped = np.clip(hdr * e, 0, 1)
    err8 = np.abs(linear_to_srgb8(back.data).astype(float) - linear_to_srgb8(clipped).astype(float))
    # 4 x 4 texel images of highlights at 4x exposure: high contrast, chroma subsampled 4:2:0 (measured 4.0).
    assert err8.mean() < 6.0, err8.mean()
    assert back.data[hdr * e > 1.2].min() > 0.8  # saturated highlights, not wrapped or scaled down


def test21_chunked_and_threaded_sums_match_one_chunk_in_order():
    """The light loop in many chunks (opaque offsets, one host thread summing each chunk while
    Dr.Jit runs the next) gives the values of one chunk per view summed in order: same seed,
    identical up to float32 rounding of the per-texel block sums."""
    from compressor.synth import capture as R

    kw = dict(texels=8, spp=4, views=VIEWS, lights=LIGHTS, progress=False, seed=5)
    chunked = render("wool", lane_budget=600, **kw)  # 256 first hits and ~100 bounce paths: 1-2 lights a chunk
    whole = render("wool", **kw)
    assert np.abs(chunked.astype(np.float64) - whole).max() < 1e-6
    # And the per-view call with the sums done at once, in this thread (no host thread at all).
    mat = get_material("wool")
    setup = R.build_scene(mat, 8)
    vis = R.VertexVisibility(setup, LIGHTS)
    for v in (0, 3):
        vals = R.render_view(setup, VIEWS[v], LIGHTS, 8, 4, np.random.default_rng([5, v]), bounces=mat.bounces,
                             visibility=vis)
        np.testing.assert_array_equal(R.finish(vals, mat).astype(np.float32), whole[:, :, v])
