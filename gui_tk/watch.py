"""Folder-watch live mode: preview each new pair that an acquisition writes into a folder
(for acquisition programs that only write files).

A worker thread polls the folder every ``poll_s`` seconds and pairs its files by the Input
tab's rule (:meth:`InputSpec.pairs`: the A/B patterns or the numbered template).  A pair
is *complete* when both files exist, are not empty and have kept the same size and
modification time for ``stable_s`` seconds (a camera program still writing a frame
changes its size).  Complete pairs not seen before are read and pushed to the daemon's
live preview (``push(frame_a, frame_b) -> bool``, a :class:`PreviewSession`'s), whose
results the window's :class:`~pairs_cl.gui_tk.live.LiveFeed` shows with the daemon's
counters.  When several complete pairs arrive in one poll, only the newest ``burst`` are
read and pushed; the older ones are counted as *skipped* (the preview shows the present,
as the daemon's own dropping does).  Pairs already in the folder at start are not
previewed unless ``include_existing``.  Memory is bounded: the names seen are kept in a
bounded set, the sizes only of the pairs not complete yet.

No tkinter here: the window reads the counters (:meth:`FolderWatch.text`) in its loop.
"""

from __future__ import annotations

import collections
import threading
import time
from collections.abc import Callable
from pathlib import Path

from pairs_cl.errors import PairsError

from .inputs import InputSpec
from .live import recent_rate

__all__ = ["FolderWatch"]


class FolderWatch:
    def __init__(self, spec: InputSpec, push: Callable[..., bool], *, poll_s: float = 0.25,
                 stable_s: float = 0.3, burst: int = 2, include_existing: bool = False,
                 max_seen: int = 100_000, clock: Callable[[], float] = time.monotonic):
        self.spec = InputSpec.from_dict(spec.to_dict())  # later edits do not move it
        self.spec.count = None  # every pair the folder will hold
        self.push_fn = push
        self.poll_s, self.stable_s, self.burst = float(poll_s), float(stable_s), int(burst)
        self.include_existing = include_existing
        self.clock = clock
        self.found = 0  # complete new pairs
        self.pushed = 0  # sent to the daemon
        self.skipped = 0  # complete but older than the newest of their poll
        self.dropped = 0  # refused by the push (the daemon behind)
        self.errors = 0
        self.last_error = ""
        self.last_pair = ""
        self.state = "off"  # off | watching | waiting (no pair yet) | stopped
        self._seen: set = set()
        self._seen_order: collections.deque = collections.deque()
        self._max_seen = int(max_seen)
        self._pending: dict = {}  # (a, b) -> (signature, since)
        self._times: collections.deque = collections.deque(maxlen=100)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._first = True

    # -- the worker ----------------------------------------------------------------------
    def start(self) -> None:
        """Note the pairs there now (not previewed: a listing, no image read), then poll
        in the worker thread."""
        self.state = "watching"
        if not self.include_existing:
            self.poll_once()
        self._thread = threading.Thread(target=self._run, name="pairs-cl-gui-watch",
                                        daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            self.poll_once()
            self._stop.wait(self.poll_s)

    def _remember(self, key) -> None:
        self._seen.add(key)
        self._seen_order.append(key)
        while len(self._seen_order) > self._max_seen:
            self._seen.discard(self._seen_order.popleft())

    @staticmethod
    def _signature(path: Path):
        st = path.stat()
        return (st.st_size, st.st_mtime_ns)

    def poll_once(self) -> int:
        """One look at the folder (the worker calls it; tests may too); returns how many
        pairs were pushed."""
        try:
            entries = self.spec.pairs()
        except PairsError as exc:  # no file yet, or no pair yet
            self.state, self.last_error = "waiting", str(exc)
            self._first = False
            return 0
        self.state = "watching"
        now = self.clock()
        complete = []
        live = set()
        for e in entries:
            key = (str(e.a), str(e.b))
            if key in self._seen:
                continue
            if self._first and not self.include_existing:
                self._remember(key)
                continue
            try:
                sig = (self._signature(e.a), self._signature(e.b))
            except OSError:  # not there (yet)
                continue
            live.add(key)
            if sig[0][0] == 0 or sig[1][0] == 0:
                self._pending[key] = (sig, now)
                continue
            old = self._pending.get(key)
            if old is None or old[0] != sig:
                self._pending[key] = (sig, now)
                continue
            if now - old[1] >= self.stable_s:
                complete.append((key, e))
        self._first = False
        for key in list(self._pending):  # files that went away
            if key not in live:
                del self._pending[key]
        if not complete:
            return 0
        self.found += len(complete)
        for key, _e in complete:
            self._remember(key)
            self._pending.pop(key, None)
        newest = complete[-self.burst:] if self.burst > 0 else []
        self.skipped += len(complete) - len(newest)
        sent = 0
        for _key, e in newest:
            sent += self._push(e)
        return sent

    def _push(self, entry) -> int:
        from pairs_cl.images import check_pair, read_image

        try:
            a, b = check_pair(read_image(entry.a), read_image(entry.b))
        except (PairsError, OSError, ValueError) as exc:
            self.errors += 1
            self.last_error = f"{entry.a.name} / {entry.b.name}: {exc}"
            return 0
        try:
            ok = bool(self.push_fn(a, b))
        except Exception as exc:  # the daemon gone: say it, keep watching
            self.errors += 1
            self.last_error = f"cannot push {entry.a.name}: {exc}"
            return 0
        self.last_pair = f"{entry.a.name} / {entry.b.name}"
        if not ok:
            self.dropped += 1
            return 0
        self.pushed += 1
        self._times.append(self.clock())
        return 1

    # -- the window's side -----------------------------------------------------------------
    @property
    def rate(self) -> float:
        """Pairs pushed per second over the last few seconds."""
        return recent_rate(self._times, self.clock())

    def text(self) -> str:
        where = Path(self.spec.folder).name or self.spec.folder
        if self.state == "waiting":
            return f"watching {where}/: waiting for pairs ({self.last_error})"
        s = (f"watching {where}/: {self.found} new pairs, pushed {self.pushed} "
             f"({self.rate:.1f}/s), skipped {self.skipped}, refused {self.dropped}")
        if self.errors:
            s += f"; {self.errors} errors ({self.last_error})"
        return s

    def stop(self, timeout: float = 5.0) -> None:
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout)
        self.state = "stopped"
