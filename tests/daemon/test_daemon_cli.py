"""``pairs-cl daemon ...`` and ``pairs-cl submit``: in-process against the in-process
server, and end to end with a detached daemon subprocess (slow)."""

from __future__ import annotations

import json
import os
import signal
import time

import numpy as np
import pytest
import xarray as xr
from _daemon_helpers import run_cli as run
from _daemon_helpers import wait_until

from pairs_cl.daemon.cli import main, piv_via_daemon
from pairs_cl.presets import preset


def test_submit_and_wait(server, data_dir, capsys):
    code, out, err = run(["submit", str(data_dir / "a0.tif"), str(data_dir / "b0.tif"),
                          str(data_dir / "a1.tif"), str(data_dir / "b1.tif"),
                          "--daemon", str(server.connection_file), "--out",
                          str(data_dir / "out"), "--wait", "--timeout", "20",
                          "--preset", "preview"], capsys)
    assert code == 0, err
    job = out.strip()
    assert f"job {job} done: 2/2 pairs" in err
    assert sorted(p.name for p in (data_dir / "out").iterdir()) == ["pair_00000.nc",
                                                                    "pair_00001.nc"]


def test_submit_with_a_config_file(server, data_dir, tmp_path, capsys):
    cfg = tmp_path / "c.toml"
    cfg.write_text('preset = "accurate"\n[validation]\nthreshold = 3.0\n')
    code, out, err = run(["submit", str(data_dir / "a0.tif"), str(data_dir / "b0.tif"),
                          "--daemon", str(server.connection_file), "--config", str(cfg)],
                         capsys)
    assert code == 0, err
    job = server.state.jobs.get(out.strip())
    assert job.config["validation"]["threshold"] == 3.0


@pytest.mark.parametrize("argv, match", [
    (["{d}/a0.tif"], "an odd number of frames (1)"),
    (["{d}/a0.tif", "{d}/nope.tif"], "does not exist"),
    (["{d}/a*.tif", "{d}/c*.tif"], "no file matches"),
    (["/etc/hostname", "/etc/hostname"], "outside the directories"),
    (["{d}/a0.tif", "{d}/b0.tif", "--preset", "bogus"], "unknown preset"),
])
def test_submit_user_errors_are_one_line_and_status_2(server, data_dir, capsys, argv, match):
    argv = [a.format(d=data_dir) for a in argv]
    if not os.path.exists("/etc/hostname") and "/etc/hostname" in argv:
        pytest.skip("no /etc/hostname")
    code, out, err = run(["submit", *argv, "--daemon", str(server.connection_file)], capsys)
    assert code == 2
    assert err.count("\n") == 1 and err.startswith("pairs-cl submit: error:") and match in err


def test_submit_without_a_daemon(tmp_path, data_dir, capsys):
    code, _, err = run(["submit", str(data_dir / "a0.tif"), str(data_dir / "b0.tif"),
                        "--daemon", str(tmp_path / "none.json")], capsys)
    assert code == 2 and "is the daemon running" in err


def test_status_and_stop(server, capsys):
    conn = str(server.connection_file)
    code, out, _ = run(["daemon", "status", "--connection", conn], capsys)
    assert code == 0 and f"daemon pid {os.getpid()} on 127.0.0.1: idle" in out
    code, _, err = run(["daemon", "start", "--connection", conn], capsys)
    assert code == 2 and "already running" in err
    code, out, _ = run(["daemon", "stop", "--connection", conn], capsys)
    assert code == 0 and "stopped" in out
    assert server.wait(10)
    code, _, err = run(["daemon", "status", "--connection", conn], capsys)
    assert code == 1 and "no daemon" in err


def test_daemon_without_action_prints_help(capsys):
    code, out, _ = run(["daemon"], capsys)
    assert code == 2 and "start" in out


def test_piv_via_daemon_leaves_nothing_behind(server, pair):
    ds = piv_via_daemon(server.connection_file, pair[0], pair[1], preset("preview"))
    assert isinstance(ds, xr.Dataset) and ds.u.dims == ("y", "x")
    assert server.state.jobs.summaries() == []
    assert not list((server.state_dir / "jobs").iterdir())


