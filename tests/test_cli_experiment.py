"""The command line on sequences, exports and statistics, and one test per user mistake
(exit status 2, one line on stderr, nothing written)."""

import os
import subprocess
import sys

import numpy as np
import pytest
import scipy.io
import tifffile
import xarray as xr

from pairs_cl import synthetic
from pairs_cl.cli import main
from pairs_cl.store import open_store


def _frames(folder, n_pairs, shape=(128, 128), shift=(1.25, -0.5)):
    folder.mkdir(exist_ok=True)
    for k in range(n_pairs):
        pair = synthetic.make_pair(shape, synthetic.Uniform(*shift), seed=k)
        tifffile.imwrite(folder / f"run{k:03d}_a.tif", pair.frame_a.astype(np.uint16))
        tifffile.imwrite(folder / f"run{k:03d}_b.tif", pair.frame_b.astype(np.uint16))
    return folder


def _listing(root):
    return sorted(str(p.relative_to(root)) for p in root.rglob("*"))


def test_sequence_folder_to_store_resume_stats_and_export(tmp_path, capsys):
    run = _frames(tmp_path / "run", 3)
    out = tmp_path / "res.zarr"
    base = ["piv", str(run), "-o", str(out), "--preset", "preview"]
    assert main(base + ["--scale", "20", "--dt", "0.001", "--count", "2"]) == 0
    printed = capsys.readouterr()
    assert "2 pair(s) written, 0 already done, of 2" in printed.out
    assert "2/2" in printed.err  # the progress bar: pairs done / total
    ds = open_store(out)
    assert ds.sizes["t"] == 2 and "U" in ds and ds.attrs["dt_s"] == 0.001
    inner = ds.U.isel(x=slice(1, -1), y=slice(1, -1))
    # 1.25 px / (20 px/mm) / 1 ms = 0.0625 m/s (preview preset, 128 px: within 5 %)
    assert abs(float(inner.mean()) - 0.0625) < 0.003
    # the whole folder: the 2 pairs done are skipped
    assert main(base + ["--scale", "20", "--dt", "0.001", "-q"]) == 0
    assert capsys.readouterr().out == ""
    assert list(open_store(out).pair.values) == [0, 1, 2]
    # statistics of the store
    assert main(["stats", str(out), "-o", str(tmp_path / "st.nc"), "-q"]) == 0
    with xr.open_dataset(tmp_path / "st.nc") as st:
        assert st.attrs["fields"] == 3 and st.mean_U.attrs["units"] == "m s-1"
        # where the statistics come from: the store's method, package, units and frames
        source = open_store(out).attrs
        for key in ("config", "pairs_cl_version", "dt_s", "scaling", "sequence_source"):
            assert st.attrs[key] == source[key], key
    # the derived quantities of the mean field, in 1/s (a uniform flow: no vorticity)
    assert main(["export", str(tmp_path / "st.nc"), "-o", str(tmp_path / "sd.nc"),
                 "--derived", "-q"]) == 0
    with xr.open_dataset(tmp_path / "sd.nc") as sd:
        assert sd.vorticity.attrs["units"] == "s-1"
        assert float(np.abs(sd.vorticity.isel(x=slice(1, -1), y=slice(1, -1))).max()) < 20
        np.testing.assert_allclose(st.mean_U, open_store(out).U.mean("t"), rtol=1e-5)
    # export: one PIVlab file holding the three pairs
    assert main(["export", str(out), "-o", str(tmp_path / "r.mat"), "--format", "pivlab",
                 "--derived", "-q"]) == 0
    assert scipy.io.loadmat(tmp_path / "r.mat")["u_filtered"].shape == (3, 1)
    assert main(["export", str(out), "-o", str(tmp_path / "v.vtk"), "-q"]) == 0
    assert sorted(p.name for p in tmp_path.glob("v_*.vtk")) == [
        "v_00000.vtk", "v_00001.vtk", "v_00002.vtk"]
    # the line printed names the file kind written: XML .vtu here, not the legacy .vtk
    capsys.readouterr()
    assert main(["export", str(out), "-o", str(tmp_path / "w.vtu")]) == 0
    said = capsys.readouterr().out
    assert "vtk (.vtu) (3 files)" in said and ".vtk" not in said, said


