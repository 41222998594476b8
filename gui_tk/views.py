"""The tabs of the main window: thin Tk views that build widgets and forward events to the
presenters (:mod:`.inputs`, :mod:`.form`, :mod:`.project`, :mod:`.vis`).  Each tab has
``load(project, process)``, called when the selection changes."""

from __future__ import annotations

import tkinter as tk
from pathlib import Path
from tkinter import filedialog, ttk

import numpy as np

from pairs_cl.config import PIVConfig
from pairs_cl.errors import ConfigError, PairsError

from .drawing import MaskEditor, Ruler, mask_outlines
from .exports import EXPORTS
from .form import PASS_COLUMNS, ProcessForm
from .inputs import InputSpec, detect_pattern
from .plots import ImagePreview, MTFPlot, VisPlot
from .project import OutputSpec
from .vis import QUANTITIES, field_of, probe_text

__all__ = ["InputTab", "OutputTab", "ProcessTab", "LogTab", "VisTab", "Tooltip",
           "ScrollFrame"]

ERR = "#b00020"


class Tooltip:
    """A small window with ``text`` shown while the pointer rests on ``widget``."""

    def __init__(self, widget, text: str):
        self.widget, self.text, self.tip = widget, text, None
        widget.bind("<Enter>", self._show, add="+")
        widget.bind("<Leave>", self._hide, add="+")

    def _show(self, _e=None):
        if self.tip is not None or not self.text:
            return
        x = self.widget.winfo_rootx() + 12
        y = self.widget.winfo_rooty() + self.widget.winfo_height() + 2
        self.tip = tk.Toplevel(self.widget)
        self.tip.wm_overrideredirect(True)
        self.tip.wm_geometry(f"+{x}+{y}")
        tk.Label(self.tip, text=self.text, justify="left", background="#ffffe0",
                 relief="solid", borderwidth=1, wraplength=360).pack()

    def _hide(self, _e=None):
        if self.tip is not None:
            self.tip.destroy()
            self.tip = None


class ScrollFrame(ttk.Frame):
    """A vertically scrolled frame: put widgets in ``.body``."""

    def __init__(self, parent, **kw):
        super().__init__(parent, **kw)
        self.canvas = tk.Canvas(self, highlightthickness=0, borderwidth=0)
        self.bar = ttk.Scrollbar(self, orient="vertical", command=self.canvas.yview)
        self.body = ttk.Frame(self.canvas)
        self._win = self.canvas.create_window((0, 0), window=self.body, anchor="nw")
        self.canvas.configure(yscrollcommand=self.bar.set)
        self.canvas.pack(side="left", fill="both", expand=True)
        self.bar.pack(side="right", fill="y")
        self.body.bind("<Configure>", lambda e: self.canvas.configure(
            scrollregion=self.canvas.bbox("all")))
        self.canvas.bind("<Configure>", lambda e: self.canvas.itemconfigure(
            self._win, width=e.width))


def _grey(image):
    a = np.asarray(image, np.float32)
    return a.mean(axis=2) if a.ndim == 3 else a


class _Tab(ttk.Frame):
    def __init__(self, parent, app):
        super().__init__(parent, padding=6)
        self.app = app
        self.project = None
        self.process = None
        self.message = ttk.Label(self, foreground=ERR, wraplength=900, justify="left")

    def say(self, text: str, *, error: bool = True) -> None:
        """A message in the tab (red for errors) and, for errors, in the Log tab."""
        self.message.configure(text=text, foreground=ERR if error else "#1b5e20")
        if error and text:
            self.app.log("ERROR", text)

    # the folder of a tab of frames (``self.v["folder"]``, ``detect``, ``apply``)
    def browse_folder(self) -> None:
        """Ask for the folder of the frames, then detect their names' pattern."""
        d = filedialog.askdirectory(parent=self, initialdir=self.v["folder"].get() or ".")
        if d:
            self.v["folder"].set(d)
            self.detect()

    def detect_folder(self, put) -> None:
        """The frame-name pattern of the folder (:func:`inputs.detect_pattern`): each
        found field to ``put(key, value)`` (None as ""), then ``apply()``; a folder without
        one said in the tab."""
        folder = self.v["folder"].get().strip()
        try:
            # a folder only the daemon can list: listed in the worker thread, then again
            listings, loading = self.app.remote_listings(
                [folder], slot=f"detect-{id(self)}", then=lambda: self.detect_folder(put))
            if loading:
                self.say("listing the folder on the daemon…", error=False)
                return
            found = detect_pattern(folder, listing=listings.get(
                str(Path(folder).expanduser()) if folder else ""))
        except PairsError as exc:
            self.say(str(exc))
            return
        for k, val in found.items():
            put(k, "" if val is None else str(val))
        self.apply()


