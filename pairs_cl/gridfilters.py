"""Small filters of a vector field's grid in numpy alone, for the final filter
(:mod:`pairs_cl.denoise`) and the per-vector uncertainty (:mod:`pairs_cl.uncertainty`).

Importing any submodule of scipy costs a fresh process 0.3-1 s (``scipy.ndimage`` alone
0.45-0.63 s on 2 busy cores), more than the ``accurate`` preset's whole computation on a
1 MPx pair's grid of ~125 x 125 vectors, where these filters take milliseconds.  Each
function here gives what the scipy function it names gives, tested against it
(``tests/test_gridfilters.py``):

* :func:`box_mean` = ``ndimage.uniform_filter(x, size, mode="nearest")``, to the bit: the
  same running sum, in the same order;
* :func:`correlate_nearest` = ``ndimage.correlate(x, k, mode="nearest")``, to the bit:
  the same products summed in the same order (weights under DBL_EPSILON left out, as
  scipy does);
* :func:`gaussian_nearest` = ``ndimage.gaussian_filter(x, sigma, mode="nearest",
  axes=axes)`` (scipy's ``truncate=4``), to the bit: the same weights, folded the way scipy folds a
  symmetric kernel;
* :func:`maximum_nearest` = ``ndimage.maximum_filter(x, size, mode="nearest")``, exact
  (for arrays without NaN);
* :func:`erode_cross` = ``ndimage.binary_erosion(m, iterations=n,
  border_value=b)`` with the default (cross) structure, exact;
* :func:`dctn_ortho`, :func:`idctn_ortho` = ``scipy.fft.dctn`` / ``idctn`` (type 2,
  ``norm="ortho"``) through numpy's real FFT of twice the length: within ~1e-15 of the
  largest coefficient (the rounding of another FFT);
* :func:`median` = ``numpy.median(x)`` (of all the values), to the bit, without the
  ``numpy.ma`` import that ``numpy.median``'s NaN check makes (15-25 ms of a fresh
  process).

The arrays are 2-D (the grid); the boundary is scipy's ``nearest`` (the edge value
repeated) where there is one.
"""

from __future__ import annotations

import functools

import numpy as np

__all__ = ["box_mean", "correlate_nearest", "gaussian_nearest", "maximum_nearest",
           "erode_cross", "dctn_ortho", "idctn_ortho", "median"]

_EPS = np.finfo(np.float64).eps


def _lines(x: np.ndarray, axis: int) -> np.ndarray:
    """``x`` as float64 with ``axis`` first (a copy)."""
    return np.moveaxis(np.array(x, dtype=np.float64), axis, 0)


def _box_1d(x: np.ndarray, size: int, axis: int) -> np.ndarray:
    """scipy's ``uniform_filter1d`` (origin 0, mode nearest): the mean of the ``size``
    values from ``i - size // 2``, as scipy's running sum (``t`` the first window's sum
    from 0.0, then ``t += new - old``; each output ``t / size``), every line at once: the
    differences ``new - old`` are the same numbers whole-array, and ``cumsum`` adds them
    one after the other, as scipy's loop does."""
    lines = _lines(x, axis)
    before, after = size // 2, size - 1 - size // 2
    pad = np.concatenate([np.repeat(lines[:1], before, axis=0), lines,
                          np.repeat(lines[-1:], after, axis=0)], axis=0)
    steps = np.empty_like(lines)
    t = pad[0].copy()
    for j in range(1, size):
        t += pad[j]
    steps[0] = t
    np.subtract(pad[size:], pad[:-size], out=steps[1:])
    out = np.cumsum(steps, axis=0)
    out /= size
    return np.moveaxis(out, 0, axis)


def box_mean(x, size: int) -> np.ndarray:
    """The mean over ``size`` x ``size`` neighbours (``size`` >= 2), edge values repeated:
    ``scipy.ndimage.uniform_filter(x, size, mode="nearest")`` to the bit."""
    size = int(size)
    out = np.asarray(x, np.float64)
    for axis in range(out.ndim):
        out = _box_1d(out, size, axis)
    return out


def _pad_nearest(x: np.ndarray, before, after) -> np.ndarray:
    return np.pad(x, list(zip(before, after, strict=True)), mode="edge")


