"""Every interpolation kind: kernels against their numpy references, a known answer per
kind, kinds told apart, and the accuracy ranking on a shifted particle image."""

import itertools
import math

import numpy as np
import pytest
from scipy import ndimage

from pairs_cl.config import INTERPOLATIONS
from pairs_cl.interpolation import (
    Deformer,
    Prefilter,
    deform_numpy,
    interpolate_numpy,
    interpolation_weights,
    prefilter_numpy,
    spline_filter_numpy,
    spline_poles,
)
from pairs_cl.predictor import DensePredictor, dense_predictor_numpy, grid_coefficients
from pairs_cl.windows import make_grid

SEPARABLE = tuple(k for k in INTERPOLATIONS if k != "simplex")
SPLINES = tuple(f"bspline{n}" for n in range(2, 8))
SHAPE = (37, 53)  # off multiples of 8: row tails and mirrored taps on every side
IMAGE_SHAPE = (96, 120)


def _image(shape, seed):
    return np.random.default_rng(seed).random(shape, dtype=np.float32)


def _device_coef(runtime, img, kind):
    return runtime.read(Prefilter(runtime, img.shape, kind)(runtime.to_device(img)), img.shape)


def _device_deform(runtime, coef, u, v, kind):
    rt = runtime
    da, db = Deformer(rt, coef.shape, kind)(rt.to_device(coef), rt.to_device(coef),
                                            rt.to_device(u), rt.to_device(v))
    return rt.read(da, coef.shape), rt.read(db, coef.shape)


def _beta(n, x):
    """Centred B-spline of degree n by its truncated-power formula (independent of the
    recursion the code uses)."""
    x = np.asarray(x, float)
    return sum((-1) ** k * math.comb(n + 1, k) * np.maximum(x + (n + 1) / 2 - k, 0.0) ** n
               for k in range(n + 2)) / math.factorial(n)


def _keys(s, a=-0.5):
    s = np.abs(s)
    return np.where(s <= 1, (a + 2) * s**3 - (a + 3) * s**2 + 1,
                    np.where(s < 2, a * s**3 - 5 * a * s**2 + 8 * a * s - 4 * a, 0.0))


# -- kernels against the references ------------------------------------------------------

@pytest.mark.parametrize("kind", INTERPOLATIONS)
def test_kernels_match_reference(runtime, kind):
    img = _image(SHAPE, seed=1)
    ref_coef = prefilter_numpy(img, kind)
    coef = _device_coef(runtime, img, kind)
    scale = max(1.0, float(np.abs(ref_coef).max()))
    # B-spline coefficients of [0, 1) data grow with the degree (|c| up to ~50 at degree
    # 7); two float32 recursions per pole keep a few ulp of that (measured <= 3.3e-7 |c|)
    np.testing.assert_allclose(coef, ref_coef, rtol=0, atol=1e-6 * scale)

    rng = np.random.default_rng(2)
    u = (3 * rng.standard_normal(SHAPE)).astype(np.float32)
    v = (3 * rng.standard_normal(SHAPE)).astype(np.float32)
    u[::7] *= 40  # some samples several image sizes outside: taps fold over many periods
    da, db = _device_deform(runtime, ref_coef, u, v, kind)
    # exact sample positions (integer + floor(d) + exact fraction); float32 rounding of up
    # to 64 weighted taps of magnitude <= |c|: measured <= 2e-8 |c| ... 1.7e-8 |c|
    atol = 5e-7 * scale
    np.testing.assert_allclose(da, deform_numpy(ref_coef, u, v, -1, kind), rtol=0, atol=atol)
    np.testing.assert_allclose(db, deform_numpy(ref_coef, u, v, +1, kind), rtol=0, atol=atol)


