"""Image deformation: prefilter.cl and interpolate.cl against the scipy references.

The kinds scipy.ndimage has (bilinear, B-splines of degree 2 to 5) here; every kind, with
its own known answers, in test_interpolation_kinds.py."""

import numpy as np
import pytest

from pairs_cl.interpolation import (
    Deformer,
    Prefilter,
    deform_numpy,
    prefilter_numpy,
    spline_horizon,
    spline_poles,
)

KINDS = ("bilinear", "bspline2", "bspline3", "bspline4", "bspline5")


def _image(shape, seed):
    return np.random.default_rng(seed).random(shape, dtype=np.float32)


def _prefilter(runtime, img, kind):
    return runtime.read(Prefilter(runtime, img.shape, kind)(runtime.to_device(img)), img.shape)


def _deform(runtime, coef_a, coef_b, u, v, kind):
    rt = runtime
    da, db = Deformer(rt, coef_a.shape, kind)(
        rt.to_device(coef_a), rt.to_device(coef_b), rt.to_device(u), rt.to_device(v))
    return rt.read(da, coef_a.shape), rt.read(db, coef_a.shape)


def test_horizon_reaches_float32_precision():
    z = abs(np.sqrt(3) - 2)
    k = spline_horizon()
    assert z**k < np.finfo(np.float32).eps <= z ** (k - 1)
    for order in range(2, 8):
        for pole in spline_poles(order):
            k = spline_horizon(pole)
            assert abs(pole) ** k < np.finfo(np.float32).eps <= abs(pole) ** (k - 1)


# widths/heights off multiples of 8 (tails), at 8, and the 2-px minimum
@pytest.mark.parametrize("shape", [(37, 53), (64, 40), (2, 9), (9, 2), (17, 8)])
@pytest.mark.parametrize("order", [2, 3, 4, 5, 6, 7])
def test_prefilter_matches_reference(runtime, shape, order):
    # the reference is scipy's spline_filter up to degree 5, our own code for 6 and 7
    img = _image(shape, seed=1)
    kind = f"bspline{order}"
    ref = prefilter_numpy(img, kind)
    got = _prefilter(runtime, img, kind)
    # coefficients of [0, 1) data reach ~3 at degree 3, ~50 at degree 7; two float32
    # recursions per pole keep a few ulp of that (measured 4.8e-7 at degree 3, <= 3.3e-7
    # |c|max at any degree), the truncated starts add |z|^HORIZON < eps
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-6 * max(2.0, np.abs(ref).max()))


@pytest.mark.parametrize("kind", ["bilinear", "bicubic", "simplex", "fft", "sinc"])
def test_prefilter_is_the_image_without_spline(runtime, kind):
    img = _image((16, 24), seed=2)
    buf = runtime.to_device(img)
    assert Prefilter(runtime, img.shape, kind)(buf) is buf
    np.testing.assert_array_equal(prefilter_numpy(img, kind), img)


def test_prefilter_leaves_input_and_reuses_output(runtime):
    img = _image((37, 53), seed=3)
    buf = runtime.to_device(img)
    plan = Prefilter(runtime, img.shape, "bspline3")
    out1 = plan(buf)
    out2 = plan(buf)
    assert out1 is out2
    np.testing.assert_array_equal(runtime.read(buf, img.shape), img)


def _field(shape, seed, scale):
    rng = np.random.default_rng(seed)
    return [(scale * rng.standard_normal(shape)).astype(np.float32) for _ in range(2)]


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("shape", [(37, 53), (64, 40)])
def test_deform_matches_scipy(runtime, kind, shape):
    a, b = _image(shape, seed=4), _image(shape, seed=5)
    ca, cb = prefilter_numpy(a, kind), prefilter_numpy(b, kind)
    u, v = _field(shape, seed=6, scale=3.0)  # many samples leave the image near its edges
    da, db = _deform(runtime, ca, cb, u, v, kind)
    # sample positions are exact (integer + floor(d) + exact fraction); what remains is
    # float32 rounding of 4 (up to 36) weighted taps of magnitude <= 1 (<= 3 at degree 3,
    # <= 12 at degree 5): measured <= 3e-7 (4.8e-7 at degree 5)
    atol = 1e-6 if kind == "bilinear" else 2e-6
    np.testing.assert_allclose(da, deform_numpy(ca, u, v, -1, kind), rtol=0, atol=atol)
    np.testing.assert_allclose(db, deform_numpy(cb, u, v, +1, kind), rtol=0, atol=atol)


