"""Resample measured directions onto the 16 x 7 x 11 x 11 MLVQ grid.

Method (docs/data.md has the derivation and the measured error):

* View and light direction sets are projected to the unit disk with the
  azimuthal equidistant map ``(theta / 90 deg) (cos phi, sin phi)`` (radius
  linear in the polar angle), and each is triangulated (Delaunay,
  :mod:`scipy.spatial`).  Linear interpolation in ``theta`` follows the
  light-cosine falloff that every BTF value contains far better than
  interpolation in ``sin theta`` (the orthographic disk): 1.4 % against 3.2 %
  relative RMS on ``cos theta_l`` alone (docs/data.md).
* A grid sample's view and light directions
  (:func:`btfcore.parameterization.grid_directions`) get barycentric
  weights in their triangles: 3 views x 3 lights = 9 measured values per grid
  value, weight ``w_view * w_light``.  A function linear in the disk
  coordinates of view and light (a bilinear function of the two) is
  reproduced exactly.
* Grid directions beyond the measured hull (theta above the measured 75 deg,
  up to the grid's 90 deg, and the gaps between the outer ring's vertices)
  are clamped: projected onto the nearest point of the hull boundary and
  interpolated linearly along that edge.
* The weights form one sparse matrix ``13552 x (n_views * n_lights)``,
  computed once; it is applied per block of texels, streaming into a
  :class:`~btfcore.container.BTFWriter` with a tqdm bar.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.spatial import Delaunay, QhullError
from tqdm import tqdm

from btfcore import parameterization as param
from btfcore.atomic import make_temp
from btfcore.container import BTF, BTFWriter, release_pages, save_btf
from btfcore.errors import BTFFormatError

METHOD = "barycentric-equidistant-disk-3x3"
#: Barycentric coordinates below this are treated as on the triangle (float round-off).
_TOL = 1e-9


def disk(vectors: np.ndarray) -> np.ndarray:
    """Azimuthal equidistant projection of unit vectors ``(..., 3)`` to the unit disk.

    A direction of polar angle ``theta`` and azimuth ``phi`` maps to
    ``(theta / (pi / 2)) * (cos phi, sin phi)``: the normal to the centre,
    the horizon to the unit circle.
    """
    v = np.asarray(vectors, dtype=np.float64)
    r = np.hypot(v[..., 0], v[..., 1])
    theta = np.arctan2(r, v[..., 2])
    scale = np.divide(theta / (0.5 * np.pi), r, out=np.zeros_like(r), where=r > 0)
    return v[..., :2] * scale[..., None]


class DiskInterpolator:
    """Barycentric weights of query points over a triangulated direction set.

    Parameters
    ----------
    points : ndarray (N, 2)
        Measured directions projected with :func:`disk`.
    what : str
        Name used in error messages (``"views"`` or ``"lights"``).
    path : str, optional
        Source file for error messages.

    Raises
    ------
    BTFFormatError
        Fewer than three directions, or all on one line (nothing to triangulate).
    """

    def __init__(self, points: np.ndarray, what: str = "directions", path=None):
        self.points = np.asarray(points, dtype=np.float64)
        n = len(self.points)
        try:
            if n < 3:
                raise QhullError("fewer than 3 points")
            self.tri = Delaunay(self.points)
        except QhullError:
            raise BTFFormatError(path, what, "at least 3 directions not on one line", f"{n} directions") from None
        edges = self.tri.convex_hull                    # (E, 2) vertex pairs of the boundary
        self.edge_a = self.points[edges[:, 0]]
        self.edge_b = self.points[edges[:, 1]]
        self.edges = edges

    def weights(self, query: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Vertex indices and weights ``(M, 3)`` for query points ``(M, 2)``.

        Weights are non-negative and sum to one.  Points outside the hull get
        the two vertices of the nearest boundary edge (third weight zero).
        """
        q = np.asarray(query, dtype=np.float64).reshape(-1, 2)
        idx = np.zeros((len(q), 3), dtype=np.int64)
        w = np.zeros((len(q), 3), dtype=np.float64)
        s = self.tri.find_simplex(q, tol=_TOL)
        inside = s >= 0
        if inside.any():
            si = s[inside]
            T = self.tri.transform[si]                     # (m, 3, 2): inverse affine map and origin
            b = np.einsum("mij,mj->mi", T[:, :2], q[inside] - T[:, 2])
            bw = np.concatenate([b, 1.0 - b.sum(axis=1, keepdims=True)], axis=1)
            bw = np.clip(bw, 0.0, None)
            w[inside] = bw / bw.sum(axis=1, keepdims=True)
            idx[inside] = self.tri.simplices[si]
        out = ~inside
        if out.any():
            qo = q[out][:, None, :]                        # (m, 1, 2) against (E, 2) edges
            ab = self.edge_b - self.edge_a
            t = np.einsum("mek,ek->me", qo - self.edge_a, ab) / np.einsum("ek,ek->e", ab, ab)
            t = np.clip(t, 0.0, 1.0)
            proj = self.edge_a + t[..., None] * ab
            e = np.argmin(np.einsum("mek,mek->me", qo - proj, qo - proj), axis=1)
            te = t[np.arange(len(e)), e]
            idx[out, 0] = self.edges[e, 0]
            idx[out, 1] = self.edges[e, 1]
            idx[out, 2] = self.edges[e, 0]
            w[out, 0] = 1.0 - te
            w[out, 1] = te
        return idx, w


