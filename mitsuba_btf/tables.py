"""Load a BTF file for the plugin and flatten it into one-dimensional lookup tables.

Two sources, one interface (see :mod:`mitsuba_btf.decode`):

* :class:`MLVQTables`: the codebooks of a ``.mlvq`` file (or an in-memory
  :class:`compressor.codebooks.MLVQ`), one flat array per codebook field;
* :class:`DenseTables`: an uncompressed resampled ``.btfc`` tensor, for
  reference renders through the same interpolation code.

Both also carry the luminance sums the sampler needs (:mod:`mitsuba_btf.sampling`).
Every field is validated here, once, at load time, so that no gather in the
decoder can go out of bounds (:meth:`compressor.codebooks.MLVQ.validate`).

Host tables are numpy arrays; :meth:`to_variant` turns them into ``mi.Float`` /
``mi.UInt32`` arrays of the current Mitsuba variant (JIT variants) or keeps the
numpy arrays (scalar variants, where :func:`mitsuba_btf.decode.gather` indexes
them one sample at a time).
"""
from __future__ import annotations

import os

import numpy as np

from compressor import codebooks, colour, container, mlvq_format
from compressor import parameterization as param
from compressor.errors import BTFFormatError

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
            return {k: a.tolist() for k, a in self.host.items()}
        out = {}
        half = dr.float16_array_t(mi.Float)
        for k, a in self.host.items():
            out[k] = mi.UInt32(a) if a.dtype == np.uint32 else half(a) if a.dtype == np.float16 else mi.Float(a)
        return out


class MLVQTables(_Tables):
    """Flat tables of an :class:`~compressor.codebooks.MLVQ`.

    Keys: ``tex_idx``, ``tex_scale``, ``U{lv}_idx``/``U{lv}_scale`` (levels above
    the scheme), ``M_lum``, ``M_chr``, ``P{lv}_idx``/``P{lv}_scale`` (luminance
    levels 2..scheme), ``P1`` (level-1 vectors), ``C{lv}_idx`` (chroma levels
    1..scheme) and ``C0`` (chroma points, 2 floats each).  An entry ``e`` of a
    level of dimension ``d`` occupies ``[e * d, (e + 1) * d)``.
    """

    kind = "mlvq"

    def __init__(self, m: codebooks.MLVQ, path=None):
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
        h["tex_idx"] = u32(m.texel_index)
        h["tex_scale"] = f32(m.texel_scale)
        for lv, L in m.upper.items():
            h[f"U{lv}_idx"], h[f"U{lv}_scale"] = u32(L.index), f32(L.scale)
        h["M_lum"], h["M_chr"] = u32(m.M[:, 0]), u32(m.M[:, 1])
        for lv, L in m.lum.items():
            h[f"P{lv}_idx"], h[f"P{lv}_scale"] = u32(L.index), f32(L.scale)
        h["P1"] = f32(m.lum_values)
        for lv, L in m.chroma.items():
            h[f"C{lv}_idx"] = u32(L.index)
        h["C0"] = f32(m.chroma_points)
        if h["tex_idx"].size >= 2 ** 32 or max(a.size for a in h.values()) >= 2 ** 32:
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

    def __init__(self, btf: container.BTF, path=None):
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
        rgb = np.empty((H, W, *want), dtype=dt)
        Y = np.empty((H, W, *param.GRID_SHAPE), dtype=dt)
        A = np.empty((H, W, *param.GRID_SHAPE[:3]), dtype=np.float32)
        for y in range(H):
            row = np.asarray(btf.data[y], dtype=np.float32)
            if not np.all(np.isfinite(row)):
                raise BTFFormatError(path, "data", "finite values", f"NaN or Inf in texel row {y}")
            row = np.maximum(row, 0.0)
            lum, _ = colour.rgb_to_lum_chroma(row, model)
            rgb[y] = row
            Y[y] = lum
            # The sums are taken from the stored (possibly rounded) luminance so that
            # the sampler's marginals match the rows it samples from.
            A[y] = Y[y].astype(np.float32).sum(axis=-1, dtype=np.float64)
        self.host["rgb"] = rgb.reshape(-1)
        self.host["Y"] = Y.reshape(-1)
        self.host["A"] = A.reshape(-1)
        self.host["V"] = A.reshape(H * W * n_view, param.N_ALPHA).sum(axis=-1, dtype=np.float64).astype(np.float32)


def load(filename) -> _Tables:
    """Open a ``.mlvq`` or resampled ``.btfc`` file and validate it.

    Parameters
    ----------
    filename : str or os.PathLike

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
        from compressor import mlvq_format  # the format engineer's reader (no OpenCL)

        return MLVQTables(mlvq_format.read_mlvq(path), path)
    if ext == ".btfc":
        return DenseTables(container.open_btf(path), path)
    raise BTFFormatError(path, "file name", "a .mlvq file or a resampled .btfc file", repr(ext or "no extension"))
