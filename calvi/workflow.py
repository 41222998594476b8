"""The steps of a calibration as the front end and the daemon run them: the options checked
and completed, one target image's detection with its clicks, the points left out, the views
grouped by camera and plane, and the fit of every camera.

Plain numpy/scipy (no tkinter, no engine): the daemon runs these in its calibration tasks
(``daemon/calvi_tasks.py``), ``pairs-cl run`` in its own process, and the CalVi presenter
(``gui_tk/calvi_session.py``) only checks its options here.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

import numpy as np

from pairs_cl.checks import positive_number
from pairs_cl.errors import ConfigError, PairsError

__all__ = ["TARGETS", "FIDUCIALS", "ALTERNATES", "POSES", "CYLINDER_KEYS", "DEFAULTS",
           "check_options", "check_point", "detect_image", "filtered", "group_views",
           "fit_cameras"]

TARGETS = ("dots", "chessboard")
FIDUCIALS = ("auto", "big_dot", "missing_dot", "square", "triangle", "cross", "none")
ALTERNATES = ("none", "rows", "columns", "staggered")  # 'none': a one-level plate
POSES = ("known", "estimate")
DEFAULTS: dict[str, Any] = {"pitch": 10.0, "target": "dots", "model": "pinhole",
                            "fiducial": "auto", "alternate": "none", "depth": None,
                            "poses": "known", "outlier_threshold": None, "cylinder": None}
#: the start values of the wall of a pinhole + cylinder model (calvi.refraction.Cylinder)
CYLINDER_KEYS = ("axis_point", "axis_direction", "inner_radius", "outer_radius", "n_wall",
                 "n_fluid")


def check_point(value, what: str):
    """A pixel position ``(u, v)`` of finite floats, or None."""
    if value is None:
        return None
    try:
        u, v = (float(x) for x in value)
    except (TypeError, ValueError):
        raise ConfigError(f"{what} must be a pixel position u, v; got {value!r}") from None
    if not (np.isfinite(u) and np.isfinite(v)):
        raise ConfigError(f"{what} must be finite; got {value!r}")
    return (u, v)


def check_options(opts: dict[str, Any]) -> dict[str, Any]:
    """The detection and fit options completed with the defaults; a ConfigError names the
    first bad one."""
    from ._calibrate import MODELS

    if not isinstance(opts, dict):
        raise ConfigError(f"calibration options must be a map; got {type(opts).__name__}")
    unknown = sorted(set(opts) - set(DEFAULTS))
    if unknown:
        raise ConfigError(f"calibration has no option(s) {', '.join(map(str, unknown))}; "
                          f"known: {', '.join(DEFAULTS)}")
    out = {**DEFAULTS, **opts}
    out["pitch"] = positive_number(out["pitch"], "target pitch", "mm")
    for name, allowed in (("target", TARGETS), ("model", MODELS), ("fiducial", FIDUCIALS),
                          ("alternate", ALTERNATES), ("poses", POSES)):
        if out[name] is None and name == "alternate":
            out[name] = "none"
        if out[name] not in allowed:
            raise ConfigError(f"calibration {name} must be one of {', '.join(allowed)}; got "
                              f"{out[name]!r}")
    for name, what in (("depth", "plate depth (mm between the two levels)"),
                       ("outlier_threshold", "outlier threshold (px)")):
        if out[name] in (None, ""):
            out[name] = None
        else:
            out[name] = positive_number(out[name], what)
    if out["alternate"] != "none" and out["depth"] is None:
        raise ConfigError(f"a two-level plate ({out['alternate']}) needs its depth: the mm "
                          "between the front and the back level")
    if out["target"] == "chessboard" and out["alternate"] != "none":
        raise ConfigError("a chessboard has one level: choose alternate 'none'")
    out["cylinder"] = _check_cylinder(out["cylinder"])
    return out


def _check_cylinder(cyl):
    """The wall's start values as a plain map (checked by calvi's Cylinder), or None."""
    from .refraction import Cylinder

    if cyl in (None, {}):
        return None
    if not isinstance(cyl, dict):
        raise ConfigError(f"the cylinder must be a map of {', '.join(CYLINDER_KEYS)}; got "
                          f"{cyl!r}")
    unknown = sorted(set(cyl) - set(CYLINDER_KEYS))
    missing = [k for k in CYLINDER_KEYS[:4] if cyl.get(k) in (None, "", [])]
    if unknown or missing:
        raise ConfigError(f"the cylinder's start values need {', '.join(CYLINDER_KEYS[:4])} "
                          f"(and n_wall, n_fluid); "
                          + (f"unknown {', '.join(map(str, unknown))}" if unknown
                             else f"missing {', '.join(missing)}"))
    out = {}
    try:
        for k in ("axis_point", "axis_direction"):
            v = [float(x) for x in cyl[k]]
            if len(v) != 3 or not np.all(np.isfinite(v)):
                raise ValueError
            out[k] = v
        for k in CYLINDER_KEYS[2:]:
            if cyl.get(k) not in (None, ""):
                out[k] = float(cyl[k])
    except (TypeError, ValueError):
        raise ConfigError(f"cylinder {k.replace('_', ' ')} must be "
                          + ("three numbers x, y, z (mm)" if k.startswith("axis")
                             else "a number") + f"; got {cyl[k]!r}") from None
    try:
        Cylinder(**out)
    except PairsError as exc:
        raise ConfigError(f"cylinder: {exc}") from None
    return out


def detect_image(image: np.ndarray, z: float, opts: dict, origin=None, x_axis=None,
                 y_axis=None, name: str = ""):
    """The :class:`~calvi.detect.Detection` of one target image (an array; colour images
    are averaged to grey) at plane ``z`` with the user's clicks."""
    from .detect import detect

    img = np.asarray(image, np.float64)
    if img.ndim == 3:
        img = img.mean(axis=2)
    kw: dict[str, Any] = {"pitch": opts["pitch"], "z": z, "target": opts["target"],
                          "origin": origin, "x_axis": x_axis, "y_axis": y_axis, "name": name}
    if opts["target"] == "dots":
        if origin is None:
            kw["fiducial"] = opts["fiducial"]
        if opts["alternate"] != "none":
            kw.update(depth=opts["depth"], alternate=opts["alternate"])
    return detect(img, **kw)


