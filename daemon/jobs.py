"""Batch jobs: a queue persisted on disk, and the worker loop that runs it.

Layout of the state directory (``docs/protocol.md``, section 6)::

    jobs/<job_id>/job.json      the job's mutable state, rewritten atomically on each change
    jobs/<job_id>/pairs.json    its pairs (paths), written once
    jobs/<job_id>/frames/       array jobs: the frames as .npy
    jobs/<job_id>/results/      results, unless the job names another output directory

A pair's result is one netCDF file, written atomically (:func:`write_result_atomic`), so a
daemon that dies loses at most the pair in progress; at restart the jobs are read back and
the unfinished ones queued again, skipping pairs whose result file exists.
"""

from __future__ import annotations

import json
import logging
import os
import re
import shutil
import threading
import time
import uuid
from collections import deque
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pairs_cl.config import PIVConfig
from pairs_cl.errors import CancelledError, PairsError
from pairs_cl.fileio import atomic_path, atomic_write_text, remove_partials

from .engines import EngineCache, check_frames, write_result_atomic
from .errors import JobStateError, LimitError, NotFound, PathError, error_name
from .paths import check_inside, fd_path, held_dir, read_image_at
from .protocol import short_repr, short_text, utcnow

__all__ = ["Job", "JobQueue", "run_worker", "run_job", "STATES", "write_json_atomic"]

log = logging.getLogger("pairs_cl.daemon.jobs")

STATES = ("queued", "running", "done", "failed", "cancelled", "interrupted")
UNFINISHED = ("queued", "running", "interrupted")
# per-pair states, one character each in Job.progress
PENDING, DONE, FAILED = ".", "d", "f"

Publish = Callable[..., None]


def write_json_atomic(path: Path, data: Any) -> None:
    """Write JSON to ``path`` atomically (:func:`pairs_cl.fileio.atomic_write_text`)."""
    atomic_write_text(path, json.dumps(data, indent=1))


# what interrupted writes of the daemon leave: pairs_cl.fileio's ".{name}.{8hex}.part" and
# the ".tmp" / ".tmp.part" of the writers before it
_OUR_RESULT = re.compile(r"^\.pair_\d+\.nc\.[0-9a-f]{8}\.")
_OUR_STATE = re.compile(r"^\.(job|pairs)\.json\.[0-9a-f]{8}\.")
_LEGACY = re.compile(r"^\..+\.[0-9a-f]{8}\.tmp(\.part)?$")


def _remove_leftovers(directory: str | os.PathLike, ours: re.Pattern) -> list[str]:
    """Remove the leftovers of interrupted writes of ours from ``directory`` (opened
    without following symlinks); returns their names."""
    try:
        with held_dir(directory, what="directory") as dfd:
            here = fd_path(dfd)
            names = [p.name for p in remove_partials(here, keep=lambda p: not ours.match(
                p.name))]
            for entry in os.scandir(here):
                if (ours.match(entry.name) and _LEGACY.match(entry.name)
                        and entry.is_file(follow_symlinks=False)):
                    os.unlink(entry.name, dir_fd=dfd)
                    names.append(entry.name)
    except (PathError, OSError) as exc:
        log.warning("cannot clean up %s: %s", directory, exc)
        return []
    return names


