"""Calibration tasks and the MTF through a real daemon on loopback: rendered dot targets of
a known pinhole camera detected and fitted by the daemon (the fitted model against the
truth), the model file saved by the daemon, the fit of points sent back, cancel, the path
rules, a file that is not an image, bad options, and the MTF of a configuration (and of
one the configuration refuses)."""

from __future__ import annotations

import json
import threading
import time

import numpy as np
import pytest

from pairs_cl.daemon import Client, RemoteError
from pairs_cl.daemon.calvi_tasks import unpack_calibrations, unpack_detection

PITCH = 10.0
OPTIONS = {"pitch": PITCH, "model": "pinhole"}


def _pinhole(f=800.0):
    """A camera 30 degrees off the target's normal, 400 mm away, some barrel distortion."""
    from pairs_cl.calvi import PinholeModel
    from pairs_cl.calvi._render import look_at

    a = np.deg2rad(30.0)
    rvec, tvec = look_at([400.0 * np.sin(a), 0.0, 400.0 * np.cos(a)], [0.0, 0.0, 0.0],
                         up=(0.0, 1.0, 0.0))
    return PinholeModel([[f, 0, 162.3], [0, f, 118.3], [0, 0, 1]],
                        [-0.05, 0.0, 0, 0, 0], rvec, tvec, (320, 240))


@pytest.fixture(scope="module")
def camera():
    return _pinhole()


@pytest.fixture(scope="module")
def target_images(camera):
    from pairs_cl.calvi._render import render_dot_target

    return [(z, render_dot_target(camera, shape=(240, 320), pitch=PITCH, dot_diameter=3.0,
                                  i_range=range(-6, 7), j_range=range(-5, 6), z=z,
                                  blur_sigma=0.7, noise_sigma=0.005, supersample=6).image)
            for z in (0.0, -10.0)]


@pytest.fixture
def targets(data_dir, target_images):
    """Two planes of a 13 x 11 dot target, z 0 and -10 mm, as TIFFs in the allowed dir."""
    import tifffile

    out = []
    for k, (z, img) in enumerate(target_images):
        p = data_dir / f"target_{k}.tif"
        tifffile.imwrite(p, img)
        out.append({"path": str(p), "z": z})
    return out


def _worst_px(model, truth) -> float:
    """The largest reprojection difference (px) over points spread on and off the planes."""
    g = np.mgrid[-50:51:25, -40:41:20, -10:1:5].reshape(3, -1).T.astype(float)
    return float(np.max(np.abs(model.project(g) - truth.project(g))))


def test_calibrate_rendered_targets_against_the_truth(client, targets, camera, data_dir):
    events = []
    sub = client.subscribe(events.append, topics=("task_",))
    out = data_dir / "models" / "cam.json"  # the daemon makes the folder
    tid = client.calibrate(targets, options=OPTIONS, save=out)
    task, res, bufs = client.task_wait(tid, timeout=120)
    sub.close()
    assert task["state"] == "done", task
    dets = [unpack_detection(d, bufs) for d in res["detections"]]
    assert all(len(d) > 100 for d in dets)  # 13 x 11, a few may be lost at the border
    assert all(d.image_shape == (240, 320) for d in dets)
    cal = unpack_calibrations(res["calibration"], bufs)[0]
    assert cal.rms < 0.1  # measured 0.0145 px: 0.5 % noise
    assert sorted(len(v) for v in cal.views) == sorted(len(d) for d in dets)
    assert cal.view_rms.shape == (2,) and np.all(cal.view_rms < 0.1)  # RMS per plane
    # views in increasing z, each naming its image: z -10 is images[1]
    fit = res["calibration"]["fits"][0]
    assert [(v["z"], v["item"]) for v in fit["views"]] == [(-10.0, 1), (0.0, 0)]
    assert len(cal.residuals[0]) == len(dets[1]) and len(cal.residuals[1]) == len(dets[0])
    # the fitted model reprojects as the camera that rendered the targets
    worst = _worst_px(cal.model, camera)
    assert worst < 0.1, worst  # measured 0.004 px
    # control: the same check fails for a camera 1 % off in focal length
    assert _worst_px(cal.model, _pinhole(808.0)) > 0.1
    # the file the daemon wrote is the JSON of the reply, pairs-cl calibrate's format
    from pairs_cl import calvi

    assert res["saved"] == str(out) and out.read_text() == res["calibration"]["json"]
    assert json.loads(out.read_text())["schema"] == "pairs_cl.calvi.cameras"
    assert _worst_px(calvi.load(out), camera) < 0.1
    assert [p.name for p in out.parent.iterdir()] == ["cam.json"]  # no leftovers
    # progress on iopub: each image detected, then the fit, then the end
    kinds = [(m.msg_type, m.content.get("step"), m.content.get("done")) for m in events
             if m.content.get("task_id") == tid]
    assert ("task_progress", "detect", 1) in kinds and ("task_progress", "detect", 2) in kinds
    assert ("task_progress", "fit", 0) in kinds and kinds[-1][0] == "task_done", kinds


