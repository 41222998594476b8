"""Calibration tasks (``calibrate_request``): the detection of target images and the fit of
the camera models, run by the daemon in a task thread (:mod:`.tasks`), and the wire form
of their detections and calibrations (``docs/protocol.md``, section 5, *calibration*).

The request is checked whole before the task starts (the options by
:func:`pairs_cl.calvi.workflow.check_options`, every image path by the daemon's path rules,
the save path as an output), so a mistake is one error reply; what can only fail later (an
image file that is not an image, a target not found, a fit that fails) ends the task with
``task_failed`` or, for the detection of one image, an ``error`` in that image's entry.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from pairs_cl.errors import ConfigError, InputError, PairsError

from .errors import ContentError, LimitError, PathError
from .paths import check_inside, fd_path, held_dir, read_image_at
from .protocol import Limits, pack_array, short_repr, unpack_array

__all__ = ["MAX_IMAGES", "CalibrationRequest", "check_request", "run", "pack_detection",
           "unpack_detection", "pack_calibration", "unpack_calibrations"]

#: target images in one calibration request at most
MAX_IMAGES = 512
_IMAGE_KEYS = {"path", "z", "camera", "origin", "x_axis", "y_axis", "excluded"}
_VIEW_KEYS = {"camera", "z", "name", "image_shape", "image_xy", "world_xyz"}
_KEYS = {"images", "views", "options", "fit", "save"}


class CalibrationRequest:
    """A checked ``calibrate_request``."""

    def __init__(self, options: dict, images: list[dict] | None, views: list[dict] | None,
                 fit: bool, save: str | None):
        self.options, self.images, self.views = options, images, views
        self.fit, self.save = fit, save

    @property
    def total(self) -> int:
        return len(self.images) if self.images is not None else 0


def _number(value, what: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not np.isfinite(value):
        raise ContentError(f"{what} must be a finite number; got {short_repr(value)}")
    return float(value)


def _camera(value, what: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value < 8:
        raise ContentError(f"{what} must be a camera number 0..7; got {short_repr(value)}")
    return value


def check_request(content: Mapping, *, buffers: Sequence, limits: Limits,
                  check_path: Callable[[Any, str], str],
                  check_save: Callable[[Any], str]) -> CalibrationRequest:
    """The request checked; ContentError / PathError / LimitError naming the bad field."""
    from pairs_cl.calvi.workflow import check_options, check_point

    unknown = sorted(set(content) - _KEYS)
    if unknown:
        raise ContentError(f"calibrate_request has no field(s) {', '.join(unknown)}; known: "
                           f"{', '.join(sorted(_KEYS))}")
    opts = content.get("options") or {}
    if not isinstance(opts, Mapping):
        raise ContentError(f"options must be a map; got {short_repr(opts)}")
    try:
        options = check_options(dict(opts))
    except ConfigError as exc:
        raise ContentError(f"options: {exc}") from None
    fit = content.get("fit", True)
    if not isinstance(fit, bool):
        raise ContentError(f"fit must be a boolean; got {short_repr(fit)}")
    images, views = content.get("images"), content.get("views")
    if (images is None) == (views is None):
        raise ContentError("calibrate_request needs exactly one of 'images' (paths to "
                           "detect) and 'views' (detected points to fit)")
    items = images if images is not None else views
    what = "images" if images is not None else "views"
    if not isinstance(items, list) or not items:
        raise ContentError(f"{what} must be a non-empty list")
    if len(items) > MAX_IMAGES:
        raise LimitError(f"a calibration of {len(items)} {what} is over the limit of "
                         f"{MAX_IMAGES}")
    if images is not None and buffers:
        raise ContentError("a calibration of image paths takes no buffers")
    checked: list[dict] = []
    used: set[int] = set()
    for k, item in enumerate(items):
        where = f"{what}[{k}]"
        if not isinstance(item, Mapping):
            raise ContentError(f"{where} must be a map; got {short_repr(item)}")
        bad = sorted(set(item) - (_IMAGE_KEYS if images is not None else _VIEW_KEYS))
        if bad:
            raise ContentError(f"{where} has no field(s) {', '.join(bad)}")
        one = {"z": _number(item.get("z", 0.0), f"{where}.z"),
               "camera": _camera(item.get("camera", 0), f"{where}.camera")}
        if images is not None:
            one["path"] = check_path(item.get("path"), f"{where}.path")
            try:
                for c in ("origin", "x_axis", "y_axis"):
                    one[c] = check_point(item.get(c), f"{where}.{c}")
            except ConfigError as exc:
                raise ContentError(str(exc)) from None
            excl = item.get("excluded") or []
            try:
                one["excluded"] = {tuple(int(x) for x in e) for e in excl}
                if any(len(e) != 3 for e in one["excluded"]):
                    raise ValueError
            except (TypeError, ValueError, OverflowError):
                raise ContentError(f"{where}.excluded must be a list of [i, j, level]; got "
                                   f"{short_repr(excl)}") from None
            one["name"] = f"c{one['camera'] + 1} z{one['z']:g} {Path(one['path']).stem}"
        else:
            one["name"] = str(item.get("name") or f"view {k}")
            shape = item.get("image_shape")
            if (not isinstance(shape, list) or len(shape) != 2
                    or not all(isinstance(n, int) and n > 0 for n in shape)):
                raise ContentError(f"{where}.image_shape must be [height, width]; got "
                                   f"{short_repr(shape)}")
            one["image_shape"] = (shape[0], shape[1])
            xy = unpack_array(item.get("image_xy"), buffers, limits=limits,
                              what=f"{where}.image_xy", used=used)
            xyz = unpack_array(item.get("world_xyz"), buffers, limits=limits,
                               what=f"{where}.world_xyz", used=used)
            if xy.ndim != 2 or xy.shape[1] != 2 or xyz.shape != (len(xy), 3):
                raise ContentError(f"{where}: image_xy must be (n, 2) and world_xyz (n, 3); "
                                   f"got {xy.shape} and {xyz.shape}")
            one["image_xy"] = np.array(xy, np.float64)
            one["world_xyz"] = np.array(xyz, np.float64)
        checked.append(one)
    if used != set(range(len(buffers))):
        raise ContentError(f"buffer(s) {sorted(set(range(len(buffers))) - used)[:10]} are not "
                           "referred to by any array")
    save = content.get("save")
    if save is not None:
        if not fit:
            raise ContentError("save needs the fit (fit: true)")
        save = check_save(save)
    return CalibrationRequest(options, checked if images is not None else None,
                              checked if views is not None else None, fit, save)


def check_save_path(path: Any, allowed: tuple[Path, ...]) -> str:
    """Where a calibration file may be written: absolute, its folder inside an allowed
    directory (made when the file is written, if missing), not an existing directory or
    special file itself."""
    if not isinstance(path, str) or not path:
        raise ContentError(f"save must be a non-empty string (an absolute path); got "
                           f"{short_repr(path)}")
    if not os.path.isabs(path):
        raise PathError(f"save {short_repr(path, 300)} must be absolute (the daemon's "
                        "working directory is not the client's)")
    try:
        parent = Path(path).parent.resolve()
    except (OSError, ValueError) as exc:
        raise PathError(f"save {short_repr(path, 300)} cannot be used: {exc}") from None
    target = parent / Path(path).name
    if not any(parent == d or parent.is_relative_to(d) for d in allowed):
        raise PathError(f"save {short_repr(path, 300)} is outside the directories this daemon "
                        f"may use ({', '.join(map(str, allowed)) or 'none'})")
    if parent.exists() and not parent.is_dir():
        raise PathError(f"save {short_repr(path, 300)}: its folder is not a directory")
    if target.is_symlink() or (target.exists() and not target.is_file()):
        raise PathError(f"save {short_repr(path, 300)} exists and is not a regular file")
    return str(target)


# -- the work (in the task's thread) ----------------------------------------------------------
def _read(path: str, roots, limits: Limits, where: str) -> np.ndarray:
    try:
        img = read_image_at(path, roots, what=f"{where} {short_repr(path, 300)}",
                            max_bytes=limits.max_array_bytes)
    except InputError as exc:
        raise ContentError(f"{where}: {exc}") from None
    if img.nbytes > limits.max_array_bytes:
        raise LimitError(f"{where} {short_repr(path, 300)}: an image of {img.nbytes} bytes is "
                         f"over the limit of {limits.max_array_bytes} (max_array_bytes)")
    return img


def run(req: CalibrationRequest, task, progress, *, roots, limits: Limits) -> tuple:
    """Detect (images), fit (unless ``fit`` is false), save; ``(content, buffers)``."""
    from pairs_cl.calvi.workflow import (
        detect_image,
        filtered,
        fit_cameras,
        group_views,
        point_keys,
    )

    buffers: list = []
    content: dict[str, Any] = {}
    if req.images is not None:
        n = len(req.images)
        dets, entries, problems = [], [], []
        progress(task, 0, n, "detect")
        for k, im in enumerate(req.images):
            img = _read(im["path"], roots, limits, f"images[{k}]")
            task.check()
            try:
                det = detect_image(img, im["z"], req.options, im["origin"], im["x_axis"],
                                   im["y_axis"], im["name"])
            except PairsError as exc:
                det = None
                entries.append({"error": str(exc), "name": im["name"]})
                problems.append(f"image {k + 1} {im['name']}: {exc}")
            else:
                entries.append(pack_detection(det, buffers))
            dets.append(det)
            progress(task, k + 1, n, "detect", image=k)
        content["detections"] = entries
        if not req.fit:
            return content, buffers
        if problems:
            raise ConfigError("; ".join(problems))
        items = []
        for im, det in zip(req.images, dets, strict=True):
            keep = np.array([key not in im["excluded"] for key in point_keys(det)], bool)
            items.append((im["camera"], im["z"], im["name"], filtered(det, keep)))
        cameras = [im["camera"] for im in req.images]
    else:
        from pairs_cl.calvi import Detection

        items = []
        for v in req.views:
            n = len(v["image_xy"])
            det = Detection(v["image_xy"], np.zeros((n, 2), int), v["world_xyz"],
                            v["image_shape"], name=v["name"])
            items.append((v["camera"], v["z"], v["name"], det))
        cameras = [v["camera"] for v in req.views]
    cams, views, sizes = group_views(items, cameras)
    progress(task, 0, len(cams), "fit")
    cals = fit_cameras(views, sizes, req.options)
    task.check()
    content["calibration"] = pack_calibration(cals, cams, items, buffers)
    content["summary"] = summary(cals, cams)
    if req.save is not None:
        progress(task, len(cams), len(cams), "save")
        task.check()  # a cancel that came during the fit writes no file
        content["saved"] = save_atomic(cals, req.save, roots)
    return content, buffers


def summary(cals, cams) -> str:
    from pairs_cl.calvi.report import model_title

    return "; ".join(f"camera {c + 1} {model_title(cal.model)}: RMS {cal.rms:.4f} px"
                     for c, cal in zip(cams, cals, strict=True))


def model_json(cals) -> str:
    """The camera model file's text, as ``pairs-cl calibrate`` writes it."""
    import tempfile

    from pairs_cl.calvi import save

    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "cameras.json"
        save(list(cals), p)
        return p.read_text(encoding="utf-8")


