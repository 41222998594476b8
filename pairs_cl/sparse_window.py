"""Windows twice the size where the seeding is sparse (``CorrelationConfig.sparse_window``).

Why (issue 13): a 32 px window holding a few particle images gives a correlation peak
that a few unpaired images, or faint background structure, can beat; its vector is an
outlier, and its neighbours, as sparse as it is, cannot correct it (the JPEG pair
``pair_4`` of the real samples: sparse bright particles over faint blotches).

So in every pass that keeps the previous pass's window size, where a window holds fewer
than ``n_min`` particle images (counted in frame A, :func:`window_counts`), a window
twice its size centred on the same point, correlated on the same deformed frames,
arbitrates: the pass's frames are deformed by its predictor, so both windows measure a
corrector of the same predictor, and

* if one of the window's own three correlation peaks lies within :data:`AGREE` px of the
  larger window's corrector, that peak is the measurement (the window's resolution kept:
  where the window had the right peak, first or not, nothing is smoothed);
* otherwise the larger window's corrector is (with its peak ratio and height, and the
  window's own first two peaks as the alternatives of the validation's substitution).

The pass's validation then runs as always.  Dense windows are not touched.  The engine
(:meth:`pairs_cl.engine.Engine._sparse_window`) leaves out two cases where a larger
window would overrule a right peak or make up a smooth wrong field that no median test
sees: the pass right after the window shrinks (its predictor is the coarse pass's; where
the flow varies across the larger window, its corrector is off by more than the
tolerance: a vortex of 20 px core, 512 px, RMS 0.036 -> 0.126 px when that pass was
arbitrated too), and windows without an image signal (``ValidationConfig.signal_min``;
without that test, an unseeded region is judged like a sparse one).

The larger windows lie on a grid, one every final-window size (50 % overlap), and their
corrector is interpolated bilinearly to the vectors (a reference needs no finer sampling;
non-overlapping ones, 64 px every 64 px, lost the boundary layer of the ``wall-glare``
condition: 0.021 -> 0.46 px).  Once per pass where any window is judged, only the larger
windows that the judged vectors read are correlated (:func:`needed`: the 2 x 2 around
each; :func:`spread` gives the others no peak), bit for bit as the whole grid would be
(``correlate_peaks(windows=...)``).  Cost: up to ~0.3 of a pass's correlation per
arbitrated pass (the whole larger grid), less where few windows are judged; once a pass's
arbitration changes no vector, the engine arbitrates no later pass (dense seeding: one
pass).

Where the flow varies across the larger window (a thin shear layer, a small vortex
core), its corrector is another displacement than the window's, and a window whose own
peak was right is overruled: on the independent renderer's images (lognormal image
diameters: 77 % of the windows count under 12), the tanh shear layer 0.165 -> 0.200 px, the
Rankine core 0.089 -> 0.098 px, from some 30 of 3721 windows.  Those windows count 8-12
images and their vectors agree with their neighbours; the real pairs' windows that the
stage corrects mostly count under 6 (``pair_4``: a median of 2.8) or disagree with their
neighbours.  With ``CorrelationConfig.sparse_window_always`` (8 in ``accurate``
since session 8), a window counting between it and ``sparse_window`` is judged only
where its own vector is doubtful (:func:`doubtful`: its normalized median residual among
its 3x3 neighbours, eps the validation's, over :data:`DOUBT`); the shear and the Rankine
core are then as without the stage, but the real pairs keep only part of its gain (crops
of ``pair_4``: 17 -> 28 and 42 -> 53 outliers of 2745, docs/presets.md, "Sparse
windows").

The count is an effective number, ``(sum w)^2 / sum w^2`` over the particle images in the
window with ``w`` their peak height squared (a correlation sums products of intensities):
the count where the images are equally bright, and about the number of bright ones where
a few bright images stand among many faint ones (``pair_4``: a median of 14 images per
32 px window counted, 2 effective).  Dense seeding (0.05 particles/px) gives ~19, with a
1st percentile of ~12 (images merge and their brightness varies).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .peak import Peaks
from .windows import Grid, fft_size

__all__ = ["AGREE", "DOUBT", "Particles", "window_counts", "doubtful", "large_grid",
           "large_spec", "needed", "spread", "arbitrate"]

#: A window's own peak within this many px of the larger window's corrector is kept.
AGREE = 1.0

#: A window of ``sparse_window_always`` to ``sparse_window`` images is judged where its
#: vector's normalized median residual exceeds this (the threshold of ``accurate``'s
#: median test; at 1.0 the renderer's shear layer was judged again: 0.175 px instead of
#: 0.166, docs/presets.md, "Sparse windows").
DOUBT = 1.5


class Particles:
    """The particle images of a frame: their peak pixels' ``rows`` and ``cols`` and their
    weights ``w = (height / largest height)^2`` (``heights`` over the background)."""

    def __init__(self, rows, cols, heights):
        self.rows = np.asarray(rows, np.int64)
        self.cols = np.asarray(cols, np.int64)
        h = np.maximum(np.asarray(heights, np.float64), 0.0)
        self.weights = (h / max(float(h.max()) if h.size else 1.0, 1e-30)) ** 2


def _edges(origin: int, step: int, size: int, n: int):
    """The cell lattice on which every window edge ``origin + k step`` and
    ``origin + k step + size`` (k < n) lies: (first edge, cell size, number of cells,
    each window's first and one-past-last cell)."""
    cell = int(np.gcd(step, size))
    k = np.arange(n)
    lo, hi = (k * step) // cell, (k * step + size) // cell
    return origin, cell, int(hi[-1]), lo, hi


def window_counts(particles: Particles, grid: Grid,
                  support: tuple[int, int] | None = None) -> np.ndarray:
    """The effective number of particle images in each window of ``grid``, (ny, nx)
    (see the module docstring); ``support`` (h, w): the window inside its FFT plane when
    smaller.  The images are binned into the cells between window edges (the grid's
    step and window share a lattice), so it costs a histogram of the images per grid."""
    wh, ww = grid.window
    sh, sw_ = support if support is not None else (wh, ww)
    ay = _edges(grid.y0 + (wh - sh) // 2, grid.step[0], sh, grid.ny)
    ax = _edges(grid.x0 + (ww - sw_) // 2, grid.step[1], sw_, grid.nx)
    jy = np.floor_divide(particles.rows - ay[0], ay[1])
    jx = np.floor_divide(particles.cols - ax[0], ax[1])
    keep = (jy >= 0) & (jy < ay[2]) & (jx >= 0) & (jx < ax[2])
    flat = jy[keep] * ax[2] + jx[keep]
    wgt = particles.weights[keep]
    sums = []
    for k in (1, 2):
        cells = np.bincount(flat, wgt ** k, ay[2] * ax[2]).reshape(ay[2], ax[2])
        c = np.zeros((ay[2] + 1, ax[2] + 1))
        c[1:, 1:] = cells.cumsum(0).cumsum(1)
        lo_y, hi_y, lo_x, hi_x = ay[3], ay[4], ax[3], ax[4]
        sums.append(c[np.ix_(hi_y, hi_x)] - c[np.ix_(lo_y, hi_x)] - c[np.ix_(hi_y, lo_x)]
                    + c[np.ix_(lo_y, lo_x)])
    s1, s2 = sums
    ok = s2 > 0
    return np.where(ok, s1 * s1 / np.where(ok, s2, 1.0), 0.0)


def doubtful(u, v, valid, eps: float) -> np.ndarray:
    """(ny, nx) bool: the vectors ``(u, v)`` (px) whose normalized median residual among
    their valid 3x3 neighbours (``eps`` px) exceeds :data:`DOUBT`, and those that are not
    ``valid`` or have no valid neighbour."""
    from .validation import normalized_median_residual

    valid = np.asarray(valid, bool) & np.isfinite(u) & np.isfinite(v)
    with np.errstate(invalid="ignore"):
        r = normalized_median_residual(np.where(valid, u, 0.0), np.where(valid, v, 0.0),
                                       radius=1, eps=eps, valid=valid)
    return ~valid | ~(r <= DOUBT)


def large_grid(grid: Grid, support: tuple[int, int] | None = None
               ) -> tuple[Grid | None, tuple | None]:
    """The grid of windows twice the size of ``grid``'s (``support``: its window inside
    the FFT plane, when smaller), centred on vectors of ``grid``, one every
    ``window / step`` vectors (50 % overlap), inside the image: (grid, the larger
    windows' support or None), or (None, None) where the image is smaller than one
    larger window."""
    h, w = grid.image_shape
    small = support if support is not None else grid.window
    big = (2 * small[0], 2 * small[1])
    plane = fft_size(big)
    if plane[0] > h or plane[1] > w:
        return None, None
    origin, count, step = [], [], []
    for axis, n in ((0, h), (1, w)):
        s = grid.step[axis]
        every = max(1, small[axis] // s)
        first = (grid.y0, grid.x0)[axis] + (grid.window[axis] - plane[axis]) // 2
        k0 = max(0, -(first // s))  # the first vector whose larger window fits
        o = first + k0 * s
        m = (n - plane[axis] - o) // (every * s) + 1
        if m < 1:
            return None, None
        origin.append(int(o))
        count.append(int(m))
        step.append(every * s)
    g = Grid((h, w), plane, (step[0], step[1]), count[0], count[1], origin[0], origin[1])
    return g, (None if plane == big else big)


def large_spec(spec, grid: Grid, support):
    """A pass's :class:`~pairs_cl.plan.PassSpec` for its larger windows: the same
    weighting kind (and sigma, as a share of the window), FFT correlation, no adaptive
    widths, the same search radius and peak count."""
    weighting = dataclasses.replace(spec.weighting, window=grid.window, support=support)
    return dataclasses.replace(spec, grid=grid, weighting=weighting, direct=None,
                               adaptive=None)


def _positions(small: Grid, large: Grid) -> tuple[np.ndarray, np.ndarray]:
    """Each vector's fractional (row, column) index in the larger grid, clamped to it."""
    out = []
    for a, b in ((small.y, large.y), (small.x, large.x)):
        f = (a - b[0]) / (b[1] - b[0]) if b.size > 1 else np.zeros_like(a)
        out.append(np.clip(f, 0.0, b.size - 1))
    return out[0], out[1]


def _cell(f: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """The two larger windows (indices along one axis of ``n``) between which each
    fractional index ``f`` lies (the last one twice at the end)."""
    i0 = np.minimum(np.floor(f).astype(int), n - 1)
    return i0, np.minimum(i0 + 1, n - 1)


def _bilinear(f: np.ndarray, fy: np.ndarray, fx: np.ndarray) -> np.ndarray:
    ny, nx = f.shape
    y0, y1 = _cell(fy, ny)
    x0, x1 = _cell(fx, nx)
    ty, tx = (fy - y0)[:, None], (fx - x0)[None, :]
    return ((1 - ty) * ((1 - tx) * f[np.ix_(y0, x0)] + tx * f[np.ix_(y0, x1)])
            + ty * ((1 - tx) * f[np.ix_(y1, x0)] + tx * f[np.ix_(y1, x1)]))


def needed(small_grid: Grid, large_grid_: Grid, judged: np.ndarray) -> np.ndarray:
    """The flat indices (ascending) of the larger windows whose corrector
    :func:`arbitrate` reads for the ``judged`` vectors ((ny, nx) bool of ``small_grid``):
    the 2 x 2 around each judged vector that the bilinear interpolation weights (a weight
    of zero included: it multiplies the value) and the nearest one (its validity, peak
    ratio and height).  Only these need correlating (:func:`spread` gives the others no
    peak)."""
    fy, fx = _positions(small_grid, large_grid_)
    ny, nx = large_grid_.shape
    rows = (*_cell(fy, ny), np.rint(fy).astype(int))
    cols = (*_cell(fx, nx), np.rint(fx).astype(int))
    jy, jx = np.nonzero(np.asarray(judged, bool))
    need = np.zeros((ny, nx), bool)
    for r in rows:
        for c in cols:
            need[r[jy], c[jx]] = True
    return np.flatnonzero(need)


def spread(part: Peaks, index: np.ndarray, n: int) -> Peaks:
    """The peaks of a grid of ``n`` windows: ``part`` (those of the windows ``index``,
    in that order) at ``index``, and no peak elsewhere (NaN, not valid)."""

    def put(values, fill):
        if values is None:
            return None
        out = np.full((n, *np.shape(values)[1:]), fill, np.asarray(values).dtype)
        out[index] = values
        return out

    return Peaks(put(part.dx, np.nan), put(part.dy, np.nan), put(part.height, np.nan),
                 put(part.ratio, np.nan), put(part.valid, False), put(part.alt_dx, np.nan),
                 put(part.alt_dy, np.nan), put(part.alt_height, np.nan))


def arbitrate(small: Peaks, small_grid: Grid, large: Peaks, large_grid_: Grid,
              judged: np.ndarray) -> tuple[Peaks, np.ndarray]:
    """The pass's peaks, the ``judged`` windows ((ny, nx) bool) arbitrated by the larger
    windows (see the module docstring), and where the larger window's corrector was taken
    ((ny, nx) bool)."""
    shp = small_grid.shape
    lshp = large_grid_.shape
    fy, fx = _positions(small_grid, large_grid_)
    ldx = _bilinear(large.dx.reshape(lshp).astype(np.float64), fy, fx)
    ldy = _bilinear(large.dy.reshape(lshp).astype(np.float64), fy, fx)
    iy, ix = np.rint(fy).astype(int), np.rint(fx).astype(int)

    def near(a):
        return np.asarray(a).reshape(lshp)[np.ix_(iy, ix)]

    use = (np.asarray(judged, bool) & near(large.valid) & np.isfinite(ldx)
           & np.isfinite(ldy))
    n = small_grid.size
    alt_dx, alt_dy = _alternatives(small, n)
    sdx = small.dx.reshape(shp).astype(np.float64)
    sdy = small.dy.reshape(shp).astype(np.float64)
    cands = [(sdx, sdy, small.valid.reshape(shp))]
    for j in range(alt_dx.shape[1]):
        ax, ay = alt_dx[:, j].reshape(shp), alt_dy[:, j].reshape(shp)
        cands.append((ax, ay, np.isfinite(ax) & np.isfinite(ay)))
    best = np.full(shp, np.inf)
    bx, by = sdx.copy(), sdy.copy()
    for cx, cy, ok in cands:
        d = np.where(ok, np.hypot(cx - ldx, cy - ldy), np.inf)
        take = d < best
        best = np.where(take, d, best)
        bx, by = np.where(take, cx, bx), np.where(take, cy, by)
    agree = best <= AGREE
    taken = use & ~agree
    dx = np.where(use, np.where(agree, bx, ldx), sdx)
    dy = np.where(use, np.where(agree, by, ldy), sdy)
    ratio = np.where(taken, near(large.ratio), small.ratio.reshape(shp))
    height = np.where(taken, near(large.height), small.height.reshape(shp))
    valid = np.where(use, True, small.valid.reshape(shp))
    # where the larger window's corrector is taken, the window's own first two peaks are
    # the alternatives (none where it found no peak)
    t = taken.ravel()
    alt_dx[t, 1], alt_dy[t, 1] = alt_dx[t, 0], alt_dy[t, 0]
    alt_dx[t, 0], alt_dy[t, 0] = small.dx[t], small.dy[t]
    blank = t & ~small.valid
    alt_dx[blank, 0] = alt_dy[blank, 0] = np.nan
    out = Peaks(dx.ravel().astype(np.float32), dy.ravel().astype(np.float32),
                height.ravel().astype(np.float32), ratio.ravel().astype(np.float32),
                valid.ravel(), alt_dx, alt_dy, None)
    return out, taken


def _alternatives(p: Peaks, n: int) -> tuple[np.ndarray, np.ndarray]:
    if p.alt_dx is None:
        return np.full((n, 2), np.nan, np.float32), np.full((n, 2), np.nan, np.float32)
    return (np.array(p.alt_dx, np.float32, copy=True),
            np.array(p.alt_dy, np.float32, copy=True))
