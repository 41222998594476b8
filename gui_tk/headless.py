"""``pairs-cl run PROJECT``: the processes of a project file, without a screen.

The same file, the same queue (:class:`~pairs_cl.gui_tk.runqueue.RunQueue`) and the same
daemon protocol as the window: the processes go to the daemon of ``--daemon`` (or the
user's running daemon), else to a daemon started inside this process for the run.
"""

from __future__ import annotations

import shutil
import sys
import tempfile
import time
from pathlib import Path

from pairs_cl.daemon.client import Client
from pairs_cl.daemon.connection import default_connection_file

from .connect import answers
from .project import Project
from .runqueue import Job, RunQueue

__all__ = ["run_project"]


def _allowed(project: Project) -> list[Path]:
    """The folders the in-process daemon may read and write: inputs and outputs."""
    dirs = set()
    for p in project.processes:
        folders, files = p.read_locations()  # stereo: camera 2's frames, the calibration
        dirs.update(Path(f).absolute() for f in folders)
        dirs.update(Path(f).absolute().parent for f in files)
        out = Path(p.output.folder).absolute()
        out.mkdir(parents=True, exist_ok=True)
        dirs.add(out)
    return sorted(dirs)


def run_project(path, *, daemon=None, backend: str = "opencl", only=None,
                timeout: float | None = None, out=None) -> list[Job]:
    """Run the enabled processes of the project file ``path`` in order; returns their jobs.

    ``only``: names of the processes to run (default: every enabled one).  Progress lines
    go to ``out``."""
    out = sys.stderr if out is None else out
    project = Project.load(path)
    procs = [p for p in project.processes if p.enabled and (not only or p.name in only)]
    if only:
        missing = set(only) - {p.name for p in procs}
        for name in missing:
            project.process(name)  # raises with the list of names
    server = state = None
    conn = Path(daemon).expanduser() if daemon else default_connection_file()
    if daemon is None and not answers(conn):
        from pairs_cl.daemon.server import Server

        state = Path(tempfile.mkdtemp(prefix="pairs-cl-run-"))
        server = Server(state / "state", key="", allowed_dirs=_allowed(project),
                        backend=backend, resume=False).start()
        client = Client(server.connection_info(), timeout=30.0)
        print(f"pairs-cl run: processing in this process ({backend} backend)", file=out)
    else:
        client = Client(conn, timeout=30.0)
        print(f"pairs-cl run: using the daemon of {conn}", file=out)
    rq = RunQueue(client)
    jobs: list[Job] = []
    try:
        deadline = None if timeout is None else time.monotonic() + timeout
        logged = 0  # log lines printed (the queue's log is one for all the processes)
        for proc in procs:  # in order: a background must exist before the PIV using it
            job = rq.submit(project, proc)
            jobs.append(job)
            last = 0.0
            while True:
                rq.poll()
                for line in rq.log[logged:]:
                    print(f"  {line.level}: {line.text}", file=out)
                logged = len(rq.log)
                if not job.active:
                    break
                if time.monotonic() - last > 2.0:
                    last = time.monotonic()
                    print(f"  {proc.name}: {job.shown_state}, {job.progress_text()}", file=out)
                if deadline is not None and time.monotonic() > deadline:
                    rq.cancel(job)
                    rq.wait_idle(10.0)
                    raise TimeoutError(f"{proc.name} did not finish within {timeout:g} s")
                time.sleep(0.05)
            unit = "images" if job.kind == "calibration" else "pairs"
            print(f"{proc.name}: {job.shown_state}, {job.pairs_done}/{job.pairs_total} {unit}"
                  + (f", {job.pairs_failed} failed" if job.pairs_failed else "")
                  + (f" -> {job.copy_to or job.output_dir}" if job.output_dir else "")
                  + (f" ({job.error})" if job.error else ""), file=out)
            # results the daemon could not write where the project wants them are copied
            # by the queue's worker: let it finish before the next process / the exit
            _drain_copies(rq)
            if job.state != "done" or not job.pairs_done:  # nothing for the next to use
                break
    finally:
        rq.close()
        client.close()
        if server is not None:
            server.stop()
            shutil.rmtree(state, ignore_errors=True)
    return jobs


def _drain_copies(rq: RunQueue, timeout: float = 120.0) -> None:
    deadline = time.monotonic() + timeout
    while not rq._cmds.empty() and time.monotonic() < deadline:
        time.sleep(0.02)
    done = []
    rq._cmds.put(lambda: done.append(1))
    while not done and time.monotonic() < deadline:
        time.sleep(0.02)