@dataclass
class Job:
    """One batch job: pairs of images (paths; array jobs store their frames as .npy)."""

    job_id: str
    config: dict
    pairs: list[list[str]]
    output_dir: str
    name: str = ""
    state: str = "queued"
    progress: str = ""
    failures: list[dict] = field(default_factory=list)
    error: dict | None = None
    created: str = field(default_factory=utcnow)
    started: str | None = None
    finished: str | None = None
    #: a stereo job's options (:mod:`.stereo_jobs`): its pairs are four paths each
    stereo: dict | None = None
    #: physical units applied to every result (``pairs_cl.units`` ``to_json``), or None
    scaling: str | None = None
    #: the Dask scheduler's address when the job runs on a cluster (:mod:`.dask_jobs`)
    dask: str | None = None
    #: each pair's index in the sequence it was selected from (``pairs-cl submit --first
    #: --count --step``; submit_request's optional ``pair_indices``), or None
    indices: list[int] | None = None
    # not persisted
    parent: dict = field(default_factory=dict, repr=False)
    cancel_event: threading.Event = field(default_factory=threading.Event, repr=False)

    def __post_init__(self):
        if not self.progress:
            self.progress = PENDING * len(self.pairs)

    @property
    def pairs_total(self) -> int:
        return len(self.pairs)

    def result_path(self, index: int) -> Path:
        width = max(5, len(str(self.pairs_total - 1)))
        return Path(self.output_dir) / f"pair_{index:0{width}d}.nc"

    def summary(self) -> dict[str, Any]:
        out = {
            "job_id": self.job_id, "name": self.name, "state": self.state,
            "pairs_total": self.pairs_total, "pairs_done": self.progress.count(DONE),
            "pairs_failed": self.progress.count(FAILED), "created": self.created,
            "started": self.started, "finished": self.finished,
            "output_dir": self.output_dir, "failures": self.failures[-20:],
            "kind": "stereo" if self.stereo else "2c",
        }
        if self.parent.get("session"):  # 1.5: who submitted (or last resumed) it
            out["client"] = self.parent["session"]
        if self.dask:
            out["dask"] = self.dask
        if self.scaling:
            out["scaling"] = {k: v for k, v in json.loads(self.scaling).items()
                              if k != "model"}
        if self.stereo and self.stereo.get("disparity_log"):
            out["disparity"] = self.stereo["disparity_log"]
        if self.error:
            out["error"] = self.error
        return out

    def state_dict(self) -> dict[str, Any]:
        return {"job_id": self.job_id, "name": self.name, "state": self.state,
                "config": self.config, "output_dir": self.output_dir,
                "progress": self.progress, "failures": self.failures, "error": self.error,
                "created": self.created, "started": self.started, "finished": self.finished,
                "stereo": self.stereo, "scaling": self.scaling, "dask": self.dask,
                "indices": self.indices}

    def label_result(self, i: int, ds):
        """Pair ``i``'s result with what ``pairs-cl piv`` records of a pair: its frames'
        files (a job of paths) and, given at submit, its index in the sequence (``pair``)."""
        if not self.stereo and not self.arrays:
            ds.attrs.update({"frame_a": self.pairs[i][0], "frame_b": self.pairs[i][1]})
        if self.indices is not None:
            ds.attrs["pair"] = int(self.indices[i])
        return ds

    @property
    def arrays(self) -> bool:
        """Whether the job's frames came as arrays (stored as .npy in its directory)."""
        return bool(self.pairs) and Path(self.pairs[0][0]).parent.name == "frames" and \
            Path(self.pairs[0][0]).parent.parent.name == self.job_id


