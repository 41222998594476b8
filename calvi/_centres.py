"""Sub-pixel dot centres from the dot's edge: unbiased on textured, shaded, blurred and
tilted dots.

An intensity centroid follows whatever light is inside the dot (texture, a glint on its
finish, dust), so on real plates it is off by tenths of a pixel, the same on every plane.
The edge does not move with the light inside: ``edge_centre`` casts rays from a first centre,
finds on each the sub-pixel position of the steepest fall of a lightly smoothed image
(parabola through the three samples about the maximum of the derivative), fits an ellipse
to these points (algebraic conic fit on normalised coordinates), rejects edge points far
from it (a speck or a speckle on the edge) and repeats from the new centre. A multiplicative
texture changes the height of the step at the edge, not where it is steepest; a
symmetric blur moves all edge points of a convex dot inwards by about the same distance,
which changes the fitted size, not the centre.

The ellipse centre is the centre of the *imaged* ellipse, not the image of the circle's
centre (perspective moves them apart by a few 0.01 px on large, tilted dots):
``perspective_offset`` computes that difference with a camera model, and the calibration
driver applies it and refits (see ``calibrate(..., centre_correction=)``).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy import ndimage

__all__ = ["edge_centre", "fit_ellipse", "perspective_offset"]


def fit_ellipse(xy: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """Centre (2,) and conic (6,) of the ellipse through points ``xy`` (n >= 5), or None.

    Least squares on ``a x² + b xy + c y² + d x + e y + f = 0`` with ``|(a..f)| = 1`` on
    coordinates centred and scaled to unit spread (Hartley-style normalisation).
    """
    if len(xy) < 6:
        return None
    m = xy.mean(axis=0)
    s = float(np.sqrt(np.mean(np.sum((xy - m) ** 2, axis=1)))) or 1.0
    x, y = ((xy - m) / s).T
    d = np.column_stack((x * x, x * y, y * y, x, y, np.ones_like(x)))
    try:
        _, _, vt = np.linalg.svd(d, full_matrices=False)
    except np.linalg.LinAlgError:
        return None
    a, b, c, dd, e, f = vt[-1]
    det = 4 * a * c - b * b
    if not det > 1e-12 * max(a * a + c * c, 1e-300):
        return None  # not an ellipse
    cx = (b * e - 2 * c * dd) / det
    cy = (b * dd - 2 * a * e) / det
    return np.array([cx * s + m[0], cy * s + m[1]]), np.array([a, b, c, dd, e, f, s, *m])


def _conic_distance(conic: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """Approximate geometric distance (px) of points to the conic (Sampson distance)."""
    a, b, c, d, e, f, s, mx, my = conic
    x, y = (xy[:, 0] - mx) / s, (xy[:, 1] - my) / s
    val = a * x * x + b * x * y + c * y * y + d * x + e * y + f
    gx, gy = 2 * a * x + b * y + d, b * x + 2 * c * y + e
    return s * val / np.maximum(np.hypot(gx, gy), 1e-300)


def edge_centre(
    img: np.ndarray,
    start: tuple[float, float],
    radius: float,
    *,
    n_rays: int = 48,
    iterations: int = 2,
    order: int = 3,
) -> tuple[np.ndarray, float, tuple[float, float]] | None:
    """Centre of a bright dot from its edge.

    Parameters
    ----------
    img : ndarray
        The (lightly smoothed) image, bright dots; a crop is sampled around ``start``.
    start : (u, v)
        First centre (e.g. the blob's pixel centroid).
    radius : float
        Approximate radius (px).

    Returns
    -------
    (centre (2,), std, (a, b)) or None
        The ellipse centre, its standard deviation per coordinate from the edge points'
        scatter (``rms(distance) * sqrt(2 / n)``, the std of a circle fit's centre, with ``n``
        the independent edge points: one per 6 px of perimeter), and the
        semi-axes (px); None when too few edge points lie inside the image or fit.
    """
    reach = int(np.ceil(1.6 * radius + 6.0))
    u0, v0 = int(round(start[0])), int(round(start[1]))
    r0, c0 = max(v0 - reach, 0), max(u0 - reach, 0)
    crop = np.asarray(img[r0 : v0 + reach + 1, c0 : u0 + reach + 1], dtype=float)
    if min(crop.shape) < 4:
        return None
    coeffs = ndimage.spline_filter(crop, order=order) if order > 1 else crop
    h, w = img.shape
    th = np.linspace(0.0, 2 * np.pi, n_rays, endpoint=False)
    dirs = np.column_stack((np.cos(th), np.sin(th)))
    step = 0.25
    radii = np.arange(max(0.35 * radius, 1.0), 1.6 * radius + 3.0, step)
    centre = np.asarray(start, dtype=float)
    conic = None
    keep_frac = 1.0
    for _ in range(iterations):
        pts = centre + radii[None, :, None] * dirs[:, None, :]  # (rays, samples, 2)
        # samples outside the image are NaN: a ray towards a near border keeps the samples
        # up to it, and its edge counts when the fall is inside the image
        prof = ndimage.map_coordinates(
            coeffs, [pts[..., 1].ravel() - r0, pts[..., 0].ravel() - c0], order=order,
            mode="constant", cval=np.nan, prefilter=False,
        ).reshape(pts.shape[:2])
        outside = ((pts[..., 0] < 0) | (pts[..., 0] > w - 1) | (pts[..., 1] < 0)
                   | (pts[..., 1] > h - 1))
        prof[outside] = np.nan
        der = -np.gradient(prof, axis=1)
        k = np.argmax(np.where(np.isfinite(der[:, 1:-1]), der[:, 1:-1], -np.inf), axis=1) + 1
        rows = np.arange(len(k))
        y0, y1, y2 = der[rows, k - 1], der[rows, k], der[rows, k + 1]
        den = y0 - 2 * y1 + y2
        ok = np.isfinite(y0) & np.isfinite(y2) & (den < 0)
        off = np.where(ok, 0.5 * (y0 - y2) / np.where(ok, den, -1.0), 0.0)
        r_edge = radii[k] + np.clip(off, -0.5, 0.5) * step
        r_edge = r_edge - _shading_shift(radii, prof, r_edge, y1 / step, dirs)
        # the fall must be followed by at least two samples inside the image
        after = np.isfinite(prof[rows, np.minimum(k + 2, prof.shape[1] - 1)])
        good = ok & after & (y1 > 0)
        if good.sum() < 0.5 * n_rays:
            return None
        edge = (centre + r_edge[:, None] * dirs)[good]
        # first guard against edges found on a speck or a neighbour: radii far from the
        # median (an oblique view makes them vary by less than a quarter)
        rg = r_edge[good]
        keep = np.abs(rg - np.median(rg)) < max(2.0, 0.25 * float(np.median(rg)))
        for _ in range(3):
            fit = fit_ellipse(edge[keep])
            if fit is None:
                return None
            new, conic = fit
            dist = _conic_distance(conic, edge)
            mad = 1.4826 * np.median(np.abs(dist[keep])) + 1e-3
            nk = np.abs(dist) < max(3.0 * mad, 0.15)
            if np.array_equal(nk, keep):
                break
            keep = nk
        keep_frac = keep.sum() / n_rays
        if keep_frac < 0.5 or not np.all(np.isfinite(new)):
            return None
        moved = float(np.linalg.norm(new - centre))
        centre = new
        if moved < 1e-3:
            break
    if conic is None:
        return None
    dist = _conic_distance(conic, edge[keep])
    # neighbouring rays are not independent (blur, the smoothing and the dot's texture
    # correlate them over a few px): count one independent edge point per 6 px of the
    # perimeter (measured on rendered textured dots: the std then matches the error)
    n_eff = min(float(keep.sum()), max(2.0 * np.pi * radius * keep_frac / 6.0, 3.0))
    std = float(np.sqrt(np.mean(dist**2)) * np.sqrt(2.0 / n_eff))
    a, b, c = conic[:3]
    ev = np.linalg.eigvalsh(np.array([[a, b / 2], [b / 2, c]]))
    # semi-axes from the conic at its centre: value there
    x0, y0 = (centre - conic[7:9]) / conic[6]
    val0 = (a * x0 * x0 + b * x0 * y0 + c * y0 * y0 + conic[3] * x0 + conic[4] * y0 + conic[5])
    axes = conic[6] * np.sqrt(np.abs(val0 / ev))
    return centre, std, (float(axes.max()), float(axes.min()))


def _shading_shift(
    r: np.ndarray, prof: np.ndarray, r_edge: np.ndarray, peak: np.ndarray, dirs: np.ndarray
) -> np.ndarray:
    """Outward shift of the steepest fall caused by a sloping plateau, per ray.

    With ``I = bg + T(r) S(r)`` (``S`` a step blurred by a Gaussian of ``sigma``, ``T`` the
    dot's light varying slowly along the ray) the derivative peaks at
    ``re + 2 sigma² T'/T`` instead of at the edge ``re``: a dot shaded from one side (a glint
    on its finish) has its fitted centre moved towards the bright side. ``T'/T`` is the
    slope along the ray of one plane fitted to the dot's inside (samples from 0.3 re to
    2.5 px inside the edge) over its height above the background (median of the samples
    beyond 3 px outside); ``sigma`` follows from
    the peak of the derivative, ``height / (sqrt(2 pi) sigma)``.
    """
    d = r[None, :] - r_edge[:, None]
    fin = np.isfinite(prof)
    bg_sel = (d > 3.0) & fin
    in_sel = (d < -2.5) & (r[None, :] >= 0.3 * r_edge[:, None]) & fin
    if bg_sel.sum() < 10 or in_sel.sum() < 10:
        return np.zeros(len(r_edge))
    bg = float(np.median(prof[bg_sel]))
    # one shading plane over the dot's inside (stable against texture and speckles)
    x = (r[None, :] * dirs[:, 0:1])[in_sel]
    y = (r[None, :] * dirs[:, 1:2])[in_sel]
    a = np.column_stack((np.ones_like(x), x, y))
    coef = np.linalg.lstsq(a, prof[in_sel] - bg, rcond=None)[0]
    level = coef[0] + coef[1] * r_edge * dirs[:, 0] + coef[2] * r_edge * dirs[:, 1]
    slope = coef[1] * dirs[:, 0] + coef[2] * dirs[:, 1]
    sigma = level / (np.sqrt(2 * np.pi) * np.maximum(peak, 1e-12))
    good = (level > 0) & (sigma > 0.3) & (sigma < 4.0)
    shift = np.where(good, sigma**2 * slope / np.where(good, level, 1.0), 0.0)
    return np.clip(shift, -1.0, 1.0)


def perspective_offset(
    model: Any, world_xyz: np.ndarray, radius: float, n: int = 96
) -> np.ndarray:
    """Image of the circle's centre minus the centre of the imaged circle (px), per point.

    ``radius`` (mm) is the dots' radius, the circles lie in planes of constant Z about
    ``world_xyz``. Adding this to a measured ellipse centre gives the projected centre.
    """
    t = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    ring = np.column_stack((radius * np.cos(t), radius * np.sin(t), np.zeros(n)))
    out = np.zeros((len(world_xyz), 2))
    centres = model.project(world_xyz)
    for k, c in enumerate(world_xyz):
        fit = fit_ellipse(model.project(c + ring))
        out[k] = centres[k] - fit[0] if fit is not None else 0.0
    return out


def dot_radius_mm(model: Any, world_xyz: np.ndarray, axes_px: np.ndarray) -> float:
    """The dots' radius (mm) from their imaged semi-axes: ``sqrt(a b / |det J|)`` with ``J``
    the local image Jacobian d(u, v)/d(X, Y) of the model, the median over the dots."""
    e = 1e-3
    p0 = model.project(world_xyz)
    jx = (model.project(world_xyz + (e, 0, 0)) - p0) / e
    jy = (model.project(world_xyz + (0, e, 0)) - p0) / e
    det = np.abs(jx[:, 0] * jy[:, 1] - jx[:, 1] * jy[:, 0])
    r = np.sqrt(axes_px[:, 0] * axes_px[:, 1] / det)
    return float(np.median(r[np.isfinite(r)]))
