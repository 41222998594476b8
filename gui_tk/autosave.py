"""Autosave of unsaved projects, so that a killed window loses at most the last interval.

Each modified project is written (atomically) to
``$XDG_STATE_HOME/pairs-cl/gui-autosave/<name>-<hash>.json`` with the file it belongs to;
a clean exit removes them; the next start recovers what is left (:func:`recover`).
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

from pairs_cl.errors import ConfigError
from pairs_cl.fileio import atomic_write_text

from .project import Project
from .runqueue import slug

__all__ = ["autosave_dir", "autosave", "recover", "clear"]


def autosave_dir() -> Path:
    base = os.environ.get("XDG_STATE_HOME")
    root = Path(base) if base and os.path.isabs(base) else Path.home() / ".local" / "state"
    return root / "pairs-cl" / "gui-autosave"


def _name(project: Project) -> str:
    key = str(project.path) if project.path is not None else f"unsaved:{id(project)}"
    return f"{slug(project.name)}-{hashlib.sha1(key.encode()).hexdigest()[:10]}.json"


def autosave(projects, folder: Path | None = None) -> list[Path]:
    """Write the modified projects; returns the files written."""
    folder = folder or autosave_dir()
    written = []
    for p in projects:
        if not p.modified:
            continue
        folder.mkdir(parents=True, exist_ok=True)
        data = {"path": str(p.path) if p.path is not None else None,
                "project": p.to_dict(None)}  # absolute paths: the file may live elsewhere
        path = folder / _name(p)
        atomic_write_text(path, json.dumps(data, indent=1))
        written.append(path)
    return written


def recover(folder: Path | None = None) -> tuple[list[Project], list[str]]:
    """The projects left by a window that did not exit cleanly, and the problems met."""
    folder = folder or autosave_dir()
    projects, problems = [], []
    for f in sorted(folder.glob("*.json")) if folder.is_dir() else []:
        try:
            data = json.loads(f.read_text(encoding="utf-8"))
            proj = Project.from_dict(data["project"], where=f"autosave {str(f)!r}")
        except (OSError, ValueError, KeyError, TypeError, ConfigError) as exc:
            problems.append(f"cannot recover {f.name}: {exc}")
            continue
        proj.path = Path(data["path"]) if data.get("path") else None
        proj.saved_text = None  # modified: not what its file holds
        projects.append(proj)
    return projects, problems


def clear(folder: Path | None = None) -> None:
    folder = folder or autosave_dir()
    for f in folder.glob("*.json") if folder.is_dir() else []:
        f.unlink(missing_ok=True)
