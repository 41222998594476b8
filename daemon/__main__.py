"""``python -m pairs_cl.daemon``: run the daemon in the foreground until a shutdown request,
SIGTERM or SIGINT.  ``pairs-cl daemon start`` runs this detached.

The key comes from the environment variable ``PAIRS_CL_DAEMON_KEY`` (not from the command
line, where other users could read it with ``ps``); when unset a random key is generated.
It ends up in the connection file, readable by the owner only.
"""

from __future__ import annotations

import argparse
import logging
import os
import signal
import sys

from pairs_cl.errors import PairsError

from .connection import default_connection_file, default_state_dir
from .protocol import Limits, MiB

KEY_ENV = "PAIRS_CL_DAEMON_KEY"


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m pairs_cl.daemon",
                                description="Run the pairs-cl daemon in the foreground.")
    add_server_args(p)
    p.add_argument("--log-level", default="INFO", choices=["DEBUG", "INFO", "WARNING"])
    p.add_argument("--fake-delay", type=float, default=0.0, help=argparse.SUPPRESS)
    return p


def add_server_args(p: argparse.ArgumentParser) -> None:
    """The options of the server, shared with ``pairs-cl daemon start``."""
    p.add_argument("--connection", metavar="FILE", default=None,
                   help=f"connection file to write (default {default_connection_file()})")
    p.add_argument("--state-dir", metavar="DIR", default=None,
                   help=f"jobs and their results (default {default_state_dir()})")
    p.add_argument("--allow-dir", metavar="DIR", action="append", default=[],
                   help="a directory the daemon may read images from and write results to "
                        "(repeat for several); without it the daemon reads no paths")
    p.add_argument("--bind", metavar="ADDRESS", default="127.0.0.1",
                   help="address to listen on (default 127.0.0.1); another interface needs "
                        "authentication, which is on unless the key is empty")
    p.add_argument("--backend", default="opencl", choices=["opencl", "numpy", "fake"],
                   help="engine backend (fake: a stand-in engine for tests)")
    p.add_argument("--no-resume", action="store_true",
                   help="don't queue again the jobs an earlier run left unfinished")
    p.add_argument("--preview", metavar="PRESET|FILE", default=None,
                   help="configuration of the live preview: a preset name or a TOML/JSON "
                        "configuration file (default: the preset 'preview')")
    p.add_argument("--curve", action=argparse.BooleanOptionalAction, default=None,
                   help="CurveZMQ encryption and authentication of every channel (default: "
                        "on beyond loopback, off on loopback)")
    p.add_argument("--max-message-mb", type=int, default=512, metavar="MB")
    p.add_argument("--max-array-mb", type=int, default=256, metavar="MB")
    p.add_argument("--max-queued-jobs", type=int, default=64, metavar="N")
    p.add_argument("--max-pairs", type=int, default=100_000, metavar="N")


def preview_config_from(spec: str | None):
    """The preview configuration of ``--preview``: None (the default), a preset name, or a
    configuration file (a path that exists, or ends in .toml/.json)."""
    if spec is None:
        return None
    from pairs_cl.config import load_config
    from pairs_cl.presets import preset

    if os.path.exists(spec) or spec.lower().endswith((".toml", ".json")):
        return load_config(spec)
    return preset(spec)


def server_options(args) -> dict:
    """Keyword arguments of :class:`Server` from the parsed options (not the key, the
    engine factory or the paths); raises :class:`ConfigError` for a bad option."""
    return {"ip": args.bind, "allowed_dirs": args.allow_dir, "limits": limits_from_args(args),
            "backend": args.backend, "resume": not args.no_resume,
            "preview_config": preview_config_from(args.preview), "curve": args.curve}


def limits_from_args(args) -> Limits:
    try:
        return Limits(max_message_bytes=args.max_message_mb * MiB,
                      max_array_bytes=args.max_array_mb * MiB,
                      max_queued_jobs=args.max_queued_jobs, max_pairs=args.max_pairs)
    except ValueError as exc:
        from pairs_cl.errors import ConfigError

        raise ConfigError(str(exc)) from None


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=args.log_level, stream=sys.stderr,
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    key = os.environ.pop(KEY_ENV, None)
    from .server import Server

    factory = None
    if args.backend == "fake":
        from .testing import fake_engine_factory

        factory = fake_engine_factory(args.fake_delay)
    try:
        server = Server(args.state_dir or default_state_dir(),
                        connection_file=args.connection or default_connection_file(),
                        key=key, engine_factory=factory, **server_options(args))
        server.start()
    except (PairsError, OSError) as exc:
        print(f"pairs-cl daemon: error: {exc}", file=sys.stderr)
        return 2

    def on_signal(signum, frame):
        server.stopping.set()

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    server.run()
    return 0


def _exit_now(code: int) -> None:
    """Leave at once once the server has stopped (its state is on disk, its connection file
    removed): a worker thread still inside a kernel build (PoCL, a cold cache) would
    otherwise hold the interpreter's exit for minutes, the daemon seen still running after
    its shutdown."""
    import logging as _logging

    _logging.shutdown()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):
            pass
    os._exit(code)


if __name__ == "__main__":
    _exit_now(main())
