"""Dense predictor: the dense_predictor kernel of interpolate.cl against the numpy
reference, for every interpolation kind."""

import numpy as np
import pytest

from pairs_cl.config import INTERPOLATIONS
from pairs_cl.predictor import DensePredictor, dense_predictor_numpy, grid_coefficients
from pairs_cl.windows import Grid, make_grid

KINDS = INTERPOLATIONS
SHAPE = (96, 120)  # the image; window centres leave 8-16 px margins (edge continuation)


def _fields(grid, seed):
    rng = np.random.default_rng(seed)
    return 2.0 * rng.standard_normal(grid.shape), rng.standard_normal(grid.shape)


def _dense(runtime, plan, grid, u, v, kind):
    bu, bv = plan(grid, grid_coefficients(u, kind), grid_coefficients(v, kind))
    return runtime.read(bu, plan.shape), runtime.read(bv, plan.shape)


def _check(runtime, grid, kind, seed, shape=SHAPE):
    u, v = _fields(grid, seed)
    got_u, got_v = _dense(runtime, DensePredictor(runtime, shape, kind), grid, u, v, kind)
    ref_u, ref_v = dense_predictor_numpy(grid, u, v, kind, shape)
    # float32 weights of up to 64 taps, float32 coefficients and the float32 grid
    # coordinate (x - x0) / dx keep ~1e-7 of the largest coefficient (measured <= 6e-7 of
    # max(|field|, |coefficients|) for every kind; B-spline coefficients reach ~3x the
    # field at degree 3 and ~150x on a 2x2 grid at degree 7, whose Nyquist term they
    # amplify)
    for got, ref, comp in ((got_u, ref_u, u), (got_v, ref_v, v)):
        scale = max(1.0, np.abs(comp).max(), np.abs(grid_coefficients(comp, kind)).max())
        np.testing.assert_allclose(got, ref, rtol=0, atol=2e-6 * scale)
    return got_u, got_v


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("window,step", [((32, 32), (16, 16)), ((16, 24), (8, 12)),
                                         ((48, 40), (32, 24))])
def test_dense_matches_numpy(runtime, kind, window, step):
    _check(runtime, make_grid(SHAPE, window, step), kind, seed=1)


@pytest.mark.parametrize("kind", KINDS)
def test_small_grids(runtime, kind):
    # 2x2 and 2x3 grids: taps (up to 8 per axis) mirror many times on a grid of two points
    _check(runtime, make_grid(SHAPE, (64, 64), (32, 32)), kind, seed=2)
    _check(runtime, make_grid(SHAPE, (64, 48), (32, 32)), kind, seed=3)


@pytest.mark.parametrize("kind", KINDS)
def test_single_row_and_column(runtime, kind):
    # 1xN and Nx1 grids: the order drops to bilinear (linear along the grid)
    row = make_grid(SHAPE, (96, 24), (16, 16))
    col = make_grid(SHAPE, (24, 120), (16, 16))
    assert row.ny == 1 and row.nx > 1 and col.nx == 1 and col.ny > 1
    for g in (row, col):
        u, _ = _check(runtime, g, kind, seed=4)
        assert np.ptp(u) > 0.1  # not a constant: it really interpolates along the grid


@pytest.mark.parametrize("kind", KINDS)
def test_single_vector(runtime, kind):
    grid = make_grid(SHAPE, (96, 120), (16, 16))
    assert grid.shape == (1, 1)
    u, v = _check(runtime, grid, kind, seed=5)
    uu, vv = _fields(grid, seed=5)
    assert np.all(u == np.float32(uu[0, 0])) and np.all(v == np.float32(vv[0, 0]))


