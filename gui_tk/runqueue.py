"""The run queue: processes submitted to the daemon as jobs, their progress from its events.

Every call to the daemon (submit, cancel, resume, status, result, heartbeat) runs in one
worker thread of the queue; the daemon's events arrive in the client's subscription thread.
Both only put messages into :attr:`RunQueue.events` (a :class:`queue.Queue`); the owner of
the queue (the Tk window through ``root.after``, or ``pairs-cl run``'s loop) calls
:meth:`RunQueue.poll`, which applies them to the :class:`Job` objects in its own thread.
So nothing but the polling thread ever changes a job, and no thread touches a widget.

A background process (the historical minimum) runs in the same worker thread, in numpy,
since the daemon does not offer it.  A calibration process is one calibration task of the
daemon, which the worker thread waits for; Cancel sets the job's ``cancel_requested``,
which that thread passes on to the daemon.
"""

from __future__ import annotations

import contextlib
import os
import queue
import re
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pairs_cl.daemon.client import TERMINAL_STATES, Client
from pairs_cl.daemon.errors import DaemonError, DaemonTimeoutError, RemoteError
from pairs_cl.errors import InputError, PairsError

from .project import Process, Project

__all__ = ["Job", "LogLine", "RunQueue", "run_folder", "slug"]

_HEARTBEAT_S = 1.0
_LOG_MAX = 5000


@dataclass
class LogLine:
    time: float
    level: str
    text: str


@dataclass
class Job:
    """What the window shows of one submitted process."""

    key: int
    project: str
    process: str
    kind: str
    state: str = "submitting"  # submitting | queued | running | done | failed | cancelled ...
    job_id: str | None = None
    pairs_total: int = 0
    pairs_done: int = 0
    pairs_failed: int = 0
    passes_done: int = 0
    passes_total: int = 0
    failures: list[tuple[int, str]] = field(default_factory=list)
    error: str = ""
    output_dir: str = ""
    started: float | None = None  # POSIX times (the daemon's event dates where known)
    finished: float | None = None
    written: list[int] = field(default_factory=list)  # pairs whose result exists
    copy_to: str | None = None  # results fetched and written here (daemon cannot write it)
    cancel_requested: bool = False  # a calibration process: its daemon task is cancelled

    @property
    def active(self) -> bool:
        return self.state in ("submitting", "queued", "running")

    @property
    def shown_state(self) -> str:
        """The state as the window says it: a job the daemon finished with every pair
        failed is "failed"; with some failed, "done with N failed"."""
        if self.state == "done" and self.pairs_failed:
            if not self.pairs_done:
                return "failed"
            return f"done with {self.pairs_failed} failed"
        return self.state

    @property
    def ok(self) -> bool:
        """Finished with every pair written."""
        return self.state == "done" and not self.pairs_failed

    @property
    def rate(self) -> float | None:
        """Pairs per second since the job started."""
        if self.started is None or not self.pairs_done:
            return None
        end = self.finished or time.time()
        return self.pairs_done / max(end - self.started, 1e-6)

    @property
    def eta_s(self) -> float | None:
        r = self.rate
        if r is None or not self.active:
            return None
        return (self.pairs_total - self.pairs_done - self.pairs_failed) / r

    def progress_text(self) -> str:
        if self.state == "submitting":
            return "submitting"
        unit = "images" if self.kind == "calibration" else "pairs"
        s = f"{self.pairs_done}/{self.pairs_total} {unit}"
        if self.pairs_failed:
            s += f", {self.pairs_failed} failed"
        if self.state == "running" and self.passes_total:
            s += f", pass {self.passes_done}/{self.passes_total}"
        if self.started is not None:
            elapsed = (self.finished or time.time()) - self.started
            r = self.rate
            if not self.active:
                s += f" in {elapsed:.1f} s"
            elif r is not None and elapsed >= 1.0:
                s += f", {r:.2f} {unit}/s"
        eta = self.eta_s
        if eta is not None and self.started is not None and \
                time.time() - self.started >= 1.0:
            s += f", {eta:.0f} s left"
        return s


def _event_time(msg) -> float:
    """When the daemon sent an event (its header's date), as a POSIX time."""
    from datetime import datetime

    try:
        return datetime.fromisoformat(str(msg.header["date"]).replace("Z", "+00:00")).timestamp()
    except (KeyError, ValueError, TypeError):
        return time.time()


def slug(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]+", "_", name).strip("_") or "process"


