"""A sequence into one Zarr store: overlap of reading and computing, crash, resume."""

import json
import os
import threading
import time

import numpy as np
import pytest
import tifffile
import xarray as xr

import pairs_cl
from pairs_cl import synthetic
from pairs_cl.batch import process_sequence
from pairs_cl.errors import InputError
from pairs_cl.sequence import from_patterns
from pairs_cl.store import is_store, iter_pairs, open_store
from pairs_cl.units import Scaling


def _run_files(tmp_path, n, shape=(64, 64), shift=(1.5, -0.75)):
    for k in range(n):
        pair = synthetic.make_pair(shape, synthetic.Uniform(*shift), seed=k)
        tifffile.imwrite(tmp_path / f"f{2 * k:03d}.tif", pair.frame_a.astype(np.uint16))
        tifffile.imwrite(tmp_path / f"f{2 * k + 1:03d}.tif", pair.frame_b.astype(np.uint16))
    return from_patterns(f"{tmp_path}/f*.tif").check()


class FakeEngine:
    """Returns the mean of frame A as u (to identify the pair), after ``delay`` s."""

    def __init__(self, delay=0.0, fail_at=None):
        self.delay, self.fail_at, self.calls, self.log = delay, fail_at, 0, []

    def process(self, a, b, **kw):
        self.log.append(("start", time.perf_counter()))
        if self.fail_at is not None and self.calls == self.fail_at:
            raise RuntimeError("simulated crash")
        self.calls += 1
        time.sleep(self.delay)
        u = np.full((3, 4), float(np.mean(a)), np.float32)
        ds = xr.Dataset({"u": (("y", "x"), u, {"units": "px"}),
                         "v": (("y", "x"), -u, {"units": "px"}),
                         "flags": (("y", "x"), np.zeros((3, 4), np.uint8))},
                        coords={"x": ("x", np.arange(4) * 16.0, {"units": "px"}),
                                "y": ("y", np.arange(3) * 16.0, {"units": "px"})},
                        attrs={"seconds": self.delay})
        self.log.append(("end", time.perf_counter()))
        return ds


def test_sequence_into_one_store_with_provenance(tmp_path, runtime):
    seq = _run_files(tmp_path, 3, shape=(128, 128))
    cfg = pairs_cl.preset("preview")
    engine = pairs_cl.Engine(cfg, runtime=runtime)
    out = tmp_path / "run.zarr"
    seen = []
    rep = process_sequence(seq, out, config=cfg, engine=engine,
                           scaling=Scaling((10.0, 10.0), 1e-3),
                           progress=lambda d, t: seen.append((d, t)))
    assert rep.written == 3 and rep.skipped == 0 and seen[-1] == (3, 3)
    assert is_store(out)
    ds = xr.open_zarr(out)  # a generic reader, no warnings (consolidated metadata)
    assert ds.sizes["t"] == 3 and ds.u.dims == ("t", "y", "x")
    assert list(ds.pair.values) == [0, 1, 2]
    assert ds.frame_a.values[1].endswith("f002.tif") and ds.frame_b.values[1].endswith("f003.tif")
    assert all(h.startswith("sha256:") for h in ds.hash_a.values)
    assert ds.attrs["Conventions"] == "CF-1.10" and ds.attrs["dt_s"] == 1e-3
    assert pairs_cl.PIVConfig.from_dict(json.loads(ds.attrs["config"])) == cfg
    assert ds.attrs["pairs_cl_version"] == pairs_cl.__version__
    assert ds.U.attrs["units"] == "m s-1" and ds.u.attrs["units"] == "px"
    inner = ds.u.isel(x=slice(1, -1), y=slice(1, -1))
    # 128 px frames, 1.5 px shift, preview preset: within 0.1 px of the truth
    assert abs(float(inner.mean()) - 1.5) < 0.1
    # U = 1.5 px / (10 px/mm) / 1 ms = 0.15 m/s
    assert abs(float(ds.U.isel(x=slice(1, -1), y=slice(1, -1)).mean()) - 0.15) < 0.01
    assert [int(p.pair) for p in iter_pairs(out)] == [0, 1, 2]


