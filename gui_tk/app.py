"""The main window: project and process trees, the Input / Output / Process / Log / Vis
tabs, the run queue and the status bar.

Threads: the connection to the daemon is made in a worker thread; the run queue's worker
and the client's subscription thread put what they receive into queues; MTF curves come
from the daemon (mtf_request).  Only the Tk thread touches widgets: :meth:`App._tick`,
scheduled with ``root.after``, drains the queues (:meth:`App.post` hands it a callable).
"""

from __future__ import annotations

import queue
import threading
import time
import tkinter as tk
import traceback
from pathlib import Path
from tkinter import filedialog, messagebox, simpledialog, ttk

from pairs_cl.errors import ConfigError, InputError, PairsError

from .connect import Connection, connect, terminate_local_daemon
from .history import History
from .owntasks import OwnTasks, others_work
from .project import Process, Project, Workspace
from .runqueue import Job, RunQueue
from .settings import Settings
from .views import InputTab, LogTab, OutputTab, ProcessTab, Tooltip, VisTab
from .views_calvi import CalViTab
from .views_stereo import StereoTab

__all__ = ["App", "Heartbeat", "main"]

_TICK_MS = 40
# connect() may take 90 s to start a daemon (its --wait-timeout 60 s + 30 s)
_CONNECT_WAIT_S = 100.0
_AUTOSAVE_MS = 30_000
# the longer side of a daemon's preview of a frame this machine cannot read (image_request)
_REMOTE_PREVIEW_PX = 2048


class Heartbeat:
    """A periodic ``after(period)`` callback that records how late each call was (ms)."""

    def __init__(self, root, period_ms: int = 10):
        self.root, self.period = root, period_ms
        self.late_ms: list[float] = []
        self._next = None
        self._id = None

    def start(self):
        self._next = time.perf_counter() + self.period / 1000
        self._id = self.root.after(self.period, self._beat)

    def _beat(self):
        now = time.perf_counter()
        self.late_ms.append(max(0.0, (now - self._next) * 1000))
        self._next = now + self.period / 1000
        self._id = self.root.after(self.period, self._beat)

    def stop(self):
        if self._id is not None:
            self.root.after_cancel(self._id)
            self._id = None

    def stats(self) -> dict:
        import numpy as np

        a = np.asarray(self.late_ms or [0.0])
        worst = np.argsort(a)[::-1][:3]
        return {"n": int(a.size), "p50_ms": float(np.percentile(a, 50)),
                "p99_ms": float(np.percentile(a, 99)), "max_ms": float(a.max()),
                # the three latest beats and where they came (index of the beat)
                "worst": [[int(i), round(float(a[i]), 1)] for i in worst]}


class _LazyTab(ttk.Frame):
    """A notebook page whose tab is built the first time it is shown or used (the CalVi
    tab imports the calibration module, scipy.optimize: seconds at start-up under load)."""

    def __init__(self, parent, app, cls):
        super().__init__(parent)
        self._app, self._cls, self._tab, self._loaded = app, cls, None, None

    @property
    def tab(self):
        if self._tab is None:
            self._tab = self._cls(self, self._app)
            self._tab.pack(fill="both", expand=True)
            if self._loaded is not None:
                self._tab.load(*self._loaded)
        return self._tab

    @property
    def built(self) -> bool:
        return self._tab is not None

    def load(self, project, process):
        self._loaded = (project, process)
        if self._tab is not None:
            self._tab.load(project, process)

    def close(self):  # an unbuilt tab has nothing to close (and is not built for it)
        if self._tab is not None:
            getattr(self._tab, "close", lambda: None)()

    def __getattr__(self, name):  # everything else is the tab's
        if name.startswith("_"):
            raise AttributeError(name)
        return getattr(self.tab, name)


