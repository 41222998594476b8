"""The one place where pairs-cl meets OpenCL: context, queue and program builds.

A :class:`Runtime` owns an OpenCL context and an in-order command queue on one
device, and builds programs from the ``.cl`` sources shipped in
``pairs_cl.kernels`` (read through :mod:`importlib.resources`), memoised per
runtime by (source name, defines).  A build failure raises
:class:`KernelBuildError` carrying the compiler's log.

Device choice: the environment variable ``PAIRS_CL_DEVICE`` selects the device,
either as ``PLATFORM:DEVICE`` indices (``0:0``) or as a case-insensitive
substring of the platform or device name (``pocl``, ``nvidia``, ``gpu``).
Without it the first CPU device of the PoCL platform is used (the
``pocl-binary-distribution`` wheel provides it), else the first device found.

PoCL compiles each kernel at its first launch for each work-group size and
keeps the result under ``POCL_CACHE_DIR``; if that variable is unset we point
it at ``~/.cache/pairs-cl/pocl`` so that the cache survives between processes.
"""

from __future__ import annotations

import functools
import importlib.resources
import os
import threading
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import DeviceError, DeviceMemoryError, KernelBuildError, NoDeviceError
from .program_cache import default_program_cache

__all__ = ["Runtime", "KernelBuildError", "DeviceNotFoundError", "kernel_source",
           "translate_device_error"]

_HEADER = "common.clh"


#: the name :class:`~pairs_cl.errors.NoDeviceError` had here before
DeviceNotFoundError = NoDeviceError


def _build_error(name: str, defines: Mapping[str, object], device: str, log: str):
    """A KernelBuildError of one readable line; the whole compiler output in ``.log``."""
    first = next((ln.strip() for ln in log.splitlines() if "error" in ln.lower()), "")
    exc = KernelBuildError(
        f"OpenCL program {name!r} failed to build on {device} (defines "
        f"{dict(defines)}){': ' + first if first else ''}; the compiler's log is in the "
        f"exception's .log (run with -v to see it)")
    exc.name, exc.defines, exc.log = name, dict(defines), log
    return exc


def _memory_error(nbytes: int, device: str, reason) -> DeviceMemoryError:
    return DeviceMemoryError(
        f"the OpenCL device {device} cannot hold a buffer of {nbytes / 2**20:.0f} MiB "
        f"({reason}); process smaller images (a region of interest), larger grid "
        f"steps or fewer windows per pass, or choose a device with more memory "
        f"(PAIRS_CL_DEVICE)")


@functools.lru_cache(maxsize=64)
def kernel_source(name: str) -> str:
    """Return the text of kernel source ``name`` (e.g. ``"correlate.cl"``); read once
    per process (each program's key for the binary cache needs its source)."""
    root = importlib.resources.files("pairs_cl.kernels")
    try:
        return (root / name).read_text(encoding="utf-8")
    except FileNotFoundError:
        raise FileNotFoundError(f"no OpenCL source {name!r} in pairs_cl.kernels") from None


def _ensure_pocl_cache() -> None:
    if "POCL_CACHE_DIR" not in os.environ:
        path = Path.home() / ".cache" / "pairs-cl" / "pocl"
        try:
            path.mkdir(parents=True, exist_ok=True)
        except OSError:
            return
        os.environ["POCL_CACHE_DIR"] = str(path)


def _select_device(spec: str | None):
    import pyopencl as cl

    try:
        platforms = cl.get_platforms()
    except cl.Error as exc:  # no ICD loader / platform at all
        raise NoDeviceError(f"no OpenCL platform available ({exc}); install one (the "
                            f"pocl-binary-distribution wheel gives a CPU device)") from None
    devices = [(p, d) for p in platforms for d in p.get_devices()]
    if not devices:
        raise NoDeviceError("OpenCL platforms exist but expose no device; install a device "
                            "driver or the pocl-binary-distribution wheel")
    if spec:
        try:
            return _match_device(spec.strip(), platforms, devices)
        except NoDeviceError as exc:
            exc.user_choice = True  # the CLI's exit status 2: the user's setting to fix
            raise
    for p, d in devices:
        if "portable computing language" in p.name.lower() and d.type & cl.device_type.CPU:
            return d
    return devices[0][1]


