"""The families of names the method understands, each defined once.

Every family is a mapping from the name a configuration uses to what it means: the
configuration validates against these names (:mod:`pairs_cl.config`), the kernels take
their build options from them (``KIND``/``ORDER`` of ``interpolate.cl``, ``SUBPIX`` of
``peak.cl``) and the docs list them (``docs/architecture.md`` says how to add one).

* :data:`INTERPOLATION_KINDS` - image and predictor interpolation kinds (their taps and
  kernel codes; the weights are in :mod:`pairs_cl.interpolation`);
* :data:`WEIGHTINGS` - correlation (and weighted-average) weighting windows, each a 1-D
  profile on normalised positions xi in [-1/2, 1/2];
* :data:`SUBPIXEL_ESTIMATORS` - sub-pixel peak estimators and their ``SUBPIX`` codes;
* :data:`VALIDATION_METHODS`, :data:`REPLACEMENTS` - the validation tests and the
  replacement of outliers;
* :data:`UNCERTAINTY_METHODS` - the per-vector uncertainty estimates.

This module imports nothing of the package: every other module may import it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

__all__ = ["InterpolationKind", "INTERPOLATION_KINDS", "WEIGHTINGS", "SUBPIXEL_ESTIMATORS",
           "VALIDATION_METHODS", "REPLACEMENTS", "UNCERTAINTY_METHODS", "KIND_CONSTANT",
           "SINC_RADIUS", "FFT_BLOCK", "markdown"]

# -- interpolation kinds -------------------------------------------------------------------

#: codes of the KIND define of interpolate.cl
KIND_CONSTANT, KIND_BILINEAR, KIND_BICUBIC, KIND_SIMPLEX = 0, 1, 2, 3
KIND_FFT, KIND_SINC, KIND_BSPLINE = 4, 5, 6

#: radius of the Lanczos window of 'sinc' and block size of 'fft'
SINC_RADIUS = 4
FFT_BLOCK = 8


@dataclass(frozen=True)
class InterpolationKind:
    """An interpolation kind: a sample at ``p`` (per axis) is a weighted sum of the
    coefficients at the taps ``floor(p + shift) + tap0 + j``, ``j = 0 .. ntap - 1``."""

    name: str
    code: int  # KIND define of interpolate.cl
    order: int  # B-spline degree, 0 for the others
    ntap: int  # taps per axis
    tap0: int  # first tap relative to floor(p + shift)
    shift: float  # 0.5 for even B-spline degrees (taps centred on the nearest sample)
    description: str = ""

    @property
    def prefiltered(self) -> bool:
        """Whether it samples prefiltered coefficients (B-splines of degree >= 2)."""
        return self.order >= 2

    @property
    def polynomial(self) -> bool:
        """Whether ``deform8`` runs it (bilinear, bicubic, B-splines)."""
        return self.code in (KIND_BILINEAR, KIND_BICUBIC, KIND_BSPLINE)

    @property
    def separable(self) -> bool:
        """Whether it is the tensor product of two axis interpolations."""
        return self.code != KIND_SIMPLEX

    def defines(self) -> dict[str, int]:
        """The kernel build options of this kind."""
        return {"KIND": self.code, "ORDER": self.order}


def _interpolation_kinds() -> dict[str, InterpolationKind]:
    k = InterpolationKind
    kinds = {
        "bilinear": k("bilinear", KIND_BILINEAR, 0, 2, 0, 0.0, "bilinear"),
        "bicubic": k("bicubic", KIND_BICUBIC, 0, 4, -1, 0.0, "Keys' cubic convolution"),
        "simplex": k("simplex", KIND_SIMPLEX, 0, 2, 0, 0.0, "linear on triangles"),
        "fft": k("fft", KIND_FFT, 0, FFT_BLOCK, -(FFT_BLOCK // 2 - 1), 0.0,
                 f"FFT shift theorem on {FFT_BLOCK}x{FFT_BLOCK} blocks"),
        "sinc": k("sinc", KIND_SINC, 0, 2 * SINC_RADIUS, -(SINC_RADIUS - 1), 0.0,
                  f"Lanczos-windowed sinc of radius {SINC_RADIUS}"),
    }
    for n in range(2, 8):
        kinds[f"bspline{n}"] = k(f"bspline{n}", KIND_BSPLINE, n, n + 1, -(n // 2),
                                 0.0 if n % 2 else 0.5, f"B-spline of degree {n}")
    return kinds


#: Interpolation kinds for the dense predictor and the image deformation, by name.
INTERPOLATION_KINDS: dict[str, InterpolationKind] = _interpolation_kinds()

# -- weighting windows ---------------------------------------------------------------------

_c = np.cos


def _nogueira2005(xi: np.ndarray, sigma: float) -> np.ndarray:
    a = np.abs(xi)
    parabola = 3.0 * (1.0 - 2.0 * a) ** 2  # = 3 (4 xi^2 - 4|xi| + 1)
    harmonics = sum(amp * _c(2.0 * np.pi * m * a)
                    for m, amp in ((2, 0.15), (3, 0.20), (4, 0.10), (5, 0.05)))
    return (parabola + harmonics) / 3.5


#: Weighting windows by name: ``profile(xi, sigma)`` on xi in [-1/2, 1/2] (t = xi + 1/2);
#: see :func:`pairs_cl.windows.window_profile` for their definitions and sources.
WEIGHTINGS: dict[str, Callable[[np.ndarray, float], np.ndarray]] = {
    "tophat": lambda xi, s: np.ones_like(xi),
    "tophat_reduced": lambda xi, s: (np.abs(xi) <= 0.25 + 1e-12).astype(float),
    "blackman": lambda xi, s: (0.42 - 0.5 * _c(2 * np.pi * (xi + 0.5))
                               + 0.08 * _c(4 * np.pi * (xi + 0.5))),
    "blackman_harris3": lambda xi, s: (0.42323 - 0.49755 * _c(2 * np.pi * (xi + 0.5))
                                       + 0.07922 * _c(4 * np.pi * (xi + 0.5))),
    "blackman_harris4": lambda xi, s: (0.35875 - 0.48829 * _c(2 * np.pi * (xi + 0.5))
                                       + 0.14128 * _c(4 * np.pi * (xi + 0.5))
                                       - 0.01168 * _c(6 * np.pi * (xi + 0.5))),
    "gaussian": lambda xi, s: np.exp(-0.5 * (xi / s) ** 2),
    "hann": lambda xi, s: 0.5 - 0.5 * _c(2 * np.pi * (xi + 0.5)),
    "triangular": lambda xi, s: 1.0 - np.abs(2.0 * xi),
    "nogueira1999": lambda xi, s: 4.0 * xi * xi - 4.0 * np.abs(xi) + 1.0,
    "nogueira2005": _nogueira2005,
}

# -- sub-pixel estimators, validation ------------------------------------------------------

#: Sub-pixel peak estimators -> code of peak.cl's SUBPIX define.
SUBPIXEL_ESTIMATORS: dict[str, int] = {"gauss3": 0, "gauss2d": 1, "parabolic": 2,
                                       "centroid": 3}

#: Validation tests: 'median' the normalized median test (Westerweel & Scarano 2005),
#: 'classic' the plain median test (Westerweel 1994, threshold in px), 'none'.
VALIDATION_METHODS: dict[str, str] = {
    "median": "normalized median test, Westerweel & Scarano 2005",
    "classic": "median test with a threshold in px, Westerweel 1994",
    "none": "no validation",
}

#: Replacement of outliers by their valid 3x3 neighbours ('none': flagged, not replaced).
REPLACEMENTS: dict[str, str] = {"average": "mean", "weighted": "inverse-distance weighted mean",
                                "none": "flag only, kept as measured"}

#: per-vector uncertainty estimates (``u_std``, ``v_std``; pairs_cl.uncertainty)
UNCERTAINTY_METHODS: dict[str, str] = {
    "none": "no uncertainty",
    "statistics": "the correlation statistics of the last pass's windows, Wieneke 2015, "
                  "calibrated on the synthetic conditions: docs/uncertainty.md",
}


def markdown() -> str:
    """The registered names as the markdown list ``docs/architecture.md`` shows (a test
    checks that the page holds exactly this text)."""
    interp = ", ".join(f"`{k}` ({v.description})" for k, v in INTERPOLATION_KINDS.items())
    rows = [
        f"- interpolation kinds: {interp}",
        f"- weightings: {', '.join(f'`{k}`' for k in WEIGHTINGS)}",
        f"- sub-pixel estimators: {', '.join(f'`{k}`' for k in SUBPIXEL_ESTIMATORS)}",
        f"- validation methods: "
        f"{', '.join(f'`{k}` ({v})' for k, v in VALIDATION_METHODS.items())}",
        f"- replacements: {', '.join(f'`{k}` ({v})' for k, v in REPLACEMENTS.items())}",
        f"- uncertainty estimates: "
        f"{', '.join(f'`{k}` ({v})' for k, v in UNCERTAINTY_METHODS.items())}",
    ]
    return "\n".join(rows)
