"""Pixels to millimetres and displacements to m/s, with the physical Y axis up."""

import numpy as np
import pytest
import xarray as xr

from pairs_cl.errors import ConfigError
from pairs_cl.units import Scaling, apply_scaling, parse_scale, scaling_of


def _result():
    x = np.array([10.0, 26.0, 42.0])
    y = np.array([5.0, 21.0])
    u = np.array([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]], np.float32)
    v = -2 * u
    return xr.Dataset({"u": (("y", "x"), u, {"units": "px"}),
                       "v": (("y", "x"), v, {"units": "px"})},
                      coords={"x": x, "y": y})


def test_scaling_by_hand():
    # 20 px/mm along x, 10 along y, origin at (10, 21) px, 100 us between frames
    s = Scaling((20.0, 10.0), 1e-4, origin=(10.0, 21.0))
    ds = apply_scaling(_result(), s)
    np.testing.assert_allclose(ds.x_mm, [0.0, 0.8, 1.6])
    np.testing.assert_allclose(ds.y_mm, [1.6, 0.0])  # Y up: the upper row is at +1.6 mm
    # u = 1 px -> 1/20 mm in 1e-4 s = 0.5 m/s; v = -2 px (upwards) -> V = +2/10 mm/1e-4 s
    np.testing.assert_allclose(ds.U.values[0, 0], 0.5, rtol=1e-6)
    np.testing.assert_allclose(ds.V.values[0, 0], 2.0, rtol=1e-6)
    np.testing.assert_array_equal(ds.u, _result().u)  # the pixel results kept
    assert ds.U.attrs["units"] == "m s-1" and ds.x_mm.attrs["units"] == "mm"
    assert scaling_of(ds) == s
    down = apply_scaling(_result(), Scaling((20.0, 10.0), 1e-4, y_axis="down"))
    np.testing.assert_allclose(down.V.values, -ds.V.values, rtol=1e-6)
    np.testing.assert_allclose(down.y_mm, [0.5, 2.1])


@pytest.mark.parametrize("bad", [dict(px_per_mm=(0, 1), dt=1), dict(px_per_mm=(1, 1), dt=0),
                                 dict(px_per_mm=(1, float("nan")), dt=1),
                                 dict(px_per_mm=(1, 1), dt=1, y_axis="left")])
def test_bad_scalings_refused(bad):
    with pytest.raises(ConfigError):
        Scaling(**bad)


def test_parse_scale():
    assert parse_scale("12.5") == (12.5, 12.5)
    assert parse_scale("12.5,10") == (12.5, 10.0)
    with pytest.raises(ConfigError, match="--scale"):
        parse_scale("a,b")
    with pytest.raises(ConfigError, match="--scale"):
        parse_scale("1,2,3")


def _camera(tilt_deg=0.0, f=1000.0, distance=500.0):
    from pairs_cl.calvi import PinholeModel

    a = np.deg2rad(tilt_deg)
    return PinholeModel([[f, 0, 64.0], [0, f, 48.0], [0, 0, 1]], rvec=[a, 0, 0],
                        tvec=[0, 0, distance])


def _grid_result(u, v, nx=6, ny=5, step=16.0):
    x, y = np.arange(nx) * step + 8, np.arange(ny) * step + 8
    return xr.Dataset({"u": (("y", "x"), np.broadcast_to(u, (ny, nx)).astype(np.float32)),
                       "v": (("y", "x"), np.broadcast_to(v, (ny, nx)).astype(np.float32))},
                      coords={"x": x, "y": y})


def test_plane_calibration_of_a_camera_facing_the_plane():
    from pairs_cl.units import PlaneCalibration, from_json

    # f = 1000 px at 500 mm: 0.5 mm/px; the target's Y runs along the image rows here
    cal = PlaneCalibration(_camera(), 1e-3)
    ds = cal.apply(_grid_result(2.0, -1.0))
    np.testing.assert_allclose(ds.X_mm.values[0], (ds.x.values - 64) * 0.5, atol=1e-9)
    np.testing.assert_allclose(ds.Y_mm.values[:, 0], (ds.y.values - 48) * 0.5, atol=1e-9)
    np.testing.assert_allclose(ds.U, 1.0, rtol=1e-6)  # 2 px * 0.5 mm/px / 1 ms
    np.testing.assert_allclose(ds.V, -0.5, rtol=1e-6)
    again = from_json(ds.attrs["scaling"])
    assert isinstance(again, PlaneCalibration) and again.dt == 1e-3
    np.testing.assert_allclose(again.model.camera_matrix, cal.model.camera_matrix)


