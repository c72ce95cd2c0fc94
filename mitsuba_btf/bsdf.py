"""The ``btf`` BSDF: a measured (or rendered) BTF rendered from MLVQ codebooks.

.. _bsdf-btf:

BTF (:monosp:`btf`)
-------------------

.. pluginparameters::

 * - filename
   - |string|
   - A ``.mlvq`` file (MLVQ codebooks, read by :func:`btfcore.mlvq_format.read_mlvq`)
     or a resampled ``.btfc`` container (uncompressed tensor, for reference
     renders; decoded by the same interpolation code).  Required.
 * - to_uv
   - |transform|
   - Affine transform applied to the surface's ``uv`` before the texel lookup
     (default: identity).  Only its 2D part (``u' = m00 u + m01 v + m03``,
     ``v' = m10 u + m11 v + m13``) is used.
 * - tile
   - |float|
   - Uniform tiling factor applied after ``to_uv``: the material repeats
     ``tile`` times across the unit ``uv`` square (default: 1).
 * - scale
   - |float|
   - Multiplies every value (default: 1).
 * - filter_type
   - |string|
   - Spatial filter, Mitsuba's names as for ``bitmap``: ``bilinear`` (default:
     the four texels around the point, weighted, each decoded through the
     codebook chain; wraps at the tile edge) or ``nearest`` (one texel).
 * - stochastic
   - |string|
   - Stochastic filtering (:mod:`mitsuba_btf.filtering`): ``texels+view``
     (default: one of the filter's texel taps per lookup, drawn with
     probability equal to its weight, so a ``bilinear`` or mip-blended lookup
     costs one texel, and one of the four view corners of the direction grid,
     drawn by its bilinear weight: one codebook chain to level 2), ``texels``
     (the texel only, the 16 direction corners exact) or ``none`` (the exact
     filter: every tap and corner decoded and weighted).  The
     expected value over the draws is the exact filter; the draws add noise
     that the pixel's samples average away (docs/plugin.md, "Stochastic
     filtering", for the equal-time errors that chose the default).
 * - mipmap
   - |bool|
   - Use mip levels under minification, blending the two levels around the
     pixel's footprint (trilinear with ``bilinear``).  Default: the file's own
     levels when it has them (``mlvq compress --mip``).  ``true`` on a
     resampled ``.btfc`` builds a pyramid at load (the compressor's box
     filter); ``false`` reads level 0 only.  The footprint needs the sensor:
     :func:`mitsuba_btf.prepare` (called by :mod:`mitsuba_btf.scene_render`).

The BSDF decodes the BTF ``B(x, view, light)`` of its file at the surface
point.  ``view`` is ``si.wi`` and ``light`` is ``wo``, both in the local
shading frame (``z`` = normal, ``x`` = the texture's ``u`` direction).

* Texels: :mod:`mitsuba_btf.filtering` (the one place that decides which
  texels a lookup reads, for ``eval``, ``sample`` and ``pdf`` alike).
  ``nearest``: ``x = floor(frac(u') W)``, ``y = floor(frac(v') H)`` (row ``y``,
  column ``x`` of the container); ``bilinear``: the four texels around
  ``(frac(u') W - 1/2, frac(v') H - 1/2)``, wrapping; with mip levels, the
  same on the two levels around ``log2`` of the footprint, blended.
* Stochastic filtering (``stochastic``, default ``texels+view``): the lookup
  draws one of those taps with probability equal to its weight (and, with
  ``texels+view``, one of the four view corners by its bilinear weight) from
  a random number per lookup, a hash of the interaction (``si.p``,
  ``si.uv``, ``si.wi``; never ``wo``).  Why it is well defined: Mitsuba's
  ``eval`` and ``pdf`` receive no sample, but the calls at one path vertex
  (``eval_pdf`` for the emitter sample, ``sample`` with its ``pdf``) see the
  same interaction and so draw the same texel and corner; given the draw
  the plugin is an ordinary BSDF whose ``eval``, ``sample`` and ``pdf``
  agree, so the estimate is unbiased for the drawn lookup, and the draw has
  probability equal to its filter weight, so the expectation is the exact
  filter.  Why it is uncorrelated with the path's other decisions: the
  sampler's dimensions at the vertex (BSDF and emitter samples) are not
  inputs of the hash, and its input, the hit point, is a continuous
  function of the earlier dimensions that a full-avalanche mixer turns into
  an independent word for every sample (the filter weights vary over whole
  texels, the hash over the last bit of ``p``).
* Directions: linear interpolation over the 16 x 7 x 11 x 11
  ``(phi_v, theta_v, alpha, sin beta)`` grid of
  :mod:`btfcore.parameterization`: ``phi_v`` periodic, ``theta_v`` clamped
  to ``[0, 90]`` deg, ``alpha`` and ``sin beta`` clamped to their grids.
  Each of the 16 corners is decoded to RGB first (luminance and chroma
  recombined in the file's colour model), so the result is the multilinear
  interpolation of the RGB tensor.
* Value convention: a BTF value is reflected radiance per unit beam
  irradiance, so it **already contains the light's cosine** (as the
  measured images and the renderer of materials do).  ``eval`` returns it
  unchanged, which is what Mitsuba expects of ``eval`` (BSDF times cosine).
  Directions below the horizon (``wi.z <= 0`` or ``wo.z <= 0``) give zero.
* Sampling: ``sample`` draws ``wo`` from the stored PDF chain with the view
  fixed (texel tap and view corner by weight times luminance, then ``alpha``
  from the level-2 scales,
  then ``sin beta`` from the level-1 vector, piecewise-linear CDFs; see
  :mod:`mitsuba_btf.sampling`); ``pdf`` is the exact density of that sampler.

The plugin is registered for every Mitsuba variant by ``import mitsuba_btf``
(also for a variant set after the import).  Files whose version or
parameterization it does not understand are refused at scene load with a
message naming the file and both values.

.. tabs::

    .. code-tab:: xml

        <bsdf type="btf">
            <string name="filename" value="wool.mlvq"/>
            <float name="tile" value="8"/>
        </bsdf>

    .. code-tab:: python

        import mitsuba as mi
        mi.set_variant("llvm_ad_rgb")
        import mitsuba_btf  # registers "btf"
        bsdf = mi.load_dict({"type": "btf", "filename": "wool.mlvq", "tile": 8.0})
"""
from __future__ import annotations

