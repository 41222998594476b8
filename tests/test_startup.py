"""Start-up guards (issue 14): what a plain ``piv`` imports.

The fresh-process latency of ``pairs-cl piv`` is mostly imports; these tests keep the
modules a plain pair does not need off its path (numbers in bench/README.md,
``bench/startup.py``).  They check ``sys.modules`` in a fresh interpreter, not times.
"""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

# not needed by the engine's import, nor by a pair processed through it
NEVER = ("scipy.signal", "scipy.stats", "scipy.interpolate", "scipy.optimize", "matplotlib",
         "zarr", "tqdm")
# built or used only where the result is built / written, or for other commands
NOT_AT_IMPORT = NEVER + ("scipy.ndimage", "xarray", "pandas", "dask", "distributed", "pyopencl")

_CODE = """
import json, sys
import pairs_cl.engine
at_import = sorted(m for m in {names!r} if m in sys.modules)
import numpy as np
from pairs_cl import preset, synthetic
p = synthetic.condition_pair("clean", (256, 256), seed=1)
ds = pairs_cl.engine.Engine(preset("fast")).process(p.frame_a, p.frame_b)
after_pair = sorted(m for m in {never!r} if m in sys.modules)
print(json.dumps({{"import": at_import, "pair": after_pair, "n": int(ds.u.size),
                  "finite": bool(np.isfinite(ds.u.values).all())}}))
"""


def test_engine_import_and_a_pair_stay_off_heavy_modules():
    code = _CODE.format(names=NOT_AT_IMPORT, never=NEVER)
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=180)
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout.strip().splitlines()[-1])
    assert out["n"] > 0 and out["finite"]  # the pair really ran
    assert out["import"] == [], f"import pairs_cl.engine imported {out['import']}"
    assert out["pair"] == [], f"one pair through the Engine imported {out['pair']}"


# -- pairs-cl piv on one pair: no xarray (nor the pandas and dask it imports), no scipy --------
CLI_NEVER = NEVER + ("scipy", "xarray", "pandas", "dask", "distributed", "netCDF4")

_CLI = """
import json, sys
from pairs_cl.cli import main
rc = main(["piv", {a!r}, {b!r}, "-o", {out!r}, "--preset", {name!r}, "-q"])
print(json.dumps({{"rc": rc, "loaded": sorted(m for m in {never!r} if m in sys.modules)}}))
"""


@pytest.mark.parametrize("name,shape", [("fast", (15, 15)), ("accurate", (29, 29))])
def test_cli_pair_writes_its_result_without_xarray_or_scipy(tmp_path, name, shape):
    import tifffile

    from pairs_cl import read_result, synthetic

    p = synthetic.condition_pair("clean", (256, 256), seed=1)
    a, b, out = tmp_path / "a.tif", tmp_path / "b.tif", tmp_path / "r.nc"
    tifffile.imwrite(a, p.frame_a)
    tifffile.imwrite(b, p.frame_b)
    code = _CLI.format(a=str(a), b=str(b), out=str(out), name=name, never=CLI_NEVER)
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=180)
    assert res.returncode == 0, res.stderr
    got = json.loads(res.stdout.strip().splitlines()[-1])
    assert got["rc"] == 0
    assert got["loaded"] == [], f"pairs-cl piv ({name}, one pair) imported {got['loaded']}"
    ds = read_result(out)  # and the file is a whole result
    assert ds.u.shape == shape and np.isfinite(ds.u.values).all()
    assert ds.attrs["Conventions"] == "CF-1.10" and ds.attrs["hash_a"].startswith("sha256:")


# -- the binary cache of programs (pairs_cl.program_cache) ------------------------------------
def _median(rt):
    return rt.program("median.cl", {"PAIRS_FP64": 1, "R": 1})


def _kernels(prog):
    return sorted(k.function_name for k in prog.all_kernels())


def _no_source_builds(monkeypatch):
    from pairs_cl.runtime import Runtime

    monkeypatch.setattr(Runtime, "_build", lambda *a: (_ for _ in ()).throw(
        AssertionError("built from source although the binary was there")))


@pytest.fixture
def cache_dir(monkeypatch, tmp_path):
    from pairs_cl.runtime import Runtime

    monkeypatch.setenv("PAIRS_CL_PROGRAM_CACHE", str(tmp_path))
    if Runtime()._program_cache is None:  # not PoCL: the cache is not used there
        pytest.skip("the program cache is used on PoCL only")
    return tmp_path


def test_program_cache_is_on_unless_off(monkeypatch, tmp_path):
    from pairs_cl.runtime import Runtime

    monkeypatch.delenv("PAIRS_CL_PROGRAM_CACHE", raising=False)
    rt = Runtime()
    if not rt.is_pocl:
        assert rt._program_cache is None
        pytest.skip("the program cache is used on PoCL only")
    assert rt._program_cache.directory == Path.home() / ".cache" / "pairs-cl" / "programs"
    monkeypatch.setenv("PAIRS_CL_PROGRAM_CACHE", "off")
    assert Runtime()._program_cache is None
    monkeypatch.setenv("PAIRS_CL_PROGRAM_CACHE", str(tmp_path))
    assert Runtime()._program_cache.directory == tmp_path


def test_a_binary_is_kept_from_the_second_build_and_used_from_the_third(cache_dir,
                                                                         monkeypatch):
    from pairs_cl.runtime import Runtime

    names = _kernels(_median(Runtime()))  # 1st: a marker only (no fill cost)
    assert [f.suffix for f in cache_dir.iterdir()] == [".seen"]
    assert _kernels(_median(Runtime())) == names  # 2nd: the binary is kept
    assert [f.suffix for f in cache_dir.iterdir()] == [".bin"]
    _no_source_builds(monkeypatch)
    assert _kernels(_median(Runtime())) == names  # 3rd: from it


