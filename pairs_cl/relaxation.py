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
so that the random error of uniform and gently varying regions is not amplified.
"""

from __future__ import annotations

import numpy as np

__all__ = ["GRADIENT_RAMP", "relaxation_factor"]

#: Velocity gradient (px/px) where the over-relaxation starts and where it is full: 0.08
#: and 0.16 are 2.6 and 5 px of change across a 32 px window.  Measured on the renderer's
#: rows at 512 px (docs/presets.md, "Strong gradients"): from 0.05 the noisy rows' error
#: grew by up to 1.5 %, from 0.1 the Rankine core gained half as much.
GRADIENT_RAMP = (0.08, 0.16)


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
