"""The sparse-window stage's two sides in one short run: its cost on the independent
renderer's strong gradients and its gain on the real pairs (docs/presets.md, "Sparse
windows").

    python bench/sparse_window_check.py [--configs accurate accurate-all-judged ...]
                                        [--rows shear rankine] [--seeds 1 2 3]
                                        [--pairs pair_4 Camera1-0101 ...] [--size 512]

A row per configuration: the RMS error length (px) of each renderer row and seed
(``bench/independent_images.py``'s rows, interior vectors), then each real pair's share of
vectors failing the independent median test (``bench/real_samples.py``'s cell, without
its timing).  ``--configs`` takes presets and the variants of both scripts
(``accurate-all-judged``, ``accurate-no-sparse-window``, ``accurate-relaxed``, ...).  The
real shares move by ~0.03 % (a few vectors of a 1 MPx pair) with any change of the field:
compare configurations within one run.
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

_HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(_HERE.parent / "tests"))
sys.path.insert(0, str(_HERE))

import _samples  # noqa: E402
import independent_images as ii  # noqa: E402
import independent_render as ir  # noqa: E402
import real_samples as rs  # noqa: E402

PAIRS = ("pair_4", "Camera1-0101", "2image_0", "2image_1", "2image_2", "2image_3",
         "2image_4", "2image_5", "exp1_001", "Pattern_1")


def configuration(name: str) -> pairs_cl.PIVConfig:
    return ii.VARIANTS[name]() if name in ii.VARIANTS else rs.configuration(name)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--configs", nargs="+",
                    default=["accurate", "accurate-all-judged", "accurate-no-sparse-window"])
    ap.add_argument("--rows", nargs="+", default=["shear", "rankine"])
    ap.add_argument("--seeds", nargs="+", type=int, default=[1])
    ap.add_argument("--pairs", nargs="*", default=list(PAIRS))
    ap.add_argument("--size", type=int, default=512)
    args = ap.parse_args()
    rendered = {(r, s): ir.render_pair(ii.scene(r, args.size), seed=s)
                for r in args.rows for s in args.seeds}
    real = dict(_samples.available_pairs(args.pairs))
    cols = [f"{r} s{s}" for r, s in rendered] + list(real)
    print(f"# {args.size} px renderer rows (RMS px), real pairs (% failing the median test); "
          f"load average {os.getloadavg()[0]:.1f}")
    print("| config | " + " | ".join(cols) + " |")
    print("|---" * (len(cols) + 1) + "|")
    t0 = time.perf_counter()
    for c in args.configs:
        engine = pairs_cl.Engine(configuration(c))
        cells = [f"{ii.run_config(engine, p)[0][0]:.4f}" for p in rendered.values()]
        for a, b in real.values():
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                ds = engine.process(a, b)
            share = float(np.mean(_samples.median_outliers(ds.u.values, ds.v.values)))
            cells.append(f"{100 * share:.2f}")
        print(f"| `{c}` | " + " | ".join(cells) + " |", flush=True)
    print(f"# {time.perf_counter() - t0:.0f} s, load average {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
