"""The seam between the engine and where its stages run: one method per step.

:class:`Backend` is the interface both backends implement completely, with the same
signatures and the same kinds of return values: ``NumpyBackend``
(:mod:`pairs_cl._backend_numpy`, every stage by its plain numpy reference - the test
oracle) and ``OpenCLBackend`` (:mod:`pairs_cl._backend_opencl`, the kernels).  An
``Image`` is whatever the backend keeps a frame in (a float32 ndarray for numpy, a device
buffer for OpenCL); the engine only passes images from one step to the next.

Each backend keeps its compiled plans (programs, buffers, host-side matrices) in one
:class:`PlanCache`, keyed by the frozen specifications of :mod:`pairs_cl.plan` and
bounded: the least recently used plans are dropped.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Callable, Hashable
from typing import Any, Protocol, TypeVar, runtime_checkable

import numpy as np

from .errors import ConfigError
from .peak import Peaks
from .plan import PassSpec, VelocityWindow
from .windows import Grid

__all__ = ["Backend", "PlanCache", "BACKENDS", "make_backend"]

BACKENDS = ("opencl", "numpy")

Image = Any
T = TypeVar("T")


class PlanCache:
    """Plans by key, the ``size`` most recently used kept (an LRU)."""

    def __init__(self, size: int = 64):
        self.size = int(size)
        self._plans: OrderedDict[Hashable, Any] = OrderedDict()

    def get(self, key: Hashable, make: Callable[[], T]) -> T:
        """The plan of ``key``, made by ``make()`` if it is not kept."""
        plan = self._plans.pop(key, None)
        if plan is None:
            plan = make()
        self._plans[key] = plan
        while len(self._plans) > self.size:
            self._plans.popitem(last=False)
        return plan

    def drop(self, keep: Callable[[Hashable], bool]) -> None:
        """Forget every plan whose key ``keep(key)`` is false."""
        for key in [k for k in self._plans if not keep(k)]:
            del self._plans[key]

    def __len__(self) -> int:
        return len(self._plans)

    def __contains__(self, key: Hashable) -> bool:
        return key in self._plans


@runtime_checkable
class Backend(Protocol):
    """One method per step of the method (see :mod:`pairs_cl.engine`)."""

    #: a readable name of where the stages run
    description: str

    def upload_pair(self, a: np.ndarray, b: np.ndarray) -> tuple[Image, Image]:
        """Both frames (any numeric dtype, equal shapes) as float32 images."""

    def prefilter_pair(self, a: Image, b: Image, kind: str, shape: tuple[int, int], *,
                       in_place: bool = False) -> tuple[Image, Image]:
        """Both frames' interpolation coefficients for ``kind`` (the frames themselves
        for the kinds without a prefilter); ``in_place`` lets the coefficients replace
        the frames."""

    def dense_predictor(self, grid: Grid, cu: np.ndarray, cv: np.ndarray, kind: str,
                        shape: tuple[int, int]) -> tuple[Image, Image]:
        """The field of coefficients (cu, cv) on ``grid`` at every pixel of ``shape``."""

    def deform(self, coef_a: Image, coef_b: Image, grid: Grid, cu: np.ndarray,
               cv: np.ndarray, kind_pred: str, kind_img: str,
               shape: tuple[int, int]) -> tuple[Image, Image]:
        """Frame A sampled at x - d/2 and frame B at x + d/2, d the predictor."""

    def predictor_at(self, old: Grid, cu: np.ndarray, cv: np.ndarray, kind: str, new: Grid,
                     velocity: VelocityWindow,
                     shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
        """The predictor at the vectors of ``new`` (float64 host arrays (ny, nx))."""

    def fluid(self, fluid: np.ndarray) -> Image:
        """The fluid-weight image (float32 (H, W), 0 where masked) of a masked pass."""

    def correlate_peaks(self, a: Image, b: Image, spec: PassSpec, *, fluid: Image | None = None,
                        widths: tuple[np.ndarray, np.ndarray] | None = None,
                        windows: np.ndarray | None = None) -> Peaks:
        """Correlate the windows of ``spec.grid`` and find their peaks (``widths``: the
        per-window adaptive width indices (ix, iy) of an adaptive pass).  ``windows``
        (flat indices into the grid, FFT correlation without ``widths``): only those
        windows, their peaks in that order, bit for bit the whole grid's there."""

    def correlation_statistics(self, a: Image, b: Image, spec: PassSpec) -> np.ndarray:
        """The correlation statistics (9, n) float32 of the windows of ``spec.grid`` on
        the frames ``a``, ``b`` (rows :data:`pairs_cl.uncertainty.STAT_FIELDS`), for the
        per-vector uncertainty."""

    def read(self, image: Image, shape: tuple[int, int]) -> np.ndarray:
        """An image as a float32 host array of ``shape`` (for tests and inspection)."""

    def median_stats(self, shape: tuple[int, int], radius: int) -> Callable:
        """What computes validation's neighbourhood medians for grids of ``shape``:
        ``f(u, v, radius, valid) -> [(med u, res u), (med v, res v)]``."""


def subset_of_fft(spec: PassSpec, widths, windows) -> np.ndarray:
    """The window subset ``windows`` (``correlate_peaks(windows=...)``) as flat int64
    indices, checked: a ValueError for a pass it is not made for (direct correlation,
    adaptive widths), or an index outside the grid (OpenCL correlated a window of the
    padding there and returned a valid-looking peak, numpy raised IndexError, or wrapped a
    negative index round)."""
    if spec.direct is not None or widths is not None:
        raise ValueError("correlate_peaks(windows=...) takes FFT correlation without "
                         "adaptive widths (the larger windows of "
                         "CorrelationConfig.sparse_window)")
    w = np.asarray(windows)
    if w.size and not np.issubdtype(w.dtype, np.integer):
        raise ValueError(f"correlate_peaks(windows=...) takes integer window indices; got "
                         f"{w.dtype}")
    w = w.astype(np.int64).ravel()
    bad = w[(w < 0) | (w >= spec.grid.size)]
    if bad.size:
        raise ValueError(f"correlate_peaks(windows=...): window index {int(bad[0])} is "
                         f"outside the grid's {spec.grid.size} windows")
    return w


def make_backend(name: str, runtime=None) -> Backend:
    """The backend called ``name`` (one of :data:`BACKENDS`)."""
    if name == "numpy":
        from ._backend_numpy import NumpyBackend

        return NumpyBackend()
    if name == "opencl":
        from ._backend_opencl import OpenCLBackend

        return OpenCLBackend(runtime)
    raise ConfigError(f"backend must be one of {', '.join(map(repr, BACKENDS))}; got {name!r}")
