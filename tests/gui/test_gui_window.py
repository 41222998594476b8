"""The window on a real Tk (Xvfb): every tab, a 2-pair job through a real daemon, vectors,
cancel, bad input, 1280x720 reachability; screenshots of each tab."""

from __future__ import annotations

import shutil
import subprocess
import time

import pytest
from _gui_helpers import count_requests, start_server, write_pairs

tk = pytest.importorskip("tkinter")


def pump(root, seconds=0.0, until=None, timeout=15.0):
    """Run the Tk loop for ``seconds``, or until ``until()`` (fails at ``timeout``)."""
    deadline = time.monotonic() + (seconds if until is None else timeout)
    while time.monotonic() < deadline:
        root.update()
        if until is not None and until():
            return
        time.sleep(0.01)
    if until is not None:
        raise AssertionError(f"condition not met within {timeout} s")


def screenshot(root, display, folder, name):
    if shutil.which("import") is None:
        return None
    root.update()
    path = folder / f"{name}.png"
    subprocess.run(["import", "-display", display, "-window", "root", "-crop",
                    f"{root.winfo_width()}x{root.winfo_height()}+0+0", str(path)],
                   check=True, timeout=30, capture_output=True)
    return path


def open_window(tmp_path, connection_file, *, mtf=False, autosave_dir=None):
    from pairs_cl.gui_tk.app import App
    from pairs_cl.gui_tk.settings import Settings

    root = tk.Tk()
    root.geometry("1280x720+0+0")
    a = App(root, daemon=connection_file, start_daemon=False, mtf=mtf,
            settings=Settings(tmp_path / "config" / "gui.json"), autosave_dir=autosave_dir)
    pump(root, until=lambda: a.rq is not None, timeout=20)
    return a


@pytest.fixture
def server_for_app(tmp_path):
    srv = start_server(tmp_path, delay=0.05)
    yield srv.connection_file
    srv.stop()


@pytest.fixture
def app(display, tmp_path, monkeypatch, request, server_for_app):
    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path / "config"))
    a = open_window(tmp_path, server_for_app, mtf="every_tab" in request.node.name)
    yield a
    a.shutdown()


def _project(app, folder, tmp_path):
    proj = app.new_project("demo")
    piv = proj.processes[0]
    piv.input.folder = str(folder)
    piv.output.folder = str(tmp_path / "data" / "results")
    app.set_project(proj)
    return proj, piv


def _reachable(root):
    """Widgets mapped outside the window (and not inside a scrolled canvas)."""
    root.update()
    W, H = root.winfo_width(), root.winfo_height()
    rx, ry = root.winfo_rootx(), root.winfo_rooty()
    out = []

    def walk(w, scrolled):
        for c in w.winfo_children():
            if not c.winfo_ismapped():
                continue
            inside = scrolled or isinstance(c, tk.Canvas)
            if not scrolled and not isinstance(c, (tk.Toplevel, tk.Menu)):
                x, y = c.winfo_rootx() - rx, c.winfo_rooty() - ry
                if x < 0 or y < 0 or x + c.winfo_width() > W + 1 or y + c.winfo_height() > H + 1:
                    out.append((str(c), x, y, c.winfo_width(), c.winfo_height()))
            walk(c, inside)

    walk(root, False)
    return out


@pytest.fixture
def mtf_calls(monkeypatch):
    """The shapes of the daemon's mtf_request's served (its handler, counted)."""
    return count_requests(monkeypatch, "mtf_request", lambda c: c.get("shape"))


