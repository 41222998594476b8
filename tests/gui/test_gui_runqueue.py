"""The run queue against a real daemon (in-process, loopback, the fake engine)."""

from __future__ import annotations

import sys

import numpy as np
import pytest
import xarray as xr
from _gui_helpers import start_server, wait_until, write_pairs

from pairs_cl.daemon import Client
from pairs_cl.gui_tk.project import Project
from pairs_cl.gui_tk.runqueue import RunQueue


def _project(tmp_path, folder, out=None):
    proj = Project.new("p")
    piv = proj.add_process("piv", name="PIV")
    piv.input.folder = str(folder)
    piv.output.folder = str(out or tmp_path / "data" / "results")
    return proj, piv


@pytest.fixture
def rq(server):
    c = Client(server.connection_file, timeout=5.0)
    q = RunQueue(c)
    yield q
    q.close()
    c.close()


def test_a_process_runs_by_path_and_writes_where_the_project_says(tmp_path, rq, image_dir,
                                                                   frames):
    proj, piv = _project(tmp_path, image_dir)
    job = rq.submit(proj, piv)
    assert rq.wait_idle(20)
    assert job.state == "done", (job.error, rq.log)
    assert (job.pairs_done, job.pairs_total, job.pairs_failed) == (2, 2, 0)
    # every pair was seen through its event (early events are kept until the reply is in)
    assert sorted(job.written) == [0, 1] and job.started is not None
    out = tmp_path / "data" / "results" / "PIV" / "run_001"
    assert job.output_dir == str(out) and job.copy_to is None
    files = sorted(out.glob("pair_*.nc"))
    assert [f.name for f in files] == ["pair_00000.nc", "pair_00001.nc"]
    for i, f in enumerate(files):  # the fake engine's "u" is mean(B) - mean(A)
        with xr.open_dataset(f, engine="h5netcdf") as ds:
            want = float(frames[i].frame_b.mean(dtype=np.float64)
                         - frames[i].frame_a.mean(dtype=np.float64))
            assert float(ds.u.mean()) == pytest.approx(want, abs=1e-4)
    assert any("queued" in line.text for line in rq.log)
    assert any("done, 2/2 pairs" in line.text for line in rq.log)
    # a second run never overwrites the first
    job2 = rq.submit(proj, piv)
    assert rq.wait_idle(20) and job2.state == "done"
    assert job2.output_dir.endswith("run_002")
    rq.fetch(job2, 1)
    key, pair, ds = rq.results.get(timeout=10)
    assert (key, pair) == (job2.key, 1) and ds.u.shape == (7, 7)


def test_outside_the_allowed_dirs_frames_travel_and_results_are_copied(tmp_path, rq, frames):
    folder = write_pairs(tmp_path / "elsewhere", frames)  # not an allowed dir of the daemon
    proj, piv = _project(tmp_path, folder, out=tmp_path / "out")
    job = rq.submit(proj, piv)
    assert rq.wait_idle(20) and job.state == "done", (job.error, rq.log)
    assert job.copy_to == str(tmp_path / "out" / "PIV" / "run_001")
    wait_until(lambda: len(list((tmp_path / "out" / "PIV" / "run_001").glob("*.nc"))) == 2)


def test_bad_input_fails_the_job_with_a_readable_message(tmp_path, rq):
    empty = tmp_path / "data" / "empty"
    empty.mkdir(parents=True)
    proj, piv = _project(tmp_path, empty)
    job = rq.submit(proj, piv)
    assert rq.wait_idle(10)
    assert job.state == "failed" and "holds no images" in job.error
    assert any(line.level == "ERROR" and "holds no images" in line.text for line in rq.log)


def test_different_sizes_refused_before_submission(tmp_path, rq, frames):
    import tifffile

    d = write_pairs(tmp_path / "data" / "mixed", frames)
    tifffile.imwrite(d / "run_001_b.tif", np.zeros((64, 64), np.uint16))
    proj, piv = _project(tmp_path, d)
    job = rq.submit(proj, piv)
    assert rq.wait_idle(10)
    assert job.state == "failed" and "different sizes" in job.error
    assert job.job_id is None  # nothing reached the daemon