@pytest.mark.parametrize("kind", INTERPOLATIONS)
@pytest.mark.parametrize("window,step", [((16, 24), (8, 12)), ((64, 48), (32, 32))])
def test_dense_predictor_matches_reference(runtime, kind, window, step):
    # the second grid is 3x4: every tap of the 8-tap kinds mirrors, several times
    grid = make_grid(IMAGE_SHAPE, window, step)
    rng = np.random.default_rng(3)
    gu, gv = 2 * rng.standard_normal(grid.shape), rng.standard_normal(grid.shape)
    plan = DensePredictor(runtime, IMAGE_SHAPE, kind)
    bu, bv = plan(grid, grid_coefficients(gu, kind), grid_coefficients(gv, kind))
    ref_u, ref_v = dense_predictor_numpy(grid, gu, gv, kind, IMAGE_SHAPE)
    for buf, ref, comp in ((bu, ref_u, gu), (bv, ref_v, gv)):
        got = runtime.read(buf, IMAGE_SHAPE)
        # float32 coefficients, weights and grid coordinate (x - x0) / dx: measured <= 6e-7
        # of max(|field|, |coefficients|) (see test_predictor)
        scale = max(np.abs(comp).max(), np.abs(grid_coefficients(comp, kind)).max())
        np.testing.assert_allclose(got, ref, rtol=0, atol=2e-6 * scale)


# -- the numpy references against scipy where scipy has the kind --------------------------

@pytest.mark.parametrize("order", [2, 3, 4, 5])
def test_own_spline_code_matches_scipy(order):
    # the code that is the only reference of degrees 6 and 7 reproduces scipy at 2..5
    img = _image(SHAPE, seed=4).astype(np.float64)
    for shape in (SHAPE, (2, 9), (5, 3)):
        sub = img[:shape[0], :shape[1]]
        np.testing.assert_allclose(spline_filter_numpy(sub, order),
                                   ndimage.spline_filter(sub, order=order, mode="mirror"),
                                   rtol=0, atol=1e-11)
    coef = ndimage.spline_filter(img, order=order, mode="mirror")
    rng = np.random.default_rng(5)
    py, px = rng.uniform(-80, 120, (2, 400))
    np.testing.assert_allclose(
        interpolate_numpy(coef, py, px, f"bspline{order}"),
        ndimage.map_coordinates(coef, [py, px], order=order, prefilter=False, mode="mirror"),
        rtol=0, atol=1e-12)


def test_own_bilinear_matches_scipy():
    img = _image(SHAPE, seed=6).astype(np.float64)
    py, px = np.random.default_rng(7).uniform(-80, 120, (2, 400))
    np.testing.assert_allclose(interpolate_numpy(img, py, px, "bilinear"),
                               ndimage.map_coordinates(img, [py, px], order=1, mode="mirror"),
                               rtol=0, atol=1e-12)


# -- known answers, kind by kind -------------------------------------------------------------

T = np.array([0.0, 0.125, 0.25, 0.5, 0.8, 0.999])


