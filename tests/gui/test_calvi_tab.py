"""The CalVi tab on a real Tk (Xvfb): two Scheimpflug cameras' rendered target plates at
three z, the origin and axis dots clicked on the image (events generated on the canvas),
a point left out by a click, detection and a Soloff fit by the daemon (calibration tasks
through the window's client), residuals, the model file; the calibration process then run
from the queue (on the daemon too)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from _calvi_helpers import PITCH, rig, write_targets
from test_gui_window import _reachable, open_window, pump, screenshot

from pairs_cl.gui_tk.calvi_session import calibration_file

tk = pytest.importorskip("tkinter")


@pytest.fixture
def calls(monkeypatch):
    """The calibration requests the daemon served (its handler, counted)."""
    from pairs_cl.daemon import handlers

    seen = []
    real = handlers.SHELL["calibrate_request"]

    def counted(state, msg):
        seen.append(("views" if "views" in msg.content else "images",
                     msg.content.get("fit", True), msg.content.get("save")))
        return real(state, msg)

    monkeypatch.setitem(handlers.SHELL, "calibrate_request", counted)
    return seen


@pytest.fixture
def app(display, tmp_path, monkeypatch, server_for_app, calls):
    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path / "config"))
    a = open_window(tmp_path, server_for_app)
    yield a
    a.shutdown()


@pytest.fixture
def server_for_app(tmp_path):
    from _gui_helpers import start_server

    srv = start_server(tmp_path, delay=0.05)
    yield srv.connection_file
    srv.stop()


def click(root, preview, xy):
    """A left click on the image pixel ``xy`` of a preview (events on its Tk canvas)."""
    preview.canvas.draw()
    root.update()
    dx, dy = preview.ax.transData.transform(xy)
    w = preview.widget
    x, y = int(round(dx)), int(round(w.winfo_height() - dy))
    w.event_generate("<Motion>", x=x, y=y)
    w.event_generate("<ButtonPress-1>", x=x, y=y)
    w.event_generate("<ButtonRelease-1>", x=x, y=y)
    root.update()


@pytest.mark.slow
def test_two_cameras_clicked_detected_fitted_saved_and_run(app, tmp_path, display, shots_dir,
                                                           calls):
    from pairs_cl import calvi
    from pairs_cl.gui_tk.app import Heartbeat

    root = app.root
    the_rig = rig()
    items = write_targets(tmp_path / "data" / "targets", the_rig)
    proj = app.new_project("calib")
    proc = app.add_process("calibration")
    proc.output.folder = str(tmp_path / "data" / "results")
    tab = app.tabs["CalVi"]
    app.nb.select(tab)
    assert tab.process is proc and "calibration process" in tab.where.cget("text")
    tab.vars["pitch"].set(str(PITCH))
    tab.vars["model"].set("soloff")
    for path, cam, z, _ in items:
        tab.add(path, camera=cam + 1, z=z)
    assert len(tab.table.get_children()) == 6
    pump(root, 0.3)
    # the user clicks the origin, then the +X and +Y dots, on each image
    for k, (_, _, _, pts) in enumerate(items):
        tab.table.selection_set(str(k))
        tab.show_selected()
        assert tab.click.get() in ("origin", "y_axis")
        tab.click.set("origin")
        for what, xy in zip(("origin", "x_axis", "y_axis"), pts, strict=True):
            click(root, tab.preview, xy)
            got = getattr(tab.session.images[k], what)
            assert got is not None and np.hypot(*np.subtract(got, xy)) < 1.5, (what, got, xy)
    screenshot(root, display, shots_dir, "calvi_clicks")
    hb = Heartbeat(root)
    hb.start()
    tab.detect()
    pump(root, until=lambda: not tab.busy, timeout=120)
    assert all(len(i.detection) == 81 for i in tab.session.images), tab.message.cget("text")
    assert calls == [("images", False, None)]  # the daemon detected them
    # indices from the clicks: the dot at the clicked origin is (0, 0)
    det = tab.session.images[4].detection
    k0 = tab.session.nearest(4, items[4][3][0])
    assert tuple(det.grid_ij[k0]) == (0, 0)
    # a point left out by a click on it
    tab.table.selection_set("4")
    tab.show_selected()
    tab.click.set("outlier")
    click(root, tab.preview, det.image_xy[10])
    assert len(tab.session.images[4].excluded) == 1, tab.message.cget("text")
    assert "left out" in tab.message.cget("text")
    tab.fit()
    pump(root, until=lambda: not tab.busy, timeout=120)
    hb.stop()
    assert calls[-1] == ("views", True, None)  # the daemon fitted the points kept
    cals = tab.session.calibrations
    assert cals is not None and len(cals) == 2, tab.message.cget("text")
    assert max(c.rms for c in cals) < 0.06
    assert len(cals[1].views[1]) == 80  # camera 2, z 0: the point left out
    report = tab.report.get("1.0", "end")
    assert "camera 1: Soloff" in report and "camera 2: Soloff" in report
    assert "reprojection RMS" in tab.message.cget("text")
    pump(root, 0.3)
    title = tab.preview.ax.get_title()
    assert "residuals x" in title
    assert _reachable(root) == []  # every control inside the 1280x720 window
    screenshot(root, display, shots_dir, "calvi_two_cameras")
    stats = hb.stats()
    import time

    t0 = time.perf_counter()
    tab.show_selected()
    tab.preview.canvas.draw()  # what a redraw of the image with its marks costs here
    stats["image_draw_ms"] = (time.perf_counter() - t0) * 1000
    (shots_dir / "heartbeat_calvi.json").write_text(json.dumps(stats))
    # detection and fit run in the daemon; what the loop still waits for is its own
    # redraws of the image (one matplotlib draw: 0.18 s measured at load 7.4)
    assert stats["p50_ms"] < 50 and stats["max_ms"] < 1500, stats
    tab.save(str(tmp_path / "cams.json"))
    assert len(calvi.load(tmp_path / "cams.json")) == 2
    # the process keeps what the tab shows; run from the queue, it writes the model file
    assert proc.options["model"] == "soloff" and len(proc.options["images"]) == 6
    assert proc.options["images"][4]["excluded"]
    job = app.run_selected()
    pump(root, until=lambda: not job.active, timeout=180)
    assert job.state == "done", job.error
    assert calls[-1] == ("images", True, str(calibration_file(proc)))  # the daemon wrote it
    models = calvi.load(calibration_file(proc))
    w = np.array([[0.0, 10.0, 0.5]])
    for cam, m in zip(the_rig.cameras, models, strict=True):
        assert np.max(np.abs(m.project(w) - cam.project(w))) < 0.1
    # Cancel cancels the daemon's task at once; late results are ignored; Detect works again
    tab.vars["fiducial"].set("none")  # a detection option: the detections are dropped
    tab.detect()
    assert tab.busy and str(tab.cancel_button.cget("state")) == "normal"
    tab.cancel()
    assert not tab.busy and tab.message.cget("text") == "cancelled"
    pump(root, 1.0)
    assert all(i.detection is None for i in tab.session.images)
    tab.detect()
    pump(root, until=lambda: not tab.busy, timeout=120)
    assert all(i.detection is not None for i in tab.session.images), tab.message.cget("text")
    # a bad value: one readable line in the tab, nothing changes
    tab.vars["pitch"].set("-1")
    tab.detect()
    assert "pitch must be a positive number" in tab.message.cget("text")
    assert proj.modified


def test_images_clicks_and_points_do_not_change_under_a_running_step(app, tmp_path):
    """While a detection or fit runs its result belongs to what it was given: add, remove
    and clicks are refused with a line; control: once the step has ended they work."""
    items = write_targets(tmp_path / "data" / "targets", rig())[:2]
    app.new_project("calib")
    app.add_process("calibration")
    app.nb.select(app.tabs["CalVi"])
    tab = app.tabs["CalVi"].tab  # the built tab itself (its busy flag is set below)
    tab.add(items[0][0], camera=1, z=items[0][2])
    before = [i.path for i in tab.session.images]
    tab.busy = True  # a step is running
    tab.add(items[1][0], camera=1, z=items[1][2])
    tab.table.selection_set(tab.table.get_children()[0])
    tab.remove()
    tab.click_at(0, "origin", (10.0, 12.0))
    assert [i.path for i in tab.session.images] == before
    assert tab.session.images[0].origin is None
    assert "busy" in tab.message.cget("text")
    tab.busy = False  # control: the step has ended
    tab.click_at(0, "origin", (10.0, 12.0))
    tab.add(items[1][0], camera=1, z=items[1][2])
    assert len(tab.session.images) == 2 and tab.session.images[0].origin is not None
