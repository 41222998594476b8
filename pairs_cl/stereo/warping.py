"""The warping approach (the paper's): the 2C engine's own image deformation, at every
pass after the first, samples each camera's *original* images through the mapping.

With dewarping (the default) each camera's frames are resampled once on the grid of the
sheet plane and the engine then deforms those dewarped images by its predictor: two
interpolations in a row. Here the engine's ``_deform`` step is replaced: at a pass with a
predictor ``(u, v)`` (grid px, the engine's own dense predictor of the previous pass's
field), frame A is sampled at the camera's image positions of the grid nodes moved by
``-(u, v) / 2`` and frame B of ``+(u, v) / 2`` (exactly projected through the camera
model, :func:`.dewarp.shifted_map`), in one interpolation of the original image on the
device (:class:`.dewarp.Dewarper`, the interpolation of the engine's last pass). The
first pass correlates the plainly dewarped frames; everything else (predictor, validation,
filter, uncertainty) is the engine's, unchanged. Measured against dewarping in
docs/stereo.md (``bench/stereo_bench.py --only warping``).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ..engine import Engine

__all__ = ["WarpingEngine"]

#: ``warp(u, v) -> (frame A, frame B)``: both frames sampled through the mapping at the
#: grid moved by -/+ half the dense predictor (grid px, arrays of the grid's shape)
Warp = Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]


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
        a, b = self._warp(u, v)
        # (the pair's own frame buffers take them: after the first pass the engine needs
        # only the deformed frames)
        return self._backend.upload_pair(a, b)

    def _host(self, x, shape) -> np.ndarray:
        if isinstance(x, np.ndarray):
            return x.reshape(shape)
        return self.runtime.read(x, shape)
