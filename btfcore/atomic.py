"""Atomic file output: write to a temporary file beside the target, then rename.

An interrupted write (Ctrl-C, SIGTERM, a crash) never leaves a half-written file
under the target name; the temporary file is removed on any exception.

A process killed outright (SIGKILL, the kernel's out-of-memory killer) runs no
handler, so its temporary file stays: at 256 x 256 texels one is a 5 GB
material.  The temporary name therefore carries the writer's host and process
id (``.<target>.<host>-<pid>.<random>.part<ext>``), and :func:`sweep` removes
those whose process is gone: every atomic write first sweeps what a killed
writer of the same target left, and ``mlvq evaluate`` sweeps its cache and
output folders when it starts.  A live writer's file is never touched, even
one of another process writing into the same folder.

A disk that fills during a write raises :class:`DiskFullError`, which names the
target (numpy and PIL report ENOSPC without a file name); ``mlvq`` prints it as
one line and exits with status 2.
"""
from __future__ import annotations

import contextlib
import errno
import glob
import os
import re
import shutil
import socket
import tempfile
from pathlib import Path

#: errno values that mean the disk (or the user's quota) is full.
_FULL = (errno.ENOSPC, errno.EDQUOT)


class DiskFullError(OSError):
    """The disk (or the quota) filled while writing ``filename``; its temporary was removed and nothing
    was renamed.  ``errno`` is the one the write met: ENOSPC or EDQUOT."""

    def __init__(self, target: str, err: int = errno.ENOSPC):
        what = "no space left on device" if err == errno.ENOSPC else "disk quota exceeded"
        super().__init__(err, f"{what}; nothing was written under this name (free some space and run the "
                         "command again: an evaluation resumes from its cache)", target)


#: A temporary name made by :func:`temp_prefix` and ``mkstemp``/``mkdtemp`` with a ``.part`` suffix.
_PART = re.compile(r"^\.(?P<target>.+)\.(?P<host>[A-Za-z0-9_-]+)-(?P<pid>\d+)\.[A-Za-z0-9_]+\.part")


def _host() -> str:
    return re.sub(r"[^A-Za-z0-9_-]", "_", socket.gethostname().split(".")[0]) or "host"


def temp_prefix(target) -> str:
    """The prefix of a temporary name for ``target``: hidden, and naming the writer (host and pid)."""
    return f".{os.path.basename(os.fspath(target))}.{_host()}-{os.getpid()}."


def make_temp(folder, target, suffix: str = ".part", directory: bool = False) -> str:
    """A new temporary file (or folder) in ``folder`` for writing ``target``, named by :func:`temp_prefix`;
    first :func:`sweep` what a killed writer of the same target left there.  The caller removes it."""
    sweep(folder, target)
    if directory:
        return tempfile.mkdtemp(prefix=temp_prefix(target), suffix=suffix, dir=folder)
    fd, tmp = tempfile.mkstemp(prefix=temp_prefix(target), suffix=suffix, dir=folder)
    os.close(fd)
    return tmp


def terminate_as_interrupt(signum, frame):
    """SIGTERM handler: unwind like Ctrl-C, so ``finally`` blocks run and atomic writers delete their files."""
    raise KeyboardInterrupt


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's live process
        return True
    return True


def stale(folder, target=None) -> list[Path]:
    """Temporary files and folders in ``folder`` left by writers on this host whose process is gone
    (only those of ``target``, a file name, when given)."""
    folder = Path(folder)
    if not folder.is_dir():
        return []
    name = None if target is None else os.path.basename(os.fspath(target))
    pattern = "." + (glob.escape(name) + "." if name is not None else "") + "*.part*"
    out = []
    for p in folder.glob(pattern):
        m = _PART.match(p.name)
        if m and m["host"] == _host() and int(m["pid"]) != os.getpid() and not _alive(int(m["pid"])):
            if name is None or m["target"] == name:
                out.append(p)
    return sorted(out)


def sweep(folder, target=None) -> tuple[int, int]:
    """Remove :func:`stale` entries of ``folder`` (of ``target`` only, when given); returns ``(count, bytes)``."""
    n = size = 0
    for p in stale(folder, target):
        with contextlib.suppress(FileNotFoundError):
            if p.is_dir() and not p.is_symlink():
                size += sum(f.stat().st_size for f in p.rglob("*") if f.is_file())
                shutil.rmtree(p)
            else:
                size += p.stat().st_size
                p.unlink()
            n += 1
    return n, size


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
    tmp = make_temp(folder, target, ".part" + suffix)
    # mkstemp creates 0600; give the output the mode a plain open() would (0666 minus the umask).
    os.chmod(tmp, 0o666 & ~_umask())
    try:
        yield tmp
        os.replace(tmp, target)
    except BaseException as e:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        if isinstance(e, OSError) and e.errno in _FULL and not isinstance(e, DiskFullError):
            # numpy, PIL and Mitsuba report a full disk without the file's name: name the target
            raise DiskFullError(target, e.errno) from e
        raise


@contextlib.contextmanager
def atomic_open(target, mode: str = "wb"):
    """Open a temporary file for writing; it replaces ``target`` when the block succeeds."""
    with atomic_path(target) as tmp:
        with open(tmp, mode) as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