def _match_device(spec: str, platforms, devices):
    import pyopencl as cl

    if ":" in spec and all(part.isdigit() for part in spec.split(":", 1)):
        pi, di = (int(s) for s in spec.split(":", 1))
        try:
            return platforms[pi].get_devices()[di]
        except IndexError:
            raise NoDeviceError(
                f"PAIRS_CL_DEVICE={spec!r}: no device {di} on platform {pi}; "
                f"available: {_describe(devices)}; set PAIRS_CL_DEVICE to one of them "
                f"(PLATFORM:DEVICE or a part of its name) or unset it"
            ) from None
    low = spec.lower()
    for p, d in devices:
        kind = cl.device_type.to_string(d.type).lower()
        if low in p.name.lower() or low in d.name.lower() or low == kind:
            return d
    raise NoDeviceError(
        f"PAIRS_CL_DEVICE={spec!r} matches no device; available: {_describe(devices)}; "
        f"set PAIRS_CL_DEVICE to one of them (PLATFORM:DEVICE or a part of its name) "
        f"or unset it"
    )


def _describe(devices) -> str:
    return "; ".join(f"{i}: {p.name} / {d.name}" for i, (p, d) in enumerate(devices))


@dataclass(frozen=True)
class _ProgramKey:
    name: str
    defines: tuple[tuple[str, str], ...]


