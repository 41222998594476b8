"""Interrogation-window grids and correlation weighting windows.

A window of (height, width) = (wh, ww) whose top-left pixel is (y0, x0) covers pixels
y0 .. y0+wh-1 and x0 .. x0+ww-1; its vector belongs to its centre,
``(x0 + (ww-1)/2, y0 + (wh-1)/2)`` in px (pixel centres at integers).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import ConfigError, InputError
from .registry import WEIGHTINGS

__all__ = ["Grid", "make_grid", "fft_size", "padded_weight", "weighting_window", "window_profile"]


@dataclass(frozen=True)
class Grid:
    """A regular grid of interrogation windows over an image.

    Attributes
    ----------
    image_shape : (int, int)
        (height, width) of the image, px.
    window : (int, int)
        (height, width) of the windows, px.
    step : (int, int)
        (dy, dx) between window centres, px.
    ny, nx : int
        Number of windows along y and x.
    y0, x0 : int
        Top-left pixel of the first window.
    """

    image_shape: tuple[int, int]
    window: tuple[int, int]
    step: tuple[int, int]
    ny: int
    nx: int
    y0: int
    x0: int

    @property
    def shape(self) -> tuple[int, int]:
        return (self.ny, self.nx)

    @property
    def size(self) -> int:
        return self.ny * self.nx

    @property
    def x(self) -> np.ndarray:
        """Window-centre x coordinates, px (length nx)."""
        return self.x0 + (self.window[1] - 1) / 2.0 + self.step[1] * np.arange(self.nx)

    @property
    def y(self) -> np.ndarray:
        """Window-centre y coordinates, px (length ny)."""
        return self.y0 + (self.window[0] - 1) / 2.0 + self.step[0] * np.arange(self.ny)

    def origins(self) -> tuple[np.ndarray, np.ndarray]:
        """Top-left (y0, x0) of every window, flattened row-major (int32 arrays)."""
        oy = self.y0 + self.step[0] * np.arange(self.ny, dtype=np.int32)
        ox = self.x0 + self.step[1] * np.arange(self.nx, dtype=np.int32)
        gy, gx = np.meshgrid(oy, ox, indexing="ij")
        return gy.ravel().astype(np.int32), gx.ravel().astype(np.int32)


def make_grid(image_shape, window, step) -> Grid:
    """The grid of windows of size ``window`` every ``step`` px, centred in the image."""
    h, w = (int(image_shape[0]), int(image_shape[1]))
    wh, ww = window
    sy, sx = step
    if wh > h or ww > w:
        raise InputError(
            f"interrogation window {wh}x{ww} px is larger than the image {h}x{w} px; "
            f"use smaller windows (PassConfig.window) or a larger image"
        )
    ny = (h - wh) // sy + 1
    nx = (w - ww) // sx + 1
    y0 = (h - wh - (ny - 1) * sy) // 2
    x0 = (w - ww - (nx - 1) * sx) // 2
    return Grid((h, w), (wh, ww), (sy, sx), ny, nx, y0, x0)


def window_profile(kind: str, xi: np.ndarray, *, sigma: float = 0.2) -> np.ndarray:
    """A weighting window's 1-D profile at normalised positions ``xi`` in [-1/2, 1/2]
    (0 = window centre, +-1/2 = its edges); zero outside.

    Kinds: ``tophat``; ``tophat_reduced`` (a top-hat over the central half, |xi| <= 1/4:
    half the window's size with the full window's search room); ``blackman``;
    ``blackman_harris3`` / ``blackman_harris4`` (3- and 4-term Blackman-Harris, Harris
    1978); ``gaussian`` (standard deviation ``sigma`` times the window size); ``hann``;
    ``triangular``; ``nogueira1999`` (Nogueira, Lecuona & Rodriguez 1999, the local field
    correction weight 4 xi^2 - 4|xi| + 1, scaled to peak 1); ``nogueira2005`` (Nogueira, Lecuona,
    Rodriguez, Alfaro & Acosta 2005, "Limits on the resolution of correlation PIV iterative
    methods. Practical implementation and design of weighting functions", Exp. Fluids
    39:314-321, their equation 6: the 1999 parabola plus four cosine harmonics,

        [3 (4 xi^2 - 4|xi| + 1) + 0.15 cos(4 pi xi) + 0.20 cos(6 pi xi)
         + 0.10 cos(8 pi xi) + 0.05 cos(10 pi xi)] / 3.5,

    scaled by 1/3.5 to peak at 1; it is 0.2 at |xi| = 1/4 and 0 at the edges).  The formula
    as two public codes give it: PaIRS-UniNa (``PaIRS_UniNa/mtfPIV.py``, window type 21,
    "Nogueira 2005", with the same 1/3.5) and FranckLab/FIDVC (``Matlab Code/DVC.m``,
    ``generateMTF``, unscaled, citing the paper's equation 6).
    """
    xi = np.asarray(xi, dtype=np.float64)
    profile = WEIGHTINGS.get(kind) if isinstance(kind, str) else None
    if profile is None:
        raise ConfigError(f"weighting must be one of {', '.join(WEIGHTINGS)}; got {kind!r}")
    inside = np.abs(xi) <= 0.5 + 1e-12
    w = profile(xi, sigma)
    return np.where(inside, np.clip(w, 0.0, None), 0.0)


def _profile(kind: str, n: int, sigma: float) -> np.ndarray:
    # samples at the pixel centres of a window of n px: no wasted zero edges
    xi = (np.arange(n) + 0.5) / n - 0.5
    return window_profile(kind, xi, sigma=sigma)


def weighting_window(kind: str, window, *, sigma: float = 0.2) -> np.ndarray:
    """The effective weighting window (height, width), float64, peak near 1.

    The correlation multiplies each frame's window by the square root of this array, so
    that the weight of the displacement field inside a window is this array itself.
    """
    wh, ww = window
    return np.outer(_profile(kind, wh, sigma), _profile(kind, ww, sigma))


def fft_size(window) -> tuple[int, int]:
    """The FFT plane (h, w) that correlates windows of ``window`` px: each size rounded up
    to a power of two.  A smaller window sits centred in it, zero-padded (its weight is
    zero outside, and its mean is taken over the window only), so the vector belongs to the
    same centre and shifts up to half the padding are free of wrap-around."""
    return tuple(1 << (int(n) - 1).bit_length() for n in window)


def padded_weight(weight: np.ndarray, plane) -> np.ndarray:
    """``weight`` (h, w) centred in a zero array of ``plane`` (H, W) (H - h, W - w even)."""
    h, w = weight.shape
    ph, pw = plane
    if (ph, pw) == (h, w):
        return weight
    oy, ox = (ph - h) // 2, (pw - w) // 2
    out = np.zeros((ph, pw), dtype=weight.dtype)
    out[oy:oy + h, ox:ox + w] = weight
    return out
