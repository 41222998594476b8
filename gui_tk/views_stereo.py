"""The Stereo tab: what a stereo PIV process adds to a 2C one (camera 1's frames are the
Input tab's, the 2C configuration the Process tab's): camera 2's frames, the calibration
(a CalVi file or a calibration process of the project), the disparity correction, and the
table of the job's quadruplets.  A thin view over :mod:`.stereo`."""

from __future__ import annotations

import tkinter as tk
from tkinter import filedialog, ttk

from pairs_cl.errors import ConfigError, PairsError

from .stereo import (
    CAMERA2_FIELDS,
    calibration_path,
    camera2_spec,
    check_options,
    stereo_pairs,
)
from .views import Tooltip, _Tab

__all__ = ["StereoTab"]


class StereoTab(_Tab):
    def __init__(self, parent, app):
        super().__init__(parent, app)
        self.where = ttk.Label(self, foreground="#455a64", wraplength=900, justify="left")
        self.where.pack(fill="x")
        self.body = ttk.Frame(self)
        self.body.pack(fill="x")
        b = self.body
        self.v: dict[str, tk.StringVar] = {}

        def entry(row, col, label, name, width, tip):
            ttk.Label(b, text=label).grid(row=row, column=col, sticky="e", padx=(6, 2))
            var = tk.StringVar(self)
            self.v[name] = var
            e = ttk.Entry(b, textvariable=var, width=width)
            e.grid(row=row, column=col + 1, sticky="we", pady=1)
            e.bind("<Return>", lambda _e: self.apply())
            Tooltip(e, tip)
            return e

        ttk.Label(b, text="Calibration", font=("TkDefaultFont", 9, "bold")).grid(
            row=0, column=0, sticky="w")
        self.cal_source = tk.StringVar(self, value="process")
        ttk.Radiobutton(b, text="calibration process", value="process",
                        variable=self.cal_source, command=self.apply).grid(row=1, column=0,
                                                                           sticky="w")
        self.cal_process = tk.StringVar(self)
        self.cal_box = ttk.Combobox(b, textvariable=self.cal_process, width=30,
                                    state="readonly")
        self.cal_box.grid(row=1, column=1, sticky="we")
        self.cal_box.bind("<<ComboboxSelected>>", lambda _e: self.apply())
        Tooltip(self.cal_box, "A calibration process of this project (run before this one): "
                              "its camera model file of both cameras")
        ttk.Radiobutton(b, text="CalVi file", value="file", variable=self.cal_source,
                        command=self.apply).grid(row=2, column=0, sticky="w")
        self.v["calibration"] = tk.StringVar(self)
        e = ttk.Entry(b, textvariable=self.v["calibration"], width=50)
        e.grid(row=2, column=1, columnspan=3, sticky="we")
        e.bind("<Return>", lambda _e: self.apply())
        Tooltip(e, "A camera model file of both cameras (pairs-cl calibrate, or Save model "
                   "in the CalVi tab)")
        ttk.Button(b, text="Browse...", command=self.browse_calibration).grid(row=2, column=4,
                                                                            sticky="w")
        ttk.Label(b, text="Camera 2's frames", font=("TkDefaultFont", 9, "bold")).grid(
            row=3, column=0, sticky="w", pady=(6, 0))
        entry(4, 0, "folder", "folder", 50, "Folder of camera 2's frames")
        ttk.Button(b, text="Browse...", command=self.browse_folder).grid(row=4, column=4,
                                                                       sticky="w")
        ttk.Button(b, text="Detect", command=self.detect).grid(row=4, column=5, sticky="w")
        ttk.Label(b, text="mode").grid(row=5, column=0, sticky="e")
        self.v["mode"] = tk.StringVar(self, value="pattern")
        cb = ttk.Combobox(b, textvariable=self.v["mode"], values=("pattern", "sequence"),
                          width=9, state="readonly")
        cb.grid(row=5, column=1, sticky="w")
        cb.bind("<<ComboboxSelected>>", lambda _e: self.apply())
        entry(6, 0, "frame A", "pattern_a", 20, "File-name pattern of camera 2's frames A")
        entry(6, 2, "frame B", "pattern_b", 20, "File-name pattern of camera 2's frames B")
        entry(7, 0, "template", "template", 20, "Numbered sequence, e.g. cam2_{:05d}.tif")
        ttk.Label(b, text="first / count / step and the pairing are camera 1's (Input tab)",
                  foreground="#455a64").grid(row=7, column=2, columnspan=4, sticky="w")
        ttk.Label(b, text="Disparity correction", font=("TkDefaultFont", 9, "bold")).grid(
            row=8, column=0, sticky="w", pady=(6, 0))
        self.disparity = tk.BooleanVar(self, value=True)
        c = ttk.Checkbutton(b, text="move the measurement plane onto the laser sheet first",
                            variable=self.disparity, command=self.apply)
        c.grid(row=9, column=0, columnspan=2, sticky="w")
        Tooltip(c, "Cross-correlate the two cameras' dewarped A frames and fit the sheet's "
                   "plane (docs/stereo.md), once at the job's start")
        entry(9, 2, "tolerance (px)", "tolerance", 6, "Residual disparity to reach, px")
        entry(10, 2, "pairs used", "disparity_pairs", 6, "A frames used for the correction, "
              "1..200")
        self.surface = tk.BooleanVar(self, value=False)
        c = ttk.Checkbutton(b, text="fit a smooth sheet surface too", variable=self.surface,
                            command=self.apply)
        c.grid(row=10, column=0, columnspan=2, sticky="w")
        Tooltip(c, "After the plane, fit a quadratic surface of the sheet (a curved sheet) "
                   "and dewarp on it (docs/stereo.md)")
        ttk.Label(b, text="Reconstruction", font=("TkDefaultFont", 9, "bold")).grid(
            row=11, column=0, sticky="w", pady=(6, 0))
        self.w_filter = tk.BooleanVar(self, value=True)
        c = ttk.Checkbutton(b, text="filter w on its own noise floor", variable=self.w_filter,
                            command=self.apply)
        c.grid(row=12, column=0, columnspan=2, sticky="w")
        Tooltip(c, "With a final-field filter in the 2C configuration (accurate), w goes "
                   "through the Wiener filter again with its own noise floor (docs/stereo.md)")
        self.warping = tk.BooleanVar(self, value=False)
        c = ttk.Checkbutton(b, text="warping approach (about 2.5x the time)",
                            variable=self.warping, command=self.apply)
        c.grid(row=12, column=2, columnspan=3, sticky="w")
        Tooltip(c, "The passes after the first deform each camera's original images through "
                   "the mapping instead of the dewarped ones (the paper's warping; OpenCL "
                   "daemon only)")
        ttk.Button(b, text="Apply", command=self.apply).grid(row=13, column=0, sticky="w")
        b.columnconfigure(1, weight=1)
        self.message.pack(fill="x")
        self.count = ttk.Label(self)
        self.count.pack(fill="x")
        cols = ("a1", "b1", "a2", "b2", "status")
        self.table = ttk.Treeview(self, columns=cols, show="headings", height=6)
        for col, text, w in zip(cols, ("camera 1 A", "camera 1 B", "camera 2 A", "camera 2 B",
                                       "status"), (150, 150, 150, 150, 200), strict=True):
            self.table.heading(col, text=text)
            self.table.column(col, width=w)
        self.table.tag_configure("bad", foreground="#b00020")
        self.table.pack(fill="both", expand=True)

    # -- loading and applying ---------------------------------------------------------------
    def load(self, project, process):
        self.project, self.process = project, process
        stereo = process is not None and process.kind == "stereo"
        for w in self.body.winfo_children():
            on = "readonly" if isinstance(w, ttk.Combobox) else "normal"
            try:
                w.configure(state=on if stereo else "disabled")
            except tk.TclError:
                pass
        if not stereo:
            self.where.configure(text="Select or add a stereo PIV process (+ Stereo) to set "
                                      "camera 2's frames, the calibration and the disparity "
                                      "correction.")
            self.table.delete(*self.table.get_children())
            self.count.configure(text="")
            return
        self.where.configure(text=f"stereo process {process.name!r}: camera 1's frames are "
                                  "those of the Input tab, the 2C configuration of each "
                                  "camera's run the Process tab's; runs as the daemon's "
                                  "stereo job")
        opts = check_options(process.options)
        for k in CAMERA2_FIELDS:
            self.v[k].set(str(opts["input2"][k]))
        self.v["calibration"].set(opts["calibration"])
        cals = [p.name for p in project.processes if p.kind == "calibration"]
        self.cal_box.configure(values=cals)
        self.cal_process.set(opts["calibration_process"] or "")
        self.cal_source.set("process" if opts["calibration_process"] else "file")
        self.disparity.set(opts["disparity"])
        self.surface.set(opts["surface"])
        self.w_filter.set(opts["w_filter"])
        self.warping.set(opts["warping"])
        self.v["tolerance"].set(f"{opts['tolerance']:g}")
        self.v["disparity_pairs"].set(str(opts["disparity_pairs"]))
        self.refresh()

    def apply(self) -> bool:
        proc = self.process
        if proc is None or proc.kind != "stereo":
            return False
        use_process = self.cal_source.get() == "process"
        new = {"input2": {k: self.v[k].get().strip() for k in CAMERA2_FIELDS},
               "calibration": self.v["calibration"].get().strip(),
               "calibration_process": (self.cal_process.get() or None) if use_process else None,
               "disparity": bool(self.disparity.get()),
               "surface": bool(self.surface.get()),
               "w_filter": bool(self.w_filter.get()),
               "warping": bool(self.warping.get()),
               "tolerance": self.v["tolerance"].get().strip(),
               "disparity_pairs": self.v["disparity_pairs"].get().strip()}
        try:
            n = new["disparity_pairs"]
            new["disparity_pairs"] = int(n) if n.isdigit() else n
            opts = check_options(new)
        except ConfigError as exc:
            self.say(str(exc))
            return False
        if opts != proc.options:
            proc.options = opts
            self.app.changed()
        self.say("", error=False)
        self.refresh()
        return True

    def refresh(self):
        t = self.table
        t.delete(*t.get_children())
        proc = self.process
        if proc is None or proc.kind != "stereo":
            return
        try:
            # folders this machine cannot list (a remote daemon's): the daemon lists them,
            # in a worker thread; this runs again when it has
            listings, loading = self.app.remote_listings(
                [proc.input.folder, camera2_spec(proc).folder], slot="stereo-list",
                then=self.refresh)
            if loading:
                self.count.configure(text="listing the folders on the daemon…",
                                     foreground="")
                return
            entries = stereo_pairs(proc, check=True, listings=listings)
        except PairsError as exc:
            self.count.configure(text=str(exc), foreground="#b00020")
            return
        bad = sum(bool(e.problem) for e in entries)  # all of them, not only those shown
        for e in entries[:500]:
            t.insert("", "end", values=(*(p.name for p in e.paths), e.problem or "ok"),
                     tags=("bad",) if e.problem else ())
        try:
            cal = calibration_path(self.project, proc)
            cal_text = f"calibration {cal}" + ("" if cal.is_file() else " (not written yet)")
        except PairsError as exc:
            cal_text = str(exc)
        self.count.configure(
            text=f"{len(entries)} stereo pairs" + (f", {bad} cannot be read" if bad else "")
            + f"; {cal_text}", foreground="#b00020" if bad else "")

    # -- dialogs -----------------------------------------------------------------------------
    def browse_calibration(self):
        p = filedialog.askopenfilename(parent=self, filetypes=[("camera models", "*.json"),
                                                               ("all files", "*")])
        if p:
            self.v["calibration"].set(p)
            self.cal_source.set("file")
            self.apply()

    def detect(self):
        def put(k, val):
            if k in CAMERA2_FIELDS and k != "folder":
                self.v[k].set(val)

        self.detect_folder(put)
