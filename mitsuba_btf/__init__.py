"""mitsuba_btf: the ``btf`` BSDF for Mitsuba 3 (MLVQ-compressed or uncompressed BTFs).

``import mitsuba_btf`` registers the plugin ``btf`` for the current Mitsuba
variant and, through a variant callback, for every variant set later
(Mitsuba's plugin registry is per variant).  See :mod:`mitsuba_btf.bsdf` for
the parameters, and :mod:`mitsuba_btf.scene_render` to render the bundled scenes.
:func:`prepare` hands a scene's pixel footprint to its ``btf`` BSDFs (needed
for mip levels only).
"""
from __future__ import annotations

from btfcore import llvm as _llvm

_llvm.configure()  # Dr.Jit's libLLVM, before mitsuba imports drjit (a no-op after the .pth hook)


import mitsuba as mi  # noqa: E402

from . import bsdf as _bsdf  # noqa: E402
from .bsdf import bsdf_class, memory_source, prepare, register  # noqa: E402

__all__ = ["register", "bsdf_class", "memory_source", "prepare"]


def _on_variant_change(old, new):
    if new is not None:
        _bsdf.register()


mi.detail.add_variant_callback(_on_variant_change)
register()