@pytest.mark.slow
def test_every_tab_at_1280x720_and_a_job_with_vectors(mtf_calls, app, tmp_path, frames, display,
                                                       shots_dir):
    root = app.root
    folder = write_pairs(tmp_path / "data" / "images", frames)
    proj, piv = _project(app, folder, tmp_path)
    assert "connected to the" in app.status_daemon.cget("text")
    assert str(tmp_path / "state.json") in app.status_daemon.cget("text")
    inp = app.tabs["Input"]
    assert len(inp.table.get_children()) == 2
    assert inp.preview.image is not None and inp.preview.image.shape == (128, 128)
    job = app.run_selected()
    pump(root, until=lambda: job.state == "done", timeout=30)
    assert job.pairs_done == 2
    vis = app.tabs["Vis"]
    pump(root, until=lambda: vis.shown is not None and vis.shown[1] == vis.current[1],
         timeout=10)
    f = vis.plot.field
    # the fake engine's uniform "displacement" is mean(B) - mean(A) of the shown pair
    shown = vis.shown[1]
    want = float(frames[shown].frame_b.mean(dtype="f8") - frames[shown].frame_a.mean(dtype="f8"))
    assert f.u.mean() == pytest.approx(want, abs=1e-4)
    assert vis.plot._quiver is not None and "a vector one grid step long = " in \
        vis.info.cget("text")
    vis.step(-1 if shown else 1)
    pump(root, until=lambda: vis.plot.field is not f, timeout=10)
    vis.quantity.set("|V|")
    vis.redraw()
    assert vis.plot._map is not None and "px" in vis.plot.cbar.ax.get_ylabel()
    # the --plot-* options of the CLI: colour limits, reference arrow, axes
    vis.quantity.set("u")
    vis.limits.set("-3 5")
    vis.redraw()
    assert vis.plot._map.get_clim() == (-3.0, 5.0)
    app.nb.select(vis)
    screenshot(root, display, shots_dir, "vis_u_limits")
    vis.limits.set("1 x")
    vis.redraw()
    assert vis.message.cget("text") == ("cannot show pair " + vis.pair.get() + ": plot "
                                        "colour limit must be a number; got 'x'")
    vis.limits.set("2 1")
    vis.redraw()
    assert "vmin < vmax" in vis.message.cget("text")
    vis.limits.set("")
    vis.quantity.set("flags")
    vis.redraw()
    assert "validation" in vis.plot.cbar.ax.get_ylabel()
    vis.quantity.set("vectors")
    vis.ref.set("0.5")
    vis.redraw()
    assert vis.plot._qkey.U == 0.5 and vis.message.cget("text") == ""
    screenshot(root, display, shots_dir, "vis_vectors_ref")
    vis.ref.set("")
    vis.redraw()
    # the Output tab's scale and time between frames: mm and m/s with the physical Y up,
    # the frame under the vectors on the same axes (pairs_cl.units.apply_scaling)
    piv.output.px_per_mm, piv.output.dt_s = 10.0, 1e-3
    vis.redraw()
    lo, hi = vis.plot.ax.get_ylim()
    assert vis.plot.ax.get_xlabel() == "X (mm)" and lo < hi, (vis.plot.ax.get_xlabel(), lo)
    assert vis.plot._bg.get_extent() == pytest.approx([-0.05, 12.75, -12.75, 0.05])
    assert "m/s" in vis.info.cget("text")
    screenshot(root, display, shots_dir, "vis_physical")
    piv.output.px_per_mm = piv.output.dt_s = None
    vis.redraw()
    hidden = [str(w) for w in vis.bar.winfo_children() if not w.winfo_ismapped()]
    assert not hidden, f"the Vis toolbar has no room for {hidden} at 1280x720"
    png = tmp_path / "vis.png"
    vis.export(str(png))
    assert png.stat().st_size > 10_000
    pt = app.tabs["Process"]
    pt.level.set("expert")
    pt.set_level()
    pump(root, until=lambda: pt.mtf_shown == pt._mtf_token, timeout=60)  # by the daemon
    assert pt.mtf.ax.get_lines(), "no MTF curve drawn"
    assert mtf_calls and mtf_calls[-1] == [128, 128], mtf_calls  # the daemon's mtf_request
    # edits in a row: the newest request wins, the daemon is not asked for each
    before = len(mtf_calls)
    for _ in range(5):
        pt.request_mtf()
    pump(root, until=lambda: pt.mtf_shown == pt._mtf_token, timeout=60)
    assert 1 <= len(mtf_calls) - before <= 2, mtf_calls
    # the engine's plan for the input's 128x128 frames, from the daemon
    assert pt.plan_text().startswith("128x128 px on "), pt.plan_text()
    assert "pass 1/" in pt.plan_text()
    problems = {}
    for name, tab in app.tabs.items():
        app.nb.select(tab)
        pump(root, 0.3)
        problems[name] = _reachable(root)
        screenshot(root, display, shots_dir, f"tab_{name.lower()}")
    assert not any(problems.values()), problems
    log = app.tabs["Log"].content()
    assert "done, 2/2 pairs" in log


