"""Processing configuration: small frozen objects, one per concept, validated when made.

* :class:`PassConfig` - one pass of the multigrid loop (window, grid step, maximum
  displacement, optional per-pass weighting);
* :class:`CorrelationConfig` - the correlation predictor (weighting window, sub-pixel fit);
* :class:`ValidationConfig` - the vector validation and replacement;
* :class:`DeformationConfig` - dense predictor, image deformation and the weighted-average
  step;
* :class:`AdaptiveConfig` - the adaptive window widths;
* :class:`PreprocessConfig` - per-frame pre-processing (:mod:`pairs_cl.preprocess` runs it);
* :class:`PIVConfig` - all of the above, the whole method.

Every object converts to a plain dict (``to_dict``) carrying ``schema_version`` and back
(``from_dict``), so configurations travel as JSON/TOML files or msgpack messages.  The
names each option may take come from :mod:`pairs_cl.registry`.  Every configuration type
lives here; only :func:`load_config` / :func:`parse_config` look a preset up (lazily:
:mod:`pairs_cl.presets` is built from these types).
"""

from __future__ import annotations

import dataclasses
import json
import math
import tomllib
import warnings
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from . import registry
from .errors import ConfigError

__all__ = [
    "SCHEMA_VERSION",
    "WEIGHTINGS",
    "SUBPIXEL_METHODS",
    "INTERPOLATIONS",
    "PassConfig",
    "CorrelationConfig",
    "ValidationConfig",
    "DeformationConfig",
    "AdaptiveConfig",
    "PreprocessConfig",
    "ROTATIONS",
    "FLIPS",
    "STATIONARY_MODES",
    "PIVConfig",
    "load_config",
    "read_config_file",
    "parse_config",
    "check_choice",
    "check_number",
    "check_int",
    "check_polygons",
]

SCHEMA_VERSION = 1

#: Correlation weighting windows (applied as sqrt to both frames, so that the effective
#: weight of the displacement in a window is the named window itself).
WEIGHTINGS = tuple(registry.WEIGHTINGS)
#: Sub-pixel peak estimators.
SUBPIXEL_METHODS = tuple(registry.SUBPIXEL_ESTIMATORS)
#: Interpolation kinds for the dense predictor and the image deformation: bilinear, Keys'
#: bicubic convolution, linear interpolation on simplexes (triangles), the FFT shift
#: theorem, windowed sinc, and B-splines of orders 2 to 7 (with their prefilters).
INTERPOLATIONS = tuple(registry.INTERPOLATION_KINDS)
#: 'median': the normalized median test (Westerweel & Scarano 2005, "universal outlier
#: detection"); 'classic': the plain median test (Westerweel 1994, threshold in px).
VALIDATION_METHODS = tuple(registry.VALIDATION_METHODS)
REPLACEMENTS = tuple(registry.REPLACEMENTS)
#: Per-vector uncertainty estimates.
UNCERTAINTY_METHODS = tuple(registry.UNCERTAINTY_METHODS)
#: The final-field filters of :attr:`PIVConfig.denoise` (:mod:`pairs_cl.denoise`).
DENOISERS = ("none", "wiener")
#: Windows of the weighted-average step (the same family as the correlation's).
VELOCITY_WINDOWS = WEIGHTINGS


def _fail(owner: str, name: str, msg: str, value: Any) -> ConfigError:
    return ConfigError(f"{owner}.{name} {msg}; got {value!r}")


def check_choice(owner: str, name: str, value: Any, allowed: tuple[str, ...]) -> str:
    if not isinstance(value, str) or value.lower() not in allowed:
        raise _fail(owner, name, f"must be one of {', '.join(map(repr, allowed))}", value)
    return value.lower()


def check_number(owner: str, name: str, value: Any, *, lo: float | None = None,
            lo_open: bool = False, hi: float | None = None) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise _fail(owner, name, "must be a finite number", value)
    if lo is not None and (value < lo or (lo_open and value == lo)):
        raise _fail(owner, name, f"must be {'>' if lo_open else '>='} {lo}", value)
    if hi is not None and value > hi:
        raise _fail(owner, name, f"must be <= {hi}", value)
    return float(value)