class JobQueue:
    """The jobs of one daemon, persisted under ``state_dir/jobs``; thread-safe.

    Parameters
    ----------
    state_dir : path
    max_queued : int
        Jobs queued or running at most; :meth:`add` raises :class:`LimitError` beyond.
    resume : bool
        Queue again the jobs that were queued, running or interrupted when the daemon
        stopped (``running`` ones are first marked ``interrupted``).
    """

    def __init__(self, state_dir: str | os.PathLike, *, max_queued: int = 64, resume: bool = True,
                 allowed_dirs: Iterable[str | os.PathLike] | None = None):
        self.root = Path(state_dir).resolve() / "jobs"
        self.root.mkdir(parents=True, exist_ok=True)
        self.roots: tuple[Path, ...] | None = None
        if allowed_dirs is not None:
            self.allow(allowed_dirs)
        self.max_queued = max_queued
        self._lock = threading.Condition()
        self._jobs: dict[str, Job] = {}
        self._queue: deque[str] = deque()
        self.running: Job | None = None
        self._load(resume)

    def allow(self, allowed_dirs: Iterable[str | os.PathLike]) -> None:
        """Where the worker may read and write: the jobs' own directories and
        ``allowed_dirs`` (checked again where each file is opened).  Without it (the
        default) only the no-symlink rule of :mod:`paths` applies."""
        self.roots = (self.root, *(Path(d).resolve() for d in allowed_dirs))

    # -- persistence ------------------------------------------------------------------
    def job_dir(self, job_id: str) -> Path:
        return self.root / job_id

    def _save(self, job: Job) -> None:
        write_json_atomic(self.job_dir(job.job_id) / "job.json", job.state_dict())

    def _load(self, resume: bool) -> None:
        entries = []
        for d in sorted(self.root.iterdir()):
            try:
                state = json.loads((d / "job.json").read_text(encoding="utf-8"))
                pairs = json.loads((d / "pairs.json").read_text(encoding="utf-8"))
                job = Job(job_id=state["job_id"], config=state["config"], pairs=pairs,
                          output_dir=state["output_dir"], name=state.get("name", ""),
                          state=state["state"], progress=state["progress"],
                          failures=state.get("failures", []), error=state.get("error"),
                          created=state["created"], started=state.get("started"),
                          finished=state.get("finished"), stereo=state.get("stereo"),
                          scaling=state.get("scaling"), dask=state.get("dask"),
                          indices=state.get("indices"))
                if len(job.progress) != len(pairs) or job.state not in STATES:
                    raise ValueError("inconsistent job state")
            except (OSError, ValueError, KeyError, TypeError) as exc:
                if d.is_dir():
                    log.warning("ignoring job directory %s: %s", d, exc)
                continue
            entries.append(job)
        entries.sort(key=lambda j: j.created)
        for job in entries:
            self._remove_leftovers(job)
            if job.state == "running":
                job.state = "interrupted"
            if job.state in UNFINISHED:
                self._reconcile(job)
                if resume:
                    job.state = "queued"
                    self._queue.append(job.job_id)
                else:
                    job.state = "interrupted"
                self._save(job)
            self._jobs[job.job_id] = job
        if entries:
            log.info("read %d job(s) from %s; %d queued", len(entries), self.root,
                     len(self._queue))

    def _remove_leftovers(self, job: Job) -> None:
        """Remove what interrupted writes left of the job's files (a daemon killed while it
        wrote), so that its directories hold complete files only."""
        removed = _remove_leftovers(self.job_dir(job.job_id), _OUR_STATE)
        if Path(job.output_dir).is_dir():
            removed += _remove_leftovers(job.output_dir, _OUR_RESULT)
        if removed:
            log.info("job %s: removed %d leftover(s) of interrupted writes: %s", job.job_id,
                     len(removed), ", ".join(sorted(removed)[:5]))

    @staticmethod
    def _reconcile(job: Job) -> None:
        """Trust the files: a pair is done exactly when its result file exists."""
        prog = list(job.progress)
        for i in range(job.pairs_total):
            exists = job.result_path(i).exists()
            if exists:
                prog[i] = DONE
            elif prog[i] == DONE:
                prog[i] = PENDING
        job.progress = "".join(prog)

    # -- commands ----------------------------------------------------------------------
    def new_id(self) -> str:
        return time.strftime("%Y%m%d-%H%M%S-") + uuid.uuid4().hex[:8]

    def add(self, *, config: PIVConfig, pairs: list[list[str]] | None = None,
            frames: list[tuple[np.ndarray, np.ndarray]] | None = None,
            output_dir: str | None = None, name: str = "", parent: dict | None = None,
            job_id: str | None = None, stereo: dict | None = None,
            scaling: str | None = None, dask: str | None = None,
            indices: list[int] | None = None) -> Job:
        """Create a job (paths or frames; a ``stereo`` job: four paths per pair), persist it
        and queue it."""
        if stereo is not None and (frames is not None or any(len(p) != 4 for p in pairs)):
            raise ValueError("a stereo job takes pairs of four image paths")
        with self._lock:
            active = len(self._queue) + (self.running is not None)
            if active >= self.max_queued:
                raise LimitError(f"{active} jobs are queued or running; the limit is "
                                 f"{self.max_queued} (max_queued_jobs); wait or cancel some")
        job_id = job_id or self.new_id()
        jdir = self.job_dir(job_id)
        jdir.mkdir(parents=True)
        try:
            if frames is not None:
                fdir = jdir / "frames"
                fdir.mkdir()
                pairs = []
                for i, (a, b) in enumerate(frames):
                    pa, pb = fdir / f"{i:05d}_a.npy", fdir / f"{i:05d}_b.npy"
                    for path, arr in ((pa, a), (pb, b)):
                        with atomic_path(path) as tmp, open(tmp, "wb") as f:
                            np.save(f, np.asarray(arr), allow_pickle=False)
                    pairs.append([str(pa), str(pb)])
            out = Path(output_dir) if output_dir else jdir / "results"
            out.mkdir(parents=True, exist_ok=True)
            job = Job(job_id=job_id, config=config.to_dict(), pairs=[list(p) for p in pairs],
                      output_dir=str(out), name=name, parent=dict(parent or {}),
                      stereo=None if stereo is None else dict(stereo), scaling=scaling,
                      dask=dask, indices=None if indices is None else list(indices))
            write_json_atomic(jdir / "pairs.json", job.pairs)
            self._save(job)
        except BaseException:
            shutil.rmtree(jdir, ignore_errors=True)
            raise
        with self._lock:
            self._jobs[job_id] = job
            self._queue.append(job_id)
            self._lock.notify_all()
        return job

    def output_dir_user(self, output_dir: str) -> str | None:
        """The id of an unfinished job writing into ``output_dir``, if any."""
        with self._lock:
            for j in self._jobs.values():
                if j.output_dir == output_dir and j.state in UNFINISHED:
                    return j.job_id
        return None

    def get(self, job_id: str) -> Job:
        with self._lock:
            job = self._jobs.get(job_id) if isinstance(job_id, str) else None
            if job is None:
                raise NotFound(f"no job {short_repr(job_id)}; status_request lists the jobs")
            return job

    def summaries(self) -> list[dict]:
        with self._lock:
            return [j.summary() for j in self._jobs.values()]

    def summary(self, job_id: str) -> dict:
        with self._lock:
            return self.get(job_id).summary()

    @property
    def queued(self) -> int:
        with self._lock:
            return len(self._queue)

    def cancel(self, job_id: str) -> str:
        """Cancel a queued job at once, or ask a running job to stop between passes."""
        with self._lock:
            job = self.get(job_id)
            if job.state == "queued":
                self._queue.remove(job_id)
                job.state, job.finished = "cancelled", utcnow()
                self._save(job)
            elif job.state == "running":
                job.cancel_event.set()
            return job.state

    def resume(self, job_id: str, parent: dict | None = None) -> str:
        with self._lock:
            job = self.get(job_id)
            if job.state not in ("cancelled", "failed", "interrupted"):
                raise JobStateError(f"job {job_id} is {job.state}; only cancelled, failed or "
                                    "interrupted jobs can be resumed")
            active = len(self._queue) + (self.running is not None)
            if active >= self.max_queued:
                raise LimitError(f"{active} jobs are queued or running; the limit is "
                                 f"{self.max_queued} (max_queued_jobs)")
            job.progress = job.progress.replace(FAILED, PENDING)
            self._reconcile(job)
            job.state, job.error, job.finished = "queued", None, None
            job.failures = []
            job.cancel_event = threading.Event()
            job.parent = dict(parent or {})
            self._save(job)
            self._queue.append(job_id)
            self._lock.notify_all()
            return job.state

    def forget(self, job_id: str, *, delete_results: bool = False) -> None:
        with self._lock:
            job = self.get(job_id)
            if job.state in ("queued", "running"):
                raise JobStateError(f"job {job_id} is {job.state}; cancel it first")
            del self._jobs[job_id]
        jdir = self.job_dir(job_id)
        out = Path(job.output_dir)
        if delete_results and out.is_relative_to(jdir):
            shutil.rmtree(jdir, ignore_errors=True)
        else:
            # keep results that live in the job's directory: remove the rest only
            for p in (jdir / "job.json", jdir / "pairs.json"):
                p.unlink(missing_ok=True)
            shutil.rmtree(jdir / "frames", ignore_errors=True)
            if not out.is_relative_to(jdir):
                shutil.rmtree(jdir, ignore_errors=True)

    # -- the worker's side ---------------------------------------------------------------
    def take(self, timeout: float) -> Job | None:
        """The next queued job, marked running; None after ``timeout`` s without one."""
        with self._lock:
            if not self._queue:
                self._lock.wait(timeout)
            if not self._queue:
                return None
            job = self._jobs[self._queue.popleft()]
            job.state, job.started = "running", utcnow()
            self.running = job
            self._save(job)
            return job

    def update(self, job: Job, **changes) -> None:
        with self._lock:
            for k, v in changes.items():
                setattr(job, k, v)
            if job.state in ("done", "failed", "cancelled", "interrupted"):
                if self.running is job:
                    self.running = None
                job.finished = job.finished or utcnow()
            self._save(job)

    def set_pair(self, job: Job, index: int, mark: str, failure: dict | None = None) -> None:
        with self._lock:
            job.progress = job.progress[:index] + mark + job.progress[index + 1:]
            if failure:
                job.failures.append(failure)
            self._save(job)

    def cancel_running(self) -> None:
        with self._lock:
            if self.running is not None:
                self.running.cancel_event.set()


