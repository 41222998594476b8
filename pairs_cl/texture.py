"""Which interrogation windows hold a usable image signal (the 'no signal' validation).

A window whose image content is at the camera's noise floor measures nothing: its
correlation peak is noise and its vector random (an unseeded corner, the black half of
a frame, the solid behind a wall, a glare wall without particles).  :class:`SignalMap`
tells them from the frames themselves, with one threshold for every recording:

* the **noise floor** ``n`` of each frame: the median absolute finest diagonal Haar
  wavelet coefficient over 0.6745 (Donoho & Johnstone 1994), ``HH = (x00 - x01 - x10 +
  x11) / 2`` on the 2x2 blocks.  Background pixels are the majority of a PIV image, so
  the median is the camera noise's (particle images raise it a little: the estimate errs
  towards fewer flags).  An integer frame's floor is at least its quantisation noise,
  1/sqrt(12) grey level;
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
``ValidationConfig.signal_min`` (1.3 in ``accurate``; docs/presets.md gives the
measurements).  The work is, per frame, one pass over its 2x2 blocks and two summed-area tables of a
quarter of its size on the host (numpy, ~1 % of ``accurate`` at 1 MPx); the window sums
of any grid of any pass come from the tables' four corners.
"""

from __future__ import annotations

import numpy as np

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


def noise_floor(frame: np.ndarray, hh: np.ndarray | None = None) -> float:
    """The camera-noise std of ``frame`` in grey levels (see the module's docstring);
    ``hh`` its Haar coefficients if :func:`binned` made them already."""
    if hh is None:
        hh = binned(frame)[1]
    n = float(np.median(np.abs(hh))) / _MAD
    integer = np.issubdtype(np.asarray(frame).dtype, np.integer)
    return max(n, 1.0 / np.sqrt(12.0)) if integer else max(n, 1e-12)


def _table(q: np.ndarray) -> np.ndarray:
    """Summed-area table of ``q`` with a zero first row and column (float64)."""
    t = np.zeros((q.shape[0] + 1, q.shape[1] + 1))
    np.cumsum(q, axis=0, dtype=np.float64, out=t[1:, 1:])
    np.cumsum(t[1:, 1:], axis=1, out=t[1:, 1:])
    return t


def band_pass(blocks: np.ndarray) -> np.ndarray:
    """The band-pass of the 2x2 block sums ``blocks`` (:func:`binned`): each block's mean
    less the mean of the 5x5 blocks (10x10 px) around it (float64; beyond the edges the
    blocks continue by odd reflection, so a ramp of light stays without texture there)."""
    r = _OUTER // 2
    t = _table(np.pad(np.asarray(blocks, np.float64), r, mode="reflect", reflect_type="odd"))
    h, w = np.shape(blocks)
    k = _OUTER
    outer = t[k:k + h, k:k + w] - t[:h, k:k + w] - t[k:k + h, :w] + t[:h, :w]
    return blocks * 0.25 - outer * (1.0 / (4 * k * k))


class SignalMap:
    """The texture of every window of a pair of frames (see the module's docstring).

    ``SignalMap(a, b).texture(grid)``: the (ny, nx) texture of the windows of ``grid``
    (the lower of frames A and B, in units of the noise); ``.no_signal(grid,
    signal_min)``: the windows below ``signal_min``.  ``noise``: each frame's floor.
    """

    def __init__(self, frame_a: np.ndarray, frame_b: np.ndarray):
        self.shape = tuple(np.shape(frame_a))
        noise, self._tables = [], []
        for f in (frame_a, frame_b):
            blocks, hh = binned(f)
            n = noise_floor(f, hh)
            p = band_pass(blocks)
            p *= 1.0 / (BAND_GAIN * n)
            np.square(p, out=p)
            noise.append(n)
            self._tables.append(_table(p))
        self.noise = tuple(noise)

    def texture(self, grid: Grid) -> np.ndarray:
        """(ny, nx): each window's RMS band-pass over the noise (min of A and B), from
        the 2x2 blocks inside the window."""
        wh, ww = grid.window
        oy, ox = grid.origins()
        h, w = self._tables[0].shape[0] - 1, self._tables[0].shape[1] - 1
        y0, y1 = np.clip((oy + 1) // 2, 0, h), np.clip((oy + wh) // 2, 0, h)
        x0, x1 = np.clip((ox + 1) // 2, 0, w), np.clip((ox + ww) // 2, 0, w)
        count = np.maximum((y1 - y0) * (x1 - x0), 1)
        out = None
        for t in self._tables:
            s = t[y1, x1] - t[y0, x1] - t[y1, x0] + t[y0, x0]
            r = np.sqrt(np.maximum(s, 0.0) / count)
            out = r if out is None else np.minimum(out, r)
        return out.reshape(grid.shape)

    def no_signal(self, grid: Grid, signal_min: float) -> np.ndarray:
        """(ny, nx) bool: the windows of ``grid`` whose texture is below ``signal_min``."""
        return self.texture(grid) < signal_min