def test_reading_overlaps_computing(tmp_path, monkeypatch):
    import pairs_cl.sequence as sequence

    seq = _run_files(tmp_path, 4, shape=(16, 16))
    reads = []
    real = sequence.read_frame

    def slow_read(frame):
        time.sleep(0.1)
        reads.append((frame.path.name, time.perf_counter()))
        return real(frame)

    monkeypatch.setattr(sequence, "read_frame", slow_read)
    eng = FakeEngine(delay=0.3)
    process_sequence(seq, tmp_path / "o.zarr", config=pairs_cl.preset("preview"), engine=eng,
                     hashes=False)
    ends = [t for kind, t in eng.log if kind == "end"]
    # the frames of pair k+1 were read while pair k was computed (read serially, after
    # the computation, they would come 0.2 s after its end)
    for k in range(3):
        assert reads[2 * k + 3][1] < ends[k]


def test_crash_keeps_the_pairs_done_and_a_rerun_resumes(tmp_path):
    seq = _run_files(tmp_path, 5, shape=(16, 16))
    cfg = pairs_cl.preset("preview")
    out = tmp_path / "o.zarr"
    with pytest.raises(RuntimeError, match="simulated"):
        process_sequence(seq, out, config=cfg, engine=FakeEngine(fail_at=2))
    ds = open_store(out)
    assert list(ds.pair.values) == [0, 1]  # the pair in progress is not there
    eng = FakeEngine()
    rep = process_sequence(seq, out, config=cfg, engine=eng)
    assert (rep.written, rep.skipped) == (3, 2) and eng.calls == 3
    done = open_store(out)
    assert list(done.pair.values) == [0, 1, 2, 3, 4]
    means = [float(np.mean(tifffile.imread(p.a.path))) for p in seq]
    np.testing.assert_allclose(done.u.values[:, 0, 0], means, rtol=1e-6)
    # a third run has nothing to do
    again = FakeEngine()
    assert process_sequence(seq, out, config=cfg, engine=again).written == 0 and not again.calls
    # a wider selection extends the store
    more = _run_files(tmp_path, 6, shape=(16, 16))  # the same 5 pairs and one more
    rep = process_sequence(more, out, config=cfg, engine=FakeEngine())
    assert rep.written == 1 and list(open_store(out).pair.values) == [0, 1, 2, 3, 4, 5]


def test_another_configuration_or_a_foreign_folder_is_refused(tmp_path):
    seq = _run_files(tmp_path, 1, shape=(16, 16))
    out = tmp_path / "o.zarr"
    process_sequence(seq, out, config=pairs_cl.preset("preview"), engine=FakeEngine())
    with pytest.raises(InputError, match="another config"):
        process_sequence(seq, out, config=pairs_cl.preset("fast"), engine=FakeEngine())
    foreign = tmp_path / "mine"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("keep me")
    with pytest.raises(InputError, match="not a pairs-cl result store"):
        process_sequence(seq, foreign, config=pairs_cl.preset("preview"), engine=FakeEngine())
    assert (foreign / "notes.txt").read_text() == "keep me"


def test_unreadable_frame_named_and_earlier_pairs_kept(tmp_path):
    seq = _run_files(tmp_path, 3, shape=(16, 16))
    (tmp_path / "f004.tif").write_bytes(b"broken")
    out = tmp_path / "o.zarr"
    with pytest.raises(InputError, match=r"f004\.tif"):
        process_sequence(seq, out, config=pairs_cl.preset("preview"), engine=FakeEngine())
    assert list(open_store(out).pair.values) == [0, 1]
    # the reader and writer threads ended
    assert not [t for t in threading.enumerate() if t.name.startswith("pairs-cl-")]


