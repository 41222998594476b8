"""What the Vis tab draws, from a result dataset: the quantities with their units, the
flags, the probe's readout.  Plain numpy; nothing here imports tkinter or matplotlib.

Physical units when the process's output has a scale (px/mm) and a time between frames
(s): x, y in mm, u, v in m/s, vorticity in 1/s; otherwise x, y in px, u, v in px (the
displacement from frame A to frame B) and vorticity in 1/Δt (per time between frames).
A stereo result (it has ``w``) is in mm on the measurement plane already: x, y in mm,
u, v, w in mm, or m/s with a time between frames.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pairs_cl.validation import (
    FLAG_MASKED,
    FLAG_MEDIAN,
    FLAG_NO_PEAK,
    FLAG_PEAK_HEIGHT,
    FLAG_PEAK_RATIO,
    FLAG_REPLACED,
)

__all__ = ["QUANTITIES", "Field", "field_of", "probe_text"]

QUANTITIES = ("vectors", "|V|", "u", "v", "w", "vorticity")

_REJECTED = int(FLAG_NO_PEAK | FLAG_MEDIAN | FLAG_PEAK_RATIO | FLAG_PEAK_HEIGHT)


@dataclass
class Field:
    """A result ready to draw: grid, components and units."""

    x: np.ndarray  # 1-D, in length units
    y: np.ndarray
    u: np.ndarray  # 2-D (y, x), in velocity units
    v: np.ndarray
    flags: np.ndarray
    length_unit: str
    velocity_unit: str
    scale: float  # px per length unit (1 for px)
    w: np.ndarray | None = None  # the out-of-plane component of a stereo result
    y_up: bool = False  # y points up (a stereo result's plane), not down the image rows

    @property
    def quantities(self) -> tuple[str, ...]:
        """The :data:`QUANTITIES` this field has (``w`` only for a stereo result)."""
        return tuple(q for q in QUANTITIES if q != "w" or self.w is not None)

    def quantity(self, name: str) -> tuple[np.ndarray, str]:
        """(values, unit) of one of :data:`QUANTITIES` (not 'vectors')."""
        if name == "|V|":
            return np.hypot(self.u, self.v), self.velocity_unit
        if name == "u":
            return self.u, self.velocity_unit
        if name == "v":
            return self.v, self.velocity_unit
        if name == "w" and self.w is not None:
            return self.w, self.velocity_unit
        if name == "vorticity":
            return self.vorticity(), ("1/s" if self.velocity_unit == "m/s" else "1/Δt")
        raise ValueError(f"quantity must be one of {', '.join(QUANTITIES[1:])}; got {name!r}")

    def vorticity(self) -> np.ndarray:
        """dv/dx - du/dy by central differences (one-sided at the edges), per time unit."""
        if self.u.shape[0] < 2 or self.u.shape[1] < 2:
            return np.zeros_like(self.u)
        k = 1e-3 if self.velocity_unit == "m/s" else 1.0  # m/s over mm -> 1/s
        dv_dx = np.gradient(self.v, self.x, axis=1)
        du_dy = np.gradient(self.u, self.y, axis=0)
        return (dv_dx - du_dy) / k

    @property
    def rejected(self) -> np.ndarray:
        """Rejected (or without a peak) and left so: not replaced."""
        return ((self.flags & _REJECTED) != 0) & ~self.replaced & ~self.masked

    @property
    def replaced(self) -> np.ndarray:
        return (self.flags & int(FLAG_REPLACED)) != 0

    @property
    def masked(self) -> np.ndarray:
        return (self.flags & int(FLAG_MASKED)) != 0

    def invalid_share(self) -> float:
        return float(np.mean(self.rejected | self.replaced)) if self.flags.size else 0.0

    def extent(self) -> tuple[float, float, float, float]:
        """imshow extent (left, right, bottom, top) of the grid cells, y downwards."""
        def edges(c):
            if c.size == 1:
                return c[0] - 0.5, c[0] + 0.5
            d = (c[-1] - c[0]) / (c.size - 1)
            return c[0] - d / 2, c[-1] + d / 2

        x0, x1 = edges(self.x)
        y0, y1 = edges(self.y)
        return x0, x1, y1, y0


def field_of(ds, *, px_per_mm: float | None = None, dt_s: float | None = None) -> Field:
    """The :class:`Field` of a result dataset (coords ``x``, ``y`` in px; ``u``, ``v`` px)."""
    x = np.asarray(ds["x"].values, np.float64)
    y = np.asarray(ds["y"].values, np.float64)
    u = np.asarray(ds["u"].values, np.float64)
    v = np.asarray(ds["v"].values, np.float64)
    flags = (np.asarray(ds["flags"].values).astype(np.int64) if "flags" in ds
             else np.zeros(u.shape, np.int64))
    if "w" in ds:  # stereo: mm on the measurement plane
        w = np.asarray(ds["w"].values, np.float64)
        if dt_s:
            k = 1.0 / dt_s / 1000.0
            return Field(x, y, u * k, v * k, flags, "mm", "m/s", 1.0, w * k, True)
        return Field(x, y, u, v, flags, "mm", "mm", 1.0, w, True)
    if px_per_mm and dt_s:
        # px / (px/mm) = mm; mm / s / 1000 = m/s
        k = 1.0 / px_per_mm
        return Field(x * k, y * k, u * k / dt_s / 1000.0, v * k / dt_s / 1000.0, flags,
                     "mm", "m/s", px_per_mm)
    if px_per_mm:
        k = 1.0 / px_per_mm
        return Field(x * k, y * k, u * k, v * k, flags, "mm", "mm", px_per_mm)
    return Field(x, y, u, v, flags, "px", "px", 1.0)


def probe_text(f: Field, xq: float | None, yq: float | None) -> str:
    """The values of the vector nearest to (xq, yq) (length units), as one line."""
    if xq is None or yq is None or not f.x.size or not f.y.size:
        return ""
    j = int(np.argmin(np.abs(f.x - xq)))
    i = int(np.argmin(np.abs(f.y - yq)))
    lu, vu = f.length_unit, f.velocity_unit
    flag = int(f.flags[i, j])
    state = ("masked" if flag & FLAG_MASKED else "replaced" if flag & FLAG_REPLACED
             else "no peak" if flag & FLAG_NO_PEAK else "rejected" if flag & _REJECTED
             else "valid")
    return (f"x {f.x[j]:.4g} {lu}, y {f.y[i]:.4g} {lu}: u {f.u[i, j]:.4g} {vu}, "
            f"v {f.v[i, j]:.4g} {vu}, "
            + (f"w {f.w[i, j]:.4g} {vu}, " if f.w is not None else "")
            + f"|V| {np.hypot(f.u[i, j], f.v[i, j]):.4g} {vu} ({state})")
