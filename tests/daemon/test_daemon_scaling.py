"""Physical units in the daemon's batch jobs (protocol 1.3, submit_request's ``scaling``):
from ``pairs-cl submit`` options, a configuration file's ``[scaling]`` table, the client
API; checked at submit, kept in the job's state, applied to every result."""

from __future__ import annotations

import json

import numpy as np
import pytest
import xarray as xr
from _daemon_helpers import run_cli as run

from pairs_cl.daemon import RemoteError
from pairs_cl.daemon.cli import piv_via_daemon
from pairs_cl.daemon.jobs import JobQueue
from pairs_cl.presets import preset


def test_submit_with_a_scale_gives_results_in_m_per_s(server, data_dir, capsys):
    code, out, err = run(["submit", str(data_dir / "a0.tif"), str(data_dir / "b0.tif"),
                          "--daemon", str(server.connection_file), "--out",
                          str(data_dir / "out"), "--wait", "--timeout", "20",
                          "--preset", "preview", "--scale", "20,10", "--dt", "0.001",
                          "--origin", "8,8"], capsys)
    assert code == 0, err
    job = server.state.jobs.get(out.strip())
    assert job.summary()["scaling"] == {"kind": "scaling", "px_per_mm": [20.0, 10.0],
                                        "dt": 0.001, "origin": [8.0, 8.0], "y_axis": "up"}
    with xr.open_dataset(data_dir / "out" / "pair_00000.nc") as ds:
        # the fake engine's u is the frames' mean difference; U = u / 20 px/mm / 1 ms (m/s)
        np.testing.assert_allclose(ds.U.values, ds.u.values / 20, rtol=1e-6)
        np.testing.assert_allclose(ds.x_mm.values, (ds.x.values - 8) / 20)
        np.testing.assert_allclose(ds.y_mm.values, -(ds.y.values - 8) / 10)
        assert ds.attrs["dt_s"] == 0.001 and "u" in ds  # the pixel results stay


def test_a_calibration_in_the_configuration_file(server, data_dir, tmp_path, capsys):
    from pairs_cl import calvi

    cam = calvi.PinholeModel([[1000.0, 0, 64], [0, 1000.0, 64], [0, 0, 1]],
                             tvec=[0, 0, 500.0])  # 0.5 mm/px
    calvi.save(cam, data_dir / "cam.json")
    cfg = tmp_path / "exp.toml"
    cfg.write_text(f'preset = "preview"\n[scaling]\ncalibration = "{data_dir / "cam.json"}"\n'
                   'dt = 0.002\n')
    code, out, err = run(["submit", str(data_dir / "a0.tif"), str(data_dir / "b0.tif"),
                          "--daemon", str(server.connection_file), "--config", str(cfg),
                          "--wait", "--timeout", "20"], capsys)
    assert code == 0, err
    job = server.state.jobs.get(out.strip())
    assert job.summary()["scaling"] == {"kind": "calvi-plane", "dt": 0.002, "z": 0.0}
    with xr.open_dataset(job.result_path(0)) as ds:
        np.testing.assert_allclose(ds.X_mm.values[0], (ds.x.values - 64) * 0.5, atol=1e-9)
        # a uniform u px on a fronto-parallel camera: U = u * 0.5 mm/px / 2 ms
        np.testing.assert_allclose(ds.U.values, ds.u.values * 0.25, rtol=1e-5)


@pytest.mark.parametrize("scaling,ename,match", [
    ({"px_per_mm": 20}, "ContentError", "scaling.dt is required"),
    ({"px_per_mm": 20, "dt": 1, "y": 3}, "ContentError", "scaling has no key(s) y"),
    ({"px_per_mm": [20, -1], "dt": 1}, "ContentError", "scaling.px_per_mm[1] must be"),
    ({"calibration": "/etc/hostname", "dt": 1}, "PathError", "outside the directories"),
    ("20 px/mm", "ContentError", "scaling must be a map"),
])
def test_a_bad_scaling_is_refused_at_submit(client, data_dir, scaling, ename, match):
    with pytest.raises(RemoteError) as info:
        client.submit([[data_dir / "a0.tif", data_dir / "b0.tif"]], scaling=scaling)
    assert info.value.ename == ename and match in str(info.value)


def test_a_file_that_is_not_a_calibration_is_refused(client, data_dir):
    (data_dir / "notes.json").write_text("not json")
    with pytest.raises(RemoteError, match="scaling.calibration .*not valid JSON"):
        client.submit([[data_dir / "a0.tif", data_dir / "b0.tif"]],
                      scaling={"calibration": str(data_dir / "notes.json"), "dt": 1})


def test_bad_scaling_options_are_one_line(server, data_dir, capsys):
    code, _, err = run(["submit", str(data_dir / "a0.tif"), str(data_dir / "b0.tif"),
                        "--daemon", str(server.connection_file), "--scale", "20"], capsys)
    assert code == 2 and err.count("\n") == 1 and "--scale needs --dt" in err


def test_the_scaling_survives_a_restart(tmp_path, pair):
    from pairs_cl.units import Scaling, from_json

    jobs = JobQueue(tmp_path)
    s = Scaling((20.0, 20.0), 1e-3)
    job = jobs.add(config=preset("fast"), frames=[pair], scaling=s.to_json())
    again = JobQueue(tmp_path).get(job.job_id)
    assert from_json(again.scaling) == s


def test_piv_via_daemon_with_a_scale(server, pair):
    ds = piv_via_daemon(server.connection_file, pair[0], pair[1], preset("preview"),
                        scaling={"px_per_mm": 20, "dt": 0.001})
    np.testing.assert_allclose(ds.U.values, ds.u.values / 20, rtol=1e-6)
    assert json.loads(ds.attrs["scaling"])["px_per_mm"] == [20.0, 20.0]


def test_a_stereo_job_takes_no_scaling(client, data_dir):
    with pytest.raises(RemoteError, match="in mm already"):
        client.submit([[data_dir / "a0.tif", data_dir / "b0.tif"] * 2],
                      stereo={"calibration": str(data_dir / "a0.tif")},
                      scaling={"px_per_mm": 20, "dt": 1})


def test_the_client_sends_a_scaling_object(client, data_dir, server):
    from pairs_cl.units import Scaling

    job = client.submit([[data_dir / "a0.tif", data_dir / "b0.tif"]],
                        scaling=Scaling((5.0, 4.0), 2e-3, origin=(1.0, 2.0), y_axis="down"))
    from pairs_cl.units import from_json

    assert from_json(server.state.jobs.get(job).scaling) == Scaling(
        (5.0, 4.0), 2e-3, origin=(1.0, 2.0), y_axis="down")


def test_a_binary_stereo_calibration_is_a_content_error(client, data_dir):
    # control for the path above: a binary file as a stereo calibration was an internal
    # error (UnicodeDecodeError out of the JSON reader)
    with pytest.raises(RemoteError) as info:
        client.submit([[data_dir / "a0.tif", data_dir / "b0.tif"] * 2],
                      stereo={"calibration": str(data_dir / "a0.tif")})
    assert info.value.ename == "ContentError"
