"""Stereo jobs: each pair is four images (camera 1 A, B, camera 2 A, B), the cameras'
calibration a CalVi file (or one per camera), the result a 3C netCDF per pair (mm, and
the velocities in m/s with the spec's ``dt``; ``docs/protocol.md``, submit_request's
``stereo``).

At the job's start the measurement plane is found once by the disparity correction
(ensemble over the A frames of the first ``disparity_pairs`` pairs) and kept in the job's
state, so a resumed job processes its remaining pairs on the same plane.
"""

from __future__ import annotations

import logging
import math
import os
from collections.abc import Mapping
from typing import Any

from .errors import ContentError, PathError
from .paths import check_inside, fd_path, open_file, read_image_at, said_of
from .protocol import short_repr

__all__ = ["check_stereo_spec", "stereo_request", "StereoPairs", "STEREO_DEFAULTS"]

log = logging.getLogger("pairs_cl.daemon.stereo")

STEREO_DEFAULTS = {"disparity": True, "tolerance": 0.1, "disparity_pairs": 20, "surface": False,
                   "warping": False}
#: keys without a default: absent means the processor's own choice (``w_filter``: as the
#: configuration's final filter; ``spacing``, ``region``: the cameras' own grid)
_OPTIONAL = {"dt", "w_filter", "spacing", "region"}
_KEYS = {"calibration", *_OPTIONAL, *STEREO_DEFAULTS}


def stereo_request(calibration, **options) -> dict:
    """A submit_request's ``stereo`` map: ``calibration`` and those of ``options`` (the keys
    of the map) that ask for something, neither None nor the daemon's default
    (:data:`STEREO_DEFAULTS`).  A job that asks nothing new is then one an older daemon
    takes: it refuses the keys it does not know (``surface`` came in protocol 1.3,
    ``w_filter``, ``warping``, ``spacing`` and ``region`` in 1.6)."""
    unknown = set(options) - _KEYS
    if unknown:
        raise TypeError(f"stereo_request: no option(s) {', '.join(sorted(unknown))}")
    return {"calibration": calibration,
            **{k: v for k, v in options.items()
               if v is not None and not (k in STEREO_DEFAULTS and v == STEREO_DEFAULTS[k])}}


def _load_models(paths: list[str], roots) -> list:
    """The camera models of the calibration file(s), each opened where it is checked."""
    from pairs_cl import calvi

    models: list = []
    for k, p in enumerate(paths):
        where = check_inside(p, roots, what=f"stereo.calibration[{k}]") if roots else p
        fd = open_file(where, what=f"stereo.calibration[{k}]")
        try:
            loaded = calvi.load(fd_path(fd))
        except ValueError as exc:  # CalibrationError (a binary file too)
            raise ContentError(f"stereo.calibration[{k}] {short_repr(p)}: "
                               f"{said_of(str(exc), fd, p)}") from None
        finally:
            os.close(fd)
        models.extend(loaded if isinstance(loaded, tuple) else [loaded])
    if len(models) != 2:
        raise ContentError(f"stereo.calibration holds {len(models)} camera(s); a stereo job "
                           f"needs two")
    return models


