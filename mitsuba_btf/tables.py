"""Load a BTF file for the plugin and flatten it into one-dimensional lookup tables.

Two sources, one interface (see :mod:`mitsuba_btf.interpolate`):

* :class:`MLVQTables`: the codebooks of a ``.mlvq`` file (or an in-memory
  :class:`btfcore.codebooks.MLVQ`), one flat array per codebook field;
* :class:`DenseTables`: an uncompressed resampled ``.btfc`` tensor, for
  reference renders through the same interpolation code.

Both also carry the luminance sums the sampler needs (:mod:`mitsuba_btf.sampling`).
Every field is validated here, once, at load time, so that no gather in the
decoder can go out of bounds (:meth:`btfcore.codebooks.MLVQ.validate`).

Host tables are numpy arrays; :meth:`to_variant` turns them into ``mi.Float`` /
``mi.UInt32`` arrays of the current Mitsuba variant (JIT variants) or keeps the
numpy arrays (scalar variants, where :func:`mitsuba_btf.interpolate.gather` indexes
them one sample at a time).
"""
from __future__ import annotations

import os

import numpy as np

from btfcore import codebooks, colour, container, mip, mlvq_format
from btfcore import parameterization as param
from btfcore.errors import BTFFormatError

#: Grid name this plugin understands (files record it; anything else is refused).
GRID_NAME = container.GRID_NAME


def _check_grid_name(path, found):
    if found is not None and found != GRID_NAME:
        raise BTFFormatError(path, "parameterization", f"{GRID_NAME} (the only grid the btf plugin decodes)",
                             repr(found))


class _Tables:
    """Common part: the numpy host arrays and their conversion to a variant."""

    kind = ""

    def __init__(self, path, height, width, hdr, model):
        self.path = path
        self.height = int(height)
        self.width = int(width)
        self.hdr = bool(hdr)
        self.colour_model = model
        self.host = {}
        #: ``[(offset, height, width)]`` of every texel level in the texel tables, level 0 first.
        self.levels = [(0, self.height, self.width)]

    @property
    def nbytes(self) -> int:
        """Bytes of the flat tables (also after :meth:`release`)."""
        if self.host:
            return int(sum(a.nbytes for a in self.host.values()))
        return getattr(self, "_released_nbytes", 0)

    def release(self) -> None:
        """Drop the host arrays once a JIT variant holds its own copy (halves peak memory)."""
        self._released_nbytes = self.nbytes
        self.host = {}

    def to_variant(self):
        """Return a dict of the tables as arrays of the current Mitsuba variant."""
        import drjit as dr
        import mitsuba as mi

        if not dr.is_array_v(mi.Float):
            # Scalar variants: plain Python lists index fastest per sample.
            return {k: a.to_variant() if isinstance(a, Pairs) else a.tolist() for k, a in self.host.items()}
        out = {}
        for k, a in self.host.items():
            if isinstance(a, Pairs):
                out[k] = a.to_variant()
            else:
                out[k] = mi.UInt32(a) if a.dtype == np.uint32 else HalfTable(a) if a.dtype == np.float16 else mi.Float(a)
        return out


