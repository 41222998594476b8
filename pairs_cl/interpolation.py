"""The interpolation library: every kind's weights, prefilter and sampling, numpy and OpenCL.

The image deformation and the dense predictor (:mod:`pairs_cl.predictor`) both
interpolate with the kinds defined here (their registry: ``INTERPOLATION_KINDS`` of
:mod:`pairs_cl.registry`).  Image deformation resamples each frame along half the dense
predictor, symmetrically: frame A is sampled at ``x - d(x)/2`` and frame B at
``x + d(x)/2`` so that, where the predictor is right, both deformed frames show the
particles at their mid-time positions and the measured correction belongs to the window
centre.

Interpolation kinds (:data:`pairs_cl.registry.INTERPOLATION_KINDS`).  A sample at ``p`` (per
axis) is a weighted sum of the coefficients at the taps ``floor(p + s) + TAP0 + j``,
``j = 0 .. NTAP-1``, with weights of the fraction ``t = p + s - floor(p + s)``:

``bilinear``
    2 taps, weights ``(1 - t, t)``.
``bicubic``
    Keys' cubic convolution with ``a = -0.5`` (4 taps, ``TAP0 = -1``): the kernel is
    ``(a+2)|s|^3 - (a+3)|s|^2 + 1`` for ``|s| <= 1`` and ``a|s|^3 - 5a|s|^2 + 8a|s| - 4a``
    for ``1 < |s| < 2``; no prefilter.
``simplex``
    Linear interpolation on triangles: each pixel square ``[i, i+1] x [j, j+1]`` is split
    along its main diagonal, from ``(x, y) = (i, j)`` to ``(i+1, j+1)`` (top-left to
    bottom-right with y downwards).  With ``tx >= ty`` the value is
    ``f00 + tx (f10 - f00) + ty (f11 - f10)``, else ``f00 + ty (f01 - f00) + tx (f11 - f01)``
    (``fij`` = sample at ``(x + i, y + j)``).  Not separable, no prefilter.
``sinc``
    Lanczos-windowed sinc of radius 4 (8 taps ``floor - 3 .. floor + 4``): weights
    ``sinc(s) sinc(s / 4)`` at the distances ``s = t - k``, normalised to sum 1
    (``sinc(s) = sin(pi s) / (pi s)``); no prefilter.
``fft``
    The FFT shift theorem applied to the ``N x N`` block (``N = 8``) of samples around the
    point, ``b[k, l] = f(floor(y) + k, floor(x) + l)`` with ``k, l = -3 .. 4``: the value at
    the fraction ``(ty, tx)`` is the band-limited trigonometric interpolant of that block
    taken as periodic, with the Nyquist frequency split equally between ``+N/2`` and
    ``-N/2`` so that a real block gives a real value.  Per axis this is exactly
    ``Re(ifft(fft(b) * exp(2j pi m t / N)))[k = 0]`` with ``m`` the integer frequencies of
    ``numpy.fft.fftfreq(N) * N``, i.e. the periodic Dirichlet weights
    ``w_k = sin(pi (t - k)) / (N tan(pi (t - k) / N))`` (``w = 1`` at ``t - k = 0``), applied
    along x then along y (separable).  No prefilter.
``bspline2`` ... ``bspline7``
    B-spline of degree n = 2 .. 7 (``n + 1`` taps; even degrees are centred on the nearest
    sample, ``s = 1/2``), from coefficients made by the exact recursive prefilter
    (Unser 1999, Thevenaz et al. 2000): gain ``prod (1 - z)(1 - 1/z)`` and, per pole ``z``
    (:func:`spline_poles`), a causal and an anticausal first-order recursion with mirror
    boundaries, as ``scipy.ndimage.spline_filter(mode='mirror')``.

Boundaries: the coefficient lattice is extended by mirroring (``... 2 1 | 0 1 .. n-1 |
n-2 ...``, ``scipy.ndimage`` mode ``'mirror'``) and the interpolant of the extended
lattice is sampled, so a sample outside the image sees the mirrored image.  For the
symmetric kernels (all but ``simplex``) this is what ``map_coordinates(mode='mirror')``
returns.

:func:`prefilter_numpy`, :func:`deform_numpy` and :func:`interpolate_numpy` are the
references (scipy itself for bilinear and B-splines of degree 2 to 5, numpy code written
from the definitions above otherwise); :class:`Prefilter` (``prefilter.cl``) and
:class:`Deformer` (``interpolate.cl``) run on the device.
"""

