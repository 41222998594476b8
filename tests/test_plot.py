"""Plots are explicit Figures (no global backend switch, no pyplot state), and a region
of interest is drawn where it lies in the whole frame."""

import sys

import numpy as np
import pytest

import pairs_cl
from pairs_cl import synthetic
from pairs_cl.config import PreprocessConfig
from pairs_cl.plot import plot_result, result_figure


@pytest.fixture(scope="module")
def roi_result():
    pair = synthetic.make_pair((160, 192), synthetic.Uniform(1.5, 0.5), seed=2)
    cfg = pairs_cl.preset("preview").replace(preprocess=PreprocessConfig(roi=(40, 60, 96, 128)))
    return pairs_cl.piv(pair.frame_a, pair.frame_b, cfg, backend="numpy")


def test_roi_keeps_full_frame_coordinates_and_the_plot_shows_the_frame(roi_result):
    ds = roi_result
    assert ds.x.values.min() >= 60 and ds.y.values.min() >= 40  # full-frame px
    assert (ds.attrs["frame_height"], ds.attrs["frame_width"]) == (160, 192)
    ax = result_figure(ds).axes[0]
    assert ax.get_xlim() == (-0.5, 191.5) and ax.get_ylim() == (159.5, -0.5)
    # control: the field's own extent lies inside, away from the frame's edges
    x0, x1, y1, y0 = ax.images[0].get_extent()
    # (the image spans the ROI: 60..187 x 40..135, to half a grid step beyond the centres)
    assert 59 <= x0 < x1 <= 188.5 and 39 <= y0 < y1 <= 136.5


def test_plotting_leaves_matplotlib_global_state_alone(roi_result, tmp_path):
    import matplotlib

    backend = matplotlib.get_backend()
    had_pyplot = "matplotlib.pyplot" in sys.modules
    path = plot_result(roi_result, tmp_path / "r.png")
    assert path.stat().st_size > 1000
    assert matplotlib.get_backend() == backend
    assert ("matplotlib.pyplot" in sys.modules) == had_pyplot
    png = matplotlib.image.imread(path)
    assert png.ndim == 3 and np.ptp(png[..., :3]) > 0  # something was drawn


# -- what --plot draws (issue 14): quantity, colour limits, reference arrow, physical axes,
# thinned arrows, on an explicit Figure -------------------------------------------------------
def _field(ny=12, nx=16, step=16.0):
    import xarray as xr

    x = np.arange(nx) * step + 8
    y = np.arange(ny) * step + 8
    xx, yy = np.meshgrid(x, y)
    # solid-body rotation about the centre, counter-clockwise as displayed (y down):
    # u = +w (y - yc), v = -w (x - xc) in image px; vorticity (Y up) = 2 w
    w = 0.02
    xc, yc = x.mean(), y.mean()
    u, v = w * (yy - yc), -w * (xx - xc)
    flags = np.zeros((ny, nx), np.uint8)
    flags[1, 1] = 2 | 4        # median test, replaced
    flags[2, 3] = 2            # rejected, kept (flag-only)
    flags[3, 5] = 2 | 32       # substituted
    flags[4, 7] = 64           # masked
    ds = xr.Dataset({"u": (("y", "x"), u.astype(np.float32)),
                     "v": (("y", "x"), v.astype(np.float32)),
                     "flags": (("y", "x"), flags)}, coords={"x": x, "y": y},
                    attrs={"image_height": int(y[-1] + 9), "image_width": int(x[-1] + 9)})
    return ds, w


def _image(fig):
    return np.asarray(fig.axes[0].images[0].get_array())


@pytest.mark.parametrize("quantity", ["magnitude", "u", "v", "vorticity", "flags"])
def test_each_quantity_is_what_it_says(quantity):
    ds, w = _field()
    img = _image(result_figure(ds, quantity=quantity))
    u, v = ds.u.values, ds.v.values
    expected = {"magnitude": np.hypot(u, v), "u": u, "v": v}
    if quantity in expected:
        np.testing.assert_allclose(img, expected[quantity], rtol=1e-6)
    elif quantity == "vorticity":
        np.testing.assert_allclose(img, 2 * w, rtol=1e-5)  # solid-body rotation: 2 w
    else:  # valid 0, substituted 1, replaced 2, rejected 3, masked 4
        assert (img[1, 1], img[2, 3], img[3, 5], img[4, 7], img[0, 0]) == (2, 3, 1, 4, 0)
        assert np.count_nonzero(img) == 4


