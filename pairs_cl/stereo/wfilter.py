"""The out-of-plane component through the engine's noise-adaptive Wiener filter, with w's
own noise floor.

With a final-field filter configured (``PIVConfig.denoise``) the engine filters each
camera's 2C field with that camera's noise floor. ``w`` is made of the *difference* of the
two cameras' apparent displacements: its random error is about ``1 / tan(theta)`` times the
cameras', while its signal is not amplified, so at every wavenumber its noise share is
larger than in either camera's field, and the cameras' filters (each fitted to a field
whose noise is ``tan(theta)`` smaller) leave w under-filtered. Filtering the reconstructed
w again, with the floor measured from w itself (:func:`pairs_cl.denoise.wiener_field`, no
truth, no condition name), is the Wiener estimate of w; u and v, whose noise is the
cameras', are left as the cameras' filters made them (docs/stereo.md, measured).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["filter_w"]


def filter_w(w: np.ndarray, flags: np.ndarray) -> tuple[np.ndarray, float, float]:
    """``(filtered w, noise floor, RMS change)``, in the units of ``w``; masked vectors
    (``FLAG_MASKED``) and NaNs are given back unchanged."""
    from ..denoise import wiener_field
    from ..validation import FLAG_MASKED

    w = np.asarray(w, np.float64)
    leave = (np.asarray(flags) & FLAG_MASKED) != 0
    # w twice: the filter measures u and v together; the floor and change it reports are
    # then those of two equal components
    out = wiener_field(w, w, leave=leave)
    return out.u, out.noise / math.sqrt(2.0), out.removed / math.sqrt(2.0)
