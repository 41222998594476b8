"""Fresh-process start-up of ``pairs-cl piv`` on one 1 MPx pair, kernel cache warm.

Fresh processes, alternated between the source trees given (``--tree``, default this
checkout) so that a before/after comparison sees the same load:

* **the command** ``pairs-cl piv A B -o R.nc --force --preset P -q`` (``pairs_cl.cli.main``
  in a fresh interpreter): process start to the first result (the engine's return), to
  the result written (``main`` returned), the whole wall time of the process (its exit
  included), and the CPU time it used (user + system, all its threads: the work done,
  which the machine's load changes less than the wall time);
* **the floor** (``--floor``): the same work in one fresh process, step by step, each
  step timed on its own (interpreter start, numpy, the package, pyopencl, the OpenCL
  context, the frames read, the first pair (program builds), a later pair, h5netcdf, the
  file written).

The PoCL cache is ``POCL_CACHE_DIR`` (default ``~/.cache/pairs-cl/pocl``) and the
program-binary cache its default; three untimed runs per preset and tree warm both
(``pairs_cl/program_cache.py`` keeps a binary from a program's second build).  Medians
and bests over ``--rounds``; the 1-min load average is printed beside.

Bytecode: where ``PYTHONDONTWRITEBYTECODE`` is set (it is on the development machine),
every fresh process compiles the package's sources again: 0.1-0.15 s of a fresh
``accurate`` pair on 2 busy cores.  An installed package has its ``.pyc`` files (pip
compiles them at install), so ``--bytecode`` runs the processes as a user's would: with
the bytecode written by the warm-up runs, under a folder of the run's own
(``PYTHONPYCACHEPREFIX``: the source tree stays clean).

    python bench/startup.py --rounds 5
    python bench/startup.py --tree /tmp/old-checkout --tree . --rounds 5
    python bench/startup.py --floor --rounds 5
    python bench/startup.py --bytecode --presets accurate --rounds 7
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

# the CLI with the time of the engine's first return noted (process_data, or process in
# trees without it)
_CLI = r"""
import sys, time
t_start = float(sys.argv[1])
marks = {}
import pairs_cl.engine as eng
for name in ("process_data", "process"):
    orig = getattr(eng.Engine, name, None)
    if orig is None:
        continue
    def wrap(self, *a, _orig=orig, **k):
        out = _orig(self, *a, **k)
        marks.setdefault("to_result", time.time() - t_start)
        return out
    setattr(eng.Engine, name, wrap)
from pairs_cl.cli import main
rc = main(sys.argv[2:])
marks["to_written"] = time.time() - t_start
import json
print(json.dumps(marks))
sys.exit(rc)
"""

# the same work, one step at a time (process start, then each step's own time)
_FLOOR = r"""
import sys, time
t_start = float(sys.argv[1]); preset, a_path, b_path, out = sys.argv[2:6]
steps = [("interpreter start", time.time() - t_start)]
t = time.perf_counter()
def step(name):
    global t
    now = time.perf_counter(); steps.append((name, now - t)); t = now
