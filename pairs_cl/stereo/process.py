"""The stereoscopic PIV chain: dewarp both cameras' pairs on the common grid of the sheet
plane, run the 2C engine on each camera's dewarped pair unchanged, reconstruct (u, v, w).

>>> from pairs_cl import stereo                                    # doctest: +SKIP
>>> setup = stereo.StereoSetup.from_models(models, image_sizes)    # doctest: +SKIP
>>> ds = stereo.process_pair(setup, [(a1, b1), (a2, b2)], "accurate")  # doctest: +SKIP
"""

from __future__ import annotations

import json
import math
import numbers
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
import xarray as xr
from scipy import ndimage

from .. import __version__
from ..config import PIVConfig
from ..errors import InputError
from .dewarp import CameraMap, Dewarper, camera_map, dewarp, shifted_map
from .geometry import (
    CameraModel,
    PlaneGrid,
    SheetFrame,
    common_grid,
    inplane_jacobian,
    projection_jacobian,
    sheet_points,
    surface_gradient,
)
from .reconstruction import reconstruct

__all__ = ["StereoSetup", "process_pair", "StereoProcessor", "dewarp_function", "PREDICTORS",
           "add_velocities", "check_dt"]

#: How the second pass's images are dewarped (:class:`StereoProcessor`'s ``predictor``):
#: ``none`` one pass on the plain dewarped images; ``match`` each camera's frames A and B
#: dewarped at the grid moved by -/+ half its difference from the cameras' mean apparent
#: displacement, so every camera's 2C pass measures the same displacement (and makes the
#: same sub-pixel error, which cancels in w); ``warp`` moved by -/+ half the camera's whole
#: apparent displacement (the warping approach: the original images are resampled once
#: through the mapping and the displacement predictor, the 2C pass measures what is left).
PREDICTORS = ("none", "match", "warp")
#: Gaussian smoothing (std, in vectors) of the predicted offsets.
PREDICTOR_SMOOTHING = 2.0


@dataclass(frozen=True, eq=False)
class StereoSetup:
    """Cameras, the measurement plane, the common grid and each camera's map onto it."""

    models: tuple[CameraModel, ...]
    image_shapes: tuple[tuple[int, int], ...]      # (height, width) per camera
    frame: SheetFrame
    grid: PlaneGrid
    maps: tuple[CameraMap, ...]
    #: a smooth surface of the sheet in the frame (six coefficients of
    #: :func:`.geometry.surface_basis`), None for the frame's plane z = 0
    surface: tuple[float, ...] | None = None

    @classmethod
    def from_models(cls, models: Sequence[CameraModel], image_shapes: Sequence[tuple[int, int]],
                    *, frame: SheetFrame | None = None, spacing: float | None = None,
                    region: tuple[float, float, float, float] | None = None) -> StereoSetup:
        """``image_shapes`` are (height, width) of each camera's images."""
        if len(models) < 2:
            raise InputError(f"stereo PIV needs at least two calibrated cameras; got {len(models)}")
        if len(image_shapes) != len(models):
            raise InputError(f"{len(models)} camera models but {len(image_shapes)} image shapes")
        frame = frame or SheetFrame()
        shapes = tuple((int(s[0]), int(s[1])) for s in image_shapes)
        grid = common_grid(models, [(s[1], s[0]) for s in shapes], frame=frame,
                           spacing=spacing, region=region)
        maps = tuple(camera_map(m, grid, s, frame=frame)
                     for m, s in zip(models, shapes, strict=True))
        return cls(tuple(models), shapes, frame, grid, maps)

    def moved_to(self, frame: SheetFrame, surface=None) -> StereoSetup:
        """The same cameras and grid extent on another measurement plane (and on a smooth
        ``surface`` of it, :func:`.geometry.surface_z`, when given)."""
        surface = None if surface is None else tuple(float(c) for c in surface)
        maps = tuple(camera_map(m, self.grid, s, frame=frame, surface=surface)
                     for m, s in zip(self.models, self.image_shapes, strict=True))
        return replace(self, frame=frame, maps=maps, surface=surface)

    def dewarp(self, camera: int, image: np.ndarray, cmap: CameraMap | None = None) -> np.ndarray:
        return dewarp(image, cmap or self.maps[camera])

    def outside(self) -> np.ndarray:
        """Grid nodes some camera does not see."""
        return np.logical_or.reduce([m.outside for m in self.maps])


