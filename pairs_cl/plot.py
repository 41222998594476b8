"""Pictures of a result: a colour map of one quantity with a quiver of the vectors.

Figures are explicit :class:`matplotlib.figure.Figure` objects: no ``matplotlib.use``,
no pyplot, so an embedding front end (Tk, a notebook) keeps its own backend and state.
:func:`result_figure` draws into a given figure (or a new one), :func:`plot_result`
writes it; :class:`PlotOptions` says what to draw:

* ``quantity``: ``magnitude`` (|V|), ``u``, ``v``, ``vorticity`` (right-handed, Y up:
  positive counter-clockwise as displayed, :mod:`pairs_cl.derived`) or ``flags`` (each
  vector's validation state: valid, substituted, replaced, rejected, masked);
* ``vmin``/``vmax``: the colour limits (default the data's, for vorticity symmetric);
* ``reference``: the length of a reference arrow in the velocity's units (default a round
  value near the largest arrows; 0: none);
* ``axes``: ``auto`` (physical when the result is scaled), ``px`` or ``physical``: a
  scaled result (``x_mm``, ``y_mm``, ``U``, ``V``) is drawn in mm with the physical Y
  (up by default) and the velocities in m/s; a plane calibration's 2-D ``X_mm``, ``Y_mm``
  as a mesh on the target plane;
* ``max_arrows``: at most this many arrows along each axis (the grid is thinned by a
  whole stride), each arrow at most 0.9 of the thinned spacing, so neighbours never touch.

In pixel axes a result of a region of interest keeps its full-frame coordinates, and the
picture shows the whole frame with the measured region in place.

The pieces are public so that a front end that redraws in place (the Tk window's Vis tab,
``pairs_cl.gui_tk.plots``) draws the same picture: :func:`plot_view` (positions,
components, units and labels in the picture's axes), :func:`quantity_of` (values, label and
colour map of a quantity), :func:`colour_limits` / :func:`colour_kwargs`,
:func:`arrow_layout` (thinning and arrow scale), :func:`reference_arrow`,
:func:`flag_states` and :func:`label_flag_colourbar`.  This module imports matplotlib only
to draw (numpy and xarray otherwise).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import xarray as xr

from .errors import ConfigError

__all__ = ["plot_result", "result_figure", "PlotOptions", "QUANTITIES", "AXES", "PlotView",
           "plot_view", "quantity_of", "colour_limits", "colour_kwargs", "arrow_layout",
           "ArrowLayout", "reference_arrow", "flag_states", "label_flag_colourbar",
           "nice_ceil", "STATES", "STATE_COLOURS"]

QUANTITIES = ("magnitude", "u", "v", "vorticity", "flags")
AXES = ("auto", "px", "physical")

# the validation states the 'flags' picture tells apart (pairs_cl.validation's bits)
STATES = ("valid", "substituted", "replaced", "rejected", "masked")
STATE_COLOURS = ("#2a9d8f", "#8ab17d", "#f4a261", "#e63946", "#8d99ae")


@dataclass(frozen=True)
class PlotOptions:
    """What a result picture shows (see the module docstring)."""

    quantity: str = "magnitude"
    vmin: float | None = None
    vmax: float | None = None
    reference: float | None = None
    axes: str = "auto"
    max_arrows: int = 32

    def __post_init__(self):
        if self.quantity not in QUANTITIES:
            raise ConfigError(f"plot quantity must be one of {', '.join(QUANTITIES)}; got "
                              f"{self.quantity!r}")
        if self.axes not in AXES:
            raise ConfigError(f"plot axes must be one of {', '.join(AXES)}; got {self.axes!r}")
        for name in ("vmin", "vmax", "reference"):
            v = getattr(self, name)
            if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float))
                                  or not math.isfinite(v)):
                raise ConfigError(f"plot {name} must be a finite number; got {v!r}")
        if self.vmin is not None and self.vmax is not None and not self.vmin < self.vmax:
            raise ConfigError(f"plot colour limits (--plot-limits) must have vmin < vmax; got "
                              f"{self.vmin:g}, {self.vmax:g}")
        if self.reference is not None and self.reference < 0:
            raise ConfigError(f"plot reference arrow (--plot-reference) must be >= 0 (0: "
                              f"none); got "
                              f"{self.reference:g}")
        if (isinstance(self.max_arrows, bool) or not isinstance(self.max_arrows, int)
                or self.max_arrows < 2):
            raise ConfigError(f"plot max_arrows (--plot-arrows) must be an integer >= 2; got "
                              f"{self.max_arrows!r}")


def frame_size(ds: xr.Dataset) -> tuple[int, int]:
    """(height, width) px of the frame a result belongs to (the whole frame, also for a
    region of interest)."""
    x, y = ds.x.values, ds.y.values
    h = ds.attrs.get("frame_height", ds.attrs.get("image_height", y.max() + 1))
    w = ds.attrs.get("frame_width", ds.attrs.get("image_width", x.max() + 1))
    return int(h), int(w)


@dataclass
class PlotView:
    """Where the vectors are and what they are, in the picture's axes."""

    x: np.ndarray  # (ny, nx) positions
    y: np.ndarray
    u: np.ndarray  # components along the picture's axes
    v: np.ndarray
    length_unit: str
    velocity_unit: str
    xlabel: str
    ylabel: str
    physical: bool
    rectilinear: bool


