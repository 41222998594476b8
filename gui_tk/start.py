"""``pairs-cl gui``: the window on screen first, the rest after.

The window's modules import matplotlib, the daemon's client and the tabs (over a second of
imports on an idle machine, several under load).  ``main`` opens the Tk window and maps it
with a one-line "starting" note before importing them, then builds the tabs into the same
window; so the window is there at once and fills in when its parts are loaded.
"""

from __future__ import annotations

import os
import sys
import time
import tkinter as tk
from pathlib import Path

__all__ = ["main"]


def main(project=None, *, daemon=None) -> int:
    """``pairs-cl gui [PROJECT]``."""
    t0 = time.monotonic()
    try:
        root = tk.Tk(className="pairs-cl")
    except tk.TclError as exc:
        print(f"pairs-cl gui: error: cannot open a window ({exc}); is DISPLAY set?",
              file=sys.stderr)
        return 2
    from .settings import Settings

    settings = Settings()
    root.title("pairs-cl")
    root.geometry(settings.geometry)
    note = tk.Label(root, text="pairs-cl: starting (loading the tabs)...", anchor="center")
    note.pack(fill="both", expand=True)
    root.update()  # mapped now
    mapped = time.monotonic() - t0

    from .app import App
    from .autosave import autosave_dir

    note.destroy()
    app = App(root, daemon=daemon, autosave_dir=autosave_dir(), settings=settings)
    timing = (f"window mapped {mapped:.2f} s after the start of the GUI, built "
              f"{time.monotonic() - t0:.2f} s after")
    app.log("INFO", timing)
    if os.environ.get("PAIRS_CL_GUI_TIMING"):
        print(f"pairs-cl gui: {timing}", file=sys.stderr, flush=True)
    app.recover()
    if project:
        path = Path(project).expanduser().absolute()
        if not any(p.path == path for p in app.ws.projects):
            app.open_project(project)
    elif not app.ws.projects:
        app.new_project()
    root.mainloop()
    return 0
