"""Stereoscopic PIV: three components from two (or more) calibrated cameras.

The chain (Willert 1997; Soloff, Adrian & Liu 1997; Wieneke 2005):

1. :class:`StereoSetup` — the cameras' models (any :mod:`pairs_cl.calvi` model), the
   measurement plane (:class:`SheetFrame`, the target plane ``Z = 0`` until the disparity
   correction moves it) and the common grid of that plane (:func:`common_grid`, x, y in mm).
2. Dewarping (:mod:`.dewarp`): each camera's frames resampled on the grid.
3. The 2C engine on each camera's dewarped pair, unchanged.
4. Reconstruction (:func:`reconstruct`): (u, v, w) by least squares on the mappings'
   derivatives, with the residual (px) per vector.
5. Disparity correction (:func:`correct_disparity`): dewarped images of the cameras at the
   same instant correlated (ensemble-averaged), triangulated to the sheet's position, a
   plane fitted, the plane made the new measurement plane, iterated; the sheet thickness
   from the width of the disparity correlation peak.
"""

from .disparity import DisparityResult, correct_disparity, measure_disparity
from .geometry import PlaneGrid, SheetFrame, common_grid, projection_jacobian
from .process import StereoProcessor, StereoSetup, process_pair
from .reconstruct import reconstruct

__all__ = ["DisparityResult", "PlaneGrid", "SheetFrame", "StereoProcessor", "StereoSetup",
           "common_grid", "correct_disparity", "measure_disparity", "process_pair",
           "projection_jacobian", "reconstruct"]