def test_piv_via_daemon_reports_the_failure(server, pair):
    from pairs_cl.daemon import RemoteError

    with pytest.raises(RemoteError, match="InputError"):
        piv_via_daemon(server.connection_file, pair[0], pair[1][:64], "preview")


# -- end to end: a detached daemon process ---------------------------------------------------
@pytest.fixture
def detached(tmp_path, data_dir, capsys):
    """Start ``pairs-cl daemon start`` (a real detached process); always stopped after."""
    conn = tmp_path / "conn" / "daemon.json"
    started = []

    def start(*extra):
        code, out, err = run(["daemon", "start", "--connection", str(conn), "--state-dir",
                              str(tmp_path / "state"), "--allow-dir", str(data_dir),
                              "--wait-timeout", "60", *extra], capsys)
        assert code == 0, err
        started.append(json.loads(conn.read_text())["pid"])
        return conn

    yield start
    for pid in started:
        if conn.exists():
            main(["daemon", "stop", "--connection", str(conn), "--wait-timeout", "10"])
        try:
            os.kill(pid, 0)
        except OSError:
            continue
        os.kill(pid, signal.SIGKILL)  # a failed test must not leave a daemon running


@pytest.mark.slow
def test_end_to_end_daemon_process(detached, data_dir, capsys):
    conn = detached("--backend", "fake")
    assert os.stat(conn).st_mode & 0o777 == 0o600
    environ = f"/proc/{json.loads(conn.read_text())['pid']}/environ"
    if os.path.exists(environ):  # Linux: BLAS kept to one thread unless the user set it
        with open(environ, "rb") as f:
            env = dict(kv.split(b"=", 1) for kv in f.read().split(b"\0") if b"=" in kv)
        want = os.environ.get("OPENBLAS_NUM_THREADS", "1").encode()
        assert env.get(b"OPENBLAS_NUM_THREADS") == want
    code, out, err = run(["daemon", "status", "--connection", str(conn)], capsys)
    assert code == 0 and "idle" in out
    code, out, err = run(["submit", str(data_dir / "a0.tif"), str(data_dir / "b0.tif"),
                          "--daemon", str(conn), "--wait", "--timeout", "30"], capsys)
    assert code == 0 and "done: 1/1" in err, err
    pid = json.loads(conn.read_text())["pid"]
    code, out, err = run(["daemon", "stop", "--connection", str(conn)], capsys)
    assert code == 0
    wait_until(lambda: not conn.exists(), timeout=10)

    def gone():
        try:
            os.kill(pid, 0)
        except OSError:
            return True
        return False

    wait_until(gone, timeout=10)


@pytest.mark.slow
def test_end_to_end_real_engine_matches_in_process(detached, pair, data_dir):
    """Through the daemon (numpy backend) the result is the in-process engine's."""
    from pairs_cl import Engine

    conn = detached("--backend", "numpy")
    via = piv_via_daemon(conn, pair[0], pair[1], preset("preview"), timeout=60)
    local = Engine(preset("preview"), backend="numpy").process(pair[0], pair[1])
    for name in ("u", "v", "flags", "peak_ratio"):
        np.testing.assert_array_equal(via[name].values, local[name].values)
    np.testing.assert_array_equal(via.x.values, local.x.values)


def test_start_reports_a_daemon_that_cannot_start(tmp_path, capsys):
    t0 = time.monotonic()
    code, _, err = run(["daemon", "start", "--connection", str(tmp_path / "c.json"),
                        "--state-dir", str(tmp_path / "s"), "--bind", "0.0.0.0", "--key", "",
                        "--backend", "fake", "--wait-timeout", "30"], capsys)
    assert code == 2 and "needs authentication" in err
    assert time.monotonic() - t0 < 30


def test_submit_wait_shows_a_progress_bar(slow_server, data_dir, capsys):
    # 2 pairs of the fake engine at 0.2 s a pass: the bar over the pairs with its rate
    # and time left, on stderr; stdout holds the job id only
    code, out, err = run(["submit", str(data_dir / "a0.tif"), str(data_dir / "b0.tif"),
                          str(data_dir / "a1.tif"), str(data_dir / "b1.tif"),
                          "--daemon", str(slow_server.connection_file), "--wait",
                          "--timeout", "30", "--preset", "preview"], capsys)
    assert code == 0, err
    assert out.strip() == out.strip().split()[0]  # the job id alone
    assert "pairs-cl submit:" in err and "2/2" in err
    assert "pair/s" in err or "s/pair" in err
    assert "1/2" in err  # drawn between the pairs (from the first job_pair_done)
    assert err.rstrip().splitlines()[-1].startswith(f"job {out.strip()} done: 2/2 pairs")


