"""The CalVi tab: target images of one or more cameras and planes, the detected marks with
their grid indices over the image, clicks (origin, +X / +Y axis dots, points left out),
the model, the fit and its residuals, the model file.  A thin view over
:class:`~.calvi_session.CalViSession`; detection and fit run in the daemon (calibration
tasks, through the window's client): a thread of the window waits for them and hands what
comes back to the Tk thread through the window's queue (``App.post``)."""

from __future__ import annotations

import threading
import tkinter as tk
from pathlib import Path
from tkinter import filedialog, ttk

import numpy as np

from pairs_cl.errors import ConfigError, PairsError

from .calvi_session import CLICKS, CalViSession, calibrate_on_daemon, calibration_file
from .plots import ImagePreview, _nice_floor
from .views import Tooltip, _Tab

__all__ = ["CalViTab"]

_CLICK_NAMES = {"origin": "origin", "x_axis": "+X axis", "y_axis": "+Y axis",
                "outlier": "leave out / take back"}


class CalViTab(_Tab):
    """Target images, detection overlay, clicks, model, fit and residuals."""

    def __init__(self, parent, app):
        super().__init__(parent, app)
        from pairs_cl.calvi import MODELS
        from pairs_cl.calvi.workflow import ALTERNATES, FIDUCIALS, POSES, TARGETS

        self.session = CalViSession()
        self._loose = self.session  # the session of no process (the tab on its own)
        self._sessions: dict[int, CalViSession] = {}
        self._cancel = threading.Event()  # set: the task in progress is to be cancelled
        self.busy = False
        self._run = 0  # the number of the detection / fit in progress
        self.where = ttk.Label(self, foreground="#455a64")
        self.where.pack(fill="x")
        bar = ttk.Frame(self)
        bar.pack(fill="x")
        ttk.Button(bar, text="Add images...", command=self.browse).pack(side="left")
        ttk.Label(bar, text=" camera").pack(side="left")
        self.camera = tk.StringVar(self, value="1")
        sb = ttk.Spinbox(bar, from_=1, to=8, textvariable=self.camera, width=3)
        sb.pack(side="left")
        Tooltip(sb, "Camera of the images added next (1, 2, ...): a stereo calibration has "
                    "the images of each camera at the same planes")
        ttk.Label(bar, text=" z (mm)").pack(side="left")
        self.z = tk.StringVar(self, value="0")
        e = ttk.Entry(bar, textvariable=self.z, width=6)
        e.pack(side="left")
        Tooltip(e, "World z of the target plane of the images added next (mm)")
        ttk.Button(bar, text="Remove", command=self.remove).pack(side="left", padx=4)
        ttk.Separator(bar, orient="vertical").pack(side="left", fill="y", padx=4)
        self.vars: dict[str, tk.StringVar] = {}

        def field(parent, label, name, width, tip, values=None):
            ttk.Label(parent, text=label).pack(side="left")
            var = tk.StringVar(self)
            self.vars[name] = var
            if values is None:
                w = ttk.Entry(parent, textvariable=var, width=width)
                w.bind("<Return>", lambda _e: self._apply_options())
                w.bind("<FocusOut>", lambda _e: self._apply_options(quiet=True))
            else:
                w = ttk.Combobox(parent, textvariable=var, values=values, width=width,
                                 state="readonly")
                w.bind("<<ComboboxSelected>>", lambda _e: self._apply_options())
            w.pack(side="left", padx=(0, 4))
            Tooltip(w, tip)

        field(bar, "pitch (mm)", "pitch", 5, "Grid spacing of the target (dot pitch, or "
              "chessboard square side), mm")
        field(bar, "target", "target", 8, "Dot grid or chessboard", TARGETS)
        field(bar, "origin mark", "fiducial", 10, "The mark at the origin of a dot target "
              "(auto: whichever is found); a clicked origin replaces it", FIDUCIALS)
        bar2 = ttk.Frame(self)
        bar2.pack(fill="x", pady=(2, 0))
        field(bar2, "plate", "alternate", 9, "Two-level plates: every other row or column, "
              "or the squares' centres (staggered), lie 'depth' mm behind", ALTERNATES)
        field(bar2, "depth (mm)", "depth", 5, "Distance between the front and the back level "
              "of a two-level plate (mm)")
        field(bar2, "model", "model", 13, "pinhole + distortion (OpenCV's k1 k2 p1 p2 k3), "
              "polynomial, Soloff (cubic in X, Y, quadratic in Z), rational, pinhole + "
              "cylinder (docs/calvi.md)", MODELS)
        field(bar2, "poses", "poses", 8, "known: the target's z are exact (on stages); "
              "estimate: moved by hand, the plane constants are fitted", POSES)
        field(bar2, "outliers > (px)", "outlier_threshold", 5, "Points whose residual "
              "exceeds this are left out and the model refitted (empty: keep all)")
        self.detect_button = ttk.Button(bar2, text="Detect", command=self.detect)
        self.detect_button.pack(side="left", padx=2)
        Tooltip(self.detect_button, "Find the marks of every image (the daemon does it)")
        self.fit_button = ttk.Button(bar2, text="Calibrate", command=self.fit)
        self.fit_button.pack(side="left", padx=2)
        Tooltip(self.fit_button, "Fit the model of each camera (the daemon does it)")
        bar4 = ttk.Frame(self)
        bar4.pack(fill="x", pady=(2, 0))
        ttk.Label(bar4, text="wall of pinhole + cylinder: axis point").pack(side="left")
        self.cyl: dict[str, tk.StringVar] = {}
        for key, label, width, tip in (
                ("axis_point", None, 12, "A point on the cylinder's axis: x, y, z (mm)"),
                ("axis_direction", "direction", 12, "The axis direction: x, y, z"),
                ("inner_radius", "radius in", 5, "Inner (fluid side) radius, mm"),
                ("outer_radius", "out", 5, "Outer radius, mm"),
                ("n_wall", "n wall", 5, "Refractive index of the wall (1.49: acrylic)"),
                ("n_fluid", "n fluid", 5, "Refractive index of the fluid (1.333: water)")):
            if label:
                ttk.Label(bar4, text=label).pack(side="left")
            var = tk.StringVar(self)
            self.cyl[key] = var
            w = ttk.Entry(bar4, textvariable=var, width=width)
            w.pack(side="left", padx=(0, 4))
            w.bind("<Return>", lambda _e: self._apply_options())
            Tooltip(w, tip + " (start values: axis and inner radius are fitted)")
        bar3 = ttk.Frame(self)
        bar3.pack(fill="x", pady=(2, 0))
        ttk.Label(bar3, text="a click on the image sets:").pack(side="left")
        self.click = tk.StringVar(self, value="origin")
        for what in (*CLICKS, "outlier"):
            rb = ttk.Radiobutton(bar3, text=_CLICK_NAMES[what], value=what,
                                 variable=self.click)
            rb.pack(side="left", padx=2)
        Tooltip(rb, "Click a detected point to leave it out of the fit, again to take it back")
        b = ttk.Button(bar3, text="Clear clicks", command=self.clear_clicks)
        b.pack(side="left", padx=6)
        Tooltip(b, "Forget the origin and axis points clicked on the selected image")
        b = ttk.Button(bar3, text="Save model...", command=self.save)
        b.pack(side="left", padx=6)
        Tooltip(b, "Write the camera model file of every camera (pairs-cl calibrate's "
                   "format; a stereo process reads it)")
        self.cancel_button = ttk.Button(bar3, text="Cancel", command=self.cancel,
                                        state="disabled")
        # on this row: beside Detect and Calibrate it was cut off at 1280 px
        self.cancel_button.pack(side="left", padx=6)
        Tooltip(self.cancel_button, "Stop the running detection or fit")
        self.message.pack(fill="x")
        pane = ttk.PanedWindow(self, orient="horizontal")
        pane.pack(fill="both", expand=True)
        left = ttk.Frame(pane)
        self.table = ttk.Treeview(left, columns=("camera", "z", "status"),
                                  show="tree headings", height=6, selectmode="browse")
        for col, text, w in (("#0", "image", 130), ("camera", "cam", 36), ("z", "z (mm)", 58),
                             ("status", "detection", 150)):
            self.table.heading(col, text=text)
            self.table.column(col, width=w, stretch=col == "status")
        self.table.tag_configure("bad", foreground="#b00020")
        self.table.pack(fill="x")
        self.table.bind("<<TreeviewSelect>>", lambda _e: self.show_selected())
        self.report = tk.Text(left, height=10, width=62, font=("TkFixedFont", 8),
                              state="disabled", wrap="none")
        self.report.pack(fill="both", expand=True, pady=4)
        pane.add(left, weight=1)
        self.preview = ImagePreview(pane, size=(5.0, 3.6))
        # a fixed layout: the constrained one is solved at every draw, half of a redraw
        self.preview.fig.set_layout_engine("none")
        self.preview.ax.set_position([0.09, 0.1, 0.89, 0.83])
        pane.add(self.preview.widget, weight=2)
        self.preview.canvas.mpl_connect("button_press_event", self._on_click)
        self._show_options()
        self._show_where()

    # -- the process --------------------------------------------------------------------
    def load(self, project, process):
        self.project = project
        if process is not None and process.kind == "calibration":
            self.process = process
            s = self._sessions.get(id(process))
            if s is None:
                s = CalViSession()
                try:
                    s.load_options(process.options)
                except ConfigError as exc:
                    self.say(f"{process.name}: {exc}")
                self._sessions[id(process)] = s
            self.session = s
        else:
            self.process = None
            self.session = self._loose
        self._show_options()
        self._show_where()
        self.refresh()

    def _show_where(self):
        if self.process is not None:
            text = (f"calibration process {self.process.name!r}: stored in the project; Run "
                    f"(F5) writes {calibration_file(self.process)}")
        else:
            text = ("not a process of the project (select or add a calibration process to "
                    "keep these images and clicks in the project file)")
        self.where.configure(text=text)

    def _store(self):
        """The session's images and options into the selected calibration process."""
        if self.process is not None:
            self.process.options = self.session.to_options()
            self.app.changed()

    def _show_options(self):
        for name, var in self.vars.items():
            value = self.session.options[name]
            var.set("" if value is None else f"{value:g}" if isinstance(value, float)
                    else str(value))
        cyl = self.session.options["cylinder"] or {}
        for key, var in self.cyl.items():
            value = cyl.get(key)
            var.set("" if value is None else ", ".join(f"{x:g}" for x in value)
                    if isinstance(value, list) else f"{value:g}")

    def _apply_options(self, quiet: bool = False) -> bool:
        kw = {name: var.get().strip() for name, var in self.vars.items()}
        for name in ("depth", "outlier_threshold"):
            kw[name] = kw[name] or None
        cyl = {k: v.get().strip() for k, v in self.cyl.items()}
        for k in ("axis_point", "axis_direction"):
            if cyl[k]:
                cyl[k] = [x for x in cyl[k].replace(",", " ").split()]
        kw["cylinder"] = {k: v for k, v in cyl.items() if v} or None
        try:
            self.session.set_options(**kw)
        except ConfigError as exc:
            if not quiet:
                self.say(str(exc))
            else:
                self.message.configure(text=str(exc), foreground="#b00020")
            return False
        self._store()
        return True

    # -- images ---------------------------------------------------------------------------
    def browse(self):
        paths = filedialog.askopenfilenames(parent=self, filetypes=[
            ("images", "*.tif *.tiff *.png *.bmp *.jpg"), ("all files", "*")])
        for p in paths:
            self.add(p)

    def _refuse_while_busy(self) -> bool:
        """True (and a line saying so) while a step runs: its result belongs to the images,
        clicks and points it was given, so they do not change under it."""
        if self.busy:
            self.say("busy: wait for the running step to end (or Cancel it) before changing "
                     "the images, clicks or points")
        return self.busy

    def add(self, path, *, camera=None, z=None):
        if self._refuse_while_busy():
            return
        try:
            cam = int(self.camera.get() if camera is None else camera) - 1
            self.session.add(path, self.z.get() if z is None else z, cam)
        except (ConfigError, ValueError) as exc:
            self.say(str(exc) if isinstance(exc, ConfigError)
                     else f"camera must be a number 1..8; got {self.camera.get()!r}")
            return
        self._store()
        self.refresh(select=len(self.session.images) - 1)

    def remove(self):
        if self._refuse_while_busy():
            return
        k = self.selected()
        if k is not None:
            self.session.remove(k)
            self._store()
            self.refresh()

    def selected(self) -> int | None:
        sel = self.table.selection()
        return int(sel[0]) if sel else None

    def refresh(self, select: int | None = None):
        t = self.table
        keep = self.selected() if select is None else select
        t.delete(*t.get_children())
        for k, item in enumerate(self.session.images):
            t.insert("", "end", iid=str(k), text=item.path.name,
                     values=(item.camera + 1, f"{item.z:g}", item.status),
                     tags=("bad",) if item.error else ())
        if self.session.images:
            keep = 0 if keep is None or keep >= len(self.session.images) else keep
            t.selection_set(str(keep))  # shown by <<TreeviewSelect>> (one draw, not two)
        else:
            self.show_selected()
        self.report.configure(state="normal")
        self.report.delete("1.0", "end")
        self.report.insert("end", self.session.report())
        self.report.configure(state="disabled")

    def show_selected(self):
        k = self.selected()
        if k is None or k >= len(self.session.images):
            self.preview.show(None, title="add target images (one per camera and plane)")
            return
        item = self.session.images[k]
        img, loading = self.app.frame_later(item.path, slot="calvi",
                                            then=self.show_selected)
        self.preview.show(img, title=f"camera {item.camera + 1}, {item.path.name}: "
                                     + ("loading from the daemon…" if loading
                                        else item.status))
        if img is None:
            return
        ax = self.preview.ax
        det = item.detection
        res = self.session.residuals(k)
        if det is not None and len(det):
            xy = det.image_xy
            kept = item.kept()
            ax.plot(xy[kept, 0], xy[kept, 1], "+", color="#00e5ff", ms=6, mew=1.0)
            if (~kept).any():
                ax.plot(xy[~kept, 0], xy[~kept, 1], "x", color="red", ms=8, mew=1.5)
            origin = np.all(det.grid_ij == 0, axis=1)
            if det.level is not None:
                origin &= det.level == 0
            ax.plot(xy[origin, 0], xy[origin, 1], "o", mfc="none", mec="red", ms=11, mew=1.5)
            # the indices along the two axes through the origin and at the grid's corners
            # (they show the axes the detection took; a label on every dot is unreadable)
            ij = det.grid_ij
            lo, hi = ij.min(axis=0), ij.max(axis=0)
            label = (ij == 0).any(axis=1) | ((ij == lo) | (ij == hi)).all(axis=1)
            for (u, v), (i, j) in zip(xy[label], ij[label], strict=True):
                ax.text(u + 2, v - 2, f"{i},{j}", color="yellow", fontsize=6)
            if res is not None:
                rxy, r, inl = res
                top = float(np.max(np.hypot(r[:, 0], r[:, 1]))) if len(r) else 0.0
                size = img.shape[1] / 10  # the largest residual drawn this long (px)
                scale = _nice_floor(size / top, steps=(5.0, 2.0, 1.0)) if top > 0 else 1.0
                ax.quiver(rxy[:, 0], rxy[:, 1], r[:, 0] * scale, r[:, 1] * scale,
                          color=np.where(inl, "orange", "red"), angles="xy",
                          scale_units="xy", scale=1, width=0.005, zorder=5)
                ax.set_title(f"camera {item.camera + 1}, z {item.z:g} mm: residuals x{scale:g} "
                             f"(orange; largest {top:.3f} px)"
                             + (" - stale, Calibrate again" if self.session.stale else ""),
                             fontsize=9)
        for what, mark, colour in (("origin", "*", "red"), ("x_axis", "$X$", "#ff9800"),
                                   ("y_axis", "$Y$", "#76ff03")):
            p = getattr(item, what)
            if p is not None:
                ax.plot([p[0]], [p[1]], linestyle="none", marker=mark, color=colour, ms=10)
        self.preview.draw()

    # -- clicks ------------------------------------------------------------------------------
    def _on_click(self, event):
        k = self.selected()
        if event.button != 1 or event.inaxes is not self.preview.ax or k is None or \
                event.xdata is None:
            return
        self.click_at(k, self.click.get(), (event.xdata, event.ydata))

    def click_at(self, k: int, what: str, xy):
        if self._refuse_while_busy():
            return
        if what == "outlier":
            self.say(self.session.toggle_point(k, xy), error=False)
        else:
            self.session.set_click(k, what, xy)
            nxt = {"origin": "x_axis", "x_axis": "y_axis"}.get(what)
            self.say(f"{_CLICK_NAMES[what]} of image {k + 1} at ({xy[0]:.1f}, {xy[1]:.1f}) px"
                     + (f"; next: click the {_CLICK_NAMES[nxt]} dot" if nxt else
                        "; press Detect"), error=False)
            if nxt:
                self.click.set(nxt)
        self._store()
        self.refresh(select=k)

    def clear_clicks(self):
        k = self.selected()
        if k is not None:
            self.session.clear_clicks(k)
            self.click.set("origin")
            self._store()
            self.refresh(select=k)

    # -- work in the daemon ------------------------------------------------------------------
    def _begin(self, what: str) -> bool:
        if self.busy:
            self.say("busy: wait for the running step to end")
            return False
        if not self._apply_options():
            return False
        if getattr(self.app, "conn", None) is None:
            self.say("not connected to a daemon yet: the daemon detects and fits; wait for "
                     "the status bar to say connected")
            return False
        self.busy = True
        self._run += 1
        self._cancel = threading.Event()
        self.detect_button.configure(state="disabled")
        self.fit_button.configure(state="disabled")
        self.cancel_button.configure(state="normal")
        self.say(f"{what}...", error=False)
        return True

    def _end(self):
        self.busy = False
        self.detect_button.configure(state="normal")
        self.fit_button.configure(state="normal")
        self.cancel_button.configure(state="disabled")

    def cancel(self):
        """Stop the running detection or fit: the daemon's task is cancelled (by the
        thread that waits for it); what it still reports is ignored."""
        if not self.busy:
            return
        self._run += 1
        self._cancel.set()
        self._end()
        self.say("cancelled", error=False)
        self.refresh()

    def _on_daemon(self, request: dict, done, progress=None):
        """Run ``request`` as a calibration task on the daemon in a thread of the window;
        ``done((detections, calibrations, result) or None, error)`` on the Tk thread
        (not when the work was cancelled meanwhile); ``progress(task)`` likewise."""
        run, cancel, conn = self._run, self._cancel, self.app.conn
        post = self.app.post

        def on_progress(task):
            if progress is not None:
                post(lambda: progress(task) if run == self._run else None)

        def work():
            client = None
            try:
                client = self.app.worker_client(conn)  # the thread's own socket
                out, err = calibrate_on_daemon(client, request, progress=on_progress,
                                               cancelled=cancel.is_set,
                                               own=self.app.own_tasks), ""
            except PairsError as exc:
                out, err = None, str(exc)
            except Exception as exc:  # a bug, or the connection gone: say it, keep going
                out, err = None, f"internal error: {exc!r}"
            finally:
                if client is not None:
                    client.close()
            post(lambda: done(out, err) if run == self._run else None)

        threading.Thread(target=work, daemon=True, name="pairs-cl-gui-calvi").start()

    def detect(self):
        session = self.session
        if not session.images:
            self.say("no target images: Add images... first")
            return
        if not self._begin("detecting"):
            return
        n = len(session.images)
        try:
            request = session.detect_request()
        except PairsError as exc:
            self._end()
            self.say(str(exc))
            return

        def progress(task):
            if task["step"] == "detect" and task["done"] < n:
                self.say(f"detecting: {task['done']}/{n} images", error=False)

        def done(out, err):
            self._end()
            if session is not self.session:
                return
            if err:
                self.say(err)
                self.refresh()
                return
            problems = session.apply_detections(out[0])
            if problems:
                self.say("; ".join(problems))
            else:
                total = sum(len(i.detection) for i in session.images)
                self.say(f"detected {total} points in {n} images; check the indices, then "
                         "Calibrate", error=False)
            self.refresh()

        self._on_daemon(request, done, progress)

    def fit(self):
        session = self.session
        if not self._begin("calibrating"):
            return
        try:
            request = session.fit_request()
        except PairsError as exc:
            self._end()
            self.say(str(exc))
            return

        def done(out, err):
            self._end()
            if session is not self.session:
                return
            if err:
                self.say(err)
            else:
                session.apply_fit(out[1])
                text = session.summary()
                self.say(f"reprojection RMS: {text}", error=False)
                self.app.log("INFO", f"CalVi: {text}")
            self.refresh()

        self._on_daemon(request, done)

    def save(self, path: str | None = None):
        if path is None:
            initial = calibration_file(self.process) if self.process is not None else None
            path = filedialog.asksaveasfilename(
                parent=self, defaultextension=".json", filetypes=[("camera model", "*.json")],
                initialdir=str(initial.parent) if initial else None,
                initialfile=initial.name if initial else "cameras.json")
        if path:
            try:
                Path(path).parent.mkdir(parents=True, exist_ok=True)
                self.session.save(path)
            except (PairsError, OSError) as exc:
                self.say(str(exc))
                return
            self.say(f"model of {len(self.session.calibrations)} camera(s) written to {path}",
                     error=False)

    def close(self):
        self._cancel.set()  # a task in progress is cancelled by its waiting thread


