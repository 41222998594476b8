"""What σ is made of, and what the error is, per row of both generators (a diagnosis).

    python bench/uncertainty_terms.py [--rows clean snr-5 ind:photons-4 ...] [--seeds 1 2]
                                      [--size 512] [--table shares|filter|bins]

It reads the pairs ``bench/uncertainty_fit.py`` keeps (made where missing, same folders:
the conditions of pairs_cl.synthetic and ``ind:ROW``, rows of
``bench/independent_images.py``) and prints over the interior fluid vectors, with the
shipped ``accurate`` calibration (issue 13, session 9; docs/uncertainty.md, "What the
model misses"):

- ``shares``: the coverage and RMS error / RMS σ; each term's share of the mean σ²
  (window, scatter, filtered scatter, locking, sparse); the mean spread factor c and the
  filter share ``k + (1 - k) r``; the unfiltered (raw) error over the window term g·W,
  over the local scatter, and the filtered over the raw error (RMS each); the raw error's
  autocorrelation at lags 1 and 2 vectors (along x); the sparse-seeding width (px);
- ``filter``: the filtered error's variance over the raw one's (the truth), the raw error
  through the filter's linear part, ``r`` as the method computes it, ``r`` with the true
  raw error's spectrum, the share of the raw error variance the filter's capped spectrum
  holds (Σ min(power, floor) / N over the true raw error variance), and the kept share
  the truth needs ((true - r) / (1 - r));
- ``bins``: the coverage (RMS error / RMS σ) in the quartiles of σ and of g·W / scatter.

It needs the truth, so it is a bench, not part of the method.
"""

from __future__ import annotations

import argparse
import itertools

import numpy as np
import uncertainty_fit as uf

from pairs_cl import uncertainty as U
from pairs_cl.gridfilters import dctn_ortho

DEFAULT_ROWS = ("clean", "snr-10", "snr-5", "loss-25", "diameter-1.2", "ind:clean",
                "ind:uniform", "ind:sinusoid", "ind:shear", "ind:rankine", "ind:photons-8",
                "ind:photons-4", "ind:photons-4-ped", "ind:density-0.02-snr5",
                "ind:tophat-loss25", "ind:small-d1.2", "ind:sparse-0.01")


def _rms(x):
    return float(np.sqrt(np.nanmean(np.square(x))))


def _acf(e, m, lag):
    a = e[:, :-lag] * e[:, lag:]
    both = m[:, :-lag] & m[:, lag:]
    return float(a[both].mean() / (e[m] ** 2).mean())


def _both(x):
    return U._through_squares(U._through_squares(x, 0), 1)


