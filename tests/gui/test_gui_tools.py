"""The window's tools on a real Tk (Xvfb): undo / redo of settings, the px/mm ruler, drawn
masks, the folder-watch live view, exports from the Vis tab; screenshots of each."""

from __future__ import annotations

import pytest
from _gui_helpers import start_server, write_pairs
from test_gui_window import _project, open_window, pump, screenshot

tk = pytest.importorskip("tkinter")


@pytest.fixture
def server_for_app(tmp_path):
    srv = start_server(tmp_path, delay=0.05)
    yield srv.connection_file
    srv.stop()


@pytest.fixture
def app(display, tmp_path, monkeypatch, server_for_app):
    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path / "config"))
    import gc

    a = open_window(tmp_path, server_for_app)
    yield a
    a.shutdown()
    del a
    gc.collect()  # here, in the Tk thread: not later in a daemon thread of the next test


def _key(root, widget, keysym, state="Control"):
    widget.focus_force()
    root.update()
    widget.event_generate(f"<{state}-{keysym}>")
    root.update()


def test_ctrl_z_and_ctrl_y_undo_and_redo_setting_edits(app, tmp_path, frames):
    root = app.root
    folder = write_pairs(tmp_path / "data" / "imgs", frames)
    _proj, piv = _project(app, folder, tmp_path)
    pt, ot = app.tabs["Process"], app.tabs["Output"]
    start = piv.config["passes"][-1]["window"]
    var, widget, _label = pt.widgets[("final_window",)]
    var.set("16")
    pt.set(("final_window",), var)
    assert piv.config["passes"][-1]["window"] == [16, 16]
    ot.v["px_per_mm"].set("12.5")
    ot.apply()
    assert piv.output.px_per_mm == 12.5
    _key(root, ot, "z")
    assert piv.output.px_per_mm is None and ot.v["px_per_mm"].get() == ""
    _key(root, ot, "z")
    assert piv.config["passes"][-1]["window"] == start
    var, widget, _label = pt.widgets[("final_window",)]  # the tab was rebuilt
    assert var.get() == str(start[0])
    assert not app.undo() and "nothing to undo" in app.status_daemon.cget("text")
    _key(root, ot, "y")
    assert piv.config["passes"][-1]["window"] == [16, 16]
    assert pt.widgets[("final_window",)][0].get() == "16"
    _key(root, ot, "y")
    assert piv.output.px_per_mm == 12.5 and ot.v["px_per_mm"].get() == "12.5"
    assert not app.redo()


def _click(root, plot, x, y):
    """A left click at data point (x, y) of ``plot``'s axes, through Tk's own events."""
    root.update()
    dx, dy = plot.ax.transData.transform((x, y))
    h = plot.widget.winfo_height()
    # the figure may be drawn smaller than the widget's height on HiDPI: matplotlib's Tk
    # backend flips y with the canvas' height
    plot.widget.event_generate("<Motion>", x=int(dx), y=int(h - dy))
    plot.widget.event_generate("<ButtonPress-1>", x=int(dx), y=int(h - dy))
    plot.widget.event_generate("<ButtonRelease-1>", x=int(dx), y=int(h - dy))
    root.update()


@pytest.mark.slow
def test_ruler_and_masks_drawn_on_the_output_tab(app, tmp_path, frames, display, shots_dir):
    from types import SimpleNamespace as NS

    from pairs_cl.gui_tk.project import Project

    root = app.root
    folder = write_pairs(tmp_path / "data" / "imgs", frames)
    proj, piv = _project(app, folder, tmp_path)
    ot = app.tabs["Output"]
    app.nb.select(ot)
    pump(root, 0.3)
    assert ot.preview.image is not None and ot.preview.image.shape == (128, 128)
    # the ruler: two real clicks on the frame, 60 px apart; 6 mm -> 10 px/mm
    ot.tool.set("ruler (px/mm)")
    ot.set_tool()
    _click(root, ot.preview, 20.0, 30.0)
    _click(root, ot.preview, 80.0, 30.0)
    assert len(ot.ruler.points) == 2, ot.ruler.points
    assert ot.ruler.length_px == pytest.approx(60.0, abs=1.0)  # a click is a screen pixel
    ot.ruler_mm.set("0")
    ot.set_scale()
    assert "positive number (mm)" in ot.message.cget("text") and piv.output.px_per_mm is None
    ot.ruler_mm.set("6")
    ot.set_scale()
    assert piv.output.px_per_mm == pytest.approx(ot.ruler.length_px / 6)
    assert ot.v["px_per_mm"].get() == f"{piv.output.px_per_mm:.6g}"
    # masks: a dragged rectangle and a clicked polygon (the selectors' callbacks)
    ot.tool.set("mask rectangle")
    ot.set_tool()
    ot._on_mask_rect(NS(xdata=60.5, ydata=40.5), NS(xdata=90.5, ydata=100.5))
    ot.tool.set("mask polygon")
    ot.set_tool()
    ot.add_mask_polygon([(10, 100), (40, 100), (25, 125)])
    polys = piv.config["preprocess"]["mask_polygons"]
    assert len(polys) == 2 and polys[0][0] == [60.5, 40.5]
    assert "2 mask polygon(s)" in ot.tool_info.cget("text")
    ot.tool.set("ruler (px/mm)")
    ot.set_tool()
    pump(root, 0.3)
    screenshot(root, display, shots_dir, "output_masks_ruler")
    # saved in the project and read back
    path = proj.save(tmp_path / "masks.pairs.json")
    assert Project.load(path).processes[0].config["preprocess"]["mask_polygons"] == polys
    # undo the polygon, redo it
    assert app.undo() and len(piv.config["preprocess"]["mask_polygons"]) == 1
    assert app.redo() and len(piv.config["preprocess"]["mask_polygons"]) == 2
    # processed with the mask (the daemon gets the config), and outlined in Vis
    job = app.run_selected()
    assert job is not None, app.status_daemon.cget("text")
    try:
        pump(root, until=lambda: not job.active, timeout=30)
    except AssertionError:
        raise AssertionError((job.state, job.error, app.tabs["Log"].content()[-1500:])
                             ) from None
    assert job.state == "done", (job.state, job.error, app.tabs["Log"].content()[-800:])
    vis = app.tabs["Vis"]
    app.nb.select(vis)
    pump(root, until=lambda: vis.shown is not None, timeout=10)
    vis.redraw()
    pump(root, 0.3)
    assert len(vis.plot.outlines) == 2
    from matplotlib.patches import Polygon

    assert sum(isinstance(p, Polygon) for p in vis.plot.ax.patches) == 2
    screenshot(root, display, shots_dir, "vis_masks")


