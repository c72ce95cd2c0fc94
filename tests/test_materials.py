"""The five materials beyond the first six, and the calibration / held-out split.

Each new material is rendered at 8 x 8 texels, a few samples, at the handful
of directions its claim needs, and checked against an expectation that does
not come from the renderer: the GGX lobe's width for the lacquer's narrow
highlight, the 90-degree symmetry an isotropic surface has for the
anisotropic ones, a ray march over the material's own height field for the
cast shadows, and the JPEG round trip against the float render.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from btfcore.llvm import configure as _wire_llvm  # noqa: E402
_wire_llvm()  # Dr.Jit's libLLVM before anything imports drjit
from btfcore import parameterization as param
from compressor.synth.capture import render
from compressor.synth.geometry import Window
from compressor.synth.materials import CALIBRATION, HELD_OUT, MATERIALS, get_material, material_set

TH, PH = param.UBO2003_THETA_DEG, param.UBO2003_PHI_DEG
D = param.direction_set("ubo2003")
NEW = ("lacquer", "pebbles", "studs", "satin", "brushed")
LUMA = np.array([0.2126, 0.7152, 0.0722])


def ubo(theta, phi) -> np.ndarray:
    """The UBO2003 direction at UBO degrees ``(theta, phi)`` (a unit vector of the local frame)."""
    hit = np.flatnonzero((TH == theta) & np.isclose(PH, phi))
    assert len(hit) == 1, (theta, phi)
    return D[int(hit[0])]


def dirs(*angles) -> np.ndarray:
    return np.stack([ubo(*a) for a in angles])


def luma(v) -> np.ndarray:
    return np.asarray(v, np.float64) @ LUMA


# ------------------------------------------------------------------ the split
def test01_split_partitions_the_materials():
    """Calibration and held-out are the issue's lists, disjoint, and together every material."""
    assert set(CALIBRATION) == {"wool", "metal", "fabric", "tiles", "lacquer", "brushed"}
    assert set(HELD_OUT) == {"wallpaper", "leather", "pebbles", "studs", "satin"}
    assert not set(CALIBRATION) & set(HELD_OUT)
    assert sorted(CALIBRATION + HELD_OUT) == sorted(MATERIALS) and len(MATERIALS) == 11
    for name in MATERIALS:
        want = "calibration" if name in CALIBRATION else "held-out"
        assert material_set(name) == want
        assert material_set(f"{name}-32-jpeg-res") == want and material_set(f"{name}=/some/folder") == want
    with pytest.raises(KeyError, match="woolly"):
        material_set("woolly")


def test02_cli_and_evaluate_say_which_set():
    """`mlvq synth --help` and `mlvq evaluate --help` name each material's set."""
    import contextlib
    import io

    from compressor.cli import main as mlvq

    for cmd in ("synth", "evaluate"):
        buf = io.StringIO()
        with contextlib.redirect_stdout(buf), pytest.raises(SystemExit):
            mlvq([cmd, "--help"])
        text = " ".join(buf.getvalue().split())
        assert "calibration: " + ", ".join(CALIBRATION) in text, cmd
        assert "held-out: " + ", ".join(HELD_OUT) in text, cmd


# -------------------------------------------------------------- rendering
@pytest.mark.parametrize("name", NEW)
def test03_new_materials_render_finite(name):
    """Each new material renders finite, non-negative values that vary over the texels."""
    v = render(name, texels=4, spp=1, views=dirs((0, 0), (60, 0)), lights=dirs((0, 0), (45, 180)),
               progress=False, detail=2)
    assert v.shape == (4, 4, 2, 2, 3)
    assert np.all(np.isfinite(v)) and v.min() >= 0 and v.max() > 0
    assert luma(v[:, :, 0, 0]).std() > 0
    mat = get_material(name)
    if not mat.hdr:
        assert v.max() <= 1.0


