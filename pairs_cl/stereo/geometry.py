"""The geometry of a stereo measurement: the measurement plane, the common physical grid
and the cameras' mappings from it.

World coordinates ``(X, Y, Z)`` are the calibration's (mm, the target plane at the
reference position is ``Z = 0``). The measurement plane (the laser sheet) is a rigid frame
``S`` of the world: sheet coordinates ``(x, y, z)`` map to world by ``X = R x + t``; at first
it is the target plane (``R = I``, ``t = 0``), and the disparity correction moves it onto
the sheet. The common grid lies in the sheet's ``z = 0``: column ``j``, row ``i`` is the
point ``(x0 + j s, y0 + i s, 0)`` — so grid rows run along +y, as image rows run
downwards; ``y`` is the calibration's ``Y`` axis, whichever way it points in the lab.

A camera model is anything with ``project(world_xyz (n, 3)) -> image_xy (n, 2)`` and
``back_project(image_xy, z) -> world_xyz`` (every model of :mod:`pairs_cl.calvi`); image
points are ``(u, v)`` = (column, row) px, pixel (0, 0) centred at (0, 0).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from ..errors import InputError

__all__ = ["CameraModel", "SheetFrame", "PlaneGrid", "common_grid", "projection_jacobian",
           "camera_scale", "own_spacing", "surface_basis", "surface_z", "surface_gradient",
           "inplane_jacobian", "sheet_points"]


class CameraModel(Protocol):
    """What stereo needs of a calibrated camera."""

    def project(self, world_xyz: np.ndarray) -> np.ndarray: ...

    def back_project(self, image_xy: np.ndarray, z: float | np.ndarray) -> np.ndarray: ...


def _rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotation taking unit vector ``a`` to unit vector ``b`` (Rodrigues)."""
    v = np.cross(a, b)
    c = float(np.dot(a, b))
    s = float(np.linalg.norm(v))
    if s < 1e-15:
        return np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
    k = v / s
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + s * kx + (1 - c) * kx @ kx


@dataclass(frozen=True)
class SheetFrame:
    """The measurement plane as a rigid frame of the world: ``X = rotation @ x + origin``."""

    rotation: np.ndarray = field(default_factory=lambda: np.eye(3))
    origin: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self):
        r = np.asarray(self.rotation, float).reshape(3, 3)
        if not np.allclose(r @ r.T, np.eye(3), atol=1e-9) or np.linalg.det(r) < 0:
            raise InputError("SheetFrame.rotation must be a proper rotation matrix")
        object.__setattr__(self, "rotation", r)
        object.__setattr__(self, "origin", np.asarray(self.origin, float).reshape(3))

    @classmethod
    def from_plane(cls, a: float, b: float, c: float) -> SheetFrame:
        """The frame of the world plane ``Z = a + b X + c Y``: its z axis along the plane's
        normal (the component along +Z positive), its origin above world (0, 0)."""
        n = np.array([-b, -c, 1.0])
        n /= np.linalg.norm(n)
        return cls(_rotation_between(np.array([0.0, 0.0, 1.0]), n), np.array([0.0, 0.0, a]))

    def to_world(self, xyz: np.ndarray) -> np.ndarray:
        return np.asarray(xyz, float) @ self.rotation.T + self.origin

    def from_world(self, world: np.ndarray) -> np.ndarray:
        return (np.asarray(world, float) - self.origin) @ self.rotation

    def compose(self, inner: SheetFrame) -> SheetFrame:
        """The frame whose coordinates are ``inner``'s, ``inner`` given in this frame."""
        return SheetFrame(self.rotation @ inner.rotation,
                          self.rotation @ inner.origin + self.origin)

    def plane(self) -> tuple[float, float, float]:
        """``(a, b, c)`` of the world plane ``Z = a + b X + c Y`` holding the frame's z = 0."""
        n = self.rotation[:, 2]
        if abs(n[2]) < 1e-12:
            raise InputError("the measurement plane is perpendicular to the target plane")
        b, c = -n[0] / n[2], -n[1] / n[2]
        a = self.origin[2] - b * self.origin[0] - c * self.origin[1]
        return float(a), float(b), float(c)

    def to_dict(self) -> dict[str, Any]:
        return {"rotation": self.rotation.tolist(), "origin": self.origin.tolist()}