@pytest.mark.parametrize("kind", KINDS)
def test_deform_far_outside_is_mirrored(runtime, kind):
    # displacements of several image sizes: taps fold over more than one mirror period
    shape = (37, 53)
    img = _image(shape, seed=7)
    coef = prefilter_numpy(img, kind)
    rng = np.random.default_rng(8)
    u = rng.uniform(-6 * shape[1], 6 * shape[1], shape).astype(np.float32)
    v = rng.uniform(-6 * shape[0], 6 * shape[0], shape).astype(np.float32)
    da, db = _deform(runtime, coef, coef, u, v, kind)
    # as above; the fractions of |d| up to ~320 px keep 2^-15 px absolute in float32, but
    # float64 positions in scipy see the same float32 u, so they agree to weight rounding
    atol = 1e-6 if kind == "bilinear" else 2e-6
    np.testing.assert_allclose(da, deform_numpy(coef, u, v, -1, kind), rtol=0, atol=atol)
    np.testing.assert_allclose(db, deform_numpy(coef, u, v, +1, kind), rtol=0, atol=atol)


def test_bspline_kernel_is_not_bilinear(runtime):
    # a kernel that silently interpolated bilinearly would pass the B-spline comparison
    # only if the two interpolants agreed; on random data they differ by ~0.1
    shape = (37, 53)
    img = _image(shape, seed=9)
    u, v = _field(shape, seed=10, scale=1.5)
    coef = _prefilter(runtime, img, "bspline3")
    da, _ = _deform(runtime, coef, coef, u, v, "bspline3")
    spline = deform_numpy(prefilter_numpy(img, "bspline3"), u, v, -1, "bspline3")
    bilinear = deform_numpy(img, u, v, -1, "bilinear")
    assert np.abs(da - spline).max() < 2e-6
    assert np.abs(da - bilinear).max() > 1e-2
    assert np.abs(spline - bilinear).max() > 1e-2


def test_bspline_constant_shift_known_answer(runtime):
    # a smooth image (wavelengths >= 20 px) moved by a constant shift: the deformed frames
    # are the image evaluated analytically at the shifted positions
    shape = (64, 80)
    yy, xx = np.mgrid[0:shape[0], 0:shape[1]].astype(np.float64)

    def f(x, y):
        return (0.5 + 0.25 * np.sin(2 * np.pi * x / 23.0 + 0.3) * np.cos(2 * np.pi * y / 29.0)
                + 0.2 * np.cos(2 * np.pi * (x + y) / 41.0))

    img = f(xx, yy).astype(np.float32)
    su, sv = 1.3, -2.7
    u = np.full(shape, su, np.float32)
    v = np.full(shape, sv, np.float32)
    coef = _prefilter(runtime, img, "bspline3")
    da, db = _deform(runtime, coef, coef, u, v, "bspline3")
    m = 8  # away from the edges, where the mirror extension is not the analytic image
    inner = (slice(m, -m), slice(m, -m))
    exp_a = f(xx - su / 2, yy - sv / 2)[inner]
    exp_b = f(xx + su / 2, yy + sv / 2)[inner]
    # cubic-spline interpolation error ~ (2 pi / lambda)^4 / 720 * amplitude ~ 3e-5 for
    # lambda = 23 px (the worst component); float32 adds ~1e-7.  Measured below 1e-5.
    assert np.abs(da[inner] - exp_a).max() < 5e-5
    assert np.abs(db[inner] - exp_b).max() < 5e-5
    # and the bilinear warp is far worse on the same image (the bound is meaningful)
    lin_a, _ = _deform(runtime, img, img, u, v, "bilinear")
    assert np.abs(lin_a[inner] - exp_a).max() > 20 * 5e-5


