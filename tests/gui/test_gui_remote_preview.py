"""Previews of frames only the daemon can read (a remote daemon's paths): the window's own
reader is replaced by one for which the data folder does not exist (as on another
machine); the Input tab's frame and the CalVi tab's target image then come from the
daemon (``image_request``), equal to the files' pixels, and the overlays keep the frame's
pixel coordinates.  A real Tk under Xvfb, a real daemon on loopback."""

from __future__ import annotations

import numpy as np
import pytest
from _gui_helpers import write_pairs
from test_gui_window import open_window, pump, screenshot

tk = pytest.importorskip("tkinter")


@pytest.fixture
def image_calls(monkeypatch):
    from pairs_cl.daemon import handlers

    seen = []
    real = handlers.SHELL["image_request"]

    def counted(state, msg):
        seen.append(msg.content.get("path"))
        return real(state, msg)

    monkeypatch.setitem(handlers.SHELL, "image_request", counted)
    return seen


@pytest.fixture
def remote_app(display, tmp_path, monkeypatch, image_calls):
    """A window whose machine cannot read tmp_path/data (only its daemon can)."""
    from _gui_helpers import start_server

    from pairs_cl.errors import InputError
    from pairs_cl.gui_tk.app import App
    from pairs_cl.images import read_image

    data = tmp_path / "data"
    local = []

    def not_here(path):
        local.append(str(path))
        if str(path).startswith(str(data)):
            raise InputError(f"image file {str(path)!r} does not exist or is not a file")
        return read_image(path)

    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path / "config"))
    monkeypatch.setattr(App, "read_local", staticmethod(not_here))
    srv = start_server(tmp_path, delay=0.05)
    a = open_window(tmp_path, srv.connection_file)
    a.local_reads = local
    yield a
    a.shutdown()
    srv.stop()


def test_input_preview_of_a_frame_only_the_daemon_reads(remote_app, tmp_path, frames,
                                                        image_calls, display, shots_dir):
    import tifffile

    app, root = remote_app, remote_app.root
    folder = write_pairs(tmp_path / "data" / "images", frames)
    proj = app.new_project("remote")
    piv = proj.processes[0]
    piv.input.folder = str(folder)
    app.set_project(proj)
    inp = app.tabs["Input"]
    app.nb.select(inp)
    pump(root, 0.3)
    inp.table.selection_set("1")
    inp.show_selected()
    pump(root, 0.2)
    want = tifffile.imread(folder / "run_001_a.tif")
    assert str(folder / "run_001_a.tif") in app.local_reads  # tried here first
    assert str(folder / "run_001_a.tif") in image_calls  # then asked of the daemon
    assert inp.preview.image is not None and inp.preview.image.shape == want.shape
    np.testing.assert_array_equal(inp.preview.image, want.astype(np.float32))
    assert "cannot be read" not in inp.preview.ax.get_title()
    screenshot(root, display, shots_dir, "input_remote_preview")
    # the process's frame size (the Process tab's plan) comes from the daemon's reply too
    assert app.frame_shape(piv) == want.shape


def test_calvi_target_image_only_the_daemon_reads(remote_app, tmp_path, image_calls,
                                                  display, shots_dir):
    import tifffile

    from pairs_cl.daemon.images import downsample

    app, root = remote_app, remote_app.root
    d = tmp_path / "data" / "targets"
    d.mkdir(parents=True)
    # 2500 px wide: over the window's 2048 px preview, so the daemon sends a 2x reduced
    # image that the window blows up again to the frame's pixel grid
    yy, xx = np.mgrid[0:300, 0:2500]
    img = ((np.sin(xx / 40.0) * np.cos(yy / 30.0) + 1) * 20000).astype(np.uint16)
    path = d / "target.tif"
    tifffile.imwrite(path, img)
    app.new_project("cal")
    app.add_process("calibration")
    tab = app.tabs["CalVi"]
    app.nb.select(tab)
    pump(root, 0.3)
    tab.add(str(path), camera=1, z=0.0)
    tab.table.selection_set("0")
    tab.show_selected()
    pump(root, 0.2)
    assert str(path) in image_calls
    shown = tab.preview.image
    assert shown is not None and shown.shape == img.shape  # the frame's pixel grid
    small, k = downsample(img, 2048)
    assert k == 2
    np.testing.assert_array_equal(shown[::2, ::2], small)
    np.testing.assert_array_equal(shown[1::2, 1::2], small[:150, :1250])
    screenshot(root, display, shots_dir, "calvi_remote_preview")


def test_a_path_neither_can_read_says_so(remote_app, tmp_path, image_calls):
    app = remote_app
    missing = tmp_path / "data" / "nope.tif"
    assert app.read_frame(missing) is None
    assert str(missing) in image_calls
    assert any("preview of" in line.text and "nope.tif" in line.text
               for line in app.rq.log), [line.text for line in app.rq.log]
