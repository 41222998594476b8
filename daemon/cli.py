"""Command line of the daemon: ``pairs-cl daemon start|status|stop`` and ``pairs-cl submit``.

:func:`register` adds the subcommands to ``pairs-cl``'s parser; each sets ``func``, a
callable ``func(args) -> exit status``.  User mistakes print one line on stderr and return 2.
:func:`piv_via_daemon` is what ``pairs-cl piv --daemon CONNECTION`` calls.
"""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from pairs_cl.cli import add_config_arguments, config_from_args
from pairs_cl.cli_experiment import (
    PairsBar,
    add_scaling_arguments,
    add_sequence_arguments,
    scaling_spec_from_args,
    sequence_of_args,
)
from pairs_cl.errors import PairsError

from .__main__ import KEY_ENV, add_server_args, preview_config_from
from .connection import default_connection_file, default_state_dir, read_connection_file
from .errors import DaemonError, DaemonTimeoutError, PathError, RemoteError

__all__ = ["register", "piv_via_daemon"]


def _fail(prog: str, exc: BaseException) -> int:
    print(f"pairs-cl {prog}: error: {exc}", file=sys.stderr)
    return 2


def _guarded(prog: str, fn):
    def run(args) -> int:
        try:
            return fn(args)
        except (PairsError, OSError) as exc:
            return _fail(prog, exc)

    return run


def register(subparsers) -> None:
    """Add ``daemon`` and ``submit`` to ``pairs-cl``'s subcommands."""
    d = subparsers.add_parser("daemon", help="start, query or stop the long-lived daemon",
                              description="The daemon keeps the OpenCL engine warm for batch "
                                          "jobs and a live preview (docs/protocol.md).")
    dsub = d.add_subparsers(dest="action", metavar="{start,status,stop}")
    d.set_defaults(func=lambda args: (d.print_help(), 2)[1])

    p = dsub.add_parser("start", help="start a daemon in the background")
    add_server_args(p)
    p.add_argument("--key", default=None,
                   help="shared key for the HMAC signatures (default: a random one, written "
                        "to the connection file); '' turns signing off (loopback only)")
    p.add_argument("--wait-timeout", type=float, default=60.0, metavar="S",
                   help="how long to wait for the daemon to answer (default 60 s)")
    p.set_defaults(func=_guarded("daemon start", _cmd_start))

    p = dsub.add_parser("status", help="is a daemon running; its jobs")
    p.add_argument("--connection", metavar="FILE", default=None,
                   help=f"its connection file (default {default_connection_file()})")
    p.set_defaults(func=_guarded("daemon status", _cmd_status))

    p = dsub.add_parser("stop", help="stop the daemon (a running job is interrupted, to be "
                                     "resumed at the next start)")
    p.add_argument("--connection", metavar="FILE", default=None,
                   help=f"its connection file (default {default_connection_file()})")
    p.add_argument("--wait-timeout", type=float, default=30.0, metavar="S")
    p.set_defaults(func=_guarded("daemon stop", _cmd_stop))

    s = subparsers.add_parser("submit", help="queue image pairs on a running daemon",
                              description="Queue a batch job of a sequence, given as "
                                          "pairs-cl piv takes it: frames A and B of each pair "
                                          "in turn (a0 b0 a1 b1 ...), two patterns for the A "
                                          "and B frames, one pattern, a folder or a list file "
                                          "(paired by --pairing); a stereo job takes --stereo "
                                          "CALIBRATION and each camera's frames with --cam1 "
                                          "and --cam2 instead.")
    s.add_argument("images", nargs="*", metavar="INPUT")
    add_sequence_arguments(s)
    add_config_arguments(s, None)  # neither: the daemon's configuration
    s.add_argument("--daemon", metavar="CONNECTION", default=None,
                   help=f"the daemon's connection file (default {default_connection_file()})")
    s.add_argument("--out", metavar="DIR", default=None,
                   help="output directory (inside one of the daemon's --allow-dir); default: "
                        "the job's directory in the daemon's state directory")
    add_scaling_arguments(s)
    s.add_argument("--dask", metavar="SCHEDULER", default=None,
                   help="the daemon sends the pairs to this Dask cluster (tcp://HOST:8786) "
                        "instead of computing them itself")
    _add_stereo_arguments(s)
    s.add_argument("--name", default=None, help="a name for the job")
    s.add_argument("--wait", action="store_true", help="wait for the job to end")
    s.add_argument("--timeout", type=float, default=None, metavar="S",
                   help="with --wait: give up after S seconds")
    s.add_argument("-q", "--quiet", action="store_true",
                   help="with --wait: no progress bar and no summary line (the job id and "
                        "errors are still printed)")
    s.set_defaults(func=_guarded("submit", _cmd_submit))


