"""The project's rendered materials: six tileable micro-geometries with spatially varying BSDFs.

Each material is a periodic height field (one tile = one period of the BTF's
texel grid, see :mod:`compressor.synth.geometry`) whose grid cells carry a
label choosing one of a few Mitsuba BSDFs, and whose vertices carry a colour
that the BSDFs read as a texture (the :data:`COLOUR` placeholder, replaced by a
wrapping bitmap of the tile's colours when the scene is built).  Geometry and colour
depend only on the material (a fixed geometry seed), never on the render seed,
so two renders with different seeds differ by Monte Carlo noise alone.

Heights are in tile units; a 32 x 32 texel BTF maps one tile to 32 texels, so a
relief of 0.05 is 1.6 texels high: enough to cast visible shadows at 60-75 deg.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from .geometry import Tile, grid, periodic_noise, smoothstep, worley, wrap

#: White diffuse (albedo 1) under normal light gives 1/pi; LDR materials are
#: exposed so that it reads 0.7 (a well exposed white target), then clamped to [0, 1].
LDR_EXPOSURE = 0.7 * math.pi

#: Placeholder for "this tile's colour" in a BSDF dict; :func:`compressor.synth.render.build_scene`
#: replaces it with a bitmap texture (Mitsuba's ``mesh_attribute`` cannot serve BSDFs that need
#: the texture's mean, such as ``roughplastic``).
COLOUR = {"type": "tile_colour"}


@dataclass
class Material:
    """A named rendered material.

    Attributes
    ----------
    name : str
    description : str
    build : callable ``(n) -> Tile``
        The tile's height field, cell labels and vertex colours on an ``n x n`` grid.
    bsdfs : list of dict
        Mitsuba BSDF dicts, one per label; they read the tile colour via
        :data:`COLOUR`.
    hdr : bool
        High dynamic range: no exposure clamp, stored as float, EXR images.
    exposure : float
        Factor applied to radiance per unit irradiance before storing.
    spp : int
        Default samples (first hits) per texel: a fixed quadrature of the
        texel's footprint (see :func:`compressor.synth.render.sample_points`).
    resolution : int
        Default vertex grid size of one tile.
    bounces : int
        Default indirect paths per sample (see :func:`compressor.synth.render.render_view`);
        the Monte Carlo noise falls as one over its square root (0.7 to 2.5 %
        relative RMS at 4, docs/materials.md).
    """

    name: str
    description: str
    build: Callable[[int], Tile]
    bsdfs: list
    hdr: bool = False
    exposure: float = LDR_EXPOSURE
    spp: int = 16
    resolution: int = 128
    bounces: int = 4


def _torus_d(x, y, cx, cy):
    return wrap(x - cx), wrap(y - cy)


# ------------------------------------------------------------------- fabric
def _fabric(n: int) -> Tile:
    """Plain weave, 4 warp x 4 weft threads per tile, twisted yarn striations."""
    x, y = grid(n)
    k, half_w, r, amp = 4, 0.115, 0.055, 0.028
    # Distance to the nearest warp (runs along y) / weft (runs along x) centre line.
    dx = wrap(x * k - 0.5) / k
    dy = wrap(y * k - 0.5) / k
    i = np.floor(x * k).astype(int)
    j = np.floor(y * k).astype(int)
    # Over/under: warp i is up at weft j when i + j is even (and the weft is down there).
    warp_c = amp * np.cos(np.pi * (k * y - 0.5) + np.pi * i)
    weft_c = -amp * np.cos(np.pi * (k * x - 0.5) + np.pi * j)
    prof_w = np.sqrt(np.clip(1.0 - (dx / half_w) ** 2, 0.0, None))
    prof_f = np.sqrt(np.clip(1.0 - (dy / half_w) ** 2, 0.0, None))
    # Twisted plies: a ridge pattern slanted along each thread.
    twist_w = 0.006 * np.cos(2 * np.pi * (y * 24 + dx / half_w * 1.5))
    twist_f = 0.006 * np.cos(2 * np.pi * (x * 24 + dy / half_w * 1.5))
    hw = np.where(prof_w > 0, warp_c + r * prof_w + twist_w * prof_w, -1.0)
    hf = np.where(prof_f > 0, weft_c + r * prof_f + twist_f * prof_f, -1.0)
    floor = np.full_like(x, -amp - 0.01)
    h = np.maximum(np.maximum(hw, hf), floor)
    labels = np.where(h == hw, 0, np.where(h == hf, 1, 2))
    fuzz = periodic_noise(n, 0.01, 11)
    colour = np.empty((n, n, 3))
    colour[..., :] = np.array([0.42, 0.06, 0.05])
    weft = labels == 1
    colour[weft] = np.array([0.70, 0.64, 0.48])
    colour[labels == 2] = np.array([0.05, 0.04, 0.03])
    colour *= (1.0 + 0.12 * fuzz)[..., None]
    return Tile(h, _cell_labels(labels), np.clip(colour, 0, 1))


def _cell_labels(vertex_labels: np.ndarray) -> np.ndarray:
    """Label of each cell from the label of its lower-left vertex."""
    return vertex_labels.astype(np.int32)


# --------------------------------------------------------------------- wool
def _wool(n: int) -> Tile:
    """Stockinette knit: 2 x 2 stitches per tile, each a V of two fuzzy yarn legs."""
    x, y = grid(n)
    h = np.full_like(x, -0.02)
    labels = np.ones_like(x, dtype=int)
    leg_id = np.full(x.shape, -1)
    cols, rows = 2, 2
    r = 0.07
    for sj in range(rows):
        for si in range(cols):
            cx, cy = (si + 0.5) / cols, (sj + 0.5) / rows
            for side, sgn in enumerate((-1.0, 1.0)):
                lx, ly = _torus_d(x, y, cx + sgn * 0.115, cy)
                ang = sgn * math.radians(28)
                u = lx * math.cos(ang) - ly * math.sin(ang)
                v = lx * math.sin(ang) + ly * math.cos(ang)
                q = (u / 0.11) ** 2 + (v / 0.27) ** 2
                leg = r * np.sqrt(np.clip(1 - q, 0, None)) - 0.02 * (v / 0.27) ** 2
                # Fibres run along the leg: anisotropic noise in the leg frame.
                up = leg > h
                h = np.where(up, leg, h)
                labels = np.where(up & (q < 1), 0, labels)
                leg_id = np.where(up & (q < 1), (sj * cols + si) * 2 + side, leg_id)
    fibres = periodic_noise(n, 0.012, 21, anisotropy=(1.0, 0.35))
    fibres2 = periodic_noise(n, 0.012, 22, anisotropy=(0.35, 1.0))
    fuzz = np.where((leg_id % 2) == 0, fibres, fibres2)
    h = h + 0.006 * fuzz * (labels == 0)
    rng = np.random.default_rng(23)
    leg_tint = 1.0 + 0.15 * rng.standard_normal(2 * cols * rows)
    base = np.array([0.62, 0.50, 0.34])
    colour = base * np.where(leg_id >= 0, leg_tint[np.maximum(leg_id, 0)], 0.55)[..., None]
    colour *= (1.0 + 0.15 * fuzz)[..., None]
    return Tile(h, _cell_labels(labels), np.clip(colour, 0, 1))


# ---------------------------------------------------------------- wallpaper
def _wallpaper(n: int) -> Tile:
    """Embossed vinyl wallpaper: a raised six-petal rosette on printed paper."""
    x, y = grid(n)
    raised = np.zeros_like(x)
    for cx, cy, scale in ((0.5, 0.5, 1.0), (0.0, 0.0, 0.7)):
        dx, dy = _torus_d(x, y, cx, cy)
        rad = np.hypot(dx, dy)
        th = np.arctan2(dy, dx)
        petal = scale * 0.30 * (0.62 + 0.38 * np.cos(6 * th))
        raised = np.maximum(raised, smoothstep(petal + 0.02, petal - 0.02, rad))
        # A dimple in the centre of each rosette.
        raised = raised - 0.6 * smoothstep(0.05 * scale, 0.0, rad)
    paper = periodic_noise(n, 0.008, 31)
    h = 0.03 * np.clip(raised, -1, 1) + 0.0015 * paper
    labels = np.where(raised > 0.5, 0, 1)
    stripes = 0.5 + 0.5 * np.cos(2 * np.pi * 8 * (x + y))
    colour = np.where(labels[..., None] == 0, np.array([0.72, 0.55, 0.22]),
                      np.array([0.78, 0.74, 0.66]) * (0.85 + 0.15 * stripes)[..., None])
    colour = colour * (1.0 + 0.04 * paper)[..., None]
    return Tile(h, _cell_labels(labels), np.clip(colour, 0, 1))


# ------------------------------------------------------------------ leather
def _leather(n: int) -> Tile:
    """Grained leather: rounded Voronoi cells, deep creases, pores."""
    f1, f2, cell = worley(n, 7, 41)
    edge = f2 - f1
    crease = smoothstep(0.0, 0.035, edge)
    pores = periodic_noise(n, 0.006, 42)
    h = 0.035 * np.sqrt(crease) + 0.002 * pores - 0.004 * (f1 * 7) ** 2
    labels = np.where(crease > 0.35, 0, 1)
    rng = np.random.default_rng(43)
    tint = 1.0 + 0.12 * rng.standard_normal(cell.max() + 1)
    colour = np.array([0.30, 0.14, 0.07]) * tint[cell][..., None]
    colour = colour * (0.45 + 0.55 * crease)[..., None] * (1 + 0.1 * pores)[..., None]
    return Tile(h, _cell_labels(labels), np.clip(colour, 0, 1))


# -------------------------------------------------------------------- tiles
def _tiles(n: int) -> Tile:
    """Glazed ceramic tiles, 2 x 2 per period, bevelled, with recessed rough grout."""
    x, y = grid(n)
    k, grout, bevel = 2, 0.035, 0.05
    fx = wrap(x * k) / k  # offset from the grout line (at multiples of 1/k)
    fy = wrap(y * k) / k
    d_edge = np.minimum(np.abs(fx), np.abs(fy))  # distance to the nearest grout centre line
    t = np.clip((d_edge - grout / 2) / bevel, 0, 1)
    top = 0.04 * np.sqrt(1 - (1 - t) ** 2)
    wave = periodic_noise(n, 0.08, 51)
    sand = periodic_noise(n, 0.006, 52)
    tile_mask = d_edge > grout / 2
    h = np.where(tile_mask, top + 0.0015 * wave, -0.004 + 0.002 * sand)
    labels = np.where(tile_mask, 0, 1)
    ti = np.floor(x * k).astype(int)
    tj = np.floor(y * k).astype(int)
    glaze = np.where(((ti + tj) % 2 == 0)[..., None], np.array([0.06, 0.16, 0.45]), np.array([0.80, 0.78, 0.70]))
    colour = np.where(tile_mask[..., None], glaze, np.array([0.40, 0.38, 0.35]) * (1 + 0.15 * sand)[..., None])
    return Tile(h, _cell_labels(labels), np.clip(colour, 0, 1))


# -------------------------------------------------------------------- metal
def _metal(n: int) -> Tile:
    """Hammered copper: overlapping spherical dents, brushed micro-scratches."""
    f1, f2, cell = worley(n, 5, 61, jitter=0.9)
    dent = -0.03 * np.clip(1 - (f1 / 0.16) ** 2, 0, None)
    ridge = 0.004 * smoothstep(0.03, 0.0, f2 - f1)
    brush = periodic_noise(n, 0.004, 62, anisotropy=(0.15, 1.0))
    h = dent + ridge + 0.0012 * brush
    wear = periodic_noise(n, 0.05, 63)
    labels = np.where(wear > 0.6, 1, 0)
    colour = np.ones((n, n, 3)) * (0.9 + 0.06 * brush)[..., None]
    colour[labels == 1] *= np.array([0.55, 0.6, 0.5])
    return Tile(h, _cell_labels(labels), np.clip(colour, 0, 1))


def _diffuse():
    return {"type": "diffuse", "reflectance": COLOUR}


def _plastic(alpha, **kw):
    return {"type": "roughplastic", "distribution": "ggx", "alpha": alpha, "diffuse_reflectance": COLOUR, **kw}


REGISTRY: dict[str, Material] = {
    m.name: m
    for m in [
        Material("fabric", "woven plain-weave cloth, red warp and cream weft yarns with twisted plies",
                 _fabric, [_plastic(0.35, specular_reflectance=0.3), _diffuse(), _diffuse()], spp=16),
        Material("wool", "knitted wool (stockinette), fuzzy V-shaped stitches with sheen",
                 _wool, [{"type": "principled", "base_color": COLOUR, "roughness": 0.85, "sheen": 1.0,
                          "sheen_tint": 0.5, "specular": 0.25}, _diffuse()], spp=16),
        Material("wallpaper", "embossed vinyl wallpaper, glossy gold rosettes on striped paper",
                 _wallpaper, [_plastic(0.12), _diffuse()], spp=16),
        Material("leather", "grained brown leather with creases and pores, satin finish",
                 _leather, [_plastic(0.3), _plastic(0.5, specular_reflectance=0.5)], spp=16),
        Material("tiles", "glazed ceramic tiles (blue and ivory) with bevelled edges and rough grout",
                 _tiles, [_plastic(0.06), _diffuse()], spp=16),
        Material("metal", "hammered copper, rough (GGX 0.18) with a tarnished, rougher patina (HDR)",
                 _metal,
                 [{"type": "roughconductor", "material": "Cu", "distribution": "ggx", "alpha": 0.18,
                   "specular_reflectance": COLOUR},
                  {"type": "roughconductor", "material": "Cu", "distribution": "ggx", "alpha": 0.4,
                   "specular_reflectance": COLOUR}],
                 hdr=True, exposure=1.0, spp=16),
    ]
}

#: Names of the rendered materials (the demo default is ``"wool"``).
MATERIALS: tuple[str, ...] = tuple(REGISTRY)
DEFAULT = "wool"


def get_material(name: str) -> Material:
    """The :class:`Material` called ``name``.

    Raises
    ------
    KeyError
        With a message listing the known names.
    """
    if isinstance(name, Material):
        return name
    try:
        return REGISTRY[name]
    except KeyError:
        raise KeyError(f"unknown material {name!r}; known materials: {', '.join(MATERIALS)}") from None


def flat(albedo=(0.5, 0.5, 0.5), *, bsdf=None, hdr=True, exposure=1.0, resolution=8) -> Material:
    """A flat test material (height 0): a Lambertian of ``albedo`` unless ``bsdf`` is given.

    Its BTF has a closed form (``albedo * cos(theta_l) / pi`` for the diffuse
    case), which the tests use to check the measurement.
    """
    albedo = np.asarray(albedo, dtype=float)

    def build(n):
        return Tile(np.zeros((n, n)), np.zeros((n, n), np.int32), np.broadcast_to(albedo, (n, n, 3)).copy())

    return Material("flat", "flat test surface", build, [bsdf or _diffuse()], hdr=hdr, exposure=exposure,
                    spp=1, resolution=resolution)


def heightfield(height: np.ndarray, albedo=(0.5, 0.5, 0.5), *, bsdf=None, hdr=True, exposure=1.0) -> Material:
    """A test material from an explicit periodic height field (one BSDF, uniform colour)."""
    height = np.asarray(height, dtype=float)
    albedo = np.asarray(albedo, dtype=float)
    n = height.shape[0]

    def build(m):
        if m != n:
            raise ValueError(f"this height field has resolution {n}, asked for {m}")
        return Tile(height, np.zeros((n, n), np.int32), np.broadcast_to(albedo, (n, n, 3)).copy())

    return Material("heightfield", "test height field", build, [bsdf or _diffuse()], hdr=hdr, exposure=exposure,
                    spp=4, resolution=n)
