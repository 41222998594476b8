"""Batch jobs on a Dask cluster: submit_request's ``dask`` (the scheduler's address).

The daemon's job worker drives such a job instead of computing it: it reads each pair's
frames itself (its path rules: inside the allowed directories, through no symlink), sends
them to the cluster as a task, and writes each result that comes back as the pair's
netCDF file, atomically, in the output directory it holds - the same files, events and
states as a job run on the daemon's own engine. The workers hold one warm engine each
(:func:`pairs_cl.distributed.register_engine`, the plugin of ``pairs-cl piv --dask``);
they need neither the frames' file system nor the output's. A few pairs per worker are in
flight at a time (``WINDOW_PER_WORKER``), so memory stays bounded whatever the job's
length, and a cancel takes effect within one poll (the tasks in flight are cancelled on
the cluster; the pairs written stay). A worker that dies loses nothing: Dask runs its
task again elsewhere (``RETRIES``); a pair that fails on the cluster fails alone.

A stereo job (``stereo``) runs the same way: the disparity correction runs once here, on
the daemon's engine (or the plane is read back from the job's state when it is resumed),
its corrected setup is shipped once per worker with the plugin (keyed by a hash of the
configuration and the setup), and each pair's four frames (camera 1 A, B, camera 2 A, B)
are a task on a worker's warm stereo processor; the results are written here, as the
daemon's own 3C files.

Why the daemon reads and writes rather than the workers: the daemon's path checks (and
its result files, which ``result_request`` serves) stay where they are, and a cluster of
machines that do not share the daemon's disks can still do the work; the cost is the
frames' transfer, 4 MB a 1 MPx 16-bit pair.
"""

from __future__ import annotations

import importlib.util
import logging
import re
import threading
import time
from collections.abc import Callable
from typing import Any

from pairs_cl.config import PIVConfig

from .errors import ContentError
from .jobs import (
    DONE,
    PENDING,
    Job,
    JobQueue,
    _load_pair,
    fail_job,
    fail_pair,
    finish_job,
    job_scaling,
    pair_done,
    write_pair,
)
from .protocol import short_repr

__all__ = ["check_dask_spec", "run_dask_job", "CONNECT_TIMEOUT", "WINDOW_PER_WORKER",
           "RETRIES"]

log = logging.getLogger("pairs_cl.daemon.dask")

#: seconds to reach the scheduler before the job fails with ClusterError
CONNECT_TIMEOUT = 10.0
#: pairs in flight per worker (at least 2 in all)
WINDOW_PER_WORKER = 2
#: times a pair's task is run again after its worker died
RETRIES = 2
#: seconds between two looks at the tasks in flight (and at the job's cancel event)
POLL = 0.05

_ADDRESS = re.compile(r"^(tcp|tls)://(\[[0-9a-fA-F:.]+\]|[A-Za-z0-9_.-]+):[0-9]{1,5}$")


def check_dask_spec(spec: Any) -> str:
    """A submit_request's ``dask``: a scheduler address ``tcp://host:port`` (or
    ``tls://``), with the ``distributed`` package installed beside the daemon."""
    if not isinstance(spec, str) or not _ADDRESS.match(spec):
        raise ContentError(f"dask must be a Dask scheduler's address, 'tcp://HOST:PORT' or "
                           f"'tls://HOST:PORT'; got {short_repr(spec)}")
    if importlib.util.find_spec("distributed") is None:
        raise ContentError("dask jobs need the 'distributed' package where the daemon runs: "
                           "pip install 'pairs-cl[distributed]'")
    return spec


def _ename(exc: BaseException) -> str | None:
    """ClusterError for the cluster's own failures (a worker killed too often, a lost
    scheduler); None: the pair's own error, named as in-process."""
    return "ClusterError" if type(exc).__module__.split(".")[0] in ("distributed",
                                                                    "dask") else None


def run_dask_job(job: Job, jobs: JobQueue, engines, publish: Callable[..., None],
                 stopping: threading.Event) -> None:
    """Run one job to its end on the cluster at ``job.dask`` (see the module docstring).
    ``engines`` is the daemon's engine cache: its factory's ``backend`` is the workers'
    backend, its ``dask_factory`` (if any) what the workers make their engines with; a
    stereo job's disparity correction runs on its engine."""
    publish("job_started", {"job_id": job.job_id}, parent=job.parent)
    try:
        from distributed import Client
    except ImportError as exc:
        fail_job(job, jobs, publish, exc, "no distributed", ename="ClusterError")
        return
    try:
        client = Client(job.dask, timeout=CONNECT_TIMEOUT, set_as_default=False)
    except Exception as exc:  # OSError, TimeoutError: nobody there
        fail_job(job, jobs, publish, RuntimeError(
            f"cannot reach the Dask scheduler {job.dask!r} within {CONNECT_TIMEOUT:g} s: "
            f"{exc}"), "connect", ename="ClusterError")
        return
    try:
        _run(job, jobs, engines, publish, stopping, client)
    except Exception as exc:
        fail_job(job, jobs, publish, exc, "on the cluster", ename=_ename(exc))
    finally:
        client.close()


