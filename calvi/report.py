"""Calibration reports: a residual table (text) and a PNG of points and residual vectors."""

from __future__ import annotations

import os
from collections.abc import Sequence

import numpy as np

from ._calibrate import Calibration

__all__ = ["residual_table", "plot_residuals", "residual_figure", "model_title"]


def residual_table(cal: Calibration) -> str:
    """Text table of the per-view residuals (px) and, when fitted, the parameters with their
    standard deviations."""
    lines = [f"{'view':<24}{'points':>8}{'inliers':>9}{'rms px':>10}{'max px':>10}"]
    for view, res, mask, rms in zip(cal.views, cal.residuals, cal.inliers, cal.view_rms,
                                    strict=True):
        norm = np.linalg.norm(res[mask], axis=1) if mask.any() else np.zeros(1)
        lines.append(
            f"{(view.name or '-')[:23]:<24}{len(view):>8}{int(mask.sum()):>9}"
            f"{rms:>10.4f}{np.nanmax(norm):>10.4f}"
        )
    lines.append(f"{'all':<24}{sum(len(v) for v in cal.views):>8}"
                 f"{sum(int(m.sum()) for m in cal.inliers):>9}{cal.rms:>10.4f}")
    if len(cal.parameter_names):
        lines.append("")
        lines.append(f"{'parameter':<16}{'value':>16}{'std':>14}")
        for n, v, s in zip(cal.parameter_names, cal.parameters, cal.parameter_std, strict=True):
            lines.append(f"{n:<16}{v:>16.6g}{s:>14.3g}")
    return "\n".join(lines)


def model_title(model: object) -> str:
    """A model's name as people know it: Soloff for the cubic/quadratic polynomial."""
    kind = getattr(model, "kind", type(model).__name__)
    if kind == "polynomial":
        o, oz = getattr(model, "order", None), getattr(model, "order_z", None)
        return "Soloff" if (o, oz) == (3, 2) else f"polynomial (order {o}, order in Z {oz})"
    return {"pinhole": "pinhole", "rational": "rational"}.get(kind, str(kind))


def _nice(x: float) -> float:
    """1, 2 or 5 times a power of ten, at most ``x``."""
    e = np.floor(np.log10(x))
    for m in (5.0, 2.0, 1.0):
        if m * 10**e <= x:
            return float(m * 10**e)
    return float(10**e)


def plot_residuals(
    cal: Calibration,
    path: str | os.PathLike[str],
    *,
    image: np.ndarray | None = None,
    images: Sequence[np.ndarray] | None = None,
    detections: Sequence[object] | None = None,
    scale: float | None = None,
    max_panels: int = 16,
) -> None:
    """Write a PNG with one panel per plane (view): its points, residual vectors, grid
    indices, origin and axes, and the blobs that were rejected.

    Parameters
    ----------
    cal : Calibration
    path : str or path-like
        The PNG (written atomically).
    image : ndarray, optional
        Drawn under every panel (e.g. one target image); ``images`` gives one per view.
    images : sequence of ndarray, optional
    detections : sequence of Detection, optional
        Grid indices, levels and rejected blobs to draw (default: those of ``cal.views``
        when they are detections, else world X, Y are written).
    scale : float, optional
        Arrow length per pixel of residual; default makes the largest arrow ~5 % of the
        image. A reference arrow in each panel gives the scale in px.
    max_panels : int
        Views beyond this many are left out of the figure (and the title says so).
    """
    from pairs_cl.fileio import atomic_path

    fig = residual_figure(cal, image=image, images=images, detections=detections, scale=scale,
                          max_panels=max_panels)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")