def save_atomic(cals, path: str, roots) -> str:
    """Write the model file into its folder held open (no symlink followed), atomically."""
    from pairs_cl.fileio import atomic_write_text

    p = check_inside(path, roots, what="save") if roots is not None else Path(path)
    text = model_json(cals)
    try:
        os.makedirs(p.parent, exist_ok=True)
    except OSError as exc:
        raise PathError(f"save {short_repr(str(p), 300)}: cannot make its folder: {exc}") \
            from None
    with held_dir(p.parent, what="save folder") as dfd:
        atomic_write_text(fd_path(dfd) / p.name, text)
    return str(p)


# -- wire form --------------------------------------------------------------------------------
def pack_detection(det, buffers: list) -> dict[str, Any]:
    level = det.level if det.level is not None else np.zeros(len(det), np.int64)
    return {"name": det.name, "image_shape": [int(det.image_shape[0]), int(det.image_shape[1])],
            "image_xy": pack_array(np.asarray(det.image_xy, np.float64), buffers),
            "grid_ij": pack_array(np.asarray(det.grid_ij, np.int64), buffers),
            "world_xyz": pack_array(np.asarray(det.world_xyz, np.float64), buffers),
            "level": pack_array(np.asarray(level, np.int64), buffers),
            "rejected_xy": pack_array(np.asarray(det.rejected_xy, np.float64).reshape(-1, 2),
                                      buffers)}


