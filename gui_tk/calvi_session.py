"""The CalVi tab's presenter: target images of one or more cameras at known z (mm), the
detection of their marks, the user's clicks (origin, +X and +Y axis points, points left
out), the fit of a camera model per camera, the residuals, the model file.

Plain numpy/scipy through :mod:`pairs_cl.calvi`; no tkinter.  The heavy steps are plain
functions of picklable arguments (:func:`detect_image`, :func:`fit_cameras`,
:func:`run_calibration`) so that the window runs them in a worker *process* (see
:class:`CalViWorker`): detection and fitting are Python loops around numpy that hold the
GIL, so a thread would still delay the window's event loop; a process never does.  The
same functions run a calibration process of a project from the run queue (and headless).

A calibration process stores :meth:`CalViSession.to_options` in its ``options``: the
images (paths relative to the project folder), their camera, z and clicks, and the
detection and model options, so the file reruns the same calibration.
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pairs_cl.errors import ConfigError, PairsError

from .fields import positive_number

__all__ = ["TargetImage", "CalViSession", "CalViWorker", "TARGETS", "FIDUCIALS",
           "ALTERNATES", "POSES", "CLICKS", "CYLINDER_KEYS", "detect_image", "fit_cameras",
           "run_calibration", "calibration_file", "options_paths", "run_calibration_job"]

TARGETS = ("dots", "chessboard")
FIDUCIALS = ("auto", "big_dot", "missing_dot", "square", "triangle", "cross", "none")
ALTERNATES = ("none", "rows", "columns", "staggered")  # 'none': a one-level plate
POSES = ("known", "estimate")
CLICKS = ("origin", "x_axis", "y_axis")
DEFAULTS: dict[str, Any] = {"pitch": 10.0, "target": "dots", "model": "pinhole",
                            "fiducial": "auto", "alternate": "none", "depth": None,
                            "poses": "known", "outlier_threshold": None, "cylinder": None}
#: the start values of the wall of a pinhole + cylinder model (calvi.refraction.Cylinder)
CYLINDER_KEYS = ("axis_point", "axis_direction", "inner_radius", "outer_radius", "n_wall",
                 "n_fluid")


def _point(value, what: str):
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
    from pairs_cl.calvi import MODELS

    unknown = sorted(set(opts) - set(DEFAULTS))
    if unknown:
        raise ConfigError(f"calibration has no option(s) {', '.join(unknown)}; known: "
                          f"{', '.join(DEFAULTS)}")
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
    from pairs_cl.calvi import Cylinder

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
                          + (f"unknown {', '.join(unknown)}" if unknown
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


# -- the work (module functions: they run in a worker process) -----------------------------
def detect_image(path: str, z: float, opts: dict, origin=None, x_axis=None, y_axis=None,
                 name: str = ""):
    """The :class:`pairs_cl.calvi.Detection` of one target image."""
    from pairs_cl.calvi import detect
    from pairs_cl.images import read_image

    img = np.asarray(read_image(path), np.float64)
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


def fit_cameras(camera_views: list[list], image_sizes: list[tuple[int, int]], opts: dict):
    """One :class:`pairs_cl.calvi.Calibration` per camera.  ``camera_views[c][v]``: camera
    ``c``'s view of pose ``v`` (or None).  Known poses: each camera on its own (with its
    image size); estimated poses: the plane constants shared by all cameras."""
    from pairs_cl.calvi import calibrate, calibrate_cameras

    kw: dict[str, Any] = {"model": opts["model"], "poses": opts["poses"],
                          "outlier_threshold": opts["outlier_threshold"]}
    if opts["model"] == "pinhole-cylinder":
        from pairs_cl.calvi import Cylinder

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


def calibration_file(proc) -> Path:
    """Where a calibration process writes its camera model file."""
    from .runqueue import slug

    return Path(proc.output.folder) / f"{slug(proc.name)}.json"


def run_calibration(options: dict, out: str, progress=None) -> str:
    """A calibration process, start to end: detect every image, fit, write ``out``;
    returns the residual summary (one line per camera)."""
    session = CalViSession()
    session.load_options(options)
    if not session.images:
        raise ConfigError("the calibration process has no target images: add them in the "
                          "CalVi tab")
    problems = session.detect_all(progress)
    if problems:
        raise ConfigError("; ".join(problems))
    session.calibrate()
    session.save(out)
    return session.summary()


def _filtered(det, keep: np.ndarray):
    """``det`` with only the points where ``keep`` is true."""
    def sub(a):
        return None if a is None else np.asarray(a)[keep]

    return dataclasses.replace(det, image_xy=det.image_xy[keep], grid_ij=det.grid_ij[keep],
                               world_xyz=det.world_xyz[keep], level=sub(det.level),
                               centre_std=sub(det.centre_std), axes_px=sub(det.axes_px))


# -- the presenter ---------------------------------------------------------------------------
@dataclass
class TargetImage:
    """One target image: its camera (0-based), plane z, clicks and detection."""

    path: Path
    z: float = 0.0
    camera: int = 0
    origin: tuple[float, float] | None = None
    x_axis: tuple[float, float] | None = None
    y_axis: tuple[float, float] | None = None
    excluded: set = field(default_factory=set)  # (i, j, level) of points left out
    detection: object | None = None  # pairs_cl.calvi.Detection
    error: str = ""
    fit_index: np.ndarray | None = None  # detection rows used by the last fit

    @property
    def name(self) -> str:
        return f"c{self.camera + 1} z{self.z:g} {self.path.stem}"

    @property
    def status(self) -> str:
        if self.error:
            return self.error
        if self.detection is None:
            return "not detected yet"
        n = len(self.detection)
        return f"{n} points" + (f", {len(self.excluded)} left out" if self.excluded else "")

    def keys(self) -> list[tuple[int, int, int]]:
        det = self.detection
        level = det.level if det.level is not None else np.zeros(len(det), int)
        return [(int(i), int(j), int(lv)) for (i, j), lv in zip(det.grid_ij, level, strict=True)]

    def kept(self) -> np.ndarray:
        """Which detected points go into the fit."""
        if self.detection is None:
            return np.zeros(0, bool)
        return np.array([k not in self.excluded for k in self.keys()], bool)

    def to_dict(self, base: Path | None = None) -> dict[str, Any]:
        path = str(self.path)
        if base is not None and self.path.is_absolute():
            try:
                path = Path(os.path.relpath(self.path, base)).as_posix()
            except ValueError:
                pass
        return {"path": path, "z": self.z, "camera": self.camera,
                "origin": None if self.origin is None else list(self.origin),
                "x_axis": None if self.x_axis is None else list(self.x_axis),
                "y_axis": None if self.y_axis is None else list(self.y_axis),
                "excluded": sorted(list(k) for k in self.excluded)}

    @classmethod
    def from_dict(cls, d: dict[str, Any], base: Path | None = None) -> TargetImage:
        if not isinstance(d, dict) or "path" not in d:
            raise ConfigError(f"a calibration image must be a map with a 'path'; got {d!r}")
        unknown = sorted(set(d) - {"path", "z", "camera", "origin", "x_axis", "y_axis",
                                   "excluded"})
        if unknown:
            raise ConfigError(f"calibration image {d['path']!r} has no field(s) "
                              f"{', '.join(unknown)}")
        p = Path(d["path"])
        if base is not None and not p.is_absolute():
            p = Path(os.path.normpath(base / p))
        try:
            excluded = {tuple(int(x) for x in k) for k in d.get("excluded", [])}
        except (TypeError, ValueError):
            raise ConfigError(f"calibration image {d['path']!r}: 'excluded' must be a list of "
                              "[i, j, level]") from None
        return cls(p, _z(d.get("z", 0.0)), _camera(d.get("camera", 0)),
                   _point(d.get("origin"), "origin"), _point(d.get("x_axis"), "x axis point"),
                   _point(d.get("y_axis"), "y axis point"), excluded)


def _z(z) -> float:
    try:
        z = float(z)
    except (TypeError, ValueError):
        raise ConfigError(f"the z of a target plane must be a number (mm); got {z!r}") from None
    if not np.isfinite(z):
        raise ConfigError(f"the z of a target plane must be finite (mm); got {z!r}")
    return z


def _camera(c) -> int:
    try:
        n = int(c)
    except (TypeError, ValueError):
        n = -1
    if not 0 <= n < 8 or (isinstance(c, float) and c != n):
        raise ConfigError(f"camera must be a number 1..8; got {c!r}")
    return n


class CalViSession:
    """The calibration of one or more cameras from images of a target at known z (mm)."""

    def __init__(self, **options):
        self.images: list[TargetImage] = []
        self.options = check_options(options)
        self.calibrations: tuple | None = None  # one Calibration per camera of `cameras`
        self.fit_cameras: list[int] = []
        self.stale = False  # points left out or clicks changed since the fit

    # options --------------------------------------------------------------------------
    def set_options(self, **kw) -> None:
        """Change options (the text of fields is accepted); ConfigError for a bad one."""
        kw = {k: v for k, v in kw.items() if v is not None or k in (
            "depth", "outlier_threshold", "cylinder")}
        new = check_options({**self.options, **kw})
        detect_keys = ("pitch", "target", "fiducial", "alternate", "depth")
        if any(new[k] != self.options[k] for k in detect_keys):
            for item in self.images:
                item.detection, item.error, item.fit_index = None, "", None
            self.calibrations = None
        elif any(new[k] != self.options[k] for k in new):
            self.stale = self.calibrations is not None
        self.options = new

    @property
    def calibration(self):
        """The first camera's calibration (None before a fit)."""
        return self.calibrations[0] if self.calibrations else None

    @property
    def cameras(self) -> list[int]:
        return sorted({i.camera for i in self.images})

    # images ---------------------------------------------------------------------------
    def add(self, path, z: float = 0.0, camera: int = 0) -> TargetImage:
        item = TargetImage(Path(path), _z(z), _camera(camera))
        self.images.append(item)
        self.calibrations = None
        return item

    def remove(self, index: int) -> None:
        del self.images[index]
        self.calibrations = None

    def set_click(self, index: int, what: str, xy) -> None:
        """The user clicked the origin or a point of the +X / +Y axis (None: forget it)."""
        if what not in CLICKS:
            raise ConfigError(f"a click sets one of {', '.join(CLICKS)}; got {what!r}")
        item = self.images[index]
        setattr(item, what, _point(xy, what.replace("_", " ")))
        # the grid indices change with the origin and axes: detect this image again
        item.detection, item.error, item.fit_index = None, "", None
        item.excluded = set()
        self.calibrations = None

    def clear_clicks(self, index: int) -> None:
        for what in CLICKS:
            self.set_click(index, what, None)

    def nearest(self, index: int, xy, radius: float = 12.0) -> int | None:
        """The detected point nearest the pixel ``xy`` within ``radius`` px, or None."""
        det = self.images[index].detection
        if det is None or not len(det):
            return None
        d = np.hypot(*(det.image_xy - np.asarray(xy, float)).T)
        k = int(np.argmin(d))
        return k if d[k] <= radius else None

    def toggle_point(self, index: int, xy, radius: float = 12.0) -> str:
        """Leave out (or take back) the detected point nearest ``xy``; says which."""
        item = self.images[index]
        k = self.nearest(index, xy, radius)
        if k is None:
            return "no detected point there"
        key = item.keys()[k]
        text = f"point i {key[0]}, j {key[1]}" + (" (back level)" if key[2] else "")
        res = self.point_residual(index, k)
        if res is not None:
            text += f", residual {np.hypot(*res):.3f} px"
        if key in item.excluded:
            item.excluded.discard(key)
            text += ": taken back"
        else:
            item.excluded.add(key)
            text += ": left out"
        self.stale = self.calibrations is not None
        return text + ("; press Calibrate to fit again" if self.stale else "")

    # detection --------------------------------------------------------------------------
    def detect_args(self, index: int) -> tuple:
        item = self.images[index]
        return (str(item.path), item.z, dict(self.options), item.origin, item.x_axis,
                item.y_axis, item.name)

    def set_detection(self, index: int, detection, error: str = "") -> None:
        item = self.images[index]
        item.detection, item.error, item.fit_index = detection, error, None
        if detection is not None:  # points left out that are not there any more: forgotten
            item.excluded &= set(item.keys())
        self.calibrations = None

    def detect_all(self, progress=None) -> list[str]:
        """Detect the marks of every image here (tests, the run queue); returns the
        problems (also kept per image)."""
        problems = []
        for k, item in enumerate(self.images):
            try:
                self.set_detection(k, detect_image(*self.detect_args(k)))
            except PairsError as exc:
                self.set_detection(k, None, str(exc))
                problems.append(f"image {k + 1} {item.name}: {exc}")
            if progress is not None:
                progress(k + 1, len(self.images))
        return problems

    # fit ----------------------------------------------------------------------------------
    def fit_args(self) -> tuple[list[list], list[tuple[int, int]]]:
        """``(camera_views, image_sizes)`` for :func:`fit_cameras`; the points left out
        removed.  Poses are the distinct z of the images, in increasing order."""
        detected = [i for i in self.images if i.detection is not None and len(i.detection)]
        if not detected:
            raise ConfigError("no detected target: add target images and press Detect first")
        cams = sorted({i.camera for i in detected})
        missing = [c + 1 for c in self.cameras if c not in cams]
        if missing:
            raise ConfigError(f"camera {missing[0]} has no detected target: detect its images "
                              "(or remove them)")
        zs = sorted({i.z for i in detected})
        views: list[list] = [[None] * len(zs) for _ in cams]
        sizes = []
        for c in cams:
            shape = next(i.detection.image_shape for i in detected if i.camera == c)
            sizes.append((int(shape[1]), int(shape[0])))
        for item in detected:
            row, col = cams.index(item.camera), zs.index(item.z)
            if views[row][col] is not None:
                raise ConfigError(f"camera {item.camera + 1} has two images at z {item.z:g} mm; "
                                  "give each plane's image once")
            keep = item.kept()
            if keep.sum() < 6:
                raise ConfigError(f"{item.name}: only {int(keep.sum())} points left; take some "
                                  "back")
            item.fit_index = np.flatnonzero(keep)
            views[row][col] = _filtered(item.detection, keep)
        self.fit_cameras = cams
        return views, sizes

    def set_fit(self, calibrations) -> None:
        self.calibrations = tuple(calibrations)
        self.stale = False

    def calibrate(self):
        """Fit here (tests, the run queue); returns the first camera's calibration."""
        views, sizes = self.fit_args()
        self.set_fit(fit_cameras(views, sizes, dict(self.options)))
        return self.calibration

    def _cal_view(self, index: int):
        """(calibration, view number) of an image in the last fit, or None."""
        item = self.images[index]
        if not self.calibrations or item.fit_index is None or item.camera not in \
                self.fit_cameras:
            return None
        cal = self.calibrations[self.fit_cameras.index(item.camera)]
        fitted = [i for i in self.images if i.fit_index is not None]
        own = sorted({i.z for i in fitted if i.camera == item.camera})
        every = sorted({i.z for i in fitted})
        # known poses: the camera's own views; estimated: one view per pose of any camera
        zs = own if len(cal.views) == len(own) else every
        if item.z not in zs or zs.index(item.z) >= len(cal.views):
            return None
        return cal, zs.index(item.z)

    def residuals(self, index: int):
        """``(image_xy, residual, inlier)`` of the fitted points of an image (px), or None."""
        cv = self._cal_view(index)
        if cv is None:
            return None
        cal, v = cv
        return cal.views[v].image_xy, cal.residuals[v], cal.inliers[v]

    def point_residual(self, index: int, k: int):
        """The residual (px) of detected point ``k`` of an image in the last fit, or None."""
        item = self.images[index]
        r = self.residuals(index)
        if r is None or item.fit_index is None:
            return None
        rows = np.flatnonzero(item.fit_index == k)
        return None if not rows.size else r[1][rows[0]]

    # reports ------------------------------------------------------------------------------
    def summary(self) -> str:
        from pairs_cl.calvi.report import model_title

        if not self.calibrations:
            return ""
        return "; ".join(f"camera {c + 1} {model_title(cal.model)}: RMS {cal.rms:.4f} px"
                         for c, cal in zip(self.fit_cameras, self.calibrations, strict=True))

    def report(self) -> str:
        """Per camera: the residual table per plane, the parameters, the worst points."""
        from pairs_cl.calvi import residual_table
        from pairs_cl.calvi.report import model_title

        if not self.calibrations:
            return ""
        parts = []
        if self.stale:
            parts.append("(points or options changed since this fit: press Calibrate)\n")
        for c, cal in zip(self.fit_cameras, self.calibrations, strict=True):
            parts.append(f"camera {c + 1}: {model_title(cal.model)}, poses {cal.poses}, "
                         f"RMS {cal.rms:.4f} px")
            parts.append(residual_table(cal))
            worst = []
            for view, res in zip(cal.views, cal.residuals, strict=True):
                if len(res):
                    n = np.hypot(res[:, 0], res[:, 1])
                    for k in np.argsort(n)[::-1][:2]:
                        worst.append((float(n[k]), view.name, view.image_xy[k]))
            worst.sort(key=lambda w: -w[0])
            parts.append("largest residuals: " + ", ".join(
                f"{r:.3f} px at ({xy[0]:.0f}, {xy[1]:.0f}) of {name}"
                for r, name, xy in worst[:3]))
            parts.append("")
        return "\n".join(parts)

    def save(self, path) -> Path:
        from pairs_cl.calvi import save

        if not self.calibrations:
            raise ConfigError("nothing to save: calibrate first")
        from pairs_cl.fileio import atomic_path

        path = Path(path)
        with atomic_path(path) as tmp:
            save(list(self.calibrations), tmp)
        return path

    # the process file ---------------------------------------------------------------------
    def to_options(self, base: Path | None = None) -> dict[str, Any]:
        return {**{k: self.options[k] for k in DEFAULTS},
                "images": [i.to_dict(base) for i in self.images]}

    def load_options(self, options: dict[str, Any], base: Path | None = None) -> None:
        options = dict(options or {})
        images = options.pop("images", [])
        if not isinstance(images, list):
            raise ConfigError("calibration 'images' must be a list")
        self.options = check_options(options)
        self.images = [TargetImage.from_dict(d, base) for d in images]
        self.calibrations, self.stale = None, False


