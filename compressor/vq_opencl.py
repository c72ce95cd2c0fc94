"""The OpenCL encoder core: the same methods as :class:`compressor.vq_reference.NumpyCore`, on a device.

Each codebook's reconstruction cache is mirrored into device buffers that grow
geometrically; entries are uploaded when a kernel first needs them.
Kernels (``kernels/*.cl``): ``ssim.cl`` scores a batch of candidates against
all entries (and the L2 preselection and chroma distances), ``decode.cl``
decodes new entries into reconstruction caches, ``colour.cl`` converts colour.
The host keeps every decision (:mod:`compressor.encoder`), so both cores build
the same codebooks.
"""
from __future__ import annotations

import os

import numpy as np

from . import colour as colour_model
from .errors import ConfigError
from .opencl import describe, get_context
from .ssim import K1, K2, WINDOW
from .vq_reference import Book, _scaled

#: Default of :class:`OpenCLCore`'s ``min_work``.
DEFAULT_MIN_WORK = 1 << 18
_KDIR = os.path.join(os.path.dirname(__file__), "kernels")


def load_program(ctx, names=("colour.cl", "ssim.cl", "decode.cl")):
    """Build the kernel sources in ``kernels/`` for ``ctx`` (double precision where the device has it)."""
    import pyopencl as cl

    src = "\n".join(open(os.path.join(_KDIR, n)).read() for n in names)
    dev = ctx.devices[0]
    opts = ["-cl-fp32-correctly-rounded-divide-sqrt"]
    if "cl_khr_fp64" in dev.extensions:
        opts.append("-DHAVE_FP64")
    try:
        return cl.Program(ctx, src).build(options=opts)
    except cl.RuntimeError as e:  # pragma: no cover - a kernel bug, not a user error
        raise ConfigError(f"OpenCL kernels failed to build on {describe(dev)}: {e}") from None


class _Mirror:
    """Device copy of one book's cache: rl, f, mu, ex2, nrm2 (luminance) and rc (chroma)."""

    def __init__(self):
        self.cap = 0
        self.count = 0
        self.bufs = {}


