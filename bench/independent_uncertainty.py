"""Coverage of the per-vector uncertainty on images of an independent renderer (a benchmark).

    python bench/independent_uncertainty.py [--size 512] [--seeds 1 2] [--rows ...]

``u_std``, ``v_std`` were calibrated on ``pairs_cl.synthetic`` (docs/uncertainty.md);
this measures them on ``tests/independent_render.py``'s images (bench/independent_images.py's
rows): for each row, the share of interior vector components (>= 40 px from the border,
valid vectors: not rejected by the engine) whose true error lies inside +-1 sigma (the
goal: 68 +- 5 %), and the ratio RMS(error) / RMS(sigma) (1 when the sigmas are right on
the average).
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from pathlib import Path

import numpy as np

import pairs_cl
from pairs_cl.errors import QualityWarning
from pairs_cl.validation import rejected

sys.path.insert(0, str(Path(__file__).resolve().parent))
import independent_images as ii  # noqa: E402


def coverage(engine, pair):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", QualityWarning)
        ds = engine.process(pair.frame_a, pair.frame_b)
    y, x = np.meshgrid(ds.y.values, ds.x.values, indexing="ij")
    tu, tv = pair.truth(x, y)
    h, w = pair.scene.shape
    m = ii.MARGIN
    inside = (x >= m) & (x <= w - 1 - m) & (y >= m) & (y <= h - 1 - m)
    keep = inside & ~rejected(ds.flags.values) & np.isfinite(ds.u_std.values)
    e = np.concatenate([(ds.u.values - tu)[keep], (ds.v.values - tv)[keep]])
    s = np.concatenate([ds.u_std.values[keep], ds.v_std.values[keep]])
    return (float(np.mean(np.abs(e) <= s)), float(np.sqrt(np.mean(e ** 2) / np.mean(s ** 2))),
            int(keep.sum()))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=512)
    ap.add_argument("--seeds", type=int, nargs="*", default=[1])
    ap.add_argument("--rows", nargs="*", default=list(ii.ROWS))
    ap.add_argument("--preset", default="accurate")
    args = ap.parse_args()
    engine = pairs_cl.Engine(args.preset)
    t0 = time.perf_counter()
    import os
    print(f"# {args.preset}, {args.size} px, seeds {args.seeds}, load {os.getloadavg()[0]:.1f}")
    print("| images | " + " | ".join(f"seed {s}: inside 1 sigma, RMS err / RMS sigma"
                                     for s in args.seeds) + " |")
    print("|---|" + "---|" * len(args.seeds))
    for row in args.rows:
        cells = []
        for seed in args.seeds:
            sc = ii.scene(row, args.size)
            pair = ii.ir.render_pair(sc, seed=seed)
            cov, ratio, n = coverage(engine, pair)
            flag = "" if abs(cov - 0.68) <= 0.05 else " **"
            cells.append(f"{100 * cov:.1f} %{flag}, {ratio:.2f} (n {n})")
        print(f"| {row} | " + " | ".join(cells) + " |", flush=True)
    print(f"# {time.perf_counter() - t0:.0f} s, load {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
