"""The daemon tasks (calibrations) this window started and that are still running, so that
closing the window cancels them, and only them, on a local or a remote daemon; and what
the daemon's state says about whose work is still on it.  No tkinter."""

from __future__ import annotations

import threading
import time

from pairs_cl.errors import PairsError

__all__ = ["OwnTasks", "others_work"]


class OwnTasks:
    """A thread-safe set of task ids (the threads that wait for a task add and discard)."""

    def __init__(self):
        self._lock = threading.Lock()
        self._ids: set[str] = set()

    def add(self, task_id: str) -> None:
        with self._lock:
            self._ids.add(task_id)

    def discard(self, task_id: str) -> None:
        with self._lock:
            self._ids.discard(task_id)

    def ids(self) -> list[str]:
        with self._lock:
            return sorted(self._ids)

    def cancel_all(self, client, *, timeout: float = 5.0) -> list[str]:
        """Cancel every task of the set on the daemon (control channel), within
        ``timeout`` s in all; returns one line per task that could not be cancelled."""
        deadline = time.monotonic() + timeout
        problems = []
        for tid in self.ids():
            left = deadline - time.monotonic()
            if left <= 0.05:
                problems.append(f"task {tid}: not cancelled (no time left)")
                continue
            try:
                client.task_cancel(tid, timeout=left)
            except PairsError as exc:
                if getattr(exc, "ename", "") not in ("JobStateError", "NotFound"):  # ended
                    problems.append(f"task {tid}: {getattr(exc, 'evalue', None) or exc}")
                    continue
            self.discard(tid)
        return problems


_ACTIVE_JOB = ("queued", "running")


def others_work(status: dict, heartbeat: dict, me: str) -> tuple[list[str], list[str]]:
    """``(another client's work, this client's jobs)`` still queued or running, one short
    text each, from a ``status_request`` reply and a ``heartbeat_reply``.  A job or task
    without ``client`` (a daemon before protocol 1.5, or a job from before its restart) is
    counted as another client's.  This client's running tasks are not listed: closing the
    window cancels them."""
    others, mine = [], []
    for j in status.get("jobs", []):
        if j.get("state") not in _ACTIVE_JOB:
            continue
        text = f"job {j.get('job_id')} ({j.get('state')})"
        (mine if j.get("client") == me else others).append(text)
    tasks = status.get("tasks")
    if tasks is None:  # a 1.4 daemon: only the count, nobody's
        n = int(heartbeat.get("tasks_running", 0) or 0)
        others += [f"{n} task(s) running"] if n else []
    else:
        others += [f"task {t.get('task_id')} ({t.get('kind')})" for t in tasks
                   if t.get("state") == "running" and t.get("client") != me]
    return others, mine
