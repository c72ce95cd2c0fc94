"""Read any supported BTF into a :class:`btfcore.container.BTF`.

=====================  =====================================================
input                  reader
=====================  =====================================================
``*.btfc``             :func:`btfcore.container.open_btf` (memory map)
``*.btf`` (FMF)        :mod:`compressor.readers.fmf` (UBO2014)
a folder of images     :mod:`compressor.readers.ubo2003` (UBO2003, UTIA, ATRIUM)
=====================  =====================================================

The kind is decided by content (magic bytes), not only by extension, so a
renamed file still opens or fails with a clear :class:`BTFFormatError`.
:mod:`compressor.readers.summary` describes any of them for ``mlvq info``.
Formats, naming and error cases: docs/data.md.
"""
from __future__ import annotations

import os

from btfcore.container import MAGIC as BTFC_MAGIC
from btfcore.container import BTF, open_btf, save_btf
from btfcore.errors import BTFFormatError
from btfcore.mlvq_format import MAGIC as MLVQ_MAGIC
from . import fmf, ubo2003



def detect(path) -> str:
    """Kind of BTF source at ``path``: ``"btfc"``, ``"fmf"``, ``"images"`` or ``"mlvq"``.

    Raises
    ------
    FileNotFoundError
        Nothing at ``path``.
    BTFFormatError
        A file whose first bytes match no supported format.
    """
    path = os.fspath(path)
    if os.path.isdir(path):
        return "images"
    with open(path, "rb") as f:
        head = f.read(16)
    if head.startswith(BTFC_MAGIC):
        return "btfc"
    if head.startswith(fmf.SIGNATURE):
        return "fmf"
    if head.startswith(MLVQ_MAGIC):
        return "mlvq"
    raise BTFFormatError(path, "signature",
                         f"{BTFC_MAGIC!r} (.btfc), {fmf.SIGNATURE!r} (UBO2014 .btf), {MLVQ_MAGIC!r} (.mlvq) "
                         "or an image folder",
                         repr(head[:10]))


def read_btf(path, out=None, *, dtype: str = "float32", progress: bool = True) -> BTF:
    """Open or read a BTF of any supported kind.

    Parameters
    ----------
    path : str or os.PathLike
        A ``.btfc`` container, a UBO2014 ``.btf`` (FMF) file, or a folder of
        UBO2003/UTIA/ATRIUM images.
    out : str or os.PathLike, optional
        For FMF files and image folders: stream the measured BTF into this
        ``.btfc`` (atomic) and return it memory-mapped, instead of building it
        in memory.  For a ``.btfc`` input the file is copied there.
    dtype : {"float32", "float16"}
        Value type when the data is decoded (a ``.btfc`` keeps its own).
    progress : bool
        Show a tqdm bar while decoding.

    Returns
    -------
    BTF
        ``kind`` is ``"measured"`` for FMF and image inputs; a ``.btfc`` keeps its kind.

    Raises
    ------
    BTFFormatError
        Malformed input (naming the file, the field, what was expected and found).
    """
    kind = detect(path)
    if kind == "btfc":
        btf = open_btf(path)
        return save_btf(out, btf) if out is not None else btf
    if kind == "fmf":
        return fmf.read_fmf(path, out, dtype=dtype, progress=progress)
    if kind == "images":
        return ubo2003.read_folder(path, out, dtype=dtype, progress=progress)
    raise BTFFormatError(path, "kind", "a BTF (use btfcore.mlvq_format for .mlvq files)", "an .mlvq file")


__all__ = ["read_btf", "detect", "fmf", "ubo2003"]
