"""Processing a sequence: one warm engine, the next pair read while this one computes.

A reader thread reads (and hashes) the frames of the pairs to do into a bounded queue
(``prefetch`` pairs ahead, so memory stays a few pairs whatever the length); the calling
thread runs the :class:`~pairs_cl.engine.Engine` on them in order; a writer thread writes
each result into the store (:mod:`pairs_cl.store`) as soon as it is done, while the
engine computes the next (a queue of one result). The store is resumable: a
re-run with the same configuration skips the pairs already written.

A frame that cannot be read stops the run with an InputError naming it; the pairs before
it are kept, and a re-run goes on from there.
"""

from __future__ import annotations

import contextlib
import logging
import queue
import threading
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .errors import CancelledError, InputError, QualityWarning

__all__ = ["process_sequence", "SequenceReport", "provenance_attrs", "warn_mostly_invalid",
           "pair_errors"]

log = logging.getLogger(__name__)

_END = object()


@dataclass(frozen=True)
class SequenceReport:
    """What a run did: pairs written now, skipped (already in the store), the time."""

    path: Path
    written: int
    skipped: int
    total: int
    seconds: float
    compute_seconds: float

    @property
    def pairs_per_second(self) -> float:
        return self.written / self.seconds if self.seconds > 0 else float("nan")


def provenance_attrs(sequence, config, scaling=None, dt=None) -> dict:
    """Global attributes recording where a sequence's results come from."""
    from . import __version__

    attrs = {
        "source": f"pairs-cl {__version__} (PIV, iterative multigrid image deformation)",
        "pairs_cl_version": __version__,
        "config": config.to_json(),
        "sequence_source": sequence.source,
        "sequence_pairs": int(sequence.total),
        "scaling": scaling.to_json() if scaling is not None else "",
    }
    if scaling is not None:
        attrs["dt_s"] = scaling.dt
    elif dt is not None:
        attrs["dt_s"] = float(dt)
    return attrs


def _reader(pairs, out: queue.Queue, stop: threading.Event, hashes: bool):
    from .sequence import read_frame
    from .store import frame_record

    try:
        for pair in pairs:
            if stop.is_set():
                return
            h = frame_record(pair, hashes)  # before reading: a change meanwhile shows
            a = read_frame(pair.a)
            b = read_frame(pair.b)
            while not stop.is_set():
                try:
                    out.put((pair, a, b, h), timeout=0.1)
                    break
                except queue.Full:
                    continue
    except BaseException as exc:  # handed to the consumer, raised there
        out.put(exc)
        return
    out.put(_END)


class _Writer:
    """Writes results into the store from its own thread, one pair behind the engine
    (a queue of one: a crash loses at most the pair being written and the one computed)."""

    def __init__(self, store, skipped: int, total: int, progress):
        self.store, self.skipped, self.total, self.progress = store, skipped, total, progress
        self.written = 0
        self.error: BaseException | None = None
        self._q: queue.Queue = queue.Queue(maxsize=1)
        self._thread = threading.Thread(target=self._run, name="pairs-cl-writer", daemon=True)
        self._thread.start()

    def _run(self):
        while True:
            item = self._q.get()
            if item is _END:
                return
            if self.error is not None:
                continue  # drain after a failure
            pair, ds, h = item
            try:
                self.store.write(pair, ds, h)
            except BaseException as exc:
                self.error = exc
                continue
            self.written += 1
            if self.progress is not None:
                self.progress(self.skipped + self.written, self.total)

    def _raise(self):
        if self.error is not None:
            raise self.error

    def put(self, pair, ds, h):
        self._raise()
        self._q.put((pair, ds, h))

    def finish(self):
        """Wait for the pairs queued; raise the error of a failed write."""
        self.close()
        self._raise()

    def close(self):
        if self._thread.is_alive():
            self._q.put(_END)
            self._thread.join()