def _load_pair(paths: list[str], roots) -> tuple[np.ndarray, np.ndarray]:
    """The two frames, each read where it is (:func:`paths.read_image_at`): inside the
    job's roots, through no symlink."""
    a, b = (read_image_at(p, roots, what=f"image {'ab'[k]}") for k, p in enumerate(paths))
    return a, b


def job_scaling(job: Job):
    """The job's physical scaling (:mod:`pairs_cl.units`), or None."""
    if not job.scaling:
        return None
    from pairs_cl.units import from_json

    return from_json(job.scaling)


def _pair_processor(job: Job, jobs: JobQueue, engines: EngineCache):
    """``process(i, progress, cancel) -> Dataset`` for the pairs of ``job`` (a 2C pair, or
    a stereo pair of four images whose measurement plane is found first)."""
    engine = engines.get(PIVConfig.from_dict(job.config))
    if job.stereo:
        from .stereo_jobs import StereoPairs

        return StereoPairs(job, jobs, engine)
    scaling = job_scaling(job)

    def process(i, progress, cancel):
        a, b = _load_pair(job.pairs[i], jobs.roots)
        check_frames(a, b, what=f"pair {i}")
        ds = engine.process(a, b, progress=progress, cancel=cancel)
        return job.label_result(i, ds if scaling is None else scaling.apply(ds))

    return process


