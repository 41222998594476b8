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
import functools

import numpy as np

from .gridfilters import (
    box_mean,
    correlate_nearest,
    dctn_ortho,
    idctn_ortho,
    maximum_nearest,
    median,
)
from .peak import TINY
from .windows import Grid

__all__ = ["STAT_FIELDS", "correlation_statistics_numpy", "StatisticsKernel",
           "wieneke_sigma", "peak_curvature", "sparse_term", "peak_width", "local_scatter",
           "filter_variance_factor", "Calibration", "CALIBRATIONS", "calibration_for",
           "locking_pattern", "lock_amplitude", "kept_share", "brightness_spread",
           "spread_factor", "KEPT_REFERENCE_VECTORS",
           "KEPT_LARGEST_VECTORS",
           "TERM_KEYS", "sigma_terms", "combine", "vector_sigma"]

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


def _fit3(cm, c0, cp, l0=None):
    """The 3-point Gaussian offset (a parabola's where a value is not positive, as the
    peak fit of :mod:`pairs_cl.peak`); NaN where neither has a maximum.  ``l0`` is
    ln ``c0`` where already computed (the statistics fit eight shifted pairs about one
    C0)."""
    with np.errstate(invalid="ignore", divide="ignore"):
        ok = (cm > TINY) & (c0 > TINY) & (cp > TINY)
        lm = np.log(np.where(ok, cm, 1.0))
        l0 = np.log(np.where(ok, c0, 1.0)) if l0 is None else l0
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
    if lag not in (0, 1):
        raise ValueError(f"wieneke_sigma: lag is 0 (S0) or 1 (S1), not {lag!r}")
    out = _wieneke(stats, (lag,))
    return out[0, 0], out[0, 1]


def _wieneke(stats: np.ndarray, lags=(0, 1)) -> np.ndarray:
    """:func:`wieneke_sigma` for each of ``lags``, (lags, 2 axes, n).  One small 3-point
    fit per row, not one over the stacked rows: arrays of a few hundred KB are several
    times slower per element here (fresh pages from the allocator), measured 1.1 against
    3.4 ms at 63^2 windows and 5.9 against 25 ms at 125^2."""
    st = np.asarray(stats, np.float64)
    c0 = st[0]
    with np.errstate(invalid="ignore", divide="ignore"):
        l0 = np.log(np.where(c0 > TINY, c0, 1.0))  # used only where c0 > TINY
    out = np.empty((len(lags), 2, st.shape[1]))
    for axis, (cm, cp, s0, s1) in enumerate((st[1:5], st[5:9])):
        for i, lag in enumerate(lags):
            s = (s0, s1)[lag]
            hi = _fit3(cm - s / 2, c0, cp + s / 2, l0)
            lo = _fit3(cm + s / 2, c0, cp - s / 2, l0)
            out[i, axis] = 0.5 * np.abs(hi - lo)
    return out


SCATTER_SMOOTHING = 5  # vectors: the box the squared deviations are averaged over


@dataclasses.dataclass(frozen=True)
class Calibration:
    """The constants of :func:`vector_sigma` for one method (docs/uncertainty.md).

    ``window``: the weight of the window term g max(σ_S1, ``s0_share`` σ_S0), g =
    min(1, |curvature|)^``curvature_exponent``; ``scatter``: the weight of the field's
    local scatter (before the final filter); with the final Wiener filter ``kept`` (the
    share of that variance the filter does not touch) and ``filtered_scatter`` (the
    filtered field's own scatter); the peak locking (:func:`locking_sigma`):
    ``lock_amplitude`` px exp(-``lock_width`` s^2) for the correlation peak's width s px,
    of the pattern sin(2π u / ``lock_period``) averaged over a window of footprint
    ``lock_footprint`` px; the kept share grows by
    ``kept_per_doubling`` per doubling of the field's number of vectors over
    :data:`KEPT_REFERENCE_VECTORS` (the filter keeps more long-wavelength error on a
    larger field: :func:`kept_share`); ``sparse``: the weight of the sparse-seeding term
    (:func:`sparse_term`, its smoothing ratio to the power ``sparse_exponent``); the
    random terms (window and scatter) grow in variance by (``spread_reference`` /
    ρ)^``spread_exponent`` where the brightness spread ρ of a window's particle images
    is below ``spread_reference`` (:func:`spread_factor`).  ``method`` names the preset it
    was fitted on."""

    method: str
    window: float
    scatter: float
    curvature_exponent: float = 0.5
    s0_share: float = 0.4
    kept: float = 0.0
    filtered_scatter: float = 0.0
    lock_amplitude: float = 0.0
    lock_width: float = 0.0
    lock_period: float = 1.0
    lock_footprint: float = 0.0
    kept_per_doubling: float = 0.0
    sparse: float = 0.0
    sparse_exponent: float = 1.0
    spread_reference: float = 0.0
    spread_exponent: float = 0.0


