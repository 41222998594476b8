"""Weighted-average step: the kernel against numpy, and known answers."""

import numpy as np
import pytest

from pairs_cl.averaging import (
    VelocityAverager,
    velocity_average_matrices,
    velocity_average_numpy,
)
from pairs_cl.predictor import dense_predictor_numpy, grid_coefficients
from pairs_cl.windows import make_grid


@pytest.mark.parametrize("radius,kind", [(1, "tophat"), (4, "tophat"), (7.5, "tophat"),
                                         (4, "blackman"), (6, "gaussian"), (5, "triangular")])
def test_kernel_matches_numpy(runtime, radius, kind):
    rng = np.random.default_rng(2)
    dense = rng.standard_normal((100, 130)).astype(np.float32)
    grid = make_grid(dense.shape, (32, 16), (8, 12))
    ref = velocity_average_numpy(dense, grid, radius, kind)
    plan = VelocityAverager(runtime, grid, radius, kind)
    got_u, got_v = plan(runtime.to_device(dense), runtime.to_device(-dense))
    # float32 sums of <= 256 unit-variance terms vs float64: ~1e-6
    np.testing.assert_allclose(got_u, ref, atol=1e-5)
    np.testing.assert_allclose(got_v, -ref, atol=1e-5)


def test_linear_field_mean_is_the_centre_value():
    # a linear field averaged over a box symmetric about the vector equals its centre value
    yy, xx = np.mgrid[0:80, 0:90].astype(float)
    dense = 0.3 * xx - 0.1 * yy
    grid = make_grid(dense.shape, (32, 32), (8, 8))
    got = velocity_average_numpy(dense, grid, 4)
    want = 0.3 * grid.x[None, :] - 0.1 * grid.y[:, None]
    np.testing.assert_allclose(got, want, atol=1e-9)


def test_box_size():
    # half-integer centre, r = 2: the 4 x 4 pixels within 2 px; an impulse counts 1/16
    dense = np.zeros((32, 32))
    grid = make_grid(dense.shape, (32, 32), (32, 32))  # one vector at (15.5, 15.5)
    dense[14, 17] = 16.0
    assert velocity_average_numpy(dense, grid, 2)[0, 0] == pytest.approx(1.0)
    dense[14, 18] = 16.0  # 2.5 px away along x: outside
    assert velocity_average_numpy(dense, grid, 2)[0, 0] == pytest.approx(1.0)


def test_weighted_window_favours_the_centre():
    # an impulse at the centre counts more under a Blackman window than under a top-hat
    dense = np.zeros((32, 32))
    grid = make_grid(dense.shape, (32, 32), (32, 32))
    dense[15:17, 15:17] = 1.0
    top = velocity_average_numpy(dense, grid, 4, "tophat")[0, 0]
    bla = velocity_average_numpy(dense, grid, 4, "blackman")[0, 0]
    assert top == pytest.approx(4 / 64)  # 8 x 8 pixels within 4 px of (15.5, 15.5)
    assert bla > 2 * top


@pytest.mark.parametrize("kind", ["bilinear", "bicubic", "bspline3", "bspline5", "fft"])
@pytest.mark.parametrize("radius,vkind", [(4, "tophat"), (6.5, "blackman"), (16, "gaussian")])
def test_matrices_equal_the_average_of_the_dense_predictor(kind, radius, vkind):
    # Py @ C @ Px.T against the window average of the dense field itself, for grids whose
    # window reaches past the image border (radius 16) and an old grid coarser than the new
    shape = (90, 117)
    old = make_grid(shape, (32, 32), (16, 16))
    new = make_grid(shape, (32, 24), (8, 12))
    rng = np.random.default_rng(5)
    u = rng.standard_normal(old.shape)
    c = grid_coefficients(u, kind)
    py, px = velocity_average_matrices(old, new, kind, radius, vkind)
    assert py.shape == (new.ny, old.ny) and px.shape == (new.nx, old.nx)
    dense, _ = dense_predictor_numpy(old, u, u, kind, shape)
    ref = velocity_average_numpy(dense.astype(np.float64), new, radius, vkind)
    # the reference's dense field is float32: ~1e-7 of the coefficients
    np.testing.assert_allclose((px @ (py @ c).T).T, ref, rtol=0, atol=1e-6 * np.abs(c).max())
