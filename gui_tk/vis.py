"""What the Vis tab draws, from a result dataset: the quantities with their units, the
flags, the probe's readout.  Numpy and the package's plotting helpers
(:mod:`pairs_cl.plot`, which imports matplotlib only to draw); nothing here imports
tkinter or matplotlib.

The same view as ``pairs-cl piv --plot`` (:func:`pairs_cl.plot.plot_view`,
:func:`pairs_cl.plot.quantity_of`): a result that carries physical units (``x_mm``,
``y_mm``, ``U``, ``V`` of :func:`pairs_cl.units.apply_scaling`) is shown in mm and m/s with
the physical Y (up by default); a process whose Output tab has a scale (px/mm) and a time
between frames (s) gets that scaling applied here the same way (as its data exports do);
otherwise x, y and u, v are in px (the displacement from frame A to frame B, y downwards)
and vorticity per time between frames.  Vorticity is the package's (right-handed, Y up:
> 0 counter-clockwise as displayed).  A scale without a time between frames gives x, y, u,
v in mm (y downwards).  A stereo result (it has ``w``) is in mm on the measurement plane
already: x, y in mm, u, v, w in mm, or m/s with a time between frames.  A plane
calibration's result (a single camera's CalVi scaling: 2-D ``X_mm``, ``Y_mm``, a curved
grid on the target plane) is drawn on that grid (``Field.mesh``: pcolormesh and arrows at
the vectors' physical positions, no frame under it: the frame is in px); one with
non-finite positions (vectors off the plane) falls back to px.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pairs_cl.validation import FLAG_MASKED, FLAG_NO_PEAK, FLAG_REPLACED, rejected

__all__ = ["QUANTITIES", "Field", "field_of", "probe_text", "scaled"]

QUANTITIES = ("vectors", "|V|", "u", "v", "w", "vorticity", "flags")
#: the Vis tab's names -> pairs_cl.plot's quantities
_PACKAGE = {"|V|": "magnitude", "u": "u", "v": "v", "vorticity": "vorticity",
            "flags": "flags"}


def scaled(ds, px_per_mm: float | None, dt_s: float | None):
    """``ds`` with the Output tab's scale and time between frames applied
    (:func:`pairs_cl.units.apply_scaling`: x_mm, y_mm, U, V beside the pixel values, Y up),
    when both are set and the result carries no physical units of its own."""
    if px_per_mm is None or dt_s is None or "U" in ds:
        return ds
    from pairs_cl.units import Scaling, apply_scaling

    return apply_scaling(ds, Scaling((float(px_per_mm), float(px_per_mm)), float(dt_s)))


@dataclass
class Field:
    """A result ready to draw: grid, components and units, in the picture's axes."""

    x: np.ndarray  # 1-D, in length units
    y: np.ndarray
    u: np.ndarray  # 2-D (y, x), in velocity units along the picture's axes
    v: np.ndarray
    flags: np.ndarray
    length_unit: str
    velocity_unit: str
    #: frame px -> the picture's axes: X = ax * x + bx, Y = ay * y + by
    affine: tuple = (1.0, 0.0, 1.0, 0.0)
    w: np.ndarray | None = None  # the out-of-plane component of a stereo result
    y_up: bool = False  # the picture's y axis points up (physical Y, a stereo plane)
    ds: object = None  # the dataset the package's quantities are computed from
    view: object = None  # its pairs_cl.plot.PlotView (None: a stereo result)
    #: a plane calibration's curved grid: (X, Y), 2-D (y, x), in length units; x and y
    #: above are then its first row and column (for the labels and the scale text)
    mesh: tuple | None = None

    def grid(self) -> tuple[np.ndarray, np.ndarray]:
        """The 2-D positions (X, Y) of the vectors in the picture's axes."""
        if self.mesh is not None:
            return self.mesh
        return tuple(np.meshgrid(self.x, self.y))

    @property
    def quantities(self) -> tuple[str, ...]:
        """The :data:`QUANTITIES` this field has (``w`` only for a stereo result)."""
        return tuple(q for q in QUANTITIES if (q != "w" or self.w is not None)
                     and (q != "flags" or self.ds is None or "flags" in self.ds))

    def to_axes(self, x, y):
        """Frame pixel positions in the picture's axes."""
        ax, bx, ay, by = self.affine
        return np.multiply(ax, x) + bx, np.multiply(ay, y) + by

    def quantity(self, name: str) -> tuple[np.ndarray, str]:
        """(values, unit) of one of :data:`QUANTITIES` (not 'vectors')."""
        values = self.coloured(name)[0]
        if name == "vorticity":
            return values, "1/s" if self.velocity_unit == "m/s" else "1/Δt"
        return values, "" if name == "flags" else self.velocity_unit

    def coloured(self, name: str):
        """(values, colour-bar label, colour map) of one of :data:`QUANTITIES` (not
        'vectors'): :func:`pairs_cl.plot.quantity_of`'s, or the stereo result's own."""
        if name not in QUANTITIES[1:] or (name == "w" and self.w is None):
            raise ValueError(f"quantity must be one of {', '.join(self.quantities[1:])}; "
                             f"got {name!r}")
        if self.view is not None and name in _PACKAGE:
            from pairs_cl.plot import quantity_of

            return quantity_of(self.ds, self.view, _PACKAGE[name])
        vu = self.velocity_unit
        if name == "|V|":
            return np.hypot(self.u, self.v), f"|V| ({vu})", "viridis"
        if name in ("u", "v", "w"):
            return getattr(self, name), f"{name} ({vu})", "RdBu_r"
        if name == "flags":
            from pairs_cl.plot import flag_states

            return flag_states(self.flags), "validation", None
        return self.vorticity(), (f"vorticity ω_z ({'1/s' if vu == 'm/s' else '1/Δt'}; "
                                  "> 0 counter-clockwise)"), "RdBu_r"

    def vorticity(self) -> np.ndarray:
        """ω_z, right-handed with the picture's y up (> 0 counter-clockwise as displayed):
        the package's (:mod:`pairs_cl.derived`)."""
        if self.view is not None:
            return self.coloured("vorticity")[0]
        from pairs_cl.derived import velocity_gradient, vorticity

        if self.u.shape[0] < 2 or self.u.shape[1] < 2:
            return np.zeros_like(self.u)
        k = 1e-3 if self.velocity_unit == "m/s" else 1.0  # mm -> m for 1/s
        sign = 1.0 if self.y_up else -1.0  # into the Y-up frame
        return vorticity(velocity_gradient(self.x * k, sign * self.y * k, self.u,
                                           sign * self.v))

    @property
    def rejected(self) -> np.ndarray:
        """Rejected (without a peak, a failed test, without signal:
        :func:`pairs_cl.validation.rejected`) and left so: not replaced."""
        return rejected(self.flags) & ~self.replaced & ~self.masked

    @property
    def replaced(self) -> np.ndarray:
        return (self.flags & int(FLAG_REPLACED)) != 0

    @property
    def masked(self) -> np.ndarray:
        return (self.flags & int(FLAG_MASKED)) != 0

    def invalid_share(self) -> float:
        return float(np.mean(self.rejected | self.replaced)) if self.flags.size else 0.0

    def extent(self) -> tuple[float, float, float, float]:
        """imshow extent (left, right, bottom, top) of the grid cells, row 0 at the top
        (a curved grid: its bounding box, half a cell around)."""
        if self.mesh is not None:
            X, Y = self.mesh
            ny, nx = X.shape
            dx = (np.nanmax(X) - np.nanmin(X)) / max(nx - 1, 1) / 2 if nx > 1 else 0.5
            dy = (np.nanmax(Y) - np.nanmin(Y)) / max(ny - 1, 1) / 2 if ny > 1 else 0.5
            return (float(np.nanmin(X) - dx), float(np.nanmax(X) + dx),
                    float(np.nanmax(Y) + dy), float(np.nanmin(Y) - dy))

        def edges(c):
            if c.size == 1:
                return c[0] - 0.5, c[0] + 0.5
            d = (c[-1] - c[0]) / (c.size - 1)
            return c[0] - d / 2, c[-1] + d / 2

        x0, x1 = edges(self.x)
        y0, y1 = edges(self.y)
        return x0, x1, y1, y0


