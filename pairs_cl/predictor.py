"""Dense predictor: the vector field of a grid interpolated to every pixel.

The grid values are interpolated with any kind of :data:`pairs_cl.registry.INTERPOLATION_KINDS`,
defined in :mod:`pairs_cl.interpolation` (the same kinds, weights and mirror boundaries as
the image deformation; B-spline coefficients come from the same recursive prefilter);
outside the grid the field is continued with its edge values (the grid coordinate is
clamped).  A grid of one row or one column is interpolated linearly along it, a grid of
one vector is constant.

:func:`dense_predictor_numpy` and :func:`sample_field_numpy` are the references;
:class:`DensePredictor` runs the kernel ``dense_predictor`` of ``interpolate.cl``.
"""

from __future__ import annotations

import numpy as np

from .interpolation import (
    LOCAL_X,
    Deformer,
    bilinear_inside,
    check_image_shape,
    coefficients64,
    interpolate_numpy,
    interpolation_kind,
    interpolation_program,
    interpolation_weights,
    mirror,
    round_up,
    spline_filter_numpy,
)
from .registry import KIND_CONSTANT
from .windows import Grid

__all__ = ["grid_coefficients", "grid_coefficients_pair", "sample_field_numpy",
           "dense_predictor_numpy", "separable", "axis_taps", "predictor_at_vectors",
           "PredictorRows", "DensePredictor"]


def grid_coefficients(values: np.ndarray, kind: str) -> np.ndarray:
    """Interpolation coefficients (float64) of a grid field: those of
    :func:`pairs_cl.interpolation.prefilter_numpy` (B-spline coefficients for the B-spline
    kinds, the values themselves for the others and for grids of one row or column), from
    :func:`pairs_cl.interpolation.spline_filter_numpy` (~1e-16 of scipy's spline_filter,
    without importing scipy.ndimage: 0.4-0.9 s of a fresh process's first pair)."""
    k = interpolation_kind(kind)
    values = np.asarray(values, np.float64)
    if min(values.shape) >= 2:
        if k.prefiltered:
            return spline_filter_numpy(values, k.order)
        return coefficients64(values, kind)
    return values


def grid_coefficients_pair(u: np.ndarray, v: np.ndarray, kind: str):
    """:func:`grid_coefficients` of both components, the B-spline prefilter of the two
    run at once (half the row steps of its recursions)."""
    k = interpolation_kind(kind)
    u = np.asarray(u, np.float64)
    if not k.prefiltered or min(u.shape) < 2:
        return grid_coefficients(u, kind), grid_coefficients(v, kind)
    c = spline_filter_numpy(np.stack([u, np.asarray(v, np.float64)]), k.order, axes=(1, 2))
    return c[0], c[1]


def _axis_coord(coords, origin: float, step: float, n: int):
    """Grid coordinate of pixel coordinates along one axis, clamped to the n grid points
    (the field continues with its edge values outside the grid)."""
    return np.clip((np.asarray(coords, float) - origin) / step, 0, n - 1)


def _grid_coords(grid: Grid, x, y):
    return (_axis_coord(y, grid.y[0], grid.step[0], grid.ny),
            _axis_coord(x, grid.x[0], grid.step[1], grid.nx))


def sample_field_numpy(grid: Grid, coef: np.ndarray, kind: str, x, y) -> np.ndarray:
    """Evaluate the interpolant of a grid field (given its coefficients) at points (x, y)."""
    gy, gx = _grid_coords(grid, x, y)  # inside the grid
    coef = np.asarray(coef, np.float64)
    if min(coef.shape) >= 2:
        if interpolation_kind(kind).name == "bilinear":  # scipy's result, without scipy
            return bilinear_inside(coef, gy, gx)
        # own code rather than scipy's map_coordinates (the same sums to ~1e-15): no
        # scipy.ndimage import (0.4-0.9 s) for a point predictor's first pair
        return interpolate_numpy(coef, gy, gx, kind)
    from scipy import ndimage  # deferred: ~0.3-1 s to import

    order = 1 if max(coef.shape) >= 2 else 0
    return ndimage.map_coordinates(coef, [gy, gx], order=order, prefilter=False, mode="mirror")


def dense_predictor_numpy(grid: Grid, u: np.ndarray, v: np.ndarray, kind: str, shape):
    """The field (u, v) on ``grid`` interpolated to every pixel of an image of ``shape``;
    returns two float32 arrays of that shape."""
    h, w = shape
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float64)
    out = []
    for comp in (u, v):
        out.append(sample_field_numpy(grid, grid_coefficients(comp, kind), kind, xx, yy)
                   .astype(np.float32))
    return out[0], out[1]


