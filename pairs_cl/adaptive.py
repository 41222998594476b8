"""Adaptive spatial resolution (Astarita 2009): a weighting window per vector.

In an adaptive pass every window keeps the pass's size (the FFT size) but is weighted by
its own separable window of width ``Lx`` along x and ``Ly`` along y.  The widths come
from the previous field: a weighted average over a field of local second derivative
``c`` misses it by about ``m2 L^2 c / 2`` (``m2 L^2`` is the window's second moment),
while the random error falls as ``e0 L0 / L`` (``e0`` at the full window ``L0``).  The
width minimising the sum of both squares is ``L = (e0^2 L0^2 / (2 a^2))^(1/6)``,
``a = m2 c / 2``, clipped between ``min_width`` and the window: windows shrink where the
flow is curved and grow where it is smooth, and along x and y separately (shape adapts).
"""

from __future__ import annotations

import numpy as np

from .config import AdaptiveConfig
from .windows import Grid, window_profile

__all__ = ["widths", "profile_tables", "second_moment", "choose_widths", "window_weights"]


def widths(window: int, config: AdaptiveConfig) -> np.ndarray:
    """The candidate widths (px) for a window of ``window`` px."""
    lo = min(config.min_width, window)
    out = np.arange(lo, window + 1, config.width_step)
    return np.unique(np.append(out, window))


def second_moment(kind: str) -> float:
    """Second moment of a window's normalised weight, in units of its width squared."""
    xi = np.linspace(-0.5, 0.5, 4001)
    w = window_profile(kind, xi)
    return float((w * xi**2).sum() / w.sum())


def profile_tables(kind: str, window, config: AdaptiveConfig):
    """Square roots of the 1-D profiles of every candidate width, centred in the window:
    (tab_x (n_wx, ww), tab_y (n_wy, wh)), plus the widths (wx, wy)."""
    wh, ww = window
    out = []
    for n in (ww, wh):
        ws = widths(n, config)
        x = np.arange(n) + 0.5 - n / 2.0
        tab = np.stack([np.sqrt(window_profile(kind, x / L)) for L in ws])
        out.append((tab, ws))
    (tx, wx), (ty, wy) = out
    return tx, ty, wx, wy


def _second_derivatives(f: np.ndarray, step: float, axis: int) -> np.ndarray:
    if f.shape[axis] < 3:
        return np.zeros_like(f)
    return np.gradient(np.gradient(f, step, axis=axis), step, axis=axis)


def choose_widths(u: np.ndarray, v: np.ndarray, grid: Grid, kind: str, config: AdaptiveConfig,
                  *, max_curvature: np.ndarray | None = None):
    """Per-vector table indices (ix, iy) of the widths along x and y, from the field (u, v)
    on ``grid`` (the predictor of the adaptive pass)."""
    from scipy import ndimage  # deferred: ~0.3-0.8 s to import

    m2 = second_moment(kind)
    out = []
    for axis, n, step in ((1, grid.window[1], grid.step[1]), (0, grid.window[0], grid.step[0])):
        c = np.maximum(np.abs(_second_derivatives(u, step, axis)),
                       np.abs(_second_derivatives(v, step, axis)))
        c = ndimage.uniform_filter(c, size=3, mode="nearest")  # the estimate is noisy
        a = 0.5 * m2 * np.maximum(c, 1e-12)
        k = config.random_error * n
        best = (k * k / (2.0 * a * a)) ** (1.0 / 6.0)
        ws = widths(n, config)
        idx = np.clip(np.searchsorted(ws, best, side="right") - 1, 0, ws.size - 1)
        out.append(idx.astype(np.int32))
    return out[0], out[1]


def window_weights(tab_x, tab_y, ix, iy) -> np.ndarray:
    """The (n, wh, ww) effective weights of the windows (squares of the tables' rows)."""
    ix = np.asarray(ix).ravel()
    iy = np.asarray(iy).ravel()
    return (tab_y[iy][:, :, None] * tab_x[ix][:, None, :]) ** 2
