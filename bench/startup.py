"""Fresh-process start-up of pairs-cl on one 1 MPx pair, kernel cache warm.

Two measurements, each in fresh processes, alternated between the source trees given
(``--tree``, default this checkout) so that a before/after comparison sees the same load:

* the split, in a Python process: ``import pairs_cl.engine``, ``Engine(preset)``, the
  first pair, a later pair (``Engine.process``), and process start to first result
  (interpreter start included: the wall time of the process up to the first result);
* ``pairs-cl piv A B -o R.nc --force --preset P``: the wall time of the whole command
  (process start to the result written).

The PoCL cache is ``POCL_CACHE_DIR`` (default ``~/.cache/pairs-cl/pocl``); one untimed
run per preset and tree warms it first.  Medians over ``--rounds``; the 1-min load
average is printed beside.

    python bench/startup.py --rounds 5
    python bench/startup.py --tree /tmp/old-checkout --tree . --rounds 5
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent

_SPLIT = r"""
import time, sys
t_start = float(sys.argv[2])
t0 = time.perf_counter()
import numpy as np, tifffile
a = tifffile.imread(sys.argv[3]); b = tifffile.imread(sys.argv[4])
t1 = time.perf_counter()
import pairs_cl.engine
from pairs_cl import preset
t2 = time.perf_counter()
engine = pairs_cl.engine.Engine(preset(sys.argv[1]))
t3 = time.perf_counter()
engine.process(a, b)
t4 = time.perf_counter()
wall_first = time.time() - t_start
engine.process(a, b)
t5 = time.perf_counter()
import json
print(json.dumps({"import": t2 - t1, "engine": t3 - t2, "first": t4 - t3, "later": t5 - t4,
                  "to_first": wall_first - (t1 - t0)}))
"""


def _env(tree: Path) -> dict:
    env = dict(os.environ)
    env.setdefault("POCL_CACHE_DIR", str(Path.home() / ".cache" / "pairs-cl" / "pocl"))
    env["PYTHONPATH"] = str(tree)
    return env


def split(tree: Path, preset: str, a: Path, b: Path) -> dict:
    out = subprocess.run([sys.executable, "-c", _SPLIT, preset, repr(time.time()), str(a),
                          str(b)], env=_env(tree), cwd=tree, capture_output=True, text=True,
                         timeout=300, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def cli(tree: Path, preset: str, a: Path, b: Path, out: Path) -> float:
    t = time.perf_counter()
    subprocess.run([sys.executable, "-m", "pairs_cl", "piv", str(a), str(b), "-o", str(out),
                    "--force", "--preset", preset, "-q"], env=_env(tree), cwd=tree,
                   capture_output=True, text=True, timeout=300, check=True)
    return time.perf_counter() - t


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--tree", type=Path, action="append",
                   help="source tree to import pairs_cl from (repeat to compare)")
    p.add_argument("--presets", nargs="+", default=["fast", "accurate"])
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--size", type=int, default=1024)
    args = p.parse_args(argv)
    trees = [t.resolve() for t in (args.tree or [HERE.parent])]
    sys.path.insert(0, str(HERE.parent))
    import tifffile

    from pairs_cl import synthetic

    tmp = Path(tempfile.mkdtemp(prefix="pairs-startup-"))
    pair = synthetic.condition_pair("clean", (args.size, args.size), seed=1)
    a, b = tmp / "a.tif", tmp / "b.tif"
    tifffile.imwrite(a, pair.frame_a)
    tifffile.imwrite(b, pair.frame_b)
    for tree in trees:
        for preset in args.presets:
            split(tree, preset, a, b)  # warm the caches
    rows: dict = {}
    loads = []
    for _ in range(args.rounds):
        for preset in args.presets:
            for tree in trees:
                loads.append(os.getloadavg()[0])
                r = split(tree, preset, a, b)
                r["cli"] = cli(tree, preset, a, b, tmp / "r.nc")
                for k, v in r.items():
                    rows.setdefault((str(tree), preset), {}).setdefault(k, []).append(v)
    print(f"{args.size}x{args.size}, {args.rounds} rounds, 1-min load {min(loads):.1f}-"
          f"{max(loads):.1f} ({os.cpu_count()} cores); medians, s\n")
    print("| tree | preset | import | Engine() | first pair | later pair | "
          "process start to first result | `pairs-cl piv` wall |")
    print("|---|---|---|---|---|---|---|---|")
    for (tree, preset), r in rows.items():
        m = {k: statistics.median(v) for k, v in r.items()}
        print(f"| {Path(tree).name} | {preset} | {m['import']:.2f} | {m['engine']:.2f} | "
              f"{m['first']:.2f} | {m['later']:.2f} | {m['to_first']:.2f} | {m['cli']:.2f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