def check_int(owner: str, name: str, value: Any, *, lo: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        if isinstance(value, float) and value.is_integer():
            value = int(value)
        else:
            raise _fail(owner, name, "must be an integer", value)
    if value < lo:
        raise _fail(owner, name, f"must be >= {lo}", value)
    return int(value)


def _pair(owner: str, name: str, value: Any, *, lo: int) -> tuple[int, int]:
    """An int or an (h, w) pair of ints -> (h, w)."""
    if isinstance(value, (list, tuple)):
        if len(value) != 2:
            raise _fail(owner, name, "must be an integer or a pair (height, width)", value)
        return (check_int(owner, name, value[0], lo=lo), check_int(owner, name, value[1], lo=lo))
    v = check_int(owner, name, value, lo=lo)
    return (v, v)


def _set(obj, name, value):
    object.__setattr__(obj, name, value)


class _Serialisable:
    """to_dict / from_dict for the frozen config dataclasses."""

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, _Serialisable):
                v = v.to_dict()
            elif isinstance(v, tuple):
                v = [x.to_dict() if isinstance(x, _Serialisable) else x for x in v]
            out[f.name] = v
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]):
        if not isinstance(data, Mapping):
            raise ConfigError(f"{cls.__name__} must be given as a table/dict; got {data!r}")
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known - {"schema_version"})
        if unknown:
            raise ConfigError(
                f"{cls.__name__} has no field(s) {', '.join(unknown)}; "
                f"known fields: {', '.join(sorted(known))}"
            )
        return cls(**{k: v for k, v in data.items() if k in known})

    def replace(self, **changes):
        """A copy with some fields changed (validated again); an unknown field name is a
        :class:`ConfigError` that lists the known ones."""
        known = {f.name for f in fields(self)}
        unknown = sorted(set(changes) - known)
        if unknown:
            raise ConfigError(
                f"{type(self).__name__} has no field(s) {', '.join(unknown)}; "
                f"known fields: {', '.join(sorted(known))}")
        return dataclasses.replace(self, **changes)


@dataclass(frozen=True)
class PassConfig(_Serialisable):
    """One pass of the multigrid loop.

    Parameters
    ----------
    window : int or (int, int)
        Interrogation window size in px, square or (height, width); even sizes from 8 to
        256.  A size that is not a power of two (24, 48, ...) is correlated zero-padded in
        the FFT of the next power of two (see :func:`pairs_cl.windows.fft_size`); such a
        pass is neither ``direct`` nor ``adaptive``.
    step : int or (int, int)
        Grid step in px (window minus overlap), square or (dy, dx).
    max_displacement : float, optional
        Largest correction searched in the correlation plane, in px (at most half the
        window minus one).
    max_displacement_fraction : float, optional
        The same as a fraction of the window size (per axis), e.g. 0.25.  Give at most one
        of the two; with neither, a quarter of the window (the one-quarter rule).
    weighting : str, optional
        Correlation weighting window for this pass; default the one of
        :class:`CorrelationConfig`.
    velocity_window, velocity_radius : optional
        The weighted-average step of this pass; default those of
        :class:`DeformationConfig`.
    direct : bool
        Direct (spatial) correlation: the linear (not circular) correlation of the
        weighted windows over the search range only - no wrap-around; cheaper than the
        FFT for small search radii.
    adaptive : bool
        Adaptive resolution (Astarita 2009): each window's weighting width along x and y
        adapts to the local flow (see :class:`AdaptiveConfig`); needs a previous pass.
    """

    window: Any = 32
    step: Any = 16
    max_displacement: float | None = None
    max_displacement_fraction: float | None = None
    weighting: str | None = None
    velocity_window: str | None = None
    velocity_radius: int | None = None
    direct: bool = False
    adaptive: bool = False

    def __post_init__(self):
        o = "PassConfig"
        win = _pair(o, "window", self.window, lo=8)
        for n in win:
            if n % 2 or n > 256:
                raise _fail(o, "window", "sizes must be even numbers between 8 and 256",
                            self.window)
        _set(self, "window", win)
        _set(self, "step", _pair(o, "step", self.step, lo=1))
        if self.max_displacement is not None and self.max_displacement_fraction is not None:
            raise ConfigError("PassConfig: give max_displacement (px) or "
                              "max_displacement_fraction, not both")
        if self.max_displacement is not None:
            md = check_number(o, "max_displacement", self.max_displacement, lo=1.0)
            limit = min(win) / 2 - 1
            if md > limit:
                raise _fail(o, "max_displacement",
                            f"must be <= {limit:g} px (half the window minus one) for window {win}",
                            self.max_displacement)
            _set(self, "max_displacement", md)
        if self.max_displacement_fraction is not None:
            f = check_number(o, "max_displacement_fraction", self.max_displacement_fraction,
                        lo=0.0, lo_open=True)
            limit = 0.5 - 1.0 / min(win)
            if f > limit or f * min(win) < 1.0:
                raise _fail(o, "max_displacement_fraction",
                            f"must give 1 px to half the window minus one px (<= {limit:g}) "
                            f"for window {win}", self.max_displacement_fraction)
            _set(self, "max_displacement_fraction", f)
        if self.weighting is not None:
            _set(self, "weighting", check_choice(o, "weighting", self.weighting, WEIGHTINGS))
        if self.velocity_window is not None:
            _set(self, "velocity_window",
                 check_choice(o, "velocity_window", self.velocity_window, VELOCITY_WINDOWS))
        if self.velocity_radius is not None:
            _set(self, "velocity_radius",
                 check_int(o, "velocity_radius", self.velocity_radius, lo=0))
        if not isinstance(self.direct, bool):
            raise _fail(o, "direct", "must be true or false", self.direct)
        if not isinstance(self.adaptive, bool):
            raise _fail(o, "adaptive", "must be true or false", self.adaptive)
        if self.adaptive and self.direct:
            raise ConfigError("PassConfig: adaptive resolution runs on the FFT correlation; "
                              "set direct = false for an adaptive pass")
        if any(n & (n - 1) for n in win) and (self.direct or self.adaptive):
            raise _fail(o, "window", "a window that is not a power of two is correlated "
                        "zero-padded by FFT; direct and adaptive passes take powers of two",
                        self.window)
        if self.direct and max(win) > 64:
            raise _fail(o, "direct", "direct correlation takes windows of at most 64 px "
                        f"(this pass has {win}); use the FFT correlation for larger windows",
                        self.direct)

    def to_dict(self) -> dict[str, Any]:
        d = super().to_dict()
        d["window"], d["step"] = list(self.window), list(self.step)
        return d

    @property
    def search_radius(self) -> tuple[float, float]:
        """(ry, rx): the maximum displacement searched along y and x, in px."""
        if self.max_displacement is not None:
            return (self.max_displacement, self.max_displacement)
        f = self.max_displacement_fraction or 0.25
        return (max(1.0, f * self.window[0]), max(1.0, f * self.window[1]))


