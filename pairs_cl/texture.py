"""Which interrogation windows hold a usable image signal (the 'no signal' validation).

A window whose image content is at the camera's noise floor measures nothing: its
correlation peak is noise and its vector random (an unseeded corner, the black half of
a frame, the solid behind a wall, a glare wall without particles).  :class:`SignalMap`
tells them from the frames themselves, with one threshold for every recording:

* the **noise floor** ``n`` of each frame: the median absolute finest diagonal Haar
  wavelet coefficient over 0.6745 (Donoho & Johnstone 1994), ``HH = (x00 - x01 - x10 +
  x11) / 2`` on the 2x2 blocks.  Background pixels are the majority of a PIV image, so
  the median is the camera noise's (particle images raise it a little, SNR 10: 1.25x,
  and the texture is over the floor: the estimate errs towards *more* flags; where
  dense fine seeding covers the frame the median is the particles', not the camera's:
  PIV Challenge 2001 case A, 25.8 grey levels against 2.2 in its vortex core, whose
  thinned seeding then reads as texture 0.4-1.1: the particle count below), taken over
  the 2x2 blocks outside the mask.  The median is that
  of values on the frame's lattice of grey levels, interpolated within its bin
  (:mod:`pairs_cl.lattice`: the plain median jumped by 0.74 grey level, so that a
  camera's gain moved the floor by +-12 % and the flags of one SNR-4 recording from
  0.3 % to 53 % of its windows); the floor is at least the quantisation noise,
  1/sqrt(12) of the quantum (grey level).  The frames are the recorded ones (their
  dtype kept), after rotation, flip and region of interest only: the intensity
  pre-processing is not camera noise (:class:`SignalMap`);
* the **texture** of each window: the RMS over the window of a band-pass at the scale
  of particle images, on the 2x2 blocks of the frame (each block's mean less the mean of
  the 10x10 px around it: a smooth background, glare or uneven light has none of it),
  divided by ``g n``, ``g`` = :data:`BAND_GAIN` the band-pass's gain on white noise.
  Pure noise gives 0.97 +- 0.04 (32 px windows, at most 1.13 of 15 000), a seeded window
  far more: at least 1.36 on every synthetic condition of :mod:`pairs_cl.synthetic` (SNR
  5 the lowest; at 0.005 particles/px the windows with 0-1 particles go down to 0.84),
  3.3 on the real pair exp1_001 (1st percentile), 0.3-0.5 in the unseeded corner of
  OpenPIV's 2image pairs against 2.5-3.5 in their flow.

A window is *without signal* when the texture of frame A or frame B is below
``ValidationConfig.signal_min`` (1.15 in ``accurate``; docs/presets.md gives the
measurements) and, with ``ValidationConfig.signal_particles`` (8 in ``accurate``),
frames A and B hold fewer particle images than that in it (the geometric mean of their
counts: none where either holds none): a thinned seeding over a dark background, in a
frame whose floor is its dense seeding's, is measurable
(case A's core: within 0.20 px of PaIRS-UniNa at 40-80 px from its centre).  The
**particle count** (:func:`particle_blocks`) takes the local maxima of the frame smoothed
by a 3x3 binomial (:mod:`pairs_cl.seeding`'s detector) that stand out of their 16 px
cell's median by :data:`PEAK_THRESHOLD` (4) times the cell's own noise and by
:data:`PEAK_FLOOR` (5 %) of the brightest images' height.  The cell's noise
(:func:`local_noise`) is the lower quartile of its absolute pixel differences along the
rows and down the columns (the larger), the background's where particle images are not
dense, not the frame's median (the particles', the cause above); the 5 % keeps the
maxima of noise clipped at the black level out (its lower quartile reads as no noise),
and a frame whose brightest images stand out of its noise by less than
:data:`BRIGHT_MIN` counts nothing (noise alone).  The windows of low texture of
the real pairs count (32 px windows, the 99th percentile): ``2image_0`` 1.4 (its unseeded
corner and left edge: none of its flags lost), ``pair_4``'s black half, the walls around
the ``Pattern_1`` tank and the surf pair's dark rocks 0, ``Camera1-0101``'s dark bands 7.7
(59 of 6535 reach 8), the thinned core of case A a median of 12.5.  Limits: noise
clipped at the black level in a frame without particle images brighter than 20 times its
maxima, and noise correlated over more than a pixel (JPEG), read as particle images; the
texture alone does not flag the latter either.

The work is, per frame, a few passes over its 2x2 blocks on the host (numpy, sums of
slices and running sums); the window sums of any grid come from running sums of the
blocks' energy along the rows, taken at the grid's columns.  The count is made only
where a window's texture is below ``signal_min``, in the 128 px tiles holding such
windows (after one pass over the frame for the brightest images' height).
"""