import itertools

import drjit as dr
import mitsuba as mi
import numpy as np

from btfcore.errors import BTFFormatError, ConfigError

from . import interpolate, filtering, sampling, tables

_DOC = __doc__

#: In-memory sources (``filename = "memory:<key>"``), for tests and tools that
#: hold an :class:`~btfcore.codebooks.MLVQ` or a resampled BTF without a file.
_MEMORY: dict = {}
_KEYS = itertools.count()


def _load_tables(filename, mipmap=None):
    if filename.startswith("memory:"):
        key = filename[len("memory:"):]
        if key not in _MEMORY:
            raise ConfigError(f"btf: no in-memory BTF registered as {filename!r}")
        host = _MEMORY[key]
        if mipmap and isinstance(host, tables.DenseTables) and len(host.levels) == 1:
            raise ConfigError(f"btf: {filename}: mipmap=true on an in-memory BTF needs "
                              "memory_source(btf, mipmap=True)")
        return host
    return tables.load(filename, mipmap)


def _uv_matrix(props):
    """The 2 x 3 affine uv transform from ``to_uv`` and ``tile``."""
    m = np.eye(4)
    if "to_uv" in props:
        m = np.array(props.get("to_uv").matrix, dtype=np.float64).reshape(4, 4)
    a = np.array([[m[0, 0], m[0, 1], m[0, 3]], [m[1, 0], m[1, 1], m[1, 3]]])
    return a * float(props.get("tile", 1.0))