class Pairs:
    """Two fields per row, interleaved in one array of 32-bit words: ``(a, b)``.

    Each field is an index (``"index"``: uint32) or a value (``"value"``:
    float32, held as its bits when the other field is an index).  On the
    device the words are one ``mi.UInt32`` array (``mi.Float`` when both
    fields are values), read by :func:`mitsuba_btf.interpolate.gather_pair`;
    a field alone is read through :class:`mitsuba_btf.interpolate.Field`.
    Scalar variants keep the two fields as two lists.
    """

    def __init__(self, a, b, first="index", second="value"):
        self.kinds = (first, second)
        cols = [np.ascontiguousarray(np.ravel(x), np.uint32 if k == "index" else np.float32)
                for x, k in zip((a, b), self.kinds)]
        if len(cols[0]) != len(cols[1]):
            raise ValueError(f"the two fields differ in length: {len(cols[0])} and {len(cols[1])}")
        self.floats = self.kinds == ("value", "value")
        self.words = np.empty((len(cols[0]), 2), np.float32 if self.floats else np.uint32)
        for j, c in enumerate(cols):
            self.words[:, j] = c if self.floats or c.dtype == np.uint32 else c.view(np.uint32)

    def column(self, j: int) -> np.ndarray:
        """Field ``j`` of every row in its own type (uint32 index or float32 value)."""
        w = np.ascontiguousarray(self.words[:, j])
        return w if self.floats or self.kinds[j] == "index" else w.view(np.float32)

    @property
    def nbytes(self) -> int:
        return int(self.words.nbytes)

    @property
    def size(self) -> int:
        """32-bit words (both fields)."""
        return int(self.words.size)

    def to_variant(self):
        """The device table (a ``PairTable``), or for scalar variants the two fields as lists."""
        import drjit as dr
        import mitsuba as mi

        from .interpolate import PairTable

        if not dr.is_array_v(mi.Float):
            return PairTable([self.column(j).tolist() for j in range(2)], self.kinds)
        flat = self.words.reshape(-1)
        return PairTable(mi.Float(flat) if self.floats else mi.UInt32(flat), self.kinds)


class HalfTable:
    """A float16 table on the device, held as 32-bit words of two halves.

    Why not a ``Float16`` array: LLVM has no vector gather of 16-bit lanes, so
    every half-float gather becomes one branchy load per lane, and a render
    kernel with the reference decoder's hundreds of gathers took about
    110 s to compile on these machines (the same kernel gathering 32-bit
    words: seconds; ``bench/kernel_compile.py``).
    :func:`mitsuba_btf.interpolate.gather` reads the word and widens the half with
    integer arithmetic, exactly (finite values; the loaders refuse others).
    """

    def __init__(self, a: np.ndarray):
        import mitsuba as mi

        a = np.ascontiguousarray(a, np.float16).reshape(-1)
        if len(a) % 2:
            a = np.concatenate([a, np.zeros(1, np.float16)])
        self.words = mi.UInt32(a.view(np.uint32))


