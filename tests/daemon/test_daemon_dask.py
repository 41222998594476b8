"""Batch jobs the daemon sends to a Dask cluster (submit_request's ``dask``): a LocalCluster
of 2 worker processes on loopback, the fake engine on the workers, bounded in time."""

from __future__ import annotations

import os

import numpy as np
import pytest
import xarray as xr
from _daemon_helpers import start_server, wait_until, write_stereo_recording

pytest.importorskip("distributed")

from pairs_cl.daemon import (  # noqa: E402
    Client,
    RemoteError,
    dask_jobs,  # noqa: E402
)

TIMEOUT = 60  # s for a job of a few pairs (measured 2-5 s on 2 busy cores)


@pytest.fixture(scope="module")
def cluster():
    from distributed import LocalCluster

    c = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                     dashboard_address="127.0.0.1:0", silence_logs=50)
    yield c
    c.close()


def _pairs(data_dir, n):
    return [[data_dir / f"a{i % 2}.tif", data_dir / f"b{i % 2}.tif"] for i in range(n)]


@pytest.mark.slow

def _wait_no_task_left(cluster, job: str) -> None:
    """Wait (20 s at most) until the cluster's scheduler holds no task of ``job``."""
    from distributed import Client as DaskClient

    with DaskClient(cluster.scheduler_address, timeout=10) as dc:
        wait_until(lambda: not any(
            str(k).startswith(f"pairs-cl-{job}")
            for k in dc.run_on_scheduler(lambda dask_scheduler: list(dask_scheduler.tasks))),
            timeout=20)

def test_a_job_on_the_cluster_writes_what_the_daemon_would(tmp_path, data_dir, cluster, pair):
    srv = start_server(tmp_path)
    events = []
    try:
        with Client(srv.connection_file, timeout=10.0) as c:
            sub = c.subscribe(lambda m: events.append((m.msg_type, dict(m.content))),
                              topics=("job_",))
            job = c.submit(_pairs(data_dir, 6), config="preview",
                           dask=cluster.scheduler_address,
                           scaling={"px_per_mm": 20, "dt": 1e-3})
            summary = c.wait(job, timeout=TIMEOUT)
            sub.close()
            local = c.submit(_pairs(data_dir, 1), config="preview")  # the daemon's engine
            c.wait(local, timeout=TIMEOUT)
            ref = c.result(local, 0)
    finally:
        srv.stop()
    assert summary["state"] == "done" and summary["pairs_done"] == 6, summary
    assert summary["dask"] == cluster.scheduler_address
    pids = set()
    for i in range(6):
        with xr.open_dataset(srv.state_dir / "jobs" / job / "results" /
                             f"pair_{i:05d}.nc") as ds:
            # the fake engine's u is the frames' mean difference: as computed in-process
            np.testing.assert_array_equal(ds.u.values, ref.u.values)
            np.testing.assert_allclose(ds.U.values, ds.u.values / 20, rtol=1e-6)  # scaled
            pids.add(int(ds.attrs["worker_pid"]))
    assert len(pids) == 2 and os.getpid() not in pids  # both workers, not the daemon
    mine = [(t, e) for t, e in events if e.get("job_id") == job]
    done = [e["pair"] for t, e in mine if t == "job_pair_done"]
    assert sorted(done) == list(range(6))
    ends = [e for t, e in mine if t == "job_progress" and e["passes_done"] == e["passes_total"]]
    assert sorted(e["pair"] for e in ends) == list(range(6))
    assert [t for t, _ in mine][:2] == ["job_queued", "job_started"]
    assert mine[-1][0] == "job_done"


@pytest.mark.slow
def test_a_cancelled_cluster_job_stops_and_keeps_what_it_wrote(tmp_path, data_dir, cluster):
    srv = start_server(tmp_path, delay=0.3)  # 2 passes: 0.6 s a pair on a worker
    try:
        with Client(srv.connection_file, timeout=10.0) as c:
            job = c.submit(_pairs(data_dir, 20), config="preview",
                           dask=cluster.scheduler_address)
            wait_until(lambda: c.status(job)["job"]["pairs_done"] >= 1, timeout=TIMEOUT)
            c.cancel(job)
            summary = c.wait(job, timeout=TIMEOUT)
            # the cluster is told: nothing of the job is left running there
            _wait_no_task_left(cluster, job)
    finally:
        srv.stop()
    assert summary["state"] == "cancelled" and 1 <= summary["pairs_done"] < 20
    out = srv.state_dir / "jobs" / job / "results"
    written = sorted(p.name for p in out.iterdir())
    assert len(written) == summary["pairs_done"]
    for name in written:  # complete files only
        with xr.open_dataset(out / name) as ds:
            assert ds.u.shape[0] > 0


class SlowEngine:
    """The real engine, 0.4 s slower a call (a stereo pair: two calls)."""

    def __init__(self, config, backend):
        from pairs_cl.engine import Engine

        self._engine = Engine(config, backend=backend)

    def __getattr__(self, name):
        return getattr(self._engine, name)

    def process(self, a, b, **kw):
        import time

        time.sleep(0.4)
        return self._engine.process(a, b, **kw)


class SlowFactory:
    def __call__(self, config, backend):
        return SlowEngine(config, backend)


