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
from .geometry import CameraModel, PlaneGrid, SheetFrame, projection_jacobian

__all__ = ["CameraMap", "camera_map", "dewarp"]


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
               frame: SheetFrame | None = None) -> CameraMap:
    """The positions and derivatives of ``grid`` in one camera (``image_shape`` = (h, w))."""
    frame = frame or SheetFrame()
    pts = grid.points()
    uv = model.project(frame.to_world(pts))
    if not np.all(np.isfinite(uv)):
        raise InputError("the camera model gave non-finite image positions on the grid")
    h, w = image_shape
    u = uv[:, 0].reshape(grid.shape)
    v = uv[:, 1].reshape(grid.shape)
    outside = (u < 1) | (u > w - 2) | (v < 1) | (v > h - 2)
    jac = projection_jacobian(model, pts, frame=frame).reshape(*grid.shape, 2, 3)
    return CameraMap(u, v, jac, outside, (int(h), int(w)))


def dewarp(image: np.ndarray, cmap: CameraMap, *, order: int = 3) -> np.ndarray:
    """Resample ``image`` on the grid of ``cmap`` (cubic B-spline by default); float32,
    0 outside the camera's view."""
    img = np.asarray(image)
    if img.shape != cmap.image_shape:
        raise InputError(f"an image of shape {img.shape} was given for a camera whose images "
                         f"are {cmap.image_shape}")
    out = ndimage.map_coordinates(img.astype(np.float32, copy=False), [cmap.v, cmap.u],
                                  order=order, mode="constant", cval=0.0, prefilter=order > 1)
    out[cmap.outside] = 0.0
    return out.astype(np.float32, copy=False)
