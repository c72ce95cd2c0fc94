"""The ``btf`` plugin's ``eval`` against independent decoders, in every variant.

* MLVQ path: at grid points ``eval`` equals the numpy decoder
  :func:`btfcore.codebooks.decode_at` (+ :func:`btfcore.colour.lum_chroma_to_rgb`)
  of the same codebooks, for all four schemes and with shared entries.
  Tolerance: 2e-5 relative + 1e-6 absolute (float32 interpolation weights
  at grid points are within ~5e-7 of 0 or 1, and the chain is a product of
  five float32 factors).
* Uncompressed path: at grid points ``eval`` equals the resampled tensor;
  between grid points it equals a multilinear interpolation by
  ``scipy.interpolate.RegularGridInterpolator`` on the periodically padded
  tensor (tolerance 1e-4 relative).
"""
from __future__ import annotations

import os

import numpy as np
import pytest

from btfcore import codebooks, colour, container
from btfcore import parameterization as param
from plugin_variants import JIT_VARIANT

N_POINTS = 48  # per test: the scalar variant runs Python per sample


def _mitsuba():
    import mitsuba as mi

    import mitsuba_btf  # noqa: F401  (registers btf for the current variant)

    return mi


def _grid_points(rng, n, n_texels):
    """Random grid samples with view and light strictly above the horizon.

    ``theta_v = 0`` is left out: the view azimuth of the normal view is
    undefined (the plugin takes ``phi_v = 0`` there), so the 16 ``phi_v``
    samples at ``theta_v = 0`` are not reachable as distinct grid points.
    """
    wi, wo = param.grid_directions()
    wi, wo = wi.reshape(-1, 3), wo.reshape(-1, 3)
    ok = np.flatnonzero((wi[:, 2] > 1e-3) & (wi[:, 2] < 1 - 1e-6) & (wo[:, 2] > 1e-3))
    flat = rng.choice(ok, n, replace=False)
    tex = rng.integers(0, n_texels, n)
    return tex, flat, wi[flat], wo[flat]


def _shared_mlvq(rgb, h, w, scheme):
    """Exact codebooks, then texels re-pointed so several share one chain (a real MLVQ shape)."""
    m = codebooks.build_exact(rgb, h, w, scheme=scheme)
    m.texel_index = m.texel_index[np.arange(h * w) // 2 * 2].copy()  # pairs of texels share
    m.texel_scale = (m.texel_scale * np.linspace(0.5, 2.0, h * w)).astype(np.float32)
    return m


def test01_registered_for_every_variant_also_after_import():
    import drjit as dr  # noqa: F401
    import mitsuba as mi

    import mitsuba_btf  # noqa: F401
    from mitsuba_btf import batch

    fn = None
    for v in ("scalar_rgb", "llvm_ad_rgb"):
        mi.set_variant(v)
        if fn is None:
            fn = mitsuba_btf.memory_source(batch.analytic_btf(2, 2))
        b = mi.load_dict({"type": "btf", "stochastic": "none", "filename": fn})
        assert "BTFBSDF" in str(b)
        assert b.flags() & int(mi.BSDFFlags.GlossyReflection)


def test01b_import_before_any_variant_then_set_one(tmp_path):
    """A fresh interpreter: import first, choose the variant afterwards (the variant callback)."""
    import subprocess
    import sys

    code = (
        "import mitsuba_btf, mitsuba as mi\n"
        "from mitsuba_btf import batch\n"
        "assert mi.variant() is None\n"
        "mi.set_variant('llvm_ad_rgb')\n"
        "b = mi.load_dict({'type': 'btf', 'stochastic': 'none', 'filename': mitsuba_btf.memory_source(batch.analytic_btf(1, 1))})\n"
        "mi.set_variant('scalar_rgb')\n"
        "b = mi.load_dict({'type': 'btf', 'stochastic': 'none', 'filename': mitsuba_btf.memory_source(batch.analytic_btf(1, 1))})\n"
        "print('ok', b.flags())\n")
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    env = dict(os.environ, PYTHONPATH=root + os.pathsep + os.environ.get("PYTHONPATH", ""))
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, cwd=tmp_path,
                       timeout=120)
    assert r.returncode == 0 and r.stdout.startswith("ok"), r.stderr[-2000:]