@contextlib.contextmanager
def pair_errors(pair):
    """The computation of a sequence's ``pair``, in the process or on a Dask worker: an
    InputError (a blank frame...) names the pair and its frames (the engine's own message
    says "frame B", not which of a sequence's files), and the engine's QualityWarning of
    the pair is silenced (:func:`warn_mostly_invalid` says it once, at the end: a long
    run would repeat it, or drop repeats of one text)."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", QualityWarning)
            yield
    except InputError as exc:
        raise InputError(f"pair {pair.index} ({pair.a.name} + {pair.b.name}): {exc}") from None


def warn_mostly_invalid(store, stacklevel: int = 2) -> None:
    """One QualityWarning naming the pairs of ``store`` (a ResultStore) that the engine
    found mostly invalid, at the end of a run (the engine's warning of each pair is
    silenced in a sequence: a long run would repeat it, or drop repeats of one text)."""
    bad = store.mostly_invalid()
    if not bad:
        return
    shown = ", ".join(f"{i} ({name}: {100 * share:.0f} %)" for i, name, share in bad[:5])
    warnings.warn(f"{len(bad)} of {store.done_count} pairs mostly invalid (fewer than half of "
                  f"their vectors passed validation; mostly_invalid = 1 in the store): "
                  f"pair{'s' if len(bad) > 1 else ''} {shown}{' ...' if len(bad) > 5 else ''}",
                  QualityWarning, stacklevel=stacklevel + 1)


@dataclass
class RunStart:
    """A run of a sequence begun: its store (made, or opened to resume), its provenance
    ``attrs``, the pairs left to do and the count of those already done."""

    output: Path
    store: Any
    attrs: dict
    todo: list
    skipped: int
    total: int
    t0: float

    def finish(self, written: int, compute: float) -> SequenceReport:
        """The run's report, after one QualityWarning naming its mostly invalid pairs."""
        warn_mostly_invalid(self.store, stacklevel=3)
        return SequenceReport(self.output, written, self.skipped, self.total,
                              time.perf_counter() - self.t0, compute)


def start_run(sequence, output, config, scaling, dt, progress) -> RunStart:
    """Begin processing ``sequence`` into the store ``output`` (one start for the
    in-process and the Dask runs): the provenance attributes, the store, what is left to
    do; ``progress(skipped, total)`` is called once."""
    from .store import ResultStore

    t0 = time.perf_counter()
    attrs = provenance_attrs(sequence, config, scaling, dt)
    store = ResultStore(output, sequence.pairs, attrs)
    todo = store.todo()
    total = len(sequence)
    skipped = total - len(todo)
    if progress is not None:
        progress(skipped, total)
    return RunStart(Path(output), store, attrs, todo, skipped, total, t0)


def process_sequence(sequence, output, *, config, engine=None, backend: str = "opencl",
                     scaling=None, dt: float | None = None, mask=None, backgrounds=None,
                     progress: Callable[[int, int], None] | None = None, cancel=None,
                     prefetch: int = 2, hashes: bool = True) -> SequenceReport:
    """Process every pair of ``sequence`` into the store ``output``.

    Parameters
    ----------
    sequence : pairs_cl.sequence.Sequence
        The pairs (checked beforehand: :meth:`~pairs_cl.sequence.Sequence.check`).
    output : path
        The Zarr store; an existing one made with the same configuration is resumed.
    config : PIVConfig
        The method.
    engine : Engine, optional
        A warm engine with ``config`` (default: a new one on ``backend``).
    scaling : pairs_cl.units.Scaling or pairs_cl.units.PlaneCalibration, optional
        Adds physical coordinates and ``U``, ``V`` (m/s) to each result.
    progress : callable, optional
        ``progress(done, total)`` after each pair (``done`` counts the skipped ones).
    cancel : threading.Event, optional
        Checked between pairs (and by the engine between passes).
    prefetch : int
        How many pairs the reader may hold ahead of the engine.
    """
    run = start_run(sequence, output, config, scaling, dt, progress)
    if not run.todo:
        return run.finish(0, 0.0)
    store, todo, skipped, total = run.store, run.todo, run.skipped, run.total
    if engine is None:
        from .engine import Engine

        engine = Engine(config, backend=backend)
    q: queue.Queue = queue.Queue(maxsize=max(1, prefetch))
    stop = threading.Event()
    reader = threading.Thread(target=_reader, args=(todo, q, stop, hashes),
                              name="pairs-cl-reader", daemon=True)
    writer = _Writer(store, skipped, total, progress)
    reader.start()
    compute = 0.0
    try:
        while True:
            item = q.get()
            if item is _END:
                break
            if isinstance(item, BaseException):
                raise item
            if cancel is not None and cancel.is_set():
                raise CancelledError(f"cancelled after {writer.written} pair(s); re-run to "
                                     f"resume")
            pair, a, b, h = item
            c0 = time.perf_counter()
            with pair_errors(pair):
                ds = engine.process(a, b, mask=mask, backgrounds=backgrounds, cancel=cancel)
            compute += time.perf_counter() - c0
            del a, b
            if scaling is not None:
                ds = scaling.apply(ds)
            writer.put(pair, ds, h)
        writer.finish()
    finally:
        stop.set()
        writer.close()
        while reader.is_alive():  # unblock a reader waiting on a full queue
            try:
                q.get_nowait()
            except queue.Empty:
                reader.join(0.05)
    return run.finish(writer.written, compute)