def test_detect_only_then_fit_the_points_sent_back(client, targets, camera):
    tid = client.calibrate([{**t, "camera": 0} for t in targets], options=OPTIONS, fit=False)
    task, res, bufs = client.task_wait(tid, timeout=120)
    assert task["state"] == "done" and "calibration" not in res
    dets = [unpack_detection(d, bufs) for d in res["detections"]]
    # one point left out of the first plane, as the CalVi tab sends what is kept
    views = [{"camera": 0, "z": t["z"], "name": f"plane {k}", "image_shape": [240, 320],
              "image_xy": d.image_xy[1:] if k == 0 else d.image_xy,
              "world_xyz": d.world_xyz[1:] if k == 0 else d.world_xyz}
             for k, (t, d) in enumerate(zip(targets, dets, strict=True))]
    task, res, bufs = client.task_wait(client.calibrate(views=views, options=OPTIONS),
                                       timeout=120)
    assert task["state"] == "done", task
    cal = unpack_calibrations(res["calibration"], bufs)[0]
    # poses in increasing z: plane 1 (z -10) first
    by_name = {v.name: len(v) for v in cal.views}
    assert by_name == {"plane 0": len(dets[0]) - 1, "plane 1": len(dets[1])}
    assert cal.rms < 0.1 and _worst_px(cal.model, camera) < 0.1
    # the per-point residuals are detected minus reprojected points
    r = cal.views[1].image_xy - cal.model.project(cal.world_xyz[1])
    np.testing.assert_allclose(cal.residuals[1], r, atol=1e-9)


def test_cancel_a_long_detection_while_the_daemon_answers(server, targets):
    many = [targets[k % 2] for k in range(40)]
    tasks = server.state.tasks
    with Client(server.connection_file, timeout=5.0) as c:
        events = []
        sub = c.subscribe(events.append, topics=("task_",))
        tid = c.calibrate(many, options=OPTIONS, fit=False)
        # the heartbeat and the shell answer while the task detects
        beats = []
        for _ in range(5):
            t0 = time.perf_counter()
            hb = c.heartbeat()
            c.info()
            beats.append(time.perf_counter() - t0)
        assert hb["tasks_running"] == 1 and hb["state"] == "idle"  # busy: a job runs
        # the daemon's limit: two tasks at a time, a third is refused
        other = c.calibrate(many, options=OPTIONS, fit=False)
        with pytest.raises(RemoteError) as e:
            c.calibrate(many, options=OPTIONS, fit=False)
        assert e.value.ename == "LimitError" and "2 tasks are running" in e.value.evalue
        assert c.task_cancel(other) == "cancelled"
        deadline = time.monotonic() + 60
        while c.task_result(tid)[0]["done"] < 1 and time.monotonic() < deadline:
            time.sleep(0.05)
        assert c.task_cancel(tid) == "cancelled"
        task, res, _ = c.task_result(tid)
        assert task["state"] == "cancelled" and res is None
        assert task["done"] < len(many)  # control: it had not finished by itself
        # its thread stops at the next image (one image takes a fraction of a second)
        t0 = time.monotonic()
        while tasks.threads_alive() and time.monotonic() - t0 < 10:
            time.sleep(0.02)
        assert tasks.threads_alive() == 0, "a cancelled task's thread is still working"
        assert sum(m.msg_type == "task_cancelled" for m in events) == 2
        assert not any(m.msg_type == "task_done" for m in events)
        sub.close()
        with pytest.raises(RemoteError) as e:
            c.task_cancel("nope")
        assert e.value.ename == "NotFound"
        # the daemon calibrates again after a cancel
        task, _, _ = c.task_wait(c.calibrate(targets, options=OPTIONS), timeout=120)
        assert task["state"] == "done"
        with pytest.raises(RemoteError) as e:
            c.task_cancel(task["task_id"])
        assert e.value.ename == "JobStateError"
    assert max(beats) < 2.0, beats


