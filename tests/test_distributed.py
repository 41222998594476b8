"""A sequence on a Dask LocalCluster (2 worker processes on loopback, bounded in time):
the same store as in-process, and a killed worker loses nothing."""

import os
import sys

import cloudpickle
import numpy as np
import pytest
import tifffile
import xarray as xr

pytest.importorskip("distributed")

import pairs_cl  # noqa: E402
from pairs_cl.batch import process_sequence  # noqa: E402
from pairs_cl.distributed import process_sequence_distributed  # noqa: E402
from pairs_cl.sequence import from_patterns  # noqa: E402
from pairs_cl.store import open_store  # noqa: E402

cloudpickle.register_pickle_by_value(sys.modules[__name__])  # workers cannot import tests/

TIMEOUT = 120  # s: the whole run on 2 workers takes ~10 s on 2 busy cores


class MeanEngine:
    """u = mean of frame A (identifies the pair); kills its worker once if told to."""

    def __init__(self, config, backend, kill_marker=None):
        self.kill_marker = kill_marker

    def process(self, a, b, **kw):
        if self.kill_marker and os.path.exists(self.kill_marker):
            os.unlink(self.kill_marker)
            os._exit(1)  # the worker process dies mid-pair
        u = np.full((3, 4), float(np.mean(a)), np.float32)
        return xr.Dataset({"u": (("y", "x"), u), "v": (("y", "x"), -u),
                           "flags": (("y", "x"), np.zeros((3, 4), np.uint8))},
                          coords={"x": np.arange(4) * 16.0, "y": np.arange(3) * 16.0},
                          attrs={"seconds": 0.0})


class Factory:
    def __init__(self, kill_marker=None):
        self.kill_marker = kill_marker

    def __call__(self, config, backend):
        return MeanEngine(config, backend, self.kill_marker)


@pytest.fixture(scope="module")
def client():
    from distributed import Client, LocalCluster

    cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                           host="127.0.0.1", dashboard_address="127.0.0.1:0", silence_logs=50)
    c = Client(cluster, timeout=TIMEOUT)
    yield c
    c.close()
    cluster.close()


def _run(tmp_path, n):
    for k in range(2 * n):
        tifffile.imwrite(tmp_path / f"f{k:03d}.tif", np.full((16, 16), k, np.uint16))
    return from_patterns(f"{tmp_path}/f*.tif").check()


@pytest.mark.slow
def test_workers_write_the_same_store_as_in_process(tmp_path, client):
    seq = _run(tmp_path, 6)
    cfg = pairs_cl.preset("preview")
    seen = []
    rep = process_sequence_distributed(seq, tmp_path / "d.zarr", config=cfg, client=client,
                                       engine_factory=Factory(), timeout=TIMEOUT,
                                       progress=lambda d, t: seen.append(d))
    assert rep.written == 6 and seen[-1] == 6
    process_sequence(seq, tmp_path / "l.zarr", config=cfg, engine=MeanEngine(cfg, "x"))
    d, ref = open_store(tmp_path / "d.zarr"), open_store(tmp_path / "l.zarr")
    np.testing.assert_array_equal(d.u.values, ref.u.values)
    assert list(d.pair.values) == list(range(6))
    assert list(d.frame_a.values) == list(ref.frame_a.values)
    # both workers took part
    assert len({w for w in client.run(lambda: os.getpid()).values()}) == 2


@pytest.mark.slow
def test_a_killed_worker_loses_nothing(tmp_path, client):
    seq = _run(tmp_path, 8)
    marker = tmp_path / "kill-once"
    marker.write_text("")
    rep = process_sequence_distributed(seq, tmp_path / "k.zarr", config=pairs_cl.preset("preview"),
                                       client=client, engine_factory=Factory(str(marker)),
                                       timeout=TIMEOUT)
    assert not marker.exists()  # a worker died
    assert rep.written == 8
    ds = open_store(tmp_path / "k.zarr", done_only=False)
    assert ds.done.values.tolist() == [1] * 8 and list(ds.pair.values) == list(range(8))
    # every pair in its slot, once: u is the mean of its own frame A (frames 0, 2, 4...)
    np.testing.assert_array_equal(ds.u.values[:, 0, 0], np.arange(0, 16, 2))


def _stereo_recording(n_pairs=4, side=192):
    from pairs_cl.stereo.synthetic import LaserSheet, Uniform3C, make_recording, make_rig

    rig = make_rig(30.0, image_shape=(side, side))
    recs = make_recording(rig, Uniform3C(0.15, -0.1, 0.12), LaserSheet(1.0, offset=0.3),
                          seed=4, n_pairs=n_pairs)
    return rig, [tuple(f for cam in r.frames for f in cam) for r in recs]  # (a1, b1, a2, b2)


