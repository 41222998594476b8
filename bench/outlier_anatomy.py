"""Where ``accurate``'s remaining outliers on the real pairs are (issue 13, a benchmark).

    python bench/outlier_anatomy.py [--pairs 2image_0 Camera1-0101 ...] [--configs accurate ...]

For each pair and configuration: the vectors failing the independent normalized median
test (``_samples.median_outliers``), split by where they are (frame edge rows/columns,
flagged by the engine, next to a 'no signal' window) and described by the final pass's
peak ratio and height and the engine-style normalized median residual (eps 0.1, 3x3) of
the final field, beside the same quantities over all vectors.
"""

from __future__ import annotations

import argparse
import os
import sys
import warnings
from pathlib import Path

import numpy as np

_HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(_HERE.parent / "tests"))
sys.path.insert(0, str(_HERE))

import _samples  # noqa: E402
import real_samples  # noqa: E402

from pairs_cl.validation import FLAG_NO_SIGNAL, normalized_median_residual  # noqa: E402


def _q(a):
    a = a[np.isfinite(a)]
    if a.size == 0:
        return "-"
    return "/".join(f"{x:.2f}" for x in np.percentile(a, [10, 50, 90]))


def describe(name, cfg_name, ds, show=0):
    u, v = ds.u.values, ds.v.values
    out = _samples.median_outliers(u, v)
    ratio, height = ds.peak_ratio.values, ds.peak_height.values
    flags = ds.flags.values
    res = normalized_median_residual(u, v)
    ny, nx = u.shape
    iy, ix = np.nonzero(out)
    edge = (iy < 2) | (iy >= ny - 2) | (ix < 2) | (ix >= nx - 2)
    ns = (flags & FLAG_NO_SIGNAL) > 0
    pad = np.pad(ns, 1)
    near_ns = np.zeros_like(ns)
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            near_ns |= pad[1 + dy:1 + dy + ny, 1 + dx:1 + dx + nx]
    print(f"## {name} / {cfg_name}: {out.sum()} of {out.size} ({100 * out.mean():.3f} %); "
          f"grid {ny}x{nx}, y {ds.y.values[0]:.0f}..{ds.y.values[-1]:.0f}, "
          f"x {ds.x.values[0]:.0f}..{ds.x.values[-1]:.0f}")
    print(f"   edge (2 rows/cols) {edge.sum()}, flagged by engine {(flags[out] > 0).sum()}, "
          f"next to no-signal {near_ns[out].sum()}")
    for lab, sel in (("outliers", out), ("all", np.ones_like(out))):
        print(f"   {lab:9s} ratio p10/50/90 {_q(ratio[sel])}  height {_q(height[sel])}  "
              f"residual {_q(res[sel])}")
    for k in range(min(show, iy.size)):
        y, x = iy[k], ix[k]
        print(f"     ({y:3d},{x:3d}) ratio {ratio[y, x]:.2f} height {height[y, x]:.2f} "
              f"res {res[y, x]:.2f} flags {flags[y, x]} u {u[y, x]:+.2f} v {v[y, x]:+.2f}")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pairs", nargs="+", default=["2image_0", "pair_4", "Camera1-0101"])
    ap.add_argument("--configs", nargs="+", default=["accurate"])
    ap.add_argument("--show", type=int, default=0)
    ap.add_argument("--save", default=None, help="folder for the fields (npz)")
    args = ap.parse_args()
    import pairs_cl

    print(f"# load average {os.getloadavg()[0]:.1f}")
    engines = {c: pairs_cl.Engine(real_samples.configuration(c)) for c in args.configs}
    for name, pair in _samples.available_pairs(args.pairs):
        for c, e in engines.items():
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                ds = e.process(*pair)
            describe(name, c, ds, args.show)
            if args.save:
                np.savez(Path(args.save) / f"{name}-{c}.npz", u=ds.u.values, v=ds.v.values,
                         x=ds.x.values, y=ds.y.values, flags=ds.flags.values,
                         ratio=ds.peak_ratio.values, height=ds.peak_height.values)


if __name__ == "__main__":
    main()
