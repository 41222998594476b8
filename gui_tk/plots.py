"""Matplotlib figures embedded in Tk (``FigureCanvasTkAgg`` on explicit ``Figure`` objects,
never pyplot's global state): the frame preview, the Vis plot, the MTF plot.

The Vis plot draws what ``pairs-cl piv --plot`` draws, with the package's helpers
(:mod:`pairs_cl.plot`: the quantity, its colour map and limits, the thinned arrows and
their scale, the reference arrow, the flags' states, the physical axes), but keeps its
artists and updates them in place for live redraws.
"""

from __future__ import annotations

import numpy as np
from matplotlib.backends.backend_tkagg import FigureCanvasTkAgg
from matplotlib.figure import Figure

from pairs_cl.plot import (
    PlotOptions,
    arrow_layout,
    colour_kwargs,
    colour_limits,
    label_flag_colourbar,
    reference_arrow,
)

from .vis import Field

__all__ = ["ImagePreview", "VisPlot", "MTFPlot"]


def _nice_floor(x: float, steps=(10.0, 5.0, 2.5, 2.0, 1.0)) -> float:
    """The largest of ``steps`` x 10^k (default 1, 2, 2.5, 5) that is <= x (1 for 0 or
    non-finite)."""
    if not np.isfinite(x) or x <= 0:
        return 1.0
    k = np.floor(np.log10(x))
    for m in steps:
        if m * 10 ** k <= x * (1 + 1e-12):
            return float(m * 10 ** k)
    return float(10 ** k)


class _Embedded:
    def __init__(self, parent, size=(5, 4), layout="constrained"):
        # the Vis plot has a fixed layout: a constrained layout is solved again at every
        # draw, which costs most of a redraw when the cores are busy with a job
        self.fig = Figure(figsize=size, dpi=90, layout=layout)
        self.canvas = FigureCanvasTkAgg(self.fig, master=parent)
        self.widget = self.canvas.get_tk_widget()
        self.widget.configure(width=size[0] * 90, height=size[1] * 90)

    def draw(self):
        self.canvas.draw_idle()

    def export_png(self, path, dpi: int = 150) -> None:
        self.fig.savefig(path, dpi=dpi)


class ImagePreview(_Embedded):
    """A grey frame with a contrast control (the upper limit as a percentile)."""

    def __init__(self, parent, size=(4.5, 3.6)):
        super().__init__(parent, size)
        self.ax = self.fig.add_subplot()
        self.ax.set_axis_off()
        self._im = None
        self.image = None
        self.roi_patch = None

    def show(self, image: np.ndarray | None, *, contrast: float = 99.5, title: str = ""):
        self.image = image
        self.ax.clear()
        self._im = None
        self.roi_patch = None
        self._shapes = []
        if image is None:
            self.ax.text(0.5, 0.5, title or "no image", ha="center", va="center",
                         transform=self.ax.transAxes)
            self.ax.set_axis_off()
        else:
            lo = float(np.percentile(image, 0.5))
            hi = float(np.percentile(image, contrast))
            self._im = self.ax.imshow(image, cmap="gray", vmin=lo, vmax=max(hi, lo + 1e-6),
                                      interpolation="nearest")
            self.ax.set_title(title, fontsize=9)
            self.ax.set_xlabel("x (px)", fontsize=8)
            self.ax.set_ylabel("y (px)", fontsize=8)
            self.ax.tick_params(labelsize=7)
        self.draw()

    def set_contrast(self, contrast: float) -> None:
        if self._im is not None and self.image is not None:
            lo = float(np.percentile(self.image, 0.5))
            self._im.set_clim(lo, max(float(np.percentile(self.image, contrast)), lo + 1e-6))
            self.draw()

    def show_shapes(self, polygons=(), ruler=(), pending=()) -> None:
        """The mask polygons (red, hatched), the ruler's points and line (yellow) and a
        polygon being drawn, over the frame (display coordinates)."""
        from matplotlib.patches import Polygon

        for a in getattr(self, "_shapes", []):
            a.remove()
        self._shapes = []
        if self._im is None:
            return
        for poly in polygons:
            self._shapes.append(self.ax.add_patch(Polygon(
                poly, closed=True, fc=(1, 0, 0, 0.25), ec="red", lw=1.2, hatch="//")))
        if ruler:
            xs, ys = zip(*ruler, strict=True)
            (line,) = self.ax.plot(xs, ys, "-o", color="yellow", ms=4, lw=1.5)
            self._shapes.append(line)
        if pending:
            xs, ys = zip(*pending, strict=True)
            (line,) = self.ax.plot(xs, ys, "--o", color="red", ms=3, lw=1)
            self._shapes.append(line)
        self.draw()

    def show_roi(self, roi) -> None:
        from matplotlib.patches import Rectangle

        if self.roi_patch is not None:
            self.roi_patch.remove()
            self.roi_patch = None
        if roi is not None and self._im is not None:
            y0, x0, h, w = roi
            self.roi_patch = self.ax.add_patch(Rectangle((x0 - 0.5, y0 - 0.5), w, h, fill=False,
                                                         ec="yellow", lw=1.5))
        self.draw()


