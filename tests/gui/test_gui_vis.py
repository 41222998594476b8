"""The Vis presenter: quantities, units, flags, probe."""

from __future__ import annotations

import numpy as np
import pytest
import xarray as xr

from pairs_cl.gui_tk.vis import field_of, probe_text


def _ds():
    x = np.arange(8, 120, 16.0)
    y = np.arange(8, 100, 16.0)
    yy, xx = np.meshgrid(y, x, indexing="ij")
    # solid-body rotation u = -w (y - yc), v = w (x - xc): vorticity 2w everywhere
    w = 0.01
    u, v = -w * (yy - 50), w * (xx - 60)
    flags = np.zeros(u.shape, np.uint8)
    flags[1, 2] = 2 | 4  # rejected, replaced
    flags[3, 4] = 2  # rejected, left
    return xr.Dataset({"u": (("y", "x"), u), "v": (("y", "x"), v),
                       "flags": (("y", "x"), flags)}, coords={"x": x, "y": y})


def test_quantities_and_units_in_px():
    f = field_of(_ds())
    assert (f.length_unit, f.velocity_unit) == ("px", "px")
    vort, unit = f.quantity("vorticity")
    # u = -w (y - yc), v = w (x - xc) with y down the rows is a clockwise rotation as
    # displayed: the package's vorticity (right-handed, Y up) is -2w, as `pairs-cl piv
    # --plot` shows it (the window's own dv/dx - du/dy in image axes said +2w before)
    assert unit == "1/Δt" and np.allclose(vort, -0.02)
    mag, _ = f.quantity("|V|")
    assert np.allclose(mag, np.hypot(f.u, f.v))
    assert f.replaced.sum() == 1 and f.rejected.sum() == 1 and f.rejected[3, 4]
    assert f.invalid_share() == pytest.approx(2 / f.u.size)
    left, right, bottom, top = f.extent()
    assert (left, right, bottom, top) == (0, 112, 96, 0)  # y downwards: top is the small y
    assert not f.y_up and f.to_axes(10.0, 20.0) == (10.0, 20.0)


def test_physical_units_of_the_output_tab_are_the_package_s_scaling():
    # 10 px/mm, 1 ms: 1 px = 0.1 mm in 1 ms = 0.1 m/s; the physical Y up (pairs_cl.units)
    f = field_of(_ds(), px_per_mm=10.0, dt_s=1e-3)
    assert (f.length_unit, f.velocity_unit) == ("mm", "m/s")
    ds = _ds()
    assert np.allclose(f.u, ds.u.values * 0.1) and np.allclose(f.x, ds.x.values / 10)
    assert np.allclose(f.v, -ds.v.values * 0.1) and np.allclose(f.y, -ds.y.values / 10)
    assert f.y_up
    vort, unit = f.quantity("vorticity")
    # -0.02 per pair / 1 ms = -20 1/s (clockwise as displayed, as in px)
    assert unit == "1/s" and np.allclose(vort, -20.0)
    # the frame's pixels on the same axes (the image under the vectors, mask outlines)
    assert np.allclose(f.to_axes(40.0, 24.0), (4.0, -2.4))
    left, right, bottom, top = f.extent()
    assert (left, right, bottom, top) == pytest.approx((0, 11.2, -9.6, 0))  # Y up


def test_a_result_with_its_own_physical_units_is_shown_in_them():
    from pairs_cl.units import Scaling, apply_scaling

    ds = apply_scaling(_ds(), Scaling((10.0, 20.0), 2e-3, origin=(60.0, 50.0)))
    f = field_of(ds)  # no scale on the Output tab: the result's own
    assert (f.length_unit, f.velocity_unit) == ("mm", "m/s")
    assert np.allclose(f.x, ds.x_mm.values) and np.allclose(f.y, ds.y_mm.values)
    assert np.allclose(f.u, ds.U.values) and np.allclose(f.v, ds.V.values)
    assert np.allclose(f.to_axes(ds.x.values[2], ds.y.values[3]),
                       (ds.x_mm.values[2], ds.y_mm.values[3]))
    px = field_of(ds, axes="px")  # control: the pixel view of the same result
    assert px.length_unit == "px" and np.allclose(px.u, ds.u.values)
    with pytest.raises(ValueError, match="quantity must be one of"):
        f.quantity("speed")


@pytest.mark.parametrize("quantity, package", [("|V|", "magnitude"), ("u", "u"), ("v", "v"),
                                               ("vorticity", "vorticity"),
                                               ("flags", "flags")])