def correlate_nearest(x, weights) -> np.ndarray:
    """``sum_(a, b) w[a, b] x[i + a - ca, j + b - cb]`` for the centre (ca, cb) =
    (shape // 2) of ``weights``, edge values repeated:
    ``scipy.ndimage.correlate(x, weights, mode="nearest")`` to the bit (the products
    summed in the weights' C order, those with ``|w| <= DBL_EPSILON`` left out)."""
    x = np.asarray(x, np.float64)
    w = np.asarray(weights, np.float64)
    centre = [s // 2 for s in w.shape]
    pad = _pad_nearest(x, centre, [s - 1 - c for s, c in zip(w.shape, centre, strict=True)])
    out = np.zeros_like(x)
    for idx in np.ndindex(*w.shape):
        if abs(w[idx]) > _EPS:
            out += pad[tuple(slice(i, i + n) for i, n in zip(idx, x.shape, strict=True))] * w[idx]
    return out


def _gaussian_weights(sigma: float, radius: int) -> np.ndarray:
    """scipy's ``_gaussian_kernel1d(sigma, 0, radius)``."""
    x = np.arange(-radius, radius + 1)
    phi = np.exp(-0.5 / (sigma * sigma) * x**2)
    return phi / phi.sum()


def _symmetric_1d(x: np.ndarray, fw: np.ndarray, axis: int) -> np.ndarray:
    """scipy's ``correlate1d`` of a symmetric kernel ``fw`` (odd length, centre r):
    ``x[i] fw[r] + sum_(j = -r .. -1) (x[i + j] + x[i - j]) fw[r + j]``, the terms
    added in that order, edge values repeated."""
    lines = _lines(x, axis)
    n = lines.shape[0]
    r = len(fw) // 2
    pad = np.concatenate([np.repeat(lines[:1], r, axis=0), lines,
                          np.repeat(lines[-1:], r, axis=0)], axis=0)
    out = lines * fw[r]
    term = np.empty_like(out)
    for j in range(-r, 0):
        np.add(pad[r + j: r + j + n], pad[r - j: r - j + n], out=term)
        term *= fw[r + j]
        out += term
    return np.moveaxis(out, 0, axis)


def gaussian_nearest(x, sigma: float, axes) -> np.ndarray:
    """The Gaussian filter of standard deviation ``sigma`` (grid steps, radius
    ``int(4 sigma + 0.5)``) along ``axes``, edge values repeated:
    ``scipy.ndimage.gaussian_filter(x, sigma, mode="nearest", axes=axes)`` to the bit.
    (Several fields stacked along an axis left out of ``axes`` are filtered at once, each
    as on its own.)"""
    out = np.asarray(x, np.float64)
    # scipy's weights, reversed as its correlate1d takes them (a Gaussian is symmetric)
    fw = _gaussian_weights(float(sigma), int(4.0 * float(sigma) + 0.5))[::-1]
    for axis in axes:
        out = _symmetric_1d(out, fw, axis)
    return out


def maximum_nearest(x, size: int = 3) -> np.ndarray:
    """The largest of the ``size`` x ``size`` neighbours (from ``i - size // 2``), edge
    values repeated: ``scipy.ndimage.maximum_filter(x, size, mode="nearest")``."""
    x = np.asarray(x)
    size = int(size)
    before = [size // 2] * x.ndim
    pad = _pad_nearest(x, before, [size - 1 - size // 2] * x.ndim)
    out = None
    for idx in np.ndindex(*([size] * x.ndim)):
        part = pad[tuple(slice(i, i + n) for i, n in zip(idx, x.shape, strict=True))]
        out = part.copy() if out is None else np.maximum(out, part)
    return out


def erode_cross(mask, iterations: int, border_value: int = 0) -> np.ndarray:
    """``mask`` eroded ``iterations`` (>= 1) times by the cross (a point and its 4 (2-D)
    neighbours), the outside taken as ``border_value``:
    ``scipy.ndimage.binary_erosion(mask, iterations=iterations,
    border_value=border_value)``."""
    out = np.asarray(mask, bool).copy()
    border = bool(border_value)
    for _ in range(int(iterations)):
        pad = np.pad(out, 1, constant_values=border)
        core = tuple(slice(1, -1) for _ in range(out.ndim))
        eroded = pad[core].copy()
        for axis in range(out.ndim):
            for shift in (0, 2):
                idx = list(core)
                idx[axis] = slice(shift, shift + out.shape[axis])
                eroded &= pad[tuple(idx)]
        if np.array_equal(eroded, out):
            break  # the next erosions change nothing either
        out = eroded
    return out


@functools.lru_cache(maxsize=16)
def _dct_factors(n: int) -> tuple[np.ndarray, np.ndarray]:
    """The orthonormal DCT's scale c_k (sqrt(1/N), then sqrt(2/N)) times exp(-i pi k /
    2N) (forward), and times exp(+i pi k / 2N) with the zero-frequency term doubled
    (inverse, for ``irfft``)."""
    k = np.arange(n)
    c = np.full(n, np.sqrt(2.0 / n))
    c[0] = np.sqrt(1.0 / n)
    forward = c * np.exp(-0.5j * np.pi * k / n)
    inverse = c * np.exp(0.5j * np.pi * k / n)
    inverse[0] *= 2.0
    forward.flags.writeable = inverse.flags.writeable = False
    return forward, inverse


def _shape_along(n: int, ndim: int, axis: int) -> list[int]:
    shape = [1] * ndim
    shape[axis] = n
    return shape


def _dct_1d(x: np.ndarray, axis: int) -> np.ndarray:
    """The orthonormal DCT-II along ``axis``: X_k = c_k sum_n x_n cos(pi k (2n + 1) /
    2N), c_0 = sqrt(1 / N), c_k = sqrt(2 / N); the real part of
    c_k exp(-i pi k / 2N) RFFT(x, 2N)_k."""
    n = x.shape[axis]
    forward, _ = _dct_factors(n)
    spectrum = np.fft.rfft(x, n=2 * n, axis=axis)
    index = [slice(None)] * x.ndim
    index[axis] = slice(0, n)
    return (spectrum[tuple(index)] * forward.reshape(_shape_along(n, x.ndim, axis))).real


def _idct_1d(x: np.ndarray, axis: int) -> np.ndarray:
    """The inverse of :func:`_dct_1d` (the orthonormal DCT-III): x_n = sum_k c_k X_k
    cos(pi k (2n + 1) / 2N) = Re sum_k z_k exp(i pi k n / N) for z_k = c_k X_k
    exp(i pi k / 2N): N IRFFT(z, 2N)_n with z_0 doubled (``irfft`` counts the terms
    1..N-1 twice, their conjugates', and the zero-frequency term once)."""
    n = x.shape[axis]
    _, inverse = _dct_factors(n)
    z = x * inverse.reshape(_shape_along(n, x.ndim, axis))
    full = np.fft.irfft(z, n=2 * n, axis=axis)
    index = [slice(None)] * x.ndim
    index[axis] = slice(0, n)
    return full[tuple(index)] * n


def dctn_ortho(x) -> np.ndarray:
    """``scipy.fft.dctn(x, norm="ortho")`` (type 2, every axis)."""
    out = np.asarray(x, np.float64)
    for axis in range(out.ndim):
        out = _dct_1d(out, axis)
    return out


def idctn_ortho(x) -> np.ndarray:
    """``scipy.fft.idctn(x, norm="ortho")`` (the inverse of :func:`dctn_ortho`)."""
    out = np.asarray(x, np.float64)
    for axis in range(out.ndim):
        out = _idct_1d(out, axis)
    return out


def median(x):
    """``numpy.median(x)`` of all the values (at least one), by numpy's own steps (a
    partition at the middle and at the last place, the mean of the one or two middle
    values; NaN where there is one) without its ``numpy.ma`` import."""
    a = np.asarray(x)
    size = a.size
    kth = [size // 2 - 1, size // 2] if size % 2 == 0 else [(size - 1) // 2]
    inexact = np.issubdtype(a.dtype, np.inexact)
    if inexact:
        kth.append(-1)
    part = np.partition(a, kth, axis=None)
    half = size // 2
    out = np.mean(part[half: half + 1] if size % 2 else part[half - 1: half + 1], axis=0)
    if inexact and np.isnan(part[-1]):
        return part[-1]
    return out
