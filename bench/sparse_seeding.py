"""Sparse seeding: the vortex core and the whole field, with and without the predictor's
sparse-seeding smoothing (``DeformationConfig.sparse_smoothing``, pairs_cl.seeding).

    python bench/sparse_seeding.py [--sizes 512 1024] [--seeds 1 2]
                                   [--rows density-0.005 density-0.01 ...]
                                   [--configs accurate accurate-unsmoothed] [--real pair_4]
                                   [--timing]

* synthetic rows (``pairs_cl.synthetic.CONDITIONS``, a Lamb-Oseen vortex of 8 px peak on a
  60 px core at the centre): RMS of the error vectors' length against the exact field,
  over the vectors within 60 px of the vortex centre ("core") and over those at least
  40 px from the border ("whole", as bench/robustness.py), in the fluid;
* ``--real``: the share of vectors failing the independent normalized median test
  (``tests/_samples.median_outliers``) on OpenPIV's sample pairs, and the share among the
  vectors whose window holds particle images (counted, ``pairs_cl.seeding``);
* ``--timing``: the median of 5 warm runs of each configuration on the 1 MPx
  ``density-0.01`` pair, interleaved.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

from pairs_cl import Engine, seeding, synthetic

_HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(_HERE.parent / "tests"))
sys.path.insert(0, str(_HERE))

import _samples  # noqa: E402
from robustness import config_of  # noqa: E402

CORE = 60.0
MARGIN = 40


def errors(ds, pair, shape):
    """(core RMS, whole RMS) px of a result against the pair's exact field."""
    yy, xx = np.meshgrid(ds.y.values, ds.x.values, indexing="ij")
    tu, tv = pair.truth(xx, yy)
    e2 = (ds.u.values - tu) ** 2 + (ds.v.values - tv) ** 2
    h, w = shape
    core = np.hypot(xx - (w - 1) / 2.0, yy - (h - 1) / 2.0) < CORE
    whole = ((xx >= MARGIN) & (xx <= w - 1 - MARGIN) & (yy >= MARGIN) & (yy <= h - 1 - MARGIN)
             & pair.fluid_at(xx, yy))
    core &= pair.fluid_at(xx, yy)
    return float(np.sqrt(e2[core].mean())), float(np.sqrt(e2[whole].mean()))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[512, 1024])
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--rows", nargs="*", default=["density-0.005", "density-0.01"])
    ap.add_argument("--configs", nargs="+", default=["accurate", "accurate-unsmoothed"])
    ap.add_argument("--real", nargs="*", default=[])
    ap.add_argument("--timing", action="store_true")
    args = ap.parse_args()
    engines = {c: Engine(config_of(c)) for c in args.configs}
    print(f"# load average {os.getloadavg()[0]:.1f}")
    if args.rows:
        print("| row | size | seed | " + " | ".join(f"`{c}` core / whole" for c in engines)
              + " |")
        print("|---" * (3 + len(engines)) + "|")
    for row in args.rows:
        for size in args.sizes:
            for seed in args.seeds:
                pair = synthetic.condition_pair(row, (size, size), seed=seed)
                cells = []
                for e in engines.values():
                    core, whole = errors(e.process(pair.frame_a, pair.frame_b), pair,
                                         (size, size))
                    cells.append(f"{core:.4f} / {whole:.4f}")
                print(f"| {row} | {size} | {seed} | " + " | ".join(cells) + " |", flush=True)
    for name, (a, b) in _samples.available_pairs(args.real):
        counted = seeding.seeding_map(a)
        cells = []
        for e in engines.values():
            ds = e.process(a, b)
            bad = _samples.median_outliers(ds.u.values, ds.v.values)
            grid = e.plan(a.shape).last_grid
            seeded = counted.at(grid) > 0
            cells.append(f"{100 * bad.mean():.2f} % (seeded {100 * bad[seeded].mean():.2f} %)")
        print(f"| {name} | {a.shape[1]}x{a.shape[0]} | - | " + " | ".join(cells) + " |",
              flush=True)
    if args.timing:
        pair = synthetic.condition_pair("density-0.01", (1024, 1024), seed=1)
        times = {c: [] for c in engines}
        for e in engines.values():
            e.process(pair.frame_a, pair.frame_b)
        for _ in range(5):
            for c, e in engines.items():
                t = time.perf_counter()
                e.process(pair.frame_a, pair.frame_b)
                times[c].append(time.perf_counter() - t)
        t0 = time.perf_counter()
        for _ in range(5):
            seeding.seeding_map(pair.frame_a)
        count = (time.perf_counter() - t0) / 5
        print("# 1 MPx, median of 5: " + ", ".join(f"{c} {np.median(t):.3f} s"
                                                  for c, t in times.items())
              + f"; the particle count alone {count * 1e3:.0f} ms")
    print(f"# load average {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