@pytest.mark.slow
def test_stereo_pairs_on_the_cluster_equal_the_in_process_ones(client):
    """A setup shipped once per worker (the plugin), each quadruplet a task: the 3C results
    equal those of the in-process stereo processor; control: a second setup (another plane)
    gets its own plugin and its own, different, results."""
    from pairs_cl.distributed import StereoWork, process_frames, register_engine
    from pairs_cl.stereo.geometry import SheetFrame
    from pairs_cl.stereo.process import StereoProcessor, StereoSetup

    rig, quads = _stereo_recording()
    cfg = pairs_cl.preset("preview")
    flat = StereoSetup.from_models(list(rig.cameras), [quads[0][0].shape] * 2)
    raised = flat.moved_to(SheetFrame.from_plane(0.3, 0.0, 0.0))  # the sheet's plane
    names = [register_engine(client, cfg, stereo=StereoWork(s, dt=1e-3))
             for s in (raised, flat)]
    assert names[0] != names[1] and all("stereo" in n for n in names)
    futures = {(k, i): client.submit(process_frames, q, names[k], pure=False)
               for k in (0, 1) for i, q in enumerate(quads)}
    got = {key: f.result(timeout=TIMEOUT) for key, f in futures.items()}
    pids = set(client.run(lambda: os.getpid()).values())  # the cluster's 2 workers
    for k, setup in enumerate((raised, flat)):
        proc = StereoProcessor(setup, cfg, dt=1e-3)
        for i, (a1, b1, a2, b2) in enumerate(quads):
            ref = proc.process([(a1, b1), (a2, b2)])
            ds = got[k, i]
            assert ds.attrs["sheet_frame"] == ref.attrs["sheet_frame"]
            for var in ("u", "v", "w", "W", "residual"):
                np.testing.assert_allclose(ds[var].values, ref[var].values, rtol=1e-5,
                                           atol=1e-6, equal_nan=True, err_msg=var)
            np.testing.assert_array_equal(ds.flags.values, ref.flags.values)
    # control: the planes give results that differ far beyond the tolerance above
    worst = max(float(np.nanmax(np.abs(got[0, 0][v].values - got[1, 0][v].values)))
                for v in ("u", "v", "w"))
    assert worst > 1e-3, worst
    assert len(pids) == 2