def test_shapes_and_kinds_are_checked(runtime):
    with pytest.raises(ValueError, match="2x2"):
        Deformer(runtime, (1, 16), "bilinear")
    with pytest.raises(ValueError, match="interpolation"):
        Prefilter(runtime, (16, 16), "cubic")


POLY_KINDS = ("bilinear", "bicubic", "bspline2", "bspline3", "bspline4", "bspline5",
              "bspline6", "bspline7")


def _smooth_field(shape, jump=False):
    """A field smooth enough for deform8's vector path (integer parts of eight neighbours'
    displacements within 1 px) over most of the image, with large displacements (up to
    ~5 px, so the fractions take every value); with ``jump`` also a band where u jumps by
    3.7 px between neighbouring columns, which the vector path must hand to the scalar
    one."""
    h, w = shape
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float64)
    u = 2.3 + 2.5 * np.sin(xx / 23.0 + yy / 31.0)
    v = -1.7 + 2.0 * np.cos(yy / 19.0 - xx / 41.0)
    if jump:
        u = np.where((xx > w / 2) & (yy < h / 2), u + 3.7, u)
    return u.astype(np.float32), v.astype(np.float32)


@pytest.mark.parametrize("kind", POLY_KINDS)
@pytest.mark.parametrize("shape,jump", [((67, 93), True), ((9, 21), False)])
def test_deform8_matches_the_reference_on_smooth_fields(runtime, kind, shape, jump):
    # W = 93 and 21 leave a partial block of eight at the end of every row; the 9-row image
    # is smaller than most samples' taps (all mirrored, the scalar path)
    a, b = _image(shape, seed=7), _image(shape, seed=8)
    ca, cb = prefilter_numpy(a, kind), prefilter_numpy(b, kind)
    u, v = _smooth_field(shape, jump)
    da, db = _deform(runtime, ca, cb, u, v, kind)
    scale = max(1.0, float(np.abs(ca).max()), float(np.abs(cb).max()))
    np.testing.assert_allclose(da, deform_numpy(ca, u, v, -1, kind), rtol=0, atol=2e-6 * scale)
    np.testing.assert_allclose(db, deform_numpy(cb, u, v, +1, kind), rtol=0, atol=2e-6 * scale)


@pytest.mark.parametrize("kind_img,kind_pred", [("bilinear", "bilinear"), ("bilinear", "bspline3"),
                                               ("bspline3", "bspline3"), ("bspline6", "bicubic")])
def test_deform8_finishing_the_predictor_from_rows_equals_the_dense_path(runtime, kind_img,
                                                                          kind_pred):
    from pairs_cl.predictor import (
        DensePredictor,
        PredictorRows,
        dense_predictor_numpy,
        grid_coefficients,
    )
    from pairs_cl.windows import make_grid

    shape = (72, 101)
    grid = make_grid(shape, (16, 16), (8, 8))
    gy, gx = np.meshgrid(grid.y, grid.x, indexing="ij")
    u = 3.0 * np.sin(gx / 17.0) + 0.5
    v = 2.0 * np.cos(gy / 13.0) - 1.0
    cu, cv = grid_coefficients(u, kind_pred), grid_coefficients(v, kind_pred)
    a, b = _image(shape, seed=9), _image(shape, seed=10)
    ca, cb = prefilter_numpy(a, kind_img), prefilter_numpy(b, kind_img)
    rt = runtime
    bufs = rt.to_device(ca), rt.to_device(cb)
    rows = PredictorRows(rt, shape, kind_pred, grid)
    fused = Deformer(rt, shape, kind_img, rows.ntap)(*bufs, *rows(cu, cv))
    fused = [rt.read(x, shape) for x in fused]
    du, dv = DensePredictor(rt, shape, kind_pred)(grid, cu, cv)
    dense = [rt.read(x, shape) for x in Deformer(rt, shape, kind_img)(*bufs, du, dv)]
    for f, d in zip(fused, dense, strict=True):
        np.testing.assert_allclose(f, d, rtol=0, atol=1e-6)
    # and against the numpy references of both stages
    ru, rv = dense_predictor_numpy(grid, u, v, kind_pred, shape)
    scale = max(1.0, float(np.abs(ca).max()))
    np.testing.assert_allclose(fused[0], deform_numpy(ca, ru, rv, -1, kind_img), rtol=0,
                               atol=5e-6 * scale)
    np.testing.assert_allclose(fused[1], deform_numpy(cb, ru, rv, +1, kind_img), rtol=0,
                               atol=5e-6 * scale)