def _add_stereo_arguments(s) -> None:
    """``submit``'s stereo options: those of ``pairs-cl stereo`` (docs/protocol.md's STEREO)."""
    from pairs_cl.stereo.cli import add_stereo_options

    g = s.add_argument_group("stereo job", "as pairs-cl stereo computes it, one 3C file per pair")
    g.add_argument("--stereo", nargs="+", metavar="CALIBRATION", default=None,
                   help="CalVi camera file(s): one file holding both cameras, or one per "
                        "camera, in camera order")
    add_stereo_options(g, cameras_required=False, daemon=True)


#: the options of a 2C job's physical units (add_scaling_arguments) that a stereo job,
#: in mm already, refuses; and those that need --scale or --calibration on a 2C job
_PLANAR = ("scale", "calibration", "origin", "y_axis", "plane_z")
_NEED_SCALING = ("dt", "origin", "y_axis", "plane_z")


def _given_flags(args, dests) -> list[str]:
    """The flags of the options among ``dests`` that ``args`` has (given: neither None nor
    False)."""
    return ["--" + k.replace("_", "-") for k in dests
            if getattr(args, k, None) is not None and getattr(args, k) is not False]


def stereo_spec_from_args(args) -> dict | None:
    """The submit_request's ``stereo`` map of ``--stereo ...`` (None for a 2C job), with only
    the keys that differ from the daemon's defaults (an older daemon refuses newer keys).
    Raises :class:`PathError` for a mistake of the command line."""
    from pairs_cl.stereo.cli import STEREO_OPTIONS

    from .stereo_jobs import stereo_request

    given = _given_flags(args, STEREO_OPTIONS)
    if args.stereo is None:
        if given:
            raise PathError(f"{given[0]} is a stereo option: give --stereo CALIBRATION with "
                            f"--cam1 and --cam2")
        return None
    if len(args.stereo) > 2:
        raise PathError(f"--stereo takes one calibration file holding both cameras or two, "
                        f"one per camera; {len(args.stereo)} given")
    if args.images:
        raise PathError("a stereo job takes its frames with --cam1 and --cam2, not as IMAGE "
                        f"arguments ({args.images[0]!r} given)")
    if not args.cam1 or not args.cam2:
        raise PathError("a stereo job needs both cameras' frames: --cam1 A B [A B ...] and "
                        "--cam2 A B [A B ...]")
    planar = _given_flags(args, _PLANAR)
    if planar:
        raise PathError(f"a stereo job's results are in mm already: {planar[0]} is for 2C jobs "
                        "(--dt gives the velocities in m/s)")
    if getattr(args, "config", None):
        from pairs_cl.units import scaling_table

        if scaling_table(args.config):
            raise PathError(f"a stereo job's results are in mm already: the [scaling] table of "
                            f"{args.config} is for 2C jobs")
    if args.dt is not None and not (math.isfinite(args.dt) and args.dt > 0):
        raise PathError(f"--dt must be a positive time in seconds; got {args.dt}")
    # the daemon checks the values and the files, and says what is wrong
    return stereo_request(
        [str(Path(p).expanduser().absolute()) for p in args.stereo],
        disparity=not args.no_disparity, surface=args.surface, tolerance=args.tolerance,
        disparity_pairs=args.disparity_pairs, spacing=args.spacing,
        region=None if args.region is None else list(args.region),
        w_filter=False if args.no_w_filter else None, warping=args.warping,
        dt=args.dt)  # --dt: stereo.dt


