"""Per-vector uncertainty: the correlation statistics of the last pass's windows.

The statistic (Wieneke 2015, "PIV uncertainty quantification from correlation
statistics", Meas. Sci. Technol. 26 074002) is computed per window on the device, on the
frames the last pass correlated: those are deformed by the predictor, so the
correlation peak of a converged vector sits at shift 0, and the asymmetry of the
correlation about it is what the random error of the sub-pixel fit is made of.  With
``a``, ``b`` the window's pixels less their means, ``w`` the effective weighting window
and ``e`` a one-pixel step along x or y:

    C0 = sum w a b,   C+ = sum_i w_i a_i b_(i+e),   C- = sum_i w_i a_(i+e) b_i,
    dC_i = w_i (a_i b_(i+e) - a_(i+e) b_i),   d_i = dC_i - mean dC,
    S0^2 = sum_i d_i^2,   S1^2 = sum_i d_i sum_(j in the 3x3 around i) d_j

(all over sqrt(sum w a^2 sum w b^2)).  S0 is Wieneke's estimate of the spread of
sum dC, which takes the pixels' contributions as independent; S1 adds the covariances of
neighbouring pixels' contributions: the estimate of the variance of a sum of correlated
terms truncated at lag 1 (a particle image without its partner, a speck, makes
contributions of one sign over its whole image, which S0 misses).

:func:`correlation_statistics_numpy` is the reference; :class:`StatisticsKernel` runs
``uncertainty.cl``.  :func:`wieneke_sigma` propagates S0 or S1 through the 3-point
Gaussian estimator, and :func:`vector_sigma` turns the window statistics into the σ of
each final vector (see ``docs/uncertainty.md``).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .peak import TINY
from .windows import Grid

__all__ = ["STAT_FIELDS", "correlation_statistics_numpy", "StatisticsKernel",
           "wieneke_sigma", "peak_curvature", "local_scatter", "filter_variance_factor",
           "vector_sigma"]

#: the rows of a statistics array (9, n): C0, then C-, C+, S0, S1 along x and along y
STAT_FIELDS = ("c0", "cm_x", "cp_x", "s0_x", "s1_x", "cm_y", "cp_y", "s0_y", "s1_y")

_CHUNK = 1024  # windows per numpy block (bounded memory on large grids)


def statistics_grid(spec) -> tuple[Grid, np.ndarray]:
    """The grid and weight the statistics of a pass ``spec`` run on: its own, or for a
    window zero-padded in a larger FFT plane (``spec.weighting.support``) the window
    itself inside each plane (same centres), so that every sum and mean is the window's,
    as in the correlation."""
    grid, wspec = spec.grid, spec.weighting
    sup = wspec.support
    if sup is None or tuple(sup) == tuple(grid.window):
        return grid, wspec.array()
    (ph, pw), (sh, sw) = grid.window, sup
    inner = dataclasses.replace(grid, window=tuple(sup), y0=grid.y0 + (ph - sh) // 2,
                                x0=grid.x0 + (pw - sw) // 2)
    return inner, dataclasses.replace(wspec, window=tuple(sup), support=None).array()


def correlation_statistics_numpy(image_a, image_b, grid: Grid, weight: np.ndarray) -> np.ndarray:
    """The correlation statistics (9, n) float32 of every window of ``grid`` (rows
    :data:`STAT_FIELDS`), ``weight`` the effective weighting window (wh, ww)."""
    a_img = np.asarray(image_a, np.float64)
    b_img = np.asarray(image_b, np.float64)
    h, w = a_img.shape
    wh, ww = grid.window
    oy, ox = grid.origins()
    wgt = np.asarray(weight, np.float64)
    out = np.empty((len(STAT_FIELDS), grid.size), np.float64)
    for s in range(0, grid.size, _CHUNK):
        sl = slice(s, min(s + _CHUNK, grid.size))
        # the windows and one more row and column (clamped to the image), for i + e
        ys = np.minimum(oy[sl, None] + np.arange(wh + 1)[None], h - 1)
        xs = np.minimum(ox[sl, None] + np.arange(ww + 1)[None], w - 1)
        a = a_img[ys[:, :, None], xs[:, None, :]]
        b = b_img[ys[:, :, None], xs[:, None, :]]
        a -= a[:, :wh, :ww].mean(axis=(1, 2), keepdims=True)
        b -= b[:, :wh, :ww].mean(axis=(1, 2), keepdims=True)
        a0, b0 = a[:, :wh, :ww], b[:, :wh, :ww]
        energy = (wgt * a0 * a0).sum(axis=(1, 2)) * (wgt * b0 * b0).sum(axis=(1, 2))
        with np.errstate(divide="ignore"):
            scale = np.where(energy > 0, 1.0 / np.sqrt(energy), 0.0)
        rows = [(wgt * a0 * b0).sum(axis=(1, 2))]
        for ae, be in ((a[:, :wh, 1:], b[:, :wh, 1:]), (a[:, 1:, :ww], b[:, 1:, :ww])):
            plus = wgt * a0 * be  # a_i b_(i+e): C+
            minus = wgt * ae * b0  # a_(i+e) b_i: C-
            d = plus - minus
            d -= d.mean(axis=(1, 2), keepdims=True)
            # sum_i d_i sum_(j in the 3x3 around i, inside the window) d_j
            box = np.pad(d, ((0, 0), (1, 1), (1, 1)))
            near = sum(box[:, 1 + dy:1 + dy + wh, 1 + dx:1 + dx + ww]
                       for dy in (-1, 0, 1) for dx in (-1, 0, 1))
            rows += [minus.sum(axis=(1, 2)), plus.sum(axis=(1, 2)),
                     np.sqrt((d * d).sum(axis=(1, 2))),
                     np.sqrt(np.maximum((d * near).sum(axis=(1, 2)), 0.0))]
        out[:, sl] = np.stack(rows) * scale
    return out.astype(np.float32)


LOCAL_SIZE = 64  # fixed work-group size (a new size would trigger a PoCL recompile)


class StatisticsKernel:
    """Plan of ``uncertainty.cl`` for one grid and weighting: calling it with two device
    images returns the statistics (9, n) float32 host array."""

    def __init__(self, runtime, grid: Grid, weight: np.ndarray):
        self.runtime = runtime
        self.grid = grid
        wh, ww = grid.window
        program = runtime.program("uncertainty.cl", {"WH": wh, "WW": ww})
        self.kernel = runtime.cl.Kernel(program, "correlation_statistics")
        oy, ox = grid.origins()
        self._oy, self._ox = runtime.to_device(oy), runtime.to_device(ox)
        self._w = runtime.to_device(np.asarray(weight, np.float32).ravel())
        self._out = runtime.empty(len(STAT_FIELDS) * grid.size * 4)
        self._global = (-(-grid.size // LOCAL_SIZE) * LOCAL_SIZE,)

    def __call__(self, image_a, image_b) -> np.ndarray:
        rt = self.runtime
        h, w = self.grid.image_shape
        self.kernel.set_args(image_a, image_b, np.int32(w), np.int32(h), self._oy, self._ox,
                             self._w, np.int32(self.grid.size), self._out)
        rt.cl.enqueue_nd_range_kernel(rt.queue, self.kernel, self._global, (LOCAL_SIZE,))
        return rt.read(self._out, (len(STAT_FIELDS), self.grid.size))


def _fit3(cm, c0, cp):
    """The 3-point Gaussian offset (a parabola's where a value is not positive, as the
    peak fit of :mod:`pairs_cl.peak`); NaN where neither has a maximum."""
    with np.errstate(invalid="ignore", divide="ignore"):
        ok = (cm > TINY) & (c0 > TINY) & (cp > TINY)
        lm = np.log(np.where(ok, cm, 1.0))
        l0 = np.log(np.where(ok, c0, 1.0))
        lp = np.log(np.where(ok, cp, 1.0))
        den_g = 2.0 * (lm + lp - 2.0 * l0)
        den_p = 2.0 * (cm + cp - 2.0 * c0)
        g = np.where(den_g < 0, (lm - lp) / den_g, np.nan)
        p = np.where(den_p < 0, (cm - cp) / den_p, np.nan)
        return np.where(ok, g, p)


def wieneke_sigma(stats: np.ndarray, lag: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(σx, σy) px of each window from its statistics (:data:`STAT_FIELDS` rows): S/2
    (S0 for ``lag`` 0, S1 for 1) moved from C- to C+ and back through the 3-point
    Gaussian fit (a parabola where a value is not positive), half the spread of the two
    positions (Wieneke 2015); NaN where the fit has no maximum."""
    st = np.asarray(stats, np.float64)
    c0 = st[0]
    out = []
    for cm, cp, s0, s1 in (st[1:5], st[5:9]):
        s = s1 if lag else s0
        hi = _fit3(cm - s / 2, c0, cp + s / 2)
        lo = _fit3(cm + s / 2, c0, cp - s / 2)
        out.append(0.5 * np.abs(hi - lo))
    return out[0], out[1]