class VisPlot(_Embedded):
    """Vectors over the image, or a colour map of a quantity with its colour bar; flags
    marked.  When only the values change (the next pair, a live result), the data artists
    are updated in place and blitted over a saved background (axes, ticks, colour bar):
    the axes' text, which is most of a full draw, is not drawn again."""

    def __init__(self, parent, size=(7.0, 4.8)):
        super().__init__(parent, size, layout=None)
        from mpl_toolkits.axes_grid1 import make_axes_locatable

        self.fig.subplots_adjust(left=0.06, right=0.94, bottom=0.09, top=0.93)
        self.ax = self.fig.add_subplot()
        # the colour bar's own axes, kept beside the (equal-aspect) plot and reused
        self.cax = make_axes_locatable(self.ax).append_axes("right", size="3%", pad=0.08)
        self.cax.set_visible(False)
        self.cbar = None
        self._key = None
        self._quiver = None
        self._map = None
        self._bg = None
        self._marks = []
        self._qkey = None
        self._scale = 1.0
        self._grey = (0.0, 1.0)
        self._shown_cache = None
        self._background = None
        self._layout = None
        self._cmap = None
        self.options = PlotOptions(max_arrows=self.ARROWS_PER_AXIS)
        self.blits = 0  # redraws by blitting (for the tests and the benchmark)
        self.rebuilds = 0  # full redraws
        self.title = ""
        self.outlines: tuple = ()
        self._outline_patches: list = []
        self.field: Field | None = None
        self.canvas.mpl_connect("draw_event", self._on_draw)
        self.ax.text(0.5, 0.5, "no result yet: run a process (F5)", ha="center",
                     va="center", transform=self.ax.transAxes)
        self.ax.set_axis_off()

    def clear(self, text: str = "") -> None:
        self.ax.clear()
        self.cax.clear()
        self.cax.set_visible(False)
        self.cbar = None
        self._key = self._quiver = self._map = self._bg = self._qkey = None
        self._outline_patches = []
        self._background = None
        self._marks = []
        if text:
            self.ax.text(0.5, 0.5, text, ha="center", va="center", transform=self.ax.transAxes)
            self.ax.set_axis_off()
        self.draw()

    def show(self, f: Field, quantity: str = "vectors", *, image: np.ndarray | None = None,
             flags: bool = True, title: str = "", outlines=(),
             options: PlotOptions | None = None) -> None:
        """``outlines``: the mask polygons (result coordinates, px) drawn in red;
        ``options``: the colour limits and the reference arrow (its quantity and axes are
        ``quantity`` and ``f``'s)."""
        self.field = f
        self.options = options or PlotOptions(max_arrows=self.ARROWS_PER_AXIS)
        if f.mesh is not None:  # a curved grid in mm: the frame (px) and masks don't fit
            image, outlines = None, ()
        self.outlines = tuple(tuple(map(tuple, p)) for p in outlines)
        key = (quantity, f.u.shape, image is not None, flags, f.length_unit, f.y_up,
               f.affine, self.outlines, self.options,
               None if f.mesh is None else tuple(float(np.sum(m)) for m in f.mesh))
        if key == self._key and self._background is not None and \
                self._update(f, quantity, image, flags):
            self.title = title  # shown by the window beside the plot; in the PNG export
            self._blit()
            return
        self.rebuilds += 1
        self._rebuild(f, quantity, image, flags)
        self._key = key
        self.title = title
        self._background = None
        self.draw()

    def _animated(self) -> list:
        arts = [a for a in (self._bg, self._map) if a is not None]
        arts += self._outline_patches
        return arts + [a for a in (self._quiver,) if a is not None] + self._marks

    def _on_draw(self, _event) -> None:
        """After a full draw (which leaves the animated artists out): keep the background,
        then draw the data on it."""
        if self._key is None:
            return
        self._background = self.canvas.copy_from_bbox(self.fig.bbox)
        for a in self._animated():
            self.ax.draw_artist(a)

    def _blit(self) -> None:
        self.canvas.restore_region(self._background)
        for a in self._animated():
            self.ax.draw_artist(a)
        self.canvas.blit(self.ax.bbox)  # only the axes: the data artists lie inside
        self.blits += 1

    @staticmethod
    def _fits(new, old) -> bool:
        """The drawn colour bar can stay: its (rounded) limits are the new ones."""
        return tuple(map(float, new)) == tuple(map(float, old))

    def _bg_extent(self, image, f: Field):
        """The frame's extent (left, right, bottom, top) in the picture's axes."""
        h, w = image.shape
        (x0, x1), (y1, y0) = f.to_axes([-0.5, w - 0.5], [h - 0.5, -0.5])
        return (float(x0), float(x1), float(y1), float(y0))

    def _rebuild(self, f: Field, quantity, image, flags):
        self.ax.clear()
        self.ax.set_axis_on()
        self.cax.clear()
        self.cax.set_visible(True)
        self.cbar = None
        self._quiver = self._map = self._bg = self._qkey = None
        if image is not None:
            lo, hi = np.percentile(image[::4, ::4], (0.5, 99.5))
            self._grey = (float(lo), float(max(hi, lo + 1e-6)))
            self._bg = self.ax.imshow(self._shown(image), extent=self._bg_extent(image, f),
                                      interpolation="none", animated=True)
        opts = self.options
        if quantity == "vectors":
            # matplotlib's quiver (arrows with heads) on the package's thinned grid and
            # scale (pairs_cl.plot.arrow_layout: the 95th percentile arrow 0.9 of the
            # thinned spacing), in data units whatever the y axis' direction
            X, Y = f.grid()
            self._layout = lay = arrow_layout(X, Y, f.u, f.v, opts.max_arrows)
            self._scale = 1.0 / lay.scale
            X, Y, u, v = self._arrows(f)
            on_frame = image is not None  # bright on the dark frame, dark on white
            # the shaft a tenth of the spacing of the arrows shown (as a fraction of the
            # axes' width), the head three shafts wide and long
            span = abs(float(f.x[-1] - f.x[0])) + 1.0 if f.x.size > 1 else 1.0
            width = float(np.clip(0.1 * lay.spacing / span, 0.0012, 0.006))
            self._quiver = self.ax.quiver(
                X, Y, u, v, angles="xy", scale_units="xy", scale=lay.scale,
                color="#00e5ff" if on_frame else "#0b5394", width=width, headwidth=3.0,
                headlength=3.0, headaxislength=2.7, minlength=0.5, pivot="tail",
                animated=True)
            ref = self.reference(f)
            if ref > 0:
                self._qkey = self.ax.quiverkey(
                    self._quiver, 0.80, 1.035, ref, f"{ref:g} {f.velocity_unit}",
                    labelpos="E", coordinates="axes", color=self._quiver.get_facecolor()[0],
                    fontproperties={"size": 8})
            self.cax.set_visible(False)
        else:
            values, label, cmap = f.coloured(quantity)
            self._cmap = cmap
            if f.mesh is not None:  # the curved grid: a cell around each vector
                self._map = self.ax.pcolormesh(
                    *f.mesh, values, shading="nearest", animated=True,
                    **colour_kwargs(values, cmap, opts, rounded=True))
            else:
                self._map = self.ax.imshow(values, extent=f.extent(),
                                           alpha=0.85 if image is not None else 1.0,
                                           interpolation="nearest", animated=True,
                                           **colour_kwargs(values, cmap, opts, rounded=True))
            self.cbar = self.fig.colorbar(self._map, cax=self.cax)
            self.cbar.set_label(label)
            if cmap is None:
                label_flag_colourbar(self.cbar)
        if image is None:
            x0, x1, y1, y0 = f.extent()
        else:
            x0, x1, y1, y0 = self._bg_extent(image, f)
        self.ax.set_xlim(x0, x1)
        # y downwards (image rows), or upwards (the physical Y, a stereo result's plane)
        lo, hi = sorted((y0, y1))
        self.ax.set_ylim(*((lo, hi) if f.y_up else (hi, lo)))
        self.ax.set_aspect("equal")
        self._outline_patches = []
        for poly in self.outlines:  # over the frame (animated: the frame is)
            from matplotlib.patches import Polygon

            xs, ys = f.to_axes(*np.asarray(poly, np.float64).T)
            self._outline_patches.append(self.ax.add_patch(Polygon(
                np.column_stack([xs, ys]), closed=True, fc=(1, 0, 0, 0.15),
                ec="red", lw=1.2, hatch="//", animated=True)))
        view = f.view  # the package's axis labels (a stereo result: its own)
        self.ax.set_xlabel(view.xlabel if view is not None else f"x ({f.length_unit})",
                           fontsize=8)
        self.ax.set_ylabel(view.ylabel if view is not None else f"y ({f.length_unit})",
                           fontsize=8)
        self.ax.tick_params(labelsize=7)
        self._marks = []
        self._draw_flags(f, flags)

    def _limits(self, values):
        """The colour limits (pairs_cl.plot.colour_limits, rounded up to 1, 2, 2.5 or 5 x
        10^k: from 0 for a magnitude, symmetric for signed quantities), so that the next
        pair seldom changes them; the options' where given."""
        return colour_limits(values, self._cmap, self.options, rounded=True)

    #: arrows along each axis at most (the grid thinned by a whole stride) ...
    ARROWS_PER_AXIS = 50
    #: ... so at most this many arrows
    MAX_ARROWS = ARROWS_PER_AXIS ** 2

    def _arrows(self, f: Field):
        """The thinned grid and its vectors (the layout's strides); invalid (NaN) vectors
        masked, so they draw nothing."""
        sy, sx = self._layout.sy, self._layout.sx
        X, Y = (g[::sy, ::sx] for g in f.grid())
        u = np.ma.masked_invalid(f.u[::sy, ::sx])
        v = np.ma.masked_invalid(f.v[::sy, ::sx])
        return X, Y, u, v

    def reference(self, f: Field) -> float:
        """The reference arrow's length (velocity units; 0: none): the options', else a
        round 1-2-5 value near the 95th percentile of |V| (pairs_cl.plot.reference_arrow)."""
        return reference_arrow(self._layout, self.options)

    def scale_text(self) -> str:
        """What one grid step of vector length means (vectors mode)."""
        f = self.field
        if self._quiver is None or f is None or f.x.size < 2:
            return ""
        step = abs(float(np.median(np.diff(f.x))))
        return f"a vector one grid step long = {step / self._scale:.3g} {f.velocity_unit}"

    def _draw_flags(self, f: Field, flags: bool):
        for m in self._marks:
            m.remove()
        self._marks = []
        if not flags:
            return
        X, Y = f.grid()
        rep, rej = f.replaced, f.rejected
        if rep.any():
            self._marks.append(self.ax.scatter(X[rep], Y[rep], s=18, facecolors="none",
                                               edgecolors="orange", label="replaced",
                                               animated=True))
        if rej.any():
            self._marks.append(self.ax.scatter(X[rej], Y[rej], s=18, c="red", marker="x",
                                               label="rejected", animated=True))

    def _update(self, f: Field, quantity, image, flags) -> bool:
        """Put the new values into the artists; False when the colour bar must change
        (a full redraw then)."""
        if self._quiver is not None:  # the same scale as drawn, so pairs compare
            _X, _Y, u, v = self._arrows(f)
            self._quiver.set_UVC(u, v)
        elif self._map is not None:
            values = f.coloured(quantity)[0]
            if self._cmap is not None and not self._fits(self._limits(values),
                                                         self._map.get_clim()):
                return False
            if hasattr(self._map, "set_data"):
                self._map.set_data(values)
            else:  # the curved grid's QuadMesh
                self._map.set_array(values)
        if self._bg is not None and image is not None:
            self._bg.set_data(self._shown(image))
        self._draw_flags(f, flags)
        return True

    def _shown(self, image):
        """The frame as displayed: every k-th pixel, about as many as the axes have screen
        pixels (the extent stays the full frame's), as grey RGBA bytes (matplotlib then
        neither normalises nor colour-maps it at each draw); the last one is cached."""
        side = max(self.ax.bbox.width, self.ax.bbox.height, 200.0)
        k = max(1, int(np.floor(max(image.shape) / side)))
        key = (id(image), image.shape, k, self._grey)
        if self._shown_cache is not None and self._shown_cache[0] == key:
            return self._shown_cache[1]
        img = image[::k, ::k] if k > 1 else image
        lo, hi = self._grey
        g = np.clip((np.asarray(img, np.float32) - lo) * (255.0 / (hi - lo)), 0, 255)
        rgba = np.empty(g.shape + (4,), np.uint8)
        rgba[..., 0] = rgba[..., 1] = rgba[..., 2] = g
        rgba[..., 3] = 255
        self._shown_cache = (key, rgba)
        return rgba


    def export_png(self, path, dpi: int = 150) -> None:
        """The figure as PNG, with the title the window shows beside it."""
        for a in self._animated():
            a.set_animated(False)
        self.ax.set_title(self.title, fontsize=9)
        try:
            self.fig.savefig(path, dpi=dpi)
        finally:
            self.ax.set_title("")
            for a in self._animated():
                a.set_animated(True)
            self._background = None
            self.draw()