def field_of(ds, *, px_per_mm: float | None = None, dt_s: float | None = None,
             axes: str = "auto") -> Field:
    """The :class:`Field` of a result dataset (coords ``x``, ``y`` in px; ``u``, ``v`` px;
    physical units as the module docstring says; ``axes`` as
    :class:`pairs_cl.plot.PlotOptions`' ('px': pixels even for a scaled result))."""
    flags = (np.asarray(ds["flags"].values).astype(np.int64) if "flags" in ds
             else np.zeros(ds["u"].shape, np.int64))
    if "w" in ds:  # stereo: mm on the measurement plane
        x = np.asarray(ds["x"].values, np.float64)
        y = np.asarray(ds["y"].values, np.float64)
        u, v, w = (np.asarray(ds[c].values, np.float64) for c in ("u", "v", "w"))
        k, unit = (1.0 / dt_s / 1000.0, "m/s") if dt_s else (1.0, "mm")
        return Field(x, y, u * k, v * k, flags, "mm", unit, w=w * k, y_up=True)
    if px_per_mm and not dt_s and "U" not in ds:  # a scale alone: mm, y downwards
        k = 1.0 / float(px_per_mm)
        x = np.asarray(ds["x"].values, np.float64)
        y = np.asarray(ds["y"].values, np.float64)
        return Field(x * k, y * k, np.asarray(ds["u"].values, np.float64) * k,
                     np.asarray(ds["v"].values, np.float64) * k, flags, "mm", "mm",
                     (k, 0.0, k, 0.0))
    from pairs_cl.plot import plot_view

    ds = scaled(ds, px_per_mm, dt_s)
    view = plot_view(ds, axes)
    if not view.rectilinear:  # a plane calibration's curved grid on the target plane
        X = np.asarray(view.x, np.float64)
        Y = np.asarray(view.y, np.float64)
        if np.isfinite(X).all() and np.isfinite(Y).all():
            return Field(X[0], Y[:, 0], np.asarray(view.u, np.float64),
                         np.asarray(view.v, np.float64), flags, view.length_unit,
                         view.velocity_unit, y_up=bool(Y.shape[0] > 1 and
                                                       np.mean(Y[-1] - Y[0]) < 0),
                         ds=ds, view=view, mesh=(X, Y))
        view = plot_view(ds, "px")  # positions off the plane: the pixel grid
    affine = (1.0, 0.0, 1.0, 0.0)
    if view.physical:
        affine = _affine(ds)
    x = np.asarray(view.x[0], np.float64)
    y = np.asarray(view.y[:, 0], np.float64)
    return Field(x, y, np.asarray(view.u, np.float64), np.asarray(view.v, np.float64), flags,
                 view.length_unit, view.velocity_unit, affine,
                 y_up=bool(view.physical and y.size > 1 and y[-1] < y[0]), ds=ds, view=view)


