"""A stand-in engine of the same shape as ``pairs_cl.Engine``, for tests of the daemon and
of its clients (the Tk front end) where OpenCL is not the point.

``FakeEngine.process`` returns a Dataset laid out like the engine's (coords ``x``, ``y`` in
px; ``u``, ``v``, ``flags``, ``peak_ratio``) holding the difference of the frames' means as
a uniform "displacement", calls ``progress`` after each pass, honours ``cancel`` between
passes, and can sleep ``delay`` s per pass, or wait before each pass until ``gate`` (a
``threading.Event``) is set, so that tests can act while a job is provably running.
"""

from __future__ import annotations

import threading
import time

import numpy as np

from pairs_cl import __version__
from pairs_cl.config import PIVConfig
from pairs_cl.errors import CancelledError, InputError

__all__ = ["FakeEngine", "fake_engine_factory", "FakeDaskEngineFactory"]


class FakeEngine:
    def __init__(self, config: PIVConfig, *, delay: float = 0.0,
                 gate: threading.Event | None = None):
        self.config = config
        self.delay = float(delay)
        self.gate = gate
        self.calls = 0
        self.thread: threading.Thread | None = None

    def process(self, frame_a, frame_b, *, progress=None, cancel=None):
        import xarray as xr

        a, b = np.asarray(frame_a), np.asarray(frame_b)
        if a.ndim != 2 or a.shape != b.shape:
            raise InputError(f"frames must be 2-D of equal shape; got {a.shape} and {b.shape}")
        self.calls += 1
        current = threading.current_thread()
        if self.thread is None:
            self.thread = current
        elif self.thread is not current:  # the real engine is not thread-safe
            raise RuntimeError("FakeEngine used from two threads")
        total = len(self.config.passes)
        for i in range(total):
            if cancel is not None and cancel.is_set():
                raise CancelledError("processing was cancelled")
            if self.gate is not None:
                while not self.gate.wait(0.01):
                    if cancel is not None and cancel.is_set():
                        raise CancelledError("processing was cancelled")
            if self.delay:
                time.sleep(self.delay)
            if progress is not None:
                progress(i + 1, total)
        if cancel is not None and cancel.is_set():
            raise CancelledError("processing was cancelled")
        win = self.config.passes[-1].window
        step = self.config.passes[-1].step
        y = np.arange(win[0] / 2, a.shape[0] - win[0] / 2 + 1, step[0])
        x = np.arange(win[1] / 2, a.shape[1] - win[1] / 2 + 1, step[1])
        shift = float(b.mean(dtype=np.float64) - a.mean(dtype=np.float64))
        shape = (y.size, x.size)
        return xr.Dataset(
            {"u": (("y", "x"), np.full(shape, shift, np.float32)),
             "v": (("y", "x"), np.zeros(shape, np.float32)),
             "flags": (("y", "x"), np.zeros(shape, np.uint8)),
             "peak_ratio": (("y", "x"), np.full(shape, 2.0, np.float32))},
            coords={"x": x, "y": y},
            attrs={"config": self.config.to_json(), "pairs_cl_version": __version__,
                   "engine": "fake"},
        )


class _PidEngine:
    """A FakeEngine whose results say which process made them (``worker_pid``)."""

    def __init__(self, engine: FakeEngine):
        self.engine = engine

    def process(self, frame_a, frame_b, **kw):
        import os

        ds = self.engine.process(frame_a, frame_b, **kw)
        ds.attrs["worker_pid"] = os.getpid()
        return ds


class FakeDaskEngineFactory:
    """``factory(config, backend)`` of the fake engine on Dask workers (picklable: the
    workers import it from here); its results carry the worker's pid."""

    def __init__(self, delay: float = 0.0):
        self.delay = float(delay)

    def __call__(self, config: PIVConfig, backend: str):
        return _PidEngine(FakeEngine(config, delay=self.delay))


def fake_engine_factory(delay: float = 0.0, gate: threading.Event | None = None):
    """``factory(config) -> FakeEngine``, as ``Server(engine_factory=...)`` takes (its
    ``dask_factory`` makes the same engine on the workers of a Dask job)."""

    def make(config: PIVConfig) -> FakeEngine:
        return FakeEngine(config, delay=delay, gate=gate)

    make.backend = "fake"
    make.dask_factory = FakeDaskEngineFactory(delay)
    return make
