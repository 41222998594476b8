"""The ``pairs-cl`` command line.

Subcommands: ``piv`` (process a pair of image files), ``demo`` (a synthetic pair with
known truth: process, write, plot, print the error), ``presets`` (list them); other
modules add theirs through a ``register(subparsers)`` function (``calibrate`` from
:mod:`pairs_cl.calvi.cli`, ``daemon``/``submit`` from :mod:`pairs_cl.daemon.cli`).

User mistakes print one line on stderr and exit with status 2, never a traceback; a
device that cannot do the work (no OpenCL device, a kernel that fails to build, out of
device memory: :class:`~pairs_cl.errors.DeviceError`) prints one line too and exits with
status 1, or 2 when the fix is the user's choice (a ``PAIRS_CL_DEVICE`` matching no
device).
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys
import time
import warnings
from pathlib import Path

from .errors import DeviceError, InputError, PairsError

__all__ = ["main", "add_config_arguments", "config_from_args", "OneLineParser"]

#: subcommand -> the module that registers it with ``register(subparsers)`` (imported only
#: when it is the command)
_PLUGIN_COMMANDS = {
    "calibrate": "pairs_cl.calvi.cli",
    "daemon": "pairs_cl.daemon.cli",
    "submit": "pairs_cl.daemon.cli",
    "mtf": "pairs_cl.mtf",
    "export": "pairs_cl.cli_experiment",
    "stats": "pairs_cl.cli_experiment",
    "stereo": "pairs_cl.stereo.cli",
    "run": "pairs_cl.gui_tk.cli",
    "gui": "pairs_cl.gui_tk.cli",
}

#: the one-line help of every subcommand, for the listing of ``pairs-cl --help``
_HELP = {
    "piv": "process one image pair or a sequence (patterns, folder, list file) into a result",
    "background": "historical minimum or mean of a sequence of frames",
    "demo": "process a synthetic pair and print the error",
    "presets": "list the presets",
    "calibrate": "calibrate a camera from target images or a points file",
    "daemon": "start, query or stop the long-lived daemon",
    "submit": "queue image pairs on a running daemon",
    "mtf": "modulation transfer function of a method (plot and table)",
    "export": "write a result in another tool's format (Tecplot, PIVlab, PaIRS, VTK, OpenPIV, "
              "CSV, netCDF)",
    "stats": "mean, standard deviation, Reynolds stresses and valid counts of a sequence",
    "stereo": "stereoscopic PIV: (u, v, w) from two calibrated cameras",
    "run": "run a project file's processes without a screen",
    "gui": "open the Tk desktop front end",
}

log = logging.getLogger("pairs_cl")


class OneLineParser(argparse.ArgumentParser):
    """An ArgumentParser whose mistakes (a missing option, a bad choice or number) are one
    line on stderr with exit status 2, as every other user mistake: the error and where
    the options are listed, not the whole usage block.  Subcommands' parsers are of this
    class too (``add_subparsers`` makes them of the parent's)."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")

    def parse_args(self, args=None, namespace=None):
        """As argparse's, but an unknown option is the error of the subcommand used
        (``pairs-cl piv ... --bogus``: "see pairs-cl piv --help", whose options those are;
        argparse says it from the top-level parser, whose --help lists none of them)."""
        args, extra = self.parse_known_args(args, namespace)
        if extra:
            self._used(args).error(f"unrecognized arguments: {' '.join(extra)}")
        return args

    def _used(self, args) -> argparse.ArgumentParser:
        """The innermost (sub)parser that ``args`` went through."""
        parser = self
        while True:
            subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
            name = getattr(args, subs[0].dest, None) if subs and subs[0].dest else None
            if name not in (subs[0].choices if subs else {}):
                return parser
            parser = subs[0].choices[name]


def add_config_arguments(p: argparse.ArgumentParser, default_preset: str | None) -> None:
    """The one ``--preset NAME | --config FILE`` choice (the ``piv``, ``demo``, ``mtf`` and
    the daemon's ``submit`` subcommands); read it back with :func:`config_from_args`.
    ``default_preset`` None: neither given means "the receiver's default"."""
    from .presets import preset_names

    g = p.add_mutually_exclusive_group()
    default = "" if default_preset is None else f"; default {default_preset}"
    # no argparse choices: a wrong name is a ConfigError of one line listing the presets
    g.add_argument("--preset", default=default_preset, metavar="NAME",
                   help=f"named configuration ({', '.join(preset_names())}{default})")
    g.add_argument("--config", metavar="FILE", help="configuration file (.toml or .json)")


def config_from_args(args):
    """The PIVConfig chosen by :func:`add_config_arguments`' options (None when neither
    was given and there is no default)."""
    from .config import parse_config

    if getattr(args, "config", None):
        return parse_config(Path(args.config))
    if getattr(args, "preset", None) is None:
        return None
    return parse_config(args.preset)


def _cmd_background(args) -> int:
    import numpy as np
    import tifffile

    from .cli_experiment import check_output
    from .fileio import atomic_path
    from .preprocess import background

    out = check_output(args.output, inputs=args.frames, force=args.force, kind="export")
    if out.suffix.lower() not in (".tif", ".tiff"):
        raise InputError(f"-o {str(out)!r}: the background is written as a .tif (float32)")
    image, report = background(args.frames, kind=args.kind)
    with atomic_path(out) as tmp:
        with open(tmp, "wb") as fh:
            tifffile.imwrite(fh, image.astype(np.float32))
    if getattr(args, "quiet", False):
        return 0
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

    config = config_from_args(args)
    size = args.size
    smallest = 2 * max(max(p.window) for p in config.passes)
    if size < smallest:
        raise InputError(f"--size must be at least {smallest} px (twice the largest window "
                         f"of preset/config); got {size}")
    out = Path(args.output_dir)
    if out.exists() and not out.is_dir():
        raise InputError(f"-o {str(out)!r} is a file; give a directory for the demo's files")
    out.mkdir(parents=True, exist_ok=True)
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
    method = f"config {args.config}" if args.config else f"preset {args.preset}"
    png = plot_result(ds, out / "demo.png", title=f"demo: Lamb-Oseen vortex, {method}")
    rms = float(np.sqrt(np.mean(err[inside] ** 2) / 2))
    if args.quiet:
        return 0
    print(f"demo: {size}x{size} px synthetic pair, Lamb-Oseen vortex (8 px peak), "
          f"{method}, {engine.device}")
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
    add_config_arguments(p, default_preset)
    p.add_argument("--backend", default="opencl", choices=("opencl", "numpy"),
                   help="where the stages run (default opencl)")
    p.add_argument("-q", "--quiet", action="store_true", help="print nothing but errors")


def _cmd_piv_experiment(args) -> int:
    from .cli_experiment import cmd_piv

    return cmd_piv(args, config_from_args)


def build_parser(command: str | None = "*") -> argparse.ArgumentParser:
    """The parser; only ``command``'s subparser is built in full (``"*"``: all of them),
    the others are listed with their help line, so that ``--help`` imports nothing heavy."""
    from . import __version__

    def wanted(name: str) -> bool:
        return command == "*" or command == name

    parser = OneLineParser(
        prog="pairs-cl",
        description="Particle image velocimetry by iterative image deformation, on OpenCL.",
    )
    parser.add_argument("--version", action="version", version=f"pairs-cl {__version__}")
    parser.add_argument("-v", "--verbose", action="store_true", help="log debug messages")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    for name in ("piv", "background", "demo", "presets"):
        if not wanted(name):  # listed only
            sub.add_parser(name, help=_HELP[name], add_help=False)

    if wanted("piv"):
        from .cli_experiment import add_piv_arguments

        p = sub.add_parser("piv", help=_HELP["piv"])
        add_piv_arguments(p)
        _add_method_args(p, "accurate")
        p.set_defaults(func=_cmd_piv_experiment)

    if wanted("background"):
        p = sub.add_parser("background", help=_HELP["background"])
        p.add_argument("frames", nargs="+", help="the frames (all A frames, or all B frames)")
        p.add_argument("-o", "--output", required=True,
                       help="background image (.tif, float32)")
        p.add_argument("--kind", choices=("min", "mean"), default="min")
        p.add_argument("--force", action="store_true", help="replace an existing file")
        p.add_argument("-q", "--quiet", action="store_true", help="print nothing but errors")
        p.set_defaults(func=_cmd_background)

    if wanted("demo"):
        p = sub.add_parser("demo", help=_HELP["demo"])
        p.add_argument("-o", "--output-dir", default="pairs-cl-demo",
                       help="where to write (default ./pairs-cl-demo)")
        p.add_argument("--size", type=int, default=512, help="image size in px (default 512)")
        p.add_argument("--seed", type=int, default=0)
        _add_method_args(p, "accurate")
        p.set_defaults(func=_cmd_demo)

    if wanted("presets"):
        p = sub.add_parser("presets", help=_HELP["presets"])
        p.set_defaults(func=_cmd_presets)

    plugins = {}
    for name, module in _PLUGIN_COMMANDS.items():
        plugins.setdefault(module, []).append(name)
    for module_name, names in plugins.items():
        if not any(wanted(n) for n in names):  # listed, not built: no import for --help
            for n in names:
                sub.add_parser(n, help=_HELP[n], add_help=False)
            continue
        try:
            module = importlib.import_module(module_name)
        except ImportError as exc:  # optional pieces missing in a partial install
            log.debug("subcommands of %s unavailable: %s", module_name, exc)
            continue
        register = getattr(module, "register", None)
        if register is not None:
            register(sub)
    return parser


def _command_of(argv) -> str | None:
    """The subcommand named in ``argv`` (the first word not an option), or None."""
    for word in argv:
        if word == "--":
            return None
        if not word.startswith("-"):
            return word
    return None


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser(_command_of(argv))
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.WARNING,
                        format="%(levelname)s %(name)s: %(message)s")
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("default")
            warnings.showwarning = _warning_line(args.command)
            return int(args.func(args) or 0)
    except DeviceError as exc:
        # one line; 2 when the fix is the user's choice (a bad PAIRS_CL_DEVICE), else 1
        log.debug("device error", exc_info=True)
        if getattr(exc, "log", None):
            log.debug("build log:\n%s", exc.log)
        print(f"pairs-cl {args.command}: error: {_one_line(exc)}", file=sys.stderr)
        return 2 if getattr(exc, "user_choice", False) else 1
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


def _warning_line(command):
    """A ``warnings.showwarning`` that prints one line per warning (no source line)."""
    def show(message, category, filename, lineno, file=None, line=None):
        print(f"pairs-cl {command}: warning: {_one_line(message)}", file=file or sys.stderr)
    return show


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split())


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
