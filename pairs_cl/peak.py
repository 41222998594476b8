"""Correlation peaks: integer maximum within the search radius, sub-pixel fit, the second
and third peaks, and the peak ratio.

Shifts are read from planes in numpy FFT order (shift s at index s mod n, circular), so
the 3x3 neighbourhood of any peak is always defined.  Sub-pixel estimators (per axis on
the 3 values through the peak, unless said): ``gauss3`` the 3-point Gaussian (a parabola
where a value is not positive), ``parabolic`` the 3-point parabola, ``centroid`` the
3-point centroid of the positive values, ``gauss2d`` a 2-D Gaussian fitted by least
squares to the 3x3 block (``gauss3`` where that fit is not a maximum within +-1 px).

The second and third peaks are the highest local maxima (not lower than their 8
neighbours) in the search region outside the (2*EXCLUDE+1)^2 neighbourhoods of the
higher peaks; the peak ratio is the first peak's height over the second's, capped at
``RATIO_CAP`` (a second peak <= 0, or none, gives the cap).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .registry import SUBPIXEL_ESTIMATORS

__all__ = ["Peaks", "find_peaks_numpy", "search_mask", "PeakFinder", "EXCLUDE", "RATIO_CAP",
           "SUBPIXEL_CODES"]

#: half-size of the neighbourhood of a peak excluded from the next peak's search
EXCLUDE = 2
#: largest reported peak ratio
RATIO_CAP = 1000.0
#: smallest correlation value taken into a logarithm
TINY = 1e-6
#: sub-pixel estimator -> code of peak.cl's SUBPIX define (the registry's)
SUBPIXEL_CODES = SUBPIXEL_ESTIMATORS


@dataclass
class Peaks:
    """Per-window peak data (flat arrays of length n, float32 except ``valid``).

    ``dx``, ``dy``, ``height``: the first peak; ``alt_dx``, ``alt_dy``, ``alt_height``
    (n, 2): the second and third peaks (NaN where there is none); ``ratio``: first over
    second peak; ``valid``: a positive first peak was found (the window is not blank)."""

    dx: np.ndarray
    dy: np.ndarray
    height: np.ndarray
    ratio: np.ndarray
    valid: np.ndarray
    alt_dx: np.ndarray | None = None
    alt_dy: np.ndarray | None = None
    alt_height: np.ndarray | None = None

    def take(self, index: np.ndarray) -> Peaks:
        """The peaks of the windows ``index`` (an index array into these), in that order."""
        def pick(values):
            return None if values is None else values[index]

        return Peaks(self.dx[index], self.dy[index], self.height[index], self.ratio[index],
                     self.valid[index], pick(self.alt_dx), pick(self.alt_dy),
                     pick(self.alt_height))


def _shifts(n: int) -> np.ndarray:
    return np.fft.fftfreq(n, 1.0 / n).astype(np.int64)


def search_mask(window, radius) -> np.ndarray:
    """Boolean (wh, ww) mask of the shifts with |sy| <= ry and |sx| <= rx (FFT order)."""
    ry = min(np.floor(radius[0]), window[0] // 2 - 1)
    rx = min(np.floor(radius[1]), window[1] // 2 - 1)
    sy, sx = _shifts(window[0]), _shifts(window[1])
    return (np.abs(sy)[:, None] <= ry) & (np.abs(sx)[None, :] <= rx)


def _fit3(cm, c0, cp, method: str):
    """Sub-pixel offset from three values through a peak, clipped to [-1, 1]."""
    den_p = 2.0 * (cm - 2.0 * c0 + cp)
    with np.errstate(invalid="ignore", divide="ignore"):
        p = np.where(den_p < 0, (cm - cp) / den_p, 0.0)
        if method == "parabolic":
            d = p
        elif method == "centroid":
            m, z, q = (np.clip(c, 0.0, None) for c in (cm, c0, cp))
            tot = m + z + q
            d = np.where(tot > 0, (q - m) / tot, 0.0)
        else:  # gauss3 (and the fallback of gauss2d)
            ok = (cm > TINY) & (c0 > TINY) & (cp > TINY)
            lm = np.log(np.where(ok, cm, 1.0))
            l0 = np.log(np.where(ok, c0, 1.0))
            lp = np.log(np.where(ok, cp, 1.0))
            den_g = 2.0 * (lm - 2.0 * l0 + lp)
            g = np.where(den_g < 0, (lm - lp) / den_g, 0.0)
            d = np.where(ok, g, p)
    return np.clip(d, -1.0, 1.0)


def _gauss2d_matrix() -> np.ndarray:
    # least squares of ln c = a0 + a1 x + a2 y + a3 x^2 + a4 x y + a5 y^2 on the 3x3 block
    yy, xx = np.mgrid[-1:2, -1:2]
    x, y = xx.ravel(), yy.ravel()
    m = np.stack([np.ones(9), x, y, x * x, x * y, y * y], axis=1).astype(np.float64)
    return np.linalg.pinv(m)  # (6, 9)


def _locate(p: np.ndarray, iy: np.ndarray, ix: np.ndarray, subpixel: str):
    """Signed sub-pixel shifts (dy, dx) of the peaks at FFT indices (iy, ix)."""
    n, wh, ww = p.shape
    rows = np.arange(n)

    def at(dy, dx):
        return p[rows, (iy + dy) % wh, (ix + dx) % ww]

    c0 = at(0, 0)
    fx = _fit3(at(0, -1), c0, at(0, 1), subpixel)
    fy = _fit3(at(-1, 0), c0, at(1, 0), subpixel)
    if subpixel == "gauss2d":
        block = np.stack([at(dy, dx) for dy in (-1, 0, 1) for dx in (-1, 0, 1)], axis=1)
        ok = np.all(block > TINY, axis=1)
        coef = np.log(np.where(block > TINY, block, 1.0)) @ _gauss2d_matrix().T
        a1, a2, a3, a4, a5 = coef[:, 1], coef[:, 2], coef[:, 3], coef[:, 4], coef[:, 5]
        det = 4.0 * a3 * a5 - a4 * a4
        with np.errstate(invalid="ignore", divide="ignore"):
            gx = (-2.0 * a5 * a1 + a4 * a2) / det
            gy = (-2.0 * a3 * a2 + a4 * a1) / det
        good = ok & (det > 0) & (a3 < 0) & (np.abs(gx) <= 1.0) & (np.abs(gy) <= 1.0)
        fx = np.where(good, gx, fx)
        fy = np.where(good, gy, fy)
    sy = np.where(iy >= (wh + 1) // 2, iy - wh, iy)  # FFT index -> signed shift
    sx = np.where(ix >= (ww + 1) // 2, ix - ww, ix)
    return sy + fy, sx + fx


def _near(iy, ix, wh, ww):
    """(n, wh, ww) mask of the exclusion neighbourhood of the peaks (circular distance)."""
    dyc = (np.arange(wh)[None, :] - iy[:, None] + wh // 2) % wh - wh // 2
    dxc = (np.arange(ww)[None, :] - ix[:, None] + ww // 2) % ww - ww // 2
    return (np.abs(dyc)[:, :, None] <= EXCLUDE) & (np.abs(dxc)[:, None, :] <= EXCLUDE)


def find_peaks_numpy(planes: np.ndarray, radius, subpixel: str = "gauss3",
                     n_alt: int = 2) -> Peaks:
    """Find the first three peaks of each correlation plane.

    Parameters
    ----------
    planes : ndarray (n, wh, ww)
        Correlation planes in FFT order (see :mod:`pairs_cl.correlation`).
    radius : (float, float)
        (ry, rx): largest |shift| searched along y and x, px.
    subpixel : {'gauss3', 'gauss2d', 'parabolic', 'centroid'}
    n_alt : {1, 2}
        Alternative peaks searched: the second only (for the peak ratio; the third is
        NaN), or the second and the third.
    """
    n, wh, ww = planes.shape
    mask = search_mask((wh, ww), radius)
    p = planes.astype(np.float64)
    flat = np.where(mask[None], p, -np.inf).reshape(n, wh * ww).argmax(axis=1)
    iy, ix = np.divmod(flat, ww)
    c0 = p[np.arange(n), iy, ix]
    dy, dx = _locate(p, iy, ix, subpixel)
    # local maxima (>= their 8 circular neighbours) in the search region
    local = np.broadcast_to(mask[None], p.shape).copy()
    for sy in (-1, 0, 1):
        for sx in (-1, 0, 1):
            if sy or sx:
                local &= p >= np.roll(p, (sy, sx), axis=(1, 2))
    taken = _near(iy, ix, wh, ww)
    alt = []
    for k in range(2):
        if k >= n_alt:
            none = np.full(n, np.nan)
            alt.append((none, none, none))
            break
        cand = np.where(local & ~taken, p, -np.inf).reshape(n, wh * ww)
        f = cand.argmax(axis=1)
        h = cand[np.arange(n), f]
        jy, jx = np.divmod(f, ww)
        ady, adx = _locate(p, jy, jx, subpixel)
        has = np.isfinite(h)
        alt.append((np.where(has, adx, np.nan), np.where(has, ady, np.nan),
                    np.where(has, h, np.nan)))
        taken = taken | _near(jy, jx, wh, ww)
    second = np.nan_to_num(alt[0][2], nan=-np.inf)
    with np.errstate(invalid="ignore", divide="ignore"):
        ratio = np.where(second > c0 / RATIO_CAP, c0 / second, RATIO_CAP)
    valid = c0 > 0
    return Peaks(
        dx=dx.astype(np.float32),
        dy=dy.astype(np.float32),
        height=c0.astype(np.float32),
        ratio=np.where(valid, ratio, 0.0).astype(np.float32),
        valid=valid,
        alt_dx=np.stack([alt[0][0], alt[1][0]], axis=1).astype(np.float32),
        alt_dy=np.stack([alt[0][1], alt[1][1]], axis=1).astype(np.float32),
        alt_height=np.stack([alt[0][2], alt[1][2]], axis=1).astype(np.float32),
    )


# -- OpenCL ------------------------------------------------------------------------------

LOCAL_SIZE = 4  # fixed work-group size (a new size would trigger a PoCL recompile)
_FIELDS = 11  # dx, dy, height, ratio, valid, alt x (2), alt y (2), alt height (2)


class PeakFinder:
    """Plan of ``peak.cl`` for one window size and search radius.

    Calling it with a :class:`~pairs_cl.correlation.Correlator`'s planes buffer returns
    the :class:`Peaks` of all ``n`` windows (host arrays).  For a grid correlated in
    chunks, :meth:`enqueue` each chunk's planes with its first window, then :meth:`read`.
    """

    def __init__(self, runtime, window, n: int, radius, subpixel: str = "gauss3",
                 n_alt: int = 2):
        cl = runtime.cl
        wh, ww = window
        ry = int(min(np.floor(radius[0]), wh // 2 - 1))
        rx = int(min(np.floor(radius[1]), ww // 2 - 1))
        self.runtime = runtime
        self.n = int(n)
        self.program = runtime.program("peak.cl", {
            "WH": wh, "WW": ww, "RY": ry, "RX": rx,
            "SUBPIX": SUBPIXEL_CODES[subpixel],
            "EXCLUDE": EXCLUDE, "RATIO_CAP": f"{RATIO_CAP:.1f}f", "TINY": f"{TINY:.1e}f",
            "NALT": int(n_alt),
        })
        self.kernel = cl.Kernel(self.program, "find_peaks")
        self._out = runtime.empty(_FIELDS * self.n * 4)  # see peak.cl: one read per pass

    def enqueue(self, planes, first: int = 0, count: int | None = None) -> None:
        """Find the peaks of windows ``first .. first + count - 1`` from their planes."""
        rt = self.runtime
        count = self.n - first if count is None else int(count)
        groups = -(-count // 8)  # one work-item per 8 windows (float8 lanes)
        size = -(-groups // LOCAL_SIZE) * LOCAL_SIZE
        self.kernel.set_args(planes, np.int32(count), self._out, np.int32(self.n),
                             np.int32(first))
        rt.cl.enqueue_nd_range_kernel(rt.queue, self.kernel, (size,), (LOCAL_SIZE,))

    def __call__(self, planes) -> Peaks:
        self.enqueue(planes)
        return self.read()

    def read(self) -> Peaks:
        """The peaks of all windows (waits for the enqueued searches)."""
        f = self.runtime.read(self._out, (_FIELDS, self.n))
        return Peaks(dx=f[0], dy=f[1], height=f[2], ratio=f[3], valid=f[4] > 0.5,
                     alt_dx=np.stack([f[5], f[6]], 1), alt_dy=np.stack([f[7], f[8]], 1),
                     alt_height=np.stack([f[9], f[10]], 1))