def _connection(args) -> Path:
    value = getattr(args, "connection", None) or getattr(args, "daemon", None)
    return Path(value).expanduser() if value else default_connection_file()


def _alive(pid) -> bool:
    try:
        os.kill(int(pid), 0)
    except (OSError, ValueError, TypeError):
        return False
    return True


def _answers(conn: Path, timeout: float = 1.0) -> dict | None:
    """The daemon's heartbeat, or None if nobody answers."""
    from .client import Client

    try:
        with Client(conn, timeout=timeout) as c:
            return c.heartbeat(timeout=timeout)
    except (DaemonError, PathError):
        return None


# -- daemon start / status / stop ------------------------------------------------------------
def _cmd_start(args) -> int:
    conn = _connection(args)
    if conn.exists():
        info = read_connection_file(conn)
        if _answers(conn) is not None:
            return _fail("daemon start", DaemonError(
                f"a daemon is already running (pid {info.get('pid')}, connection file "
                f"{conn}); stop it first with: pairs-cl daemon stop"))
        if _alive(info.get("pid")):
            return _fail("daemon start", DaemonError(
                f"process {info.get('pid')} of connection file {conn} is alive but does not "
                "answer; stop it or give another --connection"))
        conn.unlink()  # stale: its daemon is gone
    state_dir = Path(args.state_dir).expanduser() if args.state_dir else default_state_dir()
    state_dir.mkdir(parents=True, exist_ok=True)
    log_path = state_dir / "daemon.log"
    preview_config_from(args.preview)  # a bad preset or file: said here, in one line
    cmd = daemon_command(args, conn, state_dir)
    env = dict(os.environ)
    env.pop(KEY_ENV, None)
    # the daemon's host code shares the cores with PoCL's workers: a threaded BLAS would
    # spin its threads on them (docs/opencl.md); an explicit setting of the user's wins
    env.setdefault("OPENBLAS_NUM_THREADS", "1")
    if args.key is not None:
        env[KEY_ENV] = args.key  # through the environment, not the command line
    # a short-lived launcher starts the daemon in its own session and exits, so the daemon
    # is nobody's child: it outlives this command and leaves no zombie behind
    launcher = ("import subprocess, sys; subprocess.Popen(sys.argv[1:], start_new_session=True,"
                " stdin=subprocess.DEVNULL, close_fds=True)")
    with open(log_path, "ab") as log:
        subprocess.run([sys.executable, "-c", launcher, *cmd], stdin=subprocess.DEVNULL,
                       stdout=log, stderr=log, env=env, check=True, timeout=30)
    deadline = time.monotonic() + args.wait_timeout
    while time.monotonic() < deadline:
        if conn.exists():
            hb = _answers(conn)
            if hb is not None:
                info = read_connection_file(conn)
                print(f"daemon started: pid {info['pid']}, connection file {conn}, "
                      f"log {log_path}")
                return 0
        elif _start_failed(log_path):
            break
        time.sleep(0.1)
    tail = _log_tail(log_path)
    return _fail("daemon start", DaemonError(
        f"the daemon did not answer within {args.wait_timeout:g} s"
        + (f"; its log says: {tail}" if tail else f"; see {log_path}")))


def daemon_command(args, conn: Path, state_dir: Path) -> list[str]:
    """The command line of the daemon process ``daemon start`` launches (every option but
    the key, which goes through the environment)."""
    cmd = [sys.executable, "-m", "pairs_cl.daemon", "--connection", str(conn.absolute()),
           "--state-dir", str(Path(state_dir).absolute()), "--bind", args.bind,
           "--backend", args.backend, "--max-message-mb", str(args.max_message_mb),
           "--max-array-mb", str(args.max_array_mb), "--max-queued-jobs",
           str(args.max_queued_jobs), "--max-pairs", str(args.max_pairs)]
    for d in args.allow_dir:
        cmd += ["--allow-dir", str(Path(d).expanduser().absolute())]
    if args.no_resume:
        cmd.append("--no-resume")
    if args.preview is not None:
        spec = args.preview
        if os.path.exists(spec):  # a file: the daemon's working directory is not ours
            spec = str(Path(spec).expanduser().absolute())
        cmd += ["--preview", spec]
    if args.curve is not None:
        cmd.append("--curve" if args.curve else "--no-curve")
    return cmd


