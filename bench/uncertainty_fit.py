"""Refit the calibration of the per-vector uncertainty (pairs_cl.uncertainty) on a method.

    python bench/uncertainty_fields.py --cache DIR --preset accurate --sizes 512 1024 --seeds 1 2
    python bench/uncertainty_fit.py --cache DIR [--preset accurate] [--sizes 512 1024]
                                    [--seeds 1] [--check-seeds 2]

Run it after a change of the method a calibration is for.  From the pairs kept by
``bench/uncertainty_fields.py`` it computes the terms of
:func:`pairs_cl.uncertainty.vector_sigma` (:func:`~pairs_cl.uncertainty.sigma_terms`:
the window term, the curvature, the scatter before and after the final filter, the
filter's variance factor, the peak-locking pattern, the peak width) for every condition
of :data:`pairs_cl.synthetic.CONDITIONS` and size, and searches the weights (differential
evolution) for the smallest largest |coverage - 68.3 %| over the conditions and sizes of
``--seeds`` (a smooth coverage: a logistic step of 5 % in |error| / σ; the mean of the
8th powers added); the peak-locking amplitude and width are fitted with them, except
those named by ``--fixed`` (accurate's lock width, 8.5 / px^2, is the regression of
the unfiltered error on the pattern against the truth).  ~10 min per method on the
loaded 2-core machine.  It prints
the weights and the coverage of every condition for ``--seeds`` and ``--check-seeds``
(out of sample).  Put the numbers into ``CALIBRATIONS`` and rerun ``bench/uncertainty.py``.
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
from pathlib import Path
from types import SimpleNamespace

import numpy as np

import pairs_cl
from pairs_cl import synthetic, uncertainty
from pairs_cl.denoise import WienerResult
from pairs_cl.windows import make_grid

TARGET = 0.6827
KEYS = ("window", "kappa", "scatter", "r", "filtered_scatter", "pattern")
#: the searched weights and their bounds
BOUNDS = {"window": (0.2, 2.0), "scatter": (0.0, 2.5), "filtered_scatter": (0.0, 2.5),
          "kept": (0.0, 1.0), "curvature_exponent": (0.0, 3.0),
          "lock_amplitude": (0.0, 3.0), "lock_width": (0.0, 25.0)}


def field_of(z, preset: str, size: int):
    """The engine's last field as :func:`vector_sigma` reads it, from a kept pair."""
    last = pairs_cl.preset(preset).passes[-1]
    grid = make_grid((size, size), last.window, last.step)
    assert grid.shape == z["u"].shape, (grid.shape, z["u"].shape)
    f = SimpleNamespace(grid=grid, stats=z["stats"], u=z["u"], v=z["v"], denoised=None,
                        unfiltered=None)
    if "gain" in z:
        f.denoised = WienerResult(z["u"], z["v"], float(z["noise"]), 0.0, ~z["kept"],
                                  z["gain"], z["power"], z["kept"])
        f.unfiltered = (z["raw_u"], z["raw_v"])
    return f


def terms(path: Path, preset: str, size: int, cal) -> dict:
    """|error| and the terms of the interior fluid components of one kept pair."""
    with np.load(path) as zf:
        z = dict(zf)
    t = uncertainty.sigma_terms(field_of(z, preset, size), cal)
    m = z["inside"]
    out = {k: np.concatenate([t[k][0][m], t[k][1][m]]) for k in KEYS}
    out["width"] = np.full(out["window"].shape, t["width"])
    out["e"] = np.abs(np.concatenate([(z["u"] - z["tu"])[m], (z["v"] - z["tv"])[m]]))
    return out


def sigma(cal, t):
    return uncertainty.combine(cal, *(t[k] for k in KEYS), t["width"][0])


def coverage(cal, t) -> float:
    s = sigma(cal, t)
    ok = np.isfinite(s)
    return float(np.mean(t["e"][ok] <= s[ok]))


def smooth_coverage(cal, t) -> float:
    s = sigma(cal, t)
    ok = np.isfinite(s) & (s > 0)
    x = (np.log(t["e"][ok] + 1e-12) - np.log(s[ok])) / 0.05
    return float(np.mean(1.0 / (1.0 + np.exp(np.clip(x, -50, 50)))))


def main() -> None:
    from scipy import optimize

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cache", type=Path, required=True)
    ap.add_argument("--preset", default="accurate")
    ap.add_argument("--sizes", type=int, nargs="+", default=[512, 1024])
    ap.add_argument("--seeds", type=int, nargs="+", default=list(uncertainty.CALIBRATION_SEEDS))
    ap.add_argument("--check-seeds", type=int, nargs="+",
                    default=list(uncertainty.CHECK_SEEDS))
    ap.add_argument("--sample", type=int, default=3000, help="components per pair in the fit")
    ap.add_argument("--iterations", type=int, default=120)
    ap.add_argument("--fixed", nargs="*", default=None,
                    help="weights kept at the module's values (default: accurate's lock "
                    "width, from the truth regression; none for the other methods)")
    args = ap.parse_args()
    cal0 = uncertainty.calibration_for(pairs_cl.preset(args.preset))
    filtered = pairs_cl.preset(args.preset).denoise != "none"
    fixed = args.fixed if args.fixed is not None else (
        ["lock_width"] if args.preset == "accurate" else [])
    names = [n for n in BOUNDS if (filtered or n not in ("filtered_scatter", "kept"))
             and n not in fixed]
    rng = np.random.default_rng(0)

    def gather(seeds, sample=None):
        data = {}
        for size, seed, name in itertools.product(args.sizes, seeds, synthetic.CONDITIONS):
            t = terms(args.cache / f"{args.preset}-{size}-{name}-{seed}.npz", args.preset,
                      size, cal0)
            if sample and t["e"].size > sample:
                idx = rng.permutation(t["e"].size)[:sample]
                t = {k: v[idx] for k, v in t.items()}
            data[(size, seed, name)] = t
        return data

    fit = gather(args.seeds, args.sample)

    def cal_of(p):
        return dataclasses.replace(cal0, **dict(zip(names, (float(x) for x in p),
                                                    strict=True)))

    def objective(p):
        cal = cal_of(p)
        dev = np.abs(np.array([smooth_coverage(cal, t) for t in fit.values()]) - TARGET)
        return float(np.mean(dev**8) ** 0.125 + 0.3 * dev.max())

    res = optimize.differential_evolution(objective, [BOUNDS[n] for n in names],
                                          maxiter=args.iterations, popsize=12, tol=1e-7,
                                          seed=1, polish=False)
    cal = cal_of(res.x)
    print(cal)
    for label, seeds in (("fitted", args.seeds), ("check", args.check_seeds)):
        rows = {k: coverage(cal, t) for k, t in gather(seeds).items()}
        worst = max(abs(c - TARGET) for c in rows.values())
        print(f"# {label} seeds {seeds}: {100 * min(rows.values()):.1f}-"
              f"{100 * max(rows.values()):.1f} %, worst {100 * worst:.1f} points")
        for (size, seed, name), c in rows.items():
            print(f"{size} px seed {seed} {name}: {100 * c:.1f} %")


if __name__ == "__main__":
    main()
