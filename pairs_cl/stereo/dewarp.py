"""Dewarping (mapping): a camera's image resampled on the common grid of the sheet plane.

``dewarped[i, j] = image(P(S(x0 + j s, y0 + i s, 0)))`` with ``P`` the camera model and
``S`` the sheet frame. The positions are computed once per camera and grid
(:class:`CameraMap`) and reused for every frame; grid points the camera does not see are
marked in ``CameraMap.outside``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from ..errors import InputError
from .geometry import (
    CameraModel,
    PlaneGrid,
    SheetFrame,
    projection_jacobian,
    sheet_points,
    surface_z,
)

__all__ = ["CameraMap", "camera_map", "shifted_map", "dewarp", "Dewarper"]


@dataclass(frozen=True, eq=False)
class CameraMap:
    """Where each node of a grid falls in one camera's image, and the mapping's derivative.

    Attributes
    ----------
    u, v : ndarray (rows, cols)
        Image column and row (px) of each grid node.
    jacobian : ndarray (rows, cols, 2, 3)
        ``d(u, v) / d(x, y, z)`` (px/mm) in sheet coordinates at each node.
    outside : ndarray of bool (rows, cols)
        Nodes outside the camera's image (less one pixel of interpolation support).
    image_shape : (height, width) of the camera's images
    """

    u: np.ndarray
    v: np.ndarray
    jacobian: np.ndarray
    outside: np.ndarray
    image_shape: tuple[int, int]


def camera_map(model: CameraModel, grid: PlaneGrid, image_shape: tuple[int, int], *,
               frame: SheetFrame | None = None, surface=None) -> CameraMap:
    """The positions and derivatives of ``grid`` in one camera (``image_shape`` = (h, w)),
    on the sheet plane or on a smooth ``surface`` of it (:func:`.geometry.surface_z`)."""
    frame = frame or SheetFrame()
    pts = sheet_points(grid, surface)
    uv = model.project(frame.to_world(pts))
    if not np.all(np.isfinite(uv)):
        raise InputError("the camera model gave non-finite image positions on the grid")
    h, w = image_shape
    u = uv[:, 0].reshape(grid.shape)
    v = uv[:, 1].reshape(grid.shape)
    outside = (u < 1) | (u > w - 2) | (v < 1) | (v > h - 2)
    jac = projection_jacobian(model, pts, frame=frame).reshape(*grid.shape, 2, 3)
    return CameraMap(u, v, jac, outside, (int(h), int(w)))


def shifted_map(model: CameraModel, grid: PlaneGrid, cmap: CameraMap, shift_x: np.ndarray,
                shift_y: np.ndarray, *, frame: SheetFrame | None = None,
                surface=None) -> CameraMap:
    """``cmap`` with each grid node moved by (``shift_x``, ``shift_y``) mm in the sheet plane
    (arrays of the grid's shape; on ``surface`` when given): the image positions of the
    moved points, exactly projected; the derivatives are ``cmap``'s (the unmoved nodes')."""
    frame = frame or SheetFrame()
    pts = grid.points()
    pts[:, 0] += np.asarray(shift_x, float).ravel()
    pts[:, 1] += np.asarray(shift_y, float).ravel()
    if surface is not None:
        pts[:, 2] = surface_z(surface, pts[:, 0], pts[:, 1])
    uv = model.project(frame.to_world(pts))
    if not np.all(np.isfinite(uv)):
        raise InputError("the camera model gave non-finite image positions on the grid")
    h, w = cmap.image_shape
    u = uv[:, 0].reshape(grid.shape)
    v = uv[:, 1].reshape(grid.shape)
    outside = cmap.outside | (u < 1) | (u > w - 2) | (v < 1) | (v > h - 2)
    return CameraMap(u, v, cmap.jacobian, outside, cmap.image_shape)


def _check_image(img: np.ndarray, cmap: CameraMap) -> None:
    if img.shape != cmap.image_shape:
        raise InputError(f"an image of shape {img.shape} was given for a camera whose images "
                         f"are {cmap.image_shape}")


class Dewarper:
    """Dewarping on the OpenCL device: the image's interpolation coefficients
    (``prefilter.cl``) sampled at the grid's positions by ``interpolate.cl``'s ``remap``
    kernel, with the engine's interpolation kinds (default cubic B-spline).

    ``Dewarper(runtime, cmap)(image)`` -> float32 (rows, cols), 0 outside the view. The
    positions are uploaded once; each call uploads one image and reads one grid back.
    ``Dewarper(...)(image, other)`` samples at the positions of ``other``, a map of the same
    grid and camera (:func:`shifted_map`), uploaded for that call.
    """

    def __init__(self, runtime, cmap: CameraMap, kind: str = "bspline3"):
        from ..interpolation import (
            LOCAL_X,
            Prefilter,
            interpolation_kind,
            interpolation_program,
        )

        self.rt = runtime
        self.cmap = cmap
        self.kind = kind
        self._in_place = None       # the in-place prefilter of :meth:`coefficients`
        h, w = cmap.image_shape
        self._prefilter = Prefilter(runtime, (h, w), kind)
        prog = interpolation_program(runtime, (h, w), interpolation_kind(kind).defines())
        self._kernel = runtime.cl.Kernel(prog, "remap")
        self._n = int(cmap.u.size)
        self._mx = runtime.to_device(cmap.u.astype(np.float32).ravel())
        self._my = runtime.to_device(cmap.v.astype(np.float32).ravel())
        self._image = runtime.empty(4 * h * w)
        self._out = runtime.empty(4 * self._n)
        self._global = (-(-self._n // LOCAL_X) * LOCAL_X,)
        self._local = (LOCAL_X,)

    def __call__(self, image: np.ndarray, cmap: CameraMap | None = None) -> np.ndarray:
        img = np.asarray(image)
        _check_image(img, self.cmap)
        self.rt.write_as(self._image, img)
        return self.sample(self._prefilter(self._image), cmap)

    def coefficients(self, image: np.ndarray):
        """A device buffer of its own holding ``image``'s interpolation coefficients, to be
        sampled again and again (:meth:`sample`; the warping approach)."""
        from ..interpolation import Prefilter

        img = np.asarray(image)
        _check_image(img, self.cmap)
        if self._in_place is None:
            self._in_place = Prefilter(self.rt, self.cmap.image_shape, self.kind,
                                       in_place=True)
        buf = self.rt.empty(4 * img.size)
        self.rt.write_as(buf, img)
        return self._in_place(buf)

    def sample(self, coef, cmap: CameraMap | None = None) -> np.ndarray:
        """The coefficients ``coef`` (a device buffer) sampled at the positions of ``cmap``
        (default the camera's map)."""
        mx, my = self._mx, self._my
        if cmap is not None and cmap is not self.cmap:
            if cmap.u.shape != self.cmap.u.shape or cmap.image_shape != self.cmap.image_shape:
                raise ValueError("Dewarper: the other map is of another grid or camera")
            mx = self.rt.to_device(cmap.u.astype(np.float32).ravel())
            my = self.rt.to_device(cmap.v.astype(np.float32).ravel())
        cmap = cmap or self.cmap
        self._kernel(self.rt.queue, self._global, self._local, coef, mx, my,
                     self._out, np.int32(self._n))
        out = self.rt.read(self._out, cmap.u.shape)
        out[cmap.outside] = 0.0
        return out


def dewarp(image: np.ndarray, cmap: CameraMap, *, order: int = 3) -> np.ndarray:
    """Resample ``image`` on the grid of ``cmap`` with scipy (cubic B-spline by default;
    the reference of :class:`Dewarper`); float32, 0 outside the camera's view."""
    img = np.asarray(image)
    _check_image(img, cmap)
    out = ndimage.map_coordinates(img.astype(np.float32, copy=False), [cmap.v, cmap.u],
                                  order=order, mode="constant", cval=0.0, prefilter=order > 1)
    out[cmap.outside] = 0.0
    return out.astype(np.float32, copy=False)
