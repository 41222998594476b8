"""The report figure: one panel per plane, grid indices, origin and axes, rejected blobs,
a residual scale, titles that name the model."""

from __future__ import annotations

import numpy as np
from calvi_cameras import plane_views, stereo_camera

from pairs_cl.calvi import calibrate
from pairs_cl.calvi.report import model_title, residual_figure


def _texts(ax):
    return [t.get_text() for t in ax.texts]


def test_one_panel_per_plane_with_indices_origin_axes_and_scale(rng):
    views = [(uv + rng.normal(0, 0.02, uv.shape), w)
             for uv, w in plane_views(stereo_camera(30.0), (-2.0, 0.0, 2.0), half=(3, 2))]
    cal = calibrate(views, model="soloff")
    fig = residual_figure(cal)
    panels = [ax for ax in fig.axes if ax.get_title()]
    assert len(panels) == 3
    title = fig._suptitle.get_text()
    assert title.startswith("Soloff") and "polynomial" not in title and "x0" not in title
    for ax in panels:
        texts = _texts(ax)
        assert "0,0" in texts and "+X" in texts and "+Y" in texts  # indices, axes
        assert any(line.get_label() == "origin" for line in ax.lines)
        assert any(t.endswith(" px") for t in
                   [c.text.get_text() for c in ax.get_children() if hasattr(c, "text")
                    and hasattr(c.text, "get_text")])  # the reference arrow's label


def test_model_titles():
    cal = calibrate(plane_views(stereo_camera(30.0), (-2.0, 0.0, 2.0), half=(3, 2)),
                    model="polynomial", order=4, order_z=2)
    assert model_title(cal.model).startswith("polynomial (order 4")
    pin = calibrate(plane_views(stereo_camera(30.0), (-2.0, 0.0, 2.0), half=(3, 2)))
    assert model_title(pin.model) == "pinhole"
    fig = residual_figure(pin)
    assert fig._suptitle.get_text().startswith("pinhole")
    assert np.isfinite(pin.rms)
