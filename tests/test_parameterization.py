"""The (phi_v, theta_v, alpha, u = sin beta) grid and its maps to and from (view, light).

Expectations are closed forms: the mirror direction, the inverse map written
out from mlvq-reference.md section 2, the equal-area property (uniform
directions give uniform (alpha, u)), the UBO ring counts.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from btfcore import parameterization as param


def _hemisphere(n, seed=0, upper=True):
    """Uniform directions over the upper hemisphere (z >= 0), as (x, y, z) arrays."""
    rng = np.random.default_rng(seed)
    z = rng.random(n) if upper else rng.uniform(-1, 1, n)
    phi = rng.uniform(0, 2 * math.pi, n)
    r = np.sqrt(1 - z * z)
    return r * np.cos(phi), r * np.sin(phi), z


def test01_direction_sets():
    for name, n, rings in (("ubo2003", 81, [1, 6, 12, 18, 20, 24]),
                           ("ubo2014", 151, [1, 6, 12, 12, 12, 18, 18, 24, 24, 24])):
        d = param.direction_set(name)
        assert d.shape == (n, 3)
        np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0, atol=1e-12)
        theta = np.degrees(np.arccos(np.clip(d[:, 2], -1, 1)))
        _, counts = np.unique(np.round(theta, 6), return_counts=True)
        assert counts.tolist() == rings
        assert theta.max() == pytest.approx(75.0)
        assert len(np.unique(np.round(d, 9), axis=0)) == n      # no direction twice
    with pytest.raises(KeyError):
        param.direction_set("ubo1999")


def test02_ubo_azimuth_runs_clockwise():
    theta, phi = param.ubo_to_local(45.0, 90.0)
    assert phi == pytest.approx(math.radians(270.0))          # 90 deg clockwise = -90 deg
    x, y, z = param.spherical_to_local(theta, phi)
    assert (x, y) == pytest.approx((0.0, -math.sin(math.radians(45))), abs=1e-12)
    t2, p2 = param.local_to_ubo(theta, phi)
    assert (t2, p2) == pytest.approx((45.0, 90.0))


def test03_grid_axes():
    assert param.GRID_SHAPE == (16, 7, 11, 11) and param.N_GRID == 13552
    np.testing.assert_allclose(np.degrees(param.PHI_V), np.arange(16) * 22.5)
    np.testing.assert_allclose(np.degrees(param.THETA_V), np.arange(7) * 15.0)
    np.testing.assert_allclose(np.degrees(param.ALPHA), np.linspace(-90, 90, 11))
    np.testing.assert_allclose(param.SIN_BETA, np.linspace(-1, 1, 11))


def test04_angles_round_trip():
    rng = np.random.default_rng(4)
    n = 2000
    phi_v = rng.uniform(0, 2 * math.pi, n)
    theta_v = rng.uniform(0.01, math.pi / 2, n)               # phi_v is undefined at the pole
    alpha = rng.uniform(-math.pi / 2, math.pi / 2, n)
    u = rng.uniform(-0.999, 0.999, n)
    wi, wo = param.angles_to_view_light(phi_v, theta_v, alpha, u)
    np.testing.assert_allclose(sum(c * c for c in wo), 1.0, atol=1e-12)
    assert np.all(wo[2] >= 0)                                # |alpha| <= 90 deg: light above the horizon
    back = param.view_light_to_angles(wi, wo)
    for got, want in zip(back, (phi_v, theta_v, alpha, u)):
        np.testing.assert_allclose(got, want, atol=1e-9)


def test05_directions_round_trip_and_the_inverse_formula():
    wi = _hemisphere(2000, 5)
    wo = _hemisphere(2000, 6)
    phi_v, theta_v, alpha, u = param.view_light_to_angles(wi, wo)
    wi2, wo2 = param.angles_to_view_light(phi_v, theta_v, alpha, u)
    np.testing.assert_allclose(np.stack(wi2), np.stack(wi), atol=1e-9)
    np.testing.assert_allclose(np.stack(wo2), np.stack(wo), atol=1e-9)
    # The reference's forward map, written out: phi' = phi_l - phi_v - 90 deg, beta = asin(x'),
    # alpha = asin(y' / cos beta).
    theta_l = np.arccos(wo[2])
    phi_l = np.arctan2(wo[1], wo[0])
    p = phi_l - phi_v - math.pi / 2
    x, y = np.cos(p) * np.sin(theta_l), np.sin(p) * np.sin(theta_l)
    np.testing.assert_allclose(u, x, atol=1e-12)
    np.testing.assert_allclose(alpha, np.arcsin(np.clip(y / np.sqrt(1 - x * x), -1, 1)), atol=1e-7)


def test06_mirror_direction_lands_at_beta0_alpha_theta_v():
    wi = _hemisphere(500, 7)
    mirror = (-wi[0], -wi[1], wi[2])
    phi_v, theta_v, alpha, u = param.view_light_to_angles(wi, mirror)
    np.testing.assert_allclose(u, 0.0, atol=1e-12)
    np.testing.assert_allclose(alpha, theta_v, atol=1e-9)
    gp, gt, ga, gb = param.view_light_to_grid(wi, mirror)
    np.testing.assert_allclose(gb, 5.0, atol=1e-9)            # the middle beta sample
    # On the grid's own theta_v samples, the mirror is exactly an alpha sample: alpha index 5 + theta_v / 18 deg.
    for k, t in enumerate(param.THETA_V[:6]):
        v = param.spherical_to_local(t, 0.3)
        _, _, ga, _ = param.view_light_to_grid(v, (-v[0], -v[1], v[2]))
        assert ga == pytest.approx(5 + k * 15 / 18)


def test07_upper_hemisphere_maps_inside_the_grid():
    wi = _hemisphere(20000, 8)
    wo = _hemisphere(20000, 9)
    # Include the edges: the poles and the horizon.
    wi = tuple(np.concatenate([c, e]) for c, e in zip(wi, ([0, 1, 0, 0], [0, 0, 1, -1], [1, 0, 0, 0])))
    wo = tuple(np.concatenate([c, e]) for c, e in zip(wo, ([0, 0, 1, -1], [0, 1, 0, 0], [1, 0, 0, 0])))
    gp, gt, ga, gb = param.view_light_to_grid(wi, wo)
    assert np.all((gp >= 0) & (gp < 16))
    assert np.all((gt >= 0) & (gt <= 6 + 1e-9))
    assert np.all((ga >= -1e-9) & (ga <= 10 + 1e-9))
    assert np.all((gb >= -1e-9) & (gb <= 10 + 1e-9))
    # Lights below the horizon leave the alpha range: the map does not hide them.
    below = _hemisphere(1000, 10)
    _, _, ga, _ = param.view_light_to_grid(_hemisphere(1000, 11), (below[0], below[1], -below[2]))
    assert np.all((ga < 0) | (ga > 10))


def test08_alpha_u_is_equal_area():
    # Uniform directions over the hemisphere (density 1 / 2 pi) must give uniform (alpha, u) (density 1 / 2 pi).
    n = 200000
    wi = _hemisphere(n, 12)
    wo = _hemisphere(n, 13)
    _, _, alpha, u = param.view_light_to_angles(wi, wo)
    hist, _, _ = np.histogram2d(alpha, u, bins=(6, 6), range=((-math.pi / 2, math.pi / 2), (-1, 1)))
    expect = n / 36
    # Poisson counts: 5 standard deviations.
    assert np.abs(hist - expect).max() < 5 * math.sqrt(expect), hist


def test09_grid_directions_match_the_axes():
    wi, wo = param.grid_directions()
    assert wi.shape == wo.shape == (16, 7, 11, 11, 3)
    gp, gt, ga, gb = param.view_light_to_grid(tuple(np.moveaxis(wi, -1, 0)), tuple(np.moveaxis(wo, -1, 0)))
    P, T, A, B = np.meshgrid(*(np.arange(n) for n in param.GRID_SHAPE), indexing="ij")
    # At theta_v = 0 the 16 phi_v samples share one view and the map returns phi_v = 0, so the
    # light's rotated frame (hence alpha, u) differs there: compare away from the pole.
    ok = T > 0
    np.testing.assert_allclose(gp[ok], P[ok], atol=1e-9)
    np.testing.assert_allclose(gt, T, atol=1e-9)
    inner = ok & (B > 0) & (B < 10)                             # alpha is undefined at u = +-1
    np.testing.assert_allclose(ga[inner], A[inner], atol=1e-7)
    np.testing.assert_allclose(gb[ok], B[ok], atol=1e-9)


def test10_drjit_twin_agrees_with_numpy(variant):
    import mitsuba as mi

    wi = _hemisphere(64, 14)
    wo = _hemisphere(64, 15)
    want = param.view_light_to_grid(wi, wo)
    xp = param.drjit_ops()
    if variant.startswith("scalar"):
        got = [[], [], [], []]
        for k in range(64):
            g = param.view_light_to_grid(tuple(mi.Float(c[k]) for c in wi), tuple(mi.Float(c[k]) for c in wo), xp)
            for a, v in zip(got, g):
                a.append(float(v))
        got = [np.array(a) for a in got]
    else:
        g = param.view_light_to_grid(tuple(mi.Float(c) for c in wi), tuple(mi.Float(c) for c in wo), xp)
        got = [np.array(v) for v in g]
    for a, b in zip(got, want):
        np.testing.assert_allclose(a, b, atol=2e-4)              # single precision