def test_bad_inputs_show_in_the_window_and_the_log(app, tmp_path, frames, display, shots_dir):
    import numpy as np
    import tifffile

    root = app.root
    empty = tmp_path / "data" / "empty"
    empty.mkdir(parents=True)
    proj, piv = _project(app, empty, tmp_path)
    inp = app.tabs["Input"]
    assert "holds no images" in inp.message.cget("text")
    inp.v["pattern_a"].set("*_x.tif")
    folder = write_pairs(tmp_path / "data" / "imgs", frames)
    inp.v["folder"].set(str(folder))
    inp.apply()
    assert "pattern '*_x.tif' matches no file" in inp.message.cget("text")
    inp.v["pattern_a"].set("*_a.tif")
    tifffile.imwrite(folder / "run_001_b.tif", np.zeros((64, 64), np.uint16))
    inp.apply()
    assert "different sizes" in inp.message.cget("text")
    job = app.run_selected()
    pump(root, until=lambda: job.state == "failed", timeout=10)
    screenshot(root, display, shots_dir, "bad_input")
    # a value the configuration refuses: refused in the field, with its message
    pt = app.tabs["Process"]
    var, widget, label = pt.widgets[("final_window",)]
    var.set("13")
    pt.set(("final_window",), var)
    assert "PassConfig.window sizes must be even numbers" in label.cget("text")
    assert piv.config["passes"][-1]["window"] == [32, 32]
    n_jobs = len(app.rq.jobs)
    assert app.run_selected() is None and len(app.rq.jobs) == n_jobs  # the run is blocked
    assert "cannot run 2C PIV: final_window: passes[1]: PassConfig.window" in \
        app.status_daemon.cget("text")
    pump(root, 0.2)
    log = app.tabs["Log"].content()
    for text in ("holds no images", "matches no file", "different sizes",
                 "PassConfig.window sizes must be even numbers"):
        assert text in log


def test_cancel_a_running_job(display, tmp_path, frames, monkeypatch, shots_dir):
    srv = start_server(tmp_path, delay=0.3, name="slow")
    app = open_window(tmp_path, srv.connection_file)
    root = app.root
    try:
        folder = write_pairs(tmp_path / "data" / "many", frames, n=8)
        _project(app, folder, tmp_path)
        job = app.run_selected()
        pump(root, until=lambda: job.state == "running", timeout=15)
        t0 = time.monotonic()
        app.cancel_job(job)
        pump(root, until=lambda: job.state == "cancelled", timeout=10)
        assert time.monotonic() - t0 < 2.0  # the fake engine's pass takes 0.3 s
        assert job.pairs_done < 8
        assert "cancelled" in app.queue_tree.item(str(job.key), "values")[0]
        screenshot(root, display, shots_dir, "cancelled")
    finally:
        app.shutdown()
        srv.stop()