def test_submit_wait_quiet_prints_the_job_id_only(slow_server, data_dir, capsys):
    code, out, err = run(["submit", str(data_dir / "a0.tif"), str(data_dir / "b0.tif"),
                          "--daemon", str(slow_server.connection_file), "--wait", "-q",
                          "--timeout", "30", "--preset", "preview"], capsys)
    assert code == 0 and err == "" and len(out.split()) == 1


def test_wait_reports_done_and_failed_pairs(slow_server, data_dir):
    from pairs_cl.daemon import Client

    seen = []
    d = data_dir
    with Client(slow_server.connection_file, timeout=5.0) as c:
        job = c.submit([[d / "a0.tif", d / "b0.tif"], [d / "a1.tif", d / "b1.tif"],
                        [d / "a0.tif", d / "b0.tif"]], config="preview")
        (d / "b1.tif").unlink()  # gone before the worker reaches it: that pair fails
        summary = c.wait(job, timeout=30, progress=lambda *a: seen.append(a))
    assert summary["state"] == "done" and seen[-1] == (2, 1, 3)
    assert all(a[2] == 3 for a in seen)
    processed = [d + f for d, f, _ in seen]
    assert processed == sorted(processed) and len(set(processed)) == len(processed)


def test_submit_a_stereo_job(server, data_dir, capsys):
    """``submit --stereo CAL --cam1 ... --cam2 ...``: four paths per pair in camera order,
    and only the options given travel (an older daemon refuses keys it does not know)."""
    from _daemon_helpers import write_stereo_recording

    pairs, cal = write_stereo_recording(data_dir, 128, (0.1, 0.0, 0.05), 2)
    cam1 = [p for pair in pairs for p in pair[:2]]
    cam2 = [p for pair in pairs for p in pair[2:]]
    base = ["submit", "--stereo", str(cal), "--cam1", *cam1, "--cam2", *cam2,
            "--daemon", str(server.connection_file), "--preset", "fast"]
    code, out, err = run(base, capsys)
    assert code == 0, err
    job = server.state.jobs.get(out.strip())
    assert job.pairs == [list(p) for p in pairs]
    assert job.stereo["calibration"] == [str(cal)] and "w_filter" not in job.stereo
    code, out, err = run(base + ["--warping"], capsys)   # this daemon's engine is not OpenCL
    assert code == 2 and "stereo.warping runs on the OpenCL backend" in err, err
    code, out, err = run(base + ["--no-w-filter", "--spacing", "0.2", "--region",
                                 "-3", "3", "-2", "2", "--dt", "0.001", "--surface",
                                 "--no-disparity", "--tolerance", "0.05",
                                 "--disparity-pairs", "5"], capsys)
    assert code == 0, err
    spec = server.state.jobs.get(out.strip()).stereo
    assert {k: spec[k] for k in ("w_filter", "warping", "spacing", "region", "dt", "surface",
                                 "disparity", "tolerance", "disparity_pairs")} == {
        "w_filter": False, "warping": False, "spacing": 0.2, "region": [-3.0, 3.0, -2.0, 2.0],
        "dt": 0.001, "surface": True, "disparity": False, "tolerance": 0.05,
        "disparity_pairs": 5}