def _start_failed(log_path: Path) -> bool:
    return "pairs-cl daemon: error:" in _log_tail(log_path, 2)


def _log_tail(path: Path, n: int = 1) -> str:
    try:
        lines = [ln for ln in path.read_text(errors="replace").splitlines() if ln.strip()]
    except OSError:
        return ""
    return " | ".join(lines[-n:])


def _cmd_status(args) -> int:
    from .client import Client

    conn = _connection(args)
    if not conn.exists():
        print(f"no daemon (no connection file {conn})", file=sys.stderr)
        return 1
    info = read_connection_file(conn)
    try:
        with Client(conn, timeout=2.0) as c:
            hb = c.heartbeat(timeout=2.0)
            st = c.status(timeout=2.0)
    except DaemonTimeoutError:
        print(f"daemon pid {info.get('pid')} does not answer (connection file {conn})",
              file=sys.stderr)
        return 1
    running = f", running job {hb['running_job']}" if "running_job" in hb else ""
    print(f"daemon pid {info.get('pid')} on {info['ip']}: {hb['state']}{running}, "
          f"{hb['queued']} queued; preview {st['preview']['processed']} processed, "
          f"{st['preview']['dropped']} dropped")
    for job in st["jobs"]:
        print(f"  {job['job_id']}  {job['state']:<11} {job['pairs_done']}/{job['pairs_total']}"
              f" pairs" + (f", {job['pairs_failed']} failed" if job["pairs_failed"] else "")
              + (f"  {job['name']}" if job["name"] else ""))
    return 0


def _cmd_stop(args) -> int:
    from .client import Client

    conn = _connection(args)
    info = read_connection_file(conn)
    pid = info.get("pid")
    try:
        with Client(conn, timeout=5.0) as c:
            c.shutdown(timeout=5.0)
    except DaemonTimeoutError:
        if not _alive(pid):
            conn.unlink(missing_ok=True)
            print(f"daemon pid {pid} was not running; removed its connection file {conn}")
            return 0
        os.kill(int(pid), signal.SIGTERM)  # our own daemon that doesn't answer
    deadline = time.monotonic() + args.wait_timeout
    while time.monotonic() < deadline:
        if not _alive(pid) or not conn.exists():
            print(f"daemon pid {pid} stopped")
            return 0
        time.sleep(0.05)
    return _fail("daemon stop", DaemonError(f"daemon pid {pid} still runs after "
                                            f"{args.wait_timeout:g} s"))


# -- submit --------------------------------------------------------------------------------
def _cmd_submit(args) -> int:
    from .client import Client

    stereo = stereo_spec_from_args(args)
    if stereo is None:
        if not args.images:
            return _fail("submit", PathError("no images given: frame A and frame B of each "
                                             "pair (or --stereo with --cam1 and --cam2)"))
        pairs, indices = _sequence_pairs(args)
    else:
        cams = [_pairs_of(args.cam1, "--cam1"), _pairs_of(args.cam2, "--cam2")]
        if len(cams[0]) != len(cams[1]):
            return _fail("submit", PathError(f"camera 1 has {len(cams[0])} pairs and camera 2 "
                                             f"{len(cams[1])}; give the same pairs of both"))
        pairs = [(*p1, *p2) for p1, p2 in zip(*cams, strict=True)]
        indices = None
    config = config_from_args(args)  # checked here: a bad name or file is one line
    config = None if config is None else config.to_dict()
    scaling = None if stereo is not None else scaling_spec_from_args(args)  # the daemon checks
    if stereo is None and scaling is None:
        alone = _given_flags(args, _NEED_SCALING)
        if alone:
            return _fail("submit", PathError(f"{alone[0]} needs --scale or --calibration (the "
                                             "physical units of a 2C job), or --stereo"))
    with Client(_connection(args), timeout=30.0) as c:
        job = c.submit(pairs, config=config, output_dir=args.out, name=args.name,
                       scaling=scaling, dask=args.dask, stereo=stereo, pair_indices=indices)
        print(job, flush=True)
        if not args.wait:
            return 0
        bar = None if args.quiet else PairsBar(len(pairs), "pairs-cl submit")
        try:
            summary = c.wait(job, timeout=args.timeout, poll=0.5,
                             progress=None if bar is None else bar.update)
        finally:
            if bar is not None:
                bar.close()
    if not args.quiet:
        print(f"job {job} {summary['state']}: {summary['pairs_done']}/"
              f"{summary['pairs_total']} pairs written to {summary['output_dir']}",
              file=sys.stderr)
    if summary.get("error"):  # why the job itself failed (e.g. its stereo plane)
        e = summary["error"]
        print(f"  {e.get('ename', 'Error')}: {e.get('evalue', '')}", file=sys.stderr)
    for f in summary.get("failures", []):
        print(f"  pair {f['pair']}: {f['ename']}: {f['evalue']}", file=sys.stderr)
    return 0 if summary["state"] == "done" and not summary["pairs_failed"] else 1


