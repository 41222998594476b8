"""pairs_cl.gridfilters against the scipy functions they stand in for (issue 14: scipy off
the ``accurate`` preset's path).

Random inputs of odd, even, thin and one-element shapes, values over nine decades (so a
changed summation order shows in the last bits); every filter reaches the border.  Each
comparison has a control: the same input through scipy with another boundary mode (or
border value) differs, so a boundary rule that is wrong fails the test.
"""

import numpy as np
import pytest

ndimage = pytest.importorskip("scipy.ndimage")
sfft = pytest.importorskip("scipy.fft")

from pairs_cl import gridfilters as g  # noqa: E402

SHAPES = [(1, 1), (1, 7), (2, 3), (4, 5), (6, 6), (16, 17), (17, 16), (3, 40), (125, 126)]


def _field(shape, seed):
    rng = np.random.default_rng(seed)
    return rng.standard_normal(shape) * 10 ** rng.uniform(-3, 6, shape)


def _other_mode_differs(f, x, *args, **kw):
    """The control: scipy's filter with another boundary than 'nearest' changes the
    result on this input (where the array is large enough for the border to matter)."""
    near = f(x, *args, mode="nearest", **kw)
    return any(not np.array_equal(near, f(x, *args, mode=m, **kw))
               for m in ("reflect", "mirror", "constant", "wrap"))


@pytest.mark.parametrize("shape", SHAPES)
@pytest.mark.parametrize("size", [2, 3, 4, 5, 6, 9])  # the callers': 3 and 5
def test_box_mean_is_uniform_filter_to_the_bit(shape, size):
    x = _field(shape, 1)
    assert np.array_equal(g.box_mean(x, size), ndimage.uniform_filter(x, size, mode="nearest"))
    if max(shape) > 1:
        assert _other_mode_differs(ndimage.uniform_filter, x, size)


def test_box_mean_keeps_scipys_running_sum_not_a_fresh_sum():
    """The control of the bit test: the plain mean of each window (another summation
    order) is not bit-identical to scipy's running sum on this input."""
    x = _field((40, 40), 2)
    pad = np.pad(x, 2, mode="edge")
    plain = sum(pad[i:i + 40, j:j + 40] for i in range(5) for j in range(5)) / 25
    ref = ndimage.uniform_filter(x, 5, mode="nearest")
    assert not np.array_equal(plain, ref)
    np.testing.assert_allclose(plain, ref, rtol=0, atol=1e-9 * np.abs(x).max())


@pytest.mark.parametrize("shape", SHAPES)
@pytest.mark.parametrize("kshape", [(1, 1), (3, 3), (5, 5), (4, 4), (2, 5), (5, 2)])
def test_correlate_nearest_is_ndimage_correlate_to_the_bit(shape, kshape):
    rng = np.random.default_rng(3)
    x = _field(shape, 4)
    k = rng.standard_normal(kshape)
    k.flat[0] = 0.0  # scipy leaves |w| <= DBL_EPSILON out
    if k.size > 2:
        k.flat[1] = 1e-17
    assert np.array_equal(g.correlate_nearest(x, k), ndimage.correlate(x, k, mode="nearest"))
    if k.size > 1 and max(shape) > 1:
        assert _other_mode_differs(ndimage.correlate, x, k)


def test_correlate_nearest_on_the_quadratic_centre_stencil():
    from pairs_cl.uncertainty import _quadratic_centre_kernel

    k = _quadratic_centre_kernel(2)
    for shape in [(5, 5), (4, 9), (125, 125)]:
        x = _field(shape, 5)
        assert np.array_equal(g.correlate_nearest(x, k),
                              ndimage.correlate(x, k, mode="nearest"))


@pytest.mark.parametrize("shape", SHAPES)
@pytest.mark.parametrize("sigma", [0.3, 1.0, 2.0, 4.0, 16.0, 64.0])
def test_gaussian_nearest_is_gaussian_filter_to_the_bit(shape, sigma):
    x = _field(shape, 6)
    assert np.array_equal(g.gaussian_nearest(x, sigma, axes=(0, 1)),
                          ndimage.gaussian_filter(x, sigma, mode="nearest"))
    if max(shape) > 1:
        assert _other_mode_differs(ndimage.gaussian_filter, x, sigma)


@pytest.mark.parametrize("shape", SHAPES)
@pytest.mark.parametrize("size", [1, 2, 3, 4, 5])
def test_maximum_nearest_is_maximum_filter(shape, size):
    x = _field(shape, 7)
    x[np.random.default_rng(8).random(shape) < 0.2] = -np.inf  # as the uncertainty's fill
    assert np.array_equal(g.maximum_nearest(x, size),
                          ndimage.maximum_filter(x, size, mode="nearest"))


def test_maximum_nearest_boundary_control():
    x = np.arange(12.0).reshape(3, 4)  # the largest values at the last row and column
    ref = ndimage.maximum_filter(x, 3, mode="nearest")
    assert np.array_equal(g.maximum_nearest(x, 3), ref)
    assert not np.array_equal(ref, ndimage.maximum_filter(x, 3, mode="constant", cval=99))


@pytest.mark.parametrize("shape", SHAPES + [(9, 1), (30, 31)])
@pytest.mark.parametrize("iterations", [1, 2, 3, 5])  # the caller's: 3
@pytest.mark.parametrize("border", [0, 1])
def test_erode_cross_is_binary_erosion(shape, iterations, border):
    for fill in (0.1, 0.3):
        m = np.random.default_rng(9).random(shape) > fill
        assert np.array_equal(g.erode_cross(m, iterations, border),
                              ndimage.binary_erosion(m, iterations=iterations,
                                                     border_value=border))


