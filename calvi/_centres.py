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

The edge ellipse then starts ``model_centre``, a least-squares fit of the pixels about the
edge (a blurred step across the ellipse whose height and slope across the edge vary with
the angle, on a background plane), which uses every pixel's light where the edge estimator
uses the derivative's peak on a few samples per ray: on the rendered real-condition plates
the centre error fell from 0.058-0.063 to 0.041-0.044 px (``dot_centre`` does both).

The ellipse centre is the centre of the *imaged* ellipse, not the image of the circle's
centre (perspective moves them apart by a few 0.01 px on large, tilted dots):
``perspective_offset`` computes that difference with a camera model, and the calibration
driver applies it and refits (see ``calibrate(..., centre_correction=)``).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy import ndimage, special

__all__ = ["dot_centre", "edge_centre", "fit_ellipse", "model_centre", "perspective_offset"]

# measured on the rendered textured plates (tests/calvi/measure_centres.py): the texture
# that looks like a shift of the edge goes into the centre, not into the residuals, so the
# least-squares std of the model fit is short of the observed spread by this factor
_TEXTURE_STD_FACTOR = 1.6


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

    See :func:`_edge_fit` (which also returns the ellipse's quadratic form).
    """
    out = _edge_fit(img, start, radius, n_rays=n_rays, iterations=iterations, order=order)
    return None if out is None else out[:3]


def _edge_fit(
    img: np.ndarray,
    start: tuple[float, float],
    radius: float,
    *,
    n_rays: int = 48,
    iterations: int = 2,
    order: int = 3,
) -> tuple[np.ndarray, float, tuple[float, float], np.ndarray] | None:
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
    (centre (2,), std, (a, b), Q (2, 2)) or None
        The ellipse centre, its standard deviation per coordinate from the edge points'
        scatter (``rms(distance) * sqrt(2 / n)``, the std of a circle fit's centre, with ``n``
        the independent edge points: one per 6 px of perimeter), and the
        semi-axes (px), the ellipse ``(p - c)ᵀ Q (p - c) = 1`` (px⁻²); None when too few
        edge points lie inside the image or fit.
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
    q = np.array([[a, b / 2], [b / 2, c]]) / (-val0 * conic[6] ** 2)
    return centre, std, (float(axes.max()), float(axes.min())), q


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


def dot_centre(
    img: np.ndarray, smooth: np.ndarray, start: tuple[float, float], radius: float
) -> tuple[np.ndarray, float, tuple[float, float]] | None:
    """Centre of a bright dot: the edge ellipse (:func:`edge_centre` on the lightly
    smoothed image ``smooth``) refined by the 2-D model fit (:func:`model_centre` on the raw
    image ``img``); the edge ellipse when the model fit fails. Returns ``(centre, std per
    coordinate, semi-axes)`` or None."""
    edge = _edge_fit(smooth, start, radius)
    return None if edge is None else refined_centre(img, edge)


def refined_centre(img: np.ndarray, edge) -> tuple[np.ndarray, float, tuple[float, float]]:
    """:func:`dot_centre` from an edge fit already made (:func:`_edge_fit`'s result): the
    2-D model fit on ``img`` started from it, or the edge ellipse when that fails."""
    c, sd, ax, q = edge
    fit = model_centre(img, c, q)
    if fit is None or np.linalg.norm(fit[0] - c) > 1.0:
        return c, sd, ax
    return fit


def _signed_distance(p: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Distance (px) of pixels ``(x, y)`` outside the ellipse ``p = (cx, cy, q11, q12, q22)``
    along the ray from its centre (negative inside)."""
    px, py = x - p[0], y - p[1]
    rho = np.sqrt(np.maximum(px * (p[2] * px + p[3] * py) + py * (p[3] * px + p[4] * py),
                             1e-12))
    r = np.hypot(px, py)
    return r - r / rho


def _blurred_step(d: np.ndarray, sigma: float) -> tuple[np.ndarray, np.ndarray]:
    """A unit step at distance 0 blurred by a Gaussian of ``sigma`` px, and its
    derivative along ``d``."""
    t = d / sigma
    return (0.5 * special.erfc(t / np.sqrt(2.0)),
            -np.exp(-0.5 * t * t) / (np.sqrt(2.0 * np.pi) * sigma))


def _model_columns(d: np.ndarray, sigma: float, harmonics: np.ndarray,
                   background: np.ndarray) -> np.ndarray:
    """Linear basis of the dot model at distances ``d``: the background plane, and per
    angular harmonic the blurred step ``S`` and the blurred ramp ``d S + sigma² S'`` (the
    exact blur of a light that changes linearly across the edge)."""
    step, dstep = _blurred_step(d, sigma)
    ramp = d * step + sigma * sigma * dstep
    return np.column_stack((background, harmonics * step[:, None], harmonics * ramp[:, None]))


def model_centre(
    img: np.ndarray,
    centre: np.ndarray,
    q: np.ndarray,
    *,
    sigma: float = 1.2,
    harmonics: int = 4,
    band: float = 2.5,
    iterations: int = 4,
) -> tuple[np.ndarray, float, tuple[float, float]] | None:
    """Centre of a bright dot by a 2-D model fit of the pixels about its edge.

    Model of the pixels within ``band sigma + 1.5`` px of the edge: a background plane plus
    the dot's light times a step blurred by a Gaussian (``erfc``) across the ellipse
    ``(p - c)ᵀ Q (p - c) = 1``; the light's height and its slope across the edge are free
    functions of the angle about the centre (Fourier series to ``harmonics``), so a
    texture, a glint or a shading changes the step's height, not its place, and a light
    that changes across the edge is blurred exactly (``d S + sigma² S'``) instead of
    moving it. Gauss-Newton on the ellipse (5), the blur (1) and the linear terms together,
    with Cauchy weights on the residuals (scale: their MAD) and, after two iterations, the
    pixels of speckles and specks (residual over 3.5 MADs, grown by one pixel) left out.

    ``centre`` and ``q`` start the fit (the edge ellipse, :func:`_edge_fit`). Returns
    ``(centre, std, (a, b))``, ``std`` per coordinate from the weighted least-squares
    covariance scaled by the residual and by ``_TEXTURE_STD_FACTOR`` (measured), or None.
    """
    q = np.asarray(q, dtype=float)
    ev = np.linalg.eigvalsh(q)
    if not np.all(ev > 0) or not np.all(np.isfinite(centre)):
        return None
    amax = 1.0 / np.sqrt(ev.min())
    half = band * sigma + 1.5
    reach = int(np.ceil(amax + half + 2))
    u0, v0 = int(round(centre[0])), int(round(centre[1]))
    h, w = img.shape
    r0, r1 = max(v0 - reach, 0), min(v0 + reach + 1, h)
    c0, c1 = max(u0 - reach, 0), min(u0 + reach + 1, w)
    if r1 - r0 < 5 or c1 - c0 < 5:
        return None
    vv, uu = np.mgrid[r0:r1, c0:c1]
    shape2 = (r1 - r0, c1 - c0)
    p = np.array([centre[0], centre[1], q[0, 0], q[0, 1], q[1, 1], sigma], dtype=float)
    d = _signed_distance(p, uu.ravel(), vv.ravel())
    flat = np.flatnonzero(np.abs(d) < half)
    x, y = uu.ravel()[flat].astype(float), vv.ravel()[flat].astype(float)
    z = np.asarray(img[r0:r1, c0:c1], dtype=float).ravel()[flat]
    # the band must lie mostly inside the image (a dot at the border keeps its edge ellipse)
    if len(flat) < 0.8 * np.pi * ((amax + half) ** 2 - max(amax - half, 0.0) ** 2) * (
            ev.max() / ev.min()) ** -0.5:
        return None
    th = np.arctan2(y - centre[1], x - centre[0])
    fourier = [np.ones_like(th)]
    for k in range(1, harmonics + 1):
        fourier += [np.cos(k * th), np.sin(k * th)]
    four = np.column_stack(fourier)
    bg = np.column_stack((np.ones_like(x), (x - centre[0]) / amax, (y - centre[1]) / amax))
    wts = np.ones_like(z)
    eps = np.array([1e-4, 1e-4, 1e-4 * p[2], 1e-4 * p[2], 1e-4 * p[4], 1e-4])
    nf = four.shape[1]
    done = False
    for it in range(iterations + 1):
        d = _signed_distance(p, x, y)
        m = _model_columns(d, p[5], four, bg)
        sw = np.sqrt(wts)
        coef = _solve(m * sw[:, None], z * sw)
        f0 = m @ coef
        res = z - f0
        s = 1.4826 * float(np.median(np.abs(res[wts > 0]))) + 1e-12
        wts = 1.0 / (1.0 + (res / (3.0 * s)) ** 2)
        if it >= 2:
            bad = np.zeros(shape2[0] * shape2[1], bool)
            bad[flat] = np.abs(res) > 3.5 * s
            bad = ndimage.binary_dilation(bad.reshape(shape2)).ravel()[flat]
            wts[bad] = 0.0
        # d f / d d = (height) S' + (slope) S; the ellipse enters only through d
        step_, dstep = _blurred_step(d, p[5])
        dfdd = (four @ coef[3 : 3 + nf]) * dstep + (four @ coef[3 + nf :]) * step_
        jac = np.empty((len(z), 6))
        for k in range(5):
            pk = p.copy()
            pk[k] += eps[k]
            jac[:, k] = dfdd * (_signed_distance(pk, x, y) - d) / eps[k]
        pk = p.copy()
        pk[5] += eps[5]
        jac[:, 5] = (_model_columns(d, pk[5], four, bg) @ coef - f0) / eps[5]
        a = np.column_stack((jac, m)) * np.sqrt(wts)[:, None]
        if done or it == iterations:
            break
        step = _solve(a, res * np.sqrt(wts))[:6]
        big = max(abs(step[0]), abs(step[1]))
        if big > 0.5:
            step *= 0.5 / big
        p += step
        if not (p[5] > 0.2 and np.all(np.isfinite(p))):
            return None
        done = np.hypot(step[0], step[1]) < 1e-4
    good = wts > 0
    dof = int(good.sum()) - a.shape[1]
    if dof < 10 or not (0.3 < p[5] < 5.0):
        return None
    s2 = float(np.sum((res * np.sqrt(wts)) ** 2) / dof)
    cov = np.linalg.pinv(np.einsum("ki,kj->ij", a, a))[:2, :2] * s2
    std = float(np.sqrt(max(np.trace(cov), 0.0) / 2.0)) * _TEXTURE_STD_FACTOR
    qf = np.array([[p[2], p[3]], [p[3], p[4]]])
    evf = np.linalg.eigvalsh(qf)
    if not np.all(evf > 0):
        return None
    axes = 1.0 / np.sqrt(evf)
    return p[:2].copy(), std, (float(axes.max()), float(axes.min()))


def _solve(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Least squares by the column-scaled normal equations: small systems (a few hundred
    rows, ~30 columns), for which LAPACK's threaded solvers are slower than this by 10x on a
    loaded machine."""
    scale = np.sqrt(np.einsum("ij,ij->j", a, a))
    scale[scale == 0] = 1.0
    an = a / scale
    n = np.einsum("ki,kj->ij", an, an)
    rhs = np.einsum("ki,k->i", an, b)
    try:
        x = np.linalg.solve(n + 1e-12 * np.eye(len(n)), rhs)
    except np.linalg.LinAlgError:
        x = np.linalg.lstsq(an, b, rcond=None)[0]
    return x / scale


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