def _affine(ds) -> tuple:
    """(ax, bx, ay, by) of x_mm = ax * x + bx, y_mm = ay * y + by (a scaling is affine)."""
    def fit(px, mm):
        px, mm = np.asarray(px, np.float64), np.asarray(mm, np.float64)
        if px.size < 2:
            return 1.0, float(mm[0] - px[0]) if px.size else 0.0
        a = (mm[-1] - mm[0]) / (px[-1] - px[0])
        return float(a), float(mm[0] - a * px[0])

    ax, bx = fit(ds["x"].values, ds["x_mm"].values)
    ay, by = fit(ds["y"].values, ds["y_mm"].values)
    return ax, bx, ay, by


def probe_text(f: Field, xq: float | None, yq: float | None) -> str:
    """The values of the vector nearest to (xq, yq) (length units), as one line."""
    if xq is None or yq is None or not f.x.size or not f.y.size:
        return ""
    if f.mesh is not None:  # the nearest vector on the curved grid
        X, Y = f.mesh
        i, j = np.unravel_index(int(np.nanargmin(np.hypot(X - xq, Y - yq))), X.shape)
        xs, ys = X[i, j], Y[i, j]
    else:
        j = int(np.argmin(np.abs(f.x - xq)))
        i = int(np.argmin(np.abs(f.y - yq)))
        xs, ys = f.x[j], f.y[i]
    lu, vu = f.length_unit, f.velocity_unit
    flag = int(f.flags[i, j])
    state = ("masked" if flag & FLAG_MASKED else "replaced" if flag & FLAG_REPLACED
             else "no peak" if flag & FLAG_NO_PEAK else "rejected" if rejected(flag)
             else "valid")
    return (f"x {xs:.4g} {lu}, y {ys:.4g} {lu}: u {f.u[i, j]:.4g} {vu}, "
            f"v {f.v[i, j]:.4g} {vu}, "
            + (f"w {f.w[i, j]:.4g} {vu}, " if f.w is not None else "")
            + f"|V| {np.hypot(f.u[i, j], f.v[i, j]):.4g} {vu} ({state})")