def test04_lacquer_highlight_is_narrow():
    """The clear coat (GGX alpha 0.04) reflects a narrow highlight: at the mirror light the
    crop is far brighter than at the median light, and 15 deg away from the mirror (half
    vector 7.5 deg off the normal, where the GGX lobe of alpha 0.04 has fallen below 1 %
    of its peak) only the diffuse wood is left."""
    lights = dirs((45, 180), (30, 180), (60, 180), (45, 160), (0, 0), (15, 0), (30, 60), (45, 60),
                  (60, 90), (75, 0), (75, 90), (60, 270))
    v = luma(render("lacquer", texels=8, spp=2, bounces=1, views=dirs((45, 0)), lights=lights,
                    progress=False, detail=2)).mean(axis=(0, 1))[0]
    mirror, near = v[0], v[1:4]
    assert mirror > 5.0 * np.median(v), v  # measured 9.6 at 32 x 32
    assert np.all(near < 0.35 * mirror), v  # measured 0.16-0.22
    # The GGX expectation: D(7.5 deg) / D(0) for alpha 0.04.
    a2, t2 = 0.04 ** 2, math.tan(math.radians(7.5)) ** 2
    assert a2 ** 2 / (math.cos(math.radians(7.5)) ** 4 * (a2 + t2) ** 2) < 0.01


def _aniso(name, texels=8) -> float:
    """Ratio (>= 1) of the crop's mean luminance under the overhead light, seen from 30 deg
    along u and along v: 1 for a surface invariant under a 90 deg turn."""
    v = luma(render(name, texels=texels, spp=2, bounces=1, views=dirs((30, 0), (30, 90)), lights=dirs((0, 0)),
                    progress=False, detail=2)).mean(axis=(0, 1))[:, 0]
    return float(max(v) / min(v))


def test05_satin_and_brushed_are_anisotropic():
    """Turning the view by 90 deg about the normal (same elevation, overhead light) changes
    what the brushed aluminium (GGX alpha 0.05 along u, 0.3 along v) and the satin (warp
    floats along v, anisotropic sheen) reflect; an isotropic GGX plane reflects the same,
    and so does the (isotropic) lacquer coat."""
    from compressor.synth.materials import flat

    iso = flat((0.9, 0.9, 0.9), bsdf={"type": "roughconductor", "material": "Al", "distribution": "ggx",
                                      "alpha": 0.2})
    assert _aniso(iso) == pytest.approx(1.0, abs=1e-3)
    assert _aniso("lacquer") < 1.15
    # 16 texels: the 8 x 8 corner is the one interlacing of its warp (the weft shows there), no float.
    assert _aniso("satin", 16) > 1.3  # measured 1.47 at 16 x 16, 1.54 at 32 x 32
    assert _aniso("brushed") > 5.0  # measured 20 at 32 x 32


def _shadowed(name, texels, light, detail=4, step=0.125):
    """Share of each texel's area in cast or attached shadow of the directional light, by
    marching the material's height field (numpy, bilinear) toward the light; and each
    texel's mean albedo luminance (its vertex colours)."""
    mat = get_material(name)
    margin = 24
    win = Window(start=-margin * detail, count=(texels + 2 * margin) * detail + 1, detail=detail,
                 world=mat.world_for(texels))
    surf = mat.build(win)
    h = surf.height
    lx, ly, lz = light
    horiz = math.hypot(lx, ly)
    dx, dy, rise = lx / horiz, ly / horiz, lz / horiz

    def height(x, y):
        gx, gy = (x + margin) * detail, (y + margin) * detail
        i0, j0 = np.floor(gx).astype(int), np.floor(gy).astype(int)
        fx, fy = gx - i0, gy - j0
        return ((1 - fy) * ((1 - fx) * h[j0, i0] + fx * h[j0, i0 + 1])
                + fy * ((1 - fx) * h[j0 + 1, i0] + fx * h[j0 + 1, i0 + 1]))

    s = (np.arange(texels * detail) + 0.5) / detail
    x, y = np.meshgrid(s, s)
    z0 = height(x, y) + 0.02
    dark = np.zeros(x.shape, bool)
    top = h.max()
    t = step
    while np.any(~dark & (z0 + t * rise < top)) and t < margin - 1:
        dark |= height(x + t * dx, y + t * dy) > z0 + t * rise
        t += step
    k = margin * detail
    albedo = luma(surf.colour[k:k + texels * detail, k:k + texels * detail])
    per_texel = lambda a: a.reshape(texels, detail, texels, detail).mean(axis=(1, 3))  # noqa: E731
    return per_texel(dark), per_texel(albedo)