@dataclass(frozen=True)
class CorrelationConfig(_Serialisable):
    """The correlation predictor.

    Parameters
    ----------
    weighting : str
        Correlation weighting window (default of every pass), one of :data:`WEIGHTINGS`
        (see :func:`pairs_cl.windows.window_profile` for their definitions).
    gaussian_sigma : float
        Standard deviation of the ``gaussian`` windows as a fraction of their size.
    mask_threshold : float
        Windows with more than this share of masked pixels give no vector.
    subpixel : {'gauss3', 'gauss2d'}
        Sub-pixel estimator: separable 3-point Gaussian fit, or a 2-D Gaussian fitted by
        least squares to the 3x3 neighbourhood of the peak.
    uncertainty : {'none', 'statistics'}
        Per-vector uncertainty (``u_std``, ``v_std`` in the result, px): ``statistics``
        computes the correlation statistics of the last pass's windows on the device
        (Wieneke 2015; see ``docs/uncertainty.md``).
    sparse_window : float
        In every pass that keeps the previous pass's window size, a window holding fewer
        than this many particle
        images (an effective count in frame A, :mod:`pairs_cl.sparse_window`) is
        arbitrated by a window twice its size around the same point on the same deformed
        frames: the window's own peak nearest the larger window's corrector is kept if
        within 1 px, else the larger window's corrector is taken.  0 (the default) turns
        it off.
    sparse_window_always : float, optional
        With ``sparse_window``: only the windows of fewer than this many effective
        particle images are arbitrated whatever their vector; those between it and
        ``sparse_window`` only where their own vector is doubtful, its normalized median
        residual among its 3x3 neighbours over
        :data:`pairs_cl.sparse_window.DOUBT` (where the flow varies across the larger
        window its corrector is another displacement: docs/presets.md, "Sparse
        windows", where 8 is measured; 8 in ``accurate``).  None (the default), or a
        count of at least ``sparse_window``: every window under ``sparse_window`` is.
    """

    weighting: str = "blackman"
    subpixel: str = "gauss3"
    gaussian_sigma: float = 0.2
    mask_threshold: float = 0.5
    uncertainty: str = "none"
    sparse_window: float = 0.0
    sparse_window_always: float | None = None

    def __post_init__(self):
        _set(self, "weighting",
             check_choice("CorrelationConfig", "weighting", self.weighting, WEIGHTINGS))
        _set(self, "gaussian_sigma", check_number("CorrelationConfig", "gaussian_sigma",
                                             self.gaussian_sigma, lo=0.02, hi=2.0))
        _set(self, "mask_threshold", check_number("CorrelationConfig", "mask_threshold",
                                             self.mask_threshold, lo=0.0, hi=1.0))
        _set(self, "subpixel",
             check_choice("CorrelationConfig", "subpixel", self.subpixel, SUBPIXEL_METHODS))
        _set(self, "uncertainty", check_choice("CorrelationConfig", "uncertainty",
                                               self.uncertainty, UNCERTAINTY_METHODS))
        _set(self, "sparse_window", check_number("CorrelationConfig", "sparse_window",
                                                 self.sparse_window, lo=0.0, hi=1000.0))
        if self.sparse_window_always is not None:
            _set(self, "sparse_window_always",
                 check_number("CorrelationConfig", "sparse_window_always",
                              self.sparse_window_always, lo=0.0, hi=1000.0))