def test_the_gui_never_loads_the_engine_backends(display, tmp_path):
    import os
    import sys

    code = (
        "import sys, tkinter as tk\n"
        "from pairs_cl.gui_tk.app import App\n"
        "from pairs_cl.gui_tk.settings import Settings\n"
        "root = tk.Tk()\n"
        f"app = App(root, daemon={str(tmp_path / 'none.json')!r}, start_daemon=False, mtf=False,"
        f" settings=Settings({str(tmp_path / 's.json')!r}))\n"
        "app.new_project('x')\n"
        "for t in app.tabs.values(): app.nb.select(t); root.update()\n"
        "app.add_process('calibration'); app.add_process('stereo')\n"
        "for t in app.tabs.values(): app.nb.select(t); root.update()\n"
        "bad = [m for m in sys.modules if m.split('.')[0] == 'pyopencl' or m in"
        " ('pairs_cl.engine', 'pairs_cl._backend_opencl', 'pairs_cl._backend_numpy',"
        " 'pairs_cl.runtime', 'pairs_cl.daemon.server')]\n"
        "app.shutdown()\n"
        "print('BAD', bad)\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       timeout=120, env={**os.environ, "XDG_CONFIG_HOME": str(tmp_path)})
    assert r.returncode == 0, r.stderr
    assert "BAD []" in r.stdout, r.stdout
    assert "Traceback" not in r.stderr


def mainloop_until(root, until, timeout):
    """Run Tk's own mainloop until ``until()`` (checked every 50 ms) or ``timeout`` s."""
    deadline = time.monotonic() + timeout
    result = {}

    def check():
        if until() or time.monotonic() > deadline:
            result["ok"] = bool(until())
            root.quit()
        else:
            root.after(50, check)

    root.after(50, check)
    root.mainloop()
    return result.get("ok", False)


@pytest.fixture
def real_daemon(tmp_path):
    """A daemon in its own process with the real engine (OpenCL on PoCL), started the way
    the window starts its local daemon (at nice 10)."""
    import os
    import sys

    from pairs_cl.gui_tk.connect import daemon_command

    conn = tmp_path / "real.json"
    (tmp_path / "data").mkdir(exist_ok=True)
    cmd = daemon_command(conn, allow_dirs=[tmp_path / "data"], state_dir=tmp_path / "real-state",
                         timeout=120)
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=180,
                       env={**os.environ, "OPENBLAS_NUM_THREADS": "1"})
    assert r.returncode == 0, r.stderr
    yield conn
    subprocess.run([sys.executable, "-m", "pairs_cl", "daemon", "stop", "--connection",
                    str(conn)], capture_output=True, text=True, timeout=60)


@pytest.mark.slow
def test_real_engine_vectors_and_heartbeat_during_a_batch(display, tmp_path, real_daemon,
                                                          shots_dir, monkeypatch):
    """A 2-pair job through a daemon running the real engine shows the true vectors; then a
    batch job runs while an after(10) heartbeat measures how late the Tk loop answers."""
    import json

    import numpy as np
    import tifffile

    from pairs_cl.gui_tk.app import Heartbeat
    from pairs_cl.synthetic import Uniform, make_pair

    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path / "config"))
    folder = tmp_path / "data" / "real"
    folder.mkdir(parents=True)
    n = 16
    for i in range(n):
        p = make_pair((256, 256), Uniform(2.0, -1.0), seed=100 + i)
        tifffile.imwrite(folder / f"p{i:03d}_a.tif", p.frame_a)
        tifffile.imwrite(folder / f"p{i:03d}_b.tif", p.frame_b)
    app = open_window(tmp_path, real_daemon)
    root = app.root
    try:
        proj, piv = _project(app, folder, tmp_path)
        piv.input.count = 2
        app.set_project(proj)
        job = app.run_selected()
        assert mainloop_until(root, lambda: not job.active, 180), job.state
        assert job.state == "done" and job.pairs_done == 2, (job.error, job.failures)
        vis = app.tabs["Vis"]
        app.nb.select(vis)
        assert mainloop_until(root, lambda: vis.plot.field is not None, 20)
        f = vis.plot.field
        inner = f.u[1:-1, 1:-1], f.v[1:-1, 1:-1]
        # a uniform 2, -1 px shift of seeded synthetic particles: the 'fast' preset
        # measures it to a few hundredths of a px; 0.05 px on the mean of the inner vectors
        assert abs(inner[0].mean() - 2.0) < 0.05 and abs(inner[1].mean() + 1.0) < 0.05, \
            (inner[0].mean(), inner[1].mean())
        screenshot(root, display, shots_dir, "real_engine_vis")
        # the batch, with the heartbeat
        piv.input.count = None
        app.nb.select(vis)
        hb = Heartbeat(root, 10)
        hb.start()
        job = app.run_selected()
        assert mainloop_until(root, lambda: not job.active, 300), job.state
        hb.stop()
        assert job.state == "done" and job.pairs_done == n
        stats = hb.stats()
        import os

        stats.update(pairs=n, size="256x256", preset="fast", blits=vis.plot.blits,
                     load_1min=round(os.getloadavg()[0], 2),
                     rebuilds=vis.plot.rebuilds,
                     seconds=round(job.finished - job.started, 2))
        (shots_dir / "heartbeat.json").write_text(json.dumps(stats, indent=1))
        print(f"\nheartbeat lateness during a {n}-pair batch: {stats}")
        screenshot(root, display, shots_dir, "real_engine_batch")
        # a configuration the engine refuses (a region of interest smaller than the first
        # pass's window): the pairs fail with the engine's own message, shown in the queue
        out = app.tabs["Output"]
        app.nb.select(out)
        for k, val in zip(("y0", "x0", "h", "w"), ("0", "0", "40", "40"), strict=True):
            out.v[k].set(val)
        out.apply()
        assert piv.config["preprocess"]["roi"] == [0, 0, 40, 40]
        piv.input.count = 1
        bad = app.run_selected()
        assert mainloop_until(root, lambda: not bad.active, 120), bad.state
        shown = app.queue_tree.item(str(bad.key), "values")
        assert bad.failures or bad.error, (bad.state, shown)
        text = bad.error or bad.failures[0][1]
        assert "Traceback" not in text and ("window" in text or "larger" in text), text
        assert text[:40] in (shown[2] or "")
        app.nb.select(app.tabs["Log"])
        screenshot(root, display, shots_dir, "engine_refused")
        # the goal is p99 < 100 ms, max < 250 ms (docs/gui.md gives the measured figures);
        # on a shared 2-core machine the loop gets a fraction of a core, so the test guards
        # against the stalls a full redraw per pair gave (p99 about 1 s) with some margin
        assert stats["p99_ms"] < 250 and stats["max_ms"] < 600, stats
        assert vis.plot.blits >= 1  # live pairs were drawn by blitting, not full redraws
        assert np.isfinite(vis.plot.field.u).all()
    finally:
        app.shutdown()