def test_bad_paths_are_path_errors_and_the_daemon_goes_on(client, targets, tmp_path, data_dir):
    outside = tmp_path / "outside.tif"
    outside.write_bytes(b"x")
    (data_dir / "link.tif").symlink_to(outside)
    cases = [(str(outside), "outside the directories"), ("target_0.tif", "must be absolute"),
             (str(data_dir / "missing.tif"), "does not exist"),
             (str(data_dir / "link.tif"), "outside the directories"), (3, "non-empty string")]
    for path, words in cases:
        with pytest.raises(RemoteError) as e:
            client.request("calibrate", {"images": [{"path": path}], "options": OPTIONS})
        assert e.value.ename in ("PathError", "ContentError") and words in e.value.evalue, \
            (path, e.value)
    with pytest.raises(RemoteError) as e:
        client.calibrate(targets, options=OPTIONS, save=tmp_path / "cam.json")
    assert e.value.ename == "PathError" and "outside" in e.value.evalue
    with pytest.raises(RemoteError) as e:
        client.calibrate(targets, options=OPTIONS, save=data_dir / "target_0.tif" / "c.json")
    assert e.value.ename == "PathError" and "not a directory" in e.value.evalue
    (data_dir / "a_folder").mkdir()
    with pytest.raises(RemoteError) as e:
        client.calibrate(targets, options=OPTIONS, save=data_dir / "a_folder")
    assert e.value.ename == "PathError" and "not a regular file" in e.value.evalue
    # control: the same request with good paths is accepted
    assert client.calibrate(targets, options=OPTIONS, fit=False)
    assert client.heartbeat()["state"] in ("idle", "busy")


def test_a_file_that_is_not_an_image(client, targets, data_dir):
    bad = data_dir / "notes.tif"
    bad.write_text("these are my notes, not a TIFF\n")
    task, res, _ = client.task_wait(client.calibrate([targets[0], {"path": str(bad), "z": 5.0}],
                                                     options=OPTIONS), timeout=60)
    assert task["state"] == "failed" and res is None
    assert task["error"]["ename"] == "ContentError", task
    assert "images[1]" in task["error"]["evalue"] and "notes.tif" in task["error"]["evalue"]
    assert "Traceback" not in task["error"]["evalue"]
    # control: with the second image a real target, the same request is done
    task, _, _ = client.task_wait(client.calibrate(targets, options=OPTIONS), timeout=120)
    assert task["state"] == "done"