def test_one_pair_to_netcdf_with_provenance(tmp_path, capsys):
    run = _frames(tmp_path / "run", 1)
    a, b = run / "run000_a.tif", run / "run000_b.tif"
    out = tmp_path / "r.nc"
    assert main(["piv", str(a), str(b), "-o", str(out), "--preset", "preview", "--dt", "1e-3",
                 "--plot", str(tmp_path / "r.png"), "-q"]) == 0
    assert capsys.readouterr().out == ""
    with xr.open_dataset(out) as ds:
        assert ds.attrs["frame_a"] == str(a) and ds.attrs["hash_b"].startswith("sha256:")
        assert ds.attrs["dt_s"] == 1e-3 and ds.attrs["Conventions"] == "CF-1.10"
    assert (tmp_path / "r.png").stat().st_size > 1000
    # our own result may be replaced without --force
    assert main(["piv", str(a), str(b), "-o", str(out), "--preset", "preview", "-q"]) == 0


def _mistake(tmp_path, capsys, args, words):
    before = _listing(tmp_path)
    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    assert words in err, err
    assert len(err.splitlines()) == 1 and "Traceback" not in err
    assert _listing(tmp_path) == before  # nothing written, nothing left behind
    return err


@pytest.fixture
def pair(tmp_path):
    run = _frames(tmp_path / "run", 1, shape=(64, 64))
    return run / "run000_a.tif", run / "run000_b.tif"


def test_output_equal_to_an_input_is_refused(tmp_path, capsys, pair):
    a, b = pair
    data = a.read_bytes()
    _mistake(tmp_path, capsys, ["piv", str(a), str(b), "-o", str(b), "--preset", "preview"],
             "the result is NAME.nc")
    # an input under a .nc name
    fake = tmp_path / "frame.nc"
    os.link(a, fake)
    _mistake(tmp_path, capsys, ["piv", str(fake), str(b), "-o", str(fake)],
             "is one of the inputs")
    assert a.read_bytes() == data


def test_foreign_file_needs_force(tmp_path, capsys, pair):
    a, b = pair
    notes = tmp_path / "notes.nc"
    notes.write_text("my notes")
    _mistake(tmp_path, capsys, ["piv", str(a), str(b), "-o", str(notes)],
             "is not a pairs-cl result; choose another output, or --force")
    assert notes.read_text() == "my notes"
    assert main(["piv", str(a), str(b), "-o", str(notes), "--preset", "preview", "--force",
                 "-q"]) == 0
    with xr.open_dataset(notes) as ds:
        assert "u" in ds


def test_output_directory_problems_are_said_before_computing(tmp_path, capsys, pair):
    a, b = pair
    (tmp_path / "adir.nc").mkdir()
    _mistake(tmp_path, capsys, ["piv", str(a), str(b), "-o", str(tmp_path / "adir.nc")],
             "is a directory")
    _mistake(tmp_path, capsys, ["piv", str(a), str(b), "-o", str(tmp_path / "no" / "r.nc")],
             "does not exist; create it first")
    _mistake(tmp_path, capsys, ["piv", str(a), str(b), "-o", str(a) + "/r.nc"],
             "is not a directory")
    # /proc refuses new files, even to root
    _mistake(tmp_path, capsys, ["piv", str(a), str(b), "-o", "/proc/pairs-cl-test.nc"],
             "cannot write the output in '/proc'")


def test_bad_plot_and_mtf_suffixes(tmp_path, capsys, pair, monkeypatch):
    a, b = pair
    _mistake(tmp_path, capsys, ["piv", str(a), str(b), "-o", str(tmp_path / "r.nc"),
                                "--plot", str(tmp_path / "x.xyz")], "a picture must end in")
    monkeypatch.chdir(tmp_path)
    _mistake(tmp_path, capsys, ["mtf", "-o", "x.xyz"], "-o 'x.xyz': a picture must end in")


