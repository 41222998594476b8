"""The engine of another commit beside this tree's, pair by pair in one process.

    python bench/engine_before_after.py --rev 92c5341 [--size 1024] [--rounds 9]

The package of commit ``--rev`` is extracted (``git archive``) into a temporary folder as
``pairs_cl_old`` and imported beside ``pairs_cl``; for each preset both engines are warmed
up, then process the same synthetic pair (Lamb-Oseen vortex) alternately, ``--rounds``
times each, old first in even rounds and new first in odd ones, so that a busy machine's
load falls on both alike.  Prints seconds per pair (best and median) and whether the two
results are identical (u, v, flags, peak ratio and height, bit for bit).  The old package
reads the kernels of this tree (``pairs_cl.kernels``): compare commits whose kernels agree.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def extract(rev: str, root: Path) -> None:
    repo = Path(__file__).resolve().parents[1]
    tar = subprocess.run(["git", "-C", str(repo), "archive", rev, "pairs_cl"], check=True,
                         capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", str(root)], input=tar, check=True)
    (root / "pairs_cl").rename(root / "pairs_cl_old")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rev", required=True, help="the commit to compare with")
    ap.add_argument("--size", type=int, default=1024)
    ap.add_argument("--rounds", type=int, default=9)
    ap.add_argument("--presets", nargs="+", default=["accurate", "fast"])
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        extract(args.rev, Path(tmp))
        sys.path.insert(0, tmp)
        import pairs_cl_old

        import pairs_cl
        from pairs_cl import synthetic

        n = args.size
        pair = synthetic.make_pair((n, n), synthetic.LambOseenVortex((n / 2, n / 2), 60.0, 8.0),
                                   seed=2)
        out = {}
        for name in args.presets:
            old = pairs_cl_old.Engine(pairs_cl_old.preset(name))
            new = pairs_cl.Engine(pairs_cl.preset(name))
            for e in (old, new, old, new):  # warm-up: programs, plans, buffers
                e.process(pair.frame_a, pair.frame_b)
            t: dict[str, list[float]] = {"old": [], "new": []}
            for r in range(args.rounds):
                order = (("old", old), ("new", new)) if r % 2 == 0 else (("new", new),
                                                                          ("old", old))
                for label, e in order:
                    t0 = time.perf_counter()
                    e.process(pair.frame_a, pair.frame_b)
                    t[label].append(time.perf_counter() - t0)
            a, b = old.process(pair.frame_a, pair.frame_b), new.process(pair.frame_a,
                                                                         pair.frame_b)
            same = all(np.array_equal(a[k].values, b[k].values, equal_nan=True)
                       for k in ("u", "v", "flags", "peak_ratio", "peak_height"))
            out[name] = {k: {"best": round(min(v), 4), "median": round(float(np.median(v)), 4)}
                         for k, v in t.items()}
            out[name]["identical"] = same
        print(json.dumps({"size": n, "rounds": args.rounds, "rev": args.rev,
                          "load": round(os.getloadavg()[0], 1), "s_per_pair": out}, indent=1))


if __name__ == "__main__":
    main()
