"""Every export format read back with a library other than ours; readers of peers' files."""

import csv

import meshio
import numpy as np
import pytest
import scipy.io
import xarray as xr

from pairs_cl.errors import ConfigError, InputError
from pairs_cl.export import export, format_for, read_openpiv, read_pairs, read_pivlab
from pairs_cl.units import Scaling, apply_scaling

NY, NX = 4, 5


def _pair(seed=0):
    rng = np.random.default_rng(seed)
    x = 15.5 + 16.0 * np.arange(NX)
    y = 15.5 + 16.0 * np.arange(NY)
    flags = np.zeros((NY, NX), np.uint8)
    flags[1, 2] = 2 | 4  # rejected by the median test and replaced
    flags[3, 0] = 64  # masked
    u = rng.normal(size=(NY, NX)).astype(np.float32)
    v = rng.normal(size=(NY, NX)).astype(np.float32)
    u[3, 0] = v[3, 0] = np.nan
    return xr.Dataset({"u": (("y", "x"), u, {"units": "px"}),
                       "v": (("y", "x"), v, {"units": "px"}),
                       "flags": (("y", "x"), flags),
                       "peak_ratio": (("y", "x"), rng.uniform(1, 3, (NY, NX)).astype(np.float32))},
                      coords={"x": ("x", x, {"units": "px"}), "y": ("y", y, {"units": "px"})})


def _sequence(n=3):
    return xr.concat([_pair(k) for k in range(n)], dim="t").assign_coords(
        pair=("t", np.arange(10, 10 + n)))


def test_tecplot_read_back_by_numpy(tmp_path):
    ds = _sequence(2)
    (path,) = export(ds, tmp_path / "r.dat", "tecplot")
    lines = path.read_text().splitlines()
    assert lines[1] == 'VARIABLES = "x" "y" "u" "v" "flags" "peak_ratio"'
    assert lines[2] == f'ZONE T="pair 10", I={NX}, J={NY}, F=POINT, SOLUTIONTIME=10'
    block = np.loadtxt(lines[3:3 + NX * NY])
    xx, yy = np.meshgrid(ds.x, ds.y)
    np.testing.assert_allclose(block[:, 0], xx.ravel())  # x fastest, as I varies first
    np.testing.assert_allclose(block[:, 1], yy.ravel())
    np.testing.assert_allclose(block[:, 2], ds.u.values[0].ravel(), rtol=1e-6)
    second = np.loadtxt(lines[4 + NX * NY:])
    np.testing.assert_allclose(second[:, 3], ds.v.values[1].ravel(), rtol=1e-6)


def test_pivlab_layout_read_back_by_scipy_and_by_our_reader(tmp_path):
    ds = _sequence(3)
    (path,) = export(ds, tmp_path / "r.mat", "pivlab")
    m = scipy.io.loadmat(path)
    for key in ("x", "y", "u_original", "v_original", "typevector_original", "u_filtered",
                "v_filtered", "typevector_filtered", "u_smoothed", "v_smoothed", "calxy",
                "calu", "calv", "units", "information"):
        assert key in m
    assert m["u_filtered"].shape == (3, 1) and m["u_filtered"][1, 0].shape == (NY, NX)
    np.testing.assert_allclose(m["x"][0, 0][0], ds.x.values + 1)  # 1-based
    tv = m["typevector_filtered"][0, 0]
    assert tv[1, 2] == 2 and tv[3, 0] == 0 and tv[0, 0] == 1
    assert np.isnan(m["u_original"][0, 0][1, 2]) and not np.isnan(m["u_filtered"][0, 0][1, 2])
    back = read_pivlab(path)
    np.testing.assert_allclose(back.x, ds.x)
    np.testing.assert_allclose(back.u.values, ds.u.values, rtol=1e-6)
    np.testing.assert_array_equal(back.flags.values[:, 1, 2], 4)
    # one pair: plain matrices, as PIVlab writes the current frame
    (one,) = export(_pair(), tmp_path / "one.mat", "pivlab")
    assert scipy.io.loadmat(one)["u_filtered"].shape == (NY, NX)
    assert read_pivlab(one).u.dims == ("y", "x")


