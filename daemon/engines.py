"""Where the daemon meets the engine and the disk: engines kept warm per configuration,
one OpenCL runtime per worker thread, and thin uses of the package's single helpers -
the configuration parser (:func:`pairs_cl.config.parse_config`), the image reader and
frame check (:mod:`pairs_cl.images`), the result file (:mod:`pairs_cl.result`, written
atomically through :mod:`pairs_cl.fileio`).

This is the one module to change when the engine changes shape.
"""

from __future__ import annotations

import collections
import os
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from pairs_cl import Engine
from pairs_cl import config as _config
from pairs_cl import images as _images
from pairs_cl import result as _result
from pairs_cl.config import PIVConfig
from pairs_cl.errors import InputError
from pairs_cl.fileio import atomic_path

__all__ = ["EngineCache", "engine_factory", "parse_config", "read_image", "write_result_atomic",
           "read_result", "check_frames", "IMAGE_DTYPES"]

#: dtypes accepted for image frames (the package's one policy, pairs_cl.images)
IMAGE_DTYPES = _images.FRAME_DTYPES


def engine_factory(backend: str = "opencl") -> Callable[[PIVConfig], Any]:
    """``factory(config) -> engine`` building ``pairs_cl.Engine(config, backend=backend)``.

    Every engine a thread makes shares that thread's one OpenCL runtime (context, queue
    and built programs): a reconfiguration builds no program twice, and each worker
    thread keeps its own in-order queue."""
    local = threading.local()

    def make(config: PIVConfig):
        runtime = None
        if backend == "opencl":
            runtime = getattr(local, "runtime", None)
            if runtime is None:
                from pairs_cl.runtime import Runtime

                runtime = local.runtime = Runtime()
        return Engine(config, backend=backend, runtime=runtime)

    make.backend = backend
    return make


class EngineCache:
    """One engine per configuration, the most recently used ``size`` kept.

    Not thread-safe: each worker thread owns its cache, as an engine is used from one
    thread only."""

    def __init__(self, factory: Callable[[PIVConfig], Any], size: int = 4):
        self._factory = factory
        self._size = size
        self._engines: collections.OrderedDict[str, Any] = collections.OrderedDict()

    @property
    def factory(self) -> Callable[[PIVConfig], Any]:
        """What makes the engines (its ``backend`` and, for Dask workers, its
        ``dask_factory`` attributes are read by :mod:`.dask_jobs`)."""
        return self._factory

    def get(self, config: PIVConfig):
        key = config.to_json()
        engine = self._engines.pop(key, None)
        if engine is None:
            engine = self._factory(config)
        self._engines[key] = engine
        while len(self._engines) > self._size:
            _, old = self._engines.popitem(last=False)
            _close(old)
        return engine

    def clear(self):
        while self._engines:
            _, old = self._engines.popitem()
            _close(old)


def _close(engine) -> None:
    close = getattr(engine, "close", None)
    if callable(close):
        close()


def parse_config(spec: Any, default: PIVConfig | None = None, *, what: str = "config") -> PIVConfig:
    """A configuration from a message: a preset name, a ``PIVConfig.to_dict()`` map, or
    ``None`` for ``default`` (:func:`pairs_cl.config.parse_config`)."""
    return _config.parse_config(spec, default, what=what)


def check_frames(a: np.ndarray, b: np.ndarray, *, what: str = "frames") -> None:
    """Refuse a pair the engine can't take, with a message saying why
    (:func:`pairs_cl.images.check_pair`)."""
    a, b = _images.check_pair(a, b, convert=False, what=what)
    if min(a.shape) < _images.MIN_FRAME_SIDE:
        raise InputError(f"{what}: frames of shape {a.shape} are too small (at least "
                                 f"{_images.MIN_FRAME_SIDE} px a side)")


def read_image(path: str | os.PathLike) -> np.ndarray:
    """Read one image (:func:`pairs_cl.images.read_image`)."""
    return _images.read_image(path)


_write_netcdf = _result.write_netcdf


def write_result_atomic(ds, path: str | os.PathLike) -> Path:
    """Write ``ds`` as netCDF to ``path`` so that ``path`` either doesn't exist or is
    complete (:func:`pairs_cl.fileio.atomic_path` around
    :func:`pairs_cl.result.write_netcdf`, as :func:`pairs_cl.result.write_result`)."""
    path = Path(path)
    with atomic_path(path) as tmp:
        _write_netcdf(ds, tmp)
    return path


def read_result(path: str | os.PathLike):
    """Load a result file fully into memory (:func:`pairs_cl.result.read_result`)."""
    return _result.read_result(path)
