"""Forms of the σ model tried against both generators, refitted each (a trial, not shipped).

    python bench/uncertainty_variants.py [--families shipped floor ...]
                                         [--independent-weight 1 3 10] [--evaluations 800]

Issue 13, session 9 (docs/uncertainty.md, "What the model misses"): each family changes
one part of :func:`pairs_cl.uncertainty.combine` for the mechanism the diagnosis
(``bench/uncertainty_terms.py``) pointed at, and the weights are refitted by the objective
of ``bench/uncertainty_fit.py`` (Nelder-Mead from the shipped constants; the conditions
at 512 and 1024 px and the 11 independent rows, seeds 1 and 2; seed 3 held out on both).
It prints the cases outside 68.3 +- 5 %: ours fitted / held out, the 11 independent rows
fitted / held out, and 6 independent rows never fitted (uniform, sinusoid,
density-0.02-snr5, photons-4-ped, hot-pixels, glow; seeds 1-2 / 3).

Families (W is the window term g·max(σ_S1, 0.4 σ_S0), W5 its RMS over 5x5 vectors):

- ``shipped``: the shipped form, refitted;
- ``floor``: the random part at least share (α W5)²: the correlation statistics measure
  the raw random error alike on both generators (raw error / W 1.9-2.1), the scatter
  does not (1.8 ours, 2.0-2.5 at low light here);
- ``split``: share ((α W5)² + c ((w g W)² + s² max(0, scatter² - (β W5)²))): the random
  part from W, the scatter only for what the random part does not explain;
- ``hidden``: the kept share plus h max(0, 1 - V_held / (a² V_W)): V_W the field's median
  of g²(Wu² + Wv²), V_held the error variance the filter's capped spectrum holds
  (Σ min(power, floor) / N): what the statistics say the raw random error is and the
  filter's spectrum does not show is under the flow's power, where the filter passes it;
- ``spectrum``: r itself from a spectrum with that excess spread over the coefficients
  whose power is above the floor (a² fixed: ``--amplification``), the kept share refitted;
- ``sparse-kept``: the kept share plus ks min(1, σ_s / step) (the sparse-seeding
  smoothing correlates the error over more vectors);
- ``wide-scatter``: the scatter's squares averaged half over 5x5, half over 9x9 vectors.
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import time

import numpy as np
import uncertainty_fit as uf
from scipy import optimize

from pairs_cl import synthetic
from pairs_cl import uncertainty as U
from pairs_cl.gridfilters import box_mean

EXTRA_ROWS = ("uniform", "sinusoid", "density-0.02-snr5", "photons-4-ped", "hot-pixels", "glow")
WEIGHTS = ("scatter", "window", "kept", "filtered_scatter", "spread_reference",
           "spread_exponent", "sparse", "curvature_exponent")
#: family -> (its own parameters and their start values)
FAMILIES = {
    "shipped": {},
    "floor": {"alpha": 1.2},
    "split": {"alpha": 1.2, "beta": 0.7},
    "hidden": {"hid": 0.4, "amp2": 3.0},
    "spectrum": {},
    "sparse-kept": {"ks": 0.1},
    "wide-scatter": {},
}


def _both(x):
    return U._through_squares(U._through_squares(x, 0), 1)


def load(path, size, cal, amplification):
    """The interior components' terms of one kept pair, with what the families need."""
    with np.load(path) as zf:
        z = dict(zf)
    f = uf.field_of(z, "accurate", size)
    t = U.sigma_terms(f, cal)
    m = z["inside"]
    g = [np.minimum(1.0, t["kappa"][i]) ** cal.curvature_exponent for i in (0, 1)]
    gw = [np.nan_to_num(g[i] * t["window"][i]) for i in (0, 1)]
    both = {"w5": tuple(np.sqrt(box_mean(x * x, 5)) for x in gw)}
    raw = (z["raw_u"], z["raw_v"]) if "raw_u" in z else (z["u"], z["v"])
    both["scatter9"] = tuple(U.local_scatter(c, 9) for c in raw)
    both["filtered_scatter9"] = tuple(U.local_scatter(c, 9) for c in (z["u"], z["v"]))
    both["sparse9"] = tuple(U.sparse_term(z.get("smoothing"), f.grid.step, c, 1.0)
                            for c in both["scatter9"])
    res = f.denoised
    held = np.minimum(res.power, res.noise ** 2)
    vw = float(np.median(gw[0] ** 2 + gw[1] ** 2))
    # r from a spectrum that holds the excess the statistics measure, under the flow
    above = res.power > res.noise ** 2
    spec = held.copy()
    excess = max(0.0, amplification * vw * res.power.size - held.sum())
    if above.any():
        spec[above] = np.minimum(res.power[above], spec[above] + excess / above.sum())
    r_excess = np.clip(_both(res.gain ** 2 * spec) / _both(spec), 0.0, 1.0)
    if res.kept is not None:
        r_excess[res.kept] = 1.0
    both["r_excess"] = (r_excess, r_excess)
    sm = z.get("smoothing")
    sm = np.zeros(z["u"].shape) if sm is None else np.asarray(sm, float).reshape(z["u"].shape)
    sm = np.minimum(1.0, sm / (0.5 * sum(f.grid.step)))
    both["smoothing"] = (sm, sm)
    out = {k: np.concatenate([v[0][m], v[1][m]]) for k, v in {**t, **both}.items()
           if isinstance(v, tuple)}
    out["width"], out["vectors"] = t["width"], t["vectors"]
    out["held_over_w"] = float(held.sum() / res.power.size) / vw
    out["e"] = np.abs(np.concatenate([(z["u"] - z["tu"])[m], (z["v"] - z["tv"])[m]]))
    return out