@dataclass(frozen=True)
class ValidationConfig(_Serialisable):
    """Vector validation and replacement.

    Parameters
    ----------
    method : {'median', 'classic', 'none'}
        ``'median'``: the normalized median test (Westerweel & Scarano 2005): a vector is an
        outlier when ``|u - med| / (median residual + eps)`` (norm over both components)
        exceeds ``threshold``.  ``'classic'``: the plain median test, an outlier when
        ``|u - med|`` exceeds ``threshold`` px.
    threshold : float
        Default 2 (dimensionless for 'median', px for 'classic').
    eps : float
        Noise level in px added to the median residual (default 0.1 px).
    radius : int
        Neighbourhood half-size: 1 gives the 3x3 neighbourhood, 2 the 5x5.
    peak_ratio_min : float, optional
        Vectors whose first-to-second peak ratio is below this are rejected (e.g. 1.2).
    peak_height_min : float, optional
        Vectors whose normalised correlation peak is below this are rejected (e.g. 0.1).
    signal_min : float, optional
        The 'no signal' test (:mod:`pairs_cl.texture`): a window whose image texture
        (the RMS of a band-pass at the particle-image scale over the frame's own camera
        noise, estimated from the frame; ~1 on pure noise) is below this in frame A or B
        holds no usable signal: its vector is flagged ``no_signal``, left out of the
        median test's neighbourhoods and filled from valid neighbours (e.g. 1.15, as in
        ``accurate``; None: no test).
    signal_particles : int, optional
        With ``signal_min``: a window whose texture is below ``signal_min`` still holds a
        signal when frames A and B hold at least this many particle images in it (the
        geometric mean of their counts)
        (:func:`pairs_cl.texture.particle_blocks`: each over its local background by 4
        times the local noise), so that a thinned seeding over a dark background is
        measured where the frame's noise estimate is that of its dense seeding elsewhere
        (PIV Challenge 2001 case A's vortex core; e.g. 8, as in ``accurate``; None: the
        texture alone decides).  Per window, whatever the pass's window size.  Needs
        ``signal_min`` (a ConfigError without it: the count would never be used).
    final_sweeps : int
        Sweeps of the median test over the final field, after the filter
        (``PIVConfig.denoise``) and the replacements: each sweep replaces the vectors of
        weak correlation (peak ratio < 2 or height < half the median) and the fills of
        windows without signal that fail the test (this ``method``, ``threshold``, ``eps``,
        ``radius``) by the median of their neighbours; it stops early once none fails (e.g.
        10, as in ``accurate``; 0: none).  A result that keeps its outliers
        (``replacement = 'none'``) is left as it is.
    substitute_peaks : int
        0, 1 or 2: before replacing an outlier, try its second (and third) correlation peak
        and keep the first that passes the median test.
    replacement : {'average', 'weighted', 'none'}
        Remaining outliers become the mean ('average') or the inverse-distance weighted
        mean ('weighted') of their valid 3x3 neighbours; 'none' flags them and keeps them
        as measured in the result (NaN where there was no peak; the next pass's predictor
        still fills them with the mean, since a predictor has to be continuous).  Before
        version 0.4 this field was named ``replace`` (which hid :meth:`replace`); files
        and maps with the old key are still read, with a deprecation note.
    """

    method: str = "median"
    threshold: float = 2.0
    eps: float = 0.1
    radius: int = 1
    peak_ratio_min: float | None = None
    peak_height_min: float | None = None
    signal_min: float | None = None
    signal_particles: int | None = None
    final_sweeps: int = 0
    substitute_peaks: int = 0
    replacement: str = "average"

    def __post_init__(self):
        o = "ValidationConfig"
        _set(self, "method", check_choice(o, "method", self.method, VALIDATION_METHODS))
        _set(self, "threshold", check_number(o, "threshold", self.threshold, lo=0.0, lo_open=True))
        _set(self, "eps", check_number(o, "eps", self.eps, lo=0.0))
        _set(self, "radius", check_int(o, "radius", self.radius, lo=1))
        if self.radius > 3:
            raise _fail(o, "radius", "must be 1, 2 or 3", self.radius)
        if self.peak_ratio_min is not None:
            _set(self, "peak_ratio_min",
                 check_number(o, "peak_ratio_min", self.peak_ratio_min, lo=1.0))
        if self.peak_height_min is not None:
            _set(self, "peak_height_min",
                 check_number(o, "peak_height_min", self.peak_height_min, lo=0.0, hi=1.0))
        if self.signal_min is not None:
            _set(self, "signal_min",
                 check_number(o, "signal_min", self.signal_min, lo=0.0, lo_open=True))
        if self.signal_particles is not None:
            _set(self, "signal_particles",
                 check_int(o, "signal_particles", self.signal_particles, lo=1))
            if self.signal_min is None:  # the count qualifies the texture test alone
                raise _fail(o, "signal_particles", "needs signal_min to be set (or clear "
                            "signal_particles too)", self.signal_particles)
        _set(self, "final_sweeps", check_int(o, "final_sweeps", self.final_sweeps, lo=0))
        _set(self, "substitute_peaks",
             check_int(o, "substitute_peaks", self.substitute_peaks, lo=0))
        if self.substitute_peaks > 2:
            raise _fail(o, "substitute_peaks", "must be 0, 1 or 2", self.substitute_peaks)
        _set(self, "replacement",
             check_choice(o, "replacement", self.replacement, REPLACEMENTS))

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> ValidationConfig:
        return super().from_dict(_renamed_keys(data))


def _renamed_keys(data):
    """A validation table with the former key ``replace`` renamed ``replacement`` (with a
    deprecation note); anything else as it is."""
    if isinstance(data, Mapping) and "replace" in data:
        if "replacement" in data:
            raise ConfigError("ValidationConfig: give replacement (the old name "
                              "'replace' is deprecated), not both")
        warnings.warn("ValidationConfig: the key 'replace' is deprecated; name it "
                      "'replacement'", DeprecationWarning, stacklevel=4)
        data = {("replacement" if k == "replace" else k): v for k, v in data.items()}
    return data