def check_stereo_spec(spec: Any, check_path, roots=None) -> dict:
    """The ``stereo`` map of a submit_request, validated and completed with the defaults;
    ``check_path(path, what=...)`` is the daemon's path rule for readable files."""
    if not isinstance(spec, Mapping):
        raise ContentError(f"stereo must be a map; got {short_repr(spec)}")
    unknown = set(spec) - _KEYS
    if unknown:
        raise ContentError(f"stereo has unknown key(s) {', '.join(sorted(map(str, unknown)))}; "
                           f"known are {', '.join(sorted(_KEYS))}")
    cal = spec.get("calibration")
    if isinstance(cal, str):
        cal = [cal]
    if not isinstance(cal, list) or not 1 <= len(cal) <= 2:
        raise ContentError("stereo.calibration must be the path of a CalVi file holding both "
                           "cameras, or a list of two files, one per camera")
    # the keys given over the defaults; an optional key left out is the processor's choice
    out = {**STEREO_DEFAULTS, **{k: v for k, v in spec.items() if k != "calibration"}}
    out["calibration"] = [check_path(p, what=f"stereo.calibration[{k}]")
                          for k, p in enumerate(cal)]
    for key in ("disparity", "surface", "warping", "w_filter"):
        if key in out and not isinstance(out[key], bool):
            raise ContentError(f"stereo.{key} must be true or false; got "
                               f"{short_repr(out[key])}")
    out["tolerance"] = _positive(out["tolerance"], "tolerance", "px")
    n = out["disparity_pairs"]
    if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= 200:
        raise ContentError(f"stereo.disparity_pairs must be an integer 1..200; got "
                           f"{short_repr(n)}")
    # dt: the time between frames (velocities in m/s beside the displacements); spacing:
    # the common grid's on the measurement plane
    for key, unit in (("dt", "seconds"), ("spacing", "mm")):
        if key in out:
            out[key] = _positive(out[key], key, unit)
    if "region" in out:  # the part of the measurement plane processed
        out["region"] = _check_region(out["region"])
    models = _load_models(out["calibration"], roots)  # not a calibration: said now
    _check_grid(models, out)
    return out


#: the most nodes a job's common grid may have, in units of its larger camera's pixels:
#: a finer grid only oversamples the images (and its maps take ~400 B a node)
MAX_GRID_PER_PIXEL = 4.0


def _check_grid(models, spec: dict) -> None:
    """The common grid of ``spec``'s ``spacing`` and ``region``, checked at submit where the
    calibration says its cameras' image size: a region outside the common view, or a
    grid far finer than the cameras' pixels, is a ContentError now rather than a failed
    job (or an exhausted daemon) later."""
    if "spacing" not in spec and "region" not in spec:
        return
    sizes = [getattr(m, "image_size", None) for m in models]
    if any(size is None for size in sizes):
        return  # checked against the images when the job starts
    from pairs_cl.errors import InputError
    from pairs_cl.stereo.geometry import common_grid, own_spacing

    region = spec.get("region")
    try:
        grid = common_grid(models, [tuple(size) for size in sizes], spacing=spec.get("spacing"),
                           region=None if region is None else tuple(region))
    except InputError as exc:
        raise ContentError(f"stereo: {exc}") from None
    nodes = grid.shape[0] * grid.shape[1]
    pixels = max(int(w) * int(h) for w, h in sizes)
    if nodes > MAX_GRID_PER_PIXEL * pixels:
        # the cameras' own spacing at the grid's centre (within half a node of its region's)
        own = own_spacing(models, (grid.x0 + 0.5 * grid.spacing * (grid.shape[1] - 1),
                                   grid.y0 + 0.5 * grid.spacing * (grid.shape[0] - 1)))
        raise ContentError(f"stereo.spacing {spec.get('spacing', 'default')} mm makes a "
                           f"common grid of {grid.shape[1]}x{grid.shape[0]} nodes, over "
                           f"{MAX_GRID_PER_PIXEL:g}x the cameras' {pixels} px; give a "
                           f"coarser spacing (the cameras' own is about {own:.4g} mm)")


def _positive(value: Any, key: str, unit: str) -> float:
    """``stereo.<key>`` as a positive finite float, else a ContentError naming it."""
    if isinstance(value, bool) or not isinstance(value, int | float) or not (
            math.isfinite(value) and value > 0):
        raise ContentError(f"stereo.{key} must be a positive number of {unit}; got "
                           f"{short_repr(value)}")
    return float(value)


def _check_region(region: Any) -> list[float]:
    ok = (isinstance(region, list | tuple) and len(region) == 4
          and all(not isinstance(v, bool) and isinstance(v, int | float) and math.isfinite(v)
                  for v in region))
    if not ok or not (region[0] < region[1] and region[2] < region[3]):
        raise ContentError(f"stereo.region must be [xmin, xmax, ymin, ymax] in mm with xmin < "
                           f"xmax and ymin < ymax; got {short_repr(region)}")
    return [float(v) for v in region]


