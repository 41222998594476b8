"""The experiment side of the command line: ``piv`` on a sequence, ``export``, ``stats``.

``pairs-cl piv`` takes one pair (``A B -o r.nc``, one netCDF file) or a sequence (two
patterns, one pattern, a folder, a list file, double-frame TIFFs; ``-o run.zarr``, one
Zarr store with a time dimension, resumable). Every output is checked before anything is
computed (:func:`check_output`): an output that is an input is refused, a file that is not
a pairs-cl result is replaced only with ``--force``, a missing or unwritable directory or
an output that is a directory is said in one line, and nothing is left behind.

Only light modules are imported here at import time; numpy, xarray and the engine are
imported inside the commands.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
import tempfile
import time
import uuid
from pathlib import Path

from .errors import ConfigError, InputError

__all__ = ["add_piv_arguments", "add_scaling_arguments", "add_plot_arguments", "PairsBar",
           "add_sequence_arguments", "sequence_of_args",
           "plot_options_from_args", "scaling_spec_from_args", "cmd_piv",
           "register", "check_output", "check_plot_path",
           "PLOT_SUFFIXES", "COMMAND_HELP"]

#: picture formats matplotlib writes without extra packages
PLOT_SUFFIXES = (".png", ".pdf", ".svg", ".jpg", ".jpeg", ".tif", ".tiff", ".eps", ".ps",
                 ".webp")

#: the subcommands of this module, for the top-level listing
COMMAND_HELP = {
    "export": "write a result in another tool's format (Tecplot, PIVlab, PaIRS, VTK, "
              "OpenPIV, CSV, netCDF)",
    "stats": "mean, standard deviation, Reynolds stresses and valid counts of a sequence",
}


# -- output checks --------------------------------------------------------------------
def _same_file(a: Path, b: Path) -> bool:
    try:
        if a.exists() and b.exists():
            return os.path.samefile(a, b)
    except OSError:
        pass
    return a.resolve() == b.resolve()


def _is_our_netcdf(path: Path) -> bool:
    try:
        import h5py

        with h5py.File(path, "r") as f:
            title = f.attrs.get("title", b"")
        title = title.decode() if isinstance(title, bytes) else str(title)
        return title.startswith("pairs-cl")
    except Exception:
        return False


def _writable_directory(directory: Path, what: str) -> None:
    if not directory.exists():
        raise InputError(f"the directory of the {what}, {str(directory)!r}, does not exist; "
                         f"create it first")
    if not directory.is_dir():
        raise InputError(f"the directory of the {what}, {str(directory)!r}, is not a "
                         f"directory")
    probe = directory / f".pairs-cl-probe-{uuid.uuid4().hex[:8]}"
    try:
        fd = os.open(probe, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise InputError(f"cannot write the {what} in {str(directory)!r}: "
                         f"{exc.strerror or exc}") from None


def _is_our_picture(path: Path) -> bool:
    """Whether a picture was made by matplotlib (as pairs-cl's plots are): its name is in
    the first bytes of PNG, PDF, SVG and EPS files."""
    try:
        with open(path, "rb") as f:
            head = f.read(4096)
    except OSError:
        return False
    return b"matplotlib" in head.lower()


def check_output(path, *, inputs=(), force: bool = False, kind: str = "file",
                 what: str = "output") -> Path:
    """Refuse (InputError) an output that would destroy data or fail after the work.

    ``kind`` is ``"file"`` (replaced only if it is a pairs-cl netCDF result, or with
    ``force``), ``"store"`` (a pairs-cl Zarr store is resumed, or replaced with ``force``;
    any other existing path is refused), ``"picture"`` (replaced if matplotlib made it,
    or with ``force``) or ``"export"`` (an existing file is replaced only with ``force``).
    Returns the path."""
    path = Path(path)
    for p in inputs:
        if p is not None and _same_file(path, Path(p)):
            raise InputError(f"{what} {str(path)!r} is one of the inputs; choose another "
                             f"{what} path")
    if kind == "store":
        from .store import is_store

        if path.exists() and not is_store(path):
            if path.is_dir():
                raise InputError(f"{what} {str(path)!r} is a folder that is not a pairs-cl "
                                 f"result store; choose another {what}")
            if not force:
                raise InputError(f"{what} {str(path)!r} exists and is not a pairs-cl result "
                                 f"store; choose another {what}, or --force to replace it")
    else:
        if path.is_dir():
            raise InputError(f"{what} {str(path)!r} is a directory; give a file name")
        ours = ((kind == "file" and _is_our_netcdf(path))
                or (kind == "picture" and _is_our_picture(path)))
        if path.exists() and not force and not ours:
            raise InputError(f"{what} {str(path)!r} exists and is not a pairs-cl result; "
                             f"choose another {what}, or --force to replace it")
    _writable_directory(path.parent if str(path.parent) else Path("."), what)
    return path


def check_plot_path(path, *, inputs=(), force=False, option: str = "--plot") -> Path:
    """:func:`check_output` for a picture, whose suffix must be one matplotlib writes."""
    path = Path(path)
    if path.suffix.lower() not in PLOT_SUFFIXES:
        raise InputError(f"{option} {str(path)!r}: a picture must end in "
                         f"{', '.join(PLOT_SUFFIXES)}")
    return check_output(path, inputs=inputs, force=force, kind="picture", what="plot")


@contextlib.contextmanager
def _plot_staged(ds, path: Path, title: str, options=None):
    """Plot into a hidden temporary file beside ``path`` (with the right suffix, from
    which matplotlib takes the format), then run the block (which writes the result the
    plot shows) and rename the plot into place; a failure of either leaves ``path`` and
    the block's output as they were (a failed plot kept neither the new result nor,
    under --force, the old one)."""
    from .plot import plot_result

    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=path.suffix, dir=path.parent)
    os.close(fd)
    try:
        plot_result(ds, tmp, title=title, options=options)
        yield
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def _plot_atomically(ds, path: Path, title: str, options=None) -> None:
    """Plot into a hidden temporary file beside ``path``, then rename it."""
    with _plot_staged(ds, path, title, options):
        pass


# -- piv ----------------------------------------------------------------------------------
def add_scaling_arguments(p: argparse.ArgumentParser) -> None:
    """The physical-units options (``piv`` and ``submit``); a ``[scaling]`` table of the
    ``--config`` file gives the same, the options given here win key by key."""
    p.add_argument("--scale", metavar="PX_PER_MM[,SY]",
                   help="image scale in px/mm (x,y if they differ): adds x_mm, y_mm, U, V "
                        "(m/s); needs --dt")
    p.add_argument("--dt", type=float, metavar="SECONDS",
                   help="time between frames A and B, s (recorded; with --scale gives m/s)")
    p.add_argument("--origin", metavar="X0,Y0", default=None,
                   help="pixel position of the physical origin (default 0,0)")
    p.add_argument("--y-axis", choices=("up", "down"), default=None,
                   help="direction of the physical Y on the image (default up)")
    p.add_argument("--calibration", metavar="CAMERA.json",
                   help="a calvi camera model (pairs-cl calibrate): maps the grid to the "
                        "target plane, adds X_mm, Y_mm, U, V (m/s); needs --dt")
    p.add_argument("--plane-z", type=float, default=None, metavar="MM",
                   help="Z of the light sheet on the target's axes (default 0)")


def add_plot_arguments(p: argparse.ArgumentParser) -> None:
    """What ``--plot`` draws (:class:`pairs_cl.plot.PlotOptions`)."""
    g = p.add_argument_group("picture (--plot)")
    g.add_argument("--plot-quantity", default=None,
                   choices=("magnitude", "u", "v", "vorticity", "flags"),
                   help="the colour map: |V| (default), u, v, vorticity (> 0 "
                        "counter-clockwise) or each vector's validation state")
    g.add_argument("--plot-limits", metavar="VMIN,VMAX",
                   help="colour limits (default the data's; symmetric for u, v, "
                        "vorticity); a negative VMIN after '=': --plot-limits=-1,1")
    g.add_argument("--plot-reference", type=float, metavar="LENGTH",
                   help="reference arrow in the velocity's units, px or m/s (default a "
                        "round value near the largest arrows; 0: none)")
    g.add_argument("--plot-axes", default=None, choices=("auto", "px", "physical"),
                   help="axes in px, or in mm with m/s (default: physical when scaled)")
    g.add_argument("--plot-arrows", type=int, default=None, metavar="N",
                   help="at most N arrows along each axis (default 32)")


#: the options of :func:`add_plot_arguments` (dest -> PlotOptions field)
_PLOT_OPTIONS = {"plot_quantity": "quantity", "plot_limits": None,
                 "plot_reference": "reference", "plot_axes": "axes",
                 "plot_arrows": "max_arrows"}


def _check_plot_options_need_plot(args) -> None:
    """An InputError for a ``--plot-*`` option given without ``--plot`` (it would draw
    nothing, and a bad value would pass unseen)."""
    if getattr(args, "plot", None):
        return
    given = [d for d in _PLOT_OPTIONS if getattr(args, d, None) is not None]
    if given:
        flag = "--" + given[0].replace("_", "-")
        raise InputError(f"{flag} says what the --plot picture shows; give --plot "
                         f"PICTURE.png too, or leave {flag} out")


def plot_options_from_args(args):
    """The :class:`~pairs_cl.plot.PlotOptions` of :func:`add_plot_arguments`' options
    (those not given: PlotOptions' defaults)."""
    from .plot import PlotOptions

    vmin = vmax = None
    if getattr(args, "plot_limits", None):
        try:
            vmin, vmax = (float(v) for v in args.plot_limits.split(","))
        except ValueError:
            raise ConfigError(f"--plot-limits must be VMIN,VMAX; got "
                              f"{args.plot_limits!r}") from None
    given = {field: getattr(args, dest) for dest, field in _PLOT_OPTIONS.items()
             if field is not None and getattr(args, dest, None) is not None}
    return PlotOptions(vmin=vmin, vmax=vmax, **given)


def add_sequence_arguments(p: argparse.ArgumentParser) -> None:
    """How the inputs pair up and which pairs are taken (``piv`` and ``submit``); read
    them with :func:`sequence_of_args`."""
    p.add_argument("--pairing", default="1-2/3-4", choices=("1-2/3-4", "1-2/2-3"),
                   help="pairs of a single run of frames: 1-2/3-4 (default) or "
                        "time-resolved 1-2/2-3")
    p.add_argument("--first", type=int, default=0, help="first pair (from 0; default 0)")
    p.add_argument("--count", type=int, default=None, help="number of pairs (default all)")
    p.add_argument("--step", type=int, default=1, help="take every STEP-th pair (default 1)")


def sequence_of_args(inputs, args):
    """The checked :class:`~pairs_cl.sequence.Sequence` of ``inputs`` by the options of
    :func:`add_sequence_arguments`."""
    from .sequence import sequence_from_args

    return sequence_from_args(inputs, pairing=args.pairing, first=args.first,
                              count=args.count, step=args.step)


def add_piv_arguments(p: argparse.ArgumentParser) -> None:
    """The sequence, output, scaling and plotting arguments of ``piv``."""
    p.add_argument("inputs", nargs="+", metavar="INPUT",
                   help="frames A and B of one pair; or two patterns for the A and B frames "
                        "(run/*_a.tif run/*_b.tif, run/A%%04d.tif run/B%%04d.tif); or one "
                        "pattern, a folder, a list file (.txt) or double-frame TIFFs "
                        "(paired by --pairing)")
    p.add_argument("-o", "--output", required=True,
                   help="result: NAME.nc for one pair, NAME.zarr for a sequence (resumed "
                        "when it exists)")
    add_sequence_arguments(p)
    add_scaling_arguments(p)
    p.add_argument("--force", action="store_true",
                   help="replace an output that is not a pairs-cl result (or start a store "
                        "again)")
    p.add_argument("--plot", metavar="PNG", help="also write a picture of the (first) result")
    add_plot_arguments(p)
    p.add_argument("--daemon", metavar="CONNECTION",
                   help="run one pair through a running daemon (its connection file)")
    p.add_argument("--dask", metavar="SCHEDULER",
                   help="run a sequence on a Dask cluster: its scheduler address "
                        "(tcp://host:8786), or local:N for N worker processes here")
    p.add_argument("--mask", metavar="IMAGE",
                   help="binary image, non-zero where the frames are not fluid")
    p.add_argument("--background", nargs=2, metavar=("BG_A", "BG_B"),
                   help="background images of frames A and B to subtract "
                        "(see 'pairs-cl background')")


def scaling_spec_from_args(args) -> dict | None:
    """The scaling table chosen by the options of :func:`add_scaling_arguments` and the
    ``[scaling]`` table of the ``--config`` file (the options win key by key; a
    ``--scale`` or ``--calibration`` replaces the file's table), as the map that
    :func:`pairs_cl.units.scaling_from_dict` reads and the daemon's ``scaling`` takes; a
    calibration path is made absolute.  None without a scaling."""
    if args.dt is not None and not args.dt > 0:
        raise ConfigError(f"--dt must be positive seconds; got {args.dt}")
    spec = None
    cfg = getattr(args, "config", None)
    if cfg:
        from .units import scaling_table

        spec = scaling_table(cfg)
    if args.calibration and args.scale is not None:
        raise ConfigError("give --scale or --calibration, not both")
    if args.calibration:
        if args.dt is None and (spec or {}).get("dt") is None:
            raise ConfigError("--calibration needs --dt (the time between frames, s) to "
                              "give m/s")
        spec = {"calibration": str(Path(args.calibration).absolute()),
                "dt": args.dt if args.dt is not None else spec["dt"]}
    elif args.scale is not None:
        if args.dt is None and (spec or {}).get("dt") is None:
            raise ConfigError("--scale needs --dt (the time between frames, s) to give m/s")
        from .units import parse_scale

        spec = {"px_per_mm": list(parse_scale(args.scale)),
                "dt": args.dt if args.dt is not None else spec["dt"]}
    elif spec is None:
        return None
    elif args.dt is not None:
        spec["dt"] = args.dt
    calibrated = "calibration" in spec
    if args.plane_z is not None and calibrated:
        spec["plane_z"] = args.plane_z
    if args.origin is not None and not calibrated:
        try:
            origin = [float(v) for v in args.origin.split(",")]
        except ValueError:
            origin = []
        if len(origin) != 2:
            raise ConfigError(f"--origin must be X0,Y0 in px; got {args.origin!r}")
        spec["origin"] = origin
    if args.y_axis is not None and not calibrated:
        spec["y_axis"] = args.y_axis
    return spec


def _dt(args, scaling):
    return scaling.dt if scaling is not None else args.dt


class PairsBar:
    """A tqdm bar on stderr over the pairs of a run, with the rate and the time left, fed
    with counts (``update(done, failed, total)``): ``pairs-cl piv`` on a sequence and
    ``submit --wait``.  The pairs done at the first count (those a resumed store or job
    already holds) are the bar's ``initial``: the rate and the time left are of this
    run's pairs, not inflated by the ones it skipped."""

    def __init__(self, total: int, desc: str):
        from tqdm import tqdm

        self.bar = tqdm(total=total, unit="pair", file=sys.stderr, dynamic_ncols=True,
                        desc=desc, smoothing=0.1)
        self._first = True

    def update(self, done: int, failed: int = 0, total: int | None = None) -> None:
        if total is not None and total != self.bar.total:
            self.bar.total = total
        if self._first:
            self._first = False
            self.bar.initial = done + failed
        self.bar.n = done + failed
        if failed:
            self.bar.set_postfix_str(f"{failed} failed", refresh=False)
        self.bar.refresh()

    def close(self) -> None:
        self.bar.close()


def _progress_bar(args, total: int):
    if args.quiet or total < 2:
        return None, None
    bar = PairsBar(total, "pairs-cl piv")
    return (lambda done, _total: bar.update(done)), bar


def cmd_piv(args, config_from_args) -> int:
    """``pairs-cl piv``: one pair to .nc, or a sequence to a .zarr store."""
    config = config_from_args(args)
    scaling_spec = scaling_spec_from_args(args)  # the options and the [scaling] table
    if scaling_spec is None:
        scaling = None
    else:
        from .units import scaling_from_dict

        scaling = scaling_from_dict(scaling_spec)  # checked here, before any work
    seq = sequence_of_args(args.inputs, args)
    out = Path(args.output)
    suffix = out.suffix.lower()
    if suffix not in (".nc", ".zarr"):
        raise InputError(f"-o {str(out)!r}: the result is NAME.nc (one pair) or NAME.zarr "
                         f"(a sequence)")
    if suffix == ".nc" and len(seq) > 1:
        raise InputError(f"{len(seq)} pairs go into a Zarr store: give -o NAME.zarr "
                         f"(then 'pairs-cl export' writes netCDF or other formats)")
    inputs = [f.path for f in seq.frames()] + [args.mask, getattr(args, "config", None)]
    inputs += list(args.background or [])
    check_output(out, inputs=inputs, force=args.force,
                 kind="store" if suffix == ".zarr" else "file")
    plot = None
    _check_plot_options_need_plot(args)
    if args.plot:
        plot = check_plot_path(args.plot, inputs=inputs + [out], force=args.force)
        args.plot_options = plot_options_from_args(args)  # a bad option: said before
        if args.plot_options.axes == "physical" and scaling is None:
            raise ConfigError("--plot-axes physical needs a scaling (--scale/--dt, "
                              "--calibration/--dt or the configuration's [scaling])")
    if getattr(args, "dask", None):  # said before any work (and before the progress bar)
        if args.daemon:
            raise InputError("give --daemon (one pair on a daemon) or --dask (a sequence on "
                             "a Dask cluster), not both")
        if suffix == ".nc":
            raise InputError("--dask runs a sequence into a store (-o NAME.zarr); one pair "
                             "into a .nc file runs here: leave --dask out")
        if args.mask or args.background:
            raise InputError("--mask and --background are not sent to Dask workers yet; "
                             "run without --dask")
    if args.daemon:
        if len(seq) > 1 or suffix != ".nc" or seq[0].a.page is not None:
            raise InputError("--daemon takes one pair of image files with a .nc output; "
                             "queue a sequence with 'pairs-cl submit'")
        if args.mask or args.background:
            raise InputError("--mask and --background are not sent to a daemon yet; "
                             "run without --daemon")
        args.scaling_spec = scaling_spec  # the daemon applies it
    mask = backgrounds = None
    if args.mask:
        from .preprocess import load_mask

        mask = load_mask(args.mask)
    if args.background:
        from .images import read_image

        backgrounds = tuple(read_image(p) for p in args.background)
    if suffix == ".nc":
        return _single_pair(args, seq, config, scaling, mask, backgrounds, out, plot)
    return _sequence(args, seq, config, scaling, mask, backgrounds, out, plot)


def _import_in_background(names) -> None:
    """Start importing the modules ``names`` that the pair's host steps and the result
    will need in a thread, so that they load while the main thread waits on the device
    (its OpenCL calls release the GIL).  An import failing there is left to fail, as it
    would have, in the main thread."""
    import importlib
    import threading

    def work():
        for name in names:
            try:
                importlib.import_module(name)
            except Exception:  # noqa: BLE001 - the main thread's import reports it
                return

    threading.Thread(target=work, name="pairs-cl-import", daemon=True).start()


def _single_pair(args, seq, config, scaling, mask, backgrounds, out: Path, plot) -> int:
    """One pair to a netCDF file.  Without a scaling and a plot, xarray is never imported
    (1-1.5 s of a fresh process, with the pandas and dask it imports): the engine's
    :class:`~pairs_cl.result_data.ResultData` writes the file itself."""
    from .batch import provenance_attrs
    from .engine import Engine
    from .fileio import atomic_path
    from .sequence import file_hash, read_frame

    pair = seq[0]
    a, b = read_frame(pair.a), read_frame(pair.b)
    t0 = time.perf_counter()
    if args.daemon:  # the daemon computes it and applies the scaling
        from .daemon.cli import piv_via_daemon

        result = data = piv_via_daemon(args.daemon, a, b, config, scaling=args.scaling_spec)
    else:
        engine = Engine(config, backend=args.backend)
        # the writer's modules load while the pair runs on the device (not earlier: the
        # imports above hold the GIL too)
        _import_in_background(("xarray", "h5netcdf") if scaling is not None or plot is not None
                              else ("h5netcdf",))
        data = engine.process_data(a, b, mask=mask, backgrounds=backgrounds)
        result = data
        if scaling is not None:
            result = scaling.apply(data.to_dataset())
        elif plot is not None:
            result = data.to_dataset()
    if config is not None:  # None: the daemon's own, which its result records
        result.attrs.update({k: v for k, v in provenance_attrs(seq, config, scaling,
                                                               _dt(args, scaling)).items()
                             if k not in result.attrs or k in ("dt_s", "scaling")})
    result.attrs.update({"Conventions": "CF-1.10", "frame_a": pair.a.name,
                         "frame_b": pair.b.name, "hash_a": file_hash(pair.a.path),
                         "hash_b": file_hash(pair.b.path)})
    # the plot first: one that fails leaves no new result behind its error exit, and
    # under --force the old result in place
    staged = (contextlib.nullcontext() if plot is None else _plot_staged(
        result, plot, f"{pair.a.path.name} -> {pair.b.path.name}", args.plot_options))
    with staged, atomic_path(out) as tmp:
        if hasattr(result, "write_netcdf"):  # the engine's ResultData: no xarray needed
            result.write_netcdf(tmp)
        else:
            result.to_netcdf(tmp, engine="h5netcdf")
    if not args.quiet:
        n_rep = int((data["flags"] & 4).astype(bool).sum())
        print(f"{data['u'].size} vectors ({n_rep} replaced) in {time.perf_counter() - t0:.2f} s "
              f"-> {out}")
    return 0


def _sequence(args, seq, config, scaling, mask, backgrounds, out: Path, plot) -> int:
    from .batch import process_sequence
    from .store import remove_store

    if args.force and out.exists():
        remove_store(out)
    show, bar = _progress_bar(args, len(seq))
    try:
        if getattr(args, "dask", None):
            rep = _on_dask(args, seq, config, scaling, out, show)
        else:
            rep = process_sequence(seq, out, config=config, backend=args.backend,
                                   scaling=scaling, dt=_dt(args, scaling), mask=mask,
                                   backgrounds=backgrounds, progress=show)
    finally:
        if bar is not None:
            bar.close()
    if plot is not None:
        from .store import iter_pairs

        first = next(iter_pairs(out))
        name = Path(str(first.frame_a.values)).name
        _plot_atomically(first, plot, f"pair {int(first.pair)}: {name}", args.plot_options)
    if not args.quiet:
        rate = (f", {rep.pairs_per_second:.2f} pairs/s" if rep.written else "")
        print(f"{rep.written} pair(s) written, {rep.skipped} already done, of {rep.total} "
              f"in {rep.seconds:.1f} s{rate} -> {out}")
    return 0


def _on_dask(args, seq, config, scaling, out, show):
    from .errors import PairsError

    with dask_client(args) as client:
        from .distributed import process_sequence_distributed

        try:
            return process_sequence_distributed(seq, out, config=config, client=client,
                                                backend=args.backend, scaling=scaling,
                                                dt=_dt(args, scaling), progress=show)
        except (PairsError, OSError):  # a pair's own error, said as in-process
            raise
        except Exception as exc:  # the cluster's: its environment, a lost scheduler...
            import logging

            logging.getLogger(__name__).debug("the cluster failed", exc_info=True)
            raise InputError(f"the Dask cluster {args.dask!r} failed: "
                             f"{' '.join(str(exc).split())} (its scheduler and workers need "
                             f"pairs-cl, the version of this one; -v shows the "
                             f"traceback)") from None


def _check_address(address: str) -> None:
    """An InputError for a scheduler address distributed cannot parse (its Client, given
    one, fails after setting the process's dask scheduler to distributed, and later
    computations in the process then fail for want of a client)."""
    from distributed.comm import parse_address
    from distributed.comm.addressing import parse_host_port
    from distributed.comm.registry import get_backend

    try:
        scheme, loc = parse_address(address)
        get_backend(scheme)
        if scheme in ("tcp", "tls"):
            parse_host_port(loc)
    except (ValueError, TypeError) as exc:
        raise InputError(f"--dask {address!r} is not a scheduler's address "
                         f"(tcp://HOST:PORT): {exc}") from None


@contextlib.contextmanager
def dask_client(args):
    """The ``distributed.Client`` of ``--dask`` (a scheduler's address, or ``local:N``
    worker processes here, closed after); a missing package or an unreachable scheduler
    is an InputError in one line."""
    try:
        from distributed import Client, LocalCluster
    except ImportError:
        raise InputError("--dask needs the 'distributed' package: pip install "
                         "'pairs-cl[distributed]'") from None
    import logging

    if not getattr(args, "verbose", False):  # distributed logs at INFO by its own config
        logging.getLogger("distributed").setLevel(logging.WARNING)
    address = args.dask
    cluster = None
    if address.startswith("local:"):
        try:
            n = int(address.split(":", 1)[1])
        except ValueError:
            n = 0
        if n < 1:
            raise InputError(f"--dask local:N needs N >= 1 workers; got {address!r}")
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                               host="127.0.0.1", dashboard_address="127.0.0.1:0", silence_logs=40)
        address = cluster
    try:
        if cluster is None:
            _check_address(address)  # before Client: a malformed one leaks its config
        try:
            client = Client(address, timeout=10)
        except (OSError, ValueError, TypeError) as exc:
            raise InputError(f"cannot reach the Dask scheduler {args.dask!r}: {exc}") from None
        with client:
            yield client
    finally:
        if cluster is not None:
            cluster.close()


