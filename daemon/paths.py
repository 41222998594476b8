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

from .errors import LimitError, PathError
from .protocol import short_repr

__all__ = ["open_dir", "open_file", "held_dir", "fd_path", "said_of", "read_bytes", "read_image_at",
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


def said_of(message: str, fd: int, path) -> str:
    """``message`` (a reader's error about the file opened as ``fd``) with the
    ``/proc/self/fd/N`` name it was read through said as ``path``, the client's name."""
    return message.replace(str(fd_path(fd)), str(path))


def read_bytes(path: str | os.PathLike, *, what: str = "file",
               max_bytes: int | None = None) -> bytes:
    """The bytes of the regular file ``path``, opened without following symlinks; with
    ``max_bytes``, a file larger than that is :class:`LimitError` before it is read."""
    fd = open_file(path, what=what)
    with os.fdopen(fd, "rb") as f:
        if max_bytes is not None:
            size = os.fstat(f.fileno()).st_size
            if size > max_bytes:
                raise LimitError(f"{what} {short_repr(str(path), 300)} is {size} bytes, over "
                                 f"the limit of {max_bytes} (max_array_bytes)")
            return f.read(max_bytes + 1)
        return f.read()


def decoded_nbytes(data: bytes, suffix: str) -> int | None:
    """The bytes the image file ``data`` of type ``suffix`` decodes to, from its header
    (TIFF: every page of its first series; ``.npy``; other formats through imageio's
    properties), or None where the header cannot tell (the decoder then says why)."""
    import io

    suffix = suffix.lower()
    try:
        if suffix in (".tif", ".tiff"):
            import tifffile

            with tifffile.TiffFile(io.BytesIO(data)) as tf:
                series = tf.series[0]
                return int(np.prod(series.shape, dtype=np.int64)) * series.dtype.itemsize
        if suffix == ".npy":
            f = io.BytesIO(data)
            fmt = np.lib.format
            read_header = (fmt.read_array_header_1_0 if fmt.read_magic(f) == (1, 0)
                           else fmt.read_array_header_2_0)
            shape, _, dtype = read_header(f)
            return int(np.prod(shape, dtype=np.int64)) * dtype.itemsize
        import imageio.v3 as iio

        props = iio.improps(data, extension=suffix)
        return int(np.prod(props.shape, dtype=np.int64)) * np.dtype(props.dtype).itemsize
    except Exception:  # noqa: BLE001 - not decodable: decode_image gives the message
        return None


def read_image_at(path: str | os.PathLike, roots: Iterable[Path] | None, *,
                  what: str = "image", max_bytes: int | None = None) -> np.ndarray:
    """Read an image (as ``pairs_cl.images.read_image``: TIFF, PNG, BMP, JPEG, and ``.npy``)
    from its bytes, read through :func:`open_file` after checking ``path`` against
    ``roots`` (None: no root check).  With ``max_bytes``, a file or a decoded image larger
    than that (told by the file's header, before decoding) is :class:`LimitError`."""
    p = check_inside(path, roots, what=what) if roots is not None else Path(path)
    data = read_bytes(p, what=what, max_bytes=max_bytes)
    if max_bytes is not None:
        check_decoded_size(data, p.suffix, max_bytes, f"{what} {short_repr(str(p), 300)}")
    return decode_image(data, p.suffix, short_repr(str(p), 300))


def check_decoded_size(data: bytes, suffix: str, max_bytes: int, what: str) -> None:
    """:class:`LimitError` when the image file ``data`` decodes to more than ``max_bytes``
    (:func:`decoded_nbytes`)."""
    n = decoded_nbytes(data, suffix)
    if n is not None and n > max_bytes:
        raise LimitError(f"{what} decodes to {n} bytes, over the limit of {max_bytes} "
                         "(max_array_bytes)")