def _define(base):
    """Create the plugin class for the current variant (``mi.BSDF`` differs per variant)."""

    class BTFBSDF(base):
        def __init__(self, props):
            # Everything that can fail runs before the base constructor: that one
            # registers the instance with Dr.Jit, and a half-built registered
            # instance would be traced by every later BSDF call of the variant.
            if "filename" not in props:
                raise ConfigError("btf: the parameter 'filename' (a .mlvq or resampled .btfc file) is required")
            filename = str(props.get("filename"))
            filter_type = str(props.get("filter_type", "bilinear"))
            if filter_type not in filtering.FILTERS:
                raise ConfigError(f"btf: filter_type must be {' or '.join(map(repr, filtering.FILTERS))}, "
                                  f"not {filter_type!r}")
            stochastic = str(props.get("stochastic", filtering.DEFAULT_STOCHASTIC))
            if stochastic not in filtering.STOCHASTIC:
                raise ConfigError(f"btf: stochastic must be {', '.join(map(repr, filtering.STOCHASTIC[:-1]))} or "
                                  f"{filtering.STOCHASTIC[-1]!r} (none: the exact filter), not {stochastic!r}")
            mipmap = bool(props.get("mipmap")) if "mipmap" in props else None
            host = _load_tables(filename, mipmap)
            uv = [[float(x) for x in row] for row in _uv_matrix(props)]  # Python floats: plain arithmetic
            scale = float(props.get("scale", 1.0))
            t = interpolate.device_tables(host)
            base.__init__(self, props)
            self.filename, self.host, self.kind, self.t = filename, host, host.kind, t
            self.fetchers = interpolate.FETCHERS[self.kind]
            if not interpolate.is_scalar() and not filename.startswith("memory:"):
                # The device arrays are copies: a 256 x 256 reference container is gigabytes.
                self.host.release()
            self.uv, self.scale = uv, scale
            self.filter_type, self.stochastic = filter_type, stochastic
            self.levels = list(host.levels) if mipmap is not False else host.levels[:1]
            #: A pixel spans ``pixel_offset + t * pixel_angle`` across a ray (set by :meth:`set_pixel_footprint`).
            self.pixel_angle, self.pixel_offset = 0.0, 0.0
            self._warned = False
            if mipmap and len(self.levels) == 1:
                mi.Log(mi.LogLevel.Warn, f"btf: {filename} has no mip levels (write it with `mlvq compress --mip`); "
                                         "rendering level 0 only")
            flags = mi.BSDFFlags.GlossyReflection | mi.BSDFFlags.FrontSide
            self.m_components = [flags]
            self.m_flags = flags

        def set_pixel_footprint(self, angle, offset=0.0):
            """A pixel spans ``offset + t * angle`` across a ray at distance ``t`` (for the mip level)."""
            self.pixel_angle, self.pixel_offset = float(angle), float(offset)

        # ------------------------------------------------------------ helpers
        def _lookup(self, si, active):
            """The :class:`~mitsuba_btf.filtering.Lookup` at ``si``: the one decision eval, sample and pdf share."""
            a = self.uv
            u = si.uv.x * a[0][0] + si.uv.y * a[0][1] + a[0][2]
            v = si.uv.x * a[1][0] + si.uv.y * a[1][1] + a[1][2]
            lod = None
            if len(self.levels) > 1:
                if not (self.pixel_angle or self.pixel_offset) and not self._warned:
                    self._warned = True
                    mi.Log(mi.LogLevel.Warn,
                           f"btf: {self.filename} has {len(self.levels) - 1} mip levels but no pixel footprint is "
                           "known (call mitsuba_btf.prepare(scene)); a level above 0 is chosen only where the "
                           "integrator provides ray differentials (Mitsuba's path and direct do not)")
                f = filtering.footprint(si, a, self.host.height, self.host.width, self.pixel_angle, self.pixel_offset)
                lod = filtering.lod_of(f)
            return filtering.lookup(si, (u, v), self.levels, self.filter_type, lod, self.stochastic, active)

        def _eval(self, look, axes, active):
            corners = look.corners(axes)
            r = g = b = 0.0
            for texel, w in look.taps:
                on = active if isinstance(w, float) else active & (w > 0.0)
                cr, cg, cb = interpolate.interpolate(self.fetchers[0], self.t, texel, corners, on)
                r, g, b = r + interpolate._times(w, cr), g + interpolate._times(w, cg), b + interpolate._times(w, cb)
            value = mi.Color3f(r, g, b)
            return value if self.scale == 1.0 else value * self.scale

        def _pdf(self, look, wi, wo, axes, active):
            view = look.corners(axes, (4, 3))
            return sampling.pdf(self.fetchers, self.t, look.taps, view, wi, wo, active)

        @staticmethod
        def _enabled(ctx):
            return ctx.is_enabled(mi.BSDFFlags.GlossyReflection, 0)

        # ---------------------------------------------------------- interface
        def eval(self, ctx, si, wo, active=True):
            if not self._enabled(ctx):
                return mi.Color3f(0.0)
            wi = si.wi
            active = active & (wi.z > 0.0) & (wo.z > 0.0)
            look = self._lookup(si, active)
            value = self._eval(look, interpolate.grid_axes(wi, wo), active)
            return dr.select(active, value, mi.Color3f(0.0))

        def pdf(self, ctx, si, wo, active=True):
            if not self._enabled(ctx):
                return mi.Float(0.0)
            wi = si.wi
            active = active & (wi.z > 0.0) & (wo.z > 0.0)
            look = self._lookup(si, active)
            return self._pdf(look, wi, wo, interpolate.grid_axes(wi, wo), active)

        def eval_pdf(self, ctx, si, wo, active=True):
            if not self._enabled(ctx):
                return mi.Color3f(0.0), mi.Float(0.0)
            wi = si.wi
            active = active & (wi.z > 0.0) & (wo.z > 0.0)
            look = self._lookup(si, active)
            axes = interpolate.grid_axes(wi, wo)
            value = dr.select(active, self._eval(look, axes, active), mi.Color3f(0.0))
            return value, self._pdf(look, wi, wo, axes, active)

        def sample(self, ctx, si, sample1, sample2, active=True):
            bs = dr.zeros(mi.BSDFSample3f)
            if not self._enabled(ctx):
                return bs, mi.Color3f(0.0)
            wi = si.wi
            active = active & (wi.z > 0.0)
            look = self._lookup(si, active)
            # The view corners depend on wi only; any light gives the same view axes (and the same drawn corner).
            view = look.corners(interpolate.grid_axes(wi, wi), (4, 3))
            x, y, z = sampling.sample(self.fetchers, self.t, look.taps, view, wi, sample1, sample2, active)
            wo = mi.Vector3f(x, y, z)
            active = active & (wo.z > 0.0)
            axes = interpolate.grid_axes(wi, wo)
            value = self._eval(look, axes, active)
            pdf = self._pdf(look, wi, wo, axes, active)
            bs.wo = wo
            bs.pdf = pdf
            bs.eta = 1.0
            bs.sampled_type = mi.UInt32(+mi.BSDFFlags.GlossyReflection)
            bs.sampled_component = mi.UInt32(0)
            ok = active & (pdf > 0.0)
            weight = dr.select(ok, value / dr.select(ok, pdf, 1.0), mi.Color3f(0.0))
            return bs, weight

        def traverse(self, callback):
            pass

        def parameters_changed(self, keys=()):
            pass

        def to_string(self):
            h = self.host
            extra = f", scheme={h.scheme}" if self.kind == "mlvq" else ""
            return (f"BTFBSDF[filename={self.filename!r}, kind={self.kind}{extra}, texels={h.width}x{h.height}, "
                    f"filter_type={self.filter_type}, stochastic={self.stochastic}, mip_levels={len(self.levels) - 1}, "
                    f"colour_model={h.colour_model}, scale={self.scale}, table_bytes={h.nbytes}]")

    BTFBSDF.__name__ = BTFBSDF.__qualname__ = "BTFBSDF"
    BTFBSDF.__doc__ = _DOC
    return BTFBSDF


