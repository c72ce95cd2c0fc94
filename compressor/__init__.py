"""mitsuba-btf compressor: measured BTF -> resampled tensor -> MLVQ codebooks -> .mlvq.

Importing the package wires Dr.Jit's LLVM backend (see :mod:`compressor.llvm`);
nothing here imports OpenCL or Mitsuba, so the file readers stay light.
"""
from . import llvm as _llvm

_llvm.configure()

__version__ = "0.1.0"