def test_demo_size_zero(tmp_path, capsys):
    _mistake(tmp_path, capsys, ["demo", "--size", "0", "-o", str(tmp_path / "d")],
             "--size must be at least")


@pytest.mark.parametrize("extra,words", [
    (["--scale", "10"], "--scale needs --dt"),
    (["--scale", "ten", "--dt", "1"], "--scale must be"),
    (["--dt", "-1"], "--dt must be positive"),
    (["--first", "5"], "--first must be in 0..0"),
    # a picture's option without the picture drew nothing and hid its bad value
    (["--plot-limits", "1"], "--plot-limits says what the --plot picture shows"),
    (["--plot-quantity", "vorticity"], "give --plot PICTURE.png too"),
    # --dask on one pair into a .nc file was ignored (the pair ran here), and beside
    # --daemon too; beside --mask it was refused only after the progress bar was drawn
    (["--dask", "local:1"], "one pair into a .nc file runs here: leave --dask out"),
    (["--dask", "local:1", "--daemon", "d.json"], "not both"),
])
def test_bad_sequence_options(tmp_path, capsys, pair, extra, words):
    a, b = pair
    _mistake(tmp_path, capsys, ["piv", str(a), str(b), "-o", str(tmp_path / "r.nc")] + extra,
             words)


def test_scaling_from_the_configuration_file(tmp_path, capsys, pair):
    a, b = pair
    cfg = tmp_path / "exp.toml"
    cfg.write_text('preset = "preview"\n[scaling]\npx_per_mm = 20\ndt = 0.001\n'
                   'origin = [8, 8]\n')
    out = tmp_path / "r.nc"
    assert main(["piv", str(a), str(b), "-o", str(out), "--config", str(cfg), "-q"]) == 0
    with xr.open_dataset(out) as ds:
        np.testing.assert_allclose(ds.x_mm.values, (ds.x.values - 8) / 20)
        assert ds.attrs["dt_s"] == 0.001
        # U = u / (20 px/mm) / 1 ms, in m/s; V = -v (Y up)
        np.testing.assert_allclose(ds.U.values, ds.u.values / 20, rtol=1e-6)
        np.testing.assert_allclose(ds.V.values, -ds.v.values / 20, rtol=1e-6)
    # an option given on the command line wins over the file's key
    out2 = tmp_path / "r2.nc"
    assert main(["piv", str(a), str(b), "-o", str(out2), "--config", str(cfg), "--dt", "0.002",
                 "--origin", "0,0", "-q"]) == 0
    with xr.open_dataset(out2) as ds2, xr.open_dataset(out) as ds:
        assert ds2.attrs["dt_s"] == 0.002 and float(ds2.x_mm[0]) == float(ds.x[0]) / 20
        np.testing.assert_allclose(ds2.U.values, ds.U.values / 2, rtol=1e-6)
    # a bad key: one line naming the file and the key, nothing written
    bad = tmp_path / "bad.toml"
    bad.write_text('preset = "preview"\n[scaling]\npx_per_mm = 20\ndt = 0.001\n'
                   'orign = [8, 8]\n')
    _mistake(tmp_path, capsys, ["piv", str(a), str(b), "-o", str(tmp_path / "r3.nc"),
                                "--config", str(bad)], "scaling has no key(s) orign")
    bad.write_text('preset = "preview"\n[scaling]\npx_per_mm = -20\ndt = 0.001\n')
    _mistake(tmp_path, capsys, ["piv", str(a), str(b), "-o", str(tmp_path / "r3.nc"),
                                "--config", str(bad)], "scaling.px_per_mm must be")