_CLASSES: dict = {}
#: The last bad-input error of a failed construction (Mitsuba wraps it in a RuntimeError).
LAST_ERROR = None


def register(variant=None) -> None:
    """Register ``btf`` with Mitsuba for the current variant (no-op without one)."""
    if mi.variant() is None:
        return
    cls = _CLASSES.get(mi.variant())
    if cls is None:
        cls = _CLASSES[mi.variant()] = _define(mi.BSDF)
    mi.register_bsdf("btf", lambda props: _construct(cls, props))


def _construct(cls, props):
    # Mitsuba prints the Python traceback of a failing constructor; for bad
    # input the message alone says everything (file, field, expected, found).
    try:
        return cls(props)
    except (BTFFormatError, ConfigError, OSError) as e:
        global LAST_ERROR
        LAST_ERROR = e.with_traceback(None)  # re-raised unwrapped by mitsuba_btf.scene_render; keeps no frames alive
        msg = f"{e.filename}: {e.strerror}" if isinstance(e, OSError) and e.filename else str(e)
        raise RuntimeError(f"btf: {msg}") from None


def bsdf_class():
    """The plugin class of the current variant (registering it if needed)."""
    register()
    return _CLASSES[mi.variant()]


def memory_source(obj, mipmap=False) -> str:
    """Register an in-memory BTF and return the ``filename`` that loads it.

    Parameters
    ----------
    obj : btfcore.codebooks.MLVQ or btfcore.container.BTF
        MLVQ codebooks (with their ``mip`` levels, if any) or a resampled
        BTF; validated exactly like a file.
    mipmap : bool
        For a BTF: build its mip pyramid (as ``mipmap=true`` does for a ``.btfc``).

    Returns
    -------
    str
        ``"memory:<key>"``, usable as the plugin's ``filename``.

    Examples
    --------
    >>> m = codebooks.build_exact(rgb, 4, 4, scheme=2)          # doctest: +SKIP
    >>> mi.load_dict({"type": "btf", "filename": memory_source(m)})  # doctest: +SKIP
    """
    from btfcore import codebooks, container

    key = str(next(_KEYS))
    if isinstance(obj, codebooks.MLVQ):
        _MEMORY[key] = tables.MLVQTables(obj, path=f"memory:{key}")
    elif isinstance(obj, container.BTF):
        _MEMORY[key] = tables.DenseTables(obj, path=f"memory:{key}", mipmap=mipmap)
    else:
        raise TypeError(f"memory_source takes an MLVQ or a BTF, not {type(obj).__name__}")
    return f"memory:{key}"