class App:
    """The window.  ``daemon``: a connection file (default: the user's daemon, started when
    none answers, unless ``start_daemon`` is false)."""

    def __init__(self, root: tk.Tk, *, daemon=None, start_daemon: bool = True,
                 settings: Settings | None = None, mtf: bool = True,
                 autosave_dir: Path | None = None):
        self.root = root
        self.mtf_enabled = mtf
        self.autosave_dir = autosave_dir  # None: no autosave (tests, scripts)
        self.settings = settings or Settings()
        self.ws = Workspace()
        self.history = History()
        self.project: Project | None = None
        self.process: Process | None = None
        self.conn: Connection | None = None
        self.rq: RunQueue | None = None
        self._posted: queue.Queue = queue.Queue()
        self._log_seen = 0
        self._jobs_shown: dict[int, tuple] = {}
        self._frames: dict = {}
        self._shapes: dict = {}  # input spec (JSON) -> first frame's (h, w), or None
        self._listed: dict = {}  # (slot, folders) -> (listings, error): a fetch's answer
        self._known_listings: dict = {}  # folder -> the daemon's last listing of it
        self.own_tasks = OwnTasks()  # the daemon tasks this window started (CalVi)
        self.live = None  # LiveFeed while the live preview is on
        self.watch = None  # FolderWatch while the folder-watch mode is on
        self._watch_pv: dict = {}
        self._lost = False  # the daemon stopped answering
        self._closing = False
        self._pending_log: list = []
        root.title("pairs-cl")
        root.report_callback_exception = self._callback_error
        root.geometry(self.settings.geometry)
        root.minsize(900, 560)
        root.protocol("WM_DELETE_WINDOW", self.quit)
        self._build()
        self._bind_keys()
        self.status("connecting to the daemon...")
        self._connection_made: tuple = (None, None)  # (conn, rq) as the thread made them
        self._connector = threading.Thread(target=self._connect, args=(daemon, start_daemon),
                                           daemon=True, name="pairs-cl-gui-connect")
        # the connection (which may start a daemon process) and the MTF worker process
        # wait until the window is on screen: at start they would compete with the
        # window's own imports for the cores
        self._ready = False
        self._pending_mtf = None
        self._tick_id = root.after(_TICK_MS, self._tick)
        root.after(150, self._on_shown)
        if autosave_dir is not None:
            root.after(_AUTOSAVE_MS, self._autosave)

    # -- building ----------------------------------------------------------------------
    def _build(self):
        root = self.root
        self._build_menu()
        self.statusbar = ttk.Frame(root, relief="sunken", padding=(4, 1))
        self.statusbar.pack(side="bottom", fill="x")
        self.status_daemon = ttk.Label(self.statusbar, text="")
        self.status_daemon.pack(side="left")
        self.status_jobs = ttk.Label(self.statusbar, text="")
        self.status_jobs.pack(side="right")
        main = ttk.PanedWindow(root, orient="horizontal")
        main.pack(fill="both", expand=True)
        left = ttk.Frame(main, padding=4)
        main.add(left, weight=0)
        ttk.Label(left, text="Projects").pack(anchor="w")
        self.proj_tree = ttk.Treeview(left, show="tree", height=4, selectmode="browse")
        self.proj_tree.pack(fill="x")
        self.proj_tree.bind("<<TreeviewSelect>>", lambda _e: self._project_selected())
        bar = ttk.Frame(left)
        bar.pack(fill="x", pady=2)
        for text, cmd, tip in (("New", self.new_project, "New project (Ctrl+N)"),
                               ("Open", self.open_project, "Open a project file (Ctrl+O)"),
                               ("Save", self.save_project, "Save the project (Ctrl+S)")):
            b = ttk.Button(bar, text=text, width=6, command=cmd)
            b.pack(side="left")
            Tooltip(b, tip)
        ttk.Label(left, text="Processes").pack(anchor="w", pady=(6, 0))
        self.proc_tree = ttk.Treeview(left, columns=("kind",), show="tree headings",
                                      height=7, selectmode="browse")
        self.proc_tree.heading("#0", text="name")
        self.proc_tree.heading("kind", text="kind")
        self.proc_tree.column("#0", width=150)
        self.proc_tree.column("kind", width=110)
        self.proc_tree.tag_configure("off", foreground="#999999")
        self.proc_tree.pack(fill="both", expand=True)
        self.proc_tree.bind("<<TreeviewSelect>>", lambda _e: self._process_selected())
        grid = ttk.Frame(left)
        grid.pack(fill="x", pady=2)
        buttons = (("+ Background", lambda: self.add_process("background"),
                    "Add a minimum-background pre-processing"),
                   ("+ PIV", lambda: self.add_process("piv"), "Add a 2C PIV process"),
                   ("+ Calibration", lambda: self.add_process("calibration"),
                    "Add a calibration process (CalVi tab)"),
                   ("+ Stereo", lambda: self.add_process("stereo"),
                    "Add a stereo PIV process (Stereo tab)"),
                   ("Copy", self.copy_process, "Copy the process"),
                   ("Rename", self.rename_process, "Rename the process (F2)"),
                   ("On/Off", self.toggle_process, "Enable or disable the process"),
                   ("Remove", self.remove_process, "Remove the process"))
        for i, (text, cmd, tip) in enumerate(buttons):
            b = ttk.Button(grid, text=text, command=cmd)
            b.grid(row=i // 2, column=i % 2, sticky="we", padx=1, pady=1)
            Tooltip(b, tip)
        grid.columnconfigure(0, weight=1)
        grid.columnconfigure(1, weight=1)
        right = ttk.PanedWindow(main, orient="vertical")
        main.add(right, weight=1)
        self.nb = ttk.Notebook(right)
        self.tabs = {}
        for name, cls in (("Input", InputTab), ("Output", OutputTab), ("Process", ProcessTab),
                          ("Log", LogTab), ("Vis", VisTab), ("CalVi", CalViTab),
                          ("Stereo", StereoTab)):
            tab = _LazyTab(self.nb, self, cls) if name == "CalVi" else cls(self.nb, self)
            self.nb.add(tab, text=name, underline=0)
            self.tabs[name] = tab
        self.nb.bind("<<NotebookTabChanged>>", lambda _e: self._build_shown_tab())
        right.add(self.nb, weight=1)
        qf = ttk.Frame(right, padding=(4, 2))
        right.add(qf, weight=0)
        qbar = ttk.Frame(qf)
        qbar.pack(fill="x")
        ttk.Label(qbar, text="Run queue").pack(side="left")
        for text, cmd, tip in (("Run", self.run_selected, "Run the selected process (F5)"),
                               ("Run all", self.run_all, "Run every enabled process of the "
                                                         "project in order (Shift+F5)"),
                               ("Cancel", self.cancel_job, "Cancel the selected job (Ctrl+.)"),
                               ("Resume", self.resume_job, "Resume a cancelled, failed or "
                                                           "interrupted job"),
                               ("Show", self.show_job, "Show the job's results in Vis")):
            b = ttk.Button(qbar, text=text, command=cmd)
            b.pack(side="left", padx=2)
            Tooltip(b, tip)
        self.queue_tree = ttk.Treeview(qf, columns=("state", "progress", "error"),
                                       show="tree headings", height=4, selectmode="browse")
        self.queue_tree.heading("#0", text="process")
        self.queue_tree.heading("state", text="state")
        self.queue_tree.heading("progress", text="progress")
        self.queue_tree.heading("error", text="failed pairs / error")
        self.queue_tree.column("#0", width=170)
        self.queue_tree.column("state", width=130)
        self.queue_tree.column("progress", width=280)
        self.queue_tree.column("error", width=320)
        self.queue_tree.tag_configure("failed", foreground="#b00020")
        self.queue_tree.pack(fill="x")

    def _build_menu(self):
        m = tk.Menu(self.root)
        f = tk.Menu(m, tearoff=False)
        f.add_command(label="New project", accelerator="Ctrl+N", command=self.new_project)
        f.add_command(label="Open...", accelerator="Ctrl+O", command=self.open_project)
        self.recent_menu = tk.Menu(f, tearoff=False)
        f.add_cascade(label="Open recent", menu=self.recent_menu)
        f.add_command(label="Save", accelerator="Ctrl+S", command=self.save_project)
        f.add_command(label="Save as...", command=lambda: self.save_project(ask=True))
        f.add_command(label="Close project", command=self.close_project)
        f.add_separator()
        f.add_command(label="Quit", accelerator="Ctrl+Q", command=self.quit)
        m.add_cascade(label="File", menu=f)
        e = tk.Menu(m, tearoff=False)
        e.add_command(label="Undo setting", accelerator="Ctrl+Z", command=self.undo)
        e.add_command(label="Redo setting", accelerator="Ctrl+Y", command=self.redo)
        m.add_cascade(label="Edit", menu=e)
        p = tk.Menu(m, tearoff=False)
        p.add_command(label="Add minimum background",
                      command=lambda: self.add_process("background"))
        p.add_command(label="Add 2C PIV", command=lambda: self.add_process("piv"))
        p.add_command(label="Add calibration", command=lambda: self.add_process("calibration"))
        p.add_command(label="Add stereo PIV", command=lambda: self.add_process("stereo"))
        p.add_command(label="Copy", command=self.copy_process)
        p.add_command(label="Rename...", accelerator="F2", command=self.rename_process)
        p.add_command(label="Enable / disable", command=self.toggle_process)
        p.add_command(label="Remove", command=self.remove_process)
        m.add_cascade(label="Process", menu=p)
        r = tk.Menu(m, tearoff=False)
        r.add_command(label="Run process", accelerator="F5", command=self.run_selected)
        r.add_command(label="Run all enabled", accelerator="Shift+F5", command=self.run_all)
        r.add_command(label="Cancel job", accelerator="Ctrl+.", command=self.cancel_job)
        r.add_command(label="Resume job", command=self.resume_job)
        m.add_cascade(label="Run", menu=r)
        self.root.configure(menu=m)
        self._fill_recent()

    def _fill_recent(self):
        self.recent_menu.delete(0, "end")
        for path in self.settings.recent:
            self.recent_menu.add_command(label=path, command=lambda p=path: self.open_project(p))

    def _build_shown_tab(self):
        shown = self.nb.nametowidget(self.nb.select()) if self.nb.select() else None
        if isinstance(shown, _LazyTab) and not shown.built:
            shown.tab  # noqa: B018 (builds it)

    def _bind_keys(self):
        r = self.root
        r.bind("<Control-n>", lambda _e: self.new_project())
        r.bind("<Control-o>", lambda _e: self.open_project())
        r.bind("<Control-s>", lambda _e: self.save_project())
        r.bind("<Control-q>", lambda _e: self.quit())
        r.bind("<F5>", lambda _e: self.run_selected())
        r.bind("<Shift-F5>", lambda _e: self.run_all())
        r.bind("<Control-period>", lambda _e: self.cancel_job())
        r.bind("<F2>", lambda _e: self.rename_process())
        for key in ("<Control-z>", "<Control-Z>"):
            r.bind(key, lambda _e: self.undo())
        for key in ("<Control-y>", "<Control-Y>", "<Control-Shift-z>", "<Control-Shift-Z>"):
            r.bind(key, lambda _e: self.redo())
        for i, name in enumerate(self.tabs, start=1):
            r.bind(f"<Alt-Key-{i}>", lambda _e, n=name: self.nb.select(self.tabs[n]))

        def arrows(delta):
            def go(e):
                if self.nb.select() == str(self.tabs["Vis"]) and not isinstance(
                        e.widget, (tk.Entry, ttk.Entry)):
                    self.tabs["Vis"].step(delta)
            return go

        r.bind("<Left>", arrows(-1))
        r.bind("<Right>", arrows(1))

        def flip(e):
            if self.nb.select() == str(self.tabs["Vis"]) and not isinstance(
                    e.widget, (tk.Entry, ttk.Entry)):
                vis = self.tabs["Vis"]
                vis.frame_b.set(not vis.frame_b.get())
                vis.redraw()

        r.bind("<KeyPress-b>", flip)

    def _autosave(self):
        from .autosave import autosave

        try:
            autosave(self.ws.projects, self.autosave_dir)
        except OSError as exc:
            self.log("WARNING", f"autosave failed: {exc}")
        if not self._closing:
            self.root.after(_AUTOSAVE_MS, self._autosave)

    def recover(self) -> int:
        """Open the projects a window that did not exit cleanly left; returns how many."""
        from .autosave import clear, recover

        if self.autosave_dir is None:
            return 0
        projects, problems = recover(self.autosave_dir)
        for text in problems:
            self.log("WARNING", text)
        for proj in projects:
            try:
                self.ws.add(proj)
            except ConfigError as exc:
                self.log("WARNING", f"not recovered: {exc}")
                continue
            self.log("WARNING", f"recovered unsaved project {proj.name!r} from the last "
                                f"session (file {proj.path or 'not saved yet'}); save it to "
                                "keep it")
        clear(self.autosave_dir)
        if self.ws.projects:
            self.set_project(self.ws.projects[-1])
            self.status(f"recovered {len(projects)} unsaved project(s) of the last session "
                        "(see the Log tab)")
        return len(projects)

    def _on_shown(self):
        self._ready = True
        self._connector.start()
        if self._pending_mtf is not None:
            args, done = self._pending_mtf
            self._pending_mtf = None
            self.compute_mtf(*args, done=done)

    # -- threads -> Tk ------------------------------------------------------------------
    def post(self, fn) -> None:
        """Run ``fn()`` on the Tk thread (callable from any thread); dropped once the
        window is shut down (a worker finishing late)."""
        posted = self.__dict__.get("_posted")
        if posted is not None:
            posted.put(fn)

    def _connect(self, daemon, start):
        allow = sorted({str(Path.home())} | {str(Path(f).parent)
                                             for pr in self.ws.projects
                                             for p in pr.processes
                                             for f in sum(p.read_locations(), [])})
        try:
            conn = connect(daemon, start=start, allow_dirs=allow)
        except (PairsError, OSError) as exc:
            msg = str(exc)
            self.post(lambda: self._connected(None, None, msg))
            return
        # known to shutdown() from here on, even if the queue below fails or the posted
        # _connected never runs (the window closed first): a daemon we started is stopped
        self._connection_made = (conn, None)
        try:
            rq = RunQueue(conn.client, own_tasks=self.own_tasks)
        except (PairsError, OSError) as exc:
            msg = str(exc)
            self.post(lambda: self._connected(None, None, msg))
            return
        self._connection_made = (conn, rq)
        self.post(lambda: self._connected(conn, rq, ""))

    def _connected(self, conn, rq, err):
        if self._closing:
            return
        if conn is None:
            self.status(f"no daemon: {err}", error=True)
            self.log("ERROR", f"no daemon: {err}")
            return
        self.conn, self.rq = conn, rq
        self.status(f"connected to the {conn.description}")
        self.log("INFO", f"connected to the {conn.description}")
        for name in ("Input", "Stereo"):  # a folder only the daemon can list: now it can
            tab = self.tabs.get(name)
            proc = getattr(tab, "process", None)
            if proc is not None and proc.input.folder and \
                    not self.folder_here(proc.input.folder):
                tab.refresh()

    def _tick(self):
        try:
            for _ in range(200):
                try:
                    fn = self._posted.get_nowait()
                except queue.Empty:
                    break
                fn()
            if self.rq is not None:
                changed = self.rq.poll()
                if len(self.rq.log) > self._log_seen or self._log_seen > len(self.rq.log):
                    new = self.rq.log[self._log_seen:] if self._log_seen <= len(
                        self.rq.log) else self.rq.log
                    self._log_seen = len(self.rq.log)
                    self.tabs["Log"].add(new)
                if changed:
                    self._show_queue()
                if not self.rq.daemon_alive and not self._lost:
                    self._lost = True
                    self.status(f"lost the daemon: {self.rq.daemon_error}; its jobs stop "
                                "until it runs again", error=True)
                elif self._lost and self.rq.daemon_alive:
                    self._lost = False
                    self.status(f"connected to the {self.conn.description}")
                while True:
                    try:
                        key, pair, ds = self.rq.results.get_nowait()
                    except queue.Empty:
                        break
                    self.tabs["Vis"].got(key, pair, ds)
            if self.live is not None:
                ds = self.live.poll()
                if ds is not None:
                    self.tabs["Vis"].show_live(ds, self.live)
                text = self.live.text()
                if self.watch is not None:
                    text = self.watch.text() + "\n" + text
                self.tabs["Vis"].message.configure(text=text, foreground="")
        finally:
            if not self._closing:
                self._tick_id = self.root.after(_TICK_MS, self._tick)

    def _callback_error(self, exc, val, tb):
        """A bug in a callback: say so in the window and the Log tab, keep working."""
        text = "".join(traceback.format_exception_only(exc, val)).strip()
        self.log("ERROR", f"internal error: {text} (please report; details in the log)")
        self.log("DEBUG", "".join(traceback.format_exception(exc, val, tb)))
        self.status(f"internal error: {text}", error=True)

    # -- status, log --------------------------------------------------------------------
    def status(self, text: str, *, error: bool = False) -> None:
        self.status_daemon.configure(text=text, foreground="#b00020" if error else "")

    def log(self, level: str, text: str) -> None:
        from .runqueue import LogLine

        line = LogLine(time.time(), level, text)
        if self.rq is not None:
            self.rq.log.append(line)  # shown by the next tick, in order
        else:
            self.tabs["Log"].add([line])

    # -- projects -----------------------------------------------------------------------
    def _refresh_trees(self):
        t = self.proj_tree
        t.delete(*t.get_children())
        for i, p in enumerate(self.ws.projects):
            mark = " *" if p.modified else ""
            t.insert("", "end", iid=str(i), text=f"{p.name}{mark}")
        if self.project in self.ws.projects:
            t.selection_set(str(self.ws.projects.index(self.project)))
        self._refresh_processes()

    def _refresh_processes(self):
        t = self.proc_tree
        t.delete(*t.get_children())
        if self.project is None:
            return
        for i, p in enumerate(self.project.processes):
            t.insert("", "end", iid=str(i), text=p.name + ("" if p.enabled else " (off)"),
                     values=(p.kind_name,), tags=() if p.enabled else ("off",))
        if self.process in self.project.processes:
            iid = str(self.project.processes.index(self.process))
            if t.selection() != (iid,):
                t.selection_set(iid)

    def _project_selected(self):
        sel = self.proj_tree.selection()
        if not sel:
            return
        proj = self.ws.projects[int(sel[0])]
        if proj is not self.project:
            self.project = proj
            self.process = proj.processes[0] if proj.processes else None
            self._refresh_processes()
            self._load_tabs()

    def _process_selected(self):
        sel = self.proc_tree.selection()
        if not sel or self.project is None:
            return
        proc = self.project.processes[int(sel[0])]
        if proc is not self.process:
            self.process = proc
            self._load_tabs()

    def _load_tabs(self):
        if self.process is None:
            return
        self.history.track(self.process)
        for tab in self.tabs.values():
            tab.load(self.project, self.process)

    def set_project(self, project: Project):
        self.project = project
        self.process = project.processes[0] if project.processes else None
        self._refresh_trees()
        self._load_tabs()

    def new_project(self, name: str | None = None) -> Project:
        proj = Project.new(name or f"Project {len(self.ws.projects) + 1}")
        proj.add_process("piv")
        self.ws.add(proj)
        self.set_project(proj)
        return proj

    def open_project(self, path=None) -> Project | None:
        if path is None:
            path = filedialog.askopenfilename(parent=self.root, filetypes=[
                ("pairs-cl projects", "*.json"), ("all files", "*")])
            if not path:
                return None
        try:
            proj = self.ws.open(path)
        except PairsError as exc:
            self.error(str(exc))
            return None
        self.settings.add_recent(proj.path)
        self._fill_recent()
        self.set_project(proj)
        self.log("INFO", f"opened {proj.path}")
        return proj

    def save_project(self, path=None, *, ask: bool = False) -> Path | None:
        proj = self.project
        if proj is None:
            return None
        if path is None and (ask or proj.path is None):
            path = filedialog.asksaveasfilename(parent=self.root, defaultextension=".json",
                                                initialfile=f"{proj.name}.pairs.json")
            if not path:
                return None
        try:
            saved = proj.save(path)
        except (PairsError, OSError) as exc:
            self.error(f"cannot save the project: {exc}")
            return None
        self.settings.add_recent(saved)
        self._fill_recent()
        self._refresh_trees()
        self.log("INFO", f"saved {saved}")
        return saved

    def close_project(self):
        if self.project is None:
            return
        self.ws.close(self.project)
        self.project = self.ws.projects[0] if self.ws.projects else None
        self.process = self.project.processes[0] if self.project and \
            self.project.processes else None
        self._refresh_trees()
        self._load_tabs()

    def changed(self):
        """A tab changed the current process: mark the project modified (and keep the
        settings for undo)."""
        if self.process is not None:
            self.history.note(self.process)
        self._refresh_trees()

    def undo(self) -> bool:
        """Ctrl+Z: the current process's settings before its last edit."""
        return self._history_step("undo")

    def redo(self) -> bool:
        """Ctrl+Y: the edit last undone, again."""
        return self._history_step("redo")

    def _history_step(self, what: str) -> bool:
        proc = self.process
        if proc is None:
            return False
        if not getattr(self.history, what)(proc):
            self.status(f"nothing to {what} for {proc.name}")
            return False
        self._load_tabs()
        self._refresh_trees()
        self.status(f"{what}: {proc.name} settings")
        return True

    # -- processes ----------------------------------------------------------------------
    def add_process(self, kind: str) -> Process | None:
        if self.project is None:
            self.new_project()
        proc = self.project.add_process(kind)
        if self.process is not None:  # same images and output folder as the selected one
            proc.input = type(self.process.input).from_dict(self.process.input.to_dict())
            proc.output.folder = self.process.output.folder
        if kind == "piv":
            bgs = [p.name for p in self.project.processes if p.kind == "background"]
            proc.background = bgs[-1] if bgs else None
        if kind == "stereo":  # the project's calibration, when it has one
            cals = [p.name for p in self.project.processes if p.kind == "calibration"]
            if cals:
                proc.options = {**proc.options, "calibration_process": cals[-1]}
        self.process = proc
        self._refresh_trees()
        self._load_tabs()
        return proc

    def copy_process(self):
        if self.process is not None:
            self.process = self.project.copy_process(self.process.name)
            self._refresh_trees()
            self._load_tabs()

    def rename_process(self, new: str | None = None):
        if self.process is None:
            return
        if new is None:
            new = simpledialog.askstring("Rename", "New name of the process",
                                         initialvalue=self.process.name, parent=self.root)
            if not new:
                return
        try:
            self.project.rename_process(self.process.name, new)
        except ConfigError as exc:
            self.error(str(exc))
        self._refresh_trees()

    def toggle_process(self):
        if self.process is not None:
            self.process.enabled = not self.process.enabled
            self._refresh_trees()

    def remove_process(self):
        if self.process is not None:
            i = self.project.processes.index(self.process)
            self.project.remove_process(self.process.name)
            procs = self.project.processes
            self.process = procs[min(i, len(procs) - 1)] if procs else None
            self._refresh_trees()
            self._load_tabs()

    def find_process(self, job: Job) -> Process | None:
        for proj in self.ws.projects:
            if proj.name == job.project:
                for p in proj.processes:
                    if p.name == job.process:
                        return p
        return None

    # -- running ------------------------------------------------------------------------
    def _need_queue(self) -> bool:
        if self.rq is None:
            self.error("not connected to a daemon yet (see the status bar)")
            return False
        return True

    def run_selected(self) -> Job | None:
        if self.process is None or not self._need_queue():
            return None
        return self._submit(self.process)

    def run_all(self) -> list[Job]:
        if self.project is None or not self._need_queue():
            return []
        jobs = [self._submit(p) for p in self.project.processes if p.enabled]
        return [j for j in jobs if j is not None]

    def _submit(self, proc: Process) -> Job | None:
        """Queue ``proc``; refused (None) while a field of its form holds a value the
        configuration refused: the run would not be what the screen shows."""
        form = self.tabs["Process"].form
        if proc.kind in ("piv", "stereo") and form is not None and form.process is proc and \
                form.blocking():
            self.error(f"cannot run {proc.name}: " + "; ".join(form.blocking()))
            return None
        job = self.rq.submit(self.project, proc)
        self._show_queue()
        return job

    def _selected_job(self) -> Job | None:
        if self.rq is None:
            return None
        sel = self.queue_tree.selection()
        if sel:
            for j in self.rq.jobs:
                if str(j.key) == sel[0]:
                    return j
        active = [j for j in self.rq.jobs if j.active]
        return active[-1] if active else (self.rq.jobs[-1] if self.rq.jobs else None)

    def cancel_job(self, job: Job | None = None):
        job = job or self._selected_job()
        if job is not None and self.rq is not None:
            self.rq.cancel(job)

    def resume_job(self, job: Job | None = None):
        job = job or self._selected_job()
        if job is not None and self.rq is not None:
            self.rq.resume(job)

    def show_job(self, job: Job | None = None):
        job = job or self._selected_job()
        if job is not None:
            self.nb.select(self.tabs["Vis"])
            self.tabs["Vis"].show_pair(job.written[-1] if job.written else 0, job)

    def queue_jobs(self) -> list[Job]:
        return list(self.rq.jobs) if self.rq is not None else []

    def _show_queue(self):
        t = self.queue_tree
        vis = self.tabs["Vis"]
        for job in self.rq.jobs:
            fails = "; ".join(f"pair {p}: {m}" for p, m in job.failures[:3])
            row = (job.shown_state, job.progress_text(), job.error or fails)
            iid = str(job.key)
            if not t.exists(iid):
                t.insert("", "end", iid=iid, text=f"#{job.key} {job.process}", values=row)
            elif self._jobs_shown.get(job.key, (None,))[0] != row:
                t.item(iid, values=row)
            t.item(iid, tags=("failed",) if job.shown_state == "failed" or job.failures else ())
            old = self._jobs_shown.get(job.key, (None, 0))
            if len(job.written) > old[1]:
                vis.pair_written(job, job.written[-1])
            self._jobs_shown[job.key] = (row, len(job.written))
        active = [j for j in self.rq.jobs if j.active]
        self.status_jobs.configure(text=f"{len(active)} job(s) active" if active else "idle")
        vis.set_jobs(self.rq.jobs)

    def set_live(self, on: bool) -> None:
        """Start or stop the live preview (the Vis tab's checkbox)."""
        from .live import LiveFeed

        if on and self.live is None:
            if self.conn is None:
                self.error("not connected to a daemon yet (see the status bar)")
                self.tabs["Vis"].live.set(False)
                return
            self.live = LiveFeed(self.conn.client)
            self.live.start()
            self.tabs["Vis"].follow.set(False)
            self.log("INFO", "live preview on")
        elif not on and self.live is not None:
            if self.watch is not None:  # nothing would show what it pushes
                self.tabs["Vis"].watch.set(False)
                self.set_watch(False)
            self.live.stop()
            self.live = None
            self.log("INFO", "live preview off")

    def set_watch(self, on: bool) -> None:
        """Start or stop the folder-watch live mode (the Vis tab's checkbox): each new pair
        written into the current process's input folder is pushed to the daemon's preview
        (with the process's configuration) and shown by the live preview."""
        from .watch import FolderWatch

        vis = self.tabs["Vis"]
        if on and self.watch is None:
            if self.conn is None:
                self.error("not connected to a daemon yet (see the status bar)")
                vis.watch.set(False)
                return
            proc = self.process
            if proc is None or proc.kind != "piv" or not proc.input.folder:
                self.error("folder watch: select a PIV process with an input folder "
                           "(Input tab) first")
                vis.watch.set(False)
                return
            if self.live is None:
                vis.live.set(True)
                self.set_live(True)
            client, config, holder = self.conn.client, dict(proc.config), {}

            def push(a, b):  # in the watch thread: the session is made there, once
                pv = holder.get("pv")
                if pv is None:
                    pv = holder["pv"] = client.preview(None, config=config)
                return pv.push(a, b)

            self.watch = FolderWatch(proc.input, push)
            self._watch_pv = holder
            self.watch.start()
            self.log("INFO", f"folder watch on: {proc.input.folder} (pairs as the Input "
                             "tab makes them)")
        elif not on and self.watch is not None:
            self.watch.stop()
            pv = self._watch_pv.get("pv")
            if pv is not None:
                pv.close()
            self.watch, self._watch_pv = None, {}
            self.log("INFO", "folder watch off")

    def fetch(self, job: Job, pair: int):
        if self.rq is not None:
            self.rq.fetch(job, pair)

    # -- images ---------------------------------------------------------------------------
    def read_frame(self, path):
        """A frame for display (cached), or None when it cannot be read: read here when
        this machine can (:meth:`read_local`), else asked of the daemon (``image_request``:
        a remote daemon's paths are not this machine's), waiting for its answer on the
        calling thread; the tabs' previews use :meth:`frame_later` instead, which does
        not."""
        key = str(path)
        if key in self._frames:
            return self._frames[key]
        try:
            img = self.read_local(path)
        except (PairsError, OSError):
            img = self._daemon_frame(path)
            if img is None and self.conn is None:
                return None  # not known yet: the daemon may read it once connected
        return self._keep_frame(key, img)

    #: False: :meth:`frame_later` waits for the daemon on the Tk thread (the control of
    #: tests/gui/test_gui_remote_preview.py)
    fetch_in_background = True

    def frame_later(self, path, *, slot: str, then) -> tuple:
        """``(frame, loading)``: the frame when it is cached or this machine reads it
        (``loading`` False; None when no one can); else ``(None, True)`` and the daemon's
        preview is fetched in a worker thread (:class:`~.fetch.LatestFetcher`), cached,
        and ``then()`` called on the Tk thread, unless a newer request of the same
        ``slot`` (a tab's preview) came meanwhile."""
        key = str(path)
        retry = self.__dict__.setdefault("_frame_retry", {})
        if key in retry and time.monotonic() > retry[key]:  # a timeout's None expires
            retry.pop(key)
            self._frames.pop(key, None)
        if key in self._frames:
            return self._frames[key], False
        try:
            return self._keep_frame(key, self.read_local(path)), False
        except (PairsError, OSError):
            pass
        if self.conn is None:
            return None, False
        if not self.fetch_in_background:
            return self.read_frame(path), False
        wanted = self.__dict__.setdefault("_frame_wanted", {})
        if wanted.get(slot) == key:
            return None, True  # already on its way for this view: no second request

        def done(img, error, current):
            if current:
                wanted.pop(slot, None)
            if error is not None:
                self.log("WARNING", f"preview of {path}: "
                                    f"{getattr(error, 'evalue', None) or error}")
                img = None
                # what the daemon refuses stays unreadable; a timeout or a lost
                # connection is asked again after 10 s (not at once: no retry loop)
                if getattr(error, "ename", None) not in ("PathError", "ContentError",
                                                         "LimitError", "NotFound"):
                    retry[key] = time.monotonic() + 10.0
            self._keep_frame(key, img)
            if current and not self._closing:
                then()

        wanted[slot] = key
        self._fetcher().submit(slot, lambda client: self._fetch_frame(client, path), done)
        return None, True

    def list_later(self, folder, *, slot: str, then) -> None:
        """The daemon's listing of ``folder`` (``list_request``) fetched in the worker
        thread; ``then(listing, error)`` on the Tk thread (``listing``: name ->
        ``{"size", "mtime"}``) unless a newer request of ``slot`` came meanwhile."""
        def done(files, error, current):
            if current and not self._closing:
                then(None if error is not None else
                     {f["name"]: f for f in files}, error)

        self._fetcher().submit(slot, lambda client: client.list_dir(str(folder)), done)

    @staticmethod
    def folder_here(folder) -> bool:
        """Whether this machine can list ``folder`` itself (else its daemon may:
        :meth:`remote_listings`)."""
        from . import inputs

        return inputs.folder_here(folder)

    #: False: the tabs list only this machine's folders (the control of the tests)
    remote_listing = True

    def remote_listings(self, folders, *, slot: str, then) -> tuple:
        """``(listings, loading)`` of those ``folders`` that this machine cannot list
        (:meth:`folder_here`), as the daemon lists them (``list_request``, in the worker
        thread): ``listings`` maps each such folder to its files (name -> ``{"size",
        "mtime"}``); ``{}`` when every folder is here, or there is no daemon (this
        machine's rules then apply, with their own errors).  While the daemon is asked,
        ``(None, True)``, and ``then()`` on the Tk thread once it answers (unless a newer
        request of ``slot`` came meanwhile); that call gets the answer (once: a later
        call asks again).  InputError when the daemon cannot list one."""
        away = tuple(sorted({str(Path(f).expanduser()) for f in folders
                             if f and not self.folder_here(f)}))
        if not away or self.conn is None or not self.remote_listing:
            return {}, False
        key = (slot, away)
        if key in self._listed:
            listings, error = self._listed.pop(key)
            if error is not None:
                raise InputError(f"the daemon cannot list {', '.join(map(repr, away))}: "
                                 f"{getattr(error, 'evalue', None) or error}")
            return listings, False

        def work(client):
            return {f: {e["name"]: e for e in client.list_dir(f, timeout=30.0)} for f in away}

        def done(listings, error, current):
            if listings:
                self._known_listings.update(listings)
                while len(self._known_listings) > 16:
                    self._known_listings.pop(next(iter(self._known_listings)))
            if current and not self._closing:
                self._listed[key] = (listings, error)
                while len(self._listed) > 8:
                    self._listed.pop(next(iter(self._listed)))
                then()

        self._fetcher().submit(slot, work, done)
        return None, True

    def known_listing(self, spec):
        """The daemon's last listing of ``spec``'s folder when this machine cannot list
        it (None: list it here)."""
        key = spec.folder_key()
        if not key or self.folder_here(key):
            return None
        return self._known_listings.get(key)

    def _pairs(self, proc):
        """The frame pairs of ``proc``'s input (a folder only the daemon lists: from its
        last listing), or None."""
        if proc is None:
            return None
        try:
            return proc.input.pairs(listing=self.known_listing(proc.input))
        except PairsError:
            return None

    def _fetcher(self):
        from pairs_cl.daemon import Client

        from .fetch import LatestFetcher

        f = self.__dict__.get("_fetch")
        if f is None:
            cf = self.conn.connection_file
            # its own sockets (in its own thread): the window's client may be busy
            f = self._fetch = LatestFetcher(lambda: Client(cf, timeout=10.0), self.post)
        return f

    def _keep_frame(self, key, img):
        if img is not None and img.ndim == 3:
            img = img.mean(axis=2)
        self._frames[key] = img
        # at most 16 frames and 256 MB (a daemon's preview of a large frame is blown up)
        while len(self._frames) > 16 or (len(self._frames) > 1 and sum(
                getattr(v, "nbytes", 0) for v in self._frames.values()) > 256 * 2**20):
            self._frames.pop(next(iter(self._frames)))
        return img

    @staticmethod
    def read_local(path):
        """The frame at ``path`` on this machine (``pairs_cl.images.read_image``); raises
        when this machine cannot read it."""
        from pairs_cl.images import read_image

        return read_image(path)

    def _daemon_frame(self, path):
        """The daemon's preview of ``path`` (:meth:`_fetch_frame`), asked on the calling
        thread; None (with a line in the Log tab) when the daemon cannot read it either,
        or there is no daemon."""
        from pairs_cl.daemon import Client

        if self.conn is None:
            return None
        try:
            if self.__dict__.get("_image_client") is None:
                # its own sockets: the window's client may be busy sending a job's frames
                self._image_client = Client(self.conn.connection_file, timeout=10.0)
            return self._fetch_frame(self._image_client, path)
        except (PairsError, OSError) as exc:
            self.log("WARNING", f"preview of {path}: {getattr(exc, 'evalue', None) or exc}")
            return None

    @staticmethod
    def _fetch_frame(client, path):
        """The daemon's preview of ``path`` (its longer side at most
        :data:`_REMOTE_PREVIEW_PX`), blown up by pixel repetition to the frame's full size
        so that every overlay keeps the frame's pixel coordinates (any thread)."""
        import numpy as np

        small, info = client.image(str(path), max_size=_REMOTE_PREVIEW_PX, timeout=10.0)
        k = int(info.get("factor", 1))
        h, w = info["shape"][:2]
        if k > 1:
            small = np.repeat(np.repeat(small, k, axis=0), k, axis=1)[:h, :w]
        return small

    def result_image(self, job: Job, pair: int, proc: Process | None, *, b: bool = False,
                     then=None):
        """Frame A (or B) of a job's pair, with the process's geometry and region of
        interest; with ``then``, a frame that only the daemon reads is fetched in the
        background (:meth:`frame_later`, slot ``vis``): None meanwhile, ``then()`` once it
        is here."""
        entries = self._pairs(proc)
        if entries is None or pair >= len(entries):
            return None
        if proc.kind == "stereo":  # the result is on the measurement plane (mm): no frame
            return None
        path = entries[pair].b if b else entries[pair].a
        img = self.read_frame(path) if then is None else \
            self.frame_later(path, slot="vis", then=then)[0]
        if img is None or proc.kind != "piv":
            return img
        from pairs_cl.preprocess import PreprocessConfig, apply

        pre = proc.config.get("preprocess", {})
        try:
            return apply(img, PreprocessConfig(roi=pre.get("roi"), rotate=pre.get("rotate", 0),
                                               flip=pre.get("flip", "none")))
        except PairsError:
            return img

    def frame_shape(self, proc: Process | None, *, then=None, slot: str = "shape"):
        """The size (h, w) of the first frame A of ``proc``'s input (before the region
        of interest), or None when there is none to read; with ``then``, a frame that only
        the daemon reads is fetched in the background (:meth:`frame_later` in ``slot``):
        None meanwhile, ``then()`` once it is here."""
        if proc is None:
            return None
        # once per input spec: every edit of the Process form asks (for the MTF and the
        # plan), and listing the folder is on the Tk thread
        import json

        key = json.dumps(proc.input.to_dict(), sort_keys=True, default=str)
        if key not in self._shapes:
            entries = self._pairs(proc)
            loading = False
            if not entries:
                img = None
            elif then is None:
                img = self.read_frame(entries[0].a)
            else:
                img, loading = self.frame_later(entries[0].a, slot=slot, then=then)
            if img is None and (self.conn is None or loading):
                return None  # the daemon may read it once connected, or is reading it
            self._shapes[key] = None if img is None else tuple(img.shape[:2])
            while len(self._shapes) > 16:
                self._shapes.pop(next(iter(self._shapes)))
        return self._shapes[key]

    def daemon_backend(self) -> str:
        """The daemon's backend name as its ``info`` said (``opencl`` until it answers)."""
        info = getattr(self.rq, "_info", None) if self.rq is not None else None
        return str((info or {}).get("backend") or "opencl")

    def compute_mtf(self, config: dict, shape=None, backend: str = "opencl", *,
                    done) -> None:
        """``done(((wavelengths, curves), plan text) or None, error)`` from a thread of the
        window: the MTF and the engine's plan of the method (``MethodPlan.describe()`` for
        frames of ``shape``), which the daemon computes (``mtf_request``).  The newest
        request wins: one thread asks the daemon, for the latest request only (those it
        replaces get ``done(None, "superseded")``); it waits for the connection first."""
        if not self._ready:
            self._pending_mtf = ((config, shape, backend), done)
            return
        lock = self.__dict__.setdefault("_mtf_lock", threading.Lock())
        with lock:
            old = self.__dict__.get("_mtf_next")
            self._mtf_next = (config, shape, backend, done)
            thread = self.__dict__.get("_mtf_thread")
            if thread is None or not thread.is_alive():
                thread = self._mtf_thread = threading.Thread(
                    target=self._mtf_work, args=(lock,), daemon=True, name="pairs-cl-gui-mtf")
                thread.start()
        if old is not None:
            old[3](None, "superseded")

    def _mtf_work(self, lock) -> None:
        """The MTF thread: the latest request of :meth:`compute_mtf`, until none is left."""
        import time

        import numpy as np

        deadline = time.monotonic() + 120.0
        while self.__dict__.get("conn") is None and not self.__dict__.get("_closing"):
            connector = self.__dict__.get("_connector")
            failed = (connector is not None and not connector.is_alive()
                      and (self.__dict__.get("_connection_made") or (None, None))[1] is None)
            if time.monotonic() > deadline or failed:
                break  # no daemon will come: say so at once, not "computing..." for 2 min
            time.sleep(0.1)
        client = None
        try:
            while True:
                with lock:
                    job = self.__dict__.get("_mtf_next")
                    self.__dict__["_mtf_next"] = None
                    if job is None:
                        self.__dict__["_mtf_thread"] = None
                        return
                config, shape, backend, done = job
                conn = self.__dict__.get("conn")
                if conn is None:
                    done(None, "no daemon to compute the MTF")
                    continue
                try:
                    if client is None:  # the thread's own: shutdown closes the window's
                        client = self.worker_client(conn)
                    got = client.mtf(config, shape=shape or (1024, 1024), backend=backend,
                                     timeout=60.0)
                    curves = {c["label"]: np.asarray(c["mtf"], float) for c in got["curves"]}
                    out = ((np.asarray(got["wavelengths"], float), curves), got["plan"])
                except PairsError as exc:
                    done(None, getattr(exc, "evalue", None) or str(exc))
                    continue
                except Exception as exc:  # a broken reply, the daemon gone
                    done(None, str(exc) or type(exc).__name__)
                    continue
                done(out, "")
        finally:
            if client is not None:
                client.close()

    @staticmethod
    def worker_client(conn):
        """A client of its own for a worker thread of the window (a ZeroMQ socket belongs
        to one thread; the window's client is closed at shutdown), under the window's
        session, so that the daemon counts its work as this window's."""
        from pairs_cl.daemon import Client

        client = Client(conn.connection_file, timeout=10.0)
        client.session.session = conn.client.session.session
        return client

    # -- errors, life -----------------------------------------------------------------------
    def error(self, text: str) -> None:
        """A user mistake: the status bar and the Log tab (no modal dialog, no traceback)."""
        self.status(text, error=True)
        self.log("ERROR", text)

    def quit(self):
        """Close the window.  Jobs on the daemon go on (another client's, and ours too: they
        can be followed with pairs-cl daemon status); the calibration tasks this window
        started are cancelled; a daemon this window started is stopped only when nothing
        else is queued or running on it."""
        if self._closing:
            return
        if any(p.modified and p.processes for p in self.ws.projects if p.path is not None):
            if not messagebox.askyesno("pairs-cl", "Some projects have unsaved changes. "
                                                   "Quit anyway?", parent=self.root):
                return
        self.shutdown()

    def _cancel_own_tasks(self) -> None:
        """Cancel the daemon tasks this window started and that still run (a CalVi
        detection or fit; the daemon may be remote: nothing else would end them), and no
        other; bounded in time."""
        ids = self.own_tasks.ids()
        if not ids:
            return
        problems = self.own_tasks.cancel_all(self.conn.client, timeout=5.0)
        self._closing_note(f"closing: cancelled {len(ids) - len(problems)} calibration "
                           f"task(s) of this window on the daemon"
                           + (f"; not cancelled: {'; '.join(problems)}" if problems else ""))

    def _closing_note(self, text: str) -> None:
        """A line about what closing did: the Log tab, the status bar, and stderr (the
        window is about to go)."""
        import sys

        self.__dict__.setdefault("closing_notes", []).append(text)
        try:
            self.log("INFO", text)
            self.status(text)
        except tk.TclError:
            pass
        print(f"pairs-cl gui: {text}", file=sys.stderr, flush=True)

    def _stop_own_daemon(self):
        """Stop the daemon this window started, unless work is still on it: another
        client's job or task (who submitted what: the job and task summaries' ``client``,
        protocol 1.5), or this window's own queued or running jobs (they go on; follow them
        with pairs-cl daemon status); then it is left running, with a line saying why.  On
        a loaded machine the daemon (started at a lower priority) may answer slowly: wait
        for it a while, and a local daemon of ours that does not answer at all gets SIGTERM
        (what ``pairs-cl daemon stop`` does), so that it is never left behind."""
        client = self.conn.client
        try:
            hb = client.heartbeat(timeout=8.0)
        except PairsError:  # not answering at all: it is never left behind
            terminate_local_daemon(self.conn.connection_file)
            return
        try:
            st = client.request("status", {}, timeout=8.0, channel="control").content
        except PairsError as exc:  # it answers but cannot say whose work is on it
            if hb.get("state") != "idle" or hb.get("queued") or hb.get("tasks_running"):
                self._closing_note(f"left the daemon this window started running (it is "
                                   f"busy and did not say whose work: {exc}); stop it with: "
                                   "pairs-cl daemon stop")
                return
            st = {}
        others, mine = others_work(st, hb, client.session.session)
        if others or mine:
            whose = []
            if others:
                whose.append(f"another client's work is on it: {', '.join(others[:5])}"
                             + (" ..." if len(others) > 5 else ""))
            if mine:
                whose.append(f"this window's {', '.join(mine[:5])} go on")
            self._closing_note(f"left the daemon this window started running ("
                               f"{'; '.join(whose)}); stop it with: pairs-cl daemon stop")
            return
        try:
            client.shutdown(timeout=10.0)
        except PairsError:
            terminate_local_daemon(self.conn.connection_file)

    def shutdown(self):
        if getattr(self, "_shut", False):  # once (quit, then a caller's shutdown)
            return
        self._closing = True
        try:
            self.settings.geometry = self.root.winfo_geometry().split("+")[0]
            self.settings.save()
        except tk.TclError:
            pass
        try:
            self.root.after_cancel(self._tick_id)
        except (tk.TclError, ValueError):
            pass
        if self.watch is not None:
            self.set_watch(False)
        if self.live is not None:
            self.live.stop()
        if self.conn is None:
            # the connector may still be connecting (starting a daemon, maybe), or may have
            # finished with its _connected still in the queue that the cancelled tick no
            # longer drains: take what it made, so a daemon this window started is not left
            # behind (waiting, bounded, for as long as connect() may take to start one)
            # (the window is not withdrawn meanwhile: in the test suite a withdraw here was
            # followed by a stray Ctrl+Q reaching a later window on the same display; the
            # mechanism was not found, so the window simply stays until the wait ends)
            if self._connector.is_alive():
                self._connector.join(timeout=_CONNECT_WAIT_S)
            self.conn, self.rq = self._connection_made
        if self.conn is not None:  # before the queue's worker and the client go
            self._cancel_own_tasks()
        if self.rq is not None:
            self.rq.close()
        if self.__dict__.get("_image_client") is not None:
            self._image_client.close()
        if self.__dict__.get("_fetch") is not None:
            self._fetch.close()
        if self.conn is not None:
            if self.conn.started:
                self._stop_own_daemon()
            self.conn.client.close()
        for tab in self.tabs.values():  # worker processes of the tabs (CalVi)
            getattr(tab, "close", lambda: None)()
        if self.autosave_dir is not None:  # a clean exit: nothing to recover next time
            from .autosave import clear

            clear(self.autosave_dir)
        try:
            self.root.destroy()
        except tk.TclError:
            pass
        # collect the cycles that hold Tk variables and images now, in the Tk thread: the
        # collector may otherwise run their __del__ later in another thread (an event
        # thread), which Tk refuses ("main thread is not in main loop")
        # and drop this window's references first: whoever still holds the App (a test's
        # fixture, a caller) keeps no widget, variable or image alive for a later
        # collection in another thread
        import gc

        keep = {"root": self.root, "_closing": True, "_shut": True,
                "closing_notes": self.__dict__.get("closing_notes", [])}
        self.__dict__.clear()
        self.__dict__.update(keep)
        gc.collect()


def main(project=None, *, daemon=None) -> int:
    """``pairs-cl gui [PROJECT]`` (:func:`pairs_cl.gui_tk.start.main`)."""
    from .start import main as start

    return start(project, daemon=daemon)