class Runtime:
    """An OpenCL context, an in-order queue and memoised program builds.

    Parameters
    ----------
    device : pyopencl.Device, optional
        The device to use.  By default the one chosen by ``PAIRS_CL_DEVICE``
        (see the module docstring).
    """

    def __init__(self, device=None):
        import pyopencl as cl

        _ensure_pocl_cache()
        self.cl = cl
        self.device = device if device is not None else _select_device(
            os.environ.get("PAIRS_CL_DEVICE")
        )
        self.context = cl.Context([self.device])
        self.queue = cl.CommandQueue(self.context)
        self.is_pocl = "portable computing language" in self.device.platform.name.lower()
        self.is_cpu = bool(self.device.type & cl.device_type.CPU)
        self._programs: dict[_ProgramKey, object] = {}
        self._lock = threading.Lock()
        self._program_cache = default_program_cache() if self.is_pocl else None
        self._compiler = None  # program_cache.compiler_identity, made at the first build

    def __repr__(self) -> str:
        return f"Runtime(device={self.device.name!r}, platform={self.device.platform.name!r})"

    @property
    def description(self) -> str:
        return f"{self.device.platform.name} / {self.device.name}"

    def program(self, name: str, defines: Mapping[str, object] | None = None):
        """Build (once) and return the program of kernel source ``name``.

        The shared header ``common.clh`` is prepended to the source; each
        define becomes ``-D KEY=VALUE``.  ``PAIRS_POCL`` is defined to 1 on
        PoCL's CPU device so kernels can use its inlined builtins.
        """
        defines = dict(defines or {})
        defines.setdefault("PAIRS_POCL", int(self.is_pocl and self.is_cpu))
        key = _ProgramKey(name, tuple(sorted((k, str(v)) for k, v in defines.items())))
        with self._lock:
            prog = self._programs.get(key)
            if prog is not None:
                return prog
            src = kernel_source(_HEADER) + "\n#line 1\n" + kernel_source(name)
            options = [f"-D{k}={v}" for k, v in key.defines] + ["-cl-fast-relaxed-math"]
            prog = self._build_cached(name, key.defines, src, options)
            self._programs[key] = prog
            return prog

    def _build_cached(self, name, defines, src, options):
        """:meth:`_build`, from the binary :mod:`pairs_cl.program_cache` kept where there is
        one (PoCL only, unless ``PAIRS_CL_PROGRAM_CACHE=off``): a binary missing,
        corrupt or refused is built from source, and kept from its second build on."""
        cache = self._program_cache
        if cache is None:
            return self._build(name, defines, src, options)
        if self._compiler is None:
            from .program_cache import compiler_identity

            self._compiler = compiler_identity(self.device)
        key = cache.key(src, options, self._compiler)
        binary = cache.load(key)
        if binary is not None:
            try:
                return self.cl.Program(self.context, [self.device], [binary]).build(
                    options=options)
            except self.cl.Error:
                pass  # stale or refused: built from source and replaced below
        fill = binary is not None or cache.wanted(key)
        prog = self._build(name, defines, src, options)
        if not fill:
            return prog
        try:
            binaries = prog.get_info(self.cl.program_info.BINARIES)
        except self.cl.Error:
            return prog
        if binaries and binaries[0]:
            cache.store(key, bytes(binaries[0]))
        return prog

    def build(self, name: str, source: str, defines: Mapping[str, object] | None = None):
        """Build an OpenCL program from ``source`` (not memoised; :meth:`program` builds
        the package's kernels), raising :class:`~pairs_cl.errors.KernelBuildError`."""
        defines = dict(defines or {})
        items = tuple(sorted((k, str(v)) for k, v in defines.items()))
        options = [f"-D{k}={v}" for k, v in items] + ["-cl-fast-relaxed-math"]
        return self._build(name, items, source, options)

    def _build(self, name, defines, src, options):
        try:
            return self.cl.Program(self.context, src).build(options=options)
        except self.cl.Error as exc:
            raise _build_error(name, dict(defines), self.description, _build_log(exc)) from None

    # -- buffers ---------------------------------------------------------------
    def to_device(self, array: np.ndarray, *, writable: bool = False):
        """Copy a host array into a new device buffer."""
        mf = self.cl.mem_flags
        flags = (mf.READ_WRITE if writable else mf.READ_ONLY) | mf.COPY_HOST_PTR
        array = np.ascontiguousarray(array)
        try:
            return self.cl.Buffer(self.context, flags, hostbuf=array)
        except self.cl.Error as exc:
            raise self._memory(array.nbytes, exc) from None

    def empty(self, nbytes: int):
        """Allocate an uninitialised read-write device buffer of ``nbytes``; a request the
        device cannot meet raises :class:`~pairs_cl.errors.DeviceMemoryError`."""
        nbytes = max(int(nbytes), 4)
        if nbytes > self.device.max_mem_alloc_size:
            raise _memory_error(nbytes, self.description, f"the device's largest buffer is "
                                f"{self.device.max_mem_alloc_size / 2**20:.0f} MiB")
        try:
            return self.cl.Buffer(self.context, self.cl.mem_flags.READ_WRITE, size=nbytes)
        except self.cl.Error as exc:
            raise self._memory(nbytes, exc) from None

    def _memory(self, nbytes: int, exc) -> DeviceError:
        if _is_memory_error(exc):
            return _memory_error(nbytes, self.description, exc)
        return DeviceError(f"the OpenCL device {self.description} refused a buffer of "
                           f"{nbytes} bytes: {exc}")

    def read(self, buffer, shape, dtype=np.float32) -> np.ndarray:
        """Copy a device buffer back into a new host array of ``shape``."""
        out = np.empty(shape, dtype=dtype)
        self.cl.enqueue_copy(self.queue, out, buffer)
        return out

    def write(self, buffer, array: np.ndarray) -> None:
        """Copy a host array into an existing device buffer (blocking)."""
        self.cl.enqueue_copy(self.queue, buffer, np.ascontiguousarray(array))

    def write_as(self, buffer, array: np.ndarray, dtype=np.float32) -> None:
        """Write ``array`` converted to ``dtype`` into ``buffer`` (blocking): the buffer is
        mapped and the conversion writes straight into it, so no converted host copy is
        made (on a CPU device the map is the buffer's own memory)."""
        cl = self.cl
        mapped, _ = cl.enqueue_map_buffer(self.queue, buffer, cl.map_flags.WRITE_INVALIDATE_REGION,
                                          0, array.shape, dtype)
        try:
            np.copyto(mapped, array, casting="unsafe")
        finally:
            mapped.base.release(self.queue)


def _build_log(exc) -> str:
    # pyopencl puts the per-device build log into the message text
    return str(exc)


_MEMORY_CODES = ("MEM_OBJECT_ALLOCATION_FAILURE", "OUT_OF_RESOURCES", "OUT_OF_HOST_MEMORY",
                 "INVALID_BUFFER_SIZE")


def _is_memory_error(exc) -> bool:
    import pyopencl as cl

    return isinstance(exc, cl.MemoryError) or any(c in str(exc) for c in _MEMORY_CODES)


def translate_device_error(exc: BaseException, device: str) -> BaseException:
    """The :class:`~pairs_cl.errors.DeviceError` for a pyopencl error raised while a pair
    ran (an allocation the device made lazily, at a launch), else ``exc`` itself."""
    import pyopencl as cl

    if isinstance(exc, DeviceError) or not isinstance(exc, cl.Error):
        return exc
    if _is_memory_error(exc):
        return DeviceMemoryError(f"the OpenCL device {device} ran out of memory ({exc}); "
                                 f"process smaller images (a region of interest), larger grid "
                                 f"steps, or choose a device with more memory "
                                 f"(PAIRS_CL_DEVICE)")
    return DeviceError(f"the OpenCL device {device} failed: {exc}")