def _field_defines(kind: str, shape) -> dict[str, int]:
    """The kernel defines of the interpolation :func:`sample_field_numpy` uses for a grid
    of ``shape``: the kind itself, bilinear for a single row/column, constant for one
    vector."""
    if min(shape) < 2:
        if max(shape) < 2:
            return {"KIND": KIND_CONSTANT, "ORDER": 0}
        kind = "bilinear"
    return interpolation_kind(kind).defines()


def separable(kind: str, grid_shape) -> bool:
    """Whether the interpolant of a grid field of ``grid_shape`` is the tensor product of
    two axis interpolations (every kind but simplex, on grids of at least 2 x 2): then the
    dense predictor is ``Ry @ C @ Rx.T`` (:func:`axis_taps`) and runs by rows."""
    return kind != "simplex" and min(grid_shape) >= 2


def axis_taps(kind: str, coords, origin: float, step: float, n: int):
    """The taps of the interpolation along one grid axis at the pixel coordinates
    ``coords``: ``(index (N, ntap), weight (N, ntap))`` into the ``n`` grid points
    ``origin + step * i`` (the grid coordinate clamped to the grid, taps mirrored), so
    that the interpolant there is ``sum_t weight[:, t] * coef[index[:, t]]``."""
    k = interpolation_kind(kind)
    g = _axis_coord(coords, origin, step, n)
    f = np.floor(g + k.shift)
    w = interpolation_weights(kind, g + k.shift - f)  # (N, ntap)
    idx = np.stack([mirror(f.astype(np.int64) + k.tap0 + j, n) for j in range(k.ntap)], -1)
    return idx, w


class PredictorRows:
    """The separable dense predictor's first half for one image shape, kind and grid, on
    the device (``grid_rows`` of ``dense_rows.cl``): the coefficients interpolated along x
    to every pixel column, ``(ny, W)``, plus the per-pixel-row taps along y.  The kernels
    ``dense_rows`` and ``deform8`` (with ``PRED_ROWS``) finish the sum per pixel:
    ``u(x, y) = sum_t wy[y, t] * tu[iy[y, t], x]``."""

    LOCAL_X = 64  # fixed work-group width

    def __init__(self, runtime, shape, kind: str, grid: Grid):
        self.rt = runtime
        self.ntap = interpolation_kind(kind).ntap
        self.grid = grid
        h, w = shape
        ix, wx = axis_taps(kind, np.arange(w), grid.x[0], grid.step[1], grid.nx)
        iy, wy = axis_taps(kind, np.arange(h), grid.y[0], grid.step[0], grid.ny)
        self.ix = runtime.to_device(ix.astype(np.int32))
        self.wx = runtime.to_device(wx.astype(np.float32))
        self.iy = runtime.to_device(iy.astype(np.int32))
        self.wy = runtime.to_device(wy.astype(np.float32))
        self._cu = runtime.empty(4 * grid.size)
        self._cv = runtime.empty(4 * grid.size)
        # zeroed, with the padding deform8 reads past the end of a row of eight
        pad = Deformer.PAD // 4
        self.tu = runtime.to_device(np.zeros(grid.ny * w + pad, np.float32), writable=True)
        self.tv = runtime.to_device(np.zeros(grid.ny * w + pad, np.float32), writable=True)
        prog = runtime.program("dense_rows.cl", {"NTAP": self.ntap})
        self._kernel = runtime.cl.Kernel(prog, "grid_rows")
        self._global = (round_up(w, self.LOCAL_X), grid.ny)
        self._w = w

    def __call__(self, cu, cv):
        """Enqueue the rows of the coefficients (ny, nx); returns ``(tu, tv, iy, wy)``."""
        self.rt.write(self._cu, np.asarray(cu, np.float32))
        self.rt.write(self._cv, np.asarray(cv, np.float32))
        self._kernel(self.rt.queue, self._global, (self.LOCAL_X, 1), self._cu, self._cv,
                     np.int32(self.grid.nx), np.int32(self._w), self.ix, self.wx, self.tu,
                     self.tv)
        return self.tu, self.tv, self.iy, self.wy