def test_erode_cross_border_value_matters():
    """The control: an all-True mask keeps its border with border_value 1 and loses it
    with 0, in scipy and here."""
    m = np.ones((8, 9), bool)
    m[4, 4] = False
    for border in (0, 1):
        assert np.array_equal(g.erode_cross(m, 3, border),
                              ndimage.binary_erosion(m, iterations=3, border_value=border))
    assert g.erode_cross(m, 3, 1)[0].all() and not g.erode_cross(m, 3, 0)[0].any()
    assert not g.erode_cross(m, 3, 1)[4, 2:7].any()


@pytest.mark.parametrize("shape", SHAPES)
def test_dctn_ortho_matches_scipy(shape):
    x = _field(shape, 10)
    ref = sfft.dctn(x, norm="ortho")
    got = g.dctn_ortho(x)
    scale = np.abs(x).max()
    np.testing.assert_allclose(got, ref, rtol=0, atol=2e-15 * scale * np.sqrt(x.size))
    np.testing.assert_allclose(g.idctn_ortho(x), sfft.idctn(x, norm="ortho"), rtol=0,
                               atol=2e-15 * scale * np.sqrt(x.size))
    np.testing.assert_allclose(g.idctn_ortho(got), x, rtol=0, atol=1e-14 * scale)
    if x.size > 1:  # the control: another normalisation or type is caught
        assert np.abs(sfft.dctn(x) - ref).max() > 1e-3 * scale
        assert np.abs(sfft.dctn(x, type=1 if min(shape) > 1 else 3, norm="ortho")
                      - ref).max() > 1e-3 * scale


@pytest.mark.parametrize("dtype", [np.float64, np.float32, np.int64])
@pytest.mark.parametrize("n", [1, 2, 3, 4, 7, 10, 101, 1000])
def test_median_is_numpy_median_to_the_bit(dtype, n):
    rng = np.random.default_rng(n)
    for values in (rng.standard_normal(n) * 1e3, rng.integers(0, 4, n)):  # ties too
        x = values.astype(dtype)
        for arr in (x, x.reshape(-1, 1) if n > 1 else x):
            got, ref = g.median(arr), np.median(arr)
            assert got == ref and type(got) is type(ref)
            assert np.asarray(got).dtype == np.asarray(ref).dtype


def test_median_nan_as_numpy():
    x = np.array([3.0, np.nan, 1.0, 2.0])
    assert np.isnan(g.median(x)) and np.isnan(np.median(x))
    assert g.median(np.array([2.0, 1.0])) == 1.5  # the control: the mean of the middle two


def test_median_imports_no_numpy_ma():
    import subprocess
    import sys

    code = ("import sys, numpy as np; from pairs_cl.gridfilters import median; "
            "median(np.arange(5.0)); a = 'numpy.ma' in sys.modules; "
            "np.median(np.arange(5.0)); print(a, 'numpy.ma' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=60, check=True).stdout.split()
    assert out == ["False", "True"]  # numpy's own median is the control


def test_gaussian_nearest_of_stacked_fields_is_each_field_filtered():
    """The Wiener filter's fill filters its numerator and denominator stacked."""
    x = np.stack([_field((20, 23), 11), _field((20, 23), 12)])
    for sigma in (1.0, 8.0, 32.0):
        got = g.gaussian_nearest(x, sigma, axes=(1, 2))
        assert np.array_equal(got, ndimage.gaussian_filter(x, sigma, mode="nearest",
                                                           axes=(1, 2)))
        for i in range(2):
            assert np.array_equal(got[i], ndimage.gaussian_filter(x[i], sigma,
                                                                  mode="nearest"))
        # the control: filtering the stacking axis too mixes the fields
        assert not np.array_equal(g.gaussian_nearest(x, sigma, axes=(0, 1, 2))[0], got[0])


def _fill_scipy(values, good):
    """The Wiener filter's fill as it was, one field at a time with scipy."""
    if good.all():
        return values
    out = np.where(good, values, 0.0)
    todo = ~good
    w = good.astype(np.float64)
    sigma = 1.0
    while todo.any() and sigma <= max(values.shape):
        num = ndimage.gaussian_filter(out * w, sigma, mode="nearest")
        den = ndimage.gaussian_filter(w, sigma, mode="nearest")
        reach = todo & (den > 1e-3)
        out[reach] = num[reach] / den[reach]
        todo &= ~reach
        sigma *= 2.0
    if todo.any():
        idx = ndimage.distance_transform_edt(todo, return_distances=False, return_indices=True)
        out = out[tuple(idx)]
    return out


@pytest.mark.parametrize("case", ["wall", "holes", "sparse"])
def test_the_wiener_fill_of_u_and_v_together_is_scipys_of_each(case):
    from pairs_cl.denoise import _fill

    rng = np.random.default_rng(13)
    shape = (100, 97) if case == "sparse" else (40, 37)
    u, v = rng.standard_normal((2, *shape))
    good = np.ones(shape, bool)
    if case == "wall":
        good[30:] = False
    elif case == "holes":
        good &= rng.random(good.shape) > 0.3
    else:  # two vectors: the Gaussians do not reach the far corner, the nearest one fills
        good[:] = False
        good[2, 3] = good[10, 8] = True
        w, todo, sigma = good.astype(float), ~good, 1.0
        while sigma <= max(shape):
            todo &= ~(ndimage.gaussian_filter(w, sigma, mode="nearest") > 1e-3)
            sigma *= 2
        assert todo.any()  # the nearest-vector fill is reached
    uf, vf = _fill(np.stack([u, v]), good)
    assert np.array_equal(uf, _fill_scipy(u, good))
    assert np.array_equal(vf, _fill_scipy(v, good))
    assert not np.array_equal(uf, _fill_scipy(v, good))  # the control: the fields apart
