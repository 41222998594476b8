"""``accurate`` with and without its final sweeps of the median test on the synthetic
conditions (issue 13, a benchmark): the interior RMS error (px) of both, in one run.

    python bench/sweep_check.py [--size 1024] [--seed 1] [--rows clean snr-5 ...]

The rows are those the final sweeps were checked on (docs/presets.md, "The final
sweeps"); the error is ``bench/robustness.py``'s (vectors >= 40 px from the border).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
import warnings
from pathlib import Path

import numpy as np

import pairs_cl
from pairs_cl import synthetic

sys.path.insert(0, str(Path(__file__).resolve().parent))
import robustness  # noqa: E402

ROWS = ("clean", "snr-5", "snr-10", "loss-25", "diameter-1.2", "density-0.005",
        "density-0.01", "specks", "wall-glare", "uneven-illumination", "saturated-8bit")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=1024)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--rows", nargs="+", default=list(ROWS))
    args = ap.parse_args()
    acc = pairs_cl.preset("accurate")
    configs = {"no sweeps": acc.replace(validation=acc.validation.replace(final_sweeps=0)),
               "accurate": acc}
    engines = {k: pairs_cl.Engine(c) for k, c in configs.items()}
    shape = (args.size, args.size)
    print(f"# {args.size} px, seed {args.seed}, load average {os.getloadavg()[0]:.1f}")
    print("| condition | " + " | ".join(engines) + " | vectors changed |")
    print("|---" * (len(engines) + 2) + "|")
    t0 = time.perf_counter()
    for row in args.rows:
        p = synthetic.condition_pair(row, shape, seed=args.seed)
        out, fields = [], []
        for e in engines.values():
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                ds = e.process(p.frame_a, p.frame_b)
            fields.append((ds.u.values, ds.v.values))
            out.append(robustness.rms(*robustness.interior_errors(
                ds.x.values, ds.y.values, ds.u.values, ds.v.values, p, shape)))
        changed = int(np.sum((fields[0][0] != fields[1][0]) | (fields[0][1] != fields[1][1])))
        print(f"| {row} | " + " | ".join(f"{x:.5f}" for x in out) + f" | {changed} |",
              flush=True)
    print(f"# {time.perf_counter() - t0:.0f} s, load average {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