def test_plot_options(tmp_path, capsys, pair):
    import matplotlib.image

    a, b = pair
    base = ["piv", str(a), str(b), "--preset", "preview", "-q"]
    png = tmp_path / "w.png"
    assert main(base + ["-o", str(tmp_path / "w.nc"), "--plot", str(png), "--plot-quantity",
                        "vorticity", "--plot-limits=-0.1,0.1", "--plot-reference", "1",
                        "--plot-arrows", "8", "--scale", "20", "--dt", "1e-3"]) == 0
    assert matplotlib.image.imread(png).ndim == 3
    for extra, words in [
        (["--plot-limits", "1"], "--plot-limits must be VMIN,VMAX"),
        (["--plot-limits", "2,1"], "vmin < vmax"),
        (["--plot-arrows", "1"], "--plot-arrows"),
        (["--plot-axes", "physical"], "--plot-axes physical needs a scaling"),
    ]:
        _mistake(tmp_path, capsys, base + ["-o", str(tmp_path / "x.nc"), "--plot",
                                           str(tmp_path / "x.png")] + extra, words)


def test_sequence_outputs(tmp_path, capsys):
    run = _frames(tmp_path / "run", 2, shape=(64, 64))
    _mistake(tmp_path, capsys, ["piv", str(run), "-o", str(tmp_path / "r.nc")],
             "2 pairs go into a Zarr store")
    (tmp_path / "mine.zarr").mkdir()
    (tmp_path / "mine.zarr" / "keep.txt").write_text("x")
    _mistake(tmp_path, capsys, ["piv", str(run), "-o", str(tmp_path / "mine.zarr")],
             "is a folder that is not a pairs-cl result store")
    _mistake(tmp_path, capsys, ["piv", str(run / "*_a.tif"), str(run / "*_c.tif"),
                                "-o", str(tmp_path / "r.zarr")], "no file matches")


def test_export_never_overwrites_without_force(tmp_path, capsys, pair):
    a, b = pair
    assert main(["piv", str(a), str(b), "-o", str(tmp_path / "r.nc"), "--preset", "preview",
                 "-q"]) == 0
    (tmp_path / "r.csv").write_text("precious")
    _mistake(tmp_path, capsys, ["export", str(tmp_path / "r.nc"), "-o", str(tmp_path / "r.csv")],
             "exists and is not a pairs-cl result")
    _mistake(tmp_path, capsys, ["export", str(tmp_path / "r.nc"), "-o", str(tmp_path / "r.xyz")],
             "cannot tell the format")
    assert main(["export", str(tmp_path / "r.nc"), "-o", str(tmp_path / "r.csv"), "--force",
                 "-q"]) == 0
    assert (tmp_path / "r.csv").read_text().startswith("pair,x,y,u,v")


def test_help_imports_nothing_heavy():
    code = ("import sys, contextlib, io\n"
            "from pairs_cl.cli import main\n"
            "with contextlib.redirect_stdout(io.StringIO()) as out:\n"
            "    try:\n"
            "        main(['--help'])\n"
            "    except SystemExit:\n"
            "        pass\n"
            "heavy = [m for m in ('numpy', 'scipy', 'xarray', 'pyopencl', 'pairs_cl.engine',\n"
            "                     'matplotlib', 'zarr') if m in sys.modules]\n"
            "print(heavy, 'export' in out.getvalue() and 'calibrate' in out.getvalue())\n")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=60)
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "[] True"


def test_background_output_checked(tmp_path, capsys, pair):
    a, b = pair
    _mistake(tmp_path, capsys, ["background", str(a), str(b), "-o", str(a)],
             "is one of the inputs")
    _mistake(tmp_path, capsys, ["background", str(a), str(b), "-o", str(tmp_path / "bg.png")],
             "written as a .tif")
    assert main(["background", str(a), str(b), "-o", str(tmp_path / "bg.tif"), "-q"]) == 0
    assert capsys.readouterr().out == ""
    np.testing.assert_array_equal(tifffile.imread(tmp_path / "bg.tif"),
                                  np.minimum(tifffile.imread(a), tifffile.imread(b)))
    _mistake(tmp_path, capsys, ["background", str(a), str(b), "-o", str(tmp_path / "bg.tif")],
             "--force to replace it")