# -- export and stats -------------------------------------------------------------------
def _cmd_export(args) -> int:
    from .export import FORMATS, _numbered, export, format_for, open_result

    fmt = format_for(args.output, args.format)
    src = Path(args.result)
    ds = open_result(src)
    if args.derived:
        from .derived import add_derived

        ds = add_derived(ds.load())
    many = "t" in ds.dims and ds.sizes["t"] > 1 and fmt in ("pairs", "vtk", "openpiv")
    targets = ([_numbered(Path(args.output), int(p), True) for p in ds["pair"].values]
               if many else [Path(args.output)])
    for t in targets:
        check_output(t, inputs=[src], force=args.force, kind="export")
    written = export(ds, args.output, fmt)
    if not args.quiet:
        extra = f" ({len(written)} files)" if len(written) > 1 else ""
        suffix = Path(written[0]).suffix.lower()  # .vtu or .vtk: the file as written
        shown = suffix if suffix in FORMATS[fmt] else FORMATS[fmt][0]
        print(f"{fmt} ({shown}){extra} -> {written[0]}")
    return 0


#: the store's attributes a statistics file keeps: the method, the package, the units and
#: the frames its pairs came from
_PROVENANCE = ("source", "pairs_cl_version", "config", "dt_s", "scaling", "sequence_source",
               "sequence_pairs")