def dewarp_function(setup: StereoSetup, runtime=None, kind: str = "bspline3"):
    """``f(camera, image[, cmap]) -> dewarped image`` (at the positions of ``cmap``, by
    default the camera's map): on the OpenCL device of ``runtime``
    (:class:`~pairs_cl.stereo.dewarp.Dewarper`, interpolation ``kind``), or with scipy's
    cubic B-spline when ``runtime`` is None."""
    if runtime is None:
        return setup.dewarp
    devices = [Dewarper(runtime, m, kind) for m in setup.maps]
    return lambda camera, image, cmap=None: devices[camera](image, cmap)


def _check_frames(setup: StereoSetup, frames) -> None:
    if len(frames) != len(setup.models):
        raise InputError(f"{len(frames)} cameras' frames for {len(setup.models)} cameras")
    for c, (pair, shape) in enumerate(zip(frames, setup.image_shapes, strict=True)):
        if len(pair) != 2:
            raise InputError(f"camera {c + 1}: a pair is two frames (A, B); got {len(pair)}")
        for name, f in zip("AB", pair, strict=True):
            if np.shape(f) != shape:
                raise InputError(f"camera {c + 1}, frame {name}: shape {np.shape(f)} differs "
                                 f"from the calibrated image shape {shape}")


class StereoProcessor:
    """Processes stereo pairs of one setup with one warm 2C engine."""

    def __init__(self, setup: StereoSetup, config: PIVConfig | str | None = None, *,
                 backend: str = "opencl", runtime=None, engine=None,
                 predictor: str = "none", dewarp_interpolation: str | None = None,
                 w_filter: bool | None = None, dt: float | None = None,
                 warping: bool = False):
        """``engine``: a 2C engine to use (its runtime dewarps too); else one is made of
        ``config`` on ``backend`` (sharing ``runtime`` when given). ``predictor``: one of
        :data:`PREDICTORS` (default ``none``, from the measurements in docs/stereo.md);
        ``dewarp_interpolation``: the image interpolation of the dewarping (an engine kind,
        :data:`pairs_cl.config.INTERPOLATIONS`); default that of the engine's last pass
        (``accurate``: B-spline 7, 3-4 % less error than B-spline 3; docs/stereo.md);
        ``w_filter``: w through the Wiener filter again with its own noise floor
        (:mod:`.wfilter`); default on when the engine's config has a final-field filter
        (``denoise``), as ``accurate`` has; ``dt``: the time between frames A and B (s):
        the result gets the velocities U, V, W (m/s) too (:func:`add_velocities`);
        ``warping``: the engine's deformation samples each camera's original images
        through the mapping at every pass after the first (:mod:`.warping`, the paper's
        warping approach) instead of deforming the dewarped ones (the default, from the
        measurements in docs/stereo.md)."""
        from ..engine import Engine

        if predictor not in PREDICTORS:
            raise InputError(f"stereo predictor must be one of {', '.join(PREDICTORS)}; "
                             f"got {predictor!r}")
        if engine is None:
            if backend == "opencl" and runtime is None:
                from ..runtime import Runtime

                runtime = Runtime()
            engine = Engine(config, backend=backend,
                            runtime=runtime if backend == "opencl" else None)
        if warping:
            from .warping import WarpingEngine

            if backend != "opencl" or engine.runtime is None:
                raise InputError("the stereo warping approach runs on the OpenCL backend")
            engine = WarpingEngine(engine.config, runtime=engine.runtime)
        self.setup = setup
        self.engine = engine
        self.runtime = engine.runtime
        self.predictor = predictor
        if warping and predictor != "none":
            raise InputError("the stereo warping approach takes no stereo predictor; give "
                             "one or the other")
        if warping and not engine.config.preprocess.is_identity:
            # every pass after the first samples the cameras' original frames, which the
            # per-frame steps never saw: they would hold for the first pass only
            raise InputError("the stereo warping approach samples each camera's original "
                             "frames at every pass after the first, so the pre-processing "
                             "(roi, rotate, flip, cap, highpass) would apply to the first "
                             "pass only; leave PreprocessConfig at its defaults, or drop "
                             "warping")
        self.warping = bool(warping)
        self._moved = None          # the warping's moved maps, made at the first pair
        self._samplers: dict = {}   # and its device samplers per (camera, kind)
        if dewarp_interpolation is None:
            d = engine.config.deformation
            dewarp_interpolation = d.final_image_interpolation or d.image_interpolation
        self.dewarp_interpolation = dewarp_interpolation
        self._dewarp = dewarp_function(setup, self.runtime, dewarp_interpolation)
        self._jacobians: dict = {}
        self.w_filter = (engine.config.denoise != "none") if w_filter is None else bool(w_filter)
        self.dt = check_dt(dt)

    def process(self, frames: Sequence[tuple[np.ndarray, np.ndarray]], *,
                progress=None, cancel=None) -> xr.Dataset:
        """``frames[camera] = (frame_a, frame_b)`` -> the 3C Dataset. ``progress(done,
        total)`` counts the 2C passes of all cameras (both stages with a predictor);
        ``cancel`` as in :meth:`pairs_cl.Engine.process`."""
        setup = self.setup
        _check_frames(setup, frames)
        outside = setup.outside()
        mask = outside if outside.any() else None
        n = len(frames)
        stages = 1 if self.predictor == "none" else 2

        def stepper(stage, c):
            if progress is None:
                return None

            def step(done, total):
                progress((stage * n + c) * total + done, stages * n * total)
            return step

        results = []
        for c, (fa, fb) in enumerate(frames):
            if self.warping and self.engine.config.preprocess.stationary != "none":
                # the light that stays is stationary in the camera's pixels: taken from its
                # original frames, which every pass after the first samples (the engine's
                # own step on the dewarped frames then finds none left)
                from ..stationary import remove_stationary

                fa, fb, _ = remove_stationary(np.asarray(fa, np.float32),
                                              np.asarray(fb, np.float32))
            da, db = self._dewarp(c, fa), self._dewarp(c, fb)
            if self.warping:
                self.engine.bind(self._warp(c, fa, fb))
            try:
                results.append(self.engine.process(da, db, mask=mask, progress=stepper(0, c),
                                                   cancel=cancel))
            finally:
                if self.warping:
                    self.engine.bind(None)
        if self.predictor != "none":
            results = self._second_pass(frames, results, stepper, cancel)
        ds = assemble(setup, results, jacobians=self._jacobians)
        from .wfilter import filter_w, propagated_floor

        # w's random error that the cameras' noise floors (measured by their filters) make
        jac, inplane = next(iter(self._jacobians.values()))
        ceiling = propagated_floor(jac, inplane,
                                   [r.attrs.get("denoise_noise_px") for r in results],
                                   setup.grid.spacing)
        if ceiling is not None:
            ds.attrs["w_noise_propagated_mm"] = ceiling
        if self.w_filter:
            w, noise, change = filter_w(ds.w.values, ds.flags.values, ceiling)
            ds["w"] = ds.w.copy(data=w.astype(ds.w.dtype))
            ds.attrs["w_filter_noise_mm"], ds.attrs["w_filter_change_mm"] = noise, change
        ds.attrs["w_filter"] = "wiener" if self.w_filter else "none"
        return ds if self.dt is None else add_velocities(ds, self.dt)

    def _warp(self, camera: int, fa: np.ndarray, fb: np.ndarray):
        """Camera ``camera``'s :data:`.warping.Warp`: its original frames sampled at the
        grid moved by -/+ half a dense predictor (grid px)."""
        from .dewarp import Dewarper

        setup = self.setup
        if self._moved is None:
            from .warping import MovedMaps

            self._moved = [MovedMaps(m, setup.grid, c, setup.frame, setup.surface)
                           for m, c in zip(setup.models, setup.maps, strict=True)]
        moved, cmap = self._moved[camera], setup.maps[camera]
        coefs: dict = {}    # per kind: the device sampler and both frames' coefficients

        def warp(u, v, kind):
            if kind not in coefs:       # each frame prefiltered once per kind
                key = (camera, kind)
                if key not in self._samplers:
                    self._samplers[key] = Dewarper(self.runtime, cmap, kind)
                device = self._samplers[key]
                coefs[kind] = device, device.coefficients(fa), device.coefficients(fb)
            device, coef_a, coef_b = coefs[kind]
            return (device.sample(coef_a, moved(-0.5 * u, -0.5 * v)),
                    device.sample(coef_b, moved(0.5 * u, 0.5 * v)))
        return warp

    def _second_pass(self, frames, first, stepper, cancel):
        """Each camera's frames dewarped again at the grid moved by -/+ half its offset
        (grid px; ``match``: its difference from the cameras' mean apparent displacement,
        ``warp``: its whole apparent displacement), the 2C engine on them, the offset
        added back."""
        setup = self.setup
        grid = setup.grid
        s = grid.spacing
        rows, cols = grid.shape
        disp = [(_filled(ds.u.values), _filled(ds.v.values)) for ds in first]
        if self.predictor == "match":
            mean = [np.mean([d[k] for d in disp], axis=0) for k in range(2)]
            offsets = [(d[0] - mean[0], d[1] - mean[1]) for d in disp]
        else:
            offsets = disp
        vx, vy = first[0].x.values, first[0].y.values
        # a smooth predictor: the 2C pass measures a window's mean of what is left, and the
        # offset added back is the node's, so the offset must vary little over a window
        offsets = [tuple(ndimage.gaussian_filter(o, PREDICTOR_SMOOTHING, mode="nearest")
                         for o in off) for off in offsets]
        yy, xx = np.mgrid[0:rows, 0:cols].astype(float)
        dense = [[_sample_field(vx, vy, o, xx, yy) for o in off] for off in offsets]
        maps = []
        for c, (ox, oy) in enumerate(dense):
            model, cmap = setup.models[c], setup.maps[c]
            maps.append((shifted_map(model, grid, cmap, -0.5 * s * ox, -0.5 * s * oy,
                                     frame=setup.frame, surface=setup.surface),
                         shifted_map(model, grid, cmap, 0.5 * s * ox, 0.5 * s * oy,
                                     frame=setup.frame, surface=setup.surface)))
        outside = np.logical_or.reduce([m.outside for pair in maps for m in pair])
        mask = outside if outside.any() else None
        results = []
        for c, (fa, fb) in enumerate(frames):
            da = self._dewarp(c, fa, maps[c][0])
            db = self._dewarp(c, fb, maps[c][1])
            ds = self.engine.process(da, db, mask=mask, progress=stepper(1, c), cancel=cancel)
            py, px = np.meshgrid(ds.y.values, ds.x.values, indexing="ij")
            for comp, o in zip(("u", "v"), offsets[c], strict=True):
                ds[comp] = ds[comp] + _sample_field(vx, vy, o, px, py).astype(ds[comp].dtype)
            results.append(ds)
        return results