def test_plan_reused_across_grids(runtime):
    # one plan, grids of growing and shrinking size (coefficient buffers regrow), both
    # interpolation orders and the order-0 case in turn
    plan = DensePredictor(runtime, SHAPE, "bspline3")
    grids = [make_grid(SHAPE, (64, 64), (32, 32)), make_grid(SHAPE, (16, 16), (8, 8)),
             make_grid(SHAPE, (96, 120), (16, 16)), make_grid(SHAPE, (32, 32), (16, 16))]
    for i, grid in enumerate(grids):
        u, v = _fields(grid, seed=10 + i)
        got_u, got_v = _dense(runtime, plan, grid, u, v, "bspline3")
        ref_u, ref_v = dense_predictor_numpy(grid, u, v, "bspline3", SHAPE)
        np.testing.assert_allclose(got_u, ref_u, rtol=0, atol=2e-5)  # as _check, |u| <= ~8
        np.testing.assert_allclose(got_v, ref_v, rtol=0, atol=2e-5)


def test_bspline_predictor_is_not_bilinear(runtime):
    grid = make_grid(SHAPE, (32, 32), (16, 16))
    u, v = _fields(grid, seed=6)
    got_u, _ = _check(runtime, grid, "bspline3", seed=6)
    lin_u, _ = dense_predictor_numpy(grid, u, v, "bilinear", SHAPE)
    assert np.abs(got_u - lin_u).max() > 0.05  # >> the 2e-6 agreement above


def test_edge_continuation(runtime):
    # outside the window centres the field keeps its edge values
    grid = Grid(SHAPE, (32, 32), (16, 16), ny=3, nx=4, y0=20, x0=30)
    u, v = _fields(grid, seed=7)
    got_u, _ = _check(runtime, grid, "bspline3", seed=7)
    x_first, y_first = int(grid.x[0]), int(grid.y[0])
    assert np.allclose(got_u[:y_first, x_first], got_u[y_first, x_first], atol=1e-6)
    assert np.allclose(got_u[y_first, :x_first], got_u[y_first, x_first], atol=1e-6)


def test_coefficient_shape_checked(runtime):
    grid = make_grid(SHAPE, (32, 32), (16, 16))
    plan = DensePredictor(runtime, SHAPE, "bilinear")
    with pytest.raises(ValueError, match="grid's shape"):
        plan(grid, np.zeros((2, 2)), np.zeros((2, 2)))


# -- the host steps without scipy, against scipy (the oracle where it has the kind) --------
@pytest.mark.parametrize("order", [2, 3, 4, 5])
@pytest.mark.parametrize("shape", [(2, 2), (3, 7), (31, 33), (125, 125)])
def test_grid_coefficients_and_samples_equal_scipy(order, shape):
    from scipy import ndimage

    from pairs_cl.predictor import grid_coefficients_pair, sample_field_numpy

    kind = f"bspline{order}"
    rng = np.random.default_rng(order)
    u, v = rng.standard_normal(shape), rng.standard_normal(shape)
    cu, cv = grid_coefficients_pair(u, v, kind)
    for c, f in ((cu, u), (cv, v)):
        ref = ndimage.spline_filter(f, order=order, mode="mirror")
        # scipy truncates its causal start (~1e-12 for the degree 4-5 poles); ours is exact
        np.testing.assert_allclose(c, ref, rtol=0, atol=3e-12 * np.abs(ref).max())
    grid = make_grid((shape[0] * 8 + 8, shape[1] * 8 + 8), (16, 16), (8, 8))
    assert grid.shape == shape
    h, w = grid.image_shape  # points on, between and beyond the nodes (clamped)
    yy, xx = np.meshgrid(np.linspace(-3, h + 3, 61), np.linspace(-2.5, w + 2.5, 67),
                         indexing="ij")
    got = sample_field_numpy(grid, cu, kind, xx, yy)
    gy = np.clip((yy - grid.y[0]) / grid.step[0], 0, shape[0] - 1)
    gx = np.clip((xx - grid.x[0]) / grid.step[1], 0, shape[1] - 1)
    ref = ndimage.map_coordinates(cu, [gy, gx], order=order, prefilter=False, mode="mirror")
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-12 * np.abs(cu).max())
