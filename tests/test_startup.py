"""Start-up guards (issue 14): what a plain ``piv`` imports.

The fresh-process latency of ``pairs-cl piv`` is mostly imports; these tests keep the
modules a plain pair does not need off its path (numbers in bench/README.md,
``bench/startup.py``).  They check ``sys.modules`` in a fresh interpreter, not times.
"""

import json
import subprocess
import sys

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
