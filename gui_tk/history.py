"""Undo / redo of the settings of a process (what the Process and Output tabs edit).

The history keeps, per process, snapshots of its settings - preset, level, the complete
configuration, the output (folder, px/mm, Δt), the options and the background - taken
after each accepted edit (:meth:`History.note`).  :meth:`History.undo` puts the previous
snapshot back into the process and :meth:`History.redo` the next; a new edit after an
undo drops what could have been redone.  No tkinter here: the window binds Ctrl+Z /
Ctrl+Y to these and reloads its tabs from the process.
"""

from __future__ import annotations

import copy
from typing import Any

from .project import OutputSpec, Process

__all__ = ["History"]


def _state(proc: Process) -> dict[str, Any]:
    return {"preset": proc.preset, "level": proc.level, "config": copy.deepcopy(proc.config),
            "output": proc.output.to_dict(), "options": copy.deepcopy(proc.options),
            "background": proc.background}


def _restore(proc: Process, state: dict[str, Any]) -> None:
    proc.preset, proc.level = state["preset"], state["level"]
    proc.config = copy.deepcopy(state["config"])
    proc.output = OutputSpec.from_dict(state["output"])
    proc.options = copy.deepcopy(state["options"])
    proc.background = state["background"]


class _Stack:
    def __init__(self, proc: Process):
        self.proc = proc
        self.current = _state(proc)
        self.undo: list[dict] = []
        self.redo: list[dict] = []


class History:
    """Per-process undo and redo stacks of at most ``limit`` edits each."""

    def __init__(self, limit: int = 200):
        self.limit = int(limit)
        self._stacks: dict[int, _Stack] = {}

    def _stack(self, proc: Process) -> _Stack:
        st = self._stacks.get(id(proc))
        if st is None or st.proc is not proc:
            st = self._stacks[id(proc)] = _Stack(proc)
        return st

    def track(self, proc: Process) -> None:
        """Start following ``proc`` (its present settings are the first snapshot)."""
        self._stack(proc)

    def note(self, proc: Process) -> bool:
        """After an edit: a snapshot when the settings changed; True when one was taken."""
        st = self._stack(proc)
        now = _state(proc)
        if now == st.current:
            return False
        st.undo.append(st.current)
        del st.undo[:-self.limit]
        st.current = now
        st.redo.clear()
        return True

    def can_undo(self, proc: Process) -> bool:
        return bool(self._stack(proc).undo)

    def can_redo(self, proc: Process) -> bool:
        return bool(self._stack(proc).redo)

    def undo(self, proc: Process) -> bool:
        """Back to the settings before the last edit; False when there is none."""
        st = self._stack(proc)
        self.note(proc)  # an edit not noted yet is undone first
        if not st.undo:
            return False
        st.redo.append(st.current)
        st.current = st.undo.pop()
        _restore(proc, st.current)
        return True

    def redo(self, proc: Process) -> bool:
        """The edit last undone again; False when there is none."""
        st = self._stack(proc)
        if self.note(proc) or not st.redo:
            return False
        st.undo.append(st.current)
        st.current = st.redo.pop()
        _restore(proc, st.current)
        return True

    def forget(self, proc: Process) -> None:
        self._stacks.pop(id(proc), None)