# -- Input -------------------------------------------------------------------------------
class InputTab(_Tab):
    def __init__(self, parent, app):
        super().__init__(parent, app)
        self.v = {k: tk.StringVar() for k in ("folder", "pattern_a", "pattern_b", "template",
                                               "first", "count", "step")}
        self.mode = tk.StringVar(value="pattern")
        self.pairing = tk.StringVar(value="pairs")
        self.frame_ab = tk.StringVar(value="A")
        self.contrast = tk.DoubleVar(value=99.5)
        top = ttk.Frame(self)
        top.pack(fill="x")
        ttk.Label(top, text="Folder").grid(row=0, column=0, sticky="w")
        e = ttk.Entry(top, textvariable=self.v["folder"], width=60)
        e.grid(row=0, column=1, columnspan=5, sticky="we", padx=4)
        e.bind("<Return>", lambda _e: self.apply())
        Tooltip(e, "The folder holding the images (TIFF, PNG, BMP, JPEG).")
        ttk.Button(top, text="Browse...", command=self.browse_folder).grid(row=0, column=6)
        b = ttk.Button(top, text="Detect", command=self.detect)
        b.grid(row=0, column=7, padx=4)
        Tooltip(b, "Guess the frame A / frame B patterns or the numbered sequence from the "
                   "file names.")
        ttk.Radiobutton(top, text="Frame A / B patterns", variable=self.mode, value="pattern",
                        command=self.apply).grid(row=1, column=0, columnspan=2, sticky="w")
        ttk.Label(top, text="A").grid(row=1, column=2, sticky="e")
        for col, key in ((3, "pattern_a"), (5, "pattern_b")):
            w = ttk.Entry(top, textvariable=self.v[key], width=16)
            w.grid(row=1, column=col, sticky="w", padx=2)
            w.bind("<FocusOut>", lambda _e: self.apply())
            w.bind("<Return>", lambda _e: self.apply())
            Tooltip(w, "File-name pattern with * and ? wildcards, e.g. *_a.tif")
        ttk.Label(top, text="B").grid(row=1, column=4, sticky="e")
        ttk.Radiobutton(top, text="Numbered sequence", variable=self.mode, value="sequence",
                        command=self.apply).grid(row=2, column=0, columnspan=2, sticky="w")
        ttk.Label(top, text="template").grid(row=2, column=2, sticky="e")
        w = ttk.Entry(top, textvariable=self.v["template"], width=16)
        w.grid(row=2, column=3, sticky="w", padx=2)
        w.bind("<FocusOut>", lambda _e: self.apply())
        Tooltip(w, "File name with {} (or {:05d}) for the frame number, e.g. img_{:05d}.tif")
        row = ttk.Frame(top)
        row.grid(row=3, column=0, columnspan=8, sticky="w", pady=2)
        for key, label, tip in (("first", "First", "First frame number (pattern mode: first "
                                                   "pair, from 0)"),
                                ("count", "Count", "How many frames (sequence) or pairs "
                                                   "(patterns); empty: all"),
                                ("step", "Step", "Take every step-th frame / pair")):
            ttk.Label(row, text=label).pack(side="left")
            w = ttk.Entry(row, textvariable=self.v[key], width=7)
            w.pack(side="left", padx=(2, 10))
            w.bind("<FocusOut>", lambda _e: self.apply())
            w.bind("<Return>", lambda _e: self.apply())
            Tooltip(w, tip)
        ttk.Radiobutton(row, text="pairs 1-2, 3-4", variable=self.pairing, value="pairs",
                        command=self.apply).pack(side="left")
        ttk.Radiobutton(row, text="time-resolved 1-2, 2-3", variable=self.pairing,
                        value="time-resolved", command=self.apply).pack(side="left", padx=6)
        ttk.Button(row, text="Update list", command=self.apply).pack(side="left", padx=8)
        top.columnconfigure(1, weight=1)
        self.message.pack(fill="x", pady=2)
        pane = ttk.PanedWindow(self, orient="horizontal")
        pane.pack(fill="both", expand=True)
        left = ttk.Frame(pane)
        self.count_label = ttk.Label(left, text="")
        self.count_label.pack(anchor="w")
        self.table = ttk.Treeview(left, columns=("a", "b", "status"), show="headings",
                                  height=12, selectmode="browse")
        for c, t, w in (("a", "Frame A", 150), ("b", "Frame B", 150), ("status", "Status", 220)):
            self.table.heading(c, text=t)
            self.table.column(c, width=w, stretch=True)
        self.table.tag_configure("bad", foreground=ERR)
        sb = ttk.Scrollbar(left, orient="vertical", command=self.table.yview)
        self.table.configure(yscrollcommand=sb.set)
        self.table.pack(side="left", fill="both", expand=True)
        sb.pack(side="left", fill="y")
        self.table.bind("<<TreeviewSelect>>", lambda _e: self.show_selected())
        pane.add(left, weight=1)
        right = ttk.Frame(pane)
        ctl = ttk.Frame(right)
        ctl.pack(fill="x")
        ttk.Radiobutton(ctl, text="A", variable=self.frame_ab, value="A",
                        command=self.show_selected).pack(side="left")
        ttk.Radiobutton(ctl, text="B", variable=self.frame_ab, value="B",
                        command=self.show_selected).pack(side="left")
        ttk.Label(ctl, text="  contrast").pack(side="left")
        s = ttk.Scale(ctl, from_=90.0, to=100.0, variable=self.contrast,
                      command=lambda _v: self.preview.set_contrast(self.contrast.get()))
        s.pack(side="left", fill="x", expand=True)
        Tooltip(s, "Upper limit of the grey scale, as a percentile of the frame")
        self.preview = ImagePreview(right)
        self.preview.widget.pack(fill="both", expand=True)
        pane.add(right, weight=1)
        self.entries = []

    def load(self, project, process):
        self.project, self.process = project, process
        spec = process.input
        for k in self.v:
            val = getattr(spec, k)
            self.v[k].set("" if val is None else str(val))
        self.mode.set(spec.mode)
        self.pairing.set(spec.pairing)
        self.say("", error=False)
        self.refresh()

    def spec(self) -> InputSpec:
        d = {k: self.v[k].get().strip() for k in self.v}
        return InputSpec(folder=d["folder"], mode=self.mode.get(), pattern_a=d["pattern_a"],
                         pattern_b=d["pattern_b"], template=d["template"], first=d["first"] or 0,
                         count=d["count"] or None, step=d["step"] or 1,
                         pairing=self.pairing.get())

    def apply(self):
        if self.process is None:
            return
        try:
            spec = self.spec()
        except ConfigError as exc:
            self.say(str(exc))
            return
        self.process.input = spec
        self.app.changed()
        self.refresh()

    def detect(self):
        def put(k, val):
            if k == "mode":
                self.mode.set(val)
            elif k in self.v:
                self.v[k].set(val)

        self.detect_folder(put)

    def refresh(self):
        self.table.delete(*self.table.get_children())
        self.entries = []
        if self.process is None:
            return
        spec = self.process.input
        try:
            # a folder this machine cannot list (a remote daemon's): the daemon lists it,
            # in a worker thread; this runs again when it has
            listings, loading = self.app.remote_listings([spec.folder], slot="input-list",
                                                         then=self.refresh)
            if loading:
                self.count_label.configure(text="listing the folder on the daemon…")
                self.preview.show(None, title="listing the folder on the daemon…")
                return
            self.entries = spec.pairs(check=True, listing=listings.get(spec.folder_key()))
        except PairsError as exc:
            self.count_label.configure(text="no pairs")
            self.preview.show(None, title="no image")
            if self.process.input.folder:
                self.say(str(exc))
            else:
                self.say("choose the folder of the images", error=False)
            return
        bad = 0
        for e in self.entries:
            ok = e.ok
            bad += not ok
            self.table.insert("", "end", iid=str(e.index), values=(
                e.a.name, e.b.name, "ok " + ("x".join(map(str, e.shape)) if e.shape else "")
                if ok else e.problem), tags=() if ok else ("bad",))
        self.count_label.configure(text=f"{len(self.entries)} pairs"
                                   + (f", {bad} with problems" if bad else ""))
        if bad:
            first = next(e for e in self.entries if not e.ok)
            self.say(f"{bad} of {len(self.entries)} pairs cannot be processed, e.g. pair "
                     f"{first.index}: {first.problem}")
        else:
            self.say("", error=False)
        if self.entries:
            self.table.selection_set("0")
            self.show_selected()

    def show_selected(self):
        sel = self.table.selection()
        if not sel or not self.entries:
            return
        e = self.entries[int(sel[0])]
        path = e.a if self.frame_ab.get() == "A" else e.b
        # a frame this machine cannot read comes from the daemon in a worker thread:
        # "loading" meanwhile, then this again (unless another frame was chosen since)
        img, loading = self.app.frame_later(path, slot="input", then=self.show_selected)
        self.preview.show(img, contrast=self.contrast.get(),
                          title=f"pair {e.index}, frame {self.frame_ab.get()}: {path.name}"
                          if img is not None else f"{path.name}: loading from the "
                          "daemon…" if loading else f"{path.name}: cannot be read")


