"""Per-user settings of the window: geometry and recent projects
(``$XDG_CONFIG_HOME/pairs-cl/gui.json``, default ``~/.config/pairs-cl/gui.json``)."""

from __future__ import annotations

import json
import os
from pathlib import Path

from pairs_cl.fileio import atomic_write_text

__all__ = ["Settings", "settings_path"]

_RECENT = 10


def settings_path() -> Path:
    base = os.environ.get("XDG_CONFIG_HOME")
    root = Path(base) if base and os.path.isabs(base) else Path.home() / ".config"
    return root / "pairs-cl" / "gui.json"


class Settings:
    def __init__(self, path: Path | None = None):
        self.path = Path(path) if path is not None else settings_path()
        self.geometry = "1280x720"
        self.recent: list[str] = []
        try:
            data = json.loads(self.path.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            data = {}
        if isinstance(data, dict):
            if isinstance(data.get("geometry"), str):
                self.geometry = data["geometry"]
            if isinstance(data.get("recent"), list):
                self.recent = [str(p) for p in data["recent"]][:_RECENT]

    def add_recent(self, path) -> None:
        p = str(Path(path).absolute())
        self.recent = [p] + [r for r in self.recent if r != p][: _RECENT - 1]

    def save(self) -> None:
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            atomic_write_text(self.path, json.dumps({"geometry": self.geometry,
                                                     "recent": self.recent}, indent=1))
        except OSError:
            pass  # settings are a convenience: never fail the window for them
