"""Inputs that used to fail silently (issue 14): a blank frame gave a zero field with exit
status 0, a field where most vectors failed validation looked like any other, the engine
refused a preset name, and the daemon's default preset was not the CLI's."""

import numpy as np
import pytest
import tifffile

import pairs_cl
from pairs_cl import synthetic
from pairs_cl.config import PreprocessConfig
from pairs_cl.errors import InputError, QualityWarning
from pairs_cl.validation import FLAG_REPLACED, rejected

N = 192


@pytest.fixture(scope="module")
def fast(runtime):
    return pairs_cl.Engine("fast", runtime=runtime)


@pytest.fixture(scope="module")
def pair():
    return synthetic.make_pair((N, N), synthetic.Uniform(2.25, -1.5), seed=3)


def test_engine_takes_a_preset_name_as_piv_does(runtime):
    e = pairs_cl.Engine("fast", runtime=runtime)
    assert e.config == pairs_cl.preset("fast")
    assert pairs_cl.Engine(runtime=runtime).config == pairs_cl.preset("accurate")
    with pytest.raises(pairs_cl.ConfigError, match="unknown preset 'turbo'"):
        pairs_cl.Engine("turbo", runtime=runtime)
    with pytest.raises(pairs_cl.ConfigError, match="PIVConfig or a preset name"):
        pairs_cl.Engine(3, runtime=runtime)


@pytest.mark.parametrize("value,dtype", [(0, np.uint16), (1000, np.uint16), (0.5, np.float32)])
@pytest.mark.parametrize("which", ["A", "B"])
def test_a_blank_or_constant_frame_is_an_input_error(fast, pair, value, dtype, which):
    flat = np.full((N, N), value, dtype)
    a, b = (flat, pair.frame_b) if which == "A" else (pair.frame_a, flat)
    with pytest.raises(InputError, match=f"frame {which} is blank: every pixel is {value:g}"):
        fast.process(a, b)


def test_a_constant_region_of_interest_is_blank_too(runtime, pair):
    a = pair.frame_a.copy()
    a[:96, :96] = 0
    cfg = pairs_cl.preset("fast").replace(preprocess=PreprocessConfig(
        roi=(0, 0, 96, 96)))
    with pytest.raises(InputError, match="frame A is blank"):
        pairs_cl.Engine(cfg, runtime=runtime).process(a, pair.frame_b)


def test_one_particle_is_not_blank(fast, pair):
    # control: the test is on constancy, not on darkness; a nearly empty frame is processed
    a = np.zeros((N, N), np.uint16)
    a[50, 60] = 100
    with pytest.warns(QualityWarning):
        fast.process(a, pair.frame_b)


def _strict(runtime, **validation):
    cfg = pairs_cl.preset("fast")
    # uncorrelated frames have normalised peaks ~0.2, a true pair ~0.99 (measured): a 0.3
    # minimum height rejects ~95 % of the former and none of the latter
    v = cfg.validation.replace(peak_height_min=0.3, **validation)
    return pairs_cl.Engine(cfg.replace(validation=v), runtime=runtime)


def test_a_field_that_mostly_fails_validation_is_flagged(runtime, pair):
    other = synthetic.make_pair((N, N), synthetic.Uniform(2.25, -1.5), seed=4)
    engine = _strict(runtime)
    with pytest.warns(QualityWarning, match=r"only \d+ % of the vectors passed validation"):
        ds = engine.process(pair.frame_a, other.frame_b)
    assert ds.attrs["mostly_invalid"] == 1 and ds.attrs["valid_fraction"] < 0.5
    assert ds.attrs["valid_fraction"] == pytest.approx(
        np.mean(~rejected(ds.flags.values)))
    # control: the true pair passes, and says so
    ds = engine.process(pair.frame_a, pair.frame_b)
    assert ds.attrs["mostly_invalid"] == 0 and ds.attrs["valid_fraction"] > 0.95


def test_a_field_without_a_valid_vector_is_nan_not_zero(runtime, pair):
    other = synthetic.make_pair((N, N), synthetic.Uniform(2.25, -1.5), seed=4)
    cfg = pairs_cl.preset("fast")
    v = cfg.validation.replace(peak_height_min=0.999)  # nothing passes
    engine = pairs_cl.Engine(cfg.replace(validation=v), runtime=runtime)
    with pytest.warns(QualityWarning, match="only 0 %"):
        ds = engine.process(pair.frame_a, other.frame_b)
    assert np.isnan(ds.u.values).all() and np.isnan(ds.v.values).all()
    assert not np.any(ds.flags.values & FLAG_REPLACED)
    assert ds.attrs["valid_fraction"] == 0.0