def plot_view(ds: xr.Dataset, axes: str = "auto") -> PlotView:
    """The vectors of ``ds`` in the picture's axes (``axes``: see :class:`PlotOptions`)."""
    scaled = "U" in ds and "V" in ds and ("x_mm" in ds.coords or "X_mm" in ds.coords)
    if axes == "physical" and not scaled:
        raise ConfigError("plot axes 'physical' need a scaled result (give --scale/--dt or "
                          "--calibration/--dt)")
    physical = scaled and axes != "px"
    if not physical:
        xx, yy = np.meshgrid(ds.x.values, ds.y.values)
        return PlotView(xx, yy, ds.u.values, ds.v.values, "px", "px", "x (px)",
                     "y (px, downwards)", False, True)
    if "x_mm" in ds.coords:
        xx, yy = np.meshgrid(ds.x_mm.values, ds.y_mm.values)
        label = ds.y_mm.attrs.get("long_name", "Y (physical)")
        return PlotView(xx, yy, ds.U.values, ds.V.values, "mm", "m/s", "X (mm)",
                     f"{label} (mm)".replace("physical, ", ""), True, True)
    return PlotView(ds.X_mm.values, ds.Y_mm.values, ds.U.values, ds.V.values, "mm", "m/s",
                 "X on the target plane (mm)", "Y on the target plane (mm)", True, False)


def quantity_of(ds: xr.Dataset, view: PlotView, quantity: str):
    """(values, colour-bar label, colour map) of one of :data:`QUANTITIES` (colour map None
    for 'flags': :func:`colour_kwargs` gives its own)."""
    if quantity == "magnitude":
        return np.hypot(view.u, view.v), f"|V| ({view.velocity_unit})", "viridis"
    if quantity == "v":
        label = "V (m/s, along Y)" if view.physical else "v (px, downwards)"
        return view.v, label, "RdBu_r"
    if quantity == "u":
        return view.u, "U (m/s)" if view.physical else "u (px)", "RdBu_r"
    if quantity == "vorticity":
        from .derived import add_derived

        w = add_derived(ds, ["vorticity"])["vorticity"]
        unit = {"s-1": "1/s", "1": "px/px per frame interval"}.get(w.attrs["units"],
                                                                    w.attrs["units"])
        return w.values, f"vorticity ω_z ({unit}; > 0 counter-clockwise)", "RdBu_r"
    if "flags" not in ds:
        raise ConfigError("plot quantity 'flags' needs a result with flags")
    return flag_states(ds.flags.values), "validation", None


def flag_states(f: np.ndarray) -> np.ndarray:
    """The index into :data:`STATES` of each vector of the flags ``f``."""
    from .validation import FLAG_MASKED, FLAG_REPLACED, FLAG_SUBSTITUTED, rejected

    f = np.asarray(f)
    out = np.zeros(f.shape, np.int8)
    out[(f & FLAG_SUBSTITUTED) > 0] = 1
    out[rejected(f)] = 3
    out[(f & FLAG_REPLACED) > 0] = 2
    out[(f & FLAG_MASKED) > 0] = 4
    return out


def _stride(n: int, max_arrows: int) -> int:
    return max(1, int(math.ceil(n / max_arrows)))


