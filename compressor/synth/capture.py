"""Render a material's BTF with Mitsuba 3: rectified orthographic views, directional lights.

How one value is measured
-------------------------
For view ``wi`` and light ``wo`` (unit vectors in the local frame of
:mod:`btfcore.parameterization`, which here is also the world frame: the
surface's base plane is ``z = 0``, world ``x`` = texture ``u``, units texels),
texel ``(y, x)`` of an ``N x N`` BTF is the base-plane square
``[x, x+1) x [y, y+1)``.  Each sample picks a point ``b`` in that square and
shoots a ray from ``b + s wi`` (``s`` puts the origin above the highest
micro-geometry) along ``-wi``.  Every image is thereby *rectified*: texel
``(y, x)`` is the same base-plane point in every view, as in a measured BTF
after registration.

At the first hit ``x1`` the value is

    ``f(x1, -ray, wo) cos(theta_o) V(x1, wo)``                   (direct light)
    ``+ mean_j min(w_j f(x2_j, ..., wo) cos V(x2_j, wo), clamp)``  (one indirect bounce)

where ``f cos`` is Mitsuba's ``BSDF.eval`` (it includes the cosine at the
micro-surface), ``V`` the visibility of the light, and ``x2_j`` the hits of
``bounces`` BSDF-sampled rays from ``x1`` with sample weights ``w_j``;
``clamp`` (1 per unit irradiance) cuts the rare glossy second hits that would
otherwise dominate the noise.  The light is a directional beam of unit
irradiance (perpendicular to the beam), so the value is reflected radiance per
unit irradiance: the project's convention (:mod:`btfcore.container`).
A flat Lambertian plane of albedo ``a`` gives ``a cos(theta_l) / pi``.

The geometry around the crop
----------------------------
The scene is the crop plus a margin of the material's surface
(:func:`build_scene`): a measured sample is a crop of a larger surface, and an
oblique view ray, a shadow ray or a bounce near the crop's edge sees the
surface beyond it.  The margin is ``MARGIN_REACH`` times the relief height
(plus 2 texels): a view ray at 75 deg or a shadow ray toward a 75 deg light
crosses the whole relief within 3.7 times its height, so only bounce rays
flatter than 11 deg can leave it while still below the highest point (they
escape, as they would past the edge of a real sample's visible patch).  A
crop of a whole world (256 texels) is surrounded by its own periodic
continuation, so it tiles.

Visibility
----------
``V`` is a shadow ray (``visibility="exact"``) or, by default
(``"cached"``), looked up: before the first view, one shadow ray per light
from each of a grid of surface points (:class:`VertexVisibility`, 8 probes per
texel along each axis) gives a bit per (probe, light).  A first hit whose
four surrounding probes agree takes their answer, unless it lies above all
four (a peak that may catch light they miss) or below all four (a dimple);
the others, about one lane in eight on wool, trace their own shadow ray.
The bounce paths' second hits interpolate the four bits (a soft visibility,
no shadow ray): their light is a fifth of a value and already carries the
Monte Carlo noise.  Shadow rays are most of the work (a flat plane costs 8 ns
a ray, the wool relief 90-130 ns) and a surface point's visibility does not
depend on the view, so the 81 views share them.  What the cache misses are
lit specks smaller than a probe spacing (an eighth of a texel): measured on
wool 64 x 64, 0.46 % relative RMS from the exact mode, against 8 % between
two equally valid texel quadratures and 2 % Monte Carlo noise
(docs/materials.md).

Determinism
-----------
The sample positions inside a texel are a fixed jittered Latin hypercube per
texel, identical in every view and for every seed (:func:`sample_points`);
the BSDF samples of the bounce, stratified the same way, come from numpy
seeded by ``(seed, view index)``.  Dr.Jit evaluates each lane independently
and every sum is a fixed-order block sum, so one seed gives identical bytes.

Cost
----
Primary and bounce hits depend on the view only, so they are traced once per
view and connected to every light.  Bounce paths are traced first for their
hit alone (in chunks, to bound memory), and only those that hit geometry are
traced again in full; escaped paths drop out before the light loop.  Lights
are processed in chunks of at most ``lane_budget`` (samples x lights) lanes.
The sums over a texel's samples run in Dr.Jit (fixed-size block sums); the
sums over its bounce paths, which after the compaction are a run of variable
length per texel, run in numpy (``np.add.reduceat``, fixed order) on one host
thread while Dr.Jit's threads compute the next chunk, and the same thread
stores each finished view.  Every size and offset that changes between views
or chunks (the number of kept paths, the first light of a chunk, the view
direction) enters the kernels as an opaque value, so all views run the same
few compiled kernels.
"""
from __future__ import annotations

import math
from collections import deque
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from btfcore import llvm
from btfcore import parameterization as param
from btfcore.errors import ConfigError
from .geometry import Surface, Window, colour_bitmap, mesh_arrays
from .materials import COLOUR, Material, get_material

llvm.configure()  # Dr.Jit's libLLVM before this module's functions import Mitsuba

