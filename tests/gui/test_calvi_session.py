"""The CalVi presenter without a display: two Scheimpflug cameras' rendered target plates,
the clicked origin and axes, points left out by a click, the fit, the residuals, the model
file, and the calibration process stored in a project (paths relative) and run again."""

from __future__ import annotations

import numpy as np
import pytest
from _calvi_helpers import PITCH, rig, write_targets

from pairs_cl.errors import ConfigError
from pairs_cl.gui_tk.calvi_session import CalViSession, run_calibration


@pytest.fixture(scope="module")
def targets(tmp_path_factory):
    r = rig()
    return r, write_targets(tmp_path_factory.mktemp("calvi") / "targets", r)


def _session(items, model="soloff"):
    s = CalViSession(pitch=PITCH, model=model)
    for path, cam, z, (o, x, y) in items:
        k = s.images.index(s.add(path, z, cam))
        s.set_click(k, "origin", o)
        s.set_click(k, "x_axis", x)
        s.set_click(k, "y_axis", y)
    return s


def test_two_cameras_clicked_axes_fit_and_reproject_the_truth(targets, tmp_path):
    the_rig, items = targets
    s = _session(items)
    assert s.detect_all() == []
    assert all(len(i.detection) == 81 for i in s.images)  # 9 x 9 dots, all complete
    # the clicked origin is the dot (0, 0) at z: world (0, 0, z) at the clicked pixel
    for item, (_, _cam, z, (o, _x, _y)) in zip(s.images, items, strict=True):
        k = s.nearest(s.images.index(item), o)
        assert item.detection.world_xyz[k] == pytest.approx([0.0, 0.0, z])
    s.calibrate()
    assert [c for c in s.fit_cameras] == [0, 1]
    assert max(c.rms for c in s.calibrations) < 0.06  # measured 0.026, 0.027 px
    # each camera's model maps the world like the true camera (rendered truth)
    w = np.array([[x, y, z] for x in (-15, 0, 15) for y in (-15, 0, 15) for z in (-1, 0, 1)],
                 float)
    for cam, cal in zip(the_rig.cameras, s.calibrations, strict=True):
        assert np.max(np.abs(cal.model.project(w) - cam.project(w))) < 0.1
    report = s.report()
    assert "camera 2: Soloff" in report and "largest residuals" in report
    out = s.save(tmp_path / "cams.json")
    from pairs_cl import calvi

    assert len(calvi.load(out)) == 2


def test_an_origin_clicked_elsewhere_moves_the_indices(targets):
    """Control: the click is used (the dot right of the origin becomes the origin)."""
    _, items = targets
    path, cam, z, (o, x, _y) = items[0]
    s = CalViSession(pitch=PITCH)
    s.add(path, z, cam)
    s.set_click(0, "origin", x)
    s.detect_all()
    k = s.nearest(0, o)
    assert s.images[0].detection.world_xyz[k] == pytest.approx([-PITCH, 0.0, z])


def test_a_point_left_out_by_a_click_is_not_fitted_and_comes_back(targets):
    _, items = targets
    s = _session(items[:3], model="pinhole")
    s.detect_all()
    s.calibrate()
    assert len(s.calibration.views[1]) == 81
    xy = s.images[1].detection.image_xy[40]
    text = s.toggle_point(1, xy + 2.0)
    assert "left out" in text and "residual" in text and s.stale
    assert "no detected point" in s.toggle_point(1, (-50.0, -50.0))
    s.calibrate()
    assert len(s.calibration.views[1]) == 80 and not s.stale
    assert s.point_residual(1, 40) is None and s.point_residual(1, 41) is not None
    assert "taken back" in s.toggle_point(1, xy)
    s.calibrate()
    assert len(s.calibration.views[1]) == 81


def test_bad_options_and_inputs_are_refused_in_one_line(targets):
    _, items = targets
    s = CalViSession()
    with pytest.raises(ConfigError, match="pitch must be a positive number"):
        s.set_options(pitch="-1")
    with pytest.raises(ConfigError, match="needs its depth"):
        s.set_options(alternate="staggered")
    with pytest.raises(ConfigError, match="model must be one of"):
        s.set_options(model="magic")
    with pytest.raises(ConfigError, match="z of a target plane"):
        s.add(items[0][0], "deep")
    with pytest.raises(ConfigError, match="no detected target"):
        s.calibrate()
    s.set_options(pitch=PITCH)
    for path, cam, z, (o, _x, _y) in items[:1] * 2:  # the same plane twice
        k = s.images.index(s.add(path, z, cam))
        s.set_click(k, "origin", o)
    s.detect_all()
    with pytest.raises(ConfigError, match="two images at z"):
        s.calibrate()
    s.set_options(alternate="staggered", depth=3)  # accepted with a depth


