"""The engine of another commit beside this tree's, pair by pair in one process.

    python bench/engine_before_after.py --rev 92c5341 [--size 1024] [--rounds 9]
                                        [--pairs vortex half-sparse 2image_0 ...]
                                        [--backend opencl|numpy]

The package of commit ``--rev`` is extracted (``git archive``) into a temporary folder as
``pairs_cl_old`` and imported beside ``pairs_cl``; for each preset and pair both engines
are warmed up, then process the same pair alternately, ``--rounds`` times each, old first
in even rounds and new first in odd ones, so that a busy machine's load falls on both
alike.  Prints seconds per pair (best and median; ``cpu``: the process's CPU time, all
its threads, which the load moves less), the load, and whether the two results
are identical (u, v, flags, peak ratio and height, u_std and v_std, bit for bit; where
not, how many vectors differ and by how much).  The old package reads the kernels of this
tree (``pairs_cl.kernels``): compare commits whose kernels agree.

Pairs (``--pairs``, default ``vortex``): ``vortex`` (a synthetic Lamb-Oseen vortex of
``--size`` px), ``half-sparse`` (``tests/test_sparse_window.half_sparse_pair``, 256 px),
``half-seeded`` (``tests/test_texture._half_seeded``: the lower half unseeded, 256 px),
and the real recordings of ``tests/_samples.py`` by name (``2image_0``, ``pair_4``,
``Camera1-0101``, ...).  ``--rounds 0`` only compares the results.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

FIELDS = ("u", "v", "flags", "peak_ratio", "peak_height", "u_std", "v_std")


def extract(rev: str, root: Path) -> None:
    repo = Path(__file__).resolve().parents[1]
    tar = subprocess.run(["git", "-C", str(repo), "archive", rev, "pairs_cl"], check=True,
                         capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", str(root)], input=tar, check=True)
    (root / "pairs_cl").rename(root / "pairs_cl_old")


def load_pair(name: str, size: int):
    """The frames (a, b) of the pair ``name`` (see the module docstring)."""
    from pairs_cl import synthetic

    tests = Path(__file__).resolve().parents[1] / "tests"
    if str(tests) not in sys.path:
        sys.path.insert(0, str(tests))
    if name == "vortex":
        p = synthetic.make_pair((size, size), synthetic.LambOseenVortex(
            (size / 2, size / 2), 60.0, 8.0), seed=2)
        return p.frame_a, p.frame_b
    if name == "half-sparse":
        from test_sparse_window import half_sparse_pair

        return half_sparse_pair(0)
    if name == "half-seeded":
        from test_texture import _half_seeded

        return _half_seeded()
    import _samples

    frames, why = _samples.openpiv_pair(name)
    if frames is None:
        raise SystemExit(f"{name}: {why}")
    return frames


def differences(a, b) -> dict:
    """Per field: 'same', or how many values differ and the largest difference."""
    out = {}
    for k in FIELDS:
        if k not in a or k not in b:
            out[k] = "absent" if k not in a and k not in b else "in one only"
            continue
        x, y = a[k].values, b[k].values
        if np.array_equal(x, y, equal_nan=True):
            out[k] = "same"
            continue
        diff = ~((x == y) | (np.isnan(x) & np.isnan(y))) if x.dtype.kind == "f" else x != y
        big = np.abs(x.astype(np.float64) - y.astype(np.float64))[diff]
        out[k] = f"{int(diff.sum())} differ, max {np.nanmax(big) if big.size else 0:.3g}"
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rev", required=True, help="the commit to compare with")
    ap.add_argument("--size", type=int, default=1024)
    ap.add_argument("--rounds", type=int, default=9)
    ap.add_argument("--presets", nargs="+", default=["accurate", "fast"])
    ap.add_argument("--pairs", nargs="+", default=["vortex"])
    ap.add_argument("--backend", default="opencl", choices=("opencl", "numpy"))
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        extract(args.rev, Path(tmp))
        sys.path.insert(0, tmp)
        import pairs_cl_old

        import pairs_cl

        warnings.simplefilter("ignore")  # quality warnings of the real pairs
        out = {}
        for pair_name in args.pairs:
            a_, b_ = load_pair(pair_name, args.size)
            for name in args.presets:
                old = pairs_cl_old.Engine(pairs_cl_old.preset(name), backend=args.backend)
                new = pairs_cl.Engine(pairs_cl.preset(name), backend=args.backend)
                warm = (old, new, old, new) if args.rounds else ()
                for e in warm:  # programs, plans, buffers
                    e.process(a_, b_)
                t: dict[str, list[float]] = {"old": [], "new": [], "old cpu": [],
                                             "new cpu": []}
                for r in range(args.rounds):
                    order = (("old", old), ("new", new)) if r % 2 == 0 else (("new", new),
                                                                              ("old", old))
                    for label, e in order:
                        t0, c0 = time.perf_counter(), time.process_time()
                        e.process(a_, b_)
                        t[label].append(time.perf_counter() - t0)
                        t[f"{label} cpu"].append(time.process_time() - c0)
                ra, rb = old.process(a_, b_), new.process(a_, b_)
                cell = {k: {"best": round(min(v), 4), "median": round(float(np.median(v)), 4)}
                        for k, v in t.items() if v}
                cell["differences"] = differences(ra, rb)
                cell["identical"] = all(v == "same" for v in cell["differences"].values())
                cell["sparse_window"] = [rb.attrs.get("sparse_window_judged"),
                                         rb.attrs.get("sparse_window_taken")]
                out[f"{pair_name} {name}"] = cell
                print(pair_name, name, json.dumps(cell), f"load {os.getloadavg()[0]:.1f}",
                      flush=True)
        print(json.dumps({"size": args.size, "rounds": args.rounds, "rev": args.rev,
                          "backend": args.backend, "load": round(os.getloadavg()[0], 1),
                          "s_per_pair": out}, indent=1))


if __name__ == "__main__":
    main()
