"""Render a material's BTF with Mitsuba 3: rectified orthographic views, directional lights.

How one value is measured
-------------------------
For view ``wi`` and light ``wo`` (unit vectors in the local frame of
:mod:`compressor.parameterization`, which here is also the world frame: the
tile's base plane is ``z = 0``, world ``x`` = texture ``u``), texel ``(y, x)``
of an ``N x N`` BTF is the base-plane square ``[x/N, (x+1)/N) x [y/N, (y+1)/N)``.
Each sample picks a point ``b`` in that square and shoots a ray from
``b + s wi`` (``s`` puts the origin above the highest micro-geometry) along
``-wi``.  Every image is thereby *rectified*: texel ``(y, x)`` is the same
base-plane point in every view, as in a measured BTF after registration.

At the first hit ``x1`` the value is

    ``f(x1, -ray, wo) cos(theta_o) V(x1, wo)``                   (direct light)
    ``+ mean_j min(w_j f(x2_j, ..., wo) cos V(x2_j, wo), clamp)``  (one indirect bounce)

where ``f cos`` is Mitsuba's ``BSDF.eval`` (it includes the cosine at the
micro-surface), ``V`` a shadow ray, and ``x2_j`` the hits of ``bounces``
BSDF-sampled rays from ``x1`` with sample weights ``w_j``; ``clamp`` (1 per
unit irradiance) cuts the rare glossy second hits that would otherwise
dominate the noise.  The light is a directional beam of unit
irradiance (perpendicular to the beam), so the value is reflected radiance per
unit irradiance: the project's convention (:mod:`compressor.container`).
A flat Lambertian plane of albedo ``a`` gives ``a cos(theta_l) / pi``.

Neighbouring tiles
------------------
The scene holds the tile and its eight neighbours (3 x 3 copies).  Because the
geometry is periodic, every secondary ray is first moved back into the centre
tile by an integer offset (exact in floating point), so a ray always has at
least one whole tile of geometry around it: oblique views and shadows see no
edge.

Determinism
-----------
The sample positions inside a texel are a fixed jittered Latin hypercube per
texel, identical in every view and for every seed (:func:`sample_points`);
the BSDF samples of the bounce, stratified the same way, come from numpy
seeded by ``(seed, view index)``.  Dr.Jit evaluates each lane independently, so one seed gives identical bytes on every run.

Cost
----
Primary and bounce hits depend on the view only, so they are traced once per
view and gathered for every light; each light then costs one shadow ray and
one BSDF evaluation per first hit and per bounce path that hit geometry
(escaped paths are dropped before the light loop).  Lanes are processed in
chunks of at most ``lane_budget`` (lights x samples), which bounds memory for
256 x 256 texels.
"""
from __future__ import annotations

import numpy as np

from .. import parameterization as param
from ..errors import ConfigError
from .geometry import tile_mesh_arrays
from .materials import COLOUR, Material, get_material

#: Preferred Mitsuba variants, fastest first.
VARIANTS = ("llvm_ad_rgb", "scalar_rgb")
#: Largest contribution of one indirect path (a firefly clamp, see :func:`render_view`).
BOUNCE_CLAMP = 1.0
#: Lanes (samples x lights) per Dr.Jit kernel launch.
LANE_BUDGET = 1 << 22


