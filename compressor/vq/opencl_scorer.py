"""The exact pair scores of :mod:`compressor.vq.score` in OpenCL kernels (``kernels/pairs.cl``), on any device.

The search index and every decision stay on the host; the device scores the
pairs the index proposed (thousands per call: one level of a batch of
texels), so both scorers build the same codebooks as long as their scores,
rounded to :data:`~compressor.vq.score.SCORE_DECIMALS`, agree.  Calls smaller
than ``min_work`` (pairs x samples) run in numpy: a kernel launch with its
transfers costs more than such a call.
"""
from __future__ import annotations

import os

import numpy as np

from btfcore import colour as colour_model
from btfcore.errors import ConfigError
from ..opencl_device import describe, get_context
from .chroma import MODES
from .score import SCORE_DECIMALS, NumpyScorer, energy_formula

#: Default of :class:`OpenCLScorer`'s ``min_work``.
DEFAULT_MIN_WORK = 1 << 16
_KDIR = os.path.join(os.path.dirname(os.path.dirname(__file__)), "kernels")


def load_program(ctx, names=("colour.cl", "pairs.cl")):
    """Build the kernel sources in ``compressor/kernels/`` for ``ctx`` (double precision where the device has it)."""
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


class OpenCLScorer:
    """Pair scoring and colour conversion on an OpenCL device (``MLVQ_OPENCL_DEVICE`` chooses).

    Parameters
    ----------
    ctx_queue : tuple, optional
        ``(context, queue)``; default :func:`compressor.opencl_device.get_context`.
    min_work : int
        Calls with fewer (pairs x samples) run in numpy (tests set 0: every call on the device).
    """

    name = "opencl"

    def __init__(self, ctx_queue=None, min_work=DEFAULT_MIN_WORK):
        import pyopencl as cl

        self.cl = cl
        self.min_work = int(min_work)
        self.host = NumpyScorer()
        self.ctx, self.queue = ctx_queue or get_context()
        dev = self.ctx.devices[0]
        self.device = describe(dev)
        self.real = np.float64 if "cl_khr_fp64" in dev.extensions else np.float32
        self.prg = load_program(self.ctx)
        self.k = {n: getattr(self.prg, n) for n in ("rgb_to_lum_chroma", "ssim_pairs", "chroma_pairs")}

    def _dev(self, a, dtype=None):
        a = np.ascontiguousarray(a, dtype=dtype)
        if a.nbytes == 0:
            a = np.zeros(1, a.dtype)
        return self.cl.Buffer(self.ctx, self.cl.mem_flags.READ_ONLY | self.cl.mem_flags.COPY_HOST_PTR, hostbuf=a)

    def _run(self, kernel, P, *args):
        out = np.empty(P, self.real)
        ob = self.cl.Buffer(self.ctx, self.cl.mem_flags.WRITE_ONLY, max(8, out.nbytes))
        kernel(self.queue, (P,), None, *args, ob)
        self.cl.enqueue_copy(self.queue, out, ob)
        return out.astype(np.float64)

    # -------------------------------------------------------------- scores
    def ssim_energy_pairs(self, cand, rows, ent, cols):
        """:meth:`compressor.vq.score.NumpyScorer.ssim_energy_pairs` on the device."""
        P = len(rows)
        if P * cand.n < self.min_work or P == 0:
            return self.host.ssim_energy_pairs(cand, rows, ent, cols)
        r = self.real
        dots = np.empty(P, r)
        db = self.cl.Buffer(self.ctx, self.cl.mem_flags.WRITE_ONLY, max(8, dots.nbytes))
        out = self._run(self.k["ssim_pairs"], P, self._dev(cand.xn, np.float32), self._dev(cand.mu, r),
                        self._dev(cand.ex2, r), self._dev(cand.L, r), self._dev(ent.yn, np.float32),
                        self._dev(ent.mu, r), self._dev(ent.ex2, r), self._dev(rows, np.int32),
                        self._dev(cols, np.int32), np.int32(cand.n), db)
        self.cl.enqueue_copy(self.queue, dots, db)
        rows = np.asarray(rows, np.int64)
        energy = energy_formula(cand.e2[rows], dots.astype(np.float64))
        return np.round(out, SCORE_DECIMALS), np.round(energy, SCORE_DECIMALS)

    def ssim_pairs(self, cand, rows, ent, cols) -> np.ndarray:
        """:meth:`compressor.vq.score.NumpyScorer.ssim_pairs` on the device."""
        return self.ssim_energy_pairs(cand, rows, ent, cols)[0]

    def energy_pairs(self, cand, rows, ent, cols) -> np.ndarray:
        """:meth:`compressor.vq.score.NumpyScorer.energy_pairs` on the device."""
        return self.ssim_energy_pairs(cand, rows, ent, cols)[1]

    def chroma_pairs(self, cand, rows, rc, cols) -> np.ndarray:
        """:meth:`compressor.vq.score.NumpyScorer.chroma_pairs` on the device."""
        P = len(rows)
        if P * cand.n < self.min_work or P == 0:
            return self.host.chroma_pairs(cand, rows, rc, cols)
        w = cand.w if cand.mode != "max" else np.zeros(1, np.float32)
        out = self._run(self.k["chroma_pairs"], P, self._dev(cand.c, np.float32), self._dev(w, np.float32),
                        self._dev(rc, np.float32), self._dev(rows, np.int32), self._dev(cols, np.int32),
                        np.int32(cand.n), np.int32(MODES.index(cand.mode)), self.real(cand.ratio))
        return np.round(out, SCORE_DECIMALS)

    # -------------------------------------------------------------- colour
    def colour(self, rgb, model):
        """Luminance ``(...)`` and chroma ``(..., 2)`` of linear RGB ``(..., 3)`` (kernel ``colour.cl``)."""
        cl = self.cl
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
        f3 = [np.array((*r, 0), dtype=np.float32).view(cl.cltypes.float3)[0] for r in rows]
        neutral = np.array(colour_model.NEUTRAL[model], np.float32).view(cl.cltypes.float2)[0]
        y = np.empty(n, np.float32)
        c = np.empty((n, 2), np.float32)
        yb = cl.Buffer(self.ctx, cl.mem_flags.WRITE_ONLY, max(4, y.nbytes))
        cb = cl.Buffer(self.ctx, cl.mem_flags.WRITE_ONLY, max(4, c.nbytes))
        if n:
            self.k["rgb_to_lum_chroma"](self.queue, (n,), None, self._dev(rgb), yb, cb, np.int32(mid), *f3, neutral)
            cl.enqueue_copy(self.queue, y, yb)
            cl.enqueue_copy(self.queue, c, cb)
        return y.reshape(shape), c.reshape(*shape, 2)
