"""OpenCL device selection: one place that picks the device every kernel runs on.

``MLVQ_OPENCL_DEVICE`` chooses: ``cpu`` or ``gpu`` (a device type), or a
case-insensitive substring of the platform or device name (``pocl``,
``nvidia``).  By default a GPU is preferred where one exists, else the CPU
(PoCL from ``pocl-binary-distribution`` here).
"""
from __future__ import annotations

import functools
import os
import warnings

from btfcore.errors import ConfigError

ENV_VAR = "MLVQ_OPENCL_DEVICE"


class OpenCLWarning(UserWarning):
    """OpenCL could not be queried (no ICD loader, a broken platform): said once, with the driver's error."""


def list_devices():
    """All OpenCL devices as ``(platform, device)`` pairs.

    A platform list or a platform's devices that OpenCL cannot give (no ICD
    loader, a broken driver) leave those devices out, with an
    :class:`OpenCLWarning` naming the driver's error.
    """
    try:
        import pyopencl as cl
    except ImportError as e:  # pragma: no cover - pyopencl is a hard dependency
        raise ConfigError(f"pyopencl is not installed ({e}); run `make test` to build the environment") from None
    out = []
    try:
        platforms = cl.get_platforms()
    except cl.Error as e:
        warnings.warn(f"OpenCL lists no platform ({e}); no OpenCL device is used", OpenCLWarning, stacklevel=2)
        return out
    for p in platforms:
        try:
            out.extend((p, d) for d in p.get_devices())
        except cl.Error as e:
            warnings.warn(f"OpenCL platform {p.name.strip()!r} lists no device ({e}); it is skipped",
                          OpenCLWarning, stacklevel=2)
    return out


def describe(device) -> str:
    """Short human name: ``"<device> on <platform>"``."""
    return f"{device.name.strip()} on {device.platform.name.strip()}"


def select_devices(spec: str | None = None):
    """Devices matching ``spec`` (or ``$MLVQ_OPENCL_DEVICE``), best first.

    Raises
    ------
    ConfigError
        No OpenCL device at all, or none matching the request; the message
        lists what exists and how to get PoCL.
    """
    import pyopencl as cl

    spec = (spec if spec is not None else os.environ.get(ENV_VAR, "")).strip().lower()
    devs = list_devices()
    if not devs:
        raise ConfigError(
            "no OpenCL device found: install `pocl-binary-distribution` (a CPU device from pip, "
            "part of this project's environment: run `make test`) or a GPU vendor driver")
    if spec in ("cpu", "gpu"):
        want = cl.device_type.CPU if spec == "cpu" else cl.device_type.GPU
        hits = [d for _, d in devs if d.type & want]
    elif spec:
        hits = [d for p, d in devs if spec in p.name.lower() or spec in d.name.lower()]
    else:
        hits = sorted((d for _, d in devs), key=lambda d: 0 if d.type & cl.device_type.GPU else 1)
    if not hits:
        names = "; ".join(describe(d) for _, d in devs)
        raise ConfigError(f"{ENV_VAR}={spec!r} matches no OpenCL device; available: {names}")
    return hits


@functools.lru_cache(maxsize=None)
def _context_for(spec: str):
    import pyopencl as cl

    dev = select_devices(spec)[0]
    ctx = cl.Context([dev])
    return ctx, cl.CommandQueue(ctx)


def get_context(spec: str | None = None):
    """A cached ``(context, queue)`` on the selected device."""
    spec = spec if spec is not None else os.environ.get(ENV_VAR, "")
    return _context_for(spec.strip().lower())