class QualityEngine(FakeEngine):
    """FakeEngine whose calls in ``bad`` give a mostly invalid field: the engine's quality
    attributes and its QualityWarning."""

    def __init__(self, bad):
        super().__init__()
        self.bad = set(bad)

    def process(self, a, b, **kw):
        import warnings

        from pairs_cl.errors import QualityWarning

        ds = super().process(a, b, **kw)
        share = 0.3 if self.calls - 1 in self.bad else 0.98
        ds.attrs.update(valid_fraction=share, mostly_invalid=int(share < 0.5),
                        no_signal_fraction=0.0)
        if share < 0.5:
            warnings.warn("only 30 % of the vectors passed validation", QualityWarning,
                          stacklevel=2)
        return ds


def test_mostly_invalid_pairs_are_kept_per_pair_and_named_once(tmp_path):
    """A sequence's quality is per pair: each pair's valid share and mostly_invalid flag
    along t (not the first pair's as the store's attributes), and one warning at the end
    naming the mostly invalid pairs (not one per pair: a long run would repeat it, and
    repeats of one text are dropped), again when a re-run finds them done."""
    from pairs_cl.errors import QualityWarning

    seq = _run_files(tmp_path, 4)
    out = tmp_path / "run.zarr"
    cfg = pairs_cl.preset("preview")
    with pytest.warns(QualityWarning) as record:
        process_sequence(seq, out, config=cfg, engine=QualityEngine({1, 3}))
    assert len(record) == 1, [str(w.message) for w in record]
    said = str(record[0].message)
    assert "2 of 4 pairs mostly invalid" in said
    assert "pairs 1 (f002.tif: 30 %), 3 (f006.tif: 30 %)" in said
    ds = open_store(out)
    assert ds["mostly_invalid"].values.tolist() == [0, 1, 0, 1]
    np.testing.assert_allclose(ds["valid_fraction"].values, [0.98, 0.3, 0.98, 0.3], rtol=1e-6)
    assert not {"valid_fraction", "mostly_invalid", "no_signal_fraction"} & set(ds.attrs)
    with pytest.warns(QualityWarning, match="2 of 4 pairs mostly invalid"):
        rep = process_sequence(seq, out, config=cfg, engine=QualityEngine(set()))
    assert rep.written == 0
    good = tmp_path / "good.zarr"  # the control: a sequence of good pairs says nothing
    process_sequence(seq, good, config=cfg, engine=QualityEngine(set()))
    assert open_store(good)["mostly_invalid"].values.tolist() == [0, 0, 0, 0]


#: each per-pair attribute the engine may set (pairs_cl/engine.py), as two pairs differ in it
_PER_PAIR = {"valid_fraction": (0.98, 0.7), "mostly_invalid": (0, 0),
             "no_signal_fraction": (0.0, 0.1), "stationary_share": (0.05, 0.25),
             "sparse_window_judged": (0.5, 0.6), "sparse_window_taken": (0.01, 0.04),
             "denoise_noise_px": (0.02, 0.09), "denoise_change_px": (0.03, 0.07)}


