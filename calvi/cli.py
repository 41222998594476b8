"""``pairs-cl calibrate``: calibrate a camera from target images or a points file.

Wire it into an argparse program with :func:`register`; it sets ``func=run``.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence

import numpy as np

from pairs_cl.errors import PairsError

from ._calibrate import MODELS, calibrate
from ._errors import CalibrationError
from ._views import View
from .detect import _FIDUCIALS

_TARGETS = ("dots", "chessboard")

__all__ = ["register", "run", "read_points"]


def _floats(text: str) -> list[float]:
    try:
        return [float(t) for t in text.split(",") if t.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected comma-separated numbers, got {text!r}"
        ) from None


def register(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Add the ``calibrate`` subcommand to an argparse subparsers object."""
    p = subparsers.add_parser(
        "calibrate",
        help="calibrate a camera from target images or a points file",
        description="Detect a dot-grid or chessboard target in each image (or read points), "
        "fit a camera model, print the residual table and write the model as JSON.",
    )
    p.add_argument("inputs", nargs="+", help="target images (one per view), or one CSV points "
                   "file with columns view,X,Y,Z,u,v (mm, px)")
    p.add_argument("--target", choices=_TARGETS, default="dots",
                   help="kind of target in the images (default dots)")
    p.add_argument("--pitch", type=float, metavar="MM",
                   help="grid spacing of a dot target (mm); needed for "
                   "dot images")
    p.add_argument("--square", type=float, metavar="MM",
                   help="side of a square of a chessboard (mm); needed for --target chessboard")
    p.add_argument("--depth", type=float, metavar="MM",
                   help="two-level dot plate: distance from the front level (the target's z) "
                   "to the back level (z - depth)")
    p.add_argument("--alternate", choices=("rows", "columns", "staggered"), default=None,
                   help="two-level plate: the back level holds every other row (odd Y index), "
                   "column (odd X index), or the centres of the front squares (staggered); "
                   "default: read from the dots' parallax; needs --depth")
    p.add_argument("--fiducial", choices=_FIDUCIALS, default=None,
                   help="origin mark of a dot target (default auto: whichever is found); "
                   "'triangle' also fixes +X (its apex)")
    p.add_argument("--z", type=_floats, default=None, help="z of the target in each image "
                   "(mm), comma-separated; default 0 for all")
    p.add_argument("--model", choices=MODELS, default="pinhole")
    p.add_argument("--order", type=int, default=None, help="polynomial/rational order")
    p.add_argument("--order-z", type=int, default=None, help="order in Z (0: one plane)")
    p.add_argument("--poses", choices=("known", "estimate"), default="known",
                   help="'estimate': the target was moved by hand (pinhole only)")
    p.add_argument("--polarity", choices=("auto", "bright", "dark"), default=None,
                   help="bright dots on a dark plate or the reverse (default auto)")
    p.add_argument("--origin", type=_floats, default=None,
                   help="pixel position u,v of the origin dot or corner (same in every image)")
    p.add_argument("--x-axis", type=_floats, default=None, metavar="U,V",
                   help="pixel position of any dot on the +X axis through the origin")
    p.add_argument("--y-axis", type=_floats, default=None, metavar="U,V",
                   help="pixel position of any dot on the +Y axis through the origin (a "
                   "target seen from behind)")
    p.add_argument("--no-check", action="store_true",
                   help="write the model even when the fit looks implausible (diverged, "
                   "collapsed poses, RMS far above the detection noise)")
    p.add_argument("--outlier-threshold", type=float, default=None,
                   help="remove points with a residual over this many px and refit")
    p.add_argument("-o", "--output", default=None, help="camera model file to write (JSON)")
    p.add_argument("--report", default=None, help="PNG of points and residual vectors")
    p.set_defaults(func=run)
    return p


def read_points(path: str) -> list[View]:
    """Read a CSV points file (header ``view,X,Y,Z,u,v``) into one View per view label."""
    try:
        data = np.genfromtxt(path, delimiter=",", names=True, dtype=None, encoding="utf-8")
    except (OSError, ValueError) as e:
        raise CalibrationError(f"cannot read points file {path!r}: {e}") from None
    need = ("view", "X", "Y", "Z", "u", "v")
    if data.dtype.names is None or any(n not in data.dtype.names for n in need):
        raise CalibrationError(
            f"points file {path!r} needs the header view,X,Y,Z,u,v; got "
            f"{','.join(data.dtype.names or ())}."
        )
    data = np.atleast_1d(data)
    views = []
    try:
        for label in dict.fromkeys(data["view"].tolist()):
            rows = data[data["view"] == label]
            uv = np.column_stack((rows["u"], rows["v"])).astype(float)
            xyz = np.column_stack((rows["X"], rows["Y"], rows["Z"])).astype(float)
            views.append(View(uv, xyz, str(label)))
    except ValueError as e:
        raise CalibrationError(
            f"points file {path!r}: a coordinate is not a number ({e})."
        ) from None
    return views


def _read_image(path: str) -> np.ndarray:
    """The package's reader; the readers' own warnings (imageio, tifffile) are not shown."""
    import warnings

    from pairs_cl.images import read_image

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return read_image(path)


