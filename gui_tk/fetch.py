"""Requests to the daemon that must not run on the Tk thread (a remote daemon's preview of
a frame, its listing of a folder): one worker thread with its own client does them, the
newest request of each *slot* first, and hands each result to the Tk thread through the
window's queue (``App.post``).

A request that a newer one of the same slot replaces before the worker takes it is never
sent; one already sent still ends, but its ``done`` is told it is stale (``current``
False), so that a preview of a frame the user has since left is cached, never drawn over
the newer one.  No tkinter here: tested without a display.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any

__all__ = ["LatestFetcher"]

Done = Callable[[Any, BaseException | None, bool], None]


class LatestFetcher:
    """``submit(slot, work, done)``: ``work(client)`` in the worker thread, then
    ``done(result, error, current)`` on the Tk thread (``post``)."""

    def __init__(self, make_client: Callable[[], Any], post: Callable[[Callable], None]):
        self._make_client, self._post = make_client, post
        self._cv = threading.Condition()
        self._pending: dict[str, tuple[int, Callable, Done]] = {}
        self._latest: dict[str, int] = {}
        self._token = 0
        self._closed = False
        self._thread: threading.Thread | None = None
        self.sent = 0  # requests the worker ran (for tests and the Log tab)

    def submit(self, slot: str, work: Callable[[Any], Any], done: Done) -> None:
        with self._cv:
            if self._closed:
                return
            self._token += 1
            self._latest[slot] = self._token
            self._pending.pop(slot, None)
            self._pending[slot] = (self._token, work, done)  # to the end: newest last
            if self._thread is None:
                self._thread = threading.Thread(target=self._run, name="gui-fetch",
                                                daemon=True)
                self._thread.start()
            self._cv.notify()

    def current(self, slot: str, token: int) -> bool:
        with self._cv:
            return self._latest.get(slot) == token

    def close(self) -> None:
        """Stop taking requests; the worker ends after the one in flight (not waited
        for) and closes its client."""
        with self._cv:
            self._closed = True
            self._pending.clear()
            self._cv.notify()

    def _run(self) -> None:
        client = None
        try:
            while True:
                with self._cv:
                    while not self._pending and not self._closed:
                        self._cv.wait()
                    if self._closed:
                        return
                    slot = next(reversed(self._pending))  # the newest request first
                    token, work, done = self._pending.pop(slot)
                result, error = None, None
                try:
                    if client is None:
                        client = self._make_client()
                    self.sent += 1
                    result = work(client)
                except Exception as exc:  # handed to done, on the Tk thread
                    error = exc
                self._post(lambda s=slot, t=token, d=done, r=result, e=error:
                           d(r, e, self.current(s, t)))
        finally:
            if client is not None:
                try:
                    client.close()
                except Exception:
                    pass