@dataclass(frozen=True)
class DeformationConfig(_Serialisable):
    """Dense predictor, image deformation and the weighted-average step.

    Parameters
    ----------
    image_interpolation : {'bilinear', 'bspline3'}
        Interpolation of the images when they are deformed (B-spline includes its
        prefilter).
    predictor_interpolation : {'bilinear', 'bspline3'}
        Interpolation of the vector field to every pixel (the dense predictor).
    velocity_window : {'tophat'}
        Window of the weighted-average step: the predictor added to the corrector is the
        dense predictor averaged over this window around each vector.
    velocity_radius : int
        Half-width of that window in px; 0 takes the dense predictor at the vector
        position itself.
    final_image_interpolation : str, optional
        Image interpolation of the last ``final_passes`` passes (e.g. a cheap kind for the
        early passes and a high-order B-spline at the end).
    final_passes : int
        How many of the last passes use ``final_image_interpolation``.
    sparse_smoothing : float
        Where the seeding is sparse (fewer than one particle image per vector cell,
        counted in the frames: ``seeding.CELL_SHARE``), the field the next pass deforms
        the frames by is smoothed by a Gaussian of ``sparse_smoothing * sqrt(s^2 -
        step_y * step_x)`` px (at most half the pass's window), ``s = 1 / sqrt(density)``
        the local spacing of the particle images (:mod:`pairs_cl.seeding`): between the
        particles the field is not measured, and without it keeps the earlier passes'
        errors.  0 (the default) turns it off; the result of the last pass is not
        smoothed.
    gradient_relaxation : float
        Over-relaxation of the final iterations (the repetitions of the last pass) where
        the flow has a strong gradient: there the corrector is multiplied by up to this
        factor (1 to 2), ramped in with the predictor's velocity gradient from 0.08 to
        0.16 px/px (2.6 to 5 px across a 32 px window), the extra step at most 0.15 px
        long (:mod:`pairs_cl.relaxation`).  A
        window over a gradient measures only part of the predictor's error there (its
        weighting averages the error over the window), and the iterations converge
        slowly; the larger step converges in 4 iterations about as far as 8 plain ones,
        at no cost, and leaves uniform and gently varying regions as they were
        (``docs/presets.md``, "Strong gradients").  1 (the default) turns it off.
    """

    image_interpolation: str = "bspline3"
    predictor_interpolation: str = "bspline3"
    velocity_window: str = "tophat"
    velocity_radius: int = 0
    final_image_interpolation: str | None = None
    final_passes: int = 0
    sparse_smoothing: float = 0.0
    gradient_relaxation: float = 1.0

    def __post_init__(self):
        o = "DeformationConfig"
        _set(self, "image_interpolation",
             check_choice(o, "image_interpolation", self.image_interpolation, INTERPOLATIONS))
        _set(self, "predictor_interpolation",
             check_choice(o, "predictor_interpolation", self.predictor_interpolation,
                          INTERPOLATIONS))
        _set(self, "velocity_window",
             check_choice(o, "velocity_window", self.velocity_window, VELOCITY_WINDOWS))
        _set(self, "velocity_radius", check_int(o, "velocity_radius", self.velocity_radius, lo=0))
        if self.final_image_interpolation is not None:
            _set(self, "final_image_interpolation",
                 check_choice(o, "final_image_interpolation", self.final_image_interpolation,
                         INTERPOLATIONS))
        _set(self, "final_passes", check_int(o, "final_passes", self.final_passes, lo=0))
        if self.final_passes and self.final_image_interpolation is None:
            raise _fail(o, "final_passes", "needs final_image_interpolation to be set",
                        self.final_passes)
        _set(self, "sparse_smoothing",
             check_number(o, "sparse_smoothing", self.sparse_smoothing, lo=0.0, hi=4.0))
        _set(self, "gradient_relaxation",
             check_number(o, "gradient_relaxation", self.gradient_relaxation, lo=1.0, hi=2.0))

    def image_interpolation_of(self, index: int, n_passes: int) -> str:
        """The image interpolation that pass ``index`` (of ``n_passes``) uses."""
        if self.final_image_interpolation and index >= n_passes - self.final_passes:
            return self.final_image_interpolation
        return self.image_interpolation


@dataclass(frozen=True)
class AdaptiveConfig(_Serialisable):
    """Adaptive spatial resolution after Astarita (2009), for passes with ``adaptive``.

    Each window gets its own weighting window (``weighting``), with a width along x and
    along y chosen from the previous field: the width that minimises the sum of the
    modulation error of a weighted average over a curved field (half the window's second
    moment times the local second derivative) and the random error (``random_error`` px
    at the pass's full window, growing as 1/width), between ``min_width`` and the pass's
    window.  Where the flow is curved the window shrinks, where it is smooth it grows.

    Parameters
    ----------
    weighting : str
        The family of the adaptive windows (default Blackman).  A ``gaussian`` family has
        a standard deviation of 0.2 of each width (``CorrelationConfig.gaussian_sigma``
        sets the fixed window of the other passes, not these).
    min_width : int
        Smallest window width, px (>= 8).
    random_error : float
        Random error of the measurement with the full window, px.
    width_step : int
        Widths are chosen from min_width, min_width + width_step, ... up to the window.
    """

    weighting: str = "blackman"
    min_width: int = 12
    random_error: float = 0.03
    width_step: int = 2

    def __post_init__(self):
        o = "AdaptiveConfig"
        _set(self, "weighting", check_choice(o, "weighting", self.weighting, WEIGHTINGS))
        _set(self, "min_width", check_int(o, "min_width", self.min_width, lo=8))
        _set(self, "random_error",
             check_number(o, "random_error", self.random_error, lo=0.0, lo_open=True))
        _set(self, "width_step", check_int(o, "width_step", self.width_step, lo=1))


