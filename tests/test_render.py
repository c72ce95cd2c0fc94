"""Rendering with the ``btf`` plugin: bundled scenes, ``mlvq render``, and a furnace-style check.

The physical check: a BTF holding a Lambertian material (``B = rho / pi *
cos theta_l`` at every grid sample) on a sphere under a constant white
environment (a furnace) must render as ``rho`` times the albedo that the
grid's multilinear interpolation of ``cos theta_l = cos(alpha) sqrt(1 - u^2)``
integrates to.  That integrand is separable on the tensor grid, so its
integral is the product of two 1D trapezoid sums (closed form below):
0.9921 (alpha) x 0.9667 (u = sin beta) = 0.9591, i.e. the 11 x 11 light grid
loses 4.1 % of a diffuse albedo, mostly near grazing beta.  Mitsuba's
``diffuse`` BSDF in the same scene gives ``rho`` (checked too).
"""
from __future__ import annotations

import os

import numpy as np
import pytest

from btfcore import codebooks, container
from btfcore import parameterization as param
from plugin_variants import JIT_VARIANT

RES = (24, 24)


def _llvm():
    import mitsuba as mi

    mi.set_variant(JIT_VARIANT)
    import mitsuba_btf  # noqa: F401
    return mi


@pytest.fixture(scope="module")
def analytic_btfc(tmp_path_factory):
    from mitsuba_btf import batch

    path = tmp_path_factory.mktemp("btf") / "analytic.btfc"
    container.save_btf(path, batch.analytic_btf(4, 4, seed=1, exponent=12.0))
    return path


@pytest.mark.parametrize("scene", ["sphere", "bunny"])
def test01_bundled_scenes_render_deterministically(scene, analytic_btfc):
    _llvm()
    from mitsuba_btf import scene_render

    a = scene_render.render(scene, analytic_btfc, light="point", spp=4, resolution=RES, seed=3, progress=False)
    b = scene_render.render(scene, analytic_btfc, light="point", spp=4, resolution=RES, seed=3, progress=False)
    e = scene_render.render(scene, analytic_btfc, light="envmap", spp=4, resolution=RES, seed=3, progress=False)
    assert a.shape == (RES[1], RES[0], 3) and a.dtype == np.float32
    assert np.all(np.isfinite(a)) and np.all(a >= 0)
    np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6)  # same seed; film accumulation order may vary
    assert a.mean() > 0 and e.mean() > a.mean()  # the envmap lights everything, also the background


def test02_uncompressed_and_exact_mlvq_render_the_same_image(analytic_btfc):
    _llvm()
    import mitsuba_btf
    from mitsuba_btf import scene_render

    btf = container.open_btf(analytic_btfc)
    m = codebooks.build_exact(np.asarray(btf.data).reshape(-1, *param.GRID_SHAPE, 3), 4, 4, scheme=3)
    a = scene_render.render("sphere", analytic_btfc, light="point", spp=8, resolution=RES, progress=False)
    b = scene_render.render("sphere", mitsuba_btf.memory_source(m), light="point", spp=8, resolution=RES,
                      progress=False)
    np.testing.assert_allclose(b, a, rtol=1e-3, atol=1e-4)