def options_paths(options: dict[str, Any], base: Path, *, relative: bool) -> dict[str, Any]:
    """A calibration process's options with the image paths relative to (or made absolute
    from) the project folder ``base``."""
    if not options or "images" not in options:
        return dict(options or {})
    out = dict(options)
    imgs = []
    for d in options["images"]:
        d = dict(d) if isinstance(d, dict) else d
        if isinstance(d, dict) and isinstance(d.get("path"), str):
            p = Path(d["path"])
            if relative and p.is_absolute():
                try:
                    d["path"] = Path(os.path.relpath(p, base)).as_posix()
                except ValueError:
                    pass
            elif not relative and not p.is_absolute():
                d["path"] = os.path.normpath(base / p)
        imgs.append(d)
    out["images"] = imgs
    return out


class CalViWorker:
    """Runs the detection and the fit in one worker process (spawned on first use), so the
    window's event loop never waits for them; results come back as futures."""

    def __init__(self):
        self._pool = None

    def submit(self, fn, *args):
        import concurrent.futures as cf
        import multiprocessing as mp

        if self._pool is None:
            self._pool = cf.ProcessPoolExecutor(max_workers=1,
                                                mp_context=mp.get_context("spawn"))
        return self._pool.submit(fn, *args)

    def cancel(self) -> None:
        """Stop the running work now: the worker process is ended (a fit cannot be
        interrupted otherwise); its futures fail, and the next submit starts a new one."""
        pool, self._pool = self._pool, None
        if pool is not None:
            for proc in list(getattr(pool, "_processes", {}).values()):
                proc.terminate()
            pool.shutdown(wait=False, cancel_futures=True)

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=False, cancel_futures=True)
            self._pool = None