def nice_ceil(value: float) -> float:
    """The smallest of 1, 2, 2.5, 5 times a power of ten that is >= ``value`` (1 for 0 or
    a non-finite value)."""
    if not value > 0 or not math.isfinite(value):
        return 1.0
    e = math.floor(math.log10(value))
    for m in (1.0, 2.0, 2.5, 5.0, 10.0):
        if m * 10**e >= value * (1 - 1e-12):
            return float(m * 10**e)
    return float(10 ** (e + 1))


def _nice(value: float) -> float:
    """A round number (1, 2 or 5 times a power of ten) at most ``value``."""
    if not value > 0 or not math.isfinite(value):
        return 0.0
    e = math.floor(math.log10(value))
    for m in (5, 2, 1):
        if m * 10**e <= value:
            return m * 10**e
    return 10**e


def colour_limits(q: np.ndarray, cmap, options: PlotOptions, *, rounded: bool = False):
    """(vmin, vmax) of the colour map of the values ``q`` (:func:`quantity_of`'s ``cmap``):
    the options' limits where given; else the data's, centred on zero for a diverging map
    ('RdBu_r'); ``rounded``: from 0 (a magnitude) or symmetric, up to a round value
    (:func:`nice_ceil`), so that the next field of a sequence seldom changes them (a front
    end redrawing in place).  (None, None) for the flags."""
    if cmap is None:
        return None, None
    finite = np.asarray(q)[np.isfinite(q)]
    diverging = cmap == "RdBu_r"
    if rounded:
        top = nice_ceil(float(np.max(np.abs(finite))) if finite.size else 0.0)
        lo, hi = (-top, top) if diverging else (0.0, top)
    elif diverging:
        m = float(np.max(np.abs(finite))) if finite.size else 1.0
        lo, hi = -m, m
    else:
        lo, hi = ((float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0))
    lo = lo if options.vmin is None else float(options.vmin)
    hi = hi if options.vmax is None else float(options.vmax)
    if not lo < hi:  # one given limit beyond the data's other one, or a constant field
        lo, hi = (lo, lo + abs(lo) + 1.0) if options.vmax is None else (hi - abs(hi) - 1.0,
                                                                        hi)
    return lo, hi


def colour_kwargs(q: np.ndarray, cmap, options: PlotOptions, *, rounded: bool = False):
    """The ``imshow`` / ``pcolormesh`` keywords of the colour map: ``cmap`` with its limits
    (:func:`colour_limits`), or for the flags one colour per state of :data:`STATES`."""
    import matplotlib.colors as mcolors

    if cmap is None:  # flags: one colour per state
        return dict(cmap=mcolors.ListedColormap(STATE_COLOURS),
                    norm=mcolors.BoundaryNorm(np.arange(len(STATES) + 1) - 0.5, len(STATES)))
    vmin, vmax = colour_limits(q, cmap, options, rounded=rounded)
    return dict(cmap=cmap, vmin=vmin, vmax=vmax)


def label_flag_colourbar(cb) -> None:
    """The state names on the flags picture's colour bar."""
    cb.set_ticks(range(len(STATES)))
    cb.set_ticklabels(STATES)


def _draw_field(fig, ax, view: PlotView, q, label: str, cmap, options: PlotOptions):
    kw = colour_kwargs(q, cmap, options)
    if view.rectilinear:
        xs, ys = view.x[0], view.y[:, 0]
        dx = xs[1] - xs[0] if xs.size > 1 else 1.0
        dy = ys[1] - ys[0] if ys.size > 1 else 1.0
        # extent (left, right, bottom, top): row 0 at the top; a Y-up physical axis has
        # ys decreasing, so the axis grows upwards; px y grows downwards
        im = ax.imshow(q, origin="upper", interpolation="nearest", aspect="equal",
                       extent=(xs[0] - dx / 2, xs[-1] + dx / 2, ys[-1] + dy / 2,
                               ys[0] - dy / 2), **kw)
    else:
        im = ax.pcolormesh(view.x, view.y, q, shading="nearest", **kw)
        ax.set_aspect("equal")
    cb = fig.colorbar(im, ax=ax, label=label, shrink=0.8)
    if cmap is None:
        label_flag_colourbar(cb)


@dataclass(frozen=True)
class ArrowLayout:
    """The arrows of a picture: every ``sy``-th row and ``sx``-th column of the grid, drawn
    with quiver's ``scale`` (vector units per axes unit, ``scale_units='xy'``); ``longest``
    is the 95th percentile of the thinned |V| (what the reference arrow is rounded from)."""

    sy: int
    sx: int
    scale: float
    longest: float
    spacing: float  # of the thinned arrows, in axes units