def test_flag_only_validation_keeps_the_outliers(runtime, pair):
    a = pair.frame_a.copy()
    a[40:72, 40:72] = np.random.default_rng(1).integers(0, 60000, (32, 32))  # a blob of junk
    flag_only = _strict(runtime, replacement="none").process(a, pair.frame_b)
    replaced = _strict(runtime).process(a, pair.frame_b)
    bad = rejected(flag_only.flags.values)
    assert bad.any() and np.array_equal(bad, rejected(replaced.flags.values))
    assert not np.any(flag_only.flags.values & FLAG_REPLACED)
    assert np.all(replaced.flags.values[bad] & FLAG_REPLACED)
    # the good vectors are the same; the outliers are the measured values, not the
    # neighbours' mean (which is the true shift within 0.2 px)
    good = ~bad
    np.testing.assert_allclose(flag_only.u.values[good], replaced.u.values[good], atol=1e-4)
    assert np.all(np.abs(replaced.u.values[bad] - 2.25) < 0.2)
    assert np.any(np.abs(flag_only.u.values[bad] - 2.25) > 0.5)


def test_cli_refuses_a_blank_frame_in_one_line(tmp_path, pair, capsys):
    from pairs_cl.cli import main

    tifffile.imwrite(tmp_path / "a.tif", np.zeros((N, N), np.uint16))
    tifffile.imwrite(tmp_path / "b.tif", pair.frame_b)
    out = tmp_path / "r.nc"
    rc = main(["piv", str(tmp_path / "a.tif"), str(tmp_path / "b.tif"), "--preset", "fast",
               "-o", str(out), "-q"])
    err = capsys.readouterr().err
    assert rc == 2 and not out.exists() and not list(tmp_path.glob("*.part"))
    assert err.count("\n") == 1 and "frame A is blank" in err and "Traceback" not in err


def test_cli_warns_in_one_line_when_most_vectors_fail(tmp_path, pair, capsys):
    from pairs_cl.cli import main

    other = synthetic.make_pair((N, N), synthetic.Uniform(2.25, -1.5), seed=4)
    tifffile.imwrite(tmp_path / "a.tif", pair.frame_a)
    tifffile.imwrite(tmp_path / "b.tif", other.frame_b)
    cfg = tmp_path / "strict.toml"
    cfg.write_text('preset = "fast"\n[validation]\npeak_height_min = 0.3\n')
    rc = main(["piv", str(tmp_path / "a.tif"), str(tmp_path / "b.tif"), "--config", str(cfg),
               "-o", str(tmp_path / "r.nc"), "-q"])
    err = capsys.readouterr().err
    assert rc == 0, err
    assert err.startswith("pairs-cl piv: warning: only ") and err.count("\n") == 1
    assert pairs_cl.read_result(tmp_path / "r.nc").attrs["mostly_invalid"] == 1


def test_the_daemon_default_preset_is_the_cli_default(tmp_path):
    from pairs_cl.cli import build_parser
    from pairs_cl.daemon.handlers import DaemonState
    from pairs_cl.daemon.jobs import JobQueue

    args = build_parser("piv").parse_args(["piv", "a.tif", "b.tif", "-o", "r.nc"])
    state = DaemonState(jobs=JobQueue(tmp_path), state_dir=tmp_path)
    assert args.preset == "accurate"
    assert state.config == pairs_cl.preset(args.preset)


def test_a_daemon_job_with_a_blank_frame_fails_that_pair_clearly(tmp_path, pair):
    import threading

    from pairs_cl.daemon.engines import EngineCache, engine_factory
    from pairs_cl.daemon.jobs import JobQueue, run_job

    jobs = JobQueue(tmp_path)
    blank = np.zeros((N, N), np.uint16)
    job = jobs.add(config=pairs_cl.preset("fast"), frames=[(blank, pair.frame_b)])
    taken = jobs.take(0.1)
    events = []
    run_job(taken, jobs, EngineCache(engine_factory("numpy")),
            lambda t, c, parent=None, buffers=(): events.append((t, c)), threading.Event())
    s = jobs.summary(job.job_id)
    assert s["pairs_failed"] == 1 and s["pairs_done"] == 0
    (failure,) = s["failures"]
    assert failure["ename"] == "InputError" and "frame A is blank" in failure["evalue"]
    assert not job.result_path(0).exists()  # no zero field written