def test_every_quality_attribute_of_the_engine_is_kept_per_pair(tmp_path):
    """Each pair's own value of every per-pair attribute the engine sets (stationary
    light, sparse windows, denoising, besides the validation shares) is a variable along
    t: as the store's attributes they said the first pair's alone for the whole run."""
    from pairs_cl.store import PAIR_QUALITY

    class Differing(FakeEngine):
        def process(self, a, b, **kw):
            ds = super().process(a, b, **kw)
            ds.attrs.update({k: v[self.calls - 1] for k, v in _PER_PAIR.items()})
            return ds

    seq = _run_files(tmp_path, 2)
    out = tmp_path / "run.zarr"
    process_sequence(seq, out, config=pairs_cl.preset("preview"), engine=Differing())
    ds = open_store(out)
    assert not set(_PER_PAIR) & set(ds.attrs), "a pair's value as the whole run's"
    for name, values in _PER_PAIR.items():
        assert ds[name].dims == ("t",), name
        # float32 along t: 1e-6 relative is its rounding of these values
        np.testing.assert_allclose(ds[name].values, values, rtol=1e-6, err_msg=name)
    assert set(_PER_PAIR) <= set(PAIR_QUALITY)
    # a run whose engine sets none of the optional ones: NaN along t (the control of the
    # fill: a value is only there when the engine gave one)
    plain = tmp_path / "plain.zarr"
    process_sequence(seq, plain, config=pairs_cl.preset("preview"), engine=FakeEngine())
    assert np.isnan(open_store(plain)["stationary_share"].values).all()


def test_the_engine_sets_no_per_pair_attribute_the_store_does_not_know():
    """Each attribute the engine sets on a result after making it (``data.attrs[...]``
    in pairs_cl/engine.py) is either per pair in the store (PAIR_QUALITY) or the same
    for every pair of a sequence (the frame's size): a new one has to be sorted here
    (the control: the names found include the ones known to be there)."""
    import re
    from pathlib import Path

    from pairs_cl import engine
    from pairs_cl.store import PAIR_QUALITY

    source = Path(engine.__file__).read_text()
    found = set(re.findall(r"data\.attrs\[\"(\w+)\"\]", source))
    assert {"valid_fraction", "stationary_share", "frame_width"} <= found
    assert found - set(PAIR_QUALITY) == {"frame_height", "frame_width"}


def test_a_store_without_the_newer_quality_variables_resumes_and_exports(tmp_path):
    """A store of an older pairs-cl (emulated by removing the variables) lacks some of
    the quality variables: a resume writes the others, and it opens, exports to netCDF
    and gives its statistics (the control: the new store's netCDF holds them)."""
    import shutil

    import zarr

    from pairs_cl.export import export, open_result
    from pairs_cl.statistics import sequence_statistics

    class Differing(FakeEngine):
        def process(self, a, b, **kw):
            ds = super().process(a, b, **kw)
            ds.attrs.update({k: v[(self.calls - 1) % 2] for k, v in _PER_PAIR.items()})
            return ds

    seq = _run_files(tmp_path, 2)
    out = tmp_path / "run.zarr"
    cfg = pairs_cl.preset("preview")
    process_sequence(seq.select(count=1), out, config=cfg, engine=Differing())
    export(open_result(out), tmp_path / "new.nc")
    with xr.open_dataset(tmp_path / "new.nc") as nc:
        np.testing.assert_allclose(nc["stationary_share"].values, [0.05], rtol=1e-6)
    older = ("stationary_share", "sparse_window_judged", "sparse_window_taken",
             "denoise_noise_px", "denoise_change_px")
    for name in older:
        shutil.rmtree(out / name)
    zarr.consolidate_metadata(out, zarr_format=2)
    rep = process_sequence(seq, out, config=cfg, engine=Differing())
    assert rep.written == 1 and rep.skipped == 1
    ds = open_store(out)
    assert not set(older) & set(ds.variables)
    np.testing.assert_allclose(ds["valid_fraction"].values, [0.98, 0.98], rtol=1e-6)
    export(open_result(out), tmp_path / "old.nc")
    with xr.open_dataset(tmp_path / "old.nc") as nc:
        assert nc.sizes["t"] == 2 and "stationary_share" not in nc
    assert sequence_statistics(iter_pairs(out)).attrs["fields"] == 2


