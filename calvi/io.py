"""Camera model files: JSON with a schema name and version.

Layout (version 1)::

    {
      "schema": "pairs_cl.calvi.cameras",
      "schema_version": 1,
      "cameras": [ {"model": "pinhole", ...parameters...}, ... ],
      "calibration": [ {"rms": 0.03, "view_rms": [...], "parameter_names": [...],
                        "parameters": [...], "parameter_std": [...],
                        "plane_constants": [[rx, ry, rz, tx, ty, tz], ...], "poses": "known"},
                       ... ]                        (optional, one per camera)
    }

Each camera is the ``to_dict()`` of its model (see the model classes for the fields; units
are mm and px, rotation vectors in rad, OpenCV's ``k1 k2 p1 p2 k3`` order).
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from typing import Any

import numpy as np

from ._calibrate import Calibration
from ._errors import ModelFileError
from .pinhole import PinholeModel
from .polynomial import PolynomialModel
from .rational import RationalModel
from .refraction import CylinderModel

__all__ = ["save", "load", "SCHEMA", "SCHEMA_VERSION"]

SCHEMA = "pairs_cl.calvi.cameras"
SCHEMA_VERSION = 1
_KINDS = {
    "pinhole": PinholeModel,
    "polynomial": PolynomialModel,
    "rational": RationalModel,
    "pinhole-cylinder": CylinderModel,
}


def _summary(cal: Calibration) -> dict[str, Any]:
    return {
        "rms": cal.rms,
        "view_rms": cal.view_rms.tolist(),
        "view_names": [v.name for v in cal.views],
        "parameter_names": list(cal.parameter_names),
        "parameters": np.asarray(cal.parameters).tolist(),
        "parameter_std": np.asarray(cal.parameter_std).tolist(),
        "plane_constants": np.nan_to_num(cal.plane_constants, nan=0.0).tolist(),
        "poses": cal.poses,
    }


def save(cameras: Any, path: str | os.PathLike[str]) -> None:
    """Write camera models (or calibrations, with their residual summary) to a JSON file.

    Parameters
    ----------
    cameras : model, Calibration, or a sequence of them
    path : str or path-like
    """
    items = list(cameras) if isinstance(cameras, Sequence) else [cameras]
    models = [c.model if isinstance(c, Calibration) else c for c in items]
    for m in models:
        if getattr(m, "kind", None) not in _KINDS:
            raise ModelFileError(
                f"cannot save a {type(m).__name__}; pass camera models or Calibration results."
            )
    doc: dict[str, Any] = {
        "schema": SCHEMA,
        "schema_version": SCHEMA_VERSION,
        "cameras": [m.to_dict() for m in models],
    }
    if all(isinstance(c, Calibration) for c in items):
        doc["calibration"] = [_summary(c) for c in items]
    with open(path, "w", encoding="utf-8") as f:
        json.dump(doc, f, indent=2)
        f.write("\n")


def load(path: str | os.PathLike[str]) -> Any:
    """Read a file written by :func:`save`.

    Returns
    -------
    model or tuple of models
        The camera model when the file holds one camera, else a tuple in file order.

    Raises
    ------
    ModelFileError
        Not JSON, another schema, a newer version, or an unknown model kind.
    """
    try:
        with open(path, encoding="utf-8") as f:
            doc = json.load(f)
    except json.JSONDecodeError as e:
        raise ModelFileError(f"{os.fspath(path)!r} is not valid JSON ({e}).") from None
    except UnicodeDecodeError:
        raise ModelFileError(f"{os.fspath(path)!r} is not a CalVi camera file (JSON text); "
                             "it is binary: an image?") from None
    if not isinstance(doc, dict) or doc.get("schema") != SCHEMA:
        raise ModelFileError(
            f"{os.fspath(path)!r} is not a CalVi camera file (schema {SCHEMA!r} expected)."
        )
    version = doc.get("schema_version")
    if not isinstance(version, int) or version > SCHEMA_VERSION:
        raise ModelFileError(
            f"{os.fspath(path)!r} has schema_version {version!r}; this pairs-cl reads up to "
            f"{SCHEMA_VERSION}. Update pairs-cl."
        )
    models = []
    for cam in doc.get("cameras", []):
        kind = cam.get("model")
        if kind not in _KINDS:
            raise ModelFileError(
                f"unknown camera model {kind!r} in {os.fspath(path)!r}; known are "
                f"{', '.join(_KINDS)}."
            )
        models.append(_KINDS[kind].from_dict(cam))
    if not models:
        raise ModelFileError(f"{os.fspath(path)!r} holds no cameras.")
    return models[0] if len(models) == 1 else tuple(models)
