"""The ``pairs-cl`` command line.

Subcommands: ``piv`` (process a pair of image files), ``demo`` (a synthetic pair with
known truth: process, write, plot, print the error), ``presets`` (list them); other
modules add theirs through a ``register(subparsers)`` function (``calibrate`` from
:mod:`pairs_cl.calvi.cli`, ``daemon``/``submit`` from :mod:`pairs_cl.daemon.cli`).

User mistakes print one line on stderr and exit with status 2, never a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys
import time
import warnings
from pathlib import Path

from .errors import InputError, PairsError

__all__ = ["main"]

#: modules that add their own subcommands (each has ``register(subparsers)``)
_PLUGINS = ("pairs_cl.calvi.cli", "pairs_cl.daemon.cli", "pairs_cl.mtf", "pairs_cl.gui_tk.cli")

log = logging.getLogger("pairs_cl")


def _config_from_args(args):
    from .config import load_config
    from .presets import preset

    if getattr(args, "config", None):
        return load_config(args.config)
    return preset(args.preset)


def _cmd_piv(args) -> int:
    from .images import read_image
    from .result import write_result

    config = _config_from_args(args)
    a = read_image(args.frame_a)
    b = read_image(args.frame_b)
    mask = None
    if args.mask:
        from .preprocess import load_mask

        mask = load_mask(args.mask)
    backgrounds = None
    if args.background:
        backgrounds = tuple(read_image(p) for p in args.background)
    t0 = time.perf_counter()
    if args.daemon and (mask is not None or backgrounds is not None):
        raise InputError("--mask and --background are not sent to a daemon yet; "
                         "run without --daemon")
    if args.daemon:
        from .daemon.cli import piv_via_daemon

        ds = piv_via_daemon(args.daemon, a, b, config)
    else:
        from .engine import Engine

        engine = Engine(config, backend=args.backend)
        ds = engine.process(a, b, mask=mask, backgrounds=backgrounds,
                            progress=_progress_printer(args.quiet))
    write_result(ds, args.output)
    if args.plot:
        from .plot import plot_result

        plot_result(ds, args.plot, title=f"{Path(args.frame_a).name} -> {Path(args.frame_b).name}")
    if not args.quiet:
        n_rep = int((ds.flags.values & 4).astype(bool).sum())
        print(f"{ds.u.size} vectors ({n_rep} replaced) in {time.perf_counter() - t0:.2f} s "
              f"-> {args.output}")
    return 0


def _cmd_background(args) -> int:
    import numpy as np
    import tifffile

    from .preprocess import background

    image, report = background(args.frames, kind=args.kind)
    tifffile.imwrite(args.output, image.astype(np.float32))
    print(f"{report.n_used} of {report.n_frames} frames used "
          f"({len(report.rejected)} rejected as dark or empty) -> {args.output}")
    return 0


def _progress_printer(quiet: bool):
    if quiet:
        return None

    def show(done, total):
        print(f"\rpass {done}/{total}", end="\n" if done == total else "", file=sys.stderr,
              flush=True)

    return show


def _cmd_demo(args) -> int:
    import numpy as np

    from . import synthetic
    from .engine import Engine
    from .plot import plot_result
    from .result import write_result

    out = Path(args.output_dir)
    out.mkdir(parents=True, exist_ok=True)
    config = _config_from_args(args)
    size = args.size
    field = synthetic.LambOseenVortex(centre=(size / 2, size / 2), core_radius=size / 16,
                                      peak=8.0)
    pair = synthetic.make_pair((size, size), field, seed=args.seed)
    engine = Engine(config, backend=args.backend)
    t0 = time.perf_counter()
    ds = engine.process(pair.frame_a, pair.frame_b, progress=_progress_printer(args.quiet))
    elapsed = time.perf_counter() - t0
    yy, xx = np.meshgrid(ds.y.values, ds.x.values, indexing="ij")
    tu, tv = pair.truth(xx, yy)
    err = np.hypot(ds.u.values - tu, ds.v.values - tv)
    half = max(config.passes[-1].window) / 2
    inside = ((xx > half) & (xx < size - 1 - half) & (yy > half) & (yy < size - 1 - half))
    nc = write_result(ds, out / "demo.nc")
    png = plot_result(ds, out / "demo.png", title=f"demo: Lamb-Oseen vortex, preset {args.preset}")
    rms = float(np.sqrt(np.mean(err[inside] ** 2) / 2))
    print(f"demo: {size}x{size} px synthetic pair, Lamb-Oseen vortex (8 px peak), "
          f"preset {args.preset!r}, {engine.device}")
    print(f"  {ds.u.size} vectors in {elapsed:.2f} s")
    print(f"  error against the truth (interior vectors): RMS {rms:.4f} px per component, "
          f"max {float(err[inside].max()):.3f} px")
    print(f"  wrote {nc} and {png}")
    return 0


def _cmd_presets(args) -> int:
    from .presets import preset, preset_names

    for name in preset_names():
        c = preset(name)
        passes = " -> ".join(f"{p.window[0]}/{p.step[0]}" for p in c.passes)
        print(f"{name:10s} {passes:32s} {c.deformation.image_interpolation}, "
              f"{c.correlation.weighting}")
    return 0


def _add_method_args(p: argparse.ArgumentParser, default_preset: str) -> None:
    from .presets import preset_names

    g = p.add_mutually_exclusive_group()
    g.add_argument("--preset", default=default_preset, choices=preset_names(),
                   help=f"named configuration (default {default_preset})")
    g.add_argument("--config", metavar="FILE", help="configuration file (.toml or .json)")
    p.add_argument("--backend", default="opencl", choices=("opencl", "numpy"),
                   help="where the stages run (default opencl)")
    p.add_argument("-q", "--quiet", action="store_true", help="print nothing but errors")


def build_parser() -> argparse.ArgumentParser:
    from . import __version__

    parser = argparse.ArgumentParser(
        prog="pairs-cl",
        description="Particle image velocimetry by iterative image deformation, on OpenCL.",
    )
    parser.add_argument("--version", action="version", version=f"pairs-cl {__version__}")
    parser.add_argument("-v", "--verbose", action="store_true", help="log debug messages")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    p = sub.add_parser("piv", help="process one image pair into a netCDF result")
    p.add_argument("frame_a", help="first exposure (TIFF, PNG, BMP, JPEG)")
    p.add_argument("frame_b", help="second exposure")
    p.add_argument("-o", "--output", required=True, help="result file (.nc)")
    p.add_argument("--plot", metavar="PNG", help="also write a picture of the result")
    p.add_argument("--daemon", metavar="CONNECTION",
                   help="run through a running daemon (its connection file)")
    p.add_argument("--mask", metavar="IMAGE",
                   help="binary image, non-zero where the frames are not fluid")
    p.add_argument("--background", nargs=2, metavar=("BG_A", "BG_B"),
                   help="background images of frames A and B to subtract "
                        "(see 'pairs-cl background')")
    _add_method_args(p, "accurate")
    p.set_defaults(func=_cmd_piv)

    p = sub.add_parser("background", help="historical minimum or mean of a sequence of frames")
    p.add_argument("frames", nargs="+", help="the frames (all A frames, or all B frames)")
    p.add_argument("-o", "--output", required=True, help="background image (.tif, float32)")
    p.add_argument("--kind", choices=("min", "mean"), default="min")
    p.set_defaults(func=_cmd_background)

    p = sub.add_parser("demo", help="process a synthetic pair and print the error")
    p.add_argument("-o", "--output-dir", default="pairs-cl-demo", help="where to write (default "
                   "./pairs-cl-demo)")
    p.add_argument("--size", type=int, default=512, help="image size in px (default 512)")
    p.add_argument("--seed", type=int, default=0)
    _add_method_args(p, "accurate")
    p.set_defaults(func=_cmd_demo)

    p = sub.add_parser("presets", help="list the presets")
    p.set_defaults(func=_cmd_presets)

    for name in _PLUGINS:
        try:
            module = importlib.import_module(name)
        except ImportError as exc:  # optional pieces missing in a partial install
            log.debug("subcommands of %s unavailable: %s", name, exc)
            continue
        register = getattr(module, "register", None)
        if register is not None:
            register(sub)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.WARNING,
                        format="%(levelname)s %(name)s: %(message)s")
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("default")
            return int(args.func(args) or 0)
    except PairsError as exc:
        print(f"pairs-cl {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # unwritable output, full disk...
        where = f" {exc.filename!r}" if getattr(exc, "filename", None) else ""
        print(f"pairs-cl {args.command}: error:{where} {exc.strerror or exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