def test_bad_options_and_fields(client, targets):
    for content, words in [
            ({"images": targets, "options": {**OPTIONS, "model": "magic"}},
             "calibration model must be one of"),
            ({"images": targets, "options": {**OPTIONS, "pitch": -1}},
             "target pitch must be a positive number"),
            ({"images": targets, "options": {"colour": "red"}}, "no option(s) colour"),
            ({"images": targets, "views": []}, "exactly one of"),
            ({"images": [{**targets[0], "z": "deep"}]}, "images[0].z must be a finite"),
            ({"images": targets, "fit": False, "save": "/x.json"}, "save needs the fit")]:
        with pytest.raises(RemoteError) as e:
            client.request("calibrate", content)
        assert e.value.ename == "ContentError" and words in e.value.evalue, (content, e.value)
    # control: the options completed and accepted
    assert client.calibrate(targets, options={**OPTIONS, "model": "polynomial"}, fit=False)


def test_mtf_of_a_configuration(server):
    from pairs_cl.config import PIVConfig
    from pairs_cl.mtf import method_mtf
    from pairs_cl.presets import preset

    with Client(server.connection_file, timeout=5.0) as c, \
            Client(server.connection_file, timeout=5.0) as other:
        got = {}

        def mtf():
            got.update(c.mtf("fast", shape=[512, 384]))
            got["t_end"] = time.perf_counter()  # when the MTF's reply came

        t = threading.Thread(target=mtf)
        t0 = time.perf_counter()
        t.start()
        time.sleep(0.05)
        other.info()  # the shell answers while the MTF is computed
        info_end = time.perf_counter()
        t.join(60)
        info_s, mtf_s = info_end - t0, got["t_end"] - t0
    assert got, "no MTF reply"
    lam = np.asarray(got["wavelengths"])
    assert len(lam) == 30 and lam[0] == pytest.approx(4) and lam[-1] == pytest.approx(256)
    cfg = preset("fast")
    want = method_mtf(cfg, lam, iterations=10).iterations[cfg.final_iterations]
    first = np.asarray(got["curves"][0]["mtf"])
    np.testing.assert_allclose(first, want, atol=1e-9)
    assert first[-1] > 0.9 and first[0] < first[-1]  # long waves pass, short ones less
    assert got["plan"].startswith("512x384 px on ")
    assert info_s < mtf_s or mtf_s < 0.3, (info_s, mtf_s)
    # a configuration the configuration type refuses: ContentError with its own message
    bad = PIVConfig().to_dict()
    bad["passes"][-1]["window"] = 7
    with pytest.raises(Exception) as own:
        PIVConfig.from_dict(bad)
    with Client(server.connection_file, timeout=5.0) as c:
        with pytest.raises(RemoteError) as e:
            c.mtf(bad)
        assert e.value.ename == "ContentError" and e.value.evalue == str(own.value)
        with pytest.raises(RemoteError) as e:
            c.mtf({**PIVConfig().to_dict(), "final_iterations": 1000})
        assert e.value.ename == "LimitError"
        # control: the same map with a good window is answered
        bad["passes"][-1]["window"] = 32
        assert len(c.mtf(bad)["curves"]) >= 1


def test_a_folder_swapped_for_a_symlink_after_the_check(client, targets, data_dir):
    """The task opens each image through no symlink: a folder replaced by a link after
    the request was checked fails the task with PathError, nothing read through it."""
    import shutil

    sub = data_dir / "sub"
    sub.mkdir()
    for t in targets:
        shutil.copy(t["path"], sub)
    late = [{"path": str(sub / "target_0.tif"), "z": 0.0}]
    # 4 images first (a second of detection), then the one in the folder swapped meanwhile
    tid = client.calibrate([targets[k % 2] for k in range(4)] + late, options=OPTIONS,
                           fit=False)
    (data_dir / "sub").rename(data_dir / "sub_real")
    (data_dir / "sub").symlink_to(data_dir / "sub_real")
    task, res, _ = client.task_wait(tid, timeout=120)
    assert task["state"] == "failed", task
    assert task["error"]["ename"] == "PathError" and "symlink" in task["error"]["evalue"]
    # control: the same image by its real path is read
    task, _, _ = client.task_wait(client.calibrate(
        [{"path": str(data_dir / "sub_real" / "target_0.tif"), "z": 0.0}], options=OPTIONS,
        fit=False), timeout=60)
    assert task["state"] == "done", task