@pytest.mark.parametrize("argv, match", [
    (["--cam1", "{d}/a0.tif", "{d}/b0.tif"], "--cam1 is a stereo option"),
    (["--warping", "{d}/a0.tif", "{d}/b0.tif"], "--warping is a stereo option"),
    (["{d}/a0.tif", "{d}/b0.tif", "--stereo", "{d}/cams.json"], "not as IMAGE arguments"),
    (["--stereo", "{d}/cams.json", "{d}/a0.tif", "{d}/b0.tif"], "3 given"),
    (["--stereo", "{d}/cams.json", "--cam1", "{d}/a0.tif", "{d}/b0.tif"], "both cameras"),
    (["--stereo", "{d}/cams.json", "--cam1", "{d}/a0.tif", "{d}/b0.tif", "--cam2",
      "{d}/a1.tif"], "--cam2: 1 images given"),
    (["--stereo", "{d}/cams.json", "--cam1", "{d}/a0.tif", "{d}/b0.tif", "--cam2",
      "{d}/a1.tif", "{d}/b1.tif", "{d}/a0.tif", "{d}/b0.tif"], "camera 1 has 1 pairs"),
    (["--stereo", "{d}/cams.json", "--cam1", "{d}/a0.tif", "{d}/b0.tif", "--cam2",
      "{d}/a1.tif", "{d}/b1.tif", "--scale", "10"], "--scale is for 2C jobs"),
    (["--stereo", "{d}/cams.json", "--cam1", "{d}/a0.tif", "{d}/b0.tif", "--cam2",
      "{d}/a1.tif", "{d}/b1.tif", "--dt", "0"], "--dt must be a positive time"),
    (["--stereo", "{d}/a0.tif", "--cam1", "{d}/a0.tif", "{d}/b0.tif", "--cam2",
      "{d}/a1.tif", "{d}/b1.tif"], "stereo.calibration[0]"),
    (["--stereo", "{d}/cams.json", "--cam1", "{d}/a0.tif", "{d}/b0.tif", "--cam2",
      "{d}/a1.tif", "{d}/b1.tif", "--region", "1", "0", "0", "1"], "xmin < xmax"),
    ([], "no images given"),
    (["{d}/a0.tif", "{d}/b0.tif", "--spacing", "0"], "--spacing is a stereo option"),
    (["{d}/a0.tif", "{d}/b0.tif", "--dt", "0.001"], "--dt needs --scale or --calibration"),
])
def test_submit_stereo_mistakes_are_one_line_and_status_2(server, data_dir, capsys, argv,
                                                          match):
    (data_dir / "cams.json").write_text("{}")
    argv = [a.format(d=data_dir) for a in argv]
    code, out, err = run(["submit", *argv, "--daemon", str(server.connection_file)], capsys)
    assert code == 2, (out, err)
    assert err.count("\n") == 1 and err.startswith("pairs-cl submit: error:") and match in err
    assert out == "" and server.state.jobs.summaries() == []    # nothing was queued


@pytest.mark.parametrize("extra, match", [
    (["--spacing", "1e-5"], "makes a common grid of"),
    (["--region", "100", "200", "-1", "1"], "is not seen by every camera"),
    (["--spacing", "20"], "is too small"),
])
def test_submit_stereo_grid_checked_at_submit(server, data_dir, capsys, extra, match):
    """A spacing far finer than the cameras' pixels (its maps would exhaust the daemon), a
    region outside the common view and a grid of one node are refused at submit, not
    found when the job starts."""
    from _daemon_helpers import write_stereo_recording

    pairs, cal = write_stereo_recording(data_dir, 128, (0.1, 0.0, 0.05), 1)
    code, out, err = run(["submit", "--stereo", str(cal), "--cam1", *pairs[0][:2], "--cam2",
                          *pairs[0][2:], "--daemon", str(server.connection_file), *extra],
                         capsys)
    assert code == 2 and match in err and err.count("\n") == 1, err
    assert server.state.jobs.summaries() == []
    code, out, err = run(["submit", "--stereo", str(cal), "--cam1", *pairs[0][:2], "--cam2",
                          *pairs[0][2:], "--daemon", str(server.connection_file),
                          "--spacing", "0.2"], capsys)   # the control: a sane spacing
    assert code == 0, err


