"""Importance sampling of the ``btf`` plugin: Mitsuba's chi-square test and pdf consistency.

``mitsuba.chi2.ChiSquareTest`` compares a histogram of ``sample()`` with the
integral of ``pdf()`` over the sphere: it fails when the sampler and the pdf
disagree (or the pdf does not integrate to one).  It runs in the JIT variants
(it needs wide arrays); a small resolution keeps each run to about a second.
The BSDFs here use the exact filter (``stochastic="none"``): the drawn lookups
have their own chi-square tests in ``tests/test_plugin_stochastic.py``.
"""
from __future__ import annotations

import numpy as np
import pytest

from btfcore import codebooks, container
from btfcore import parameterization as param
from plugin_variants import JIT_VARIANT

#: View directions (theta_v, phi_v) in degrees: normal, between grid samples, grazing.
VIEWS = [(0.0, 0.0), (33.0, 47.0), (62.0, 200.0), (80.0, 300.0)]


def _source(kind, seed=0):
    import mitsuba_btf
    from mitsuba_btf import batch

    btf = batch.analytic_btf(2, 2, seed=seed, exponent=12.0)
    if kind == "resampled":
        return mitsuba_btf.memory_source(btf)
    scheme = int(kind[-1])
    m = codebooks.build_exact(btf.data.reshape(4, *param.GRID_SHAPE, 3), 2, 2, scheme=scheme)
    return mitsuba_btf.memory_source(m)


def _jit_variant():
    import mitsuba as mi

    mi.set_variant(JIT_VARIANT)
    import mitsuba_btf  # noqa: F401
    return mi


def _run_chi2(filename, view, uv, seed):
    """Mitsuba's chi-square test of the btf sampler on ``filename`` seen from ``view`` (degrees)."""
    from mitsuba.chi2 import BSDFAdapter, ChiSquareTest, SphericalDomain

    theta, phi = np.radians(view)
    wi = [float(v) for v in param.spherical_to_local(theta, phi)]
    sample_func, pdf_func = BSDFAdapter("btf", {"type": "btf", "stochastic": "none", "filename": filename}, wi=wi, uv=uv)
    chi2 = ChiSquareTest(domain=SphericalDomain(), sample_func=sample_func, pdf_func=pdf_func,
                         sample_dim=3, sample_count=200_000, res=48, ires=8, seed=seed)
    assert chi2.run(), chi2.messages


@pytest.mark.parametrize("kind", ["resampled", "mlvq1", "mlvq3"])
@pytest.mark.parametrize("view", VIEWS, ids=[f"tv{t:.0f}_pv{p:.0f}" for t, p in VIEWS])
def test01_chi2_sampler_matches_pdf(kind, view):
    _jit_variant()
    _run_chi2(_source(kind), view, uv=[0.3, 0.7], seed=1)


def _check_sample_against_eval_and_pdf(b, wi, uv, rng, n=4096, plane=None):
    """``sample`` at one point: its ``bs.pdf`` equals ``pdf()`` and its weight ``eval / pdf``; returns the directions' values."""
    import drjit as dr
    import mitsuba as mi

    from mitsuba_btf import batch

    si = dr.zeros(mi.SurfaceInteraction3f, n)
    si.uv = mi.Point2f(*map(float, uv))
    si.wi = mi.Vector3f(*map(float, wi))
    if plane is not None:
        batch._plane(si, *plane)
    bs, weight = b.sample(mi.BSDFContext(), si, mi.Float(rng.random(n)), mi.Point2f(rng.random((2, n))))
    wo = np.stack([np.array(bs.wo[k]) for k in range(3)], -1)
    assert np.all(wo[:, 2] >= -1e-6)
    uvs, wis = np.full((n, 2), uv), np.repeat(np.asarray(wi)[None], n, 0)
    value = batch.eval_batch(b, uvs, wis, wo, plane=plane)
    pdf = batch.pdf_batch(b, uvs, wis, wo, plane=plane)
    np.testing.assert_allclose(np.array(bs.pdf), pdf, rtol=1e-4, atol=1e-6)
    w = np.stack([np.array(weight[k]) for k in range(3)], -1)
    ok = pdf > 1e-3
    np.testing.assert_allclose(w[ok], value[ok] / pdf[ok, None], rtol=1e-4, atol=1e-5)
    return wo, value