def check_dt(dt: float | None) -> float | None:
    """The time between frames (s), or None; anything else than a positive finite number
    is refused in one line."""
    if dt is None:
        return None
    if isinstance(dt, bool) or not isinstance(dt, numbers.Real) or not (
            math.isfinite(dt) and dt > 0):
        raise InputError(f"the time between frames must be a positive number of seconds; "
                         f"got {dt!r}")
    return float(dt)


def add_velocities(ds: xr.Dataset, dt: float) -> xr.Dataset:
    """``ds`` with the velocities ``U, V, W`` (m/s) of its displacements ``u, v, w`` (mm)
    over the time ``dt`` (s) between frames A and B, and ``time_between_frames_s``."""
    dt = check_dt(dt)
    for k in "uvw":
        ds[k.upper()] = (ds[k] * (1e-3 / dt)).assign_attrs(
            units="m s-1", long_name=f"velocity {k}")
    ds.attrs["time_between_frames_s"] = dt
    return ds


def _filled(values: np.ndarray) -> np.ndarray:
    """``values`` with each NaN replaced by its nearest finite neighbour's value."""
    values = np.asarray(values, float)
    bad = ~np.isfinite(values)
    if not bad.any():
        return values
    if bad.all():
        return np.zeros_like(values)
    idx = ndimage.distance_transform_edt(bad, return_distances=False, return_indices=True)
    return values[tuple(idx)]


