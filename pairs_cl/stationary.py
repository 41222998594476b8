"""Light that does not move between the two frames of ONE pair: found and taken away.

A reflection band, the glare line of a wall: light that is the same in frame A and
frame B, and does not move between them, correlates with itself at zero displacement and pulls the
vectors near it towards zero.  Over a sequence the per-pixel minimum removes it
(:func:`pairs_cl.preprocess.background`); with a single pair there is no sequence, and
the per-pixel ``min(A, B)`` alone holds, besides the stationary light, the chance
overlaps of particle images of A and B.  :func:`stationary_light` estimates the
stationary light from the pair itself (a reference intensity map per realisation, from
local filters, subtracted before the correlation: Mejia-Alvarez & Christensen 2013, Meas.
Sci. Technol. 24 027003; everything that stays between the two frames is background:
Honkanen & Nobach 2005, Exp. Fluids 38):

1. ``m = min(A, B)`` pixel by pixel;
2. the union (pixel-wise maximum) of grey openings of ``m`` by line segments of
   :data:`LENGTH` px along x and along y: a structure that holds a line
   of that length in x or y (a band, a wall's glare line, a body) stays; a chance
   overlap of particle images (a few px across) goes.  Oblique segments are left out: on
   the steep flank of a band a tilted segment whose lowest pixel is a particle overlap
   keeps it (measured: the band row of ``bench/independent_images.py`` 0.037 px RMS with
   eight directions 22.5 degrees apart, 0.022 with x and y); a thin oblique line (under
   ~10 px across at 45 degrees) is therefore not found, and left as it is.  Across the
   flank of a band the segment along y keeps the minimum itself, overlaps and all, up to
   ~L px from its ridge where the band is steeper than the noise: there the overlaps go
   with the light (taking the opening along the flank instead left the flanks of the
   wavy band: 0.068 px against 0.022);
3. the local floor of the result (the median over blocks of :data:`BLOCK` px, smoothed
   over 3x3 blocks and interpolated): what is left over it is the *excess*;
4. the excess counts where it is over :data:`K_NOISE` times its robust spread (1.4826 x
   the median absolute deviation: the noise of the opened minimum), in connected regions
   that reach at least :data:`EXTENT` px in x or y (a chain of particle overlaps that
   survived the opening is shorter) and are at most :data:`THICK` px thick on average
   (a band, a glare line, a rod; not a wall with its glow, not a body), and whose
   spread of ``A - B`` is at most :data:`SHOT` times that outside them (not a light whose
   shot noise drowns the particle images on it), grown by :data:`GROW` px so that the
   flanks of a band go with it;
5. and whose light does not move (:func:`_moved`): each frame opened alone (the particle
   images go, the light stays), the mean square of opened A minus opened B shifted by
   every integer offset up to :data:`SHIFT_REACH` px in x and y over the region's pixels,
   its least value refined by a parabola in x and in y: the residual at zero shift over
   that least value is what a moving light would leave when taken away from both frames
   (a light that moves along itself, a band along its length, leaves none); a region is
   taken only where it is at most :data:`MOVE` times the variance of ``A - B`` outside
   the regions (the particle images' signal).  A bright filament of foam moving with the
   flow keeps most of itself in ``min(A, B)`` and passes rules 1-4: taken away, it left
   two flanks that correlate at neither zero nor the flow.

Masked pixels (``masked``: the user's mask and the region-of-interest border, as
:func:`pairs_cl.preprocess.frame_mask` gives it) join no region and are left out of the
noise spread of step 4 and of the variance of ``A - B`` outside the regions.

The excess there is subtracted from both frames (:func:`remove_stationary`).  Because the
opening is at most ``m``, a frame minus the excess is at least the floor: nothing is
clipped.  Where no region is found (a clean pair; a stagnant, seeded region whose
particles are the same in both frames: particle images a few px across, which the
opening drops) the frames are returned unchanged, so a false alarm of step 4 is the only
way the treatment can touch a clean pair.

Host-side, before the frames go to a backend: the OpenCL and the numpy backends see the
same images.  Numpy only until a region may be there (a run of :data:`EXTENT` columns or
rows over the threshold, and a set of 8-connected 4 px blocks over it that reaches
``EXTENT / 4`` of them, :func:`_blocks_reach`); then scipy labels the regions.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import InputError
from .gridfilters import maximum_nearest

__all__ = ["LENGTH", "BLOCK", "K_NOISE", "EXTENT", "THICK", "SHOT", "GROW",
           "SHIFT_REACH", "MOVE",
           "StationaryLight", "stationary_light", "remove_stationary"]

#: Line segments of the opening, px: longer than a particle image (1-5 px) or a chance
#: overlap of two, shorter than a band's or a body's extent.
LENGTH = 15
#: Blocks of the floor's median, px.
BLOCK = 64
#: Threshold of the excess, times its robust spread.
K_NOISE = 4.0
#: The least extent in x or y of a region of stationary light, px: chains of particle
#: overlaps that survive the opening reach 66-80 px (8-bit saturated particles, 3.5 px
#: images), a band crosses the frame.
EXTENT = 128
#: The largest mean thickness (area over extent) of a region, px: a band, a glare line,
#: a thin rod (the band rows: 13-17 px); a wall's glow with the solid's edge (52 px on
#: the wall-glare condition of pairs_cl.synthetic, 48 on OpenPIV's 2image pairs) or a
#: body (the impeller of Camera1-0101: 33-54) is left as it is: there the light marks a
#: solid, whose vectors read ~0 with it and noise without it (mask it), and the fluid
#: beside it is slow.
THICK = 32.0
#: The largest spread of A - B in a region, times its spread outside the regions: where
#: the light's shot noise is larger, the particle images on it are lost in it, and the
#: light taken away leaves noise whose random vectors are worse than the zeros it gave
#: (the band of the independent renderer with particles of SNR 4 / 8 / 30, ratio 11.4 /
#: 8.9 / 3.4: 0.72 -> 1.40 / 0.67 -> 0.81 / 0.56 -> 0.34 px; SNR ~700: 1.11).
SHOT = 5.0
#: Growth of the regions found, px (the flanks of a band under the threshold).
GROW = 2
#: The largest offset, px, at which the light of a region is compared between the frames.
SHIFT_REACH = 2
#: The largest residual of a region's light at zero shift over its least (sub-pixel) one,
#: times the variance of ``A - B`` outside the regions.  Measured on light that does not
#: move: 0.000-0.004 on the stationary bands (tests/test_stationary.py's, a tenth of it,
#: the independent renderer's band and glow-band), 0.000-0.021 on the tank's walls and
#: rods of Pattern_1/3/10 (the thin rods highest: across them the opening keeps the
#: frame itself, particle images and all, and these move); on light that moves: 0.28 /
#: 0.68 on a textured filament advected by (3.3, -1.6) px (half-width 8 / 4 px), 0.10-0.45
#: on the impeller of Camera1-0101, 0.055-2.7 on 19 of the 21 regions in the surf_023999
#: foam (the other two 0.002, at (-0.04, -0.04) px, and 0.023).  Where in doubt the light
#: is left: kept, a light costs what 'none' costs; taken while it moves, it costs more
#: (0.005 -> 0.110 px on the filament).  So the least of the doubtful values (0.020, a
#: rod of the tank) halved: the rods are left, the walls and the bands taken.
MOVE = 0.01


@dataclass(frozen=True)
class StationaryLight:
    """What :func:`stationary_light` found.

    Attributes
    ----------
    light : ndarray (H, W) float32 or None
        The excess to subtract from both frames (0 outside the regions); None when no
        region was found.
    share : float
        Share of the pixels in the regions.
    threshold : float
        The excess threshold (grey levels of the frames).
    """

    light: np.ndarray | None
    share: float
    threshold: float


def _running(x: np.ndarray, length: int, axis: int, op) -> np.ndarray:
    """The running ``op`` (np.minimum or np.maximum) over ``length`` (odd) samples
    centred on each, along ``axis``, the edges continued by their last value (scipy's
    ``mode='nearest'``); by doubling: log2(length) + 1 passes, numpy only."""
    half = length // 2
    pad = [(0, 0), (0, 0)]
    pad[axis] = (half, half)
    y = np.pad(x, pad, mode="edge")
    n = x.shape[axis]

    def cut(a, start, size):
        return a[start:start + size] if axis == 0 else a[:, start:start + size]

    span, w = 1, y
    while 2 * span <= length:
        size = w.shape[axis] - span
        w = op(cut(w, 0, size), cut(w, span, size))
        span *= 2
    # w[j] covers span samples from j: two of them cover the window
    return op(cut(w, 0, n), cut(w, length - span, n))


def _opened(m: np.ndarray, length: int) -> np.ndarray:
    """The pixel-wise maximum of the grey openings of ``m`` by segments of ``length``
    px along x and along y (numpy only: the engine's start-up imports no scipy)."""
    out = None
    for axis in (1, 0):
        o = _running(_running(m, length, axis, np.minimum), length, axis, np.maximum)
        out = o if out is None else np.maximum(out, o, out=out)
    return out


def _median3(g: np.ndarray) -> np.ndarray:
    """The 3x3 median of a small grid, the edges continued (scipy's median_filter with
    ``mode='nearest'``)."""
    p = np.pad(g, 1, mode="edge")
    h, w = g.shape
    stack = [p[i:i + h, j:j + w] for i in range(3) for j in range(3)]
    return np.median(np.stack(stack), axis=0).astype(g.dtype)


def _long_enough(above: np.ndarray, extent: int) -> bool:
    """Whether the pixels over the threshold can hold a region reaching ``extent`` px in
    x or y: a run of that many columns (rows) each holding one (a necessary condition,
    numpy only, so that a pair without such light imports no scipy)."""
    for axis in (0, 1):
        hit = above.any(axis=axis).astype(np.int8)
        edges = np.flatnonzero(np.diff(np.concatenate(([0], hit, [0]))))
        if edges.size and int((edges[1::2] - edges[0::2]).max()) >= extent:
            return True
    return False


def _blocks_reach(above: np.ndarray, extent: int, block: int = 4, rounds: int = 64) -> bool:
    """Whether an 8-connected region of ``above`` can reach ``extent`` px in x or y, on
    a coarse grid (numpy only): the ``block`` px blocks holding a pixel over the
    threshold, labelled by propagating the least label over their 8 neighbours; a
    region reaching ``extent`` px lies in one 8-connected set of blocks reaching at least
    ``extent // block`` of them, so False means that no region can (True when the
    labels have not settled in ``rounds``).  On a clean pair the pixels over the
    threshold are many (in every column) but in small clusters: this spares the labels
    of scipy.ndimage, and its import."""
    h, w = above.shape
    ny, nx = -(-h // block), -(-w // block)
    pad = np.zeros((ny * block, nx * block), bool)
    pad[:h, :w] = above
    on = pad.reshape(ny, block, nx, block).any(axis=(1, 3))
    if not on.any():
        return False
    none = ny * nx
    lab = np.where(on, np.arange(none).reshape(ny, nx), none)
    for _ in range(rounds):
        # the least label of the 3x3 blocks around (edge blocks repeated: their own
        # neighbours, so no false link)
        low = -maximum_nearest(-lab, 3)
        low[~on] = none
        if np.array_equal(low, lab):
            break
        lab = low
    else:
        return True
    ys, xs = np.nonzero(on)
    order = np.argsort(lab[ys, xs], kind="stable")
    ys, xs, lab = ys[order], xs[order], lab[ys, xs][order]
    starts = np.flatnonzero(np.r_[True, lab[1:] != lab[:-1]])
    reach = np.maximum(np.maximum.reduceat(ys, starts) - np.minimum.reduceat(ys, starts),
                       np.maximum.reduceat(xs, starts) - np.minimum.reduceat(xs, starts)) + 1
    return bool((reach >= extent // block).any())


def _floor(s: np.ndarray, block: int) -> np.ndarray:
    """The local floor: block medians, their 3x3 median, bilinear back to the pixels."""
    h, w = s.shape
    ny, nx = max(1, h // block), max(1, w // block)
    ey, ex = np.linspace(0, h, ny + 1).astype(int), np.linspace(0, w, nx + 1).astype(int)
    med = np.empty((ny, nx), np.float32)
    for i in range(ny):
        for j in range(nx):
            med[i, j] = np.median(s[ey[i]:ey[i + 1], ex[j]:ex[j + 1]])
    med = _median3(med)
    # block centres -> pixels, linear (constant beyond the outer centres), separably
    wy = _linear_weights(h, 0.5 * (ey[:-1] + ey[1:]) - 0.5)
    wx = _linear_weights(w, 0.5 * (ex[:-1] + ex[1:]) - 0.5)
    return (wy @ med @ wx.T).astype(np.float32)


def _linear_weights(n: int, centres: np.ndarray) -> np.ndarray:
    """(n, len(centres)) weights of linear interpolation from the centres to 0..n-1."""
    k = centres.size
    out = np.zeros((n, k), np.float32)
    if k == 1:
        out[:, 0] = 1.0
        return out
    f = np.interp(np.arange(n), centres, np.arange(k))
    i = np.minimum(f.astype(int), k - 2)
    t = (f - i).astype(np.float32)
    out[np.arange(n), i] = 1.0 - t
    out[np.arange(n), i + 1] += t
    return out


def stationary_light(frame_a: np.ndarray, frame_b: np.ndarray, *, length: int = LENGTH,
                     block: int = BLOCK, k: float = K_NOISE,
                     extent: int = EXTENT, thick: float = THICK, shot: float | None = SHOT,
                     grow: int = GROW, move: float | None = MOVE,
                     masked: np.ndarray | None = None) -> StationaryLight:
    """The light that is the same in both frames of a pair, from the pair alone (see the
    module docstring).  The frames: float arrays of one shape (pre-processed); ``masked``:
    None or a bool array of that shape, True where a pixel is masked out."""
    a = np.asarray(frame_a, np.float32)
    b = np.asarray(frame_b, np.float32)
    m = np.minimum(a, b)
    s = _opened(m, length)
    excess = s - _floor(s, block)
    if masked is not None:
        masked = np.asarray(masked, bool)
        if not masked.any():
            masked = None
    if masked is None:
        dev = np.abs(excess - np.median(excess))
    else:
        if masked.shape != m.shape:
            raise InputError(f"the mask of the stationary light is {masked.shape[0]}x"
                             f"{masked.shape[1]} px but the frames are {m.shape[0]}x"
                             f"{m.shape[1]} px; give a mask of the frames' size")
        free = excess[~masked]
        dev = np.abs(free - np.median(free)) if free.size else np.zeros(1, np.float32)
    spread = 1.4826 * float(np.median(dev))
    if spread == 0.0:  # quantised, mostly flat: the mean deviation (> 0 unless constant)
        spread = float(dev.mean())
    threshold = k * spread
    above = excess > threshold
    if masked is not None:
        above &= ~masked
    if threshold <= 0.0 or not _long_enough(above, extent) or not _blocks_reach(above, extent):
        return StationaryLight(None, 0.0, threshold)
    from scipy import ndimage  # deferred (~0.3-0.8 s to import): only where one may be

    labels, n = ndimage.label(above, structure=np.ones((3, 3), bool))
    if n == 0:
        return StationaryLight(None, 0.0, threshold)
    keep = np.zeros(n + 2, bool)  # n + 1: the masked pixels, in no region
    if masked is not None:
        labels[masked] = n + 1
    flat = labels.ravel()
    areas = np.bincount(flat, minlength=n + 2)
    objects = ndimage.find_objects(labels, max_label=n)
    for i, sl in enumerate(objects, start=1):
        if sl is None:
            continue
        reach = max(sl[0].stop - sl[0].start, sl[1].stop - sl[1].start)
        keep[i] = reach >= extent and areas[i] <= thick * reach
    var0 = None
    if keep.any() and (shot is not None or move is not None):
        # the spread of A - B in each region and outside all of them (label 0)
        d = (a.astype(np.float64) - b).ravel()
        s1 = np.bincount(flat, weights=d, minlength=n + 2)
        s2 = np.bincount(flat, weights=d * d, minlength=n + 2)
        var = np.maximum(s2 / np.maximum(areas, 1) - (s1 / np.maximum(areas, 1)) ** 2, 0.0)
        var0 = max(float(var[0]), 1e-30)
        if shot is not None:
            # the light's shot noise, where the particle images are lost in it
            keep &= np.sqrt(var) <= shot * np.sqrt(var0)
    if keep.any() and move is not None:
        for i in np.flatnonzero(keep):
            keep[i] = (_moved(a, b, labels, i, objects[i - 1], length, grow, masked)
                       <= move * var0)
    if not keep.any():
        return StationaryLight(None, 0.0, threshold)
    region = keep[labels]
    if grow > 0:  # by a square (separable: fast), as ``grow`` 8-connected dilations
        region = ndimage.maximum_filter(region, size=2 * grow + 1, mode="constant")
    if masked is not None:
        region &= ~masked
    light = np.where(region, np.maximum(excess, 0.0), 0.0).astype(np.float32)
    if _integral(frame_a) and _integral(frame_b):
        # whole grey levels (rounded down: a frame minus the light stays at least the
        # floor), so that the frames keep their lattice of grey levels: the noise floors
        # measured on it (pairs_cl.lattice: particle detection, 'no signal' test) are
        # those of the camera, everywhere
        np.floor(light, out=light)
    return StationaryLight(light, float(region.mean()), threshold)


def _moved(a: np.ndarray, b: np.ndarray, labels: np.ndarray, i: int, sl, length: int,
           grow: int, masked: np.ndarray | None = None, reach: int = SHIFT_REACH) -> float:
    """What region ``i`` (bounding box ``sl``) would leave if its light moved: the mean
    square of opened A minus opened B over its pixels (grown by ``grow``, the masked ones
    left out) at zero shift,
    less its least value over the integer shifts up to ``reach`` px, refined by a parabola
    along x and along y through the least one (grey levels squared)."""
    from scipy import ndimage

    h, w = a.shape
    pad = length + reach + grow
    y0, y1 = max(sl[0].start - pad, 0), min(sl[0].stop + pad, h)
    x0, x1 = max(sl[1].start - pad, 0), min(sl[1].stop + pad, w)
    oa = _opened(a[y0:y1, x0:x1], length)
    ob = _opened(b[y0:y1, x0:x1], length)
    sel = labels[y0:y1, x0:x1] == i
    if grow > 0:
        sel = ndimage.maximum_filter(sel, size=2 * grow + 1, mode="constant")
    if masked is not None:
        sel &= ~masked[y0:y1, x0:x1]
    # the pixels whose every shifted partner is inside the box
    sel[:reach], sel[-reach:], sel[:, :reach], sel[:, -reach:] = False, False, False, False
    ys, xs = np.nonzero(sel)
    if ys.size == 0:
        return 0.0
    va = oa[ys, xs].astype(np.float64)
    n = 2 * reach + 1
    res = np.empty((n, n))
    for dy in range(-reach, reach + 1):
        for dx in range(-reach, reach + 1):
            res[dy + reach, dx + reach] = np.mean((va - ob[ys + dy, xs + dx]) ** 2)
    j = np.unravel_index(int(np.argmin(res)), res.shape)
    least = res[j]
    for axis in (0, 1):  # the parabola's drop below the least sample, along y and x
        k = j[axis]
        if 0 < k < n - 1:
            lo = res[(k - 1, j[1]) if axis == 0 else (j[0], k - 1)]
            hi = res[(k + 1, j[1]) if axis == 0 else (j[0], k + 1)]
            den = lo - 2.0 * least + hi
            if den > 0:
                least -= (lo - hi) ** 2 / (8.0 * den)
    return float(res[reach, reach] - max(least, 0.0))


def _integral(frame) -> bool:
    f = np.asarray(frame)
    return f.dtype.kind in "iub" or bool(np.all(f == np.rint(f)))


def remove_stationary(frame_a: np.ndarray, frame_b: np.ndarray, **kw
                      ) -> tuple[np.ndarray, np.ndarray, StationaryLight]:
    """Both frames minus their stationary light (:func:`stationary_light`; the frames
    themselves, unchanged, where none was found) and what was found."""
    found = stationary_light(frame_a, frame_b, **kw)
    if found.light is None:
        return frame_a, frame_b, found
    return frame_a - found.light, frame_b - found.light, found