def test_rows_of_the_predictor_are_refused_by_the_scalar_kinds(runtime):
    with pytest.raises(ValueError, match="dense predictor"):
        Deformer(runtime, (32, 32), "fft", 4)


@pytest.mark.parametrize("order", [2, 3, 7])
@pytest.mark.parametrize("shape", [(37, 53), (17, 8)])
def test_prefilter_in_place_replaces_the_image_by_its_coefficients(runtime, order, shape):
    img = _image(shape, seed=12)
    buf = runtime.to_device(img, writable=True)
    out = Prefilter(runtime, shape, f"bspline{order}", in_place=True)(buf)
    assert out is buf
    ref = prefilter_numpy(img, f"bspline{order}")
    np.testing.assert_allclose(runtime.read(buf, shape), ref, rtol=0,
                               atol=1e-6 * max(2.0, np.abs(ref).max()))


# -- the predictor's bilinear sampling without scipy (interpolation.bilinear_inside) --------
def _bilinear_cases(n_cases=600):
    """Grids of 1-40 points a side (zeros, negatives, magnitudes 1e-3..1e3) and points
    inside them: random, on the nodes, on half nodes, on the last row and column."""
    rng = np.random.default_rng(5)
    for case in range(n_cases):
        h, w = (int(n) for n in rng.integers(1, 40, 2))
        c = rng.standard_normal((h, w)) * 10 ** rng.uniform(-3, 3)
        if case % 5 == 0:
            c[rng.random((h, w)) < 0.3] = 0.0
        py, px = rng.uniform(0, h - 1, 150), rng.uniform(0, w - 1, 150)
        py[:50], px[50:100] = np.round(py[:50]), np.round(2 * px[50:100]) / 2
        py[100:110], px[110:120], py[120], px[121] = h - 1, w - 1, 0, 0
        yield c, py, px


def test_bilinear_inside_is_scipys_map_coordinates_to_the_bit():
    from scipy import ndimage

    from pairs_cl.interpolation import bilinear_inside

    for c, py, px in _bilinear_cases():
        ref = ndimage.map_coordinates(c, [py, px], order=1, prefilter=False, mode="mirror")
        got = bilinear_inside(c, py, px)
        assert got.dtype == np.float64
        assert np.array_equal(ref.view(np.int64), got.view(np.int64)), c.shape  # -0.0 too
    yy, xx = np.meshgrid(np.linspace(0, 6, 9), np.linspace(0, 4, 7), indexing="ij")
    c = np.random.default_rng(1).random((7, 5))
    assert np.array_equal(bilinear_inside(c, yy, xx), ndimage.map_coordinates(
        c, [yy, xx], order=1, prefilter=False, mode="mirror"))  # 2-D point arrays
    with pytest.raises(ValueError, match="inside"):
        bilinear_inside(c, np.array([-0.5]), np.array([1.0]))


def test_a_bilinear_sum_in_another_order_is_seen():
    # the control: the same weights summed as c * (wy * wx) differ in the last bits somewhere
    from scipy import ndimage

    differs = 0
    for c, py, px in _bilinear_cases(200):
        if min(c.shape) < 2:
            continue
        ref = ndimage.map_coordinates(c, [py, px], order=1, prefilter=False, mode="mirror")
        y0 = np.minimum(np.floor(py).astype(int), c.shape[0] - 2)
        x0 = np.minimum(np.floor(px).astype(int), c.shape[1] - 2)
        ty, tx = py - y0, px - x0
        other = ((c[y0, x0] * ((1 - ty) * (1 - tx)) + c[y0, x0 + 1] * ((1 - ty) * tx))
                 + (c[y0 + 1, x0] * (ty * (1 - tx)) + c[y0 + 1, x0 + 1] * (ty * tx)))
        assert np.allclose(other, ref, rtol=1e-12, atol=1e-12 * np.abs(c).max())
        differs += int(not np.array_equal(other, ref))
    assert differs > 0
