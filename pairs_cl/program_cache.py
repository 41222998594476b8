"""Device binaries of the package's OpenCL programs, kept between processes.

Building a program from source costs PoCL 40-130 ms per program even when its own
kernel cache (``POCL_CACHE_DIR``) holds the result (presumably it still preprocesses and
hashes the source); creating the same program from the binary it gave back: 15-25 ms.
A fresh ``accurate`` pair builds 11 programs, so :class:`~pairs_cl.runtime.Runtime`
keeps each program's binary here, keyed by everything the binary depends on (source,
options, platform, device and driver versions, pyopencl's version), and builds from
it next time; a binary that is missing, unreadable or refused is rebuilt from source
and replaced.

**Opt-in** (session 4): ``PAIRS_CL_PROGRAM_CACHE`` names the folder (``on``:
``~/.cache/pairs-cl/programs``); unset or ``off``, programs are built from source as
before.  Measured on PoCL (2 busy cores, 1 MPx): the first ``accurate`` pair of a fresh
process 1.50 -> 0.95-1.14 s, ``fast`` 0.46 -> 0.19 s, results bit-identical.  But the
process that fills the cache pays for asking PoCL for the binaries (it compiles every
kernel of the program into them, apparently): ``fast`` at a new image size (800 px, and
the size is one of the defines, so each new size is new programs) 0.48 s for the first
pair without the cache, 1.47 s filling it, 0.17 s from it; once 8 s for ``accurate``.
Hence not the default: it pays where one image size is processed in many processes.
Files are written atomically (:func:`pairs_cl.fileio.atomic_write_bytes`), so
concurrent processes never read a half-written binary.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

__all__ = ["ProgramCache", "default_program_cache"]

_ENV = "PAIRS_CL_PROGRAM_CACHE"


class ProgramCache:
    """Binaries of built programs under ``directory``, one file per key."""

    def __init__(self, directory: str | os.PathLike):
        self.directory = Path(directory)

    @staticmethod
    def key(source: str, options, device) -> str:
        """The hex key of one program: the source, the options and what identifies the
        compiler (platform, device, driver, pyopencl)."""
        import pyopencl as cl

        h = hashlib.sha256()
        for part in (source, "\0".join(options), device.platform.name,
                     device.platform.version, device.name, device.version,
                     device.driver_version, cl.VERSION_TEXT):
            h.update(part.encode("utf-8", "surrogatepass"))
            h.update(b"\0\1")
        return h.hexdigest()

    def _path(self, key: str) -> Path:
        return self.directory / f"{key}.bin"

    def load(self, key: str) -> bytes | None:
        try:
            data = self._path(key).read_bytes()
        except OSError:
            return None
        return data or None

    def store(self, key: str, binary: bytes) -> None:
        """Keep ``binary`` under ``key``; a folder that cannot be written is no error
        (the program is then built from source next time)."""
        from .fileio import atomic_write_bytes

        if not binary:
            return
        try:
            self.directory.mkdir(parents=True, exist_ok=True)
            atomic_write_bytes(self._path(key), binary)
        except OSError:
            pass


def default_program_cache() -> ProgramCache | None:
    """The cache ``PAIRS_CL_PROGRAM_CACHE`` names: a folder, or ``on`` for
    ``~/.cache/pairs-cl/programs``; None (no cache) when it is unset or ``off``."""
    spec = (os.environ.get(_ENV) or "").strip()
    if spec.lower() in ("", "off", "0", "no", "false"):
        return None
    if spec.lower() in ("on", "1", "yes", "true"):
        return ProgramCache(Path.home() / ".cache" / "pairs-cl" / "programs")
    return ProgramCache(Path(spec).expanduser())