def test_submit_wait_says_why_a_job_failed(monkeypatch, data_dir, tmp_path, capsys):
    """A job that fails as a whole (e.g. its stereo plane cannot be found) prints its error
    with --wait, also with -q."""
    from pairs_cl.daemon import client as client_mod

    def fake_wait(self, job, **kw):
        return {"state": "failed", "pairs_done": 0, "pairs_total": 1, "pairs_failed": 0,
                "output_dir": str(tmp_path), "failures": [],
                "error": {"ename": "InputError", "evalue": "the common grid is too small"}}

    monkeypatch.setattr(client_mod.Client, "__init__", lambda self, *a, **k: None)
    monkeypatch.setattr(client_mod.Client, "__enter__", lambda self: self)
    monkeypatch.setattr(client_mod.Client, "__exit__", lambda self, *a: None)
    monkeypatch.setattr(client_mod.Client, "submit", lambda self, *a, **k: "job-1")
    monkeypatch.setattr(client_mod.Client, "wait", fake_wait)
    for quiet in ([], ["-q"]):
        code, out, err = run(["submit", str(data_dir / "a0.tif"), str(data_dir / "b0.tif"),
                              "--wait", *quiet], capsys)
        assert code == 1 and "InputError: the common grid is too small" in err, err


def test_a_too_fine_grid_names_the_cameras_own_spacing(tmp_path):
    """The refusal of a too-fine stereo.spacing says the cameras' own spacing: the one the
    default grid has (to the 4 digits shown), not the refused one."""
    import re

    from _daemon_helpers import write_stereo_recording

    from pairs_cl import calvi
    from pairs_cl.daemon.errors import ContentError
    from pairs_cl.daemon.stereo_jobs import _check_grid
    from pairs_cl.stereo.geometry import common_grid

    _, cal = write_stereo_recording(tmp_path, 128, (0.1, 0.0, 0.05), 1)
    models = list(calvi.load(cal))
    sizes = [tuple(m.image_size) for m in models]
    for region in (None, [-2.0, 2.0, -1.5, 1.5]):
        own = common_grid(models, sizes, region=None if region is None else tuple(region))
        spec = {"spacing": 1e-5} if region is None else {"spacing": 1e-5, "region": region}
        with pytest.raises(ContentError, match="makes a common grid of") as err:
            _check_grid(models, spec)
        said = float(re.search(r"own is about ([0-9.e+-]+) mm", str(err.value)).group(1))
        assert said == float(f"{own.spacing:.4g}") and abs(said - 1e-5) > 1e-3
        _check_grid(models, {"spacing": own.spacing, **({} if region is None else
                                                          {"region": region})})  # the control


def test_wait_counts_a_pair_once_when_its_event_follows_the_status_poll():
    """A pair that failed is counted by the status poll; its job_pair_done event, arriving
    after, counted it again: the bar of one pair read '2 pair, 2 failed'."""
    from pairs_cl.daemon.client import Client
    from pairs_cl.daemon.protocol import Message

    c = Client.__new__(Client)  # no daemon: the two sources of counts scripted
    delivered = {}
    polls = []

    class Sub:
        def close(self):
            pass

    def subscribe(callback, **kw):
        delivered["cb"] = callback
        return Sub()

    def status(job_id):
        polls.append(job_id)
        if len(polls) == 2:  # the first poll saw the failure; its event comes now
            delivered["cb"](Message({"msg_type": "job_pair_done"}, {},
                                    {"job_id": "j", "pair": 0, "ename": "InputError",
                                     "evalue": "bad"}))
        state = "done" if len(polls) == 3 else "running"
        return {"job": {"state": state, "pairs_done": 0, "pairs_failed": 1,
                        "pairs_total": 1}}

    c.subscribe, c.status = subscribe, status
    seen = []
    c.wait("j", poll=0.01, timeout=5, progress=lambda *a: seen.append(a))
    assert seen and all(done + failed <= total for done, failed, total in seen), seen
    assert seen[-1] == (0, 1, 1)


def test_a_bad_calibration_is_named_as_given_not_by_the_daemons_fd(server, data_dir,
                                                                   capsys):
    """The daemon reads a calibration through /proc/self/fd/N (opened where it was
    checked); its refusal named that instead of the user's file."""
    bad = data_dir / "cam.bmp"
    bad.write_bytes(b"BM\xe6\x00\xff" * 20)
    code, out, err = run(["submit", str(data_dir / "a0.tif"), str(data_dir / "b0.tif"),
                          "--daemon", str(server.connection_file), "--calibration", str(bad),
                          "--dt", "1e-3"], capsys)
    assert code == 2 and "is not a CalVi camera file" in err and str(bad) in err, err
    assert "/proc/self/fd" not in err