#: the calibration of :func:`vector_sigma`, fitted (largest |coverage - 68.3 %| over the
#: conditions and both sizes, a grid search) on seeds 1-2 at 512 and 1024 px of the
#: ``accurate`` preset for the conditions in CALIBRATION_CONDITIONS; the other seven
#: conditions and seeds >= 3 check it (docs/uncertainty.md, bench/uncertainty.py)
GAIN = 1.10  # the window term's weight (the iteration amplifies its random error)
S0_SHARE = 0.4  # the floor of S1 in units of S0 (an exact match makes S1 too small)
CURVATURE_EXPONENT = 0.5  # fixed, not fitted: σ in proportion to 1 / the peak's width
SCATTER_SHARE = 1.40  # the weight of the field's local scatter
SCATTER_SMOOTHING = 5  # vectors: the box the squared deviations are averaged over
#: the calibration of the method with the final Wiener filter (``PIVConfig.denoise =
#: 'wiener'``, the ``accurate`` preset as shipped) on top of the above, fitted the same
#: way on the same conditions and seeds (bench/uncertainty_fit.py)
THROUGH_GAIN = 0.80  # the weight of the unfiltered σ through the filter
KEPT = 0.30  # the share of the unfiltered error variance the filter does not touch
FILTERED_SCATTER = 1.40  # the weight of the filtered field's local scatter
#: the peak-locking fit's least t-value (:func:`peak_locking`)
LOCK_SIGNIFICANCE = 10.0
CALIBRATION_CONDITIONS = (
    "clean", "snr-10", "snr-5", "loss-25", "loss-40", "density-0.005", "density-0.01",
    "density-0.15", "diameter-1", "diameter-1.2", "diameter-5", "saturated-8bit", "gradient",
    "specks")