@pytest.mark.parametrize("scale", [None, (10.0, 1e-3)])
def test_the_window_s_quantities_are_the_cli_plot_s(quantity, package, scale):
    """Values, colour-bar label and colour limits as `pairs-cl piv --plot` draws them."""
    from matplotlib.figure import Figure

    from pairs_cl.plot import result_figure
    from pairs_cl.units import Scaling, apply_scaling

    ds = _ds()
    if scale is not None:
        ds = apply_scaling(ds, Scaling((scale[0], scale[0]), scale[1]))
    f = field_of(ds)
    values, label, _cmap = f.coloured(quantity)
    fig = result_figure(ds, quantity=package, figure=Figure())
    im = fig.axes[0].images[0]
    np.testing.assert_allclose(values, im.get_array(), rtol=1e-6)
    assert label == fig.axes[1].get_ylabel()


def test_flags_are_the_package_s_states():
    f = field_of(_ds())
    states, _ = f.quantity("flags")
    assert states[1, 2] == 2 and states[3, 4] == 3 and np.count_nonzero(states) == 2
    no_flags = field_of(_ds().drop_vars("flags"))
    assert "flags" not in no_flags.quantities and "flags" in f.quantities


def test_probe():
    f = field_of(_ds())
    text = probe_text(f, 41.0, 23.0)  # nearest vector: x 40, y 24
    assert text.startswith("x 40 px, y 24 px: u 0.26 px, v -0.2 px")
    assert "(replaced)" in text
    assert "(rejected)" in probe_text(f, 72, 56)
    assert probe_text(f, None, 3) == ""


def test_no_signal_and_substituted_states():
    # the engine's rejected(): a window without signal left NaN (replacement 'none', flag
    # 128) is rejected, a second-peak substitute (34) valid; both read otherwise before
    ds = _ds()
    ds["flags"].values[0, 0], ds["flags"].values[0, 1] = 128, 34
    f = field_of(ds)
    assert f.rejected[0, 0] and not f.rejected[0, 1] and f.rejected.sum() == 2
    assert "(rejected)" in probe_text(f, 8, 8) and "(valid)" in probe_text(f, 24, 8)


def test_the_vis_plot_draws_what_the_cli_plot_draws(display):
    """On a real Tk: the arrows' thinning and scale, the reference arrow, given colour
    limits, the axis labels and the physical Y up are the package's."""
    import tkinter as tk

    from matplotlib.figure import Figure
    from matplotlib.quiver import Quiver, QuiverKey

    from pairs_cl.gui_tk.plots import VisPlot
    from pairs_cl.plot import PlotOptions, result_figure
    from pairs_cl.units import Scaling, apply_scaling

    ds = apply_scaling(_ds(), Scaling((10.0, 10.0), 1e-3))
    root = tk.Tk()
    try:
        vp = VisPlot(root)
        vp.widget.pack()
        opts = PlotOptions(max_arrows=4, reference=0.05)
        vp.show(field_of(ds), "vectors", options=opts)
        root.update()
        cli = result_figure(ds, options=opts, figure=Figure())
        (q,) = [c for c in cli.axes[0].collections if isinstance(c, Quiver)]
        assert vp._quiver.N == q.N == 4 * 3  # 7x6 grid, stride 2
        assert vp._quiver.scale == pytest.approx(q.scale)
        np.testing.assert_allclose(vp._quiver.U, q.U)
        (key,) = [a for a in cli.axes[0].get_children() if isinstance(a, QuiverKey)]
        assert vp._qkey.U == key.U == 0.05 and "m/s" in vp._qkey.text.get_text()
        assert vp.ax.get_xlabel() == cli.axes[0].get_xlabel() == "X (mm)"
        assert vp.ax.get_ylabel() == cli.axes[0].get_ylabel()
        lo, hi = vp.ax.get_ylim()
        assert lo < hi  # the physical Y points up
        auto = PlotOptions(max_arrows=4)
        vp.show(field_of(ds), "vectors", options=auto)
        cli_auto = result_figure(ds, options=auto, figure=Figure())
        (key,) = [a for a in cli_auto.axes[0].get_children() if isinstance(a, QuiverKey)]
        assert vp._qkey.U == key.U  # the same round reference by default
        limits = PlotOptions(vmin=-0.3, vmax=0.5)
        vp.show(field_of(ds), "u", options=limits)
        root.update()
        assert vp._map.get_clim() == (-0.3, 0.5)
        cli_u = result_figure(ds, options=PlotOptions(quantity="u", vmin=-0.3, vmax=0.5),
                              figure=Figure())
        assert cli_u.axes[0].images[0].get_clim() == (-0.3, 0.5)
        assert vp.cbar.ax.get_ylabel() == cli_u.axes[1].get_ylabel() == "U (m/s)"
        vp.show(field_of(ds), "flags")
        root.update()
        assert [t.get_text() for t in vp.cbar.ax.get_yticklabels()] == [
            "valid", "substituted", "replaced", "rejected", "masked"]
        vp.show(field_of(_ds()), "vectors")  # px: y downwards
        lo, hi = vp.ax.get_ylim()
        assert lo > hi
    finally:
        root.destroy()


