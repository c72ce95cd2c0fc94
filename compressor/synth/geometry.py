"""Height fields of a material's surface and their triangle meshes.

Units and frame
---------------
Everything is in **texels**: world ``x`` is the texel column (texture ``u``),
``y`` the texel row (``v``), ``z`` the height above the base plane.  Texel
``(y, x)`` of a rendered BTF is the base-plane square ``[x, x+1) x [y, y+1)``;
an ``N x N`` BTF is the crop ``[0, N)^2`` of the material's surface.

The surface
-----------
A material's surface is periodic with a large period, its *world* (256 texels
for the named materials, the size of a Bonn sample): its pattern (stitches,
threads, tiles) repeats with a much shorter *period* and carries slowly
varying fields over the whole world (colour, height, position), so no two
periods are copies.  A crop of at most one world is a window of this one
surface (the 8 x 8 test crop is the corner of the 256 x 256 one); a whole
world crop tiles without a seam.

A :class:`Window` is the vertex grid of a crop plus a margin (the geometry
around the crop that oblique rays and shadows see: a measured sample is cut
from a larger surface), plus one more ring of vertices for the normals.
A material's ``build`` maps a window to a :class:`Surface` (heights, labels,
colours per vertex); :func:`mesh_arrays` turns it into triangles.
"""
from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np


