"""A sequence on a Dask distributed cluster: pairs are tasks, workers write the store.

Each worker holds one warm engine (its own OpenCL context, made at its first pair and
kept by a worker plugin), reads its pairs' frames itself and writes each result into the
shared Zarr store (:mod:`pairs_cl.store`: a chunk per pair, so workers never write the
same file; ``done`` last). The client only creates the store (from the first pair's
result, so that the grid is the engine's) and waits. A killed worker loses nothing:
Dask runs its unfinished pairs again elsewhere, and a pair it left half-written has
``done = 0`` and is written again, whole, into the same slot; no pair is written twice
into two places. A re-run skips the pairs done.

The store must be on a file system all workers and the client see (NFS, Lustre...);
``dask.distributed.Client("tcp://scheduler:8786")`` points it at a real cluster.

Stereo pairs (four frames: camera 1 A, B, camera 2 A, B) go through the same plugin:
``register_engine(..., stereo=StereoWork(setup, ...))`` ships the job's corrected setup
(the measurement plane the disparity correction found where the job is driven) once per
worker, inside the plugin, whose name is keyed by a hash of the configuration and the
setup; each worker makes one warm :class:`pairs_cl.stereo.process.StereoProcessor` on it
and :func:`process_frames` runs a quadruplet there.
"""

from __future__ import annotations

import time
import uuid
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from distributed import WorkerPlugin

__all__ = ["EnginePlugin", "process_sequence_distributed", "PLUGIN_NAME", "register_engine",
           "process_arrays", "process_frames", "StereoWork", "unregister_engine"]

PLUGIN_NAME = "pairs-cl-engine"


@dataclass(frozen=True)
class StereoWork:
    """What a worker needs to process a job's stereo pairs: the setup (the corrected
    measurement plane) and the :class:`~pairs_cl.stereo.process.StereoProcessor`'s options."""

    setup: Any
    dt: float | None = None
    w_filter: bool | None = None
    warping: bool = False

    def processor(self, engine):
        from .stereo.process import StereoProcessor

        return StereoProcessor(self.setup, engine=engine, dt=self.dt, w_filter=self.w_filter,
                               warping=self.warping)


class EnginePlugin(WorkerPlugin):
    """Worker plugin holding one engine and the open stores of a worker.

    Parameters
    ----------
    config_json : str
        The configuration (``PIVConfig.to_json()``).
    backend : str
        Engine backend.
    engine_factory : callable, optional
        ``engine_factory(config, backend)`` returning an object with ``process(a, b,
        ...)``; default :class:`pairs_cl.engine.Engine`.
    stereo : StereoWork, optional
        Stereo pairs: the worker's processor is a stereo processor on its engine.
    """

    name = PLUGIN_NAME

    def __init__(self, config_json: str, backend: str = "opencl", engine_factory=None,
                 stereo: StereoWork | None = None, *, base: str | None = None,
                 idempotent: bool = False):
        self.config_json = config_json
        self.backend = backend
        self.engine_factory = engine_factory
        self.stereo = stereo
        #: the plugin whose engine this one's stereo processor runs on (one warm engine
        #: per configuration on a worker, whatever the jobs' setups)
        self.base = base
        #: registering it again under its name keeps the worker's (warm) one
        self.idempotent = idempotent
        self.worker = None
        self.engine = None
        self.processor = None
        self.stores: dict = {}

    def setup(self, worker=None):  # the engine is made at the first pair: setup stays quick
        self.worker = worker
        self.engine = self.processor = None
        self.stores = {}

    def teardown(self, worker=None):
        self.engine = self.processor = None
        self.stores = {}

    def process(self, frames):
        """The result of one pair's frames: (a, b), or a stereo pair's (a1, b1, a2, b2)."""
        if self.stereo is None:
            a, b = frames
            return self.get_engine().process(a, b)
        if self.processor is None:
            self.processor = self.stereo.processor(self.get_engine())
        a1, b1, a2, b2 = frames
        return self.processor.process([(a1, b1), (a2, b2)])

    def get_engine(self):
        if self.base is not None:
            return self.worker.plugins[self.base].get_engine()
        if self.engine is None:
            import json

            from .config import PIVConfig

            config = PIVConfig.from_dict(json.loads(self.config_json))
            if self.engine_factory is not None:
                self.engine = self.engine_factory(config, self.backend)
            else:
                from .engine import Engine

                self.engine = Engine(config, backend=self.backend)
        return self.engine

    def get_store(self, path: str, pairs, attrs: dict):
        from .store import ResultStore

        if path not in self.stores:
            self.stores[path] = ResultStore(path, pairs, attrs)
        return self.stores[path]