def _cmd_stats(args) -> int:
    from .fileio import atomic_path
    from .statistics import INVALID_FLAGS, sequence_statistics
    from .store import is_store, iter_pairs, open_store

    if not is_store(args.result):
        raise InputError(f"{args.result!r} is not a pairs-cl result store (.zarr from "
                         f"'pairs-cl piv' on a sequence)")
    out = check_output(args.output, inputs=[args.result], force=args.force, kind="file")
    if out.suffix.lower() != ".nc":
        raise InputError(f"-o {str(out)!r}: statistics are written as NAME.nc")
    physical = {"auto": None, "pixels": False, "physical": True}[args.units]
    st = sequence_statistics(iter_pairs(args.result), physical=physical,
                             invalid_flags=0 if args.all_vectors else INVALID_FLAGS)
    st.attrs["title"] = "pairs-cl statistics of a sequence"
    st.attrs["source_store"] = str(args.result)
    source = open_store(args.result, done_only=False).attrs  # where the pairs came from
    st.attrs.update({k: source[k] for k in _PROVENANCE if k in source})
    with atomic_path(out) as tmp:
        st.to_netcdf(tmp, engine="h5netcdf")
    if not args.quiet:
        print(f"statistics of {st.attrs['fields']} pairs -> {out} (RMS standard error of "
              f"the mean after the last: {float(st.sem_rms[-1]):.3g})")
    return 0