@pytest.mark.parametrize("scheme", [1, 2, 3, 4])
def test02_mlvq_eval_equals_numpy_decoder_at_grid_points(variant, scheme):
    mi = _mitsuba()
    import mitsuba_btf
    from mitsuba_btf import batch

    rng = np.random.default_rng(scheme)
    h, w = 2, 3
    rgb = batch.analytic_rgb(h, w, seed=scheme)
    m = _shared_mlvq(rgb, h, w, scheme)
    b = mi.load_dict({"type": "btf", "stochastic": "none", "filename": mitsuba_btf.memory_source(m)})
    tex, flat, wi, wo = _grid_points(rng, N_POINTS, h * w)
    ip, it, ia, ib = np.unravel_index(flat, param.GRID_SHAPE)
    y, c = codebooks.decode_at(m, tex, ip, it, ia, ib)
    want = colour.lum_chroma_to_rgb(y, c, m.colour_model)
    got = batch.eval_batch(b, batch.texel_centres(tex, h, w), wi, wo)
    np.testing.assert_allclose(got, want, rtol=2e-5, atol=1e-6)
    # Sharing really happened: texels 0 and 1 decode the same chain up to their scale.
    assert m.texel_index[0] == m.texel_index[1]


@pytest.mark.parametrize("dtype", ["float32", "float16"])
def test03_resampled_file_equals_tensor_at_grid_points(variant, tmp_path, dtype):
    mi = _mitsuba()
    from mitsuba_btf import batch

    h, w = 3, 2
    btf = batch.analytic_btf(h, w, seed=3)
    btf.data = btf.data.astype(dtype)  # float16 files stay half floats on the device
    path = tmp_path / "analytic.btfc"
    container.save_btf(path, btf)
    b = mi.load_dict({"type": "btf", "stochastic": "none", "filename": str(path)})
    rng = np.random.default_rng(0)
    tex, flat, wi, wo = _grid_points(rng, N_POINTS, h * w)
    want = btf.data.reshape(h * w, -1, 3)[tex, flat].astype(np.float64)
    got = batch.eval_batch(b, batch.texel_centres(tex, h, w), wi, wo)
    np.testing.assert_allclose(got, want, rtol=2e-5, atol=1e-6)


def test03b_half_tables_widen_every_finite_half_exactly():
    """Every finite float16 bit pattern, gathered from a HalfTable (odd length: padded), equals numpy's widening."""
    import drjit as dr
    import mitsuba as mi

    mi.set_variant(JIT_VARIANT)
    from mitsuba_btf import interpolate, tables

    bits = np.arange(2 ** 16, dtype=np.uint16)
    h = bits.view(np.float16)
    h = h[np.isfinite(h)][:-1]                      # odd length
    t = tables.HalfTable(h)
    idx = np.random.default_rng(1).permutation(len(h)).astype(np.uint32)
    got = np.asarray(interpolate.gather(t, mi.UInt32(idx), True))
    np.testing.assert_array_equal(got, h[idx].astype(np.float32))
    # inactive lanes read 0, as dr.gather does
    off = np.asarray(interpolate.gather(t, mi.UInt32(idx[:8]), mi.Bool(False)))
    np.testing.assert_array_equal(off, np.zeros(8, np.float32))
    dr.flush_malloc_cache()


def _padded_interpolator(tensor):
    """Independent multilinear interpolator of one texel's (16, 7, 11, 11, 3) tensor."""
    from scipy.interpolate import RegularGridInterpolator

    padded = np.concatenate([tensor, tensor[:1]], axis=0)  # phi_v periodic: sample 16 == sample 0
    axes = (np.arange(17.0), np.arange(7.0), np.arange(11.0), np.arange(11.0))
    return RegularGridInterpolator(axes, padded, method="linear")


