"""Which interrogation windows hold a usable image signal (the 'no signal' validation).

A window whose image content is at the camera's noise floor measures nothing: its
correlation peak is noise and its vector random (an unseeded corner, the black half of
a frame, the solid behind a wall, a glare wall without particles).  :class:`SignalMap`
tells them from the frames themselves, with one threshold for every recording:

* the **noise floor** ``n`` of each frame: the median absolute finest diagonal Haar
  wavelet coefficient over 0.6745 (Donoho & Johnstone 1994), ``HH = (x00 - x01 - x10 +
  x11) / 2`` on the 2x2 blocks.  Background pixels are the majority of a PIV image, so
  the median is the camera noise's (particle images raise it a little: the estimate errs
  towards fewer flags), taken over the 2x2 blocks outside the mask.  The median is that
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
measurements).  The work is, per frame, a few passes over its 2x2 blocks on the host (numpy, sums of
slices and running sums); the window sums of any grid come from running sums of the
blocks' energy along the rows, taken at the grid's columns.
"""

from __future__ import annotations

import numpy as np

from .lattice import lattice_median, quantum
from .windows import Grid

__all__ = ["SignalMap", "binned", "band_pass", "noise_floor", "BAND_GAIN"]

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
    noise floor (:func:`noise_floor`).
    """

    def __init__(self, frame_a: np.ndarray, frame_b: np.ndarray, *,
                 masked: np.ndarray | None = None):
        self.shape = tuple(np.shape(frame_a))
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

    def texture(self, grid: Grid) -> np.ndarray:
        """(ny, nx): each window's RMS band-pass over the noise (min of A and B), from
        the 2x2 blocks inside the window (row sums by a running sum along each block row,
        taken at the grid's columns, then a running sum of those down the columns)."""
        wh, ww = grid.window
        h, w = self._rows[0].shape[0], self._rows[0].shape[1] - 1
        oy = grid.y0 + grid.step[0] * np.arange(grid.ny)
        ox = grid.x0 + grid.step[1] * np.arange(grid.nx)
        y0, y1 = np.clip((oy + 1) // 2, 0, h), np.clip((oy + wh) // 2, 0, h)
        x0, x1 = np.clip((ox + 1) // 2, 0, w), np.clip((ox + ww) // 2, 0, w)
        count = np.maximum((y1 - y0)[:, None] * (x1 - x0)[None, :], 1)
        out = None
        for c in self._rows:
            cols = np.zeros((h + 1, grid.nx))
            np.cumsum(c[:, x1] - c[:, x0], axis=0, out=cols[1:])
            s = cols[y1] - cols[y0]
            r = np.sqrt(np.maximum(s, 0.0) / count)
            out = r if out is None else np.minimum(out, r)
        return out

    def no_signal(self, grid: Grid, signal_min: float) -> np.ndarray:
        """(ny, nx) bool: the windows of ``grid`` whose texture is below ``signal_min``
        (made once per grid and threshold: do not modify it)."""
        key = (grid, float(signal_min))
        if key not in self._flags:
            self._flags[key] = self.texture(grid) < signal_min
        return self._flags[key]