def test_cancel_and_resume(tmp_path, frames):
    srv = start_server(tmp_path, delay=0.3, name="slow")
    d = write_pairs(tmp_path / "data" / "many", frames, n=6)
    c = Client(srv.connection_file, timeout=5.0)
    rq = RunQueue(c)
    try:
        proj, piv = _project(tmp_path, d)
        job = rq.submit(proj, piv)
        wait_until(lambda: rq.poll() or job.state == "running", timeout=10)
        wait_until(lambda: rq.poll() or job.state == "running", timeout=10)
        rq.cancel(job)
        assert rq.wait_idle(10)
        assert job.state == "cancelled" and job.pairs_done < 6
        done = job.pairs_done
        rq.resume(job)
        wait_until(lambda: rq.poll() or job.active, timeout=5)
        assert rq.wait_idle(30) and job.state == "done", (job.state, rq.log[-3:])
        assert job.pairs_done == 6 >= done
        assert len(list((tmp_path / "data" / "results" / "PIV" / "run_001").glob("*.nc"))) == 6
    finally:
        rq.close()
        c.close()
        srv.stop()


def test_a_dead_daemon_is_reported(tmp_path, frames):
    srv = start_server(tmp_path, name="dying")
    c = Client(srv.connection_file, timeout=2.0)
    rq = RunQueue(c)
    try:
        rq.poll()
        srv.stop()
        wait_until(lambda: rq.poll() or not rq.daemon_alive, timeout=15)
        assert "no reply to heartbeat_request" in rq.daemon_error
        assert any(line.level == "ERROR" and "lost the daemon" in line.text for line in rq.log)
    finally:
        rq.close()
        c.close()


def test_headless_run_gives_the_queue_s_results(tmp_path, frames, server, rq):
    """The project as the window ran it, saved, then run headless: identical results."""
    from pairs_cl.gui_tk.headless import run_project

    d = write_pairs(tmp_path / "data" / "imgs", frames)
    proj, piv = _project(tmp_path, d)
    piv.config["validation"]["threshold"] = 2.5  # an edit the file must carry
    job = rq.submit(proj, piv)
    assert rq.wait_idle(20) and job.state == "done"
    path = proj.save(tmp_path / "data" / "p.json")
    jobs = run_project(path, daemon=server.connection_file, out=sys.stderr)
    assert [j.state for j in jobs] == ["done"]
    runs = tmp_path / "data" / "results" / "PIV"
    for i in range(2):
        with xr.open_dataset(runs / "run_001" / f"pair_{i:05d}.nc", engine="h5netcdf") as a, \
                xr.open_dataset(runs / "run_002" / f"pair_{i:05d}.nc", engine="h5netcdf") as b:
            assert a.attrs["config"] == b.attrs["config"] and '"threshold": 2.5' in \
                a.attrs["config"]
            xr.testing.assert_identical(a[["u", "v", "flags"]], b[["u", "v", "flags"]])


