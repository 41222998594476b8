"""A trial, not shipped: the final sweeps also judging the windows of weak image signal.

    python bench/weak_signal_trial.py [--fraction 0.6] [--pairs 2image_0 ...] [--no-real]

The rule tried for issue 13 (docs/presets.md, "What is left of the real pairs'
outliers"): ``accurate``'s final sweeps (``validation.sweep_final``) judge, beside the
vectors of weak correlation, those whose window's texture (``pairs_cl.texture``) is below
``--fraction`` of the median texture of the windows with signal.  Patched in here
(``Engine._sweep_final``), never in the package.  For each real pair: the independent
test's outliers without and with the rule, how many vectors it changed and, for those, how
many lie nearer ``high-resolution``'s vector after than before; then, with the truth, a
faint 8-bit random turbulence (1 px RMS, 32-512 px, on a -5 px drift) under a beam that
falls 10:1 across the frame: the RMS error of the vectors the rule changed, before and
after.  Measured 2026-12-22: the outliers fall (2image_0..5 121 -> 106 of 6 x 15 129,
pair_4 121 -> 91, Camera1-0101 88 -> 79) while the changed vectors move away from
high-resolution on 2image (58 of 75 on 2image_0) and get worse against the truth (0 of
~20 better, 0.33 -> 0.59 px): not shipped.  Last, what the independent test counts on
faint 8-bit turbulence with the truth (no rule): its outliers and, at them, the error of
the vector and of its neighbours' median (measured: 0.08-0.24 % outliers, as on
2image_*, and at all 32 of seeds 2-4 the vector nearer the truth than the median).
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

import _samples  # noqa: E402
import test_robustness as tr  # noqa: E402

import pairs_cl  # noqa: E402
from pairs_cl import engine as engine_module  # noqa: E402
from pairs_cl import synthetic  # noqa: E402
from pairs_cl.texture import SignalMap  # noqa: E402
from pairs_cl.validation import sweep_final, weak_correlation  # noqa: E402


def patched_sweep(texture_of, fraction):
    """An ``Engine._sweep_final`` that also judges the windows of weak signal
    (``texture_of(grid)``: the current pair's texture on that grid)."""

    def _sweep_final(self, plan, field):
        vcfg = plan.validation
        if vcfg.final_sweeps <= 0 or vcfg.method == "none" or field.shown is not None:
            return
        shp = field.grid.shape
        weak = weak_correlation(field.peaks.ratio.reshape(shp), field.peaks.height.reshape(shp))
        t = texture_of(field.grid)
        signal = t >= vcfg.signal_min
        if signal.any():
            weak = weak | (t < fraction * np.median(t[signal]))
        field.u, field.v, field.flags = sweep_final(
            field.u, field.v, field.flags, vcfg, suspect=weak,
            median_stats=self._backend.median_stats(shp, vcfg.radius))
        field.kind = field.coefs = None

    return _sweep_final


class _Drift:
    def __init__(self, f):
        self.f = f

    def __call__(self, x, y):
        u, v = self.f(x, y)
        return u - 5.0, v + 1.0


def both(engine, a, b, fraction):
    """(u, v) without and with the rule."""
    signal = SignalMap(a, b)
    original = engine_module.Engine._sweep_final
    out = []
    try:
        for rule in (False, True):
            if rule:
                engine_module.Engine._sweep_final = patched_sweep(signal.texture, fraction)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                ds = engine.process(a, b)
            out.append((ds.u.values, ds.v.values, ds))
    finally:
        engine_module.Engine._sweep_final = original
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fraction", type=float, default=0.6)
    ap.add_argument("--pairs", nargs="+", default=[f"2image_{n}" for n in range(6)]
                    + ["pair_4", "Camera1-0101"])
    ap.add_argument("--no-real", action="store_true")
    args = ap.parse_args()
    eng = pairs_cl.Engine("accurate")
    ref = pairs_cl.Engine("high-resolution")
    print(f"# load average {os.getloadavg()[0]:.1f}; fraction {args.fraction}")
    for name, pair in _samples.available_pairs([] if args.no_real else args.pairs):
        (u0, v0, _), (u1, v1, _) = both(eng, *pair, args.fraction)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            h = ref.process(*pair)
        changed = (u0 != u1) | (v0 != v1)
        d0 = np.hypot(u0 - h.u.values, v0 - h.v.values)[changed]
        d1 = np.hypot(u1 - h.u.values, v1 - h.v.values)[changed]
        print(f"{name}: outliers {int(_samples.median_outliers(u0, v0).sum())} -> "
              f"{int(_samples.median_outliers(u1, v1).sum())} of {u0.size}; changed "
              f"{int(changed.sum())}, nearer high-resolution after {int((d1 < d0).sum())}, "
              f"before {int((d1 >= d0).sum())}", flush=True)
    spec = synthetic.ParticleImageSpec(noise=0.03, background=0.09, bit_depth=8,
                                       peak_intensity=0.4, illumination=0.9)
    for seed in (2, 3):
        p = synthetic.make_pair((512, 512), _Drift(tr._Turbulence(seed=seed)), spec, seed=seed)
        (u0, v0, ds), (u1, v1, _) = both(eng, p.frame_a, p.frame_b, args.fraction)
        xx, yy = np.meshgrid(ds.x.values, ds.y.values)
        tu, tv = p.truth(xx, yy)
        e0, e1 = np.hypot(u0 - tu, v0 - tv), np.hypot(u1 - tu, v1 - tv)
        ch = (u0 != u1) | (v0 != v1)
        line = (f"faint turbulence, beam 0.1-1, seed {seed}: RMS {np.sqrt(np.mean(e0**2)):.4f}"
                f" -> {np.sqrt(np.mean(e1**2)):.4f} px; changed {int(ch.sum())}")
        if ch.any():
            line += (f", their RMS {np.sqrt(np.mean(e0[ch]**2)):.3f} -> "
                     f"{np.sqrt(np.mean(e1[ch]**2)):.3f} px, better {int((e1[ch] < e0[ch]).sum())}")
        print(line, flush=True)
    truth_outliers(eng)


def truth_outliers(engine):
    """The independent test's outliers on faint 8-bit turbulence, with the truth."""
    specs = {"faint 8-bit": synthetic.ParticleImageSpec(
        noise=0.03, background=0.09, bit_depth=8, peak_intensity=0.25),
        "faint 8-bit, beam 0.1-1": synthetic.ParticleImageSpec(
        noise=0.03, background=0.09, bit_depth=8, peak_intensity=0.4, illumination=0.9)}
    for lab, spec in specs.items():
        for seed in (2, 3, 4):
            p = synthetic.make_pair((512, 512), _Drift(tr._Turbulence(seed=seed)), spec,
                                    seed=seed)
            ds = engine.process(p.frame_a, p.frame_b)
            u, v = ds.u.values, ds.v.values
            xx, yy = np.meshgrid(ds.x.values, ds.y.values)
            tu, tv = p.truth(xx, yy)
            out = _samples.median_outliers(u, v)
            mu = np.nanmedian(_samples._neighbour_stack(u), 0)
            mv = np.nanmedian(_samples._neighbour_stack(v), 0)
            e, em = np.hypot(u - tu, v - tv)[out], np.hypot(mu - tu, mv - tv)[out]
            line = f"{lab}, seed {seed}: {int(out.sum())} outliers of {out.size}"
            if out.any():
                line += (f"; their error {np.sqrt(np.mean(e**2)):.3f} px RMS, their "
                         f"neighbours' median's {np.sqrt(np.mean(em**2)):.3f}; the median "
                         f"nearer the truth at {int((em < e).sum())}")
            print(line, flush=True)


if __name__ == "__main__":
    main()
