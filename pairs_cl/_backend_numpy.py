"""The numpy backend: every stage by its plain numpy reference (the test oracle)."""

from __future__ import annotations

import numpy as np

from .averaging import velocity_average_numpy
from .correlation import correlate_direct_numpy, correlate_numpy
from .deformation import deform_numpy, prefilter_numpy
from .peak import Peaks, find_peaks_numpy
from .predictor import sample_field_numpy
from .windows import Grid


class NumpyBackend:
    description = "numpy (reference)"

    def upload_pair(self, a: np.ndarray, b: np.ndarray):
        return a.astype(np.float32), b.astype(np.float32)

    def velocity_average(self, dense, grid: Grid, radius, kind, sigma):
        return tuple(velocity_average_numpy(d, grid, radius, kind, sigma) for d in dense)

    def median_stats(self, shape, radius):
        return None  # validate's own numpy reference

    def prefilter_pair(self, a, b, kind, shape, *, in_place=False):
        return prefilter_numpy(a, kind), prefilter_numpy(b, kind)

    def dense_predictor(self, grid: Grid, cu, cv, kind, shape):
        h, w = shape
        yy, xx = np.mgrid[0:h, 0:w].astype(np.float64)
        return (sample_field_numpy(grid, cu, kind, xx, yy).astype(np.float32),
                sample_field_numpy(grid, cv, kind, xx, yy).astype(np.float32))

    def deform(self, coef_a, coef_b, grid: Grid, cu, cv, kind_pred, kind_img, shape):
        u, v = self.dense_predictor(grid, cu, cv, kind_pred, shape)
        return (deform_numpy(coef_a, u, v, -1.0, kind_img),
                deform_numpy(coef_b, u, v, 1.0, kind_img))

    def correlate_peaks(self, img_a, img_b, grid, weight, radius, subpixel, *,
                        direct=False, fluid=None, adaptive=None, n_alt=2) -> Peaks:
        if adaptive is not None:
            from .adaptive import window_weights

            weight = window_weights(*adaptive[:4])
        if direct:
            planes = correlate_direct_numpy(img_a, img_b, grid, weight, radius)
        else:
            planes = correlate_numpy(img_a, img_b, grid, weight, fluid)
        return find_peaks_numpy(planes, radius, subpixel)

