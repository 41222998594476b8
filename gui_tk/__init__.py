"""pairs_cl.gui_tk: the Tk desktop front end (``pairs-cl gui``) and the headless runner of
its project files (``pairs-cl run``).

Presenters, without tkinter: :mod:`.project` (the project file), :mod:`.inputs` (which
files make the pairs), :mod:`.form` (the process form), :mod:`.runqueue` (jobs on the
daemon), :mod:`.vis` (what the Vis tab draws), :mod:`.connect` (which daemon).  The Tk
views are in :mod:`.app` and :mod:`.views`.  The engine runs in the daemon, never here:
the front end talks to it through :class:`pairs_cl.daemon.Client` only.
"""

__all__: list[str] = []