def register_engine(client, config, *, backend: str = "opencl", engine_factory=None,
                    stereo: StereoWork | None = None) -> str:
    """Give every worker of ``client`` a warm engine of ``config`` (an :class:`EnginePlugin`
    named after the configuration, so engines of several configurations coexist, and
    registered once: a second job of the same one finds its engine warm); returns the
    plugin's name, for :func:`process_frames`. ``stereo``: the workers also hold a stereo
    processor of that setup on that engine (a plugin shipped once per worker, named after
    the engine's and a hash of the setup; :func:`unregister_engine` drops it)."""
    import hashlib
    import pickle

    import cloudpickle

    text = config.to_json()
    digest = hashlib.sha1(text.encode())
    if engine_factory is not None:
        digest.update(cloudpickle.dumps(engine_factory))
    name = f"{PLUGIN_NAME}-{backend}-{digest.hexdigest()[:12]}"
    if engine_factory is not None:
        name += f"-{type(engine_factory).__name__}"
    client.register_plugin(EnginePlugin(text, backend, engine_factory, idempotent=True),
                           name=name)
    if stereo is None:
        return name
    setup_hash = hashlib.sha1(pickle.dumps(stereo, protocol=5)).hexdigest()[:12]
    # one plugin per job (a nonce): two jobs of the same setup on one scheduler must not
    # share a plugin that the first to finish unregisters under the other
    stereo_name = f"{name}-stereo-{setup_hash}-{uuid.uuid4().hex[:8]}"
    client.register_plugin(EnginePlugin(text, backend, engine_factory, stereo, base=name,
                                        idempotent=True), name=stereo_name)
    return stereo_name


def unregister_engine(client, name: str) -> None:
    """Drop a stereo plugin of :func:`register_engine` from the cluster (its setup; the
    workers' engines stay warm)."""
    import contextlib

    with contextlib.suppress(ValueError):  # not there (any more)
        client.unregister_worker_plugin(name)


def process_frames(frames, plugin_name: str):
    """Task: the result of one pair's frames sent as arrays ((a, b), or a stereo pair's
    (a1, b1, a2, b2)), on the worker's warm engine or stereo processor
    (:func:`register_engine`)."""
    from distributed import get_worker

    return get_worker().plugins[plugin_name].process(tuple(frames))


def process_arrays(frame_a, frame_b, plugin_name: str):
    """Task: :func:`process_frames` of a 2C pair."""
    return process_frames((frame_a, frame_b), plugin_name)


def _compute(plugin, pair, scaling_json: str, hashes: bool):
    from .batch import pair_errors
    from .sequence import read_frame
    from .store import frame_record

    engine = plugin.get_engine()
    h = frame_record(pair, hashes)  # before reading: a change meanwhile shows
    a, b = read_frame(pair.a), read_frame(pair.b)
    with pair_errors(pair):
        ds = engine.process(a, b)
    if scaling_json:
        from .units import from_json

        ds = from_json(scaling_json).apply(ds)
    return ds, h


def _first_pair(pair, scaling_json: str, hashes: bool):
    """Task: the result of a pair, returned to the client (which creates the store)."""
    from distributed import get_worker

    plugin = get_worker().plugins[PLUGIN_NAME]
    return _compute(plugin, pair, scaling_json, hashes)


def _pair_task(pair, path: str, all_pairs, attrs: dict, scaling_json: str, hashes: bool):
    """Task: process a pair and write it into the store; returns (pair index, seconds)."""
    from distributed import get_worker

    plugin = get_worker().plugins[PLUGIN_NAME]
    t0 = time.perf_counter()
    ds, h = _compute(plugin, pair, scaling_json, hashes)
    plugin.get_store(path, all_pairs, attrs).write(pair, ds, h)
    return pair.index, time.perf_counter() - t0


def process_sequence_distributed(sequence, output, *, config, client, backend: str = "opencl",
                                 scaling=None, dt: float | None = None, hashes: bool = True,
                                 progress=None, retries: int = 2, engine_factory=None,
                                 timeout: float | None = None):
    """:func:`pairs_cl.batch.process_sequence` on the workers of a ``distributed.Client``.

    The pairs are tasks (each retried ``retries`` times on an error; a worker's death
    re-runs its pairs elsewhere); ``progress(done, total)`` after each pair; ``timeout``
    (s) bounds the wait for all of them. Returns a :class:`pairs_cl.batch.SequenceReport`.
    """
    from distributed import as_completed

    from .batch import start_run

    run = start_run(sequence, output, config, scaling, dt, progress)
    if not run.todo:
        return run.finish(0, 0.0)
    store, todo, skipped, total, attrs = run.store, run.todo, run.skipped, run.total, run.attrs
    client.register_plugin(EnginePlugin(config.to_json(), backend, engine_factory),
                           name=PLUGIN_NAME)
    scaling_json = scaling.to_json() if scaling is not None else ""
    written = 0
    compute = 0.0
    if not Path(output).exists():  # the first result makes the store (the engine's grid)
        ds, h = client.submit(_first_pair, todo[0], scaling_json, hashes, pure=False,
                              retries=retries).result(timeout=timeout)
        store.write(todo[0], ds, h)
        written += 1
        todo = todo[1:]
        if progress is not None:
            progress(skipped + written, total)
    pairs = list(sequence.pairs)
    futures = [client.submit(_pair_task, p, str(output), pairs, attrs, scaling_json, hashes,
                             pure=False, retries=retries) for p in todo]
    try:
        for fut in as_completed(futures, timeout=timeout):
            _, seconds = fut.result()
            written += 1
            compute += seconds
            if progress is not None:
                progress(skipped + written, total)
    except BaseException:
        client.cancel(futures)
        raise
    return run.finish(written, compute)  # the workers' warnings stay on the workers
