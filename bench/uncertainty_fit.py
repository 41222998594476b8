"""Refit the calibration of the per-vector uncertainty (pairs_cl.uncertainty) on a method.

    python bench/uncertainty_fit.py [--preset accurate] [--denoise wiener|none]
                                    [--sizes 512 1024] [--seeds 1 2] [--check-seeds 3]
                                    [--cache DIR]

Run it after a change of the method the calibration is for (the ``accurate`` preset):
it processes every condition of ``CALIBRATION_CONDITIONS`` (seeds ``--seeds``, each size)
with the uncertainty on, keeps per vector the true error and the terms of
:func:`pairs_cl.uncertainty.vector_sigma` (the window term, the local scatter of the
field before and after the final filter, the filter's variance factor), and
grid-searches the three numbers for the smallest largest |coverage - 68.3 %| over the
conditions and sizes: GAIN, S0_SHARE and SCATTER_SHARE with ``--denoise none`` (the
method without its final filter), THROUGH_GAIN, KEPT and FILTERED_SCATTER with the
filter (the preset as shipped; the unfiltered σ from the first three as they are in
the module); then it prints the coverage of the best triple on every condition with
``--check-seeds`` (out of sample). Put the numbers into ``pairs_cl/uncertainty.py``
and rerun ``bench/uncertainty.py`` (docs/uncertainty.md).  ``--cache`` keeps each
pair's terms in an .npz, so that a rerun (another grid) processes nothing again.
~1 min per condition, size and seed at 1024 px on the loaded 2-core machine.
"""

from __future__ import annotations

import argparse
import itertools
from pathlib import Path

import numpy as np

import pairs_cl
from pairs_cl import synthetic, uncertainty

MARGIN = 40


def terms(name: str, size: int, seed: int, engine) -> dict:
    """|error|, σ_S0, σ_S1, curvature factor, scatter (after and before the final
    filter) and the filter's variance factor (1 without it) of the interior components."""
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

    filtered = f.denoised is not None and f.denoised.gain is not None
    raw_u, raw_v = f.unfiltered if filtered else (f.u, f.v)
    r = uncertainty.filter_variance_factor(f.denoised) if filtered else np.ones(shp)
    pl = (uncertainty.peak_locking(f.denoised, f.unfiltered, (f.u, f.v)) if filtered
          else (np.zeros(shp), np.zeros(shp)))
    return {"e": np.abs(both(ds.u.values - tu, ds.v.values - tv)), "s0": both(*s0),
            "s1": both(*s1), "g": both(*g),
            "scat": both(uncertainty.local_scatter(f.u), uncertainty.local_scatter(f.v)),
            "raw_scat": both(uncertainty.local_scatter(raw_u), uncertainty.local_scatter(raw_v)),
            "r": both(r, r), "pl": both(*pl)}


def _within(e, sigma) -> float:
    ok = np.isfinite(sigma)
    return float(np.mean(e[ok] <= sigma[ok]))


def coverage(t: dict, gain: float, share: float, scatter: float) -> float:
    """Without the filter: (GAIN, S0_SHARE, SCATTER_SHARE)."""
    window = np.fmax(t["s1"], share * t["s0"]) * t["g"]
    return _within(t["e"], np.hypot(gain * window, scatter * t["raw_scat"]))


def coverage_filtered(t: dict, through: float, kept: float, scatter: float) -> float:
    """With the filter: (THROUGH_GAIN, KEPT, FILTERED_SCATTER) over the unfiltered σ of
    the module's constants, the kept peak locking added at its own weight (1)."""
    window = np.fmax(t["s1"], uncertainty.S0_SHARE * t["s0"]) * t["g"]
    raw = np.hypot(uncertainty.GAIN * window, uncertainty.SCATTER_SHARE * t["raw_scat"])
    sigma = np.sqrt((through * raw) ** 2 * (kept + (1.0 - kept) * t["r"])
                    + (scatter * t["scat"]) ** 2 + t["pl"] ** 2)
    return _within(t["e"], sigma)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="accurate")
    ap.add_argument("--denoise", choices=("wiener", "none"), default=None,
                    help="the final filter (default: the preset's)")
    ap.add_argument("--cache", type=Path, default=None)
    ap.add_argument("--sizes", type=int, nargs="+", default=[512, 1024])
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--check-seeds", type=int, nargs="+", default=[3])
    ap.add_argument("--conditions", nargs="+", default=list(uncertainty.CALIBRATION_CONDITIONS))
    args = ap.parse_args()
    cfg = pairs_cl.preset(args.preset)
    if args.denoise is not None:
        cfg = cfg.replace(denoise=args.denoise)
    eng = pairs_cl.Engine(cfg.replace(correlation=cfg.correlation.replace(
        uncertainty="statistics")))
    filtered = cfg.denoise != "none"
    print(f"# preset {args.preset}, denoise {cfg.denoise}")

    def cached(name, size, seed):
        if args.cache is None:
            return terms(name, size, seed, eng)
        path = args.cache / f"{args.preset}-{cfg.denoise}-{name}-{size}-{seed}.npz"
        if not path.exists():
            args.cache.mkdir(parents=True, exist_ok=True)
            np.savez(path, **terms(name, size, seed, eng))
        with np.load(path) as z:
            return dict(z)

    def gather(names, seeds):
        data = {}
        for size, name in itertools.product(args.sizes, names):
            parts = [cached(name, size, s) for s in seeds]
            data[(size, name)] = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
            print(f"# {name} at {size} px", flush=True)
        return data

    fit = gather(args.conditions, args.seeds)
    if filtered:
        cover = coverage_filtered
        grid = itertools.product(np.arange(0.7, 1.6, 0.05), (0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6),
                                 np.arange(0.0, 2.4, 0.1))
        names = ("THROUGH_GAIN", "KEPT", "FILTERED_SCATTER")
    else:
        cover = coverage
        grid = itertools.product(np.arange(0.5, 2.0, 0.05), (0.3, 0.4, 0.5, 0.6),
                                 np.arange(0.0, 2.0, 0.05))
        names = ("GAIN", "S0_SHARE", "SCATTER_SHARE")
    worst, *best = min(
        (max(abs(cover(t, *p) - 0.6827) for t in fit.values()), *p) for p in grid)
    print(", ".join(f"{n} = {float(p):.2f}" for n, p in zip(names, best, strict=True))
          + f": worst {100 * worst:.1f} points over the fitted conditions")
    check = gather(list(synthetic.CONDITIONS), args.check_seeds)
    for (size, name), t in check.items():
        print(f"{size} px {name}{' (fitted)' if name in args.conditions else ''}: "
              f"{100 * cover(t, *best):.1f} %")


if __name__ == "__main__":
    main()
