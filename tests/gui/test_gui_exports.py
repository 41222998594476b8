"""Exports from the Vis tab (the presenter, no display): every format reads back."""

from __future__ import annotations

import csv
import io

import numpy as np
import pytest
import xarray as xr

from pairs_cl.errors import InputError
from pairs_cl.export import read_openpiv, read_pivlab
from pairs_cl.gui_tk.exports import EXPORTS, export_job, export_pair
from pairs_cl.result import write_result


def _ds(shift=1.5):
    y, x = np.arange(8.0, 40, 8), np.arange(8.0, 56, 8)
    u = (shift + 0.1 * x[None, :] + 0 * y[:, None]).astype(np.float32)
    v = (-0.5 + 0.05 * y[:, None] + 0 * x[None, :]).astype(np.float32)
    return xr.Dataset({"u": (("y", "x"), u), "v": (("y", "x"), v),
                       "flags": (("y", "x"), np.zeros(u.shape, np.uint8)),
                       "peak_ratio": (("y", "x"), np.full(u.shape, 2.0, np.float32))},
                      coords={"x": x, "y": y}, attrs={"config": "{}"})


@pytest.mark.parametrize("label", sorted(EXPORTS))
def test_every_offered_format_is_written(tmp_path, label):
    files = export_pair(_ds(), tmp_path / "out", label)
    assert files and all(f.stat().st_size > 100 for f in files)
    assert files[0].suffix == EXPORTS[label][1]


def test_csv_pivlab_openpiv_read_back_the_values(tmp_path):
    ds = _ds()
    (f,) = export_pair(ds, tmp_path / "r.csv", "CSV (.csv)")
    rows = list(csv.DictReader(io.StringIO(f.read_text())))
    assert len(rows) == ds.u.size
    u = np.array([float(r["u"]) for r in rows]).reshape(ds.u.shape)
    assert np.allclose(u, ds.u.values, atol=1e-5)
    (m,) = export_pair(ds, tmp_path / "r.mat", "MATLAB, PIVlab layout (.mat)")
    back = read_pivlab(m)
    assert np.allclose(back.u.values, ds.u.values, atol=1e-5)
    (t,) = export_pair(ds, tmp_path / "r.txt", "OpenPIV text (.txt)")
    assert np.allclose(read_openpiv(t).v.values, ds.v.values, atol=1e-5)


def test_physical_units_when_scale_and_dt_are_set(tmp_path):
    (f,) = export_pair(_ds(), tmp_path / "r.csv", "CSV (.csv)", px_per_mm=10.0, dt_s=1e-3)
    rows = list(csv.DictReader(io.StringIO(f.read_text())))
    assert {"X_mm", "Y_mm", "U", "V"} <= set(rows[0])
    # U = u / (px/mm) / dt * 1e-3 m/s
    assert float(rows[0]["U"]) == pytest.approx(float(rows[0]["u"]) / 10 / 1e-3 * 1e-3,
                                                rel=1e-5)
    (g,) = export_pair(_ds(), tmp_path / "p.csv", "CSV (.csv)", px_per_mm=10.0)  # no dt
    assert "U" not in next(csv.DictReader(io.StringIO(g.read_text())))


def test_a_job_s_pairs_each_to_a_numbered_file(tmp_path):
    run = tmp_path / "run_001"
    run.mkdir()
    for i in (0, 1, 3):
        write_result(_ds(shift=i), run / f"pair_{i:05d}.nc")
    files = export_job(run, tmp_path / "all.dat", "Tecplot (.dat)")
    assert [p.name for p in files] == ["all_00000.dat", "all_00001.dat", "all_00003.dat"]
    assert files[1].read_text().startswith(files[0].read_text()[:20])  # same header
    assert files[0].read_text() != files[1].read_text()  # the pairs' own values
    with pytest.raises(InputError, match="holds no pair_NNNNN.nc"):
        export_job(tmp_path / "empty", tmp_path / "x.csv", "CSV (.csv)")


def test_exports_load_neither_the_engine_nor_a_backend(tmp_path):
    import subprocess
    import sys

    code = ("import sys\n"
            "import numpy as np, xarray as xr\n"
            "from pairs_cl.gui_tk.exports import EXPORTS, export_pair\n"
            "ds = xr.Dataset({'u': (('y', 'x'), np.ones((3, 4), 'f4')),"
            " 'v': (('y', 'x'), np.zeros((3, 4), 'f4')),"
            " 'flags': (('y', 'x'), np.zeros((3, 4), 'u1'))},"
            " coords={'x': np.arange(4.0), 'y': np.arange(3.0)})\n"
            f"for label in EXPORTS: export_pair(ds, {str(tmp_path / 'o')!r}, label)\n"
            "bad = [m for m in sys.modules if m.split('.')[0] == 'pyopencl' or m in"
            " ('pairs_cl.engine', 'pairs_cl._backend_opencl', 'pairs_cl._backend_numpy',"
            " 'pairs_cl.runtime', 'pairs_cl.backend')]\n"
            "print('BAD', bad)\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       timeout=180)
    assert r.returncode == 0, r.stderr
    assert "BAD []" in r.stdout, r.stdout
    assert len(list(tmp_path.iterdir())) >= len(set(v[1] for v in EXPORTS.values()))