def select_variant(variant: str | None = None) -> str:
    """Set and return the Mitsuba variant used for rendering.

    ``llvm_ad_rgb`` when available, else ``scalar_rgb`` (much slower: one Python
    call per sample).  Importing :mod:`compressor` first has pointed Dr.Jit at
    a working libLLVM (:mod:`compressor.llvm`).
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
def build_scene(material: Material, resolution: int | None = None):
    """The material's tile and its eight neighbours as a Mitsuba scene.

    Returns
    -------
    scene : mitsuba.Scene
    h_min, h_max : float
        Height range of the micro-geometry (tile units).
    """
    import mitsuba as mi

    n = int(resolution or material.resolution)
    tile = material.build(n)
    colour = mi.load_dict({"type": "bitmap", "bitmap": mi.Bitmap(np.ascontiguousarray(tile.colour, np.float32)),
                           "raw": True, "wrap_mode": "repeat", "filter_type": "bilinear"})
    shapes = {"type": "scene"}
    for label, bsdf in enumerate(material.bsdfs):
        arrays = tile_mesh_arrays(tile, label)
        if arrays is None:
            continue
        pos, faces, uv, col, nrm = arrays
        offsets = np.array([(dx, dy, 0.0) for dy in (-1, 0, 1) for dx in (-1, 0, 1)], np.float32)
        nv = len(pos)
        pos9 = (pos[None] + offsets[:, None]).reshape(-1, 3)
        faces9 = (faces[None] + (np.arange(9, dtype=np.uint32) * nv)[:, None, None]).reshape(-1, 3)
        props = mi.Properties()
        props["bsdf"] = mi.load_dict(_with_colour(bsdf, colour))
        mesh = mi.Mesh(f"{material.name}-{label}", len(pos9), len(faces9), props=props,
                       has_vertex_normals=True, has_vertex_texcoords=True)
        p = mi.traverse(mesh)
        # Buffers keep their own array types (mi.Float in JIT variants, dynamic arrays in scalar ones).
        buffers = {
            "vertex_positions": pos9,
            "faces": faces9,
            "vertex_normals": np.tile(nrm, (9, 1)),
            # Bitmap pixel k has its centre at (k + 0.5) / n: shift so vertex k reads pixel k.
            "vertex_texcoords": np.tile(uv + 0.5 / n, (9, 1)),
        }
        for key, arr in buffers.items():
            p[key] = type(p[key])(np.ascontiguousarray(arr).ravel())
        p.update()
        shapes[f"label{label}"] = mesh
    if len(shapes) == 1:
        raise ValueError(f"material {material.name!r} has no geometry")
    return mi.load_dict(shapes), float(tile.height.min()), float(tile.height.max())


def _with_colour(d, texture):
    """Copy of a BSDF dict with every :data:`~.materials.COLOUR` placeholder replaced by ``texture``."""
    if d == COLOUR:
        return texture
    if isinstance(d, dict):
        return {k: _with_colour(v, texture) for k, v in d.items()}
    return d


# ---------------------------------------------------------- per-sample physics
def _spawn_wrapped(si, d):
    """A ray leaving ``si`` along world ``d``, moved into the centre tile.

    Moving by whole tiles is exact in floating point and the scene is
    periodic, so the ray sees the same geometry with one tile of margin.
    """
    import drjit as dr
    import mitsuba as mi

    ray = si.spawn_ray(d)
    ray.o = mi.Point3f(ray.o.x - dr.floor(si.p.x), ray.o.y - dr.floor(si.p.y), ray.o.z)
    return ray


def _direct(scene, si, wo, active):
    """``f cos V`` at ``si`` for a unit-irradiance directional light from world ``wo``."""
    import drjit as dr
    import mitsuba as mi

    active = active & si.is_valid() & (dr.dot(si.n, wo) > 0)
    # ``^ True`` negates both a Dr.Jit mask and a Python bool (``~True`` would be -2).
    lit = active & (scene.ray_test(_spawn_wrapped(si, wo), active) ^ True)
    if lit is False:
        # Scalar variants: a missed ray has no BSDF to call (JIT variants mask instead).
        return mi.Color3f(0.0)
    ctx = mi.BSDFContext()
    f = si.bsdf().eval(ctx, si, si.to_local(wo), lit)
    return dr.select(lit, f, 0.0)


def _first_hit(scene, origin, wi, active=True):
    """First hit of the rays from ``origin`` along ``-wi``."""
    import mitsuba as mi

    return scene.ray_intersect(mi.Ray3f(origin, -wi), active)


def _bounce(scene, si1, rnd):
    """Hit and weight of one BSDF-sampled bounce from ``si1``.

    ``rnd`` holds three uniform numbers per lane.  Returns ``(si2, w)``;
    ``si2`` is ``None`` in scalar variants when there is nothing to trace.
    """
    import drjit as dr
    import mitsuba as mi

    ok1 = si1.is_valid()
    if ok1 is False:
        return None, mi.Color3f(0.0)  # scalar variants: nothing hit, nothing to sample
    bs, w = si1.bsdf().sample(mi.BSDFContext(), si1, rnd[0], mi.Point2f(rnd[1], rnd[2]), ok1)
    d = si1.to_world(bs.wo)
    ok2 = ok1 & (bs.pdf > 0) & (dr.dot(si1.n, d) > 0) & (dr.max(w) > 0)
    if ok2 is False:
        return None, mi.Color3f(0.0)
    si2 = scene.ray_intersect(_spawn_wrapped(si1, d), ok2)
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


def sample_points(n: int, spp: int) -> np.ndarray:
    """Base-plane points ``(n*n*spp, 2)`` in tile units, texel-major (row ``y``, column ``x``).

    The ``spp`` points of a texel are a jittered Latin hypercube
    (:func:`_lhs`), different for every texel but *the same in every view and
    for every render seed*: each texel value is a fixed quadrature of the
    texel's footprint, so it changes smoothly with the view and light
    instead of carrying independent sampling noise in each of the 6561
    images (noise that vector quantization could not share, see
    mlvq-reference.md section 1).  The render seed drives the bounce only.
    """
    rng = np.random.default_rng([PATTERN_SEED, n, spp])
    frac = _lhs(n * n, spp, 2, rng)
    y, x = np.divmod(np.arange(n * n), n)
    pts = (np.stack([x, y], -1)[:, None, :] + frac) / n
    return pts.reshape(-1, 2)


def _origins(pts: np.ndarray, wi: np.ndarray, h_top: float) -> np.ndarray:
    """Ray origins above the tile on the lines through ``pts`` along ``wi``, wrapped into ``[0, 1)^2``."""
    s = h_top / max(wi[2], 1e-6)
    o = np.empty((len(pts), 3))
    o[:, :2] = pts + s * wi[:2]
    o[:, :2] -= np.floor(o[:, :2])
    o[:, 2] = s * wi[2]
    return o


# ------------------------------------------------------------------- one view
def render_view(scene, h_range, wi, lights, n: int, spp: int, rng, *, bounces: int = 4,
                clamp: float = BOUNCE_CLAMP, lane_budget: int = LANE_BUDGET):
    """Values ``(n, n, n_lights, 3)`` (float64, before exposure) for one view.

    Parameters
    ----------
    scene, h_range
        From :func:`build_scene` (``h_range = (h_min, h_max)``).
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
    """
    import mitsuba as mi

    pts = sample_points(n, spp)
    m = len(pts)
    nb = m * bounces
    # Bounce samples: stratified per texel too (one stratum per path in each dimension).
    rnd = _lhs(n * n, spp * bounces, 3, rng).reshape(nb, 3).T if bounces else np.zeros((3, 0))
    origins = _origins(pts, np.asarray(wi, float), h_range[1] + 1e-3 + 1e-3 * abs(h_range[1]))
    lights = np.asarray(lights, dtype=float)
    n_l = len(lights)
    if mi.variant().startswith("scalar"):
        return _render_view_scalar(scene, origins, wi, lights, n, spp, bounces, clamp, rnd)
    import drjit as dr

    wi_v = mi.Vector3f(*[float(c) for c in wi])
    si1 = _first_hit(scene, mi.Point3f(*[mi.Float(c) for c in origins.T]), wi_v)
    dr.eval(si1)
    k = 0
    if bounces:
        # Path j bounces from first hit j // bounces (texel-major order is kept).
        si1b = dr.gather(type(si1), si1, dr.arange(mi.UInt32, nb) // bounces)
        si2, w = _bounce(scene, si1b, [mi.Float(r) for r in rnd])
        # Most bounce rays of a shallow relief escape to the sky: trace lights only for
        # the paths that hit something (compacted), and add them back by owner.
        keep = np.flatnonzero(np.asarray(si2.is_valid() & (dr.max(w) > 0), dtype=bool))
        k = len(keep)
        owner = keep // bounces
        if k:
            si2 = dr.gather(type(si2), si2, mi.UInt32(keep))
            w = dr.gather(mi.Color3f, w, mi.UInt32(keep))
            dr.eval(si2, w)
    light_v = mi.Vector3f(*[mi.Float(c) for c in lights.T])
    per_chunk = max(1, min(n_l, lane_budget // (m + k)))
    out = np.empty((n_l, n * n, 3))
    for l0 in range(0, n_l, per_chunk):
        lc = min(per_chunk, n_l - l0)
        lane = dr.arange(mi.UInt32, lc * m)
        wo = dr.gather(mi.Vector3f, light_v, lane // m + l0)
        val = _as_rows(_direct(scene, dr.gather(type(si1), si1, lane % m), wo, True), lc * m)
        if k:
            lane = dr.arange(mi.UInt32, lc * k)
            wo = dr.gather(mi.Vector3f, light_v, lane // k + l0)
            ind = _as_rows(_bounce_light(scene, dr.gather(type(si2), si2, lane % k),
                                         dr.gather(mi.Color3f, w, lane % k), wo, clamp), lc * k)
            target = (np.arange(lc)[:, None] * m + owner[None, :]).ravel()
            for c in range(3):
                val[:, c] += np.bincount(target, weights=ind[:, c], minlength=lc * m) / bounces
        out[l0:l0 + lc] = val.reshape(lc, n * n, spp, 3).mean(axis=2)
    return out.reshape(n_l, n, n, 3).transpose(1, 2, 0, 3)


def _as_rows(colour, count: int) -> np.ndarray:
    """A Dr.Jit ``Color3f`` of ``count`` lanes as a float64 array ``(count, 3)``."""
    arr = np.asarray(colour, dtype=np.float64)
    return arr.T if arr.shape == (3, count) and count != 3 else arr.reshape(count, 3)


def _render_view_scalar(scene, origins, wi, lights, n, spp, bounces, clamp, rnd):
    """The scalar-variant path: the same physics, one Python call per sample and light."""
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
           progress: bool = True, variant: str | None = None, resolution: int | None = None,
           bounces: int | None = None, clamp: float = BOUNCE_CLAMP, lane_budget: int = LANE_BUDGET) -> np.ndarray:
    """Render a material's BTF at the given view and light directions.

    Parameters
    ----------
    material : str or Material
        A name from :data:`compressor.synth.materials.MATERIALS` or a Material.
    texels : int
        Texels per side of the (square) BTF; one tile of the material.
    spp : int, optional
        Samples per texel (default: the material's).
    seed : int
        Render seed; the same seed gives identical values.
    views, lights : ndarray (N, 3), optional
        Unit directions in the local frame; default the UBO2003 81 x 81 set.
        Tests pass a subset to stay fast.
    out : array-like, optional
        Destination of shape ``(texels, texels, n_views, n_lights, 3)``, e.g. a
        :class:`~compressor.container.BTFWriter` memmap; written one view at a time.
    progress : bool
        Show a tqdm bar over the views.
    variant : str, optional
        Mitsuba variant (default: :func:`select_variant`).
    resolution : int, optional
        Vertex grid of the tile (default: the material's).
    bounces : int, optional
        Indirect paths per first hit (default: the material's; 0 = direct light only).
    clamp : float
        Largest contribution of one indirect path (per unit irradiance, before exposure).
    lane_budget : int
        Largest number of samples x lights traced in one kernel launch.

    Returns
    -------
    ndarray
        ``out`` if given, else a new float32 array, values after exposure
        (LDR clamped to [0, 1]).

    Examples
    --------
    >>> from compressor.parameterization import direction_set    # doctest: +SKIP
    >>> d = direction_set("ubo2003")[:3]
    >>> v = render("wool", texels=4, spp=1, views=d, lights=d)
    >>> v.shape
    (4, 4, 3, 3, 3)
    """
    from tqdm import tqdm

    mat = get_material(material)
    select_variant(variant)
    views = param.direction_set("ubo2003") if views is None else np.asarray(views, float).reshape(-1, 3)
    lights = param.direction_set("ubo2003") if lights is None else np.asarray(lights, float).reshape(-1, 3)
    spp = int(spp or mat.spp)
    bounces = mat.bounces if bounces is None else int(bounces)
    if texels < 1 or spp < 1 or bounces < 0:
        raise ValueError(f"texels and spp must be positive, bounces non-negative; got {texels}, {spp}, {bounces}")
    scene, h_min, h_max = build_scene(mat, resolution)
    shape = (texels, texels, len(views), len(lights), 3)
    if out is None:
        out = np.zeros(shape, np.float32)
    elif tuple(out.shape) != shape:
        raise ValueError(f"out has shape {tuple(out.shape)}, expected {shape}")
    bar = tqdm(total=len(views), desc=f"synth {mat.name}", unit="view", disable=not progress)
    try:
        for v, wi in enumerate(views):
            rng = np.random.default_rng([int(seed), v])
            vals = render_view(scene, (h_min, h_max), wi, lights, texels, spp, rng, bounces=bounces, clamp=clamp,
                               lane_budget=lane_budget)
            out[:, :, v] = finish(vals, mat).astype(out.dtype)
            bar.update(1)
    finally:
        bar.close()
    return out


def angles(dirs: np.ndarray) -> np.ndarray:
    """``(theta, phi)`` pairs in radians of unit vectors ``(N, 3)``, as the container stores them."""
    theta, phi = param.local_to_spherical(dirs[:, 0], dirs[:, 1], dirs[:, 2])
    return np.stack([theta, phi], axis=-1)


def render_to_file(path, material="wool", texels: int = 32, spp: int | None = None, seed: int = 0, *,
                   views=None, lights=None, progress: bool = True, variant: str | None = None,
                   resolution: int | None = None, bounces: int | None = None):
    """Render straight into a ``.btfc`` container (kind ``measured``), streamed view by view.

    The file appears atomically when the render finishes (Ctrl-C leaves nothing).
    Returns the written :class:`~compressor.container.BTF`, opened read-only.
    """
    from ..container import BTF, BTFWriter

    mat = get_material(material)
    views = param.direction_set("ubo2003") if views is None else np.asarray(views, float).reshape(-1, 3)
    lights = param.direction_set("ubo2003") if lights is None else np.asarray(lights, float).reshape(-1, 3)
    spp = int(spp or mat.spp)
    bounces = mat.bounces if bounces is None else int(bounces)
    meta = {"material": mat.name, "description": mat.description, "seed": int(seed), "spp": spp,
            "bounces": bounces, "bounce_clamp": BOUNCE_CLAMP,
            "texels": int(texels), "exposure": float(mat.exposure), "source": "mlvq synth",
            "renderer": "mitsuba " + _mitsuba_version(), "geometry_resolution": int(resolution or mat.resolution)}
    # The writer only reads the template's shape and dtype: a zero-strided view costs no memory.
    shape = (texels, texels, len(views), len(lights), 3)
    data = np.lib.stride_tricks.as_strided(np.zeros(1, dtype_for(mat)), shape, (0,) * 5)
    template = BTF(data=data, kind="measured", hdr=mat.hdr, views=angles(views), lights=angles(lights),
                   metadata=meta)
    with BTFWriter(path, template) as w:
        render(mat, texels, spp, seed, views=views, lights=lights, out=w.data, progress=progress,
               variant=variant, resolution=resolution, bounces=bounces)
    return w.btf


def _mitsuba_version() -> str:
    import mitsuba as mi

    return str(getattr(mi, "__version__", "3"))