def test_pairs_layout_one_file_per_pair(tmp_path):
    ds = _sequence(2)
    files = export(ds, tmp_path / "out.mat", "pairs")
    assert [f.name for f in files] == ["out_00010.mat", "out_00011.mat"]
    m = scipy.io.loadmat(files[1])
    assert set(m) >= {"x", "y", "U", "V", "CC", "Info", "SN"}
    np.testing.assert_allclose(m["x"][0], ds.x.values + 0.5)  # pixel-edge coordinates
    np.testing.assert_allclose(m["V"], ds.v.values[1], rtol=1e-6)
    assert m["Info"][1, 2] == 0 and m["Info"][0, 0] == 1
    back = read_pairs(files[1])
    np.testing.assert_allclose(back.y, ds.y)
    np.testing.assert_allclose(back.u, ds.u.values[1], rtol=1e-6)
    assert back.flags.values[1, 2] == 4


@pytest.mark.parametrize("suffix", [".vtk", ".vtu"])
def test_vtk_read_back_by_meshio(tmp_path, suffix, capfd):
    ds = apply_scaling(_pair(), Scaling((10.0, 10.0), 1e-3))
    (path,) = export(ds, tmp_path / f"r{suffix}")
    # nothing on the terminal (legacy ASCII made meshio print "Warning: VTK ASCII files
    # are only meant for debugging." per file, also under -q)
    assert capfd.readouterr().err == ""
    mesh = meshio.read(path)
    xx, yy = np.meshgrid(ds.x_mm, ds.y_mm)
    np.testing.assert_allclose(mesh.points[:, 0], xx.ravel())
    np.testing.assert_allclose(mesh.points[:, 1], yy.ravel())
    np.testing.assert_allclose(mesh.point_data["velocity"][:, 0], ds.U.values.ravel(),
                               rtol=1e-6)
    np.testing.assert_allclose(mesh.point_data["u"], ds.u.values.ravel(), rtol=1e-6)
    assert mesh.cells[0].type == "quad" and len(mesh.cells[0].data) == (NX - 1) * (NY - 1)


def test_openpiv_text_read_back_by_numpy_and_our_reader(tmp_path):
    ds = _pair()
    (path,) = export(ds, tmp_path / "r.txt", "openpiv")
    assert path.read_text().splitlines()[0] == "# x\ty\tu\tv\tflags\tmask"
    table = np.loadtxt(path)
    assert table.shape == (NX * NY, 6)
    np.testing.assert_allclose(table[:, 2], np.nan_to_num(ds.u.values.ravel(), nan=np.nan),
                               rtol=1e-4)  # %.4e: 5 significant digits
    assert table[1 * NX + 2, 4] == 2 and table[3 * NX + 0, 5] == 1
    # OpenPIV's frame (what its windef writes and display_vector_field draws): the top
    # row first, labelled with the largest y; v upwards
    np.testing.assert_allclose(table[:NX, 1], ds.y.values[-1])
    np.testing.assert_allclose(table[:, 3], -ds.v.values.ravel(), rtol=1e-4)
    back = read_openpiv(path)
    np.testing.assert_allclose(back.x, ds.x)
    np.testing.assert_allclose(back.y, ds.y)
    np.testing.assert_allclose(back.v, ds.v, rtol=1e-4)
    assert back.flags.values[1, 2] == 4 and back.flags.values[3, 0] == 64


def _openpiv_save(path, x, y, u, v, flags, mask):
    """openpiv.tools.save (0.26.1) of 2-D arrays: their rows in order, '%.4e', tabs."""
    table = np.column_stack([a.ravel() for a in (x, y, u, v, flags, mask)])
    np.savetxt(path, table, fmt="%.4e", delimiter="\t",
               header="\t".join(("x", "y", "u", "v", "flags", "mask")))