def test04_interpolation_between_grid_points_is_multilinear(variant):
    mi = _mitsuba()
    import mitsuba_btf
    from mitsuba_btf import batch

    rng = np.random.default_rng(4)
    btf = batch.analytic_btf(1, 1, seed=4)
    b = mi.load_dict({"type": "btf", "stochastic": "none", "filename": mitsuba_btf.memory_source(btf)})
    m = codebooks.build_exact(btf.data.reshape(1, *param.GRID_SHAPE, 3), 1, 1, scheme=2)
    bm = mi.load_dict({"type": "btf", "stochastic": "none", "filename": mitsuba_btf.memory_source(m)})
    # Random directions above the horizon, theta_v < 90 deg.
    n = N_POINTS
    phi_v = rng.uniform(0, 2 * np.pi, n)
    theta_v = rng.uniform(0.02, 1.5, n)
    alpha = rng.uniform(-1.5, 1.5, n)
    u = rng.uniform(-0.97, 0.97, n)
    wi, wo = param.angles_to_view_light(phi_v, theta_v, alpha, u)
    wi, wo = np.stack(wi, -1), np.stack(wo, -1)
    g = np.stack(param.angles_to_grid(phi_v, theta_v, alpha, u), axis=-1)
    want = _padded_interpolator(btf.data[0, 0])(g)
    uv = np.full((n, 2), 0.5)
    np.testing.assert_allclose(batch.eval_batch(b, uv, wi, wo), want, rtol=1e-4, atol=1e-6)
    # The MLVQ path interpolates the same way (exact codebooks of the same tensor).
    np.testing.assert_allclose(batch.eval_batch(bm, uv, wi, wo), want, rtol=1e-4, atol=1e-6)


def test05_below_horizon_is_zero_and_tiling_wraps(variant):
    mi = _mitsuba()
    import mitsuba_btf
    from mitsuba_btf import batch

    h, w = 2, 2
    btf = batch.analytic_btf(h, w, seed=5)
    fn = mitsuba_btf.memory_source(btf)
    b = mi.load_dict({"type": "btf", "stochastic": "none", "filename": fn})
    up = np.array([[0.3, 0.2, 0.9]]) / np.linalg.norm([0.3, 0.2, 0.9])
    down = up * np.array([1, 1, -1])
    uv = np.array([[0.25, 0.75]])
    assert np.all(batch.eval_batch(b, uv, up, down) == 0)
    assert np.all(batch.eval_batch(b, uv, down, up) == 0)
    v = batch.eval_batch(b, uv, up, up)
    assert np.all(v > 0)
    # Wrap-around: uv + integers selects the same texel; negative uv wraps too.
    np.testing.assert_array_equal(batch.eval_batch(b, uv + [[3.0, -2.0]], up, up), v)
    # tile=2 maps uv (0.125, 0.375) onto the texel of (0.25, 0.75); scale multiplies.
    bt = mi.load_dict({"type": "btf", "stochastic": "none", "filename": fn, "tile": 2.0, "scale": 3.0})
    np.testing.assert_allclose(batch.eval_batch(bt, [[0.125, 0.375]], up, up), 3.0 * v, rtol=1e-6)
    # to_uv: a translation by half a texel column picks the neighbouring texel (1, 0) of (0, 0).
    tr = mi.ScalarTransform4f().translate([0.5, 0.0, 0.0])
    bu = mi.load_dict({"type": "btf", "stochastic": "none", "filename": fn, "to_uv": tr})
    got = batch.eval_batch(bu, uv, up, up)
    np.testing.assert_allclose(got, batch.eval_batch(b, [[0.75, 0.75]], up, up), rtol=1e-6)
    assert not np.allclose(got, v)