# ------------------------------------------------------------ periodic fields
def grid(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Coordinates ``(x, y)`` in ``[0, 1)`` of an ``n x n`` periodic vertex grid, shape ``(n, n)``.

    Row index is ``y`` and column index is ``x`` (the container's texel order).
    """
    t = np.arange(n) / n
    x, y = np.meshgrid(t, t, indexing="xy")
    return x, y


def periodic_noise(n: int, wavelength: float, seed: int, *, anisotropy=(1.0, 1.0)) -> np.ndarray:
    """Tileable Gaussian noise of unit standard deviation on an ``n x n`` grid of period 1.

    White noise filtered in the Fourier domain by a Gaussian whose width is one
    over ``wavelength`` (in units of the period); periodic because the FFT is.

    Parameters
    ----------
    n : int
        Grid size.
    wavelength : float
        Feature size in units of the period.
    seed : int
        Seed of the white noise (a material's geometry seed, never the render seed).
    anisotropy : (float, float)
        Stretch of the features along ``x`` and ``y``.
    """
    rng = np.random.default_rng(seed)
    white = rng.standard_normal((n, n))
    f = np.fft.fftfreq(n, d=1.0 / n)  # cycles per period
    fx, fy = np.meshgrid(f, f, indexing="xy")
    k2 = (fx * anisotropy[0]) ** 2 + (fy * anisotropy[1]) ** 2
    spectrum = np.fft.fft2(white) * np.exp(-0.5 * k2 * wavelength**2)
    spectrum[0, 0] = 0.0
    out = np.real(np.fft.ifft2(spectrum))
    std = out.std()
    return out / std if std > 0 else out


@functools.lru_cache(maxsize=48)
def _noise_grid(n: int, wavelength: float, seed: int, anisotropy: tuple) -> np.ndarray:
    out = periodic_noise(n, wavelength, seed, anisotropy=anisotropy)
    out.setflags(write=False)
    return out


def wrap(d: np.ndarray) -> np.ndarray:
    """Shortest signed periodic offset in ``[-0.5, 0.5)``."""
    return d - np.floor(d + 0.5)


def smoothstep(e0: float, e1: float, x: np.ndarray) -> np.ndarray:
    """Hermite step from 0 at ``e0`` to 1 at ``e1``."""
    t = np.clip((x - e0) / (e1 - e0), 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def normals(height: np.ndarray, spacing: float = None) -> np.ndarray:
    """Unit normals ``(n, n, 3)`` of a periodic height field (central differences, wrapping).

    ``spacing`` is the grid step in the units of ``height`` (default ``1/n``:
    a height field over the unit square).
    """
    n = height.shape[0]
    inv2 = 1.0 / (2.0 * (spacing if spacing is not None else 1.0 / n))
    dx = (np.roll(height, -1, axis=1) - np.roll(height, 1, axis=1)) * inv2
    dy = (np.roll(height, -1, axis=0) - np.roll(height, 1, axis=0)) * inv2
    nrm = np.stack([-dx, -dy, np.ones_like(height)], axis=-1)
    return nrm / np.linalg.norm(nrm, axis=-1, keepdims=True)


# ------------------------------------------------------------------ the window
@dataclass(frozen=True)
class Window:
    """A square vertex grid over part of a material's periodic surface.

    Vertex ``(j, i)`` (row, column) sits at texel coordinates
    ``(x0 + i / detail, x0 + j / detail)``; ``x0`` is a multiple of ``1 / detail``,
    so every vertex is a point of the surface's own global grid (global index
    ``round(x * detail)``), which fields sampled per vertex rely on.

    Attributes
    ----------
    start : int
        Global vertex index of column 0 and row 0 (may be negative).
    count : int
        Vertices per side.
    detail : int
        Vertices per texel.
    world : int
        Period of the whole surface in texels.
    """

    start: int
    count: int
    detail: int
    world: int

    @classmethod
    def around(cls, texels: int, margin: int, detail: int, world: int) -> "Window":
        """The mesh window of an ``N x N`` crop with ``margin`` texels around it, plus one ring for normals."""
        return cls(start=-margin * detail - 1, count=(texels + 2 * margin) * detail + 3, detail=detail, world=world)

    @property
    def index(self) -> np.ndarray:
        """Global vertex indices of the columns (and rows), shape ``(count,)``."""
        return np.arange(self.start, self.start + self.count)

    @property
    def coords(self) -> np.ndarray:
        """Texel coordinates of the columns (and rows), shape ``(count,)``."""
        return self.index / self.detail

    def xy(self) -> tuple[np.ndarray, np.ndarray]:
        """Texel coordinates ``(x, y)`` of every vertex, each ``(count, count)``."""
        t = self.coords
        return np.meshgrid(t, t, indexing="xy")

    def noise(self, wavelength: float, seed: int, anisotropy=(1.0, 1.0)) -> np.ndarray:
        """Periodic Gaussian noise of the whole surface (period ``world``), sampled at this window.

        ``wavelength`` is in texels.  The noise is one field over the world
        (the same values wherever a window cuts it), of unit standard
        deviation.  Fields longer than 2 texels are generated on a grid of
        one sample per texel and interpolated bilinearly (periodically);
        finer ones on the vertex grid itself.
        """
        an = (float(anisotropy[0]), float(anisotropy[1]))
        per_texel = 1 if wavelength >= 2.0 else self.detail
        n = self.world * per_texel
        field = _noise_grid(n, float(wavelength) / self.world, int(seed), an)
        if per_texel == self.detail:
            idx = self.index % n
            return field[np.ix_(idx, idx)]
        t = self.coords * per_texel
        i0 = np.floor(t).astype(np.int64)
        f = t - i0
        a, b = i0 % n, (i0 + 1) % n
        rows = field[a] * (1 - f)[:, None] + field[b] * f[:, None]
        return rows[:, a] * (1 - f)[None, :] + rows[:, b] * f[None, :]

    def table(self, seed: int, count: int, shape=(), kind: str = "normal") -> np.ndarray:
        """Random numbers per unit of a ``count x count`` lattice (e.g. one per stitch), shape ``(count, count, *shape)``.

        Units are indexed ``[row % count, column % count]``; with ``count``
        units per world the values repeat with the world, like every field.
        """
        rng = np.random.default_rng([int(seed), int(count)])
        size = (count, count) + tuple(shape)
        return rng.standard_normal(size) if kind == "normal" else rng.random(size)


def lattice_worley(x, y, pitch: float, cells: int, seed: int, *, jitter: float = 0.8, unique: int | None = None,
                   points: bool = False):
    """Voronoi (Worley) distances to jittered feature points, one per lattice cell.

    Parameters
    ----------
    x, y : ndarray
        Texel coordinates.
    pitch : float
        Cell size in texels.
    cells : int
        The feature points repeat every ``cells`` cells (the pattern's period
        is ``cells * pitch``).
    seed : int
    jitter : float
        Largest offset of a feature point from its cell centre, in cells (at most 1).
    unique : int, optional
        Number of cells per world: the returned ids count cells of the world
        (``row * unique + column``), so per-cell properties can differ between periods.
    points : bool
        Also return the position of the nearest feature point (for shapes
        oriented about it, such as elliptical pebbles).

    Returns
    -------
    f1, f2 : ndarray
        Distances (texels) to the nearest and second nearest feature point.
    ids : ndarray of int
        Cell id of the nearest feature point.
    px, py : ndarray
        Texel coordinates of the nearest feature point (only with ``points=True``).
    """
    rng = np.random.default_rng([int(seed), int(cells)])
    off = (rng.random((cells, cells, 2)) - 0.5) * jitter
    cx = np.floor(x / pitch).astype(np.int64)
    cy = np.floor(y / pitch).astype(np.int64)
    f1 = np.full(x.shape, np.inf)
    f2 = np.full(x.shape, np.inf)
    ids = np.zeros(x.shape, np.int64)
    px = np.zeros(x.shape)
    py = np.zeros(x.shape)
    u = unique or cells
    for dy in (-2, -1, 0, 1, 2):
        for dx in (-2, -1, 0, 1, 2):
            gx, gy = cx + dx, cy + dy
            o = off[gy % cells, gx % cells]
            fx, fy = (gx + 0.5 + o[..., 0]) * pitch, (gy + 0.5 + o[..., 1]) * pitch
            d = np.hypot(x - fx, y - fy)
            closer = d < f1
            f2 = np.where(closer, f1, np.minimum(f2, d))
            f1 = np.where(closer, d, f1)
            ids = np.where(closer, (gy % u) * u + gx % u, ids)
            if points:
                px = np.where(closer, fx, px)
                py = np.where(closer, fy, py)
    return (f1, f2, ids, px, py) if points else (f1, f2, ids)


# ---------------------------------------------------------------- the surface
@dataclass
class Surface:
    """A material's surface over a :class:`Window`.

    Attributes
    ----------
    height : ndarray (m, m)
        Height ``z`` of each vertex (texels), row ``y``, column ``x``.
    labels : ndarray (m, m) of int
        Which BSDF the cell right/above each vertex uses.
    colour : ndarray (m, m, 3)
        Linear RGB per vertex, read by the cell's BSDF (albedo, diffuse or
        specular reflectance).
    """

    height: np.ndarray
    labels: np.ndarray
    colour: np.ndarray


def mesh_arrays(surface: Surface, window: Window, label: int):
    """Vertex positions, faces, texture coordinates and normals of one label's cells.

    The window's outer ring only serves the normals (central differences);
    the inner ``(m - 2)^2`` vertices form the mesh, two counter-clockwise
    triangles per cell (face normals point up, +z), each cell using the label
    of its lower-left vertex.  Only vertices used by the label's cells are kept.
    Texture coordinates address the inner vertices of a bitmap of
    ``(m - 2) x (m - 2)`` pixels at their centres (see :func:`colour_bitmap`).

    Returns
    -------
    positions (V, 3) float32, faces (F, 3) uint32, uv (V, 2) float32, normals (V, 3) float32,
    or ``None`` when the label has no cells.
    """
    h = surface.height
    m = h.shape[0] - 2
    step = 1.0 / window.detail
    dx = (h[1:-1, 2:] - h[1:-1, :-2]) / (2 * step)
    dy = (h[2:, 1:-1] - h[:-2, 1:-1]) / (2 * step)
    nrm = np.stack([-dx, -dy, np.ones_like(dx)], axis=-1)
    nrm /= np.linalg.norm(nrm, axis=-1, keepdims=True)
    cells = np.argwhere(surface.labels[1:-2, 1:-2] == label)  # (row j, col i) of the (m-1)^2 cells
    if len(cells) == 0:
        return None
    j, i = cells[:, 0], cells[:, 1]
    a = j * m + i
    b = a + 1
    c = a + m
    d = c + 1
    faces = np.concatenate([np.stack([a, b, d], 1), np.stack([a, d, c], 1)])
    used, inverse = np.unique(faces, return_inverse=True)
    faces = inverse.reshape(faces.shape).astype(np.uint32)
    t = window.coords[1:-1]
    x, y = np.meshgrid(t, t, indexing="xy")
    pos = np.stack([x.ravel(), y.ravel(), h[1:-1, 1:-1].ravel()], 1)[used].astype(np.float32)
    k = (np.arange(m) + 0.5) / m
    u, v = np.meshgrid(k, k, indexing="xy")
    uv = np.stack([u.ravel(), v.ravel()], 1)[used].astype(np.float32)
    return pos, faces, uv, nrm.reshape(-1, 3)[used].astype(np.float32)


def colour_bitmap(surface: Surface) -> np.ndarray:
    """The inner vertices' colours as a float32 bitmap (row 0 = lowest ``y``), the BSDFs' texture."""
    return np.ascontiguousarray(surface.colour[1:-1, 1:-1], np.float32)