def register(sub) -> None:
    """Add ``export`` and ``stats`` to the subcommands."""
    from .export import FORMATS

    p = sub.add_parser("export", help=COMMAND_HELP["export"],
                       description="Write a result (a .nc file or a .zarr store) in another "
                                   "format; one file per pair for pairs, vtk and openpiv.")
    p.add_argument("result", help="result: NAME.nc or NAME.zarr")
    p.add_argument("--format", choices=tuple(FORMATS),
                   help="output format (default: from the output's suffix)")
    p.add_argument("-o", "--output", required=True, help="output file")
    p.add_argument("--derived", action="store_true",
                   help="add vorticity, divergence, strain, Q and swirling strength")
    p.add_argument("--force", action="store_true", help="replace existing files")
    p.add_argument("-q", "--quiet", action="store_true", help="print nothing but errors")
    p.set_defaults(func=_cmd_export)

    p = sub.add_parser("stats", help=COMMAND_HELP["stats"],
                       description="Statistics over the pairs of a store, one pair in memory "
                                   "at a time; replaced and rejected vectors left out.")
    p.add_argument("result", help="a sequence's store (NAME.zarr)")
    p.add_argument("-o", "--output", required=True, help="statistics file (NAME.nc)")
    p.add_argument("--units", choices=("auto", "pixels", "physical"), default="auto",
                   help="px or m/s (default: m/s when the store is scaled)")
    p.add_argument("--all-vectors", action="store_true",
                   help="keep replaced and rejected vectors in the statistics")
    p.add_argument("--force", action="store_true", help="replace an existing file")
    p.add_argument("-q", "--quiet", action="store_true", help="print nothing but errors")
    p.set_defaults(func=_cmd_stats)
