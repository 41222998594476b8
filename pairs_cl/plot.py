"""Pictures of a result: displacement magnitude with a quiver of the vectors.

Figures are explicit :class:`matplotlib.figure.Figure` objects: no ``matplotlib.use``,
no pyplot, so an embedding front end (Tk, a notebook) keeps its own backend and state.
:func:`result_figure` makes the figure (to embed), :func:`plot_result` writes it.
A result of a region of interest keeps its full-frame coordinates, and the picture shows
the whole frame with the measured region in place.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import xarray as xr
from matplotlib.figure import Figure

__all__ = ["plot_result", "result_figure"]


def frame_size(ds: xr.Dataset) -> tuple[int, int]:
    """(height, width) px of the frame a result belongs to (the whole frame, also for a
    region of interest)."""
    x, y = ds.x.values, ds.y.values
    h = ds.attrs.get("frame_height", ds.attrs.get("image_height", y.max() + 1))
    w = ds.attrs.get("frame_width", ds.attrs.get("image_width", x.max() + 1))
    return int(h), int(w)


def result_figure(ds: xr.Dataset, *, title: str | None = None, max_arrows: int = 48,
                  figure: Figure | None = None) -> Figure:
    """A figure of |d| (colour) with vectors (arrows) and replaced vectors marked, over
    the whole frame; drawn into ``figure`` when given (e.g. a front end's canvas)."""
    x, y = ds.x.values, ds.y.values
    u, v = ds.u.values, ds.v.values
    mag = np.hypot(u, v)
    h, w = frame_size(ds)
    fig = figure if figure is not None else Figure(figsize=(7, 7 * h / w + 0.6), dpi=110)
    ax = fig.subplots()
    dx = x[1] - x[0] if x.size > 1 else 1.0
    dy = y[1] - y[0] if y.size > 1 else 1.0
    im = ax.imshow(mag, origin="upper", cmap="viridis",
                   extent=(x[0] - dx / 2, x[-1] + dx / 2, y[-1] + dy / 2, y[0] - dy / 2))
    fig.colorbar(im, ax=ax, label="|d| (px)", shrink=0.8)
    sy = max(1, int(np.ceil(y.size / max_arrows)))
    sx = max(1, int(np.ceil(x.size / max_arrows)))
    xx, yy = np.meshgrid(x[::sx], y[::sy])
    # y points down in the image: quiver with angles='xy' on an inverted axis draws v down
    ax.quiver(xx, yy, u[::sy, ::sx], v[::sy, ::sx], color="white", angles="xy",
              scale_units="xy", scale=None, width=0.002)
    if "flags" in ds:
        fy, fx = np.nonzero(ds.flags.values & 4)
        if fy.size:
            ax.plot(x[fx], y[fy], "r.", ms=3, label=f"replaced ({fy.size})")
            ax.legend(loc="lower right", fontsize=8)
    ax.set_xlim(-0.5, w - 0.5)
    ax.set_ylim(h - 0.5, -0.5)
    ax.set_xlabel("x (px)")
    ax.set_ylabel("y (px, downwards)")
    ax.set_title(title or "pairs-cl displacement")
    fig.tight_layout()
    return fig


def plot_result(ds: xr.Dataset, path, *, title: str | None = None, max_arrows: int = 48) -> Path:
    """Write a PNG of :func:`result_figure`; returns the path."""
    path = Path(path)
    result_figure(ds, title=title, max_arrows=max_arrows).savefig(path)
    return path