#: Allowed rotations, degrees counter-clockwise as displayed (numpy.rot90).
ROTATIONS = (0, 90, 180, 270)
#: Allowed flips: 'horizontal' mirrors left-right (x -> W-1-x), 'vertical' upside down.
FLIPS = ("none", "horizontal", "vertical")
#: What PreprocessConfig.stationary does with light that is the same in both frames of a
#: pair: nothing, or find it in the pair and take it away (pairs_cl.stationary)
STATIONARY_MODES = ("none", "auto")


@dataclass(frozen=True)
class PreprocessConfig(_Serialisable):
    """How each frame is pre-processed before the correlation (see the module docstring
    for the order of the steps).

    Parameters
    ----------
    roi : (int, int, int, int), optional
        Region of interest ``(y0, x0, height, width)`` in px, in the image *after* the
        rotation and flip; checked against each image when it is processed.  Default:
        the whole image.
    rotate : {0, 90, 180, 270}
        Rotation in degrees counter-clockwise as the image is displayed (row 0 at the
        top), the same as ``numpy.rot90(image, rotate // 90)``.  For a clockwise
        quarter turn use 270.
    flip : {'none', 'horizontal', 'vertical'}
        Applied after the rotation: 'horizontal' mirrors left-right (``x -> W-1-x``),
        'vertical' turns upside down (``y -> H-1-y``).
    cap : float, optional
        Intensity capping: pixels above ``mean + cap * std`` of the frame (inside the
        ROI) are set to that level.  Typical values 1 to 3.  Default: no capping.
    highpass : float, optional
        Sigma in px of the Gaussian-smoothed copy subtracted from the frame (negative
        values clipped to 0); a few particle diameters, e.g. 4 to 8.  Default: none.
    mask_polygons : list of polygons
        Each polygon a list of at least three ``(x, y)`` vertices in px on the raw
        camera image (x = column, y = row downwards, centre of pixel (0, 0) at
        (0.0, 0.0)); pixels whose centres lie inside (even-odd rule) are masked.
    stationary : {'none', 'auto'}
        Light that is the same in frame A and frame B, and does not move between
        them, in thin extended regions (a reflection band, a glare line; not a wall
        with its glow, not a body: mask those), estimated from the pair itself and subtracted from
        both frames after the steps above (:mod:`pairs_cl.stationary`; the engine does
        it, :func:`pairs_cl.preprocess.apply` works on one frame and leaves it); 'auto'
        leaves a pair in which none is found unchanged.  Default 'none'; the
        ``accurate`` preset sets 'auto'.
    """

    roi: Any = None
    rotate: int = 0
    flip: str = "none"
    cap: float | None = None
    highpass: float | None = None
    mask_polygons: Any = ()
    stationary: str = "none"

    def __post_init__(self):
        o = "PreprocessConfig"
        if self.roi is not None:
            _set(self, "roi", _roi(o, self.roi))
        rot = self.rotate
        if isinstance(rot, bool) or not isinstance(rot, (int, float)) or rot not in ROTATIONS:
            raise _fail(o, "rotate",
                        "must be one of 0, 90, 180, 270 (degrees counter-clockwise, as "
                        "numpy.rot90; use 270 for a clockwise quarter turn)", rot)
        _set(self, "rotate", int(rot))
        _set(self, "flip", check_choice(o, "flip", self.flip, FLIPS))
        if self.cap is not None:
            _set(self, "cap", check_number(o, "cap", self.cap, lo=0.0, lo_open=True))
        if self.highpass is not None:
            _set(self, "highpass", check_number(o, "highpass", self.highpass, lo=0.0, lo_open=True))
        _set(self, "mask_polygons", check_polygons(o, self.mask_polygons))
        _set(self, "stationary", check_choice(o, "stationary", self.stationary,
                                              STATIONARY_MODES))

    def to_dict(self) -> dict[str, Any]:
        return {
            "roi": None if self.roi is None else list(self.roi),
            "rotate": self.rotate,
            "flip": self.flip,
            "cap": self.cap,
            "highpass": self.highpass,
            "mask_polygons": [[list(v) for v in poly] for poly in self.mask_polygons],
            "stationary": self.stationary,
        }

    @property
    def is_identity(self) -> bool:
        """True when :func:`apply` leaves a frame unchanged (no background aside)."""
        return (self.roi is None and self.rotate == 0 and self.flip == "none"
                and self.cap is None and self.highpass is None)


