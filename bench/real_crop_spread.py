"""How much the real pairs' outlier shares move when the same method sees the frames
cropped by a few pixels (its grid shifted against the image): the sampling scatter of
``bench/real_samples.py``'s criterion (a diagnostic benchmark, issue 13).

    python bench/real_crop_spread.py [--configs accurate deformation.gradient_relaxation=2.0 ...]
                                     [--pairs 2image_0 ...] [--crops 0,0 1,0 0,1 3,5 8,8]

For each pair and configuration: the share of vectors failing the independent median test
(``_samples.median_outliers``, as in bench/real_samples.py) on the frames cropped by
``(dy, dx)`` px at the top left, one cell per crop, and their mean.  ``--configs`` takes
presets, bench/gradient_stages.py's variants and its ``KEY=VALUE+...`` changes of
``accurate``.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
import warnings
from pathlib import Path

import numpy as np

_HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(_HERE))
sys.path.insert(0, str(_HERE.parent / "tests"))

import _samples  # noqa: E402
from gradient_stages import config_of  # noqa: E402

import pairs_cl  # noqa: E402

PAIRS = ("2image_0", "2image_1", "2image_2", "2image_3", "2image_4", "2image_5", "pair_4",
         "Camera1-0101")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--configs", nargs="+", default=["accurate"])
    ap.add_argument("--pairs", nargs="+", default=list(PAIRS))
    ap.add_argument("--crops", nargs="+", default=["0,0", "1,0", "0,1", "3,5", "8,8"])
    args = ap.parse_args()
    crops = [tuple(int(t) for t in c.split(",")) for c in args.crops]
    engines = {c: pairs_cl.Engine(config_of(c) if "=" in c or c in _variants()
                                  else pairs_cl.preset(c)) for c in args.configs}
    print("# uptime:" + os.popen("uptime").read().rstrip())
    t0 = time.perf_counter()
    print("| pair | configuration | " + " | ".join(f"crop {dy},{dx}" for dy, dx in crops)
          + " | mean |")
    print("|---" * (len(crops) + 3) + "|")
    for name in args.pairs:
        pair, why = _samples.openpiv_pair(name)
        if pair is None:
            print(f"# {name}: {why}")
            continue
        a, b = pair
        for c, eng in engines.items():
            shares = []
            for dy, dx in crops:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    ds = eng.process(a[dy:, dx:], b[dy:, dx:])
                    shares.append(100 * float(np.mean(_samples.median_outliers(
                        ds.u.values, ds.v.values))))
            print(f"| {name} | `{c}` | " + " | ".join(f"{s:.2f}" for s in shares)
                  + f" | {np.mean(shares):.3f} |", flush=True)
    print(f"# {time.perf_counter() - t0:.0f} s; uptime:" + os.popen("uptime").read().rstrip())


def _variants():
    from gradient_stages import VARIANTS

    return VARIANTS


if __name__ == "__main__":
    main()