@pytest.mark.parametrize("name,light", [("pebbles", (75, 0)), ("studs", (75, 90))])
def test06_raised_parts_cast_deep_shadows(name, light):
    """Seen from above, a grazing light (75 deg) leaves a large share of the texels dark
    (below 0.3 of what an unshadowed flat texel of the same albedo reflects, the exposed
    Lambertian ``0.7 albedo cos(theta_l)``), where the overhead light leaves almost none;
    the texels that a ray march over the height field (independent of the renderer) finds
    fully shadowed are black with direct light only, and the bounces between the raised
    parts light them a little."""
    n = 8
    lights = dirs((0, 0), light)
    kw = dict(texels=n, spp=4, views=dirs((0, 0)), lights=lights, progress=False)
    v = luma(render(name, bounces=4, **kw))[:, :, 0]
    shade, albedo = _shadowed(name, n, lights[1])
    lit = 0.7 * albedo[..., None] * lights[:, 2]  # LDR_EXPOSURE albedo cos / pi
    dark = v < 0.3 * lit
    assert dark[..., 0].mean() < 0.05 and dark[..., 1].mean() > 0.25, dark.mean(axis=(0, 1))
    # The march's fully shadowed texels: black with direct light only (the renderer's shadow
    # rays agree with the march), deep in shadow on average with the bounces, yet lit by them.
    full = shade > 0.99
    assert full.mean() > 0.1, shade
    direct = luma(render(name, bounces=0, **kw))[:, :, 0, 1]
    assert np.all(direct[full] < 1e-6), direct[full]
    rel = v[..., 1][full] / lit[..., 1][full]
    assert 0.01 < rel.mean() < 0.3, rel


# ------------------------------------------------------------------ JPEG form
@pytest.mark.parametrize("name", NEW)
def test07_jpeg_folder_reads_back_and_resamples(name, tmp_path):
    """Each new material as a UBO2003 JPEG folder (HDR brushed at exposure 1) reads back within
    JPEG error of the float render (8-bit sRGB codes), and `mlvq resample FOLDER` reads it."""
    from btfcore.colour import linear_to_srgb8
    from btfcore.container import open_btf
    from compressor.cli import main as mlvq
    from compressor.readers.ubo2003 import read_folder
    from compressor.resample import resample
    from compressor.synth.capture import render_to_file
    from compressor.synth.layout import render_to_folder

    views = dirs((0, 0), (30, 0), (45, 60), (75, 0))
    lights = dirs((0, 0), (15, 0), (45, 180), (75, 90))
    kw = dict(texels=8, spp=1, bounces=1, views=views, lights=lights, progress=False, seed=3)
    ref = np.asarray(render_to_file(tmp_path / "f.btfc", name, **kw).data, np.float32)
    exposure = 1.0 if get_material(name).hdr else None
    folder = render_to_folder(tmp_path / "jpg", name, image_format="jpg", jpeg_exposure=exposure, **kw)
    back = read_folder(folder, progress=False)
    assert back.data.shape == ref.shape and not back.hdr
    err = np.abs(linear_to_srgb8(back.data).astype(float) - linear_to_srgb8(np.clip(ref, 0, 1)).astype(float))
    assert err.mean() < 8.0, err.mean()  # default quality 90; the 64 x 64 calibration folders: 3-4 codes
    assert np.percentile(err, 99) < 48, np.percentile(err, 99)
    out = tmp_path / "r.btfc"
    assert mlvq(["resample", str(folder), "-o", str(out), "--no-progress", "--dtype", "float32"]) == 0
    want = resample(read_folder(folder, progress=False), dtype="float32", progress=False).data
    np.testing.assert_array_equal(open_btf(out).data, want)
