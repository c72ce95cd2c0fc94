"""Atomic file output: write to a temporary file beside the target, then rename.

An interrupted write (Ctrl-C, SIGTERM, a crash) never leaves a half-written file
under the target name; the temporary file is removed on any exception.
"""
from __future__ import annotations

import contextlib
import os
import tempfile


def _umask() -> int:
    """The process umask, read without changing it where Linux allows (os.umask is not thread-safe)."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except OSError:
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_path(target, suffix: str | None = None):
    """Yield a temporary path in the target's folder; rename it onto ``target`` on success.

    Parameters
    ----------
    target : str or os.PathLike
        Final file name.
    suffix : str, optional
        Suffix for the temporary name (some writers pick a format by extension);
        defaults to the target's own extension.

    Examples
    --------
    >>> with atomic_path("out.png") as tmp:      # doctest: +SKIP
    ...     image.save(tmp)
    """
    target = os.fspath(target)
    folder = os.path.dirname(os.path.abspath(target))
    os.makedirs(folder, exist_ok=True)
    if suffix is None:
        suffix = os.path.splitext(target)[1]
    fd, tmp = tempfile.mkstemp(prefix="." + os.path.basename(target) + ".", suffix=".part" + suffix, dir=folder)
    os.close(fd)
    # mkstemp creates 0600; give the output the mode a plain open() would (0666 minus the umask).
    os.chmod(tmp, 0o666 & ~_umask())
    try:
        yield tmp
        os.replace(tmp, target)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


@contextlib.contextmanager
def atomic_open(target, mode: str = "wb"):
    """Open a temporary file for writing; it replaces ``target`` when the block succeeds."""
    with atomic_path(target) as tmp:
        with open(tmp, mode) as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