class DensePredictor:
    """The grid field interpolated to every pixel, on the device (``interpolate.cl``).

    ``DensePredictor(runtime, (H, W), kind)(grid, cu, cv)`` uploads the coefficients of
    :func:`grid_coefficients` (host arrays (ny, nx)), enqueues one launch and returns the
    plan's buffers (u, v), float32 (H, W), reused by the next call.
    """

    def __init__(self, runtime, shape, kind: str):
        interpolation_kind(kind)  # validates kind
        self.rt = runtime
        self.shape = check_image_shape(shape)
        self.kind = kind
        h, w = self.shape
        self._local_x = LOCAL_X
        self._u = runtime.empty(4 * h * w + Deformer.PAD)  # read by rows of eight
        self._v = runtime.empty(4 * h * w + Deformer.PAD)
        self._global = (round_up(w, LOCAL_X), h)
        self._local = (LOCAL_X, 1)
        self._coef_bufs = None
        self._coef_size = 0
        self._kernels: dict[tuple, object] = {}
        # separable path: per-grid tables and buffers, the last few grids kept
        from .backend import PlanCache

        self._rows = PlanCache(4)

    def _kernel(self, defines: dict[str, int]):
        key = tuple(sorted(defines.items()))
        kernel = self._kernels.get(key)
        if kernel is None:
            prog = interpolation_program(self.rt, self.shape, defines)
            kernel = self._kernels[key] = self.rt.cl.Kernel(prog, "dense_predictor")
        return kernel

    def _separable(self, grid: Grid, cu, cv):
        """Separable kinds on grids of at least 2x2: rows along x, then the columns
        (``dense_rows.cl``) - the same sums as the 2-D kernel in another order, at a
        quarter (B-spline 3) of its cost."""
        def make():
            rows = PredictorRows(self.rt, self.shape, self.kind, grid)
            prog = self.rt.program("dense_rows.cl", {"NTAP": rows.ntap})
            return rows, self.rt.cl.Kernel(prog, "dense_rows")

        rows, kernel = self._rows.get(grid, make)
        tu, tv, iy, wy = rows(cu, cv)
        kernel(self.rt.queue, self._global, self._local, tu, tv, np.int32(self.shape[1]), iy,
               wy, self._u, self._v)
        return self._u, self._v

    def __call__(self, grid: Grid, cu, cv):
        cu = np.ascontiguousarray(cu, np.float32)
        cv = np.ascontiguousarray(cv, np.float32)
        if cu.shape != (grid.ny, grid.nx) or cv.shape != cu.shape:
            raise ValueError(f"coefficients must have the grid's shape {grid.shape}; "
                             f"got {cu.shape} and {cv.shape}")
        if separable(self.kind, cu.shape):
            return self._separable(grid, cu, cv)
        if self._coef_bufs is None or self._coef_size < cu.size:
            self._coef_size = cu.size
            self._coef_bufs = (self.rt.empty(cu.nbytes), self.rt.empty(cv.nbytes))
        bu, bv = self._coef_bufs
        self.rt.write(bu, cu)
        self.rt.write(bv, cv)
        dy, dx = grid.step
        self._kernel(_field_defines(self.kind, cu.shape))(
            self.rt.queue, self._global, self._local, bu, bv, self._u, self._v,
            np.float32(grid.x[0]), np.float32(grid.y[0]), np.float32(1.0 / dx),
            np.float32(1.0 / dy), np.int32(grid.nx), np.int32(grid.ny))
        return self._u, self._v


def predictor_at_vectors(old: Grid, cu, cv, kind: str, new: Grid, velocity, shape, plans, *,
                         dense, average):
    """The predictor at the vectors of ``new`` of a field on ``old`` (coefficients cu, cv):
    the interpolant itself (``velocity.radius`` 0), or the dense predictor averaged over
    the velocity window (the weighted-average step) - two small matrices on the
    host for the separable predictors (:func:`pairs_cl.averaging.velocity_average_matrices`,
    kept in the backend's ``plans``), the backend's ``average(dense(old, cu, cv, kind,
    shape), new, velocity)`` for the others.  Returns float64 arrays (ny, nx)."""
    from .averaging import apply_rows, velocity_average_matrices

    if velocity.radius == 0:
        yy, xx = np.meshgrid(new.y, new.x, indexing="ij")
        return (sample_field_numpy(old, cu, kind, xx, yy),
                sample_field_numpy(old, cv, kind, xx, yy))
    if separable(kind, old.shape):
        py, px = plans.get(("vavg", old, new, kind, velocity), lambda: velocity_average_matrices(
            old, new, kind, velocity.radius, velocity.kind, velocity.sigma))
        return apply_rows(py, cu, px), apply_rows(py, cv, px)
    return average(dense(old, cu, cv, kind, shape), new, velocity)