class MTFPlot(_Embedded):
    """The modulation transfer function of the configured method."""

    def __init__(self, parent, size=(4.2, 3.2)):
        super().__init__(parent, size)
        self.ax = self.fig.add_subplot()
        self.ax.text(0.5, 0.5, "MTF: computing...", ha="center", va="center",
                     transform=self.ax.transAxes)
        self.ax.set_axis_off()

    def show(self, wavelengths, curves: dict[str, np.ndarray], title: str = "") -> None:
        self.ax.clear()
        self.ax.set_axis_on()
        for label, values in curves.items():
            self.ax.semilogx(wavelengths, values, label=label)
        self.ax.axhline(1.0, color="0.6", lw=0.8)
        self.ax.set_xlabel("wavelength (px)", fontsize=8)
        self.ax.set_ylabel("MTF", fontsize=8)
        self.ax.set_ylim(-0.2, 1.3)
        self.ax.tick_params(labelsize=7)
        self.ax.legend(fontsize=7, loc="lower right")
        self.ax.set_title(title, fontsize=8)
        self.draw()

    def message(self, text: str) -> None:
        self.ax.clear()
        self.ax.text(0.5, 0.5, text, ha="center", va="center", wrap=True, fontsize=8,
                     transform=self.ax.transAxes)
        self.ax.set_axis_off()
        self.draw()