class _Pairs2C:
    """A 2C job's side of the loop: each pair's two frames, its result scaled."""

    cameras = 1
    stereo = None

    def __init__(self, job, jobs):
        self.job, self.roots, self.scaling = job, jobs.roots, job_scaling(job)

    def frames(self, i):
        from .engines import check_frames

        a, b = _load_pair(self.job.pairs[i], self.roots)
        check_frames(a, b, what=f"pair {i}")
        return a, b

    def finish(self, i, ds):
        return self.job.label_result(i, ds if self.scaling is None else self.scaling.apply(ds))


class _PairsStereo:
    """A stereo job's side: the plane found here first, four frames per pair."""

    cameras = 2

    def __init__(self, job, jobs, engines, config):
        from pairs_cl.distributed import StereoWork

        from .stereo_jobs import StereoPairs

        self.pairs = StereoPairs(job, jobs, engines.get(config))
        self.stereo = StereoWork(self.pairs.setup, dt=self.pairs.dt,
                                 w_filter=self.pairs.w_filter, warping=self.pairs.warping)

    def frames(self, i):
        return tuple(self.pairs.images(i))

    def finish(self, i, ds):
        return self.pairs.finish(i, ds)


def _run(job, jobs, engines, publish, stopping, client) -> None:
    from pairs_cl.distributed import register_engine, unregister_engine

    factory = engines.factory
    config = PIVConfig.from_dict(job.config)
    work = _PairsStereo(job, jobs, engines, config) if job.stereo else _Pairs2C(job, jobs)
    backend = getattr(factory, "backend", "opencl")
    name = register_engine(client, config, backend=backend,
                           engine_factory=getattr(factory, "dask_factory", None),
                           stereo=work.stereo)
    try:
        _pairs(job, jobs, publish, stopping, client, work, name, config)
    finally:
        if work.stereo is not None:  # the job's setup leaves the workers, their engines stay
            try:
                unregister_engine(client, name)
            except Exception as exc:  # noqa: BLE001 - a gone scheduler must not fail the job
                log.warning("job %s: the stereo setup was not removed from the cluster: %s",
                            job.job_id, exc)


def _pairs(job, jobs, publish, stopping, client, work, name, config) -> None:
    from pairs_cl.distributed import process_frames

    n_workers = max(1, len(client.scheduler_info().get("workers", {})))
    window = max(2, WINDOW_PER_WORKER * n_workers)
    passes = work.cameras * len(config.pass_schedule())
    todo = iter([i for i in range(job.pairs_total) if job.progress[i] == PENDING])
    pending: dict = {}  # future -> pair index
    t0 = time.perf_counter()

    def stop() -> bool:
        return job.cancel_event.is_set() or stopping.is_set()

    def progress(i: int, done_passes: int) -> None:
        publish("job_progress", {"job_id": job.job_id, "pair": i, "passes_done": done_passes,
                                 "passes_total": passes,
                                 "pairs_done": job.progress.count(DONE),
                                 "pairs_total": job.pairs_total}, parent=job.parent)

    def feed() -> None:
        while len(pending) < window and not stop():
            i = next(todo, None)
            if i is None:
                return
            try:  # read here, by the daemon's rules
                frames = work.frames(i)
            except Exception as exc:
                fail_pair(job, jobs, publish, i, exc)
                continue
            fut = client.submit(process_frames, frames, name, pure=False, retries=RETRIES,
                                key=f"pairs-cl-{job.job_id}-{i}")
            pending[fut] = i
            progress(i, 0)

    feed()
    while pending:
        if stop():
            client.cancel(list(pending))
            break
        ready = [f for f in pending if f.done()]
        if not ready:
            time.sleep(POLL)
            continue
        for fut in ready:
            i = pending.pop(fut)
            try:
                write_pair(job, jobs, i, lambda f=fut, i=i: work.finish(i, f.result()))
            except Exception as exc:
                fail_pair(job, jobs, publish, i, exc, ename=_ename(exc))
                continue
            progress(i, passes)
            pair_done(job, jobs, publish, i)
        feed()
    done = job.progress.count(DONE)
    log.info("job %s on %s: %d pair(s) in %.1f s on %d worker(s)", job.job_id, job.dask,
             done, time.perf_counter() - t0, n_workers)
    finish_job(job, jobs, publish, stopping)
