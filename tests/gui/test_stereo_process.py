"""Stereo PIV processes: their options and quadruplets (no display, no daemon), the
project file (paths relative), the run queue's refusals, and the whole chain headless:
`pairs-cl run` of a project with a calibration process (rendered targets, clicked axes,
Soloff) and a stereo process using it, on the real engine, against the exact 3C truth."""

from __future__ import annotations

import numpy as np
import pytest
from _calvi_helpers import TRUTH, calibration_project, rig, write_recording

from pairs_cl.errors import ConfigError, InputError
from pairs_cl.gui_tk.project import Project
from pairs_cl.gui_tk.stereo import calibration_path, check_options, stereo_pairs


@pytest.fixture(scope="module")
def frames(tmp_path_factory):
    d = tmp_path_factory.mktemp("stereo")
    return d, write_recording(d / "frames", rig(), n_pairs=2)


def _stereo(project, cam1, cam2, **opts):
    st = project.add_process("stereo")
    st.input.folder = str(cam1)
    st.options = check_options({"input2": {"folder": str(cam2)}, **opts})
    return st


def test_options_are_checked_with_a_readable_line():
    assert check_options({})["disparity"] is True and check_options({})["surface"] is False
    for bad, text in (({"tolerance": -1}, "tolerance must be a positive number"),
                      ({"disparity_pairs": 0}, "disparity pairs must be a whole number"),
                      ({"disparity": "yes"}, "true or false"),
                      ({"surface": 1}, "stereo surface must be true or false"),
                      ({"w_filter": "no"}, "stereo w_filter must be true or false"),
                      ({"warping": 0}, "stereo warping must be true or false"),
                      ({"thickness": 1}, "no option"),
                      ({"input2": {"first": 2}}, "shares first / count / step"),
                      ({"input2": {"mode": "sequence", "template": "x.tif"}}, "template")):
        with pytest.raises(ConfigError, match=text):
            check_options(bad)


def test_quadruplets_calibration_and_the_project_file(frames, tmp_path):
    import shutil

    d, (cam1, cam2) = frames
    proj = Project.new("st")
    st = _stereo(proj, cam1, cam2, calibration=str(d / "cams.json"))
    entries = stereo_pairs(st)
    assert [tuple(p.name for p in e.paths) for e in entries] == [
        ("run_000_a.tif", "run_000_b.tif", "run_000_a.tif", "run_000_b.tif"),
        ("run_001_a.tif", "run_001_b.tif", "run_001_a.tif", "run_001_b.tif")]
    assert [e.paths[2].parent.name for e in entries] == ["cam2", "cam2"]
    assert calibration_path(proj, st) == d / "cams.json"
    st.input.count = 1  # camera 2 follows camera 1's first / count / step
    assert len(stereo_pairs(st)) == 1
    st.input.count = None
    st.options = check_options({**st.options, "input2": {**st.options["input2"],
                                                         "pattern_a": "run_000_a.tif",
                                                         "pattern_b": "run_000_b.tif"}})
    with pytest.raises(InputError, match="camera 1 has 2 pairs but camera 2 has 1"):
        stereo_pairs(st)
    with pytest.raises(ConfigError, match="no process 'Calib'"):
        calibration_path(proj, _stereo(proj, cam1, cam2, calibration_process="Calib"))
    cal = proj.add_process("calibration", name="Calib")
    assert calibration_path(proj, proj.process("Stereo PIV (2)")).name == "Calib.json"
    # the file: relative paths; moved with its folder, it still finds the frames
    folder = tmp_path / "p"
    shutil.copytree(d, folder)
    for p in proj.processes:
        if p.kind == "stereo":
            p.input.folder = str(folder / "frames" / "cam1")
            p.options = {**p.options, "input2": {"folder": str(folder / "frames" / "cam2")},
                         "calibration": str(folder / "cams.json")}
    cal.output.folder = str(folder / "results")
    proj.save(folder / "st.pairs.json")
    text = (folder / "st.pairs.json").read_text()
    assert '"folder": "frames/cam2"' in text and '"calibration": "cams.json"' in text
    assert str(folder) not in text
    shutil.move(folder, tmp_path / "moved")
    again = Project.load(tmp_path / "moved" / "st.pairs.json")
    st2 = again.processes[0]
    assert st2.kind == "stereo" and st2.config == st.config
    assert stereo_pairs(st2)[0].paths[2] == tmp_path / "moved" / "frames" / "cam2" / \
        "run_000_a.tif"
    assert calibration_path(again, st2) == tmp_path / "moved" / "cams.json"


