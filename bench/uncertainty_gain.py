"""The amplification of a window's random error by a method's iteration (a linear model).

    python bench/uncertainty_gain.py accurate standard high-resolution fast

A unit window-noise field n on the last grid (white pixel noise averaged with the pass's
weighting window, so neighbouring windows' errors are correlated as their overlap) goes
through the plan's passes on that grid as an error would: each pass takes the predictor
of the previous field (its interpolation and velocity-window average at the vectors),
corrects it by the weighted-window average of minus the dense predictor (what the
correlation of frames deformed by a wrong field measures), and adds n again (the same
images give the same noise).  The gain is RMS(final error) / RMS(n) over the interior.
See docs/uncertainty.md, "Limits".
"""
import sys
import time

import numpy as np

import pairs_cl
from pairs_cl.backend import make_backend
from pairs_cl.correlation import cut_windows
from pairs_cl.plan import resolve_plan
from pairs_cl.predictor import grid_coefficients


def gain(cfg, shape=(384, 384), seeds=(0, 1)) -> tuple[float, int]:
    """(gain, passes on the last grid) of ``cfg`` on frames of ``shape``."""
    plan = resolve_plan(cfg, shape, "numpy")
    be = make_backend("numpy")
    last = plan.passes[-1].grid
    specs = [s for s in plan.passes if s.grid == last]
    w = specs[-1].weighting.array()
    out = []
    for seed in seeds:
        xi = np.random.default_rng(seed).standard_normal(shape)
        n = ((cut_windows(xi, last) * w).sum(axis=(1, 2)).reshape(last.shape)
             / np.sqrt((w * w).sum()))
        e = None
        for s in specs:
            if e is None or s.previous != last:
                e = n.copy()  # the first pass on this grid: its own noise
                continue
            kind = s.predictor_interpolation
            c = grid_coefficients(e, kind)
            dense = be.dense_predictor(last, c, c, kind, shape)[0].astype(np.float64)
            pred = be.predictor_at(last, c, c, kind, last, s.velocity, shape)[0]
            meas = -(cut_windows(dense, last) * w).sum(axis=(1, 2)).reshape(last.shape) / w.sum()
            e = pred + meas + n
        m = 6
        out.append(np.mean(e[m:-m, m:-m] ** 2) / np.mean(n[m:-m, m:-m] ** 2))
    return float(np.sqrt(np.mean(out))), len(specs)


def main() -> None:
    for name in sys.argv[1:] or ["accurate"]:
        t = time.perf_counter()
        g, k = gain(pairs_cl.preset(name))
        print(f"{name}: gain {g:.3f} ({k} passes on the last grid, "
              f"{time.perf_counter() - t:.2f} s)")


if __name__ == "__main__":
    main()