# -- Output ------------------------------------------------------------------------------
TOOLS = ("region of interest", "mask rectangle", "mask polygon", "ruler (px/mm)")


class OutputTab(_Tab):
    def __init__(self, parent, app):
        super().__init__(parent, app)
        self.v = {k: tk.StringVar() for k in ("folder", "px_per_mm", "dt_s", "y0", "x0", "h",
                                               "w", "rotate", "flip")}
        g = ttk.Frame(self)
        g.pack(fill="x")
        rows = (("folder", "Output folder", 50, "Results go to <folder>/<process>/run_NNN/"
                 "pair_NNNNN.nc (netCDF-4); a run never overwrites an earlier one."),
                ("px_per_mm", "Scale (px/mm)", 10, "Image scale; with the time between "
                 "frames the plots show mm and m/s. Empty: px."),
                ("dt_s", "Time between frames (s)", 10, "Δt between frame A and B, in s."))
        for r, (k, label, width, tip) in enumerate(rows):
            ttk.Label(g, text=label).grid(row=r, column=0, sticky="w", pady=2)
            e = ttk.Entry(g, textvariable=self.v[k], width=width)
            e.grid(row=r, column=1, sticky="w", padx=4)
            e.bind("<FocusOut>", lambda _e: self.apply())
            e.bind("<Return>", lambda _e: self.apply())
            Tooltip(e, tip)
        ttk.Button(g, text="Browse...", command=self.browse).grid(row=0, column=2)
        roi = ttk.LabelFrame(self, text="Region of interest and geometry (PIV processes)",
                             padding=4)
        roi.pack(fill="x", pady=6)
        for i, (k, label) in enumerate((("y0", "y0"), ("x0", "x0"), ("h", "height"),
                                        ("w", "width"))):
            ttk.Label(roi, text=label).grid(row=0, column=2 * i, sticky="e")
            e = ttk.Entry(roi, textvariable=self.v[k], width=7)
            e.grid(row=0, column=2 * i + 1, padx=(2, 8))
            e.bind("<FocusOut>", lambda _e: self.apply())
            e.bind("<Return>", lambda _e: self.apply())
            Tooltip(e, "Region of interest (px, on the rotated/flipped image); empty: the "
                       "whole image. Or drag a rectangle on the image below.")
        ttk.Button(roi, text="Whole image", command=self.clear_roi).grid(row=0, column=8)
        ttk.Label(roi, text="rotate").grid(row=1, column=0, sticky="e")
        cb = ttk.Combobox(roi, textvariable=self.v["rotate"], values=("0", "90", "180", "270"),
                          width=5, state="readonly")
        cb.grid(row=1, column=1, sticky="w", pady=2)
        cb.bind("<<ComboboxSelected>>", lambda _e: self.apply())
        Tooltip(cb, "Rotation counter-clockwise, degrees (as numpy.rot90)")
        ttk.Label(roi, text="flip").grid(row=1, column=2, sticky="e")
        cb = ttk.Combobox(roi, textvariable=self.v["flip"],
                          values=("none", "horizontal", "vertical"), width=10, state="readonly")
        cb.grid(row=1, column=3, columnspan=2, sticky="w")
        cb.bind("<<ComboboxSelected>>", lambda _e: self.apply())
        tools = ttk.LabelFrame(self, text="Draw on the frame", padding=4)
        tools.pack(fill="x")
        self.tool = tk.StringVar(value="region of interest")
        cb = ttk.Combobox(tools, textvariable=self.tool, values=TOOLS, width=20,
                          state="readonly")
        cb.pack(side="left")
        cb.bind("<<ComboboxSelected>>", lambda _e: self.set_tool())
        Tooltip(cb, "What a drag or click on the frame does: the region of interest "
                    "(drag); a mask rectangle (drag) or polygon (click the vertices, click "
                    "the first again to close; Esc drops it) over a body in view, whose "
                    "vectors the engine leaves out; the ruler (click two points of known "
                    "distance, type it, Set px/mm)")
        b = ttk.Button(tools, text="Remove last mask", command=self.remove_mask)
        b.pack(side="left", padx=(8, 2))
        ttk.Button(tools, text="Clear masks", command=self.clear_masks).pack(side="left")
        ttk.Label(tools, text="  ruler (mm)").pack(side="left")
        self.ruler_mm = tk.StringVar()
        e = ttk.Entry(tools, textvariable=self.ruler_mm, width=8)
        e.pack(side="left", padx=2)
        e.bind("<Return>", lambda _e: self.set_scale())
        Tooltip(e, "The distance between the ruler's two points on the frame, in mm")
        ttk.Button(tools, text="Set px/mm", command=self.set_scale).pack(side="left")
        self.tool_info = ttk.Label(tools, text="")
        self.tool_info.pack(side="left", padx=6)
        self.message.pack(fill="x")
        self.preview = ImagePreview(self, size=(5.0, 3.4))
        self.preview.widget.pack(fill="both", expand=True)
        self._selector = None
        self._click_cid = None
        self.ruler = Ruler()
        self.masks: MaskEditor | None = None
        self._geometry = (0, "none")
        self._raw_shape = None

    def load(self, project, process):
        self.project, self.process = project, process
        o = process.output
        self.v["folder"].set(o.folder)
        self.v["px_per_mm"].set("" if o.px_per_mm is None else f"{o.px_per_mm:g}")
        self.v["dt_s"].set("" if o.dt_s is None else f"{o.dt_s:g}")
        pre = process.config.get("preprocess", {}) if process.kind == "piv" else {}
        roi = pre.get("roi")
        for k, val in zip(("y0", "x0", "h", "w"), roi or ("", "", "", ""), strict=True):
            self.v[k].set(str(val))
        self.v["rotate"].set(str(pre.get("rotate", 0)))
        self.v["flip"].set(pre.get("flip", "none"))
        self.say("", error=False)
        self.show_image()

    def show_image(self):
        img, loading = None, False
        if self.process is not None:
            try:
                entries = self.process.input.pairs(
                    listing=self.app.known_listing(self.process.input))
            except PairsError:
                entries = None
            if entries:  # one only the daemon reads: fetched in the background
                img, loading = self.app.frame_later(entries[0].a, slot="output",
                                                    then=self.show_image)
        self._raw_shape = None if img is None else tuple(img.shape[:2])
        self.masks = None
        if img is not None and self.process.kind == "piv":
            from pairs_cl.preprocess import PreprocessConfig, apply

            pre = dict(self.process.config.get("preprocess", {}))
            self._geometry = (pre.get("rotate", 0), pre.get("flip", "none"))
            geo = PreprocessConfig(rotate=self._geometry[0], flip=self._geometry[1])
            img = apply(img, geo)
            self.masks = MaskEditor(self.process.config, self._raw_shape, *self._geometry)
        self.preview.show(img, title="drag or click to draw (the tool above)"
                          if img is not None else "loading the frame from the daemon…"
                          if loading else "no input image")
        if img is not None:
            self.preview.show_roi(self.process.config.get("preprocess", {}).get("roi")
                                  if self.process.kind == "piv" else None)
            self.set_tool()

    def set_tool(self):
        """Connect the drawing tool chosen above to the frame."""
        from matplotlib.widgets import PolygonSelector, RectangleSelector

        if self._selector is not None:
            self._selector.set_active(False)
            self._selector = None
        if self._click_cid is not None:
            self.preview.canvas.mpl_disconnect(self._click_cid)
            self._click_cid = None
        if self.preview.image is None:
            return
        tool = self.tool.get()
        ax = self.preview.ax
        if tool == "region of interest":
            self._selector = RectangleSelector(ax, self._on_select, useblit=False,
                                               button=[1], interactive=False)
        elif tool == "mask rectangle":
            self._selector = RectangleSelector(ax, self._on_mask_rect, useblit=False,
                                               button=[1], interactive=False,
                                               props={"ec": "red", "fill": False})
        elif tool == "mask polygon":
            self._selector = PolygonSelector(ax, self._on_mask_polygon, useblit=False,
                                             props={"color": "red"})
        else:  # ruler
            self._click_cid = self.preview.canvas.mpl_connect("button_press_event",
                                                              self._on_ruler_click)
        self.show_shapes()

    def show_shapes(self):
        polys = self.masks.display_polygons() if self.masks is not None else []
        self.preview.show_shapes(polys, self.ruler.points)
        n = len(polys)
        ruler = (f"ruler {self.ruler.length_px:.1f} px" if self.ruler.length_px is not None
                 else f"ruler: {len(self.ruler.points)}/2 points")
        self.tool_info.configure(text=f"{n} mask polygon(s); {ruler}")

    def _store_masks(self) -> None:
        try:
            self.process.config = self.masks.apply(self.process.config)
        except ConfigError as exc:
            self.say(str(exc))
            return
        self.say("", error=False)
        self.show_shapes()
        self.app.changed()

    def _on_mask_rect(self, press, release):
        if self.masks is None or press.xdata is None or release.xdata is None:
            return
        try:
            self.masks.add_rectangle(press.xdata, press.ydata, release.xdata, release.ydata)
        except ConfigError as exc:
            self.say(str(exc))
            return
        self._store_masks()

    def _on_mask_polygon(self, verts):
        if self.masks is None:
            return
        try:
            self.masks.add_polygon(verts)
        except ConfigError as exc:
            self.say(str(exc))
            return
        self._store_masks()
        self.set_tool()  # a fresh selector for the next polygon

    def add_mask_polygon(self, verts):
        """A polygon in the frame's display coordinates (what the selector gives)."""
        self._on_mask_polygon(verts)

    def remove_mask(self):
        if self.masks is not None and self.masks.remove_last():
            self._store_masks()

    def clear_masks(self):
        if self.masks is not None and self.masks.polygons:
            self.masks.clear()
            self._store_masks()

    def _on_ruler_click(self, event):
        if event.inaxes is not self.preview.ax or event.button != 1 or event.xdata is None:
            return
        self.ruler_click(event.xdata, event.ydata)

    def ruler_click(self, x, y):
        self.ruler.click(x, y)
        self.show_shapes()

    def set_scale(self):
        """px/mm from the ruler and the typed distance, into the scale field."""
        try:
            scale = self.ruler.px_per_mm(self.ruler_mm.get().strip())
        except ConfigError as exc:
            self.say(str(exc))
            return
        self.v["px_per_mm"].set(f"{scale:.6g}")
        self.apply()
        if not self.message.cget("text"):
            self.say(f"scale {scale:.6g} px/mm: {self.ruler.length_px:.2f} px over "
                     f"{self.ruler_mm.get().strip()} mm", error=False)

    def _on_select(self, press, release):
        x0, x1 = sorted((press.xdata, release.xdata))
        y0, y1 = sorted((press.ydata, release.ydata))
        vals = (round(y0 + 0.5), round(x0 + 0.5), round(y1 - y0), round(x1 - x0))
        for k, val in zip(("y0", "x0", "h", "w"), vals, strict=True):
            self.v[k].set(str(max(int(val), 0)))
        self.apply()

    def clear_roi(self):
        for k in ("y0", "x0", "h", "w"):
            self.v[k].set("")
        self.apply()

    def browse(self):
        d = filedialog.askdirectory(parent=self, initialdir=self.v["folder"].get() or ".")
        if d:
            self.v["folder"].set(d)
            self.apply()

    def apply(self):
        if self.process is None:
            return
        try:
            out = OutputSpec(self.v["folder"].get().strip() or "results",
                             self.v["px_per_mm"].get().strip() or None,
                             self.v["dt_s"].get().strip() or None)
        except ConfigError as exc:
            self.say(str(exc))
            return
        self.process.output = out
        if self.process.kind == "piv":
            parts = [self.v[k].get().strip() for k in ("y0", "x0", "h", "w")]
            if not any(parts):
                roi = None
            else:
                roi = []
                for p in parts:
                    try:
                        roi.append(int(p))
                    except ValueError:
                        roi.append(p)  # the config says what is wrong with it
            new = dict(self.process.config)
            new["preprocess"] = {**new.get("preprocess", {}), "roi": roi,
                                 "rotate": int(self.v["rotate"].get() or 0),
                                 "flip": self.v["flip"].get() or "none"}
            try:
                self.process.config = PIVConfig.from_dict(new).to_dict()
            except ConfigError as exc:
                self.say(str(exc))
                return
            self.preview.show_roi(self.process.config["preprocess"]["roi"])
        self.say("", error=False)
        self.app.changed()


