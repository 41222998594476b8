"""The engine's result as plain arrays (pairs_cl.result_data): its Dataset is the one
``Engine.process`` returns, and the netCDF file it writes without xarray is the file
xarray writes, compared object by object in HDF5 terms and read back through xarray."""

import h5py
import numpy as np
import pytest
import xarray as xr

import pairs_cl
from pairs_cl import synthetic
from pairs_cl.result_data import ResultData


def _pair(size=256):
    return synthetic.condition_pair("clean", (size, size), seed=2)


@pytest.fixture(scope="module")
def results(runtime):
    """(ResultData, Dataset) of one pair per preset: fast (the CLI's light path) and
    accurate (its uncertainty variables are added after the coordinates)."""
    out = {}
    pair = _pair()
    for name in ("fast", "accurate"):
        eng = pairs_cl.Engine(pairs_cl.preset(name), runtime=runtime)
        data = eng.process_data(pair.frame_a, pair.frame_b)
        ds = eng.process(pair.frame_a, pair.frame_b)
        out[name] = data, ds
    return out


def _bits(a: np.ndarray) -> bytes:
    return np.ascontiguousarray(a).tobytes()


def _attr(value, f):
    """An attribute value comparable across files (references as the names they point to)."""
    if isinstance(value, np.ndarray) and value.dtype.kind == "O":
        return [_attr(v, f) for v in value.tolist()]
    if isinstance(value, (list, tuple)):
        return [_attr(v, f) for v in value]
    if isinstance(value, h5py.Reference):
        return ("ref", f[value].name)
    if isinstance(value, np.void):
        return tuple(_attr(v, f) for v in value.tolist())
    if isinstance(value, np.ndarray) and value.dtype.names:
        return [tuple(_attr(v, f) for v in row) for row in value.tolist()]
    if isinstance(value, np.ndarray):
        return (value.dtype.str, value.shape, _bits(value))
    if isinstance(value, np.generic):
        return (value.dtype.str, _bits(np.asarray(value)))
    return (type(value).__name__, value)


def hdf5_description(path) -> list:
    """Every object of the file, in order, with its type, shape, storage, data and
    attributes (their names in order, their values and types)."""
    out = []
    with h5py.File(path, "r") as f:
        out.append(("/", [(k, _attr(v, f)) for k, v in f.attrs.items()]))

        def visit(name, obj):
            entry = [name, type(obj).__name__]
            if isinstance(obj, h5py.Dataset):
                entry += [obj.dtype.str, obj.shape, obj.chunks, obj.compression,
                          obj.shuffle, obj.fletcher32, _bits(np.asarray(obj.fillvalue)),
                          _bits(obj[()])]
            entry.append([(k, _attr(v, f)) for k, v in obj.attrs.items()])
            out.append(tuple(entry))

        f.visititems(visit)
    return out


def _difference(a: list, b: list) -> str | None:
    if len(a) != len(b):
        return f"{len(a)} objects against {len(b)}"
    for x, y in zip(a, b, strict=True):
        if x != y:
            return f"{x[0]}: {str(x)[:300]} != {str(y)[:300]}"
    return None


@pytest.mark.parametrize("name", ["fast", "accurate"])
def test_its_dataset_is_the_engines(results, name):
    data, ds = results[name]
    got, ref = data.to_dataset(), ds.copy()
    got.attrs.pop("seconds")  # the run's time
    ref.attrs.pop("seconds")
    xr.testing.assert_identical(got, ref)
    assert list(got.variables) == list(ref.variables)  # the order too
    assert list(got.attrs) == list(ref.attrs)
    if name == "accurate":
        names = list(got.variables)
        assert "u_std" in names and names.index("u_std") > names.index("y")


@pytest.mark.parametrize("name", ["fast", "accurate"])
def test_its_file_is_xarrays_file(results, name, tmp_path):
    data = results[name][0].copy()
    data.attrs["a_list"] = [1, 2]  # attribute kinds the CLI adds: lists, floats, strings
    data.attrs["dt_s"] = 0.001
    data.attrs.update({"scaling": "", "Conventions": "CF-1.10", "frame_a": "a_0001.tif",
                       "hash_a": "sha256:" + "0" * 64, "note": "µm, 30°"})  # empty, non-ASCII
    ours, theirs = tmp_path / "ours.nc", tmp_path / "theirs.nc"
    data.write_netcdf(ours)
    data.to_dataset().to_netcdf(theirs, engine="h5netcdf")
    assert _difference(hdf5_description(ours), hdf5_description(theirs)) is None
    with xr.open_dataset(ours, engine="h5netcdf") as a, \
            xr.open_dataset(theirs, engine="h5netcdf") as b:
        xr.testing.assert_identical(a.load(), b.load())
    back = pairs_cl.read_result(ours)
    assert _bits(back.u.values) == _bits(data["u"])


def test_the_file_comparison_sees_a_difference(results, tmp_path):
    # the control: one attribute, one fill value or one bit of data changed is seen
    data, _ = results["fast"]
    ref = tmp_path / "ref.nc"
    data.write_netcdf(ref)
    base = hdf5_description(ref)
    for change in ("attr", "fill", "bit"):
        d = data.copy()
        if change == "attr":
            d.attrs["window"] = [32, 33]
        elif change == "fill":
            dims, u, attrs = d.data_vars["u"]
            d["u"] = (dims, u.astype(np.float64), attrs)
        else:
            dims, v, attrs = d.data_vars["v"]
            v = v.copy()
            v.view(np.uint32)[0, 0] ^= 1
            d["v"] = (dims, v, attrs)
        path = tmp_path / f"{change}.nc"
        d.write_netcdf(path)
        assert _difference(hdf5_description(path), base) is not None, change


def test_variables_keep_xarrays_order_and_check_their_shapes():
    x = ("x", np.arange(3.0), {})
    d = ResultData({"u": (("x",), np.zeros(3, np.float32))}, {"x": x})
    d["w"] = ("x", np.ones(3, np.float32), {"units": "px"})
    d["u"] = ("x", np.full(3, 2, np.float32))
    assert [n for n, _ in d.variables()] == ["u", "x", "w"]
    assert list(d.to_dataset().variables) == ["u", "x", "w"]
    assert d.sizes() == {"x": 3}
    with pytest.raises(ValueError, match="dimension 'x'"):
        ResultData({"u": ("x", np.zeros(4))}, {"x": x}).sizes()
    with pytest.raises(ValueError, match="1-D data"):
        ResultData({"u": (("y", "x"), np.zeros(4))}, {})
    with pytest.raises(KeyError):
        d["x"] = ("x", np.zeros(3))
