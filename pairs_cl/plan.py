"""The method plan: every scheduled pass resolved once, before any pixel is touched.

:func:`resolve_plan` turns a :class:`~pairs_cl.config.PIVConfig`, an image shape and a
backend name into a :class:`MethodPlan`: one frozen :class:`PassSpec` per scheduled pass
(the last pass repeated ``final_iterations`` times), holding everything that pass needs
and nothing it has to work out again - its grid and the previous pass's grid, the image
and predictor interpolations, the weighting window, the search radius, the direct or
adaptive settings, the weighted-average window, how many alternative peaks to keep, and
whether the prefilter may overwrite the frames.  The specifications are hashable: the
backends key their compiled plans by them.

``MethodPlan.describe()`` is what the CLI, the daemon and the front end show before a run.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from .config import AdaptiveConfig, PIVConfig, ValidationConfig
from .interpolation import interpolation_prefiltered
from .windows import Grid, fft_size, make_grid, padded_weight, weighting_window

__all__ = ["WeightSpec", "VelocityWindow", "DirectSpec", "AdaptiveSpec", "PassSpec",
           "MethodPlan", "resolve_plan"]


@dataclass(frozen=True)
class WeightSpec:
    """A correlation weighting window: its kind, plane size (h, w) px and Gaussian sigma;
    ``support`` (h, w) is the interrogation window inside the plane when it is smaller
    (a window that is not a power of two, zero-padded to the FFT size), else None."""

    kind: str
    window: tuple[int, int]
    sigma: float
    support: tuple[int, int] | None = None

    def array(self) -> np.ndarray:
        """The effective weight (h, w), float64 (:func:`pairs_cl.windows.weighting_window`
        of the support, zero-padded to the plane)."""
        if self.support is None:
            return weighting_window(self.kind, self.window, sigma=self.sigma)
        return padded_weight(weighting_window(self.kind, self.support, sigma=self.sigma),
                             self.window)


@dataclass(frozen=True)
class VelocityWindow:
    """The weighted-average step: the predictor at a vector is the dense predictor
    averaged over this window (``radius`` 0: the interpolant at the vector itself)."""

    kind: str
    radius: int
    sigma: float


@dataclass(frozen=True)
class DirectSpec:
    """Direct (spatial, linear) correlation over the search radius (ry, rx) px only."""

    radius: tuple[float, float]


@dataclass(frozen=True)
class AdaptiveSpec:
    """Adaptive window widths (Astarita 2009) for windows of ``window`` px."""

    window: tuple[int, int]
    config: AdaptiveConfig


@dataclass(frozen=True)
class PassSpec:
    """One scheduled pass, fully resolved.

    Attributes
    ----------
    position, total : int
        This pass's place in the schedule (0-based) and the schedule's length.
    config_index : int
        Index of its :class:`~pairs_cl.config.PassConfig` in ``PIVConfig.passes``.
    grid, previous : Grid, Grid or None
        This pass's window grid; the previous pass's (None for the first pass: no
        predictor, the frames are correlated as they are).
    image_interpolation, predictor_interpolation : str or None
        Interpolation of the frames and of the vector field (None for the first pass).
    weighting : WeightSpec
    search_radius : (float, float)
        Largest correction searched (ry, rx), px.
    subpixel : str
    direct : DirectSpec or None
    adaptive : AdaptiveSpec or None
    velocity : VelocityWindow
    n_alt : int
        Alternative peaks kept per window (1, or 2 for a double substitution).
    in_place : bool
        Whether the prefilter may overwrite the frames (when every later pass interpolates
        with one prefiltered kind, the raw frames are not needed again).
    converges : bool
        Whether the convergence test runs after this pass (a repetition of the last pass).
    relaxation : float
        The largest factor of the corrector where the flow's gradient is strong
        (``DeformationConfig.gradient_relaxation`` in the repetitions of the last pass, 1
        in the others: :mod:`pairs_cl.relaxation`).
    """

    position: int
    total: int
    config_index: int
    grid: Grid
    previous: Grid | None
    image_interpolation: str | None
    predictor_interpolation: str | None
    weighting: WeightSpec
    search_radius: tuple[float, float]
    subpixel: str
    direct: DirectSpec | None
    adaptive: AdaptiveSpec | None
    velocity: VelocityWindow
    n_alt: int
    in_place: bool
    converges: bool
    relaxation: float = 1.0

    @property
    def first(self) -> bool:
        return self.previous is None

    def describe(self) -> str:
        """One line: what this pass does."""
        g = self.grid
        kind = ("direct" if self.direct else "FFT") + (", adaptive" if self.adaptive else "")
        sup = self.weighting.support
        size = (f"{g.window[0]}x{g.window[1]}" if sup is None else
                f"{sup[0]}x{sup[1]} (FFT {g.window[0]}x{g.window[1]})")
        s = (f"pass {self.position + 1}/{self.total}: {size} px "
             f"windows every {g.step[0]}x{g.step[1]} px ({g.ny}x{g.nx} vectors), {kind} "
             f"correlation, {self.weighting.kind} weighting, search "
             f"+-{self.search_radius[0]:g}x{self.search_radius[1]:g} px")
        if self.first:
            return s + ", frames as they are"
        avg = (f"averaged over +-{self.velocity.radius} px ({self.velocity.kind})"
               if self.velocity.radius else "at the vectors")
        return (s + f", frames deformed by {self.image_interpolation}"
                f"{' (in place)' if self.in_place else ''}, predictor "
                f"{self.predictor_interpolation} {avg}"
                + (f", corrector x up to {self.relaxation:g} where the gradient is strong"
                   if self.relaxation != 1.0 else ""))


@dataclass(frozen=True)
class MethodPlan:
    """The resolved method for one configuration, image shape and backend."""

    shape: tuple[int, int]
    backend: str
    passes: tuple[PassSpec, ...]
    validation: ValidationConfig
    mask_threshold: float
    convergence: float | None
    uncertainty: str = "none"
    sparse_smoothing: float = 0.0  # DeformationConfig.sparse_smoothing (pairs_cl.seeding)
    sparse_window: float = 0.0  # CorrelationConfig.sparse_window (pairs_cl.sparse_window)
    sparse_window_always: float | None = None  # CorrelationConfig.sparse_window_always

    @cached_property
    def last_grid(self) -> Grid:
        return self.passes[-1].grid

    def describe(self) -> str:
        """What will run, one line per pass (for the CLI, the daemon and the front end)."""
        v = self.validation
        head = (f"{self.shape[0]}x{self.shape[1]} px on {self.backend}: "
                f"{len(self.passes)} passes, validation {v.method}"
                + (f" (threshold {v.threshold:g}, radius {v.radius})" if v.method != "none"
                   else "")
                + (f", stop when the RMS change < {self.convergence:g} px"
                   if self.convergence is not None else "")
                + (f", uncertainty by {self.uncertainty}" if self.uncertainty != "none"
                   else "")
                + (f", predictor smoothed where the seeding is sparse (x"
                   f"{self.sparse_smoothing:g} the particle spacing)"
                   if self.sparse_smoothing > 0 else "")
                + (f", windows of < {self.sparse_window:g} effective particle images "
                   f"arbitrated by windows twice their size" if self.sparse_window > 0
                   else "")
                + (f" (from {self.sparse_window_always:g} only where their vector is doubtful)"
                   if self.sparse_window > 0 and self.sparse_window_always is not None
                   and self.sparse_window_always < self.sparse_window else ""))
        return "\n".join([head] + ["  " + p.describe() for p in self.passes])


def resolve_plan(config: PIVConfig, shape, backend: str = "opencl") -> MethodPlan:
    """Resolve ``config`` for images of ``shape`` (after pre-processing) on ``backend``.

    Raises :class:`~pairs_cl.errors.InputError` when a pass's window is larger than the
    image.
    """
    shape = (int(shape[0]), int(shape[1]))
    cfg = config
    # a window that is not a power of two is correlated in the next power of two's plane,
    # zero-padded: its grid is that plane's (same centres; the plane stays in the image)
    grids = [make_grid(shape, fft_size(p.window), p.step) for p in cfg.passes]
    schedule = cfg.pass_schedule()
    total = len(schedule)
    sigma = cfg.correlation.gaussian_sigma
    later = {cfg.deformation.image_interpolation_of(n, total) for n in range(1, total)}
    in_place = len(later) == 1 and interpolation_prefiltered(next(iter(later)))
    n_alt = 2 if cfg.validation.substitute_peaks >= 2 else 1
    specs = []
    for n, i in enumerate(schedule):
        p, grid = cfg.passes[i], grids[i]
        previous = None if n == 0 else grids[schedule[n - 1]]
        repeat = n >= len(cfg.passes) and previous == grid  # a repeat of the last pass
        vkind, vradius = cfg.pass_velocity_window(i)
        specs.append(PassSpec(
            position=n, total=total, config_index=i, grid=grid, previous=previous,
            image_interpolation=(None if n == 0
                                 else cfg.deformation.image_interpolation_of(n, total)),
            predictor_interpolation=(None if n == 0
                                     else cfg.deformation.predictor_interpolation),
            weighting=WeightSpec(cfg.pass_weighting(i), grid.window, sigma,
                                 None if tuple(p.window) == grid.window else tuple(p.window)),
            search_radius=tuple(float(r) for r in p.search_radius),
            subpixel=cfg.correlation.subpixel,
            direct=DirectSpec(tuple(float(r) for r in p.search_radius)) if p.direct else None,
            adaptive=AdaptiveSpec(grid.window, cfg.adaptive) if (p.adaptive and n) else None,
            velocity=VelocityWindow(vkind, vradius, sigma),
            n_alt=n_alt, in_place=in_place,
            converges=cfg.convergence is not None and repeat,
            relaxation=cfg.deformation.gradient_relaxation if repeat else 1.0,
        ))
    return MethodPlan(shape, backend, tuple(specs), cfg.validation,
                      cfg.correlation.mask_threshold, cfg.convergence,
                      cfg.correlation.uncertainty, cfg.deformation.sparse_smoothing,
                      cfg.correlation.sparse_window, cfg.correlation.sparse_window_always)