def test03_lambertian_btf_renders_like_mitsuba_diffuse():
    mi = _llvm()
    import mitsuba_btf

    rho = np.array([0.7, 0.5, 0.3])
    wi, wo = param.grid_directions()
    lam = (np.clip(wo[..., 2], 0, None) / np.pi)[..., None] * rho
    btf = container.BTF(data=np.broadcast_to(lam, (1, 1, *lam.shape)).astype(np.float32).copy(), kind="resampled")

    def scene(bsdf):
        return mi.load_dict({
            "type": "scene",
            "integrator": {"type": "path", "max_depth": 2},
            "sensor": {"type": "perspective", "fov": 25,
                       "to_world": mi.ScalarTransform4f().look_at(origin=[0, 0, 5], target=[0, 0, 0], up=[0, 1, 0]),
                       "film": {"type": "hdrfilm", "width": 32, "height": 32, "rfilter": {"type": "box"}},
                       "sampler": {"type": "independent", "sample_count": 64}},
            "emitter": {"type": "constant", "radiance": {"type": "rgb", "value": 1.0}},
            "shape": {"type": "sphere", "bsdf": bsdf},
        })

    mask = {"type": "diffuse", "reflectance": {"type": "rgb", "value": 0.0}}
    on_sphere = np.array(mi.render(scene(mask)))[..., 0] < 1e-3  # pixels wholly on the (black) sphere
    ref = np.array(mi.render(scene({"type": "diffuse", "reflectance": {"type": "rgb", "value": rho.tolist()}})))
    got = np.array(mi.render(scene({"type": "btf", "filename": mitsuba_btf.memory_source(btf)})))
    assert on_sphere.sum() > 200
    r, g = ref[on_sphere].mean(0), got[on_sphere].mean(0)
    np.testing.assert_allclose(r, rho, rtol=0.02)  # the furnace: a diffuse sphere in a white sky shows rho
    a = np.linspace(-np.pi / 2, np.pi / 2, param.N_ALPHA)
    u = np.linspace(-1.0, 1.0, param.N_BETA)
    grid_albedo = (np.trapezoid(np.cos(a), a) / 2.0) * (np.trapezoid(np.sqrt(1 - u * u), u) / (np.pi / 2))
    assert abs(grid_albedo - 0.9591) < 1e-3
    np.testing.assert_allclose(g, r * grid_albedo, rtol=0.015)


