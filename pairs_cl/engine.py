"""The iterative multigrid image deformation method (the paper's Figure 2), one loop.

For each pass: deform both frames by half the dense predictor, cut and weight the windows,
correlate, find the peaks, add the corrector to the (window-averaged) predictor, validate;
then interpolate the new field to every pixel as the next pass's dense predictor.

:class:`Engine` keeps the compiled kernels and the buffers of each image shape, so use one
engine for many pairs; :func:`piv` is the one-call form.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import xarray as xr

from .averaging import velocity_average_matrices
from .config import PIVConfig
from .deformation import interpolation_prefiltered
from .errors import CancelledError, ConfigError, InputError
from .images import check_pair
from .peak import Peaks
from .predictor import grid_coefficients, sample_field_numpy, separable
from .result import make_dataset
from .validation import FLAG_MASKED, validate
from .windows import Grid, make_grid, weighting_window

__all__ = ["Engine", "piv", "BACKENDS"]

log = logging.getLogger(__name__)

BACKENDS = ("opencl", "numpy")


@dataclass
class _Field:
    """A validated vector field on a grid (host arrays)."""

    grid: Grid
    u: np.ndarray
    v: np.ndarray
    flags: np.ndarray
    peaks: Peaks
    adaptive: tuple | None = None  # (tab_x, tab_y, ix, iy, widths_x, widths_y) of the pass


def _make_backend(name: str, runtime):
    if name == "numpy":
        from ._backend_numpy import NumpyBackend

        return NumpyBackend()
    if name == "opencl":
        from ._backend_opencl import OpenCLBackend

        return OpenCLBackend(runtime)
    raise ConfigError(f"backend must be one of {', '.join(map(repr, BACKENDS))}; got {name!r}")


class Engine:
    """A reusable PIV engine: one configuration, warm kernels and buffers.

    Parameters
    ----------
    config : PIVConfig, optional
        The method; default the ``accurate`` preset.
    backend : {'opencl', 'numpy'}
        ``'opencl'`` runs the kernels of ``pairs_cl.kernels`` (PoCL on the CPU by default,
        see :mod:`pairs_cl.runtime`); ``'numpy'`` runs the plain numpy references.
    runtime : pairs_cl.runtime.Runtime, optional
        OpenCL runtime to share between engines.

    Notes
    -----
    Not thread-safe: use an engine from one thread at a time.
    """

    def __init__(self, config: PIVConfig | None = None, *, backend: str = "opencl", runtime=None):
        if config is None:
            from .presets import preset

            config = preset("accurate")
        if not isinstance(config, PIVConfig):
            raise ConfigError(f"config must be a PIVConfig; got {type(config).__name__}")
        self.config = config
        self.backend_name = backend
        self._backend = _make_backend(backend, runtime)
        self._grids: dict[tuple[int, int], list[Grid]] = {}
        self._cache: dict[tuple, object] = {}

    def __repr__(self) -> str:
        return f"Engine(backend={self.backend_name!r}, passes={len(self.config.passes)})"

    @property
    def device(self) -> str:
        """A readable name of where the kernels run."""
        return self._backend.description

    def grids(self, shape) -> list[Grid]:
        """The window grid of every pass for images of ``shape``."""
        shape = (int(shape[0]), int(shape[1]))
        if shape not in self._grids:
            self._grids[shape] = [make_grid(shape, p.window, p.step) for p in self.config.passes]
        return self._grids[shape]

    def process(
        self,
        frame_a,
        frame_b,
        *,
        mask=None,
        backgrounds=None,
        progress: Callable[[int, int], None] | None = None,
        cancel=None,
    ) -> xr.Dataset:
        """Measure the displacement from ``frame_a`` to ``frame_b``.

        Parameters
        ----------
        frame_a, frame_b : array_like (H, W)
            The two exposures; row = y downwards, column = x right.
        mask : array_like of bool (H, W), optional
            True where the image is not fluid (a body, a wall), on the raw frames; joined
            with the configuration's mask polygons.  Masked pixels are kept out of the
            correlation; windows mostly masked give no vector (NaN, flag ``masked``).
        backgrounds : (array_like, array_like), optional
            Background images of frames A and B to subtract (see
            :func:`pairs_cl.preprocess.background_pair`).
        progress : callable, optional
            ``progress(done_passes, total_passes)``, called after every pass.
        cancel : threading.Event, optional
            Checked between passes; when set, :class:`~pairs_cl.errors.CancelledError`
            is raised.

        Returns
        -------
        xarray.Dataset
            ``u``, ``v`` (px), ``flags``, ``peak_ratio``, ``peak_height`` on coords ``y``,
            ``x`` (px, window centres; with a region of interest, in the full frame's
            pixels); the configuration in ``attrs['config']``.
        """
        from . import preprocess

        t0 = time.perf_counter()
        # checked, not converted: the backend converts to float32 on the way to the device
        a, b = check_pair(frame_a, frame_b, convert=False)
        pre = self.config.preprocess
        raw_shape = a.shape
        if not pre.is_identity or backgrounds is not None:
            a, b = preprocess.apply_pair(a, b, pre, backgrounds=backgrounds)
        if mask is not None:
            mask = np.asarray(mask)
            if mask.shape != raw_shape:
                raise InputError(f"mask has shape {mask.shape} but the frames are {raw_shape}; "
                                 f"give a mask of the frames' size")
            mask = mask.astype(bool)
        masked = preprocess.frame_mask(raw_shape, pre, mask=mask)
        if masked is not None and not masked.any():
            masked = None
        if masked is not None and any(p.direct for p in self.config.passes):
            raise ConfigError("direct correlation does not take a mask yet; use the FFT "
                              "correlation (PassConfig.direct = false) for masked images")
        grids = self.grids(a.shape)
        shape = a.shape
        images = self._backend.upload_pair(a, b)
        del a, b  # the device holds them now (a 16 MPx pair is 128 MB of host memory)
        field, passes_run = self._run(images, shape, grids, masked, progress, cancel)
        elapsed = time.perf_counter() - t0
        log.debug("pair %s processed in %.3f s (%d passes)", shape, elapsed, passes_run)
        u, v = field.u, field.v
        if masked is not None:
            blank = (field.flags & FLAG_MASKED) > 0
            u = np.where(blank, np.nan, u)
            v = np.where(blank, np.nan, v)
        offset = (pre.roi[1], pre.roi[0]) if pre.roi is not None else (0, 0)
        ds = make_dataset(
            field.grid, u, v, field.flags, field.peaks.ratio.reshape(field.grid.shape),
            field.peaks.height.reshape(field.grid.shape), self.config, offset=offset,
            backend=self.backend_name, device=self.device, seconds=elapsed,
            passes_run=passes_run,
        )
        if field.adaptive is not None:
            _, _, ix, iy, wx, wy = field.adaptive
            shp = field.grid.shape
            ds["window_width_x"] = (("y", "x"), wx[ix].reshape(shp).astype(np.float32),
                                    {"units": "px", "long_name": "adaptive window width along x"})
            ds["window_width_y"] = (("y", "x"), wy[iy].reshape(shp).astype(np.float32),
                                    {"units": "px", "long_name": "adaptive window width along y"})
        return ds

    # -- the method --------------------------------------------------------------
    def _run(self, images, shape, grids, masked, progress, cancel) -> tuple[_Field, int]:
        cfg = self.config
        be = self._backend
        kind_pred = cfg.deformation.predictor_interpolation
        img_a, img_b = images
        coefs: dict[str, tuple] = {}  # interpolation kind -> both frames' coefficients
        field: _Field | None = None
        schedule = cfg.pass_schedule()
        total = len(schedule)
        done = 0
        # the raw frames serve the first pass and every later pass's interpolation: when
        # the later passes all use one prefiltered kind, its coefficients replace them
        kinds = {cfg.deformation.image_interpolation_of(n, total) for n in range(1, total)}
        in_place = len(kinds) == 1 and interpolation_prefiltered(next(iter(kinds)))
        for n, i in enumerate(schedule):
            p, grid = cfg.passes[i], grids[i]
            if cancel is not None and cancel.is_set():
                raise CancelledError(f"cancelled before pass {n + 1} of {total}")
            if field is None:
                def_a, def_b = img_a, img_b
                pred_u = np.zeros(grid.shape)
                pred_v = np.zeros(grid.shape)
                max_d = 0.0
            else:
                kind_img = cfg.deformation.image_interpolation_of(n, total)
                if kind_img not in coefs:
                    coefs[kind_img] = be.prefilter_pair(img_a, img_b, kind_img, shape,
                                                        in_place=in_place)
                coef_a, coef_b = coefs[kind_img]
                cu = grid_coefficients(field.u, kind_pred)
                cv = grid_coefficients(field.v, kind_pred)
                def_a, def_b = be.deform(coef_a, coef_b, field.grid, cu, cv, kind_pred,
                                         kind_img, shape)
                pred_u, pred_v = self._predictor_at(i, field.grid, cu, cv, kind_pred, grid, shape)
                max_d = float(np.max(np.hypot(field.u, field.v)))
            fluid, window_masked = self._fluid(masked, grid, max_d)
            weight = weighting_window(cfg.pass_weighting(i), grid.window,
                                      sigma=cfg.correlation.gaussian_sigma)
            adaptive = None
            if p.adaptive and field is not None:
                adaptive = self._adaptive_widths(grid, pred_u, pred_v)
            peaks = be.correlate_peaks(def_a, def_b, grid, weight, p.search_radius,
                                       cfg.correlation.subpixel, direct=p.direct, fluid=fluid,
                                       adaptive=adaptive,
                                       n_alt=2 if cfg.validation.substitute_peaks >= 2 else 1)
            shp = grid.shape
            u = pred_u + peaks.dx.reshape(shp)
            v = pred_v + peaks.dy.reshape(shp)
            alternatives = [(pred_u + peaks.alt_dx[:, j].reshape(shp),
                             pred_v + peaks.alt_dy[:, j].reshape(shp)) for j in range(2)]
            medians = (be.median_stats(shp, cfg.validation.radius)
                       if cfg.validation.method != "none" else None)
            u, v, flags = validate(u, v, ~peaks.valid.reshape(shp), cfg.validation,
                                   ratio=peaks.ratio.reshape(shp),
                                   height=peaks.height.reshape(shp),
                                   alternatives=alternatives, masked=window_masked,
                                   median_stats=medians)
            previous = field
            field = _Field(grid, u, v, flags, peaks, adaptive)
            done = n + 1
            if progress is not None:
                progress(done, total)
            if (cfg.convergence is not None and n >= len(cfg.passes) and previous is not None
                    and previous.grid == grid):
                change = float(np.sqrt(np.mean((u - previous.u) ** 2 + (v - previous.v) ** 2)))
                if change < cfg.convergence:
                    log.debug("converged after %d passes (RMS change %.4f px)", done, change)
                    if progress is not None and done < total:
                        progress(total, total)
                    break
        assert field is not None
        return field, done

    def _adaptive_widths(self, grid: Grid, pred_u, pred_v):
        """Tables and per-window width indices of an adaptive pass (Astarita 2009)."""
        from .adaptive import choose_widths, profile_tables

        acfg = self.config.adaptive
        key = ("tables", grid.window, acfg)
        if key not in self._cache:
            self._cache[key] = profile_tables(acfg.weighting, grid.window, acfg)
        tx, ty, wx, wy = self._cache[key]
        ix, iy = choose_widths(pred_u, pred_v, grid, acfg.weighting, acfg)
        return (tx, ty, ix, iy, wx, wy)

    def _fluid(self, masked, grid: Grid, max_d: float):
        """The fluid-weight image of this pass (the mask grown by half the largest
        predicted displacement, since deformed pixels sample up to that far) and the
        windows whose masked share exceeds the configured limit."""
        if masked is None:
            return None, None
        from scipy import ndimage

        from .preprocess import window_mask_fraction

        grow = int(np.ceil(max_d / 2.0))
        m = ndimage.binary_dilation(masked, iterations=grow) if grow > 0 else masked
        frac = window_mask_fraction(masked, grid)
        return (~m).astype(np.float32), frac > self.config.correlation.mask_threshold

    def _predictor_at(self, index: int, old: Grid, cu, cv, kind, new: Grid, shape):
        """The predictor at the new vectors: the interpolant itself (radius 0) or the dense
        predictor averaged over the pass's velocity window (the weighted-average step) -
        two small matrix products for the separable predictors, the dense field itself
        for the others."""
        vkind, r = self.config.pass_velocity_window(index)
        if r == 0:
            yy, xx = np.meshgrid(new.y, new.x, indexing="ij")
            return (sample_field_numpy(old, cu, kind, xx, yy),
                    sample_field_numpy(old, cv, kind, xx, yy))
        sigma = self.config.correlation.gaussian_sigma
        if separable(kind, old.shape):
            key = ("vavg", old, new, kind, r, vkind, sigma)
            if key not in self._cache:
                self._cache[key] = velocity_average_matrices(old, new, kind, r, vkind, sigma)
            py, px = self._cache[key]  # sparse
            return (px @ (py @ cu).T).T, (px @ (py @ cv).T).T
        dense = self._backend.dense_predictor(old, cu, cv, kind, shape)
        return self._backend.velocity_average(dense, new, r, vkind, sigma)


def piv(frame_a, frame_b, config: PIVConfig | str | None = None, *, backend: str = "opencl",
        **kwargs) -> xr.Dataset:
    """Process one image pair; ``config`` is a PIVConfig or a preset name (default
    ``'accurate'``).  For many pairs make one :class:`Engine` and call its ``process``."""
    if isinstance(config, str):
        from .presets import preset

        config = preset(config)
    return Engine(config, backend=backend).process(frame_a, frame_b, **kwargs)
