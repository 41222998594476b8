"""Stereo jobs of the daemon: four images per pair and a calibration file in, one 3C
netCDF per pair out, the measurement plane found once by the disparity correction and
kept in the job's state."""

from __future__ import annotations

import re
import threading

import numpy as np
import pytest
from _daemon_helpers import KEY, start_server, write_stereo_recording

from pairs_cl import calvi
from pairs_cl.daemon import Client, Server
from pairs_cl.daemon.engines import EngineCache, engine_factory, read_result
from pairs_cl.daemon.errors import RemoteError
from pairs_cl.daemon.jobs import JobQueue, run_job
from pairs_cl.presets import preset
from pairs_cl.stereo.synthetic import LaserSheet, Uniform3C, make_recording, make_rig

TRUTH = (0.15, -0.1, 0.12)   # mm


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    """Two stereo pairs of 384 px cameras at +-30 degrees, the sheet 0.3 mm off the target
    plane, written as TIFFs with the cameras' calibration file."""
    d = tmp_path_factory.mktemp("stereo") / "data"
    d.mkdir()
    pairs, cal = write_stereo_recording(d, 384, TRUTH, 2)
    return d, pairs, cal


def _rms(ds, k, truth):
    inner = ds[k].isel(x=slice(3, -3), y=slice(3, -3)).values
    return float(np.sqrt(np.nanmean((inner - truth) ** 2)))


@pytest.mark.slow
def test_a_stereo_job_through_a_real_daemon(tmp_path, recording):
    d, pairs, cal = recording
    srv = Server(tmp_path / "state", connection_file=tmp_path / "state.json", key=KEY,
                 allowed_dirs=[d.parent], engine_factory=engine_factory("opencl")).start()
    try:
        with Client(srv.connection_file, timeout=60.0) as c:
            job = c.submit(pairs, config="fast", stereo={"calibration": str(cal)},
                           output_dir=d.parent / "out")
            summary = c.wait(job, timeout=600)
            assert summary["state"] == "done" and summary["pairs_done"] == 2, summary
            assert summary["kind"] == "stereo" and "sheet plane" in summary["disparity"]
            ds = c.result(job, 1)
    finally:
        srv.stop()
    for k, t in zip("uvw", TRUTH, strict=True):
        assert _rms(ds, k, t) < (0.006 if k != "w" else 0.012), (k, _rms(ds, k, t))
    assert ds.w.attrs["units"] == "mm" and "disparity" in ds.attrs
    # the plane is kept with the job: a restarted queue reads it back
    again = JobQueue(tmp_path / "state", resume=False)
    kept = again.get(job).stereo
    a = kept["sheet"]["origin"][2]
    assert abs(a - 0.3) < 0.03 and abs(kept["thickness_mm"] - 1.0) < 0.2


def test_a_job_with_a_kept_plane_does_not_correct_again(tmp_path, recording, monkeypatch):
    import pairs_cl.stereo as stereo

    d, pairs, cal = recording
    monkeypatch.setattr(stereo, "correct_disparity",
                        lambda *a, **k: pytest.fail("the kept plane was not used"))
    jobs = JobQueue(tmp_path, allowed_dirs=[d])
    sheet = {"rotation": np.eye(3).tolist(), "origin": [0.0, 0.0, 0.3]}
    job = jobs.add(config=preset("fast"), pairs=pairs[:1],
                   stereo={"calibration": [str(cal)], "disparity": True, "tolerance": 0.1,
                           "disparity_pairs": 20, "sheet": sheet, "dt": 0.002})
    taken = jobs.take(0.1)
    run_job(taken, jobs, EngineCache(engine_factory("opencl")), lambda *a, **k: None,
            threading.Event())
    assert job.state == "done", job.failures
    ds = read_result(job.result_path(0))
    assert _rms(ds, "w", TRUTH[2]) < 0.012
    # stereo.dt: the velocities (m/s) beside the displacements (mm)
    for k in "uvw":
        np.testing.assert_allclose(ds[k.upper()].values, ds[k].values * 0.5, rtol=1e-6)
        assert ds[k.upper()].attrs["units"] == "m s-1"
    assert ds.attrs["time_between_frames_s"] == 0.002


@pytest.fixture(scope="module")
def bowed(tmp_path_factory):
    """One stereo pair of 320 px cameras at +-30 degrees, the sheet 0.2 mm off and bowed by
    0.0015 (X^2 + Y^2) mm (about 0.6 mm at the corners), with the calibration file."""
    import tifffile

    d = tmp_path_factory.mktemp("bowed")
    rig = make_rig(30.0, image_shape=(320, 320))
    rec = make_recording(rig, Uniform3C(*TRUTH), LaserSheet(1.0, offset=0.2, bow=0.0015),
                         seed=6)[0]
    names = []
    for c in (0, 1):
        for f, frame in zip("ab", rec.frames[c], strict=True):
            tifffile.imwrite(d / f"cam{c + 1}{f}.tif", frame)
            names.append(str(d / f"cam{c + 1}{f}.tif"))
    calvi.save(list(rig.cameras), d / "cams.json")
    return d, [names], d / "cams.json"


