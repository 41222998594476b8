"""What the user draws on the Output tab's frame: the two points of a ruler (px/mm) and
the mask polygons.  No tkinter here; the Output tab forwards the clicks.

The tab shows the frame rotated and flipped as the process's pre-processing does (the
region of interest is drawn over it), so a click is in that *display* geometry; the
configuration's ``PreprocessConfig.mask_polygons`` are on the *raw* camera image
(``docs/config.md``).  :func:`to_raw` and :func:`to_display` convert between the two
(x = column, y = row downwards, centre of pixel (0, 0) at (0, 0)).
"""

from __future__ import annotations

import math
from typing import Any

from pairs_cl.checks import positive_number
from pairs_cl.config import PIVConfig
from pairs_cl.errors import ConfigError

__all__ = ["Ruler", "MaskEditor", "to_raw", "to_display"]


def _forward(x: float, y: float, shape: tuple[int, int], rotate: int, flip: str):
    h, w = shape
    for _ in range((rotate // 90) % 4):  # numpy.rot90 once: (x, y) -> (y, W-1-x)
        x, y = y, w - 1 - x
        h, w = w, h
    if flip == "horizontal":
        x = w - 1 - x
    elif flip == "vertical":
        y = h - 1 - y
    return x, y, (h, w)


def to_display(x: float, y: float, raw_shape, rotate: int = 0, flip: str = "none"):
    """A point of the raw camera image in the rotated / flipped frame."""
    px, py, _ = _forward(float(x), float(y), tuple(raw_shape), rotate, flip)
    return px, py


def to_raw(x: float, y: float, raw_shape, rotate: int = 0, flip: str = "none"):
    """A point of the rotated / flipped frame on the raw camera image."""
    h, w = tuple(raw_shape)
    k = (rotate // 90) % 4
    dh, dw = (w, h) if k % 2 else (h, w)
    x, y = float(x), float(y)
    if flip == "horizontal":
        x = dw - 1 - x
    elif flip == "vertical":
        y = dh - 1 - y
    for _ in range(k):  # undo one rot90: (x', y') -> (W-1-y', x') with the earlier W
        dh, dw = dw, dh
        x, y = dw - 1 - y, x
    return x, y


class Ruler:
    """Two clicked points of known distance -> the image scale (px/mm)."""

    def __init__(self):
        self.points: list[tuple[float, float]] = []

    def click(self, x: float, y: float) -> int:
        """A point; a third click starts a new ruler.  Returns how many points there are."""
        if len(self.points) >= 2:
            self.points = []
        self.points.append((float(x), float(y)))
        return len(self.points)

    @property
    def length_px(self) -> float | None:
        if len(self.points) < 2:
            return None
        (x0, y0), (x1, y1) = self.points
        return math.hypot(x1 - x0, y1 - y0)

    def px_per_mm(self, distance_mm: Any) -> float:
        """The scale from the typed distance between the two points (mm)."""
        if self.length_px is None:
            raise ConfigError("click two points of known distance on the image first")
        mm = positive_number(distance_mm, "the distance between the two points", "mm")
        if self.length_px < 1.0:
            raise ConfigError(f"the two points are {self.length_px:.2f} px apart: click two "
                              "points further apart")
        return self.length_px / mm


class MaskEditor:
    """The mask polygons of a PIV process (raw camera coordinates), edited in the display
    geometry of ``raw_shape`` rotated by ``rotate`` and flipped by ``flip``."""

    def __init__(self, config: dict, raw_shape, rotate: int = 0, flip: str = "none"):
        pre = config.get("preprocess", {})
        self.polygons: list[list[tuple[float, float]]] = [
            [(float(x), float(y)) for x, y in poly] for poly in pre.get("mask_polygons", [])]
        self.raw_shape = tuple(int(v) for v in raw_shape)
        self.rotate, self.flip = int(rotate), flip

    def _raw(self, verts):
        return [tuple(round(c, 2) for c in to_raw(x, y, self.raw_shape, self.rotate, self.flip))
                for x, y in verts]

    def add_polygon(self, verts) -> None:
        """A polygon drawn in the display geometry (at least three vertices)."""
        verts = [(float(x), float(y)) for x, y in verts]
        if len(verts) < 3:
            raise ConfigError(f"a mask polygon needs at least 3 vertices; got {len(verts)}")
        self.polygons.append(self._raw(verts))

    def add_rectangle(self, x0: float, y0: float, x1: float, y1: float) -> None:
        """A rectangle dragged in the display geometry (corners, any order)."""
        xa, xb = sorted((float(x0), float(x1)))
        ya, yb = sorted((float(y0), float(y1)))
        if xb - xa < 1 or yb - ya < 1:
            raise ConfigError("a mask rectangle must be at least 1 px wide and high")
        self.add_polygon([(xa, ya), (xb, ya), (xb, yb), (xa, yb)])

    def remove_last(self) -> bool:
        if not self.polygons:
            return False
        self.polygons.pop()
        return True

    def clear(self) -> None:
        self.polygons = []

    def display_polygons(self) -> list[list[tuple[float, float]]]:
        """The polygons in the display geometry (to draw them)."""
        return [[to_display(x, y, self.raw_shape, self.rotate, self.flip) for x, y in p]
                for p in self.polygons]

    def apply(self, config: dict) -> dict:
        """``config`` with these polygons, validated by the configuration itself."""
        new = dict(config)
        new["preprocess"] = {**new.get("preprocess", {}),
                             "mask_polygons": [[list(v) for v in p] for p in self.polygons]}
        return PIVConfig.from_dict(new).to_dict()


def mask_outlines(config: dict, raw_shape) -> list[list[tuple[float, float]]]:
    """The configuration's mask polygons in the geometry of its results (rotated and
    flipped; the result's coordinates include the region of interest's offset)."""
    pre = config.get("preprocess", {})
    ed = MaskEditor(config, raw_shape, pre.get("rotate", 0), pre.get("flip", "none"))
    return ed.display_polygons()
