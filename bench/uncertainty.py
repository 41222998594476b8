"""Per-vector uncertainty (``u_std``, ``v_std``) against the truth of the synthetic conditions.

    python bench/uncertainty.py [--size 512] [--seeds 3] [--conditions clean snr-5 ...]
    python bench/uncertainty.py --timing [--size 1024] [--repeat 5]

For each named condition of :data:`pairs_cl.synthetic.CONDITIONS` it processes the pair
with the preset (default ``accurate``) and ``CorrelationConfig.uncertainty =
'statistics'`` and prints, over the interior fluid vectors (40 px from the border) of
all the seeds: the RMS error per component, the median σ, and the coverage - the share
of components whose true error lies within ±1σ (68 % for a calibrated Gaussian
uncertainty) - for σ, and, as the control that the bound means something, for 2σ and
σ/2.  The calibrations (:data:`pairs_cl.uncertainty.CALIBRATIONS`) were fitted on seed 1
of every condition (``CALIBRATION_SEEDS``): other seeds are out of sample.

``--timing`` processes the clean pair ``--repeat`` times with and without the
uncertainty, alternately, and prints the medians and the overhead (and the load), and the
time of the uncertainty's own two steps inside the runs (the difference of two loaded
runs is noisier than the steps themselves).
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

import pairs_cl
from pairs_cl import synthetic, uncertainty
from pairs_cl.uncertainty import CALIBRATION_SEEDS

MARGIN = 40


def with_uncertainty(config, method: str = "statistics"):
    return config.replace(correlation=config.correlation.replace(uncertainty=method))


def errors(name: str, shape, seed: int, engine) -> tuple[np.ndarray, np.ndarray]:
    """(|error|, σ) of the interior fluid vector components of one condition's pair."""
    pair = synthetic.condition_pair(name, shape, seed=seed)
    ds = engine.process(pair.frame_a, pair.frame_b)
    yy, xx = np.meshgrid(ds.y.values, ds.x.values, indexing="ij")
    tu, tv = pair.truth(xx, yy)
    h, w = shape
    inside = ((xx >= MARGIN) & (xx <= w - 1 - MARGIN) & (yy >= MARGIN)
              & (yy <= h - 1 - MARGIN) & pair.fluid_at(xx, yy))
    err = np.concatenate([(ds.u.values - tu)[inside], (ds.v.values - tv)[inside]])
    sig = np.concatenate([ds.u_std.values[inside], ds.v_std.values[inside]])
    return np.abs(err), sig


def coverage(err: np.ndarray, sig: np.ndarray, scale: float = 1.0) -> float:
    """The share of components with |error| <= scale σ."""
    return float(np.mean(err <= scale * sig))


def table(args) -> None:
    eng = pairs_cl.Engine(with_uncertainty(pairs_cl.preset(args.preset)))
    t0 = time.perf_counter()
    print(f"# {args.size}x{args.size} px, seeds {args.seeds}, preset {args.preset}, "
          f"load average {os.getloadavg()[0]:.1f}")
    print("| condition | RMS error (px) | median σ (px) | within ±σ | within ±2σ | within ±σ/2 |")
    print("|---|---|---|---|---|---|")
    worst = 0.0
    for name in args.conditions:
        parts = [errors(name, (args.size, args.size), s, eng) for s in args.seeds]
        err = np.concatenate([p[0] for p in parts])
        sig = np.concatenate([p[1] for p in parts])
        cov = coverage(err, sig)
        worst = max(worst, abs(cov - 0.6827))
        label = name + (" (fitted seed)" if set(args.seeds) & set(CALIBRATION_SEEDS) else "")
        print(f"| {label} | {np.sqrt(np.mean(err**2)):.4f} | "
              f"{np.median(sig):.4f} | {100 * cov:.1f} % | {100 * coverage(err, sig, 2):.1f} % | "
              f"{100 * coverage(err, sig, 0.5):.1f} % |", flush=True)
    print(f"# worst |coverage - 68.3 %|: {100 * worst:.1f} points; "
          f"{time.perf_counter() - t0:.0f} s")


def timing(args) -> None:
    base = pairs_cl.preset(args.preset)
    engines = {"without": pairs_cl.Engine(base), "with": pairs_cl.Engine(with_uncertainty(base))}
    pair = synthetic.condition_pair("clean", (args.size, args.size), seed=1)
    times = {k: [] for k in engines}
    for eng in engines.values():  # warm: kernels built, plans made
        eng.process(pair.frame_a, pair.frame_b)
    spent = {"statistics": [], "sigma": []}  # the uncertainty's own steps, timed inside

    def timed(key, f):
        def run(*a, **k):
            t = time.perf_counter()
            out = f(*a, **k)
            spent[key].append(time.perf_counter() - t)
            return out
        return run

    be = engines["with"]._backend
    be.correlation_statistics = timed("statistics", be.correlation_statistics)
    uncertainty.vector_sigma = timed("sigma", uncertainty.vector_sigma)
    load0 = os.getloadavg()[0]
    for _ in range(args.repeat):
        for key, eng in engines.items():
            t = time.perf_counter()
            eng.process(pair.frame_a, pair.frame_b)
            times[key].append(time.perf_counter() - t)
    med = {k: float(np.median(v)) for k, v in times.items()}
    print(f"# {args.size}x{args.size} px, preset {args.preset}, {args.repeat} runs each, "
          f"load average {load0:.1f} -> {os.getloadavg()[0]:.1f}")
    print(f"without: {med['without']:.3f} s (min {min(times['without']):.3f}), with: "
          f"{med['with']:.3f} s (min {min(times['with']):.3f}); overhead "
          f"{100 * (med['with'] / med['without'] - 1):+.1f} % (of the minima "
          f"{100 * (min(times['with']) / min(times['without']) - 1):+.1f} %)")
    st, sg = (float(np.median(spent[k])) for k in ("statistics", "sigma"))
    print(f"the uncertainty's steps inside the run: statistics kernel {1e3 * st:.0f} ms, "
          f"host arithmetic {1e3 * sg:.0f} ms (medians): {100 * (st + sg) / med['without']:.1f} % "
          f"of the median without")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=512)
    ap.add_argument("--seeds", type=int, nargs="+", default=[3])
    ap.add_argument("--preset", default="accurate")
    ap.add_argument("--conditions", nargs="+", default=list(synthetic.CONDITIONS))
    ap.add_argument("--timing", action="store_true")
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    timing(args) if args.timing else table(args)


if __name__ == "__main__":
    main()