def arrow_layout(x: np.ndarray, y: np.ndarray, u: np.ndarray, v: np.ndarray,
                 max_arrows: int) -> ArrowLayout:
    """Thin the (ny, nx) grid ``x``, ``y`` to at most ``max_arrows`` along each axis (a
    whole stride) and scale the arrows so that the 95th percentile of |V| is 0.9 of the
    thinned spacing: neighbours never touch."""
    ny, nx = np.shape(u)
    sy, sx = _stride(ny, max_arrows), _stride(nx, max_arrows)
    x, y = x[::sy, ::sx], y[::sy, ::sx]
    u, v = np.asarray(u)[::sy, ::sx], np.asarray(v)[::sy, ::sx]
    # the thinned spacing in data units (the smaller of the two axes)
    gaps = []
    if x.shape[1] > 1:
        gaps.append(np.nanmedian(np.hypot(np.diff(x, axis=1), np.diff(y, axis=1))))
    if x.shape[0] > 1:
        gaps.append(np.nanmedian(np.hypot(np.diff(x, axis=0), np.diff(y, axis=0))))
    spacing = float(min(gaps)) if gaps else 1.0
    mag = np.hypot(u, v)
    longest = float(np.nanpercentile(mag, 95)) if np.isfinite(mag).any() else 0.0
    if not longest > 0:
        longest = 1.0
    # quiver's scale: data units of the vector per data unit of the axes; the 95th
    # percentile arrow is 0.9 of the spacing (so neighbours never touch)
    return ArrowLayout(sy, sx, longest / (0.9 * spacing), longest, spacing)


def reference_arrow(layout: ArrowLayout, options: PlotOptions) -> float:
    """The reference arrow's length in the velocity's units: the options' (0: none), else
    a round 1-2-5 value at most the longest arrows."""
    return _nice(layout.longest) if options.reference is None else float(options.reference)


def _draw_arrows(ax, view: PlotView, options: PlotOptions):
    lay = arrow_layout(view.x, view.y, view.u, view.v, options.max_arrows)
    sy, sx = lay.sy, lay.sx
    x, y = view.x[::sy, ::sx], view.y[::sy, ::sx]
    u, v = view.u[::sy, ::sx], view.v[::sy, ::sx]
    q = ax.quiver(x, y, u, v, color="white", edgecolor="black", linewidth=0.3,
                  angles="xy", scale_units="xy", scale=lay.scale, width=0.003)
    ref = reference_arrow(lay, options)
    if ref > 0:
        ax.quiverkey(q, 0.88, 1.02, ref, f"{ref:g} {view.velocity_unit}", labelpos="W",
                     coordinates="axes", color="black", fontproperties={"size": 8})


def result_figure(ds: xr.Dataset, *, title: str | None = None,
                  options: PlotOptions | None = None, figure=None,
                  **option_values):
    """A figure of one quantity (colour) with the vectors (arrows), drawn into ``figure``
    when given (a front end's canvas), else into a new Figure.  ``options`` (or their
    fields as keywords: ``quantity='vorticity'``, ``vmin=...``) say what to draw."""
    if options is None:
        options = PlotOptions(**option_values)
    elif option_values:
        raise TypeError("give options or their fields as keywords, not both")
    from matplotlib.figure import Figure

    view = plot_view(ds, options.axes)
    h, w = frame_size(ds)
    fig = figure if figure is not None else Figure(figsize=(7, 7 * h / w + 0.6), dpi=110)
    ax = fig.subplots()
    q, label, cmap = quantity_of(ds, view, options.quantity)
    _draw_field(fig, ax, view, q, label, cmap, options)
    _draw_arrows(ax, view, options)
    if not view.physical:  # the whole frame, also for a region of interest
        ax.set_xlim(-0.5, w - 0.5)
        ax.set_ylim(h - 0.5, -0.5)
    ax.set_xlabel(view.xlabel)
    ax.set_ylabel(view.ylabel)
    ax.set_title(title or "pairs-cl displacement", fontsize=10, loc="left")
    fig.tight_layout()
    return fig


def plot_result(ds: xr.Dataset, path, *, title: str | None = None,
                options: PlotOptions | None = None, **option_values) -> Path:
    """Write a picture of :func:`result_figure` (its format from the suffix); returns the
    path."""
    path = Path(path)
    result_figure(ds, title=title, options=options, **option_values).savefig(path)
    return path
