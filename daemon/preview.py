"""Live preview: newest pair wins.

An acquisition program pushes pairs as fast as it records.  The receiving thread puts each
pair in a :class:`PreviewSlot` that holds one pair: a pair arriving while another waits
replaces it, and the replaced one is counted as dropped, so nothing queues without bound and
the result published is always of the newest pair.  The preview worker thread
(:func:`run_preview_worker`) takes pairs from the slot, processes them with the preview
configuration and publishes ``preview_result`` events.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pairs_cl.config import PIVConfig
from pairs_cl.errors import CancelledError

from .engines import EngineCache
from .errors import error_name
from .protocol import pack_dataset, short_text

__all__ = ["PreviewItem", "PreviewSlot", "run_preview_worker"]

log = logging.getLogger("pairs_cl.daemon.preview")


@dataclass
class PreviewItem:
    a: np.ndarray
    b: np.ndarray
    parent: dict = field(default_factory=dict)
    seq: int | None = None
    received_at: float = field(default_factory=time.perf_counter)


class PreviewSlot:
    """A one-place mailbox whose newest letter wins; counts what it received, dropped,
    processed and what failed.  Thread-safe."""

    def __init__(self):
        self._cond = threading.Condition()
        self._item: PreviewItem | None = None
        self.received = 0
        self.dropped = 0
        self.processed = 0
        self.errors = 0

    def put(self, item: PreviewItem) -> bool:
        """Offer a pair; True when it replaced a pair not yet processed (dropped)."""
        with self._cond:
            self.received += 1
            replaced = self._item is not None
            if replaced:
                self.dropped += 1
            self._item = item
            self._cond.notify()
            return replaced

    def take(self, timeout: float) -> PreviewItem | None:
        with self._cond:
            if self._item is None:
                self._cond.wait(timeout)
            item, self._item = self._item, None
            return item

    def count_error(self) -> None:
        with self._cond:
            self.errors += 1

    def count_processed(self) -> None:
        with self._cond:
            self.processed += 1

    def stats(self) -> dict[str, int]:
        with self._cond:
            return {"received": self.received, "processed": self.processed,
                    "dropped": self.dropped, "errors": self.errors}


def run_preview_worker(slot: PreviewSlot, engines: EngineCache,
                       get_config: Callable[[], PIVConfig], publish: Callable[..., Any],
                       stopping: threading.Event, poll: float = 0.1) -> None:
    """The preview worker thread: process the newest pair until ``stopping`` is set.

    ``stopping`` is also the engine's cancel hook, so a shutdown never waits for a slow
    preview configuration beyond the pass in progress."""
    try:
        while not stopping.is_set():
            item = slot.take(poll)
            if item is None:
                continue
            seq = {} if item.seq is None else {"seq": item.seq}
            try:
                engine = engines.get(get_config())
                t0 = time.perf_counter()
                ds = engine.process(item.a, item.b, cancel=stopping)
                compute_s = time.perf_counter() - t0
                buffers: list = []
                desc = pack_dataset(ds, buffers)
            except CancelledError:
                break  # the daemon stops
            except Exception as exc:
                slot.count_error()
                ename = error_name(exc)
                if ename == "InternalError":
                    log.exception("preview failed")
                publish("preview_error", {**seq, "ename": ename, "evalue": short_text(exc)},
                        parent=item.parent)
                continue
            slot.count_processed()
            stats = slot.stats()
            publish("preview_result", {**seq, "dataset": desc, "received": stats["received"],
                                       "processed": stats["processed"],
                                       "dropped": stats["dropped"], "compute_s": compute_s},
                    parent=item.parent, buffers=buffers)
    finally:
        engines.clear()