@dataclass(frozen=True)
class PlaneGrid:
    """A regular grid of the sheet plane: ``x0 + j * spacing``, ``y0 + i * spacing`` (mm)."""

    x0: float
    y0: float
    spacing: float
    shape: tuple[int, int]  # (rows, columns)

    def __post_init__(self):
        if not (self.spacing > 0 and np.isfinite(self.spacing)):
            raise InputError(f"grid spacing must be a positive number of mm; got {self.spacing}")
        if min(self.shape) < 8:
            raise InputError(f"the common grid of shape {self.shape} is too small: the "
                             f"cameras' views overlap too little on the measurement plane")

    @property
    def x(self) -> np.ndarray:
        return self.x0 + self.spacing * np.arange(self.shape[1])

    @property
    def y(self) -> np.ndarray:
        return self.y0 + self.spacing * np.arange(self.shape[0])

    def points(self, px: np.ndarray | None = None, py: np.ndarray | None = None) -> np.ndarray:
        """Sheet points (n, 3) at grid-pixel positions ``px`` (columns), ``py`` (rows), all
        grid nodes by default (row-major)."""
        if px is None:
            py, px = np.meshgrid(np.arange(self.shape[0]), np.arange(self.shape[1]),
                                 indexing="ij")
        px = np.asarray(px, float).ravel()
        py = np.asarray(py, float).ravel()
        return np.column_stack((self.x0 + self.spacing * px, self.y0 + self.spacing * py,
                                np.zeros(px.size)))

    def to_dict(self) -> dict[str, Any]:
        return {"x0": self.x0, "y0": self.y0, "spacing": self.spacing, "shape": list(self.shape)}