@pytest.mark.parametrize("transformed", [True, False])
def test_openpiv_files_of_either_frame_are_read_on_our_axes(tmp_path, transformed):
    """OpenPIV's windef saves after tools.transform_coordinates (y = y[::-1], v *= -1):
    its v is up and its rows are labelled bottom-up; a field saved before it is on the
    image axes. Both read back as the field itself (the transformed one was read with v
    of the wrong sign and upside down)."""
    ds = _pair()
    x, y = np.meshgrid(ds.x.values, ds.y.values)  # get_coordinates: image axes
    u, v = ds.u.values.astype(float), ds.v.values.astype(float)
    flags = np.zeros_like(u)
    if transformed:  # openpiv.tools.transform_coordinates, as windef.piv calls it
        y, v = y[::-1, :], -v
    _openpiv_save(tmp_path / "f.txt", x, y, u, v, flags, flags)
    back = read_openpiv(tmp_path / "f.txt")
    np.testing.assert_allclose(back.y, ds.y)
    np.testing.assert_allclose(back.u, ds.u, rtol=1e-4)
    np.testing.assert_allclose(back.v, ds.v, rtol=1e-4)
    assert not np.allclose(back.v, -ds.v, rtol=1e-4)  # the control: the sign is seen


def test_every_exporter_marks_the_engines_rejected_vectors(tmp_path):
    # the valid column of each format is pairs_cl.validation.rejected()'s complement:
    # a window without signal (128, NaN with replacement 'none'; 130 with the median test)
    # is not valid, a second-peak substitute (34) is; the flags 128 exported as valid
    # before (OpenPIV flag 0, PaIRS Info 1, PIVlab u_original finite)
    ds = _pair()
    flags = ds.flags.values.copy()
    flags[0, 0], flags[0, 1], flags[0, 3] = 128, 130, 34
    ds["u"].values[0, :2] = ds["v"].values[0, :2] = np.nan
    ds["flags"].values[:] = flags
    (txt,) = export(ds, tmp_path / "r.txt", "openpiv")
    oflags = np.loadtxt(txt)[:, 4].reshape(NY, NX)
    assert list(oflags[0, :4]) == [1, 1, 0, 0] and oflags[1, 2] == 2 and oflags[3, 0] == 0
    (mat,) = export(ds, tmp_path / "p.mat", "pairs")
    info = scipy.io.loadmat(mat)["Info"]
    assert list(info[0, :4]) == [0, 0, 1, 1] and info[1, 2] == 0 and info[3, 0] == 0
    (lab,) = export(ds, tmp_path / "l.mat", "pivlab")
    orig = scipy.io.loadmat(lab)["u_original"]
    assert np.isnan(orig[0, :2]).all() and np.isfinite(orig[0, 2:4]).all()
    assert np.isnan(orig[1, 2]) and np.isnan(orig[3, 0])


def test_csv_read_back_by_the_csv_module(tmp_path):
    ds = _sequence(2)
    (path,) = export(ds, tmp_path / "r.csv")
    with path.open() as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 2 * NX * NY
    assert list(rows[0]) == ["pair", "x", "y", "u", "v", "flags", "peak_ratio"]
    r = rows[NX * NY + NX + 2]  # pair 11, y index 1, x index 2
    assert int(r["pair"]) == 11 and float(r["x"]) == pytest.approx(ds.x.values[2])
    assert float(r["u"]) == pytest.approx(float(ds.u.values[1, 1, 2]), rel=1e-6)


def test_netcdf_read_back_by_xarray(tmp_path):
    ds = _sequence(2)
    (path,) = export(ds, tmp_path / "r.nc")
    with xr.open_dataset(path) as back:
        np.testing.assert_allclose(back.u, ds.u)


def test_format_errors():
    with pytest.raises(ConfigError, match="must be one of"):
        format_for("x.dat", "fortran")
    with pytest.raises(ConfigError, match="must end in .mat"):
        format_for("x.txt", "pivlab")
    with pytest.raises(ConfigError, match="cannot tell the format"):
        format_for("x.mat", None)
    with pytest.raises(ConfigError, match="cannot tell the format"):
        format_for("x.xyz", None)


def test_readers_refuse_foreign_files(tmp_path):
    scipy.io.savemat(tmp_path / "other.mat", {"a": np.ones(3)})
    with pytest.raises(InputError, match="not a PIVlab MAT file"):
        read_pivlab(tmp_path / "other.mat")
    with pytest.raises(InputError, match="not a PaIRS-UniNa result"):
        read_pairs(tmp_path / "other.mat")
    (tmp_path / "bad.txt").write_text("1 2\n3 4\n")
    with pytest.raises(InputError, match="expected columns"):
        read_openpiv(tmp_path / "bad.txt")