def test_colour_limits_given_and_by_default():
    ds, _ = _field()
    fig = result_figure(ds, quantity="u", vmin=-0.5, vmax=2.0)
    assert fig.axes[0].images[0].get_clim() == (-0.5, 2.0)
    lo, hi = result_figure(ds, quantity="u").axes[0].images[0].get_clim()
    m = float(np.abs(ds.u).max())
    assert (lo, hi) == pytest.approx((-m, m))  # diverging maps centred on zero
    lo, hi = result_figure(ds).axes[0].images[0].get_clim()
    assert lo == pytest.approx(float(np.hypot(ds.u, ds.v).min()))
    with pytest.raises(pairs_cl.ConfigError, match="vmin < vmax"):
        result_figure(ds, vmin=1.0, vmax=1.0)
    with pytest.raises(pairs_cl.ConfigError, match="quantity must be one of"):
        result_figure(ds, quantity="speed")


def test_reference_arrow():
    from matplotlib.quiver import QuiverKey

    ds, _ = _field()
    keys = [a for a in result_figure(ds, reference=0.25).axes[0].get_children()
            if isinstance(a, QuiverKey)]
    assert len(keys) == 1 and keys[0].U == 0.25 and keys[0].text.get_text() == "0.25 px"
    auto = [a for a in result_figure(ds).axes[0].get_children() if isinstance(a, QuiverKey)]
    p95 = float(np.percentile(np.hypot(ds.u, ds.v), 95))
    assert len(auto) == 1 and p95 / 2.5 < auto[0].U <= p95  # a round 1-2-5 value
    assert round(auto[0].U / 10 ** np.floor(np.log10(auto[0].U)), 6) in (1, 2, 5)
    none = [a for a in result_figure(ds, reference=0).axes[0].get_children()
            if isinstance(a, QuiverKey)]
    assert none == []


def test_arrows_are_thinned_and_never_touch():
    from matplotlib.quiver import Quiver

    ds, _ = _field(ny=90, nx=120, step=4.0)
    fig = result_figure(ds, max_arrows=20)
    (q,) = [c for c in fig.axes[0].collections if isinstance(c, Quiver)]
    assert q.N <= 20 * 20 and q.N >= 10 * 10
    # stride 6 in x (120 / 20) and 5 in y (90 / 20 -> 5): spacing 20 px; the 95th
    # percentile arrow is 0.9 of it
    mag = np.hypot(q.U, q.V)
    assert np.percentile(mag, 95) / q.scale == pytest.approx(0.9 * 20.0, rel=1e-6)
    dense = [c for c in result_figure(ds, max_arrows=200).axes[0].collections
             if isinstance(c, Quiver)][0]
    assert dense.N == 90 * 120  # control: no thinning asked, none done


def test_physical_axes_of_a_scaled_result():
    from matplotlib.quiver import Quiver

    from pairs_cl.units import Scaling, apply_scaling

    ds, _ = _field()
    s = Scaling((10.0, 10.0), 1e-3, origin=(8.0, 8.0))
    phys = apply_scaling(ds, s)
    ax = result_figure(phys).axes[0]  # auto: physical when scaled
    assert ax.get_xlabel() == "X (mm)" and "Y" in ax.get_ylabel() and "mm" in ax.get_ylabel()
    x0, x1, y0, y1 = ax.images[0].get_extent()  # left, right, bottom, top
    assert (x0, x1) == pytest.approx((-0.8, 15 * 1.6 + 0.8))
    assert y1 > y0 and ax.get_ylim()[1] > ax.get_ylim()[0]  # Y up: the axis grows upwards
    assert y1 == pytest.approx(0.8)  # the top row y = 8 px is Y = 0, half a step above
    (q,) = [c for c in ax.collections if isinstance(c, Quiver)]
    np.testing.assert_allclose(np.sort(q.V), np.sort(phys.V.values.ravel()), rtol=1e-6)
    np.testing.assert_allclose(_image(ax.figure), np.hypot(phys.U, phys.V), rtol=1e-6)
    # control: the same result in px axes
    px = result_figure(phys, axes="px").axes[0]
    assert px.get_xlabel() == "x (px)" and px.get_ylim()[0] > px.get_ylim()[1]
    with pytest.raises(pairs_cl.ConfigError, match="need a scaled result"):
        result_figure(ds, axes="physical")


def test_physical_axes_of_a_plane_calibration():
    from matplotlib.collections import QuadMesh

    from pairs_cl.calvi import PinholeModel
    from pairs_cl.units import PlaneCalibration

    ds, _ = _field()
    cam = PinholeModel([[1000.0, 0, 64], [0, 1000.0, 64], [0, 0, 1]], tvec=[0, 0, 500.0])
    phys = PlaneCalibration(cam, 1e-3).apply(ds)
    ax = result_figure(phys).axes[0]
    (mesh,) = [c for c in ax.collections if isinstance(c, QuadMesh)]
    np.testing.assert_allclose(np.asarray(mesh.get_array()).ravel(),
                               np.hypot(phys.U, phys.V).values.ravel(), rtol=1e-6)
    assert "target plane" in ax.get_xlabel()


def test_drawn_into_the_given_figure():
    from matplotlib.figure import Figure

    ds, _ = _field()
    fig = Figure()
    assert result_figure(ds, figure=fig, quantity="vorticity") is fig and len(fig.axes) == 2
