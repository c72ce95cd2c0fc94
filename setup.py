"""Packaging hook beside pyproject.toml (which holds everything else): the interpreter-start wiring.

``packaging/mitsuba_btf_llvm.pth`` goes into the environment's site-packages,
where Python runs it at every interpreter start, before any user code: it
points ``DRJIT_LIBLLVM_PATH`` at the ``karellen-llvm-core`` libLLVM
(:mod:`btfcore.llvm`) unless the variable is already set, so Dr.Jit never
loads the system's LLVM 14/15, whatever the user imports first.

It is a data file, installed under the environment's data prefix at the
relative path of site-packages, so a wheel (``pip install .``) and an
editable install (``pip install -e .``, what ``make venv`` does) put it in
the same place.
"""
import os
import sysconfig

from setuptools import setup
from setuptools.dist import Distribution


def site_packages_under_prefix() -> str:
    """site-packages relative to the prefix data files are installed under (``lib/python3.11/site-packages``)."""
    return os.path.relpath(sysconfig.get_path("purelib"), sysconfig.get_path("data"))


class _Distribution(Distribution):
    # setuptools' editable_wheel (up to 84.2 at least) decides whether to install data files by
    # calling ``distribution.has_data()``, a method that does not exist (it is ``has_data_files``),
    # so editable installs silently leave data files out.  Answering it installs them as a wheel would.
    def has_data(self):
        return self.has_data_files()


setup(distclass=_Distribution,
      data_files=[(site_packages_under_prefix(), ["packaging/mitsuba_btf_llvm.pth"])])