# -- Process -----------------------------------------------------------------------------
class ProcessTab(_Tab):
    def __init__(self, parent, app):
        super().__init__(parent, app)
        self.form: ProcessForm | None = None
        self.preset = tk.StringVar()
        self.level = tk.StringVar(value="simple")
        top = ttk.Frame(self)
        top.pack(fill="x")
        ttk.Label(top, text="Preset").pack(side="left")
        from pairs_cl.presets import preset_names

        self.preset_box = ttk.Combobox(top, textvariable=self.preset, state="readonly",
                                       values=preset_names(), width=16)
        self.preset_box.pack(side="left", padx=4)
        self.preset_box.bind("<<ComboboxSelected>>", lambda _e: self.set_preset())
        Tooltip(self.preset_box, "preview: fastest look; fast: 2 passes; accurate: 4 passes "
                                 "with B-splines; high-resolution: more iterations; adaptive: "
                                 "Astarita 2009 (docs/presets.md)")
        for lv in ("simple", "advanced", "expert"):
            ttk.Radiobutton(top, text=lv, variable=self.level, value=lv,
                            command=self.set_level).pack(side="left", padx=4)
        self.summary = ttk.Label(self, text="", wraplength=900)
        self.summary.pack(fill="x", pady=2)
        self.message.pack(fill="x")
        body = ttk.PanedWindow(self, orient="horizontal")
        body.pack(fill="both", expand=True)
        self.scroll = ScrollFrame(body)
        body.add(self.scroll, weight=3)
        right = ttk.Frame(body)
        self.mtf = MTFPlot(right)
        self.mtf.widget.pack(fill="both", expand=True)
        ttk.Label(right, text="The method as planned (the engine's MethodPlan.describe())"
                  ).pack(anchor="w")
        self.plan = tk.Text(right, height=7, wrap="word", state="disabled",
                            font=("TkFixedFont", 8), background="#f4f4f4")
        self.plan.pack(fill="x")
        body.add(right, weight=2)
        self.widgets: dict = {}
        self._mtf_token = 0
        self.mtf_shown = 0  # token of the curves on screen

    def load(self, project, process):
        self.project, self.process = project, process
        for w in self.scroll.body.winfo_children():
            w.destroy()
        self.widgets = {}
        if process.kind not in ("piv", "stereo"):
            self.form = None
            self.preset_box.configure(state="disabled")
            text = ("Minimum background: the per-pixel historical minimum of the frames A "
                    "and of the frames B of the input, written as background_a.tif and "
                    "background_b.tif in the output folder; a PIV process subtracts it when "
                    "its 'background' names this process." if process.kind == "background"
                    else "Calibration: the target images, clicks and model are set in the "
                         "CalVi tab; Run (F5) detects, fits and writes the camera model file.")
            ttk.Label(self.scroll.body, text=text, wraplength=600).pack(anchor="w")
            self.summary.configure(text=process.kind_name)
            self.mtf.message("no MTF for this process")
            return
        self.preset_box.configure(state="readonly")
        self.form = ProcessForm(process)
        self.preset.set(process.preset or "custom")
        self.level.set(process.level)
        self.build()

    def build(self):
        for w in self.scroll.body.winfo_children():
            w.destroy()
        self.widgets = {}
        f = self.form
        grid = ttk.Frame(self.scroll.body)
        grid.pack(fill="x", anchor="w")
        for r, fld in enumerate(f.fields()):
            ttk.Label(grid, text=fld.label).grid(row=r, column=0, sticky="w", pady=1)
            var = tk.StringVar(value=f.text(fld.path))
            if fld.kind in ("choice", "optchoice"):
                values = list(fld.choices) + (["none"] if fld.kind == "optchoice" else [])
                w = ttk.Combobox(grid, textvariable=var, values=values, width=18,
                                 state="readonly")
                w.bind("<<ComboboxSelected>>", lambda _e, p=fld.path, v=var: self.set(p, v))
            else:
                w = ttk.Entry(grid, textvariable=var, width=20)
                w.bind("<FocusOut>", lambda _e, p=fld.path, v=var: self.set(p, v))
                w.bind("<Return>", lambda _e, p=fld.path, v=var: self.set(p, v))
            w.grid(row=r, column=1, sticky="w", padx=4)
            Tooltip(w, fld.tip)
            ttk.Label(grid, text=fld.unit).grid(row=r, column=2, sticky="w")
            err = ttk.Label(grid, text="", foreground=ERR, wraplength=420)
            err.grid(row=r, column=3, sticky="w")
            self.widgets[fld.path] = (var, w, err)
        if self.level.get() == "expert":
            self._build_passes()
        self.update_summary()

    def _build_passes(self):
        box = ttk.LabelFrame(self.scroll.body, text="Passes", padding=4)
        box.pack(fill="x", pady=6, anchor="w")
        cols = [c[0] for c in PASS_COLUMNS]
        self.pass_table = ttk.Treeview(box, columns=cols, show="headings",
                                       height=min(8, len(self.form.passes()) + 1))
        for key, head, _kind, _tip in PASS_COLUMNS:
            self.pass_table.heading(key, text=head)
            self.pass_table.column(key, width=78, stretch=False)
        self.pass_table.pack(fill="x")
        self.pass_table.bind("<<TreeviewSelect>>", lambda _e: self._pass_selected())
        edit = ttk.Frame(box)
        edit.pack(fill="x", pady=2)
        self.pass_vars = {}
        for key, head, _kind, tip in PASS_COLUMNS:
            ttk.Label(edit, text=head).pack(side="left")
            var = tk.StringVar()
            e = ttk.Entry(edit, textvariable=var, width=7)
            e.pack(side="left", padx=(1, 5))
            e.bind("<Return>", lambda _e: self.apply_pass())
            Tooltip(e, tip)
            self.pass_vars[key] = var
        bar = ttk.Frame(box)
        bar.pack(fill="x")
        ttk.Button(bar, text="Apply to pass", command=self.apply_pass).pack(side="left")
        ttk.Button(bar, text="Add pass", command=self.add_pass).pack(side="left", padx=4)
        ttk.Button(bar, text="Remove pass", command=self.remove_pass).pack(side="left")
        self._fill_passes()

    def _fill_passes(self):
        t = self.pass_table
        t.delete(*t.get_children())
        for i, row in enumerate(self.form.passes()):
            t.insert("", "end", iid=str(i), values=[row[c[0]] for c in PASS_COLUMNS])
        t.configure(height=min(8, len(self.form.passes()) + 1))
        t.selection_set("0")

    def _pass_selected(self):
        sel = self.pass_table.selection()
        if sel:
            row = self.form.passes()[int(sel[0])]
            for k, var in self.pass_vars.items():
                var.set(row[k])

    def _selected_pass(self) -> int:
        sel = self.pass_table.selection()
        return int(sel[0]) if sel else 0

    def apply_pass(self):
        i = self._selected_pass()
        for key, var in self.pass_vars.items():
            if var.get() == self.form.passes()[i][key]:
                continue
            err = self.form.set_pass(i, key, var.get())
            if err:
                self.say(err)
                return
        self.say("", error=False)
        self._fill_passes()
        self.pass_table.selection_set(str(i))
        self._changed()

    def add_pass(self):
        err = self.form.add_pass()
        self.say(err or "", error=bool(err))
        self._fill_passes()
        self._changed()

    def remove_pass(self):
        err = self.form.remove_pass(self._selected_pass())
        self.say(err or "", error=bool(err))
        self._fill_passes()
        self._changed()

    def set(self, path, var):
        if self.form is None:
            return
        err = self.form.set(path, var.get())
        _, widget, label = self.widgets[path]
        label.configure(text=err or "")
        if err:
            self.say(err)
        else:
            self.say("", error=False)
            self._changed()

    def _changed(self):
        self.preset.set(self.process.preset or "custom")
        self.update_summary()
        self.app.changed()

    def set_preset(self):
        if self.form is None:
            return
        err = self.form.set_preset(self.preset.get())
        if err:
            self.say(err)
            return
        self.build()
        self.app.changed()

    def set_level(self):
        if self.form is None:
            return
        self.form.set_level(self.level.get())
        self.build()
        self.app.changed()

    def update_summary(self):
        if self.form is None:
            return
        self.summary.configure(text=self.form.summary())
        blocking = self.form.blocking()
        if blocking:
            self.message.configure(text="Blocks the run: " + "; ".join(blocking))
        self.request_mtf()

    def request_mtf(self):
        """Recompute the MTF (the daemon computes it, asked by a thread of the window);
        the newest request wins."""
        self._mtf_token += 1
        token = self._mtf_token
        if not self.app.mtf_enabled:
            self.mtf.message("MTF off")
            self.show_plan("(the MTF and the plan are off in this window)")
            return
        self.mtf.message("MTF: computing...")
        shape = self.app.frame_shape(self.process, then=self.request_mtf, slot="plan")
        self.plan_shape = shape or (1024, 1024)
        self.show_plan("planning...")
        self.app.compute_mtf(self.process.config, self.plan_shape,
                             self.app.daemon_backend(),
                             done=lambda data, err: self.app.post(
                                 lambda: self._mtf_done(token, data, err, shape is None)))

    def show_plan(self, text: str) -> None:
        self.plan.configure(state="normal")
        self.plan.delete("1.0", "end")
        self.plan.insert("end", text)
        self.plan.configure(state="disabled")

    def plan_text(self) -> str:
        return self.plan.get("1.0", "end").strip()

    def _mtf_done(self, token, data, err, nominal=False):
        if token != self._mtf_token:
            return
        if data is None:
            self.mtf.message(f"MTF unavailable: {err}")
            self.show_plan(f"plan unavailable: {err}")
        else:
            curves, plan = data
            self.mtf.show(*curves, title="MTF of the configured method")
            self.show_plan(plan + ("\n(for a nominal 1024x1024 frame: the input has no "
                                   "readable frame yet)" if nominal else ""))
        self.mtf_shown = token


