"""The warping approach (the paper's): the 2C engine's own image deformation, at every
pass after the first, samples each camera's *original* images through the mapping.

With dewarping (the default) each camera's frames are resampled once on the grid of the
sheet plane and the engine then deforms those dewarped images by its predictor: two
interpolations in a row. Here the engine's ``_deform`` step is replaced: at a pass with a
predictor ``(u, v)`` (grid px, the engine's own dense predictor of the previous pass's
field), frame A is sampled at the camera's image positions of the grid nodes moved by
``-(u, v) / 2`` and frame B of ``+(u, v) / 2``, in one interpolation of the original
image on the device (:class:`.dewarp.Dewarper`, with the pass's image interpolation, as
the engine's own deformation: ``accurate`` B-spline 3, then B-spline 7 at its last two
passes; each frame is prefiltered once per kind). The image positions of the moved nodes
come from the camera's map of the grid (exactly projected once, with a margin),
interpolated bilinearly (:class:`MovedMaps`:
the map is smooth on the scale of a grid pixel, so this equals the exact projection to
3e-5 px, at a fifth of its cost: 36 against 170 ms for a 512 px camera). The
first pass correlates the plainly dewarped frames; everything else (predictor, validation,
filter, uncertainty) is the engine's, unchanged. Measured against dewarping in
docs/stereo.md (``bench/stereo_bench.py --only warping``).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from scipy import ndimage

from ..engine import Engine
from .dewarp import CameraMap
from .geometry import surface_z

__all__ = ["WarpingEngine", "MovedMaps"]

#: Grid pixels projected beyond each border of the grid for the moved maps (a predictor
#: moves a node by half the displacement; beyond the margin the samples are outside).
MARGIN = 16

#: ``warp(u, v, kind) -> (frame A, frame B)``: both frames sampled through the mapping at
#: the grid moved by -/+ half the dense predictor (grid px, arrays of the grid's shape),
#: with the pass's image interpolation ``kind``
Warp = Callable[[np.ndarray, np.ndarray, str], tuple[np.ndarray, np.ndarray]]


class WarpingEngine(Engine):
    """A 2C engine whose deformation step calls the bound camera's :data:`Warp`
    (:meth:`bind`) instead of deforming the frames it was given; unbound, it is the plain
    engine."""

    _warp: Warp | None = None

    def bind(self, warp: Warp | None) -> None:
        self._warp = warp

    def _deform(self, pair, field, spec):
        if spec.first or self._warp is None:
            return super()._deform(pair, field, spec)
        kind = spec.predictor_interpolation
        shape = tuple(spec.grid.image_shape)
        cu, cv = field.coefficients(kind)
        u, v = self._backend.dense_predictor(field.grid, cu, cv, kind, shape)
        u, v = (self._host(x, shape) for x in (u, v))
        a, b = self._warp(u, v, spec.image_interpolation)
        # (the pair's own frame buffers take them: after the first pass the engine needs
        # only the deformed frames)
        return self._backend.upload_pair(a, b)

    def _host(self, x, shape) -> np.ndarray:
        if isinstance(x, np.ndarray):
            return x.reshape(shape)
        return self.runtime.read(x, shape)


class MovedMaps:
    """A camera's map of the grid at the nodes moved by (dx, dy) grid px:
    ``MovedMaps(model, grid, cmap, frame, surface)(dx, dy) -> CameraMap``."""

    def __init__(self, model, grid, cmap: CameraMap, frame, surface=None):
        rows, cols = grid.shape
        j = np.arange(-MARGIN, cols + MARGIN)
        i = np.arange(-MARGIN, rows + MARGIN)
        xx, yy = np.meshgrid(grid.x0 + grid.spacing * j, grid.y0 + grid.spacing * i)
        z = surface_z(surface, xx.ravel(), yy.ravel())
        uv = model.project(frame.to_world(np.column_stack((xx.ravel(), yy.ravel(), z))))
        self._map = [uv[:, k].reshape(xx.shape) for k in range(2)]
        self._nodes = np.mgrid[0:rows, 0:cols].astype(float) + MARGIN
        self.cmap = cmap

    def __call__(self, dx: np.ndarray, dy: np.ndarray) -> CameraMap:
        ny, nx = self._map[0].shape
        # a node moved beyond the precomputed margin is outside, not clamped to its edge
        beyond = ~((np.abs(dx) <= MARGIN) & (np.abs(dy) <= MARGIN))
        cy = np.clip(self._nodes[0] + dy, 0, ny - 1)
        cx = np.clip(self._nodes[1] + dx, 0, nx - 1)
        u, v = (ndimage.map_coordinates(m, [cy, cx], order=1, mode="nearest")
                for m in self._map)
        cmap = self.cmap
        h, w = cmap.image_shape
        outside = cmap.outside | beyond | (u < 1) | (u > w - 2) | (v < 1) | (v > h - 2)
        return CameraMap(u, v, cmap.jacobian, outside, cmap.image_shape)