def run_job(job: Job, jobs: JobQueue, engines: EngineCache, publish: Publish,
            stopping: threading.Event) -> None:
    """Run one job to its end (done, failed, cancelled or interrupted): on this thread's
    engine, or on a Dask cluster for a job with ``dask`` (:mod:`.dask_jobs`)."""
    if job.dask:
        from .dask_jobs import run_dask_job

        return run_dask_job(job, jobs, engines, publish, stopping)
    parent = job.parent
    publish("job_started", {"job_id": job.job_id}, parent=parent)
    try:
        process = _pair_processor(job, jobs, engines)
    except Exception as exc:
        fail_job(job, jobs, publish, exc, "cannot build the engine")
        return
    total = job.pairs_total
    for i in range(total):
        if job.progress[i] != PENDING:
            continue
        if job.cancel_event.is_set() or stopping.is_set():
            break
        done_before = job.progress.count(DONE)

        def progress(done_passes, total_passes, _i=i, _done=done_before):
            publish("job_progress", {"job_id": job.job_id, "pair": _i,
                                     "passes_done": int(done_passes),
                                     "passes_total": int(total_passes),
                                     "pairs_done": _done, "pairs_total": total}, parent=parent)

        try:
            write_pair(job, jobs, i, lambda _i=i: process(_i, progress, job.cancel_event))
        except CancelledError:
            break
        except Exception as exc:
            fail_pair(job, jobs, publish, i, exc)
            continue
        pair_done(job, jobs, publish, i)
    finish_job(job, jobs, publish, stopping)