class MLVQTables(_Tables):
    """Flat tables of an :class:`~btfcore.codebooks.MLVQ`.

    Keys: ``tex`` (texel index and scale), ``U{lv}`` (levels above the scheme:
    index and scale of every component), ``M`` (luminance and chroma index),
    ``P{lv}`` (luminance levels 2..scheme: index and scale), ``P1`` (level-1
    vectors), ``C{lv}_idx`` (chroma levels 1..scheme) and ``C0`` (chroma
    points).  ``tex``, ``U{lv}``, ``M``, ``P{lv}`` and ``C0`` are
    :class:`Pairs`: the two fields a decoder reads together lie side by side,
    so one 8-byte packet gather reads both (a packet costs about what one
    32-bit gather does; two separate tables cost two).  Component ``j`` of an
    entry ``e`` of a level of dimension ``d`` is row ``e * d + j``.
    """

    kind = "mlvq"

    def __init__(self, m: codebooks.MLVQ, path=None, mipmap=True):
        _check_grid_name(path, m.metadata.get("parameterization") if isinstance(m.metadata, dict) else None)
        # The reader's checks, one implementation for files and in-memory codebooks: every index in
        # range (no gather out of bounds), every shape, and every value bounded so that nothing the
        # decoder or the sampler computes can overflow float32 (docs/format.md, "Value bounds").
        mlvq_format.check_mlvq(m, path)
        super().__init__(path, m.height, m.width, m.hdr, m.colour_model)
        self.scheme = int(m.scheme)
        f32 = lambda a: np.ascontiguousarray(a, dtype=np.float32).reshape(-1)  # noqa: E731
        u32 = lambda a: np.ascontiguousarray(a, dtype=np.uint32).reshape(-1)  # noqa: E731
        h = self.host
        # The mip levels' texel tables follow level 0's in the same arrays (same codebooks).
        levels = list(m.mip) if mipmap else []
        h["tex"] = Pairs(np.concatenate([np.ravel(m.texel_index)] + [np.ravel(L.texel_index) for L in levels]),
                         np.concatenate([np.ravel(m.texel_scale)] + [np.ravel(L.texel_scale) for L in levels]))
        offset = m.n_texels
        for L in levels:
            self.levels.append((offset, L.height, L.width))
            offset += L.n_texels
        self.file_mip_levels = len(m.mip)
        for lv, L in m.upper.items():
            h[f"U{lv}"] = Pairs(L.index, L.scale)
        h["M"] = Pairs(m.M[:, 0], m.M[:, 1], second="index")
        for lv, L in m.lum.items():
            h[f"P{lv}"] = Pairs(L.index, L.scale)
        h["P1"] = f32(m.lum_values)
        for lv, L in m.chroma.items():
            h[f"C{lv}_idx"] = u32(L.index)
        pts = np.asarray(m.chroma_points, dtype=np.float32).reshape(-1, 2)
        h["C0"] = Pairs(pts[:, 0], pts[:, 1], first="value")
        # The sampler's tables (mitsuba_btf.sampling), derived once here from the codebooks: the
        # cumulative trapezoid masses of every level-2 scale vector (the alpha masses of a view) and of
        # every level-1 vector (a beta row), and for scheme 1 the level-1 row of every U2 component.
        s2 = m.upper[2].scale if self.scheme == 1 else m.lum[2].scale
        h["S2_cdf"] = f32(cumulative_trapezoid(s2, param.D_ALPHA))
        h["P1_cdf"] = f32(cumulative_trapezoid(m.lum_values, param.D_U))
        if self.scheme == 1:
            h["R2"] = u32(np.asarray(m.M[:, 0])[np.asarray(m.upper[2].index)])
        if max(a.size for a in h.values()) >= 2 ** 32:
            raise BTFFormatError(path, "codebooks", "fewer than 2**32 values per table (32-bit gathers)",
                                 f"{max(a.size for a in h.values())} values")
        self.codebook_sizes = m.codebook_sizes()


