"""The iterative multigrid image deformation method (the paper's Figure 2), one loop.

:class:`Engine` resolves its configuration into a :class:`~pairs_cl.plan.MethodPlan`
once per image shape (one frozen :class:`~pairs_cl.plan.PassSpec` per scheduled pass) and
runs it on a :class:`~pairs_cl.backend.Backend`.  Each pass (:meth:`Engine._run`):

1. deform both frames by half the predictor (the first pass takes them as they are);
2. take the predictor at the new vectors (the weighted-average step);
3. correlate the windows and find the peaks;
4. add the corrector to the predictor;
5. validate and replace;
6. report progress, and stop once a repeated pass has converged;
   with ``DeformationConfig.sparse_smoothing``, the field the next pass starts from is
   smoothed where the frames hold few particle images (:mod:`pairs_cl.seeding`);
7. with ``CorrelationConfig.uncertainty``, the correlation statistics of the last pass's
   windows (:mod:`pairs_cl.uncertainty`), turned into ``u_std``, ``v_std`` (with the
   sparse-seeding smoothing's width at the last pass's vectors, for its sparse term);
8. with ``PIVConfig.denoise = 'wiener'``, the final field goes through the
   noise-adaptive filter of :mod:`pairs_cl.denoise`.

Before the passes, the frames are pre-processed (:mod:`pairs_cl.preprocess`) and, with
``PreprocessConfig.stationary = 'auto'``, the light that is the same in both is taken
away (:mod:`pairs_cl.stationary`, on the host: both backends get the same frames).

With ``CorrelationConfig.sparse_window``, in every pass that keeps the previous pass's
window size, the windows that hold few particle images are arbitrated by windows twice
their size on the same deformed frames (:mod:`pairs_cl.sparse_window`), between 3 and 4.

The engine keeps the backend (compiled kernels, buffers) warm, so use one engine for
many pairs; :func:`piv` is the one-call form.
"""

from __future__ import annotations

import logging
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from .backend import BACKENDS, Backend, PlanCache, make_backend
from .config import PIVConfig
from .errors import CancelledError, ConfigError, InputError, QualityWarning
from .images import check_pair, check_texture
from .peak import Peaks
from .plan import MethodPlan, PassSpec, resolve_plan
from .predictor import grid_coefficients_pair
from .result_data import ResultData, make_result_data
from .validation import (
    FLAG_MASKED,
    FLAG_MEDIAN,
    FLAG_NO_SIGNAL,
    FLAG_SUBSTITUTED,
    MOSTLY_INVALID,
    mark_no_signal,
    measured,
    rejected,
    replace_outliers,
    sweep_final,
    valid_fraction,
    validate,
    weak_correlation,
)
from .windows import Grid

if TYPE_CHECKING:  # xarray (with pandas) is imported where the result is built
    import xarray as xr

__all__ = ["Engine", "piv", "BACKENDS"]

log = logging.getLogger(__name__)


@dataclass
class _Field:
    """A vector field on a grid (host arrays), with what measured it."""

    grid: Grid
    u: np.ndarray
    v: np.ndarray
    flags: np.ndarray | None = None
    peaks: Peaks | None = None
    widths: tuple[np.ndarray, np.ndarray] | None = None  # adaptive window widths (x, y), px
    shown: tuple[np.ndarray, np.ndarray] | None = None  # the result's (u, v), if not (u, v)
    kind: str | None = None  # the predictor interpolation of its coefficients
    coefs: tuple[np.ndarray, np.ndarray] | None = None
    stats: np.ndarray | None = None  # the last pass's correlation statistics (uncertainty)
    denoised: object | None = None  # the final filter's WienerResult (its gains: uncertainty)
    unfiltered: tuple[np.ndarray, np.ndarray] | None = None  # (u, v) before the filter
    # the sparse-seeding smoothing width (px) at these vectors (uncertainty), None without
    seeding: np.ndarray | None = None
    # frame A's particle images in each of the last pass's windows (2, ny, nx): their
    # effective number and their number (sparse_window.window_counts; uncertainty), None
    # where the engine does not find them
    counts: np.ndarray | None = None
    # the shares of the vectors judged by, and taken from, the larger windows
    # (CorrelationConfig.sparse_window), None without
    sparse_share: tuple[float, float] | None = None

    def coefficients(self, kind: str) -> tuple[np.ndarray, np.ndarray]:
        """The interpolation coefficients of (u, v) for ``kind`` (made once)."""
        if self.kind != kind:
            self.kind, self.coefs = kind, grid_coefficients_pair(self.u, self.v, kind)
        return self.coefs

    def rms_change(self, other: _Field) -> float:
        return float(np.sqrt(np.mean((self.u - other.u) ** 2 + (self.v - other.v) ** 2)))