def test04_cli_writes_png_and_exr_and_reports_bad_files(analytic_btfc, tmp_path, capsys):
    from compressor import cli
    from mitsuba_btf import scene_render

    png, exr = tmp_path / "s.png", tmp_path / "s.exr"
    assert cli.main(["render", "sphere", "--btf", str(analytic_btfc), "-o", str(png), "--res", "16x12",
                     "--spp", "2", "--light", "point", "--no-progress"]) == 0
    from PIL import Image

    assert Image.open(png).size == (16, 12)
    img = np.random.default_rng(0).random((5, 7, 3)).astype(np.float32) * 4
    scene_render.save_image(exr, img)
    import mitsuba as mi

    back = np.array(mi.Bitmap(str(exr)), dtype=np.float32)[..., :3]
    np.testing.assert_allclose(back, img, rtol=1e-6)
    # A corrupt file: one line naming it, exit status 2, no traceback.
    bad = tmp_path / "bad.mlvq"
    bad.write_bytes(b"MLVQ" + b"\0" * 40)
    capsys.readouterr()
    assert cli.main(["render", "sphere", "--btf", str(bad), "-o", str(png), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("mlvq: error: ") and "bad.mlvq" in err and "Traceback" not in err
    assert cli.main(["render", "sphere", "--btf", str(analytic_btfc), "-o", str(png), "--res", "big"]) == 2
    assert "--res" in capsys.readouterr().err


def test05_scene_assets_are_small_and_the_bunny_has_uvs():
    mi = _llvm()
    from mitsuba_btf import scene_render

    sizes = sum(os.path.getsize(os.path.join(dp, f)) for dp, _, fs in os.walk(scene_render.SCENES) for f in fs)
    assert sizes < 2 * 1024 * 1024
    mesh = mi.load_dict({"type": "ply", "filename": os.path.join(scene_render.SCENES, "bunny.ply")})
    assert mesh.has_vertex_texcoords() and mesh.has_vertex_normals()
    uv = np.array(mesh.vertex_texcoords_buffer()).reshape(-1, 2)
    # Cylindrical projection: u spans one turn (plus the seam copies), v is non-negative.
    assert uv[:, 0].min() >= 0 and 1.0 <= uv[:, 0].max() <= 1.5 and uv[:, 1].min() >= 0


def test06_scalar_variant_renders_like_llvm(analytic_btfc):
    """The scalar variant (Python per sample) renders the same picture; direct light only, so the
    two variants' different random streams only move pixel positions within the filter (5 %)."""
    from mitsuba_btf import scene_render

    kw = dict(light="point", spp=64, resolution=(8, 8), progress=False, max_depth=2)
    s = scene_render.render("sphere", analytic_btfc, variant="scalar_rgb", **kw)
    v = scene_render.render("sphere", analytic_btfc, variant=JIT_VARIANT, **kw)
    assert np.all(np.isfinite(s)) and s.mean() > 0
    np.testing.assert_allclose(s.mean(axis=(0, 1)), v.mean(axis=(0, 1)), rtol=0.05)


def test07_a_refused_file_leaves_no_half_built_bsdf_behind(tmp_path, analytic_btfc):
    """A failed construction must not leave an instance in Dr.Jit's registry: every later
    BSDF call of the variant (any scene, any material) would trace it and fail."""
    mi = _llvm()
    bad = tmp_path / "bad.mlvq"
    bad.write_bytes(b"MLVQ" + b"\0" * 12)
    for _ in range(2):
        with pytest.raises(RuntimeError):
            mi.load_dict({"type": "btf", "filename": str(bad)})
    scene = mi.load_dict({
        "type": "scene", "integrator": {"type": "path", "max_depth": 2},
        "sensor": {"type": "perspective", "film": {"type": "hdrfilm", "width": 8, "height": 8},
                   "to_world": mi.ScalarTransform4f().look_at(origin=[0, 0, 5], target=[0, 0, 0], up=[0, 1, 0])},
        "emitter": {"type": "constant"},
        "shape": {"type": "sphere", "bsdf": {"type": "diffuse"}}})
    img = np.array(mi.render(scene, spp=2))
    assert np.all(np.isfinite(img)) and img.mean() > 0


@pytest.mark.parametrize("sig", ["SIGINT", "SIGTERM"])
def test08_interrupted_render_stops_within_seconds_and_writes_nothing(tmp_path, sig):
    """Ctrl-C (or SIGTERM) during ``mlvq render`` ends it at the end of the running pass, not of the render.

    The render is 256 passes of 1M paths (about 2 s each here): signalled once its second pass has
    begun, the process must be gone in a few passes' time (a bound far below the minutes the whole
    render takes), with exit status 130 and no image, nor a temporary of one, in the output folder.
    """
    import signal
    import subprocess
    import sys
    import time

    from mitsuba_btf.scene_render import pass_sizes

    res, spp = 256, 4096
    assert len(pass_sizes(spp, res * res)) == 256
    out = tmp_path / "o"
    out.mkdir()
    wool = os.path.join(os.path.dirname(__file__), "data", "regression_wool.mlvq")
    cmd = [sys.executable, "-m", "compressor.cli", "render", "bunny", "--btf", wool, "-o", str(out / "b.png"),
           "--spp", str(spp), "--res", f"{res}x{res}"]
    p = subprocess.Popen(cmd, stderr=subprocess.PIPE, text=True, bufsize=1)
    seen = ""
    while p.poll() is None and " 1/256" not in seen:  # tqdm counts finished passes: the second one runs
        seen += p.stderr.read(1)
    assert p.poll() is None, seen[-2000:]
    t0 = time.monotonic()
    p.send_signal(getattr(signal, sig))
    try:
        _, err = p.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        p.kill()
        raise AssertionError("the render did not stop within 60 s of the signal")
    took = time.monotonic() - t0
    assert p.returncode == 130, (p.returncode, err[-2000:])
    assert "mlvq: interrupted" in err and "Traceback" not in err
    assert took < 20.0, f"stopped {took:.1f} s after the signal"
    assert list(out.iterdir()) == []