def test02_sample_weight_is_eval_over_pdf_and_pdf_integrates_to_one():
    mi = _jit_variant()
    from mitsuba_btf import batch

    b = mi.load_dict({"type": "btf", "stochastic": "none", "filename": _source("mlvq2", seed=2)})
    rng = np.random.default_rng(0)
    wi = np.stack(param.spherical_to_local(np.radians(40.0), np.radians(10.0)), -1)
    _check_sample_against_eval_and_pdf(b, wi, [0.2, 0.2], rng)
    # Monte Carlo integral of the pdf over the hemisphere with uniform directions: 1 within 3%.
    m = 200_000
    z = rng.random(m)
    ph = rng.random(m) * 2 * np.pi
    r = np.sqrt(1 - z * z)
    dirs = np.stack([r * np.cos(ph), r * np.sin(ph), z], -1)
    p = batch.pdf_batch(b, np.full((m, 2), 0.2), np.repeat(wi[None], m, 0), dirs)
    assert abs(p.mean() * 2 * np.pi - 1.0) < 0.03


@pytest.fixture(scope="module")
def rendered_wool(tmp_path_factory):
    """A tiny rendered material: ``mlvq synth wool`` (4 x 4 texels, 12 of the 81 directions) resampled.

    About 10 s here; the rendered micro-geometry (fibres, shadowing, sheen) gives
    a far less smooth PDF than the analytic material."""
    from compressor import cli

    d = tmp_path_factory.mktemp("wool")
    measured, resampled = d / "wool.btfc", d / "wool-res.btfc"
    assert cli.main(["synth", "wool", "-o", str(measured), "--texels", "4", "--spp", "4", "--directions", "12",
                     "--no-progress"]) == 0
    assert cli.main(["resample", str(measured), "-o", str(resampled), "--no-progress"]) == 0
    return resampled


@pytest.mark.parametrize("kind", ["resampled", "mlvq2"])
@pytest.mark.parametrize("view", VIEWS[1:3], ids=[f"tv{t:.0f}_pv{p:.0f}" for t, p in VIEWS[1:3]])
def test04_chi2_on_a_rendered_material(rendered_wool, kind, view):
    mi = _jit_variant()
    import mitsuba_btf

    src = str(rendered_wool)
    if kind == "mlvq2":
        btf = container.open_btf(rendered_wool)
        m = codebooks.build_exact(np.asarray(btf.data, dtype=np.float32).reshape(-1, *param.GRID_SHAPE, 3),
                                  btf.height, btf.width, scheme=2)
        src = mitsuba_btf.memory_source(m)
    _run_chi2(src, view, uv=[0.6, 0.1], seed=2)
    assert mi.variant() == JIT_VARIANT


@pytest.mark.parametrize("view", VIEWS, ids=[f"tv{t:.0f}_pv{p:.0f}" for t, p in VIEWS])
def test03_chi2_on_a_rendered_material_file(view):
    """The same test on a real file: ``MLVQ_CHI2_MATERIAL=wool-res.btfc`` (or a ``.mlvq``), e.g. from
    ``mlvq synth wool -o wool.btfc --texels 8 && mlvq resample wool.btfc -o wool-res.btfc``.
    Rendering a material takes about a minute here, so the default suite skips it."""
    import os

    path = os.environ.get("MLVQ_CHI2_MATERIAL")
    if not path:
        pytest.skip("set MLVQ_CHI2_MATERIAL to a .btfc/.mlvq material file")
    _jit_variant()
    _run_chi2(path, view, uv=[0.3, 0.7], seed=1)