def test_an_input_error_of_a_pair_names_the_pair_and_its_frames(tmp_path):
    """The engine's "frame B is blank" says not which of a sequence's files it is."""

    class BlankAt(FakeEngine):
        def process(self, a, b, **kw):
            if self.calls == 1:
                raise InputError("frame B is blank: every pixel is 0")
            return super().process(a, b, **kw)

    seq = _run_files(tmp_path, 3)
    out = tmp_path / "run.zarr"
    with pytest.raises(InputError, match=r"^pair 1 \(.*f002\.tif \+ .*f003\.tif\): frame B is "
                                         r"blank"):
        process_sequence(seq, out, config=pairs_cl.preset("preview"), engine=BlankAt())
    assert open_store(out).pair.values.tolist() == [0]  # the pair before it is kept


def test_a_store_of_other_frames_is_not_resumed_as_done(tmp_path, monkeypatch):
    """Other frames into an existing store of the same configuration: their pairs were
    "already done" (skipped, exit 0) though the store held another recording's."""
    seq = _run_files(tmp_path, 2)
    out = tmp_path / "run.zarr"
    cfg = pairs_cl.preset("preview")
    process_sequence(seq, out, config=cfg, engine=FakeEngine())
    other = tmp_path / "other"
    other.mkdir()
    for k in range(4):  # another recording: the same names, other particles
        pair = synthetic.make_pair((64, 64), synthetic.Uniform(0.5, 0.5), seed=10 + k)
        tifffile.imwrite(other / f"f{k:03d}.tif", pair.frame_a.astype(np.uint16))
    with pytest.raises(InputError, match=r"holds pair 0 of other frames: .*f000\.tif"):
        process_sequence(from_patterns(f"{other}/f*.tif").check(), out, config=cfg,
                         engine=FakeEngine())
    # the controls: the same frames named from another directory, or copied elsewhere,
    # are the store's (by the file, by its bytes)
    monkeypatch.chdir(tmp_path)
    rep = process_sequence(from_patterns("f*.tif").check(), out, config=cfg,
                           engine=FakeEngine())
    assert rep.skipped == 2 and rep.written == 0
    copy = tmp_path / "copy"
    copy.mkdir()
    for p in sorted(tmp_path.glob("f*.tif")):
        (copy / p.name).write_bytes(p.read_bytes())
    rep = process_sequence(from_patterns(f"{copy}/f*.tif").check(), out, config=cfg,
                           engine=FakeEngine())
    assert rep.skipped == 2


def test_a_store_of_frames_of_the_same_names_elsewhere_or_changed_is_not_resumed(
        tmp_path, monkeypatch):
    """The same relative names from another recording's folder, or a frame rewritten in
    place: "0 pair(s) written, 2 already done" (exit 0) when the check took the same name
    for the same frame."""
    rec_a, rec_b = tmp_path / "recA", tmp_path / "recB"
    rec_a.mkdir()
    rec_b.mkdir()
    _run_files(rec_a, 2)
    for k in range(4):  # recB: the same names, other particles
        pair = synthetic.make_pair((64, 64), synthetic.Uniform(0.5, 0.5), seed=10 + k)
        tifffile.imwrite(rec_b / f"f{k:03d}.tif", pair.frame_a.astype(np.uint16))
    out = tmp_path / "run.zarr"
    cfg = pairs_cl.preset("preview")
    monkeypatch.chdir(rec_a)
    process_sequence(from_patterns("f*.tif").check(), out, config=cfg, engine=FakeEngine())
    store = open_store(out)
    assert store.path_a.values[0] == str(rec_a.resolve() / "f000.tif")
    assert store.stamp_a.values[0].count(":") == 1
    monkeypatch.chdir(rec_b)
    with pytest.raises(InputError, match=r"holds pair 0 of other frames: frame A f000\.tif "
                                         r"holds other bytes than the store's .*recA"):
        process_sequence(from_patterns("f*.tif").check(), out, config=cfg,
                         engine=FakeEngine())
    # control: the same recording again is resumed, by its paths and stamps alone
    monkeypatch.chdir(rec_a)
    hashed = []
    import pairs_cl.sequence as sequence_module

    real = sequence_module.file_hash
    monkeypatch.setattr(sequence_module, "file_hash", lambda p: hashed.append(p) or real(p))
    rep = process_sequence(from_patterns("f*.tif").check(), out, config=cfg,
                           engine=FakeEngine())
    assert rep.skipped == 2 and rep.written == 0 and hashed == []
    # a frame rewritten in place (other bytes, a later time)
    pair = synthetic.make_pair((64, 64), synthetic.Uniform(0.5, 0.5), seed=99)
    tifffile.imwrite(rec_a / "f003.tif", pair.frame_a.astype(np.uint16))
    with pytest.raises(InputError, match=r"holds pair 1 of other frames: frame B f003\.tif "
                                         r"has changed since the store's run \(other bytes\)"):
        process_sequence(from_patterns("f*.tif").check(), out, config=cfg,
                         engine=FakeEngine())
    # only its time changed (touched, copied without -p): its bytes are the store's
    before = (rec_a / "f001.tif").stat()
    os.utime(rec_a / "f001.tif", ns=(before.st_atime_ns, before.st_mtime_ns + 10**9))
    hashed.clear()
    rep = process_sequence(from_patterns("f00[01].tif").check(), out, config=cfg,
                           engine=FakeEngine())
    assert rep.skipped == 1 and rep.written == 0 and len(hashed) == 1  # f001 by its hash
    # ... and its new stamp recorded: the next resume takes the fast path again (it
    # hashed f001 on every resume before)
    hashed.clear()
    rep = process_sequence(from_patterns("f00[01].tif").check(), out, config=cfg,
                           engine=FakeEngine())
    assert rep.skipped == 1 and hashed == []