def sigma(family, cal, x, t):
    g = np.minimum(1.0, t["kappa"]) ** cal.curvature_exponent
    kept = U.kept_share(cal, t["vectors"])
    if family == "hidden":
        kept += x["hid"] * max(0.0, 1.0 - t["held_over_w"] / x["amp2"])
    if family == "sparse-kept":
        kept = kept + x["ks"] * t["smoothing"]
    kept = np.clip(kept, 0.0, 1.0)
    share = kept + (1.0 - kept) * t["r_excess" if family == "spectrum" else "r"]
    c = U.spread_factor(cal, t["spread"])
    scat2, fsc2, spr2 = t["scatter"] ** 2, t["filtered_scatter"] ** 2, t["sparse"] ** 2
    if family == "wide-scatter":
        scat2 = 0.5 * (scat2 + t["scatter9"] ** 2)
        fsc2 = 0.5 * (fsc2 + t["filtered_scatter9"] ** 2)
        spr2 = 0.5 * (spr2 + t["sparse9"] ** 2)
    win2 = (cal.window * g * t["window"]) ** 2
    if family == "split":
        rest = np.maximum(0.0, scat2 - (x["beta"] * t["w5"]) ** 2)
        core = share * ((x["alpha"] * t["w5"]) ** 2 + c * (win2 + cal.scatter ** 2 * rest))
        core = core + cal.sparse ** 2 * spr2
    else:
        core = share * c * (win2 + cal.scatter ** 2 * scat2) + cal.sparse ** 2 * spr2
        if family == "floor":
            core = np.maximum(core, share * (x["alpha"] * t["w5"]) ** 2)
    amp = U.lock_amplitude(cal, t["width"])
    return np.sqrt(core + cal.filtered_scatter ** 2 * fsc2 + (amp * t["pattern"]) ** 2)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cache", default=uf.DEFAULT_CACHE, type=uf.Path)
    ap.add_argument("--families", nargs="+", default=list(FAMILIES), choices=list(FAMILIES))
    ap.add_argument("--independent-weight", type=float, nargs="+", default=[1.0])
    ap.add_argument("--evaluations", type=int, default=800)
    ap.add_argument("--amplification", type=float, default=3.5,
                    help="a² of the 'spectrum' family (raw random variance / g²W²)")
    args = ap.parse_args()
    cal0 = U.CALIBRATIONS["accurate"]
    seeds = (1, 2, 3)
    ours = uf.make_fields(args.cache, "accurate", [512, 1024], seeds)
    ind_rows = [*uf.INDEPENDENT_ROWS, *EXTRA_ROWS]
    ind = uf.make_fields(args.cache, "accurate", [512], seeds, [f"ind:{r}" for r in ind_rows],
                         uf.INDEPENDENT_FILES)
    data = {}
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        for size, seed, name in itertools.product((512, 1024), seeds, synthetic.CONDITIONS):
            data[("ours", size, seed, name)] = load(
                ours / f"accurate-{size}-{name}-{seed}.npz", size, cal0, args.amplification)
        for seed, name in itertools.product(seeds, ind_rows):
            data[("ind", 512, seed, name)] = load(
                ind / f"accurate-512-ind:{name}-{seed}.npz", 512, cal0, args.amplification)
    rng = np.random.default_rng(0)

    def sample(t, n=3000):
        if t["e"].size <= n:
            return t
        idx = rng.permutation(t["e"].size)[:n]
        return {k: v[idx] if isinstance(v, np.ndarray) and v.shape == t["e"].shape else v
                for k, v in t.items()}

    fit = {k: sample(v) for k, v in data.items()
           if k[2] in (1, 2) and (k[0] == "ours" or k[3] in uf.INDEPENDENT_ROWS)}
    independent = np.array([k[0] == "ind" for k in fit])

    def smooth(family, cal, x, t):
        s = sigma(family, cal, x, t)
        ok = np.isfinite(s) & (s > 0)
        q = (np.log(t["e"][ok] + 1e-12) - np.log(s[ok])) / 0.05
        return float(np.mean(1.0 / (1.0 + np.exp(np.clip(q, -50, 50)))))

    def objective(family, cal, x, weight):
        dev = np.abs(np.array([smooth(family, cal, x, t) for t in fit.values()]) - uf.TARGET)
        o = dev[~independent]
        return float(np.mean(o ** 8) ** 0.125 + 0.3 * o.max()
                     + weight * np.mean(np.clip(dev[independent] - 0.035, 0.0, 0.03)))

    def counts(family, cal, x):
        res = {}
        for k, t in data.items():
            s = sigma(family, cal, x, t)
            ok = np.isfinite(s)
            res[k] = abs(float(np.mean(t["e"][ok] <= s[ok])) - uf.TARGET) > 0.05

        def n(gen, held, rows=None):
            ks = [k for k in res if k[0] == gen and (k[2] == 3) == held
                  and (rows is None or (k[3] in rows))]
            return f"{sum(res[k] for k in ks)}/{len(ks)}"

        return (f"ours {n('ours', False)} + {n('ours', True)} | independent "
                f"{n('ind', False, uf.INDEPENDENT_ROWS)} + {n('ind', True, uf.INDEPENDENT_ROWS)}"
                f" | never fitted {n('ind', False, EXTRA_ROWS)} + {n('ind', True, EXTRA_ROWS)}")

    print("# outside 68.3 +- 5 %: fitted + held out (seed 3)")
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        print(f"shipped constants: {counts('shipped', cal0, {})}", flush=True)
        for family, weight in itertools.product(args.families, args.independent_weight):
            own = FAMILIES[family]
            names = [*WEIGHTS, *own]

            def build(p, own=own):
                cal = dataclasses.replace(cal0, **dict(zip(WEIGHTS, map(float, p[:len(WEIGHTS)]),
                                                            strict=True)))
                return cal, dict(zip(own, map(float, p[len(WEIGHTS):]), strict=True))

            p0 = [getattr(cal0, n) for n in WEIGHTS] + list(own.values())
            t0 = time.perf_counter()
            r = optimize.minimize(lambda p, f=family, w=weight: objective(f, *build(p), w), p0,
                                  method="Nelder-Mead",
                                  options={"maxfev": args.evaluations, "xatol": 1e-3,
                                           "fatol": 1e-5})
            cal, x = build(r.x)
            print(f"{family}, independent weight {weight:g} ({time.perf_counter() - t0:.0f} s, "
                  f"objective {r.fun:.4f}): {counts(family, cal, x)}; "
                  + ", ".join(f"{n}={v:.3g}" for n, v in zip(names, r.x, strict=True)),
                  flush=True)


if __name__ == "__main__":
    main()