def test_the_process_file_keeps_everything_and_reruns(targets, tmp_path):
    import shutil

    from pairs_cl import calvi
    from pairs_cl.gui_tk.project import Project

    the_rig, items = targets
    folder = tmp_path / "proj"
    (folder / "targets").mkdir(parents=True)
    moved = [(shutil.copy(p, folder / "targets" / p.name), c, z, k) for p, c, z, k in items]
    s = _session(moved)
    s.set_options(outlier_threshold="0.5")
    s.detect_all()
    s.toggle_point(0, s.images[0].detection.image_xy[3])
    proj = Project.new("cal")
    proc = proj.add_process("calibration")
    proc.options = s.to_options()
    proj.save(folder / "cal.pairs.json")
    text = (folder / "cal.pairs.json").read_text()
    assert '"path": "targets/cam1_z-1.tif"' in text and str(folder) not in text
    shutil.move(folder, tmp_path / "elsewhere")
    again = Project.load(tmp_path / "elsewhere" / "cal.pairs.json").process(proc.name)
    s2 = CalViSession()
    s2.load_options(again.options)
    assert s2.options == s.options and len(s2.images) == 6
    assert s2.images[0].excluded == s.images[0].excluded and len(s.images[0].excluded) == 1
    assert s2.images[0].origin == pytest.approx(s.images[0].origin)
    out = tmp_path / "elsewhere" / "cams.json"
    summary = run_calibration(again.options, str(out))
    assert "camera 2 Soloff: RMS" in summary
    models = calvi.load(out)
    w = np.array([[5.0, -10.0, 0.5]])
    for cam, m in zip(the_rig.cameras, models, strict=True):
        assert np.max(np.abs(m.project(w) - cam.project(w))) < 0.1


def test_a_staggered_plate_with_a_square_mark_and_estimated_poses(tmp_path):
    """No clicks: a two-level staggered plate (back dots 2 mm behind the squares' centres)
    whose origin is a dot-sized square; Soloff with known poses, then pinhole with the
    poses estimated (plane constants shared by the cameras); both reproject the truth."""
    import tifffile

    from pairs_cl.calvi._render import render_plate

    the_rig = rig()
    s = CalViSession(pitch=8.0, model="soloff", alternate="staggered", depth="2",
                     fiducial="square")
    for c, cam in enumerate(the_rig.cameras):
        for k, z in enumerate((-1.0, 0.0, 1.0)):
            p = render_plate(cam, shape=the_rig.image_shape, pitch=8.0, dot_diameter=2.0,
                             i_range=range(-2, 3), j_range=range(-2, 3), z=z,
                             layout="staggered", depth=2.0, marks={(0, 0): "square"},
                             blur_sigma=0.8, noise_sigma=0.01, supersample=3, seed=10 * c + k)
            path = tmp_path / f"c{c}_{k}.tif"
            tifffile.imwrite(path, p.image)
            s.add(path, z, c)
    assert s.detect_all() == []
    # 24 front dots (the square is not a point) and 16 back dots, the back 2 mm behind
    assert [len(i.detection) for i in s.images] == [40] * 6
    assert set(np.round(s.images[1].detection.world_xyz[:, 2], 6)) == {0.0, -2.0}
    w = np.array([[x, y, z] for x in (-12, 0, 12) for y in (-12, 0, 12) for z in (-1, 1)],
                 float)
    for model, poses in (("soloff", "known"), ("pinhole", "estimate")):
        s.set_options(model=model, poses=poses)
        s.calibrate()
        assert max(c.rms for c in s.calibrations) < 0.06, (model, s.summary())
        for cam, cal in zip(the_rig.cameras, s.calibrations, strict=True):
            assert np.max(np.abs(cal.model.project(w) - cam.project(w))) < 0.15, model
        assert all(len(s.residuals(k)[1]) == 40 for k in range(6))


