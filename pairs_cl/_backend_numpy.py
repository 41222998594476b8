"""The numpy backend: every stage by its plain numpy reference (the test oracle).

Implements :class:`pairs_cl.backend.Backend` completely; images are float32 ndarrays.
"""

from __future__ import annotations

import numpy as np

from .adaptive import profile_tables, window_weights
from .averaging import velocity_average_numpy
from .backend import PlanCache, subset_of_fft
from .correlation import correlate_direct_numpy, correlate_numpy
from .interpolation import deform_numpy, prefilter_numpy
from .peak import Peaks, find_peaks_numpy
from .plan import PassSpec, VelocityWindow
from .predictor import predictor_at_vectors, sample_field_numpy
from .uncertainty import correlation_statistics_numpy, statistics_grid
from .validation import median_stats_numpy
from .windows import Grid

__all__ = ["NumpyBackend"]


class NumpyBackend:
    """Every step in numpy (see :class:`pairs_cl.backend.Backend`)."""

    description = "numpy (reference)"

    def __init__(self, cache_size: int = 64):
        self._plans = PlanCache(cache_size)

    def upload_pair(self, a: np.ndarray, b: np.ndarray):
        return a.astype(np.float32), b.astype(np.float32)

    def prefilter_pair(self, a, b, kind: str, shape, *, in_place: bool = False):
        ca, cb = prefilter_numpy(a, kind), prefilter_numpy(b, kind)
        if not in_place:
            return ca, cb
        # the frames are this backend's own float32 copies (upload_pair): overwrite them
        a[...], b[...] = ca, cb
        return a, b

    def dense_predictor(self, grid: Grid, cu, cv, kind: str, shape):
        h, w = shape
        yy, xx = np.mgrid[0:h, 0:w].astype(np.float64)
        return (sample_field_numpy(grid, cu, kind, xx, yy).astype(np.float32),
                sample_field_numpy(grid, cv, kind, xx, yy).astype(np.float32))

    def deform(self, coef_a, coef_b, grid: Grid, cu, cv, kind_pred: str, kind_img: str, shape):
        u, v = self.dense_predictor(grid, cu, cv, kind_pred, shape)
        return (deform_numpy(coef_a, u, v, -1.0, kind_img),
                deform_numpy(coef_b, u, v, 1.0, kind_img))

    def predictor_at(self, old: Grid, cu, cv, kind: str, new: Grid, velocity: VelocityWindow,
                     shape):
        return predictor_at_vectors(old, cu, cv, kind, new, velocity, shape, self._plans,
                                    dense=self.dense_predictor, average=self._average)

    def _average(self, dense, grid: Grid, velocity: VelocityWindow):
        return tuple(velocity_average_numpy(d, grid, velocity.radius, velocity.kind,
                                            velocity.sigma) for d in dense)

    def fluid(self, fluid: np.ndarray):
        return np.asarray(fluid, np.float32)

    def correlate_peaks(self, a, b, spec: PassSpec, *, fluid=None, widths=None,
                        windows=None) -> Peaks:
        if windows is not None:
            windows = subset_of_fft(spec, widths, windows)
        if widths is not None:
            tx, ty = self._adaptive_tables(spec)
            weight = window_weights(tx, ty, *widths)
        else:
            weight = self._plans.get(("weight", spec.weighting), spec.weighting.array)
        if spec.direct is not None:
            planes = correlate_direct_numpy(a, b, spec.grid, weight, spec.direct.radius)
        else:
            planes = correlate_numpy(a, b, spec.grid, weight, fluid, spec.weighting.support,
                                     windows)
        return find_peaks_numpy(planes, spec.search_radius, spec.subpixel, spec.n_alt)

    def _adaptive_tables(self, spec: PassSpec):
        """The square-rooted profiles of the adaptive widths of ``spec`` (tab_x, tab_y)."""
        a = spec.adaptive
        return self._plans.get(("tables", a), lambda: profile_tables(
            a.config.weighting, a.window, a.config)[:2])

    def correlation_statistics(self, a, b, spec: PassSpec) -> np.ndarray:
        grid, weight = self._plans.get(("stats", spec.grid, spec.weighting),
                                       lambda: statistics_grid(spec))
        return correlation_statistics_numpy(a, b, grid, weight)

    def read(self, image, shape):
        return np.asarray(image, np.float32).reshape(shape)

    def median_stats(self, shape, radius: int):
        return median_stats_numpy
