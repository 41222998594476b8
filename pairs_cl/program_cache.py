"""Device binaries of the package's OpenCL programs, kept between processes (on by default).

Building a program from source costs PoCL 40-190 ms per program even when its own
kernel cache (``POCL_CACHE_DIR``) holds the result (it still runs the compiler's front
end on the source); creating the same program from the binary it gave back: 2-50 ms.
A fresh ``fast`` pair builds 7 programs, an ``accurate`` one 11, so
:class:`~pairs_cl.runtime.Runtime` keeps each program's binary here and builds from it
next time.  Measured on PoCL (2 busy cores, 1 MPx, session 5): the builds of a fresh
``fast`` pair 0.50-0.66 s from source, 0.1-0.2 s from the binaries; results bit-identical
(``tests/test_startup.py``).

Safety:

* **the key** is everything the binary depends on: the source (with the shared header),
  the build options, the platform's and the device's names and versions (PoCL's names
  its LLVM and the CPU it compiles for), the driver version, pyopencl's version and the
  environment that changes a build (``PYOPENCL_BUILD_OPTIONS``, ``POCL_*`` but the
  cache folder).  Anything else is a new key, never a stale binary;
* **a file** holds a magic, the SHA-256 of the binary and the binary: a truncated,
  corrupt or foreign file is seen before the driver gets it, and (like a binary the
  driver refuses) rebuilt from source and replaced, never an error.  Files are written
  atomically (:func:`pairs_cl.fileio.atomic_write_bytes`), so concurrent processes never
  read a half-written one; a folder that cannot be written is no error either;
* **the fill cost**: asking PoCL for a program's binary compiles every kernel of it,
  even those PoCL's cache lacks because they never ran (session 4 measured a new image
  size, whose ``-D`` defines make new programs: ``fast`` 0.48 s without the cache, 1.47 s
  filling it).  So a key's first build from source only leaves a marker (``KEY.seen``);
  its binary is asked for at the second (by then PoCL's cache holds what ran, and asking
  costs ~1 ms), and used from the third on.  A one-off image size costs nothing extra;
* **the size**: past :data:`MAX_BYTES` of binaries the least recently used go, and
  markers older than :data:`MARKER_DAYS` (a size processed once) with them.

``PAIRS_CL_PROGRAM_CACHE``: unset or ``on``, ``~/.cache/pairs-cl/programs``; a folder;
``off`` to build from source always.
"""

from __future__ import annotations

import hashlib
import os
import time
from pathlib import Path

__all__ = ["ProgramCache", "default_program_cache", "compiler_identity", "MAX_BYTES"]

_ENV = "PAIRS_CL_PROGRAM_CACHE"
_MAGIC = b"pairs-cl program binary 1\n"
_DIGEST = 32  # bytes of SHA-256
#: the binaries kept at most (bytes); past it the least recently used are removed
MAX_BYTES = 256 * 2**20
#: a key's first-build marker goes when no second build came within this many days
MARKER_DAYS = 30


def compiler_identity(device) -> str:
    """What identifies the compiler of ``device``'s programs (one string, made once per
    runtime): platform, device, driver, pyopencl and the build environment."""
    import pyopencl as cl

    env = sorted((k, v) for k, v in os.environ.items()
                 if (k.startswith("POCL_") and k != "POCL_CACHE_DIR")
                 or k == "PYOPENCL_BUILD_OPTIONS")
    parts = (device.platform.name, device.platform.version, device.name, device.version,
             device.driver_version, cl.VERSION_TEXT, repr(env))
    return "\0\1".join(parts)


class ProgramCache:
    """Binaries of built programs under ``directory``, one file per key."""

    def __init__(self, directory: str | os.PathLike, max_bytes: int = MAX_BYTES):
        self.directory = Path(directory)
        self.max_bytes = int(max_bytes)

    @staticmethod
    def key(source: str, options, compiler: str) -> str:
        """The hex key of one program: its source and options, and the compiler
        (:func:`compiler_identity`)."""
        h = hashlib.sha256()
        for part in (source, "\0".join(options), compiler):
            h.update(part.encode("utf-8", "surrogatepass"))
            h.update(b"\0\1")
        return h.hexdigest()

    def _path(self, key: str) -> Path:
        return self.directory / f"{key}.bin"

    def load(self, key: str) -> bytes | None:
        """The binary kept under ``key``; None when there is none or the file is not
        one this cache wrote whole (truncated, corrupt, foreign)."""
        path = self._path(key)
        try:
            data = path.read_bytes()
        except OSError:
            return None
        head = len(_MAGIC) + _DIGEST
        binary = data[head:]
        if (len(data) <= head or not data.startswith(_MAGIC)
                or hashlib.sha256(binary).digest() != data[len(_MAGIC):head]):
            return None
        try:
            os.utime(path)  # the least recently used go first
        except OSError:
            pass
        return binary

    def wanted(self, key: str) -> bool:
        """Whether to ask the driver for ``key``'s binary after a build from source: at
        its second build (a marker records the first), or when a file was there but could
        not be used."""
        if self._path(key).exists():
            return True
        marker = self.directory / f"{key}.seen"
        if marker.exists():
            return True
        try:
            self.directory.mkdir(parents=True, exist_ok=True)
            marker.touch()
        except OSError:
            pass
        return False

    def store(self, key: str, binary: bytes) -> None:
        """Keep ``binary`` under ``key``; a folder that cannot be written is no error
        (the program is then built from source next time)."""
        from .fileio import atomic_write_bytes

        if not binary:
            return
        data = _MAGIC + hashlib.sha256(binary).digest() + binary
        try:
            self.directory.mkdir(parents=True, exist_ok=True)
            atomic_write_bytes(self._path(key), data)
            (self.directory / f"{key}.seen").unlink(missing_ok=True)
        except OSError:
            return
        self._prune()

    def _prune(self) -> None:
        """Remove the least recently used binaries past :attr:`max_bytes`, the markers of
        keys not built again within :data:`MARKER_DAYS`, and the temporary files of writes
        a killed process left behind (older than an hour: another process may be
        writing one now)."""
        from .fileio import remove_partials

        hour_ago = time.time() - 3600
        try:
            remove_partials(self.directory, keep=lambda q: q.stat().st_mtime > hour_ago)
        except OSError:
            pass
        try:
            files = [(st.st_mtime, st.st_size, p) for p in self.directory.glob("*.bin")
                     for st in (p.stat(),)]
            old = time.time() - MARKER_DAYS * 86400
            for marker in self.directory.glob("*.seen"):
                if marker.stat().st_mtime < old:
                    marker.unlink(missing_ok=True)
        except OSError:
            return
        total = sum(size for _, size, _ in files)
        for _, size, path in sorted(files):
            if total <= self.max_bytes:
                break
            try:
                path.unlink()
            except OSError:
                continue
            total -= size


def default_program_cache() -> ProgramCache | None:
    """The cache ``PAIRS_CL_PROGRAM_CACHE`` names: unset or ``on``,
    ``~/.cache/pairs-cl/programs``; a folder; None (no cache) for ``off``."""
    spec = (os.environ.get(_ENV) or "").strip()
    if spec.lower() in ("off", "0", "no", "false"):
        return None
    if spec.lower() in ("", "on", "1", "yes", "true"):
        return ProgramCache(Path.home() / ".cache" / "pairs-cl" / "programs")
    return ProgramCache(Path(spec).expanduser())