import numpy
step("import numpy")
import pairs_cl.cli, pairs_cl.cli_experiment, pairs_cl.engine, pairs_cl.sequence, pairs_cl.batch
from pairs_cl import preset as get_preset
config = get_preset(preset)
step("import pairs_cl (cli, engine), the preset")
import pyopencl
step("import pyopencl")
from pairs_cl.runtime import Runtime
rt = Runtime()
step("OpenCL context (PoCL)")
from pairs_cl.images import read_image
a, b = read_image(a_path), read_image(b_path)
step("read both frames (tifffile)")
engine = pairs_cl.engine.Engine(config, runtime=rt)
data = engine.process_data(a, b)
step("first pair (program builds, first launches)")
data = engine.process_data(a, b)
step("a later pair (the computing itself)")
import h5netcdf
step("import h5netcdf (h5py)")
data.write_netcdf(out)
step("write the netCDF file")
import json
print(json.dumps(steps))
"""


#: set by --bytecode: the folder the fresh processes keep their bytecode in
_PYCACHE: Path | None = None


def _env(tree: Path) -> dict:
    env = dict(os.environ)
    env.setdefault("POCL_CACHE_DIR", str(Path.home() / ".cache" / "pairs-cl" / "pocl"))
    env["PYTHONPATH"] = str(tree)
    if _PYCACHE is not None:  # as an installed package: its sources compiled once
        env.pop("PYTHONDONTWRITEBYTECODE", None)
        env["PYTHONPYCACHEPREFIX"] = str(_PYCACHE)
    return env


def cli(tree: Path, preset: str, a: Path, b: Path, out: Path) -> dict:
    import resource

    args = ["piv", str(a), str(b), "-o", str(out), "--force", "--preset", preset, "-q"]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    res = subprocess.run([sys.executable, "-c", _CLI, repr(time.time()), *args],
                         env=_env(tree), cwd=tree, capture_output=True, text=True,
                         timeout=300, check=True)
    wall = time.perf_counter() - t
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    marks = json.loads(res.stdout.strip().splitlines()[-1])
    return {**marks, "wall": wall, "cpu": cpu}


def floor(tree: Path, preset: str, a: Path, b: Path, out: Path) -> list:
    res = subprocess.run([sys.executable, "-c", _FLOOR, repr(time.time()), preset, str(a),
                          str(b), str(out)], env=_env(tree), cwd=tree, capture_output=True,
                         text=True, timeout=300, check=True)
    return json.loads(res.stdout.strip().splitlines()[-1])


def _pair(size: int, tmp: Path) -> tuple[Path, Path]:
    import tifffile

    from pairs_cl import synthetic

    pair = synthetic.condition_pair("clean", (size, size), seed=1)
    a, b = tmp / "a.tif", tmp / "b.tif"
    tifffile.imwrite(a, pair.frame_a)
    tifffile.imwrite(b, pair.frame_b)
    return a, b


def _bytecode_default() -> str:
    return ("compiled in every process (PYTHONDONTWRITEBYTECODE)"
            if os.environ.get("PYTHONDONTWRITEBYTECODE") else "as the environment has it")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--tree", type=Path, action="append",
                   help="source tree to import pairs_cl from (repeat to compare)")
    p.add_argument("--presets", nargs="+", default=["fast", "accurate"])
    p.add_argument("--rounds", type=int, default=5)
    p.add_argument("--size", type=int, default=1024)
    p.add_argument("--floor", action="store_true", help="the floor, step by step")
    p.add_argument("--bytecode", action="store_true",
                   help="keep the compiled bytecode between the processes, as an installed "
                        "package has it (see the module docstring)")
    args = p.parse_args(argv)
    trees = [t.resolve() for t in (args.tree or [HERE.parent])]
    sys.path.insert(0, str(HERE.parent))
    tmp = Path(tempfile.mkdtemp(prefix="pairs-startup-"))
    global _PYCACHE
    _PYCACHE = tmp / "pycache" if args.bytecode else None
    a, b = _pair(args.size, tmp)
    out = tmp / "r.nc"
    for tree in trees:
        for preset in args.presets:
            for _ in range(3):  # warm PoCL's cache and the program binaries
                cli(tree, preset, a, b, out)
    rows: dict = {}
    loads = []
    for _ in range(args.rounds):
        for preset in args.presets:
            for tree in trees:
                loads.append(os.getloadavg()[0])
                if args.floor:
                    for name, s in floor(tree, preset, a, b, out):
                        rows.setdefault((str(tree), preset), {}).setdefault(name, []).append(s)
                else:
                    for k, v in cli(tree, preset, a, b, out).items():
                        rows.setdefault((str(tree), preset), {}).setdefault(k, []).append(v)
    print(f"{args.size}x{args.size}, {args.rounds} fresh processes each, 1-min load "
          f"{min(loads):.1f}-{max(loads):.1f} ({os.cpu_count()} cores); bytecode "
          f"{'kept' if args.bytecode else _bytecode_default()}; median (best), s\n")
    if args.floor:
        for (tree, preset), r in rows.items():
            print(f"{Path(tree).name}, {preset}:\n\n| step | median (best), s |\n|---|---|")
            total = 0.0
            for name, v in r.items():
                total += statistics.median(v)
                print(f"| {name} | {statistics.median(v):.3f} ({min(v):.3f}) |")
            print(f"| sum of the medians | {total:.2f} |\n")
        return 0
    print("| tree | preset | process start to first result | to the result written | "
          "`pairs-cl piv` wall (exit included) | CPU time (all threads) |")
    print("|---|---|---|---|---|---|")
    for (tree, preset), r in rows.items():
        cells = " | ".join(f"{statistics.median(r[k]):.2f} ({min(r[k]):.2f})"
                           for k in ("to_result", "to_written", "wall", "cpu"))
        print(f"| {Path(tree).name} | {preset} | {cells} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
