"""Seeding density counted in the frames, and the predictor smoothing sparse seeding needs.

Why (issue 13): a window deformed by the predictor measures the predictor's error only
where its particle images are: the correlation aligns the particles, whatever the field
does between them.  Where the vectors outnumber the particle images (a grid step of 8 px
against ~14 px between particles at 0.005 particles/px), part of the field is not
measured at all, and the iteration keeps there what the earlier, coarser passes left:
measured on a vortex at 0.005 particles/px, the final error is 0.07 px at the particles
and 0.30 px at the vectors, in blobs of ~1 px over 5x5 vectors that no median test sees
(each vector agrees with its neighbours, and the images agree with all of them).

The cure is the smoothest field the particles allow: between passes, the field that the
next pass deforms the frames by (and takes its predictor from) is smoothed by a Gaussian
whose width follows the local spacing of the particle images,

    sigma = factor * sqrt(max(0, s^2 - step^2)),   s = 1 / sqrt(density),

at most half the pass's window: nothing changes where there is at least one particle
image per vector cell (``step`` the grid step of the pass, px), and the smoothing reaches
over the gaps where there are fewer.  The result of the last pass is not smoothed.  The
smoothing is robust (:func:`regularise`): the vectors the validation rejected, and those
that stand far out of the smoothed field, give nothing to their neighbours.

:func:`particle_peaks` finds the particle images (local maxima of the frame smoothed by a
3x3 binomial, standing out of their cell's median by 3 noise standard deviations, the
noise measured from the frame's pixel differences, and by 2 % of the brightest images'
height, a few hot pixels or a small glare spot left out, and, given the pair's second
frame, whatever is as bright there at the same pixel: stationary light, not a particle;
masked pixels in neither);
:func:`seeding_map` counts them in
cells of a pair's first frame; :meth:`SeedingMap.sigma` gives the smoothing at a grid's vectors and
:func:`smooth_field` applies it.  Counts are close to the truth up to ~0.02 particles/px
(0.95 / 0.89 / 0.79 of 0.005 / 0.01 / 0.02) and saturate near 0.03 above, where
overlapping images merge: there the smoothing is zero anyway.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import InputError
from .lattice import lattice_median, quantum
from .windows import Grid

__all__ = ["CELL", "particle_peaks", "particle_positions", "SeedingMap", "seeding_map",
           "smoothing_sigma", "smooth_field", "regularise"]

#: Cell size of the count, px.
CELL = 16
#: A particle image stands out of its cell's median by this many noise std (after the
#: 3x3 binomial), and by :data:`FLOOR` of the brightest images' height over the median
#: (:func:`_brightest`: the cells' maxima less their top 0.25 %): where the noise sets it,
#: the noise alone gives ~1e-3 false peaks per px (more counted: less smoothing); at
#: SNR 5 (0.05 particles/px) ~40 % of the images are counted, over one per 8x8 px cell.
THRESHOLD = 3.0
#: The least height of a particle image, as a share of the brightest images' height (it
#: sets the height in frames of little noise: rendered ones, and the sparse synthetic
#: conditions and most real crops, where it exceeds the noise's 3 std).
FLOOR = 0.02
#: A cell is stationary (:func:`_still_cells`) where its brightest pixel of frame A stands
#: out of its cell's median in frame B by the same height within this share.
STILL = 0.25
#: The stationary cells are left out of the brightest images' height only while the
#: others are at least this share of the cells (a slow flow, whose particle images barely
#: move, keeps them all) ...
MOVING_MIN = 0.5
#: ... and where they raise it more than this many times over the moving cells' height
#: (over the cells' median): the stationary saturated glare of 2image_1..5 raised it
#: 1.05-1.16x (the count 2-5 % lower, kept: their results as they were), the dark
#: textured body of the rehearsal's cylinder 2.1-3.5x, its bright rim 37-45x (the count
#: 0.0003 particles/px instead of 0.018).
GATE = 2.0
#: The density is averaged over this many cells around a vector (+-, along each axis): a
#: 80 px square holds ~30 particle images at 0.005 particles/px (counting noise ~18 %).
REACH = 2
#: The smoothing's width levels, in grid steps (a field is smoothed at each level once
#: and blended between the two levels around each vector's width).
LEVELS = (0.0, 0.5, 1.0, 1.5, 2.0, 3.0)


def _binomial16(f: np.ndarray) -> np.ndarray:
    """16 x the 3x3 binomial ([1 2 1] along each axis) of ``f`` at the pixels one away
    from the edges: (h - 2, w - 2), element [i, j] belongs to pixel (i + 1, j + 1)."""
    g = f[:-2] + f[2:]
    g += 2.0 * f[1:-1]
    s = g[:, :-2] + g[:, 2:]
    s += 2.0 * g[:, 1:-1]
    return s


def _noise_std(f: np.ndarray, q: float = 0.0, masked: np.ndarray | None = None) -> float:
    """The frame's noise standard deviation from its horizontal pixel differences on every
    16th row (median absolute deviation, robust while most differences are background);
    ``q`` the frame's quantum (:func:`pairs_cl.lattice.quantum`): the differences are
    multiples of it, and the median of their deviations is interpolated within its bin
    (the plain one jumped by 1.05 q: 1.05 / 2.10 / 3.15 grey levels for noise of 1.7, 2.3
    and 3.3, so that the count's threshold followed the camera's gain); ``masked``: the
    differences touching it left out (unless all do)."""
    d = np.diff(f[::16], axis=1)
    if masked is not None and d.size:
        m = masked[::16]
        live = ~(m[:, 1:] | m[:, :-1])
        if live.any():
            d = d[live]
    if d.size == 0:
        return 0.0
    dev = np.abs(d - np.median(d))  # the median of lattice values: a lattice value
    return float(1.4826 * lattice_median(dev, q) / np.sqrt(2.0))


def _brightest(s: np.ndarray, cell: int, masked: np.ndarray | None, frame_b=None,
               med: np.ndarray | None = None) -> tuple[float, np.ndarray]:
    """The height of the brightest particle images of ``s`` (:func:`_binomial16` of a
    frame) and which cells have one: the largest of the cells' maxima once the brightest
    0.25 % of the cells (at least one) are left out, so a hot pixel or a small glare spot
    does not set it (one 3x3 saturated spot took the count of 0.005 particles/px of
    peak 0.05 to 0.0003 with the frame's maximum); ``masked`` pixels and their
    neighbours are in no cell's maximum (cells wholly masked are left out).  On every
    synthetic condition of :mod:`pairs_cl.synthetic` the counts are those of the
    frame's maximum to 4 digits; on the real crops of tests/test_real_samples.py within
    5 % of them (leaving out 1 % of the cells moved pair_4's to +19 %: its few bright
    particles set the height).

    With ``frame_b`` (the pair's second frame; ``med``: 16 x frame A's cell medians) the
    height is that of the moving cells alone (the stationary ones, :func:`_still_cells`:
    a body's bright rim, a reflection, a hot pixel, left out; as many cells left out of
    the rest as of all) where they are :data:`MOVING_MIN` of the cells and all the cells'
    height over their median is more than :data:`GATE` times theirs: a bright rim in 3 %
    of the cells of the rehearsal's cylinder (tests/rehearsal_scenes.py) set the height
    from frame A alone and the count fell from 0.018 to 0.0003 particles per px.  On
    every synthetic condition and every shipped real pair the count is the same with
    ``frame_b``, particle for particle (without the gate 2image_1..5's were 1.7-5.0 %
    higher, where a stationary saturated glare, rows 433-615 and columns 864-1007, set
    the height 1.05-1.16x, and their outliers 0.68 -> 0.78 % summed over the five)."""
    h, w = s.shape[0] + 2, s.shape[1] + 2
    ny, nx = -(-h // cell), -(-w // cell)
    full = np.full((ny * cell, nx * cell), -np.inf, np.float32)
    full[1:h - 1, 1:w - 1] = s
    if masked is not None:  # and the pixels next to it: their binomial reaches into it
        near = np.array(masked, bool)
        near[1:] |= masked[:-1]
        near[:-1] |= masked[1:]
        grown = near.copy()
        grown[:, 1:] |= near[:, :-1]
        grown[:, :-1] |= near[:, 1:]
        full[:h, :w][grown] = -np.inf
    if frame_b is None:
        top = full.reshape(ny, cell, nx, cell).max(axis=(1, 3))
        still = None
    else:
        top, still = _still_cells(full, cell, med, frame_b)
    live = np.isfinite(top)
    vals = top[live]
    if vals.size == 0:
        return float(s.max()), live
    out = max(1, vals.size // 400)  # the cells left out: 0.25 % of them, at least one
    height = _top(vals, out)
    if still is not None:
        moving = top[live & ~still]
        if moving.size >= MOVING_MIN * vals.size:
            base = float(np.median(med[live]))
            lower = _top(moving, out)
            if lower > base and height - base > GATE * (lower - base):
                height = lower
    return height, live


def _top(vals: np.ndarray, out: int) -> float:
    """The largest of ``vals`` once its ``out`` largest are left out (at least one stays)."""
    k = vals.size - 1 - min(out, vals.size - 1)
    return float(np.partition(vals, k)[k])


def _still_cells(full: np.ndarray, cell: int, med: np.ndarray,
                 frame_b) -> tuple[np.ndarray, np.ndarray]:
    """(each cell's maximum of ``full``, whether the cell is stationary): whether its
    brightest pixel stands as high over its cell's median in ``frame_b`` (16 x its 3x3
    binomial there, within :data:`STILL`): a stationary object (a body's rim, a
    reflection, a hot pixel), where a particle image moves off its pixel; ``full`` the
    frame's binomial on the cells' pixels (-inf off the frame and where masked), ``med``
    16 x frame A's cell medians."""
    ny, nx = full.shape[0] // cell, full.shape[1] // cell
    b = np.asarray(frame_b, np.float32)
    h, w = b.shape
    blocks = full.reshape(ny, cell, nx, cell).transpose(0, 2, 1, 3).reshape(ny, nx, -1)
    at = blocks.argmax(axis=2)
    top = np.take_along_axis(blocks, at[:, :, None], axis=2)[:, :, 0]
    r = np.clip(np.arange(ny)[:, None] * cell + at // cell, 1, h - 2)
    c = np.clip(np.arange(nx)[None, :] * cell + at % cell, 1, w - 2)
    sb = np.zeros((ny, nx), np.float64)
    for dy, wy in ((-1, 1.0), (0, 2.0), (1, 1.0)):
        for dx, wx in ((-1, 1.0), (0, 2.0), (1, 1.0)):
            sb += wy * wx * b[r + dy, c + dx]
    rise_a = top - med
    rise_b = sb - 16.0 * _cell_median(b, cell)
    with np.errstate(invalid="ignore"):
        still = np.isfinite(top) & (rise_a > 0) & (np.abs(rise_b - rise_a) <= STILL * rise_a)
    return top, still


def _cell_median(f: np.ndarray, cell: int) -> np.ndarray:
    """Median of ``f`` over each cell of ``cell`` px, as a (ceil(h/cell), ceil(w/cell))
    array: of every other row of the cell (float32) where the frame is a whole number of
    cells; otherwise of all the cell's pixels (float64, the mean of the two middle values
    for an even count), the partial cells at the far edges of their own pixels."""
    h, w = f.shape
    ny, nx = -(-h // cell), -(-w // cell)
    if ny * cell == h and nx * cell == w:
        blocks = f[::2].reshape(ny, cell // 2, nx, cell).transpose(0, 2, 1, 3).reshape(
            ny, nx, -1)
        k = blocks.shape[2] // 2
        return np.partition(blocks, k, axis=2)[:, :, k]
    if np.isnan(f).any():  # NaN pixels left out of their cell's median
        pad = np.pad(f.astype(np.float64), ((0, ny * cell - h), (0, nx * cell - w)),
                     constant_values=np.nan)
        blocks = pad.reshape(ny, cell, nx, cell).transpose(0, 2, 1, 3).reshape(ny, nx, -1)
        return np.nanmedian(blocks, axis=2)
    # what np.nanmedian of the NaN-padded cells gives, bit for bit (the mean of the two
    # middle values in float64), by one partition of each run of cells of one size (one
    # kth: a partition at two is 20x slower): 6 ms instead of 200 for a 1012 x 1008 px frame
    out = np.empty((ny, nx))
    for y0, y1, cy in _runs(h, cell):
        for x0, x1, cx in _runs(w, cell):
            nbx = (x1 - x0) // cx
            blocks = f[y0:y1, x0:x1].reshape(-1, cy, nbx, cx).transpose(0, 2, 1, 3).reshape(
                -1, nbx, cy * cx)
            k = blocks.shape[2] // 2
            part = np.partition(blocks, k, axis=2)
            hi = part[:, :, k].astype(np.float64)
            lo = hi if blocks.shape[2] % 2 else part[:, :, :k].max(axis=2)
            out[y0 // cell:-(-y1 // cell), x0 // cell:-(-x1 // cell)] = (lo + hi) / 2.0
    return out


def _runs(n: int, cell: int) -> list[tuple[int, int, int]]:
    """The runs of cells of one size along an axis of ``n`` px: (first px, end px, cell
    size) for the whole cells and the partial one at the far edge."""
    whole = n // cell * cell
    runs = [(0, whole, cell)] if whole else []
    return runs + ([(whole, n, n - whole)] if n > whole else [])


def _peak_positions(frame, cell: int, masked: np.ndarray | None = None,
                    heights: bool = False, frame_b=None) -> tuple[np.ndarray, ...]:
    """(rows, columns) of the peak pixels of the particle images of ``frame``; ``masked``
    pixels are left out of the noise and of the brightest images' height; with
    ``heights``, (rows, columns, heights): each image's 3x3-binomial peak over its cell's
    median, in the frame's grey levels."""
    f = np.asarray(frame, np.float32)
    h, w = f.shape
    if h < 5 or w < 5 or cell % 2:
        return (np.zeros(0, int),) * 2 + ((np.zeros(0),) if heights else ())
    s = _binomial16(f)  # pixel (i + 1, j + 1)
    # the binomial keeps 0.375 of white noise's variance along each axis: std x 0.375
    noise = 16.0 * 0.375 * _noise_std(f, quantum(frame), masked)
    med = 16.0 * _cell_median(f, cell)
    top, live = _brightest(s, cell, masked, frame_b, med)
    base = float(np.median(med[live])) if live.any() else float(np.median(med))
    height = max(THRESHOLD * noise, FLOOR * (top - base), 1e-12)
    # candidates: over the lowest cell median by the height, the 8-neighbour maxima of
    # the binomial, then over their own cell's median by the height
    c = s[1:-1, 1:-1]  # pixel (i + 2, j + 2)
    ys, xs = local_maxima(s, c > float(med.min()) + height)
    ys, xs = ys + 1, xs + 1  # indices into s
    val = s[ys, xs]
    keep = val - med[(ys + 1) // cell, (xs + 1) // cell] > height
    ys, xs, val = ys[keep], xs[keep], val[keep]
    if heights:
        return ys + 1, xs + 1, (val - med[(ys + 1) // cell, (xs + 1) // cell]) / 16.0
    return ys + 1, xs + 1


def local_maxima(s: np.ndarray, cand: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The candidates ``cand`` (bool, the shape of ``s[1:-1, 1:-1]``; changed in place)
    that are maxima of ``s`` over their 8 neighbours, ties to the first in raster order
    (a pixel beats an equal neighbour before it, not one after it): their (rows, columns)
    in ``s[1:-1, 1:-1]``.  The one peak test of the particle images, here and in
    :mod:`pairs_cl.texture`: the 4 axis neighbours over the whole image, the diagonals
    at the few pixels left."""
    c = s[1:-1, 1:-1]
    hh, ww = s.shape
    for dy, dx in ((0, -1), (-1, 0)):  # the neighbour before, then the one after
        cand &= c >= s[1 + dy:hh - 1 + dy, 1 + dx:ww - 1 + dx]
        cand &= c > s[1 - dy:hh - 1 - dy, 1 - dx:ww - 1 - dx]
    iy, ix = np.nonzero(cand)
    val = c[iy, ix]
    for dy, dx in ((-1, -1), (-1, 1), (1, -1), (1, 1)):
        nb = s[iy + 1 + dy, ix + 1 + dx]
        ok = (val >= nb) if dy < 0 else (val > nb)
        iy, ix, val = iy[ok], ix[ok], val[ok]
    return iy, ix


def particle_peaks(frame, *, cell: int = CELL) -> np.ndarray:
    """A bool image: True at the peak pixel of every particle image of ``frame`` (none in
    the two outermost rows and columns)."""
    out = np.zeros(np.shape(frame), bool)
    ys, xs = _peak_positions(frame, cell)
    out[ys, xs] = True
    return out


def particle_positions(frame, *, masked: np.ndarray | None = None, cell: int = CELL,
                       heights: bool = False, frame_b=None) -> tuple[np.ndarray, ...]:
    """(rows, columns) of the peak pixels of the particle images of ``frame`` (those of
    :func:`particle_peaks`), without those on ``masked`` pixels (True = not fluid); with
    ``heights``, (rows, columns, heights): each image's peak over its cell's median (grey
    levels, after the 3x3 binomial); ``frame_b``: the pair's second frame (the same
    shape), which tells stationary light from the particle images (:func:`_brightest`;
    without it, frame A alone sets the brightest images' height)."""
    if frame_b is not None and np.shape(frame_b) != np.shape(frame):
        raise InputError(f"frame_b has shape {np.shape(frame_b)} but frame A "
                         f"{np.shape(frame)}; give the pair's two frames")
    found = _peak_positions(frame, cell, masked, heights, frame_b)
    if masked is not None:
        fluid = ~masked[found[0], found[1]]
        found = tuple(a[fluid] for a in found)
    return found


def _cell_counts(frame, cell: int, masked: np.ndarray | None = None,
                 positions=None, frame_b=None) -> np.ndarray:
    h, w = np.shape(frame)
    ny, nx = -(-h // cell), -(-w // cell)
    ys, xs = (particle_positions(frame, masked=masked, cell=cell, frame_b=frame_b)
              if positions is None else positions)[:2]
    idx = (ys // cell) * nx + xs // cell
    return np.bincount(idx, minlength=ny * nx).reshape(ny, nx).astype(np.float64)


@dataclass(frozen=True)
class SeedingMap:
    """Particle images per px, counted in cells of ``cell`` px of a frame and averaged
    over +-``reach`` cells; ``density[i, j]`` belongs to the cell of rows ``i*cell ..``
    and columns ``j*cell ..`` (inf where the cells around are all masked)."""

    density: np.ndarray
    cell: int

    def at(self, grid: Grid) -> np.ndarray:
        """The density at the vectors of ``grid`` (its cell's), (ny, nx)."""
        iy = np.clip(np.rint(grid.y).astype(int) // self.cell, 0, self.density.shape[0] - 1)
        ix = np.clip(np.rint(grid.x).astype(int) // self.cell, 0, self.density.shape[1] - 1)
        return self.density[np.ix_(iy, ix)]

    def sigma(self, grid: Grid, factor: float, *, cap: float) -> np.ndarray:
        """The smoothing width at the vectors of ``grid`` (px, (ny, nx)):
        :func:`smoothing_sigma` of the density there, at most ``cap``."""
        return smoothing_sigma(self.at(grid), grid.step, factor, cap=cap)

    @property
    def mean(self) -> float:
        d = self.density[np.isfinite(self.density)]
        return float(d.mean()) if d.size else float("inf")


def seeding_map(frame, *, masked: np.ndarray | None = None, cell: int = CELL,
                reach: int = REACH, positions=None, frame_b=None) -> SeedingMap:
    """The :class:`SeedingMap` of a frame (of a pair's first frame: the second holds the
    same particles, moved, so its count adds little); ``masked`` (True = not fluid, the
    frame's shape): its pixels are neither counted nor part of any cell's area, so a
    wall or a body does not thin the seeding counted beside it; ``positions``: the
    frame's :func:`particle_positions` (with the same ``masked``, ``cell`` and
    ``frame_b``), when already found; ``frame_b``: the pair's second frame
    (:func:`particle_positions`)."""
    h, w = np.shape(frame)
    counts = _cell_counts(frame, cell, masked, positions, frame_b)
    # px per cell where a peak can be (not in the two outermost rows and columns)
    rows = _band(h, cell, counts.shape[0])
    cols = _band(w, cell, counts.shape[1])
    cells = np.outer(rows, cols).astype(np.float64)
    if masked is not None:
        inner = np.zeros((h, w), bool)
        inner[2:-2, 2:-2] = True
        cells -= _pixel_sums(masked & inner, cell)
    k = 2 * reach + 1
    num, den = _box(counts, k), _box(cells, k)
    with np.errstate(divide="ignore", invalid="ignore"):
        return SeedingMap(np.where(den > 0, num / np.maximum(den, 1e-300), np.inf), cell)


def _pixel_sums(mask: np.ndarray, cell: int) -> np.ndarray:
    """How many pixels of ``mask`` each cell holds."""
    h, w = mask.shape
    ny, nx = -(-h // cell), -(-w // cell)
    pad = np.pad(mask, ((0, ny * cell - h), (0, nx * cell - w)))
    return pad.reshape(ny, cell, nx, cell).sum(axis=(1, 3), dtype=np.float64)


def _band(n: int, cell: int, count: int) -> np.ndarray:
    """How many of the rows 2 .. n-3 each band of ``cell`` rows holds."""
    lo = cell * np.arange(count)
    return np.clip(np.minimum(lo + cell, n - 2) - np.maximum(lo, 2), 0, None)


def _box(a: np.ndarray, k: int) -> np.ndarray:
    """Sum of ``a`` over the k x k cells around each cell (zero outside)."""
    r = k // 2
    p = np.pad(a, r)
    c = np.cumsum(np.cumsum(p, 0), 1)
    c = np.pad(c, ((1, 0), (1, 0)))
    h, w = a.shape
    return c[k:k + h, k:k + w] - c[:h, k:k + w] - c[k:k + h, :w] + c[:h, :w]


#: The smoothing starts below 1 / CELL_SHARE particle images per vector cell.
CELL_SHARE = 1.0


def smoothing_sigma(density, step, factor: float, *, cap: float) -> np.ndarray:
    """``factor * sqrt(max(0, 1/density - CELL_SHARE * step_y * step_x))`` px, at most
    ``cap`` (and ``cap`` where no particle image was counted)."""
    d = np.asarray(density, np.float64)
    cell = CELL_SHARE * float(step[0]) * float(step[1])
    with np.errstate(divide="ignore"):
        spacing2 = np.where(d > 0, 1.0 / np.maximum(d, 1e-300), np.inf)
    sig = factor * np.sqrt(np.maximum(spacing2 - cell, 0.0))
    return np.minimum(sig, cap)


def _centre_weight(sigma: float, truncate: float) -> float:
    """The centre weight of scipy's normalised 2-D Gaussian kernel of ``sigma``."""
    r = int(truncate * sigma + 0.5)
    x = np.arange(-r, r + 1)
    g = np.exp(-0.5 * (x / sigma) ** 2)
    return float((1.0 / g.sum()) ** 2)


def smooth_field(u: np.ndarray, v: np.ndarray, sigma, step, *,
                 weight: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(u, v) on a grid of ``step`` (dy, dx) px smoothed by a Gaussian of ``sigma`` px
    (a number or one per vector: each vector blends the two nearest :data:`LEVELS`).

    A normalised convolution: a vector of ``weight`` 0 gives nothing to its neighbours
    but still its own share to itself (it is smoothed as any vector, from the vectors of
    weight 1 around it); at the border the Gaussian is renormalised over the vectors
    there are.  A vector of ``sigma`` 0 keeps its value."""
    from scipy import ndimage  # deferred: only the methods that smooth pay its import

    u = np.asarray(u, np.float64)
    v = np.asarray(v, np.float64)
    sig = np.broadcast_to(np.asarray(sigma, np.float64), u.shape)
    wgt = np.ones(u.shape) if weight is None else np.asarray(weight, np.float64)
    # sigma in grid steps (a rectangular step: the mean of the two)
    s_steps = sig / (0.5 * (float(step[0]) + float(step[1])))
    levels = np.asarray(LEVELS)
    s_steps = np.minimum(s_steps, levels[-1])
    if not np.any(s_steps > 0):
        return u.copy(), v.copy()
    hi = np.clip(np.searchsorted(levels, s_steps, side="left"), 1, levels.size - 1)
    lo = hi - 1
    t = (s_steps - levels[lo]) / (levels[hi] - levels[lo])
    out_u, out_v = np.zeros_like(u), np.zeros_like(v)
    own = 1.0 - wgt  # the share a vector left out gives itself
    stack = (wgt, u * wgt, v * wgt)
    for j in range(int(lo.min()), int(hi.max()) + 1):
        share = np.where(lo == j, 1.0 - t, 0.0) + np.where(hi == j, t, 0.0)
        if levels[j] == 0:
            su, sv = u, v
        else:
            s = float(levels[j])
            g0 = _centre_weight(s, _TRUNCATE) * own
            n, nu, nv = (ndimage.gaussian_filter(c, s, mode="constant", truncate=_TRUNCATE)
                         for c in stack)
            n = n + g0
            su = (nu + g0 * u) / n
            sv = (nv + g0 * v) / n
        out_u += share * su
        out_v += share * sv
    return out_u, out_v


_TRUNCATE = 3.0


#: A vector farther than this many times the median distance from the smoothed field (and
#: at least :data:`OUTLIER_MIN` px) gives nothing to its neighbours' smoothing.
OUTLIER_FACTOR = 5.0
OUTLIER_MIN = 0.5


def regularise(u: np.ndarray, v: np.ndarray, sigma, step, *,
               trusted: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The field smoothed for the next pass, robustly: :func:`smooth_field` of the
    ``trusted`` vectors, then again with the vectors that stand out of that smooth field
    left out too (a cluster of wrong vectors that passed the median test by agreeing with
    each other would otherwise spread over the smoothing's reach; the next pass measures
    them again)."""
    sig = np.broadcast_to(np.asarray(sigma, np.float64), np.shape(u))
    w = np.ones(np.shape(u)) if trusted is None else np.asarray(trusted, np.float64)
    su, sv = smooth_field(u, v, sig, step, weight=w)
    r = np.hypot(u - su, v - sv)
    judged = (sig > 0) & (w > 0)
    if judged.any():
        scale = float(np.median(r[judged]))
        out = judged & (r > max(OUTLIER_FACTOR * scale, OUTLIER_MIN))
        if out.any():
            su, sv = smooth_field(u, v, sig, step, weight=np.where(out, 0.0, w))
    return su, sv
