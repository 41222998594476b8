"""Previews of frames only the daemon can read (a remote daemon's paths): the window's own
reader is replaced by one for which the data folder does not exist (as on another
machine); the Input tab's frame and the CalVi tab's target image then come from the
daemon (``image_request``), equal to the files' pixels, and the overlays keep the frame's
pixel coordinates.  A real Tk under Xvfb, a real daemon on loopback."""

from __future__ import annotations

import time

import numpy as np
import pytest
from _gui_helpers import count_requests, write_pairs
from test_gui_window import open_window, pump, screenshot

tk = pytest.importorskip("tkinter")


@pytest.fixture
def image_calls(monkeypatch):
    return count_requests(monkeypatch, "image_request", lambda c: c.get("path"))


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
    # fetched in a worker thread: it arrives through the window's queue
    pump(root, until=lambda: inp.preview.image is not None
         and inp.preview.image.shape == (128, 128) and "run_001_a" in
         inp.preview.ax.get_title())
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
    pump(root, until=lambda: tab.preview.image is not None)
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


# -- a slow daemon: the window keeps running while the preview loads ---------------------
SLOW_S = 1.5


@pytest.fixture
def slow_images(monkeypatch, image_calls):
    """image_request answered SLOW_S late (off the daemon's shell thread, as a slow
    network would)."""
    from pairs_cl.daemon import handlers

    real = handlers.SHELL["image_request"]

    def slow(state, msg):
        out = real(state, msg)
        return handlers.Deferred(lambda: (time.sleep(SLOW_S), out.work())[1])

    monkeypatch.setitem(handlers.SHELL, "image_request", slow)


def _watch(root, inp):
    """Tk's periodic after() beats and every preview drawn: [(t, title, image)]."""
    beats, shown = [], []

    def beat():
        beats.append(time.monotonic())
        root.after(20, beat)

    real = inp.preview.show

    def show(image, **kw):
        t0 = time.monotonic()
        real(image, **kw)
        shown.append((t0, time.monotonic(), kw.get("title", ""), image))

    inp.preview.show = show
    root.after(20, beat)
    return beats, shown


def _gaps(beats, t0, t1):
    """The longest time without a beat over [t0, t1] (from the last beat before t0 to
    the first after t1)."""
    before = [t for t in beats if t <= t0]
    after = [t for t in beats if t >= t1]
    ts = before[-1:] + [t for t in beats if t0 < t < t1] + after[:1]
    return float(np.max(np.diff(ts))) if len(ts) > 1 else float("inf")


def _open_remote_input(app, tmp_path, frames):
    folder = write_pairs(tmp_path / "data" / "images", frames)
    proj = app.new_project("remote")
    proj.processes[0].input.folder = str(folder)
    app.set_project(proj)
    inp = app.tabs["Input"]
    app.nb.select(inp)
    return folder, inp


def test_slow_daemon_preview_keeps_the_window_running(remote_app, slow_images, tmp_path,
                                                      frames, display, shots_dir):
    """The daemon takes 1.5 s a preview; meanwhile Tk's after() beats keep coming (< 100 ms
    apart), the preview says "loading", and the frame appears afterwards.  Selecting pair 1
    while pair 0's frame is on its way supersedes it: pair 0's frame is never drawn over
    pair 1's."""
    import tifffile

    app, root = remote_app, remote_app.root
    folder, inp = _open_remote_input(app, tmp_path, frames)
    beats, shown = _watch(root, inp)
    pump(root, 0.3)  # the refresh asked for pair 0's frame A: on its way
    t_select = time.monotonic()
    root.after(0, lambda: inp.table.selection_set("1"))  # through Tk's own event
    pump(root, until=lambda: any("run_001_a.tif: loading" in s[2] for s in shown))
    screenshot(root, display, shots_dir, "input_remote_slow_preview_loading")
    pump(root, 0.1)
    t_shot = time.monotonic()  # the screenshot itself holds the Tk thread: not counted
    want = tifffile.imread(folder / "run_001_a.tif").astype(np.float32)
    pump(root, until=lambda: inp.preview.image is not None
         and np.array_equal(inp.preview.image, want), timeout=20)
    pump(root, 0.3)
    t_end = time.monotonic()
    screenshot(root, display, shots_dir, "input_remote_slow_preview_loaded")
    loading = [s for s in shown if "loading" in s[2]]
    assert loading and all(s[3] is None for s in loading)
    final = next(s for s in shown if s[3] is not None)
    assert final[0] - t_select > SLOW_S * 0.9  # it did wait for the slow daemon
    # while it loaded (after the last "loading" was drawn, before the frame was drawn):
    # the Tk loop never stalled 100 ms
    last_loading = max(s[1] for s in loading if s[0] < final[0])
    gap = _gaps(beats, max(last_loading, t_shot), final[0])
    assert final[0] - max(last_loading, t_shot) > 1.0  # most of the wait is measured
    whole = _gaps(beats, t_shot, t_end)
    print(f"slow daemon ({SLOW_S} s): largest after() gap while loading {gap * 1e3:.0f} ms, "
          f"to the end (drawing included) {whole * 1e3:.0f} ms")
    assert gap < 0.1, gap
    # pair 0's frame (superseded) was never drawn; only pair 1's
    drawn = [s for s in shown if s[3] is not None]
    assert all(np.array_equal(s[3], want) for s in drawn), [s[2] for s in drawn]
    assert "run_001_a" in inp.preview.ax.get_title()
    # it was fetched all the same and kept: showing pair 0 again is immediate
    assert str(folder / "run_000_a.tif") in app._frames