def test_sequence_with_a_plane_calibration(tmp_path, capsys):
    from pairs_cl import calvi

    run = _frames(tmp_path / "run", 2)
    cam = calvi.PinholeModel([[1000.0, 0, 64], [0, 1000.0, 64], [0, 0, 1]],
                             tvec=[0, 0, 500.0])  # 0.5 mm/px, target Y along the rows
    calvi.save(cam, tmp_path / "cam.json")
    out = tmp_path / "c.zarr"
    assert main(["piv", str(run), "-o", str(out), "--preset", "preview", "--dt", "1e-3",
                 "--calibration", str(tmp_path / "cam.json"), "-q"]) == 0
    ds = open_store(out)
    assert ds.X_mm.dims == ("y", "x") and ds.U.dims == ("t", "y", "x")
    np.testing.assert_allclose(ds.X_mm.values[0], (ds.x.values - 64) * 0.5, atol=1e-9)
    inner = ds.U.isel(x=slice(1, -1), y=slice(1, -1))
    # 1.25 px * 0.5 mm/px / 1 ms = 0.625 m/s (preview preset: within 5 %)
    assert abs(float(inner.mean()) - 0.625) < 0.03
    assert main(["export", str(out), "-o", str(tmp_path / "c.csv"), "-q"]) == 0
    assert (tmp_path / "c.csv").read_text().startswith("pair,x,y,X_mm,Y_mm,u,v")
    assert main(["stats", str(out), "-o", str(tmp_path / "s.nc"), "-q"]) == 0
    calvi.save([cam, cam], tmp_path / "two.json")
    _mistake(tmp_path, capsys, ["piv", str(run), "-o", str(tmp_path / "d.zarr"), "--dt", "1",
                                "--calibration", str(tmp_path / "two.json")],
             "holds 2 cameras")
    _mistake(tmp_path, capsys, ["piv", str(run), "-o", str(tmp_path / "d.zarr"),
                                "--calibration", str(tmp_path / "cam.json")],
             "--calibration needs --dt")
    (tmp_path / "text.json").write_text("not json")
    _mistake(tmp_path, capsys, ["piv", str(run), "-o", str(tmp_path / "d.zarr"), "--dt", "1",
                                "--calibration", str(tmp_path / "text.json")],
             "is not valid JSON")


def test_a_plot_is_replaced_only_if_matplotlib_made_it(tmp_path, capsys, pair):
    a, b = pair
    args = ["piv", str(a), str(b), "-o", str(tmp_path / "r.nc"), "--preset", "preview",
            "--plot", str(tmp_path / "r.png"), "-q"]
    assert main(args) == 0
    assert main(args) == 0  # our own picture: replaced
    (tmp_path / "photo.png").write_bytes(b"\x89PNG\r\n\x1a\n holiday photo")
    _mistake(tmp_path, capsys, args[:-3] + ["--plot", str(tmp_path / "photo.png")],
             "plot")
    assert (tmp_path / "photo.png").read_bytes().endswith(b"holiday photo")


def test_double_frame_tiffs_and_time_resolved_selection(tmp_path, capsys):
    from pairs_cl import synthetic as syn

    dbl = tmp_path / "dbl"
    dbl.mkdir()
    for k in range(2):
        p = syn.make_pair((128, 128), syn.Uniform(-1.0, 0.75), seed=k)
        tifffile.imwrite(dbl / f"shot{k}.tif", np.stack([p.frame_a, p.frame_b]).astype(np.uint16),
                         photometric="minisblack")
    assert main(["piv", str(dbl), "-o", str(tmp_path / "d.zarr"), "--preset", "preview",
                 "-q"]) == 0
    ds = open_store(tmp_path / "d.zarr")
    assert ds.frame_a.values[1].endswith("shot1.tif[0]")
    assert ds.frame_b.values[1].endswith("shot1.tif[1]")
    inner = ds.isel(x=slice(1, -1), y=slice(1, -1))
    # preview preset on 128 px: within 0.1 px of the shift
    assert abs(float(inner.u.mean()) + 1.0) < 0.1 and abs(float(inner.v.mean()) - 0.75) < 0.1
    # a time-resolved run, every second pair from the second
    run = tmp_path / "tr"
    run.mkdir()
    for k in range(6):  # particle images (a blank frame may be refused by the engine)
        frame = syn.make_pair((64, 64), syn.Uniform(0.5, 0.0), seed=10 + k).frame_a
        tifffile.imwrite(run / f"img{k:04d}.tif", frame.astype(np.uint16))
    rc = main(["piv", str(run / "img%04d.tif"), "--pairing", "1-2/2-3", "--first", "1",
               "--step", "2", "-o", str(tmp_path / "t.zarr"), "--preset", "preview", "-q"])
    assert rc == 0
    t = open_store(tmp_path / "t.zarr")
    assert list(t.pair.values) == [1, 3]
    assert [os.path.basename(f) for f in t.frame_a.values] == ["img0001.tif", "img0003.tif"]
    assert [os.path.basename(f) for f in t.frame_b.values] == ["img0002.tif", "img0004.tif"]


