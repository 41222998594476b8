"""Weighted FFT cross-correlation of interrogation windows, batched over a whole pass.

For each window the two frames' windows are cut out, their means removed, multiplied by
the square root of the weighting window, and cross-correlated circularly by FFT:
``R(s) = sum_x a(x) b(x + s) / sqrt(sum a^2 sum b^2)``, so a pattern that moves by +s
from frame A to frame B gives a peak at shift s.  Planes are returned with zero shift at
index [0, 0] (numpy FFT order); shift ``s`` lives at index ``s mod n``.

:func:`correlate_numpy` is the reference; :class:`Correlator` runs ``correlate.cl``.
"""

from __future__ import annotations

import numpy as np

from .windows import Grid

__all__ = ["cut_windows", "correlate_numpy", "Correlator", "correlate_direct_numpy",
           "DirectCorrelator", "direct_span", "plane_bytes", "CHUNK_BYTES"]


def cut_windows(image: np.ndarray, grid: Grid, windows: np.ndarray | None = None) -> np.ndarray:
    """The windows of ``grid`` from ``image`` as a stack (n, wh, ww), a copy; ``windows``
    (flat indices into the grid): those only, in that order."""
    view = np.lib.stride_tricks.sliding_window_view(image, grid.window)
    oy, ox = grid.origins()
    if windows is not None:
        oy, ox = oy[windows], ox[windows]
    return view[oy, ox]


