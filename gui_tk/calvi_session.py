"""The CalVi tab's presenter: target images of one or more cameras at known z (mm), the
detection of their marks, the user's clicks (origin, +X and +Y axis points, points left
out), the fit of a camera model per camera, the residuals, the model file.

No tkinter.  The heavy steps (detection, fit) run in the daemon, as calibration tasks
(``calibrate_request``, docs/protocol.md): :meth:`CalViSession.detect_request` and
:meth:`CalViSession.fit_request` say what to send, :meth:`CalViSession.apply_detections`
and :meth:`CalViSession.apply_fit` take what comes back, so the window works the same
against a local or a remote daemon.  :meth:`CalViSession.detect_all` and
:meth:`CalViSession.calibrate` run the same steps (:mod:`pairs_cl.calvi.workflow`) here,
for tests and scripts; the window never calls them.

A calibration process stores :meth:`CalViSession.to_options` in its ``options``: the
images (paths relative to the project folder), their camera, z and clicks, and the
detection and model options, so the file reruns the same calibration.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pairs_cl.errors import CancelledError, ConfigError, PairsError

__all__ = ["TargetImage", "CalViSession", "CLICKS", "check_options", "detect_image",
           "fit_cameras",
           "run_calibration", "calibration_file", "options_paths", "run_calibration_job",
           "calibrate_on_daemon"]

CLICKS = ("origin", "x_axis", "y_axis")
#: names of pairs_cl.calvi.workflow offered here too, imported on first use: importing
#: pairs_cl.calvi loads scipy.optimize and the detection, which the window's start-up
#: does not need (the CalVi tab is built when first shown)
_WORKFLOW = ("TARGETS", "FIDUCIALS", "ALTERNATES", "POSES", "CYLINDER_KEYS", "DEFAULTS")


def _wf():
    from pairs_cl.calvi import workflow

    return workflow


def __getattr__(name: str):
    if name in _WORKFLOW:
        return getattr(_wf(), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def _point(value, what: str):
    return _wf().check_point(value, what)


def check_options(opts: dict[str, Any]) -> dict[str, Any]:
    """The detection and fit options completed with the defaults
    (:func:`pairs_cl.calvi.workflow.check_options`)."""
    return _wf().check_options(opts)


def fit_cameras(camera_views: list[list], image_sizes: list[tuple[int, int]], opts: dict):
    """One Calibration per camera (:func:`pairs_cl.calvi.workflow.fit_cameras`), here
    (tests and scripts; the window asks the daemon)."""
    return _wf().fit_cameras(camera_views, image_sizes, opts)


def detect_image(path: str, z: float, opts: dict, origin=None, x_axis=None, y_axis=None,
                 name: str = ""):
    """The :class:`pairs_cl.calvi.Detection` of one target image file, here (tests and
    scripts; the window asks the daemon)."""
    from pairs_cl.calvi.workflow import detect_image as detect_array
    from pairs_cl.images import read_image

    return detect_array(read_image(path), z, opts, origin, x_axis, y_axis, name)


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
        return _wf().point_keys(self.detection)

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
        items = []
        for item in self.images:
            item.fit_index = None
            if item.detection is None or not len(item.detection):
                continue
            keep = item.kept()
            item.fit_index = np.flatnonzero(keep)
            items.append((item.camera, item.z, item.name,
                          _wf().filtered(item.detection, keep)))
        try:
            cams, views, sizes = _wf().group_views(items, self.cameras)
        except ConfigError:
            for item in self.images:
                item.fit_index = None
            raise
        self.fit_cameras = cams
        return views, sizes

    # the daemon's calibration tasks ----------------------------------------------------
    def detect_request(self) -> dict[str, Any]:
        """What ``calibrate_request`` needs to detect every image (no fit)."""
        if not self.images:
            raise ConfigError("no target images: Add images... first")
        return {"images": [{"path": os.path.abspath(item.path), "z": item.z,
                            "camera": item.camera, "origin": item.origin,
                            "x_axis": item.x_axis, "y_axis": item.y_axis}
                           for item in self.images],
                "options": dict(self.options), "fit": False}

    def apply_detections(self, entries: list) -> list[str]:
        """Take the detections of :meth:`detect_request` (one Detection or error text per
        image, in order); returns the problems."""
        problems = []
        for k, (item, got) in enumerate(zip(self.images, entries, strict=True)):
            if isinstance(got, str):
                self.set_detection(k, None, got)
                problems.append(f"image {k + 1} {item.name}: {got}")
            else:
                self.set_detection(k, got)
        return problems

    def fit_request(self) -> dict[str, Any]:
        """What ``calibrate_request`` needs to fit the points kept (:meth:`fit_args`)."""
        views, _ = self.fit_args()
        out = []
        for row, cam in zip(views, self.fit_cameras, strict=True):
            for det in row:
                if det is None:
                    continue
                item = next(i for i in self.images if i.camera == cam and i.name == det.name)
                out.append({"camera": cam, "z": item.z, "name": det.name,
                            "image_shape": [int(det.image_shape[0]), int(det.image_shape[1])],
                            "image_xy": det.image_xy, "world_xyz": det.world_xyz})
        return {"views": out, "options": dict(self.options)}

    def apply_fit(self, calibrations) -> None:
        """Take the calibrations of :meth:`fit_request` (one per camera of the fit)."""
        self.set_fit(calibrations)

    def set_fit(self, calibrations) -> None:
        self.calibrations = tuple(calibrations)
        self.stale = False

    def calibrate(self):
        """Fit here (tests, the run queue); returns the first camera's calibration."""
        views, sizes = self.fit_args()
        self.set_fit(_wf().fit_cameras(views, sizes, dict(self.options)))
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
        return {**{k: self.options[k] for k in _wf().DEFAULTS},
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


def calibrate_on_daemon(client, request: dict, *, progress=None, cancelled=None,
                        timeout: float = 3600.0, own=None) -> tuple:
    """Run one calibration task on the daemon (in the caller's thread, never the Tk one):
    ``(detections, calibrations, result)``, ``detections`` one Detection or error text
    per image (None without images), ``calibrations`` the Calibration of every camera
    fitted (None without the fit).  ``progress(task summary)``; ``cancelled()`` true:
    the task is cancelled on the daemon and :class:`~pairs_cl.errors.CancelledError`
    raised.  ``own`` (an :class:`~pairs_cl.gui_tk.owntasks.OwnTasks`) holds the task's id
    while it runs, so that closing the window cancels it."""
    from pairs_cl.daemon.calvi_tasks import unpack_calibrations, unpack_detection
    from pairs_cl.daemon.errors import RemoteError

    try:
        task_id = client.calibrate(request.get("images"), views=request.get("views"),
                                   options=request.get("options"),
                                   fit=request.get("fit", True), save=request.get("save"),
                                   timeout=30.0)
    except RemoteError as exc:
        raise ConfigError(exc.evalue) from None
    if own is not None:
        own.add(task_id)
    ended = False
    try:
        task, result, buffers = _wait_task(client, task_id, progress, cancelled, timeout)
        ended = True
    except CancelledError:
        ended = True  # cancelled on the daemon by _wait_task
        raise
    except Exception:
        # any other failure (a slow reply, a broken one): the task must not run on,
        # unseen, after the tab or the queue has given up on it
        try:
            client.task_cancel(task_id, timeout=5.0)
            ended = True
        except PairsError:
            pass  # left in own: closing the window tries again
        raise
    finally:
        if own is not None and ended:
            own.discard(task_id)
    dets = None
    if "detections" in result:
        dets = [d["error"] if "error" in d else unpack_detection(d, buffers)
                for d in result["detections"]]
    cals = None
    if "calibration" in result:
        cals = unpack_calibrations(result["calibration"], buffers)
    return dets, cals, result


def _wait_task(client, task_id, progress, cancelled, timeout) -> tuple:
    """The polling of :func:`calibrate_on_daemon`: ``(task, result, buffers)`` of a task
    that ended done."""
    import time

    deadline = time.monotonic() + timeout
    shown = None
    while True:
        if cancelled is not None and cancelled():
            try:
                client.task_cancel(task_id, timeout=5.0)
            except PairsError:
                pass
            raise CancelledError("cancelled")
        task, result, buffers = client.task_result(task_id, timeout=30.0)
        if progress is not None and (task["step"], task["done"]) != shown:
            shown = (task["step"], task["done"])
            progress(task)
        if task["state"] != "running":
            break
        if time.monotonic() > deadline:
            client.task_cancel(task_id, timeout=5.0)
            raise ConfigError(f"the calibration took more than {timeout:g} s: cancelled")
        time.sleep(0.1)
    if task["state"] != "done":
        err = task.get("error") or {"evalue": task["state"]}
        raise ConfigError(err["evalue"])
    return task, result, buffers


def run_calibration_job(rq, job, proc) -> None:
    """A calibration process from the queue, on the daemon: each image's detection, the
    fit, the model file written by the daemon (the queue's worker thread waits for the
    task; the job's progress counts the images detected)."""
    try:
        out = calibration_file(proc)
        session = CalViSession()
        session.load_options(proc.options)
        n = len(session.images)
        if not n:
            raise ConfigError(f"{proc.name}: no target images: add them in the CalVi tab")
        job.pairs_total = n  # images detected (then the fit)
        request = session.detect_request()
        for item, spec in zip(session.images, request["images"], strict=True):
            spec["excluded"] = sorted(list(k) for k in item.excluded)
        request["fit"] = True
        request["save"] = str(out)
        try:
            out.parent.mkdir(parents=True, exist_ok=True)  # a local daemon's folder
        except OSError:
            pass  # a remote daemon's folder: it makes it

        def progress(task):
            if task["step"] == "detect":
                rq.events.put(("local_progress", job, task["done"]))

        _, _, result = calibrate_on_daemon(rq.client, request, progress=progress,
                                           cancelled=lambda: job.cancel_requested,
                                           own=getattr(rq, "own_tasks", None))
    except CancelledError:
        rq.events.put(("local_cancelled", job))
        return
    except (PairsError, OSError) as exc:
        rq.events.put(("failed", job, str(exc)))
        return
    except Exception as exc:  # noqa: BLE001 - a broken reply: the job fails, visibly
        rq.events.put(("failed", job, f"internal error: {exc!r}"))
        return
    rq.events.put(("log", "INFO", f"{proc.name}: {result.get('summary', '')}"))
    rq.events.put(("local_done", job, out))