#: Preferred Mitsuba variants, fastest first.
VARIANTS = ("llvm_ad_rgb", "scalar_rgb")
#: Largest contribution of one indirect path (a firefly clamp, see :func:`render_view`).
BOUNCE_CLAMP = 1.0
#: Lanes (samples x lights) per Dr.Jit kernel launch.
LANE_BUDGET = 1 << 22
#: Margin around the crop in units of the relief height (see the module docstring).
MARGIN_REACH = 5.0
#: Visibility modes (module docstring).
VISIBILITY = ("cached", "exact")


def select_variant(variant: str | None = None) -> str:
    """Set and return the Mitsuba variant used for rendering.

    ``llvm_ad_rgb`` when available, else ``scalar_rgb`` (much slower: one Python
    call per sample).  Importing :mod:`compressor` first has pointed Dr.Jit at
    a working libLLVM (:mod:`btfcore.llvm`).
    """
    import mitsuba as mi

    have = mi.variants()
    if variant is None:
        variant = next((v for v in VARIANTS if v in have), None)
        if variant is None:
            raise ConfigError(f"no usable Mitsuba variant: need one of {', '.join(VARIANTS)}, "
                              f"this Mitsuba has {', '.join(have)}")
    elif variant not in have or not variant.endswith("_rgb"):
        raise ConfigError(f"Mitsuba variant {variant!r} cannot render a BTF here; "
                          f"use an RGB variant of {', '.join(v for v in have if v.endswith('_rgb'))}")
    if mi.variant() != variant:
        mi.set_variant(variant)
    return variant


# ------------------------------------------------------------------ the scene
@dataclass
class Setup:
    """A crop's scene and what the measurement needs to know about it.

    Attributes
    ----------
    scene : mitsuba.Scene
    h_min, h_max : float
        Height range of the meshed geometry (texels).
    window : Window
        The vertex grid (crop, margin and the normals' ring).
    margin : int
        Texels of geometry on each side of the crop.
    heights : ndarray (m, m)
        Heights of the meshed vertices (the window without its ring).
    """

    scene: object
    h_min: float
    h_max: float
    window: Window
    margin: int
    heights: np.ndarray

    @property
    def mesh_count(self) -> int:
        """Meshed vertices per side."""
        return self.heights.shape[0]

    @property
    def mesh_start(self) -> float:
        """Texel coordinate of the first meshed vertex."""
        return (self.window.start + 1) / self.window.detail


def margin_for(material: Material, texels: int, detail: int | None = None) -> int:
    """Texels of geometry around an ``N x N`` crop: ``MARGIN_REACH`` x the relief + 2.

    The relief is measured on one period of the surface at the crop's corner
    (the variation between periods changes it by a few per cent, covered by
    rounding up and the 2 texels).
    """
    detail = int(detail or material.detail)
    world = material.world_for(texels)
    side = min(int(texels), int(material.period)) + 2
    probe = material.build(Window(start=0, count=side * detail + 1, detail=detail, world=world))
    relief = float(np.ptp(probe.height))
    return int(math.ceil(MARGIN_REACH * relief)) + 2


def build_scene(material: Material, texels: int, detail: int | None = None) -> Setup:
    """The crop ``[0, N)^2`` of the material's surface and its margin as a Mitsuba scene.

    One mesh per BSDF label; the colours are one bitmap texture shared by
    the BSDFs (bilinear between vertices).
    """
    import mitsuba as mi

    detail = int(detail or material.detail)
    margin = margin_for(material, texels, detail)
    win = Window.around(int(texels), margin, detail, material.world_for(texels))
    surf: Surface = material.build(win)
    colour = mi.load_dict({"type": "bitmap", "bitmap": mi.Bitmap(colour_bitmap(surf)),
                           "raw": True, "wrap_mode": "clamp", "filter_type": "bilinear"})
    shapes = {"type": "scene"}
    for label, bsdf in enumerate(material.bsdfs):
        arrays = mesh_arrays(surf, win, label)
        if arrays is None:
            continue
        pos, faces, uv, nrm = arrays
        props = mi.Properties()
        props["bsdf"] = mi.load_dict(_with_colour(bsdf, colour))
        mesh = mi.Mesh(f"{material.name}-{label}", len(pos), len(faces), props=props,
                       has_vertex_normals=True, has_vertex_texcoords=True)
        p = mi.traverse(mesh)
        # Buffers keep their own array types (mi.Float in JIT variants, dynamic arrays in scalar ones).
        for key, arr in {"vertex_positions": pos, "faces": faces, "vertex_normals": nrm,
                         "vertex_texcoords": uv}.items():
            p[key] = type(p[key])(np.ascontiguousarray(arr).ravel())
        p.update()
        shapes[f"label{label}"] = mesh
    if len(shapes) == 1:
        raise ValueError(f"material {material.name!r} has no geometry")
    inner = surf.height[1:-1, 1:-1]
    return Setup(mi.load_dict(shapes), float(inner.min()), float(inner.max()), win, margin,
                 np.ascontiguousarray(inner))


