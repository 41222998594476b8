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

import importlib.resources
import os
import threading
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = ["Runtime", "KernelBuildError", "DeviceNotFoundError", "kernel_source"]

_HEADER = "common.clh"


class KernelBuildError(RuntimeError):
    """An OpenCL program failed to build; ``log`` holds the compiler's output."""

    def __init__(self, name: str, defines: Mapping[str, object], log: str):
        self.name = name
        self.defines = dict(defines)
        self.log = log
        super().__init__(
            f"OpenCL program {name!r} failed to build with defines {self.defines}:\n{log}"
        )


class DeviceNotFoundError(RuntimeError):
    """No OpenCL device matched the request (or none is installed)."""


def kernel_source(name: str) -> str:
    """Return the text of kernel source ``name`` (e.g. ``"correlate.cl"``)."""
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
        raise DeviceNotFoundError(f"no OpenCL platform available ({exc})") from exc
    devices = [(p, d) for p in platforms for d in p.get_devices()]
    if not devices:
        raise DeviceNotFoundError("OpenCL platforms exist but expose no device")
    if spec:
        spec = spec.strip()
        if ":" in spec and all(part.isdigit() for part in spec.split(":", 1)):
            pi, di = (int(s) for s in spec.split(":", 1))
            try:
                return platforms[pi].get_devices()[di]
            except IndexError:
                raise DeviceNotFoundError(
                    f"PAIRS_CL_DEVICE={spec!r}: no device {di} on platform {pi}; "
                    f"available: {_describe(devices)}"
                ) from None
        low = spec.lower()
        for p, d in devices:
            kind = cl.device_type.to_string(d.type).lower()
            if low in p.name.lower() or low in d.name.lower() or low == kind:
                return d
        raise DeviceNotFoundError(
            f"PAIRS_CL_DEVICE={spec!r} matches no device; available: {_describe(devices)}"
        )
    for p, d in devices:
        if "portable computing language" in p.name.lower() and d.type & cl.device_type.CPU:
            return d
    return devices[0][1]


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
            try:
                prog = self.cl.Program(self.context, src).build(options=options)
            except self.cl.RuntimeError as exc:
                raise KernelBuildError(name, defines, _build_log(exc)) from None
            self._programs[key] = prog
            return prog

    # -- buffers ---------------------------------------------------------------
    def to_device(self, array: np.ndarray, *, writable: bool = False):
        """Copy a host array into a new device buffer."""
        mf = self.cl.mem_flags
        flags = (mf.READ_WRITE if writable else mf.READ_ONLY) | mf.COPY_HOST_PTR
        array = np.ascontiguousarray(array)
        return self.cl.Buffer(self.context, flags, hostbuf=array)

    def empty(self, nbytes: int):
        """Allocate an uninitialised read-write device buffer of ``nbytes``."""
        return self.cl.Buffer(self.context, self.cl.mem_flags.READ_WRITE, size=max(int(nbytes), 4))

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