from __future__ import annotations

import math

import numpy as np

from .errors import ConfigError
from .registry import (
    FFT_BLOCK,
    INTERPOLATION_KINDS,
    SINC_RADIUS,
    InterpolationKind,
)

__all__ = [
    "interpolation_kind",
    "interpolation_prefiltered",
    "takes_rows",
    "prefilter_numpy",
    "deform_numpy",
    "interpolate_numpy",
    "interpolation_weights",
    "coefficients64",
    "sample64",
    "mirror",
    "spline_poles",
    "spline_horizon",
    "spline_filter_numpy",
    "check_image_shape",
    "round_up",
    "interpolation_program",
    "LOCAL_X",
    "Prefilter",
    "Deformer",
]

# -- the interpolation kinds (pairs_cl.registry.INTERPOLATION_KINDS) -----------------------


def interpolation_kind(kind: str) -> InterpolationKind:
    """The registry entry of interpolation ``kind``, or a ConfigError naming the kinds."""
    try:
        return INTERPOLATION_KINDS[kind]
    except (KeyError, TypeError):
        raise ConfigError(f"interpolation must be one of "
                          f"{', '.join(map(repr, INTERPOLATION_KINDS))}; got {kind!r}") from None


#: poles of the B-spline prefilters, degree -> poles in (-1, 0) (Thevenaz et al. 2000,
#: Table I); they are the roots inside the unit circle of sum_k beta^n(k) z^k
_POLES = {
    2: (math.sqrt(8.0) - 3.0,),
    3: (math.sqrt(3.0) - 2.0,),
    4: (math.sqrt(664.0 - math.sqrt(438976.0)) + math.sqrt(304.0) - 19.0,
        math.sqrt(664.0 + math.sqrt(438976.0)) - math.sqrt(304.0) - 19.0),
    5: (math.sqrt(135.0 / 2.0 - math.sqrt(17745.0 / 4.0)) + math.sqrt(105.0 / 4.0) - 13.0 / 2.0,
        math.sqrt(135.0 / 2.0 + math.sqrt(17745.0 / 4.0)) - math.sqrt(105.0 / 4.0) - 13.0 / 2.0),
    6: (-0.48829458930304475513011803888378906211227916123938,
        -0.081679271076237512597937765737059080653379610398148,
        -0.0014141518083258177510872439765585925278641690553467),
    7: (-0.53528043079643816554240378168164607183392315234269,
        -0.12255461519232669051527226435935734360548654942730,
        -0.0091486948096082769285930216516478534156925639545994),
}


def spline_poles(order: int) -> tuple[float, ...]:
    """The poles of the B-spline prefilter of degree ``order`` (2 to 7)."""
    try:
        return _POLES[int(order)]
    except KeyError:
        raise ValueError(f"B-spline degree must be 2 to 7; got {order!r}") from None


def _spline_gain(poles) -> float:
    return float(np.prod([(1.0 - z) * (1.0 - 1.0 / z) for z in poles]))


def spline_horizon(pole: float = math.sqrt(3.0) - 2.0, eps: float | None = None) -> int:
    """Terms of the truncated mirror sum that starts the causal recursion of ``pole``: the
    smallest K with |z|^K below ``eps`` (default float32 epsilon), ceil(log(eps)/log|z|)."""
    eps = float(np.finfo(np.float32).eps) if eps is None else eps
    return int(np.ceil(np.log(eps) / np.log(abs(pole))))


# -- numpy references ------------------------------------------------------------------

def _bspline_weights(order: int, u: np.ndarray) -> np.ndarray:
    """Weights (..., order+1) of the taps j = 0..order at fraction u (see module doc), by
    the recursion B_d(u+m) = ((u+m) B_{d-1}(u+m) + (d+1-u-m) B_{d-1}(u+m-1)) / d."""
    a = [np.ones_like(u)]
    for d in range(1, order + 1):
        new = []
        for m in range(d + 1):
            left = (u + m) * a[m] if m < d else 0.0
            right = (d + 1 - u - m) * a[m - 1] if m >= 1 else 0.0
            new.append((left + right) / d)
        a = new
    return np.stack(a[::-1], axis=-1)