def analyse(path, size, cal) -> dict:
    with np.load(path) as zf:
        z = dict(zf)
    f = uf.field_of(z, "accurate", size)
    t = U.sigma_terms(f, cal)
    m = z["inside"]
    res = f.denoised
    kept = U.kept_share(cal, t["vectors"])
    amp = U.lock_amplitude(cal, t["width"])
    parts = {k: [] for k in ("win", "scat", "filt", "lock", "sparse")}
    acc = {k: [] for k in ("e", "eraw", "gw", "scatter_raw", "sigma", "c", "share")}
    d = {"acf1": [], "acf2": [], "true": [], "lin": [], "rmeth": [], "rtrue": []}
    for i, (comp, raw, truth) in enumerate((("u", "raw_u", "tu"), ("v", "raw_v", "tv"))):
        g = np.minimum(1.0, t["kappa"][i]) ** cal.curvature_exponent
        share = kept + (1.0 - kept) * t["r"][i]
        c = U.spread_factor(cal, t["spread"][i]) * np.ones_like(share)
        terms = (share * c * (cal.window * g * t["window"][i]) ** 2,
                 share * c * (cal.scatter * t["scatter"][i]) ** 2,
                 (cal.filtered_scatter * t["filtered_scatter"][i]) ** 2,
                 (amp * t["pattern"][i]) ** 2, (cal.sparse * t["sparse"][i]) ** 2)
        for k, v in zip(parts, terms, strict=True):
            parts[k].append(v[m])
        e = z[comp] - z[truth]
        er = z[raw] - z[truth]
        for k, v in zip(acc, (e, er, g * t["window"][i], t["scatter"][i], np.sqrt(sum(terms)),
                              c, share), strict=True):
            acc[k].append(v[m])
        ec = er - er[m].mean()
        d["acf1"].append(_acf(ec, m, 1))
        d["acf2"].append(_acf(ec, m, 2))
        d["true"].append((e[m] ** 2).mean() / (er[m] ** 2).mean())
        d["lin"].append((U._filter_linear(res, er)[m] ** 2).mean() / (er[m] ** 2).mean())
        spec = dctn_ortho(er - er.mean()) ** 2
        d["rtrue"].append(float(np.mean((_both(res.gain ** 2 * spec) / _both(spec))[m])))
        d["rmeth"].append(float(np.mean(t["r"][i][m])))
    cat = {k: np.concatenate(v) for k, v in {**parts, **acc}.items()}
    total = sum(np.nanmean(cat[k]) for k in parts)
    ok = np.isfinite(cat["sigma"])
    raw2 = ((z["raw_u"] - z["tu"]) ** 2 + (z["raw_v"] - z["tv"]) ** 2)[m].mean()
    held = float(np.minimum(res.power, res.noise ** 2).sum() / res.power.size) / raw2
    out = {"cov": 100 * np.mean(np.abs(cat["e"][ok]) <= cat["sigma"][ok]),
           "ratio": _rms(cat["e"]) / _rms(cat["sigma"]),
           **{k: 100 * np.nanmean(cat[k]) / total for k in parts},
           "c": np.nanmean(cat["c"]), "share": np.nanmean(cat["share"]),
           "raw_w": _rms(cat["eraw"]) / _rms(cat["gw"]),
           "raw_scat": _rms(cat["eraw"]) / _rms(cat["scatter_raw"]),
           "pass": _rms(cat["e"]) / _rms(cat["eraw"]),
           "smoothing": float(np.mean(z["smoothing"][m])) if "smoothing" in z else 0.0,
           "held": held, **{k: float(np.mean(v)) for k, v in d.items()}}
    out["needed"] = (out["true"] - out["rmeth"]) / (1.0 - out["rmeth"])
    out["bins"] = {}
    e, s = np.abs(cat["e"][ok]), cat["sigma"][ok]
    for name, x in (("sigma", s), ("W/scatter", (cat["gw"] / cat["scatter_raw"])[ok])):
        edges = np.nanquantile(x, [0.25, 0.5, 0.75])
        b = np.searchsorted(edges, x)
        out["bins"][name] = [(100 * np.mean(e[b == j] <= s[b == j]),
                              _rms(e[b == j]) / _rms(s[b == j])) for j in range(4)]
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cache", default=uf.DEFAULT_CACHE, type=uf.Path)
    ap.add_argument("--rows", nargs="+", default=list(DEFAULT_ROWS))
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--size", type=int, default=512)
    ap.add_argument("--table", choices=("shares", "filter", "bins"), default="shares")
    args = ap.parse_args()
    cal = U.CALIBRATIONS["accurate"]
    ours = [r for r in args.rows if not r.startswith("ind:")]
    ind = [r for r in args.rows if r.startswith("ind:")]
    folders = {}
    if ours:
        f = uf.make_fields(args.cache, "accurate", [args.size], args.seeds, ours)
        folders.update(dict.fromkeys(ours, f))
    if ind:
        f = uf.make_fields(args.cache, "accurate", [args.size], args.seeds, ind,
                           uf.INDEPENDENT_FILES)
        folders.update(dict.fromkeys(ind, f))
    head = {"shares": "| row | seed | cover % | err/σ | window | scatter | filtered | lock | "
                      "sparse | c | share | raw/W | raw/scatter | filtered/raw | acf 1, 2 | "
                      "smoothing px |",
            "filter": "| row | seed | truth: filtered/raw var | raw through the linear filter "
                      "| r (method) | r (true spectrum) | capped spectrum / raw var | kept "
                      "needed |",
            "bins": "| row | seed | by σ quartile: cover % (err/σ) | by W/scatter quartile |"}
    print(head[args.table])
    print("|" + "---|" * (head[args.table].count("|") - 1))
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        for row, seed in itertools.product(args.rows, args.seeds):
            d = analyse(folders[row] / f"accurate-{args.size}-{row}-{seed}.npz", args.size,
                        cal)
            if args.table == "shares":
                print(f"| {row} | {seed} | {d['cov']:.1f} | {d['ratio']:.2f} | {d['win']:.0f} "
                      f"| {d['scat']:.0f} | {d['filt']:.0f} | {d['lock']:.0f} | "
                      f"{d['sparse']:.0f} | {d['c']:.2f} | {d['share']:.2f} | "
                      f"{d['raw_w']:.2f} | {d['raw_scat']:.2f} | {d['pass']:.2f} | "
                      f"{d['acf1']:.2f}, {d['acf2']:.2f} | {d['smoothing']:.1f} |", flush=True)
            elif args.table == "filter":
                print(f"| {row} | {seed} | {d['true']:.3f} | {d['lin']:.3f} | "
                      f"{d['rmeth']:.3f} | {d['rtrue']:.3f} | {d['held']:.2f} | "
                      f"{d['needed']:.3f} |", flush=True)
            else:
                cells = [" ".join(f"{a:.0f} ({b:.2f})" for a, b in d["bins"][k])
                         for k in ("sigma", "W/scatter")]
                print(f"| {row} | {seed} | {cells[0]} | {cells[1]} |", flush=True)


if __name__ == "__main__":
    main()