def test06_bad_files_are_refused_with_a_clear_message(tmp_path):
    import mitsuba as mi

    mi.set_variant("scalar_rgb")
    import mitsuba_btf  # noqa: F401

    measured = container.BTF(
        data=np.zeros((1, 1, 2, 2, 3), np.float32), kind="measured",
        views=np.array([[0.1, 0.0], [0.2, 0.0]]), lights=np.array([[0.1, 0.0], [0.2, 0.0]]))
    path = tmp_path / "measured.btfc"
    container.save_btf(path, measured)
    with pytest.raises(Exception) as e:
        mi.load_dict({"type": "btf", "stochastic": "none", "filename": str(path)})
    msg = str(e.value)
    assert "measured.btfc" in msg and "resampled" in msg
    other = tmp_path / "x.png"
    other.write_bytes(b"\x89PNG")
    with pytest.raises(Exception) as e:
        mi.load_dict({"type": "btf", "stochastic": "none", "filename": str(other)})
    assert "x.png" in str(e.value) and ".mlvq" in str(e.value)
    with pytest.raises(Exception) as e:
        mi.load_dict({"type": "btf"})
    assert "filename" in str(e.value)


def _write_mlvq(tmp_path, scheme=2, name="analytic.mlvq"):
    from btfcore import mlvq_format
    from mitsuba_btf import batch

    h, w = 2, 2
    rgb = batch.analytic_rgb(h, w, seed=7)
    path = tmp_path / name
    mlvq_format.write_mlvq(path, _shared_mlvq(rgb, h, w, scheme))
    return path, mlvq_format.read_mlvq(path)


@pytest.mark.parametrize("scheme", [1, 4])
def test07_mlvq_file_eval_equals_numpy_decoder_of_the_file(variant, tmp_path, scheme):
    mi = _mitsuba()
    from mitsuba_btf import batch

    path, m = _write_mlvq(tmp_path, scheme)
    b = mi.load_dict({"type": "btf", "stochastic": "none", "filename": str(path)})
    rng = np.random.default_rng(7)
    tex, flat, wi, wo = _grid_points(rng, N_POINTS, m.n_texels)
    y, c = codebooks.decode_at(m, tex, *np.unravel_index(flat, param.GRID_SHAPE))
    want = colour.lum_chroma_to_rgb(y, c, m.colour_model)
    got = batch.eval_batch(b, batch.texel_centres(tex, m.height, m.width), wi, wo)
    np.testing.assert_allclose(got, want, rtol=2e-5, atol=1e-6)


def _rewrite_header(path, out, **changes):
    """Copy a .mlvq file with header fields changed (length and CRC kept consistent)."""
    import json
    import struct
    import zlib

    raw = path.read_bytes()
    magic, version, reserved, n, _ = struct.unpack_from("<4sHHII", raw)
    header = json.loads(raw[16:16 + n])
    version = changes.pop("version", version)
    header.update(changes)
    hb = json.dumps(header).encode()
    out.write_bytes(struct.pack("<4sHHII", magic, version, reserved, len(hb), zlib.crc32(hb)) + hb + raw[16 + n:])
    return out


def test08_unknown_version_or_parameterization_is_refused_naming_both(tmp_path):
    import mitsuba as mi

    mi.set_variant("scalar_rgb")
    import mitsuba_btf  # noqa: F401

    path, _ = _write_mlvq(tmp_path)
    for field, out, change in (
            ("version", "v7.mlvq", {"version": 7}),
            ("parameterization", "grid.mlvq", {"parameterization": "hfm10-24x9x13x13"})):
        bad = _rewrite_header(path, tmp_path / out, **change)
        with pytest.raises(RuntimeError) as e:
            mi.load_dict({"type": "btf", "stochastic": "none", "filename": str(bad)})
        msg = str(e.value)
        assert out in msg and field in msg, msg
        assert "version 1" in msg and "hfm10-16x7x11x11" in msg, msg  # what the plugin understands
        found = str(change[field])
        assert found in msg, msg  # and what the file says


