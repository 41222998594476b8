"""The OpenCL backend: every hot stage as a kernel plan, compiled and allocated once.

Plans are kept per (image shape, grid, options), so a second pair of the same shape
reuses every program and buffer; within a pair the images, coefficients, dense predictor
and deformed frames stay on the device, and only the peaks come back to the host.
"""

from __future__ import annotations

import numpy as np

from .averaging import VelocityAverager
from .correlation import CHUNK_BYTES, Correlator, DirectCorrelator, plane_bytes
from .deformation import Deformer, Prefilter, takes_rows
from .peak import PeakFinder, Peaks
from .predictor import DensePredictor, PredictorRows, separable
from .runtime import Runtime
from .validation import MedianStats
from .windows import Grid


class OpenCLBackend:
    def __init__(self, runtime: Runtime | None = None):
        self.rt = runtime if runtime is not None else Runtime()
        self._plans: dict[tuple, object] = {}
        self._inputs: dict[tuple, list] = {}
        self._pool = None
        self._pool_bytes = 0

    @property
    def description(self) -> str:
        return f"OpenCL: {self.rt.description}"

    def _plan(self, key, make):
        plan = self._plans.get(key)
        if plan is None:
            plan = self._plans[key] = make()
        return plan

    def _scratch(self, nbytes: int):
        """The two plane buffers every correlation plan of this backend shares (grown to
        the largest plan's need; plans made with smaller ones are rebuilt)."""
        if self._pool is None or self._pool_bytes < nbytes:
            self._pool_bytes = max(nbytes, CHUNK_BYTES // 2)
            self._pool = (self.rt.empty(self._pool_bytes), self.rt.empty(self._pool_bytes))
            self._plans = {k: v for k, v in self._plans.items()
                           if k[0] not in ("corr", "direct")}
        return self._pool

    def upload_pair(self, a: np.ndarray, b: np.ndarray):
        """Both frames (any numeric dtype) into the device buffers of their shape, converted
        to float32 on the way."""
        key = a.shape
        bufs = self._inputs.get(key)
        if bufs is None:
            bufs = self._inputs[key] = [self.rt.empty(4 * a.size), self.rt.empty(4 * b.size)]
        self.rt.write_as(bufs[0], a)
        self.rt.write_as(bufs[1], b)
        return bufs[0], bufs[1]

    def velocity_average(self, dense, grid: Grid, radius, kind, sigma):
        u, v, _ = dense
        plan = self._plan(("vavg", grid, radius, kind, sigma),
                          lambda: VelocityAverager(self.rt, grid, radius, kind, sigma))
        return plan(u, v)

    def median_stats(self, shape, radius):
        """The validation's neighbourhood medians on the device, for grids of ``shape``."""
        return self._plan(("median", tuple(shape), radius),
                          lambda: MedianStats(self.rt, shape, radius))

    def prefilter_pair(self, img_a, img_b, kind, shape, *, in_place=False):
        """Both frames' coefficients; ``in_place`` overwrites the frames with them (when the
        pair needs no other interpolation of the raw frames: 128 MB less at 16 MPx)."""
        fa = self._plan(("prefilter", shape, kind, 0, in_place),
                        lambda: Prefilter(self.rt, shape, kind, in_place=in_place))
        fb = self._plan(("prefilter", shape, kind, 1, in_place),
                        lambda: Prefilter(self.rt, shape, kind, in_place=in_place))
        return fa(img_a), fb(img_b)

    def dense_predictor(self, grid: Grid, cu, cv, kind, shape):
        plan = self._plan(("dense", shape, kind), lambda: DensePredictor(self.rt, shape, kind))
        u, v = plan(grid, cu, cv)
        return (u, v, shape)

    def deform(self, coef_a, coef_b, grid: Grid, cu, cv, kind_pred, kind_img, shape):
        """Both frames deformed along half the predictor of the field (coefficients cu, cv
        on ``grid``); a separable predictor is finished inside the deform kernel from its
        rows, the others go through the dense fields."""
        if separable(kind_pred, cu.shape) and takes_rows(kind_img):
            rows = self._plan(("rows", shape, kind_pred, grid),
                              lambda: PredictorRows(self.rt, shape, kind_pred, grid))
            plan = self._plan(("deform", shape, kind_img, rows.ntap),
                              lambda: Deformer(self.rt, shape, kind_img, rows.ntap))
            return plan(coef_a, coef_b, *rows(cu, cv))
        u, v, _ = self.dense_predictor(grid, cu, cv, kind_pred, shape)
        plan = self._plan(("deform", shape, kind_img, None),
                          lambda: Deformer(self.rt, shape, kind_img))
        return plan(coef_a, coef_b, u, v)

    def correlate_peaks(self, img_a, img_b, grid: Grid, weight, radius, subpixel, *,
                        direct=False, fluid=None, adaptive=None, n_alt=2) -> Peaks:
        wkey = hash(np.asarray(weight).tobytes())
        scratch = self._scratch(plane_bytes(grid, direct))
        if direct:
            corr = self._plan(("direct", grid, wkey, tuple(radius), id(scratch[0])),
                              lambda: DirectCorrelator(self.rt, grid, weight, radius,
                                                       scratch=scratch))
            run = lambda first: corr(img_a, img_b, first=first)  # noqa: E731
        else:
            masked = fluid is not None
            tables = None if adaptive is None else adaptive[:2]
            tkey = None if adaptive is None else hash(adaptive[0].tobytes() + adaptive[1].tobytes())
            corr = self._plan(("corr", grid, wkey, masked, tkey, id(scratch[0])),
                              lambda: Correlator(self.rt, grid, weight, masked=masked,
                                                 tables=tables, scratch=scratch))
            fbuf = None
            if masked:
                fbuf = self._inputs.setdefault(("fluid", fluid.shape),
                                               [self.rt.empty(fluid.nbytes)])[0]
                self.rt.write(fbuf, fluid)
            widths = None if adaptive is None else adaptive[2:4]
            run = lambda first: corr(img_a, img_b, fbuf, widths=widths, first=first)  # noqa: E731
        peaks = self._plan(
            ("peak", grid.window, grid.size, tuple(radius), subpixel, n_alt),
            lambda: PeakFinder(self.rt, grid.window, grid.size, radius, subpixel, n_alt),
        )
        # chunk by chunk through the same plane buffers (the queue is in order)
        for first in range(0, grid.size, corr.chunk):
            peaks.enqueue(run(first), first, min(corr.chunk, grid.size - first))
        return peaks.read()
