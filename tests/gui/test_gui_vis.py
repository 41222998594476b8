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
    assert unit == "1/Δt" and np.allclose(vort, 0.02)
    mag, _ = f.quantity("|V|")
    assert np.allclose(mag, np.hypot(f.u, f.v))
    assert f.replaced.sum() == 1 and f.rejected.sum() == 1 and f.rejected[3, 4]
    assert f.invalid_share() == pytest.approx(2 / f.u.size)
    left, right, bottom, top = f.extent()
    assert (left, right, bottom, top) == (0, 112, 96, 0)  # y downwards: top is the small y


def test_physical_units():
    # 10 px/mm, 1 ms: 1 px = 0.1 mm in 1 ms = 0.1 m/s
    f = field_of(_ds(), px_per_mm=10.0, dt_s=1e-3)
    assert (f.length_unit, f.velocity_unit) == ("mm", "m/s")
    ds = _ds()
    assert np.allclose(f.u, ds.u.values * 0.1) and np.allclose(f.x, ds.x.values / 10)
    vort, unit = f.quantity("vorticity")
    # 0.02 per pair / 1 ms = 20 1/s
    assert unit == "1/s" and np.allclose(vort, 20.0)


def test_probe():
    f = field_of(_ds())
    text = probe_text(f, 41.0, 23.0)  # nearest vector: x 40, y 24
    assert text.startswith("x 40 px, y 24 px: u 0.26 px, v -0.2 px")
    assert "(replaced)" in text
    assert "(rejected)" in probe_text(f, 72, 56)
    assert probe_text(f, None, 3) == ""