# ------------------------------------------------------------------ filtered lookups: the tap mixture
def _filtered_source(kind, seed=4):
    """A 4 x 4 analytic material with mip levels: exact MLVQ codebooks, or the tensor with its pyramid."""
    import mitsuba_btf
    from btfcore import mip
    from mitsuba_btf import batch

    btf = batch.analytic_btf(4, 4, seed=seed, exponent=12.0)
    if kind == "resampled":
        return mitsuba_btf.memory_source(btf, mipmap=True)
    stacked, sizes, pos = mip.stack(btf.data)
    return mitsuba_btf.memory_source(mip.split(codebooks.build_exact(stacked, 1, stacked.shape[0], 2), sizes, pos))


def _plane_adapter(props, wi, uv, lod, t=1.0, s=1.0):
    """Mitsuba's BSDFAdapter with the geometry of a plane, so the lookup reads two mip levels (8 taps)."""
    import drjit as dr
    import mitsuba as mi

    from mitsuba_btf import batch

    def make(n):
        b = mi.load_dict(props)
        # lod = log2(footprint): footprint = t * angle / (s cos theta) * W texels.
        b.set_pixel_footprint(2.0 ** lod * s * wi[2] / (t * b.host.width))
        si = dr.zeros(mi.SurfaceInteraction3f, n)
        si.wi = wi
        si.uv = uv
        batch._plane(si, t, s)
        return b, si

    from plugin_variants import chi2_adapters

    return chi2_adapters(make)


@pytest.mark.parametrize("kind", ["resampled", "mlvq2"])
@pytest.mark.parametrize("view", VIEWS[1:3], ids=[f"tv{t:.0f}_pv{p:.0f}" for t, p in VIEWS[1:3]])
def test05_chi2_of_the_bilinear_mip_mixture(kind, view):
    """Between mip levels 0 and 1 (lod 0.6) at a point between texel centres: 8 taps, 32 (tap, corner) pairs."""
    from mitsuba.chi2 import ChiSquareTest, SphericalDomain

    _jit_variant()
    theta, phi = np.radians(view)
    wi = [float(v) for v in param.spherical_to_local(theta, phi)]
    sample_func, pdf_func = _plane_adapter({"type": "btf", "stochastic": "none", "filename": _filtered_source(kind)}, wi,
                                           uv=[0.33, 0.71], lod=0.6)
    chi2 = ChiSquareTest(domain=SphericalDomain(), sample_func=sample_func, pdf_func=pdf_func,
                         sample_dim=3, sample_count=200_000, res=48, ires=8, seed=3)
    assert chi2.run(), chi2.messages


def test06_filtered_sample_weight_is_eval_over_pdf():
    mi = _jit_variant()
    from mitsuba_btf import batch

    b = mi.load_dict({"type": "btf", "stochastic": "none", "filename": _filtered_source("mlvq2", seed=5)})
    rng = np.random.default_rng(6)
    wi = np.stack(param.spherical_to_local(np.radians(35.0), np.radians(70.0)), -1)
    b.set_pixel_footprint(2.0 ** 1.3 * wi[2] / b.host.width)  # lod 1.3 on a unit plane at distance 1
    wo, value = _check_sample_against_eval_and_pdf(b, wi, [0.41, 0.13], rng, plane=(1.0, 1.0))
    uv, wis = np.full((64, 2), [0.41, 0.13]), np.repeat(wi[None], 64, 0)
    # The mixture really spans two levels: the value differs from either level alone.
    b.set_pixel_footprint(2.0 ** 1.0 * wi[2] / b.host.width)
    v1 = batch.eval_batch(b, uv, wis, wo[:64], plane=(1.0, 1.0))
    assert np.abs(v1 - value[:64]).max() > 1e-4
