"""The one error type for bad input files, and its message format.

Every reader raises :class:`BTFFormatError` for malformed input, naming the
file, the field, what was expected and what was found.  The CLI prints the
message and exits with status 2, without a traceback.
"""
from __future__ import annotations

import os
import zipfile

#: What ``np.load`` of a damaged ``.npz`` (a checkpoint or a saved band) raises:
#: a truncated zip, a missing member, a short read.  Caught in one place each
#: and turned into a :class:`BTFFormatError` naming the file.
NPZ_READ_ERRORS = (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile)


class BTFFormatError(ValueError):
    """A BTF, container or ``.mlvq`` file is malformed or unsupported.

    Parameters
    ----------
    path : str or os.PathLike
        The file (or folder) that was read.
    field : str
        The part of the file that is wrong (``"magic"``, ``"header.scheme"``, ...).
    expected : str
        What the reader expected there.
    found : str
        What it found instead.
    """

    def __init__(self, path, field: str, expected: str, found: str):
        self.path = os.fspath(path) if path is not None else "<memory>"
        self.field = field
        self.expected = expected
        self.found = found
        super().__init__(f"{self.path}: {field}: expected {expected}, found {found}")

    def __reduce__(self):
        # Rebuilt from its four parts: raised in a worker process (--jobs bands, --scheme best), it must
        # unpickle in the parent, or the pool's result thread dies and the parent waits for ever.
        return (type(self), (self.path, self.field, self.expected, self.found))


class ConfigError(ValueError):
    """A user-facing problem that is not a file format problem (bad option, missing device)."""
