"""Shared fixtures: every OpenCL test runs on every device, every plugin test on every variant.

* ``cl_ctx`` (PyOpenCL's habit): one ``(context, queue)`` per available OpenCL
  device; ``MLVQ_OPENCL_DEVICE`` narrows the set (see :mod:`compressor.opencl_device`).
* ``variant``: ``scalar_rgb`` and ``llvm_ad_rgb``, plus ``cuda_ad_rgb`` where a
  CUDA device exists; ``MLVQ_TEST_VARIANTS`` (comma-separated) narrows it.
  Dr.Jit's state is flushed between tests.
"""
from __future__ import annotations

import os

import pytest

from btfcore.llvm import configure as _wire_llvm  # noqa: E402
_wire_llvm()  # Dr.Jit's libLLVM before anything imports drjit


def _cl_devices():
    from compressor import opencl_device

    try:
        return opencl_device.select_devices() if os.environ.get(opencl_device.ENV_VAR) else [d for _, d in opencl_device.list_devices()]
    except Exception:
        return []


def _variants():
    wanted = os.environ.get("MLVQ_TEST_VARIANTS")
    if wanted:
        return [v.strip() for v in wanted.split(",") if v.strip()]
    out = ["scalar_rgb", "llvm_ad_rgb"]
    try:
        import mitsuba as mi

        if "cuda_ad_rgb" in mi.variants():
            import drjit as dr

            if dr.has_backend(dr.JitBackend.CUDA):
                out.append("cuda_ad_rgb")
    except Exception:
        pass
    return out


_DEVICES = _cl_devices()


@pytest.fixture(params=_DEVICES or [None], ids=[d.name.strip()[:30] for d in _DEVICES] or ["no-opencl"])
def cl_ctx(request):
    """``(context, queue)`` on one OpenCL device."""
    import pyopencl as cl

    if request.param is None:
        pytest.fail("no OpenCL device: the environment should provide PoCL (pocl-binary-distribution)")
    ctx = cl.Context([request.param])
    return ctx, cl.CommandQueue(ctx)


@pytest.fixture(params=_variants())
def variant(request):
    """Set a Mitsuba variant for the test and flush Dr.Jit's state afterwards."""
    import drjit as dr
    import mitsuba as mi

    mi.set_variant(request.param)
    yield request.param
    dr.flush_malloc_cache()
