"""The weighted-average step: the dense predictor averaged around each new vector.

Before the corrector of a pass is added, the predictor at each vector is the dense
predictor averaged over a window of half-width ``r`` px around the vector: the pixels
with |x - xc| <= r and |y - yc| <= r (those inside the image), weighted separably by a
window of the correlation family (:func:`pairs_cl.windows.window_profile`, its edges at
+-r); with ``r = 0`` it is the predictor's interpolant at the vector itself.  Averaging
the predictor over a window like the correlation's keeps the iteration from amplifying
small-scale noise (Astarita 2007).

:func:`velocity_average_numpy` is the reference; the engine uses
:func:`velocity_average_matrices` (two small matrices, no dense field) for the
separable predictors and :class:`VelocityAverager` (``velocity_average.cl``, on the dense
field) for the simplex one.
"""

from __future__ import annotations

import math

import numpy as np

from .windows import Grid, window_profile

__all__ = ["velocity_weights", "velocity_average_numpy", "velocity_average_matrices",
           "apply_rows", "RowTaps", "VelocityAverager"]


def velocity_weights(centre0: float, radius: float, kind: str, sigma: float = 0.2):
    """(first pixel offset, weights) of the window around a centre whose sub-pixel
    position is that of ``centre0``: pixels ``lo + i`` with weights ``w[i]``."""
    lo = math.ceil(centre0 - radius - 1e-9)
    hi = math.floor(centre0 + radius + 1e-9)
    p = np.arange(lo, hi + 1, dtype=np.float64)
    w = window_profile(kind, (p - centre0) / (2.0 * radius), sigma=sigma)
    if not np.any(w > 0):  # a window too narrow to hold a pixel with weight
        w = np.ones_like(p)
    return lo, w


def velocity_average_numpy(dense: np.ndarray, grid: Grid, radius: float, kind: str = "tophat",
                           sigma: float = 0.2) -> np.ndarray:
    """Weighted mean of ``dense`` (H, W) over the window of half-width ``radius`` px around
    every vector of ``grid``; returns (ny, nx)."""
    h, w = dense.shape
    xlo, wx = velocity_weights(grid.x[0], radius, kind, sigma)
    ylo, wy = velocity_weights(grid.y[0], radius, kind, sigma)
    px = xlo + grid.step[1] * np.arange(grid.nx)[:, None] + np.arange(wx.size)[None, :]
    py = ylo + grid.step[0] * np.arange(grid.ny)[:, None] + np.arange(wy.size)[None, :]
    wxm = np.where((px >= 0) & (px < w), wx[None, :], 0.0)  # (nx, kx)
    wym = np.where((py >= 0) & (py < h), wy[None, :], 0.0)  # (ny, ky)
    d = dense[np.clip(py, 0, h - 1)[:, :, None, None], np.clip(px, 0, w - 1)[None, None, :, :]]
    wts = wym[:, :, None, None] * wxm[None, None, :, :]
    return (d * wts).sum(axis=(1, 3)) / np.maximum(wts.sum(axis=(1, 3)), 1e-30)


def velocity_average_matrices(old: Grid, new: Grid, kind: str, radius: float,
                              vkind: str = "tophat", sigma: float = 0.2):
    """The weighted-average step of a separable predictor as two small matrices.

    The dense predictor of a field on ``old`` with coefficients C (kind ``kind``, see
    :func:`pairs_cl.predictor.separable`) is ``Ry @ C @ Rx.T``, and the window average
    around the vectors of ``new`` is separable too (its weights and their normalisation),
    so the averaged predictor is ``Py @ C @ Px.T`` with ``Py = Ay @ Ry`` (ny_new, ny_old)
    and ``Px = Ax @ Rx`` (nx_new, nx_old), ``A`` the normalised window weights: the same
    sums as :func:`velocity_average_numpy` of the dense predictor, in float64, without the
    dense field.  Returns ``(Py, Px)`` as :class:`RowTaps` (duplicate entries summed; no
    scipy.sparse: its import alone costs a fresh process 0.25-0.4 s).
    """
    from .predictor import axis_taps

    h, w = new.image_shape

    def axis(centre0, step_new, n_new, size, origin_old, step_old, n_old):
        lo, wts = velocity_weights(centre0, radius, vkind, sigma)
        pix = lo + step_new * np.arange(n_new)[:, None] + np.arange(wts.size)[None, :]
        wm = np.where((pix >= 0) & (pix < size), wts[None, :], 0.0)
        wm = wm / np.maximum(wm.sum(axis=1, keepdims=True), 1e-30)
        idx, tw = axis_taps(kind, np.clip(pix, 0, size - 1).ravel(), origin_old, step_old,
                            n_old)  # (n_new * k, ntap)
        rows = np.repeat(np.arange(n_new), wts.size)[:, None] + np.zeros_like(idx)
        vals = (wm.ravel()[:, None] * tw).ravel()
        m = np.zeros((n_new, n_old))
        np.add.at(m, (rows.ravel(), idx.ravel()), vals)
        return RowTaps(m)

    py = axis(new.y[0], new.step[0], new.ny, h, old.y[0], old.step[0], old.ny)
    px = axis(new.x[0], new.step[1], new.nx, w, old.x[0], old.step[1], old.nx)
    return py, px