# -- Log ---------------------------------------------------------------------------------
class LogTab(_Tab):
    LEVELS = ("DEBUG", "INFO", "WARNING", "ERROR")

    def __init__(self, parent, app):
        super().__init__(parent, app)
        bar = ttk.Frame(self)
        bar.pack(fill="x")
        ttk.Label(bar, text="Show from level").pack(side="left")
        self.level = tk.StringVar(value="INFO")
        cb = ttk.Combobox(bar, textvariable=self.level, values=self.LEVELS, width=10,
                          state="readonly")
        cb.pack(side="left", padx=4)
        cb.bind("<<ComboboxSelected>>", lambda _e: self.rebuild())
        ttk.Button(bar, text="Clear", command=self.clear).pack(side="left", padx=4)
        frame = ttk.Frame(self)
        frame.pack(fill="both", expand=True)
        self.text = tk.Text(frame, wrap="word", height=20, state="disabled",
                            font=("TkFixedFont", 9))
        sb = ttk.Scrollbar(frame, orient="vertical", command=self.text.yview)
        self.text.configure(yscrollcommand=sb.set)
        self.text.pack(side="left", fill="both", expand=True)
        sb.pack(side="left", fill="y")
        self.text.tag_configure("ERROR", foreground=ERR)
        self.text.tag_configure("WARNING", foreground="#a65f00")
        self.text.tag_configure("DEBUG", foreground="#777777")
        self.lines: list = []

    def load(self, project, process):
        pass

    def _shown(self, level: str) -> bool:
        lv = self.LEVELS.index(level) if level in self.LEVELS else 1
        return lv >= self.LEVELS.index(self.level.get())

    def add(self, lines) -> None:
        import time as _t

        self.lines.extend(lines)
        del self.lines[:-5000]
        self.text.configure(state="normal")
        for ln in lines:
            if self._shown(ln.level):
                stamp = _t.strftime("%H:%M:%S", _t.localtime(ln.time))
                self.text.insert("end", f"{stamp} {ln.level:<7} {ln.text}\n", (ln.level,))
        self.text.configure(state="disabled")
        self.text.see("end")

    def rebuild(self):
        lines, self.lines = self.lines, []
        self.text.configure(state="normal")
        self.text.delete("1.0", "end")
        self.text.configure(state="disabled")
        self.add(lines)

    def clear(self):
        self.lines = []
        self.rebuild()

    def content(self) -> str:
        return self.text.get("1.0", "end")