def test_a_cancelled_stereo_job_on_the_cluster_stops(tmp_path, cluster, stereo_recording):
    import sys

    import cloudpickle
    from _daemon_helpers import KEY

    from pairs_cl.daemon import Server
    from pairs_cl.daemon.engines import engine_factory

    cloudpickle.register_pickle_by_value(sys.modules[__name__])  # workers lack tests/
    d, pairs, cal = stereo_recording
    factory = engine_factory("opencl")
    factory.dask_factory = SlowFactory()
    srv = Server(tmp_path / "state", connection_file=tmp_path / "state.json", key=KEY,
                 allowed_dirs=[d.parent], engine_factory=factory).start()
    try:
        with Client(srv.connection_file, timeout=60.0) as c:
            job = c.submit((pairs * 7)[:20], config="preview",
                           stereo={"calibration": str(cal), "disparity": False},
                           dask=cluster.scheduler_address)
            wait_until(lambda: c.status(job)["job"]["pairs_done"] >= 1, timeout=TIMEOUT)
            c.cancel(job)
            summary = c.wait(job, timeout=TIMEOUT)
            _wait_no_task_left(cluster, job)
    finally:
        srv.stop()
    assert summary["state"] == "cancelled" and 1 <= summary["pairs_done"] < 20, summary
    out = srv.state_dir / "jobs" / job / "results"
    written = sorted(p.name for p in out.iterdir())
    assert len(written) == summary["pairs_done"]
    for name in written:  # complete 3C files only
        with xr.open_dataset(out / name) as ds:
            assert ds.w.shape[0] > 0


def test_an_unreachable_scheduler_fails_the_job_in_one_line(tmp_path, data_dir, monkeypatch):
    monkeypatch.setattr(dask_jobs, "CONNECT_TIMEOUT", 1.0)
    srv = start_server(tmp_path)
    try:
        with Client(srv.connection_file, timeout=10.0) as c:
            job = c.submit(_pairs(data_dir, 1), dask="tcp://127.0.0.1:9")  # discard port
            summary = c.wait(job, timeout=30)
    finally:
        srv.stop()
    assert summary["state"] == "failed"
    assert summary["error"]["ename"] == "ClusterError"
    assert "cannot reach the Dask scheduler 'tcp://127.0.0.1:9'" in summary["error"]["evalue"]


@pytest.mark.parametrize("spec", ["local:2", "127.0.0.1:8786", "tcp://host", 8786,
                                  "tcp://a b:1"])
def test_a_bad_address_is_refused_at_submit(client, data_dir, spec):
    with pytest.raises(RemoteError) as info:
        client.submit(_pairs(data_dir, 1), dask=spec)
    assert info.value.ename == "ContentError" and "scheduler's address" in str(info.value)


@pytest.fixture(scope="module")
def stereo_recording(tmp_path_factory):
    """Three stereo pairs of 256 px cameras at +-30 degrees, the sheet 0.3 mm off the
    target plane, as TIFFs with the cameras' calibration file."""
    d = tmp_path_factory.mktemp("stereo") / "data"
    d.mkdir()
    pairs, cal = write_stereo_recording(d, 256, (0.15, -0.1, 0.12), 3)
    return d, pairs, cal


def test_a_stereo_job_on_the_cluster_writes_what_the_daemon_would(tmp_path, cluster,
                                                                   stereo_recording):
    """The disparity correction in the daemon, the quadruplets on the workers: the 3C
    files equal those of the same job on the daemon's own engine."""
    from _daemon_helpers import KEY

    from pairs_cl.daemon import Server
    from pairs_cl.daemon.engines import engine_factory

    d, pairs, cal = stereo_recording
    srv = Server(tmp_path / "state", connection_file=tmp_path / "state.json", key=KEY,
                 allowed_dirs=[d.parent], engine_factory=engine_factory("opencl")).start()
    events = []
    try:
        with Client(srv.connection_file, timeout=60.0) as c:
            sub = c.subscribe(lambda m: events.append((m.msg_type, dict(m.content))),
                              topics=("job_",))
            spec = {"calibration": str(cal), "dt": 1e-3}
            job = c.submit(pairs, config="preview", stereo=spec, dask=cluster.scheduler_address)
            summary = c.wait(job, timeout=TIMEOUT)
            sub.close()
            local = c.submit(pairs, config="preview", stereo=spec)
            ref_summary = c.wait(local, timeout=TIMEOUT)
            got = [c.result(job, i) for i in range(3)]
            ref = [c.result(local, i) for i in range(3)]
        from distributed import Client as DaskClient

        with DaskClient(cluster.scheduler_address, timeout=10) as dc:  # the setup left
            plugins = dc.run_on_scheduler(lambda dask_scheduler: list(
                dask_scheduler.worker_plugins))
    finally:
        srv.stop()
    assert summary["state"] == "done" and summary["pairs_done"] == 3, summary
    assert ref_summary["state"] == "done", ref_summary
    assert summary["kind"] == "stereo" and summary["dask"] == cluster.scheduler_address
    assert summary["disparity"] == ref_summary["disparity"]
    assert not any("-stereo-" in p for p in plugins) and plugins, plugins
    assert "sheet plane" in summary["disparity"]
    for ds, r in zip(got, ref, strict=True):
        assert ds.attrs["sheet_frame"] == r.attrs["sheet_frame"]
        assert ds.attrs["disparity"] == r.attrs["disparity"]
        assert ds.attrs["sources"] == r.attrs["sources"]
        for var in ("u", "v", "w", "W", "residual"):
            np.testing.assert_allclose(ds[var].values, r[var].values, rtol=1e-5, atol=1e-6,
                                       equal_nan=True, err_msg=var)
        # control: the plane matters - the uncorrected target plane is far off
        assert abs(float(np.nanmean(ds.w.values)) - 0.12) < 0.03
    mine = [(t, e) for t, e in events if e.get("job_id") == job]
    assert sorted(e["pair"] for t, e in mine if t == "job_pair_done") == [0, 1, 2]
    ends = [e for t, e in mine if t == "job_progress" and e["passes_done"] == e["passes_total"]]
    assert sorted(e["pair"] for e in ends) == [0, 1, 2]
    assert mine[-1][0] == "job_done"
