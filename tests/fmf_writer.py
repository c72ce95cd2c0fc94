"""A test-side writer of UBO2014 FMF ``.btf`` files, following the documented layout.

Written from the layout in ``mlvq-reference.md`` section 1 (not from the
reader), so the reader in :mod:`compressor.readers.fmf` is checked against a
second implementation of the format:

* signature ``!FMF12FCE`` (+ ``R`` when rotations are present);
* header: ``u32 size`` (every header byte, this field included), ``u32
  version``, three ``char[80]``, ``f32 ppmm``, ``f32[3] rgb``, then per
  version: ``u32 cosine flag`` (>= 2), ``u32 n, char[n] xml`` (>= 3), ``u32
  channels`` and per channel ``u32 n, char[n] name`` (>= 4);
* direction table, ``u32 width, height``, optional rotations;
* FMF1 extension: ``u8 version``, ``u32 dynamic range reduction`` (>= 1),
  ``u32 w, h`` + half-float height map (>= 2);
* ``u32 nc, u8 scalar size, u32 nc, u32 rows, u32 cols``, singular values,
  ``U`` (rows x nc), ``S.V`` (cols x nc), all C order.

The BTF matrix is ``M[(view * L + light) * 3 + c, j * W + x]`` with the stored
row ``j = H - 1 - y`` (bottom row first); under dynamic range reduction the
matrix holds ``log(value + 1e-5)``.
"""
from __future__ import annotations

import struct

import numpy as np

SIGNATURE = b"!FMF12FCE"
DRR_EPS = 1e-5
_DT = {2: "<f2", 4: "<f4", 8: "<f8"}


def btf_matrix(data: np.ndarray, drr: bool = False) -> np.ndarray:
    """The documented FMF matrix (rows = views x lights x channels, cols = texels) of ``data`` (H, W, V, L, 3)."""
    data = np.asarray(data, dtype=np.float64)
    h, w, nv, nl, c = data.shape
    flipped = data[::-1]                                    # stored bottom row first
    m = flipped.reshape(h * w, nv * nl * c).T
    return np.log(m + DRR_EPS) if drr else m


def factorize(m: np.ndarray, nc: int | None = None):
    """Truncated SVD of ``m``: ``(sigma, U, SV)`` with ``m ~= U @ SV.T``."""
    u, s, vt = np.linalg.svd(m, full_matrices=False)
    nc = len(s) if nc is None else nc
    return s[:nc], u[:, :nc], (vt[:nc].T * s[:nc])


def fmf_bytes(views, lights, width: int, height: int, u: np.ndarray, sv: np.ndarray, *,
              sigma=None, scalar_size: int = 4, drr: bool = False, version: int = 4,
              extension_version: int = 2, height_map=None, rotations=None,
              channels=("R", "G", "B"), xml: str = "<btf/>") -> bytes:
    """Serialize factors and directions to FMF bytes (see the module docstring).

    ``views`` and ``lights`` are ``(N, 2)`` ``(theta, phi)`` radians; every
    view gets the same light list.  ``u`` is ``rows x nc``, ``sv`` ``cols x nc``.
    """
    nc = u.shape[1]
    sigma = np.ones(nc) if sigma is None else np.asarray(sigma)
    out = [SIGNATURE + (b"R" if rotations is not None else b"")]
    body = struct.pack("<I", version) + b"".join(
        s.encode().ljust(80, b"\0") for s in ("test setup", "test sensor", "test light"))
    body += struct.pack("<f3f", 100.0, 1.0, 1.0, 1.0)
    if version >= 2:
        body += struct.pack("<I", 1)
    if version >= 3:
        body += struct.pack("<I", len(xml)) + xml.encode()
    if version >= 4:
        body += struct.pack("<I", len(channels))
        for ch in channels:
            body += struct.pack("<I", len(ch)) + ch.encode()
    out.append(struct.pack("<I", 4 + len(body)) + body)
    table = [struct.pack("<I", len(views))]
    light_block = struct.pack("<I", len(lights)) + np.asarray(lights, "<f4").tobytes()
    for t, p in np.asarray(views, dtype=np.float64):
        table.append(struct.pack("<2f", t, p) + light_block)
    out.append(b"".join(table))
    out.append(struct.pack("<2I", width, height))
    if rotations is not None:
        rot = np.asarray(rotations, "<f4").reshape(-1, 3, 3)
        out.append(struct.pack("<I", len(rot)) + rot.tobytes())
    out.append(struct.pack("<B", extension_version))
    if extension_version >= 1:
        out.append(struct.pack("<I", int(drr)))
    if extension_version >= 2:
        if height_map is None:
            out.append(struct.pack("<2I", 0, 0))
        else:
            hm = np.asarray(height_map, "<f2")
            out.append(struct.pack("<2I", hm.shape[1], hm.shape[0]) + hm.tobytes())
    rows, cols = u.shape[0], sv.shape[0]
    out.append(struct.pack("<IBIII", nc, scalar_size, nc, rows, cols))
    dt = _DT[scalar_size]
    out.append(np.asarray(sigma, dt).tobytes())
    out.append(np.ascontiguousarray(u, dt).tobytes())
    out.append(np.ascontiguousarray(sv, dt).tobytes())
    return b"".join(out)


def write_fmf(path, data: np.ndarray, views, lights, *, nc: int | None = None, scalar_size: int = 4,
              drr: bool = False, **kw) -> tuple[np.ndarray, np.ndarray]:
    """Write ``data`` (H, W, V, L, 3) as an FMF file through a (truncated) SVD.

    Returns the stored factors ``(U, SV)`` rounded to the stored precision, so
    a test can form its own expected reconstruction.
    """
    h, w = data.shape[:2]
    sigma, u, sv = factorize(btf_matrix(data, drr), nc)
    dt = _DT[scalar_size]
    with open(path, "wb") as f:
        f.write(fmf_bytes(views, lights, w, h, u, sv, sigma=sigma, scalar_size=scalar_size, drr=drr, **kw))
    return u.astype(dt).astype(np.float64), sv.astype(dt).astype(np.float64)


def expected_values(u: np.ndarray, sv: np.ndarray, shape, drr: bool = False) -> np.ndarray:
    """Decode factors by the documented formula into ``(H, W, V, L, 3)`` (negatives kept)."""
    h, w, nv, nl, c = shape
    m = u @ sv.T
    if drr:
        m = np.exp(m) - DRR_EPS
    return m.T.reshape(h, w, nv, nl, c)[::-1]