def test_live_preview_shows_pushed_pairs_with_counters(app, tmp_path, frames, server_for_app,
                                                       shots_dir, display):
    """Another client (an acquisition program) pushes pairs; the window shows each newest
    result and the counters, and its loop stays responsive (heartbeat measured)."""
    import json
    import os

    from pairs_cl.daemon import Client
    from pairs_cl.gui_tk.app import Heartbeat

    root = app.root
    vis = app.tabs["Vis"]
    app.nb.select(vis)
    vis.live.set(True)
    app.set_live(True)
    pump(root, until=lambda: app.live.state == "on", timeout=10)
    hb = Heartbeat(root, 10)
    hb.start()
    with Client(server_for_app, timeout=5.0) as acq:
        with acq.preview(None) as pv:
            a, b = frames[0].frame_a, frames[0].frame_b
            t_end = time.monotonic() + 2.0
            sent = 0
            while time.monotonic() < t_end:
                pv.push(a, b)
                sent += 1
                pump(root, 0.05)  # 20 pairs/s
            try:
                pump(root, until=lambda: app.live.results >= 5, timeout=30)
            except AssertionError:
                raise AssertionError((app.live.text(), sent, pv.pushed, pv.dropped_local,
                                      app.tabs["Log"].content()[-600:])) from None
    hb.stop()
    feed = app.live
    assert feed.received >= 5 and feed.processed >= 5
    # the daemon previews with the "preview" preset: 32 px windows, step 32 on 128 px
    assert vis.plot.field is not None and vis.plot.field.u.shape == (4, 4)
    text = vis.message.cget("text")
    assert text.startswith("live: ") and "received" in text and "dropped" in text
    stats = {**hb.stats(), "pushed": sent, "results": feed.results, "rate": feed.rate,
             "load_1min": round(os.getloadavg()[0], 2)}
    (shots_dir / "heartbeat_live.json").write_text(json.dumps(stats, indent=1))
    print(f"\nheartbeat lateness during live preview: {stats}")
    screenshot(root, display, shots_dir, "live_preview")
    # the guard (the goal is p99 < 100 ms; measured 25 ms at load 2): one bound whatever
    # the load, so that the stall it guards against is caught
    assert stats["p99_ms"] < 250, stats
    vis.live.set(False)
    app.set_live(False)
    assert app.live is None