#: the calibrations, fitted (differential evolution on the largest |coverage - 68.3 %|
#: over the 21 synthetic conditions at 512 and 1024 px; bench/uncertainty_fit.py):
#: accurate's on seeds 1 and 2 and checked on the held-out seed 3 (since its sparse term;
#: before, seed 1 fitted, 2 the check), fast's on seed 1 and checked on 2 and 3
#: (docs/uncertainty.md); the one command
#: that refits them after a change of the method: ``python bench/uncertainty_fit.py
#: --preset NAME --write`` (~4-6 min).  accurate's kept share grows with the field's
#: number of vectors (kept_per_doubling, :func:`kept_share`).  accurate's lock width
#: (8.5 / px^2) and footprint (6 px) come from the regression of the unfiltered error on the pattern
#: against the truth of seed 1's 1-1.6 px particles, the same at both sizes (the
#: theory of an aliased Gaussian image: pi^2 = 9.9), its sparse exponent is 1 (the
#: smoothing's reach in grid steps; fitted, 0.59 was no better); the rest is fitted
CALIBRATIONS = {
    "accurate": Calibration(
        method="accurate", window=0.2753, scatter=1.406, curvature_exponent=0.5542,
        s0_share=0.4, kept=0.19, filtered_scatter=1.123, lock_amplitude=1.271,
        lock_width=8.5, lock_period=1.0, lock_footprint=6.0, kept_per_doubling=0.04071,
        sparse=1.852, sparse_exponent=1.0, spread_reference=0.5139, spread_exponent=2.904),
    "fast": Calibration(
        method="fast", window=1.418, scatter=0.486, curvature_exponent=2.581,
        lock_amplitude=0.118, lock_width=0.422, lock_period=2.0, lock_footprint=0.0),
}
CALIBRATION_SEEDS = (1, 2)
CHECK_SEEDS = ()


def _method(config):
    """What of a configuration the calibration depends on: everything but the
    uncertainty option itself, the validation and the output."""
    corr = config.correlation.replace(uncertainty="none")
    return (config.passes, corr, config.deformation, config.final_iterations,
            config.denoise)


def calibration_for(config) -> Calibration:
    """The calibration of the preset whose method ``config`` is (see :func:`_method`);
    for any other method the nearest: ``accurate``'s where the last pass is iterated or
    the field filtered, ``fast``'s otherwise (``Calibration.method`` says which)."""
    if config is None:
        return CALIBRATIONS["accurate"]
    return _calibration_of(config)


@functools.lru_cache(maxsize=1)
def _preset_methods() -> tuple:
    """(name, :func:`_method`) of every calibrated preset, built once (a preset's
    configuration takes ~1 ms to make: per pair, that was a tenth of ``fast``'s host
    arithmetic)."""
    from .presets import preset

    return tuple((name, _method(preset(name))) for name in CALIBRATIONS)


@functools.lru_cache(maxsize=32)
def _calibration_of(config) -> Calibration:
    key = _method(config)
    for name, method in _preset_methods():
        if method == key:
            return CALIBRATIONS[name]
    near = "accurate" if (config.final_iterations or config.denoise != "none") else "fast"
    return CALIBRATIONS[near]