def daemon_listing(client, spec):
    """The daemon's listing of ``spec``'s folder (``list_request``: name -> ``{"size",
    "mtime"}``) when this machine cannot list it (a remote daemon's folder), else None (in
    the queue's worker thread)."""
    from . import inputs

    key = spec.folder_key()
    if not key or inputs.folder_here(key):
        return None
    return {f["name"]: f for f in client.list_dir(key, timeout=30.0)}


def run_folder(output: Path, process: str, client=None) -> Path:
    """``output/<process>/run_NNN``, the next number not used yet (runs never overwrite).
    With ``client``, an output folder this machine cannot list (a remote daemon's) is
    looked up on the daemon: a ``run_NNN`` it can list is taken."""
    from . import inputs

    base = Path(output) / slug(process)
    exists = Path.exists
    if client is not None and not inputs.folder_here(output):
        def exists(p):
            try:
                client.list_dir(str(p), pattern="\0", timeout=30.0)  # matches no name
            except RemoteError as exc:
                if exc.ename == "PathError":
                    return False  # no such directory there (or not one it may list)
                raise
            return True
    n = 1
    while exists(base / f"run_{n:03d}"):
        n += 1
    return base / f"run_{n:03d}"


def _within(path: Path, dirs) -> bool:
    path = Path(os.path.realpath(path))
    for d in dirs:
        d = Path(os.path.realpath(d))
        if path == d or d in path.parents:
            return True
    return False


def _read_pair(a: Path, b: Path, background):
    from pairs_cl.images import check_pair, read_image

    fa, fb = check_pair(read_image(a), read_image(b))
    if background is not None:
        fa = np.clip(fa - background[0], 0, None).astype(np.float32)
        fb = np.clip(fb - background[1], 0, None).astype(np.float32)
    return fa, fb