class DenseTables(_Tables):
    """Flat tables of a resampled tensor ``(H, W, 16, 7, 11, 11, 3)``.

    Keys: ``rgb`` (the tensor, C order), ``Y`` (its luminance in the file's
    colour model, one value per grid sample), ``A`` (``Y`` summed over beta:
    one float per alpha row) and ``V`` (summed over alpha and beta: one float
    per view sample), the same sums the MLVQ scale chain holds.

    ``rgb`` and ``Y`` keep the file's precision: a float16 container stays
    float16 on the device (gathered as half floats and widened), which halves
    the memory of reference renders (a 256 x 256 material is 5.3 GB in float16,
    10.7 GB in float32).  The tables are built texel row by texel row, so the
    host never holds a float32 copy of a float16 file.
    """

    kind = "resampled"

    def __init__(self, btf: container.BTF, path=None, mipmap=False):
        if btf.kind != "resampled":
            raise BTFFormatError(path, "header.kind", "resampled (run `mlvq resample` first)", repr(btf.kind))
        want = (*param.GRID_SHAPE, 3)
        if btf.data.ndim != 7 or tuple(btf.data.shape[2:]) != want:
            raise BTFFormatError(path, "shape", f"(H, W, {', '.join(map(str, want))})", f"{btf.data.shape}")
        if btf.data.size >= 2 ** 32:
            raise BTFFormatError(path, "shape", "fewer than 2**32 values (32-bit gathers)", f"{btf.data.size} values")
        model = colour.default_model(btf.hdr)
        super().__init__(path, btf.height, btf.width, btf.hdr, model)
        dt = np.float16 if np.dtype(btf.data.dtype) == np.float16 else np.float32
        H, W = btf.height, btf.width
        n_view = param.N_PHI_V * param.N_THETA_V
        for y in range(H):
            if not np.all(np.isfinite(np.asarray(btf.data[y], dtype=np.float32))):
                raise BTFFormatError(path, "data", "finite values", f"NaN or Inf in texel row {y}")
        # Level 0 row by row (no float32 copy of a float16 file), then the pyramid's levels if asked for
        # (btfcore.mip: the same box filter the compressor's mip levels come from).
        sources = [(H, W, btf.data)]
        if mipmap:
            for level in mip.pyramid(btf.data):
                sources.append((level.shape[0], level.shape[1], level))
        N = sum(h * w for h, w, _ in sources)
        rgb = np.empty((N, *want), dtype=dt)
        Y = np.empty((N, *param.GRID_SHAPE), dtype=dt)
        A = np.empty((N, *param.GRID_SHAPE[:3]), dtype=np.float32)
        offset = 0
        for k, (h, w, data) in enumerate(sources):
            if k:
                self.levels.append((offset, h, w))
            for y in range(h):
                row = np.maximum(np.asarray(data[y], dtype=np.float32), 0.0)
                lum, _ = colour.rgb_to_lum_chroma(row, model)
                sl = slice(offset + y * w, offset + (y + 1) * w)
                rgb[sl] = row
                Y[sl] = lum
                # The sums are taken from the stored (possibly rounded) luminance so that
                # the sampler's marginals match the rows it samples from.
                A[sl] = Y[sl].astype(np.float32).sum(axis=-1, dtype=np.float64)
            offset += h * w
        self.file_mip_levels = 0
        n_a = param.N_ALPHA
        self.host["A_cdf"] = cumulative_trapezoid(A.reshape(-1, n_a), param.D_ALPHA).astype(np.float32).reshape(-1)
        self.host["rgb"] = rgb.reshape(-1)
        self.host["Y"] = Y.reshape(-1)
        self.host["A"] = A.reshape(-1)
        self.host["V"] = A.reshape(N * n_view, param.N_ALPHA).sum(axis=-1, dtype=np.float64).astype(np.float32)


def cumulative_trapezoid(values, dx) -> np.ndarray:
    """``(n, k)`` node values -> ``(n, k)`` cumulative trapezoid masses, ``0`` first and the total last.

    Computed in float64; :mod:`mitsuba_btf.sampling` inverts them (the
    piecewise-linear density through the nodes) and divides by the last.
    """
    v = np.asarray(values, dtype=np.float64)
    v = v.reshape(v.shape[0], -1)
    out = np.zeros_like(v)
    out[:, 1:] = np.cumsum(0.5 * dx * (v[:, 1:] + v[:, :-1]), axis=1)
    return out


def load(filename, mipmap=None) -> _Tables:
    """Open a ``.mlvq`` or resampled ``.btfc`` file and validate it.

    Parameters
    ----------
    filename : str or os.PathLike
    mipmap : bool, optional
        ``None``: the file's own mip levels (a ``.mlvq`` written with
        ``mlvq compress --mip``; a ``.btfc`` has none).  ``True``: also build
        a pyramid for a ``.btfc`` at load.  ``False``: level 0 only.

    Returns
    -------
    MLVQTables or DenseTables

    Raises
    ------
    BTFFormatError
        Unknown extension, unsupported version or parameterization, bad indices.
    """
    path = os.fspath(filename)
    ext = os.path.splitext(path)[1].lower()
    if not os.path.exists(path):
        raise FileNotFoundError(2, "No such file or directory", path)
    if ext == ".mlvq":
        from btfcore import mlvq_format# the format engineer's reader (no OpenCL)

        return MLVQTables(mlvq_format.read_mlvq(path), path, mipmap=mipmap is not False)
    if ext == ".btfc":
        return DenseTables(container.open_btf(path), path, mipmap=bool(mipmap))
    raise BTFFormatError(path, "file name", "a .mlvq file or a resampled .btfc file", repr(ext or "no extension"))
