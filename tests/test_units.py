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