def test_the_progress_bar_rate_counts_only_this_runs_pairs():
    """A resumed store (4 of 10 pairs done before): after one new pair in 10 s the bar
    says 10 s a pair and 50 s left, not 2 s a pair (5 pairs "in" 10 s) and 10 s left."""
    from pairs_cl.cli_experiment import PairsBar

    bar = PairsBar(10, "pairs-cl piv")
    try:
        bar.bar.start_t = bar.bar._time() - 10.0
        bar.update(4)  # the first count: the pairs the store already holds
        bar.update(5)
        text = bar.bar.format_meter(**{**bar.bar.format_dict, "elapsed": 10.0})
        assert "5/10" in text and "10.00s/pair" in text and "<00:50" in text, text
    finally:
        bar.close()


@pytest.mark.parametrize("argv, words", [
    (["piv", "{a}", "{b}"], "pairs-cl piv: error: the following arguments are required: "
                            "-o/--output (see pairs-cl piv --help)"),
    (["piv", "{a}", "{b}", "-o", "r.nc", "--pairing", "1-3"], "argument --pairing: invalid "
                                                                "choice: '1-3'"),
    (["piv", "{a}", "{b}", "-o", "r.nc", "--count", "x"], "invalid int value: 'x'"),
    (["export", "r.zarr", "-o", "x.csv", "--format", "xyz"], "invalid choice: 'xyz'"),
    (["nonsense"], "pairs-cl: error: argument COMMAND: invalid choice: 'nonsense'"),
    # an unknown option points at the subcommand's help, which lists its options (the
    # top-level "see pairs-cl --help" lists none of them)
    (["piv", "{a}", "{b}", "-o", "x.nc", "--bogus"], "pairs-cl piv: error: unrecognized "
                                                     "arguments: --bogus (see pairs-cl piv "
                                                     "--help)"),
    (["daemon", "status", "--bogus"], "pairs-cl daemon status: error: unrecognized "
                                      "arguments: --bogus (see pairs-cl daemon status "
                                      "--help)"),
])
def test_a_parser_mistake_is_one_line_not_the_usage(tmp_path, capsys, pair, monkeypatch,
                                                    argv, words):
    """A missing option, a bad choice or number: one line and exit status 2 (argparse's
    usage block of 13 lines came first)."""
    a, b = pair
    monkeypatch.chdir(tmp_path)
    before = _listing(tmp_path)
    with pytest.raises(SystemExit) as e:
        main([w.format(a=a, b=b) for w in argv])
    err = capsys.readouterr().err
    assert e.value.code == 2 and err.count("\n") == 1 and words in err, err
    assert _listing(tmp_path) == before


def test_export_of_something_not_a_result_is_said_plainly(tmp_path, capsys, pair):
    (tmp_path / "other.nc").write_text("not netCDF")
    (tmp_path / "folder").mkdir()
    err = _mistake(tmp_path, capsys, ["export", str(tmp_path / "other.nc"), "-o",
                                      str(tmp_path / "x.csv")], "is not a netCDF-4 file")
    assert "signature" not in err  # HDF5's words
    _mistake(tmp_path, capsys, ["export", str(tmp_path / "folder"), "-o",
                                str(tmp_path / "x.csv")], "is a folder that is not a pairs-cl")


