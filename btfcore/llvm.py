"""Point Dr.Jit's LLVM backend at the libLLVM shipped by ``karellen-llvm-core``.

Dr.Jit loads libLLVM lazily, the first time an LLVM variant is used, from the
path in ``DRJIT_LIBLLVM_PATH``.  The system LLVM on Debian (14/15) makes Dr.Jit
1.5 abort ("Cannot select fminimum").  :func:`configure` sets the variable to
the pip-installed library.  Importing this module does nothing; it is called

* at interpreter start by the installed ``mitsuba_btf_llvm.pth``
  (``packaging/``, put into site-packages by ``setup.py`` for wheel and
  editable installs alike), so any import order works,
  ``import mitsuba; mi.set_variant("llvm_ad_rgb")`` first included;
* again by every module of the project that imports Mitsuba
  (:mod:`mitsuba_btf`, :mod:`compressor.synth.capture`, the scripts), a no-op
  after the hook, for a checkout used without installing it (``PYTHONPATH``).

A path the user has already set wins (the ``.pth`` does nothing then).
"""
from __future__ import annotations

import glob
import os
import sys

ENV_VAR = "DRJIT_LIBLLVM_PATH"


def find_libllvm() -> str | None:
    """Return the path of the ``karellen-llvm-core`` libLLVM, or ``None``.

    The wheel installs ``libLLVM.so.<major>.<minor>`` into ``<prefix>/lib``;
    we look in the prefixes of the running interpreter.
    """
    prefixes = {sys.prefix, sys.base_prefix, os.path.dirname(os.path.dirname(sys.executable))}
    for prefix in prefixes:
        hits = sorted(glob.glob(os.path.join(prefix, "lib", "libLLVM.so.*")))
        hits += sorted(glob.glob(os.path.join(prefix, "lib", "libLLVM-*.so")))
        if hits:
            return hits[-1]
    return None


def configure() -> str | None:
    """Set ``DRJIT_LIBLLVM_PATH`` unless the user already did; return the path in use."""
    current = os.environ.get(ENV_VAR)
    if current:
        return current
    path = find_libllvm()
    if path is not None:
        os.environ[ENV_VAR] = path
    return path
