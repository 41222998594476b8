"""A trial, not shipped: a narrower correlation weighting where the field is curved.

    SPEC=2:0.01[:3] python bench/curved_weighting_trial.py [gradient_stages.py's options]
    SPEC=2:0.01[:3] python bench/curved_weighting_trial.py --crops [real_crop_spread.py's]

The rule tried for issue 13 (docs/presets.md, "Strong gradients: where the error sits"):
``accurate``'s last N passes (and so its final iterations) weight each window by
Blackman where the previous field's curvature is over C px/px^2 (the largest second
difference of u and v along x or y, smoothed over 3x3, as ``pairs_cl.adaptive`` measures
it; a window narrow along both axes when either is curved), by ``accurate``'s Gaussian
(sigma 0.3) elsewhere; with a third field R, only where the previous pass's peak ratio is
at least R.  Built on the adaptive passes' per-window weighting tables: patched in here
(``adaptive.profile_tables``, ``adaptive.choose_widths``, ``Engine._predictor``), never in
the package; the variant is ``two``.  Measured 2026-12-22 (docs/presets.md): the tanh
shear falls to 0.62x PaIRS-UniNa's error over seeds 1-6, the Rankine core and the
sinusoid hardly move, the 28 rows are otherwise unchanged, and the real pairs' outliers
grow (2image_0..5, crop-averaged, +17 %; +7 % with the peak-ratio gate 3, which gives
back half the shear gain): not shipped.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np
from scipy import ndimage

_HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(_HERE))

import gradient_stages as gs  # noqa: E402

import pairs_cl.adaptive as ad  # noqa: E402
import pairs_cl.engine as en  # noqa: E402
from pairs_cl.windows import window_profile  # noqa: E402

#: N passes adaptive, curvature threshold C (px/px^2), optional peak-ratio gate R
_parts = os.environ.get("SPEC", "2:0.01").split(":")
N_LAST, CURVATURE = int(_parts[0]), float(_parts[1])
RATIO_MIN = float(_parts[2]) if len(_parts) > 2 else 0.0
_previous_ratio: dict[str, np.ndarray] = {}


def profile_tables(kind, window, config):
    """Two profiles per axis: Blackman (index 0) and accurate's Gaussian (index 1); the
    'widths' reported for them are min_width and min_width + width_step."""
    out = []
    for n in (window[1], window[0]):
        xi = (np.arange(n) + 0.5 - n / 2.0) / n
        tab = np.stack([np.sqrt(window_profile("blackman", xi)),
                        np.sqrt(window_profile("gaussian", xi, sigma=0.3))])
        out.append((tab, np.array([config.min_width, config.min_width + config.width_step])))
    (tx, wx), (ty, wy) = out
    return tx, ty, wx, wy


def choose_widths(u, v, grid, kind, config, *, max_curvature=None):
    curved = np.zeros(u.shape, bool)
    for axis, step in ((1, grid.step[1]), (0, grid.step[0])):
        c = np.maximum(np.abs(ad._second_derivatives(u, step, axis)),
                       np.abs(ad._second_derivatives(v, step, axis)))
        curved |= ndimage.uniform_filter(c, size=3, mode="nearest") > CURVATURE
    r = _previous_ratio.get("ratio")
    if RATIO_MIN > 0 and r is not None:
        if r.shape != u.shape:  # the first adaptive pass: the previous pass's coarser grid
            r = ndimage.zoom(r, (u.shape[0] / r.shape[0], u.shape[1] / r.shape[1]), order=0)
            r = np.pad(r[:u.shape[0], :u.shape[1]],
                       [(0, max(0, u.shape[0] - r.shape[0])),
                        (0, max(0, u.shape[1] - r.shape[1]))], mode="edge")
        curved &= r >= RATIO_MIN
    idx = np.where(curved, 0, 1).astype(np.int32)
    return idx, idx


_predictor = en.Engine._predictor


def _predictor_keeping_ratio(self, field, spec):
    if field is not None and field.peaks is not None:
        _previous_ratio["ratio"] = np.asarray(field.peaks.ratio, float).reshape(
            field.grid.shape)
    return _predictor(self, field, spec)


ad.profile_tables = profile_tables
ad.choose_widths = choose_widths
en.Engine._predictor = _predictor_keeping_ratio
gs.VARIANTS["two"] = lambda: gs._adaptive(N_LAST, min_width=16, width_step=16)

if __name__ == "__main__":
    if "--crops" in sys.argv:
        sys.argv.remove("--crops")
        import real_crop_spread

        real_crop_spread.main()
    else:
        gs.main()