@pytest.mark.slow
def test_pinhole_cylinder_from_the_wall_s_start_values():
    """The wall's start values typed as text; without them one readable line."""
    from pairs_cl.calvi import PinholeModel
    from pairs_cl.calvi._render import grid_points, look_at
    from pairs_cl.calvi.refraction import Cylinder, CylinderModel
    from pairs_cl.gui_tk.calvi_session import check_options, fit_cameras

    a = np.deg2rad(25.0)
    rvec, tvec = look_at([500.0 * np.sin(a), 0.0, 500.0 * np.cos(a)], [0.0, 0.0, 0.0])
    pin = PinholeModel([[2400.0, 0, 400], [0, 2400.0, 300], [0, 0, 1]], np.zeros(5), rvec,
                       tvec, (800, 600))
    # a wide tank (the DLT start of a narrow pipe needs the set-up's camera: calvi's tests)
    true = CylinderModel(pin, Cylinder([0.3, 0.0, -0.5], [0.01, 1.0, 0.005], 150.0, 156.0))
    views = []
    for z in (-6.0, 0.0, 6.0):
        _, w = grid_points(range(-3, 4), range(-4, 5), 6.0, z)
        views.append((true.project(w), w))
    opts = check_options({"model": "pinhole-cylinder", "cylinder": {
        "axis_point": ["0", "0", "0"], "axis_direction": "0 1 0".split(),
        "inner_radius": "145", "outer_radius": "151", "n_wall": "1.49", "n_fluid": "1.333"}})
    (cal,) = fit_cameras([views], [(800, 600)], opts)
    assert cal.rms < 1e-3 and abs(cal.model.cylinder.inner_radius - 150.0) < 0.5
    with pytest.raises(ConfigError, match="needs the start values of the wall"):
        fit_cameras([views], [(800, 600)], check_options({"model": "pinhole-cylinder"}))
    for cyl, text in (({"axis_point": [0, 0]}, "missing axis_direction"),
                      ({"axis_point": "x", "axis_direction": [0, 1, 0], "inner_radius": 2,
                        "outer_radius": 3}, "axis point must be three numbers"),
                      ({"axis_point": [0, 0, 0], "axis_direction": [0, 1, 0],
                        "inner_radius": 3, "outer_radius": 2}, "cylinder:")):
        with pytest.raises(ConfigError, match=text):
            check_options({"cylinder": cyl})


def test_the_presenter_through_the_daemon_as_here(targets, tmp_path):
    """What the CalVi tab does: the detection and the fit as daemon tasks (a loopback
    daemon allowed the targets' folder), the results taken by the presenter; the same
    detections, the same fit as the steps run here, and the point left out not fitted."""
    from _gui_helpers import start_server

    from pairs_cl.daemon import Client
    from pairs_cl.gui_tk.calvi_session import calibrate_on_daemon

    the_rig, items = targets
    srv = start_server(tmp_path, allowed=[items[0][0].parent])
    try:
        with Client(srv.connection_file, timeout=10.0) as c:
            s = _session(items)
            seen = []
            dets, cals, _ = calibrate_on_daemon(c, s.detect_request(), progress=seen.append)
            assert cals is None and s.apply_detections(dets) == []
            assert [t["done"] for t in seen if t["step"] == "detect"][-1] == len(items)
            s.toggle_point(4, s.images[4].detection.image_xy[10])  # leave one out
            _, cals, _ = calibrate_on_daemon(c, s.fit_request())
            s.apply_fit(cals)
            # a cancelled task raises and is cancelled on the daemon
            from pairs_cl.errors import CancelledError

            with pytest.raises(CancelledError):
                calibrate_on_daemon(c, s.detect_request(), cancelled=lambda: True)
            assert srv.state.tasks.summaries()[-1]["state"] == "cancelled"
            # a path the daemon may not read: one line, its path rule
            bad = _session(items[:1])
            bad.images[0].path = tmp_path / "elsewhere.tif"
            with pytest.raises(ConfigError, match="outside the directories"):
                calibrate_on_daemon(c, bad.detect_request())
    finally:
        srv.stop()
    here = _session(items)
    assert here.detect_all() == []
    for a, b in zip(s.images, here.images, strict=True):
        np.testing.assert_allclose(a.detection.image_xy, b.detection.image_xy, atol=1e-12)
        np.testing.assert_array_equal(a.detection.grid_ij, b.detection.grid_ij)
    here.toggle_point(4, here.images[4].detection.image_xy[10])
    here.calibrate()
    assert [c.rms for c in s.calibrations] == pytest.approx([c.rms for c in here.calibrations],
                                                           abs=1e-9)
    assert len(s.residuals(4)[0]) == 80 and s.point_residual(4, 10) is None
    assert s.point_residual(4, 11) is not None
    w = np.array([[x, y, z] for x in (-15, 0, 15) for y in (-15, 0, 15) for z in (-1, 0, 1)],
                 float)
    for cam, cal in zip(the_rig.cameras, s.calibrations, strict=True):
        assert np.max(np.abs(cal.model.project(w) - cam.project(w))) < 0.1
    assert "camera 2: Soloff" in s.report()