def test_dask_with_a_mask_is_refused_before_any_work(tmp_path, capsys, pair):
    """(It was refused after the progress bar of the pairs was drawn.)"""
    run = _frames(tmp_path / "two", 2, shape=(64, 64))
    _mistake(tmp_path, capsys, ["piv", str(run), "-o", str(tmp_path / "r.zarr"),
                                "--dask", "local:1", "--mask", str(pair[0])],
             "not sent to Dask workers yet")


def test_a_cluster_failure_is_one_line(tmp_path, capsys, pair, monkeypatch):
    """A scheduler without pairs-cl (the task graph cannot be unpickled there) raised
    distributed's multi-line RuntimeError through the CLI: a traceback."""
    import contextlib

    import pairs_cl.cli_experiment as ce
    import pairs_cl.distributed as dist

    def broken(*args, **kw):
        raise RuntimeError("Error during deserialization of the task graph. This "
                           "frequently\noccurs if the Scheduler and Client have different "
                           "environments.")

    monkeypatch.setattr(ce, "dask_client", lambda args: contextlib.nullcontext(None))
    monkeypatch.setattr(dist, "process_sequence_distributed", broken)
    err = _mistake(tmp_path, capsys, ["piv", str(pair[0]), str(pair[1]), "-o",
                                      str(tmp_path / "r.zarr"), "--dask", "tcp://127.0.0.1:1"],
                   "the Dask cluster 'tcp://127.0.0.1:1' failed: Error during "
                   "deserialization of the task graph. This frequently occurs")
    assert "need pairs-cl" in err


def test_dask_local_workers_whatever_holds_port_8787(tmp_path, capsys, pair):
    """``--dask local:N``'s cluster asked for its HTTP server on Dask's default 8787
    (dashboard_address=None does not turn it off): with the port taken it printed
    distributed's "Port 8787 is already in use ..." and an unclosed-socket warning; the
    test suites' clusters, with warnings as errors, failed to start."""
    import socket

    holder = socket.socket()
    try:
        holder.bind(("127.0.0.1", 8787))
        holder.listen()
    except OSError:  # someone holds it already: the same test
        pass
    try:
        code = main(["piv", str(pair[0]), str(pair[1]), "-o", str(tmp_path / "r.zarr"),
                     "--dask", "local:1", "--preset", "preview", "--backend", "numpy"])
    finally:
        holder.close()
    err = capsys.readouterr().err
    assert code == 0, err
    assert "8787" not in err and "warning" not in err, err
    assert open_store(tmp_path / "r.zarr")["done"].values.tolist() == [1]


def test_a_failed_plot_under_force_keeps_the_old_result(tmp_path, capsys, pair, monkeypatch):
    """``piv A B -o r.nc --force --plot r.png`` over an existing r.nc: the new .nc was
    written first and unlinked when the plot failed, so neither the old nor the new
    result was left."""
    import pairs_cl.plot

    a, b = pair
    out, png = tmp_path / "r.nc", tmp_path / "r.png"
    base = ["piv", str(a), str(b), "-o", str(out), "--preset", "preview", "-q"]
    assert main(base) == 0
    old = out.read_bytes()

    def full(*args, **kw):
        raise OSError(28, "No space left on device")

    real = pairs_cl.plot.plot_result
    monkeypatch.setattr(pairs_cl.plot, "plot_result", full)
    assert main(base + ["--force", "--plot", str(png)]) == 2
    assert "No space left on device" in capsys.readouterr().err
    assert out.read_bytes() == old and not png.exists()
    assert _listing(tmp_path) == sorted(["r.nc", "run", "run/run000_a.tif",
                                         "run/run000_b.tif"])  # no temporary file left
    # the control: the plot that works writes both
    monkeypatch.setattr(pairs_cl.plot, "plot_result", real)
    assert main(base + ["--force", "--plot", str(png)]) == 0
    assert png.stat().st_size > 0 and out.exists()