def fail_job(job: Job, jobs: JobQueue, publish: Publish, exc: BaseException,
             what: str, ename: str | None = None) -> None:
    """The job failed before its pairs (``what`` for the log of an internal error)."""
    err = {"ename": ename or error_name(exc), "evalue": short_text(exc)}
    if err["ename"] == "InternalError":
        log.exception("job %s: %s", job.job_id, what)
    jobs.update(job, state="failed", error=err)
    publish("job_failed", {"job_id": job.job_id, **err}, parent=job.parent)


def write_pair(job: Job, jobs: JobQueue, i: int, compute: Callable[[], Any]) -> None:
    """``compute()``'s result written as pair ``i``'s file: the output directory is held
    first (one swapped for a symlink is refused before anything is read), and the result
    goes into the directory held, atomically."""
    if jobs.roots is not None:
        check_inside(job.output_dir, jobs.roots, what="output_dir")
    with held_dir(job.output_dir, what="output_dir") as out:
        ds = compute()
        write_result_atomic(ds, fd_path(out) / job.result_path(i).name)


def pair_done(job: Job, jobs: JobQueue, publish: Publish, i: int) -> None:
    jobs.set_pair(job, i, DONE)
    publish("job_pair_done", {"job_id": job.job_id, "pair": i, "path": str(job.result_path(i))},
            parent=job.parent)


def fail_pair(job: Job, jobs: JobQueue, publish: Publish, i: int, exc: BaseException,
              ename: str | None = None) -> None:
    """Pair ``i`` failed: marked, said in the job's failures and an event."""
    if ename is None:
        ename = error_name(exc)
        if not isinstance(exc, (PairsError, OSError)):
            log.error("job %s pair %d failed", job.job_id, i, exc_info=exc)
            ename = "InternalError"
    failure = {"pair": i, "ename": ename, "evalue": short_text(exc)}
    jobs.set_pair(job, i, FAILED, failure)
    publish("job_pair_done", {"job_id": job.job_id, **failure}, parent=job.parent)


def finish_job(job: Job, jobs: JobQueue, publish: Publish, stopping: threading.Event) -> None:
    """The job's end state after its loop: done, or cancelled/interrupted with pairs left."""
    parent, total = job.parent, job.pairs_total
    if PENDING in job.progress:
        state = "interrupted" if stopping.is_set() else "cancelled"
        jobs.update(job, state=state)
        publish("job_cancelled", {"job_id": job.job_id, "state": state}, parent=parent)
        log.info("job %s %s after %d of %d pairs", job.job_id, state,
                 job.progress.count(DONE), total)
    else:
        jobs.update(job, state="done")
        publish("job_done", {"job_id": job.job_id, "pairs_done": job.progress.count(DONE),
                             "pairs_failed": job.progress.count(FAILED)}, parent=parent)


def run_worker(jobs: JobQueue, engines: EngineCache, publish: Publish,
               stopping: threading.Event, poll: float = 0.1) -> None:
    """The job worker thread: take jobs and run them until ``stopping`` is set."""
    while not stopping.is_set():
        job = jobs.take(poll)
        if job is None:
            continue
        try:
            run_job(job, jobs, engines, publish, stopping)
        except Exception as exc:  # a bug: the job fails, the worker goes on
            log.exception("job %s: internal error", job.job_id)
            err = {"ename": "InternalError", "evalue": short_text(exc)}
            jobs.update(job, state="failed", error=err)
            publish("job_failed", {"job_id": job.job_id, **err}, parent=job.parent)
    engines.clear()
