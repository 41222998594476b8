"""Vector validation: median tests, peak tests, second-peak substitution, replacement.

Tests, in order: vectors without a peak; the peak-ratio and peak-height tests (if set);
the median test over the (2r+1)^2 neighbourhood (r = ``radius``) of the vectors still
valid - normalized (Westerweel & Scarano 2005: ``|u - med| / (median residual + eps)``
per component, the norm of both compared with ``threshold``) or classic (``|u - med|``
in px).  Rejected vectors may take their second or third correlation peak if that one
passes the median test against the same neighbourhood; the rest are replaced by the mean
(or inverse-distance weighted mean) of their valid 3x3 neighbours, sweeping outwards until
every hole is filled.  Windows without an image signal (at the camera-noise floor,
:mod:`pairs_cl.texture`) are left out of the neighbourhoods and filled from valid vectors
only (``no_signal`` of :func:`validate`; the engine marks them on its final field with
:func:`mark_no_signal`).  The final field, once filtered, can be swept with the same
median test again (:func:`sweep_final`, ``ValidationConfig.final_sweeps``): its vectors
of weak correlation (:func:`weak_correlation`) and its fills that fail it take their
neighbours' median.  The grid is small, so this stage runs on
the host, but for the neighbourhood medians: :class:`MedianStats` runs those on the
device (``median.cl``) and the numpy functions here are its reference.

Flags (bit mask, per vector): 1 no peak, 2 median test, 4 replaced, 8 peak ratio,
16 peak height, 32 substituted by another correlation peak, 64 masked, 128 no signal (the
window's image texture at the noise floor: ``ValidationConfig.signal_min``).  A vector is
valid (:func:`rejected` false: the valid fraction, the exports' and plots' valid state, the
sparse smoothing's trusted vectors) unless it is replaced (4), without signal (128), or
failed a test (1, 2, 8, 16) and was not substituted (32); a substitute that a later test
replaced carries 32 | 4 | 2.
"""

from __future__ import annotations

import numpy as np

from .config import ValidationConfig

__all__ = [
    "FLAG_NO_PEAK",
    "FLAG_MEDIAN",
    "FLAG_REPLACED",
    "FLAG_PEAK_RATIO",
    "FLAG_PEAK_HEIGHT",
    "FLAG_SUBSTITUTED",
    "FLAG_MASKED",
    "FLAG_NO_SIGNAL",
    "FLAG_MEANINGS",
    "normalized_median_residual",
    "validate",
    "mark_no_signal",
    "measured",
    "sweep_final",
    "weak_correlation",
    "replace_outliers",
    "rejected",
    "valid_fraction",
    "MOSTLY_INVALID",
    "MedianStats",
    "median_stats_numpy",
]

FLAG_NO_PEAK = np.uint8(1)  # blank window or no positive correlation peak
FLAG_MEDIAN = np.uint8(2)  # rejected by the median test
FLAG_REPLACED = np.uint8(4)  # value replaced by the average of valid neighbours
FLAG_PEAK_RATIO = np.uint8(8)  # first-to-second peak ratio below the minimum
FLAG_PEAK_HEIGHT = np.uint8(16)  # correlation peak below the minimum height
FLAG_SUBSTITUTED = np.uint8(32)  # value taken from the second or third correlation peak
FLAG_MASKED = np.uint8(64)  # window (mostly) masked: no vector
FLAG_NO_SIGNAL = np.uint8(128)  # the window's image is at the noise floor: nothing to measure
FLAG_MEANINGS = {1: "no_peak", 2: "median_test", 4: "replaced", 8: "peak_ratio",
                 16: "peak_height", 32: "substituted", 64: "masked", 128: "no_signal"}
_REJECTING = FLAG_NO_PEAK | FLAG_MEDIAN | FLAG_PEAK_RATIO | FLAG_PEAK_HEIGHT | FLAG_NO_SIGNAL
#: A field whose share of valid vectors (outside masked windows) is below this is flagged
#: as mostly invalid (the result's ``mostly_invalid`` attribute and a warning).
MOSTLY_INVALID = 0.5


def rejected(flags) -> np.ndarray:
    """The vectors that failed a test and were not rescued by another correlation peak
    (whether replaced or not), and every replaced vector: a window without signal is
    never rescued, and a substituted vector that a later test replaced
    (:func:`sweep_final`, the filter's median test: flags 32 | 4 | 2) is no longer the
    peak that rescued it."""
    flags = np.asarray(flags)
    return (((flags & _REJECTING) != 0) & ((flags & FLAG_SUBSTITUTED) == 0)
            | ((flags & (FLAG_NO_SIGNAL | FLAG_REPLACED)) != 0))