@pytest.mark.parametrize("damage", ["garbage", "truncated", "refused", "empty"])
def test_a_corrupt_or_refused_binary_is_rebuilt_and_replaced(cache_dir, damage):
    from pairs_cl.program_cache import ProgramCache
    from pairs_cl.runtime import Runtime

    names = _kernels(_median(Runtime()))
    _median(Runtime())
    (path,) = cache_dir.glob("*.bin")
    good = path.read_bytes()
    key = path.stem
    if damage == "garbage":
        path.write_bytes(b"not a binary")
    elif damage == "truncated":
        path.write_bytes(good[: len(good) // 2])
    elif damage == "empty":
        path.write_bytes(b"")
    else:  # a whole file of this cache whose binary the driver refuses
        ProgramCache(cache_dir).store(key, b"\x00" * 4096)
        assert ProgramCache(cache_dir).load(key) == b"\x00" * 4096
    assert _kernels(_median(Runtime())) == names  # built from source, no error
    assert ProgramCache(cache_dir).load(key) is not None  # and replaced by a good one
    assert path.read_bytes() == good


def test_results_from_binaries_are_bit_identical(cache_dir, monkeypatch):
    from pairs_cl import preset, synthetic
    from pairs_cl.engine import Engine
    from pairs_cl.runtime import Runtime

    p = synthetic.condition_pair("gradient", (256, 256), seed=4)

    def run(rt):
        data = Engine(preset("fast"), runtime=rt).process_data(p.frame_a, p.frame_b)
        return {k: data[k].tobytes() for k in ("u", "v", "flags", "peak_ratio")}

    monkeypatch.setenv("PAIRS_CL_PROGRAM_CACHE", "off")
    from_source = run(Runtime())
    monkeypatch.setenv("PAIRS_CL_PROGRAM_CACHE", str(cache_dir))
    run(Runtime())
    run(Runtime())  # the binaries kept
    assert len(list(cache_dir.glob("*.bin"))) >= 5
    _no_source_builds(monkeypatch)
    assert run(Runtime()) == from_source


def test_the_key_names_source_options_and_compiler(tmp_path):
    from pairs_cl.program_cache import ProgramCache

    k = ProgramCache.key
    base = k("src", ["-DA=1"], "pocl 7")
    assert len({base, k("src ", ["-DA=1"], "pocl 7"), k("src", ["-DA=2"], "pocl 7"),
                k("src", ["-DA=1"], "pocl 8")}) == 4
    assert k("src", ["-DA=1"], "pocl 7") == base


def test_the_least_recently_used_binaries_go_past_the_size_limit(tmp_path):
    import os

    from pairs_cl.program_cache import ProgramCache

    cache = ProgramCache(tmp_path, max_bytes=3300)  # three files of 1000 B and a header
    for i, key in enumerate(("a", "b", "c")):
        cache.store(key, bytes([i + 1]) * 1000)
        os.utime(tmp_path / f"{key}.bin", (1000 + i, 1000 + i))
    cache.load("a")  # used: now the most recent
    (tmp_path / "old.seen").touch()
    os.utime(tmp_path / "old.seen", (1000, 1000))  # a key built once, long ago
    (tmp_path / "new.seen").touch()
    cache.store("d", b"\x04" * 1000)
    assert sorted(p.stem for p in tmp_path.glob("*.bin")) == ["a", "c", "d"]
    assert sorted(p.stem for p in tmp_path.glob("*.seen")) == ["new"]


def test_a_killed_writers_temporary_file_is_removed_a_fresh_one_is_not(tmp_path):
    """A process killed mid-write left ``.KEY.bin.XXXXXXXX.part``: the next store removes
    it once it is over an hour old; one being written now (fresh) stays."""
    import os

    from pairs_cl.program_cache import ProgramCache

    stale, fresh = tmp_path / ".a.bin.0badc0de.part", tmp_path / ".b.bin.12345678.part"
    for p in (stale, fresh):
        p.write_bytes(b"x" * 100)
    os.utime(stale, (1000, 1000))
    ProgramCache(tmp_path).store("c", b"\x01" * 100)
    assert not stale.exists() and fresh.exists()
    assert (tmp_path / "c.bin").exists()


# -- the B-spline presets, the uncertainty and the Wiener filter: no scipy in the pair -----
_HOST = """
import json, sys
from pairs_cl import preset, synthetic
from pairs_cl.engine import Engine
p = synthetic.condition_pair("clean", (256, 256), seed=1)
before = {{m for m in sys.modules if m.startswith("scipy.")}}  # synthetic: scipy.special
Engine(preset({name!r})).process_data(p.frame_a, p.frame_b)
print(json.dumps(sorted(m for m in ("scipy.ndimage", "scipy.fft", "scipy.sparse",
                                    "scipy.signal") if m in sys.modules and m not in before)))
"""


@pytest.mark.parametrize("name,expected", [
    ("standard", []), ("high-resolution", []),
    # accurate's per-vector uncertainty and Wiener filter: pairs_cl.gridfilters
    ("accurate", []),
    # the control: the adaptive windows' sizing still uses scipy.ndimage
    ("adaptive", ["scipy.ndimage"])])
def test_the_bspline_predictors_and_velocity_average_import_no_scipy(name, expected):
    res = subprocess.run([sys.executable, "-c", _HOST.format(name=name)],
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    assert json.loads(res.stdout.strip().splitlines()[-1]) == expected
