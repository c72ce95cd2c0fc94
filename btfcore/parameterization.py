"""Directions and the MLVQ parameterization: the single source of truth.

Both the compressor (numpy) and the Mitsuba plugin (Dr.Jit) use the formulas
below; they are written once against a tiny array namespace (:data:`NUMPY` or
:func:`drjit_ops`) so there is no second copy of any formula.

Conventions
-----------
* Directions live in Mitsuba's local shading frame: ``z`` is the surface
  normal, a direction with polar angle theta and azimuth phi is
  ``(sin theta cos phi, sin theta sin phi, cos theta)``, phi counter-clockwise
  from ``+x`` (the shading frame's ``s`` axis, i.e. the texture's ``u`` axis).
* The *view* direction points from the surface to the camera (Mitsuba's
  ``si.wi``), the *light* direction from the surface to the light (``wo``).
* UBO azimuths run clockwise: ``phi_local = -phi_ubo (mod 360 deg)``
  (:func:`ubo_to_local`).

The grid (HFM10, from the authors' decoder)
-------------------------------------------
Four axes per texel, outermost first: ``phi_v`` (16 samples, 22.5 deg steps,
periodic), ``theta_v`` (7 samples, 0..90 deg in 15 deg steps), ``alpha`` (11,
uniform in [-90, 90] deg) and ``beta`` (11, uniform in ``sin beta`` over
[-1, 1]).  The light is expressed in a frame rotated by the view azimuth,
``phi' = phi_l - phi_v - 90 deg``; with ``x' = cos phi' sin theta_l``,
``y' = sin phi' sin theta_l``: ``beta = asin(x')``, ``alpha = asin(y'/cos beta)``.
The inverse is ``(sin beta, sin alpha cos beta, cos alpha cos beta)`` in the
rotated frame.  The view's mirror direction lands at ``beta = 0, alpha = theta_v``.

The ``(alpha, u = sin beta)`` map is equal-area (``d omega = d alpha du``), so a
density over ``(alpha, u)`` is a density over solid angle; its total area is
``pi * 2 = 2 pi``.
"""
from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np

# --------------------------------------------------------------------------- grid
N_PHI_V, N_THETA_V, N_ALPHA, N_BETA = 16, 7, 11, 11
GRID_SHAPE = (N_PHI_V, N_THETA_V, N_ALPHA, N_BETA)
N_GRID = N_PHI_V * N_THETA_V * N_ALPHA * N_BETA  # 13,552 samples per texel

#: Vector length at each MLVQ level (level 1 = beta, ..., level 4 = phi_v).
LEVEL_DIMS = {1: N_BETA, 2: N_ALPHA, 3: N_THETA_V, 4: N_PHI_V}
#: Axis of the (phi_v, theta_v, alpha, beta) tensor that each level spans.
LEVEL_AXIS = {4: 0, 3: 1, 2: 2, 1: 3}

D_PHI_V = 2.0 * math.pi / N_PHI_V          # 22.5 deg, periodic
D_THETA_V = math.radians(15.0)            # 0 .. 90 deg
D_ALPHA = math.pi / (N_ALPHA - 1)         # 18 deg over [-90, 90]
D_U = 2.0 / (N_BETA - 1)                  # sin(beta) over [-1, 1]

PHI_V = np.arange(N_PHI_V) * D_PHI_V
THETA_V = np.arange(N_THETA_V) * D_THETA_V
ALPHA = -0.5 * math.pi + np.arange(N_ALPHA) * D_ALPHA
SIN_BETA = -1.0 + np.arange(N_BETA) * D_U
BETA = np.arcsin(SIN_BETA)

#: Largest theta measured by UBO2003/UBO2014; grid views beyond it are extrapolated.
MEASURED_THETA_MAX = math.radians(75.0)


# ------------------------------------------------------------- array namespaces
NUMPY = SimpleNamespace(
    sqrt=lambda x: np.sqrt(np.maximum(x, 0.0)),
    atan2=np.arctan2,
    acos=lambda x: np.arccos(np.clip(x, -1.0, 1.0)),
    clip=np.clip,
    where=np.where,
    sin=np.sin,
    cos=np.cos,
    floor=np.floor,
)


def drjit_ops():
    """Return the Dr.Jit twin of :data:`NUMPY` (imported lazily: drjit is heavy)."""
    import drjit as dr

    return SimpleNamespace(
        sqrt=dr.safe_sqrt,
        atan2=dr.atan2,
        acos=dr.safe_acos,
        clip=dr.clip,
        where=dr.select,
        sin=dr.sin,
        cos=dr.cos,
        floor=dr.floor,
    )


# --------------------------------------------------------------- angle helpers
def spherical_to_local(theta, phi, xp=NUMPY):
    """Unit vector ``(x, y, z)`` of polar angle ``theta`` and azimuth ``phi`` (radians)."""
    st = xp.sin(theta)
    return st * xp.cos(phi), st * xp.sin(phi), xp.cos(theta)


def local_to_spherical(x, y, z, xp=NUMPY):
    """``(theta, phi)`` of a local direction, ``phi`` in ``[0, 2 pi)``."""
    theta = xp.acos(z)
    phi = xp.atan2(y, x)
    phi = xp.where(phi < 0, phi + 2.0 * math.pi, phi)
    return theta, phi


def ubo_to_local(theta_deg, phi_deg):
    """UBO angles in degrees (clockwise azimuth) to local ``(theta, phi)`` in radians."""
    theta = np.radians(np.asarray(theta_deg, dtype=np.float64))
    phi = np.radians((-np.asarray(phi_deg, dtype=np.float64)) % 360.0)
    return theta, phi


