"""A trial, not shipped: the median test more lenient on vectors of strong correlation.

    SPEC=T:R python bench/strong_peak_trial.py [gradient_stages.py's options]
    SPEC=T:R python bench/strong_peak_trial.py --real-crops [real_crop_spread.py's options]
    SPEC=T:R python bench/strong_peak_trial.py --real [real_samples.py's options]

``accurate``'s median test (threshold 1.5, in every pass and iteration) flags the right
vectors at a Rankine core's velocity peak and a sinusoid's crests (docs/presets.md,
"Strong gradients: where the error sits"); at threshold 2 those rows fall below 0.9x
PaIRS-UniNa's error.  The rule tried: a vector whose first-to-second peak ratio is at
least R is an outlier only above threshold T (the others above 1.5).  Patched in here
(``engine.validate``: its normalized residual scaled by 1.5 / T at those vectors; with a
third field ``f``, also in the test after the Wiener filter, with the last pass's
ratios; ``F``: only there), never in the package, and only for the variant ``strong``
(``accurate`` with eps 0.1 px + 1e-9, which marks it): ``accurate`` in the same run is
unchanged.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np

_HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(_HERE))

import gradient_stages as gs  # noqa: E402

import pairs_cl.engine as en  # noqa: E402
import pairs_cl.validation as va  # noqa: E402

_parts = os.environ.get("SPEC", "2.0:4.0").split(":")
T_STRONG, R_STRONG = float(_parts[0]), float(_parts[1])
#: a third field 'f': the test after the Wiener filter lenient too (the last pass's ratios)
AFTER_FILTER = len(_parts) > 2 and _parts[2] in ("f", "F")
#: 'F': only there (the passes' tests as in accurate)
ONLY_AFTER = len(_parts) > 2 and _parts[2] == "F"
_scale: dict[str, np.ndarray] = {}
#: the trial's configuration is told apart by its eps (0.1 px + 1e-9: no effect)
MARK = 0.1 + 1e-9
_validate, _residual = va.validate, va._residual


def _scaled_residual(u, v, stats, method, eps):
    r = _residual(u, v, stats, method, eps)
    s = _scale.get("s")
    return r * s if s is not None and s.shape == np.shape(r) else r


def _lenient_validate(u, v, no_peak, config, *, ratio=None, **kw):
    if abs(config.eps - MARK) > 1e-12:  # not the trial's engine
        return _validate(u, v, no_peak, config, ratio=ratio, **kw)
    if ratio is not None:
        _scale["last_ratio"] = np.asarray(ratio, float)
        if ONLY_AFTER:
            return _validate(u, v, no_peak, config, ratio=ratio, **kw)
    elif AFTER_FILTER and np.shape(_scale.get("last_ratio")) == np.shape(u):
        ratio = _scale["last_ratio"]  # the test after the filter: the last pass's ratios
    if ratio is not None and config.method == "median":
        strong = np.asarray(ratio, float) >= R_STRONG
        _scale["s"] = np.where(strong, config.threshold / T_STRONG, 1.0)
    try:
        return _validate(u, v, no_peak, config, ratio=ratio, **kw)
    finally:
        _scale.pop("s", None)


va._residual = _scaled_residual
en.validate = _lenient_validate
gs.VARIANTS["strong"] = gs._acc("validation", eps=MARK)

if __name__ == "__main__":
    if "--real-crops" in sys.argv:
        sys.argv.remove("--real-crops")
        import real_crop_spread

        real_crop_spread.main()
    elif "--real" in sys.argv:
        sys.argv.remove("--real")
        import real_samples

        variants = real_samples._variants
        real_samples._variants = lambda: {**variants(), "strong": gs.VARIANTS["strong"]()}
        real_samples.main()
    else:
        gs.main()
