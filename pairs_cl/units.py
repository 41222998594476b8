"""Physical units: a scaling (px/mm, per axis, with an origin) and the time between frames.

The engine measures displacements in pixels on image axes (row y downwards, column x to
the right). :func:`apply_scaling` adds, beside those pixel results (kept unchanged):

- coordinates ``x_mm`` (along dimension ``x``) and ``y_mm`` (along ``y``) in mm;
- velocities ``U``, ``V`` in m/s.

**Physical axes.** X points right as x does; the physical Y points **up** (``y_axis="up"``,
the default), so the frame (X, Y, Z) is right-handed with Z out of the image, towards the
viewer::

    X = (x - x0) / sx          Y = -(y - y0) / sy          [mm]
    U = u / sx / dt * 1e-3     V = -v / sy / dt * 1e-3     [m/s]

with ``sx``, ``sy`` in px/mm, ``(x0, y0)`` the origin in px and ``dt`` in s.  With
``y_axis="down"`` the physical Y follows the image rows (no sign change; a left-handed
frame with Z into the image).  A positive vorticity (:mod:`pairs_cl.derived`) is then a
counter-clockwise rotation as the image is displayed (y_axis "up"), clockwise otherwise.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .errors import ConfigError

__all__ = ["Scaling", "PlaneCalibration", "apply_scaling", "parse_scale", "scaling_of",
           "from_json", "scaling_from_dict", "scaling_table", "load_scaling", "load_camera",
           "SCALE_KEYS", "CALIBRATION_KEYS"]


@dataclass(frozen=True)
class Scaling:
    """Pixels to millimetres and displacements to velocities.

    Parameters
    ----------
    px_per_mm : (float, float)
        Image scale along x and y, px/mm (equal for square pixels).
    dt : float
        Time between frames A and B, s.
    origin : (float, float)
        Position (x0, y0) of the physical origin on the image, px.
    y_axis : {'up', 'down'}
        Direction of the physical Y axis on the image (see the module docstring).
    """

    px_per_mm: tuple[float, float]
    dt: float
    origin: tuple[float, float] = (0.0, 0.0)
    y_axis: str = "up"

    def __post_init__(self):
        sx, sy = (float(s) for s in self.px_per_mm)
        if not (math.isfinite(sx) and math.isfinite(sy) and sx > 0 and sy > 0):
            raise ConfigError(f"scale must be positive px/mm; got {self.px_per_mm}")
        if not (math.isfinite(self.dt) and self.dt > 0):
            raise ConfigError(f"dt (time between frames) must be positive seconds; "
                              f"got {self.dt}")
        if self.y_axis not in ("up", "down"):
            raise ConfigError(f"y_axis must be 'up' or 'down'; got {self.y_axis!r}")
        ox, oy = (float(o) for o in self.origin)
        object.__setattr__(self, "px_per_mm", (sx, sy))
        object.__setattr__(self, "origin", (ox, oy))
        object.__setattr__(self, "dt", float(self.dt))

    @property
    def y_sign(self) -> float:
        return -1.0 if self.y_axis == "up" else 1.0

    def x_mm(self, x_px):
        return (np.asarray(x_px, np.float64) - self.origin[0]) / self.px_per_mm[0]

    def y_mm(self, y_px):
        return self.y_sign * (np.asarray(y_px, np.float64) - self.origin[1]) / self.px_per_mm[1]

    def velocity(self, u_px, v_px):
        """(U, V) in m/s of displacements (u, v) in px."""
        k = 1e-3 / self.dt
        return (np.asarray(u_px, np.float64) * (k / self.px_per_mm[0]),
                np.asarray(v_px, np.float64) * (self.y_sign * k / self.px_per_mm[1]))

    def to_json(self) -> str:
        return json.dumps({"kind": "scaling", **asdict(self)})

    @classmethod
    def from_json(cls, text: str) -> Scaling:
        d = json.loads(text)
        return cls(tuple(d["px_per_mm"]), d["dt"], tuple(d["origin"]), d.get("y_axis", "up"))

    def apply(self, ds):
        """:func:`apply_scaling` with this scaling."""
        return apply_scaling(ds, self)


@dataclass(frozen=True)
class PlaneCalibration:
    """A calvi camera model mapping the image to the target plane ``Z = z`` (the planar
    case of a single camera: a light sheet in the target's plane).

    :meth:`apply` adds 2-D coordinates ``X_mm``, ``Y_mm`` (dims y, x: the world position
    of each vector, on the target's own axes) and ``U``, ``V`` in m/s: the world
    displacement between the two ends of the image displacement, centred on the vector,
    ``(P(x + d/2) - P(x - d/2)) / dt``, P the back-projection onto the plane.

    Parameters
    ----------
    model : a :mod:`pairs_cl.calvi` camera model (``back_project``, ``to_dict``)
    dt : float
        Time between frames, s.
    z : float
        The plane's Z on the target's axes, mm.
    """

    model: object
    dt: float
    z: float = 0.0

    def __post_init__(self):
        if not (math.isfinite(self.dt) and self.dt > 0):
            raise ConfigError(f"dt (time between frames) must be positive seconds; "
                              f"got {self.dt}")
        if not hasattr(self.model, "back_project"):
            raise ConfigError("a plane calibration needs a calvi camera model "
                              f"(with back_project); got {type(self.model).__name__}")

    def to_json(self) -> str:
        return json.dumps({"kind": "calvi-plane", "model": self.model.to_dict(),
                           "dt": self.dt, "z": self.z})

    def _plane(self, x, y):
        pts = np.column_stack([np.ravel(x), np.ravel(y)]).astype(np.float64)
        world = np.full((pts.shape[0], 3), np.nan)
        ok = np.isfinite(pts).all(axis=1)
        if ok.any():
            world[ok] = self.model.back_project(pts[ok], self.z)
        return world[:, 0].reshape(np.shape(x)), world[:, 1].reshape(np.shape(x))

    def apply(self, ds):
        """``ds`` with ``X_mm``, ``Y_mm`` and ``U``, ``V`` (m/s) added (any leading dims)."""
        xx, yy = np.meshgrid(ds["x"].values, ds["y"].values)
        X, Y = self._plane(xx, yy)
        u = ds["u"].values.astype(np.float64)
        v = ds["v"].values.astype(np.float64)
        xa, ya = self._plane(xx - u / 2, yy - v / 2)
        xb, yb = self._plane(xx + u / 2, yy + v / 2)
        k = 1e-3 / self.dt
        out = ds.assign_coords(
            X_mm=(("y", "x"), X, {"units": "mm", "long_name": "X on the target plane"}),
            Y_mm=(("y", "x"), Y, {"units": "mm", "long_name": "Y on the target plane"}))
        out["U"] = (ds["u"].dims, ((xb - xa) * k).astype(np.float32),
                    {"units": "m s-1", "long_name": "velocity along the target's X"})
        out["V"] = (ds["v"].dims, ((yb - ya) * k).astype(np.float32),
                    {"units": "m s-1", "long_name": "velocity along the target's Y"})
        out.attrs["scaling"] = self.to_json()
        out.attrs["dt_s"] = self.dt
        return out


def from_json(text: str):
    """The :class:`Scaling` or :class:`PlaneCalibration` of its ``to_json``."""
    d = json.loads(text)
    if d.get("kind") == "calvi-plane":
        from . import calvi

        kinds = {cls.kind: cls for cls in (calvi.PinholeModel, calvi.PolynomialModel,
                                           calvi.RationalModel, calvi.CylinderModel)}
        model = kinds[d["model"]["model"]].from_dict(d["model"])
        return PlaneCalibration(model, d["dt"], d.get("z", 0.0))
    return Scaling.from_json(text)


def parse_scale(text: str) -> tuple[float, float]:
    """``"12.5"`` or ``"12.5,12.4"`` (px/mm along x, y) as a pair of floats."""
    try:
        parts = [float(p) for p in str(text).split(",")]
    except ValueError:
        parts = []
    if len(parts) not in (1, 2):
        raise ConfigError(f"--scale must be PX_PER_MM or SX,SY (px/mm); got {text!r}")
    return (parts[0], parts[-1])


def apply_scaling(ds, scaling: Scaling):
    """``ds`` with ``x_mm``, ``y_mm`` (mm) coordinates and ``U``, ``V`` (m/s) added; the
    pixel coordinates and displacements stay as they are. Works with or without a ``t``
    dimension."""
    U, V = scaling.velocity(ds["u"].values, ds["v"].values)
    out = ds.assign_coords(
        x_mm=("x", scaling.x_mm(ds["x"].values), {
            "units": "mm", "long_name": "X (physical, right)"}),
        y_mm=("y", scaling.y_mm(ds["y"].values), {
            "units": "mm", "long_name": f"Y (physical, {scaling.y_axis})"}),
    )
    out["U"] = (ds["u"].dims, U.astype(np.float32),
                {"units": "m s-1", "long_name": "velocity along X"})
    out["V"] = (ds["v"].dims, V.astype(np.float32),
                {"units": "m s-1", "long_name": f"velocity along Y ({scaling.y_axis})"})
    out.attrs["scaling"] = scaling.to_json()
    out.attrs["dt_s"] = scaling.dt
    return out


def scaling_of(ds):
    """The :class:`Scaling` or :class:`PlaneCalibration` recorded in a result, or None."""
    text = ds.attrs.get("scaling")
    return from_json(text) if text else None


#: The keys of a scaling table (a configuration file's ``[scaling]``, the daemon's
#: ``scaling`` map): a px/mm scale ...
SCALE_KEYS = ("px_per_mm", "dt", "origin", "y_axis")
#: ... or a single camera's calvi calibration mapping the grid to the target plane.
CALIBRATION_KEYS = ("calibration", "dt", "plane_z")


def _number(where: str, key: str, value: Any, what: str, *, positive: bool) -> float:
    if (isinstance(value, bool) or not isinstance(value, (int, float))
            or not math.isfinite(value) or (positive and not value > 0)):
        raise ConfigError(f"{where}.{key} must be {what}; got {value!r}")
    return float(value)


def _numbers(where: str, key: str, value: Any, what: str, *, positive: bool,
             scalar: bool) -> tuple[float, float]:
    if scalar and not isinstance(value, (list, tuple)):
        v = _number(where, key, value, what, positive=positive)
        return (v, v)
    if not isinstance(value, (list, tuple)) or len(value) != 2:
        form = "a number or a pair [x, y]" if scalar else "a pair [x, y]"
        raise ConfigError(f"{where}.{key} must be {form} of {what}; got {value!r}")
    return (_number(where, f"{key}[0]", value[0], what, positive=positive),
            _number(where, f"{key}[1]", value[1], what, positive=positive))


def load_camera(path: str | Path, what: str = "calibration"):
    """The one camera model of a calvi file (``pairs-cl calibrate``), or an
    :class:`~pairs_cl.errors.InputError` saying why not (unreadable, not a calibration,
    two cameras)."""
    from . import calvi
    from .errors import InputError

    try:
        model = calvi.load(path)
    except OSError as exc:
        raise InputError(f"cannot read {what} {str(path)!r}: {exc.strerror or exc}") from None
    except Exception as exc:  # calvi's own errors say what is wrong with the file
        raise InputError(f"{what} {str(path)!r}: {exc}") from None
    if isinstance(model, tuple):
        raise InputError(f"{what} {str(path)!r} holds {len(model)} cameras; the planar "
                         f"mapping takes one")
    return model


def scaling_from_dict(data: Mapping[str, Any], *, where: str = "scaling",
                      load_model: Callable[[str, str], object] | None = None):
    """The :class:`Scaling` or :class:`PlaneCalibration` of a scaling table, checked key
    by key (the one reading for the configuration file's ``[scaling]``, the daemon's
    ``scaling`` map and the API).

    Either ``{px_per_mm: S | [SX, SY], dt: s, origin?: [X0, Y0] px, y_axis?: "up"|"down"}``
    or ``{calibration: PATH, dt: s, plane_z?: mm}`` (a single camera's calvi file, read
    by ``load_model(path, what)``; default :func:`load_camera`).  A bad or unknown key is
    a :class:`ConfigError` naming it (``scaling.dt must be ...``).
    """
    if not isinstance(data, Mapping):
        raise ConfigError(f"{where} must be a table/map; got {data!r}")
    calibrated = "calibration" in data
    known = CALIBRATION_KEYS if calibrated else SCALE_KEYS
    unknown = sorted(str(k) for k in data if k not in known)
    if calibrated and "px_per_mm" in data:
        raise ConfigError(f"{where}: give px_per_mm (a scale) or calibration (a calvi "
                          f"file), not both")
    if unknown:
        raise ConfigError(f"{where} has no key(s) {', '.join(unknown)}; known keys: "
                          f"{', '.join(SCALE_KEYS)} (a scale) or "
                          f"{', '.join(CALIBRATION_KEYS)} (a calvi file)")
    if "dt" not in data:
        raise ConfigError(f"{where}.dt is required: the time between frames A and B, s")
    dt = _number(where, "dt", data["dt"], "positive seconds", positive=True)
    if calibrated:
        path = data["calibration"]
        if not isinstance(path, str) or not path:
            raise ConfigError(f"{where}.calibration must be the path of a calvi file; got "
                              f"{path!r}")
        z = _number(where, "plane_z", data.get("plane_z", 0.0), "a number of mm",
                    positive=False)
        model = (load_model or load_camera)(path, f"{where}.calibration")
        return PlaneCalibration(model, dt, z)
    if "px_per_mm" not in data:
        raise ConfigError(f"{where} needs px_per_mm (the image scale) or calibration (a "
                          f"calvi file)")
    scale = _numbers(where, "px_per_mm", data["px_per_mm"], "positive px/mm", positive=True,
                     scalar=True)
    origin = _numbers(where, "origin", data.get("origin", (0.0, 0.0)), "px", positive=False,
                      scalar=False)
    y_axis = data.get("y_axis", "up")
    if y_axis not in ("up", "down"):
        raise ConfigError(f"{where}.y_axis must be 'up' or 'down'; got {y_axis!r}")
    return Scaling(scale, dt, origin, y_axis)


def scaling_table(path: str | Path) -> dict | None:
    """The ``[scaling]`` table of a configuration file as a map (a relative
    ``calibration`` path made absolute from the file's folder), or None when it has
    none; not checked further (:func:`scaling_from_dict` does)."""
    from .config import read_config_file

    path = Path(path)
    table = read_config_file(path).get("scaling")
    if table is None:
        return None
    if not isinstance(table, Mapping):
        raise ConfigError(f"configuration file {str(path)!r}: scaling must be a table; got "
                          f"{table!r}")
    table = dict(table)
    cal = table.get("calibration")
    if isinstance(cal, str) and cal and not Path(cal).is_absolute():
        table["calibration"] = str((path.parent / cal).absolute())
    return table


def load_scaling(path: str | Path):
    """The ``[scaling]`` table of a configuration file (the one ``--config`` reads) as a
    :class:`Scaling` or :class:`PlaneCalibration`, or None when it has none.  A relative
    ``calibration`` path is taken from the configuration file's folder; errors name the
    file and the key."""
    table = scaling_table(path)
    if table is None:
        return None
    try:
        return scaling_from_dict(table)
    except ConfigError as exc:
        raise ConfigError(f"configuration file {str(path)!r}: {exc}") from None