CALIBRATION_SEEDS = (1, 2)


def peak_curvature(stats: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """ln C- + ln C+ - 2 ln C0 along x and y: -1 / (2 s^2) for a Gaussian peak of standard
    deviation s px (values clipped at :data:`~pairs_cl.peak.TINY`)."""
    st = np.log(np.maximum(np.asarray(stats, np.float64), TINY))
    return st[1] + st[2] - 2.0 * st[0], st[5] + st[6] - 2.0 * st[0]


def _quadratic_centre_kernel(half: int = 2) -> np.ndarray:
    """The (2h+1)^2 stencil giving the centre value of a least-squares quadratic surface
    (a 2-D Savitzky-Golay filter)."""
    o = np.arange(-half, half + 1, dtype=float)
    yy, xx = np.meshgrid(o, o, indexing="ij")
    x, y = xx.ravel(), yy.ravel()
    design = np.stack([np.ones_like(x), x, y, x * x, x * y, y * y], axis=1)
    return np.linalg.pinv(design)[0].reshape(xx.shape)


def local_scatter(f: np.ndarray, smoothing: int = SCATTER_SMOOTHING) -> np.ndarray:
    """The field's local deviation from a quadratic surface fitted to each vector's 5x5
    neighbours (a smooth flow is locally quadratic; an error that changes from vector to
    vector is not), its square averaged over ``smoothing`` x ``smoothing`` vectors and
    scaled by 1 / (1 - k0) for the fit's own share of the deviation; px, the shape of
    ``f``."""
    from scipy import ndimage

    k = _quadratic_centre_kernel(2)
    dev = f - ndimage.correlate(f, k, mode="nearest")
    return np.sqrt(ndimage.uniform_filter(dev**2, smoothing, mode="nearest") / (1.0 - k[2, 2]))


def _fill(sigma: np.ndarray) -> np.ndarray:
    """NaN (no fit) replaced by the largest finite σ of its 3x3 neighbours, else the
    field's largest."""
    bad = ~np.isfinite(sigma)
    if not bad.any():
        return sigma
    from scipy import ndimage

    top = np.nanmax(sigma) if (~bad).any() else np.nan
    near = ndimage.maximum_filter(np.where(bad, -np.inf, sigma), 3, mode="nearest")
    return np.where(bad, np.where(np.isfinite(near), near, top), sigma)


def _through_squares(x: np.ndarray, axis: int) -> np.ndarray:
    """``sum_k x_k phi_k(i)^2`` along ``axis`` for the orthonormal DCT-II basis phi_k:
    phi_k(i)^2 = c_k^2 (1 + cos(pi k (2i + 1) / n)) / 2, the cosine sum an FFT of length
    2n at the odd indices (numpy's FFT: no BLAS, whose threads fight the OpenCL
    runtime's for the cores)."""
    n = x.shape[axis]
    shape = [1] * x.ndim
    shape[axis] = n
    c2 = np.full(n, 2.0 / n)
    c2[0] = 1.0 / n
    a = x * c2.reshape(shape)
    spectrum = np.fft.ifft(a, n=2 * n, axis=axis) * (2 * n)
    odd = np.take(spectrum.real, np.arange(1, 2 * n, 2), axis=axis)
    return 0.5 * (a.sum(axis=axis, keepdims=True) + odd)


def filter_variance_factor(result, shaped: bool = True) -> np.ndarray:
    """The share of a vector's random-error variance that the Wiener filter of
    :func:`pairs_cl.denoise.wiener_field` lets through, per vector (ny, nx).

    The filter is linear once its gains ``g_k`` are known: the filtered error at vector
    i is sum_k g_k c_k phi_k(i) for the error's DCT coefficients c_k, whose variance is
    sum_k g_k^2 S_k phi_k(i)^2 for an error spectrum S_k (the coefficients of a
    stationary error are nearly uncorrelated), over sum_k S_k phi_k(i)^2 before.  S_k is
    the measured power capped at the noise floor (``shaped``: a PIV error is correlated
    over a window, so its spectrum falls at short wavelengths where the power shows it,
    and is flat under the floor where the signal dominates), or flat (white).  1 where
    the filter gave the vector back unchanged or did not run."""
    ny, nx = result.u.shape
    if result.gain is None:
        return np.ones((ny, nx))
    if shaped:
        spectrum = np.minimum(result.power, result.noise**2)
    else:
        spectrum = np.ones((ny, nx))
    def both_axes(x):
        return _through_squares(_through_squares(x, 0), 1)

    through = both_axes(result.gain**2 * spectrum)
    total = both_axes(spectrum)
    with np.errstate(invalid="ignore", divide="ignore"):
        factor = np.clip(through / total, 0.0, 1.0)
    factor[~np.isfinite(factor)] = 1.0
    if result.kept is not None:
        factor[result.kept] = 1.0
    return factor


def _filter_linear(result, x: np.ndarray) -> np.ndarray:
    """``x`` through the filter's linear part: DCT-II, times the gains, inverse (the
    vectors the filter gave back unchanged keep ``x``)."""
    from scipy import fft

    out = fft.idctn(fft.dctn(x, norm="ortho") * result.gain, norm="ortho")
    return np.where(result.kept, x, out) if result.kept is not None else out


def peak_locking(result, unfiltered, filtered) -> tuple[np.ndarray, np.ndarray]:
    """(σu, σv) px: the peak-locking bias that the filter keeps, per vector.

    A displacement biased towards whole pixels errs by ``A s(u)``, ``s = -sin(2π u)``
    (for 1 px particles ``A`` ≈ 0.034 px on the synthetic vortex, 0.0006 px for 2.5 px
    ones).  The filter removes the short-wavelength part of that pattern, so what it took
    away (``unfiltered - filtered``) holds ``A (s - F s)``: ``A`` is its regression on
    ``s - F s`` (u and v together, over the vectors the filter changed; 0 where the
    pattern is not there to see - a uniform flow -, where ``A`` < 0 - not a pull towards
    whole pixels - or where it is less than :data:`LOCK_SIGNIFICANCE` times its
    independent-sample standard error), and the bias left in the filtered field is
    ``A F s``, its local RMS over 3x3 vectors the σ."""
    from scipy import ndimage

    zero = np.zeros(filtered[0].shape)
    if result.gain is None:
        return zero, zero
    use = ~result.kept if result.kept is not None else np.ones(zero.shape, bool)
    num = den = 0.0
    kept, resid = [], []
    for raw, flt in zip(unfiltered, filtered, strict=True):
        s = -np.sin(2.0 * np.pi * np.nan_to_num(flt))
        fs = _filter_linear(result, s)
        w = (s - fs)[use]
        d = np.nan_to_num((raw - flt)[use])
        num += float(np.sum(d * w))
        den += float(np.sum(w * w))
        kept.append(fs)
        resid.append((d, w))
    if den <= 0.0:
        return zero, zero
    amp = num / den
    n = sum(d.size for d, _ in resid)
    noise = np.sqrt(sum(float(np.sum((d - amp * w) ** 2)) for d, w in resid) / max(n - 1, 1))
    # peak locking pulls towards whole pixels (amp > 0); the residuals are correlated
    # over ~10 vectors (the windows' overlap, the filter), so 3 standard errors of the
    # fit are ~10 of the independent-sample one (measured: 1-1.6 px particles 10-31,
    # the other conditions -6 to 8)
    if amp <= 0.0 or amp < LOCK_SIGNIFICANCE * noise / np.sqrt(den):
        return zero, zero
    return tuple(np.sqrt(ndimage.uniform_filter((amp * fs) ** 2, 3, mode="nearest"))
                 for fs in kept)


def _unfiltered_sigma(stats, u, v, shp) -> tuple[np.ndarray, np.ndarray]:
    """(σu, σv) of the unfiltered field (u, v): the window term and the local scatter
    with GAIN, S0_SHARE and SCATTER_SHARE (NaN where the fit has no maximum)."""
    out = []
    for s0, s1, curv, comp in zip(wieneke_sigma(stats, 0), wieneke_sigma(stats, 1),
                                   peak_curvature(stats), (u, v), strict=True):
        window = np.fmax(s1, S0_SHARE * s0).reshape(shp)
        g = np.minimum(1.0, np.abs(curv)).reshape(shp) ** CURVATURE_EXPONENT
        out.append(np.hypot(GAIN * g * window, SCATTER_SHARE * local_scatter(comp)))
    return out[0], out[1]


def vector_sigma(field, config=None) -> tuple[np.ndarray, np.ndarray]:
    """(σu, σv) px of every vector of ``field`` (the engine's last field, with ``stats``
    of its last pass) without the final filter:

        σ_raw = sqrt((GAIN g max(σ_S1, S0_SHARE σ_S0))^2 + (SCATTER_SHARE scatter)^2),
        g = min(1, |curvature|)^CURVATURE_EXPONENT,

    σ_S0, σ_S1 from :func:`wieneke_sigma`, the curvature from :func:`peak_curvature`
    and the scatter from :func:`local_scatter`; where the final Wiener filter ran
    (``field.denoised``, its :class:`~pairs_cl.denoise.WienerResult`, and
    ``field.unfiltered``, the field before it), σ_raw of the unfiltered field goes
    through the filter, and the filtered field's own scatter and the peak locking the
    filter keeps are added:

        σ = sqrt((THROUGH_GAIN σ_raw)^2 (KEPT + (1 - KEPT) r)
                 + (FILTERED_SCATTER scatter_filtered)^2 + σ_lock^2),

    r the share of a random error's variance that the filter lets through
    (:func:`filter_variance_factor`), KEPT the share of the error it does not touch
    (bias that varies slowly) and σ_lock from :func:`peak_locking`;
    docs/uncertainty.md says why each."""
    shp = field.grid.shape
    result = getattr(field, "denoised", None)
    raw_uv = getattr(field, "unfiltered", None)
    if result is None or result.gain is None or raw_uv is None:
        raw = _unfiltered_sigma(field.stats, field.u, field.v, shp)
        return _fill(raw[0]), _fill(raw[1])
    raw = _unfiltered_sigma(field.stats, raw_uv[0], raw_uv[1], shp)
    share = KEPT + (1.0 - KEPT) * filter_variance_factor(result)
    lock = peak_locking(result, raw_uv, (field.u, field.v))
    out = [np.sqrt((THROUGH_GAIN * r) ** 2 * share
                   + (FILTERED_SCATTER * local_scatter(comp)) ** 2 + pl**2)
           for r, comp, pl in zip(raw, (field.u, field.v), lock, strict=True)]
    return _fill(out[0]), _fill(out[1])