@pytest.mark.parametrize("scaled", [False, True])
def test_every_format_of_statistics_writes_the_mean_field_or_refuses(tmp_path, scaled):
    """``pairs-cl export STATS.nc -o x.vtk`` / ``x.txt`` (mean_u, mean_v; no u) was a
    KeyError traceback: vtk and openpiv write the mean field as the velocity, tecplot,
    csv and netcdf every statistic, the MAT layouts of a PIV result refuse in words."""
    from pairs_cl.statistics import sequence_statistics

    fields = [_pair(k) for k in range(3)]
    if scaled:
        fields = [apply_scaling(f, Scaling((10.0, 10.0), 1e-3)) for f in fields]
    st = sequence_statistics(iter(fields))
    a, b = ("mean_U", "mean_V") if scaled else ("mean_u", "mean_v")
    assert "u" not in st and a in st
    for suffix in (".vtk", ".vtu"):
        (path,) = export(st, tmp_path / f"s{suffix}")
        mesh = meshio.read(path)
        np.testing.assert_allclose(mesh.point_data["velocity"][:, 0], st[a].values.ravel(),
                                   rtol=1e-6)
        np.testing.assert_allclose(mesh.point_data["std_" + a[-1]], st["std_" + a[-1]]
                                   .values.ravel(), rtol=1e-6)
    (path,) = export(st, tmp_path / "s.txt")
    table = np.loadtxt(path)
    assert table.shape == (NX * NY, 6)
    # OpenPIV's frame in pixels (v up); in mm and m/s as the statistics' own V
    sign = 1 if scaled else -1
    np.testing.assert_allclose(table[:, 3], sign * st[b].values.ravel(), rtol=1e-4)
    if not scaled:
        back = read_openpiv(path)
        np.testing.assert_allclose(back.u, st.mean_u, rtol=1e-4)
        np.testing.assert_allclose(back.v, st.mean_v, rtol=1e-4)
    # the point masked in every pair has no mean: flagged invalid
    assert table[3 * NX + 0, 4] == 1 and table[0, 4] == 0
    for suffix in (".dat", ".csv"):
        (path,) = export(st, tmp_path / f"s{suffix}")
        assert a in path.read_text().splitlines()[1 if suffix == ".dat" else 0]
    with xr.open_dataset(export(st, tmp_path / "s.nc")[0]) as back:
        np.testing.assert_allclose(back[a], st[a])
    for fmt in ("pivlab", "pairs"):
        with pytest.raises(InputError, match=f"the {fmt} layout needs u and v"):
            export(st, tmp_path / f"{fmt}.mat", fmt)
    with pytest.raises(InputError, match="no velocity field to export"):  # the control
        export(st[["count"]], tmp_path / "c.vtk")


def test_an_openpiv_file_of_one_row_of_vectors_round_trips(tmp_path):
    """The reader told OpenPIV's y-up frame from the image axes by the order of the rows'
    y: of one row it took our (y-up) file for the image axes, and read v upside down."""
    ds = _pair().isel(y=[1])
    (path,) = export(ds, tmp_path / "row.txt")
    assert path.read_text().splitlines()[1] == "# pairs-cl: OpenPIV frame (y up, v up)"
    back = read_openpiv(path)
    np.testing.assert_allclose(back.y, ds.y)
    np.testing.assert_allclose(back.v, ds.v, rtol=1e-4)
    assert not np.allclose(back.v, -ds.v, rtol=1e-4)  # the control: the sign is seen
    # several rows still round-trip, and a file without our line (OpenPIV's) is read by
    # the order of its rows
    (path,) = export(_pair(), tmp_path / "r.txt")
    np.testing.assert_allclose(read_openpiv(path).v, _pair().v, rtol=1e-4)
    lines = path.read_text().splitlines()
    (tmp_path / "theirs.txt").write_text("\n".join([lines[0], *lines[2:]]) + "\n")
    np.testing.assert_allclose(read_openpiv(tmp_path / "theirs.txt").v, _pair().v, rtol=1e-4)
