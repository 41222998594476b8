"""The OpenCL backend: every hot stage as a kernel plan, compiled and allocated once.

Implements :class:`pairs_cl.backend.Backend` completely; images are device buffers.
Plans live in one bounded :class:`~pairs_cl.backend.PlanCache`, keyed by the frozen
specifications of :mod:`pairs_cl.plan` (grids, weightings, kinds, shapes), so a second
pair of the same shape reuses every program and buffer; within a pair the images,
coefficients, dense predictor and deformed frames stay on the device, and only the peaks
come back to the host.
"""

from __future__ import annotations

import numpy as np

from .averaging import VelocityAverager
from .backend import PlanCache, subset_of_fft
from .correlation import CHUNK_BYTES, Correlator, DirectCorrelator, plane_bytes
from .interpolation import Deformer, Prefilter, takes_rows
from .peak import PeakFinder, Peaks
from .plan import PassSpec, VelocityWindow
from .predictor import DensePredictor, PredictorRows, predictor_at_vectors, separable
from .runtime import Runtime
from .uncertainty import StatisticsKernel, statistics_grid
from .validation import MedianStats
from .windows import Grid

__all__ = ["OpenCLBackend"]


class OpenCLBackend:
    """Every step as an OpenCL plan (see :class:`pairs_cl.backend.Backend`).

    Parameters
    ----------
    runtime : Runtime, optional
        The OpenCL context to build and allocate in (shared between engines); a new one
        by default.
    cache_size : int
        How many plans are kept (the least recently used are dropped).
    """

    def __init__(self, runtime: Runtime | None = None, cache_size: int = 64):
        self.rt = runtime if runtime is not None else Runtime()
        self._plans = PlanCache(cache_size)
        self._pool = None
        self._pool_bytes = 0

    @property
    def description(self) -> str:
        return f"OpenCL: {self.rt.description}"

    def _scratch(self, nbytes: int):
        """The two plane buffers every correlation plan of this backend shares (grown to
        the largest plan's need; the plans made with the smaller ones are dropped)."""
        if self._pool is None or self._pool_bytes < nbytes:
            self._pool_bytes = max(nbytes, CHUNK_BYTES // 2)
            self._pool = (self.rt.empty(self._pool_bytes), self.rt.empty(self._pool_bytes))
            self._plans.drop(lambda k: k[0] not in ("corr", "direct"))
        return self._pool

    def _frame_buffers(self, tag: str, shape, count: int):
        """``count`` float32 device buffers of ``shape``, one set per (tag, shape)."""
        n = 4 * int(shape[0]) * int(shape[1])
        return self._plans.get((tag, tuple(shape)),
                               lambda: tuple(self.rt.empty(n) for _ in range(count)))

    def upload_pair(self, a: np.ndarray, b: np.ndarray):
        """Both frames (any numeric dtype) into the device buffers of their shape, converted
        to float32 on the way."""
        buf_a, buf_b = self._frame_buffers("frames", a.shape, 2)
        self.rt.write_as(buf_a, a)
        self.rt.write_as(buf_b, b)
        return buf_a, buf_b

    def prefilter_pair(self, a, b, kind: str, shape, *, in_place: bool = False):
        """Both frames' coefficients; ``in_place`` overwrites the frames with them (when the
        pair needs no other interpolation of the raw frames: 128 MB less at 16 MPx)."""
        shape = tuple(shape)
        fa = self._plans.get(("prefilter", shape, kind, 0, in_place),
                             lambda: Prefilter(self.rt, shape, kind, in_place=in_place))
        fb = self._plans.get(("prefilter", shape, kind, 1, in_place),
                             lambda: Prefilter(self.rt, shape, kind, in_place=in_place))
        return fa(a), fb(b)

    def dense_predictor(self, grid: Grid, cu, cv, kind: str, shape):
        shape = tuple(shape)
        plan = self._plans.get(("dense", shape, kind), lambda: DensePredictor(self.rt, shape, kind))
        return plan(grid, cu, cv)

    def deform(self, coef_a, coef_b, grid: Grid, cu, cv, kind_pred: str, kind_img: str, shape):
        """Both frames deformed along half the predictor of the field (coefficients cu, cv
        on ``grid``); a separable predictor is finished inside the deform kernel from its
        rows, the others go through the dense fields."""
        shape = tuple(shape)
        if separable(kind_pred, cu.shape) and takes_rows(kind_img):
            rows = self._plans.get(("rows", shape, kind_pred, grid),
                                   lambda: PredictorRows(self.rt, shape, kind_pred, grid))
            plan = self._plans.get(("deform", shape, kind_img, rows.ntap),
                                   lambda: Deformer(self.rt, shape, kind_img, rows.ntap))
            return plan(coef_a, coef_b, *rows(cu, cv))
        u, v = self.dense_predictor(grid, cu, cv, kind_pred, shape)
        plan = self._plans.get(("deform", shape, kind_img, None),
                               lambda: Deformer(self.rt, shape, kind_img))
        return plan(coef_a, coef_b, u, v)

    def predictor_at(self, old: Grid, cu, cv, kind: str, new: Grid, velocity: VelocityWindow,
                     shape):
        return predictor_at_vectors(old, cu, cv, kind, new, velocity, shape, self._plans,
                                    dense=self.dense_predictor, average=self._average)

    def _average(self, dense, grid: Grid, velocity: VelocityWindow):
        u, v = dense
        plan = self._plans.get(("vavg-device", grid, velocity), lambda: VelocityAverager(
            self.rt, grid, velocity.radius, velocity.kind, velocity.sigma))
        return plan(u, v)

    def fluid(self, fluid: np.ndarray):
        """The fluid-weight image into this backend's one buffer of its shape."""
        (buf,) = self._frame_buffers("fluid", fluid.shape, 1)
        self.rt.write(buf, np.asarray(fluid, np.float32))
        return buf

    def correlate_peaks(self, a, b, spec: PassSpec, *, fluid=None, widths=None,
                        windows=None) -> Peaks:
        if windows is not None:
            windows = subset_of_fft(spec, widths, windows)
        grid = spec.grid
        n, origins, place = grid.size, None, None  # the windows correlated; a subset's
        scratch = self._scratch(plane_bytes(grid, spec.direct is not None))
        if spec.direct is not None:
            corr = self._plans.get(("direct", grid, spec.weighting, spec.direct),
                                   lambda: DirectCorrelator(self.rt, grid, spec.weighting.array(),
                                                            spec.direct.radius, scratch=scratch))
            run = lambda first: corr(a, b, first=first)  # noqa: E731
        else:
            masked = fluid is not None
            adaptive = spec.adaptive if widths is not None else None

            def make():
                tables = None
                if adaptive is not None:
                    from .adaptive import profile_tables

                    tables = profile_tables(adaptive.config.weighting, adaptive.window,
                                            adaptive.config)[:2]
                return Correlator(self.rt, grid, spec.weighting.array(), masked=masked,
                                  tables=tables, scratch=scratch,
                                  support=spec.weighting.support)

            corr = self._plans.get(("corr", grid, spec.weighting, masked, adaptive), make)
            if windows is not None:
                origins, n, place = corr.subset(windows)

            def run(first):
                return corr(a, b, fluid, widths=widths, first=first, origins=origins,
                            count=n - first)

        # a subset's peaks in a finder of the grid's padded size (its layout may hold more
        # windows than the grid)
        size = grid.size if place is None else corr.n_padded
        peaks = self._plans.get(
            ("peak", grid.window, size, spec.search_radius, spec.subpixel, spec.n_alt),
            lambda: PeakFinder(self.rt, grid.window, size, spec.search_radius,
                               spec.subpixel, spec.n_alt),
        )
        # chunk by chunk through the same plane buffers (the queue is in order)
        for first in range(0, n, corr.chunk):
            peaks.enqueue(run(first), first, min(corr.chunk, n - first))
        found = peaks.read()
        return found if place is None else found.take(place)

    def correlation_statistics(self, a, b, spec: PassSpec) -> np.ndarray:
        """The statistics of ``uncertainty.cl``: one launch, 9 floats per window back."""
        plan = self._plans.get(("stats", spec.grid, spec.weighting),
                               lambda: StatisticsKernel(self.rt, *statistics_grid(spec)))
        return plan(a, b)

    def read(self, image, shape):
        return self.rt.read(image, tuple(shape))

    def median_stats(self, shape, radius: int):
        """The validation's neighbourhood medians on the device, for grids of ``shape``."""
        shape = (int(shape[0]), int(shape[1]))
        return self._plans.get(("median", shape, int(radius)),
                               lambda: MedianStats(self.rt, shape, radius))
