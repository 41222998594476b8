"""Named starting points for people who don't want to tune.

A preset is an ordinary :class:`~pairs_cl.config.PIVConfig`; change any field of it with
``preset("accurate").replace(...)`` or with a configuration file holding
``preset = "accurate"`` and the tables to override.  ``docs/presets.md`` gives each
preset's measured error and speed.

===============  ==================================================  ==========================
name             passes (window/step px)                             what for
===============  ==================================================  ==========================
preview          64/64 -> 32/32, bilinear, top-hat                   checking a recording live
fast             64/32 -> 32/16, bilinear, Blackman                  quick looks, many pairs
standard         64/32 -> 32/16 -> 32/16, B-spline 3, Blackman       everyday processing
accurate         64/32 -> 32/16 -> 32/8 -> 32/8 + 4 iterations,      final results, noisy and
                 Gaussian weighting (sigma 0.3), predictor           real images
                 averaged over +-3 px, B-spline 7 at the end,
                 median test 1.5, second-peak substitution,
                 per-vector uncertainty (u_std, v_std),
                 noise-adaptive Wiener filter of the final field,
                 the field between sparse particles smoothed,
                 sparse windows arbitrated by windows twice the size,
                 a pair's stationary band or glare line taken away
high-resolution  the Blackman 4 passes + 4 more 32/8 iterations,     small structures, low bias
                 B-spline 7 in the last two, point predictor
adaptive         the Blackman 4 passes (accurate before issue 13)    flows with both large and
                 whose last two adapt the window (Astarita 2009)     small scales
===============  ==================================================  ==========================
"""

from __future__ import annotations

from .config import (
    CorrelationConfig,
    DeformationConfig,
    PassConfig,
    PIVConfig,
    PreprocessConfig,
    ValidationConfig,
)
from .errors import ConfigError

__all__ = ["preset", "preset_names"]


def _preview() -> PIVConfig:
    # a non-overlapping 64 px first pass (a quarter of the windows of 64/32) costs little
    # and is enough to seed 32 px windows: ~0.05 px on a vortex, at twice the speed
    return PIVConfig(
        passes=(PassConfig(64, 64), PassConfig(32, 32)),
        correlation=CorrelationConfig(weighting="tophat"),
        deformation=DeformationConfig("bilinear", "bilinear"),
    )


def _fast() -> PIVConfig:
    return PIVConfig(
        passes=(PassConfig(64, 32), PassConfig(32, 16)),
        correlation=CorrelationConfig(weighting="blackman"),
        deformation=DeformationConfig("bilinear", "bilinear"),
    )