class RowTaps:
    """A matrix with a few non-zero entries per row (the grid points a row's window
    reaches), kept as ``(index, weight)`` per row: ``M @ X`` is a sum over the taps, in
    numpy's own loops rather than a threaded BLAS, whose threads would wait for the cores
    PoCL's workers hold (a 125 x 125 dense product took 5 ms there instead of 0.15 ms)."""

    def __init__(self, dense: np.ndarray):
        nz = dense != 0
        k = max(int(nz.sum(axis=1).max(initial=0)), 1)
        self.index = np.argsort(~nz, axis=1, kind="stable")[:, :k]  # non-zeros first
        self.weight = np.take_along_axis(dense, self.index, axis=1)
        self.shape = dense.shape

    def toarray(self) -> np.ndarray:
        out = np.zeros(self.shape)
        np.put_along_axis(out, self.index, self.weight, axis=1)
        return out

    def __matmul__(self, x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, np.float64)
        out = self.weight[:, 0, None] * x[self.index[:, 0]]
        for t in range(1, self.index.shape[1]):
            out += self.weight[:, t, None] * x[self.index[:, t]]
        return out


def apply_rows(py: RowTaps, c: np.ndarray, px: RowTaps) -> np.ndarray:
    """``Py @ C @ Px.T``."""
    return (px @ (py @ c).T).T


LOCAL_SIZE = 64  # fixed work-group size (a new size would trigger a PoCL recompile)


class VelocityAverager:
    """Plan of ``velocity_average.cl`` for one grid and window."""

    def __init__(self, runtime, grid: Grid, radius: float, kind: str = "tophat",
                 sigma: float = 0.2):
        self.rt = runtime
        self.grid = grid
        prog = runtime.program("velocity_average.cl")
        self.kernel = runtime.cl.Kernel(prog, "velocity_average")
        self.global_size = -(-grid.size // LOCAL_SIZE) * LOCAL_SIZE
        self._xlo, wx = velocity_weights(grid.x[0], radius, kind, sigma)
        self._ylo, wy = velocity_weights(grid.y[0], radius, kind, sigma)
        self._wx = runtime.to_device(wx.astype(np.float32))
        self._wy = runtime.to_device(wy.astype(np.float32))
        self._kx, self._ky = wx.size, wy.size
        self._out = [runtime.empty(grid.size * 4), runtime.empty(grid.size * 4)]

    def __call__(self, u_buf, v_buf) -> tuple[np.ndarray, np.ndarray]:
        g = self.grid
        h, w = g.image_shape
        self.kernel.set_args(
            u_buf, v_buf, np.int32(w), np.int32(h), np.int32(self._xlo), np.int32(self._ylo),
            np.int32(g.step[1]), np.int32(g.step[0]), np.int32(g.nx), np.int32(g.size),
            self._wx, np.int32(self._kx), self._wy, np.int32(self._ky), *self._out,
        )
        self.rt.cl.enqueue_nd_range_kernel(self.rt.queue, self.kernel, (self.global_size,),
                                           (LOCAL_SIZE,))
        return (self.rt.read(self._out[0], g.shape), self.rt.read(self._out[1], g.shape))