@dataclass
class _Pair:
    """One pair on the backend: the frames and, per image interpolation, their
    coefficients (made at the first pass that needs them); with the sparse smoothing,
    the particle images counted in the frames (:class:`pairs_cl.seeding.SeedingMap`)."""

    a: object
    b: object
    coefs: dict = field(default_factory=dict)
    seeding: object | None = None
    particles: object | None = None  # frame A's particle images (sparse_window.Particles)
    # the shares of the last arbitrated pass, once an arbitration changed no vector (the
    # later passes are not arbitrated: sparse_window.Engine._sparse_window)
    arbitration_idle: tuple[float, float] | None = None


@dataclass
class _Masking:
    """The frames' mask (True = not fluid) and what each pass makes of it, and the
    frames' texture (:class:`~pairs_cl.texture.SignalMap`) for the 'no signal' test."""

    masked: np.ndarray | None
    signal: object | None = None

    def no_signal(self, grid: Grid, signal_min: float | None):
        """The windows without an image signal (None without the test)."""
        if self.signal is None or signal_min is None:
            return None
        return self.signal.no_signal(grid, signal_min)

    def fluid(self, be: Backend, previous: _Field | None):
        """The fluid-weight image: the mask grown by half the largest predicted
        displacement, since deformed pixels sample up to that far."""
        if self.masked is None:
            return None
        from scipy import ndimage

        max_d = 0.0 if previous is None else float(np.max(np.hypot(previous.u, previous.v)))
        grow = int(np.ceil(max_d / 2.0))
        m = ndimage.binary_dilation(self.masked, iterations=grow) if grow > 0 else self.masked
        return be.fluid((~m).astype(np.float32))

    def windows(self, grid: Grid, threshold: float):
        """The windows whose masked share exceeds ``threshold`` (None without a mask)."""
        if self.masked is None:
            return None
        from .preprocess import window_mask_fraction

        return window_mask_fraction(self.masked, grid) > threshold