def point_keys(det) -> list[tuple[int, int, int]]:
    """``(i, j, level)`` of every detected point (the key of a point left out)."""
    level = det.level if det.level is not None else np.zeros(len(det), int)
    return [(int(i), int(j), int(lv)) for (i, j), lv in zip(det.grid_ij, level, strict=True)]


def filtered(det, keep: np.ndarray):
    """``det`` with only the points where ``keep`` is true."""
    def sub(a):
        return None if a is None else np.asarray(a)[keep]

    return dataclasses.replace(det, image_xy=det.image_xy[keep], grid_ij=det.grid_ij[keep],
                               world_xyz=det.world_xyz[keep], level=sub(det.level),
                               centre_std=sub(det.centre_std), axes_px=sub(det.axes_px))


def group_views(items: Sequence[tuple[int, float, str, Any]], cameras: Sequence[int]):
    """``(cams, camera_views, image_sizes)`` for :func:`fit_cameras` from ``items``:
    ``(camera, z, name, detection with only the points kept)`` of every detected image;
    ``cameras``: every camera of the calibration (one without a detected image is an
    error).  Poses are the distinct z of the images, in increasing order."""
    detected = [it for it in items if it[3] is not None and len(it[3])]
    if not detected:
        raise ConfigError("no detected target: add target images and press Detect first")
    cams = sorted({it[0] for it in detected})
    missing = [c + 1 for c in sorted(set(cameras)) if c not in cams]
    if missing:
        raise ConfigError(f"camera {missing[0]} has no detected target: detect its images "
                          "(or remove them)")
    zs = sorted({it[1] for it in detected})
    views: list[list] = [[None] * len(zs) for _ in cams]
    sizes = []
    for c in cams:
        shape = next(it[3].image_shape for it in detected if it[0] == c)
        sizes.append((int(shape[1]), int(shape[0])))
    for cam, z, name, det in detected:
        row, col = cams.index(cam), zs.index(z)
        if views[row][col] is not None:
            raise ConfigError(f"camera {cam + 1} has two images at z {z:g} mm; give each "
                              "plane's image once")
        if len(det) < 6:
            raise ConfigError(f"{name}: only {len(det)} points left; take some back")
        views[row][col] = det
    return cams, views, sizes


def fit_cameras(camera_views: list[list], image_sizes: list[tuple[int, int]], opts: dict):
    """One :class:`~calvi.Calibration` per camera.  ``camera_views[c][v]``: camera ``c``'s
    view of pose ``v`` (or None).  Known poses: each camera on its own (with its image
    size); estimated poses: the plane constants shared by all cameras."""
    from ._calibrate import calibrate, calibrate_cameras

    kw: dict[str, Any] = {"model": opts["model"], "poses": opts["poses"],
                          "outlier_threshold": opts["outlier_threshold"]}
    if opts["model"] == "pinhole-cylinder":
        from .refraction import Cylinder

        if opts.get("cylinder") is None:
            raise ConfigError("pinhole + cylinder needs the start values of the wall: its "
                              "axis point and direction, inner and outer radius (mm)")
        kw["cylinder"] = Cylinder(**opts["cylinder"])
    if opts["poses"] == "estimate":
        if len(set(image_sizes)) > 1:
            raise ConfigError("estimated poses need the cameras' images of one size; got "
                              + ", ".join(f"{w}x{h}" for w, h in image_sizes))
        return tuple(calibrate_cameras(camera_views, image_size=image_sizes[0], **kw))
    return tuple(calibrate([v for v in row if v is not None], image_size=size, **kw)
                 for row, size in zip(camera_views, image_sizes, strict=True))