def test_a_store_of_an_older_version_gets_its_frames_locations_once(tmp_path, monkeypatch):
    """A store written before the resolved paths and stamps were recorded (emulated by
    removing those arrays) is checked by the frames' hashes once; the arrays are then
    added, and the next resume reads no frame (the control: the first resume hashes)."""
    import shutil

    import zarr

    _run_files(tmp_path, 2)
    out = tmp_path / "run.zarr"
    cfg = pairs_cl.preset("preview")
    monkeypatch.chdir(tmp_path)
    process_sequence(from_patterns("f*.tif").check(), out, config=cfg, engine=FakeEngine())
    for name in ("path_a", "path_b", "stamp_a", "stamp_b"):
        shutil.rmtree(out / name)
    zarr.consolidate_metadata(out, zarr_format=2)
    hashed = []
    import pairs_cl.sequence as sequence_module

    real = sequence_module.file_hash
    monkeypatch.setattr(sequence_module, "file_hash", lambda p: hashed.append(p) or real(p))
    rep = process_sequence(from_patterns("f*.tif").check(), out, config=cfg,
                           engine=FakeEngine())
    assert rep.skipped == 2 and rep.written == 0 and len(hashed) == 4
    hashed.clear()
    rep = process_sequence(from_patterns("f*.tif").check(), out, config=cfg,
                           engine=FakeEngine())
    assert rep.skipped == 2 and hashed == []
    assert open_store(out).path_a.values[0] == str(tmp_path.resolve() / "f000.tif")


def test_a_store_of_another_dt_is_not_resumed(tmp_path):
    """A wider selection with another --dt was added to the store under the first dt_s."""
    seq = _run_files(tmp_path, 3)
    out = tmp_path / "run.zarr"
    cfg = pairs_cl.preset("preview")
    process_sequence(seq.select(count=2), out, config=cfg, engine=FakeEngine(), dt=1e-4)
    with pytest.raises(InputError, match=r"another time between frames \(--dt\)"):
        process_sequence(seq, out, config=cfg, engine=FakeEngine(), dt=5e-4)
    rep = process_sequence(seq, out, config=cfg, engine=FakeEngine(), dt=1e-4)  # control
    assert rep.written == 1 and rep.skipped == 2