def measured(flags) -> np.ndarray:
    """The vectors that stand as measured: neither :func:`rejected` (a second-peak
    substitute counts as measured) nor masked."""
    flags = np.asarray(flags)
    return ~rejected(flags) & ((flags & FLAG_MASKED) == 0)


def valid_fraction(flags) -> float:
    """The share of vectors outside masked windows that passed validation (substituted
    ones count as valid unless replaced later: :func:`rejected`); NaN when every window
    is masked."""
    flags = np.asarray(flags)
    live = (flags & FLAG_MASKED) == 0
    n = int(np.count_nonzero(live))
    return float(np.count_nonzero(live & ~rejected(flags)) / n) if n else float("nan")


def _neighbours(a: np.ndarray, radius: int) -> np.ndarray:
    """(k, ..., ny, nx) stack of the neighbours of each element of ``a`` (..., ny, nx) over
    its last two axes (NaN outside), centre excluded, in row-major order of the offsets."""
    *lead, ny, nx = a.shape
    pad = np.full((*lead, ny + 2 * radius, nx + 2 * radius), np.nan)
    pad[..., radius:radius + ny, radius:radius + nx] = a
    offsets = [(dy, dx) for dy in range(-radius, radius + 1) for dx in range(-radius, radius + 1)
               if dy or dx]
    out = np.empty((len(offsets), *a.shape))
    for k, (dy, dx) in enumerate(offsets):
        out[k] = pad[..., radius + dy:radius + dy + ny, radius + dx:radius + dx + nx]
    return out


# the optimal 19-comparator sorting network of 8 inputs (Knuth, TAOCP vol. 3, 5.3.4): the
# 3x3 neighbourhood's 8 neighbours sorted by 38 whole-array minimum/maximum operations
# instead of one small sort per vector
_NETWORK8 = ((0, 2), (1, 3), (4, 6), (5, 7), (0, 4), (1, 5), (2, 6), (3, 7), (0, 1), (2, 3),
             (4, 5), (6, 7), (2, 4), (3, 5), (1, 4), (3, 6), (1, 2), (3, 4), (5, 6))


def _sort0(s: np.ndarray) -> np.ndarray:
    """``s`` sorted along axis 0 (its rows reused as scratch)."""
    if s.shape[0] != 8:
        return np.sort(s, axis=0)
    rows = list(s)
    spare = np.empty_like(s[0])
    for i, j in _NETWORK8:
        np.minimum(rows[i], rows[j], out=spare)
        np.maximum(rows[i], rows[j], out=rows[j])
        rows[i], spare = spare, rows[i]
    return np.stack(rows)