def test_the_surface_option_goes_into_the_stereo_job(frames, tmp_path):
    """The Stereo tab's "fit a smooth sheet surface" is the job's ``stereo.surface``; left
    off, the job spec is protocol 1.2's (no ``surface`` key: older daemons take it); an
    option not the default travels, and the daemon reads the spec as the tab meant it."""
    import queue
    from types import SimpleNamespace

    from pairs_cl.gui_tk.stereo import submit_stereo

    d, (cam1, cam2) = frames
    cal = tmp_path / "cams.json"
    cal.write_text("{}")
    sent = []

    def submit(pairs, **kw):
        sent.append(kw["stereo"])
        return "job-1"

    def list_dir(path, **kw):  # the output folder does not exist yet (on the daemon)
        from pairs_cl.daemon import RemoteError

        raise RemoteError("PathError", f"dir {path!r} does not exist")

    rq = SimpleNamespace(info=lambda: {"allowed_dirs": [str(d), str(tmp_path)]},
                         client=SimpleNamespace(submit=submit, list_dir=list_dir),
                         events=queue.Queue())
    proj = Project.new("st")
    for surface in (False, True):
        st = _stereo(proj, cam1, cam2, calibration=str(cal), surface=surface)
        st.output.folder = str(tmp_path / "out")
        submit_stereo(rq, SimpleNamespace(project="st", copy_to=None), st, cal)
        assert rq.events.get_nowait()[0] == "submitted"
    assert [s.get("surface") for s in sent] == [None, True]
    # the defaults (disparity on, tolerance 0.1, 20 pairs) are the daemon's own: not sent
    assert sent[0] == {"calibration": str(cal)}
    # protocol 1.6's w_filter and warping: sent only when not the default
    assert "w_filter" not in sent[0] and "warping" not in sent[0]
    st = _stereo(proj, cam1, cam2, calibration=str(cal), w_filter=False, warping=True)
    st.output.folder = str(tmp_path / "out")
    submit_stereo(rq, SimpleNamespace(project="st", copy_to=None), st, cal)
    assert rq.events.get_nowait()[0] == "submitted"
    assert sent[-1]["w_filter"] is False and sent[-1]["warping"] is True
    st = _stereo(proj, cam1, cam2, calibration=str(cal), disparity=False, tolerance=0.05,
                 disparity_pairs=3)
    st.output.folder = str(tmp_path / "out")
    submit_stereo(rq, SimpleNamespace(project="st", copy_to=None), st, cal)
    assert rq.events.get_nowait()[0] == "submitted"
    assert sent[-1] == {"calibration": str(cal), "disparity": False, "tolerance": 0.05,
                        "disparity_pairs": 3}


