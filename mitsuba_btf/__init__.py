"""mitsuba_btf: the ``btf`` BSDF for Mitsuba 3 (MLVQ-compressed or uncompressed BTFs).

``import mitsuba_btf`` registers the plugin ``btf`` for the current Mitsuba
variant and, through a variant callback, for every variant set later
(Mitsuba's plugin registry is per variant).  See :mod:`mitsuba_btf.bsdf` for
the parameters, and :mod:`mitsuba_btf.render` to render the bundled scenes.
:func:`prepare` hands a scene's pixel footprint to its ``btf`` BSDFs (needed
for mip levels only).
"""
from __future__ import annotations

import compressor  # noqa: F401  (wires Dr.Jit's LLVM backend before drjit is imported)

import mitsuba as mi

from . import bsdf as _bsdf
from .bsdf import bsdf_class, memory_source, prepare, register

__all__ = ["register", "bsdf_class", "memory_source", "prepare"]


def _on_variant_change(old, new):
    if new is not None:
        _bsdf.register()


mi.detail.add_variant_callback(_on_variant_change)
register()
