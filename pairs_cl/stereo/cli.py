"""``pairs-cl stereo``: calibration files + two cameras' image pairs -> a 3C netCDF result."""

from __future__ import annotations

import argparse
import logging
import math
from pathlib import Path

from ..errors import InputError

__all__ = ["register", "add_stereo_options", "STEREO_OPTIONS"]

log = logging.getLogger(__name__)


#: the options of a stereo computation, as ``pairs-cl stereo`` and ``pairs-cl submit
#: --stereo`` (the daemon's stereo job) both take them: dest -> (flag, add_argument's
#: keywords).  Every default is None or False, so that an option the user gave can be told
#: from one left out (``submit`` sends only those given: an older daemon refuses the keys
#: it does not know); ``disparity_pairs`` is the daemon's alone (``pairs-cl stereo``
#: corrects the disparity on the A frames of every pair).
STEREO_OPTIONS: dict[str, tuple[str, dict]] = {
    "cam1": ("--cam1", dict(nargs="+", metavar="IMAGE",
                            help="camera 1's frames: A B [A B ...] (one pair or a sequence "
                                 "of pairs)")),
    "cam2": ("--cam2", dict(nargs="+", metavar="IMAGE",
                            help="camera 2's frames, the same pairs in the same order")),
    "no_disparity": ("--no-disparity", dict(
        action="store_true",
        help="skip the disparity correction (the sheet is on the target plane)")),
    "surface": ("--surface", dict(
        action="store_true",
        help="disparity correction: fit a smooth (quadratic) sheet surface beside the plane "
             "and dewarp onto it (a curved sheet)")),
    "tolerance": ("--tolerance", dict(
        type=float, metavar="PX",
        help="disparity correction: stop below this residual disparity (default 0.1)")),
    "disparity_pairs": ("--disparity-pairs", dict(
        type=int, metavar="N",
        help="disparity correction: the A frames of the first N pairs (default 20)")),
    "spacing": ("--spacing", dict(
        type=float, metavar="MM",
        help="grid spacing of the dewarped images (default: the cameras' own)")),
    "region": ("--region", dict(
        type=float, nargs=4, metavar=("XMIN", "XMAX", "YMIN", "YMAX"),
        help="region of the measurement plane to process (mm)")),
    "no_w_filter": ("--no-w-filter", dict(
        action="store_true",
        help="leave w as reconstructed (by default, with a final-field filter as accurate "
             "has, w goes through the Wiener filter again with its own noise floor; "
             "docs/stereo.md)")),
    "warping": ("--warping", dict(
        action="store_true",
        help="the paper's warping approach: the 2C passes after the first deform the "
             "original images through the mapping (about 2.5x the time; default: "
             "dewarping, docs/stereo.md)")),
}


def add_stereo_options(p, *, cameras_required: bool, daemon: bool = False) -> None:
    """Add :data:`STEREO_OPTIONS` to ``p`` (a parser or an argument group): ``--cam1`` and
    ``--cam2`` required or not, ``--disparity-pairs`` only with ``daemon``."""
    for dest, (flag, kw) in STEREO_OPTIONS.items():
        if dest == "disparity_pairs" and not daemon:
            continue
        if dest in ("cam1", "cam2"):
            kw = {**kw, "required": cameras_required}
        p.add_argument(flag, dest=dest, **kw)


def register(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "stereo",
        help="stereoscopic PIV: (u, v, w) from two calibrated cameras",
        description="Dewarp each camera's pairs on the common grid of the measurement plane, "
        "correct the disparity (move the plane onto the laser sheet), run the 2C method on "
        "each camera and reconstruct the three components (mm).",
    )
    p.add_argument("calibration", nargs="+",
                   help="CalVi camera file(s) (pairs-cl calibrate -o): one file holding both "
                   "cameras, or one file per camera, in camera order")
    add_stereo_options(p, cameras_required=True)
    p.add_argument("-o", "--output", required=True, help="result file (.nc)")
    p.add_argument("--dt", type=float, metavar="S",
                   help="time between the frames (s): adds velocities in m/s")
    p.add_argument("--dask", metavar="SCHEDULER",
                   help="run the pairs on a Dask cluster (tcp://host:8786, or local:N for N "
                   "worker processes here): the disparity correction runs here, each pair "
                   "of both cameras is a task on a worker's warm stereo processor")
    p.add_argument("--force", action="store_true",
                   help="replace an existing file that is not a pairs-cl result")
    from ..cli import _add_method_args

    _add_method_args(p, "accurate")
    p.set_defaults(func=_cmd_stereo)
    return p


def _pairs(paths: list[str], what: str) -> list[tuple[str, str]]:
    if len(paths) % 2:
        raise InputError(f"{what}: {len(paths)} images given; give frames in pairs A B [A B ...]")
    return [(paths[i], paths[i + 1]) for i in range(0, len(paths), 2)]


def _models(paths: list[str]):
    from .. import calvi

    models = []
    for p in paths:
        if not Path(p).is_file():
            raise InputError(f"calibration file {p!r} does not exist")
        loaded = calvi.load(p)
        models.extend(loaded if isinstance(loaded, tuple) else [loaded])
    if len(models) != 2:
        raise InputError(f"stereo needs two cameras; the calibration file(s) hold {len(models)}")
    return models