def unpack_detection(d: Mapping, buffers: Sequence):
    """A :class:`pairs_cl.calvi.Detection` from its wire form (arrays copied)."""
    from pairs_cl.calvi import Detection

    def arr(key):
        return np.array(unpack_array(d[key], buffers, what=key))

    return Detection(arr("image_xy"), arr("grid_ij"), arr("world_xyz"),
                     tuple(d["image_shape"]), rejected_xy=arr("rejected_xy"),
                     name=d.get("name", ""), level=arr("level"))


def pack_calibration(cals, cams, items, buffers: list) -> dict[str, Any]:
    """The wire form of the fits; ``items``: ``(camera, z, name, detection)`` of the
    request's images (or views), in order, so that each view names its ``item``."""
    every_z = sorted({it[1] for it in items})
    fits = []
    for c, cal in zip(cams, cals, strict=True):
        own_z = sorted({it[1] for it in items if it[0] == c})
        # known poses: the camera's own planes; estimated: one view per pose of any camera
        zs = own_z if len(cal.views) == len(own_z) else every_z
        views = []
        for v, (view, wxyz, res, inl) in enumerate(zip(cal.views, cal.world_xyz, cal.residuals,
                                                      cal.inliers, strict=True)):
            z = zs[v] if v < len(zs) else None
            src = next((k for k, it in enumerate(items) if it[0] == c and it[1] == z), None)
            views.append({"name": view.name, "z": z, "item": src,
                          "image_xy": pack_array(np.asarray(view.image_xy, np.float64), buffers),
                          "world_xyz": pack_array(np.asarray(view.world_xyz, np.float64),
                                                  buffers),
                          "world_used": pack_array(np.asarray(wxyz, np.float64), buffers),
                          "residuals": pack_array(np.asarray(res, np.float64).reshape(-1, 2),
                                                  buffers),
                          "inliers": pack_array(np.asarray(inl, bool), buffers)})
        fits.append({"camera": int(c), "rms": float(cal.rms),
                     "view_rms": [float(x) for x in cal.view_rms], "poses": cal.poses,
                     "parameter_names": list(cal.parameter_names),
                     "parameters": pack_array(np.asarray(cal.parameters, np.float64), buffers),
                     "parameter_std": pack_array(np.asarray(cal.parameter_std, np.float64),
                                                 buffers),
                     "plane_constants": pack_array(
                         np.asarray(cal.plane_constants, np.float64).reshape(-1, 6), buffers),
                     "views": views})
    return {"json": model_json(cals), "cameras": [int(c) for c in cams], "fits": fits}