@pytest.mark.slow
def test_pairs_cl_gui_starts_a_daemon_maps_fast_and_leaves_nothing_behind(display, tmp_path):
    """`pairs-cl gui` with an empty HOME and no USER: the window maps quickly, starts a
    local daemon (none answers), and Ctrl+Q closes both (the daemon was idle)."""
    import json
    import os
    import sys

    if shutil.which("xdotool") is None:
        pytest.skip("xdotool not installed (apt-get install xdotool)")
    home = tmp_path / "home"
    home.mkdir()
    env = {k: v for k, v in os.environ.items() if k not in ("USER", "LOGNAME")}
    env.update(HOME=str(home), XDG_RUNTIME_DIR=str(tmp_path / "run"), PAIRS_CL_GUI_TIMING="1",
               XDG_STATE_HOME=str(tmp_path / "state"), XDG_CONFIG_HOME=str(tmp_path / "cfg"))
    t0 = time.monotonic()
    gui = subprocess.Popen([sys.executable, "-m", "pairs_cl", "gui"], env=env,
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    conn = tmp_path / "run" / "pairs-cl" / "daemon.json"
    try:
        wid = None
        while time.monotonic() - t0 < 90 and wid is None:
            # by the class name of `pairs-cl gui`'s window (Tk(className="pairs-cl")), not the
            # title, which an in-process test window left mapped would share
            r = subprocess.run(["xdotool", "search", "--onlyvisible", "--classname",
                                "^pairs-cl$"],
                               capture_output=True, text=True, env=env)
            wid = r.stdout.split()[0] if r.stdout.split() else None
            time.sleep(0.05)
        mapped_s = time.monotonic() - t0
        assert wid is not None, "the window did not map within 90 s"
        deadline = time.monotonic() + 90
        while not conn.exists() and time.monotonic() < deadline:
            assert gui.poll() is None, gui.communicate()[1]
            time.sleep(0.2)
        assert conn.exists(), "no local daemon was started"
        pid = json.loads(conn.read_text())["pid"]
        subprocess.run(["xdotool", "windowfocus", "--sync", wid], env=env, timeout=10)
        subprocess.run(["xdotool", "key", "--window", wid, "ctrl+q"], env=env, timeout=10)
        _out, err = gui.communicate(timeout=60)
        assert gui.returncode == 0, err
        assert "Traceback" not in err, err
        # the daemon (nice 10) may be warming its kernels up when asked to stop: on a
        # saturated machine that can take a minute before it exits
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline:
            try:
                os.kill(pid, 0)
            except OSError:
                break
            time.sleep(0.1)
        else:
            raise AssertionError(f"the daemon pid {pid} the window started still runs")
        assert not conn.exists()
        import re

        inside = re.search(r"window mapped ([\d.]+) s after the start of the GUI, built "
                           r"([\d.]+) s after", err)
        assert inside, err
        print(f"\nwindow mapped {mapped_s:.2f} s after `pairs-cl gui` started (xdotool; "
              f"in the process: mapped {inside[1]} s, tabs built {inside[2]} s after Tk "
              f"started; load {os.getloadavg()[0]:.1f})")
        # the bar is 2 s; a loaded machine (8 sessions on 2 cores) varies: this guards
        # against a hang and against the window waiting for its imports again
        assert mapped_s < 60 and float(inside[1]) < 5, (mapped_s, inside[0])
    finally:
        if gui.poll() is None:
            gui.kill()
        gui.communicate(timeout=30)
        if conn.exists():
            subprocess.run([sys.executable, "-m", "pairs_cl", "daemon", "stop", "--connection",
                            str(conn)], env=env, capture_output=True, timeout=60)


@pytest.mark.slow
def test_vis_redraw_rate_of_a_1024_field(display, shots_dir):
    """Redraws per second of the Vis plot for the field of a 1024x1024 frame (125x125
    vectors at step 8; the goal is 10/s), vectors alone, over the frame, and a colour map."""
    import json

    import numpy as np
    import xarray as xr

    from pairs_cl.gui_tk.plots import VisPlot
    from pairs_cl.gui_tk.vis import field_of

    root = tk.Tk()
    root.geometry("1000x640+0+0")
    try:
        vp = VisPlot(root)
        vp.widget.pack(fill="both", expand=True)
        n = 125
        xs = np.arange(n) * 8.0 + 16
        img = np.random.default_rng(0).random((1024, 1024)).astype(np.float32)

        def field(k):
            u = 2 + np.sin(xs[None, :] / 100 + k / 5) + 0 * xs[:, None]
            v = np.cos(xs[:, None] / 100 + k / 5) + 0 * xs[None, :]
            return field_of(xr.Dataset({"u": (("y", "x"), u), "v": (("y", "x"), v),
                                        "flags": (("y", "x"), np.zeros((n, n), np.uint8))},
                                       coords={"x": xs, "y": xs}))

        fields = [field(k) for k in range(31)]
        rates = {}
        for name, quantity, image in (("vectors", "vectors", None),
                                      ("vectors over the frame", "vectors", img),
                                      ("|V| map", "|V|", None)):
            vp.show(fields[0], quantity, image=image)
            pump(root, 0.3)
            b0 = vp.blits
            t = time.perf_counter()
            for f in fields[1:]:
                vp.show(f, quantity, image=image)
                root.update()
            rates[name] = round(30 / (time.perf_counter() - t), 1)
            assert vp.blits - b0 == 30  # every redraw was a blit
            if quantity == "vectors":  # arrows with heads and the reference key
                assert vp._quiver is not None and vp._qkey is not None
                assert vp._quiver.U.size <= vp.MAX_ARROWS
                screenshot(root, display, shots_dir,
                           "redraw_vectors" + ("_frame" if image is not None else ""))
        import os

        rates["load_1min"] = round(os.getloadavg()[0], 2)
        (shots_dir / "redraw_rate.json").write_text(json.dumps(rates, indent=1))
        print(f"\nVis redraws per second, 1024x1024 field: {rates}")
        assert rates["vectors"] >= 5 and rates["|V| map"] >= 5, rates
        assert rates["vectors over the frame"] >= 3, rates
    finally:
        root.destroy()


@pytest.mark.slow
def test_a_daemon_that_dies_mid_job_is_reported_and_the_window_keeps_working(
        display, tmp_path, frames, monkeypatch):
    """The daemon process is killed (SIGKILL: no goodbye) while a job runs."""
    import os
    import signal
    import sys

    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path / "config"))
    conn = tmp_path / "dying.json"
    (tmp_path / "data").mkdir(exist_ok=True)
    code = ("from pairs_cl.daemon import Server\n"
            "from pairs_cl.daemon.testing import fake_engine_factory\n"
            f"Server({str(tmp_path / 'dying')!r}, connection_file={str(conn)!r}, "
            f"allowed_dirs=[{str(tmp_path / 'data')!r}], "
            "engine_factory=fake_engine_factory(0.3)).run()\n")
    daemon = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL)
    app = None
    try:
        deadline = time.monotonic() + 60
        while not conn.exists():
            assert daemon.poll() is None and time.monotonic() < deadline
            time.sleep(0.05)
        app = open_window(tmp_path, conn)
        root = app.root
        folder = write_pairs(tmp_path / "data" / "many", frames, n=8)
        _project(app, folder, tmp_path)
        job = app.run_selected()
        pump(root, until=lambda: job.state == "running", timeout=15)
        os.kill(daemon.pid, signal.SIGKILL)
        daemon.wait(10)
        pump(root, until=lambda: not app.rq.daemon_alive, timeout=15)
        pump(root, 0.2)
        assert "lost the daemon" in app.status_daemon.cget("text")
        assert "the daemon stopped answering" in \
            app.queue_tree.item(str(job.key), "values")[2]
        assert "lost the daemon" in app.tabs["Log"].content()
        # the window still works: tabs, forms, another project
        app.nb.select(app.tabs["Process"])
        app.new_project("after")
        pump(root, 0.2)
        assert [p.name for p in app.ws.projects][-1] == "after"
    finally:
        if app is not None:
            app.shutdown()
        if daemon.poll() is None:
            daemon.kill()
            daemon.wait(10)