def test_cli_run_and_its_user_errors(tmp_path, frames, server, capsys):
    from pairs_cl.cli import main

    d = write_pairs(tmp_path / "data" / "imgs", frames)
    proj, piv = _project(tmp_path, d)
    path = proj.save(tmp_path / "data" / "p.json")
    assert main(["run", str(path), "--daemon", str(server.connection_file)]) == 0
    assert "PIV: done, 2/2 pairs" in capsys.readouterr().err
    (tmp_path / "bad.json").write_text("{}")
    assert main(["run", str(tmp_path / "bad.json")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("pairs-cl run: error: ") and "not a pairs-cl project" in err
    assert "Traceback" not in err


@pytest.mark.slow
def test_headless_run_without_a_daemon_uses_the_real_engine(tmp_path, frames, monkeypatch):
    """No daemon answers: pairs-cl run processes in-process with the engine, and the
    vectors are the synthetic truth (uniform 2, -1 px and 3, -1 px)."""
    from pairs_cl.gui_tk.headless import run_project

    monkeypatch.setenv("XDG_RUNTIME_DIR", str(tmp_path / "runtime"))  # no user daemon
    d = write_pairs(tmp_path / "imgs", frames)
    proj, piv = _project(tmp_path, d, out=tmp_path / "out")
    path = proj.save(tmp_path / "p.json")
    jobs = run_project(path, backend="numpy", out=sys.stderr, timeout=600)
    assert [j.state for j in jobs] == ["done"], jobs[0].error
    files = sorted((tmp_path / "out" / "PIV" / "run_001").glob("pair_*.nc"))
    assert len(files) == 2
    for i, f in enumerate(files):
        with xr.open_dataset(f, engine="h5netcdf") as ds:
            u, v = ds.u.values[1:-1, 1:-1], ds.v.values[1:-1, 1:-1]
            # seeded particles, uniform shift: the fast preset is within a few 0.01 px
            assert abs(u.mean() - (2.0 + i)) < 0.05 and abs(v.mean() + 1.0) < 0.05
            assert ds.attrs["config"]  # the configuration travels with the result


def _failing_factory(fail):
    """The fake engine, failing the pairs for which ``fail(frame_a)`` is true."""
    from pairs_cl.daemon.testing import FakeEngine

    class Failing(FakeEngine):
        def process(self, frame_a, frame_b, **kw):
            if fail(frame_a):
                raise ValueError("a pair this engine refuses")
            return super().process(frame_a, frame_b, **kw)

    def make(config):
        return Failing(config)

    make.backend = "fake"
    return make


@pytest.mark.parametrize("which, shown, level", [
    ("all", "failed", "WARNING"),
    ("first", "done with 1 failed", "WARNING"),
    ("none", "done", "INFO"),
])
def test_a_job_whose_pairs_failed_says_so(tmp_path, frames, which, shown, level):
    """Every pair failed: "failed" (the daemon's state is "done"); some: "done with N
    failed"; none: "done" (the control)."""
    from pairs_cl.daemon import Server

    first_mean = float(np.mean(frames[0].frame_a))
    fail = {"all": lambda a: True, "none": lambda a: False,
            "first": lambda a: abs(float(np.mean(a)) - first_mean) < 1e-3}[which]
    (tmp_path / "data").mkdir(exist_ok=True)
    from _gui_helpers import KEY

    srv = Server(tmp_path / "st", connection_file=tmp_path / "st.json", key=KEY,
                 allowed_dirs=[tmp_path / "data"], engine_factory=_failing_factory(fail)
                 ).start()
    c = Client(srv.connection_file, timeout=5.0)
    q = RunQueue(c)
    try:
        d = write_pairs(tmp_path / "data" / "imgs", frames)
        proj, piv = _project(tmp_path, d)
        job = q.submit(proj, piv)
        assert q.wait_idle(20)
        assert job.state == "done"  # the daemon's word
        assert job.shown_state == shown, (job.pairs_done, job.pairs_failed)
        assert job.ok == (which == "none")
        last = [ln for ln in q.log if f"job {job.job_id}" in ln.text][-1]
        assert last.level == level and shown in last.text, last
    finally:
        q.close()
        c.close()
        srv.stop()


@pytest.mark.slow
def test_a_mask_drawn_in_the_gui_is_used_by_the_engine(tmp_path, frames, monkeypatch):
    """A rectangle drawn on the (rotated) Output-tab frame, saved in the project and run
    headless with the real engine: the windows inside it give no vector (NaN, flag
    masked); outside, the synthetic truth.  Control: the same project without the mask
    has vectors there."""
    from pairs_cl.gui_tk.drawing import MaskEditor
    from pairs_cl.gui_tk.headless import run_project

    monkeypatch.setenv("XDG_RUNTIME_DIR", str(tmp_path / "runtime"))
    d = write_pairs(tmp_path / "imgs", frames[:1])
    results = {}
    for masked in (True, False):
        proj, piv = _project(tmp_path, d, out=tmp_path / f"out{masked}")
        if masked:
            ed = MaskEditor(piv.config, (128, 128))
            ed.add_rectangle(63.5, -0.5, 127.5, 127.5)  # the right half of the frame
            piv.config = ed.apply(piv.config)
        path = proj.save(tmp_path / f"p{masked}.json")
        jobs = run_project(path, backend="numpy", out=sys.stderr, timeout=600)
        assert [j.state for j in jobs] == ["done"], jobs[0].error
        (f,) = sorted((tmp_path / f"out{masked}" / "PIV" / "run_001").glob("pair_*.nc"))
        with xr.open_dataset(f, engine="h5netcdf") as ds:
            results[masked] = (ds.x.values, ds.u.values.copy())
    x, u = results[True]
    right, left = x > 64 + 16, x < 64 - 16  # windows wholly on one side
    assert np.isnan(u[:, right]).all()
    assert abs(np.nanmean(u[1:-1, left][:, 1:]) - 2.0) < 0.1
    x0, u0 = results[False]
    assert np.isfinite(u0[:, right]).all()


@pytest.fixture
def folder_away(monkeypatch, tmp_path):
    """This machine cannot list tmp_path/data (a remote daemon's folder)."""
    from pairs_cl.errors import InputError
    from pairs_cl.gui_tk import inputs

    data = str(tmp_path / "data")
    real_folder = inputs.InputSpec._folder

    def folder(self, listed=False):
        if not listed and str(self.folder).startswith(data):
            raise InputError(f"input folder {self.folder!r} does not exist or is not a folder")
        return real_folder(self, listed)

    monkeypatch.setattr(inputs, "folder_here", lambda f: not str(f).startswith(data))
    monkeypatch.setattr(inputs.InputSpec, "_folder", folder)


def test_a_folder_only_the_daemon_lists_runs_by_path(tmp_path, rq, image_dir, folder_away):
    proj, piv = _project(tmp_path, image_dir)
    job = rq.submit(proj, piv)
    assert rq.wait_idle(20)
    assert job.state == "done", (job.error, rq.log)
    assert (job.pairs_done, job.pairs_total) == (2, 2)


def test_control_without_the_daemon_listing_it_fails(tmp_path, rq, image_dir, folder_away,
                                                      monkeypatch):
    monkeypatch.setattr(RunQueue, "daemon_listing", lambda self, spec: None)
    proj, piv = _project(tmp_path, image_dir)
    job = rq.submit(proj, piv)
    assert rq.wait_idle(20)
    assert job.state == "failed" and "does not exist" in (job.error or ""), job.error


def test_run_numbers_of_an_output_folder_only_the_daemon_lists(tmp_path, rq, image_dir,
                                                               folder_away, monkeypatch):
    """The daemon-side output folder already holds run_001 and run_002 (this machine
    "cannot see them"): the next run is run_003, looked up on the daemon (list_request),
    not an overwrite of run_001."""
    from pairs_cl.daemon import handlers
    from pairs_cl.gui_tk.runqueue import run_folder

    asked = []
    real = handlers.SHELL["list_request"]
    monkeypatch.setitem(handlers.SHELL, "list_request",
                        lambda state, msg: asked.append(msg.content["dir"]) or real(state, msg))
    out = tmp_path / "data" / "results"
    for n in (1, 2):
        (out / "PIV" / f"run_{n:03d}").mkdir(parents=True)
    assert run_folder(out, "PIV", rq.client) == out / "PIV" / "run_003"
    assert asked == [str(out / "PIV" / f"run_{n:03d}") for n in (1, 2, 3)]
    assert run_folder(out / "elsewhere", "PIV", rq.client) == out / "elsewhere" / "PIV" / \
        "run_001"
    from pairs_cl.gui_tk import inputs

    assert not inputs.folder_here(out)  # the window "cannot see" them
    proj, piv = _project(tmp_path, image_dir, out)
    job = rq.submit(proj, piv)
    assert rq.wait_idle(20)
    assert job.state == "done", (job.error, rq.log)
    assert job.output_dir == str(out / "PIV" / "run_003")
    assert sorted(p.name for p in (out / "PIV" / "run_001").iterdir()) == []