def _accurate() -> PIVConfig:
    # issue 13 (docs/presets.md, "Robustness"): a wide Gaussian weighting (sigma 0.3 of
    # the window) has ~1.4x the effective area of Blackman's, so less random error; four
    # more iterations of the last pass and a narrower predictor average (+-3 px) give back
    # the resolution (MTF 0.96 at 48 px, 0.73 at 32 px); B-spline 7 in the last two passes
    # removes the interpolation bias; a stricter median test (1.5) with second-peak
    # substitution and distance-weighted replacement catches the outliers of real images;
    # windows whose image is at the camera-noise floor (texture < 1.15 of pure noise's,
    # pairs_cl.texture) are flagged 'no_signal' and filled from their valid neighbours;
    # after the filter, the final field's vectors of weak correlation and its fills are
    # swept with the same median test (up to 10 times, failures take their neighbours'
    # median: docs/presets.md, "The final sweeps");
    # u_std, v_std (docs/uncertainty.md: calibrated on this preset, ~4 % of its time)
    # the final field goes through the noise-adaptive Wiener filter (pairs_cl.denoise):
    # it measures the field's noise floor and removes the noise's share, wavenumber by
    # wavenumber - nothing on clean images (MTF unchanged), half the error on noisy ones;
    # where the frames hold fewer particle images than there are vectors, the field each
    # pass starts from is smoothed over ~0.6 of the local particle spacing
    # (pairs_cl.seeding): between sparse particles the field is not measured, and it kept
    # the 64 px pass's errors (vortex core at 0.005 particles/px: 0.35 -> 0.07-0.09 px);
    # in the passes that keep the previous pass's window, a window holding fewer than 12
    # effective particle images (pairs_cl.sparse_window) is arbitrated by one twice its
    # size: its own peak nearest the larger window's corrector if within 1 px, else that
    # corrector (real pairs: pair_4 1.90 -> 0.36 %, Camera1-0101 0.35 -> 0.13 % outliers;
    # the synthetic conditions and the MTF unchanged; 5 % more time on dense seeding,
    # 17-28 % on the real pairs it judges: docs/presets.md, "Sparse windows"); from 8
    # images on, only where the window's own vector is doubtful (sparse_window_always: the
    # larger window's corrector overruled right peaks where the flow varies across it,
    # independent renderer's tanh shear at 512 px 0.200 / 0.225 / 0.266 px on seeds 1-3
    # with every window under 12 judged, 0.166 / 0.166 / 0.172 with this; whole real
    # pairs within the noise of their shares: pair_4 0.62 -> 0.53 %);
    # DeformationConfig.gradient_relaxation (the final iterations over-relaxed in strong
    # gradients, pairs_cl.relaxation) is left off: 2 takes the independent renderer's tanh
    # shear at 512 px from 0.165 to 0.122 px, but the real pairs 2image_2 / 2image_5 get
    # more outliers (0.12 -> 0.20 %, 0.15 -> 0.27 %: docs/presets.md, "Strong gradients");
    # light that is the same in both frames and lies in thin extended regions (a
    # reflection band, a glare line: pairs_cl.stationary) is found in the pair and taken
    # away: the independent renderer's band rows at 512 px 0.338 / 0.341 -> 0.022 / 0.021
    # px (PaIRS-UniNa 0.311 / 0.314), every other row, the synthetic conditions, the MTF
    # and OpenPIV's 2image pairs unchanged (nothing found), Camera1-0101 0.17 -> 0.15 %
    # outliers, Pattern_1-10 5 -> 4 vectors; 0.09-0.14 s per MPx on the host
    # (docs/presets.md, "Stationary light of one pair")
    return PIVConfig(
        passes=(PassConfig(64, 32), PassConfig(32, 16), PassConfig(32, 8), PassConfig(32, 8)),
        correlation=CorrelationConfig(weighting="gaussian", gaussian_sigma=0.3,
                                      uncertainty="statistics", sparse_window=12.0,
                                      sparse_window_always=8.0),
        validation=ValidationConfig(threshold=1.5, substitute_peaks=1, replacement="weighted",
                                    signal_min=1.15, signal_particles=8, final_sweeps=10),
        deformation=DeformationConfig("bspline3", "bspline3", velocity_radius=3,
                                      final_image_interpolation="bspline7", final_passes=2,
                                      sparse_smoothing=0.6),
        final_iterations=4,
        denoise="wiener",
        preprocess=PreprocessConfig(stationary="auto"),
    )


def _accurate_blackman() -> PIVConfig:
    # the accurate preset before issue 13 (Blackman, 4 passes): the base of 'adaptive'
    return PIVConfig(
        passes=(PassConfig(64, 32), PassConfig(32, 16), PassConfig(32, 8), PassConfig(32, 8)),
        correlation=CorrelationConfig(weighting="blackman"),
        deformation=DeformationConfig("bspline3", "bspline3", velocity_radius=4),
    )


def _standard() -> PIVConfig:
    return PIVConfig(
        passes=(PassConfig(64, 32), PassConfig(32, 16), PassConfig(32, 16)),
        correlation=CorrelationConfig(weighting="blackman"),
        deformation=DeformationConfig("bspline3", "bspline3", velocity_radius=4),
    )


def _high_resolution() -> PIVConfig:
    # iterating the last pass raises the MTF towards 1 wherever Blackman keeps the
    # iteration stable; a point predictor (velocity radius 0) does not cap it below 1;
    # B-spline 7 in the last two passes removes most of the interpolation bias (measured
    # |bias| <= 0.0025 px at half-pixel shifts, against 0.017 px with B-spline 3)
    return PIVConfig(
        passes=(PassConfig(64, 32), PassConfig(32, 16), PassConfig(32, 8), PassConfig(32, 8)),
        correlation=CorrelationConfig(weighting="blackman"),
        deformation=DeformationConfig("bspline3", "bspline3", velocity_radius=0,
                                      final_image_interpolation="bspline7", final_passes=2),
        final_iterations=4,
    )


def _adaptive() -> PIVConfig:
    # the Blackman accurate passes, the last two adapting each window's width to the flow
    base = _accurate_blackman()
    passes = base.passes[:2] + tuple(p.replace(adaptive=True) for p in base.passes[2:])
    return base.replace(passes=passes, deformation=base.deformation.replace(velocity_radius=0),
                        final_iterations=2)


_PRESETS = {"preview": _preview, "fast": _fast, "standard": _standard, "accurate": _accurate,
            "high-resolution": _high_resolution, "adaptive": _adaptive}


def preset_names() -> tuple[str, ...]:
    """The names of the available presets."""
    return tuple(_PRESETS)


def preset(name: str) -> PIVConfig:
    """Return the configuration of preset ``name`` (see the module docstring)."""
    try:
        return _PRESETS[str(name).lower()]()
    except KeyError:
        raise ConfigError(
            f"unknown preset {name!r}; available presets: {', '.join(_PRESETS)}"
        ) from None