def test_control_the_synchronous_path_stalls_the_window(remote_app, slow_images,
                                                        tmp_path, frames, monkeypatch):
    """The same with the preview asked on the Tk thread (the 1.5 path): the after() beats
    stop for the daemon's 1.5 s, far over the 100 ms bound."""
    from pairs_cl.gui_tk.app import App

    monkeypatch.setattr(App, "fetch_in_background", False)
    app, root = remote_app, remote_app.root
    folder, inp = _open_remote_input(app, tmp_path, frames)
    beats, shown = _watch(root, inp)
    pump(root, 0.3)
    t_select = time.monotonic()
    root.after(0, lambda: inp.table.selection_set("1"))
    pump(root, until=lambda: "run_001_a" in inp.preview.ax.get_title(), timeout=20)
    pump(root, 0.2)
    whole = _gaps(beats, t_select, time.monotonic())
    print(f"synchronous: largest after() gap {whole * 1e3:.0f} ms")
    assert whole > 0.1 and whole > SLOW_S * 0.9


# -- pair lists of folders only the daemon can list (list_request) ------------------------
@pytest.fixture
def list_calls(monkeypatch):
    return count_requests(monkeypatch, "list_request", lambda c: c.get("dir"))


@pytest.fixture
def folders_away(monkeypatch, tmp_path):
    """This machine's file system holds no tmp_path/data folder (as a remote daemon's):
    inputs.folder_here says so and InputSpec cannot list it here."""
    from pairs_cl.errors import InputError
    from pairs_cl.gui_tk import inputs
    from pairs_cl.gui_tk.inputs import InputSpec

    data = str(tmp_path / "data")
    real_here, real_folder = inputs.folder_here, InputSpec._folder

    def here(folder):
        return not str(folder).startswith(data) and real_here(folder)

    def folder(self, listed=False):
        if not listed and str(self.folder).startswith(data):
            raise InputError(f"input folder {self.folder!r} does not exist or is not a folder")
        return real_folder(self, listed)

    monkeypatch.setattr(inputs, "folder_here", here)
    monkeypatch.setattr(InputSpec, "_folder", folder)


def _remote_input_with_problems(tmp_path, frames):
    """3 pairs, pair 1's frame B empty, a frame A of pair 3 without its B, a symlink."""
    folder = write_pairs(tmp_path / "data" / "images", frames, n=3)
    (folder / "run_001_b.tif").write_bytes(b"")
    (folder / "run_003_a.tif").write_bytes((folder / "run_000_a.tif").read_bytes())
    (folder / "run_009_b.tif").symlink_to(folder / "run_000_b.tif")  # not listed
    return folder


def test_input_pairs_of_a_folder_only_the_daemon_lists(remote_app, folders_away, list_calls,
                                                       image_calls, tmp_path, frames,
                                                       display, shots_dir):
    import tifffile

    app, root = remote_app, remote_app.root
    folder = _remote_input_with_problems(tmp_path, frames)
    proj = app.new_project("remote")
    proj.processes[0].input.folder = str(folder)
    app.set_project(proj)
    inp = app.tabs["Input"]
    app.nb.select(inp)
    pump(root, until=lambda: len(inp.entries) == 4)
    assert str(folder) in list_calls
    problems = {e.index: e.problem for e in inp.entries}
    assert problems[0] == "" and problems[2] == ""
    assert "run_001_b.tif unreadable: an empty file" in problems[1]
    assert "frame B <no frame B #3> missing" in problems[3]
    assert "4 pairs, 2 with problems" in inp.count_label.cget("text")
    # the first pair's frame comes from the daemon too, in the background
    want = tifffile.imread(folder / "run_000_a.tif").astype(np.float32)
    pump(root, until=lambda: inp.preview.image is not None
         and np.array_equal(inp.preview.image, want))
    assert str(folder / "run_000_a.tif") in image_calls
    screenshot(root, display, shots_dir, "input_remote_pair_list")
    # the Output tab's frame (from the daemon's last listing) and the plan's frame size
    out = app.tabs["Output"]
    app.nb.select(out)
    out.show_image()
    pump(root, until=lambda: out.preview.image is not None)
    assert app.frame_shape(proj.processes[0]) == (128, 128)