def test_plane_calibration_of_a_tilted_camera_recovers_the_world_flow():
    from pairs_cl.units import PlaneCalibration

    cam = _camera(tilt_deg=35.0)
    cal = PlaneCalibration(cam, 2e-3)
    x, y = np.arange(6) * 16.0 + 8, np.arange(5) * 16.0 + 8
    xx, yy = np.meshgrid(x, y)
    P = cam.back_project(np.column_stack([xx.ravel(), yy.ravel()]), 0.0)
    dW = np.array([0.4, -0.3, 0.0])  # mm between frames, uniform on the plane
    ia = cam.project(P - dW / 2)
    ib = cam.project(P + dW / 2)
    ds = xr.Dataset({"u": (("y", "x"), (ib - ia)[:, 0].reshape(xx.shape)),
                     "v": (("y", "x"), (ib - ia)[:, 1].reshape(xx.shape))},
                    coords={"x": x, "y": y})
    out = cal.apply(ds)
    # 0.4 mm / 2 ms = 0.2 m/s; the symmetric difference of a projective map about the
    # measured point differs from the true one by O(d^2) (d < 1 px here): 1e-4 relative
    np.testing.assert_allclose(out.U, 0.2, rtol=1e-4)
    np.testing.assert_allclose(out.V, -0.15, rtol=1e-4)
    # control: one px/mm scale cannot describe the tilted view: its U varies by > 5 %
    # over the field where the calibrated one is constant
    flat = Scaling((2.0, 2.0), 2e-3, y_axis="down").apply(ds)
    assert float(np.ptp(flat.U.values)) > 0.01


# -- the scaling table: configuration file, daemon protocol, API ----------------------------
def test_scaling_table_gives_the_scaling_by_hand():
    from pairs_cl.units import scaling_from_dict

    s = scaling_from_dict({"px_per_mm": [20, 10], "dt": 1e-4, "origin": [10, 21]})
    assert s == Scaling((20.0, 10.0), 1e-4, origin=(10.0, 21.0))
    assert scaling_from_dict({"px_per_mm": 12.5, "dt": 1, "y_axis": "down"}) == Scaling(
        (12.5, 12.5), 1.0, y_axis="down")


@pytest.mark.parametrize("table,words", [
    ({"px_per_mm": 10}, ["scaling.dt is required"]),
    ({"px_per_mm": 10, "dt": -1}, ["scaling.dt", "positive seconds", "-1"]),
    ({"px_per_mm": 10, "dt": "1ms"}, ["scaling.dt", "'1ms'"]),
    ({"px_per_mm": [10, 0], "dt": 1}, ["scaling.px_per_mm[1]", "positive px/mm", "0"]),
    ({"px_per_mm": [1, 2, 3], "dt": 1}, ["scaling.px_per_mm", "a number or a pair"]),
    ({"px_per_mm": 10, "dt": 1, "origin": 5}, ["scaling.origin", "a pair [x, y]"]),
    ({"px_per_mm": 10, "dt": 1, "y_axis": "left"}, ["scaling.y_axis", "'left'"]),
    ({"px_per_mm": 10, "dt": 1, "dtt": 1}, ["no key(s) dtt", "known keys: px_per_mm, dt"]),
    ({"dt": 1}, ["needs px_per_mm", "or calibration"]),
    ({"calibration": "c.json", "px_per_mm": 1, "dt": 1}, ["not both"]),
    ({"calibration": "c.json", "dt": 1, "origin": [0, 0]}, ["no key(s) origin"]),
    ({"calibration": "", "dt": 1}, ["scaling.calibration", "path of a calvi file"]),
    ([1, 2], ["scaling must be a table"]),
])
def test_scaling_table_errors_name_the_key(table, words):
    from pairs_cl.units import scaling_from_dict

    with pytest.raises(ConfigError) as info:
        scaling_from_dict(table)
    for w in words:
        assert w in str(info.value), str(info.value)


def test_config_file_scaling_table(tmp_path):
    from pairs_cl import calvi, load_config, preset
    from pairs_cl.units import PlaneCalibration, load_scaling

    f = tmp_path / "exp.toml"
    f.write_text('preset = "fast"\n[scaling]\npx_per_mm = [20, 10]\ndt = 1e-4\n'
                 'origin = [10, 21]\n')
    assert load_config(f) == preset("fast")  # the method is unchanged by the table
    assert load_scaling(f) == Scaling((20.0, 10.0), 1e-4, origin=(10.0, 21.0))
    # a calvi file named relative to the configuration file's folder
    (tmp_path / "cal").mkdir()
    calvi.save(_camera(), tmp_path / "cal" / "cam.json")
    j = tmp_path / "exp.json"
    j.write_text('{"preset": "fast", "scaling": {"calibration": "cal/cam.json", "dt": 0.002,'
                 ' "plane_z": 1.5}}')
    s = load_scaling(j)
    assert isinstance(s, PlaneCalibration) and (s.dt, s.z) == (0.002, 1.5)
    (tmp_path / "none.toml").write_text('preset = "fast"\n')
    assert load_scaling(tmp_path / "none.toml") is None
    f.write_text('preset = "fast"\n[scaling]\npx_per_mm = 20\ndt = 0\n')
    with pytest.raises(ConfigError, match=r"exp.toml.*scaling.dt must be positive"):
        load_scaling(f)
