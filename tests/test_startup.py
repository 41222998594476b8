"""Start-up guards (issue 14): what a plain ``piv`` imports.

The fresh-process latency of ``pairs-cl piv`` is mostly imports; these tests keep the
modules a plain pair does not need off its path (numbers in bench/README.md,
``bench/startup.py``).  They check ``sys.modules`` in a fresh interpreter, not times.
"""

import json
import subprocess
import sys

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


# -- the opt-in binary cache of programs (pairs_cl.program_cache) ---------------------------
def _median(rt):
    return rt.program("median.cl", {"PAIRS_FP64": 1, "R": 1})


def test_program_cache_is_off_unless_asked(monkeypatch):
    from pairs_cl.runtime import Runtime

    monkeypatch.delenv("PAIRS_CL_PROGRAM_CACHE", raising=False)
    assert Runtime()._program_cache is None
    monkeypatch.setenv("PAIRS_CL_PROGRAM_CACHE", "off")
    assert Runtime()._program_cache is None


def test_program_cache_builds_from_the_binary_and_survives_a_bad_one(monkeypatch, tmp_path):
    from pairs_cl.runtime import Runtime

    monkeypatch.setenv("PAIRS_CL_PROGRAM_CACHE", str(tmp_path))
    first = Runtime()
    if first._program_cache is None:  # not PoCL: the cache is not used there
        pytest.skip("the program cache is used on PoCL only")
    names = sorted(k.function_name for k in _median(first).all_kernels())
    files = list(tmp_path.glob("*.bin"))
    assert len(files) == 1 and files[0].stat().st_size > 0

    second = Runtime()
    monkeypatch.setattr(Runtime, "_build", lambda *a: (_ for _ in ()).throw(
        AssertionError("built from source although the binary was there")))
    assert sorted(k.function_name for k in _median(second).all_kernels()) == names
    monkeypatch.undo()

    monkeypatch.setenv("PAIRS_CL_PROGRAM_CACHE", str(tmp_path))
    files[0].write_bytes(b"not a binary")  # refused -> rebuilt from source and replaced
    third = Runtime()
    assert sorted(k.function_name for k in _median(third).all_kernels()) == names
    assert files[0].read_bytes() != b"not a binary"
