"""Writing files so that a crash never leaves a half-written one under the final name.

One helper for every atomic write of the package (results, job state, connection files,
calibrations, exports): the data go to a hidden temporary file in the same directory,
named ``.{name}.{8 hex}.part``, which is flushed to disk and renamed over the target with
``os.replace``. A process killed mid-write leaves at most such a ``.part`` file, which
:func:`remove_partials` recognises and removes (the daemon does on restart).
"""

from __future__ import annotations

import contextlib
import os
import re
import uuid
from collections.abc import Callable, Iterator
from pathlib import Path

__all__ = ["atomic_path", "atomic_write_bytes", "atomic_write_text", "is_partial",
           "remove_partials", "PARTIAL_SUFFIX"]

#: the suffix of every temporary file written by :func:`atomic_path`
PARTIAL_SUFFIX = ".part"

_PARTIAL = re.compile(r"^\..+\.[0-9a-f]{8}\.part$")


def _temporary_name(path: Path) -> Path:
    return path.with_name(f".{path.name}.{uuid.uuid4().hex[:8]}{PARTIAL_SUFFIX}")


def _fsync_file(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _fsync_directory(directory: Path) -> None:
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:  # a directory that can't be opened for reading: nothing to sync
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, *, mode: int | None = None) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on a clean exit the file written there is
    flushed and renamed over ``path``, on an exception it is removed.

    ``mode`` (e.g. ``0o600``) is applied to the file before the rename.

    >>> with atomic_path("out.nc") as tmp:       # doctest: +SKIP
    ...     ds.to_netcdf(tmp, engine="h5netcdf")
    """
    path = Path(path)
    tmp = _temporary_name(path)
    try:
        yield tmp
        if mode is not None:
            os.chmod(tmp, mode)
        _fsync_file(tmp)
        os.replace(tmp, path)
        _fsync_directory(path.parent)
    finally:
        tmp.unlink(missing_ok=True)


def _write(path: str | os.PathLike, data: bytes, mode: int | None) -> Path:
    path = Path(path)
    with atomic_path(path, mode=mode) as tmp:
        flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL
        fd = os.open(tmp, flags, 0o600 if mode is None else mode)
        with os.fdopen(fd, "wb") as f:
            f.write(data)
    return path


def atomic_write_bytes(path: str | os.PathLike, data: bytes, *, mode: int | None = None) -> Path:
    """Write ``data`` to ``path`` atomically (see :func:`atomic_path`)."""
    return _write(path, data, mode)


def atomic_write_text(path: str | os.PathLike, text: str, *, mode: int | None = None) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically (see :func:`atomic_path`)."""
    return _write(path, text.encode("utf-8"), mode)


def is_partial(name: str | os.PathLike) -> bool:
    """Whether a file name is one of :func:`atomic_path`'s temporary files."""
    return bool(_PARTIAL.match(Path(name).name))


def remove_partials(directory: str | os.PathLike,
                    keep: Callable[[Path], bool] | None = None) -> list[Path]:
    """Remove the temporary files that interrupted atomic writes left in ``directory``
    (not recursive); returns the paths removed. ``keep(path)`` may spare some."""
    removed = []
    try:
        entries = list(os.scandir(directory))
    except FileNotFoundError:
        return removed
    for entry in entries:
        if entry.is_file(follow_symlinks=False) and is_partial(entry.name):
            p = Path(entry.path)
            if keep is not None and keep(p):
                continue
            p.unlink(missing_ok=True)
            removed.append(p)
    return removed