class Engine:
    """A reusable PIV engine: one configuration, warm kernels and buffers.

    Parameters
    ----------
    config : PIVConfig or str, optional
        The method, or the name of a preset (``'fast'``, ...); default ``'accurate'``.
    backend : {'opencl', 'numpy'}
        ``'opencl'`` runs the kernels of ``pairs_cl.kernels`` (PoCL on the CPU by default,
        see :mod:`pairs_cl.runtime`); ``'numpy'`` runs the plain numpy references.
    runtime : pairs_cl.runtime.Runtime, optional
        OpenCL runtime to share between engines.

    Notes
    -----
    Not thread-safe: use an engine from one thread at a time.
    """

    def __init__(self, config: PIVConfig | str | None = None, *, backend: str = "opencl",
                 runtime=None):
        if config is None or isinstance(config, str):
            from .presets import preset

            config = preset("accurate" if config is None else config)
        if not isinstance(config, PIVConfig):
            raise ConfigError(f"config must be a PIVConfig or a preset name; got "
                              f"{type(config).__name__}")
        self.config = config
        self.backend_name = backend
        self._backend = make_backend(backend, runtime)
        self._plans = PlanCache(8)

    def __repr__(self) -> str:
        return f"Engine(backend={self.backend_name!r}, passes={len(self.config.passes)})"

    @property
    def device(self) -> str:
        """A readable name of where the kernels run."""
        return self._backend.description

    @property
    def runtime(self):
        """The OpenCL runtime the engine's kernels run on (None for the numpy backend),
        for other device work that should share its context and queue."""
        return getattr(self._backend, "rt", None)

    def plan(self, shape) -> MethodPlan:
        """The resolved method for frames of ``shape`` (after pre-processing); see
        :meth:`MethodPlan.describe`."""
        shape = (int(shape[0]), int(shape[1]))

        def make():
            plan = resolve_plan(self.config, shape, self.backend_name)
            log.debug("%s", plan.describe())
            return plan

        return self._plans.get(shape, make)

    def grids(self, shape) -> list[Grid]:
        """The window grid of every configured pass for images of ``shape``."""
        plan = self.plan(shape)
        return [next(p.grid for p in plan.passes if p.config_index == i)
                for i in range(len(self.config.passes))]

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
            pixels); the configuration in ``attrs['config']``.  :meth:`process_data`
            gives the same result as plain arrays (no xarray).
        """
        return self._process(frame_a, frame_b, mask, backgrounds, progress, cancel,
                             stacklevel=3).to_dataset()

    def process_data(self, frame_a, frame_b, *, mask=None, backgrounds=None,
                     progress: Callable[[int, int], None] | None = None,
                     cancel=None) -> ResultData:
        """:meth:`process`'s result as plain arrays, before xarray sees it
        (:class:`~pairs_cl.result_data.ResultData`: ``.to_dataset()`` is what
        :meth:`process` returns, ``.write_netcdf(path)`` its file without importing
        xarray; ``pairs-cl piv`` on one pair writes it so)."""
        return self._process(frame_a, frame_b, mask, backgrounds, progress, cancel,
                             stacklevel=3)

    def _process(self, frame_a, frame_b, mask, backgrounds, progress, cancel, *,
                 stacklevel: int) -> ResultData:
        """The pair through the method; ``stacklevel`` of a warning: the caller's caller."""
        from . import preprocess

        t0 = time.perf_counter()
        # checked, not converted: the backend converts to float32 on the way to the device
        a, b = check_pair(frame_a, frame_b, convert=False)
        pre = self.config.preprocess
        raw_shape = a.shape
        recorded = (a, b)  # the frames as recorded, for the 'no signal' test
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
        # the particle images are counted on frame A with its stationary light: the
        # count's least height follows the brightest images (pairs_cl.seeding: the
        # stationary cells, told apart by frame B, left out of it), and the count beside
        # a glare that is taken away would change far from it
        counted, counted_b, stationary = a, b, None
        if pre.stationary != "none":
            from .stationary import remove_stationary

            # the masked pixels join no region and leave the spreads it measures alone
            a, b, stationary = remove_stationary(a, b, masked=masked)
        check_texture(a, "frame A")
        check_texture(b, "frame B")
        if masked is not None and any(p.direct for p in self.config.passes):
            raise ConfigError("direct correlation does not take a mask yet; use the FFT "
                              "correlation (PassConfig.direct = false) for masked images")
        plan = self.plan(a.shape)
        signal = None
        if plan.validation.signal_min is not None:
            from .texture import SignalMap

            # the recorded frames after the geometry only: the intensity pre-processing
            # is not camera noise (pairs_cl.texture.SignalMap)
            signal = SignalMap(*(preprocess.geometry(f, pre) for f in recorded),
                               masked=masked,
                               particles_min=plan.validation.signal_particles)
        del recorded
        seeding = particles = None
        if plan.sparse_smoothing > 0 or plan.sparse_window > 0:
            from .seeding import particle_positions, seeding_map

            # frame B holds the same particles, moved: it tells stationary light apart
            # (pairs_cl.seeding._still_cells)
            found = particle_positions(counted, masked=masked, heights=True,
                                       frame_b=counted_b)
            if plan.sparse_smoothing > 0:
                seeding = seeding_map(counted, masked=masked, positions=found)
            if plan.sparse_window > 0:
                from .sparse_window import Particles

                particles = Particles(found[0], found[1], found[2])
        del counted, counted_b
        try:
            pair = _Pair(*self._backend.upload_pair(a, b), seeding=seeding,
                         particles=particles)
            del a, b  # the device holds them now (a 16 MPx pair is 128 MB of host memory)
            masking = _Masking(masked, signal)
            result, passes_run = self._run(plan, pair, masking, progress, cancel)
            noise = self._denoise(plan, result, masking)
            self._refill_no_signal(plan, result)
            self._sweep_final(plan, result)
        except Exception as exc:
            if type(exc).__module__.startswith("pyopencl"):
                from .runtime import translate_device_error

                raise translate_device_error(exc, self.device) from None
            raise
        elapsed = time.perf_counter() - t0
        log.debug("pair %s processed in %.3f s (%d passes)", plan.shape, elapsed, passes_run)
        data = self._result(result, pre, masked is not None, elapsed, passes_run,
                            stacklevel)
        if noise is not None:
            data.attrs["denoise_noise_px"], data.attrs["denoise_change_px"] = noise
        if stationary is not None:
            # the share of the frame whose stationary light was taken away (0: none found)
            data.attrs["stationary_share"] = stationary.share
        if result.sparse_share is not None:
            (data.attrs["sparse_window_judged"],
             data.attrs["sparse_window_taken"]) = result.sparse_share
        # the whole frame (after rotation/flip) that a region of interest was cut from
        data.attrs["frame_height"], data.attrs["frame_width"] = (
            preprocess.output_shape(raw_shape, pre.replace(roi=None)))
        return data

    # -- the method --------------------------------------------------------------
    def _run(self, plan: MethodPlan, pair: _Pair, masking: _Masking, progress,
             cancel) -> tuple[_Field, int]:
        field, done, (img_a, img_b, spec) = self._passes(plan, pair, masking, progress,
                                                         cancel)
        if masking.signal is not None:
            self._mark_no_signal(plan, field, masking)
        if plan.uncertainty != "none":
            # 7. the correlation statistics of the last pass's (deformed) windows
            field.stats = self._backend.correlation_statistics(img_a, img_b, spec)
            if pair.seeding is not None:
                # the smoothing the last pass's predictor had here (0 where dense)
                field.seeding = _smoothing_width(field.grid, plan, pair)
            if pair.particles is not None:
                from .sparse_window import Particles, window_counts

                # the particle images each window holds: their effective number (weighted
                # by their brightness) and their number (the uncertainty's brightness
                # spread)
                p = pair.particles
                field.counts = np.stack([window_counts(q, field.grid, spec.weighting.support)
                                         for q in (p, Particles(p.rows, p.cols,
                                                                np.ones(p.rows.size)))])
        return field, done

    def _passes(self, plan: MethodPlan, pair: _Pair, masking: _Masking, progress,
                cancel) -> tuple[_Field, int, tuple]:
        """The passes: the final field, the number run, and the (deformed frame A, frame
        B, spec) its peaks came from."""
        field = None  # the previous pass's validated field
        start = None  # what this pass starts from: that field, smoothed where sparse
        for spec in plan.passes:
            _check_cancel(cancel, spec)
            # 1. both frames deformed by half the predictor
            img_a, img_b = self._deform(pair, start, spec)
            # 2. the predictor at the new vectors (and an adaptive pass's window widths)
            pred_u, pred_v, widths = self._predictor(start, spec)
            # 3. correlate and find the peaks
            fluid = masking.fluid(self._backend, start)
            peaks = self._backend.correlate_peaks(img_a, img_b, spec, widths=widths,
                                                  fluid=fluid)
            # (where the windows hold few particle images, those of twice the size)
            peaks, share = self._sparse_window(plan, pair, spec, peaks, img_a, img_b, fluid,
                                               masking, (pred_u, pred_v))
            # 4-5. add the corrector, validate and replace
            new = self._validate(plan, spec, peaks, pred_u, pred_v, masking, widths)
            new.sparse_share = share
            # 6. progress; stop once a repeated pass has converged
            if progress is not None:
                progress(spec.position + 1, spec.total)
            if spec.converges and new.rms_change(field) < plan.convergence:
                return (*_converged(new, spec, progress), (img_a, img_b, spec))
            field = new
            if spec.position + 1 < spec.total:
                start = _sparse_smoothed(new, plan, pair)
        return field, len(plan.passes), (img_a, img_b, spec)

    # -- the steps -----------------------------------------------------------------
    def _deform(self, pair: _Pair, field: _Field | None, spec: PassSpec):
        """Both frames deformed by half the predictor (as they are in the first pass)."""
        if spec.first:
            return pair.a, pair.b
        kind = spec.image_interpolation
        if kind not in pair.coefs:
            pair.coefs[kind] = self._backend.prefilter_pair(
                pair.a, pair.b, kind, spec.grid.image_shape, in_place=spec.in_place)
        coef_a, coef_b = pair.coefs[kind]
        cu, cv = field.coefficients(spec.predictor_interpolation)
        return self._backend.deform(coef_a, coef_b, field.grid, cu, cv,
                                    spec.predictor_interpolation, kind, spec.grid.image_shape)

    def _predictor(self, field: _Field | None, spec: PassSpec):
        """The predictor at the new vectors and, for an adaptive pass, the window widths
        it calls for."""
        if spec.first:
            return np.zeros(spec.grid.shape), np.zeros(spec.grid.shape), None
        cu, cv = field.coefficients(spec.predictor_interpolation)
        u, v = self._backend.predictor_at(field.grid, cu, cv, spec.predictor_interpolation,
                                          spec.grid, spec.velocity, spec.grid.image_shape)
        widths = None
        if spec.adaptive is not None:
            from .adaptive import choose_widths

            a = spec.adaptive.config
            widths = choose_widths(u, v, spec.grid, a.weighting, a)
        return u, v, widths

    def _validate(self, plan: MethodPlan, spec: PassSpec, peaks: Peaks, pred_u, pred_v,
                  masking: _Masking, widths) -> _Field:
        """Corrector added to the predictor, then validated and the outliers replaced."""
        shp = spec.grid.shape
        dx, dy = peaks.dx.reshape(shp), peaks.dy.reshape(shp)
        if spec.relaxation != 1.0:
            # a final iteration over-relaxed where the gradient is strong (pairs_cl.relaxation)
            from .relaxation import relaxed_corrector

            dx, dy = relaxed_corrector(pred_u, pred_v, dx, dy, spec.grid.step, spec.relaxation)
        u = pred_u + dx
        v = pred_v + dy
        alternatives = [(pred_u + peaks.alt_dx[:, j].reshape(shp),
                         pred_v + peaks.alt_dy[:, j].reshape(shp)) for j in range(2)]
        vcfg = plan.validation
        medians = (self._backend.median_stats(shp, vcfg.radius) if vcfg.method != "none"
                   else None)
        u, v, flags = validate(u, v, ~peaks.valid.reshape(shp), vcfg,
                               ratio=peaks.ratio.reshape(shp), height=peaks.height.reshape(shp),
                               alternatives=alternatives,
                               masked=masking.windows(spec.grid, plan.mask_threshold),
                               median_stats=medians)
        if widths is not None:  # the width of each window, px
            from .adaptive import widths as candidates

            a, (wh, ww) = spec.adaptive.config, spec.grid.window
            widths = (candidates(ww, a)[widths[0]], candidates(wh, a)[widths[1]])
        shown = None
        if vcfg.replacement == "none" or not (np.isfinite(u).all() and np.isfinite(v).all()):
            # the result keeps what was measured (outliers unreplaced, NaN without a vector);
            # the next pass's predictor must be continuous: the holes filled, and a field
            # without any valid vector predicts no displacement (as before the first pass)
            shown = (u, v)
            u, v = _filled(u, v, flags)
        return _Field(spec.grid, u, v, flags, peaks, widths, shown=shown)

    def _sparse_window(self, plan: MethodPlan, pair: _Pair, spec: PassSpec, peaks: Peaks,
                       img_a, img_b, fluid, masking: _Masking, predictor
                       ) -> tuple[Peaks, tuple[float, float] | None]:
        """The pass's peaks, its windows that hold few particle images arbitrated by
        windows twice their size on the same deformed frames
        (``CorrelationConfig.sparse_window``, :mod:`pairs_cl.sparse_window`), and the
        shares of the vectors judged and of those that took the larger window's
        corrector; ``peaks`` as they are (shares None) without the stage, on the first
        pass and on a pass whose window differs from the previous pass's.  ``predictor``:
        the pass's (u, v) at the vectors (for ``sparse_window_always``'s doubt test)."""
        # the first pass has no predictor; in a pass whose window differs from the
        # previous pass's, the larger windows would carry that pass's errors where the flow
        # varies across them (measured: 20 px vortex core 0.036 -> 0.126 px)
        if plan.sparse_window <= 0 or spec.first or spec.previous.window != spec.grid.window:
            return peaks, None
        # once a pass's arbitration changed no vector (every judged window kept its first
        # peak: dense seeding whose brightness varies, 1.5 % of the clean pair's windows),
        # the later passes, starting from a field that moves less and less, are not
        # arbitrated (they changed nothing either: the cost of the stage there, +33 %
        # of the clean 1 MPx pair's time, falls to +5 %)
        if pair.arbitration_idle is not None:
            return peaks, pair.arbitration_idle
        from . import sparse_window as sw

        grid = spec.grid
        counts = sw.window_counts(pair.particles, grid, spec.weighting.support)
        judged = counts < plan.sparse_window
        always = plan.sparse_window_always
        if always is not None and always < plan.sparse_window and judged.any():
            # from sparse_window_always images on, only the windows whose own vector is
            # doubtful: where the flow varies across the larger window, its corrector
            # overruled right peaks of vectors that agreed with their neighbours
            # (independent renderer, 512 px: tanh shear 0.165 -> 0.200 px when judged,
            # 0.166 px with this test; docs/presets.md, "Sparse windows")
            shp = grid.shape
            judged &= (counts < always) | sw.doubtful(
                predictor[0] + peaks.dx.reshape(shp), predictor[1] + peaks.dy.reshape(shp),
                peaks.valid.reshape(shp), plan.validation.eps)
        # windows without an image signal (ValidationConfig.signal_min) are not judged:
        # a larger window there reaches into what the empty windows measured and gives a
        # smooth wrong field that no median test sees (a noise patch of 96 px in 256 px:
        # its fill 0.52 -> 1.74 px RMS when they were judged, 0.71 px since)
        empty = masking.no_signal(grid, plan.validation.signal_min)
        if empty is not None and empty.any():
            # nor those whose larger window reaches into such windows (half a window
            # beyond each side): its corrector there is the empty part's (a uniform flow
            # over an unseeded half: the edge row 0.41 -> 0.70 px when judged)
            from .gridfilters import maximum_nearest

            reach = -(-grid.window[0] // 2 // grid.step[0]), -(-grid.window[1] // 2 // grid.step[1])
            size = 2 * max(reach) + 1
            judged &= ~(maximum_nearest(empty.astype(np.uint8), size) > 0)
        big, support = sw.large_grid(grid, spec.weighting.support)
        if big is None or not judged.any():
            return peaks, (0.0, 0.0)
        # only the larger windows whose corrector the judged vectors read (sw.needed; the
        # others no peak): 292 of the 961 of the 1 MPx vortex (1.7 % judged), 588 of 1209
        # on pair_4, 740 of 900 on 2image_0; the OpenCL backend adds their lane partners
        # (Correlator.subset): 480, 832, 896
        need = sw.needed(grid, big, judged)
        part = self._backend.correlate_peaks(img_a, img_b, sw.large_spec(spec, big, support),
                                             fluid=fluid, windows=need)
        big_peaks = sw.spread(part, need, big.size)
        out, taken = sw.arbitrate(peaks, grid, big_peaks, big, judged)
        shares = (float(judged.mean()), float(taken.mean()))
        if np.array_equal(out.dx, peaks.dx) and np.array_equal(out.dy, peaks.dy):
            pair.arbitration_idle = shares
        return out, shares

    @staticmethod
    def _mark_no_signal(plan: MethodPlan, field: _Field, masking: _Masking) -> None:
        """The final field's windows without an image signal flagged and filled from the
        valid vectors (``ValidationConfig.signal_min``, :mod:`pairs_cl.texture`), in place.
        Done once, on the final field: the passes' predictors keep what those windows
        measured (filled in every pass instead, the error of the fluid beside a wall
        with a static reflection line grew: ``wall-glare`` 0.0123 -> 0.0170 px)."""
        vcfg = plan.validation
        ns = masking.no_signal(field.grid, vcfg.signal_min)
        field.u, field.v, field.flags = mark_no_signal(field.u, field.v, field.flags, ns, vcfg)
        if not (np.isfinite(field.u).all() and np.isfinite(field.v).all()):
            # replacement 'none' (or nothing valid left): the result keeps NaN there
            shown = field.shown if field.shown is not None else (field.u, field.v)
            field.shown = tuple(np.where(ns, np.nan, s) for s in shown)
            field.u, field.v = _filled(field.u, field.v, field.flags)
        field.kind = field.coefs = None  # its interpolation coefficients are stale

    def _sweep_final(self, plan: MethodPlan, field: _Field) -> None:
        """The final (filtered) field swept with the median test, in place
        (``ValidationConfig.final_sweeps``, :func:`pairs_cl.validation.sweep_final`): the
        vectors of weak correlation and the fills are judged; a result that keeps what
        was measured (``field.shown``) is left as it is."""
        vcfg = plan.validation
        if vcfg.final_sweeps <= 0 or vcfg.method == "none" or field.shown is not None:
            return
        shp = field.grid.shape
        weak = weak_correlation(field.peaks.ratio.reshape(shp), field.peaks.height.reshape(shp))
        field.u, field.v, field.flags = sweep_final(
            field.u, field.v, field.flags, vcfg, suspect=weak,
            median_stats=self._backend.median_stats(shp, vcfg.radius))
        field.kind = field.coefs = None  # its interpolation coefficients are stale

    @staticmethod
    def _refill_no_signal(plan: MethodPlan, field: _Field) -> None:
        """The windows without signal filled again, in place, from the filtered field's
        valid vectors (:func:`~pairs_cl.validation.replace_outliers` of every rejected
        vector, kept at those windows only), before the final sweeps judge them: their
        fills were made before the filter, from vectors its median test may reject (a
        window at the edge of an unseeded region that passed the passes' test), and kept
        their imprint (a uniform flow half unseeded: fills 2.43 px off, median, max 4.74;
        0.29 / 0.70 filled again).  Filled after the sweeps instead, the sweeps no longer
        smooth the fills: outliers of the real crops 2image_0 (behind the wall) 4 -> 11 of
        2745, against 4 here.  A result that keeps what was measured (``field.shown``)
        has NaN there already."""
        vcfg = plan.validation
        if vcfg.signal_min is None or vcfg.replacement == "none" or field.shown is not None:
            return
        ns = (field.flags & FLAG_NO_SIGNAL) > 0
        if not ns.any():
            return
        u, v, _ = mark_no_signal(field.u, field.v, field.flags, ns, vcfg)
        put = ns & np.isfinite(u) & np.isfinite(v)  # none where no valid vector is left
        field.u = np.where(put, u, field.u)
        field.v = np.where(put, v, field.v)
        field.kind = field.coefs = None  # its interpolation coefficients are stale

    def _denoise(self, plan: MethodPlan, field: _Field,
                 masking: _Masking) -> tuple[float, float] | None:
        """The final field through the configured filter, in place; (noise floor, RMS
        change) in px, or None without a filter.

        The filter runs twice: the validation's median test (without peak substitution)
        runs on the first filtered field, and the vectors it rejects are replaced and left
        out of the second filter's estimate (a vector that a smooth field shows as an
        outlier, which the test on the noisy field could not see)."""
        if self.config.denoise == "none":
            return None
        from .denoise import wiener_field

        shp = field.grid.shape
        height = field.peaks.height.reshape(shp)
        flags = field.flags  # always set: every field comes from _validate
        unmasked = (flags & FLAG_MASKED) == 0
        u = np.where(unmasked, field.u, np.nan)
        v = np.where(unmasked, field.v, np.nan)
        # the vectors the validation replaced stay out of the noise estimate; those whose
        # window reaches into the mask stay as they are (they carry its border error)
        replaced = (flags & ~(FLAG_SUBSTITUTED | FLAG_MASKED)) > 0
        touching = masking.windows(field.grid, 0.0)
        out = wiener_field(u, v, height, exclude=replaced, leave=touching)
        vcfg = plan.validation
        if vcfg.method != "none":
            again = vcfg.replace(substitute_peaks=0)
            ru, rv, rflags = validate(np.where(unmasked, out.u, 0.0),
                                      np.where(unmasked, out.v, 0.0), np.zeros(shp, bool),
                                      again, masked=~unmasked,
                                      median_stats=self._backend.median_stats(shp, vcfg.radius),
                                      no_signal=(flags & FLAG_NO_SIGNAL) > 0)
            bad = (rflags & FLAG_MEDIAN) > 0
            if bad.any():
                flags = flags | np.where(bad, rflags, 0).astype(flags.dtype)
                field.flags = flags
                out = wiener_field(np.where(bad, ru, u), np.where(bad, rv, v), height,
                                   exclude=replaced | bad, leave=touching)
        keep = ~np.isfinite(out.u)
        field.denoised, field.unfiltered = out, (field.u, field.v)
        field.u = np.where(keep, field.u, out.u)
        field.v = np.where(keep, field.v, out.v)
        if field.shown is not None:
            # a result that keeps what was measured (flag-only, or holes): its valid vectors
            # are the filtered ones; outliers, masked vectors and holes stay as they are
            hold = keep | rejected(flags) | ~unmasked
            field.shown = tuple(np.where(hold | ~np.isfinite(s), s, f)
                                for s, f in zip(field.shown, (field.u, field.v), strict=True))
        return out.noise, out.removed

    def _result(self, field: _Field, pre, masked: bool, elapsed: float, passes_run: int,
                stacklevel: int) -> ResultData:
        u, v = field.shown if field.shown is not None else (field.u, field.v)
        if masked:
            blank = (field.flags & FLAG_MASKED) > 0
            u = np.where(blank, np.nan, u)
            v = np.where(blank, np.nan, v)
        offset = (pre.roi[1], pre.roi[0]) if pre.roi is not None else (0, 0)
        shp = field.grid.shape
        data = make_result_data(
            field.grid, u, v, field.flags, field.peaks.ratio.reshape(shp),
            field.peaks.height.reshape(shp), self.config, offset=offset,
            backend=self.backend_name, device=self.device, seconds=elapsed,
            passes_run=passes_run,
        )
        if field.stats is not None:
            from .uncertainty import calibration_for, vector_sigma

            method = calibration_for(self.config).method
            for name, sigma, axis in zip(("u_std", "v_std"), vector_sigma(field, self.config),
                                         "xy", strict=True):
                if masked:
                    sigma = np.where(blank, np.nan, sigma)
                data[name] = (("y", "x"), sigma.astype(np.float32), {
                    "units": "px", "long_name": f"standard uncertainty of the displacement "
                    f"along {axis} (correlation statistics, docs/uncertainty.md)",
                    "comment": f"calibrated on the {method} preset's method"})
        share = valid_fraction(field.flags)
        data.attrs["valid_fraction"] = share
        data.attrs["mostly_invalid"] = int(share < MOSTLY_INVALID)
        empty, signal_share = _no_signal_shares(field.flags)
        data.attrs["no_signal_fraction"] = empty
        if share < MOSTLY_INVALID:
            if empty >= 0.25:  # say why: most of the field sees no particle image
                why = (f"{100 * empty:.0f} % of the windows hold no image signal (flag "
                       f"no_signal: unseeded, dark or out-of-view parts of the frames; a "
                       f"mask or a region of interest leaves them out), and "
                       f"{100 * signal_share:.0f} % of the others passed")
            else:
                why = "the frames barely correlate; check the pair, the seeding or the window size"
            warnings.warn(f"only {100 * share:.0f} % of the vectors passed validation (flags "
                          f"'mostly_invalid'): {why}", QualityWarning, stacklevel=stacklevel + 1)
        if field.widths is not None:
            for axis, w in zip("xy", field.widths, strict=True):
                data[f"window_width_{axis}"] = (
                    ("y", "x"), w.reshape(shp).astype(np.float32),
                    {"units": "px", "long_name": f"adaptive window width along {axis}"})
        return data


def _filled(u, v, flags) -> tuple[np.ndarray, np.ndarray]:
    """``(u, v)`` with every rejected, masked or NaN vector filled from the valid ones
    (the continuous field a predictor needs); zeros where no valid vector is left (no
    displacement, as before the first pass)."""
    holes = rejected(flags) | ((flags & FLAG_MASKED) > 0) | ~np.isfinite(u + v)
    u, v = replace_outliers(u, v, holes)
    if not np.isfinite(u + v).all():
        u, v = np.zeros(np.shape(u)), np.zeros(np.shape(u))
    return u, v


def _no_signal_shares(flags: np.ndarray) -> tuple[float, float]:
    """The share of the windows outside the mask flagged ``no_signal``, and the share of
    the other windows (neither masked nor without signal) that passed validation (0, 1
    where there are none)."""
    flags = np.asarray(flags)
    live = (flags & FLAG_MASKED) == 0
    empty = live & ((flags & FLAG_NO_SIGNAL) != 0)
    n, k = int(np.count_nonzero(live)), int(np.count_nonzero(empty))
    others = live & ~empty
    m = n - k
    passed = int(np.count_nonzero(others & ~rejected(flags)))
    return (k / n if n else 0.0), (passed / m if m else 1.0)


def _sparse_smoothed(field: _Field, plan: MethodPlan, pair: _Pair) -> _Field:
    """The field the next pass starts from: ``field`` smoothed where the frames hold few
    particle images (:mod:`pairs_cl.seeding`); ``field`` itself without the smoothing or
    where the seeding is dense enough everywhere."""
    if pair.seeding is None:
        return field
    from .seeding import regularise

    grid = field.grid
    sigma = _smoothing_width(grid, plan, pair)
    if not np.any(sigma > 0):
        return field
    # the vectors the validation rejected (replaced from their neighbours) and the masked
    # ones give nothing to the smoothing
    trusted = measured(field.flags)
    u, v = regularise(field.u, field.v, sigma, grid.step, trusted=trusted)
    return _Field(grid, u, v, field.flags, field.peaks, field.widths)


def _smoothing_width(grid: Grid, plan: MethodPlan, pair: _Pair) -> np.ndarray:
    """The sparse-seeding smoothing width (px) at the vectors of ``grid``."""
    return pair.seeding.sigma(grid, plan.sparse_smoothing, cap=0.5 * min(grid.window))


def _check_cancel(cancel, spec: PassSpec) -> None:
    if cancel is not None and cancel.is_set():
        raise CancelledError(f"cancelled before pass {spec.position + 1} of {spec.total}")


def _converged(field: _Field, spec: PassSpec, progress) -> tuple[_Field, int]:
    done = spec.position + 1
    log.debug("converged after %d passes", done)
    if progress is not None and done < spec.total:
        progress(spec.total, spec.total)
    return field, done


def piv(frame_a, frame_b, config: PIVConfig | str | None = None, *, backend: str = "opencl",
        **kwargs) -> xr.Dataset:
    """Process one image pair; ``config`` is a PIVConfig or a preset name (default
    ``'accurate'``).  For many pairs make one :class:`Engine` and call its ``process``."""
    return Engine(config, backend=backend).process(frame_a, frame_b, **kwargs)
