"""``pairs-cl run PROJECT`` and ``pairs-cl gui [PROJECT]`` (registered by ``pairs_cl.cli``).

Kept light: nothing heavy is imported until a command runs."""

from __future__ import annotations

import sys

__all__ = ["register"]


def register(subparsers) -> None:
    p = subparsers.add_parser("run", help="run a project file's processes without a screen",
                              description="Run the enabled processes of a project file "
                                          "(as saved by pairs-cl gui) in order.")
    p.add_argument("project", help="the project file (.json)")
    p.add_argument("--process", action="append", default=None, metavar="NAME",
                   help="run only this process (repeatable)")
    p.add_argument("--daemon", metavar="CONNECTION", default=None,
                   help="a daemon's connection file (default: the user's running daemon, "
                        "else one in this process)")
    p.add_argument("--backend", choices=("opencl", "numpy"), default="opencl",
                   help="engine backend when no daemon runs (default opencl)")
    p.add_argument("--timeout", type=float, default=None, metavar="S")
    p.set_defaults(func=_cmd_run)

    g = subparsers.add_parser("gui", help="open the desktop front end",
                              description="The Tk front end; it connects to the running "
                                          "daemon or starts a local one.")
    g.add_argument("project", nargs="?", default=None, help="a project file to open")
    g.add_argument("--daemon", metavar="CONNECTION", default=None,
                   help="a daemon's connection file (default: the user's)")
    g.set_defaults(func=_cmd_gui)


def _fail(prog: str, exc: BaseException) -> int:
    print(f"pairs-cl {prog}: error: {exc}", file=sys.stderr)
    return 2


def _cmd_run(args) -> int:
    from pairs_cl.errors import PairsError

    from .headless import run_project

    try:
        jobs = run_project(args.project, daemon=args.daemon, backend=args.backend,
                           only=args.process, timeout=args.timeout)
    except (PairsError, OSError, TimeoutError) as exc:
        return _fail("run", exc)
    ok = all(j.state == "done" and not j.pairs_failed for j in jobs)
    return 0 if ok else 1


def _cmd_gui(args) -> int:
    from pairs_cl.errors import PairsError

    try:
        from .start import main
    except ImportError as exc:  # no tkinter in this Python
        return _fail("gui", exc)
    try:
        return main(args.project, daemon=args.daemon)
    except (PairsError, OSError) as exc:
        return _fail("gui", exc)