def _sinc_weights(t: np.ndarray) -> np.ndarray:
    k = np.arange(-(SINC_RADIUS - 1), SINC_RADIUS + 1)
    s = t[..., None] - k
    w = np.sinc(s) * np.sinc(s / SINC_RADIUS)
    return w / w.sum(axis=-1, keepdims=True)


def _fft_weights(t: np.ndarray) -> np.ndarray:
    n = FFT_BLOCK
    k = np.arange(-(n // 2 - 1), n // 2 + 1)
    s = t[..., None] - k
    with np.errstate(divide="ignore", invalid="ignore"):
        w = np.sin(np.pi * s) / (n * np.tan(np.pi * s / n))
    return np.where(s == 0.0, 1.0, w)


def interpolation_weights(kind: str, t) -> np.ndarray:
    """Weights (..., NTAP) of a separable kind at fractions ``t`` in [0, 1) (float64), for
    the taps ``floor(p + s) + TAP0 + j`` of the module docstring."""
    k = interpolation_kind(kind)
    t = np.asarray(t, np.float64)
    if k.name == "bilinear":
        return np.stack([1.0 - t, t], axis=-1)
    if k.name == "bicubic":
        return np.stack([((-0.5 * t + 1.0) * t - 0.5) * t, (1.5 * t - 2.5) * t * t + 1.0,
                         ((-1.5 * t + 2.0) * t + 0.5) * t, (0.5 * t - 0.5) * t * t], axis=-1)
    if k.name == "sinc":
        return _sinc_weights(t)
    if k.name == "fft":
        return _fft_weights(t)
    if k.order >= 2:
        return _bspline_weights(k.order, t)
    raise ValueError(f"interpolation {kind!r} is not separable")


def mirror(i: np.ndarray, n: int) -> np.ndarray:
    if n == 1:
        return np.zeros_like(i)
    period = 2 * n - 2
    i = np.mod(i, period)
    return np.where(i < n, i, period - i)


def interpolate_numpy(coef: np.ndarray, py, px, kind: str) -> np.ndarray:
    """The interpolant of the coefficients ``coef`` (H, W) of ``kind`` at the points
    (py, px) (row, column coordinates in px), on the mirror-extended lattice; float64.

    Written from the definitions of the module docstring (no scipy): the reference of the
    kinds scipy does not have, and checked against scipy for those it has."""
    k = interpolation_kind(kind)
    c = np.asarray(coef, np.float64)
    h, w = c.shape
    py = np.asarray(py, np.float64)
    px = np.asarray(px, np.float64)
    fy = np.floor(py + k.shift)
    fx = np.floor(px + k.shift)
    ty, tx = py + k.shift - fy, px + k.shift - fx
    iy, ix = fy.astype(np.int64) + k.tap0, fx.astype(np.int64) + k.tap0
    if k.name == "simplex":
        y0, y1 = mirror(iy, h), mirror(iy + 1, h)
        x0, x1 = mirror(ix, w), mirror(ix + 1, w)
        f00, f10, f01, f11 = c[y0, x0], c[y0, x1], c[y1, x0], c[y1, x1]
        upper = f00 + tx * (f10 - f00) + ty * (f11 - f10)  # tx >= ty: (0,0) (1,0) (1,1)
        lower = f00 + ty * (f01 - f00) + tx * (f11 - f01)  # tx < ty: (0,0) (0,1) (1,1)
        return np.where(tx >= ty, upper, lower)
    wy = interpolation_weights(kind, ty)
    wx = interpolation_weights(kind, tx)
    out = np.zeros(np.broadcast(py, px).shape)
    cols = [mirror(ix + j, w) for j in range(k.ntap)]
    for i in range(k.ntap):
        row = mirror(iy + i, h)
        acc = np.zeros_like(out)
        for j in range(k.ntap):
            acc += wx[..., j] * c[row, cols[j]]
        out += wy[..., i] * acc
    return out


def _spline_filter_axis(c: np.ndarray, z: float, axis: int) -> np.ndarray:
    """One pole of the B-spline prefilter along ``axis`` (no gain), mirror boundaries."""
    c = np.ascontiguousarray(np.moveaxis(c, axis, 0))
    n = c.shape[0]
    if n == 1:
        return np.moveaxis(c, 0, axis)
    # causal start: c+[0] = sum_{k>=0} z^k x[mirror(k)]; the mirror sequence has period
    # P = 2n - 2, so the sum is exact over one period divided by 1 - z^P (or truncated
    # where |z|^K is below double precision)
    period = 2 * n - 2
    kmax = spline_horizon(z, eps=1e-18)
    terms = min(period, kmax)
    idx = mirror(np.arange(terms), n)
    zk = z ** np.arange(terms, dtype=np.float64)
    c0 = np.einsum("k,k...->...", zk, c[idx])  # not tensordot: no BLAS threads (docs/opencl.md)
    if terms == period:
        c0 = c0 / (1.0 - z**period)
    cp = _first_order(c, z, c0)
    # anticausal: c-[n-1] = z / (z^2 - 1) (c+[n-1] + z c+[n-2]); c-[i] = z (c-[i+1] - c+[i])
    e0 = z / (z * z - 1.0) * (cp[n - 1] + z * cp[n - 2])
    out = _first_order(-z * cp[::-1], z, e0)
    return np.moveaxis(out[::-1], 0, axis)


def _first_order(x: np.ndarray, z: float, y0: np.ndarray) -> np.ndarray:
    """``y[0] = y0, y[i] = x[i] + z y[i-1]`` along axis 0 (C-contiguous ``x``), row by
    row in place (no scipy.signal's lfilter: importing it costs ~1 s)."""
    y = np.empty_like(x)
    y[0] = y0
    mul, add = np.multiply, np.add
    for i in range(1, x.shape[0]):
        row = y[i]
        mul(y[i - 1], z, out=row)
        add(row, x[i], out=row)
    return y


def spline_filter_numpy(values: np.ndarray, order: int, axes=None) -> np.ndarray:
    """B-spline coefficients (float64) of degree ``order`` (2 to 7) of a 2-D array, mirror
    boundaries, from the poles (own code; scipy's spline_filter covers degrees 2 to 5);
    along ``axes`` only where given (a stack of fields filtered at once)."""
    poles = spline_poles(order)
    c = np.asarray(values, np.float64)
    for axis in range(c.ndim) if axes is None else axes:
        c = c * _spline_gain(poles)
        for z in poles:
            c = _spline_filter_axis(c, z, axis)
    return c


#: degrees of the kinds scipy.ndimage interpolates (the oracle where it exists)
_SCIPY_ORDER = {"bilinear": 1, "bspline2": 2, "bspline3": 3, "bspline4": 4, "bspline5": 5}


def coefficients64(values: np.ndarray, kind: str) -> np.ndarray:
    k = interpolation_kind(kind)
    values = np.asarray(values, np.float64)
    if not k.prefiltered:  # no scipy for these: a fast pair's predictor (bilinear)
        return values.copy()
    if k.name in _SCIPY_ORDER:
        from scipy import ndimage  # deferred: ~0.3-0.8 s to import

        return ndimage.spline_filter(values, order=k.order, mode="mirror")
    return spline_filter_numpy(values, k.order)


def prefilter_numpy(image: np.ndarray, kind: str) -> np.ndarray:
    """Interpolation coefficients of an image (float32): the B-spline coefficients for
    ``'bsplineN'`` (scipy's spline_filter for N <= 5, :func:`spline_filter_numpy` above),
    the image itself for the kinds without a prefilter."""
    image = np.asarray(image, np.float32)
    return coefficients64(image, kind).astype(np.float32)


def deform_numpy(coef: np.ndarray, u: np.ndarray, v: np.ndarray, sign: float, kind: str):
    """Resample an image (given its coefficients) at ``(x + sign*u/2, y + sign*v/2)``.

    ``sign`` is -1 for frame A and +1 for frame B; ``u``, ``v`` are the dense predictor.
    """
    h, w = coef.shape
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float64)
    py = yy + 0.5 * sign * np.asarray(v, np.float64)
    px = xx + 0.5 * sign * np.asarray(u, np.float64)
    return sample64(coef, py, px, kind).astype(np.float32)


def sample64(coef, py, px, kind: str) -> np.ndarray:
    """scipy where it has the kind (the oracle), :func:`interpolate_numpy` elsewhere."""
    from scipy import ndimage  # deferred: ~0.3-0.8 s to import

    order = _SCIPY_ORDER.get(interpolation_kind(kind).name)
    if order is not None:
        return ndimage.map_coordinates(np.asarray(coef, np.float64), [py, px], order=order,
                                       prefilter=False, mode="mirror")
    return interpolate_numpy(coef, py, px, kind)


def bilinear_inside(coef, py, px) -> np.ndarray:
    """``scipy.ndimage.map_coordinates(coef, [py, px], order=1, prefilter=False,
    mode="mirror")`` (float64) for points inside the array (``0 <= py <= H - 1``,
    ``0 <= px <= W - 1``), to the bit, without scipy: importing ``scipy.ndimage`` costs a
    fresh process 0.4-1 s, more than a ``fast`` pair (whose predictor is bilinear).

    The same operations in the same order as scipy's ``NI_GeometricTransform``: per
    axis the weights ``w0 = 1 - (c - floor c)``, ``w1 = 1 - w0``; the sum from 0.0 over
    the four neighbours, row-major, each ``(coefficient * wy) * wx``; the neighbour past
    the last row or column is its mirror (weight 0 there).  ``tests/test_interpolation.py``
    compares it bit for bit."""
    coef = np.asarray(coef, np.float64)
    py = np.asarray(py, np.float64)
    px = np.asarray(px, np.float64)
    h, w = coef.shape
    if not (np.all(py >= 0) and np.all(py <= h - 1) and np.all(px >= 0)
            and np.all(px <= w - 1)):
        raise ValueError("bilinear_inside samples inside the array only")

    def axis(c, n):
        f = np.floor(c)
        w0 = 1.0 - (c - f)
        i0 = f.astype(np.intp)
        # the neighbour after the last point (weight 0) mirrors to n - 2 (0 if n == 1)
        i1 = np.where(i0 + 1 >= n, max(n - 2, 0), i0 + 1)
        return (i0, i1), (w0, 1.0 - w0)

    (y0, y1), (wy0, wy1) = axis(py, h)
    (x0, x1), (wx0, wx1) = axis(px, w)
    t = np.zeros(np.broadcast_shapes(py.shape, px.shape))
    t += coef[y0, x0] * wy0 * wx0
    t += coef[y0, x1] * wy0 * wx1
    t += coef[y1, x0] * wy1 * wx0
    t += coef[y1, x1] * wy1 * wx1
    return t


# -- OpenCL plans --------------------------------------------------------------------------

#: Work-group width of the per-pixel kernels (interpolate.cl).  One fixed size for every
#: shape: each new work-group size costs PoCL a kernel recompile.
LOCAL_X = 64
LOCAL8 = 16  # work-group width of deform8 (eight pixels per work-item)
#: Lines (rows or columns) filtered by one work-item of prefilter.cl, and the fixed
#: work-group size of its launches (in work-items).
_LINES_PER_ITEM = 8
_PREFILTER_LOCAL = 4


def _order(kind: str) -> int:
    """The B-spline degree of ``kind`` (1 for bilinear, 0 for the other kinds); validates."""
    k = interpolation_kind(kind)
    return 1 if k.name == "bilinear" else k.order


def check_image_shape(shape) -> tuple[int, int]:
    h, w = (int(shape[0]), int(shape[1]))
    if h < 2 or w < 2:
        raise ValueError(f"image shape must be at least 2x2 px; got {h}x{w}")
    return h, w


def round_up(n: int, m: int) -> int:
    return -(-n // m) * m


def _prefilter_defines(order: int, shape) -> dict[str, object]:
    poles = spline_poles(order)
    h, w = shape
    defines: dict[str, object] = {"H": h, "W": w, "NPOLES": len(poles),
                                  "GAIN": f"{_spline_gain(poles)!r}f"}
    for i, z in enumerate(poles, 1):
        defines[f"Z{i}"] = f"({z!r}f)"
        defines[f"HORIZON{i}"] = spline_horizon(z)
    return defines


class Prefilter:
    """Interpolation coefficients of an image on the device (``prefilter.cl``).

    ``Prefilter(runtime, (H, W), kind)(image_buf)`` returns the plan's own coefficient
    buffer (float32, (H, W), reused, so overwritten by the next call) holding the
    B-spline coefficients of degree N for ``kind='bsplineN'``; for the kinds without a
    prefilter the image buffer itself is returned unchanged.  The input buffer is never
    modified, unless ``in_place``: then the coefficients replace the image in its own
    buffer (the plan holds no buffer; for when the image is not needed afterwards).
    """

    def __init__(self, runtime, shape, kind: str, *, in_place: bool = False):
        self.rt = runtime
        self.shape = check_image_shape(shape)
        self.kind = kind
        self.in_place = bool(in_place)
        k = interpolation_kind(kind)
        self.order = k.order
        if not k.prefiltered:
            return
        h, w = self.shape
        prog = runtime.program("prefilter.cl", _prefilter_defines(k.order, self.shape))
        # own kernel objects: a plan's arguments never clash with another plan's
        self._rows = runtime.cl.Kernel(prog, "prefilter_rows")
        self._cols = runtime.cl.Kernel(prog, "prefilter_cols")
        self._coef = None if self.in_place else runtime.empty(4 * h * w)
        loc = _PREFILTER_LOCAL
        self._g_rows = (round_up(-(-h // _LINES_PER_ITEM), loc),)
        self._g_cols = (round_up(-(-w // _LINES_PER_ITEM), loc),)
        self._local = (loc,)

    def __call__(self, image_buf):
        if self.order < 2:
            return image_buf
        q = self.rt.queue
        out = image_buf if self.in_place else self._coef  # the row pass allows src == dst
        self._rows(q, self._g_rows, self._local, image_buf, out)
        self._cols(q, self._g_cols, self._local, out)
        return out


def interpolation_program(runtime, shape, kind_defines: dict[str, int]):
    h, w = shape
    return runtime.program("interpolate.cl", {"H": h, "W": w, "LOCAL_X": LOCAL_X,
                                              "LOCAL8": LOCAL8, **kind_defines})


def interpolation_prefiltered(kind: str) -> bool:
    """Whether the interpolation ``kind`` samples prefiltered coefficients (the B-splines
    of degree 2 and more) rather than the image itself."""
    return interpolation_kind(kind).prefiltered


def takes_rows(kind: str) -> bool:
    """Whether the image interpolation ``kind`` runs as ``deform8`` (the polynomial kinds:
    bilinear, bicubic, B-splines), which can finish a separable predictor from its rows."""
    return interpolation_kind(kind).polynomial


class Deformer:
    """Both frames resampled along half the predictor, on the device (``interpolate.cl``:
    ``deform8`` for the polynomial kinds, ``deform`` for the others).

    ``Deformer(runtime, (H, W), kind)(coef_a, coef_b, u, v)`` enqueues one launch and
    returns the plan's two output buffers (float32, (H, W), reused): frame A sampled at
    ``(x - u/2, y - v/2)`` and frame B at ``(x + u/2, y + v/2)``, from the coefficients of
    :class:`Prefilter` (the images themselves for the kinds without a prefilter) and the
    dense predictor's buffers u, v (allocated with :data:`PAD` bytes after their end).
    With ``predictor_taps=n`` (kinds where :func:`takes_rows`) the plan takes instead the
    four buffers of a :class:`pairs_cl.predictor.PredictorRows` of an n-tap predictor,
    ``(coef_a, coef_b, tu, tv, iy, wy)``, and finishes the predictor per pixel itself.
    """

    PAD = 32  # bytes after the end of a buffer read by rows of eight floats

    def __init__(self, runtime, shape, kind: str, predictor_taps: int | None = None):
        self.rt = runtime
        self.shape = check_image_shape(shape)
        self.kind = kind
        h, w = self.shape
        defines = dict(interpolation_kind(kind).defines())
        if takes_rows(kind):
            defines.update(PRED_ROWS=int(predictor_taps is not None),
                           PNTAP=int(predictor_taps or 0))
            name = "deform8"
            self._global = (round_up(-(-w // 8), LOCAL8), h)
            self._local = (LOCAL8, 1)
        elif predictor_taps is not None:
            raise ValueError(f"the {kind!r} deformation takes the dense predictor, not rows")
        else:
            name = "deform"
            self._global = (round_up(w, LOCAL_X), h)
            self._local = (LOCAL_X, 1)
        prog = interpolation_program(runtime, self.shape, defines)
        self._kernel = runtime.cl.Kernel(prog, name)
        self._out_a = runtime.empty(4 * h * w)
        self._out_b = runtime.empty(4 * h * w)

    def __call__(self, coef_a_buf, coef_b_buf, *predictor_bufs):
        self._kernel(self.rt.queue, self._global, self._local, coef_a_buf, coef_b_buf,
                     *predictor_bufs, self._out_a, self._out_b)
        return self._out_a, self._out_b
