"""Over-relaxation of the final iterations where the flow has a strong gradient
(``DeformationConfig.gradient_relaxation``).

An iteration of the last pass adds to the predictor what the deformed windows still
measure: the predictor's error averaged over each window's weighting.  Where the error
varies within a window (a thin shear layer, the rim of a vortex core) the average is a
fraction of the error at the centre, and the plain iterations converge slowly (images of
an independent renderer, tanh shear of 0.83 px/px at 512 px: 0.165 px after 4 final
iterations, 0.137 after 8).  There the corrector is multiplied by a factor up to
``omega``, ramped in with the predictor's velocity gradient (the Frobenius norm of its
Jacobian, px/px) between :data:`GRADIENT_RAMP`'s ends; elsewhere it is left as measured,
so that the random error of uniform and gently varying regions is not amplified.  The
extra step is at most :data:`MAX_EXTRA` px long: a large correction in a late iteration is
noise or an outlier in the making, not the slow convergence this speeds up.
"""

from __future__ import annotations

import numpy as np

__all__ = ["GRADIENT_RAMP", "MAX_EXTRA", "relaxation_factor", "relaxed_corrector"]

#: Velocity gradient (px/px) where the over-relaxation starts and where it is full: 0.08
#: and 0.16 are 2.6 and 5 px of change across a 32 px window.  Measured on the renderer's
#: rows at 512 px (docs/presets.md, "Strong gradients"): from 0.05 the noisy rows' error
#: grew by up to 1.5 %, from 0.1 the Rankine core gained half as much.
GRADIENT_RAMP = (0.08, 0.16)

#: The longest extra step (px) an iteration adds to the corrector.  Unbounded, the real
#: pairs' outliers grew (Camera1-0101 0.35 -> 0.42 %, 2image_1 0.10 -> 0.12 % of the
#: vectors); at 0.15 px they did not (0.33 %, 0.09 %), and the shear and the Rankine core
#: kept 93 % and 95 % of their gain (docs/presets.md, "Strong gradients").
MAX_EXTRA = 0.15


def relaxation_factor(u, v, step, omega: float) -> np.ndarray:
    """The corrector's factor (ny, nx) at the vectors of predictor ``(u, v)`` (px) on a
    grid of ``step`` (dy, dx) px: 1 where the velocity gradient is below
    ``GRADIENT_RAMP[0]``, ``omega`` above ``GRADIENT_RAMP[1]``, linear between."""
    u = np.asarray(u, float)
    v = np.asarray(v, float)
    if omega == 1.0 or min(u.shape) < 2:
        return np.ones(u.shape)
    dy, dx = float(step[0]), float(step[1])
    uy, ux = np.gradient(u, dy, dx)
    vy, vx = np.gradient(v, dy, dx)
    g = np.sqrt(ux * ux + uy * uy + vx * vx + vy * vy)
    lo, hi = GRADIENT_RAMP
    return 1.0 + (omega - 1.0) * np.clip((g - lo) / (hi - lo), 0.0, 1.0)


def relaxed_corrector(pred_u, pred_v, dx, dy, step, omega: float):
    """The corrector ``(dx, dy)`` (px, arrays of the predictor's shape) over-relaxed:
    ``(k - 1) * (dx, dy)`` added, ``k`` of :func:`relaxation_factor` at predictor
    ``(pred_u, pred_v)``, that extra step cut to at most :data:`MAX_EXTRA` px long."""
    k = relaxation_factor(pred_u, pred_v, step, omega)
    ex, ey = (k - 1.0) * dx, (k - 1.0) * dy
    cut = np.minimum(1.0, MAX_EXTRA / np.maximum(np.hypot(ex, ey), 1e-30))
    return dx + cut * ex, dy + cut * ey