def prepare(scene, sensor=0) -> int:
    """Tell every ``btf`` BSDF of ``scene`` the pixel footprint of its sensor (for the mip level).

    Mitsuba 3's integrators carry no ray differentials to the BSDF, so the
    plugin estimates a pixel's footprint from the ray length and the
    sensor's pixel size: the differential rays of the sensor's central pixel
    give the angle between neighbouring pixels' rays (perspective, thin lens)
    and the offset of their origins (orthographic).  Only needed for files
    with mip levels; :func:`mitsuba_btf.scene_render.load_scene` calls it.

    Parameters
    ----------
    scene : mi.Scene
    sensor : int or mi.Sensor

    Returns
    -------
    int
        The number of ``btf`` BSDFs updated.
    """
    if isinstance(sensor, int):
        sensors = scene.sensors()
        if not sensors:
            return 0
        sensor = sensors[sensor]
    angle, offset = pixel_footprint(sensor)
    cls = bsdf_class()
    n = 0
    for shape in scene.shapes():
        b = shape.bsdf()
        if isinstance(b, cls):
            b.set_pixel_footprint(angle, offset)
            n += 1
    return n


def pixel_footprint(sensor):
    """``(angle, offset)`` between the rays of neighbouring pixels at the centre of ``sensor``'s film.

    From :meth:`mi.Sensor.sample_ray_differential` at the centre (the larger
    of the x and y steps): ``angle`` in radians, ``offset`` in scene units.
    """
    ray, _ = sensor.sample_ray_differential(0.0, 0.5, mi.Point2f(0.5, 0.5), mi.Point2f(0.5, 0.5))
    if not ray.has_differentials:
        return 0.0, 0.0

    def norm(v):
        x = dr.norm(v)
        return float(x[0]) if dr.is_array_v(x) else float(x)

    angle = max(norm(ray.d_x - ray.d), norm(ray.d_y - ray.d))
    offset = max(norm(ray.o_x - ray.o), norm(ray.o_y - ray.o))
    return angle, offset