def resampling_matrix(views: np.ndarray, lights: np.ndarray, path=None) -> sp.csr_matrix:
    """The sparse map from measured ``(view, light)`` pairs to grid samples.

    Parameters
    ----------
    views, lights : ndarray (N, 3)
        Measured unit vectors in the local frame.

    Returns
    -------
    scipy.sparse.csr_matrix, shape (13552, n_views * n_lights), float32
        Row ``g`` (C order over ``(phi_v, theta_v, alpha, beta)``) holds at
        most nine weights summing to one; column ``v * n_lights + l``.
    """
    nv, nl = len(views), len(lights)
    wi, wo = param.grid_directions()                      # (16, 7, 11, 11, 3)
    # The view depends on (phi_v, theta_v) only, the light on (phi_v, alpha, beta).
    vi, vw = DiskInterpolator(disk(views), "views", path).weights(disk(wi[:, :, 0, 0]))
    li, lw = DiskInterpolator(disk(lights), "lights", path).weights(disk(wo[:, 0]))
    P, T, A, B = param.GRID_SHAPE
    vi, vw = vi.reshape(P, T, 1, 1, 3, 1), vw.reshape(P, T, 1, 1, 3, 1)
    li, lw = li.reshape(P, 1, A, B, 1, 3), lw.reshape(P, 1, A, B, 1, 3)
    cols = np.broadcast_to(vi * nl + li, (P, T, A, B, 3, 3)).reshape(param.N_GRID, 9)
    vals = np.broadcast_to(vw * lw, (P, T, A, B, 3, 3)).reshape(param.N_GRID, 9)
    rows = np.repeat(np.arange(param.N_GRID), 9)
    m = sp.csr_matrix((vals.ravel().astype(np.float32), (rows, cols.ravel())), shape=(param.N_GRID, nv * nl))
    m.eliminate_zeros()
    return m


