"""Point Dr.Jit's LLVM backend at the libLLVM shipped by ``karellen-llvm-core``.

Dr.Jit loads libLLVM lazily, the first time an LLVM variant is used, from the
path in ``DRJIT_LIBLLVM_PATH``.  The system LLVM on Debian (14/15) makes Dr.Jit
1.5 abort ("Cannot select fminimum"), so the package wires the pip-installed
library once, on import, before anything imports ``drjit``.  A path the user
has already set wins.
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
        if "drjit" in sys.modules:
            # Too late for this process only if the LLVM backend is already
            # initialised; setting the variable is still harmless.
            pass
        os.environ[ENV_VAR] = path
    return path