def _with_colour(d, texture):
    """Copy of a BSDF dict with every :data:`~.materials.COLOUR` placeholder replaced by ``texture``."""
    if d == COLOUR:
        return texture
    if isinstance(d, dict):
        return {k: _with_colour(v, texture) for k, v in d.items()}
    return d


# ---------------------------------------------------------- per-sample physics
def _shade(si, wo, lit):
    """``f cos`` at ``si`` toward world ``wo`` where ``lit``, else 0."""
    import drjit as dr
    import mitsuba as mi

    if lit is False:
        # Scalar variants: a missed ray has no BSDF to call (JIT variants mask instead).
        return mi.Color3f(0.0)
    f = si.bsdf().eval(mi.BSDFContext(), si, si.to_local(wo), lit)
    return dr.select(lit, f, 0.0)


def _facing(si, wo, active):
    import drjit as dr

    return active & si.is_valid() & (dr.dot(si.n, wo) > 0)


def _direct(scene, si, wo, active):
    """``f cos V`` at ``si`` for a unit-irradiance directional light from world ``wo`` (a shadow ray)."""
    active = _facing(si, wo, active)
    # ``^ True`` negates both a Dr.Jit mask and a Python bool (``~True`` would be -2).
    lit = active & (scene.ray_test(si.spawn_ray(wo), active) ^ True)
    return _shade(si, wo, lit)


def _first_hit(scene, origin, wi, active=True):
    """First hit of the rays from ``origin`` along ``-wi``."""
    import mitsuba as mi

    return scene.ray_intersect(mi.Ray3f(origin, -wi), active)


def _bounce_ray(si1, rnd):
    """The BSDF-sampled bounce from ``si1``: ``(ray, weight, active)``; ``rnd`` holds three uniforms per lane."""
    import drjit as dr
    import mitsuba as mi

    ok1 = si1.is_valid()
    if ok1 is False:
        return None, mi.Color3f(0.0), False  # scalar variants: nothing hit, nothing to sample
    bs, w = si1.bsdf().sample(mi.BSDFContext(), si1, rnd[0], mi.Point2f(rnd[1], rnd[2]), ok1)
    d = si1.to_world(bs.wo)
    ok2 = ok1 & (bs.pdf > 0) & (dr.dot(si1.n, d) > 0) & (dr.max(w) > 0)
    if ok2 is False:
        return None, mi.Color3f(0.0), False
    return si1.spawn_ray(d), w, ok2


def _bounce(scene, si1, rnd):
    """Hit and weight of one BSDF-sampled bounce from ``si1``.

    Returns ``(si2, w)``; ``si2`` is ``None`` in scalar variants when there is nothing to trace.
    """
    import drjit as dr

    ray, w, ok2 = _bounce_ray(si1, rnd)
    if ok2 is False:
        return None, w
    si2 = scene.ray_intersect(ray, ok2)
    return si2, dr.select(ok2 & si2.is_valid(), w, 0.0)


def _bounce_light(scene, si2, w, wo, clamp):
    """One bounce path's contribution ``w f cos V`` at ``si2``, clamped to ``clamp`` per channel."""
    import drjit as dr

    return dr.minimum(w * _direct(scene, si2, wo, True), clamp)


def _lhs(m: int, spp: int, dims: int, rng) -> np.ndarray:
    """``m`` jittered Latin hypercubes of ``spp`` points in ``[0, 1)^dims``, shape ``(m, spp, dims)``.

    Each axis is cut into ``spp`` strata holding one point each (axis 0 in
    sample order, the others randomly permuted): every 1D projection is
    stratified, for any ``spp``.
    """
    k = np.arange(spp)[None, :]
    cols = [np.broadcast_to(k, (m, spp))] + [np.argsort(rng.random((m, spp)), axis=1) for _ in range(dims - 1)]
    strata = np.stack(cols, axis=-1)
    return (strata + rng.random((m, spp, dims))) / spp


#: Seed of the fixed sample pattern inside each texel (not the render seed, see :func:`sample_points`).
PATTERN_SEED = 0x7E7E1
#: The texel sample patterns repeat every ``PATTERN_TILE`` texels (a crop's pattern does not depend on its size).
PATTERN_TILE = 64


def sample_points(n: int, spp: int) -> np.ndarray:
    """Base-plane points ``(n*n*spp, 2)`` in texels, texel-major (row ``y``, column ``x``).

    The ``spp`` points of a texel are a jittered Latin hypercube
    (:func:`_lhs`), different for every texel of a ``PATTERN_TILE`` square
    but *the same in every view, for every render seed and every crop size*:
    each texel value is a fixed quadrature of the texel's footprint, so it
    changes smoothly with the view and light instead of carrying independent
    sampling noise in each of the 6561 images (noise that vector quantization
    could not share, see mlvq-reference.md section 1), and a crop's texel is
    measured exactly as the same texel of a larger crop.  The render seed
    drives the bounce only.
    """
    rng = np.random.default_rng([PATTERN_SEED, spp])
    frac = _lhs(PATTERN_TILE * PATTERN_TILE, spp, 2, rng)
    y, x = np.divmod(np.arange(n * n), n)
    pts = np.stack([x, y], -1)[:, None, :] + frac[(y % PATTERN_TILE) * PATTERN_TILE + x % PATTERN_TILE]
    return pts.reshape(-1, 2)


