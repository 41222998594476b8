"""The combined weak-correlation test, tried and not shipped (issue 13, a benchmark).

    python bench/combined_test_trial.py [--real 2image_0 pair_4 Camera1-0101]
                                        [--rows clean snr-5 ...] [--rules 1.6,0.5 1.3,0.4]

A rule ``R,H`` rejects, in every pass's validation, a vector whose correlation is weak
(peak ratio below R, or peak height below H times the field's median) *and* whose
normalized median residual is above half the threshold, before the median test; it is
patched into the engine for this script only (``pairs_cl.engine.validate`` wrapped), so
the numbers of docs/presets.md ("The final sweeps", the combined test) can be made again.
Prints, per rule (``none``: ``accurate`` as shipped), the outlier share on the real pairs
(``_samples.median_outliers``) and the interior RMS error (px) on the synthetic
conditions at 1024 px, seed 1.
"""

from __future__ import annotations

import argparse
import os
import sys
import warnings
from pathlib import Path

import numpy as np

import pairs_cl
from pairs_cl import engine as engine_module
from pairs_cl import synthetic
from pairs_cl.validation import _residual, median_stats_numpy

_HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(_HERE.parent / "tests"))
sys.path.insert(0, str(_HERE))

import _samples  # noqa: E402
import robustness  # noqa: E402
from sweep_check import ROWS  # noqa: E402

_RULE: dict = {}
_validate = engine_module.validate


def _combined(u, v, no_peak, config, *, ratio=None, height=None, **kw):
    rule = _RULE.get("rule")
    if rule and ratio is not None and config.method != "none":
        r_min, h_min = rule
        good = ~np.asarray(no_peak, bool) & np.isfinite(u) & np.isfinite(v)
        if kw.get("masked") is not None:
            good &= ~kw["masked"]
        stats = median_stats_numpy(np.nan_to_num(u), np.nan_to_num(v), config.radius, good)
        res = _residual(u, v, stats, config.method, config.eps)
        hmed = np.median(height[good]) if good.any() else 1.0
        weak = (ratio < r_min) | (height < h_min * hmed)
        no_peak = np.asarray(no_peak, bool) | (weak & (res > 0.5 * config.threshold) & good)
    return _validate(u, v, no_peak, config, ratio=ratio, height=height, **kw)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--real", nargs="*", default=["2image_0", "pair_4", "Camera1-0101"])
    ap.add_argument("--rows", nargs="*", default=list(ROWS))
    ap.add_argument("--rules", nargs="+", default=["1.6,0.5", "1.3,0.4", "1.3,0", "1.6,0"])
    args = ap.parse_args()
    engine_module.validate = _combined
    rules = [None] + [tuple(float(x) for x in r.split(",")) for r in args.rules]
    names = ["none"] + args.rules
    eng = pairs_cl.Engine(pairs_cl.preset("accurate"))
    print(f"# load average {os.getloadavg()[0]:.1f}")
    print("| images | " + " | ".join(names) + " |")
    print("|---" * (len(names) + 1) + "|")

    def run(a, b):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return eng.process(a, b)

    for name, pair in _samples.available_pairs(args.real):
        cells = []
        for rule in rules:
            _RULE["rule"] = rule
            ds = run(*pair)
            share = np.mean(_samples.median_outliers(ds.u.values, ds.v.values))
            cells.append(f"{100 * share:.2f} %")
        print(f"| {name} | " + " | ".join(cells) + " |", flush=True)
    shape = (1024, 1024)
    for row in args.rows:
        p = synthetic.condition_pair(row, shape, seed=1)
        cells = []
        for rule in rules:
            _RULE["rule"] = rule
            ds = run(p.frame_a, p.frame_b)
            err = robustness.interior_errors(ds.x.values, ds.y.values, ds.u.values,
                                             ds.v.values, p, shape)
            cells.append(f"{robustness.rms(*err):.5f}")
        print(f"| {row} | " + " | ".join(cells) + " |", flush=True)
    print(f"# load average {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
