"""Tasks: work of the daemon that is not a batch job of image pairs (a calibration), run in
a thread of its own so that neither the shell thread nor the control thread (heartbeat)
ever waits for it.

A task is started by its request (``calibrate_request``), which answers at once with the
task's id; the task reports ``task_progress`` on iopub and ends with ``task_done``,
``task_failed`` or ``task_cancelled``; ``task_result_request`` gives its state and, once
done, its result (``docs/protocol.md``, section 5).  Tasks live in memory only: at most
:data:`MAX_RUNNING` run at a time (a request beyond is refused with ``LimitError``) and the
:data:`KEPT` most recent finished ones are kept for their results.

A cancel is seen by the task between its steps (between two images of a detection); a
step that cannot be interrupted (a model fit) runs on in its thread, but the task is
cancelled at once: what it still produces is dropped, and the thread counts as running
until it ends (so cancelled work cannot pile up beyond :data:`MAX_RUNNING`).
"""

from __future__ import annotations

import logging
import threading
import uuid
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from pairs_cl.errors import PairsError

from .errors import JobStateError, LimitError, NotFound, error_name
from .protocol import short_text, utcnow

__all__ = ["Task", "TaskTable", "TaskCancelled", "MAX_RUNNING", "KEPT"]

log = logging.getLogger("pairs_cl.daemon.tasks")

MAX_RUNNING = 2
KEPT = 16


class TaskCancelled(Exception):
    """Raised by :meth:`Task.check` in the task's thread once it is cancelled."""


@dataclass
class Task:
    task_id: str
    kind: str
    total: int = 0
    done: int = 0
    step: str = ""
    state: str = "running"
    error: dict | None = None
    created: str = field(default_factory=utcnow)
    finished: str | None = None
    parent: dict = field(default_factory=dict, repr=False)
    cancel_event: threading.Event = field(default_factory=threading.Event, repr=False)
    result: tuple | None = field(default=None, repr=False)  # (content, buffers)
    thread: threading.Thread | None = field(default=None, repr=False)

    def check(self) -> None:
        if self.cancel_event.is_set():
            raise TaskCancelled

    def summary(self) -> dict[str, Any]:
        out = {"task_id": self.task_id, "kind": self.kind, "state": self.state,
               "step": self.step, "done": self.done, "total": self.total,
               "created": self.created, "finished": self.finished}
        if self.parent.get("session"):  # 1.5: the client that started it
            out["client"] = self.parent["session"]
        if self.error:
            out["error"] = self.error
        return out


class TaskTable:
    """The tasks of one daemon; thread-safe."""

    def __init__(self, publish: Callable[..., None], *, thread_prefix: str = "pairs-cl-daemon",
                 max_running: int = MAX_RUNNING, kept: int = KEPT):
        self._publish = publish
        self._prefix = thread_prefix
        self.max_running = max_running
        self.kept = kept
        self._lock = threading.Lock()
        self._tasks: OrderedDict[str, Task] = OrderedDict()

    def _alive(self) -> int:
        return sum(1 for t in self._tasks.values()
                   if t.thread is not None and t.thread.is_alive())

    def threads_alive(self) -> int:
        """Task threads still working (a cancelled task's until its step ends)."""
        with self._lock:
            return self._alive()

    def start(self, kind: str, work: Callable[[Task], tuple], *, total: int = 0,
              parent: dict | None = None) -> Task:
        """Run ``work(task) -> (content, buffers)`` in a new thread; returns the task."""
        with self._lock:
            if self._alive() >= self.max_running:
                raise LimitError(f"{self.max_running} tasks are running already (the "
                                 "daemon's limit); wait for one to end or cancel it")
            task = Task(uuid.uuid4().hex[:12], kind, total=total, parent=dict(parent or {}))
            self._tasks[task.task_id] = task
            self._trim()
            task.thread = threading.Thread(target=self._run, args=(task, work), daemon=True,
                                           name=f"{self._prefix}-task-{task.task_id}")
        self._publish("task_started", {"task_id": task.task_id, "kind": kind,
                                       "total": total}, parent=task.parent)
        task.thread.start()
        return task

    def _trim(self) -> None:
        # a cancelled task whose thread is still in a fit stays: _alive() counts it
        finished = [k for k, t in self._tasks.items() if t.state != "running"
                    and not (t.thread is not None and t.thread.is_alive())]
        for k in finished[:max(0, len(finished) - self.kept)]:
            del self._tasks[k]

    def progress(self, task: Task, done: int, total: int | None = None, step: str = "",
                 **extra) -> None:
        """Count the task's progress and publish ``task_progress`` (any thread)."""
        task.check()
        task.done = int(done)
        if total is not None:
            task.total = int(total)
        task.step = step or task.step
        self._publish("task_progress", {"task_id": task.task_id, "kind": task.kind,
                                        "step": task.step, "done": task.done,
                                        "total": task.total, **extra}, parent=task.parent)

    def _run(self, task: Task, work) -> None:
        try:
            result = work(task)
        except TaskCancelled:
            self._cancelled(task)
            return
        except Exception as exc:
            if not isinstance(exc, PairsError):
                log.exception("internal error in task %s (%s)", task.task_id, task.kind)
                evalue = (f"internal error in the daemon ({type(exc).__name__}: {exc}); it "
                          "is logged and the daemon goes on")
            else:
                evalue = short_text(exc)
            self._end(task, "failed", error={"ename": error_name(exc), "evalue": evalue})
            return
        self._end(task, "done", result=result)

    def _cancelled(self, task: Task) -> None:
        with self._lock:
            if task.state != "running":
                return
            task.state, task.finished = "cancelled", utcnow()
        self._publish("task_cancelled", {"task_id": task.task_id, "kind": task.kind},
                      parent=task.parent)

    def _end(self, task: Task, state: str, *, error=None, result=None) -> None:
        with self._lock:
            if task.state != "running":  # cancelled meanwhile: drop what came
                return
            task.state, task.finished = state, utcnow()
            task.error, task.result = error, result
        if state == "done":
            self._publish("task_done", {"task_id": task.task_id, "kind": task.kind},
                          parent=task.parent)
        else:
            self._publish("task_failed", {"task_id": task.task_id, "kind": task.kind,
                                          **error}, parent=task.parent)

    def get(self, task_id: str) -> Task:
        with self._lock:
            task = self._tasks.get(task_id)
        if task is None:
            raise NotFound(f"no task {task_id!r} (tasks are kept in memory, the "
                           f"{self.kept} last finished ones)")
        return task

    def cancel(self, task_id: str) -> str:
        task = self.get(task_id)
        if task.state != "running":
            if task.state == "cancelled":
                return task.state
            raise JobStateError(f"task {task_id} is {task.state} already")
        task.cancel_event.set()
        self._cancelled(task)
        return task.state

    def cancel_all(self) -> None:
        with self._lock:
            running = [t for t in self._tasks.values() if t.state == "running"]
        for t in running:
            t.cancel_event.set()
            self._cancelled(t)

    def summaries(self) -> list[dict]:
        with self._lock:
            return [t.summary() for t in self._tasks.values()]