def test_the_surface_option_is_fitted_kept_and_reused(tmp_path, bowed, monkeypatch):
    """``stereo.surface``: the job's disparity correction fits the smooth surface of a bowed
    sheet, the job keeps its coefficients beside the plane, and a resumed job dewarps on
    them (no second correction). Controls: a spec without the key is the plane-only job
    of protocol 1.2 (default false), and the plane-only job finds no surface."""
    import json

    import pairs_cl.stereo as stereo
    from pairs_cl.daemon.stereo_jobs import check_stereo_spec

    d, pairs, cal = bowed
    plain = check_stereo_spec({"calibration": str(cal)}, lambda p, what: p)
    assert plain["surface"] is False                  # backward compatible default
    spec = check_stereo_spec({"calibration": str(cal), "surface": True}, lambda p, what: p)
    real, seen = stereo.correct_disparity, []

    def spy(*a, **k):
        seen.append(k.get("surface"))
        return real(*a, **k)

    monkeypatch.setattr(stereo, "correct_disparity", spy)
    cache = EngineCache(engine_factory("opencl"))
    results = {}
    for name, s in (("plane", plain), ("surface", spec)):
        jobs = JobQueue(tmp_path / name, allowed_dirs=[d])
        job = jobs.add(config=preset("fast"), pairs=pairs, stereo=s)
        run_job(jobs.take(0.1), jobs, cache, lambda *a, **k: None, threading.Event())
        assert job.state == "done", job.failures
        results[name] = job, read_result(job.result_path(0))
    assert seen == [False, True]
    assert results["plane"][0].stereo["sheet_surface"] is None
    assert "U" not in results["plane"][1] and "dt" not in plain   # no dt: mm only
    assert results["plane"][1].attrs["sheet_surface"] == "none"
    job, first = results["surface"]
    kept = job.stereo["sheet_surface"]
    assert kept is not None and len(kept) == 6
    # the bow in the sheet frame: z ~ 0.0015 (x^2 + y^2)
    assert 0.001 < kept[3] < 0.002 and 0.001 < kept[5] < 0.002, kept
    assert json.loads(first.attrs["sheet_surface"])["coefficients"] == pytest.approx(kept)
    # resumed: the kept plane and surface, no correction
    monkeypatch.setattr(stereo, "correct_disparity",
                        lambda *a, **k: pytest.fail("the kept surface was not used"))
    jobs = JobQueue(tmp_path / "resumed", allowed_dirs=[d])
    again = jobs.add(config=preset("fast"), pairs=pairs, stereo=dict(job.stereo))
    run_job(jobs.take(0.1), jobs, cache, lambda *a, **k: None, threading.Event())
    assert again.state == "done", again.failures
    ds = read_result(again.result_path(0))
    assert json.loads(ds.attrs["sheet_surface"])["coefficients"] == pytest.approx(kept)
    np.testing.assert_allclose(ds.w.values, first.w.values, atol=1e-6)


def test_stereo_submissions_are_checked(tmp_path, recording):
    d, pairs, cal = recording
    srv = start_server(tmp_path, allowed=[d])
    bad_cal = d / "not_a_calibration.json"
    bad_cal.write_text("{}")
    cases = [
        (dict(pairs=[p[:2] for p in pairs], stereo={"calibration": str(cal)}),
         "ContentError", "a1, b1, a2, b2"),
        (dict(pairs=pairs, stereo={"calibration": str(bad_cal)}), "ContentError",
         "not a CalVi camera file"),
        (dict(pairs=pairs, stereo={"calibration": str(tmp_path / "x.json")}), "PathError",
         "outside"),
        (dict(pairs=pairs, stereo={"calibration": str(cal), "tolerance": -1}), "ContentError",
         "tolerance"),
        (dict(pairs=pairs, stereo={"calibration": str(cal), "thickness": 1}), "ContentError",
         "unknown key"),
        (dict(pairs=pairs, stereo={"calibration": str(cal), "surface": "yes"}), "ContentError",
         "stereo.surface must be true or false"),
        (dict(pairs=pairs, stereo={"calibration": str(cal), "dt": 0}), "ContentError",
         "stereo.dt must be a positive number of seconds"),
        (dict(pairs=pairs, stereo={"calibration": str(cal), "dt": "1ms"}), "ContentError",
         "stereo.dt must be a positive number of seconds"),
        (dict(frames=[(np.zeros((16, 16), np.uint8),) * 2], stereo={"calibration": str(cal)}),
         "ContentError", "not arrays"),
    ]
    try:
        with Client(srv.connection_file, timeout=20.0) as c:
            for kwargs, ename, text in cases:
                with pytest.raises(RemoteError) as err:
                    c.submit(**kwargs)
                assert err.value.ename == ename and text in str(err.value), (kwargs, err.value)
            assert c.status()["jobs"] == []
    finally:
        srv.stop()