class StereoPairs:
    """The processor of a stereo job's pairs, made once per run of the job: ``(i,
    progress, cancel) -> Dataset``. Finds (or reads back) the measurement plane first, on
    ``engine``'s device; the stereo processor itself is made at the first pair (a job sent
    to a Dask cluster makes its processors on the workers, from :attr:`setup`)."""

    def __init__(self, job, jobs, engine):
        from pairs_cl.stereo import StereoSetup, correct_disparity
        from pairs_cl.stereo.geometry import SheetFrame

        self.job, self.roots, self.engine = job, jobs.roots, engine
        spec = job.stereo
        models = _load_models(spec["calibration"], self.roots)
        first = self.images(0)
        shapes = [first[0].shape, first[2].shape]
        for c, model in enumerate(models):
            size = getattr(model, "image_size", None)
            h, w = shapes[c]
            if size is not None and tuple(size) != (w, h):
                raise PathError(f"camera {c + 1}'s images are {w}x{h} px but its calibration "
                                f"was made on {size[0]}x{size[1]} px images")
        region = spec.get("region")
        setup = StereoSetup.from_models(models, shapes, spacing=spec.get("spacing"),
                                        region=None if region is None else tuple(region))
        self.disparity = spec.get("disparity_log", "")
        if "sheet" in spec:
            sheet = spec["sheet"]
            setup = setup.moved_to(SheetFrame(sheet["rotation"], sheet["origin"]),
                                   surface=spec.get("sheet_surface"))
        elif spec["disparity"]:
            n = min(spec["disparity_pairs"], job.pairs_total)
            frames: list[list] = [[], []]
            for i in range(n):
                imgs = first if i == 0 else self.images(i)
                frames[0].append(imgs[0])
                frames[1].append(imgs[2])
            corr = correct_disparity(setup, frames, tolerance=spec["tolerance"],
                                     runtime=engine.runtime,
                                     surface=spec.get("surface", False))
            setup = corr.setup
            self.disparity = corr.describe()
            log.info("job %s: %s", job.job_id, self.disparity)
            surf = None if setup.surface is None else list(setup.surface)
            jobs.update(job, stereo={**spec, "sheet": setup.frame.to_dict(),
                                     "sheet_surface": surf,
                                     "disparity_log": self.disparity,
                                     "thickness_mm": corr.thickness})
        #: the setup on the measurement plane (the one the disparity correction found)
        self.setup = setup
        #: the time between frames (s) the results' velocities are of, or None
        self.dt = spec.get("dt")
        #: the processor's options: w through its own filter (None: as the configuration's
        #: final filter), the warping approach
        self.w_filter = spec.get("w_filter")
        self.warping = bool(spec.get("warping", False))
        self.processor = None

    def images(self, i: int):
        """Pair ``i``'s four images (camera 1 A, B, camera 2 A, B), read by the daemon's
        path rules."""
        paths = self.job.pairs[i]
        return [read_image_at(p, self.roots, what=f"pair {i} image {k}")
                for k, p in enumerate(paths)]

    def finish(self, i: int, ds):
        """Pair ``i``'s result with the job's attributes (the disparity, the sources)."""
        if self.disparity:
            ds.attrs["disparity"] = self.disparity
        ds.attrs["sources"] = " ".join(self.job.pairs[i])
        return ds

    def __call__(self, i: int, progress=None, cancel=None):
        if self.processor is None:
            from pairs_cl.stereo.process import StereoProcessor

            self.processor = StereoProcessor(self.setup, engine=self.engine, dt=self.dt,
                                             w_filter=self.w_filter, warping=self.warping)
        a1, b1, a2, b2 = self.images(i)
        ds = self.processor.process([(a1, b1), (a2, b2)], progress=progress, cancel=cancel)
        return self.finish(i, ds)
