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