@pytest.mark.parametrize("defect", ["index", "texel_index", "nan_scale", "negative_value"])
def test09_codebooks_that_could_gather_out_of_bounds_are_refused(defect):
    import mitsuba as mi

    mi.set_variant(JIT_VARIANT)
    import mitsuba_btf
    from btfcore.errors import BTFFormatError
    from mitsuba_btf import batch

    m = codebooks.build_exact(batch.analytic_rgb(1, 2), 1, 2, scheme=2)
    if defect == "index":
        m.lum[2].index[3, 4] = m.lum_values.shape[0]  # one past the end of P1
        field = "P2.index"
    elif defect == "texel_index":
        m.texel_index[1] = 10 ** 6
        field = "texels.index"
    elif defect == "nan_scale":
        m.upper[3].scale[0, 0] = np.nan
        field = "U3.scale"
    else:
        m.lum_values[0, 0] = -1.0
        field = "P1"
    with pytest.raises(BTFFormatError) as e:
        mitsuba_btf.memory_source(m)
    assert field in str(e.value)


def test10_docs_mirror_the_docstring_parameters():
    import re

    from mitsuba_btf import bsdf

    names = re.findall(r"^ \* - (\w+)$", bsdf.__doc__, re.M)
    assert names == ["filename", "to_uv", "tile", "scale", "filter_type", "stochastic", "mipmap"]
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    doc = open(os.path.join(root, "docs", "plugin.md"), encoding="utf-8").read()
    for n in names:
        assert f"| `{n}` " in doc, n


def test11_non_finite_inputs_never_index_out_of_bounds(variant):
    mi = _mitsuba()
    import mitsuba_btf
    from mitsuba_btf import batch

    b = mi.load_dict({"type": "btf", "stochastic": "none", "filename": mitsuba_btf.memory_source(batch.analytic_btf(2, 2))})
    nan, inf = float("nan"), float("inf")
    uv = np.array([[nan, 0.5], [inf, -inf], [1e30, -1e30], [0.5, 0.5]])
    up = np.array([0.0, 0.0, 1.0])
    wi = np.array([up, up, up, [nan, nan, nan]])
    v = batch.eval_batch(b, uv, wi, np.repeat(up[None], 4, 0))
    assert v.shape == (4, 3)  # no crash; finite where the directions are finite
    assert np.all(np.isfinite(v[:3]))


def test12_corrupted_mlvq_files_load_cleanly_or_are_refused(tmp_path):
    """Issue 6 item 3 from the plugin's side: random byte flips and truncations of a .mlvq either
    load (and then every evaluation is finite: no out-of-range gather) or are refused with the
    one-line ``btf: <file>: <field>: expected ..., found ...`` message.  60 cases."""
    from hypothesis import HealthCheck, given, settings
    from hypothesis import strategies as st

    import mitsuba as mi

    mi.set_variant(JIT_VARIANT)
    import mitsuba_btf  # noqa: F401
    from mitsuba_btf import batch

    path, _ = _write_mlvq(tmp_path, scheme=3, name="good.mlvq")
    raw = path.read_bytes()
    rng = np.random.default_rng(12)
    n = 256
    wi = np.stack(param.spherical_to_local(rng.uniform(0, 1.4, n), rng.uniform(0, 6.28, n)), -1)
    wo = np.stack(param.spherical_to_local(rng.uniform(0, 1.4, n), rng.uniform(0, 6.28, n)), -1)
    uv = rng.random((n, 2))
    bad = tmp_path / "bad.mlvq"

    @settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
    @given(flips=st.lists(st.tuples(st.integers(0, len(raw) - 1), st.integers(1, 255)), max_size=4),
           cut=st.one_of(st.none(), st.integers(0, len(raw) - 1)))
    def check(flips, cut):
        data = bytearray(raw)
        for pos, x in flips:
            data[pos] ^= x
        if cut is not None:
            data = data[:cut]
        bad.write_bytes(bytes(data))
        try:
            b = mi.load_dict({"type": "btf", "stochastic": "none", "filename": str(bad)})
        except RuntimeError as e:
            assert "btf: " in str(e) and "bad.mlvq" in str(e), str(e)[-300:]
            return
        assert np.all(np.isfinite(batch.eval_batch(b, uv, wi, wo)))

    check()