def unpack_calibrations(d: Mapping, buffers: Sequence) -> tuple:
    """The :class:`pairs_cl.calvi.Calibration` of every camera from the wire form (the
    models from the file's JSON, the views, residuals and inliers from the arrays)."""
    from pairs_cl.calvi import Calibration, View
    from pairs_cl.calvi.io import _KINDS

    doc = json.loads(d["json"])

    def arr(desc, what):
        return np.array(unpack_array(desc, buffers, what=what))

    out = []
    for cam, fit in zip(doc["cameras"], d["fits"], strict=True):
        model = _KINDS[cam["model"]].from_dict(cam)
        views = fit["views"]
        out.append(Calibration(
            model=model,
            views=tuple(View(arr(v["image_xy"], "image_xy"), arr(v["world_xyz"], "world_xyz"),
                             v["name"]) for v in views),
            world_xyz=tuple(arr(v["world_used"], "world_used") for v in views),
            residuals=tuple(arr(v["residuals"], "residuals") for v in views),
            inliers=tuple(arr(v["inliers"], "inliers") for v in views),
            rms=float(fit["rms"]), view_rms=np.asarray(fit["view_rms"], float),
            parameter_names=tuple(fit["parameter_names"]),
            parameters=arr(fit["parameters"], "parameters"),
            parameter_std=arr(fit["parameter_std"], "parameter_std"),
            plane_constants=arr(fit["plane_constants"], "plane_constants"),
            poses=fit["poses"]))
    return tuple(out)
