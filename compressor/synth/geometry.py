"""Periodic height fields and their triangle meshes: the micro-geometry of one tile.

A tile is the unit square ``[0, 1)^2`` of the base plane (world ``x`` = texture
``u``, world ``y`` = texture ``v``, ``z`` = the macro normal), sampled on an
``n x n`` vertex grid.  Everything here is periodic with period 1, so copies of
the tile placed side by side join without a seam: a BTF texel at the tile's
right edge has the texel at its left edge as its neighbour, as the MLVQ
decoder's wrapping texel lookup assumes.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


# ------------------------------------------------------------ periodic fields
def grid(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Coordinates ``(x, y)`` of an ``n x n`` periodic vertex grid, shape ``(n, n)``.

    Row index is ``y`` and column index is ``x`` (the container's texel order).
    """
    t = np.arange(n) / n
    x, y = np.meshgrid(t, t, indexing="xy")
    return x, y


def periodic_noise(n: int, wavelength: float, seed: int, *, anisotropy=(1.0, 1.0)) -> np.ndarray:
    """Tileable Gaussian noise of unit standard deviation.

    White noise filtered in the Fourier domain by a Gaussian whose width is one
    over ``wavelength`` (in tile units); periodic because the FFT is.

    Parameters
    ----------
    n : int
        Grid size.
    wavelength : float
        Feature size in tile units.
    seed : int
        Seed of the white noise (a material's geometry seed, never the render seed).
    anisotropy : (float, float)
        Stretch of the features along ``x`` and ``y``.
    """
    rng = np.random.default_rng(seed)
    white = rng.standard_normal((n, n))
    f = np.fft.fftfreq(n, d=1.0 / n)  # cycles per tile
    fx, fy = np.meshgrid(f, f, indexing="xy")
    k2 = (fx * anisotropy[0]) ** 2 + (fy * anisotropy[1]) ** 2
    spectrum = np.fft.fft2(white) * np.exp(-0.5 * k2 * wavelength**2)
    spectrum[0, 0] = 0.0
    out = np.real(np.fft.ifft2(spectrum))
    std = out.std()
    return out / std if std > 0 else out


def wrap(d: np.ndarray) -> np.ndarray:
    """Shortest signed periodic offset in ``[-0.5, 0.5)``."""
    return d - np.floor(d + 0.5)


def worley(n: int, cells: int, seed: int, *, jitter: float = 0.8) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Periodic Voronoi (Worley) distances on an ``n x n`` grid.

    Feature points are jittered on a ``cells x cells`` lattice and wrapped, so the
    pattern tiles.  Returns ``(f1, f2, cell_id)``: the nearest and second nearest
    distances (tile units) and the index of the nearest feature point.
    """
    rng = np.random.default_rng(seed)
    base = (np.stack(np.meshgrid(np.arange(cells), np.arange(cells), indexing="xy"), -1).reshape(-1, 2) + 0.5) / cells
    pts = base + (rng.random(base.shape) - 0.5) * jitter / cells
    x, y = grid(n)
    d = np.empty((len(pts), n, n))
    for k, (px, py) in enumerate(pts):
        d[k] = np.hypot(wrap(x - px), wrap(y - py))
    order = np.argsort(d, axis=0)
    f1 = np.take_along_axis(d, order[:1], 0)[0]
    f2 = np.take_along_axis(d, order[1:2], 0)[0]
    return f1, f2, order[0]


def smoothstep(e0: float, e1: float, x: np.ndarray) -> np.ndarray:
    """Hermite step from 0 at ``e0`` to 1 at ``e1``."""
    t = np.clip((x - e0) / (e1 - e0), 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


# ------------------------------------------------------------------- the tile
@dataclass
class Tile:
    """One period of a material's micro-geometry.

    Attributes
    ----------
    height : ndarray (n, n)
        Height ``z`` of each vertex (tile units), row ``y``, column ``x``.
    labels : ndarray (n, n) of int
        Which BSDF each grid cell (the quad right/below the vertex) uses.
    colour : ndarray (n, n, 3)
        Linear RGB per vertex, fed to the cell's BSDF as the ``vertex_color``
        mesh attribute (albedo, diffuse or specular reflectance).
    """

    height: np.ndarray
    labels: np.ndarray
    colour: np.ndarray

    @property
    def n(self) -> int:
        return int(self.height.shape[0])


def tile_mesh_arrays(tile: Tile, label: int):
    """Vertex positions, faces, texture coordinates and colours of one label's cells.

    The ``n x n`` periodic grid becomes ``(n + 1) x (n + 1)`` vertices covering
    the closed square ``[0, 1]^2`` (the last row and column repeat the first at
    ``x = 1`` / ``y = 1``), two counter-clockwise triangles per cell, so face
    normals point up (+z).  Only vertices used by the label's cells are kept.

    Returns
    -------
    positions (V, 3) float32, faces (F, 3) uint32, uv (V, 2) float32, colour (V, 3) float32,
    normals (V, 3) float32, or ``None`` when the label has no cells.  The normals
    come from the periodic height field (:func:`normals`), so shading is smooth
    across cells and across labels, and identical on both sides of a tile seam.
    """
    n = tile.n
    idx = np.arange(n + 1) % n
    h = tile.height[np.ix_(idx, idx)]
    c = tile.colour[np.ix_(idx, idx)]
    nrm = normals(tile.height)[np.ix_(idx, idx)]
    t = np.arange(n + 1) / n
    x, y = np.meshgrid(t, t, indexing="xy")
    cells = np.argwhere(tile.labels == label)  # (row j, col i)
    if len(cells) == 0:
        return None
    j, i = cells[:, 0], cells[:, 1]
    a = j * (n + 1) + i
    b = a + 1
    cc = a + (n + 1)
    d = cc + 1
    faces = np.concatenate([np.stack([a, b, d], 1), np.stack([a, d, cc], 1)])
    used, inverse = np.unique(faces, return_inverse=True)
    faces = inverse.reshape(faces.shape).astype(np.uint32)
    pos = np.stack([x.ravel(), y.ravel(), h.ravel()], 1)[used].astype(np.float32)
    uv = np.stack([x.ravel(), y.ravel()], 1)[used].astype(np.float32)
    col = c.reshape(-1, 3)[used].astype(np.float32)
    nrm = nrm.reshape(-1, 3)[used].astype(np.float32)
    return pos, faces, uv, col, nrm


def normals(height: np.ndarray) -> np.ndarray:
    """Unit normals ``(n, n, 3)`` of a periodic height field (central differences, wrapping)."""
    n = height.shape[0]
    # Grid spacing is 1/n, so a central difference over two cells is (h[+1] - h[-1]) * n / 2.
    dx = (np.roll(height, -1, axis=1) - np.roll(height, 1, axis=1)) * (n / 2.0)
    dy = (np.roll(height, -1, axis=0) - np.roll(height, 1, axis=0)) * (n / 2.0)
    nrm = np.stack([-dx, -dy, np.ones_like(height)], axis=-1)
    return nrm / np.linalg.norm(nrm, axis=-1, keepdims=True)