def residual_figure(
    cal: Calibration,
    *,
    image: np.ndarray | None = None,
    images: Sequence[np.ndarray] | None = None,
    detections: Sequence[object] | None = None,
    scale: float | None = None,
    max_panels: int = 16,
) -> object:
    """The matplotlib Figure that :func:`plot_residuals` writes (for a front end to show)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    n = min(len(cal.views), max_panels)
    cols = int(np.ceil(np.sqrt(n)))
    rows = int(np.ceil(n / cols))
    fig = Figure(figsize=(4.2 * cols, 3.6 * rows + 0.6), dpi=110)
    FigureCanvasAgg(fig)
    pts_all = np.concatenate([v.image_xy for v in cal.views])
    res_all = np.concatenate(cal.residuals)
    extent = float(np.ptp(pts_all, axis=0).max()) or 1.0
    biggest = float(np.nanmax(np.linalg.norm(res_all, axis=1))) or 1.0
    s = scale if scale is not None else 0.05 * extent / biggest
    ref = _nice(biggest)  # reference arrow of a round length (px)
    dets = list(detections) if detections is not None else [None] * len(cal.views)
    for k in range(n):
        view, res, inl = cal.views[k], cal.residuals[k], cal.inliers[k]
        det = dets[k] if k < len(dets) else None
        ax = fig.add_subplot(rows, cols, k + 1)
        img = images[k] if images is not None and k < len(images) else image
        if img is not None:
            ax.imshow(img, cmap="gray")
        xy, w = view.image_xy, view.world_xyz
        level = getattr(det, "level", None)
        if level is None or len(level) != len(xy):
            level = (w[:, 2] < w[:, 2].max() - 1e-9).astype(int)
        for lv, colour, label in ((0, "tab:blue", "front"), (1, "tab:green", "back")):
            sel = (level == lv) & inl
            if sel.any():
                ax.plot(xy[sel, 0], xy[sel, 1], ".", ms=3, color=colour,
                        label=label if level.any() else "points")
        if (~inl).any():
            ax.plot(xy[~inl, 0], xy[~inl, 1], "x", ms=5, color="tab:red", label="outliers")
        rej = getattr(det, "rejected_xy", None)
        if rej is not None and len(rej):
            ax.plot(rej[:, 0], rej[:, 1], "+", ms=6, color="magenta", label="rejected blobs")
        # the axes have v downwards (image or inverted), so the arrows are in image terms
        q = ax.quiver(xy[:, 0], xy[:, 1], s * res[:, 0], s * res[:, 1], angles="xy",
                      scale_units="xy", scale=1.0, color="tab:orange", width=0.003)
        ax.quiverkey(q, 0.88, -0.09, s * ref, f"{ref:g} px", labelpos="W", coordinates="axes",
                     fontproperties={"size": 7})
        grid = getattr(det, "grid_ij", None)
        labels = grid if grid is not None and len(grid) == len(xy) else None
        for p, lab in zip(xy, labels if labels is not None else w[:, :2], strict=True):
            ax.annotate(f"{lab[0]:g},{lab[1]:g}", p, fontsize=4, color="yellow",
                        xytext=(2, 2), textcoords="offset points")
        _draw_axes(ax, xy, w, cal.model)
        for shape, mxy in (getattr(det, "marks", None) or {}).items():
            mxy = np.asarray(mxy).reshape(-1, 2)
            ax.plot(mxy[:, 0], mxy[:, 1], "s", ms=7, mfc="none", color="cyan",
                    label=f"mark ({shape})")
        ax.set_title(f"{view.name or f'view {k}'}: RMS {cal.view_rms[k]:.4f} px", fontsize=8)
        ax.set_aspect("equal")
        if img is None:
            ax.invert_yaxis()
        ax.tick_params(labelsize=6)
        if k == 0:
            ax.legend(loc="lower left", fontsize=6)
    more = f" ({len(cal.views) - n} more views not shown)" if len(cal.views) > n else ""
    fig.suptitle(f"{model_title(cal.model)}: RMS {cal.rms:.4f} px over {len(cal.views)} "
                 f"views; residual arrows magnified {s:.3g} times{more}", fontsize=10)
    return fig


def _draw_axes(ax: object, xy: np.ndarray, w: np.ndarray, model: object) -> None:
    """The origin (star, where the model projects the world origin on the front level) and
    arrows along +X and +Y to the nearest points on those axes."""
    z0 = float(w[:, 2].max())
    try:
        p0 = np.asarray(model.project(np.array([[0.0, 0.0, z0]])))[0]
    except Exception:  # a model that cannot project there: no axes drawn
        return
    if not np.all(np.isfinite(p0)):
        return
    ax.plot(*p0, "*", ms=9, color="red", label="origin")
    for axis, name in ((0, "X"), (1, "Y")):
        on = np.flatnonzero((np.abs(w[:, 1 - axis]) < 1e-9) & (w[:, axis] > 0)
                            & (np.abs(w[:, 2] - z0) < 1e-9))
        if not len(on):
            continue
        p1 = xy[on[np.argmin(w[on, axis])]]
        ax.annotate("", p1, p0, arrowprops={"arrowstyle": "->", "color": "red", "lw": 1.2})
        ax.annotate(f"+{name}", p1, color="red", fontsize=8, xytext=(3, -3),
                    textcoords="offset points")