def test_a_killed_window_s_unsaved_project_is_recovered(display, tmp_path, server_for_app):
    auto = tmp_path / "autosave"
    first = open_window(tmp_path, server_for_app, autosave_dir=auto)
    second = None
    try:
        proj = first.new_project("unsaved work")
        proj.processes[0].config["validation"]["threshold"] = 2.75
        first.root.update()
        first._autosave()  # what the 30 s timer does
        # the first window is "killed": a second one starts on the same state
        second = open_window(tmp_path, server_for_app, autosave_dir=auto)
        assert second.recover() == 1
        got = second.ws.projects[-1]
        assert got.name == "unsaved work" and got.modified
        assert got.processes[0].config["validation"]["threshold"] == 2.75
        assert "recovered unsaved project 'unsaved work'" in second.tabs["Log"].content() or \
            any("recovered unsaved" in ln.text for ln in second.rq.log)
        assert not list(auto.glob("*.json"))  # taken: not offered twice
    finally:
        first.shutdown()
        if second is not None:
            second.shutdown()


def test_calvi_tab_detects_and_calibrates_rendered_targets(app, tmp_path, display, shots_dir):
    """Two rendered dot-target planes (z 0 and -10 mm) seen by a known pinhole camera:
    the daemon detects the dots and fits a pinhole model (calibration tasks), the tab
    shows them and saves the model."""
    import numpy as np
    import tifffile

    from pairs_cl.calvi import PinholeModel, load
    from pairs_cl.calvi._render import look_at, render_dot_target

    a = np.deg2rad(30.0)
    rvec, tvec = look_at([400.0 * np.sin(a), 0.0, 400.0 * np.cos(a)], [0.0, 0.0, 0.0],
                         up=(0.0, 1.0, 0.0))
    cam = PinholeModel([[800.0, 0, 162.3], [0, 800.0, 118.3], [0, 0, 1]],
                       [-0.05, 0.0, 0, 0, 0], rvec, tvec, (320, 240))
    tab = app.tabs["CalVi"]
    app.nb.select(tab)
    for k, z in enumerate((0.0, -10.0)):
        img = render_dot_target(cam, shape=(240, 320), pitch=10.0, dot_diameter=3.0,
                                i_range=range(-6, 7), j_range=range(-5, 6), z=z,
                                blur_sigma=0.7, noise_sigma=0.005, supersample=6).image
        path = tmp_path / "data" / f"target_{k}.tif"  # where the daemon may read
        tifffile.imwrite(path, img)
        tab.z.set(str(z))
        tab.add(path)
    tab.detect()
    pump(app.root, until=lambda: not tab.busy, timeout=60)
    # 13 x 11 dots per plane, a few may be skipped at the border
    assert all(x.detection is not None and len(x.detection) > 100 for x in tab.session.images), \
        [x.status for x in tab.session.images]
    tab.fit()
    pump(app.root, until=lambda: not tab.busy, timeout=120)
    cal = tab.session.calibration
    assert cal is not None, tab.message.cget("text")
    # rendered with 0.5 % noise: the pinhole fit reprojects to a few hundredths of a px
    assert cal.rms < 0.1
    assert "reprojection RMS" in tab.message.cget("text")
    tab.table.selection_set("1")
    tab.show_selected()
    pump(app.root, 0.3)
    screenshot(app.root, display, shots_dir, "tab_calvi")
    tab.save(str(tmp_path / "cam.json"))
    assert load(tmp_path / "cam.json")
    # a bad pitch is refused with a readable line
    tab.vars["pitch"].set("-1")
    tab.detect()
    assert "pitch must be a positive number" in tab.message.cget("text")