class RunQueue:
    """Jobs of the processes of open projects, run by one daemon.

    Parameters
    ----------
    client : Client
        The daemon's client (owned by the caller, who closes it after :meth:`close`).
    subscribe : bool
        Receive the daemon's events (job progress and log lines).
    """

    def __init__(self, client: Client, *, subscribe: bool = True, own_tasks=None):
        from .owntasks import OwnTasks

        self.client = client
        #: the calibration tasks its jobs run on the daemon (cancelled when the window closes)
        self.own_tasks = own_tasks if own_tasks is not None else OwnTasks()
        self.events: queue.Queue = queue.Queue()
        self.jobs: list[Job] = []
        self.log: list[LogLine] = []
        self.daemon_alive = True
        self.daemon_error = ""
        self.results: queue.Queue = queue.Queue()  # (job key, pair, dataset) for the Vis tab
        self._by_id: dict[str, Job] = {}
        # events of jobs whose submit reply is not applied yet (they can overtake it)
        self._early: dict[str, list] = {}
        self._key = 0
        self._cmds: queue.Queue = queue.Queue()
        self._stop = threading.Event()
        self._info: dict | None = None
        self._sub = None
        if subscribe:
            self._sub = client.subscribe(lambda m: self.events.put(("event", m)),
                                         topics=("job_", "log"))
        self._worker = threading.Thread(target=self._work, name="pairs-cl-gui-queue",
                                        daemon=True)
        self._worker.start()

    # -- worker thread ---------------------------------------------------------------------
    def _work(self) -> None:
        last_beat = 0.0
        while not self._stop.is_set():
            try:
                fn = self._cmds.get(timeout=0.1)
            except queue.Empty:
                fn = None
            if fn is not None:
                try:
                    fn()
                except Exception as exc:  # never lose a worker to one command
                    self.events.put(("log", "ERROR", f"internal error: {exc!r}"))
            if time.monotonic() - last_beat >= _HEARTBEAT_S:
                last_beat = time.monotonic()
                self._beat()

    def _beat(self) -> None:
        try:
            self.client.heartbeat(timeout=2.0)
        except DaemonError as exc:
            self.events.put(("daemon", False, str(exc)))
            return
        self.events.put(("daemon", True, ""))
        # PUB may drop events: poll the state of our unfinished jobs
        for job_id in [j for j, job in list(self._by_id.items()) if job.active]:
            try:
                st = self.client.status(job_id, timeout=2.0)["job"]
            except DaemonError:
                continue
            self.events.put(("status", job_id, st))

    def info(self) -> dict:
        if self._info is None:
            self._info = self.client.info(timeout=10.0)
        return self._info

    # -- the owner's thread ------------------------------------------------------------------
    def _log(self, level: str, text: str) -> None:
        self.log.append(LogLine(time.time(), level, text))
        del self.log[:-_LOG_MAX]

    def poll(self, max_items: int = 500) -> bool:
        """Apply the queued messages; True when something changed."""
        changed = False
        for _ in range(max_items):
            try:
                item = self.events.get_nowait()
            except queue.Empty:
                break
            changed = True
            kind = item[0]
            if kind == "event":
                self._on_event(item[1])
            elif kind == "log":
                self._log(item[1], item[2])
            elif kind == "daemon":
                alive, why = item[1], item[2]
                if alive != self.daemon_alive:
                    active = [j for j in self.jobs if j.active and j.job_id]
                    if alive:
                        self._log("INFO", "the daemon answers again")
                        for j in active:
                            if j.error.startswith("the daemon stopped answering"):
                                j.error = ""
                    else:
                        self._log("ERROR", f"lost the daemon: {why}")
                        for j in active:
                            j.error = ("the daemon stopped answering; the job goes on (or is "
                                       "resumed) when it runs again")
                            self._log("ERROR", f"{j.process}: job {j.job_id}: {j.error}")
                self.daemon_alive, self.daemon_error = alive, why
            elif kind == "submitted":
                job, job_id, total, out = item[1:]
                job.job_id, job.pairs_total, job.output_dir = job_id, total, str(out)
                if job.state == "submitting":
                    job.state = "queued"
                self._by_id[job_id] = job
                self._log("INFO", f"{job.process}: job {job_id} queued, {total} pairs, "
                                  f"results in {out}")
                for msg in self._early.pop(job_id, []):
                    self._on_event(msg)
            elif kind == "failed":
                job, msg = item[1], item[2]
                job.state, job.error, job.finished = "failed", msg, time.time()
                self._log("ERROR", f"{job.process}: {msg}")
            elif kind == "local_done":
                job, out = item[1], item[2]
                job.state, job.pairs_done, job.finished = "done", job.pairs_total, \
                    time.time()
                job.output_dir = str(out)
                self._log("INFO", f"{job.process}: written to {out}")
            elif kind == "local_cancelled":
                job = item[1]
                job.state, job.finished = "cancelled", time.time()
                self._log("INFO", f"{job.process}: cancelled")
            elif kind == "local_progress":
                job, done = item[1], item[2]
                if job.started is None:
                    job.started = time.time()
                job.state, job.pairs_done = "running", done
            elif kind == "resumed":
                job = item[1]
                job.state, job.finished, job.started, job.error = "queued", None, None, ""
            elif kind == "status":
                self._on_status(item[1], item[2])
        return changed

    def _on_status(self, job_id: str, st: dict) -> None:
        job = self._by_id.get(job_id)
        if job is None:
            return
        job.pairs_done = max(job.pairs_done, int(st.get("pairs_done", 0)))
        job.pairs_failed = max(job.pairs_failed, int(st.get("pairs_failed", 0)))
        if st["state"] == "running" and job.started is None:
            job.started = time.time()
        if st["state"] != job.state:
            self._end(job, st["state"], st.get("error"))
        for f in st.get("failures", []):
            if f["pair"] not in {p for p, _ in job.failures}:
                job.failures.append((f["pair"], f"{f['ename']}: {f['evalue']}"))

    def _end(self, job: Job, state: str, error: dict | None = None,
             when: float | None = None) -> None:
        if job.state == state:
            return
        job.state = state
        if state in TERMINAL_STATES:
            job.finished = when or time.time()
            if error:
                job.error = f"{error.get('ename')}: {error.get('evalue')}"
            level = "INFO" if state == "done" and not job.pairs_failed else "WARNING"
            self._log(level, f"{job.process}: job {job.job_id} {job.shown_state}, "
                             f"{job.pairs_done}/"
                             f"{job.pairs_total} pairs"
                             + (f", {job.pairs_failed} failed" if job.pairs_failed else "")
                             + (f" ({job.error})" if job.error else ""))

    def _on_event(self, msg) -> None:
        c, t = msg.content, msg.msg_type
        if t == "log":
            self._log(str(c.get("level", "INFO")), f"daemon: {c.get('message', '')}")
            return
        job_id = c.get("job_id", "")
        job = self._by_id.get(job_id)
        if job is None:  # another client's job, or one of ours whose reply is on its way
            if any(j.state == "submitting" for j in self.jobs):
                self._early.setdefault(job_id, []).append(msg)
                while len(self._early) > 50:
                    self._early.pop(next(iter(self._early)))
            return
        when = _event_time(msg)
        if t == "job_started":
            job.state, job.started = "running", job.started or when
        elif t == "job_progress":
            if job.started is None:
                job.state, job.started = "running", when
            job.passes_done = int(c.get("passes_done", 0))
            job.passes_total = int(c.get("passes_total", 0))
        elif t == "job_pair_done":
            pair = int(c.get("pair", -1))
            if "ename" in c:
                job.pairs_failed += 1
                job.failures.append((pair, f"{c['ename']}: {c.get('evalue', '')}"))
                self._log("WARNING", f"{job.process}: pair {pair}: {c['ename']}: "
                                     f"{c.get('evalue', '')}")
            elif pair not in job.written:
                job.written.append(pair)
                job.pairs_done = max(job.pairs_done, len(job.written))
                if job.copy_to:
                    self._cmds.put(lambda j=job, p=pair: self._copy_result(j, p))
        elif t == "job_done":  # the daemon's counts are the truth
            job.pairs_done = int(c.get("pairs_done", job.pairs_done))
            job.pairs_failed = int(c.get("pairs_failed", job.pairs_failed))
            self._end(job, "done", when=when)
        elif t == "job_failed":
            self._end(job, "failed", {"ename": c.get("ename"), "evalue": c.get("evalue")},
                      when=when)
        elif t == "job_cancelled":
            self._end(job, str(c.get("state", "cancelled")), when=when)

    # -- actions -------------------------------------------------------------------------
    def submit(self, project: Project, process: Process, *, on_submitted: Callable | None = None
               ) -> Job:
        """Queue ``process`` of ``project``; returns its :class:`Job` at once (the submission
        itself, which reads the input, happens in the worker thread)."""
        self._key += 1
        job = Job(self._key, project.name, process.name, process.kind)
        self.jobs.append(job)
        snapshot = Process.from_dict(process.to_dict())  # later edits don't change the job
        background = None
        if process.kind == "piv" and process.background:
            bg = project.process(process.background)
            background = bg
        if process.kind == "piv":
            self._cmds.put(lambda: self._submit_piv(job, snapshot, background))
        elif process.kind == "background":
            self._cmds.put(lambda: self._run_background(job, snapshot))
        elif process.kind == "calibration":
            from .calvi_session import run_calibration_job

            self._cmds.put(lambda: run_calibration_job(self, job, snapshot))
        elif process.kind == "stereo":
            from .stereo import calibration_path, submit_stereo

            try:  # the calibration process's file, named now (it may be run just before)
                cal = calibration_path(project, process)
            except PairsError as exc:
                job.state, job.error, job.finished = "failed", str(exc), time.time()
                self._log("ERROR", f"{process.name}: {exc}")
                return job
            self._cmds.put(lambda: submit_stereo(self, job, snapshot, cal))
        return job

    def daemon_listing(self, spec):
        """:func:`daemon_listing` with this queue's client."""
        return daemon_listing(self.client, spec)

    def _submit_piv(self, job: Job, proc: Process, bg_proc: Process | None) -> None:
        try:
            entries = proc.input.pairs(check=True, listing=self.daemon_listing(proc.input))
            bad = [e for e in entries if not e.ok]
            if bad:
                raise InputError(f"{len(bad)} of {len(entries)} pairs cannot be read, e.g. pair "
                                 f"{bad[0].index}: {bad[0].problem}; fix the input (Input tab)")
            out = run_folder(Path(proc.output.folder), proc.name, self.client)
            info = self.info()
            allowed = info.get("allowed_dirs", [])
            background = None
            if bg_proc is not None:
                background = _background_images(bg_proc)
            by_path = background is None and all(
                _within(p, allowed) for e in entries for p in (e.a, e.b))
            out_ok = _within(out.parent, allowed) if allowed else False
            kw: dict[str, Any] = {"config": proc.config, "name": f"{job.project}/{proc.name}"}
            if out_ok:
                # the daemon makes it too: a remote daemon's folder may not be makeable here
                with contextlib.suppress(OSError):
                    out.mkdir(parents=True, exist_ok=True)
                kw["output_dir"] = out
            else:
                job.copy_to = str(out)
            if by_path:
                job_id = self.client.submit([(e.a, e.b) for e in entries], timeout=60.0, **kw)
            else:
                frames = [_read_pair(e.a, e.b, background) for e in entries]
                job_id = self.client.submit(frames=frames, timeout=120.0, **kw)
        except (PairsError, OSError) as exc:
            self.events.put(("failed", job, str(exc)))
            return
        self.events.put(("submitted", job, job_id, len(entries), out))

    def _copy_result(self, job: Job, pair: int) -> None:
        from pairs_cl.result import write_result

        try:
            ds = self.client.result(job.job_id, pair, timeout=30.0)
            out = Path(job.copy_to)
            out.mkdir(parents=True, exist_ok=True)
            write_result(ds, out / f"pair_{pair:05d}.nc")
        except (PairsError, OSError) as exc:
            self.events.put(("log", "ERROR", f"{job.process}: cannot copy the result of pair "
                                             f"{pair} to {job.copy_to}: {exc}"))

    def _run_background(self, job: Job, proc: Process) -> None:
        from pairs_cl.images import read_image
        from pairs_cl.preprocess import background_pair

        try:
            entries = proc.input.pairs(check=True)
            good = [e for e in entries if e.ok]
            if not good:
                raise InputError(f"no readable pair in the input of {proc.name!r}")
            job.pairs_total = len(good)
            done = [0]

            def frames(which):
                for e in good:
                    if which == "a":
                        done[0] += 1
                        self.events.put(("local_progress", job, done[0]))
                    yield read_image(e.a if which == "a" else e.b)

            kind = proc.options.get("kind", "min")
            (bg_a, bg_b), _ = background_pair(frames("a"), frames("b"), kind)
            out = Path(proc.output.folder)
            write_background(out, bg_a, bg_b)
        except (PairsError, OSError, ValueError) as exc:
            self.events.put(("failed", job, str(exc)))
            return
        self.events.put(("local_done", job, out))

    def cancel(self, job: Job) -> None:
        if job.kind == "calibration" and job.active:
            job.cancel_requested = True  # seen by the thread that waits for its task
            return
        if job.job_id is None:
            return
        self._cmds.put(lambda: self._call(job, "cancel"))

    def resume(self, job: Job) -> None:
        if job.job_id is None:
            return
        job.finished = None
        self._cmds.put(lambda: self._call(job, "resume"))

    def _call(self, job: Job, what: str) -> None:
        try:
            state = getattr(self.client, what)(job.job_id, timeout=5.0)
        except PairsError as exc:
            self.events.put(("log", "ERROR", f"{job.process}: {what} refused: {exc}"))
            return
        self.events.put(("log", "INFO", f"{job.process}: {what} -> {state}"))
        if what == "resume":
            self.events.put(("resumed", job))

    def fetch(self, job: Job, pair: int) -> None:
        """Ask for the result of one pair; it arrives in :attr:`results` as
        ``(job.key, pair, dataset)`` (or ``(job.key, pair, error text)``)."""
        if job.job_id is None:
            return

        def get():
            try:
                ds = self.client.result(job.job_id, pair, timeout=10.0)
            except (PairsError, DaemonTimeoutError) as exc:
                self.results.put((job.key, pair, str(exc)))
                return
            self.results.put((job.key, pair, ds))

        self._cmds.put(get)

    def wait_idle(self, timeout: float = 60.0, step: float = 0.05) -> bool:
        """Poll until no job is active (for scripts and tests); False at the deadline."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            self.poll()
            if not any(j.active for j in self.jobs):
                return True
            time.sleep(step)
        self.poll()
        return not any(j.active for j in self.jobs)

    def close(self) -> None:
        """Stop the worker and the subscription; jobs on the daemon go on."""
        self._stop.set()
        if self._worker is not threading.current_thread():
            self._worker.join(5.0)
        if self._sub is not None:
            self._sub.close()
            self._sub = None


def write_background(folder: Path, bg_a, bg_b) -> None:
    import tifffile

    from pairs_cl.fileio import atomic_path

    folder.mkdir(parents=True, exist_ok=True)
    for name, img in (("background_a.tif", bg_a), ("background_b.tif", bg_b)):
        with atomic_path(folder / name) as tmp:
            tifffile.imwrite(tmp, np.asarray(img, np.float32))


def _background_images(proc: Process):
    from pairs_cl.images import read_image

    folder = Path(proc.output.folder)
    try:
        return (read_image(folder / "background_a.tif").astype(np.float32),
                read_image(folder / "background_b.tif").astype(np.float32))
    except InputError:
        raise InputError(f"the background of process {proc.name!r} is not computed yet "
                         f"(no {folder / 'background_a.tif'}); run that process first") from None
