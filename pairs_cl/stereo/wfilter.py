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

The floor measured from w is bounded by the cameras' own floors (the engine's
``denoise_noise_px``, themselves bounded by the correlation quality) propagated through
the reconstruction (:func:`propagated_floor`): where w holds real structures at the
scales of the noise band (turbulence), the field's own estimate would take them for
noise, as the engine's quality bound prevents for the 2C field.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["filter_w", "propagated_floor"]


def propagated_floor(jacobians, inplane, floors_px, spacing: float) -> float | None:
    """The RMS over the vectors of w's random error (mm) that white errors of the cameras'
    noise floors ``floors_px`` (grid px, u and v together: the engine's
    ``denoise_noise_px``) make through the least squares of :func:`.reconstruction.
    reconstruct` (``jacobians``, ``inplane`` as it takes them); None if a floor is not
    known."""
    if any(f is None or not np.isfinite(f) for f in floors_px):
        return None
    m = np.concatenate([np.asarray(j, float) for j in jacobians], axis=-2)   # S, 2n, 3
    mtm = np.einsum("...ki,...kj->...ij", m, m)
    pinv = np.linalg.solve(mtm, np.swapaxes(m, -1, -2))                     # S, 3, 2n
    var = 0.0
    for c, (jin, floor) in enumerate(zip(inplane, floors_px, strict=True)):
        # camera c's apparent displacement a (mm) enters as the image motion jin a
        q = np.einsum("...k,...kj->...j", pinv[..., 2, 2 * c:2 * c + 2], np.asarray(jin, float))
        var = var + (floor / math.sqrt(2.0) * spacing) ** 2 * np.sum(q * q, axis=-1)
    return float(np.sqrt(np.mean(var)))


def filter_w(w: np.ndarray, flags: np.ndarray,
             ceiling: float | None = None) -> tuple[np.ndarray, float, float]:
    """``(filtered w, noise floor, RMS change)``, in the units of ``w``; masked vectors
    (``FLAG_MASKED``) and NaNs are given back unchanged; ``ceiling``: an upper bound of
    the noise floor (:func:`propagated_floor`)."""
    from ..denoise import wiener_field
    from ..validation import FLAG_MASKED

    w = np.asarray(w, np.float64)
    leave = (np.asarray(flags) & FLAG_MASKED) != 0
    # w twice: the filter measures u and v together; the floor and change it reports are
    # then those of two equal components
    out = wiener_field(w, w, leave=leave,
                       ceiling=None if ceiling is None else ceiling * math.sqrt(2.0))
    return out.u, out.noise / math.sqrt(2.0), out.removed / math.sqrt(2.0)
