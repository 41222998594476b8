"""Disparity correction (self-calibration, Wieneke 2005) and the sheet's thickness.

The laser sheet is never exactly on the target plane. Dewarped on a plane that is not the
sheet, the two cameras see the same particles at different grid positions: the disparity
``delta = (t_2 - t_1) z`` (grid px), ``t_c = (J_c^xy)^-1 J_c^z`` the shift of camera c's
dewarped image per mm of distance ``z`` from the plane. The dewarped images of the cameras
at the same instant are cross-correlated window by window and the correlation planes are
summed over the recording (ensemble), which gives the disparity even at low seeding; each
window's disparity is triangulated to a point of the sheet, outliers are removed (median
test), a plane ``z = a + b x + c y`` is fitted, and the measurement plane is moved onto it.
Repeated until the residual disparity is below a tolerance.

The ensemble disparity peak is the particles' auto-correlation peak spread along the
disparity direction by the distribution of the particles' depth in the sheet, weighted by
the light they scatter into both cameras, ``I^2 ~ exp(-16 z^2 / t^2)`` for a Gaussian sheet
of e^-2 thickness ``t``: a Gaussian of standard deviation ``t / sqrt(32)``. So
``t = sqrt(32) * sqrt(e^T (C_12 - (C_11 + C_22) / 2) e) / k`` with ``C`` the covariances of
the cross- and auto-correlation peaks, ``e`` the unit disparity direction and ``k`` the
disparity in grid px per mm of depth.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from ..errors import InputError
from ..validation import normalized_median_residual
from .geometry import (
    SheetFrame,
    inplane_jacobian,
    projection_jacobian,
    sheet_points,
    surface_basis,
    surface_gradient,
    surface_z,
)
from .process import StereoSetup, dewarp_function

__all__ = ["DisparityResult", "measure_disparity", "correct_disparity", "DisparityCorrection"]

log = logging.getLogger(__name__)


@dataclass(frozen=True, eq=False)
class DisparityResult:
    """Disparity of camera 2 relative to camera 1 per window (grid px), and the sheet.

    Attributes
    ----------
    x, y : window centres (grid px), shape (n,)
    dx, dy : disparity (grid px), shape (n,); NaN where no peak
    valid : bool (n,): kept by the median test
    z : depth of the sheet below each window's plane point (mm, sheet coordinates)
    sheet_xy : (n, 2) in-plane position of the triangulated sheet points (mm)
    thickness : the sheet's e^-2 thickness (mm) from the peak widths (median of windows)
    """

    x: np.ndarray
    y: np.ndarray
    dx: np.ndarray
    dy: np.ndarray
    valid: np.ndarray
    z: np.ndarray
    sheet_xy: np.ndarray
    thickness: float
    gain: np.ndarray          # |disparity| per mm of depth at each window (grid px / mm)

    @property
    def rms(self) -> float:
        """RMS of the valid disparities (grid px): systematic part and random error."""
        d2 = self.dx[self.valid] ** 2 + self.dy[self.valid] ** 2
        return float(np.sqrt(np.mean(d2))) if d2.size else float("nan")

    def _fit(self, quadratic: bool) -> np.ndarray:
        """Least-squares coefficients of the plane (3) or the quadratic surface (6, of
        :func:`.geometry.surface_basis`) through the valid sheet points (sheet
        coordinates), with a 3-sigma rejection."""
        basis = surface_basis(self.sheet_xy[:, 0], self.sheet_xy[:, 1])
        if not quadratic:
            basis = basis[:, :3]
        need = basis.shape[1] + (3 if quadratic else 0)
        keep = self.valid.copy()
        if keep.sum() < need:
            raise InputError(f"fewer than {need} windows gave a disparity: the cameras' images "
                             f"do not correlate (check the calibrations, the seeding and that "
                             f"the frames are of the same instant)")
        coef = np.zeros(basis.shape[1])
        for _ in range(5):
            coef, *_ = np.linalg.lstsq(basis[keep], self.z[keep], rcond=None)
            res = self.z - basis @ coef
            s = np.std(res[keep])
            new = self.valid & (np.abs(res) <= max(3 * s, 1e-9))
            if new.sum() < need or np.array_equal(new, keep):
                break
            keep = new
        return coef

    def fit_plane(self) -> tuple[float, float, float]:
        """``(a, b, c)`` of ``z = a + b x + c y`` through the valid sheet points (sheet
        coordinates), with a 3-sigma rejection."""
        a, b, c = self._fit(False)
        return float(a), float(b), float(c)

    def fit_surface(self) -> tuple[float, ...]:
        """The six coefficients of the quadratic surface ``z(x, y)``
        (:func:`.geometry.surface_basis`) through the valid sheet points, 3-sigma
        rejection."""
        return tuple(float(c) for c in self._fit(True))

    def systematic_of(self, quadratic: bool = False) -> float:
        """RMS over the valid windows of the disparity that the fitted plane (or quadratic
        surface) explains (grid px): what a correction would remove, free of the windows'
        random error."""
        coef = self._fit(quadratic)
        basis = surface_basis(self.sheet_xy[:, 0], self.sheet_xy[:, 1])[:, :len(coef)]
        d = self.gain * (basis @ coef)
        return float(np.sqrt(np.mean(d[self.valid] ** 2)))

    @property
    def systematic(self) -> float:
        """:meth:`systematic_of` the plane."""
        return self.systematic_of(False)


def _windows(shape, window: int, step: int):
    h, w = shape
    ys = np.arange(0, h - window + 1, step)
    xs = np.arange(0, w - window + 1, step)
    return ys, xs


def _gauss3(cm, c0, cp):
    lm, l0, lp = np.log(max(cm, 1e-30)), np.log(max(c0, 1e-30)), np.log(max(cp, 1e-30))
    den = 2 * (lm - 2 * l0 + lp)
    return 0.0 if den == 0 else (lm - lp) / den


def _peak(c: np.ndarray, radius: int):
    """Sub-pixel peak (dx, dy) of a centred correlation plane and its covariance (px²)
    from a quadratic fit of log C around it."""
    n = c.shape[0] // 2
    sub = c[n - radius:n + radius + 1, n - radius:n + radius + 1]
    iy, ix = np.unravel_index(int(np.argmax(sub)), sub.shape)
    iy += n - radius
    ix += n - radius
    if not (1 <= iy < c.shape[0] - 1 and 1 <= ix < c.shape[1] - 1) or c[iy, ix] <= 0:
        return np.nan, np.nan, None
    dy = iy - n + _gauss3(c[iy - 1, ix], c[iy, ix], c[iy + 1, ix])
    dx = ix - n + _gauss3(c[iy, ix - 1], c[iy, ix], c[iy, ix + 1])
    return dx, dy, _peak_covariance(c, iy, ix)


def _peak_covariance(c: np.ndarray, iy: int, ix: int, r: int = 4) -> np.ndarray | None:
    top = c[iy, ix]
    y0, y1 = max(iy - r, 0), min(iy + r + 1, c.shape[0])
    x0, x1 = max(ix - r, 0), min(ix + r + 1, c.shape[1])
    yy, xx = np.mgrid[y0:y1, x0:x1]
    vals = c[y0:y1, x0:x1]
    use = vals > 0.2 * top
    if use.sum() < 6:
        return None
    x = (xx[use] - ix).astype(float)
    y = (yy[use] - iy).astype(float)
    a = np.column_stack((np.ones_like(x), x, y, x * x, x * y, y * y))
    wts = vals[use] / top  # favour the core of the peak
    coef, *_ = np.linalg.lstsq(a * wts[:, None], np.log(vals[use] / top) * wts, rcond=None)
    # log C = c0 + ... - 1/2 [x y] P [x y]^T  with P the inverse covariance
    p = -np.array([[2 * coef[3], coef[4]], [coef[4], 2 * coef[5]]])
    if np.linalg.det(p) <= 0 or p[0, 0] <= 0:
        return None
    return np.linalg.inv(p)


def _median_test(dx, dy, shape, threshold=2.0, eps=0.1):
    """Normalized median test (Westerweel & Scarano 2005, the package's own) on a (ny, nx)
    window field: True where the disparity is kept."""
    fx = dx.reshape(shape)
    fy = dy.reshape(shape)
    ok = np.isfinite(fx) & np.isfinite(fy)
    res = normalized_median_residual(np.where(ok, fx, 0.0), np.where(ok, fy, 0.0),
                                     radius=1, eps=eps, valid=ok)
    # a window without valid neighbours (NaN residual) is kept when it has a peak
    return (ok & ~(res > threshold)).ravel()


def measure_disparity(setup: StereoSetup, frames: Sequence[Sequence[np.ndarray]], *,
                      window: int = 64, step: int = 32, search: int | None = None,
                      cameras: tuple[int, int] = (0, 1), runtime=None) -> DisparityResult:
    """Ensemble disparity between two cameras' dewarped images of the same instants.

    ``frames[camera]`` is a sequence of images (the same instants for every camera);
    the dewarping runs on ``runtime``'s OpenCL device when given, else with scipy."""
    c1, c2 = cameras
    if len(frames[c1]) != len(frames[c2]) or len(frames[c1]) == 0:
        raise InputError(f"the disparity needs images of the same instants from both cameras; "
                         f"got {len(frames[c1])} and {len(frames[c2])} images")
    search = window // 4 if search is None else int(search)
    grid = setup.grid
    ys, xs = _windows(grid.shape, window, step)
    if len(ys) < 2 or len(xs) < 2:
        raise InputError(f"the common grid {grid.shape} is too small for {window} px "
                         f"disparity windows")
    outside = setup.outside()
    n = len(ys) * len(xs)
    cross = np.zeros((n, window, window))
    auto1 = np.zeros_like(cross)
    auto2 = np.zeros_like(cross)
    blocked = np.zeros(n, bool)
    for k, (y0, x0) in enumerate((y, x) for y in ys for x in xs):
        blocked[k] = outside[y0:y0 + window, x0:x0 + window].any()
    dewarp = dewarp_function(setup, runtime)
    for fa, fb in zip(frames[c1], frames[c2], strict=True):
        d1 = dewarp(c1, fa)
        d2 = dewarp(c2, fb)
        w1 = np.stack([d1[y:y + window, x:x + window] for y in ys for x in xs]).astype(float)
        w2 = np.stack([d2[y:y + window, x:x + window] for y in ys for x in xs]).astype(float)
        w1 -= w1.mean(axis=(1, 2), keepdims=True)
        w2 -= w2.mean(axis=(1, 2), keepdims=True)
        f1 = np.fft.rfft2(w1)
        f2 = np.fft.rfft2(w2)
        cross += np.fft.irfft2(np.conj(f1) * f2, s=(window, window))
        auto1 += np.fft.irfft2(np.abs(f1) ** 2, s=(window, window))
        auto2 += np.fft.irfft2(np.abs(f2) ** 2, s=(window, window))
    cross = np.fft.fftshift(cross, axes=(1, 2))
    auto1 = np.fft.fftshift(auto1, axes=(1, 2))
    auto2 = np.fft.fftshift(auto2, axes=(1, 2))
    dx = np.full(n, np.nan)
    dy = np.full(n, np.nan)
    widths = np.full(n, np.nan)
    cy = (ys + (window - 1) / 2.0)
    cx = (xs + (window - 1) / 2.0)
    wy, wx = np.meshgrid(cy, cx, indexing="ij")
    wx, wy = wx.ravel(), wy.ravel()
    # the shift per mm of depth of each camera's dewarped image, at the window centres
    pts = sheet_points(grid, setup.surface, wx, wy)
    t = []
    grad = (None if setup.surface is None else
            surface_gradient(setup.surface, pts[:, 0], pts[:, 1]))
    for c in (c1, c2):
        jac = projection_jacobian(setup.models[c], pts, frame=setup.frame)
        t.append(np.linalg.solve(inplane_jacobian(jac, grad), jac[:, :, 2:3])[:, :, 0]
                 / grid.spacing)
    dt = t[1] - t[0]                          # grid px per mm of depth, (n, 2)
    k = np.linalg.norm(dt, axis=1)
    e = dt / k[:, None]
    for i in range(n):
        if blocked[i]:
            continue
        dx[i], dy[i], cov = _peak(cross[i], search)
        _, _, cov1 = _peak(auto1[i], 2)
        _, _, cov2 = _peak(auto2[i], 2)
        if cov is not None and cov1 is not None and cov2 is not None:
            spread = e[i] @ (cov - 0.5 * (cov1 + cov2)) @ e[i]
            widths[i] = np.sqrt(32.0 * max(spread, 0.0)) / k[i]
    valid = _median_test(dx, dy, (len(ys), len(xs))) & np.isfinite(dx)
    d = np.column_stack((dx, dy))
    z = np.einsum("ij,ij->i", np.nan_to_num(d), dt) / k**2          # least squares on the line
    # depths are measured from the current sheet surface
    sheet_xy = pts[:, :2] + grid.spacing * (-0.5 * np.nan_to_num(d) - t[0] * z[:, None])
    thick = widths[valid & np.isfinite(widths)]
    return DisparityResult(wx, wy, dx, dy, valid, z, sheet_xy,
                           float(np.median(thick)) if thick.size else float("nan"), k)


@dataclass(frozen=True, eq=False)
class DisparityCorrection:
    """What the disparity correction found: the corrected setup and its log."""

    setup: StereoSetup
    plane: tuple[float, float, float]     # Z = a + b X + c Y (world, mm)
    residual: float                       # systematic RMS disparity after (grid px)
    initial: float                        # systematic RMS disparity before (grid px)
    scatter: float                        # RMS of the windows' disparities after (grid px)
    thickness: float                      # mm
    iterations: int
    history: list[dict] = field(default_factory=list)

    @property
    def surface(self) -> tuple[float, ...] | None:
        """The smooth surface fitted beside the plane (``surface=True``): six coefficients
        of :func:`.geometry.surface_basis` in the corrected frame (the setup's), else
        None."""
        s = self.setup.surface
        return None if s is None else tuple(float(c) for c in s)

    def surface_deviation(self) -> float:
        """The largest distance (mm) of the fitted surface from the plane over the grid."""
        if self.surface is None:
            return 0.0
        pts = self.setup.grid.points()
        return float(np.max(np.abs(surface_z(self.surface, pts[:, 0], pts[:, 1]))))

    def describe(self) -> str:
        a, b, c = self.plane
        smooth = ("" if self.surface is None else
                  f"; smooth surface up to {self.surface_deviation():.3f} mm off the plane")
        return (f"sheet plane Z = {a:.4f} + {b:.5f} X + {c:.5f} Y mm{smooth}; disparity "
                f"{self.initial:.3f} -> {self.residual:.3f} px in {self.iterations} "
                f"iteration(s) (window scatter {self.scatter:.3f} px); thickness "
                f"{self.thickness:.3f} mm")


def correct_disparity(setup: StereoSetup, frames: Sequence[Sequence[np.ndarray]], *,
                      tolerance: float = 0.1, max_iterations: int = 6, window: int = 64,
                      step: int = 32, progress: Callable[[str], None] | None = None,
                      runtime=None, surface: bool = False) -> DisparityCorrection:
    """Move the measurement plane onto the laser sheet until the systematic disparity
    (:attr:`DisparityResult.systematic`, grid px) is below ``tolerance``.
    ``frames[camera]`` are images of the same instants; ``runtime`` as in
    :func:`measure_disparity`. A correction that ends above ``max(1, 10 tolerance)`` px
    (the views disagree: calibrations of different world frames, frames of different
    instants) raises :class:`~pairs_cl.errors.InputError`; between the two, a warning.
    ``surface=True``: then fit a smooth (quadratic) surface of
    the sheet beside the plane, the dewarping moved onto it, until the disparity the
    surface explains is below ``tolerance``."""
    history = []

    def measure(s):
        return measure_disparity(s, frames, window=window, step=step, runtime=runtime)

    def log_step(it, what, residual, result):
        entry = {"iteration": it, "plane": setup.frame.plane(), "residual_px": residual,
                 "scatter_px": result.rms, "valid": int(result.valid.sum()),
                 "thickness_mm": result.thickness, "fit": what}
        history.append(entry)
        msg = (f"disparity iteration {it} ({what}): plane Z = {entry['plane'][0]:.4f} + "
               f"{entry['plane'][1]:.5f} X + {entry['plane'][2]:.5f} Y, residual "
               f"{residual:.3f} px")
        log.info(msg)
        if progress is not None:
            progress(msg)

    result = measure(setup)
    initial = result.systematic_of(surface)
    residual = result.systematic
    it = 0
    while it < max_iterations and not residual < tolerance:
        a, b, c = result.fit_plane()
        setup = setup.moved_to(setup.frame.compose(SheetFrame.from_plane(a, b, c)))
        it += 1
        result = measure(setup)
        residual = result.systematic
        log_step(it, "plane", residual, result)
    if surface:
        coef = np.zeros(6)
        residual = result.systematic_of(True)
        n = 0
        while n < max_iterations and not residual < tolerance:
            coef = coef + np.asarray(result.fit_surface())
            setup = setup.moved_to(setup.frame, coef)
            it += 1
            n += 1
            result = measure(setup)
            residual = result.systematic_of(True)
            log_step(it, "surface", residual, result)
    if not residual < tolerance:
        if not residual < max(1.0, 10 * tolerance):
            raise InputError(
                f"the disparity correction did not converge ({initial:.2f} -> {residual:.2f} px "
                f"after {it} iterations, tolerance {tolerance:g} px): check that the cameras' "
                f"calibrations share one world frame and that the frames are of the same "
                f"instants")
        log.warning("disparity correction stopped after %d iterations at %.3f px (tolerance "
                    "%.3f px)", it, residual, tolerance)
    return DisparityCorrection(setup, setup.frame.plane(), residual, initial, result.rms,
                               result.thickness, it, history)
