"""Which daemon the front end talks to: the one of a connection file, else a local one it
starts (``pairs-cl daemon start`` in a subprocess, so the engine never loads in the GUI).
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

from pairs_cl.daemon.client import Client
from pairs_cl.daemon.connection import default_connection_file, read_connection_file
from pairs_cl.daemon.errors import DaemonError
from pairs_cl.errors import PairsError

__all__ = ["Connection", "connect", "answers", "daemon_command", "terminate_local_daemon"]


@dataclass
class Connection:
    client: Client
    connection_file: Path
    started: bool  # this front end started the daemon
    description: str


def answers(conn: Path, timeout: float = 1.0) -> bool:
    try:
        with Client(conn, timeout=timeout) as c:
            c.heartbeat(timeout=timeout)
    except (DaemonError, PairsError, OSError):
        return False
    return True


def daemon_command(connection_file, *, backend: str = "opencl", allow_dirs=(),
                   state_dir=None, timeout: float = 60.0, nice: int = 10) -> list[str]:
    """The command that starts a local daemon for the window: ``pairs-cl daemon start``,
    run at a lower priority (``nice``) so that a batch on every core leaves the window's
    event loop the CPU it needs (the heartbeat of docs/gui.md)."""
    cmd = [sys.executable, "-m", "pairs_cl", "daemon", "start", "--connection",
           str(connection_file), "--backend", backend, "--wait-timeout", str(timeout)]
    if state_dir is not None:
        cmd += ["--state-dir", str(state_dir)]
    for d in allow_dirs:
        cmd += ["--allow-dir", str(Path(d).expanduser().absolute())]
    tool = shutil.which("nice")
    if nice and tool:
        cmd = [tool, "-n", str(int(nice)), *cmd]
    return cmd


def connect(connection_file: str | os.PathLike | None = None, *, start: bool = True,
            allow_dirs=(), backend: str = "opencl", timeout: float = 60.0) -> Connection:
    """A client of the daemon of ``connection_file`` (default: the user's); when none answers
    and ``start``, start a local one allowed to read ``allow_dirs`` (see
    :func:`daemon_command`).  Raises a :class:`~pairs_cl.errors.PairsError` saying what went
    wrong."""
    conn = Path(connection_file).expanduser() if connection_file else default_connection_file()
    started = False
    if not answers(conn):
        if not start:
            raise DaemonError(f"no daemon answers at {conn}; start one with: pairs-cl daemon "
                              "start")
        cmd = daemon_command(conn, backend=backend, allow_dirs=allow_dirs, timeout=timeout)
        try:
            r = subprocess.run(cmd, stdin=subprocess.DEVNULL, capture_output=True, text=True,
                               timeout=timeout + 30)
        except (OSError, subprocess.TimeoutExpired) as exc:
            raise DaemonError(f"could not start a local daemon: {exc}") from None
        if r.returncode != 0:
            why = (r.stderr or r.stdout).strip().splitlines()
            raise DaemonError(f"could not start a local daemon: "
                              f"{why[-1] if why else 'exit status ' + str(r.returncode)}")
        started = True
    info = read_connection_file(conn)
    client = Client(conn, timeout=10.0)
    where = "local" if info.get("ip") in ("127.0.0.1", "localhost", "::1") else info["ip"]
    desc = (f"{'started ' if started else ''}{where} daemon pid {info.get('pid')} "
            f"(shell port {info.get('shell_port')}, {conn})")
    return Connection(client, conn, started, desc)


def terminate_local_daemon(connection_file: Path) -> bool:
    """SIGTERM the local daemon named by ``connection_file`` (one this front end started
    and that does not answer); True when a signal was sent.  A remote daemon, or a file
    without a pid, is left alone."""
    try:
        info = read_connection_file(Path(connection_file))
        pid = int(info["pid"])
    except (PairsError, KeyError, TypeError, ValueError, OSError):
        return False
    if info.get("ip") not in ("127.0.0.1", "localhost", "::1") or pid <= 1:
        return False
    try:
        os.kill(pid, signal.SIGTERM)
    except OSError:
        return False
    return True