def support_slices(plane, support) -> tuple[slice, slice]:
    """The rows and columns of a window of ``support`` (h, w) px centred in a plane of
    ``plane`` px (the whole plane when ``support`` is None)."""
    if support is None:
        return slice(None), slice(None)
    return tuple(slice((p - n) // 2, (p - n) // 2 + n)
                 for p, n in zip(plane, support, strict=True))


def _prepare(windows: np.ndarray, sqrt_weight: np.ndarray, fluid=None,
             support=None) -> np.ndarray:
    w = windows.astype(np.float64)
    sy, sx = support_slices(w.shape[1:], support)
    if fluid is None:
        w -= w[:, sy, sx].mean(axis=(1, 2), keepdims=True)
        w *= sqrt_weight
        return w
    cnt = fluid[:, sy, sx].sum(axis=(1, 2), keepdims=True)
    mean = np.where(cnt > 0, (w * fluid)[:, sy, sx].sum(axis=(1, 2), keepdims=True)
                    / np.maximum(cnt, 1), 0.0)
    return (w - mean) * sqrt_weight * fluid


def correlate_numpy(image_a, image_b, grid: Grid, weight: np.ndarray, fluid=None,
                    support=None, windows=None) -> np.ndarray:
    """Normalised circular cross-correlation planes (n, wh, ww), float32, zero shift at [0, 0].

    Parameters
    ----------
    image_a, image_b : ndarray (H, W)
        The two (deformed) frames.
    grid : Grid
        The interrogation windows.
    weight : ndarray (wh, ww)
        The effective weighting window (see :func:`pairs_cl.windows.weighting_window`).
    fluid : ndarray (H, W), optional
        1 where the image shows fluid, 0 where it is masked: masked pixels are left out of
        the windows' means and enter the correlation with weight 0.
    support : (int, int), optional
        The interrogation window (h, w) centred in the grid's planes when it is smaller
        (a window that is not a power of two, zero-padded to the FFT size; ``weight`` is
        zero outside it): the means are taken over the support only.
    windows : ndarray of int, optional
        Flat indices into ``grid``: the planes of those windows only, in that order.
    """
    sw = np.sqrt(np.clip(weight, 0.0, None))
    fw = None if fluid is None else cut_windows(np.asarray(fluid, np.float64), grid, windows)
    a = _prepare(cut_windows(np.asarray(image_a), grid, windows), sw, fw, support)
    b = _prepare(cut_windows(np.asarray(image_b), grid, windows), sw, fw, support)
    fa = np.fft.rfft2(a)
    fb = np.fft.rfft2(b)
    r = np.fft.irfft2(np.conj(fa) * fb, s=grid.window)
    norm = np.sqrt((a * a).sum(axis=(1, 2)) * (b * b).sum(axis=(1, 2)))
    with np.errstate(invalid="ignore", divide="ignore"):
        r = np.where(norm[:, None, None] > 0, r / norm[:, None, None], 0.0)
    return r.astype(np.float32)


# -- OpenCL ------------------------------------------------------------------------------

LANES = 8  # windows per float8 vector (one per lane)
LOCAL_SIZE = 4  # fixed work-group size: every new size would trigger a PoCL recompile
#: bytes of plane buffers (planes + scratch) per launch: a chunk holds CHUNK_BYTES / (8 x
#: window area) windows - 8192 of 32 x 32, 2048 of 64 x 64; a 16 MPx grid at step 8 takes
#: 32 chunks, a 1 MPx grid one
CHUNK_BYTES = 64 << 20


def plane_bytes(grid: Grid, direct: bool = False) -> int:
    """Bytes of one plane buffer of a grid's correlation plan (per chunk)."""
    multiple = DIRECT_LOCAL_SIZE * LANES if direct else 2 * LANES * LOCAL_SIZE
    return _chunk_size(grid.size, grid.window, multiple) * grid.window[0] * grid.window[1] * 4


def _chunk_size(n: int, window, multiple: int, chunk: int | None = None) -> int:
    """Windows per launch (or all of a smaller grid), a multiple of ``multiple``."""
    if chunk is None:
        chunk = max(multiple, CHUNK_BYTES // (8 * window[0] * window[1]))
    return -(-min(n, chunk) // multiple) * multiple


def _support_defines(plane, support) -> dict:
    """correlate.cl's SUP_Y0, SUP_Y1, SUP_X0, SUP_X1: the rows and columns of the window
    whose mean is removed, for a smaller window zero-padded in the plane (none for the whole
    plane: the kernel's default, and the programs built before keep their cache key)."""
    if support is None or tuple(support) == tuple(plane):
        return {}
    sy, sx = support_slices(plane, support)
    return {"SUP_Y0": sy.start, "SUP_Y1": sy.stop, "SUP_X0": sx.start, "SUP_X1": sx.stop}


def _twiddles(n: int) -> tuple[np.ndarray, np.ndarray]:
    j = np.arange(max(n // 2, 1))
    return (np.cos(2 * np.pi * j / n).astype(np.float32),
            (-np.sin(2 * np.pi * j / n)).astype(np.float32))


class Correlator:
    """Plan of ``correlate.cl`` for one grid: compiled once, buffers allocated once.

    Calling it with two device images (float32, the grid's image shape) enqueues the
    correlation of a chunk of up to ``chunk`` windows starting at window ``first`` and
    returns the planes buffer, laid out as ``correlate.cl`` says (see
    :func:`planes_to_numpy`).  Large grids run chunk by chunk through the same buffers,
    so their memory stays bounded (about :data:`CHUNK_BYTES`).
    """

    def __init__(self, runtime, grid: Grid, weight: np.ndarray, *, masked: bool = False,
                 tables=None, chunk: int | None = None, scratch=None, support=None):
        cl = runtime.cl
        self.runtime = runtime
        self.grid = grid
        self.masked = masked
        self.adaptive = tables is not None
        wh, ww = grid.window
        self.n = grid.size
        self.chunk = _chunk_size(self.n, grid.window, 2 * LANES * LOCAL_SIZE, chunk)
        self.items = self.chunk // (2 * LANES)  # a work-item correlates 16 windows
        self.groups = 2 * self.items  # plane blocks of 8 windows, per chunk
        self.program = runtime.program(
            "correlate.cl",
            {"WH": wh, "WW": ww, "LOG2_WH": wh.bit_length() - 1, "LOG2_WW": ww.bit_length() - 1,
             "MASKED": int(masked), "ADAPTIVE": int(self.adaptive),
             "NW": 0 if tables is None else int(tables[0].shape[0]),
             **_support_defines(grid.window, support)},
        )
        self.kernel = cl.Kernel(self.program, "correlate")
        self.n_padded = -(-self.n // self.chunk) * self.chunk
        oy, ox = grid.origins()
        pad = self.n_padded - self.n
        oy = np.concatenate([oy, np.full(pad, oy[-1], np.int32)])
        ox = np.concatenate([ox, np.full(pad, ox[-1], np.int32)])
        self._origins = (oy, ox)
        self._oy = runtime.to_device(oy)
        self._ox = runtime.to_device(ox)
        self._subset = None  # the origin buffers of subset(), made at its first call
        self._sw = runtime.to_device(np.sqrt(np.clip(weight, 0, None)).astype(np.float32).ravel())
        tw = [*_twiddles(ww), *_twiddles(wh)]
        self._tw = [runtime.to_device(t) for t in tw]
        nbytes = self.groups * wh * ww * LANES * 4
        if scratch is not None:  # buffers shared by the plans of one backend (in-order queue)
            self.planes, self._im = scratch
        else:
            self.planes = runtime.empty(nbytes)
            self._im = runtime.empty(nbytes)
        if self.adaptive:
            tab = np.concatenate([tables[0].ravel(), tables[1].ravel()]).astype(np.float32)
            self._tab = runtime.to_device(tab)
            self._widx = runtime.empty(self.n_padded * 2 * 4)
        else:
            self._tab = self._widx = self._sw

    def subset(self, windows: np.ndarray) -> tuple[tuple, int, np.ndarray]:
        """Lay out the windows of flat indices ``windows`` for :meth:`__call__`:
        (``origins`` to pass it, how many windows to correlate, where each of
        ``windows`` is among them).

        A work-item's two halves of 8 windows share one inverse FFT (``correlate.cl``),
        so a window's plane depends, in its last bits, on the window it shares a lane
        with (k and k + 8 in a block of 16 of the grid, the grid's padding past its end
        repeating its last window): each window is correlated beside the same partner as
        in the whole grid, so its plane is the whole grid's bit for bit."""
        if self.adaptive:
            raise ValueError("a Correlator planned with tables takes no window subset")
        w = np.asarray(windows, np.int64).ravel()
        if w.size == 0:
            return (self._oy, self._ox), 0, w
        low = w - w % (2 * LANES) + w % LANES  # the first window of each lane's pair
        pairs = np.unique(low)
        slots = -(-pairs.size // LANES) * LANES
        lo = np.concatenate([pairs, np.full(slots - pairs.size, pairs[-1])]).reshape(
            -1, 1, LANES)
        order = np.concatenate([lo, lo + LANES], axis=1).ravel()
        count = order.size
        launched = -(-count // (2 * LANES * LOCAL_SIZE)) * 2 * LANES * LOCAL_SIZE
        order = np.minimum(np.concatenate([order, np.full(launched - count, order[-1])]),
                           self.n_padded - 1)
        if self._subset is None:
            self._subset = tuple(self.runtime.empty(4 * self.n_padded) for _ in range(2))
        for buf, o in zip(self._subset, self._origins, strict=True):
            self.runtime.write(buf, o[order])
        p = np.searchsorted(pairs, low)
        place = 2 * LANES * (p // LANES) + LANES * (w % (2 * LANES) // LANES) + p % LANES
        return self._subset, count, place

    def __call__(self, image_a, image_b, fluid=None, widths=None, first: int = 0,
                 origins=None, count: int | None = None):
        """Correlate the chunk of windows from ``first`` on two device images; ``fluid``
        (device image, 1 fluid / 0 masked) is required by a plan made with
        ``masked=True``, and ``widths`` ((ix, iy) table indices of every window of the grid,
        host arrays; uploaded with the first chunk) by one made with ``tables``.
        ``origins`` and ``count``: the windows of :meth:`subset` instead of the grid's,
        ``count`` of them from ``first`` (at most the chunk)."""
        q = self.runtime.queue
        if self.masked and fluid is None:
            raise ValueError("this Correlator was planned with masked=True: pass fluid")
        oy, ox = self._oy, self._ox
        items = self.items
        if origins is not None:
            oy, ox = origins
            items = -(-min(count, self.chunk) // (2 * LANES * LOCAL_SIZE)) * LOCAL_SIZE
        if self.adaptive:
            if widths is None:
                raise ValueError("this Correlator was planned with tables: pass widths")
            if first == 0:
                widx = np.zeros((self.n_padded, 2), np.int32)
                widx[: self.n, 0] = np.asarray(widths[0]).ravel()
                widx[: self.n, 1] = np.asarray(widths[1]).ravel()
                widx[self.n:] = widx[self.n - 1]
                self.runtime.write(self._widx, widx)
        self.kernel.set_args(
            image_a, image_b, np.int32(self.grid.image_shape[1]), oy, ox, self._sw,
            *self._tw, self.planes, self._im,
            fluid if self.masked else self._sw, self._widx, self._tab, np.int32(first),
        )
        self.runtime.cl.enqueue_nd_range_kernel(q, self.kernel, (items,), (LOCAL_SIZE,))
        return self.planes

    def planes_to_numpy(self) -> np.ndarray:
        """The last chunk's planes as an (n, wh, ww) float32 host array (for tests)."""
        wh, ww = self.grid.window
        raw = self.runtime.read(self.planes, (self.groups, wh * ww, LANES))
        return raw.transpose(0, 2, 1).reshape(-1, wh, ww)[: self.n].copy()


# -- direct (spatial) correlation -------------------------------------------------------------


def direct_span(window, radius) -> tuple[int, int]:
    """(SY, SX): the shifts computed by direct correlation - the integer search radius
    plus one (for the sub-pixel fit), at most half the window minus one."""
    return tuple(int(min(np.floor(r) + 1, n // 2 - 1)) for r, n in zip(radius, window, strict=True))


def correlate_direct_numpy(image_a, image_b, grid: Grid, weight: np.ndarray, radius) -> np.ndarray:
    """Direct correlation planes (n, wh, ww), float32, in FFT order: the linear (zero-padded,
    not circular) correlation of the same weighted windows as :func:`correlate_numpy`, for
    the shifts of :func:`direct_span`; the other entries are zero."""
    wh, ww = grid.window
    sy_max, sx_max = direct_span(grid.window, radius)
    sw = np.sqrt(np.clip(weight, 0.0, None))
    a = _prepare(cut_windows(np.asarray(image_a), grid), sw)
    b = _prepare(cut_windows(np.asarray(image_b), grid), sw)
    norm = np.sqrt((a * a).sum(axis=(1, 2)) * (b * b).sum(axis=(1, 2)))
    with np.errstate(divide="ignore"):
        scale = np.where(norm > 0, 1.0 / norm, 0.0)
    bp = np.pad(b, ((0, 0), (sy_max, sy_max), (sx_max, sx_max)))
    planes = np.zeros((grid.size, wh, ww))
    for sy in range(-sy_max, sy_max + 1):
        for sx in range(-sx_max, sx_max + 1):
            shifted = bp[:, sy_max + sy:sy_max + sy + wh, sx_max + sx:sx_max + sx + ww]
            planes[:, sy % wh, sx % ww] = (a * shifted).sum(axis=(1, 2)) * scale
    return planes.astype(np.float32)


DIRECT_LOCAL_SIZE = 16  # fixed work-group size (a new size would trigger a PoCL recompile)


class DirectCorrelator:
    """Plan of ``correlate_direct.cl`` for one grid, weight and search radius; calling it
    returns a planes buffer in :class:`Correlator`'s layout (read by ``peak.cl``)."""

    def __init__(self, runtime, grid: Grid, weight: np.ndarray, radius, *,
                 chunk: int | None = None, scratch=None):
        cl = runtime.cl
        self.runtime = runtime
        self.grid = grid
        wh, ww = grid.window
        sy, sx = direct_span(grid.window, radius)
        self.n = grid.size
        self.chunk = _chunk_size(self.n, grid.window, DIRECT_LOCAL_SIZE * LANES, chunk)
        self.groups = self.chunk // LANES
        self.program = runtime.program("correlate_direct.cl",
                                       {"WH": wh, "WW": ww, "SY": sy, "SX": sx})
        self.kernel = cl.Kernel(self.program, "correlate_direct")
        oy, ox = grid.origins()
        self._oy = runtime.to_device(oy)
        self._ox = runtime.to_device(ox)
        self._w = runtime.to_device(np.sqrt(np.clip(weight, 0, None)).astype(np.float32).ravel())
        nbytes = self.groups * wh * ww * LANES * 4
        if scratch is not None:
            # shared with other plans: entries outside the computed shifts hold whatever
            # another plan left (peak.cl never reads them)
            self.planes = scratch[0]
        else:
            self.planes = runtime.empty(nbytes)
            cl.enqueue_fill_buffer(runtime.queue, self.planes, np.float32(0), 0, nbytes)
        self.global_size = self.chunk

    def __call__(self, image_a, image_b, first: int = 0):
        h, w = self.grid.image_shape
        count = min(self.chunk, self.n - first)
        self.kernel.set_args(image_a, image_b, np.int32(w), np.int32(h), self._oy, self._ox,
                             np.int32(count), self._w, self.planes, np.int32(first))
        self.runtime.cl.enqueue_nd_range_kernel(self.runtime.queue, self.kernel,
                                                (self.global_size,), (DIRECT_LOCAL_SIZE,))
        return self.planes

    planes_to_numpy = Correlator.planes_to_numpy