from __future__ import annotations

import numpy as np

from .lattice import lattice_median, quantum
from .windows import Grid

__all__ = ["SignalMap", "binned", "band_pass", "noise_floor", "local_noise",
           "particle_blocks", "BAND_GAIN", "PEAK_THRESHOLD"]

#: the band-pass's gain on white noise (per pixel of the frame): its taps are 1/4 - 1/100
#: on the 2x2 block and -1/100 on the other 96 pixels of the 10x10 block around it
BAND_GAIN = float(np.sqrt(4 * 0.24 ** 2 + 96 * 0.01 ** 2))
_MAD = 0.6745  # median |x| / std of a normal variable
_OUTER = 5  # the band-pass's outer box, in 2x2 blocks


def binned(frame: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The frame's 2x2 block sums and finest diagonal Haar coefficients, (h//2, w//2)
    float32 each (an odd last row or column left out)."""
    f = np.asarray(frame)
    h, w = f.shape[0] // 2 * 2, f.shape[1] // 2 * 2
    f = f[:h, :w].astype(np.float32)
    p, q, r, s = f[0::2, 0::2], f[0::2, 1::2], f[1::2, 0::2], f[1::2, 1::2]
    return (p + q) + (r + s), 0.5 * ((p - q) - (r - s))


def noise_floor(frame: np.ndarray, hh: np.ndarray | None = None, *,
                masked: np.ndarray | None = None) -> float:
    """The camera-noise std of ``frame`` in grey levels (see the module's docstring);
    ``hh`` its Haar coefficients if :func:`binned` made them already; ``masked`` (bool,
    the frame's shape, True = not fluid): the 2x2 blocks touching it are left out (a
    textured body behind the mask is not camera noise), unless every block does.  The
    median is taken over every other coefficient of every other row (a regular
    subsample: a quarter of the work for ~0.2 % of spread at 1 MPx)."""
    if hh is None:
        hh = binned(frame)[1]
    coef = np.abs(hh)
    flat = coef[::2, ::2].ravel()
    if masked is not None:
        m = np.asarray(masked, bool)[:coef.shape[0] * 2, :coef.shape[1] * 2]
        live = ~((m[0::2, 0::2] | m[0::2, 1::2]) | (m[1::2, 0::2] | m[1::2, 1::2]))
        kept = coef[::2, ::2][live[::2, ::2]]
        if kept.size:
            flat = kept
    # the coefficients of a frame on a lattice of q (integer grey levels: q = 1) are
    # multiples of q/2: their median is interpolated within its bin (pairs_cl.lattice),
    # else it would jump by 0.74 q between lattice values
    q = quantum(frame)
    n = lattice_median(flat, 0.5 * q) / _MAD if flat.size else 0.0
    return max(n, q / np.sqrt(12.0), 1e-12)


#: a particle image of the count stands out of its cell's median by this many local noise
#: std (after the 3x3 binomial): pure white noise, row-offset (line) noise and 16-bit
#: noise give at most 1 per 32 px window (512x512 frames), never 8
PEAK_THRESHOLD = 4.0
#: and by this share of the brightest images' height over the background (the engine's
#: detector, :data:`pairs_cl.seeding.FLOOR`, takes 2 %): where the noise of an unseeded
#: region is clipped at the black level its lower quartile reads as no noise, and its
#: maxima of a few grey levels counted as particle images at 2 % (a clipped-noise core in
#: dense seeding: 22 per 32 px window, none at 5 %); images fainter than 1/20 of the
#: brightest carry under 0.3 % of their correlation energy each
PEAK_FLOOR = 0.05
#: nothing is counted in a frame whose brightest images stand out of the background by
#: less than this many times the frame's noise (its pixel differences' MAD, after the
#: binomial, :func:`pairs_cl.seeding._noise_std`): a frame of noise alone, clipped at the
#: black level, has no bright images to set :data:`PEAK_FLOOR` over its noise's maxima
#: (measured, 512x512: noise of 3 grey levels about 1 and 3: 7.1 and 4.9, white noise
#: 4.3; but 11.1 about 0, half the pixels black; the real pairs 11.2 (PIV Challenge case
#: B, dense: its noise estimate is its particles') to 990)
BRIGHT_MIN = 8.0
_CELL = 16  # the cells of the local noise and background, px (those of pairs_cl.seeding)
_P25 = 0.3186  # the 25th percentile of |x| / std of a normal variable


def _lattice_quantile(values: np.ndarray, p: float, step: float,
                      live: np.ndarray | None = None, least: int = 16) -> np.ndarray:
    """The ``p``-quantile of each row of ``values`` (>= 0, on multiples of ``step``),
    interpolated within its bin as :func:`pairs_cl.lattice.lattice_median` does (bin k:
    ``(k - 1/2) step .. (k + 1/2) step``, bin 0: ``0 .. step/2``); plain where ``step``
    is 0.  With ``live`` (bool, the shape of ``values``) over each row's live entries only,
    NaN where fewer than ``least`` are live; the same numbers where all are."""
    if live is None:
        n = values.shape[-1]
        k = min(max(int(p * n), 0), n - 1)
        v = np.partition(values, k, axis=-1)[..., k]
        out = np.empty(values.shape[0])
        ok = slice(None)
    else:
        n = live.sum(axis=-1)
        k = np.clip((p * n).astype(int), 0, np.maximum(n - 1, 0))
        v = np.sort(np.where(live, values, np.inf), axis=-1)
        v = np.take_along_axis(v, k[:, None], axis=-1)[:, 0]
        out = np.full(values.shape[0], np.nan)
        ok = n >= least
        values, live, v, n = values[ok], live[ok], v[ok], n[ok]
    if step <= 0:
        out[ok] = v
        return out
    half = 0.5 * step
    below = values < (v - half)[:, None]
    at = np.abs(values - v[:, None]) < half
    if live is not None:
        below &= live
        at &= live
    below = np.count_nonzero(below, axis=-1) / n
    at = np.count_nonzero(at, axis=-1) / n
    lo = np.maximum(v - half, 0.0)
    width = np.where(v < half, half, step)
    out[ok] = lo + width * np.clip((p - below) / np.maximum(at, 1e-12), 0.0, 1.0)
    return out


def _cells(f: np.ndarray, cell: int, rows, cols, size: int) -> np.ndarray:
    """The ``size`` x ``size`` px of ``f`` from the corner of each cell (``rows``,
    ``cols``) of ``cell`` px: (k, size, size) float32."""
    r = np.asarray(rows)[:, None, None] * cell + np.arange(size)[None, :, None]
    c = np.asarray(cols)[:, None, None] * cell + np.arange(size)[None, None, :]
    return np.asarray(f[r, c], np.float32)


def local_noise(frame: np.ndarray, cell: int = _CELL, *,
                which: np.ndarray | None = None,
                masked: np.ndarray | None = None) -> np.ndarray:
    """The camera noise's std in each ``cell`` x ``cell`` px cell of ``frame`` (grey
    levels, (ceil(h/cell), ceil(w/cell)); a partial cell at the far edges takes its whole
    neighbour's; only the cells of ``which`` (bool, that shape) where given, NaN
    elsewhere): from the 25th percentile of the absolute pixel differences along the rows
    and along the columns (the larger of the two: row-offset noise is invisible to the
    differences along a row), interpolated within its lattice bin, at least the
    quantisation noise.  The lower quartile is the background's where particle images
    cover less than about half of the cell's pixel pairs; the median of the frame's Haar
    coefficients (:func:`noise_floor`) is the particles' where dense fine seeding covers
    most of the frame (PIV Challenge 2001 case A: 25.8 grey levels, against 2.2 in its
    vortex core, whose seeding thinned out).  ``masked`` (bool, the frame's shape): the
    differences touching a masked pixel are left out (a cell with fewer than 16 left
    along both axes gets NaN: nothing is counted there), so that a masked body's flat
    image does not pull the quartile of the cells it straddles down."""
    f = np.asarray(frame)
    q = quantum(frame)
    h, w = f.shape
    ny, nx = -(-h // cell), -(-w // cell)
    hy, wx = (h - 1) // cell, (w - 1) // cell  # whole cells of the differences
    if hy == 0 or wx == 0:
        return np.full((ny, nx), max(q / np.sqrt(12.0), 1e-12))
    want = np.ones((ny, nx), bool) if which is None else np.asarray(which, bool)
    # a cell's estimate, or its whole neighbour's at the far edges
    src = want.copy()
    src[hy - 1] |= want[hy:].any(axis=0)
    src[:, wx - 1] |= want[:, wx:].any(axis=1)
    ry, rx = np.nonzero(src[:hy, :wx])
    est = np.full(ry.size, np.nan)
    b = _cells(f, cell, ry, rx, cell + 1)  # each cell and the next row and column
    mb = None
    if masked is not None and np.any(masked):
        mb = _cells(np.asarray(masked, np.float32), cell, ry, rx, cell + 1) > 0.5
    for d, m in ((b[:, :cell, 1:] - b[:, :cell, :cell], (slice(None, cell), slice(1, None))),
                 (b[:, 1:, :cell] - b[:, :cell, :cell], (slice(1, None), slice(None, cell)))):
        np.abs(d, out=d)
        live = None if mb is None else ~(mb[:, m[0], m[1]] | mb[:, :cell, :cell])
        e = _lattice_quantile(d.reshape(ry.size, -1), 0.25, q,
                              None if live is None else live.reshape(ry.size, -1))
        est = np.fmax(est, e / (_P25 * np.sqrt(2.0)))
    full = np.full((ny, nx), np.nan)
    full[ry, rx] = est
    full[hy:, :wx] = full[hy - 1:hy, :wx]
    full[:, wx:] = full[:, wx - 1:wx]
    out = np.maximum(full, q / np.sqrt(12.0))
    out[~want] = np.nan
    return out


_TILE = 8  # the candidates are found in tiles of 8 x 8 cells (128 px), as asked for


class _Peaks:
    """The particle images of a frame for the 'no signal' count (:func:`particle_blocks`):
    found in the tiles of the cells asked for, their thresholds made per cell, once."""

    def __init__(self, frame: np.ndarray, masked: np.ndarray | None,
                 threshold: float = PEAK_THRESHOLD):
        from .seeding import _binomial16, _brightest, _cell_median, _noise_std

        self.frame, self.threshold = frame, float(threshold)
        self.masked = None if masked is None else np.asarray(masked, bool)
        f = np.asarray(frame, np.float32)
        h, w = f.shape
        self.shape, self.blocks = (h, w), (h // 2, w // 2)
        self.cells = (-(-h // _CELL), -(-w // _CELL))
        self.height = np.full(self.cells, np.nan)  # the least height per cell (x 16)
        self.tiles = np.zeros((-(-self.cells[0] // _TILE), -(-self.cells[1] // _TILE)), bool)
        self.found: list[tuple[np.ndarray, ...]] = []  # (rows, cols, excess) per tile
        self._s = None
        self.floor = np.inf
        if h < 5 or w < 5:
            return
        # the brightest images' height over the cells' median background, whole frame
        s = _binomial16(f)
        self._s = s  # kept for the tiles of the first call to counts(), then dropped
        self.med = 16.0 * _cell_median(f, _CELL)
        top, live = _brightest(s, _CELL, self.masked)
        base = float(np.median(self.med[live])) if live.any() else float(np.median(self.med))
        self.floor = max(PEAK_FLOOR * (top - base), 1e-12)
        # the binomial keeps 0.375 of white noise's std (pairs_cl.seeding)
        if top - base < BRIGHT_MIN * 16.0 * 0.375 * _noise_std(f, quantum(frame), self.masked):
            self.floor = np.inf  # no particle image stands out of the noise: none counted

    def _find(self, ty: int, tx: int) -> None:
        """The candidates of tile (ty, tx): local maxima of the binomial (ties: the first in
        raster order wins) over their cell's median by at least the brightness floor."""
        from .seeding import _binomial16, local_maxima

        h, w = self.shape
        t = _TILE * _CELL
        r0, r1 = max(ty * t, 2), min((ty + 1) * t, h - 2)  # candidate rows
        c0, c1 = max(tx * t, 2), min((tx + 1) * t, w - 2)
        if r1 <= r0 or c1 <= c0:
            return
        if self._s is not None:  # the whole frame's: pixel (i + 1, j + 1)
            s = self._s[r0 - 2:r1, c0 - 2:c1]
        else:
            s = _binomial16(np.asarray(self.frame[r0 - 2:r1 + 2, c0 - 2:c1 + 2], np.float32))
        # s: rows r0 - 1 .. r1, columns c0 - 1 .. c1
        c = s[1:-1, 1:-1]  # the candidate pixels
        iy, ix = np.arange(r0, r1) // _CELL, np.arange(c0, c1) // _CELL
        iy, ix = local_maxima(s, c > self.med[iy[:, None], ix[None, :]] + self.floor)
        ys, xs = iy + r0, ix + c0
        if self.masked is not None:
            fluid = ~self.masked[ys, xs]
            ys, xs, iy, ix = ys[fluid], xs[fluid], iy[fluid], ix[fluid]
        excess = c[iy, ix] - self.med[ys // _CELL, xs // _CELL]
        self.found.append((ys, xs, excess))

    def counts(self, cells: np.ndarray) -> np.ndarray:
        """Particle images per 2x2 block ((h//2, w//2), float), counted in the cells of
        ``cells`` (bool, the cell lattice; found and given their thresholds now if not
        yet) and in those counted before."""
        cells = np.asarray(cells, bool)
        if not np.isfinite(self.floor):  # nothing stands out of the frame's noise
            self._s = None
            return np.zeros(self.blocks)
        todo = cells & np.isnan(self.height)
        if todo.any():
            ny, nx = self.cells
            pad = np.zeros((self.tiles.shape[0] * _TILE, self.tiles.shape[1] * _TILE), bool)
            pad[:ny, :nx] = todo
            wanted = pad.reshape(self.tiles.shape[0], _TILE, self.tiles.shape[1],
                                 _TILE).any(axis=(1, 3))
            for ty, tx in np.argwhere(wanted & ~self.tiles):
                self._find(int(ty), int(tx))
            self.tiles |= wanted
            self._s = None
            n = local_noise(self.frame, _CELL, which=todo, masked=self.masked)
            # the binomial keeps 0.375 of white noise's std (pairs_cl.seeding)
            hgt = np.maximum(self.threshold * 16.0 * 0.375 * n[todo], self.floor)
            # a cell too masked for a noise estimate counts nothing (and is not asked again)
            self.height[todo] = np.where(np.isnan(hgt), np.inf, hgt)
        out = np.zeros(self.blocks)
        for ys, xs, excess in self.found:
            hgt = self.height[ys // _CELL, xs // _CELL]
            keep = excess > np.where(np.isnan(hgt), np.inf, hgt)
            by, bx = ys[keep] // 2, xs[keep] // 2
            inside = (by < out.shape[0]) & (bx < out.shape[1])
            np.add.at(out, (by[inside], bx[inside]), 1.0)
        return out


def particle_blocks(frame: np.ndarray, *, masked: np.ndarray | None = None,
                    threshold: float = PEAK_THRESHOLD) -> np.ndarray:
    """How many particle images each 2x2 block of ``frame`` holds ((h//2, w//2), float):
    the peak pixels of :mod:`pairs_cl.seeding`'s detector (local maxima of the frame
    smoothed by a 3x3 binomial, over their 16 px cell's median), but over ``threshold``
    times the cell's own noise (:func:`local_noise`, after the binomial) instead of the
    frame's (the frame's is its seeding's where dense fine seeding covers it), so that a
    thinned seeding over a dark background counts, and over :data:`PEAK_FLOOR` of the
    brightest images' height instead of 2 %; peaks on ``masked`` pixels left out."""
    p = _Peaks(frame, masked, threshold)
    return p.counts(np.ones(p.cells, bool))


def band_pass(blocks: np.ndarray) -> np.ndarray:
    """The band-pass of the 2x2 block sums ``blocks`` (:func:`binned`): each block's mean
    less the mean of the 5x5 blocks (10x10 px) around it (float32; beyond the edges the
    blocks continue by odd reflection, so a ramp of light stays without texture there).
    The 5x5 sums are sums of slices: exact in float32 for integer frames up to 16 bits."""
    r, k = _OUTER // 2, _OUTER
    pad = np.pad(np.asarray(blocks, np.float32), r, mode="reflect", reflect_type="odd")
    h, w = np.shape(blocks)
    rows = pad[:, 0:w].copy()
    for j in range(1, k):
        rows += pad[:, j:j + w]
    outer = rows[0:h].copy()
    for i in range(1, k):
        outer += rows[i:i + h]
    outer *= -1.0 / (4 * k * k)
    outer += 0.25 * np.asarray(blocks, np.float32)
    return outer


class SignalMap:
    """The texture of every window of a pair of frames (see the module's docstring).

    ``SignalMap(a, b).texture(grid)``: the (ny, nx) texture of the windows of ``grid``
    (the lower of frames A and B, in units of the noise); ``.no_signal(grid,
    signal_min)``: the windows below ``signal_min``.  ``noise``: each frame's floor.

    ``a``, ``b`` are the frames as recorded (in their own dtype: an integer frame's floor
    is at least its quantisation noise), after the geometry only: the engine passes them
    rotated, flipped and cut to the region of interest but before any intensity
    pre-processing (the high-pass and a background subtraction clip negative values to
    0, which shrinks the median Haar coefficient of the noise far more than its band-pass:
    pure noise then reads as texture: an unseeded region went from 100 % to 8 % flagged
    with ``highpass = 4``; and the float32 of any pre-processing lost the integer floor).
    A static pattern that a background subtraction removes is texture of the recording:
    it is not flagged (mask it).  ``masked`` (bool, the frames' shape): left out of the
    noise floor (:func:`noise_floor`) and of the particle count.  ``particles_min``: a
    window of low texture whose particle count (:meth:`particles`) reaches it holds a
    signal (``ValidationConfig.signal_particles``; None: the texture alone); the frames
    are then kept until the first count.
    """

    def __init__(self, frame_a: np.ndarray, frame_b: np.ndarray, *,
                 masked: np.ndarray | None = None, particles_min: int | None = None):
        self.shape = tuple(np.shape(frame_a))
        self.particles_min = particles_min
        # the frames, for the particle count (made only where a window's texture is low)
        self._frames = (frame_a, frame_b) if particles_min is not None else None
        self._masked = masked
        self._particles: list | None = None
        noise, self._rows = [], []
        for f in (frame_a, frame_b):
            blocks, hh = binned(f)
            n = noise_floor(f, hh, masked=masked)
            p = band_pass(blocks)
            p *= np.float32(1.0 / (BAND_GAIN * n))
            np.square(p, out=p)  # (band-pass / noise)^2 per 2x2 block
            noise.append(n)
            # its running sum along each block row (any grid's window sums start here)
            c = np.zeros((p.shape[0], p.shape[1] + 1))
            np.cumsum(p, axis=1, dtype=np.float64, out=c[:, 1:])
            self._rows.append(c)
        self.noise = tuple(noise)
        self._flags: dict = {}  # no_signal per (grid, signal_min): the passes share grids

    def _blocks(self, grid: Grid):
        """The 2x2 blocks inside each window of ``grid``: the first and one-past-last block
        rows (ny,) and columns (nx,)."""
        wh, ww = grid.window
        h, w = self._rows[0].shape[0], self._rows[0].shape[1] - 1
        oy = grid.y0 + grid.step[0] * np.arange(grid.ny)
        ox = grid.x0 + grid.step[1] * np.arange(grid.nx)
        y0, y1 = np.clip((oy + 1) // 2, 0, h), np.clip((oy + wh) // 2, 0, h)
        x0, x1 = np.clip((ox + 1) // 2, 0, w), np.clip((ox + ww) // 2, 0, w)
        return y0, y1, x0, x1

    @staticmethod
    def _window_sums(rows: np.ndarray, y0, y1, x0, x1) -> np.ndarray:
        """(ny, nx): the sums over each window's blocks of the values whose running sums
        along the block rows are ``rows`` ((h, w + 1))."""
        cols = np.zeros((rows.shape[0] + 1, x0.size))
        np.cumsum(rows[:, x1] - rows[:, x0], axis=0, out=cols[1:])
        return cols[y1] - cols[y0]

    def texture(self, grid: Grid) -> np.ndarray:
        """(ny, nx): each window's RMS band-pass over the noise (min of A and B), from
        the 2x2 blocks inside the window (row sums by a running sum along each block row,
        taken at the grid's columns, then a running sum of those down the columns)."""
        y0, y1, x0, x1 = self._blocks(grid)
        count = np.maximum((y1 - y0)[:, None] * (x1 - x0)[None, :], 1)
        out = None
        for c in self._rows:
            s = self._window_sums(c, y0, y1, x0, x1)
            r = np.sqrt(np.maximum(s, 0.0) / count)
            out = r if out is None else np.minimum(out, r)
        return out

    def particles(self, grid: Grid, where: np.ndarray | None = None) -> np.ndarray:
        """(ny, nx): the particle images each window of ``grid`` holds, the geometric mean
        of frames A's and B's counts (:func:`particle_blocks`; 0 where either holds none;
        the fewer of the two left 18 % of case A's measurable core flagged, against 4 %:
        its frames differ in brightness, and the dimmer one's faint images go uncounted),
        counted in the windows of ``where`` (bool (ny, nx); all by default; 0 in the
        others): the frames' candidates are found once, the thresholds of a cell once it
        is first asked for."""
        if self.particles_min is None:
            raise ValueError("this SignalMap was made without particles_min: it counts "
                             "no particle images")
        if self._particles is None:
            self._particles = [_Peaks(f, self._masked) for f in self._frames]
            self._frames = None
        want = np.ones(grid.shape, bool) if where is None else np.asarray(where, bool)
        cells = _cells_of(grid, want, self._particles[0].cells)
        y0, y1, x0, x1 = self._blocks(grid)
        out = np.ones(grid.shape)
        for p in self._particles:
            n = p.counts(cells)
            c = np.zeros((n.shape[0], n.shape[1] + 1))
            np.cumsum(n, axis=1, out=c[:, 1:])
            out *= self._window_sums(c, y0, y1, x0, x1)
        return np.where(want, np.sqrt(np.maximum(out, 0.0)), 0.0)

    def no_signal(self, grid: Grid, signal_min: float) -> np.ndarray:
        """(ny, nx) bool: the windows of ``grid`` whose texture is below ``signal_min``
        and, with ``particles_min``, whose particle count (:meth:`particles`: the geometric
        mean of frame A's and B's; counted only where a window's texture is low) is below
        that, made once per grid and threshold: do not modify it."""
        key = (grid, float(signal_min))
        if key not in self._flags:
            low = self.texture(grid) < signal_min
            if self.particles_min is not None and low.any():
                low &= self.particles(grid, low) < self.particles_min
            self._flags[key] = low
        return self._flags[key]


def _cells_of(grid: Grid, windows: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Bool ``shape`` (the 16 px cell lattice): the cells that the ``windows`` (bool (ny,
    nx)) of ``grid`` touch."""
    wh, ww = grid.window
    iy, ix = np.nonzero(windows)
    oy = grid.y0 + grid.step[0] * iy
    ox = grid.x0 + grid.step[1] * ix
    ny, nx = shape
    d = np.zeros((ny + 1, nx + 1), np.int64)
    y0, y1 = np.clip(oy // _CELL, 0, ny), np.clip((oy + wh - 1) // _CELL + 1, 0, ny)
    x0, x1 = np.clip(ox // _CELL, 0, nx), np.clip((ox + ww - 1) // _CELL + 1, 0, nx)
    np.add.at(d, (y0, x0), 1)
    np.add.at(d, (y0, x1), -1)
    np.add.at(d, (y1, x0), -1)
    np.add.at(d, (y1, x1), 1)
    return d.cumsum(0).cumsum(1)[:ny, :nx] > 0
