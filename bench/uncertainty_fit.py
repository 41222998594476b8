"""Refit the calibration of the per-vector uncertainty (pairs_cl.uncertainty) on a method.

    python bench/uncertainty_fit.py [--preset accurate] [--sizes 512 1024] [--seeds 1 2]
                                    [--check-seeds 3]

Run it after a change of the method the calibration is for (the ``accurate`` preset):
it processes every condition of ``CALIBRATION_CONDITIONS`` (seeds ``--seeds``, each size)
with the uncertainty on, keeps per vector the true error and the terms of
:func:`pairs_cl.uncertainty.vector_sigma` (the window term and the local scatter), and
grid-searches GAIN, S0_SHARE and SCATTER_SHARE for the smallest largest
|coverage - 68.3 %| over the conditions and sizes; then it prints the coverage of the best
triple on every condition with ``--check-seeds`` (out of sample). Put the numbers into
``pairs_cl/uncertainty.py`` and rerun ``bench/uncertainty.py`` (docs/uncertainty.md).
~1 min per condition, size and seed at 1024 px on the loaded 2-core machine.
"""

from __future__ import annotations

import argparse
import itertools

import numpy as np

import pairs_cl
from pairs_cl import synthetic, uncertainty

MARGIN = 40


def terms(name: str, size: int, seed: int, engine) -> dict:
    """|error|, σ_S0, σ_S1, curvature factor and scatter of the interior components."""
    seen = {}
    real = uncertainty.vector_sigma

    def spy(field, config=None):
        seen["field"] = field
        return real(field, config)

    uncertainty.vector_sigma = spy
    try:
        pair = synthetic.condition_pair(name, (size, size), seed=seed)
        ds = engine.process(pair.frame_a, pair.frame_b)
    finally:
        uncertainty.vector_sigma = real
    f = seen["field"]
    yy, xx = np.meshgrid(ds.y.values, ds.x.values, indexing="ij")
    tu, tv = pair.truth(xx, yy)
    m = ((xx >= MARGIN) & (xx <= size - 1 - MARGIN) & (yy >= MARGIN)
         & (yy <= size - 1 - MARGIN) & pair.fluid_at(xx, yy))
    shp = f.grid.shape
    s0 = uncertainty.wieneke_sigma(f.stats, 0)
    s1 = uncertainty.wieneke_sigma(f.stats, 1)
    kx, ky = uncertainty.peak_curvature(f.stats)
    g = [np.minimum(1.0, np.abs(k)).reshape(shp) ** uncertainty.CURVATURE_EXPONENT
         for k in (kx, ky)]

    def both(a, b):
        return np.concatenate([a.reshape(shp)[m], b.reshape(shp)[m]])

    return {"e": np.abs(both(ds.u.values - tu, ds.v.values - tv)), "s0": both(*s0),
            "s1": both(*s1), "g": both(*g),
            "scat": both(uncertainty.local_scatter(f.u), uncertainty.local_scatter(f.v))}


def coverage(t: dict, gain: float, share: float, scatter: float) -> float:
    window = np.fmax(t["s1"], share * t["s0"]) * t["g"]
    sigma = np.hypot(gain * window, scatter * t["scat"])
    ok = np.isfinite(sigma)
    return float(np.mean(t["e"][ok] <= sigma[ok]))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="accurate")
    ap.add_argument("--sizes", type=int, nargs="+", default=[512, 1024])
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--check-seeds", type=int, nargs="+", default=[3])
    ap.add_argument("--conditions", nargs="+", default=list(uncertainty.CALIBRATION_CONDITIONS))
    args = ap.parse_args()
    cfg = pairs_cl.preset(args.preset)
    eng = pairs_cl.Engine(cfg.replace(correlation=cfg.correlation.replace(
        uncertainty="statistics")))

    def gather(names, seeds):
        data = {}
        for size, name in itertools.product(args.sizes, names):
            parts = [terms(name, size, s, eng) for s in seeds]
            data[(size, name)] = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
            print(f"# {name} at {size} px", flush=True)
        return data

    fit = gather(args.conditions, args.seeds)
    best = min(
        (max(abs(coverage(t, g, s, c) - 0.6827) for t in fit.values()), g, s, c)
        for g, s, c in itertools.product(np.arange(0.5, 2.0, 0.05), (0.3, 0.4, 0.5, 0.6),
                                         np.arange(0.0, 2.0, 0.05)))
    worst, g, s, c = best
    print(f"GAIN = {g:.2f}, S0_SHARE = {s}, SCATTER_SHARE = {c:.2f}: worst "
          f"{100 * worst:.1f} points over the fitted conditions")
    check = gather(list(synthetic.CONDITIONS), args.check_seeds)
    for (size, name), t in check.items():
        print(f"{size} px {name}{' (fitted)' if name in args.conditions else ''}: "
              f"{100 * coverage(t, g, s, c):.1f} %")


if __name__ == "__main__":
    main()