def _nanmedian(stack: np.ndarray) -> np.ndarray:
    """Median over axis 0 ignoring NaN (NaN where all are NaN): the missing values become
    +inf and sort last, the median is taken at the count of the others."""
    missing = np.isnan(stack)
    cnt = stack.shape[0] - np.count_nonzero(missing, axis=0)
    srt = _sort0(np.where(missing, np.inf, stack))
    lo = np.maximum((cnt - 1) // 2, 0)[None]
    hi = np.minimum(cnt // 2, stack.shape[0] - 1)[None]
    med = 0.5 * (np.take_along_axis(srt, lo, 0) + np.take_along_axis(srt, hi, 0))[0]
    return np.where(cnt > 0, med, np.nan)


def median_stats_numpy(u, v, radius, valid):
    """Per vector and component: the neighbours' median and median absolute residual
    (both components in one stack)."""
    nb = _neighbours(np.where(valid, np.stack([u, v]), np.nan), radius)
    med = _nanmedian(nb)
    res = _nanmedian(np.abs(nb - med[None]))
    return [(med[0], res[0]), (med[1], res[1])]


class MedianStats:
    """Plan of ``median.cl``: the neighbours' medians and median absolute residuals of
    :func:`validate` for one grid shape and radius, on the device (float64 where the
    device has it, then equal to the numpy reference).

    ``MedianStats(runtime, (ny, nx), radius)(u, v, radius, valid)`` returns the
    ``[(median u, residual u), (median v, residual v)]`` of ``median_stats_numpy``; vectors that
    are valid must be finite (:func:`validate` makes them so).
    """

    LOCAL_SIZE = 64  # fixed work-group size (a new size would trigger a PoCL recompile)

    def __init__(self, runtime, shape, radius: int):
        self.rt = runtime
        self.shape = (int(shape[0]), int(shape[1]))
        self.radius = int(radius)
        fp64 = "cl_khr_fp64" in runtime.device.extensions
        self.dtype = np.dtype(np.float64 if fp64 else np.float32)
        prog = runtime.program("median.cl", {"R": self.radius, "PAIRS_FP64": int(fp64)})
        self.kernel = runtime.cl.Kernel(prog, "median_stats")
        n = self.shape[0] * self.shape[1]
        size = self.dtype.itemsize
        self._u, self._v = runtime.empty(n * size), runtime.empty(n * size)
        self._valid = runtime.empty(n)
        self._out = runtime.empty(4 * n * size)
        self._global = (-(-n // self.LOCAL_SIZE) * self.LOCAL_SIZE,)

    def __call__(self, u, v, radius, valid):
        if int(radius) != self.radius or np.shape(u) != self.shape:
            raise ValueError(f"plan for radius {self.radius} and shape {self.shape}; got "
                             f"radius {radius} and shape {np.shape(u)}")
        rt = self.rt
        rt.write(self._u, np.asarray(u, self.dtype))
        rt.write(self._v, np.asarray(v, self.dtype))
        rt.write(self._valid, np.asarray(valid, np.uint8))
        ny, nx = self.shape
        self.kernel(rt.queue, self._global, (self.LOCAL_SIZE,), self._u, self._v, self._valid,
                    np.int32(nx), np.int32(ny), self._out)
        out = rt.read(self._out, (4, ny, nx), self.dtype).astype(np.float64, copy=False)
        return [(out[0], out[1]), (out[2], out[3])]


def _residual(u, v, stats, method: str, eps: float):
    (mu, ru), (mv, rv) = stats
    if method == "classic":
        return np.hypot(u - mu, v - mv)
    return np.hypot((u - mu) / (ru + eps), (v - mv) / (rv + eps))


def normalized_median_residual(u, v, *, radius: int = 1, eps: float = 0.1, valid=None):
    """The normalized median residual of each vector (NaN where no neighbour is valid)."""
    u = np.asarray(u, float)
    v = np.asarray(v, float)
    valid = np.ones(u.shape, bool) if valid is None else np.asarray(valid, bool)
    return _residual(u, v, median_stats_numpy(u, v, radius, valid), "median", eps)


_DIST_WEIGHTS = {(dy, dx): 1.0 / np.hypot(dy, dx) for dy in (-1, 0, 1) for dx in (-1, 0, 1)
                 if dy or dx}


def replace_outliers(u, v, bad, *, weighted: bool = False):
    """Replace the vectors where ``bad`` by the mean (or inverse-distance weighted mean) of
    their valid 3x3 neighbours, sweeping outwards until every hole is filled.  A field
    with no valid vector has nothing to fill from: it comes back all NaN (never made-up
    zeros).  Each sweep fills, from the values before it, every hole (of u or
    v, NaN included) that has a valid neighbour; only the holes are visited."""
    u = np.where(bad, np.nan, np.asarray(u, float))
    v = np.where(bad, np.nan, np.asarray(v, float))
    if np.all(np.isnan(u) | np.isnan(v)):
        return np.full_like(u, np.nan), np.full_like(v, np.nan)
    order = [(dy, dx) for dy in (-1, 0, 1) for dx in (-1, 0, 1) if dy or dx]
    wts = np.array([_DIST_WEIGHTS[o] if weighted else 1.0 for o in order])
    ody = np.array([o[0] for o in order])[:, None]
    odx = np.array([o[1] for o in order])[:, None]
    ny, nx = u.shape
    uv = np.full((2, ny + 2, nx + 2), np.nan)  # a NaN frame: no neighbours outside
    uv[0, 1:-1, 1:-1] = u
    uv[1, 1:-1, 1:-1] = v
    hy, hx = np.nonzero(np.isnan(u) | np.isnan(v))
    hy, hx = hy + 1, hx + 1
    for _ in range(max(u.shape) + 1):
        if hy.size == 0:
            break
        nb = uv[:, hy[None, :] + ody, hx[None, :] + odx]  # (2, 8, holes)
        ok = ~np.isnan(nb)
        wsum = np.einsum("k,ckn->cn", wts, ok)
        mean = np.einsum("k,ckn->cn", wts, np.where(ok, nb, 0.0)) / np.maximum(wsum, 1e-30)
        cur = uv[:, hy, hx]
        cur = np.where(np.isnan(cur) & (wsum > 0), mean, cur)
        uv[:, hy, hx] = cur
        left = np.isnan(cur).any(axis=0)
        hy, hx = hy[left], hx[left]
    return uv[0, 1:-1, 1:-1].copy(), uv[1, 1:-1, 1:-1].copy()


def validate(u, v, no_peak, config: ValidationConfig, *, ratio=None, height=None,
             alternatives=(), masked=None, median_stats=None, no_signal=None):
    """Validate a vector field; returns ``(u, v, flags)`` with outliers replaced (with
    ``config.replacement == 'none'`` kept as measured, NaN where there was no peak; see
    :func:`rejected` for the vectors that failed).

    Parameters
    ----------
    u, v : ndarray (ny, nx)
        The measured field, px.
    no_peak : ndarray of bool (ny, nx)
        Vectors without a valid correlation peak (always replaced).
    config : ValidationConfig
    ratio, height : ndarray (ny, nx), optional
        Peak ratio and height, for the peak tests.
    alternatives : sequence of (u, v) pairs of (ny, nx) arrays
        The field from the second, third... correlation peaks (NaN where there is none),
        for substitution.
    masked : ndarray of bool (ny, nx), optional
        Vectors in masked regions: flagged, excluded from the tests' neighbourhoods and
        filled from their neighbours (so the next pass's predictor stays continuous; the
        engine blanks them in its result).
    median_stats : callable, optional
        What computes the median test's neighbourhood statistics: a :class:`MedianStats`
        plan, or by default the numpy reference.
    no_signal : ndarray of bool (ny, nx), optional
        Windows without an image signal (:meth:`pairs_cl.texture.SignalMap.no_signal`):
        flagged, left out of the tests' neighbourhoods, never substituted, and filled
        from their valid neighbours (NaN with ``replacement = 'none'``, as a vector
        without a peak).
    """
    u = np.asarray(u, float)
    v = np.asarray(v, float)
    masked = np.zeros(u.shape, bool) if masked is None else np.asarray(masked, bool)
    no_peak = (np.asarray(no_peak, bool) | ~np.isfinite(u) | ~np.isfinite(v)) & ~masked
    flags = np.zeros(u.shape, np.uint8)
    flags[no_peak] |= FLAG_NO_PEAK
    flags[masked] |= FLAG_MASKED
    if no_signal is not None:
        no_signal = np.asarray(no_signal, bool) & ~masked
        flags[no_signal] |= FLAG_NO_SIGNAL
        no_peak = no_peak | no_signal
    bad = no_peak.copy()
    if config.peak_ratio_min is not None and ratio is not None:
        low = (np.asarray(ratio) < config.peak_ratio_min) & ~bad & ~masked
        flags[low] |= FLAG_PEAK_RATIO
        bad |= low
    if config.peak_height_min is not None and height is not None:
        low = (np.asarray(height) < config.peak_height_min) & ~bad & ~masked
        flags[low] |= FLAG_PEAK_HEIGHT
        bad |= low
    if config.method != "none":
        good = ~bad & ~masked
        stats = (median_stats or median_stats_numpy)(u, v, config.radius, good)
        r = _residual(u, v, stats, config.method, config.eps)
        outlier = (r > config.threshold) & good
        flags[outlier] |= FLAG_MEDIAN
        bad |= outlier
        for au, av in list(alternatives)[: config.substitute_peaks]:
            cand = bad & ~no_peak & ~masked & np.isfinite(au) & np.isfinite(av)
            if not cand.any():
                break
            ok = cand & (_residual(au, av, stats, config.method, config.eps) <= config.threshold)
            u = np.where(ok, au, u)
            v = np.where(ok, av, v)
            flags[ok] |= FLAG_SUBSTITUTED
            bad &= ~ok
    holes = bad | masked
    if config.replacement == "none":
        u = np.where(no_peak, np.nan, u)
        v = np.where(no_peak, np.nan, v)
    elif holes.any():
        u, v = replace_outliers(u, v, holes, weighted=config.replacement == "weighted")
        flags[bad & np.isfinite(u) & np.isfinite(v)] |= FLAG_REPLACED
    return u, v, flags


def mark_no_signal(u, v, flags, no_signal, config: ValidationConfig):
    """The final field ``(u, v, flags)`` with its windows without an image signal
    (``no_signal``, bool) flagged :data:`FLAG_NO_SIGNAL` and, with every other rejected
    vector, filled again from the valid vectors only (so no vector is filled from a
    window that measured nothing); with ``replacement = 'none'`` they become NaN.
    Returns new ``(u, v, flags)``."""
    flags = np.array(flags, np.uint8)
    masked = (flags & FLAG_MASKED) > 0
    ns = np.asarray(no_signal, bool) & ~masked
    flags[ns] |= FLAG_NO_SIGNAL
    if config.replacement == "none":
        return np.where(ns, np.nan, u), np.where(ns, np.nan, v), flags
    # a window without signal is filled even if another of its peaks had passed
    # (rejected() counts every FLAG_NO_SIGNAL)
    u, v = replace_outliers(u, v, rejected(flags) | masked,
                            weighted=config.replacement == "weighted")
    flags[ns & np.isfinite(u) & np.isfinite(v)] |= FLAG_REPLACED
    return u, v, flags


#: The final sweeps judge the measured vectors whose correlation is weak: peak ratio below
#: SWEEP_RATIO or peak height below SWEEP_HEIGHT times the field's median
#: (docs/presets.md, "The final sweeps": judging every vector smooths real 32 px
#: structures away, judging the replaced ones too costs 4 % on them).
SWEEP_RATIO = 2.0
SWEEP_HEIGHT = 0.5


def weak_correlation(ratio, height) -> np.ndarray:
    """Bool: the vectors whose correlation peak is weak (peak ratio below
    :data:`SWEEP_RATIO` or height below :data:`SWEEP_HEIGHT` times the median height of
    the finite ones), the ones :func:`sweep_final` judges."""
    ratio = np.asarray(ratio, float)
    height = np.asarray(height, float)
    ok = np.isfinite(height)
    hmed = float(np.median(height[ok])) if ok.any() else 0.0
    with np.errstate(invalid="ignore"):
        return ~(ratio >= SWEEP_RATIO) | ~(height >= SWEEP_HEIGHT * hmed)


def sweep_final(u, v, flags, config: ValidationConfig, *, median_stats=None, suspect=None):
    """The final field ``(u, v, flags)`` swept ``config.final_sweeps`` times with the
    median test (``config``'s method, threshold, eps and radius); the sweeps stop once no
    vector fails.  In each sweep:

    * a measured vector (neither masked nor without signal; with ``suspect``, bool, only
      where it is true: the engine passes :func:`weak_correlation`) that fails the test
      against its measured neighbours takes their median and is flagged
      :data:`FLAG_MEDIAN` | :data:`FLAG_REPLACED`;
    * a window without signal (:data:`FLAG_NO_SIGNAL`: its vector is a fill) that fails
      it against its neighbours, measured or filled, takes their median; its flags stay.

    Masked vectors are neither judged nor anyone's neighbours; a fill is never a
    measured vector's neighbour.

    Why: a replaced vector is the mean of its valid neighbours and the filter
    (:mod:`pairs_cl.denoise`) then moves every vector, so a field validated before both
    can hold vectors that fail the same test after them (clusters of outliers on real
    recordings: docs/presets.md, "The final sweeps").  Returns new ``(u, v, flags)``;
    with ``replacement = 'none'``, no sweeps or no median test, the field as it is.
    """
    flags = np.array(flags, np.uint8)
    u = np.array(u, float)
    v = np.array(v, float)
    if config.final_sweeps <= 0 or config.method == "none" or config.replacement == "none":
        return u, v, flags
    finite = np.isfinite(u) & np.isfinite(v) & ((flags & FLAG_MASKED) == 0)
    filled = finite & ((flags & FLAG_NO_SIGNAL) != 0)
    live = finite & ~filled
    judged_live = live if suspect is None else live & np.asarray(suspect, bool)
    stats_of = median_stats or median_stats_numpy
    for _ in range(config.final_sweeps):
        moved = np.zeros(u.shape, bool)
        for judged, neighbours in ((judged_live, live), (filled, finite)):
            if not judged.any():
                continue
            stats = stats_of(np.where(finite, u, 0.0), np.where(finite, v, 0.0),
                             config.radius, neighbours)
            (mu, _), (mv, _) = stats
            with np.errstate(invalid="ignore"):
                r = _residual(u, v, stats, config.method, config.eps)
            bad = judged & (r > config.threshold) & np.isfinite(mu) & np.isfinite(mv)
            u = np.where(bad, mu, u)
            v = np.where(bad, mv, v)
            flags[bad & live] |= FLAG_MEDIAN | FLAG_REPLACED
            moved |= bad
        if not moved.any():
            break
    return u, v, flags