def test_the_stereo_options_of_1_6_are_checked(tmp_path, recording):
    """``w_filter``, ``warping``, ``spacing``, ``region``: checked at submit, absent ones left
    to the processor (no ``w_filter`` key: as the configuration's final filter)."""
    from pairs_cl.daemon.stereo_jobs import check_stereo_spec

    d, pairs, cal = recording
    ok = check_stereo_spec({"calibration": str(cal), "w_filter": False, "warping": True,
                            "spacing": 0.1, "region": [-5, 5.5, -4, 4]}, lambda p, what: p)
    assert ok["w_filter"] is False and ok["warping"] is True
    assert ok["spacing"] == 0.1 and ok["region"] == [-5.0, 5.5, -4.0, 4.0]
    plain = check_stereo_spec({"calibration": str(cal)}, lambda p, what: p)
    assert "w_filter" not in plain and plain["warping"] is False and "region" not in plain
    for bad, text in [({"w_filter": 1}, "stereo.w_filter must be true or false"),
                      ({"warping": "no"}, "stereo.warping must be true or false"),
                      ({"spacing": 0}, "stereo.spacing must be a positive number of mm"),
                      ({"spacing": float("nan")}, "stereo.spacing must be a positive"),
                      ({"region": [0, 1, 2]}, "stereo.region must be [xmin, xmax"),
                      ({"region": [1, 0, 0, 1]}, "xmin < xmax"),
                      ({"region": [0, 1, 0, float("inf")]}, "stereo.region must be")]:
        from pairs_cl.daemon.errors import ContentError

        with pytest.raises(ContentError, match=re.escape(text)):
            check_stereo_spec({"calibration": str(cal), **bad}, lambda p, what: p)


def test_a_job_s_grid_and_w_filter_follow_its_spec(tmp_path, recording, monkeypatch):
    """``spacing`` and ``region`` make the common grid (the result's x, y), ``w_filter``
    and ``warping`` reach the stereo processor. Control: the job without them has the
    cameras' own grid, larger than the region."""
    import pairs_cl.stereo.process as process

    d, pairs, cal = recording
    seen = []
    real = process.StereoProcessor.__init__

    def spy(self, *a, **k):
        seen.append({key: k.get(key) for key in ("w_filter", "warping")})
        real(self, *a, **k)

    monkeypatch.setattr(process.StereoProcessor, "__init__", spy)
    sheet = {"rotation": np.eye(3).tolist(), "origin": [0.0, 0.0, 0.3]}
    base = {"calibration": [str(cal)], "disparity": True, "tolerance": 0.1,
            "disparity_pairs": 20, "sheet": sheet}
    cache = EngineCache(engine_factory("opencl"))
    out = {}
    for name, extra in (("plain", {}),
                        ("options", {"spacing": 0.1, "region": [-12.0, 12.0, -9.0, 9.0],
                                     "w_filter": True, "warping": True})):
        jobs = JobQueue(tmp_path / name, allowed_dirs=[d])
        job = jobs.add(config=preset("fast"), pairs=pairs[:1], stereo={**base, **extra})
        run_job(jobs.take(0.1), jobs, cache, lambda *a, **k: None, threading.Event())
        assert job.state == "done", job.failures
        out[name] = read_result(job.result_path(0))
    assert seen == [{"w_filter": None, "warping": False}, {"w_filter": True, "warping": True}]
    ds = out["options"]
    assert float(ds.x.min()) >= -12.0 - 1e-9 and float(ds.x.max()) <= 12.0 + 1e-9
    assert float(ds.y.min()) >= -9.0 - 1e-9 and float(ds.y.max()) <= 9.0 + 1e-9
    assert float(ds.x[1] - ds.x[0]) == pytest.approx(0.1 * 16, rel=1e-6)  # fast: 16 px steps
    plain = out["plain"]
    assert float(plain.x.max() - plain.x.min()) > 30.0    # the control: the whole view
    assert _rms(ds, "w", TRUTH[2]) < 0.012


def test_a_stereo_job_for_a_cluster_ships_its_options(tmp_path, recording):
    """The Dask side of a stereo job (daemon/dask_jobs.py) hands the spec's ``w_filter`` and
    ``warping`` to the workers' processors (``StereoWork``), as the daemon's own run does."""
    from pairs_cl.config import PIVConfig
    from pairs_cl.daemon.dask_jobs import _PairsStereo

    d, pairs, cal = recording
    sheet = {"rotation": np.eye(3).tolist(), "origin": [0.0, 0.0, 0.3]}
    jobs = JobQueue(tmp_path, allowed_dirs=[d])
    cache = EngineCache(engine_factory("numpy"))
    for extra, want in (({}, (None, False)), ({"w_filter": False, "warping": True},
                                              (False, True))):
        job = jobs.add(config=preset("fast"), pairs=pairs[:1],
                       stereo={"calibration": [str(cal)], "disparity": True,
                               "tolerance": 0.1, "disparity_pairs": 20, "sheet": sheet,
                               **extra})
        work = _PairsStereo(job, jobs, cache, PIVConfig.from_dict(job.config))
        assert (work.stereo.w_filter, work.stereo.warping) == want
