"""The project's rendered materials: eleven micro-geometries shaped like measured samples.

The first six (wool, fabric, wallpaper, leather, tiles, metal) are the
paper's kinds of sample; five more add what they lack: a narrow specular
highlight (lacquer), deep cast shadows and inter-reflection between raised
parts (pebbles, studs) and anisotropic reflection (satin, brushed).  The
materials are split once into :data:`CALIBRATION` (encoder defaults may be
tuned on them) and :data:`HELD_OUT` (a default is only confirmed there).

Each material is a surface with a fixed texel size, a pattern that repeats
with a *period* (in texels: a stitch, two threads of a weave, a checker of
two tiles...) and slowly varying fields over the whole surface (colour,
height, thread paths, tile placement...), so a 256 x 256 crop holds several
periods, none a copy of another, as a Bonn sample's crop holds several
stitches or tiles.  The surface is periodic with its *world* (256 texels),
so a 256 x 256 BTF tiles without a seam and smaller crops are windows of it
(:mod:`compressor.synth.geometry`).  Geometry and colour depend only on the
material (fixed geometry seeds), never on the render seed, so two renders
with different seeds differ by Monte Carlo noise alone.

Each grid cell carries a label choosing one of a few Mitsuba BSDFs, each vertex
a colour that the BSDFs read as a texture (the :data:`COLOUR` placeholder,
replaced by a bitmap of the window's colours when the scene is built).
Heights are in texels.  docs/materials.md lists period and variation per material.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from .geometry import Surface, Window, lattice_worley, smoothstep, wrap

#: White diffuse (albedo 1) under normal light gives 1/pi; LDR materials are
#: exposed so that it reads 0.7 (a well exposed white target), then clamped to [0, 1].
LDR_EXPOSURE = 0.7 * math.pi

#: Placeholder for "this surface's colour" in a BSDF dict; :func:`compressor.synth.capture.build_scene`
#: replaces it with a bitmap texture (Mitsuba's ``mesh_attribute`` cannot serve BSDFs that need
#: the texture's mean, such as ``roughplastic``).
COLOUR = {"type": "tile_colour"}

#: Period of the whole surface of the named materials (texels): the size of a Bonn sample.
WORLD = 256


@dataclass
class Material:
    """A named rendered material.

    Attributes
    ----------
    name : str
    description : str
    build : callable ``(Window) -> Surface``
        Heights (texels), cell labels and vertex colours over a window.
    bsdfs : list of dict
        Mitsuba BSDF dicts, one per label; they read the surface colour via
        :data:`COLOUR`.
    hdr : bool
        High dynamic range: no exposure clamp, stored as float, EXR images.
    exposure : float
        Factor applied to radiance per unit irradiance before storing.
    spp : int
        Default samples (first hits) per texel: a fixed quadrature of the
        texel's footprint (see :func:`compressor.synth.capture.sample_points`).
    bounces : int
        Default indirect paths per sample (see :func:`compressor.synth.capture.render_view`).
    period : int
        Repeat of the pattern in texels (a whole number of periods per world).
    texel_mm : float
        Size of a texel on the sample (millimetres; sets the scale of the pattern).
    world : int
        Period of the whole surface (texels): crops up to this size are
        windows of one surface; a larger crop uses a world of the next
        multiple (another surface).
    detail : int
        Vertices of the height field per texel.
    variation : str
        What varies between periods (documentation and metadata).
    """

    name: str
    description: str
    build: Callable[[Window], Surface]
    bsdfs: list
    hdr: bool = False
    exposure: float = LDR_EXPOSURE
    spp: int = 16
    bounces: int = 4
    period: int = 64
    texel_mm: float = 0.1
    world: int = WORLD
    detail: int = 4
    variation: str = ""

    def world_for(self, texels: int) -> int:
        """The surface's period for an ``N x N`` crop: ``world``, or its next multiple above ``N``."""
        return self.world * max(1, -(-int(texels) // self.world))


def _hue_field(win: Window, seed: int, wavelength: float, amount: float) -> np.ndarray:
    """A slowly varying colour multiplier ``(m, m, 3)``: brightness and a warm/cool shift of about ``amount``."""
    b = win.noise(wavelength, seed)
    t = win.noise(wavelength * 1.3, seed + 1)
    warm = np.stack([1.0 + 0.5 * t, np.ones_like(t), 1.0 - 0.5 * t], -1)
    return (1.0 + amount * b)[..., None] * (1.0 + amount * (warm - 1.0))


# --------------------------------------------------------------------- wool
def _wool(win: Window) -> Surface:
    """Stockinette knit: one V stitch (two fuzzy yarn legs) per 32 x 32 texel period."""
    x, y = win.xy()
    s = 32.0  # stitch pitch (texels): the period
    # Yarn tension: the stitch lattice wobbles by about a texel over several stitches.
    xw = x + 1.2 * win.noise(90.0, 101)
    yw = y + 1.2 * win.noise(90.0, 102)
    thick = 1.0 + 0.08 * win.noise(110.0, 103)  # slowly varying yarn thickness
    ci = np.floor(xw / s)
    cj = np.floor(yw / s)
    n_st = win.world // 32
    tab = win.table(104, n_st, (2, 4))  # per stitch and leg: tint, width, height, angle
    h = np.full_like(x, -1.3)
    labels = np.ones_like(x, dtype=np.int32)
    leg_tint = np.full_like(x, 0.55)
    leg_side = np.zeros_like(x, dtype=np.int32)
    r = 4.5 * thick
    for dj in (-1, 0, 1):
        for di in (-1, 0, 1):
            si, sj = ci + di, cj + dj
            p = tab[(sj % n_st).astype(np.int64), (si % n_st).astype(np.int64)]  # (..., 2, 4)
            cx, cy = (si + 0.5) * s, (sj + 0.5) * s
            for side, sgn in enumerate((-1.0, 1.0)):
                q_ = p[..., side, :]
                ang = sgn * np.radians(28.0 + 3.0 * q_[..., 3])
                lx = xw - (cx + sgn * 7.4)
                ly = yw - cy
                u = lx * np.cos(ang) - ly * np.sin(ang)
                v = lx * np.sin(ang) + ly * np.cos(ang)
                a_u = 7.0 * thick * (1.0 + 0.06 * q_[..., 1])
                a_v = 17.3
                q = (u / a_u) ** 2 + (v / a_v) ** 2
                leg = r * (1.0 + 0.08 * q_[..., 2]) * np.sqrt(np.clip(1 - q, 0, None)) - 1.3 * (v / a_v) ** 2
                up = (leg > h) & (q < 1)
                h = np.where(up, leg, h)
                labels = np.where(up, 0, labels)
                leg_tint = np.where(up, 1.0 + 0.12 * q_[..., 0], leg_tint)
                leg_side = np.where(up, side, leg_side)
    # Fibres run along the legs: anisotropic noise, different everywhere on the surface.
    fibres = win.noise(1.0, 105, anisotropy=(1.0, 0.35))
    fibres2 = win.noise(1.0, 106, anisotropy=(0.35, 1.0))
    fuzz = np.where(leg_side == 0, fibres, fibres2)
    h = h + 0.12 * fuzz * (labels == 0)
    base = np.array([0.62, 0.50, 0.34])
    colour = base * leg_tint[..., None] * _hue_field(win, 107, 120.0, 0.07)
    colour *= (1.0 + 0.15 * fuzz)[..., None]
    return Surface(h, labels, np.clip(colour, 0, 1))


# ------------------------------------------------------------------- fabric
def _fabric(win: Window) -> Surface:
    """Plain weave: red warp and cream weft threads 16 texels apart, over/under (period 32)."""
    x, y = win.xy()
    t = 16.0  # thread spacing (texels); the weave repeats every two threads
    half_w, r, amp = 7.4, 3.5, 1.8
    # Threads meander: the warp centre lines shift along x, the weft ones along y.
    xw = x + 0.9 * win.noise(70.0, 201)
    yw = y + 0.9 * win.noise(70.0, 202)
    i = np.floor(xw / t).astype(np.int64)  # warp thread index
    j = np.floor(yw / t).astype(np.int64)  # weft thread index
    n_th = win.world // 16
    warp_p = win.table(203, 1, (n_th, 3))[0, 0]  # per warp thread: thickness, tint, twist phase
    weft_p = win.table(204, 1, (n_th, 3))[0, 0]
    wp = warp_p[i % n_th]
    fp = weft_p[j % n_th]
    dx = (xw - (i + 0.5) * t)
    dy = (yw - (j + 0.5) * t)
    hw_w = half_w * (1.0 + 0.07 * wp[..., 0])
    hw_f = half_w * (1.0 + 0.07 * fp[..., 0])
    # Over/under: warp i is up at weft j when i + j is even (and the weft is down there).
    warp_c = amp * np.cos(np.pi * (yw / t - 0.5) + np.pi * i)
    weft_c = -amp * np.cos(np.pi * (xw / t - 0.5) + np.pi * j)
    prof_w = np.sqrt(np.clip(1.0 - (dx / hw_w) ** 2, 0.0, None))
    prof_f = np.sqrt(np.clip(1.0 - (dy / hw_f) ** 2, 0.0, None))
    # Twisted plies: ridges slanted along each thread; the twist phase differs per thread.
    twist_w = 0.38 * np.cos(2 * np.pi * (yw / (t / 6) + dx / hw_w * 1.5 + wp[..., 2]))
    twist_f = 0.38 * np.cos(2 * np.pi * (xw / (t / 6) + dy / hw_f * 1.5 + fp[..., 2]))
    hw = np.where(prof_w > 0, warp_c + r * prof_w + twist_w * prof_w, -1e3)
    hf = np.where(prof_f > 0, weft_c + r * prof_f + twist_f * prof_f, -1e3)
    floor = np.full_like(x, -amp - 0.6)
    h = np.maximum(np.maximum(hw, hf), floor)
    labels = np.where(h == hw, 0, np.where(h == hf, 1, 2)).astype(np.int32)
    fuzz = win.noise(0.6, 205)
    colour = np.empty(x.shape + (3,))
    colour[...] = np.array([0.42, 0.06, 0.05])
    colour *= (1.0 + 0.06 * wp[..., 1])[..., None]
    weft = labels == 1
    colour[weft] = (np.array([0.70, 0.64, 0.48]) * (1.0 + 0.05 * fp[..., 1])[..., None])[weft]
    colour[labels == 2] = np.array([0.05, 0.04, 0.03])
    colour *= _hue_field(win, 206, 100.0, 0.05)
    colour *= (1.0 + 0.12 * fuzz)[..., None]
    return Surface(h, labels, np.clip(colour, 0, 1))


# ---------------------------------------------------------------- wallpaper
def _wallpaper(win: Window) -> Surface:
    """Embossed vinyl wallpaper: raised six-petal rosettes (period 64) on striped paper."""
    x, y = win.xy()
    p = 64.0
    depth = 1.0 + 0.15 * win.noise(100.0, 301)  # embossing pressure varies over the roll
    # The print is registered to the emboss only within about a texel.
    xs = x + 1.2 * win.noise(120.0, 302)
    ys = y + 1.2 * win.noise(120.0, 303)
    pi_, pj = np.floor(x / p), np.floor(y / p)
    n_p = win.world // 64
    tab = win.table(304, n_p, (2, 2))  # per period and rosette: size, rotation
    raised = np.zeros_like(x)
    for dj in (0, 1):
        for di in (0, 1):
            for k, (ox, oy, scale) in enumerate(((0.5, 0.5, 1.0), (0.0, 0.0, 0.7))):
                if k == 0 and (di or dj):
                    continue  # the centre rosette belongs to its own period only
                gi, gj = pi_ + di, pj + dj
                q_ = tab[(gj % n_p).astype(np.int64), (gi % n_p).astype(np.int64), k]
                sc = scale * (1.0 + 0.02 * q_[..., 0])
                ddx = x - (gi + ox) * p
                ddy = y - (gj + oy) * p
                rad = np.hypot(ddx, ddy)
                th = np.arctan2(ddy, ddx) + np.radians(2.0) * q_[..., 1]
                petal = sc * 0.30 * p * (0.62 + 0.38 * np.cos(6 * th))
                raised = np.maximum(raised, smoothstep(petal + 1.3, petal - 1.3, rad))
                raised = raised - 0.6 * smoothstep(0.05 * sc * p, 0.0, rad)  # a dimple in the centre
    paper = win.noise(0.5, 305)
    h = 1.9 * depth * np.clip(raised, -1, 1) + 0.1 * paper
    labels = np.where(raised > 0.5, 0, 1).astype(np.int32)
    stripes = 0.5 + 0.5 * np.cos(2 * np.pi * (xs + ys) / 8.0)
    ink = 1.0 + 0.06 * win.noise(60.0, 306)
    colour = np.where(labels[..., None] == 0, np.array([0.72, 0.55, 0.22]) * ink[..., None],
                      np.array([0.78, 0.74, 0.66]) * (0.85 + 0.15 * stripes)[..., None])
    colour = colour * (1.0 + 0.04 * paper)[..., None] * _hue_field(win, 307, 140.0, 0.03)
    return Surface(h, labels, np.clip(colour, 0, 1))


# ------------------------------------------------------------------ leather
def _leather(win: Window) -> Surface:
    """Embossed grain leather: rounded Voronoi cells (12 x 12 per 64-texel period), creases, pores."""
    x, y = win.xy()
    p, cells = 64.0, 12
    # The hide stretches unevenly: the embossed grain is warped by a third of a texel.
    xw = x + 0.35 * win.noise(80.0, 401)
    yw = y + 0.35 * win.noise(80.0, 402)
    f1, f2, cell = lattice_worley(xw, yw, p / cells, cells, 41, unique=cells * (win.world // 64))
    edge = f2 - f1
    crease_w = 1.1 * (1.0 + 0.2 * win.noise(90.0, 403))  # crease width and depth vary slowly
    crease = smoothstep(0.0, crease_w, edge)
    pores = win.noise(0.4, 42)
    n_c = cells * (win.world // 64)
    tab = win.table(43, 1, (n_c * n_c, 2))[0, 0]  # per grain cell: tint, height
    tint = 1.0 + 0.12 * tab[cell, 0]
    h = 1.1 * np.sqrt(crease) * (1.0 + 0.1 * tab[cell, 1]) + 0.06 * pores - 0.13 * (f1 / (p / cells)) ** 2
    labels = np.where(crease > 0.35, 0, 1).astype(np.int32)
    colour = np.array([0.30, 0.14, 0.07]) * tint[..., None] * _hue_field(win, 404, 110.0, 0.10)
    colour = colour * (0.45 + 0.55 * crease)[..., None] * (1 + 0.1 * pores)[..., None]
    return Surface(h, labels, np.clip(colour, 0, 1))


# -------------------------------------------------------------------- tiles
def _tiles(win: Window) -> Surface:
    """Glazed ceramic tiles 32 texels apart, blue/ivory checker (period 64), bevelled, rough grout."""
    x, y = win.xy()
    t = 32.0
    grout, bevel = 2.2, 3.2
    n_t = win.world // 32
    # Hand-set tiles: every grout line is off by up to half a texel, every tile tilted and raised a little.
    gx = win.table(501, n_t, ()) * 0.35  # offset of the vertical grout line left of tile (row, col)
    gy = win.table(502, n_t, ()) * 0.35  # offset of the horizontal line below tile (row, col)
    tp = win.table(503, n_t, (4,))  # per tile: tilt x, tilt y, height, glaze tint
    i = np.floor(x / t).astype(np.int64)
    j = np.floor(y / t).astype(np.int64)
    left = i * t + gx[j % n_t, i % n_t]
    i = np.where(x < left, i - 1, np.where(x >= (i + 1) * t + gx[j % n_t, (i + 1) % n_t], i + 1, i))
    bottom = j * t + gy[j % n_t, i % n_t]
    j = np.where(y < bottom, j - 1, np.where(y >= (j + 1) * t + gy[(j + 1) % n_t, i % n_t], j + 1, j))
    jm, im = j % n_t, i % n_t
    x0, x1 = i * t + gx[jm, im], (i + 1) * t + gx[jm, (i + 1) % n_t]
    y0, y1 = j * t + gy[jm, im], (j + 1) * t + gy[(j + 1) % n_t, im]
    d_edge = np.minimum(np.minimum(x - x0, x1 - x), np.minimum(y - y0, y1 - y))  # to the nearest grout centre line
    s = np.clip((d_edge - grout / 2) / bevel, 0, 1)
    p = tp[jm, im]
    top = 2.6 * np.sqrt(1 - (1 - s) ** 2)
    tilt = 0.004 * (p[..., 0] * (x - (x0 + x1) / 2) + p[..., 1] * (y - (y0 + y1) / 2)) + 0.1 * p[..., 2]
    wave = win.noise(5.0, 51) * (1.0 + 0.4 * win.noise(100.0, 504))  # glaze waviness, stronger in places
    sand = win.noise(0.4, 52)
    tile_mask = d_edge > grout / 2
    h = np.where(tile_mask, top + tilt * s + 0.1 * wave, -0.26 + 0.13 * sand)
    labels = np.where(tile_mask, 0, 1).astype(np.int32)
    blue = ((i + j) % 2 == 0)[..., None]
    glaze = np.where(blue, np.array([0.06, 0.16, 0.45]), np.array([0.80, 0.78, 0.70]))
    glaze = glaze * (1.0 + 0.04 * p[..., 3])[..., None] * _hue_field(win, 505, 150.0, 0.02)
    dirt = 1.0 - 0.15 * smoothstep(-0.5, 1.5, win.noise(60.0, 506))  # grout darker in places
    grout_c = np.array([0.40, 0.38, 0.35]) * ((1 + 0.15 * sand) * dirt)[..., None]
    colour = np.where(tile_mask[..., None], glaze, grout_c)
    return Surface(h, labels, np.clip(colour, 0, 1))


# -------------------------------------------------------------------- metal
def _metal(win: Window) -> Surface:
    """Planished copper: hammer dents on a lattice of 8 x 8 per 64-texel period, brushed scratches, patina."""
    x, y = win.xy()
    p, cells = 64.0, 8
    pitch = p / cells
    xw = x + 0.5 * win.noise(90.0, 601)
    yw = y + 0.5 * win.noise(90.0, 602)
    f1, f2, cell = lattice_worley(xw, yw, pitch, cells, 61, jitter=0.9, unique=cells * (win.world // 64))
    n_c = cells * (win.world // 64)
    blow = 1.0 + 0.25 * win.table(603, 1, (n_c * n_c,))[0, 0]  # every blow a little harder or softer
    dent = -1.2 * blow[cell] * np.clip(1 - (f1 / (0.8 * pitch)) ** 2, 0, None)
    ridge = 0.16 * smoothstep(1.2, 0.0, f2 - f1)
    brush = win.noise(0.3, 62, anisotropy=(0.15, 1.0))
    h = dent + ridge + 0.05 * brush
    wear = win.noise(12.0, 63) + 0.6 * win.noise(120.0, 604)  # patina patches, more of them in places
    labels = np.where(wear > 0.9, 1, 0).astype(np.int32)
    colour = np.ones(x.shape + (3,)) * (0.9 + 0.06 * brush)[..., None]
    colour *= _hue_field(win, 605, 130.0, 0.04)
    colour[labels == 1] *= np.array([0.55, 0.6, 0.5])
    return Surface(h, labels, np.clip(colour, 0, 1))


# ------------------------------------------------------------------ lacquer
def _lacquer(win: Window) -> Surface:
    """Lacquered mosaic parquet: 32-texel wooden blocks, grain turned 90 deg in alternate blocks (period 64).

    A smooth clear coat over the wood: the relief is gentle (sunken pores and
    earlywood, V-joints between the blocks, a faint orange peel of the coat),
    so each texel keeps the coat's narrow highlight.
    """
    x, y = win.xy()
    b = 32.0  # block size; two blocks, grain along x and along y, make the 64-texel period
    n_b = win.world // 32
    bp = win.table(701, n_b, (5,))  # per block: ring offset, ring spacing, tint, tilt x, tilt y
    i = np.floor(x / b).astype(np.int64)
    j = np.floor(y / b).astype(np.int64)
    p = bp[j % n_b, i % n_b]
    along_x = ((i + j) % 2 == 0)
    # Grain coordinate across the rings, from the block's own edge (each block is its own piece
    # of wood, and the world's 256 texels are no multiple of the ring spacing), warped like a
    # real board (rings wander over tens of texels).
    across = np.where(along_x, y - j * b, x - i * b) + 2.5 * win.noise(40.0, 702) + 0.8 * win.noise(9.0, 703)
    spacing = 7.0 * (1.0 + 0.12 * p[..., 1]) * (1.0 + 0.08 * win.noise(100.0, 704))
    ring = np.mod(across / spacing + p[..., 0], 1.0)
    late = smoothstep(0.55, 0.8, ring) * smoothstep(1.0, 0.85, ring)  # the dense, dark latewood band
    # Pores: short grooves along the grain in the earlywood, the coat only partly filling them.
    pore_n = np.where(along_x, win.noise(0.5, 705, anisotropy=(8.0, 1.0)), win.noise(0.5, 706, anisotropy=(1.0, 8.0)))
    pores = smoothstep(1.3, 2.2, pore_n) * (1.0 - late)
    du = np.minimum(x - i * b, (i + 1) * b - x)
    dv = np.minimum(y - j * b, (j + 1) * b - y)
    joint = smoothstep(1.0, 0.0, np.minimum(du, dv))  # a V-joint a texel wide each side of the block edge
    peel = win.noise(6.0, 707)  # orange peel of the sprayed coat
    tilt = 0.006 * (p[..., 3] * (x - (i + 0.5) * b) + p[..., 4] * (y - (j + 0.5) * b))  # blocks set by hand
    h = 0.05 * late - 0.02 * pores - 0.45 * joint + 0.012 * peel + tilt * (1.0 - joint)
    labels = np.where(joint > 0.3, 1, 0).astype(np.int32)
    early = np.array([0.50, 0.27, 0.12])
    dark = np.array([0.24, 0.11, 0.045])
    colour = early + (dark - early) * (0.85 * late + 0.5 * pores)[..., None]
    colour = colour * (1.0 + 0.08 * p[..., 2])[..., None] * _hue_field(win, 708, 120.0, 0.05)
    colour = colour * (1.0 + 0.05 * win.noise(0.7, 709))[..., None]
    colour[labels == 1] *= 0.6
    return Surface(h, labels, np.clip(colour, 0, 1))


# ------------------------------------------------------------------ pebbles
#: Stone colours of the pebble mosaic (linear RGB): greys, browns, a white quartz.
_STONES = np.array([[0.42, 0.41, 0.39], [0.22, 0.22, 0.22], [0.09, 0.09, 0.10], [0.40, 0.30, 0.18],
                    [0.24, 0.13, 0.07], [0.62, 0.60, 0.56], [0.33, 0.17, 0.11]])


def _pebbles(win: Window) -> Surface:
    """River-pebble mosaic: polished, rounded stones (5 x 5 per 64-texel period) set in dark matte mortar."""
    x, y = win.xy()
    p, cells = 64.0, 5
    pitch = p / cells
    # The stones were set by hand: the lattice is warped by more than a texel.
    xw = x + 1.5 * win.noise(70.0, 801)
    yw = y + 1.5 * win.noise(70.0, 802)
    f1, f2, cell, px, py = lattice_worley(xw, yw, pitch, cells, 81, jitter=0.6, unique=cells * (win.world // 64),
                                          points=True)
    n_c = cells * (win.world // 64)
    tab = win.table(803, 1, (n_c * n_c, 8))[0, 0]  # per stone: size, elongation, angle, height, tilt x, tilt y, tint
    kind = win.table(804, 1, (n_c * n_c,), kind="uniform")[0, 0][cell]  # per stone: which rock, how polished
    s = tab[cell]
    ang = np.pi * s[..., 2]
    dx, dy = xw - px, yw - py
    u = dx * np.cos(ang) + dy * np.sin(ang)
    v = -dx * np.sin(ang) + dy * np.cos(ang)
    a = 0.5 * pitch * (1.0 + 0.08 * s[..., 0]) * (1.0 + 0.12 * np.abs(s[..., 1]))
    bb = 0.5 * pitch * (1.0 + 0.08 * s[..., 0]) / (1.0 + 0.12 * np.abs(s[..., 1]))
    q = np.hypot(u / a, v / bb)
    gap = 0.8 * (1.0 + 0.3 * win.noise(90.0, 805))  # half the mortar joint between two stones
    # Distance inside the stone: a soft minimum of the ellipse's and the joint's, so corners are rounded.
    e1, e2 = 0.5 * (f2 - f1) - gap, (1.0 - q) * np.minimum(a, bb)
    k = 0.9
    m_ = np.minimum(e1, e2)
    edge = m_ - k * np.log(np.exp(-(e1 - m_) / k) + np.exp(-(e2 - m_) / k))
    round_ = 2.2
    t = np.clip(edge / round_, 0.0, 1.0)
    height = 1.8 * (1.0 + 0.12 * s[..., 3])
    dome = 0.5 * np.clip(1.0 - q * q, 0.0, None)  # flattened tops: a gentle dome over rounded flanks
    tilt = 0.05 * (s[..., 4] * u + s[..., 5] * v) / pitch
    stone = height * np.sqrt(1.0 - (1.0 - t) ** 2) + (dome + tilt) * t
    sand = win.noise(0.5, 806)
    mortar = -0.2 + 0.06 * sand + 0.1 * win.noise(8.0, 807)
    on_stone = edge > 0.0
    grain = win.noise(0.6, 808)
    h = np.where(on_stone, np.maximum(stone + 0.01 * grain, mortar), mortar)
    dull = kind > 0.8  # one stone in five is less polished
    labels = np.where(on_stone, np.where(dull, 1, 0), 2).astype(np.int32)
    rock = _STONES[(np.floor(kind * 7.0 * 1.7).astype(np.int64)) % len(_STONES)]
    veins = smoothstep(1.6, 2.4, win.noise(1.5, 809, anisotropy=(1.0, 0.3)))  # quartz veins and speckle
    stone_c = rock * (1.0 + 0.1 * s[..., 6])[..., None] * (1.0 + 0.12 * grain)[..., None]
    stone_c = stone_c + (np.array([0.7, 0.68, 0.64]) - stone_c) * (0.6 * veins)[..., None]
    dirt = 1.0 - 0.2 * smoothstep(-0.5, 1.5, win.noise(50.0, 810))
    mortar_c = np.array([0.11, 0.10, 0.09]) * ((1.0 + 0.2 * sand) * dirt)[..., None]
    colour = np.where(on_stone[..., None], stone_c, mortar_c) * _hue_field(win, 811, 130.0, 0.04)
    return Surface(h, labels, np.clip(colour, 0, 1))


# -------------------------------------------------------------------- studs
def _studs(win: Window) -> Surface:
    """Silicone pin mat: tall rounded pins 16 texels apart in staggered rows (period 64), bright and matte.

    The pins are as tall as the gaps between them are wide, so a grazing
    light leaves the floor and the pins' lower flanks in the shadow of the
    neighbours and much of what lights the crevices is light reflected by
    the pins (the bright albedo makes that visible).
    """
    x, y = win.xy()
    s = 16.0  # pin pitch; 4 staggered rows make the 64-texel period
    xw = x + 0.6 * win.noise(100.0, 901)  # the mat is stretched a little, unevenly
    yw = y + 0.6 * win.noise(100.0, 902)
    n_p = win.world // 16
    tab = win.table(903, n_p, (4,))  # per pin: height, radius, tint, top wear
    jr = np.floor(yw / s).astype(np.int64)
    h = np.full_like(x, -np.inf)
    pin_tint = np.ones_like(x)
    for dj in (-1, 0, 1):
        r_ = jr + dj
        off = 0.5 * (r_ % 2)  # odd rows are shifted by half a pitch
        ir = np.floor(xw / s - off).astype(np.int64)
        for di in (-1, 0, 1):
            c_ = ir + di
            q_ = tab[r_ % n_p, c_ % n_p]
            cx, cy = (c_ + 0.5 + off) * s, (r_ + 0.5) * s
            rad = 4.3 * (1.0 + 0.04 * q_[..., 1])
            hgt = 7.0 * (1.0 + 0.06 * q_[..., 0]) * (1.0 - 0.04 * smoothstep(-1.0, 2.0, q_[..., 3]))
            r = np.hypot(xw - cx, yw - cy) / rad
            pin = hgt * np.clip(1.0 - r ** 3, 0.0, None) ** (1.0 / 3.0)
            pin = np.where(r < 1.0, pin, -np.inf)
            up = pin > h
            h = np.where(up, pin, h)
            pin_tint = np.where(up, 1.0 + 0.05 * q_[..., 2], pin_tint)
    stipple = win.noise(0.6, 904)
    floor = 0.05 * stipple
    on_pin = h > floor + 0.05
    h = np.where(on_pin, h + 0.02 * stipple, floor)
    labels = np.where(on_pin, 0, 1).astype(np.int32)
    colour = np.where(on_pin[..., None], np.array([0.86, 0.72, 0.40]) * pin_tint[..., None],
                      np.array([0.72, 0.72, 0.69]))
    colour = colour * (1.0 + 0.03 * stipple)[..., None] * _hue_field(win, 905, 120.0, 0.03)
    return Surface(h, labels, np.clip(colour, 0, 1))


# -------------------------------------------------------------------- satin
def _satin(win: Window) -> Surface:
    """Eight-shaft satin (move 3), warp-faced: warp threads along ``y`` 8 texels apart float over
    seven wefts and dip under the eighth (period 64: eight threads each way)."""
    x, y = win.xy()
    t = 8.0
    xw = x + 0.6 * win.noise(80.0, 1001)  # the threads meander a little
    yw = y + 0.6 * win.noise(80.0, 1002)
    i = np.floor(xw / t).astype(np.int64)  # warp thread
    j = np.floor(yw / t).astype(np.int64)  # weft thread
    n_th = win.world // 8
    warp_p = win.table(1003, 1, (n_th, 3))[0, 0]  # per warp: thickness, tint, tension
    wp = warp_p[i % n_th]
    dx = xw - (i + 0.5) * t
    hw = 3.9 * (1.0 + 0.04 * wp[..., 0])
    # Warp i goes under weft j where j = 3 i (mod 8): the satin's scattered interlacings.
    j_int = j + ((3 * i - j) % 8 + 4) % 8 - 4  # the nearest weft (row) where this warp goes under
    d_int = yw - (j_int + 0.5) * t
    dip = (1.5 + 0.15 * wp[..., 2]) * np.exp(-0.5 * (d_int / 3.2) ** 2)
    prof = np.sqrt(np.clip(1.0 - (dx / hw) ** 2, 0.0, None))
    tension = 0.1 * win.noise(60.0, 1004)  # the floats lie a little higher or lower over the cloth
    fibres = win.noise(0.35, 1005, anisotropy=(1.0, 12.0))  # filaments along the warp
    h_warp = np.where(prof > 0, 0.9 * prof + 0.3 + tension - dip + 0.025 * fibres * prof, -1e3)
    # The weft j shows at its interlacing, over warp 3 j (mod 8), where that warp dips under it.
    i_int = i + ((3 * j - i) % 8 + 4) % 8 - 4
    e_int = xw - (i_int + 0.5) * t
    dy = yw - (j + 0.5) * t
    prof_f = np.sqrt(np.clip(1.0 - (dy / 3.6) ** 2, 0.0, None))
    h_weft = np.where(prof_f > 0, -0.9 + 1.3 * np.exp(-0.5 * (e_int / 3.0) ** 2) + 0.8 * prof_f, -1e3)
    floor = np.full_like(x, -1.0)
    h = np.maximum(np.maximum(h_warp, h_weft), floor)
    labels = np.where(h == h_warp, 0, np.where(h == h_weft, 1, 2)).astype(np.int32)
    colour = np.empty(x.shape + (3,))
    colour[...] = np.array([0.05, 0.30, 0.17]) * (1.0 + 0.04 * wp[..., 1])[..., None]
    colour[labels == 1] = np.array([0.04, 0.20, 0.13])
    colour[labels == 2] = np.array([0.01, 0.04, 0.025])
    colour = colour * (1.0 + 0.06 * fibres)[..., None] * _hue_field(win, 1006, 110.0, 0.03)
    return Surface(h, labels, np.clip(colour, 0, 1))


# ------------------------------------------------------------------ brushed
def _brushed(win: Window) -> Surface:
    """Brushed aluminium plate, brushed along ``x``, engraved with a diamond grid of V-grooves
    (32 texels) and dented here and there (one dent site per 32-texel cell, period 64)."""
    x, y = win.xy()
    xw = x + 0.4 * win.noise(90.0, 1101)
    yw = y + 0.4 * win.noise(90.0, 1102)
    g = 32.0
    d1 = np.abs(wrap((xw + yw) / g)) * g / math.sqrt(2.0)  # distance to the nearest groove of each direction
    d2 = np.abs(wrap((xw - yw) / g)) * g / math.sqrt(2.0)
    depth = 0.7 * (1.0 + 0.1 * win.noise(90.0, 1103))
    w = 1.4
    groove = depth * np.clip(1.0 - np.minimum(d1, d2) / w, 0.0, None)
    f1, _, cell = lattice_worley(xw, yw, g, 2, 111, jitter=0.5, unique=2 * (win.world // 64))
    n_c = 2 * (win.world // 64)
    tab = win.table(1104, 1, (n_c * n_c, 2))[0, 0]  # per dent site: depth (some sites have none), radius
    dent_d = 0.4 * np.clip(tab[cell, 0] + 0.5, 0.0, None)
    rad = 7.0 * (1.0 + 0.15 * tab[cell, 1])
    dent = dent_d * np.clip(1.0 - (f1 / rad) ** 2, 0.0, None) ** 2
    strength = 1.0 + 0.4 * win.noise(100.0, 1105)  # the brushing is heavier in places
    brush = win.noise(0.35, 1106, anisotropy=(25.0, 1.0))  # fine scratches, long along x
    h = 0.035 * strength * brush - groove - dent
    labels = np.where(groove > 0.15, 1, 0).astype(np.int32)
    colour = np.ones(x.shape + (3,)) * (0.93 + 0.03 * brush)[..., None] * _hue_field(win, 1107, 130.0, 0.02)
    return Surface(h, labels, np.clip(colour, 0, 1))


def _diffuse():
    return {"type": "diffuse", "reflectance": COLOUR}


def _plastic(alpha, **kw):
    return {"type": "roughplastic", "distribution": "ggx", "alpha": alpha, "diffuse_reflectance": COLOUR, **kw}


REGISTRY: dict[str, Material] = {
    m.name: m
    for m in [
        Material("fabric", "woven plain-weave cloth, red warp and cream weft yarns with twisted plies",
                 _fabric, [_plastic(0.35, specular_reflectance=0.3), _diffuse(), _diffuse()],
                 period=32, texel_mm=0.05,
                 variation="threads meander (0.9 texel over 70), per-thread thickness (7 %), tint (5-6 %) "
                           "and twist phase, slow colour field (5 %), fibre fuzz"),
        Material("wool", "knitted wool (stockinette), fuzzy V-shaped stitches with sheen",
                 _wool, [{"type": "principled", "base_color": COLOUR, "roughness": 0.85, "sheen": 1.0,
                          "sheen_tint": 0.5, "specular": 0.25}, _diffuse()],
                 period=32, texel_mm=0.1,
                 variation="stitch lattice wobbles (1.2 texels over 90), yarn thickness (8 % over 110), "
                           "per-leg tint (12 %), width, height and angle (3 deg), slow colour field (7 %), fibre fuzz"),
        Material("wallpaper", "embossed vinyl wallpaper, glossy gold rosettes on striped paper",
                 _wallpaper, [_plastic(0.12), _diffuse()], period=64, texel_mm=0.2,
                 variation="emboss depth (15 % over 100), print registration (1.2 texels over 120), "
                           "per-rosette size (2 %) and rotation (2 deg), ink density (6 %), paper fibres"),
        Material("leather", "grained brown leather with creases and pores, satin finish",
                 _leather, [_plastic(0.3), _plastic(0.5, specular_reflectance=0.5)], period=64, texel_mm=0.1,
                 variation="grain warped by the hide's stretch (0.35 texel over 80), crease width (20 % over 90), "
                           "per-cell tint (12 %) and height (10 %), slow colour field (10 %), pores"),
        Material("tiles", "glazed ceramic tiles (blue and ivory) with bevelled edges and rough grout",
                 _tiles, [_plastic(0.06), _diffuse()], period=64, texel_mm=0.5,
                 variation="hand-set tiles: grout lines off by 0.35 texel, per-tile tilt, height and glaze tint "
                           "(4 %), glaze waviness (40 % over 100), grout dirt, slow colour field (2 %)"),
        Material("metal", "hammered copper, rough (GGX 0.18) with a tarnished, rougher patina (HDR)",
                 _metal,
                 [{"type": "roughconductor", "material": "Cu", "distribution": "ggx", "alpha": 0.18,
                   "specular_reflectance": COLOUR},
                  {"type": "roughconductor", "material": "Cu", "distribution": "ggx", "alpha": 0.4,
                   "specular_reflectance": COLOUR}],
                 hdr=True, exposure=1.0, period=64, texel_mm=0.1,
                 variation="dent lattice warped (0.5 texel over 90), per-dent depth (25 %), patina patches "
                           "denser in places (over 120), slow colour field (4 %), brushed scratches"),
        Material("lacquer", "lacquered mosaic parquet, wood grain under a smooth clear coat (narrow highlights)",
                 _lacquer, [_plastic(0.04), _plastic(0.2)], period=64, texel_mm=0.25,
                 variation="rings wander (2.5 texels over 40), ring spacing (12 % per block, 8 % over 100), "
                           "per-block ring phase, tint (8 %) and tilt, orange peel of the coat, slow colour field (5 %)"),
        Material("pebbles", "river-pebble mosaic, polished grey and brown stones in dark matte mortar",
                 _pebbles, [_plastic(0.07), _plastic(0.2), _diffuse()], period=64, texel_mm=0.8,
                 variation="stone lattice warped (1.5 texels over 70), per stone: size (8 %), elongation, angle, "
                           "height (12 %), tilt, rock and tint (10 %); mortar joint width (30 % over 90), "
                           "mortar dirt, slow colour field (4 %)"),
        Material("studs", "silicone pin mat, tall rounded matte pins in staggered rows (deep shadows, inter-reflection)",
                 _studs, [_diffuse(), _diffuse()], period=64, texel_mm=0.25,
                 variation="pin lattice stretched (0.6 texel over 100), per pin: height (6 %), radius (4 %), "
                           "tint (5 %), worn top; floor stipple, slow colour field (3 %)"),
        Material("satin", "emerald eight-shaft satin, warp floats along v with an anisotropic sheen",
                 _satin, [{"type": "principled", "base_color": COLOUR, "roughness": 0.35, "anisotropic": 0.85,
                           "specular": 0.4},
                          _plastic(0.3, specular_reflectance=0.5), _diffuse()],
                 period=64, texel_mm=0.025,
                 variation="threads meander (0.6 texel over 80), per warp: thickness (4 %), tint (4 %) and "
                           "tension (dip depth 10 %); float height (over 60), filaments, slow colour field (3 %)"),
        Material("brushed", "brushed aluminium brushed along u, engraved diamond grooves and dents (HDR)",
                 _brushed,
                 [{"type": "roughconductor", "material": "Al", "distribution": "ggx", "alpha_u": 0.05,
                   "alpha_v": 0.3, "specular_reflectance": COLOUR},
                  {"type": "roughconductor", "material": "Al", "distribution": "ggx", "alpha": 0.2,
                   "specular_reflectance": COLOUR}],
                 hdr=True, exposure=1.0, period=64, texel_mm=0.1,
                 variation="plate warped (0.4 texel over 90), groove depth (10 % over 90), per dent site: "
                           "depth (none at about a third) and radius (15 %), brushing heavier in places "
                           "(40 % over 100), slow colour field (2 %)"),
    ]
}

#: Names of the rendered materials (the demo default is ``"wool"``).
MATERIALS: tuple[str, ...] = tuple(REGISTRY)
DEFAULT = "wool"

#: The materials an encoder default may be tuned on.  Each phenomenon of the set has a
#: held-out counterpart: narrow highlights (``lacquer`` / ``pebbles``), anisotropy
#: (``brushed`` / ``satin``), relief with shadows and inter-reflection (``wool``, ``fabric``,
#: ``tiles`` / ``studs``, ``leather``, ``wallpaper``).  docs/materials.md gives the reasons.
CALIBRATION: tuple[str, ...] = ("wool", "metal", "fabric", "tiles", "lacquer", "brushed")
#: The materials a default is confirmed on and never tuned on.
HELD_OUT: tuple[str, ...] = ("wallpaper", "leather", "pebbles", "studs", "satin")


def split_listing() -> str:
    """The split in words, for help texts: ``"calibration: wool, ...; held-out: wallpaper, ..."``."""
    return f"calibration: {', '.join(CALIBRATION)}; held-out: {', '.join(HELD_OUT)}"


def material_set(label: str) -> str:
    """``"calibration"`` or ``"held-out"``: which set the material behind ``label`` belongs to.

    ``label`` is a material name or a name derived from it the way the
    project names its files and evaluation rows: the name, then ``-`` or
    ``=`` and anything (``pebbles-32-jpeg-res``, ``pebbles=/path/to/folder``).

    Raises
    ------
    KeyError
        When the label names no rendered material.
    """
    base = str(label).split("=", 1)[0]
    for name in sorted(MATERIALS, key=len, reverse=True):  # the longest name that starts the label
        if base == name or base.startswith(name + "-"):
            return "calibration" if name in CALIBRATION else "held-out"
    raise KeyError(f"{label!r} names no rendered material; known materials: {', '.join(MATERIALS)}")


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


def flat(albedo=(0.5, 0.5, 0.5), *, bsdf=None, hdr=True, exposure=1.0) -> Material:
    """A flat test material (height 0): a Lambertian of ``albedo`` unless ``bsdf`` is given.

    Its BTF has a closed form (``albedo * cos(theta_l) / pi`` for the diffuse
    case), which the tests use to check the measurement.
    """
    albedo = np.asarray(albedo, dtype=float)

    def build(win):
        m = win.count
        return Surface(np.zeros((m, m)), np.zeros((m, m), np.int32), np.broadcast_to(albedo, (m, m, 3)).copy())

    return Material("flat", "flat test surface", build, [bsdf or _diffuse()], hdr=hdr, exposure=exposure,
                    spp=1, period=1, world=1, detail=1)


def periodic(height: np.ndarray, texels: int, albedo=(0.5, 0.5, 0.5), *, colour=None, bsdf=None, hdr=True,
             exposure=1.0, spp=4) -> Material:
    """A test material: one periodic tile of ``texels`` texels, the whole surface repeating it.

    ``height`` is an ``n x n`` periodic height field over the tile in tile
    units (1 = the tile's width), ``n`` a multiple of ``texels``; ``colour``
    an optional ``(n, n, 3)`` albedo (default: uniform ``albedo``).  Rendered
    at ``texels`` texels, its BTF tiles like the old one-tile materials.
    """
    height = np.asarray(height, dtype=float)
    n = height.shape[0]
    if n % texels:
        raise ValueError(f"the height field's {n} vertices are not a multiple of {texels} texels")
    col = np.broadcast_to(np.asarray(albedo, float), (n, n, 3)) if colour is None else np.asarray(colour, float)

    def build(win):
        idx = win.index % n
        ix = np.ix_(idx, idx)
        m = win.count
        return Surface(height[ix] * texels, np.zeros((m, m), np.int32), col[ix].copy())

    return Material("periodic", "periodic test height field", build, [bsdf or _diffuse()], hdr=hdr,
                    exposure=exposure, spp=spp, period=texels, world=texels, detail=n // texels)
