"""The live view's feed: every ``preview_result`` the daemon publishes (whoever pushed the
pair: an acquisition program, a camera loop), with the daemon's received / processed /
dropped counters and the rate at which results arrive here.

The subscription thread only unpacks and queues; :meth:`LiveFeed.poll`, called by the
window's loop, keeps the newest result (older ones not yet shown are skipped and counted),
so a slow screen never queues results up.
"""

from __future__ import annotations

import collections
import queue
import threading
import time

from pairs_cl.daemon.client import Client
from pairs_cl.daemon.errors import DaemonError
from pairs_cl.daemon.protocol import unpack_dataset

__all__ = ["LiveFeed"]


class LiveFeed:
    def __init__(self, client: Client):
        self.client = client
        self.events: queue.Queue = queue.Queue(maxsize=1000)
        self.received = self.processed = self.dropped = 0  # the daemon's counters
        self.results = 0  # results that arrived here
        self.skipped = 0  # arrived but replaced by a newer one before being shown
        self.errors = 0
        self.last_error = ""
        self.last_seq = None
        self.compute_s = None
        self.state = "off"  # off | starting | on | failed
        self._times: collections.deque = collections.deque(maxlen=200)
        self._sub = None

    def start(self) -> None:
        """Subscribe in a thread (the daemon acknowledges within a few seconds)."""
        self.state = "starting"

        def go():
            try:
                self._sub = self.client.subscribe(self._on_event, topics=("preview_",))
            except DaemonError as exc:
                self.events.put(("failed", str(exc)))
                return
            self.events.put(("on", ""))

        threading.Thread(target=go, daemon=True, name="pairs-cl-gui-live").start()

    def _on_event(self, msg) -> None:  # subscription thread
        c = msg.content
        if msg.msg_type == "preview_result":
            try:
                ds = unpack_dataset(c["dataset"], msg.buffers).copy(deep=True)
            except (DaemonError, KeyError) as exc:
                item = ("error", f"bad preview result: {exc}", c)
            else:
                item = ("result", ds, c)
        elif msg.msg_type == "preview_error":
            item = ("error", f"{c.get('ename')}: {c.get('evalue')}", c)
        else:
            return
        try:
            self.events.put_nowait(item)
        except queue.Full:
            pass

    def poll(self):
        """Apply what arrived; returns the newest dataset to show, or None."""
        newest = None
        while True:
            try:
                item = self.events.get_nowait()
            except queue.Empty:
                break
            kind = item[0]
            if kind == "on":
                self.state = "on"
                continue
            if kind == "failed":
                self.state, self.last_error = "failed", item[1]
                continue
            c = item[2]
            self.received = int(c.get("received", self.received))
            self.processed = int(c.get("processed", self.processed))
            self.dropped = int(c.get("dropped", self.dropped))
            if kind == "error":
                self.errors += 1
                self.last_error = item[1]
                continue
            self.results += 1
            self._times.append(time.monotonic())
            self.last_seq = c.get("seq")
            self.compute_s = c.get("compute_s")
            if newest is not None:
                self.skipped += 1
            newest = item[1]
        return newest

    @property
    def rate(self) -> float:
        """Results per second over the last few seconds."""
        return recent_rate(self._times, time.monotonic())

    def text(self) -> str:
        if self.state == "starting":
            return "live: subscribing..."
        if self.state == "failed":
            return f"live: {self.last_error}"
        s = (f"live: {self.results} results, {self.rate:.1f}/s; daemon received "
             f"{self.received}, processed {self.processed}, dropped {self.dropped}; "
             f"skipped here {self.skipped}")
        if self.compute_s is not None:
            s += f"; {1000 * float(self.compute_s):.0f} ms per pair"
        if self.errors:
            s += f"; {self.errors} errors ({self.last_error})"
        return s

    def stop(self) -> None:
        if self._sub is not None:
            self._sub.close()
            self._sub = None
        self.state = "off"


def recent_rate(times, now: float, window: float = 5.0) -> float:
    """Events per second among ``times`` (ascending clock readings) of the last ``window``
    seconds before ``now``."""
    t = [x for x in times if x > now - window]
    if len(t) < 2:
        return 0.0
    return (len(t) - 1) / max(t[-1] - t[0], 1e-6)
