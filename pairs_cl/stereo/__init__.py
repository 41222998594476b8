"""Stereoscopic PIV: three components from two (or more) calibrated cameras.

The chain (Willert 1997; Soloff, Adrian & Liu 1997; Wieneke 2005):

1. :class:`StereoSetup` — the cameras' models (any :mod:`pairs_cl.calvi` model), the
   measurement plane (:class:`SheetFrame`, the target plane ``Z = 0`` until the disparity
   correction moves it) and the common grid of that plane (:func:`common_grid`, x, y in mm).
2. Dewarping (:mod:`.dewarp`): each camera's frames resampled on the grid (with the
   interpolation of the engine's last pass).
3. The 2C engine on each camera's dewarped pair, unchanged (optionally a second pass on
   images dewarped through a displacement predictor, :data:`PREDICTORS`).
4. Reconstruction (:func:`reconstruct`): (u, v, w) by least squares on the mappings'
   derivatives, with the residual (px) per vector.
5. Disparity correction (:func:`correct_disparity`): dewarped images of the cameras at the
   same instant correlated (ensemble-averaged), triangulated to the sheet's position, a
   plane fitted, the plane made the new measurement plane, iterated (optionally a smooth
   quadratic surface of the sheet beside the plane); the sheet thickness from the width of
   the disparity correlation peak.
"""

import importlib

_WHERE = {
    "DisparityCorrection": "disparity", "DisparityResult": "disparity",
    "correct_disparity": "disparity", "measure_disparity": "disparity",
    "PlaneGrid": "geometry", "SheetFrame": "geometry", "common_grid": "geometry",
    "projection_jacobian": "geometry",
    "StereoProcessor": "process", "StereoSetup": "process", "process_pair": "process",
    "PREDICTORS": "process",
    "reconstruct": "reconstruction",
}

__all__ = sorted(_WHERE)


def __getattr__(name):  # PEP 562: the CLI registers `stereo` without importing the chain
    if name in _WHERE:
        return getattr(importlib.import_module(f".{_WHERE[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return __all__