# -- Vis ---------------------------------------------------------------------------------
class VisTab(_Tab):
    LIVE_INTERVAL_S = 0.5

    def __init__(self, parent, app):
        super().__init__(parent, app)
        bar = ttk.Frame(self)
        bar.pack(fill="x")
        ttk.Label(bar, text="Job").pack(side="left")
        self.job = tk.StringVar()
        self.job_box = ttk.Combobox(bar, textvariable=self.job, state="readonly", width=20)
        self.job_box.pack(side="left", padx=4)
        self.job_box.bind("<<ComboboxSelected>>", lambda _e: self.select_job())
        ttk.Button(bar, text="◀", width=3, command=lambda: self.step(-1)).pack(side="left")
        self.pair = tk.StringVar(value="0")
        e = ttk.Entry(bar, textvariable=self.pair, width=5)
        e.pack(side="left")
        e.bind("<Return>", lambda _e: self.show_pair(self._pair()))
        ttk.Button(bar, text="▶", width=3, command=lambda: self.step(1)).pack(side="left")
        Tooltip(e, "Pair number; Left / Right arrow keys step through the pairs")
        ttk.Label(bar, text="  Show").pack(side="left")
        self.quantity = tk.StringVar(value="vectors")
        cb = ttk.Combobox(bar, textvariable=self.quantity, values=QUANTITIES, width=10,
                          state="readonly")
        cb.pack(side="left", padx=4)
        cb.bind("<<ComboboxSelected>>", lambda _e: self.redraw())
        # the options of `pairs-cl piv --plot-*` (pairs_cl.plot.PlotOptions)
        self.limits = tk.StringVar()
        self.ref = tk.StringVar()
        self.axes = tk.StringVar(value="auto")
        for label, var, width, tip in (
                ("limits", self.limits, 7, "Colour limits 'min max' of the colour map "
                                           "(empty: rounded from the data), as "
                                           "--plot-limits"),
                ("ref", self.ref, 4, "Length of the reference arrow in the velocity's "
                                     "units (empty: a round value; 0: none), as "
                                     "--plot-reference")):
            ttk.Label(bar, text=label).pack(side="left")
            e = ttk.Entry(bar, textvariable=var, width=width)
            e.pack(side="left", padx=2)
            e.bind("<Return>", lambda _e: self.redraw())
            e.bind("<FocusOut>", lambda _e: self.redraw())
            Tooltip(e, tip)
        cb = ttk.Combobox(bar, textvariable=self.axes, values=("auto", "px"), width=5,
                          state="readonly")
        cb.pack(side="left", padx=2)
        cb.bind("<<ComboboxSelected>>", lambda _e: self.redraw())
        Tooltip(cb, "Axes: auto (mm and m/s when the result or the Output tab has a scale "
                    "and a time between frames) or px, as --plot-axes")
        self.with_image = tk.BooleanVar(value=True)
        self.frame_b = tk.BooleanVar(value=False)
        self.with_flags = tk.BooleanVar(value=True)
        self.follow = tk.BooleanVar(value=True)
        for text, var, tip in (("image", self.with_image, "The frame under the result"),
                               ("B", self.frame_b, "Frame B instead of frame A under the "
                                                   "result (key: b)"),
                               ("flags", self.with_flags, "Mark replaced (orange circles) and "
                                                          "rejected (red crosses) vectors"),
                               ("follow", self.follow, "Show each pair as it is finished")):
            c = ttk.Checkbutton(bar, text=text, variable=var, command=self.redraw)
            c.pack(side="left")
            Tooltip(c, tip)
        self.bar = bar
        self.message.pack(fill="x")
        self.info = ttk.Label(self, text="", anchor="center")
        self.info.pack(fill="x")
        self.plot = VisPlot(self)
        row2 = ttk.Frame(self)  # exports and the live modes, under the toolbar
        row2.pack(side="bottom", fill="x")
        bottom = ttk.Frame(self)
        bottom.pack(side="bottom", fill="x")
        from matplotlib.backends.backend_tkagg import NavigationToolbar2Tk

        # zoom / pan / home of matplotlib's own toolbar (a zoom is a full draw, after which
        # the blitting background is taken again)
        self.toolbar = NavigationToolbar2Tk(self.plot.canvas, bottom, pack_toolbar=False)
        self.toolbar.pack(side="left")
        ttk.Button(bottom, text="Export PNG...", command=self.export).pack(side="left",
                                                                          padx=6)
        self.probe = ttk.Label(bottom, text="", font=("TkFixedFont", 9))
        self.probe.pack(side="left", fill="x", padx=8)
        ttk.Label(row2, text="Export").pack(side="left")
        self.export_as = tk.StringVar(value="CSV (.csv)")
        cb = ttk.Combobox(row2, textvariable=self.export_as, values=list(EXPORTS),
                          width=26, state="readonly")
        cb.pack(side="left", padx=2)
        Tooltip(cb, "The format of Export data: CSV, Tecplot, MATLAB (PIVlab or PaIRS "
                    "layout), VTK, OpenPIV text, netCDF; in mm and m/s as well when the "
                    "Output tab has a scale and a time between frames")
        self.export_all = tk.BooleanVar(value=False)
        c = ttk.Checkbutton(row2, text="all pairs", variable=self.export_all)
        c.pack(side="left")
        Tooltip(c, "Every pair the job wrote (one file per pair), not only the shown one")
        ttk.Button(row2, text="Export data...", command=self.export_data).pack(
            side="left", padx=2)
        self.exported: list = []  # the files of the last export
        ttk.Separator(row2, orient="vertical").pack(side="left", fill="y", padx=8)
        self.live = tk.BooleanVar(value=False)
        c = ttk.Checkbutton(row2, text="live preview", variable=self.live,
                            command=lambda: self.app.set_live(self.live.get()))
        c.pack(side="left")
        Tooltip(c, "Show each preview result the daemon publishes (pairs pushed by an "
                   "acquisition program), with its counters")
        self.watch = tk.BooleanVar(value=False)
        c = ttk.Checkbutton(row2, text="watch input folder", variable=self.watch,
                            command=lambda: self.app.set_watch(self.watch.get()))
        c.pack(side="left", padx=4)
        Tooltip(c, "Preview each new pair an acquisition writes into the process's input "
                   "folder (paired as in the Input tab; a file is taken when its size has "
                   "stopped changing), through the daemon's live preview")
        self.row2 = row2
        self.plot.widget.pack(fill="both", expand=True)
        self.plot.canvas.mpl_connect("motion_notify_event", self._on_motion)
        self._live = None
        self._live_id = None
        self._live_t = 0.0
        self.datasets: dict = {}  # (job key, pair) -> dataset
        self.current = None  # (job, pair) asked for
        self.shown = None  # (job key, pair) on screen
        self.jobs: list = []

    def load(self, project, process):
        pass

    def set_jobs(self, jobs):
        self.jobs = [j for j in jobs if j.kind in ("piv", "stereo") and j.job_id]
        labels = [f"#{j.key} {j.process} ({j.shown_state})" for j in self.jobs]
        self.job_box.configure(values=labels)
        if self.current is not None:
            for i, j in enumerate(self.jobs):
                if j is self.current[0]:
                    self.job.set(labels[i])

    def _job(self):
        label = self.job.get()
        for j in self.jobs:
            if label.startswith(f"#{j.key} "):
                return j
        return self.jobs[-1] if self.jobs else None

    def _pair(self) -> int:
        try:
            return int(self.pair.get())
        except ValueError:
            return 0

    def select_job(self):
        job = self._job()
        if job is not None:
            self.show_pair(job.written[-1] if job.written else 0, job)

    def pair_written(self, job, pair):
        """A pair of a job was written: show it when following, at most every
        ``LIVE_INTERVAL_S`` (the newest pair then), so that drawing never crowds the loop."""
        if not self.follow.get():
            return
        self._live = (job, pair)
        if self._live_id is None:
            import time as _t

            wait = max(0.0, self.LIVE_INTERVAL_S - (_t.monotonic() - self._live_t))
            self._live_id = self.after(int(wait * 1000), self._show_live)

    def _show_live(self):
        import time as _t

        self._live_id = None
        self._live_t = _t.monotonic()
        if self._live is not None:
            job, pair = self._live
            self._live = None
            self.show_pair(pair, job)

    def show_pair(self, pair: int, job=None):
        job = job or self._job()
        if job is None:
            return
        pair = max(0, min(pair, max(job.pairs_total - 1, 0)))
        self.pair.set(str(pair))
        self.current = (job, pair)
        self.set_jobs(self.app.queue_jobs())
        ds = self.datasets.get((job.key, pair))
        if ds is None:
            self.app.fetch(job, pair)
            return
        self.redraw()

    def step(self, d: int):
        if self.current is not None:
            self.show_pair(self.current[1] + d, self.current[0])

    def got(self, key, pair, ds):
        if isinstance(ds, str):
            self.say(f"result of pair {pair}: {ds}")
            return
        self.datasets[(key, pair)] = ds
        while len(self.datasets) > 64:
            self.datasets.pop(next(iter(self.datasets)))
        if self.current is not None and (self.current[0].key, self.current[1]) == (key, pair):
            self.redraw()

    def plot_options(self):
        """The :class:`pairs_cl.plot.PlotOptions` of the toolbar's limits and reference
        arrow; raises its ConfigError (one line naming the option) on a bad value."""
        from pairs_cl.errors import ConfigError
        from pairs_cl.plot import PlotOptions

        def number(text, what):
            try:
                return float(text)
            except ValueError:
                raise ConfigError(f"plot {what} must be a number; got {text!r}") from None

        lim = self.limits.get().replace(",", " ").split()
        if len(lim) not in (0, 2):
            raise ConfigError(f"plot colour limits must be two numbers 'min max' (or "
                              f"empty); got {self.limits.get()!r}")
        vmin, vmax = (number(t, "colour limit") for t in lim) if lim else (None, None)
        ref = number(self.ref.get(), "reference arrow") if self.ref.get().strip() else None
        return PlotOptions(vmin=vmin, vmax=vmax, reference=ref, axes=self.axes.get(),
                           max_arrows=self.plot.ARROWS_PER_AXIS)

    def _field(self, ds, what, **scaling):
        """(field, options) of a result, or None with the reason in the message line."""
        try:
            opts = self.plot_options()
            return field_of(ds, axes=opts.axes, **scaling), opts
        except (KeyError, ValueError) as exc:  # ConfigError is a ValueError
            self.say(f"cannot show {what}: {exc}")
            return None

    def redraw(self):
        if self.current is None:
            return
        job, pair = self.current
        ds = self.datasets.get((job.key, pair))
        if ds is None:
            return
        proc = self.app.find_process(job)
        out = proc.output if proc is not None else OutputSpec()
        made = self._field(ds, f"pair {pair}", px_per_mm=out.px_per_mm, dt_s=out.dt_s)
        if made is None:
            return
        f, opts = made
        image = self.app.result_image(job, pair, proc, b=self.frame_b.get(),
                                      then=self.redraw) if self.with_image.get() else None
        title = (f"{job.process}, pair {pair}: {f.u.shape[1]}x{f.u.shape[0]} vectors, "
                 f"{100 * f.invalid_share():.1f} % replaced/rejected")
        if self.quantity.get() not in f.quantities:  # w of a 2C result
            self.quantity.set("vectors")
        outlines = ()
        if proc is not None and proc.kind == "piv" and \
                proc.config.get("preprocess", {}).get("mask_polygons"):
            raw = self.app.frame_shape(proc, then=self.redraw, slot="vis-shape")
            if raw is not None:
                outlines = mask_outlines(proc.config, raw)
        self.plot.show(f, self.quantity.get(), image=image, flags=self.with_flags.get(),
                       title=title, outlines=outlines, options=opts)
        scale = self.plot.scale_text()
        self.info.configure(text=title + (f"; {scale}" if scale else ""))
        self.shown = (job.key, pair)
        self.say("", error=False)

    def show_live(self, ds, feed) -> None:
        """The newest live-preview result (no frame under it: the daemon sends none)."""
        made = self._field(ds, "the preview result")
        if made is None:
            return
        f, opts = made
        title = f"live #{feed.last_seq}: {f.u.shape[1]}x{f.u.shape[0]} vectors"
        if self.quantity.get() not in f.quantities:
            self.quantity.set("vectors")
        self.plot.show(f, self.quantity.get(), image=None, flags=self.with_flags.get(),
                       title=title, options=opts)
        self.info.configure(text=title)

    def _on_motion(self, event):
        if self.plot.field is None or event.inaxes is not self.plot.ax:
            self.probe.configure(text="")
            return
        self.probe.configure(text=probe_text(self.plot.field, event.xdata, event.ydata))

    def export_data(self, path: str | None = None) -> bool:
        """The shown pair (or every pair of its job) in the chosen format, written in a
        worker thread; the outcome in the tab's message line and the Log tab."""
        import threading

        if self.current is None or self.shown is None:
            self.say("nothing to export: show a result first")
            return False
        job, pair = self.current
        label = self.export_as.get()
        if path is None:
            suffix = EXPORTS[label][1]
            path = filedialog.asksaveasfilename(parent=self, defaultextension=suffix,
                                                filetypes=[(label, "*" + suffix)])
        if not path:
            return False
        proc = self.app.find_process(job)
        out = proc.output if proc is not None else OutputSpec()
        every = self.export_all.get()
        ds = self.datasets.get(self.shown)  # what is on screen
        if ds is None and not every:
            self.say(f"the result of pair {pair} is not loaded yet")
            return False
        folder = job.copy_to or job.output_dir

        def work():
            from pairs_cl.errors import PairsError

            from .exports import export_job, export_pair

            try:
                if every:
                    files = export_job(folder, path, label, px_per_mm=out.px_per_mm,
                                       dt_s=out.dt_s)
                else:
                    files = export_pair(ds, path, label, px_per_mm=out.px_per_mm,
                                        dt_s=out.dt_s)
            except (PairsError, OSError, ValueError) as exc:
                msg = f"export to {path} failed: {exc}"
                self.app.post(lambda: self.say(msg))
                return
            except Exception as exc:  # never a silent worker: say it in the window
                msg = f"export to {path} failed: {exc!r}"
                self.app.post(lambda: self.say(msg))
                return
            self.app.post(lambda: self._exported(files))

        self.say(f"exporting to {path}...", error=False)
        threading.Thread(target=work, name="pairs-cl-gui-export", daemon=True).start()
        return True

    def _exported(self, files):
        self.exported = list(files)
        where = files[0] if len(files) == 1 else f"{len(files)} files, {files[0]}..."
        self.say(f"exported: {where}", error=False)
        self.app.log("INFO", f"exported {len(files)} file(s): {files[0]}")

    def export(self, path: str | None = None):
        if path is None:
            path = filedialog.asksaveasfilename(parent=self, defaultextension=".png",
                                                filetypes=[("PNG", "*.png")])
        if path:
            try:
                self.plot.export_png(path)
            except OSError as exc:
                self.say(f"cannot write {path}: {exc}")
                return
            self.say(f"figure written to {Path(path)}", error=False)
