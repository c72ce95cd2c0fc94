"""The ``btf`` BSDF: a measured (or rendered) BTF rendered from MLVQ codebooks.

.. _bsdf-btf:

BTF (:monosp:`btf`)
-------------------

.. pluginparameters::

 * - filename
   - |string|
   - A ``.mlvq`` file (MLVQ codebooks, read by :func:`compressor.mlvq_format.read_mlvq`)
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

The BSDF decodes the BTF ``B(x, view, light)`` of its file at the surface
point.  ``view`` is ``si.wi`` and ``light`` is ``wo``, both in the local
shading frame (``z`` = normal, ``x`` = the texture's ``u`` direction).

* Texel: nearest, wrapping: ``x = floor(frac(u') W)``, ``y = floor(frac(v') H)``
  (row ``y``, column ``x`` of the container).
* Directions: linear interpolation over the 16 x 7 x 11 x 11
  ``(phi_v, theta_v, alpha, sin beta)`` grid of
  :mod:`compressor.parameterization`: ``phi_v`` periodic, ``theta_v`` clamped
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
  fixed (view corner by luminance, then ``alpha`` from the level-2 scales,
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

from compressor.errors import BTFFormatError, ConfigError

from . import decode, sampling, tables

_DOC = __doc__

#: In-memory sources (``filename = "memory:<key>"``), for tests and tools that
#: hold an :class:`~compressor.codebooks.MLVQ` or a resampled BTF without a file.
_MEMORY: dict = {}
_KEYS = itertools.count()


def _load_tables(filename):
    if filename.startswith("memory:"):
        key = filename[len("memory:"):]
        if key not in _MEMORY:
            raise ConfigError(f"btf: no in-memory BTF registered as {filename!r}")
        return _MEMORY[key]
    return tables.load(filename)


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
            host = _load_tables(filename)
            uv = [[float(x) for x in row] for row in _uv_matrix(props)]  # Python floats: plain arithmetic
            scale = float(props.get("scale", 1.0))
            t = decode.device_tables(host)
            base.__init__(self, props)
            self.filename, self.host, self.kind, self.t = filename, host, host.kind, t
            self.fetchers = decode.FETCHERS[self.kind]
            if not decode.is_scalar() and not filename.startswith("memory:"):
                # The device arrays are copies: a 256 x 256 reference container is gigabytes.
                self.host.release()
            self.uv, self.scale = uv, scale
            flags = mi.BSDFFlags.GlossyReflection | mi.BSDFFlags.FrontSide
            self.m_components = [flags]
            self.m_flags = flags

        # ------------------------------------------------------------ helpers
        def _texel(self, si):
            a = self.uv
            u = si.uv.x * a[0][0] + si.uv.y * a[0][1] + a[0][2]
            v = si.uv.x * a[1][0] + si.uv.y * a[1][1] + a[1][2]
            return decode.texel_index((u, v), self.host.height, self.host.width)

        def _eval(self, texel, axes, active):
            r, g, b = decode.interpolate(self.fetchers[0], self.t, texel, axes, active)
            return mi.Color3f(r, g, b) * self.scale

        @staticmethod
        def _enabled(ctx):
            return ctx.is_enabled(mi.BSDFFlags.GlossyReflection, 0)

        # ---------------------------------------------------------- interface
        def eval(self, ctx, si, wo, active=True):
            if not self._enabled(ctx):
                return mi.Color3f(0.0)
            wi = si.wi
            active = active & (wi.z > 0.0) & (wo.z > 0.0)
            texel = self._texel(si)
            value = self._eval(texel, decode.grid_axes(wi, wo), active)
            return dr.select(active, value, mi.Color3f(0.0))

        def pdf(self, ctx, si, wo, active=True):
            if not self._enabled(ctx):
                return mi.Float(0.0)
            wi = si.wi
            active = active & (wi.z > 0.0) & (wo.z > 0.0)
            texel = self._texel(si)
            axes = decode.grid_axes(wi, wo)
            return sampling.pdf(self.fetchers, self.t, texel, wi, wo, axes, active)

        def eval_pdf(self, ctx, si, wo, active=True):
            if not self._enabled(ctx):
                return mi.Color3f(0.0), mi.Float(0.0)
            wi = si.wi
            active = active & (wi.z > 0.0) & (wo.z > 0.0)
            texel = self._texel(si)
            axes = decode.grid_axes(wi, wo)
            value = dr.select(active, self._eval(texel, axes, active), mi.Color3f(0.0))
            return value, sampling.pdf(self.fetchers, self.t, texel, wi, wo, axes, active)

        def sample(self, ctx, si, sample1, sample2, active=True):
            bs = dr.zeros(mi.BSDFSample3f)
            if not self._enabled(ctx):
                return bs, mi.Color3f(0.0)
            wi = si.wi
            active = active & (wi.z > 0.0)
            texel = self._texel(si)
            # The view corners depend on wi only; any light gives the same view axes.
            view_axes = decode.grid_axes(wi, wi)
            x, y, z = sampling.sample(self.fetchers, self.t, texel, wi, view_axes, sample1, sample2, active)
            wo = mi.Vector3f(x, y, z)
            active = active & (wo.z > 0.0)
            axes = decode.grid_axes(wi, wo)
            value = self._eval(texel, axes, active)
            pdf = sampling.pdf(self.fetchers, self.t, texel, wi, wo, axes, active)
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
        LAST_ERROR = e.with_traceback(None)  # re-raised unwrapped by mitsuba_btf.render; keeps no frames alive
        msg = f"{e.filename}: {e.strerror}" if isinstance(e, OSError) and e.filename else str(e)
        raise RuntimeError(f"btf: {msg}") from None


def bsdf_class():
    """The plugin class of the current variant (registering it if needed)."""
    register()
    return _CLASSES[mi.variant()]


def memory_source(obj) -> str:
    """Register an in-memory BTF and return the ``filename`` that loads it.

    Parameters
    ----------
    obj : compressor.codebooks.MLVQ or compressor.container.BTF
        MLVQ codebooks or a resampled BTF; validated exactly like a file.

    Returns
    -------
    str
        ``"memory:<key>"``, usable as the plugin's ``filename``.

    Examples
    --------
    >>> m = codebooks.build_exact(rgb, 4, 4, scheme=2)          # doctest: +SKIP
    >>> mi.load_dict({"type": "btf", "filename": memory_source(m)})  # doctest: +SKIP
    """
    from compressor import codebooks, container

    key = str(next(_KEYS))
    if isinstance(obj, codebooks.MLVQ):
        _MEMORY[key] = tables.MLVQTables(obj, path=f"memory:{key}")
    elif isinstance(obj, container.BTF):
        _MEMORY[key] = tables.DenseTables(obj, path=f"memory:{key}")
    else:
        raise TypeError(f"memory_source takes an MLVQ or a BTF, not {type(obj).__name__}")
    return f"memory:{key}"