def run_calibration_job(rq, job, proc) -> None:
    """A calibration process from the queue: each image's detection, then the fit, in the
    queue's CalVi worker process (the queue's worker thread waits for each; the job's
    progress counts the images detected), the model file written."""
    try:
        out = calibration_file(proc)
        session = CalViSession()
        session.load_options(proc.options)
        n = len(session.images)
        if not n:
            raise ConfigError(f"{proc.name}: no target images: add them in the CalVi tab")
        job.pairs_total = n  # images detected (then the fit)
        worker = getattr(rq, "calvi_worker", None)
        if worker is None:
            worker = rq.calvi_worker = CalViWorker()
        problems = []
        for k in range(n):
            try:
                session.set_detection(k, worker.submit(detect_image,
                                                       *session.detect_args(k)).result())
            except PairsError as exc:
                problems.append(f"image {k + 1} {session.images[k].name}: {exc}")
            rq.events.put(("local_progress", job, k + 1))
        if problems:
            raise ConfigError("; ".join(problems))
        views, sizes = session.fit_args()
        session.set_fit(worker.submit(fit_cameras, views, sizes,
                                      dict(session.options)).result())
        out.parent.mkdir(parents=True, exist_ok=True)
        session.save(out)
    except (PairsError, OSError) as exc:
        rq.events.put(("failed", job, str(exc)))
        return
    except Exception as exc:  # a dead worker process
        rq.events.put(("failed", job, f"the calibration worker failed: {exc!r}"))
        return
    rq.events.put(("log", "INFO", f"{proc.name}: {session.summary()}"))
    rq.events.put(("local_done", job, out))
