"""Medians of quantised values: the robust noise estimates of a camera's integer frames.

A noise estimate from the median of absolute pixel combinations (the finest Haar
coefficient of :mod:`pairs_cl.texture`, the pixel differences of :mod:`pairs_cl.seeding`)
is a median of values on a lattice: the grey levels are integers (or, in a float frame
made from integers, multiples of one quantum), so the combinations are multiples of half
a grey level or of one.  The plain median of such values jumps from one lattice value to
the next: with the noise at 1.7 grey levels it is 1.0 / 0.6745 = 1.48 or 1.5 / 0.6745 =
2.22, nothing between; a camera's gain (grey levels per electron) then decides whether a
noise estimate lands 12 % below the truth or 12 % above it, and the thresholds set on it
(the 'no signal' texture, the particle count) change with the gain and the scaling of
the frames, not with the images' content (measured on frames of one SNR at gains 0.5
and 2: 0.3 % and 53 % of the windows flagged 'no signal').

:func:`quantum` finds the lattice step of a frame (1 for an integer frame of consecutive
grey levels, the step itself for one whose values are multiples of 16 or for a float frame
of DN / 4095; 0 for a frame of continuous values); :func:`lattice_median` is the median of
values on a lattice interpolated within its bin (the grouped-data median: the lattice
value k stands for the interval k +- step/2, uniformly filled), which follows the noise
continuously (pure Gaussian noise of 0.8-6.6 grey levels, quantised: within 2 % of
sqrt(std^2 + 1/12), against up to -29 % / +26 % for the plain median).
"""

from __future__ import annotations

import numpy as np

__all__ = ["quantum", "lattice_median"]

#: at most this many pixels are looked at to find a frame's quantum
_SAMPLE = 1 << 16
#: a float frame's distinct values must be multiples of its quantum to this share of it
_TOL = 0.02
#: above this many lattice bins, the plain median (no bin holds a useful share)
_MAX_BINS = 1 << 22


def quantum(frame: np.ndarray) -> float:
    """The step of the lattice the values of ``frame`` lie on (see the module's
    docstring), from a regular subsample of at most 65 536 pixels; 0.0 when they lie
    on none (continuous values)."""
    f = np.asarray(frame)
    stride = max(1, int(np.sqrt(f.size / _SAMPLE)))
    s = f[::stride, ::stride].ravel()
    if s.size < 2:
        return 0.0
    if np.issubdtype(f.dtype, np.integer) or f.dtype == bool:
        d = np.abs(s.astype(np.int64) - int(s.min()))
        g = int(np.gcd.reduce(d)) if d.size else 0
        return float(max(g, 1))
    levels = np.unique(s.astype(np.float64))
    if levels.size < 2:
        return 0.0
    steps = np.diff(levels)
    q = float(steps.min())
    span = float(levels[-1] - levels[0])
    if q <= 1e-9 * span or levels.size > s.size // 2:
        return 0.0
    # the steps between neighbouring levels of the noise's range must be near multiples
    # of q (the far ones, between bright particle levels, carry float32 rounding times k)
    k = steps / q
    near = k <= 8.5
    if np.count_nonzero(near) < 0.5 * k.size:
        return 0.0
    return q if bool(np.all(np.abs(k[near] - np.rint(k[near])) <= _TOL)) else 0.0


def lattice_median(values: np.ndarray, step: float) -> float:
    """The median of ``values`` >= 0 that lie on multiples of ``step``, interpolated
    within its bin (bin k: ``(k - 1/2) step .. (k + 1/2) step``, bin 0: ``0 .. step/2``);
    the plain median where ``step`` is 0 or the values are not on its lattice's scale."""
    a = np.asarray(values, np.float64).ravel()
    if a.size == 0:
        return 0.0
    if step <= 0 or float(a.max()) / step > _MAX_BINS:
        return float(np.median(a))
    k = np.rint(a / step).astype(np.int64)
    counts = np.bincount(k)
    cum = np.cumsum(counts)
    half = 0.5 * a.size
    j = int(np.searchsorted(cum, half, side="right"))
    j = min(j, counts.size - 1)
    below = float(cum[j - 1]) if j > 0 else 0.0
    lo, width = ((j - 0.5) * step, step) if j > 0 else (0.0, 0.5 * step)
    return lo + (half - below) / float(counts[j]) * width
