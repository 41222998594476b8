"""``list_request`` (1.5): the regular files of a directory the daemon may read, for a
front end on another machine (whose own file system does not hold the daemon's paths: the
Tk window's Input and Stereo pair lists).

The directory follows the daemon's path rules: an absolute path without ``..``, lexically
inside an allowed directory (:func:`pairs_cl.daemon.paths.check_inside`), reached from
``/`` one component at a time without following any symlink
(:func:`pairs_cl.daemon.paths.open_dir`); it is listed from that descriptor, and an entry
counts only when it is itself a regular file (``lstat``: a symlink in the folder is not
listed).  At most ``max_entries`` directory entries are read (all kinds, before the
pattern): one more is :class:`LimitError`, never a partial list.
"""

from __future__ import annotations

import fnmatch
import os
import stat
from collections.abc import Iterable, Mapping
from pathlib import Path

from .errors import ContentError, LimitError, PathError
from .paths import check_inside, open_dir
from .protocol import short_repr

__all__ = ["MAX_ENTRIES", "check_list_request", "list_reply"]

MAX_ENTRIES = 100_000


def check_list_request(content: Mapping) -> tuple[str, str | None]:
    """``(dir, pattern or None)`` of a ``list_request``, or the error it deserves."""
    unknown = sorted(set(content) - {"dir", "pattern"})
    if unknown:
        raise ContentError(f"list_request takes 'dir' and 'pattern'; got {unknown[:5]}")
    d = content.get("dir")
    if not isinstance(d, str) or not d:
        raise ContentError(f"dir must be a non-empty string; got {short_repr(d)}")
    pattern = content.get("pattern")
    if pattern is not None and (not isinstance(pattern, str) or not pattern
                                or len(pattern) > 1000):
        raise ContentError("pattern must be a non-empty fnmatch string (at most 1000 "
                           f"characters); got {short_repr(pattern)}")
    return d, pattern


def list_reply(d: str, pattern: str | None, roots: Iterable[Path], *,
               max_entries: int = MAX_ENTRIES) -> dict:
    """``{"dir", "files": [{"name", "size", "mtime"}, ...], "skipped"}``, the files sorted by
    name; ``skipped`` counts the regular files whose names are not UTF-8 (left out)."""
    roots = tuple(roots)
    if not roots:
        raise PathError(f"dir {short_repr(d, 300)}: this daemon reads no paths; start it "
                        "with --allow-dir DIR")
    p = check_inside(d, roots, what="dir")
    files = []
    skipped = 0
    try:
        fd = open_dir(p, what="dir")
    except PathError:
        raise PathError(f"dir {short_repr(str(p), 300)} does not exist, is not a directory "
                        "or has a symlink on the way (the daemon follows none)") from None
    try:
        n = 0
        with os.scandir(fd) as it:
            for entry in it:
                n += 1
                if n > max_entries:
                    raise LimitError(f"dir {short_repr(str(p), 300)} holds more than "
                                     f"{max_entries} entries (list_request's limit)")
                if pattern is not None and not fnmatch.fnmatchcase(entry.name, pattern):
                    continue
                try:
                    st = entry.stat(follow_symlinks=False)
                except OSError:
                    continue  # removed meanwhile
                if not stat.S_ISREG(st.st_mode):
                    continue
                try:
                    entry.name.encode("utf-8")
                except UnicodeEncodeError:  # not UTF-8 on disk: no client could name it
                    skipped += 1
                    continue
                files.append({"name": entry.name, "size": int(st.st_size),
                              "mtime": float(st.st_mtime)})
    finally:
        os.close(fd)
    files.sort(key=lambda f: f["name"])
    return {"dir": str(p), "files": files, "skipped": skipped}