class OpenCLCore:
    """Scoring and reconstruction on an OpenCL device (``MLVQ_OPENCL_DEVICE`` chooses).

    Parameters
    ----------
    ctx_queue : tuple, optional
        ``(context, queue)``; default :func:`compressor.opencl.get_context`.
    min_work : int
        Scoring calls smaller than this many (candidate x entry x value)
        products run in the numpy reference instead: a kernel launch costs
        more than such a call (tests set 0 so every call runs on the device).
    """

    name = "opencl"

    def __init__(self, ctx_queue=None, min_work=DEFAULT_MIN_WORK):
        import pyopencl as cl

        from .vq_reference import NumpyCore

        self.min_work = int(min_work)
        self.host = NumpyCore()
        self.cl = cl
        self.ctx, self.queue = ctx_queue or get_context()
        dev = self.ctx.devices[0]
        self.device = describe(dev)
        self.real = np.float64 if "cl_khr_fp64" in dev.extensions else np.float32
        self.prg = load_program(self.ctx)
        self.k = {n: getattr(self.prg, n) for n in ("rgb_to_lum_chroma", "ssim_all", "ssim_ids", "l2_all",
                                                    "chroma_dist", "reconstruct")}
        self.mirrors: dict = {}

    # -------------------------------------------------------------- buffers
    def _to_dev(self, a):
        cl = self.cl
        a = np.ascontiguousarray(a)
        return cl.Buffer(self.ctx, cl.mem_flags.READ_ONLY | cl.mem_flags.COPY_HOST_PTR, hostbuf=a)

    def _out(self, shape, dtype):
        out = np.empty(shape, dtype)
        buf = self.cl.Buffer(self.ctx, self.cl.mem_flags.WRITE_ONLY, max(4, out.nbytes))
        return out, buf

    def _fields(self, book: Book):
        f = []
        if book.rl is not None:
            f += [("rl", book.rl), ("f", book.f), ("mu", book.mu), ("ex2", book.ex2), ("nrm2", book.nrm2)]
        if book.rc is not None:
            f.append(("rc", book.rc))
        return f

    def commit(self, book: Book, start: int) -> None:
        """Entries ``start..count`` of ``book`` are final; they are uploaded when a kernel first needs them.

        Uploading lazily keeps books that are only ever scored on the host
        (calls below ``min_work``) off the device entirely.
        """

    def _sync(self, book: Book) -> "_Mirror":
        """Upload the entries the device copy lacks (reallocating when it is full); return the mirror."""
        cl = self.cl
        m = self.mirrors.setdefault(book.name, _Mirror())
        n = book.count
        start = m.count
        if n <= m.count:
            return m
        if n > m.cap:
            cap = max(64, m.cap)
            while cap < n:
                cap *= 2
            for name, a in self._fields(book):
                row = a[0].nbytes if a.ndim > 1 else a.itemsize
                m.bufs[name] = cl.Buffer(self.ctx, cl.mem_flags.READ_WRITE, cap * row)
            m.cap, m.count, start = cap, 0, 0
        for name, a in self._fields(book):
            row = a[0].nbytes if a.ndim > 1 else a.itemsize
            cl.enqueue_copy(self.queue, m.bufs[name], np.ascontiguousarray(a[start:n]), dst_offset=start * row)
        m.count = n
        return m

    def rebuild(self, books) -> None:
        """Forget every device copy (after a resume); books are uploaded again when next needed."""
        self.mirrors.clear()

    # -------------------------------------------------------------- kernels
    def colour(self, rgb, model):
        """Luminance ``(...)`` and chroma ``(..., 2)`` of linear RGB ``(..., 3)`` (kernel ``colour.cl``)."""
        rgb = np.ascontiguousarray(rgb, dtype=np.float32)
        shape = rgb.shape[:-1]
        n = int(np.prod(shape))
        if n < self.min_work // 64:
            return self.host.colour(rgb, model)
        if model == "ycbcr-ratio":
            rows = [colour_model._BT601.astype(np.float32), np.array([1 / 1.772, 1 / 1.402, 0], np.float32),
                    np.zeros(3, np.float32)]
            mid = 0
        elif model == "luv-ratio":
            rows = list(colour_model._SRGB_TO_XYZ.astype(np.float32))
            mid = 1
        else:
            raise ValueError(f"unknown colour model {model!r}")
        f3 = [np.array((*r, 0), dtype=np.float32).view(self.cl.cltypes.float3)[0] for r in rows]
        neutral = np.array(colour_model.NEUTRAL[model], np.float32).view(self.cl.cltypes.float2)[0]
        y, yb = self._out(n, np.float32)
        c, cb = self._out((n, 2), np.float32)
        if n:
            self.k["rgb_to_lum_chroma"](self.queue, (n,), None, self._to_dev(rgb), yb, cb, np.int32(mid),
                                        *f3, neutral)
            self.cl.enqueue_copy(self.queue, y, yb)
            self.cl.enqueue_copy(self.queue, c, cb)
        return y.reshape(shape), c.reshape(*shape, 2)

    def _cand(self, cand, a, L):
        """Candidates scaled to mean 1, their float64 window moments and SSIM constants (as the reference)."""
        C = cand.shape[0]
        x = _scaled(np.asarray(cand, np.float32), a)
        x64 = x.reshape(C, -1, WINDOW).astype(np.float64)
        mux, ex2x = x64.mean(-1), (x64 * x64).mean(-1)
        Ld = L.astype(np.float64)
        cc = np.stack([(K1 * Ld) ** 2, (K2 * Ld) ** 2], axis=1)
        r = self.real
        return x, mux.astype(r), ex2x.astype(r), cc.astype(r)

    def ssim(self, book: Book, cand, a, L, stop: int, ids=None) -> np.ndarray:
        """SSIM (C, stop) or (C, K) of candidates against entries (kernel ``ssim_all`` / ``ssim_ids``)."""
        work = cand.shape[0] * (stop if ids is None else np.shape(ids)[1]) * book.n
        if work < self.min_work:
            return self.host.ssim(book, cand, a, L, stop, ids)
        m = self._sync(book)
        x, mux, ex2x, cc = self._cand(cand, a, L)
        C = x.shape[0]
        args = [self._to_dev(x), self._to_dev(mux), self._to_dev(ex2x), self._to_dev(cc),
                m.bufs["rl"], m.bufs["f"], m.bufs["mu"], m.bufs["ex2"]]
        if ids is not None:
            ids = np.ascontiguousarray(ids, dtype=np.int32)
            K = ids.shape[1]
            out, ob = self._out((C, K), self.real)
            self.k["ssim_ids"](self.queue, (C, K), None, *args, self._to_dev(ids), np.int32(book.n), np.int32(K), ob)
        else:
            out, ob = self._out((C, stop), self.real)
            if stop:
                self.k["ssim_all"](self.queue, (C, stop), None, *args, np.int32(book.n), np.int32(stop), ob)
        if out.size:
            self.cl.enqueue_copy(self.queue, out, ob)
        return out.astype(np.float64)

    def l2(self, book: Book, cand, a, stop: int, start: int = 0) -> np.ndarray:
        """Squared L2 distances (C, stop - start) of mean-one vectors (kernel ``l2_all``)."""
        if cand.shape[0] * (stop - start) * book.n < self.min_work:
            return self.host.l2(book, cand, a, stop, start)
        m = self._sync(book)
        x = _scaled(np.asarray(cand, np.float32), a)
        nx = (x.astype(np.float64) ** 2).sum(1).astype(self.real)
        out, ob = self._out((x.shape[0], stop), self.real)
        if out.size:
            self.k["l2_all"](self.queue, (x.shape[0], stop), None, self._to_dev(x), self._to_dev(nx), m.bufs["rl"],
                             m.bufs["f"], m.bufs["nrm2"], np.int32(book.n), np.int32(stop), ob)
            self.cl.enqueue_copy(self.queue, out, ob)
        return out[:, start:].astype(np.float64)  # the kernel scores from entry 0

    def chroma_dist(self, book: Book, cand, stop: int, start: int = 0, tol=None) -> np.ndarray:
        """Largest absolute chroma difference (C, stop - start) (kernel ``chroma_dist``; exact, ``tol`` unused)."""
        if len(cand) * (stop - start) * book.n * 2 < self.min_work:
            return self.host.chroma_dist(book, cand, stop, start, tol)
        m = self._sync(book)
        cand = np.ascontiguousarray(cand, np.float32).reshape(len(cand), -1)
        out, ob = self._out((cand.shape[0], stop), np.float32)
        if out.size:
            self.k["chroma_dist"](self.queue, (cand.shape[0], stop), None, self._to_dev(cand), m.bufs["rc"],
                                  np.int32(cand.shape[1]), np.int32(stop), ob)
            self.cl.enqueue_copy(self.queue, out, ob)
        return out[:, start:]  # the kernel scores from entry 0

    def reconstruct(self, child: Book, idx, scale) -> np.ndarray:
        """Reconstruction ``(d * m,)`` of a new entry from committed children (kernel ``reconstruct``)."""
        idx = np.ascontiguousarray(idx, np.int32)
        d, n = len(idx), child.n
        if d * n < self.min_work:
            return self.host.reconstruct(child, idx, scale)
        m = self._sync(child)
        out, ob = self._out((d, n), np.float32)
        self.k["reconstruct"](self.queue, (d, n), None, m.bufs["rl"], self._to_dev(idx),
                              self._to_dev(np.asarray(scale, np.float32)), np.int32(n), ob)
        self.cl.enqueue_copy(self.queue, out, ob)
        return out.reshape(-1)