def _cmd_stereo(args) -> int:
    import numpy as np
    import xarray as xr

    from ..cli import config_from_args
    from ..cli_experiment import check_output
    from ..fileio import atomic_path
    from ..images import read_image
    from .disparity import correct_disparity
    from .process import StereoProcessor, StereoSetup, add_velocities

    if args.dt is not None and not (math.isfinite(args.dt) and args.dt > 0):  # before any work
        raise InputError(f"--dt must be a positive time in seconds; got {args.dt}")
    pairs1 = _pairs(args.cam1, "--cam1")
    pairs2 = _pairs(args.cam2, "--cam2")
    if len(pairs1) != len(pairs2):
        raise InputError(f"camera 1 has {len(pairs1)} pairs and camera 2 {len(pairs2)}; give "
                         f"the same pairs of both cameras")
    out = Path(args.output)
    inputs = list(args.calibration) + args.cam1 + args.cam2
    check_output(out, inputs=inputs, force=args.force)   # before any work
    models = _models(args.calibration)
    config = config_from_args(args)
    frames = [[(read_image(a), read_image(b)) for a, b in pairs] for pairs in (pairs1, pairs2)]
    shapes = []
    for c, cam in enumerate(frames):
        shape = cam[0][0].shape
        for k, (fa, fb) in enumerate(cam):
            for name, f, path in (("A", fa, (pairs1, pairs2)[c][k][0]),
                                  ("B", fb, (pairs1, pairs2)[c][k][1])):
                if f.shape != shape:
                    raise InputError(f"camera {c + 1}: {path!r} ({name}) is {f.shape}, the first "
                                     f"frame {shape}; a camera's frames must be of one size")
        size = getattr(models[c], "image_size", None)
        if size is not None and tuple(size) != (shape[1], shape[0]):
            raise InputError(f"camera {c + 1}'s images are {shape[1]}x{shape[0]} px but its "
                             f"calibration was made on {size[0]}x{size[1]} px images")
        shapes.append(shape)
    setup = StereoSetup.from_models(models, shapes, spacing=args.spacing,
                                    region=tuple(args.region) if args.region else None)
    say = (lambda *a: None) if args.quiet else print
    say(f"common grid {setup.grid.shape[1]}x{setup.grid.shape[0]} px of "
        f"{setup.grid.spacing:.4f} mm")
    runtime = None
    if args.backend == "opencl":
        from ..runtime import Runtime

        runtime = Runtime()
    disparity = None
    if not args.no_disparity:
        tolerance = {} if args.tolerance is None else {"tolerance": args.tolerance}
        disparity = correct_disparity(setup, [[p[0] for p in cam] for cam in frames],
                                      progress=say, runtime=runtime, surface=args.surface,
                                      **tolerance)
        setup = disparity.setup
        say(disparity.describe())
    w_filter = False if args.no_w_filter else None
    if args.dask:
        results = _on_dask(args, setup, config, w_filter, frames, say)
    else:
        proc = StereoProcessor(setup, config, backend=args.backend, runtime=runtime,
                               w_filter=w_filter, warping=args.warping)
        results = []
        for k in range(len(pairs1)):
            results.append(proc.process([frames[0][k], frames[1][k]]))
            say(f"pair {k + 1}/{len(pairs1)} done")
    ds = results[0] if len(results) == 1 else xr.concat(results, dim="t")
    if args.dt is not None:
        ds = add_velocities(ds, args.dt)
    if disparity is not None:
        ds.attrs["disparity"] = disparity.describe()
        ds.attrs["sheet_thickness_mm"] = disparity.thickness
        ds.attrs["disparity_residual_px"] = disparity.residual
    ds.attrs["sources"] = " ".join(args.cam1 + args.cam2)
    with atomic_path(out) as tmp:
        ds.to_netcdf(tmp, engine="h5netcdf")
    n_valid = int(np.isfinite(ds.w.values).sum())
    say(f"wrote {out} ({n_valid} vectors)")
    return 0


def _on_dask(args, setup, config, w_filter, frames, say):
    """The pairs' results, in order, from the workers of ``--dask`` (each holding one
    stereo processor of ``setup``, shipped once with the plugin; a pair whose worker dies
    runs again elsewhere)."""
    from ..cli_experiment import dask_client

    with dask_client(args) as client:
        from distributed import as_completed

        from ..distributed import StereoWork, process_frames, register_engine, unregister_engine

        name = register_engine(client, config, backend=args.backend,
                               stereo=StereoWork(setup, w_filter=w_filter,
                                                 warping=args.warping))
        futures = [client.submit(process_frames, (*cam1, *cam2), name, pure=False, retries=2)
                   for cam1, cam2 in zip(frames[0], frames[1], strict=True)]
        order = {f.key: k for k, f in enumerate(futures)}
        results: list = [None] * len(futures)
        try:
            for n, fut in enumerate(as_completed(futures), 1):
                results[order[fut.key]] = fut.result()
                say(f"pair {n}/{len(futures)} done")
        except BaseException:
            client.cancel(futures)
            raise
        finally:
            unregister_engine(client, name)
        return results
