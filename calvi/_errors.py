"""Exceptions of CalVi: each message says what was wrong and what to change."""

from __future__ import annotations

from pairs_cl.errors import PairsError

__all__ = [
    "CalibrationError",
    "TooFewPointsError",
    "DegenerateGeometryError",
    "TargetNotFoundError",
    "ChessboardNotFoundError",
    "ModelFileError",
    "ImplausibleFitError",
]


class CalibrationError(PairsError, ValueError):
    """A calibration input or option cannot be used (base class of the CalVi errors)."""


class TooFewPointsError(CalibrationError):
    """There are fewer points (or views) than the chosen model needs."""


class DegenerateGeometryError(CalibrationError):
    """The points do not constrain the model: all on a line, or on one plane for a 3-D model."""


class TargetNotFoundError(CalibrationError):
    """No calibration target (dot grid or chessboard) or no fiducial mark was found in an image."""


class ChessboardNotFoundError(TargetNotFoundError):
    """No chessboard (or too few of its inner corners) was found in an image."""


class ModelFileError(CalibrationError):
    """A camera model file cannot be read (bad JSON, unknown schema or version)."""


class ImplausibleFitError(CalibrationError):
    """A fit converged to a camera that cannot be the real one (diverged, collapsed poses,
    a focal length far from what the image size allows, residuals far above the detection
    noise); pass ``check=False`` to :func:`calibrate` to get it anyway."""