@pytest.mark.slow
def test_vis_exports_the_shown_pair_and_the_whole_job(app, tmp_path, frames, display,
                                                      shots_dir):
    import csv
    import io

    root = app.root
    folder = write_pairs(tmp_path / "data" / "imgs", frames)
    _proj, piv = _project(app, folder, tmp_path)
    ot = app.tabs["Output"]
    ot.v["px_per_mm"].set("10")
    ot.v["dt_s"].set("0.001")
    ot.apply()
    job = app.run_selected()
    assert job is not None, app.status_daemon.cget("text")
    pump(root, until=lambda: not job.active, timeout=30)
    assert job.state == "done", (job.state, job.error, app.tabs["Log"].content()[-800:])
    vis = app.tabs["Vis"]
    app.nb.select(vis)
    pump(root, until=lambda: vis.shown is not None, timeout=10)
    vis.export_as.set("CSV (.csv)")
    assert vis.export_data(str(tmp_path / "shown.csv"))
    pump(root, until=lambda: vis.exported, timeout=20)
    (f,) = vis.exported
    rows = list(csv.DictReader(io.StringIO(f.read_text())))
    ds = vis.datasets[(job.key, vis.shown[1])]
    assert len(rows) == ds.u.size and "U" in rows[0]
    assert float(rows[0]["u"]) == pytest.approx(float(ds.u.values.ravel()[0]), abs=1e-5)
    assert "exported:" in vis.message.cget("text")
    vis.exported = []
    vis.export_as.set("Tecplot (.dat)")
    vis.export_all.set(True)
    assert vis.export_data(str(tmp_path / "all.dat"))
    pump(root, until=lambda: vis.exported, timeout=30)
    assert sorted(p.name for p in vis.exported) == ["all_00000.dat", "all_00001.dat"]
    screenshot(root, display, shots_dir, "vis_export")


@pytest.mark.slow
def test_folder_watch_previews_pairs_an_acquisition_writes(app, tmp_path, frames, display,
                                                           shots_dir):
    import json
    import os
    import time

    from pairs_cl.gui_tk.app import Heartbeat

    root = app.root
    acq = tmp_path / "data" / "acq"
    acq.mkdir(parents=True)
    _proj, piv = _project(app, acq, tmp_path)
    vis = app.tabs["Vis"]
    app.nb.select(vis)
    vis.watch.set(True)
    app.set_watch(True)
    assert app.watch is not None and app.live is not None and vis.live.get()
    pump(root, until=lambda: app.live.state == "on", timeout=10)
    hb = Heartbeat(root, 10)
    hb.start()
    staging = tmp_path / "staging"
    for i in range(4):  # a pair every 0.4 s, each file renamed in when written
        write_pairs(staging, frames[i % 2:], n=1)
        for f in sorted(staging.glob("*.tif")):
            f.rename(acq / f.name.replace("run_000", f"run_{i:03d}"))
        pump(root, 0.4)
    pump(root, until=lambda: app.live.results >= 2 and app.watch.pushed >= 3, timeout=20)
    hb.stop()
    text = vis.message.cget("text")
    assert text.startswith("watching acq/:") and "new pairs, pushed" in text, text
    assert "received" in text
    # the process's configuration previews: its final 32 px windows, step 16 on 128 px
    assert vis.plot.field is not None and vis.plot.field.u.shape == (7, 7)
    stats = {**hb.stats(), "found": app.watch.found, "pushed": app.watch.pushed,
             "results": app.live.results, "load_1min": round(os.getloadavg()[0], 2)}
    (shots_dir / "heartbeat_watch.json").write_text(json.dumps(stats, indent=1))
    print(f"\nheartbeat lateness during the folder watch: {stats}")
    screenshot(root, display, shots_dir, "folder_watch")
    # the guard (the goal is p99 < 100 ms; measured 25 ms at load 2): one bound whatever
    # the load, so that the stall it guards against is caught
    assert stats["p99_ms"] < 250, stats
    vis.live.set(False)
    app.set_live(False)  # stops the watch as well
    assert app.watch is None and not vis.watch.get()
    time.sleep(0.1)