def _roi(o: str, value: Any) -> tuple[int, int, int, int]:
    if not isinstance(value, (list, tuple)) or len(value) != 4:
        raise _fail(o, "roi", "must be None or (y0, x0, height, width) in px", value)
    try:
        y0, x0 = (check_int(o, "roi", v, lo=0) for v in value[:2])
        h, w = (check_int(o, "roi", v, lo=1) for v in value[2:])
    except ConfigError:
        raise _fail(o, "roi", "must be (y0, x0, height, width): integers, y0 and x0 >= 0, "
                    "height and width >= 1", value) from None
    return (y0, x0, h, w)


def check_polygons(o: str, value: Any, field: str = "mask_polygons") -> tuple:
    if value is None:
        return ()
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if isinstance(value, (str, bytes, Mapping)) or not isinstance(value, (list, tuple)):
        raise _fail(o, field, "must be a list of polygons, each a list of (x, y) "
                    "vertices in px", value)
    out = []
    for i, poly in enumerate(value):
        name = f"{field}[{i}]"
        if isinstance(poly, np.ndarray):
            poly = poly.tolist()
        if isinstance(poly, (str, bytes, Mapping)) or not isinstance(poly, (list, tuple)):
            raise _fail(o, name, "must be a list of (x, y) vertices in px", poly)
        if len(poly) < 3:
            raise _fail(o, name, "must have at least 3 vertices (x, y)", poly)
        verts = []
        for j, v in enumerate(poly):
            if not isinstance(v, (list, tuple)) or len(v) != 2:
                raise _fail(o, f"{name}[{j}]", "must be a vertex (x, y) in px", v)
            verts.append((check_number(o, f"{name}[{j}]", v[0]),
                          check_number(o, f"{name}[{j}]", v[1])))
        out.append(tuple(verts))
    return tuple(out)



@dataclass(frozen=True)
class PIVConfig(_Serialisable):
    """The whole 2C PIV method: the passes and the options of each stage.

    Parameters
    ----------
    passes : sequence of PassConfig
        The multigrid passes, first to last.
    correlation, validation, deformation : the stages' options.
    preprocess : PreprocessConfig
        Per-pair image pre-processing (region of interest, rotation, capping, high-pass,
        mask polygons).
    adaptive : AdaptiveConfig
        Options of the adaptive passes.
    final_iterations : int
        Repeat the last pass this many more times (the iteration of the paper's Figure 3).
    convergence : float, optional
        Stop repeating the last pass once the RMS change of the field between two
        iterations is below this (px).
    denoise : {'none', 'wiener'}
        A filter of the final field: ``'wiener'`` takes away, wavenumber by wavenumber,
        the share of the field's power that is noise, the noise measured from the field
        itself (:func:`pairs_cl.denoise.wiener_field`): nothing on clean images, a
        smoother field on noisy ones.
    """

    passes: tuple = (PassConfig(64, 32), PassConfig(32, 16))
    correlation: CorrelationConfig = field(default_factory=CorrelationConfig)
    validation: ValidationConfig = field(default_factory=ValidationConfig)
    deformation: DeformationConfig = field(default_factory=DeformationConfig)
    preprocess: PreprocessConfig = field(default_factory=PreprocessConfig)
    adaptive: AdaptiveConfig = field(default_factory=AdaptiveConfig)
    final_iterations: int = 0
    convergence: float | None = None
    denoise: str = "none"

    def __post_init__(self):
        passes = self.passes
        if isinstance(passes, (PassConfig, Mapping)) or not isinstance(passes, (list, tuple)):
            raise _fail("PIVConfig", "passes", "must be a list of passes", passes)
        if not passes:
            raise _fail("PIVConfig", "passes", "must hold at least one pass", passes)
        out = []
        for i, p in enumerate(passes):
            if isinstance(p, Mapping):
                try:
                    p = PassConfig.from_dict(p)
                except ConfigError as exc:
                    raise ConfigError(f"passes[{i}]: {exc}") from None
            if not isinstance(p, PassConfig):
                raise _fail("PIVConfig", f"passes[{i}]", "must be a PassConfig or a dict", p)
            out.append(p)
        _set(self, "passes", tuple(out))
        if out[0].adaptive:
            raise ConfigError("passes[0]: the first pass cannot be adaptive (adaptive "
                              "resolution needs the field of a previous pass)")
        _set(self, "final_iterations",
             check_int("PIVConfig", "final_iterations", self.final_iterations, lo=0))
        _set(self, "denoise", check_choice("PIVConfig", "denoise", self.denoise, DENOISERS))
        if self.convergence is not None:
            _set(self, "convergence",
                 check_number("PIVConfig", "convergence", self.convergence, lo=0.0, lo_open=True))
        for name, cls in (("correlation", CorrelationConfig), ("validation", ValidationConfig),
                          ("deformation", DeformationConfig), ("preprocess", PreprocessConfig),
                          ("adaptive", AdaptiveConfig)):
            v = getattr(self, name)
            if isinstance(v, Mapping):
                _set(self, name, cls.from_dict(v))
            elif not isinstance(v, cls):
                raise _fail("PIVConfig", name, f"must be a {cls.__name__} or a dict", v)
        last = out[-1].window
        last = (last, last) if isinstance(last, int) else tuple(last)
        if self.correlation.uncertainty != "none" and any(n % 8 for n in last):
            # uncertainty.cl reads the window's rows as float8 vectors
            raise ConfigError(f"CorrelationConfig.uncertainty {self.correlation.uncertainty!r} "
                              f"needs a final window of a multiple of 8 px (the last pass "
                              f"has {out[-1].window}); set uncertainty = 'none' or use a "
                              f"window of 16, 24, 32, 48 ... px")

    def to_dict(self) -> dict[str, Any]:
        d = super().to_dict()
        d["schema_version"] = SCHEMA_VERSION
        return d

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> PIVConfig:
        if isinstance(data, Mapping):
            version = data.get("schema_version", SCHEMA_VERSION)
            if version != SCHEMA_VERSION:
                raise ConfigError(
                    f"configuration schema_version {version!r} is not supported "
                    f"(this pairs-cl reads version {SCHEMA_VERSION})"
                )
        return super().from_dict(data)

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), sort_keys=True)

    def pass_schedule(self) -> list[int]:
        """Indices into ``passes`` of every pass run, the last repeated
        ``final_iterations`` times."""
        return list(range(len(self.passes))) + [len(self.passes) - 1] * self.final_iterations

    def pass_weighting(self, index: int) -> str:
        """The correlation weighting window that pass ``index`` uses."""
        return self.passes[index].weighting or self.correlation.weighting

    def pass_velocity_window(self, index: int) -> tuple[str, int]:
        """(kind, half-width px) of the weighted-average step of pass ``index``."""
        p, d = self.passes[index], self.deformation
        radius = d.velocity_radius if p.velocity_radius is None else p.velocity_radius
        return (p.velocity_window or d.velocity_window, radius)