def test_control_without_the_daemon_listing_the_pairs_are_not_found(
        remote_app, folders_away, list_calls, tmp_path, frames, monkeypatch):
    from pairs_cl.gui_tk.app import App

    monkeypatch.setattr(App, "remote_listing", False)
    app, root = remote_app, remote_app.root
    folder = _remote_input_with_problems(tmp_path, frames)
    proj = app.new_project("remote")
    proj.processes[0].input.folder = str(folder)
    app.set_project(proj)
    inp = app.tabs["Input"]
    app.nb.select(inp)
    pump(root, 0.5)
    assert inp.entries == [] and list_calls == []
    assert "does not exist" in inp.message.cget("text")


def test_a_folder_the_daemon_cannot_list_says_so(remote_app, folders_away, list_calls,
                                                 tmp_path):
    app, root = remote_app, remote_app.root
    proj = app.new_project("remote")
    proj.processes[0].input.folder = str(tmp_path / "data" / "nope")
    app.set_project(proj)
    inp = app.tabs["Input"]
    app.nb.select(inp)
    pump(root, until=lambda: "cannot list" in inp.message.cget("text"))
    assert "PathError" in inp.message.cget("text") or "does not exist" in \
        inp.message.cget("text")


def test_stereo_pairs_of_folders_only_the_daemon_lists(remote_app, folders_away, list_calls,
                                                       tmp_path, frames, display, shots_dir):
    from pairs_cl.gui_tk.stereo import check_options

    app, root = remote_app, remote_app.root
    cam1 = write_pairs(tmp_path / "data" / "cam1", frames)
    cam2 = write_pairs(tmp_path / "data" / "cam2", frames)
    (cam2 / "run_001_b.tif").unlink()
    proj = app.new_project("stereo")
    st = proj.add_process("stereo")
    st.input.folder = str(cam1)
    st.options = check_options({"input2": {"folder": str(cam2)}})
    app.set_project(proj)
    app.process = st
    app._refresh_trees()
    app._load_tabs()
    tab = app.tabs["Stereo"]
    app.nb.select(tab)
    pump(root, until=lambda: "stereo pairs" in tab.count.cget("text"))
    assert {str(cam1), str(cam2)} <= set(list_calls)
    text = tab.count.cget("text")
    assert "2 stereo pairs, 1 cannot be read" in text, text
    rows = [tab.table.item(i, "values") for i in tab.table.get_children()]
    assert rows[0][-1] == "ok" and "camera 2" in rows[1][-1] and "missing" in rows[1][-1]
    screenshot(root, display, shots_dir, "stereo_remote_pair_list")


@pytest.mark.parametrize("remote", [True, False])
def test_detect_on_a_folder_only_the_daemon_lists(remote_app, folders_away, list_calls,
                                                  tmp_path, frames, monkeypatch, remote):
    """Detect guesses the A/B patterns from the daemon's listing; control: without it the
    folder "does not exist"."""
    from pairs_cl.gui_tk.app import App

    monkeypatch.setattr(App, "remote_listing", remote)
    app, root = remote_app, remote_app.root
    folder = write_pairs(tmp_path / "data" / "images", frames)
    for i in range(2):  # 1/2 names: not the folder's a/b pattern
        (folder / f"run_{i:03d}_a.tif").rename(folder / f"cam_{i:03d}_1.tif")
        (folder / f"run_{i:03d}_b.tif").rename(folder / f"cam_{i:03d}_2.tif")
    proj = app.new_project("remote")
    app.set_project(proj)
    inp = app.tabs["Input"]
    app.nb.select(inp)
    pump(root, 0.2)
    inp.v["folder"].set(str(folder))
    inp.detect()
    if remote:
        pump(root, until=lambda: inp.v["pattern_a"].get() == "*_1.tif")
        assert inp.v["pattern_b"].get() == "*_2.tif"
        pump(root, until=lambda: len(inp.entries) == 2)
        assert all(e.ok for e in inp.entries)
    else:
        pump(root, 0.5)
        assert "does not exist" in inp.message.cget("text") and list_calls == []
        assert inp.v["pattern_a"].get() == "*_a.tif"
