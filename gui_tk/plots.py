"""Matplotlib figures embedded in Tk (``FigureCanvasTkAgg`` on explicit ``Figure`` objects,
never pyplot's global state): the frame preview, the Vis plot, the MTF plot."""

from __future__ import annotations

import numpy as np
from matplotlib.backends.backend_tkagg import FigureCanvasTkAgg
from matplotlib.figure import Figure

from .vis import Field

__all__ = ["ImagePreview", "VisPlot", "MTFPlot"]


class _Embedded:
    def __init__(self, parent, size=(5, 4)):
        self.fig = Figure(figsize=size, dpi=90, layout="constrained")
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
    marked; artists updated in place when only the values change."""

    def __init__(self, parent, size=(7.0, 4.8)):
        super().__init__(parent, size)
        gs = self.fig.add_gridspec(1, 2, width_ratios=(30, 1))
        self.ax = self.fig.add_subplot(gs[0, 0])
        self.cax = self.fig.add_subplot(gs[0, 1])  # the colour bar's own axes, reused
        self.cax.set_visible(False)
        self.cbar = None
        self._key = None
        self._quiver = None
        self._map = None
        self._bg = None
        self._marks = []
        self.field: Field | None = None
        self.ax.text(0.5, 0.5, "no result yet: run a process (F5)", ha="center",
                     va="center", transform=self.ax.transAxes)
        self.ax.set_axis_off()

    def clear(self, text: str = "") -> None:
        self.ax.clear()
        self.cax.clear()
        self.cax.set_visible(False)
        self.cbar = None
        self._key = self._quiver = self._map = self._bg = None
        self._marks = []
        if text:
            self.ax.text(0.5, 0.5, text, ha="center", va="center", transform=self.ax.transAxes)
            self.ax.set_axis_off()
        self.draw()

    def show(self, f: Field, quantity: str = "vectors", *, image: np.ndarray | None = None,
             flags: bool = True, title: str = "") -> None:
        self.field = f
        key = (quantity, f.u.shape, image is not None, flags, f.length_unit)
        if key != self._key:
            self._rebuild(f, quantity, image, flags)
            self._key = key
        else:
            self._update(f, quantity, image, flags)
        self.ax.set_title(title, fontsize=9)
        self.draw()

    def _bg_extent(self, image, f: Field):
        h, w = image.shape
        s = f.scale
        return (-0.5 / s, (w - 0.5) / s, (h - 0.5) / s, -0.5 / s)

    def _rebuild(self, f: Field, quantity, image, flags):
        self.ax.clear()
        self.ax.set_axis_on()
        self.cax.clear()
        self.cax.set_visible(True)
        self.cbar = None
        self._quiver = self._map = self._bg = None
        if image is not None:
            lo, hi = np.percentile(image, (0.5, 99.5))
            self._bg = self.ax.imshow(image, cmap="gray", vmin=lo, vmax=max(hi, lo + 1e-6),
                                      extent=self._bg_extent(image, f), interpolation="nearest")
        if quantity == "vectors":
            X, Y = np.meshgrid(f.x, f.y)
            mag = np.hypot(f.u, f.v)
            self._quiver = self.ax.quiver(X, Y, f.u, f.v, mag, cmap="viridis", angles="xy",
                                          scale_units="xy", scale=self._qscale(f), width=0.003)
            self.cbar = self.fig.colorbar(self._quiver, cax=self.cax)
            self.cbar.set_label(f"|V| ({f.velocity_unit})")
        else:
            values, unit = f.quantity(quantity)
            cmap = "RdBu_r" if quantity in ("u", "v", "vorticity") else "viridis"
            lim = self._limits(values, quantity)
            self._map = self.ax.imshow(values, cmap=cmap, extent=f.extent(), vmin=lim[0],
                                       vmax=lim[1], alpha=0.85 if image is not None else 1.0,
                                       interpolation="nearest")
            self.cbar = self.fig.colorbar(self._map, cax=self.cax)
            self.cbar.set_label(f"{quantity} ({unit})")
        if image is None:
            x0, x1, y1, y0 = f.extent()
            self.ax.set_xlim(x0, x1)
            self.ax.set_ylim(y1, y0)  # y downwards
        self.ax.set_aspect("equal")
        self.ax.set_xlabel(f"x ({f.length_unit})", fontsize=8)
        self.ax.set_ylabel(f"y ({f.length_unit})", fontsize=8)
        self.ax.tick_params(labelsize=7)
        self._marks = []
        self._draw_flags(f, flags)

    @staticmethod
    def _limits(values, quantity):
        finite = values[np.isfinite(values)]
        if not finite.size:
            return -1.0, 1.0
        if quantity in ("u", "v", "vorticity"):
            m = float(np.max(np.abs(finite))) or 1.0
            return -m, m
        return 0.0, float(finite.max()) or 1.0

    @staticmethod
    def _qscale(f: Field) -> float:
        mag = np.hypot(f.u, f.v)
        vmax = float(np.nanpercentile(mag, 95)) if mag.size else 0.0
        step = float(np.median(np.diff(f.x))) if f.x.size > 1 else 1.0
        return max(vmax, 1e-12) / (1.2 * step)

    def _draw_flags(self, f: Field, flags: bool):
        for m in self._marks:
            m.remove()
        self._marks = []
        if not flags:
            return
        X, Y = np.meshgrid(f.x, f.y)
        rep, rej = f.replaced, f.rejected
        if rep.any():
            self._marks.append(self.ax.scatter(X[rep], Y[rep], s=18, facecolors="none",
                                               edgecolors="orange", label="replaced"))
        if rej.any():
            self._marks.append(self.ax.scatter(X[rej], Y[rej], s=18, c="red", marker="x",
                                               label="rejected"))

    def _update(self, f: Field, quantity, image, flags):
        if self._bg is not None and image is not None:
            self._bg.set_data(image)
        if self._quiver is not None:
            self._quiver.set_UVC(f.u, f.v, np.hypot(f.u, f.v))
            self._quiver.scale = self._qscale(f)
            mag = np.hypot(f.u, f.v)
            self._quiver.set_clim(float(np.nanmin(mag)), float(np.nanmax(mag)) or 1.0)
        elif self._map is not None:
            values, _ = f.quantity(quantity)
            self._map.set_data(values)
            self._map.set_clim(*self._limits(values, quantity))
        self._draw_flags(f, flags)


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