#: API spellings in library messages and the options that say the same on the command line
_CLI_SPELLING = (
    ("origin=(u, v)", "--origin U,V"),
    ("fiducial='none'", "--fiducial none"),
    ("fiducial='auto'", "--fiducial auto"),
    ("alternate='rows', 'columns' or 'staggered' (--alternate)",
     "--alternate rows, columns or staggered"),
    ("check=False", "--no-check"),
    ("poses='known'", "--poses known"),
    ("poses='estimate'", "--poses estimate"),
    ("fix=...", "a points file and the API's fix="),
    ("min_dots=", "min_dots="),
)


def _cli_message(text: str) -> str:
    for api, cli in _CLI_SPELLING:
        text = text.replace(api, cli)
    return text


def _check_options(args: argparse.Namespace, points_file: bool) -> None:
    """Refuse option combinations that would be ignored or contradict each other (one-line
    :class:`CalibrationError` messages)."""
    target = getattr(args, "target", "dots")
    given = {
        "--square": getattr(args, "square", None),
        "--depth": getattr(args, "depth", None),
        "--alternate": getattr(args, "alternate", None),
        "--fiducial": getattr(args, "fiducial", None),
    }
    if points_file:
        extra = [n for n, v in given.items() if v is not None]
        if target != "dots":
            extra.insert(0, "--target")
        if extra:
            raise CalibrationError(
                f"{', '.join(extra)} describe{'s' if len(extra) == 1 else ''} target images; "
                "a points file already holds the points: drop them."
            )
        return
    for name in ("--square", "--depth"):
        v = given[name]
        if v is not None and not (np.isfinite(v) and v > 0):
            raise CalibrationError(f"{name} must be a positive length in mm; got {v:g}.")
    if target == "chessboard":
        dots_only = [n for n in ("--depth", "--alternate", "--fiducial") if given[n] is not None]
        if getattr(args, "polarity", None) is not None:
            dots_only.append("--polarity")
        if dots_only:
            raise CalibrationError(
                f"{', '.join(dots_only)} appl{'ies' if len(dots_only) == 1 else 'y'} to dot "
                "targets only, not to --target chessboard."
            )
        if args.pitch is not None:
            raise CalibrationError(
                "--target chessboard takes --square (side of a square, mm), not --pitch."
            )
        if given["--square"] is None:
            raise CalibrationError(
                "--target chessboard needs --square (side of a square, mm)."
            )
    else:
        if given["--square"] is not None:
            raise CalibrationError(
                "--square is the square size of a chessboard: add --target chessboard (dot "
                "targets take --pitch)."
            )
        if args.pitch is None:
            raise CalibrationError("--pitch is needed to calibrate from images (mm).")
        if given["--alternate"] is not None and given["--depth"] is None:
            raise CalibrationError(
                "--alternate describes a two-level plate: give --depth (mm between the "
                "levels) too."
            )
        if given["--fiducial"] is not None and args.origin is not None:
            raise CalibrationError(
                "--origin replaces the fiducial mark: give --fiducial or --origin, not both."
            )
    for opt in ("origin", "x_axis", "y_axis"):
        v = getattr(args, opt, None)
        if v is not None and len(v) != 2:
            raise CalibrationError(
                f"--{opt.replace('_', '-')} takes two numbers u,v (px); got {len(v)}."
            )


def run(args: argparse.Namespace) -> int:
    """Run ``calibrate``; returns 0 on success, 2 on a user error (message on stderr)."""
    from .detect import detect
    from .io import save
    from .report import plot_residuals, residual_table

    try:
        inputs: Sequence[str] = args.inputs
        images: list[np.ndarray] = []
        size = None
        points_file = len(inputs) == 1 and inputs[0].lower().endswith((".csv", ".txt"))
        _check_options(args, points_file)
        if points_file:
            views = read_points(inputs[0])
        else:
            chessboard = args.target == "chessboard"
            zs = args.z if args.z is not None else [0.0] * len(inputs)
            if len(zs) != len(inputs):
                raise CalibrationError(
                    f"--z has {len(zs)} values for {len(inputs)} images; give one per image."
                )
            views = []
            for path, z in zip(inputs, zs, strict=True):
                if not os.path.exists(path):
                    raise CalibrationError(f"image {path!r} does not exist.")
                img = _read_image(path)

                images.append(img)
                size = (img.shape[1], img.shape[0])
                name = os.path.basename(path)
                try:
                    if chessboard:
                        view = detect(img, pitch=args.square, z=z, origin=args.origin,
                                      x_axis=args.x_axis, y_axis=args.y_axis, name=name,
                                      target="chessboard")
                    else:
                        view = detect(img, pitch=args.pitch, z=z,
                                      polarity=args.polarity or "auto",
                                      fiducial=args.fiducial or "auto", origin=args.origin,
                                      x_axis=args.x_axis, y_axis=args.y_axis,
                                      depth=args.depth, alternate=args.alternate, name=name)
                except CalibrationError as e:
                    text = str(e)
                    raise type(e)(text if text.startswith(name) else f"{name}: {text}") from None
                views.append(view)
        cal = calibrate(views, model=args.model, poses=args.poses, order=args.order,
                        order_z=args.order_z, outlier_threshold=args.outlier_threshold,
                        image_size=size, check=not getattr(args, "no_check", False))
        print(residual_table(cal))
        if args.output:
            save(cal, args.output)
        if args.report:
            plot_residuals(cal, args.report, images=images or None,
                           detections=None if points_file else views)
    except (PairsError, OSError) as e:
        print(f"pairs-cl calibrate: error: {_cli_message(str(e))}", file=sys.stderr)
        return 2
    return 0
