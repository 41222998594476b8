"""Files opened where they are used, not only where they were checked.

A path of a job is checked when the job is submitted (resolved, inside an allowed
directory); the worker uses it later.  Between the two, a directory on the way may have
been swapped for a symlink to somewhere else (a time-of-check to time-of-use race).  So
the worker never opens a job's path by name: it walks it from ``/`` one component at a
time, each opened relative to the directory descriptor held from the step before with
``O_NOFOLLOW`` (:func:`open_dir`, :func:`open_file`).  A path whose components have become
symlinks is refused with :class:`PathError`; what is read is read from the descriptor, and a
result is written into the held directory through ``/proc/self/fd/N`` (:func:`fd_path`),
which names that very directory whatever has been renamed or linked since.

The stored paths are resolved at submit, so a legitimate path has no symlink left to
follow.
"""

from __future__ import annotations

import contextlib
import errno
import os
import stat
from collections.abc import Iterable, Iterator
from pathlib import Path

import numpy as np

from pairs_cl.images import decode_image

from .errors import PathError
from .protocol import short_repr

__all__ = ["open_dir", "open_file", "held_dir", "fd_path", "read_bytes", "read_image_at",
           "check_inside"]

_DIR_FLAGS = os.O_RDONLY | os.O_DIRECTORY | os.O_NOFOLLOW | os.O_CLOEXEC
_FILE_FLAGS = os.O_RDONLY | os.O_NOFOLLOW | os.O_CLOEXEC | getattr(os, "O_NONBLOCK", 0)


def _refuse(path, what: str, exc: OSError, part: str) -> PathError:
    if exc.errno in (errno.ELOOP, errno.ENOTDIR, errno.EMLINK):
        why = f"{part!r} is no longer a directory or file but a symlink (or other file)"
    elif exc.errno == errno.ENOENT:
        why = f"{part!r} no longer exists"
    else:
        why = exc.strerror or str(exc)
    return PathError(f"{what} {short_repr(str(path), 300)} changed since it was checked: "
                     f"{why}; the daemon reads and writes through no symlinks")


def check_inside(path: str | os.PathLike, roots: Iterable[Path], *, what: str) -> Path:
    """``path`` as a Path when it is absolute, without ``..`` and lexically inside one of
    ``roots``; else :class:`PathError`."""
    p = Path(path)
    if not p.is_absolute() or ".." in p.parts:
        raise PathError(f"{what} {short_repr(str(path), 300)} is not an absolute path")
    if not any(p == r or p.is_relative_to(r) for r in roots):
        raise PathError(f"{what} {short_repr(str(path), 300)} is outside the directories "
                        "this daemon may use")
    return p


def open_dir(path: str | os.PathLike, *, what: str = "directory") -> int:
    """A descriptor of the directory ``path``, reached from ``/`` without following any
    symlink; the caller closes it."""
    p = Path(path)
    if not p.is_absolute():
        raise PathError(f"{what} {short_repr(str(path), 300)} is not an absolute path")
    fd = os.open("/", _DIR_FLAGS)
    try:
        for part in p.parts[1:]:
            if part in (".", ".."):
                raise PathError(f"{what} {short_repr(str(path), 300)} holds {part!r}")
            try:
                nfd = os.open(part, _DIR_FLAGS, dir_fd=fd)
            except OSError as exc:
                raise _refuse(path, what, exc, part) from None
            os.close(fd)
            fd = nfd
    except BaseException:
        os.close(fd)
        raise
    return fd


@contextlib.contextmanager
def held_dir(path: str | os.PathLike, *, what: str = "directory") -> Iterator[int]:
    """:func:`open_dir` as a context manager."""
    fd = open_dir(path, what=what)
    try:
        yield fd
    finally:
        os.close(fd)


def open_file(path: str | os.PathLike, *, what: str = "file") -> int:
    """A read-only descriptor of the regular file ``path``, no component a symlink."""
    p = Path(path)
    with held_dir(p.parent, what=what) as dfd:
        try:
            fd = os.open(p.name, _FILE_FLAGS, dir_fd=dfd)
        except OSError as exc:
            raise _refuse(path, what, exc, p.name) from None
    try:
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            raise PathError(f"{what} {short_repr(str(path), 300)} is not a regular file")
        if hasattr(os, "O_NONBLOCK"):
            os.set_blocking(fd, True)
    except BaseException:
        os.close(fd)
        raise
    return fd


def fd_path(fd: int) -> Path:
    """A path naming the open file or directory ``fd`` itself (Linux ``/proc``)."""
    return Path(f"/proc/self/fd/{fd}")


def read_bytes(path: str | os.PathLike, *, what: str = "file") -> bytes:
    """The bytes of the regular file ``path``, opened without following symlinks."""
    fd = open_file(path, what=what)
    with os.fdopen(fd, "rb") as f:
        return f.read()


def read_image_at(path: str | os.PathLike, roots: Iterable[Path] | None, *,
                  what: str = "image") -> np.ndarray:
    """Read an image (as ``pairs_cl.images.read_image``: TIFF, PNG, BMP, JPEG, and ``.npy``)
    from its bytes, read through :func:`open_file` after checking ``path`` against
    ``roots`` (None: no root check)."""
    p = check_inside(path, roots, what=what) if roots is not None else Path(path)
    return decode_image(read_bytes(p, what=what), p.suffix, short_repr(str(p), 300))