def peak_curvature(stats: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """ln C- + ln C+ - 2 ln C0 along x and y: -1 / s^2 for a Gaussian peak of standard
    deviation s px (values clipped at :data:`~pairs_cl.peak.TINY`)."""
    st = np.log(np.maximum(np.asarray(stats, np.float64), TINY))
    return st[1] + st[2] - 2.0 * st[0], st[5] + st[6] - 2.0 * st[0]


@functools.lru_cache(maxsize=4)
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
    k = _quadratic_centre_kernel(2)
    dev = f - correlate_nearest(f, k)
    return np.sqrt(box_mean(dev**2, smoothing) / (1.0 - k[2, 2]))


def _fill(sigma: np.ndarray) -> np.ndarray:
    """NaN (no fit) replaced by the largest finite σ of its 3x3 neighbours, else the
    field's largest."""
    bad = ~np.isfinite(sigma)
    if not bad.any():
        return sigma
    top = np.nanmax(sigma) if (~bad).any() else np.nan
    near = maximum_nearest(np.where(bad, -np.inf, sigma), 3)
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
    out = idctn_ortho(dctn_ortho(x) * result.gain)
    return np.where(result.kept, x, out) if result.kept is not None else out


def peak_width(stats: np.ndarray, curvature=None) -> float:
    """The standard deviation s px of the field's correlation peak, from the median of
    its curvature along x and y (:func:`peak_curvature`, -1 / s^2 for a Gaussian
    peak): sqrt(2) times the particle image's (the image diameter d ~ 2 sqrt(2) s).
    NaN where no window has a peak; ``curvature`` is :func:`peak_curvature` of ``stats``
    where already computed."""
    k = np.concatenate(curvature if curvature is not None else peak_curvature(stats))
    k = k[np.isfinite(k) & (k < 0)]
    return float(np.sqrt(-1.0 / median(k))) if k.size else float("nan")


def _rms3(x: np.ndarray) -> np.ndarray:
    return np.sqrt(np.maximum(box_mean(x * x, 3), 0.0))


def locking_pattern(cal: Calibration, components, step, result=None):
    """The peak-locking pattern of each component (amplitude 1), its local RMS over 3x3
    vectors: sin(2π u / ``lock_period``) attenuated by exp(-2π^2 f^2 |grad u|^2 / P^2)
    for the window's footprint f = ``lock_footprint`` px (a window averages the pattern
    over the displacements inside it; the gradient is the field's), through the final
    filter's linear part where it ran (``result``)."""
    per, foot = cal.lock_period, cal.lock_footprint
    out = []
    for comp in components:
        c = np.nan_to_num(np.asarray(comp, np.float64))
        pattern = np.sin(2.0 * np.pi * c / per)
        if foot > 0.0 and min(c.shape) > 1:
            gy, gx = np.gradient(c, float(step[0]), float(step[1]))
            pattern *= np.exp(-2.0 * (np.pi * foot / per) ** 2 * (gx * gx + gy * gy))
        if result is not None and result.gain is not None:
            pattern = _filter_linear(result, pattern)
        out.append(_rms3(pattern))
    return out[0], out[1]


def lock_amplitude(cal: Calibration, width: float) -> float:
    """The peak-locking bias amplitude px for a correlation peak of width ``width`` px
    (:func:`peak_width`): ``lock_amplitude`` exp(-``lock_width`` width^2) - the
    aliasing of an under-sampled particle image falls as a Gaussian of its size."""
    if cal.lock_amplitude <= 0.0 or not np.isfinite(width):
        return 0.0
    return float(cal.lock_amplitude * np.exp(-cal.lock_width * width * width))


#: the numbers of vectors the kept share was fitted between: the 512 px and the 1024 px
#: fields of the calibration (61 x 61 and 125 x 125 vectors of 32 px windows every 8 px)
KEPT_REFERENCE_VECTORS = 61 * 61
KEPT_LARGEST_VECTORS = 125 * 125


def kept_share(cal: Calibration, vectors: int) -> float:
    """The share of the unfiltered terms' variance the filter keeps whatever its gains:
    ``kept`` + ``kept_per_doubling`` log2(n / KEPT_REFERENCE_VECTORS), n the field's
    number of vectors taken within the fitted range (:data:`KEPT_REFERENCE_VECTORS` to
    :data:`KEPT_LARGEST_VECTORS`: extrapolated to 2048 px the term made noise and loss
    77 % covered; held at the range's end, 72 %), the share within [0, 1].  The error
    the filter keeps is the long-wavelength part that the field's power cannot show (the
    flow's dominates there); a larger field has more of it (measured: 0.34 of the
    unfiltered error variance at 125^2 vectors against a variance factor of 0.22, 0.39
    against 0.32 at 61^2, clean)."""
    n = min(max(int(vectors), KEPT_REFERENCE_VECTORS), KEPT_LARGEST_VECTORS)
    doubling = np.log2(n / KEPT_REFERENCE_VECTORS)
    return float(np.clip(cal.kept + cal.kept_per_doubling * doubling, 0.0, 1.0))


def sparse_term(smoothing, step, scatter: np.ndarray, exponent: float = 1.0) -> np.ndarray:
    """The sparse-seeding term of one component: (``smoothing`` / step)^``exponent`` times
    the unfiltered field's local ``scatter`` (px), zeros where the predictor was not
    smoothed (``smoothing`` None, or 0 where the frames hold at least one particle image
    per vector cell).

    ``smoothing`` is the width (px, per vector) of the Gaussian the sparse-seeding
    smoothing (:mod:`pairs_cl.seeding`) applied to the last pass's predictor: the engine
    keeps it from the particle images it counted in frame A.  Where the vectors outnumber
    the particle images, the last pass measures the field only at the particles; between
    them the vector keeps the smoothed predictor's error, which no correlation statistic
    sees (the windows are well matched where they hold particles).  That error grows with
    the reach of the smoothing over the grid step and with how much the field changes
    from vector to vector (its local scatter: the flow's own structure and the error the
    coarser passes left)."""
    if smoothing is None:
        return np.zeros_like(scatter)
    mean_step = 0.5 * (float(step[0]) + float(step[1]))
    return (np.asarray(smoothing, np.float64) / mean_step) ** exponent * scatter


def brightness_spread(counts) -> np.ndarray | None:
    """The brightness spread of each window's particle images, (ny, nx): their effective
    number over their number, ``counts[0] / counts[1]`` (``counts`` the engine's
    ``field.counts``: :func:`pairs_cl.sparse_window.window_counts` of frame A's images
    weighted by their peak heights squared, (sum h^2)^2 / sum h^4, and unweighted): 1
    where every image is equally bright, less where a few bright ones stand among faint
    ones; NaN where a window holds no image, None without the counts."""
    if counts is None:
        return None
    eff, plain = (np.asarray(c, np.float64) for c in counts)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(plain >= 1.0, eff / plain, np.nan)


def spread_factor(cal: Calibration, spread) -> np.ndarray | float:
    """The factor of the random terms' variance for windows of brightness spread
    ``spread`` (:func:`brightness_spread`): max(1, ``spread_reference`` /
    spread)^``spread_exponent``; 1 where the spread is unknown (None, NaN) or the
    calibration has no such term.

    Why: pairs_cl.synthetic draws every particle image equally bright (the spread of its
    windows is 0.6-1: images merge, their sub-pixel positions differ); particles of
    lognormal diameters crossing a Gaussian light sheet at every depth (the independent
    renderer, and real recordings) give 0.45-0.6.  There a few bright images carry each
    window's correlation; overlapping windows share them, so the random error is
    correlated over more vectors than the windows' overlap makes it: the field's local
    scatter sees less of it and the final filter keeps more (docs/uncertainty.md, "The
    brightness spread")."""
    if spread is None or cal.spread_exponent == 0.0 or cal.spread_reference <= 0.0:
        return 1.0
    rho = np.nan_to_num(np.asarray(spread, np.float64), nan=np.inf)
    return np.maximum(1.0, cal.spread_reference / np.maximum(rho, 1e-3)) ** cal.spread_exponent


def sigma_terms(field, cal: Calibration) -> dict:
    """The per-vector terms :func:`vector_sigma` combines with ``cal``'s weights, each a
    pair (u, v) of (ny, nx) arrays: ``window`` max(σ_S1, s0_share σ_S0), ``kappa``
    |curvature| of the peak, ``scatter`` (the unfiltered field's local scatter),
    ``r`` (the filter's variance factor, 1 without it), ``filtered_scatter`` (zeros
    without the filter), ``pattern`` (:func:`locking_pattern`), ``sparse``
    (:func:`sparse_term`, zeros without the sparse-seeding smoothing), ``spread`` (the
    brightness spread of the particle images per window, :func:`brightness_spread` of
    ``field.counts``, NaN where the engine did not count them), ``width`` the field's
    peak width (float) and ``vectors`` the field's number of vectors (int)."""
    shp = field.grid.shape
    result = getattr(field, "denoised", None)
    raw_uv = getattr(field, "unfiltered", None)
    filtered = result is not None and result.gain is not None and raw_uv is not None
    raw = raw_uv if filtered else (field.u, field.v)
    s0, s1 = _wieneke(field.stats)
    kappa = peak_curvature(field.stats)
    r = filter_variance_factor(result) if filtered else np.ones(shp)
    zero = np.zeros(shp)
    scatter = tuple(local_scatter(c) for c in raw)
    smoothing = getattr(field, "seeding", None)
    spread = brightness_spread(getattr(field, "counts", None))
    spread = np.full(shp, np.nan) if spread is None else spread.reshape(shp)
    return {
        "window": tuple(np.fmax(b, cal.s0_share * a).reshape(shp)
                        for a, b in zip(s0, s1, strict=True)),
        "kappa": tuple(np.abs(k).reshape(shp) for k in kappa),
        "scatter": scatter,
        "r": (r, r),
        "filtered_scatter": (tuple(local_scatter(c) for c in (field.u, field.v))
                             if filtered else (zero, zero)),
        "pattern": locking_pattern(cal, (field.u, field.v), field.grid.step,
                                   result if filtered else None),
        "sparse": tuple(sparse_term(smoothing, field.grid.step, c, cal.sparse_exponent)
                        for c in scatter),
        "spread": (spread, spread),
        "width": peak_width(field.stats, kappa),
        "vectors": int(np.prod(shp)),
    }


#: the per-component terms of :func:`sigma_terms`, in :func:`combine`'s order
TERM_KEYS = ("window", "kappa", "scatter", "r", "filtered_scatter", "pattern", "sparse",
             "spread")


def combine(cal: Calibration, window, kappa, scatter, r, filtered_scatter, pattern,
            sparse, spread, width, vectors):
    """σ of one component from its :func:`sigma_terms` (arrays of any one shape; the
    :data:`TERM_KEYS`, then ``width`` and ``vectors``; ``spread`` may be None):

        σ² = share c ((window_weight g window)² + (scatter_weight scatter)²)
             + (filtered_scatter_weight filtered_scatter)² + (A pattern)²
             + (sparse_weight sparse)²,

    g = min(1, kappa)^curvature_exponent, share = k + (1 - k) r with k from
    :func:`kept_share` (1 without the filter: r = 1), c from :func:`spread_factor`, A
    from :func:`lock_amplitude`."""
    g = np.minimum(1.0, kappa) ** cal.curvature_exponent
    kept = kept_share(cal, vectors)
    share = (kept + (1.0 - kept) * r) * spread_factor(cal, spread)
    amp = lock_amplitude(cal, width)
    return np.sqrt(share * ((cal.window * g * window) ** 2 + (cal.scatter * scatter) ** 2)
                   + (cal.filtered_scatter * filtered_scatter) ** 2 + (amp * pattern) ** 2
                   + (cal.sparse * sparse) ** 2)


def vector_sigma(field, config=None) -> tuple[np.ndarray, np.ndarray]:
    """(σu, σv) px of every vector of ``field`` (the engine's last field, with ``stats``
    of its last pass), with the calibration of the method (:func:`calibration_for`):

        σ² = share c ((window g max(σ_S1, s0_share σ_S0))² + (scatter · local scatter)²)
             + (filtered_scatter · the filtered field's local scatter)² + σ_lock²
             + (sparse · (smoothing / step)^sparse_exponent · local scatter)²

    σ_S0, σ_S1 from :func:`wieneke_sigma`, g = min(1, |curvature|)^curvature_exponent
    (:func:`peak_curvature`), c from :func:`spread_factor` (the brightness spread of the
    window's particle images, ``field.counts``; 1 where the engine did not count them),
    the scatter from :func:`local_scatter`, σ_lock from
    :func:`locking_pattern` and :func:`lock_amplitude` (the bias amplitude from the
    particle image size the correlation peak measures), the last from
    :func:`sparse_term` (where the sparse-seeding smoothing acted, ``field.seeding`` its
    width px per vector).  Where the final Wiener filter
    ran (``field.denoised``, its :class:`~pairs_cl.denoise.WienerResult`, and
    ``field.unfiltered``, the field before it), the window term and the scatter are the
    unfiltered field's and ``share = kept + (1 - kept) r`` is the share of their
    variance that goes through the filter (r from :func:`filter_variance_factor`), the
    locking pattern goes through the filter too; without it share = 1 and the filtered
    scatter is 0.  docs/uncertainty.md says why each; a vector whose fit has no maximum
    takes the largest σ of its 3x3 neighbours, as does one whose window had no texture
    (a blank part of the frame, C0 = 0: its statistics are infinite; computed without
    numpy's 'invalid value' warnings, which would tell the user nothing)."""
    cal = calibration_for(config)
    with np.errstate(invalid="ignore", over="ignore", divide="ignore"):
        t = sigma_terms(field, cal)
        return tuple(_fill(combine(cal, *(t[k][i] for k in TERM_KEYS), t["width"],
                                   t["vectors"])) for i in (0, 1))