def test_a_calibration_process_from_the_queue_is_cancelled_on_the_daemon(targets, tmp_path):
    """The run queue's Cancel of a calibration process cancels its daemon task: the job
    says cancelled, the daemon's task is cancelled and its thread ends; the model file is
    not written."""
    import time

    from _gui_helpers import start_server

    from pairs_cl.daemon import Client
    from pairs_cl.gui_tk.calvi_session import calibration_file
    from pairs_cl.gui_tk.project import Project
    from pairs_cl.gui_tk.runqueue import RunQueue

    _, items = targets
    s = _session([items[k % 6] for k in range(40)])  # 40 images: long enough to cancel
    proj = Project.new("calib")
    proc = proj.add_process("calibration")
    proc.options = s.to_options()
    proc.output.folder = str(items[0][0].parent / "out")
    srv = start_server(tmp_path, allowed=[items[0][0].parent])
    try:
        with Client(srv.connection_file, timeout=10.0) as c:
            rq = RunQueue(c)
            try:
                job = rq.submit(proj, proc)
                deadline = time.monotonic() + 60
                while job.pairs_done < 1 and time.monotonic() < deadline:
                    rq.poll()
                    time.sleep(0.05)
                assert job.state == "running" and 1 <= job.pairs_done < 40, job
                rq.cancel(job)
                assert rq.wait_idle(30)
            finally:
                rq.close()
        assert job.state == "cancelled", (job.state, job.error)
        assert [t["state"] for t in srv.state.tasks.summaries()] == ["cancelled"]
        t0 = time.monotonic()
        while srv.state.tasks.threads_alive() and time.monotonic() - t0 < 10:
            time.sleep(0.05)
        assert srv.state.tasks.threads_alive() == 0
        assert not calibration_file(proc).exists()
    finally:
        srv.stop()


def test_the_window_s_import_leaves_calvi_for_the_tab():
    """Importing the window (and the CalVi presenter) loads neither pairs_cl.calvi nor
    scipy.optimize: the CalVi tab is built when first shown and the daemon does the work
    (a control: the presenter's options load it)."""
    import subprocess
    import sys

    code = ("import sys\n"
            "import pairs_cl.gui_tk.app, pairs_cl.gui_tk.calvi_session as cs\n"
            "heavy = ('pairs_cl.calvi', 'scipy.optimize', 'pairs_cl.calvi.detect')\n"
            "print('AT_IMPORT', [m for m in heavy if m in sys.modules])\n"
            "cs.CalViSession()\n"
            "print('AFTER', [m for m in heavy if m in sys.modules])\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stderr
    assert "AT_IMPORT []" in r.stdout, r.stdout
    assert "AFTER ['pairs_cl.calvi'" in r.stdout, r.stdout


@pytest.mark.parametrize("cancel_answers", [True, False])
def test_a_task_whose_result_times_out_is_cancelled_not_left_running(cancel_answers):
    """task_result times out (a loaded daemon): the task is cancelled on the daemon and
    leaves the window's own tasks; when the cancel does not answer either, it stays there
    so that closing the window tries again."""
    from pairs_cl.daemon.errors import DaemonTimeoutError
    from pairs_cl.gui_tk.calvi_session import calibrate_on_daemon
    from pairs_cl.gui_tk.owntasks import OwnTasks

    calls = []

    class Slow:
        def calibrate(self, *a, **k):
            return "t1"

        def task_result(self, task_id, *, timeout=None):
            raise DaemonTimeoutError("no reply to task_result_request")

        def task_cancel(self, task_id, *, timeout=None):
            calls.append(task_id)
            if not cancel_answers:
                raise DaemonTimeoutError("no reply to task_cancel_request")
            return "cancelled"

    own = OwnTasks()
    with pytest.raises(DaemonTimeoutError):
        calibrate_on_daemon(Slow(), {"images": []}, own=own)
    assert calls == ["t1"]
    assert own.ids() == ([] if cancel_answers else ["t1"])