def _sequence_pairs(args) -> tuple[list[tuple[str, str]], list[int]]:
    """The (A, B) absolute paths of a 2C job's sequence (``pairs-cl piv``'s forms) and
    each pair's index in the sequence (``--first``/``--step``: the ``pair`` of its
    result); a double-frame TIFF is refused: the daemon reads one image per file."""
    seq = sequence_of_args(args.images, args)
    paged = [f for f in seq.frames() if f.page is not None]
    if paged:
        raise PathError(f"{paged[0].name} is a page of a multi-page TIFF: the daemon reads "
                        f"one image per file; process it with pairs-cl piv")
    return ([(str(p.a.path.absolute()), str(p.b.path.absolute())) for p in seq],
            [p.index for p in seq])


def _pairs_of(paths: list[str], what: str) -> list[tuple[str, str]]:
    """``a0 b0 a1 b1 ...`` as absolute (A, B) pairs; a missing file or an odd count is a
    :class:`PathError` naming ``what``."""
    images = [Path(p).expanduser() for p in paths]
    if len(images) % 2:
        raise PathError(f"{what}: {len(images)} images given; give frame A and frame B of each "
                        "pair (an even number)")
    missing = [str(p) for p in images if not p.is_file()]
    if missing:
        raise PathError(f"no image file {missing[0]!r}" + (
            f" (and {len(missing) - 1} more)" if len(missing) > 1 else ""))
    return [(str(images[i].absolute()), str(images[i + 1].absolute()))
            for i in range(0, len(images), 2)]


# -- pairs-cl piv --daemon -------------------------------------------------------------------
def piv_via_daemon(connection_file, frame_a, frame_b, config, *, scaling=None,
                   timeout: float | None = None):
    """Process one pair through a running daemon; returns the result ``xarray.Dataset``
    (with ``scaling``, a submit_request's scaling map, in physical units too).

    The frames travel as arrays; the daemon's job and its files are removed afterwards.
    Raises :class:`RemoteError` (a ``PairsError``) when the daemon refuses or fails the pair,
    :class:`DaemonTimeoutError` when it doesn't answer."""
    from .client import Client

    with Client(Path(connection_file).expanduser(), timeout=30.0) as c:
        job = c.submit(frames=[(frame_a, frame_b)], config=config, name="piv",
                       scaling=scaling)
        try:
            summary = c.wait(job, timeout=timeout)
            if summary["state"] != "done" or summary["pairs_failed"]:
                f = (summary.get("failures") or [{}])[0]
                err = summary.get("error") or f
                raise RemoteError(err.get("ename", "JobError"),
                                  err.get("evalue", f"the job ended {summary['state']}"))
            return c.result(job, 0)
        finally:
            try:
                if c.status(job)["job"]["state"] in ("queued", "running"):
                    c.cancel(job)
                    c.wait(job, timeout=10)
                c.forget(job, delete_results=True)
            except DaemonError:
                pass


def main(argv=None) -> int:
    """``python -m pairs_cl.daemon.cli``: these subcommands alone (for tests and scripts)."""
    from pairs_cl.cli import OneLineParser

    parser = OneLineParser(prog="pairs-cl")
    sub = parser.add_subparsers(dest="command")
    register(sub)
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