@pytest.mark.slow
def test_pairs_cl_stereo_dask_writes_what_it_writes_in_process(tmp_path, client):
    """``pairs-cl stereo --dask``: the disparity correction here, the pairs on the
    workers, the same file as without ``--dask``; an unreachable scheduler: one line."""
    from pairs_cl import calvi
    from pairs_cl.cli import main

    rig, quads = _stereo_recording(n_pairs=3, side=256)
    cam = [[], []]
    for k, q in enumerate(quads):
        for j, frame in enumerate(q):
            p = tmp_path / f"c{j // 2 + 1}_{k}{'ab'[j % 2]}.tif"
            tifffile.imwrite(p, frame)
            cam[j // 2].append(str(p))
    cal = tmp_path / "cams.json"
    calvi.save(list(rig.cameras), cal)
    base = ["stereo", str(cal), "--cam1", *cam[0], "--cam2", *cam[1], "--preset", "preview",
            "--dt", "1e-3", "-q", "-o"]
    addr = client.scheduler.address
    assert main([*base, str(tmp_path / "d.nc"), "--dask", addr]) == 0
    assert main([*base, str(tmp_path / "l.nc")]) == 0
    with xr.open_dataset(tmp_path / "d.nc") as d, xr.open_dataset(tmp_path / "l.nc") as ref:
        assert d.sizes["t"] == 3 and d.attrs["disparity"] == ref.attrs["disparity"]
        for var in ("u", "v", "w", "W", "residual"):
            np.testing.assert_allclose(d[var].values, ref[var].values, rtol=1e-5, atol=1e-6,
                                       equal_nan=True, err_msg=var)
        # control: the pairs are not all alike, so an order mixed up would show
        assert np.nanmax(np.abs(ref.u.values[0] - ref.u.values[1])) > 1e-4
    for bad in ("tcp://127.0.0.1:9", "tcp://127.0.0.1:87b6", "tcp://"):  # one line each
        assert main([*base, str(tmp_path / "x.nc"), "--dask", bad]) == 2, bad
    assert not (tmp_path / "x.nc").exists()


def test_an_engine_registered_again_stays_warm_and_stereo_plugins_share_it(client):
    """register_engine twice: the workers keep their engine (one per configuration);
    a stereo plugin runs on it, and unregister_engine drops the setup, not the engine;
    control: another factory is another plugin, with its own engine."""
    from pairs_cl.distributed import StereoWork, register_engine, unregister_engine

    cfg = pairs_cl.preset("preview")
    name = register_engine(client, cfg, engine_factory=Factory())

    def engine_ids(dask_worker, name):
        return id(dask_worker.plugins[name].get_engine())

    before = client.run(engine_ids, name=name)
    assert register_engine(client, cfg, engine_factory=Factory()) == name
    assert client.run(engine_ids, name=name) == before
    stereo = register_engine(client, cfg, engine_factory=Factory(), stereo=StereoWork("s"))
    assert stereo.startswith(name) and client.run(engine_ids, name=stereo) == before
    # two jobs of the same setup: each has its own plugin, so the first to finish
    # leaves the other's in place
    twin = register_engine(client, cfg, engine_factory=Factory(), stereo=StereoWork("s"))
    assert twin != stereo
    unregister_engine(client, stereo)
    plugins = client.run_on_scheduler(lambda dask_scheduler: list(dask_scheduler.worker_plugins))
    assert stereo not in plugins and name in plugins and twin in plugins
    assert client.run(engine_ids, name=twin) == before
    unregister_engine(client, twin)
    assert client.run(engine_ids, name=name) == before
    other = register_engine(client, cfg, engine_factory=Factory("marker"))
    assert other != name and client.run(engine_ids, name=other) != before
    unregister_engine(client, other)


class KillOnceEngine:
    """The real engine, whose worker dies once mid-pair when the marker file is there."""

    def __init__(self, config, backend, kill_marker):
        from pairs_cl.engine import Engine

        self._engine, self.kill_marker = Engine(config, backend=backend), kill_marker

    def __getattr__(self, name):
        return getattr(self._engine, name)

    def process(self, a, b, **kw):
        if os.path.exists(self.kill_marker):
            os.unlink(self.kill_marker)
            os._exit(1)
        return self._engine.process(a, b, **kw)


class KillOnceFactory:
    def __init__(self, kill_marker):
        self.kill_marker = kill_marker

    def __call__(self, config, backend):
        return KillOnceEngine(config, backend, self.kill_marker)


def test_a_killed_worker_loses_no_stereo_pair(tmp_path, client):
    """A worker dies in the middle of a stereo pair: its pair runs again elsewhere, and
    every result is that pair's own (as in-process)."""
    from pairs_cl.distributed import StereoWork, process_frames, register_engine
    from pairs_cl.stereo.process import StereoProcessor, StereoSetup

    rig, quads = _stereo_recording(n_pairs=4)
    cfg = pairs_cl.preset("preview")
    setup = StereoSetup.from_models(list(rig.cameras), [quads[0][0].shape] * 2)
    marker = tmp_path / "kill-once"
    marker.write_text("")
    name = register_engine(client, cfg, engine_factory=KillOnceFactory(str(marker)),
                           stereo=StereoWork(setup))
    futures = [client.submit(process_frames, q, name, pure=False, retries=2) for q in quads]
    got = [f.result(timeout=TIMEOUT) for f in futures]
    assert not marker.exists()  # a worker died
    proc = StereoProcessor(setup, cfg)
    for ds, (a1, b1, a2, b2) in zip(got, quads, strict=True):
        ref = proc.process([(a1, b1), (a2, b2)])
        np.testing.assert_allclose(ds.w.values, ref.w.values, rtol=1e-5, atol=1e-6,
                                   equal_nan=True)


class WarningEngine(MeanEngine):
    """MeanEngine whose field is mostly invalid, with the engine's QualityWarning."""

    def process(self, a, b, **kw):
        import warnings

        from pairs_cl.errors import QualityWarning

        ds = super().process(a, b, **kw)
        ds.attrs.update(valid_fraction=0.3, mostly_invalid=1, no_signal_fraction=0.0)
        warnings.warn("only 30 % of the vectors passed validation", QualityWarning,
                      stacklevel=2)
        return ds


class _Plugin:
    def __init__(self, engine):
        self.engine = engine

    def get_engine(self):
        return self.engine


def test_a_workers_pair_silences_the_engines_quality_warning_till_the_end(tmp_path):
    """The worker's computation printed the engine's QualityWarning of every bad pair
    (the in-process one silences it, to say it once at the end); under
    filterwarnings = error it would raise here."""
    from pairs_cl.distributed import _compute

    seq = _run(tmp_path, 1)
    ds, record = _compute(_Plugin(WarningEngine(None, "x")), seq.pairs[0], "", False)
    assert int(ds.attrs["mostly_invalid"]) == 1 and record["hash_a"] == ""


def test_the_closing_count_includes_the_pairs_other_writers_wrote(tmp_path):
    """The client's store counted only its own writes (the first pair), the workers' own
    ResultStore wrote the others: "1 of 1 pairs mostly invalid" of a run of 3."""
    import warnings

    from pairs_cl.batch import provenance_attrs, warn_mostly_invalid
    from pairs_cl.errors import QualityWarning
    from pairs_cl.store import ResultStore, frame_record

    seq = _run(tmp_path, 3)
    cfg = pairs_cl.preset("preview")
    attrs = provenance_attrs(seq, cfg, None, None)
    out = tmp_path / "s.zarr"
    engine = WarningEngine(cfg, "x")
    client_store = ResultStore(out, seq.pairs, attrs)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", QualityWarning)
        results = [engine.process(np.zeros((16, 16)), None) for _ in seq.pairs]
    client_store.write(seq.pairs[0], results[0], frame_record(seq.pairs[0], False))
    worker_store = ResultStore(out, seq.pairs, attrs)  # a worker's, as in _pair_task
    for p, ds in zip(seq.pairs[1:], results[1:], strict=True):
        worker_store.write(p, ds, frame_record(p, False))
    assert client_store.done_count == 3
    with pytest.warns(QualityWarning, match=r"^3 of 3 pairs mostly invalid"):
        warn_mostly_invalid(client_store)
