"""The window's tools on a real Tk (Xvfb): undo / redo of settings, the px/mm ruler, drawn
masks, the folder-watch live view, exports from the Vis tab; screenshots of each."""

from __future__ import annotations

import pytest
from _gui_helpers import start_server, write_pairs
from test_gui_window import _project, open_window

tk = pytest.importorskip("tkinter")


@pytest.fixture
def server_for_app(tmp_path):
    srv = start_server(tmp_path, delay=0.05)
    yield srv.connection_file
    srv.stop()


@pytest.fixture
def app(display, tmp_path, monkeypatch, server_for_app):
    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path / "config"))
    a = open_window(tmp_path, server_for_app)
    yield a
    a.shutdown()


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
