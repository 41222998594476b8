"""The ruler (px/mm by two points) and the mask editor (presenters, no display)."""

from __future__ import annotations

import numpy as np
import pytest

from pairs_cl.errors import ConfigError
from pairs_cl.gui_tk.drawing import MaskEditor, Ruler, mask_outlines, to_display, to_raw
from pairs_cl.gui_tk.project import Project
from pairs_cl.preprocess import PreprocessConfig, apply, polygon_mask


@pytest.mark.parametrize("rotate", [0, 90, 180, 270])
@pytest.mark.parametrize("flip", ["none", "horizontal", "vertical"])
def test_display_and_raw_coordinates_follow_the_preprocessing(rotate, flip):
    """A pixel of the displayed (rotated, flipped) frame holds the value of the raw pixel
    that to_raw names, and to_display goes back."""
    raw = np.arange(5 * 7, dtype=np.float32).reshape(5, 7)  # every value once
    shown = apply(raw, PreprocessConfig(rotate=rotate, flip=flip))
    for y in range(shown.shape[0]):
        for x in range(shown.shape[1]):
            rx, ry = to_raw(x, y, raw.shape, rotate, flip)
            assert raw[int(round(ry)), int(round(rx))] == shown[y, x]
            assert to_display(rx, ry, raw.shape, rotate, flip) == pytest.approx((x, y))


def test_ruler_gives_px_per_mm():
    r = Ruler()
    with pytest.raises(ConfigError, match="click two points"):
        r.px_per_mm(10)
    r.click(10, 20)
    assert r.click(40, 60) == 2 and r.length_px == pytest.approx(50.0)
    assert r.px_per_mm("4") == pytest.approx(12.5)
    for bad in ("0", "-3", "abc", ""):
        with pytest.raises(ConfigError, match="distance between the two points must be a "
                                              "positive number \\(mm\\)"):
            r.px_per_mm(bad)
    assert r.click(0, 0) == 1 and r.length_px is None  # a third click starts again


def test_mask_polygons_go_into_the_config_on_the_raw_image():
    """A rectangle drawn on a frame shown rotated by 90 masks the same pixels of the raw
    image as the engine's own polygon mask of the stored polygon."""
    proc = Project.new("p").add_process("piv")
    raw_shape = (40, 60)
    cfg = {**proc.config, "preprocess": {**proc.config["preprocess"], "rotate": 90}}
    ed = MaskEditor(cfg, raw_shape, rotate=90)
    # display coords (x, y) on the 60x40 rotated frame, corners between pixel centres
    ed.add_rectangle(4.5, 9.5, 20.5, 30.5)
    new = ed.apply(cfg)
    polys = new["preprocess"]["mask_polygons"]
    assert len(polys) == 1 and len(polys[0]) == 4
    raw_mask = polygon_mask(raw_shape, polys)
    shown = apply(raw_mask.astype(np.float32), PreprocessConfig(rotate=90)) > 0.5
    want = np.zeros_like(shown)
    want[10:31, 5:21] = True  # the pixels whose centres lie inside
    assert (shown == want).all()
    # the outlines as the results are laid out (rotated) are the drawn rectangle
    out = mask_outlines(new, raw_shape)
    assert sorted(out[0]) == sorted([(4.5, 9.5), (20.5, 9.5), (20.5, 30.5), (4.5, 30.5)])
    # a polygon, then remove and clear; refusals in one line
    ed.add_polygon([(1, 1), (10, 1), (5, 8)])
    assert len(ed.apply(cfg)["preprocess"]["mask_polygons"]) == 2
    assert ed.remove_last() and len(ed.polygons) == 1
    ed.clear()
    assert not ed.remove_last() and ed.apply(cfg)["preprocess"]["mask_polygons"] == []
    with pytest.raises(ConfigError, match="at least 3 vertices"):
        ed.add_polygon([(0, 0), (1, 1)])
    with pytest.raises(ConfigError, match="at least 1 px"):
        ed.add_rectangle(3, 3, 3.5, 9)