def local_to_ubo(theta, phi):
    """Local ``(theta, phi)`` in radians to UBO degrees (clockwise azimuth)."""
    return np.degrees(theta), (-np.degrees(phi)) % 360.0


# ------------------------------------------------------- measured direction sets
def _rings(thetas_deg, counts):
    theta, phi = [], []
    for t, n in zip(thetas_deg, counts):
        for k in range(n):
            theta.append(t)
            phi.append(360.0 * k / n)
    return np.array(theta), np.array(phi)


#: UBO2003: 81 directions, (theta, phi) in UBO degrees (clockwise azimuth).
UBO2003_THETA_DEG, UBO2003_PHI_DEG = _rings([0, 15, 30, 45, 60, 75], [1, 6, 12, 18, 20, 24])
#: UBO2014: 151 directions, (theta, phi) in UBO degrees.
UBO2014_THETA_DEG, UBO2014_PHI_DEG = _rings(
    [0, 11, 23.5, 30, 37.5, 45, 52.5, 60, 67.5, 75], [1, 6, 12, 12, 12, 18, 18, 24, 24, 24]
)


def direction_set(name: str) -> np.ndarray:
    """Unit vectors (N, 3) in the local frame of a named measured direction set.

    Parameters
    ----------
    name : {"ubo2003", "ubo2014"}
    """
    table = {
        "ubo2003": (UBO2003_THETA_DEG, UBO2003_PHI_DEG),
        "ubo2014": (UBO2014_THETA_DEG, UBO2014_PHI_DEG),
    }
    if name not in table:
        raise KeyError(f"unknown direction set {name!r}; known: {sorted(table)}")
    theta, phi = ubo_to_local(*table[name])
    return np.stack(spherical_to_local(theta, phi), axis=-1)


# ----------------------------------------------------- (view, light) <-> grid
def view_light_to_angles(wi, wo, xp=NUMPY):
    """Map local view ``wi`` and light ``wo`` (tuples of x, y, z arrays) to grid angles.

    Returns
    -------
    phi_v, theta_v, alpha, u : arrays
        ``phi_v`` in ``[0, 2 pi)``, ``theta_v`` in ``[0, pi]``, ``alpha`` in
        ``[-pi, pi]`` (in ``[-pi/2, pi/2]`` for lights above the horizon) and
        ``u = sin(beta)`` in ``[-1, 1]``.
    """
    vx, vy, vz = wi
    lx, ly, lz = wo
    theta_v, phi_v = local_to_spherical(vx, vy, vz, xp)
    # Rotate the light by -(phi_v + 90 deg): cos(phi_v + 90) = -sin(phi_v), sin(...) = cos(phi_v).
    # sin and cos of phi_v = atan2(vy, vx) are vy / r and vx / r (no trigonometry: the
    # plugin runs this per lookup); at the pole (r = 0) atan2 gives phi_v = 0: sin 0, cos 1.
    r = xp.sqrt(vx * vx + vy * vy)
    pole = r <= 0.0
    inv_r = 1.0 / xp.where(pole, 1.0, r)
    c = xp.where(pole, 0.0, -vy * inv_r)
    s = xp.where(pole, 1.0, vx * inv_r)
    xr = lx * c + ly * s
    yr = -lx * s + ly * c
    u = xp.clip(xr, -1.0, 1.0)
    alpha = xp.atan2(yr, lz)  # = asin(y' / cos(beta)) for lz >= 0, robust at the poles
    return phi_v, theta_v, alpha, u


def angles_to_grid(phi_v, theta_v, alpha, u):
    """Continuous grid coordinates (float sample indices) of grid angles.

    ``phi_v`` is periodic in ``[0, 16)``; ``theta_v`` is in ``[0, 6]`` only
    for views above the horizon (callers clamp); ``alpha`` and ``beta`` are
    in ``[0, 10]`` for lights above the horizon.  Works for numpy and Dr.Jit
    arrays alike (only arithmetic).
    """
    return (
        phi_v * (1.0 / D_PHI_V),
        theta_v * (1.0 / D_THETA_V),
        (alpha + 0.5 * math.pi) * (1.0 / D_ALPHA),
        (u + 1.0) * (1.0 / D_U),
    )


def view_light_to_grid(wi, wo, xp=NUMPY):
    """Continuous grid coordinates ``(i_phi, i_theta, i_alpha, i_beta)`` of (view, light)."""
    return angles_to_grid(*view_light_to_angles(wi, wo, xp))


def angles_to_view_light(phi_v, theta_v, alpha, u, xp=NUMPY):
    """Inverse of :func:`view_light_to_angles`: local ``wi`` and ``wo`` as (x, y, z) tuples."""
    wi = spherical_to_local(theta_v, phi_v, xp)
    cb = xp.sqrt(1.0 - u * u)
    xr, yr, zr = u, xp.sin(alpha) * cb, xp.cos(alpha) * cb
    c = -xp.sin(phi_v)
    s = xp.cos(phi_v)
    lx = xr * c - yr * s
    ly = xr * s + yr * c
    return wi, (lx, ly, zr)


def grid_directions():
    """View and light directions of every grid sample.

    Returns
    -------
    wi, wo : ndarray, shape (16, 7, 11, 11, 3)
        Local unit vectors, float64.
    """
    P, T, A, U = np.meshgrid(PHI_V, THETA_V, ALPHA, SIN_BETA, indexing="ij")
    wi, wo = angles_to_view_light(P, T, A, U)
    return np.stack(wi, axis=-1), np.stack(wo, axis=-1)