def test_the_queue_refuses_what_the_daemon_cannot_run(frames, tmp_path, client):
    """Against the fake-engine daemon (allowed: tmp_path/data only): a missing calibration
    file, frames the daemon may not read; each a readable line, nothing submitted."""
    from pairs_cl.gui_tk.runqueue import RunQueue

    d, (cam1, cam2) = frames
    proj = Project.new("st")
    no_file = _stereo(proj, cam1, cam2, calibration=str(tmp_path / "none.json"))
    (d / "cams.json").write_text("{}")
    outside = _stereo(proj, cam1, cam2, calibration=str(d / "cams.json"))
    no_cal = _stereo(proj, cam1, cam2)
    bad_cal = proj.add_process("calibration")
    bad_cal.options = {"images": [{"path": str(tmp_path / "gone.tif"), "z": 0.0}]}
    empty_cal = proj.add_process("calibration")
    rq = RunQueue(client)
    try:
        jobs = [rq.submit(proj, p) for p in (no_file, outside, no_cal, bad_cal, empty_cal)]
        assert rq.wait_idle(60)
    finally:
        rq.close()
    assert [j.state for j in jobs] == ["failed"] * 5
    # the daemon detects the targets: its path rules name the image it may not read
    assert "images[0].path" in jobs[3].error and "gone.tif" in jobs[3].error
    assert "outside the directories this daemon may read" in jobs[3].error
    assert "no target images" in jobs[4].error
    assert "no calibration file" in jobs[0].error
    assert "the daemon may not read" in jobs[1].error and "--allow-dir" in jobs[1].error
    assert "no calibration: choose a CalVi file" in jobs[2].error
    assert all(j.job_id is None for j in jobs)


@pytest.mark.slow
def test_headless_run_calibration_then_stereo_gives_the_3c_truth(tmp_path):
    import io

    import xarray as xr

    from pairs_cl.gui_tk.headless import run_project

    calibration_project(tmp_path, rig())
    out = io.StringIO()
    jobs = run_project(tmp_path / "stereo.pairs.json", backend="opencl", timeout=900, out=out)
    assert [(j.process, j.state) for j in jobs] == [("Calibration", "done"),
                                                     ("Stereo", "done")], out.getvalue()
    assert "camera 2 Soloff: RMS" in out.getvalue()
    with xr.open_dataset(next((tmp_path / "results" / "Stereo").glob("run_*/pair_00000.nc")),
                         engine="h5netcdf") as ds:
        ds = ds.load()
    assert ds.w.attrs["units"] == "mm" and "sheet plane" in ds.attrs["disparity"]
    for k, truth in zip("uvw", TRUTH, strict=True):
        inner = ds[k].isel(x=slice(3, -3), y=slice(3, -3)).values
        rms = float(np.sqrt(np.nanmean((inner - truth) ** 2)))
        # measured 0.015 / 0.019 / 0.023 mm (256 px cameras, preset fast, one pair)
        assert rms < (0.035 if k != "w" else 0.05), (k, rms)


@pytest.mark.slow
def test_stereo_process_in_the_window_through_a_real_daemon(tmp_path, display, shots_dir,
                                                            monkeypatch):
    """The project of a calibration and a stereo process opened in the window; Run all:
    the calibration in the worker process, the stereo job on a real daemon (OpenCL on
    PoCL); the Vis tab shows u, v and w (mm)."""
    from _gui_helpers import KEY
    from test_gui_window import _reachable, open_window, pump, screenshot

    from pairs_cl.daemon import Server
    from pairs_cl.daemon.engines import engine_factory

    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path / "config"))
    data = tmp_path / "data"
    calibration_project(data, rig())
    srv = Server(tmp_path / "state", connection_file=tmp_path / "state.json", key=KEY,
                 allowed_dirs=[data], engine_factory=engine_factory("opencl")).start()
    app = open_window(tmp_path, srv.connection_file)
    try:
        root = app.root
        proj = app.open_project(data / "stereo.pairs.json")
        st = proj.process("Stereo")
        app.process = st
        app._refresh_trees()
        app._load_tabs()
        tab = app.tabs["Stereo"]
        app.nb.select(tab)
        pump(root, 0.3)
        assert len(tab.table.get_children()) == 1
        assert "1 stereo pairs" in tab.count.cget("text")
        assert "(not written yet)" in tab.count.cget("text")
        assert tab.cal_process.get() == "Calibration"
        assert tab.w_filter.get() is True and tab.warping.get() is False
        tab.warping.set(True)   # the checkboxes are the process's options (protocol 1.6)
        tab.w_filter.set(False)
        assert tab.apply() is True
        assert st.options["warping"] is True and st.options["w_filter"] is False
        tab.warping.set(False)
        tab.w_filter.set(True)
        assert tab.apply() is True and st.options["warping"] is False
        assert _reachable(root) == []
        screenshot(root, display, shots_dir, "tab_stereo")
        jobs = app.run_all()
        assert [j.process for j in jobs] == ["Calibration", "Stereo"]
        pump(root, until=lambda: not any(j.active for j in jobs), timeout=600)
        assert [j.state for j in jobs] == ["done", "done"], [j.error for j in jobs]
        vis = app.tabs["Vis"]
        app.show_job(jobs[1])
        vis.quantity.set("w")
        pump(root, until=lambda: vis.plot.field is not None and vis.shown is not None,
             timeout=30)
        vis.redraw()
        pump(root, 0.3)
        f = vis.plot.field
        assert f.w is not None and f.length_unit == "mm"
        for comp, truth in zip((f.u, f.v, f.w), TRUTH, strict=True):
            assert abs(float(np.nanmedian(comp)) - truth) < 0.03
        assert "w (mm)" in vis.plot.cbar.ax.get_ylabel()
        screenshot(root, display, shots_dir, "vis_stereo_w")
        vis.quantity.set("vectors")
        vis.redraw()
        pump(root, 0.3)
        screenshot(root, display, shots_dir, "vis_stereo_vectors")
    finally:
        app.shutdown()
        srv.stop()


