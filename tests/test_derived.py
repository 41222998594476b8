"""Derived quantities on analytic fields with exact answers, in the Y-up frame."""

import numpy as np
import pytest
import xarray as xr

from pairs_cl.derived import add_derived, velocity_gradient
from pairs_cl.units import Scaling, apply_scaling

X = np.linspace(-2.0, 3.0, 26)
Y = np.linspace(-1.0, 2.0, 16)
XX, YY = np.meshgrid(X, Y)


def _ds_y_up(u, v):
    """Pixel-style result whose image rows run downwards: y_px = -Y, v_px = -V."""
    return xr.Dataset({"u": (("y", "x"), u), "v": (("y", "x"), -v)},
                      coords={"x": X, "y": -Y})


def test_solid_body_rotation():
    om = 0.7  # counter-clockwise in the Y-up frame
    d = add_derived(_ds_y_up(-om * YY, om * XX))
    np.testing.assert_allclose(d.vorticity, 2 * om, atol=1e-12)
    np.testing.assert_allclose(d.divergence, 0, atol=1e-12)
    np.testing.assert_allclose(d.strain_rate, 0, atol=1e-12)
    np.testing.assert_allclose(d.q_criterion, om ** 2, rtol=1e-6)
    np.testing.assert_allclose(d.swirling_strength, om, rtol=1e-6)
    # clockwise on the screen: negative
    cw = add_derived(_ds_y_up(om * YY, -om * XX))
    assert float(cw.vorticity.mean()) == pytest.approx(-2 * om)


def test_pure_strain_and_dilatation():
    a = 1.3
    d = add_derived(_ds_y_up(a * XX, -a * YY))
    np.testing.assert_allclose(d.vorticity, 0, atol=1e-12)
    np.testing.assert_allclose(d.divergence, 0, atol=1e-12)
    np.testing.assert_allclose(d.strain_rate, a, rtol=1e-6)
    np.testing.assert_allclose(d.q_criterion, -a * a, rtol=1e-6)
    np.testing.assert_allclose(d.swirling_strength, 0, atol=1e-12)
    # simple shear U = g Y: vorticity -g, shear strain g/2, Q = 0
    g = 0.4
    s = add_derived(_ds_y_up(g * YY, 0 * YY))
    np.testing.assert_allclose(s.vorticity, -g, atol=1e-12)
    np.testing.assert_allclose(s.shear_strain, g / 2, atol=1e-12)
    np.testing.assert_allclose(s.q_criterion, 0, atol=1e-12)
    dil = add_derived(_ds_y_up(a * XX, a * YY))
    np.testing.assert_allclose(dil.divergence, 2 * a, rtol=1e-6)


def test_quadratic_fields_exact_at_the_edges_too():
    u, v = XX ** 2 - 3 * XX * YY, 2 * YY ** 2 + XX
    ux, uy, vx, vy = velocity_gradient(X, Y, u, v)
    np.testing.assert_allclose(ux, 2 * XX - 3 * YY, atol=1e-9)
    np.testing.assert_allclose(uy, -3 * XX, atol=1e-9)
    np.testing.assert_allclose(vx, 1, atol=1e-9)
    np.testing.assert_allclose(vy, 4 * YY, atol=1e-9)


def _lamb_oseen(h, gamma=2.0, rc=0.5):
    x = np.arange(-2.0, 2.0 + h / 2, h)
    xx, yy = np.meshgrid(x, x)
    r2 = xx ** 2 + yy ** 2
    with np.errstate(invalid="ignore", divide="ignore"):
        f = np.where(r2 > 0, gamma / (2 * np.pi * r2) * (1 - np.exp(-r2 / rc ** 2)),
                     gamma / (2 * np.pi * rc ** 2))
    ds = xr.Dataset({"u": (("y", "x"), -f * yy), "v": (("y", "x"), f * xx)},
                    coords={"x": x, "y": x})
    ds["v"] = -ds["v"]  # the image rows run downwards: y_px = -Y ...
    ds = ds.assign_coords(y=-x)  # ... so the data above are on Y = x, seen upside down
    exact = gamma / (np.pi * rc ** 2) * np.exp(-r2 / rc ** 2)
    return add_derived(ds, ["vorticity", "swirling_strength"]).vorticity.values, exact


def test_lamb_oseen_vorticity_second_order():
    w1, e1 = _lamb_oseen(0.05)
    w2, e2 = _lamb_oseen(0.025)
    err1, err2 = np.abs(w1 - e1).max(), np.abs(w2 - e2).max()
    # peak 2.55; central differences on h = rc/10 -> O(h^2) error ~ 1e-2
    assert err1 < 0.02 * e1.max()
    assert 3.5 < err1 / err2 < 4.5  # halving h quarters the error: second order


def test_scaled_results_in_per_second():
    om = 50.0  # rad/s
    n = 11
    x_px = np.arange(n) * 10.0
    y_px = np.arange(n) * 10.0
    s = Scaling((10.0, 10.0), 1e-3, origin=(50.0, 50.0))  # 1 mm per 10 px, 1 ms
    X_m = s.x_mm(x_px)[None, :] * 1e-3
    Y_m = s.y_mm(y_px)[:, None] * 1e-3
    U, V = -om * Y_m * np.ones((n, n)), om * X_m * np.ones((n, n))  # m/s
    u_px = U * s.dt * 1e3 * 10
    v_px = -V * s.dt * 1e3 * 10
    ds = xr.Dataset({"u": (("y", "x"), u_px), "v": (("y", "x"), v_px)},
                    coords={"x": x_px, "y": y_px})
    d = add_derived(apply_scaling(ds, s))
    np.testing.assert_allclose(d.vorticity, 2 * om, rtol=1e-5)
    assert d.vorticity.attrs["units"] == "s-1" and d.q_criterion.attrs["units"] == "s-2"
    # the pixel route gives the same in px/px per frame interval
    assert float(add_derived(ds).vorticity.mean()) == pytest.approx(2 * om * s.dt, rel=1e-5)


def test_statistics_give_the_derived_quantities_of_their_mean_field():
    """``pairs-cl export stats.nc --derived`` (mean_u, mean_v, no u) was a KeyError
    traceback; the mean of solid-body rotations plus noise that averages out has the
    rotation's vorticity, in 1/s for scaled statistics too."""
    from pairs_cl.errors import InputError
    from pairs_cl.statistics import sequence_statistics

    om = 0.7
    rng = np.random.default_rng(2)
    noise = rng.normal(size=(2, *XX.shape))
    fields = [_ds_y_up(-om * YY + s * noise[0], om * XX + s * noise[1])
              .assign(flags=(("y", "x"), np.zeros(XX.shape, np.uint8))) for s in (1.0, -1.0)]
    st = sequence_statistics(iter(fields))
    d = add_derived(st)
    np.testing.assert_allclose(d.vorticity, 2 * om, atol=1e-9)
    assert "mean velocity field" in d.vorticity.attrs["long_name"]
    # the control: one field alone is not the mean (its noise has vorticity)
    assert np.abs(add_derived(fields[0]).vorticity - 2 * om).max() > 0.1
    with pytest.raises(InputError, match="no velocity field"):
        add_derived(st[["count"]])