#: Tables of a configuration file that are not the engine's method: ``[scaling]`` (read by
#: :func:`pairs_cl.units.load_scaling`).
EXPERIMENT_TABLES = ("scaling",)


def load_config(path: str | Path) -> PIVConfig:
    """Read a :class:`PIVConfig` from a ``.toml`` or ``.json`` file.

    The file may hold the configuration at its top level, or a ``preset = "NAME"`` key
    whose preset is then overridden by the other tables given.  A ``[scaling]`` table
    (physical units, :func:`pairs_cl.units.load_scaling`) is not part of the method and
    is left out here.
    """
    from .presets import preset

    data = read_config_file(path)
    for key in EXPERIMENT_TABLES:
        data.pop(key, None)
    name = data.pop("preset", None)
    if name is None:
        return PIVConfig.from_dict(data)
    base = preset(name).to_dict()
    if "validation" in data:
        data["validation"] = _renamed_keys(data["validation"])
    for key, value in data.items():
        if isinstance(value, dict) and isinstance(base.get(key), dict):
            base[key] = {**base[key], **value}
        else:
            base[key] = value
    return PIVConfig.from_dict(base)


def read_config_file(path: str | Path) -> dict[str, Any]:
    """The top-level table of a ``.toml`` or ``.json`` configuration file, or a
    :class:`ConfigError` in one line (unreadable, not valid TOML/JSON, not a table)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"cannot read configuration file {str(path)!r}: {exc.strerror}") from None
    except UnicodeDecodeError:
        raise ConfigError(f"configuration file {str(path)!r} is not a text file (TOML or "
                          f"JSON); is it an image?") from None
    try:
        if path.suffix.lower() == ".json":
            data = json.loads(text)
        else:
            data = tomllib.loads(text)
    except (ValueError, tomllib.TOMLDecodeError) as exc:
        kind = "JSON" if path.suffix.lower() == ".json" else "TOML"
        raise ConfigError(f"configuration file {str(path)!r} is not valid {kind}: {exc}") from None
    if not isinstance(data, dict):
        raise ConfigError(f"configuration file {str(path)!r} must hold a table at its top level")
    return data


def parse_config(spec: Any, default: PIVConfig | None = None, *,
                 what: str = "config") -> PIVConfig:
    """The one reading of a configuration choice, for the CLI, the daemon and the front
    end: a :class:`PIVConfig`, a preset name, a ``PIVConfig.to_dict()`` mapping, a path
    of a ``.toml``/``.json`` file (:func:`load_config`), or ``None`` for ``default``.
    ``what`` names the choice in the messages."""
    from .presets import preset

    if spec is None:
        if default is None:
            raise ConfigError(f"{what} is required (a preset name or a configuration map)")
        return default
    if isinstance(spec, PIVConfig):
        return spec
    if isinstance(spec, Path):
        return load_config(spec)
    if isinstance(spec, str):
        return preset(spec)
    if isinstance(spec, Mapping):
        try:
            return PIVConfig.from_dict(spec)
        except ConfigError:
            raise
        except (TypeError, ValueError) as exc:  # a field the validators didn't foresee
            raise ConfigError(f"{what}: {exc}") from None
    raise ConfigError(f"{what} must be a preset name or a configuration map; "
                      f"got {type(spec).__name__}")