def surface_basis(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """The quadratic basis ``(1, x, y, x^2, x y, y^2)`` of a smooth sheet surface at sheet
    points (mm), shape (n, 6)."""
    x = np.asarray(x, float).ravel()
    y = np.asarray(y, float).ravel()
    return np.column_stack((np.ones_like(x), x, y, x * x, x * y, y * y))


def surface_z(surface, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """The height ``z`` (mm, sheet coordinates) of the surface with coefficients
    ``surface`` (six, of :func:`surface_basis`; None: the plane ``z = 0``) at (x, y)."""
    if surface is None:
        return np.zeros(np.size(x))
    return surface_basis(x, y) @ np.asarray(surface, float)


def surface_gradient(surface, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """``(dz/dx, dz/dy)`` of the surface (:func:`surface_z`) at (x, y), shape (n, 2)."""
    x = np.asarray(x, float).ravel()
    y = np.asarray(y, float).ravel()
    if surface is None:
        return np.zeros((x.size, 2))
    c = np.asarray(surface, float)
    return np.column_stack((c[1] + 2 * c[3] * x + c[4] * y, c[2] + c[4] * x + 2 * c[5] * y))


def inplane_jacobian(jacobian: np.ndarray, gradient: np.ndarray | None) -> np.ndarray:
    """The derivative (..., 2, 2) of a camera's image position along the sheet surface with
    respect to (x, y): ``J^xy + J^z grad(z)`` (``J^xy`` on the plane, ``gradient`` None)."""
    jac = np.asarray(jacobian, float)
    if gradient is None:
        return jac[..., :2]
    return jac[..., :2] + jac[..., 2:3] * np.asarray(gradient, float)[..., None, :]


def sheet_points(grid: PlaneGrid, surface=None, px=None, py=None) -> np.ndarray:
    """The grid's points (n, 3) in sheet coordinates, on ``surface`` (:func:`surface_z`)
    when given, else on the plane ``z = 0``; ``px``, ``py`` as in :meth:`PlaneGrid.points`."""
    pts = grid.points(px, py)
    if surface is not None:
        pts[:, 2] = surface_z(surface, pts[:, 0], pts[:, 1])
    return pts


def projection_jacobian(model: CameraModel, world: np.ndarray, *, step: float = 1e-3,
                        frame: SheetFrame | None = None) -> np.ndarray:
    """``d(u, v) / d(x, y, z)`` (px/mm) of ``model`` at points (n, 3), by central
    differences (any model); with ``frame``, the points and derivatives are in sheet
    coordinates. Returns (n, 2, 3)."""
    frame = frame or SheetFrame()
    pts = np.asarray(world, float).reshape(-1, 3)
    jac = np.empty((len(pts), 2, 3))
    for k in range(3):
        d = np.zeros(3)
        d[k] = step
        hi = model.project(frame.to_world(pts + d))
        lo = model.project(frame.to_world(pts - d))
        jac[:, :, k] = (hi - lo) / (2 * step)
    return jac


def camera_scale(model: CameraModel, point: np.ndarray, frame: SheetFrame | None = None) -> float:
    """The camera's resolution (px/mm) on the sheet plane at ``point``: the square root
    of the area magnification of the in-plane mapping."""
    j = projection_jacobian(model, np.asarray(point, float).reshape(1, 3), frame=frame)[0]
    return float(np.sqrt(abs(np.linalg.det(j[:, :2]))))


def own_spacing(models: Sequence[CameraModel], centre, frame: SheetFrame | None = None) -> float:
    """The cameras' own grid spacing (mm) at the sheet point ``centre`` = (x, y): the mean
    of their mm/px there (a dewarped image of that spacing has about as many pixels as a
    camera image)."""
    point = np.array([[float(centre[0]), float(centre[1]), 0.0]])
    return float(np.mean([1.0 / camera_scale(m, point, frame) for m in models]))


def _footprint(model: CameraModel, size: tuple[int, int], frame: SheetFrame,
               n: int = 16) -> np.ndarray:
    """The image border of a camera (``size`` = (width, height)) on the sheet plane:
    sheet (x, y) points (4n, 2)."""
    w, h = size
    t = np.linspace(0, 1, n, endpoint=False)
    border = np.concatenate([
        np.column_stack((t * (w - 1), np.zeros(n))),
        np.column_stack((np.full(n, w - 1.0), t * (h - 1))),
        np.column_stack(((1 - t) * (w - 1), np.full(n, h - 1.0))),
        np.column_stack((np.zeros(n), (1 - t) * (h - 1))),
    ])
    if np.allclose(frame.rotation, np.eye(3)) and np.allclose(frame.origin, 0):
        world = model.back_project(border, 0.0)
        return world[:, :2]
    # a moved sheet: intersect the lines of sight with it by a few Newton steps on z
    z = np.full(len(border), frame.origin[2])
    a, b, c = frame.plane()
    for _ in range(20):
        world = model.back_project(border, z)
        z_new = a + b * world[:, 0] + c * world[:, 1]
        if np.max(np.abs(z_new - z)) < 1e-9:
            break
        z = z_new
    return frame.from_world(world)[:, :2]


def _outside(model: CameraModel, size: tuple[int, int], sheet_xy: np.ndarray,
             frame: SheetFrame) -> np.ndarray:
    pts = np.column_stack((sheet_xy, np.zeros(len(sheet_xy))))
    uv = model.project(frame.to_world(pts))
    w, h = size
    return ~((uv[:, 0] >= 0) & (uv[:, 0] <= w - 1) & (uv[:, 1] >= 0) & (uv[:, 1] <= h - 1))


def _shrink_to_view(box, models, image_sizes, frame, n: int = 32, steps: int = 400):
    """Shrink ``box`` = [x_min, x_max, y_min, y_max] side by side until its border is seen
    by every camera (footprints are convex-ish quadrilaterals: lines stay lines under a
    pinhole, and distortion bends them slightly)."""
    box = list(box)
    for _ in range(steps):
        t = np.linspace(0, 1, n)
        sides = {
            0: np.column_stack((np.full(n, box[0]), box[2] + t * (box[3] - box[2]))),
            1: np.column_stack((np.full(n, box[1]), box[2] + t * (box[3] - box[2]))),
            2: np.column_stack((box[0] + t * (box[1] - box[0]), np.full(n, box[2]))),
            3: np.column_stack((box[0] + t * (box[1] - box[0]), np.full(n, box[3]))),
        }
        bad = [k for k, pts in sides.items()
               if any(_outside(m, s, pts, frame).any()
                      for m, s in zip(models, image_sizes, strict=True))]
        if not bad:
            return box
        dx = 0.0025 * (box[1] - box[0])
        dy = 0.0025 * (box[3] - box[2])
        for k in bad:
            box[k] += (dx, -dx, dy, -dy)[k]
        if box[1] <= box[0] or box[3] <= box[2]:
            break
    raise InputError("the cameras' views do not overlap on the measurement plane; check "
                     "that both calibrations use the same world frame")


def common_grid(models: Sequence[CameraModel], image_sizes: Sequence[tuple[int, int]], *,
                frame: SheetFrame | None = None, spacing: float | None = None,
                region: tuple[float, float, float, float] | None = None,
                margin: float = 0.02) -> PlaneGrid:
    """The grid of the sheet plane seen by every camera.

    Parameters
    ----------
    models : camera models, one per camera
    image_sizes : (width, height) px of each camera's images
    frame : the measurement plane (default the target plane ``Z = 0``)
    spacing : mm per grid pixel; default the mean of the cameras' own mm/px at the centre
        of the overlap (so a dewarped image has about as many pixels as a camera image)
    region : (x_min, x_max, y_min, y_max) mm, default the cameras' common view less a
        ``margin`` (fraction of its size) on each side
    """
    frame = frame or SheetFrame()
    boxes = []
    for model, size in zip(models, image_sizes, strict=True):
        fp = _footprint(model, size, frame)
        if not np.all(np.isfinite(fp)):
            raise InputError("a camera's view does not reach the measurement plane")
        boxes.append((fp[:, 0].min(), fp[:, 0].max(), fp[:, 1].min(), fp[:, 1].max()))
    boxes = np.array(boxes)
    common = [boxes[:, 0].max(), boxes[:, 1].min(), boxes[:, 2].max(), boxes[:, 3].min()]
    if common[1] <= common[0] or common[3] <= common[2]:
        raise InputError("the cameras' views do not overlap on the measurement plane; "
                         "check that both calibrations use the same world frame")
    common = _shrink_to_view(common, models, image_sizes, frame)
    if region is None:
        mx = margin * (common[1] - common[0])
        my = margin * (common[3] - common[2])
        region = (common[0] + mx, common[1] - mx, common[2] + my, common[3] - my)
    else:
        x_min, x_max, y_min, y_max = (float(r) for r in region)
        if not (x_min < x_max and y_min < y_max):
            raise InputError(f"region must be (x_min, x_max, y_min, y_max) with min < max; "
                             f"got {region}")
        tol = 1e-6
        if (x_min < common[0] - tol or x_max > common[1] + tol or y_min < common[2] - tol
                or y_max > common[3] + tol):
            raise InputError(
                f"the region {tuple(round(r, 3) for r in region)} mm is not seen by every "
                f"camera; the common view is x {common[0]:.3f}..{common[1]:.3f}, "
                f"y {common[2]:.3f}..{common[3]:.3f} mm")
        region = (x_min, x_max, y_min, y_max)
    if spacing is None:
        spacing = own_spacing(models, (0.5 * (region[0] + region[1]),
                                       0.5 * (region[2] + region[3])), frame)
    nx = int(np.floor((region[1] - region[0]) / spacing)) + 1
    ny = int(np.floor((region[3] - region[2]) / spacing)) + 1
    return PlaneGrid(float(region[0]), float(region[2]), float(spacing), (ny, nx))