def _origins(pts: np.ndarray, wi: np.ndarray, h_top: float) -> np.ndarray:
    """Ray origins at height ``h_top`` on the lines through the base points ``pts`` along ``wi``."""
    s = h_top / max(wi[2], 1e-6)
    o = np.empty((len(pts), 3))
    o[:, :2] = pts + s * wi[:2]
    o[:, 2] = s * wi[2]
    return o


def _h_top(setup: Setup) -> float:
    return setup.h_max + 1e-3 + 1e-3 * abs(setup.h_max)


# ------------------------------------------------------------ cached visibility
#: Visibility probes per vertex spacing along each axis (2: eight per texel at 4 vertices per texel).
PROBES_PER_VERTEX = 2
#: Position of the visibility probes inside their cell (fractions of a probe step), off every edge.
PROBE_OFFSET = (0.37, 0.21)


class VertexVisibility:
    """One bit per (probe, light): is the light visible from this point of the surface.

    The probes are a regular grid of surface points, ``sub`` per vertex
    spacing along each axis, each found by a vertical ray and tested with one
    shadow ray per light when the cache is built.  :meth:`lit` answers for
    arbitrary hit points from the four probes around them when they agree
    (and the hit is neither above nor below all four), a shadow ray
    otherwise; :meth:`soft` interpolates the four bits (module docstring).
    """

    def __init__(self, setup: Setup, lights: np.ndarray, *, sub: int = PROBES_PER_VERTEX, batch: int = 1 << 21,
                 heights: bool = True):
        import drjit as dr
        import mitsuba as mi

        self.setup = setup
        self.sub = int(sub)
        self.step = 1.0 / (setup.window.detail * self.sub)
        # Probes sit off every triangle edge (on an edge the probe's triangle may face away from the
        # light while its neighbour faces it, and the shadow ray would start below the surface).
        self.m = m = (setup.mesh_count - 1) * self.sub
        self.x0 = setup.mesh_start + PROBE_OFFSET[0] * self.step
        self.y0 = setup.mesh_start + PROBE_OFFSET[1] * self.step
        self.n_lights = len(lights)
        self.words = -(-len(lights) // 32)
        x, y = np.meshgrid(self.x0 + np.arange(m) * self.step, self.y0 + np.arange(m) * self.step, indexing="xy")
        xf, yf = x.ravel(), y.ravel()
        top = _h_top(setup)
        bits = np.zeros((self.words, m * m), np.uint32)
        z = np.full(m * m, np.nan, np.float32)
        for v0 in range(0, m * m, batch):
            sl = slice(v0, min(v0 + batch, m * m))
            cnt = sl.stop - sl.start
            # A vertical probe finds each point on the surface (a height field has no overhangs).
            o = mi.Point3f(mi.Float(xf[sl]), mi.Float(yf[sl]), mi.Float(np.full(cnt, top)))
            si = setup.scene.ray_intersect(mi.Ray3f(o, mi.Vector3f(0.0, 0.0, -1.0)))
            dr.eval(si)
            z[sl] = np.where(_host(si.is_valid()), _host(si.p.z), np.nan)
            for l, wo in enumerate(np.asarray(lights, float)):
                wo_v = mi.Vector3f(*[dr.opaque(mi.Float, float(c)) for c in wo])  # one kernel for every light
                hit = setup.scene.ray_test(si.spawn_ray(wo_v), si.is_valid())
                lit = _host(si.is_valid() & (hit ^ True))
                bits[l // 32, sl] |= lit.astype(np.uint32) << np.uint32(l % 32)
        self.bits = mi.UInt32(bits.ravel())
        self.heights = heights
        if heights:
            # Height range of each probe cell's corners (NaN where a probe missed: never trusted).
            zz = z.reshape(m, m)
            q = np.stack([zz[:-1, :-1], zz[:-1, 1:], zz[1:, :-1], zz[1:, 1:]])
            lo = np.pad(q.min(axis=0), ((0, 1), (0, 1)), constant_values=np.nan)
            hi = np.pad(q.max(axis=0), ((0, 1), (0, 1)), constant_values=np.nan)
            self.lo, self.hi = mi.Float(lo.ravel()), mi.Float(hi.ravel())

    def _bit(self, vertex, light):
        import drjit as dr
        import mitsuba as mi

        word = dr.gather(mi.UInt32, self.bits, (light >> 5) * (self.m * self.m) + vertex)
        return ((word >> (light & 31)) & 1) == 1

    def lit(self, si, wo, light, active):
        """Visibility of world ``wo`` (light index ``light``, a ``UInt32`` per lane) from hits ``si``."""
        import drjit as dr
        import mitsuba as mi

        d = 1.0 / self.step
        i = mi.UInt32(dr.clip(mi.Int32(dr.floor((si.p.x - self.x0) * d)), 0, self.m - 2))
        j = mi.UInt32(dr.clip(mi.Int32(dr.floor((si.p.y - self.y0) * d)), 0, self.m - 2))
        v = j * self.m + i
        b00 = self._bit(v, light)
        b10 = self._bit(v + 1, light)
        b01 = self._bit(v + self.m, light)
        b11 = self._bit(v + self.m + 1, light)
        all_lit = b00 & b10 & b01 & b11
        all_dark = (b00 | b10 | b01 | b11) ^ True
        if self.heights:
            # A point above all four corners (a peak or ridge inside the cell) may catch light they
            # miss; one below them all (a dimple) may be shadowed where they are lit: trace those.
            tol = 1e-4
            all_dark &= si.p.z <= dr.gather(mi.Float, self.hi, v) + tol
            all_lit &= si.p.z >= dr.gather(mi.Float, self.lo, v) - tol
        mixed = active & ((all_lit | all_dark) ^ True)
        blocked = self.setup.scene.ray_test(si.spawn_ray(wo), mixed)
        return active & (all_lit | (mixed & (blocked ^ True)))


    def soft(self, si, light):
        """Visibility interpolated bilinearly between the four probes around each hit (a ``Float`` in [0, 1])."""
        import drjit as dr
        import mitsuba as mi

        d = 1.0 / self.step
        fx = (si.p.x - self.x0) * d
        fy = (si.p.y - self.y0) * d
        i = dr.clip(mi.Int32(dr.floor(fx)), 0, self.m - 2)
        j = dr.clip(mi.Int32(dr.floor(fy)), 0, self.m - 2)
        tx = dr.clip(fx - mi.Float(i), 0.0, 1.0)
        ty = dr.clip(fy - mi.Float(j), 0.0, 1.0)
        v = mi.UInt32(j) * self.m + mi.UInt32(i)
        b = [dr.select(self._bit(v + o, light), 1.0, 0.0) for o in (0, 1, self.m, self.m + 1)]
        return dr.lerp(dr.lerp(b[0], b[1], tx), dr.lerp(b[2], b[3], tx), ty)


def _direct_cached(setup, vis, si, wo, light, active):
    """``f cos V`` with ``V`` from the cached vertex visibility."""
    active = _facing(si, wo, active)
    return _shade(si, wo, vis.lit(si, wo, light, active))


def _direct_soft(vis, si, wo, light, active):
    """``f cos V`` with ``V`` interpolated between the probes: no shadow ray (the bounce paths' light)."""
    active = _facing(si, wo, active)
    return _shade(si, wo, active) * vis.soft(si, light)


# ------------------------------------------------------------------- one view
def _now(fn, *args):
    """Run ``fn(*args)`` here (the ``host`` of :func:`render_view` when no thread is given)."""
    fn(*args)


def render_view(setup: Setup, wi, lights, n: int, spp: int, rng, *, bounces: int = 4,
                clamp: float = BOUNCE_CLAMP, lane_budget: int = LANE_BUDGET, visibility=None, host=_now):
    """Values ``(n, n, n_lights, 3)`` (float64, before exposure) for one view.

    Parameters
    ----------
    setup : Setup
        From :func:`build_scene`.
    wi : ndarray (3,)
        View direction (towards the camera).
    lights : ndarray (L, 3)
        Light directions (towards the light).
    n, spp : int
        Texels per side, samples (first hits) per texel.
    rng : numpy.random.Generator
        Drives the bounce samples.
    bounces : int
        Indirect paths per first hit (0: direct light only).
    clamp : float
        Largest contribution of one indirect path per channel (a firefly
        clamp: glossy second hits otherwise dominate the noise).
    lane_budget : int
        Largest number of (sample, light) lanes per kernel launch.
    visibility : VertexVisibility, optional
        Cached visibility for these ``lights`` (default: a shadow ray per lane): the first
        hits take it where a cell's probes agree and trace a shadow ray elsewhere
        (:meth:`VertexVisibility.lit`), the bounce paths interpolate it
        (:meth:`VertexVisibility.soft`).
    host : callable, optional
        ``host(fn, *args)`` runs the numpy sums of each light chunk: at once by
        default; :func:`render` passes a one-thread executor's ``submit``, so
        the sums of one chunk overlap Dr.Jit's work on the next, and the
        returned array is complete only when the submitted calls have run.
    """
    import mitsuba as mi

    scene = setup.scene
    pts = sample_points(n, spp)
    m = len(pts)
    nb = m * bounces
    # Bounce samples: stratified per texel too (one stratum per path in each dimension).
    rnd = _lhs(n * n, spp * bounces, 3, rng).reshape(nb, 3).T if bounces else np.zeros((3, 0))
    origins = _origins(pts, np.asarray(wi, float), _h_top(setup))
    lights = np.asarray(lights, dtype=float)
    n_l = len(lights)
    if mi.variant().startswith("scalar"):
        return _render_view_scalar(scene, origins, wi, lights, n, spp, bounces, clamp, rnd)
    import drjit as dr

    wi_v = mi.Vector3f(*[dr.opaque(mi.Float, float(c)) for c in wi])  # opaque: one kernel for every view
    si1 = _first_hit(scene, mi.Point3f(*[mi.Float(c) for c in origins.T]), wi_v)
    dr.eval(si1)
    k = 0
    if bounces:
        keep, si2, w = _bounce_hits(scene, si1, rnd, bounces, lane_budget)
        k = len(keep)
    light_v = mi.Vector3f(*[mi.Float(c) for c in lights.T])
    per_chunk = max(1, min(n_l, lane_budget // (m + k)))
    # Sizes and offsets that change from view to view (k) or chunk to chunk (l0) enter the kernels as
    # opaque values, not literals: otherwise every view compiled its own copy of the same kernels
    # (about a third of the render time at 64 x 64 texels, measured with Dr.Jit's kernel history).
    m_v = dr.opaque(mi.UInt32, m)
    if k:
        k_v = dr.opaque(mi.UInt32, k)
        seg = _texel_segments(_host(keep).astype(np.int64), spp * bounces)
    out = np.empty((n_l, n * n, 3))
    scale = 1.0 / (spp * bounces) if bounces else 0.0
    for l0 in range(0, n_l, per_chunk):
        lc = min(per_chunk, n_l - l0)
        l0_v = dr.opaque(mi.UInt32, l0)
        lane = dr.arange(mi.UInt32, lc * m)
        light = lane // m_v + l0_v
        wo = dr.gather(mi.Vector3f, light_v, light)
        si = dr.gather(type(si1), si1, lane % m_v)
        val = (_direct(scene, si, wo, True) if visibility is None
               else _direct_cached(setup, visibility, si, wo, light, True))
        dr.eval(val)  # one kernel for the three channels (each block sum would otherwise re-run it)
        total = [dr.block_sum(val[c], spp) * (1.0 / spp) for c in range(3)]
        ind = []
        if k:
            lane = dr.arange(mi.UInt32, lc * k)
            light = lane // k_v + l0_v
            path = lane % k_v
            wo = dr.gather(mi.Vector3f, light_v, light)
            s2 = dr.gather(type(si2), si2, path)
            if visibility is None:
                d2 = _direct(scene, s2, wo, True)
            else:
                d2 = _direct_soft(visibility, s2, wo, light, True)
            c3 = dr.minimum(dr.gather(mi.Color3f, w, path) * d2, clamp)
            ind = [c3[c] for c in range(3)]
        dr.eval(total, ind)
        # Waits for this chunk's kernels (here, in Dr.Jit's thread); the sums run on ``host``.
        arrays = [_host(x) for x in total + ind]
        host(_chunk_sums, out[l0:l0 + lc], arrays, (total, ind), seg if k else None, scale)
    return out.reshape(n_l, n, n, 3).transpose(1, 2, 0, 3)


def _chunk_sums(vals, arrays, keep_alive, seg, scale):
    """One light chunk's values into ``vals`` ``(lc, n*n, 3)``: direct sums plus the bounce paths' runs.

    The kept paths are in path order, so each texel's are one contiguous run: a
    fixed-order sum per run (escaped paths add nothing).  Pure numpy on arrays
    already computed (``keep_alive`` holds the Dr.Jit arrays they view), so it
    may run on a host thread while Dr.Jit computes the next chunk.
    """
    lc = vals.shape[0]
    for c in range(3):
        vals[..., c] = arrays[c].reshape(lc, -1)
        if seg is not None:
            runs = np.add.reduceat(arrays[3 + c].reshape(lc, -1), seg[0], axis=1, dtype=np.float64)
            vals[:, seg[1], c] += runs * scale


def _host(x) -> np.ndarray:
    """A JIT array's values as numpy (zero-copy on the LLVM backend; ``np.asarray`` copies element-wise, slowly)."""
    return x.numpy()


def _texel_segments(keep: np.ndarray, per_texel: int):
    """Runs of kept paths by texel: ``(starts, texels)``, ``keep`` sorted ascending (path indices).

    Path ``p`` belongs to texel ``p // per_texel``; ``starts`` are the positions in ``keep``
    where a texel's run begins (for ``np.add.reduceat``), ``texels`` the texel of each run.
    """
    t = keep // per_texel
    starts = np.flatnonzero(np.diff(t, prepend=-1))
    return starts, t[starts]


def _bounce_hits(scene, si1, rnd, bounces: int, lane_budget: int):
    """The bounce paths that hit geometry: ``(keep, si2, w)`` with ``keep`` their path indices (``UInt32``).

    One pass samples every path's ray and finds its preliminary hit (kept as
    they are, a few floats per path); the kept paths' full surface
    interactions are then computed from those hits, without tracing again
    (what ``scene.ray_intersect`` does in one step).  ``lane_budget`` is not
    used here (the light loop's bound; this pass holds only a ray, a weight
    and a hit record per path).
    """
    import drjit as dr
    import mitsuba as mi

    nb = rnd.shape[1]
    s1 = dr.gather(type(si1), si1, dr.arange(mi.UInt32, nb) // bounces)
    ray, w, ok = _bounce_ray(s1, [mi.Float(r) for r in rnd])
    pi = scene.ray_intersect_preliminary(ray, False, ok)
    hit = ok & pi.is_valid()
    dr.eval(ray, w, pi, hit)
    keep = np.flatnonzero(_host(hit)).astype(np.uint32)
    if len(keep) == 0:
        return [], None, None
    keep_v = mi.UInt32(keep)
    ray_k = dr.gather(mi.Ray3f, ray, keep_v)
    si2 = dr.gather(type(pi), pi, keep_v).compute_surface_interaction(ray_k, mi.RayFlags.All)
    w = dr.gather(mi.Color3f, w, keep_v)
    dr.eval(si2, w)
    return keep_v, si2, w


def _render_view_scalar(scene, origins, wi, lights, n, spp, bounces, clamp, rnd):
    """The scalar-variant path: the same physics (exact visibility), one Python call per sample and light."""
    import mitsuba as mi

    wi_v = mi.Vector3f(*[float(c) for c in wi])
    light_v = [mi.Vector3f(*[float(c) for c in l]) for l in lights]
    acc = np.zeros((len(origins), len(lights), 3))
    for k, o in enumerate(origins):
        si1 = _first_hit(scene, mi.Point3f(*[float(c) for c in o]), wi_v)
        if not si1.is_valid():
            continue
        paths = [_bounce(scene, si1, [float(r) for r in rnd[:, k * bounces + b]]) for b in range(bounces)]
        for j, wo in enumerate(light_v):
            acc[k, j] = np.asarray(_direct(scene, si1, wo, True))
            for si2, w in paths:
                if si2 is not None and si2.is_valid():
                    acc[k, j] += np.asarray(_bounce_light(scene, si2, w, wo, clamp)) / bounces
    return acc.reshape(n, n, spp, len(lights), 3).mean(axis=2)


# ---------------------------------------------------------------- the driver
def finish(values: np.ndarray, material: Material) -> np.ndarray:
    """Apply the material's exposure; LDR materials are clamped to ``[0, 1]``."""
    v = values * material.exposure
    return v if material.hdr else np.clip(v, 0.0, 1.0)


def dtype_for(material: Material) -> str:
    """Storage type: float16 covers 8-bit LDR data; HDR keeps float32."""
    return "float32" if material.hdr else "float16"


def render(material="wool", texels: int = 32, spp: int | None = None, seed: int = 0, *,
           views: np.ndarray | None = None, lights: np.ndarray | None = None, out=None,
           progress: bool = True, variant: str | None = None, detail: int | None = None,
           bounces: int | None = None, clamp: float = BOUNCE_CLAMP, lane_budget: int = LANE_BUDGET,
           visibility: str = "cached") -> np.ndarray:
    """Render a material's BTF at the given view and light directions.

    Parameters
    ----------
    material : str or Material
        A name from :data:`compressor.synth.materials.MATERIALS` or a Material.
    texels : int
        Texels per side of the (square) BTF: the crop ``[0, N)^2`` of the material's surface.
    spp : int, optional
        Samples per texel (default: the material's).
    seed : int
        Render seed; the same seed gives identical values.
    views, lights : ndarray (N, 3), optional
        Unit directions in the local frame; default the UBO2003 81 x 81 set.
        Tests pass a subset to stay fast.
    out : array-like, optional
        Destination of shape ``(texels, texels, n_views, n_lights, 3)``, e.g. a
        :class:`~btfcore.container.BTFWriter` memmap; written one view at a time.
    progress : bool
        Show a tqdm bar over the views.
    variant : str, optional
        Mitsuba variant (default: :func:`select_variant`).
    detail : int, optional
        Height-field vertices per texel (default: the material's).
    bounces : int, optional
        Indirect paths per first hit (default: the material's; 0 = direct light only).
    clamp : float
        Largest contribution of one indirect path (per unit irradiance, before exposure).
    lane_budget : int
        Largest number of samples x lights traced in one kernel launch.
    visibility : {"cached", "exact"}
        How light visibility is found (module docstring); the scalar variant is always exact.

    Returns
    -------
    ndarray
        ``out`` if given, else a new float32 array, values after exposure
        (LDR clamped to [0, 1]).

    Examples
    --------
    >>> from btfcore.parameterization import direction_set
    >>> d = direction_set("ubo2003")[:3]
    >>> v = render("wool", texels=4, spp=1, views=d, lights=d, progress=False)
    >>> v.shape
    (4, 4, 3, 3, 3)
    """
    from tqdm import tqdm

    mat = get_material(material)
    used = select_variant(variant)
    views = param.direction_set("ubo2003") if views is None else np.asarray(views, float).reshape(-1, 3)
    lights = param.direction_set("ubo2003") if lights is None else np.asarray(lights, float).reshape(-1, 3)
    spp = int(spp or mat.spp)
    bounces = mat.bounces if bounces is None else int(bounces)
    if texels < 1 or spp < 1 or bounces < 0:
        raise ValueError(f"texels and spp must be positive, bounces non-negative; got {texels}, {spp}, {bounces}")
    if visibility not in VISIBILITY:
        raise ValueError(f"visibility must be one of {', '.join(VISIBILITY)}, got {visibility!r}")
    setup = build_scene(mat, texels, detail)
    shape = (texels, texels, len(views), len(lights), 3)
    if out is None:
        out = np.zeros(shape, np.float32)
    elif tuple(out.shape) != shape:
        raise ValueError(f"out has shape {tuple(out.shape)}, expected {shape}")
    vis = None
    if visibility == "cached" and not used.startswith("scalar"):
        vis = VertexVisibility(setup, lights)
    bar = tqdm(total=len(views), desc=f"synth {mat.name}", unit="view", disable=not progress)
    # One host thread sums each light chunk and writes each finished view (numpy, in order) while
    # this thread drives Dr.Jit's kernels for the next chunk: both cores stay busy.  It never
    # calls Dr.Jit; the values do not depend on the timing.
    pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="synth-host")
    pending, chunks = deque(), []

    def host(fn, *args):
        chunks.append(pool.submit(fn, *args))

    try:
        for v, wi in enumerate(views):
            rng = np.random.default_rng([int(seed), v])
            vals = render_view(setup, wi, lights, texels, spp, rng, bounces=bounces, clamp=clamp,
                               lane_budget=lane_budget, visibility=vis, host=host)
            pending.append(pool.submit(_store, out, v, vals, mat, chunks[:]))
            chunks.clear()
            while pending and (len(pending) > 1 or pending[0].done()):
                pending.popleft().result()  # raises what the host thread raised
                bar.update(1)
        while pending:
            pending.popleft().result()
            bar.update(1)
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
        bar.close()
    return out


def _store(out, v, vals, mat, chunks) -> None:
    """Write view ``v`` once its chunk sums (``chunks``: futures, already run on this same thread) are in."""
    for c in chunks:
        c.result()  # re-raises a failed sum instead of storing a partial view
    out[:, :, v] = finish(vals, mat).astype(out.dtype)


def angles(dirs: np.ndarray) -> np.ndarray:
    """``(theta, phi)`` pairs in radians of unit vectors ``(N, 3)``, as the container stores them."""
    theta, phi = param.local_to_spherical(dirs[:, 0], dirs[:, 1], dirs[:, 2])
    return np.stack([theta, phi], axis=-1)


def render_to_file(path, material="wool", texels: int = 32, spp: int | None = None, seed: int = 0, *,
                   views=None, lights=None, progress: bool = True, variant: str | None = None,
                   detail: int | None = None, bounces: int | None = None, visibility: str = "cached"):
    """Render straight into a ``.btfc`` container (kind ``measured``), streamed view by view.

    The file appears atomically when the render finishes (Ctrl-C leaves nothing).
    Returns the written :class:`~btfcore.container.BTF`, opened read-only.
    """
    from btfcore.container import BTF, BTFWriter

    mat = get_material(material)
    views = param.direction_set("ubo2003") if views is None else np.asarray(views, float).reshape(-1, 3)
    lights = param.direction_set("ubo2003") if lights is None else np.asarray(lights, float).reshape(-1, 3)
    spp = int(spp or mat.spp)
    bounces = mat.bounces if bounces is None else int(bounces)
    meta = {"material": mat.name, "description": mat.description, "seed": int(seed), "spp": spp,
            "bounces": bounces, "bounce_clamp": BOUNCE_CLAMP, "visibility": visibility,
            "texels": int(texels), "exposure": float(mat.exposure), "source": "mlvq synth",
            "renderer": "mitsuba " + _mitsuba_version(), "period_texels": int(mat.period),
            "texel_mm": float(mat.texel_mm), "world_texels": int(mat.world_for(texels)),
            "detail": int(detail or mat.detail), "variation": mat.variation}
    # The writer only reads the template's shape and dtype: a zero-strided view costs no memory.
    shape = (texels, texels, len(views), len(lights), 3)
    data = np.lib.stride_tricks.as_strided(np.zeros(1, dtype_for(mat)), shape, (0,) * 5)
    template = BTF(data=data, kind="measured", hdr=mat.hdr, views=angles(views), lights=angles(lights),
                   metadata=meta)
    with BTFWriter(path, template) as w:
        render(mat, texels, spp, seed, views=views, lights=lights, out=w.data, progress=progress,
               variant=variant, detail=detail, bounces=bounces, visibility=visibility)
    return w.btf


def _mitsuba_version() -> str:
    import mitsuba as mi

    return str(getattr(mi, "__version__", "3"))
