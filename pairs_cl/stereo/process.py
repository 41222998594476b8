"""The stereoscopic PIV chain: dewarp both cameras' pairs on the common grid of the sheet
plane, run the 2C engine on each camera's dewarped pair unchanged, reconstruct (u, v, w).

>>> from pairs_cl import stereo                                    # doctest: +SKIP
>>> setup = stereo.StereoSetup.from_models(models, image_sizes)    # doctest: +SKIP
>>> ds = stereo.process_pair(setup, [(a1, b1), (a2, b2)], "accurate")  # doctest: +SKIP
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
import xarray as xr

from .. import __version__
from ..config import PIVConfig
from ..errors import InputError
from .dewarp import CameraMap, Dewarper, camera_map, dewarp
from .geometry import CameraModel, PlaneGrid, SheetFrame, common_grid, projection_jacobian
from .reconstruction import reconstruct

__all__ = ["StereoSetup", "process_pair", "StereoProcessor", "dewarp_function"]


@dataclass(frozen=True, eq=False)
class StereoSetup:
    """Cameras, the measurement plane, the common grid and each camera's map onto it."""

    models: tuple[CameraModel, ...]
    image_shapes: tuple[tuple[int, int], ...]      # (height, width) per camera
    frame: SheetFrame
    grid: PlaneGrid
    maps: tuple[CameraMap, ...]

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

    def moved_to(self, frame: SheetFrame) -> StereoSetup:
        """The same cameras and grid extent on another measurement plane."""
        maps = tuple(camera_map(m, self.grid, s, frame=frame)
                     for m, s in zip(self.models, self.image_shapes, strict=True))
        return replace(self, frame=frame, maps=maps)

    def dewarp(self, camera: int, image: np.ndarray) -> np.ndarray:
        return dewarp(image, self.maps[camera])

    def outside(self) -> np.ndarray:
        """Grid nodes some camera does not see."""
        return np.logical_or.reduce([m.outside for m in self.maps])


def dewarp_function(setup: StereoSetup, runtime=None):
    """``f(camera, image) -> dewarped image``: on the OpenCL device of ``runtime``
    (:class:`~pairs_cl.stereo.dewarp.Dewarper`), or with scipy when ``runtime`` is None."""
    if runtime is None:
        return setup.dewarp
    devices = [Dewarper(runtime, m) for m in setup.maps]
    return lambda camera, image: devices[camera](image)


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
                 backend: str = "opencl", runtime=None, engine=None):
        """``engine``: a 2C engine to use (its runtime dewarps too); else one is made of
        ``config`` on ``backend`` (sharing ``runtime`` when given)."""
        from ..engine import Engine
        from ..presets import preset

        if engine is None:
            if isinstance(config, str):
                config = preset(config)
            if backend == "opencl" and runtime is None:
                from ..runtime import Runtime

                runtime = Runtime()
            engine = Engine(config, backend=backend,
                            runtime=runtime if backend == "opencl" else None)
        self.setup = setup
        self.engine = engine
        self.runtime = engine.runtime
        self._dewarp = dewarp_function(setup, self.runtime)

    def process(self, frames: Sequence[tuple[np.ndarray, np.ndarray]], *,
                progress=None, cancel=None) -> xr.Dataset:
        """``frames[camera] = (frame_a, frame_b)`` -> the 3C Dataset. ``progress(done,
        total)`` counts the 2C passes of all cameras; ``cancel`` as in
        :meth:`pairs_cl.Engine.process`."""
        setup = self.setup
        _check_frames(setup, frames)
        outside = setup.outside()
        mask = outside if outside.any() else None
        n = len(frames)
        results = []
        for c, (fa, fb) in enumerate(frames):
            da, db = self._dewarp(c, fa), self._dewarp(c, fb)
            step = None
            if progress is not None:
                def step(done, total, _c=c):
                    progress(_c * total + done, n * total)
            results.append(self.engine.process(da, db, mask=mask, progress=step, cancel=cancel))
        return assemble(setup, results)


def assemble(setup: StereoSetup, results: Sequence[xr.Dataset]) -> xr.Dataset:
    """The 3C Dataset from the cameras' 2C results on the common grid."""
    grid = setup.grid
    first = results[0]
    gx = first.x.values          # grid px
    gy = first.y.values
    py, px = np.meshgrid(gy, gx, indexing="ij")
    pts = grid.points(px, py)
    apparent, jacs = [], []
    flags = np.zeros(py.shape, np.uint8)
    for model, ds in zip(setup.models, results, strict=True):
        apparent.append((grid.spacing * ds.u.values.astype(float),
                         grid.spacing * ds.v.values.astype(float)))
        jacs.append(projection_jacobian(model, pts, frame=setup.frame).reshape(*py.shape, 2, 3))
        flags |= ds.flags.values.astype(np.uint8)
    u, v, w, res = reconstruct(apparent, jacs)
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
            "cameras": len(setup.models),
        },
    )


def process_pair(setup: StereoSetup, frames, config: PIVConfig | str | None = None, *,
                 backend: str = "opencl", runtime=None) -> xr.Dataset:
    """One stereo pair: ``frames[camera] = (frame_a, frame_b)``."""
    return StereoProcessor(setup, config, backend=backend, runtime=runtime).process(frames)
