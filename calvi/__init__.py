"""CalVi: optical calibration of one or several cameras for (stereoscopic) PIV.

From images of a calibration target to camera models mapping world points (mm) to image
points (px) and back: polynomial (incl. Soloff's 3-D polynomial), rational, pinhole with lens
distortion (OpenCV's model and coefficient order) and pinhole with refraction through a
cylindrical wall; target poses known or estimated (plane constants); outlier removal,
per-point and per-view residuals, parameter uncertainties; JSON model files.

Conventions: image points are ``(u, v)`` = (column, row) in pixels with the centre of the
top-left pixel at (0, 0); world points ``(X, Y, Z)`` in mm; arrays of points have one row per
point.
"""

from ._calibrate import MODELS, Calibration, calibrate, calibrate_cameras, estimate_plane_constants
from ._errors import (
    CalibrationError,
    ChessboardNotFoundError,
    DegenerateGeometryError,
    ImplausibleFitError,
    ModelFileError,
    TargetNotFoundError,
    TooFewPointsError,
)
from ._views import View
from .chessboard import detect_chessboard
from .detect import Detection, detect
from .io import load, save
from .pinhole import PinholeModel
from .polynomial import PolynomialModel
from .rational import RationalModel
from .refraction import Cylinder, CylinderModel
from .report import plot_residuals, residual_table

__all__ = [
    "MODELS",
    "Calibration",
    "CalibrationError",
    "ChessboardNotFoundError",
    "Cylinder",
    "CylinderModel",
    "DegenerateGeometryError",
    "Detection",
    "ImplausibleFitError",
    "ModelFileError",
    "PinholeModel",
    "PolynomialModel",
    "RationalModel",
    "TargetNotFoundError",
    "TooFewPointsError",
    "View",
    "calibrate",
    "calibrate_cameras",
    "detect",
    "detect_chessboard",
    "estimate_plane_constants",
    "load",
    "plot_residuals",
    "residual_table",
    "save",
]