class _CurvedPlane:
    """A stand-in camera model (what PlaneCalibration needs): the image back-projected onto
    the plane by a rotation of 20 degrees, 0.1 mm/px, and a quadratic bend, Y up."""

    def back_project(self, pts, z):
        x, y = pts[:, 0], pts[:, 1]
        c, s = np.cos(np.deg2rad(20)), np.sin(np.deg2rad(20))
        X = 0.1 * (c * x - s * y) + 2e-4 * y ** 2
        Y = -0.1 * (s * x + c * y)
        return np.column_stack([X, Y, np.full_like(X, z)])

    def to_dict(self):
        return {"kind": "test"}


def _plane_ds():
    from pairs_cl.units import PlaneCalibration

    return PlaneCalibration(_CurvedPlane(), 1e-3).apply(_ds())


def test_a_plane_calibration_is_drawn_on_its_curved_grid(display, shots_dir):
    """A single camera's CalVi scaling (2-D X_mm, Y_mm): the Vis tab draws the colour map
    as a pcolormesh and the arrows at the vectors' physical positions (the package's),
    in mm and m/s with Y up, not the pixel grid; the probe finds the nearest vector on
    the curved grid."""
    import tkinter as tk

    from matplotlib.collections import QuadMesh

    from pairs_cl.gui_tk.plots import VisPlot
    from pairs_cl.plot import PlotOptions

    ds = _plane_ds()
    f = field_of(ds)
    assert f.mesh is not None and (f.length_unit, f.velocity_unit) == ("mm", "m/s")
    np.testing.assert_array_equal(f.mesh[0], ds.X_mm.values)
    np.testing.assert_array_equal(f.mesh[1], ds.Y_mm.values)
    np.testing.assert_array_equal(f.u, ds.U.values)
    assert f.y_up
    # the probe: the vector nearest to a point just off the physical position of (3, 4)
    X, Y = ds.X_mm.values, ds.Y_mm.values
    text = probe_text(f, X[3, 4] + 0.01, Y[3, 4] - 0.01)
    assert text.startswith(f"x {X[3, 4]:.4g} mm, y {Y[3, 4]:.4g} mm") and "(rejected)" in text
    root = tk.Tk()
    try:
        vp = VisPlot(root)
        vp.widget.pack()
        vp.show(f, "u", image=np.zeros((100, 120)), options=PlotOptions())
        root.update()
        assert isinstance(vp._map, QuadMesh) and vp._bg is None  # no px frame under mm
        np.testing.assert_allclose(np.asarray(vp._map.get_array()).reshape(X.shape),
                                   ds.U.values)
        # the mesh's cell centres are the physical positions
        corners = vp._map.get_coordinates()  # (ny+1, nx+1, 2) cell corners
        centre = corners[3:5, 4:6].reshape(-1, 2).mean(axis=0)
        assert np.hypot(centre[0] - X[3, 4], centre[1] - Y[3, 4]) < 0.2
        assert vp.ax.get_xlabel() == "X on the target plane (mm)"
        lo, hi = vp.ax.get_ylim()
        assert lo < hi and lo <= np.min(Y) and hi >= np.max(Y)
        # the next pair's values update the mesh in place
        ds2 = ds.copy()
        ds2["U"] = ds["U"] * 2
        vp.show(field_of(ds2), "u", options=PlotOptions(vmin=-50, vmax=50))
        vp.show(field_of(ds), "u", options=PlotOptions(vmin=-50, vmax=50))
        vp.canvas.draw()  # the background the next pair is blitted over
        root.update()
        blits = vp.blits
        vp.show(field_of(ds2), "u", options=PlotOptions(vmin=-50, vmax=50))
        assert vp.blits == blits + 1
        np.testing.assert_allclose(np.asarray(vp._map.get_array()).reshape(X.shape),
                                   ds2.U.values)
        vp.show(f, "vectors", options=PlotOptions(max_arrows=50))
        root.update()
        np.testing.assert_allclose(vp._quiver.X, X.ravel())
        np.testing.assert_allclose(vp._quiver.Y, Y.ravel())
        np.testing.assert_allclose(vp._quiver.U, ds.U.values.ravel())
        vp.show(f, "|V|", options=PlotOptions())
        root.update()
        vp.export_png(shots_dir / "vis_plane_calibration.png")
    finally:
        root.destroy()
