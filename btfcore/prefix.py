"""The 16-byte prefix that opens both of the project's file formats.

``.btfc`` (:mod:`btfcore.container`) and ``.mlvq``
(:mod:`btfcore.mlvq_format`) start the same way, little-endian::

    offset 0   char[4]  magic
           4   u16      version
           6   u16      reserved (0)
           8   u32      header length in bytes (n)
          12   u32      CRC-32 of the header bytes
          16   n bytes  UTF-8 JSON header

What follows the header, and how the version and header are judged, is each
format's own business; this module only reads and writes the prefix and the
raw header bytes, checking what can be checked before any of them is trusted.
"""
from __future__ import annotations

import struct
import zlib

from .errors import BTFFormatError

PREFIX = struct.Struct("<4sHHII")


def pack_prefix(magic: bytes, version: int, header: bytes) -> bytes:
    """The prefix for ``header`` (raw JSON bytes), with its CRC-32."""
    return PREFIX.pack(magic, version, 0, len(header), zlib.crc32(header))


def read_prefix(f, path, magic: bytes, max_header: int, size: int):
    """Read the prefix and the raw header from the open binary file ``f``.

    Parameters
    ----------
    f : binary file positioned at 0
    path : str
        Named in errors.
    magic : bytes
        Expected magic.
    max_header : int
        Largest header accepted, so that a corrupt length cannot make us
        allocate gigabytes.
    size : int
        File size in bytes; the header must fit in it.

    Returns
    -------
    version, reserved, header, crc : int, int, bytes, int
        ``header`` is the raw header, ``crc`` the checksum stored for it
        (not yet compared).  The file is left positioned after the header.

    Raises
    ------
    BTFFormatError
        Truncated prefix, wrong magic, or a header length beyond the file
        or ``max_header``.
    """
    prefix = f.read(PREFIX.size)
    if len(prefix) < PREFIX.size:
        raise BTFFormatError(path, "file size", f"at least {PREFIX.size} bytes", f"{len(prefix)} bytes")
    found, version, reserved, hlen, crc = PREFIX.unpack(prefix)
    if found != magic:
        raise BTFFormatError(path, "magic", repr(magic), repr(found))
    limit = min(max_header, size - PREFIX.size)
    if hlen > limit:
        raise BTFFormatError(path, "header length", f"at most {limit} bytes", f"{hlen} bytes")
    header = f.read(hlen)
    return version, reserved, header, crc