def test_piv_daemon_records_provenance_and_leaves_nothing_on_a_failed_plot(
        server, data_dir, capsys, monkeypatch):
    """``piv A B -o r.nc --daemon``: the frames' names and hashes and CF's Conventions, as
    without --daemon (they were missing); a plot that fails takes the new result with it
    (the .nc was left behind an error exit)."""
    import pairs_cl.plot
    from pairs_cl.cli import main as pairs_cl_main

    def piv(argv):
        return run(argv, capsys, pairs_cl_main)

    a, b, out = str(data_dir / "a0.tif"), str(data_dir / "b0.tif"), data_dir / "r.nc"
    code, _, err = piv(["piv", a, b, "-o", str(out), "--daemon", str(server.connection_file),
                        "--preset", "preview", "-q"])
    assert code == 0, err
    with xr.open_dataset(out) as ds:
        assert ds.attrs["frame_a"] == a and ds.attrs["hash_b"].startswith("sha256:")
        assert ds.attrs["Conventions"] == "CF-1.10" and "pairs_cl_version" in ds.attrs
    out.unlink()

    def full(*args, **kw):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(pairs_cl.plot, "plot_result", full)
    code, _, err = piv(["piv", a, b, "-o", str(out), "--daemon", str(server.connection_file),
                        "--preset", "preview", "--plot", str(data_dir / "r.png"), "-q"])
    assert code == 2 and "No space left on device" in err
    assert not out.exists() and not (data_dir / "r.png").exists()



def test_submit_takes_a_sequence_as_piv_does(server, data_dir, capsys):
    """Two patterns (or a folder, a list file) and --first/--count/--step, as pairs-cl
    piv takes them: patterns were taken for file names ("no image file")."""
    import tifffile

    d = data_dir
    code, out, err = run(["submit", f"{d}/a*.tif", f"{d}/b*.tif", "--count", "1", "--first",
                          "1", "--daemon", str(server.connection_file)], capsys)
    assert code == 0, err
    assert server.state.jobs.get(out.strip()).pairs == [[str(d / "a1.tif"),
                                                         str(d / "b1.tif")]]
    tifffile.imwrite(d / "double.tif", np.zeros((2, 64, 64), np.uint16))
    code, out, err = run(["submit", str(d / "double.tif"), "--daemon",
                          str(server.connection_file)], capsys)
    assert code == 2 and "page of a multi-page TIFF" in err and err.count("\n") == 1


def test_submit_of_a_selection_labels_each_result_with_its_frames_and_sequence_index(
        server, data_dir, capsys):
    """``submit --first/--count/--step`` sent the paths alone: the results, named by their
    position in the job, said neither which frames nor which pair of the sequence they
    were (pairs-cl piv records both)."""
    d = data_dir
    code, out, err = run(["submit", f"{d}/a*.tif", f"{d}/b*.tif", "--first", "1", "--daemon",
                          str(server.connection_file), "--out", str(d / "sel"), "--wait",
                          "--timeout", "20", "--preset", "preview"], capsys)
    assert code == 0, err
    job = server.state.jobs.get(out.strip())
    assert job.indices == [1]
    with xr.open_dataset(d / "sel" / "pair_00000.nc") as ds:
        assert ds.attrs["pair"] == 1
        assert ds.attrs["frame_a"] == str((d / "a1.tif").resolve())
        assert ds.attrs["frame_b"] == str((d / "b1.tif").resolve())
    # a job of arrays names no frame files; a bad pair_indices is refused at submit
    from pairs_cl.daemon.client import Client
    from pairs_cl.daemon.errors import RemoteError

    with Client(server.connection_file, timeout=10) as c:
        with pytest.raises(RemoteError, match="pair_indices must be a list of 1 integers"):
            c.submit([(d / "a0.tif", d / "b0.tif")], pair_indices=[-1])
        frame = np.zeros((64, 64), np.uint16)
        frame[::7, ::5] = 900
        jid = c.submit(frames=[(frame, frame)], config=preset("preview"))
        c.wait(jid, timeout=20)
        res = c.result(jid, 0)
    assert "frame_a" not in res.attrs and "pair" not in res.attrs