@pytest.mark.parametrize("listed", [True, False])
def test_folders_only_the_daemon_lists_are_submitted_from_its_listing(frames, tmp_path,
                                                                      monkeypatch, listed):
    """Both cameras' folders and the calibration file's folder not on this machine (a
    remote daemon's): the quadruplets and the calibration come from the daemon's listings
    (``list_request``; a real daemon's listing tested in tests/daemon); control: with an
    empty listing nothing is found and nothing submitted."""
    import os
    import queue
    from types import SimpleNamespace

    from pairs_cl.errors import InputError
    from pairs_cl.gui_tk import inputs
    from pairs_cl.gui_tk.stereo import submit_stereo

    d, (cam1, cam2) = frames
    cal = d / "cams_remote.json"
    cal.write_text("{}")
    away = str(d)
    real_folder = inputs.InputSpec._folder

    def folder(self, listed=False):
        if not listed and str(self.folder).startswith(away):
            raise InputError(f"input folder {self.folder!r} does not exist or is not a folder")
        return real_folder(self, listed)

    monkeypatch.setattr(inputs, "folder_here", lambda f: not str(f).startswith(away))
    monkeypatch.setattr(inputs.InputSpec, "_folder", folder)
    asked, sent = [], []

    def list_dir(path, pattern=None, timeout=None):
        asked.append((path, pattern))
        if not listed:
            return []
        import fnmatch
        return [{"name": n, "size": os.path.getsize(os.path.join(path, n)), "mtime": 0.0}
                for n in sorted(os.listdir(path)) if pattern is None
                or fnmatch.fnmatchcase(n, pattern)]

    def submit(pairs, **kw):
        sent.append(pairs)
        return "job-1"

    rq = SimpleNamespace(info=lambda: {"allowed_dirs": [str(d), str(tmp_path)]},
                         client=SimpleNamespace(submit=submit, list_dir=list_dir),
                         events=queue.Queue())
    st = _stereo(Project.new("st"), cam1, cam2, calibration=str(cal))
    st.output.folder = str(tmp_path / "out")
    submit_stereo(rq, SimpleNamespace(project="st", copy_to=None), st, cal)
    ev = rq.events.get_nowait()
    assert {p for p, _ in asked} >= {str(cam1), str(cam2)}
    if listed:
        assert ev[0] == "submitted", ev
        assert (str(d), "cams_remote.json") in asked
        assert sent[0] == [[str(c / f"run_{i:03d}_{ab}.tif") for c in (cam1, cam2)
                            for ab in "ab"] for i in range(2)]
    else:
        assert ev[0] == "failed" and sent == [], ev