def resample(measured: BTF, out_path=None, *, dtype: str = "float16", progress: bool = True,
             block_texels: int = 512) -> BTF:
    """Resample a measured BTF onto the MLVQ grid.

    Parameters
    ----------
    measured : BTF
        kind ``"measured"`` (a ``"resampled"`` BTF is copied, converted to ``dtype``).
    out_path : str or os.PathLike, optional
        Stream the result into this ``.btfc`` (atomic) and return it
        memory-mapped; ``None`` builds it in memory.
    dtype : {"float16", "float32"}
    progress : bool
        tqdm bar over texel blocks.
    block_texels : int
        Texels per block (memory about ``block x (n_views n_lights + 13552) x 12`` bytes).

    Returns
    -------
    BTF
        kind ``"resampled"``, data ``(H, W, 16, 7, 11, 11, 3)``.

    Raises
    ------
    BTFFormatError
        Directions that cannot be triangulated, or values beyond ``dtype``'s range.
    """
    dt = np.dtype(dtype)
    H, W = measured.height, measured.width
    shape = (H, W, *param.GRID_SHAPE, 3)
    meta = dict(measured.metadata)
    if measured.kind == "resampled":
        template = BTF(data=np.lib.stride_tricks.as_strided(np.zeros((), dt), shape, (0,) * 7),
                       kind="resampled", hdr=measured.hdr, metadata=meta)
        if out_path is None:
            return BTF(data=np.asarray(measured.data, dtype=dt), kind="resampled", hdr=measured.hdr, metadata=meta)
        with BTFWriter(out_path, template) as w:
            rows = max(1, block_texels // W)
            for y in tqdm(range(0, H, rows), desc="copying", unit="block", disable=not progress):
                w.data[y:y + rows] = measured.data[y:y + rows]
                release_pages(w.data)
                release_pages(measured.data)
        return w.btf
    meta.update({"resampled_from": measured.path})
    rows = max(1, block_texels // W)

    def blocks():
        for y0 in range(0, H, rows):
            y1 = min(H, y0 + rows)
            yield y0, y1, measured.data[y0:y1]
            release_pages(measured.data)        # the input's pages too: resident memory stays at one block

    return resample_blocks(blocks(), H, W, measured.view_vectors(), measured.light_vectors(), out_path,
                           hdr=measured.hdr, metadata=meta, dtype=dtype, progress=progress, path=measured.path)


def resample_blocks(blocks, height: int, width: int, views: np.ndarray, lights: np.ndarray, out_path=None, *,
                    hdr: bool, metadata: dict | None = None, dtype: str = "float16", progress: bool = True,
                    path=None) -> BTF:
    """Resample measured values arriving in blocks of texel rows (the streaming core of :func:`resample`).

    Parameters
    ----------
    blocks : iterable of (y0, y1, values)
        Texel rows ``y0 .. y1 - 1`` as ``(y1 - y0, width, n_views, n_lights, 3)``,
        covering every row once, in any order (e.g. :func:`compressor.readers.fmf.iter_blocks`).
    height, width : int
    views, lights : ndarray (N, 3)
        Measured unit vectors, local frame.
    out_path : str or os.PathLike, optional
        Stream into this ``.btfc`` (atomic); ``None`` builds the result in memory.
    hdr : bool
    metadata : dict, optional
        Provenance to keep; the resampling method is added.
    dtype : {"float16", "float32"}
    progress : bool
    path : str, optional
        Source file named in error messages.

    Returns
    -------
    BTF
        kind ``"resampled"``.
    """
    dt = np.dtype(dtype)
    shape = (height, width, *param.GRID_SHAPE, 3)
    m = resampling_matrix(views, lights, path)
    meta = dict(metadata or {})
    meta.update({"resampling": METHOD, "measured_directions": [len(views), len(lights)]})
    if out_path is None:
        data = np.empty(shape, dtype=dt)
        _apply(m, blocks, data, height * width, progress, path)
        return BTF(data=data, kind="resampled", hdr=hdr, metadata=meta)
    template = BTF(data=np.lib.stride_tricks.as_strided(np.zeros((), dt), shape, (0,) * 7),
                   kind="resampled", hdr=hdr, metadata=meta)
    with BTFWriter(out_path, template) as w:
        _apply(m, blocks, w.data, height * width, progress, path)
    return w.btf


def _apply(m: sp.csr_matrix, blocks, dst, total: int, progress: bool, path) -> None:
    W = dst.shape[1]
    limit = float(np.finfo(dst.dtype).max)
    done = np.zeros(dst.shape[0], dtype=bool)
    with tqdm(total=total, desc="resampling", unit="texel", unit_scale=True, disable=not progress) as bar:
        for y0, y1, values in blocks:
            n = (y1 - y0) * W
            block = np.asarray(values, dtype=np.float32).reshape(n, m.shape[1], 3)
            # (pairs, texels * 3): one sparse product resamples every texel and channel of the block.
            x = np.ascontiguousarray(block.transpose(1, 0, 2)).reshape(m.shape[1], n * 3)
            del block
            y = (m @ x).reshape(param.N_GRID, n, 3).transpose(1, 0, 2)
            del x
            peak = float(y.max())
            if not peak <= limit:  # NaN too: a .btfc input has no data checksum (issue 18)
                raise BTFFormatError(path, "values", f"finite values, at most {limit:g} for {dst.dtype.name} output",
                                     f"{peak:g}")
            dst[y0:y1] = y.reshape(y1 - y0, W, *param.GRID_SHAPE, 3)
            done[y0:y1] = True
            # Keep resident memory at one block: mapped pages would otherwise pile up.
            release_pages(dst)
            bar.update(n)
    if not done.all():
        raise BTFFormatError(path, "texel rows", f"all {len(done)} rows", f"{int(done.sum())} rows")


def resample_file(src, out_path, *, dtype: str = "float16", progress: bool = True, block_texels: int = 512,
                  keep_measured=None) -> BTF:
    """Resample any supported BTF input into ``out_path`` (what ``mlvq resample`` runs).

    ``.btfc`` inputs are memory-mapped; UBO2014 FMF files are reconstructed
    block by block straight into the resampler (no measured copy on disk); image
    folders are read per view, so they are first decoded into a temporary
    float32 measured container beside ``out_path`` (``keep_measured`` keeps it
    under that name), which is removed afterwards.

    Raises
    ------
    BTFFormatError
        Malformed input, or a compressed ``.mlvq`` file.
    """
    import contextlib
    import os

    from .readers import detect, fmf, read_btf

    kind = detect(src)
    if kind == "mlvq":
        raise BTFFormatError(src, "input", "a measured BTF (.btfc, .btf or image folder)",
                             "a compressed .mlvq file (use mlvq decode)")
    if kind == "fmf" and keep_measured is None:
        h = fmf.read_header(src)
        vec = lambda a: np.stack(param.spherical_to_local(a[:, 0], a[:, 1]), axis=-1)  # noqa: E731
        meta = {"source": os.path.abspath(h.path), "format": "ubo2014-fmf", "components": h.n_components,
                "resampled_from": os.fspath(src)}
        blocks = ((y0, y1, v) for y0, y1, v, _ in fmf.iter_blocks(h, block_texels=block_texels))
        return resample_blocks(blocks, h.height, h.width, vec(h.views),
                               vec(h.lights), out_path, hdr=True, metadata=meta, dtype=dtype, progress=progress,
                               path=h.path)
    if kind == "btfc":
        return resample(read_btf(src), out_path, dtype=dtype, progress=progress, block_texels=block_texels)
    with contextlib.ExitStack() as stack:
        tmp = keep_measured
        if tmp is None:
            folder = os.path.dirname(os.path.abspath(out_path))
            os.makedirs(folder, exist_ok=True)
            tmp = make_temp(folder, os.path.basename(os.fspath(out_path)) + ".measured", ".part.btfc")
            stack.callback(lambda: os.path.exists(tmp) and os.unlink(tmp))
        # float32 keeps the decoded values exactly as read; the file is memory-mapped, not loaded.
        measured = read_btf(src, tmp, dtype="float32", progress=progress)
        measured.path = os.fspath(src)          # provenance and errors name the input, not the temporary
        return resample(measured, out_path, dtype=dtype, progress=progress, block_texels=block_texels)


__all__ = ["resample", "resample_blocks", "resample_file", "resampling_matrix", "DiskInterpolator", "disk", "METHOD", "save_btf"]