def _sample_field(vx: np.ndarray, vy: np.ndarray, values: np.ndarray, x, y) -> np.ndarray:
    """The cubic-spline interpolant of ``values`` (on the regular vector grid ``vy`` x
    ``vx``, grid px) at grid-pixel positions (``x``, ``y``); constant beyond the edges."""
    def coord(v, t):
        return np.zeros_like(t) if len(v) < 2 else (t - v[0]) / (v[1] - v[0])

    cx = np.clip(coord(vx, np.asarray(x, float)), 0, max(len(vx) - 1, 0))
    cy = np.clip(coord(vy, np.asarray(y, float)), 0, max(len(vy) - 1, 0))
    order = 3 if min(values.shape) >= 4 else 1
    return ndimage.map_coordinates(values, [cy, cx], order=order, mode="nearest")


def assemble(setup: StereoSetup, results: Sequence[xr.Dataset], *,
             jacobians: dict | None = None) -> xr.Dataset:
    """The 3C Dataset from the cameras' 2C results on the common grid. ``jacobians``: a
    cache (a dict kept by the caller for one setup) of the mappings' derivatives at the
    vector positions, so that a sequence computes them once."""
    grid = setup.grid
    first = results[0]
    gx = first.x.values          # grid px
    gy = first.y.values
    key = (gx.tobytes(), gy.tobytes())
    jacs = None if jacobians is None else jacobians.get(key)
    if jacs is None:
        py, px = np.meshgrid(gy, gx, indexing="ij")
        pts = sheet_points(grid, setup.surface, px, py)
        jac = [projection_jacobian(m, pts, frame=setup.frame).reshape(*py.shape, 2, 3)
               for m in setup.models]
        grad = (None if setup.surface is None else
                surface_gradient(setup.surface, pts[:, 0], pts[:, 1]).reshape(*py.shape, 2))
        jacs = (jac, [inplane_jacobian(j, grad) for j in jac])
        if jacobians is not None:
            jacobians.clear()            # one grid at a time: a sequence keeps its grid
            jacobians[key] = jacs
    apparent = []
    flags = np.zeros((len(gy), len(gx)), np.uint8)
    for ds in results:
        if not (np.array_equal(ds.x.values, gx) and np.array_equal(ds.y.values, gy)):
            raise ValueError("assemble: the cameras' 2C results are on different grids")
        apparent.append((grid.spacing * ds.u.values.astype(float),
                         grid.spacing * ds.v.values.astype(float)))
        flags |= ds.flags.values.astype(np.uint8)
    u, v, w, res = reconstruct(apparent, jacs[0], jacs[1])
    dims = ("y", "x")

    def var(a, units, long_name):
        return (dims, np.asarray(a, np.float32), {"units": units, "long_name": long_name})

    data = {
        "u": var(u, "mm", "displacement along x (sheet plane)"),
        "v": var(v, "mm", "displacement along y (sheet plane)"),
        "w": var(w, "mm", "displacement along z (normal to the sheet)"),
        "residual": var(res, "px", "reconstruction residual (least-squares, image px)"),
        "flags": (dims, flags, dict(first.flags.attrs)),
    }
    for c, (ax, ay) in enumerate(apparent):
        data[f"u_cam{c + 1}"] = var(ax, "mm", f"camera {c + 1} apparent x displacement")
        data[f"v_cam{c + 1}"] = var(ay, "mm", f"camera {c + 1} apparent y displacement")
    a, b, cc = setup.frame.plane()
    return xr.Dataset(
        data,
        coords={
            "x": ("x", grid.x0 + grid.spacing * gx, {"units": "mm", "long_name": "x (sheet)"}),
            "y": ("y", grid.y0 + grid.spacing * gy, {"units": "mm", "long_name": "y (sheet)"}),
        },
        attrs={
            "title": "pairs-cl stereoscopic PIV result",
            "pairs_cl_version": __version__,
            "config": first.attrs.get("config", ""),
            "grid": json.dumps(grid.to_dict()),
            "sheet_frame": json.dumps(setup.frame.to_dict()),
            "sheet_plane": f"Z = {a:.6g} + {b:.6g} X + {cc:.6g} Y (mm, world)",
            "sheet_surface": ("none" if setup.surface is None else
                              json.dumps({"basis": "1 x y x^2 xy y^2 (sheet frame, mm)",
                                          "coefficients": list(setup.surface)})),
            "cameras": len(setup.models),
        },
    )


def process_pair(setup: StereoSetup, frames, config: PIVConfig | str | None = None, *,
                 backend: str = "opencl", runtime=None, predictor: str = "none") -> xr.Dataset:
    """One stereo pair: ``frames[camera] = (frame_a, frame_b)``."""
    return StereoProcessor(setup, config, backend=backend, runtime=runtime,
                           predictor=predictor).process(frames)