def _analytic_weights(kind, t):
    """The weights of the taps floor + TAP0 + j from the kernel formulas."""
    t = t[:, None]
    if kind == "bilinear":
        s = t - np.arange(0, 2)
        return np.maximum(1 - np.abs(s), 0)
    if kind == "bicubic":
        return _keys(t - np.arange(-1, 3))
    if kind == "sinc":
        s = t - np.arange(-3, 5)
        w = np.sinc(s) * np.sinc(s / 4)
        return w / w.sum(axis=1, keepdims=True)
    if kind == "fft":
        # the FFT shift theorem itself: shift each unit impulse of the 8-sample block
        # (positions -3..4, index 3 is the floor sample) by t and read position 0
        out = []
        for tt in t[:, 0]:
            m = np.fft.fftfreq(8) * 8
            phase = np.exp(2j * np.pi * m * tt / 8)
            row = [np.real(np.fft.ifft(np.fft.fft(np.eye(8)[j]) * phase))[3] for j in range(8)]
            out.append(row)
        return np.array(out)
    n = int(kind[-1])
    shift = 0.5 if n % 2 == 0 else 0.0
    # for even degrees the taps start at floor(p + 1/2) - n/2 and t is p + 1/2 - floor
    s = (t - shift) - np.arange(-(n // 2), n - n // 2 + 1)
    return _beta(n, s)


@pytest.mark.parametrize("kind", SEPARABLE)
def test_weights_are_the_kernel_formula(kind):
    w = interpolation_weights(kind, T)
    # the truncated-power formula of the B-splines cancels terms up to 4^7 / 7! ~ 3:
    # it is itself exact to ~2e-13 only
    np.testing.assert_allclose(w, _analytic_weights(kind, T), rtol=0, atol=1e-11)
    np.testing.assert_allclose(w.sum(axis=1), 1.0, atol=1e-13)  # constants are kept


def _impulse_1d(kind, t, dist):
    """The value of a unit coefficient at offset ``dist`` from the floor sample, seen by a
    sample at fraction t: the kind's continuous kernel at the distance s = t - dist."""
    s = t - np.asarray(dist, float)
    if kind == "bilinear":
        return np.maximum(1 - np.abs(s), 0)
    if kind == "bicubic":
        return _keys(s)
    if kind == "sinc":  # Lanczos-4, normalised over the 8 taps (|s| < 4)
        w = np.where(np.abs(s) < 4, np.sinc(s) * np.sinc(s / 4), 0.0)
        return w / w.sum()
    if kind == "fft":  # periodic Dirichlet kernel of the 8-sample block -3 .. 4
        with np.errstate(divide="ignore", invalid="ignore"):
            d = np.where(s == 0, 1.0, np.sin(np.pi * s) / (8 * np.tan(np.pi * s / 8)))
        return np.where((dist >= -3) & (dist <= 4), d, 0.0)
    return _beta(int(kind[-1]), s)


@pytest.mark.parametrize("kind", SEPARABLE)
def test_device_impulse_response(runtime, kind):
    # a unit coefficient at (cy, cx) and a uniform shift (dy, dx) per frame: the deformed
    # frame B at (cy - ky, cx - kx) samples it at offset (ky, kx) from its floor sample
    cy, cx = 18, 26
    coef = np.zeros(SHAPE, np.float32)
    coef[cy, cx] = 1.0
    dx, dy = 0.3, 0.8
    u = np.full(SHAPE, 2 * dx, np.float32)
    v = np.full(SHAPE, 2 * dy, np.float32)
    _, db = _device_deform(runtime, coef, u, v, kind)
    dist = np.arange(-12, 12)
    resp = db[np.ix_(cy - dist, cx - dist)]
    expect = np.outer(_impulse_1d(kind, dy, dist), _impulse_1d(kind, dx, dist))
    # float32 weights: measured <= 2.4e-7
    np.testing.assert_allclose(resp, expect, rtol=0, atol=1e-6)


def test_fft_is_the_fft_shift_of_the_block(runtime):
    # the device value at one point against numpy's FFT shift of its 8 x 8 block
    img = _image(SHAPE, seed=8)
    x, y, dx, dy = 17, 13, 0.37, 0.71
    u = np.zeros(img.shape, np.float32)
    v = np.zeros(img.shape, np.float32)
    u[y, x], v[y, x] = 2 * dx, 2 * dy
    _, db = _device_deform(runtime, img, u, v, "fft")
    block = img[y - 3:y + 5, x - 3:x + 5].astype(np.float64)
    m = np.fft.fftfreq(8) * 8
    # x then y, real part each time (the Nyquist term split between +-N/2)
    bx = np.real(np.fft.ifft(np.fft.fft(block, axis=1) * np.exp(2j * np.pi * m * dx / 8),
                             axis=1))
    bxy = np.real(np.fft.ifft(np.fft.fft(bx, axis=0) * np.exp(2j * np.pi * m[:, None] * dy / 8),
                              axis=0))
    assert abs(db[y, x] - bxy[3, 3]) < 1e-6  # float32 weights of 64 taps <= 1
    # and it is the band-limited interpolant: a sampled sinusoid of period 8 (periodic on
    # the block) is shifted exactly
    yy, xx = np.mgrid[0:SHAPE[0], 0:SHAPE[1]].astype(np.float64)
    wave = (np.cos(2 * np.pi * (xx / 8 + 2 * yy / 8) + 0.4)).astype(np.float32)
    _, dw = _device_deform(runtime, wave, u, v, "fft")
    assert abs(dw[y, x] - np.cos(2 * np.pi * ((x + dx) / 8 + 2 * (y + dy) / 8) + 0.4)) < 2e-6


def test_simplex_splits_along_the_main_diagonal(runtime):
    # on a square with only f11 = 1 the value is min(tx, ty) on the (0,0)-(1,1) diagonal
    # split (bilinear gives tx ty, the other diagonal max(0, tx + ty - 1))
    img = np.zeros(SHAPE, np.float32)
    img[8, 8] = 1.0
    t = [(0.2, 0.7), (0.7, 0.2), (0.5, 0.5), (0.9, 0.1), (0.3, 0.35)]
    u = np.zeros(SHAPE, np.float32)
    v = np.zeros(SHAPE, np.float32)
    for i, (tx, ty) in enumerate(t):  # output pixel (x, y) = (7, i + 1) samples (7 + tx, 7 + ty)
        u[i + 1, 7] = 2 * tx
        v[i + 1, 7] = 2 * (7 - (i + 1) + ty)
    _, db = _device_deform(runtime, img, u, v, "simplex")
    ref = deform_numpy(img, u, v, +1, "simplex")
    for i, (tx, ty) in enumerate(t):
        assert abs(db[i + 1, 7] - min(tx, ty)) < 1e-6
        assert abs(ref[i + 1, 7] - min(tx, ty)) < 1e-6
    # linear functions are reproduced exactly (within float32) anywhere inside
    yy, xx = np.mgrid[0:SHAPE[0], 0:SHAPE[1]].astype(np.float64)
    lin = (0.03 * xx - 0.02 * yy + 1.0).astype(np.float32)
    rng = np.random.default_rng(9)
    su = rng.uniform(-2, 2, SHAPE).astype(np.float32)
    sv = rng.uniform(-2, 2, SHAPE).astype(np.float32)
    _, dl = _device_deform(runtime, lin, su, sv, "simplex")
    exact = 0.03 * (xx + su / 2) - 0.02 * (yy + sv / 2) + 1.0
    assert np.abs(dl - exact)[2:-2, 2:-2].max() < 1e-6


def _mirror(n, shift):
    i = np.mod(np.arange(n) + shift, 2 * n - 2)
    return np.where(i < n, i, 2 * n - 2 - i)


def test_integer_shifts_reproduce_the_samples(runtime):
    # every kind is interpolating: at integer positions it returns the samples (B-splines
    # through their exact prefilter; 2e-5: float32 coefficients up to ~50x the data at
    # degree 7, measured 4e-6)
    img = _image(SHAPE, seed=10)
    u = np.full(SHAPE, 2 * 3.0, np.float32)  # +3 px per frame along x, -2 along y
    v = np.full(SHAPE, -2 * 2.0, np.float32)
    expect = img[np.ix_(_mirror(SHAPE[0], -2), _mirror(SHAPE[1], 3))]
    for kind in INTERPOLATIONS:
        _, db = _device_deform(runtime, _device_coef(runtime, img, kind), u, v, kind)
        tol = 2e-5 if kind in ("bspline6", "bspline7") else 2e-6
        assert np.abs(db - expect).max() < tol, kind


@pytest.mark.parametrize("order", [2, 3, 4, 5, 6, 7])
def test_spline_poles_are_the_roots_of_the_sampled_spline(order):
    m = order // 2
    symbol = [_beta(order, k) for k in range(-m, m + 1)]
    roots = np.roots(symbol)
    inside = np.sort(roots[np.abs(roots) < 1].real)
    np.testing.assert_allclose(np.sort(spline_poles(order)), inside, rtol=1e-10)


@pytest.mark.parametrize("order", [6, 7])
def test_high_order_splines_known_answers(runtime, order):
    kind = f"bspline{order}"
    # 1. a polynomial of degree <= order is reproduced (in the interior, where the mirror
    #    boundary's influence has decayed by |z1|^30 < 1e-8)
    shape = (80, 90)
    yy, xx = np.mgrid[0:shape[0], 0:shape[1]].astype(np.float64)
    xs, ys = (xx - 45) / 45, (yy - 40) / 40

    def poly(x, y):
        return 0.3 + 0.5 * x**order - 0.4 * y**order + 0.7 * x**3 * y**2 - 0.2 * y

    coef = spline_filter_numpy(poly(xs, ys), order)
    rng = np.random.default_rng(11)
    py, px = rng.uniform(35, 45, 200), rng.uniform(35, 55, 200)
    got = interpolate_numpy(coef, py, px, kind)
    np.testing.assert_allclose(got, poly((px - 45) / 45, (py - 40) / 40), rtol=0, atol=1e-9)
    # ... and the device (float32) agrees to its precision there
    img = poly(xs, ys).astype(np.float32)
    u = np.full(shape, 2 * 0.37, np.float32)
    v = np.full(shape, -2 * 0.61, np.float32)
    _, db = _device_deform(runtime, _device_coef(runtime, img, kind), u, v, kind)
    exact = poly((xx + 0.37 - 45) / 45, (yy - 0.61 - 40) / 40)
    assert np.abs(db - exact)[30:50, 30:60].max() < 1e-5
    # 2. on a smooth image (wavelengths >= 23 px) it agrees with degree 5 (scipy) to
    #    degree 5's interpolation error (~(2 pi / 23)^6 / 1e4 ~ 3e-8; measured 3.2e-8) and
    #    is itself more accurate (measured 1.5e-9 and 8.7e-9), away from the edges (the
    #    mirror extension of a sine has a kink there)
    smooth = np.sin(2 * np.pi * xx / 23 + 0.3) * np.cos(2 * np.pi * yy / 29)
    py, px = rng.uniform(25, 55, 300), rng.uniform(25, 65, 300)
    exact = np.sin(2 * np.pi * px / 23 + 0.3) * np.cos(2 * np.pi * py / 29)
    hi = interpolate_numpy(spline_filter_numpy(smooth, order), py, px, kind)
    five = ndimage.map_coordinates(smooth, [py, px], order=5, mode="mirror")
    assert np.abs(hi - five).max() < 1e-7
    assert np.abs(hi - exact).max() < 0.5 * np.abs(five - exact).max()


# -- kinds told apart ------------------------------------------------------------------------

def test_every_pair_of_kinds_differs(runtime):
    # a kernel silently replaced by another kind would still match only its own reference:
    # on random data every two kinds differ by >= 5e-3, >> the 5e-7 |c| agreement above
    img = _image(SHAPE, seed=12)
    rng = np.random.default_rng(13)
    u = rng.uniform(-3, 3, SHAPE).astype(np.float32)
    v = rng.uniform(-3, 3, SHAPE).astype(np.float32)
    out = {}
    for kind in INTERPOLATIONS:
        da, _ = _device_deform(runtime, _device_coef(runtime, img, kind), u, v, kind)
        ref = deform_numpy(prefilter_numpy(img, kind), u, v, -1, kind)
        assert np.abs(da - ref).max() < 2e-5
        out[kind] = da
    for k1, k2 in itertools.combinations(INTERPOLATIONS, 2):
        assert np.abs(out[k1] - out[k2]).max() > 5e-3, (k1, k2)


def test_every_pair_of_kinds_differs_in_the_dense_predictor(runtime):
    grid = make_grid(IMAGE_SHAPE, (16, 24), (8, 12))
    g = np.random.default_rng(14).standard_normal(grid.shape)
    out = {}
    for kind in INTERPOLATIONS:
        bu, _ = DensePredictor(runtime, IMAGE_SHAPE, kind)(
            grid, grid_coefficients(g, kind), grid_coefficients(g, kind))
        out[kind] = runtime.read(bu, IMAGE_SHAPE)
    for k1, k2 in itertools.combinations(INTERPOLATIONS, 2):
        assert np.abs(out[k1] - out[k2]).max() > 1e-3, (k1, k2)


# -- accuracy ranking on a shifted particle image --------------------------------------------

N_RANK, SIGMA, MARGIN, WIN = 128, 1.0, 24, 16


def _particles(seed):
    rng = np.random.default_rng(seed)
    n = int(0.05 * (N_RANK + 10) ** 2)
    return rng.uniform(-5, N_RANK + 5, n), rng.uniform(-5, N_RANK + 5, n), rng.uniform(0.5, 1, n)


def _render(parts, dx, dy):
    """Gaussian particles (sigma 1 px: spectrum exp(-pi^2/2) ~ 0.007 at Nyquist, so
    band-limited to that level) sampled at (x + dx, y + dy); and d/dx of that image."""
    xp, yp, a = parts
    g = np.arange(N_RANK, dtype=np.float64)
    ex = np.exp(-((g[None, :] + dx - xp[:, None]) ** 2) / (2 * SIGMA**2))  # (P, N)
    ey = np.exp(-((g[None, :] + dy - yp[:, None]) ** 2) / (2 * SIGMA**2))
    dex = ex * -(g[None, :] + dx - xp[:, None]) / SIGMA**2
    return (ey * a[:, None]).T @ ex, (ey * a[:, None]).T @ dex


def ranking_table(runtime, shifts=(0.25, 0.5)):
    """Per kind and shift s per frame (along x and y): the displacement error of frame B
    deformed by s (least-squares shift of the error image along the analytic x gradient,
    per 16 x 16 window; bias = mean, rms over windows) and the relative intensity RMS."""
    parts = _particles(seed=15)
    img, _ = _render(parts, 0.0, 0.0)
    img32 = img.astype(np.float32)
    shape = img.shape
    table = {}
    for s in shifts:
        truth, gx = _render(parts, s, s)
        u = np.full(shape, 2 * s, np.float32)
        for kind in INTERPOLATIONS:
            _, db = _device_deform(runtime, _device_coef(runtime, img32, kind), u, u, kind)
            inner = (slice(MARGIN, -MARGIN), slice(MARGIN, -MARGIN))
            e, g = (db - truth)[inner], gx[inner]
            n = e.shape[0] // WIN
            ew = e[:n * WIN, :n * WIN].reshape(n, WIN, n, WIN)
            gw = g[:n * WIN, :n * WIN].reshape(n, WIN, n, WIN)
            d = -(ew * gw).sum(axis=(1, 3)) / (gw * gw).sum(axis=(1, 3))
            table[kind, s] = (float(d.mean()), float(np.sqrt(np.mean(d**2))),
                              float(np.sqrt(np.mean(e**2)) / np.sqrt(np.mean(truth[inner]**2))))
    return table


@pytest.fixture(scope="module")
def ranking(runtime):
    return ranking_table(runtime)


def test_accuracy_ranking(ranking):
    for s in (0.25, 0.5):
        irms = {k: ranking[k, s][2] for k in INTERPOLATIONS}
        drms = {k: ranking[k, s][1] for k in INTERPOLATIONS}
        # higher B-spline degrees are more accurate, in intensity and in displacement
        # (measured: each degree improves on the previous by >= 8 %)
        for lo, hi in zip(SPLINES, SPLINES[1:], strict=False):
            assert irms[hi] < 0.95 * irms[lo], (s, lo, hi, irms[lo], irms[hi])
            assert drms[hi] < 0.95 * drms[lo], (s, lo, hi, drms[lo], drms[hi])
        # bilinear is worse than every higher-order kind (simplex, linear too, is worse
        # still: its error is anisotropic; measured 1.2x bilinear's)
        for k in INTERPOLATIONS:
            if k not in ("bilinear", "simplex"):
                assert irms[k] < 0.5 * irms["bilinear"], (s, k)
        assert irms["simplex"] > irms["bilinear"]
    # at a quarter pixel the displacement bias of bilinear (~0.02 px) exceeds every
    # B-spline's, sinc's and fft's, and it falls with the B-spline degree
    bias = {k: abs(ranking[k, 0.25][0]) for k in INTERPOLATIONS}
    for k in SPLINES + ("sinc", "fft"):
        assert bias[k] < bias["bilinear"], k
    for lo, hi in zip(SPLINES, SPLINES[1:], strict=False):
        assert bias[hi] < bias[lo], (lo, hi)
