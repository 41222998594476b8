"""Refit the calibration of the per-vector uncertainty (pairs_cl.uncertainty) on a method.

One command, after any change of the method a calibration is for (its displacement, its
filter, its validation between passes):

    python bench/uncertainty_fit.py [--preset accurate] [--write]

1. It keeps, under ``--cache`` (default ``~/.cache/pairs-cl/uncertainty-fields``), what
   :func:`pairs_cl.uncertainty.vector_sigma` is made of for every condition of
   :data:`pairs_cl.synthetic.CONDITIONS`, size (``--sizes``, 512 and 1024 px) and seed
   (the fitted ``--seeds``, the ``--check-seeds`` and the ``--held-out`` seeds), one pair
   per file (``bench/uncertainty_fields.py``).  The folder is keyed by a fingerprint of
   the package's source, kernels and the preset's configuration: after a merge the pairs
   are made again, never read stale (other fingerprints' folders go once a day old).
2. It computes the terms of :func:`~pairs_cl.uncertainty.sigma_terms` (the window term,
   the curvature, the scatter before and after the final filter, the filter's variance
   factor, the peak-locking pattern, the peak width, the sparse-seeding term from the
   smoothing the engine applied, the brightness spread of the particle images the engine
   counted per window) and searches the weights
   (``--search local``, the default: Nelder-Mead from the shipped constants,
   ``--evaluations``; ``--search global``: differential evolution over :data:`BOUNDS`,
   ``--iterations`` generations) for the smallest worst |coverage - 68.3 %| over the
   conditions and sizes of ``--seeds``: the objective is their largest deviation (times
   0.3) plus the 8-norm of their deviations, on a smooth coverage (a logistic step of 5 %
   in |error| / σ).  The weights named by ``--fixed`` are kept
   (accurate's: its peak-locking width, 8.5 / px^2, the regression of the unfiltered
   error on the pattern against the truth, and its sparse exponent 1).  The default
   ``--seeds`` are :data:`~pairs_cl.uncertainty.CALIBRATION_SEEDS` (1 and 2), seed 3 is
   held out.
   The fit also takes the rows ``--independent`` (default :data:`INDEPENDENT_ROWS`,
   512 px: ``--independent-sizes``) of ``bench/independent_images.py``: images of the
   independent renderer (``tests/independent_render.py``), kept under their own folder
   (``PRESET-ind-HASH``, the hash also over the renderer's two files); the same seeds are
   fitted and held out.  That is the default for a method whose engine counts frame A's
   particle images (``CorrelationConfig.sparse_window``: ``accurate``): its
   brightness-spread term (:func:`~pairs_cl.uncertainty.spread_factor`) acts where the
   particle images differ in brightness, which only those rows have (pairs_cl.synthetic
   draws them equally bright).  They add ``--independent-weight`` (1) times the mean of
   their deviations beyond 3.5 points, each capped at 3 (a smooth count of the rows
   outside 68 +- 5 %: a row that no weight reaches does not pull every σ up, and the
   conditions are not traded for them).  ``--no-fit-independent``: those rows are a
   check only, reported beside the conditions (the default for the other methods).  The stationary
   reflection bands ('band', 'glow-band') are never among them: their error is the
   locked bias of a static pattern, not the random error σ describes.
3. It prints the shipped and the refitted constants' coverage side by side, per
   condition, size and seed class (fitted, check, held out), and the refitted
   ``Calibration(...)``; ``--write`` puts it into ``CALIBRATIONS`` in
   ``pairs_cl/uncertainty.py`` (the one place the constants live), where the tests read it.

Runtime on the shared 2-core machine at load 2-4: the 126 pairs of ``accurate`` (two
sizes, three seeds) ~2-4 min, the search ~4-8 min (``--iterations``), ~10 min in all;
``fast`` about the same; the 33 independent pairs (11 rows, 512 px, three seeds) 60 s at
load ~4; the global search on both generators 416 s.  Session 8, the pairs kept: the
local search on both generators 41 s, 47 s in all (load ~7).  Then run
``bench/uncertainty.py``, ``bench/independent_uncertainty.py`` and the slow tests of
``tests/test_uncertainty.py``, and copy the tables into ``docs/uncertainty.md``.
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import itertools
import re
import shutil
import textwrap
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np

import pairs_cl
from pairs_cl import synthetic, uncertainty
from pairs_cl.denoise import WienerResult
from pairs_cl.windows import make_grid

TARGET = 0.6827
KEYS = uncertainty.TERM_KEYS
#: the searched weights and their bounds
BOUNDS = {"window": (0.2, 2.0), "scatter": (0.0, 2.5), "filtered_scatter": (0.0, 2.5),
          "kept": (0.0, 1.0), "curvature_exponent": (0.0, 3.0),
          "lock_amplitude": (0.0, 3.0), "lock_width": (0.0, 25.0),
          "kept_per_doubling": (-0.2, 0.3), "sparse": (0.0, 5.0),
          "sparse_exponent": (0.25, 2.0), "spread_reference": (0.3, 0.8),
          "spread_exponent": (0.0, 5.0)}
#: weights that only a filtered method has (and ``sparse`` only a method with the
#: sparse-seeding smoothing)
FILTER_ONLY = ("filtered_scatter", "kept", "kept_per_doubling")
ROOT = Path(__file__).resolve().parent.parent
DEFAULT_CACHE = Path.home() / ".cache" / "pairs-cl" / "uncertainty-fields"
HELD_OUT_SEEDS = (3,)
#: the rows of bench/independent_images.py fitted beside pairs_cl.synthetic's conditions
#: (the independent renderer's images: shot noise, lognormal diameters, pixels of fill
#: factor 0.6, particles in a 3-D sheet); not its stationary reflection bands ('band',
#: 'glow-band'): their error is the locked bias of a static pattern, which no σ of the
#: random error describes
INDEPENDENT_ROWS = ("clean", "photons-8", "photons-4", "8bit", "sparse-0.01", "small-d1.2",
                    "tophat-loss25", "uniform-d1", "rankine", "shear", "dense-0.1")
INDEPENDENT_FILES = (ROOT / "tests" / "independent_render.py",
                     ROOT / "bench" / "independent_images.py")


def field_of(z, preset: str, size: int):
    """The engine's last field as :func:`vector_sigma` reads it, from a kept pair."""
    last = pairs_cl.preset(preset).passes[-1]
    grid = make_grid((size, size), last.window, last.step)
    assert grid.shape == z["u"].shape, (grid.shape, z["u"].shape)
    f = SimpleNamespace(grid=grid, stats=z["stats"], u=z["u"], v=z["v"], denoised=None,
                        unfiltered=None, seeding=z.get("smoothing"), counts=z.get("counts"))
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
    out["vectors"] = np.full(out["window"].shape, t["vectors"])
    out["e"] = np.abs(np.concatenate([(z["u"] - z["tu"])[m], (z["v"] - z["tv"])[m]]))
    return out


def sigma(cal, t):
    return uncertainty.combine(cal, *(t[k] for k in KEYS), t["width"][0], t["vectors"][0])


def coverage(cal, t) -> float:
    s = sigma(cal, t)
    ok = np.isfinite(s)
    return float(np.mean(t["e"][ok] <= s[ok]))


def smooth_coverage(cal, t) -> float:
    s = sigma(cal, t)
    ok = np.isfinite(s) & (s > 0)
    x = (np.log(t["e"][ok] + 1e-12) - np.log(s[ok])) / 0.05
    return float(np.mean(1.0 / (1.0 + np.exp(np.clip(x, -50, 50)))))


def fingerprint(preset: str) -> str:
    """A hash of what the kept pairs depend on: the package's Python source and kernels
    and the preset's configuration (not pairs_cl/uncertainty.py, where the constants
    live: the pairs keep the statistics and fields, not σ, and ``--write`` must not
    make them stale)."""
    h = hashlib.sha256(repr(pairs_cl.preset(preset)).encode())
    sources = [*(ROOT / "pairs_cl").rglob("*.py"), *(ROOT / "kernels").rglob("*.cl")]
    for path in sorted(p for p in sources if p.name != "uncertainty.py"):
        h.update(path.relative_to(ROOT).as_posix().encode())
        h.update(path.read_bytes())
    return h.hexdigest()[:16]


def make_fields(cache: Path, preset: str, sizes, seeds, conditions=None,
                extra: tuple = ()) -> Path:
    """The folder of kept pairs for the current source (made where missing): of
    ``conditions`` (default: every condition of pairs_cl.synthetic), under a folder
    whose fingerprint also covers the files ``extra`` (the independent renderer's, for
    its rows: ``ind-`` folders)."""
    from uncertainty_fields import keep_all

    tag = f"{preset}-ind" if extra else preset
    h = hashlib.sha256(fingerprint(preset).encode())
    for path in extra:
        h.update(Path(path).read_bytes())
    folder = cache / f"{tag}-{h.hexdigest()[:16] if extra else fingerprint(preset)}"
    # pairs of another source are never read again; removed once a day old (not at once:
    # another checkout may be fitting on them now)
    for old in cache.glob(f"{tag}-*"):
        if (old.is_dir() and old != folder and (extra or not old.name.startswith(f"{preset}-ind-"))
                and time.time() - old.stat().st_mtime > 86400):
            shutil.rmtree(old, ignore_errors=True)
    t = time.perf_counter()
    made = keep_all(folder, preset, sizes, seeds,
                    list(synthetic.CONDITIONS) if conditions is None else list(conditions))
    print(f"# {made} pairs made in {time.perf_counter() - t:.0f} s under {folder}", flush=True)
    return folder


def write_calibration(cal) -> None:
    """Replace the ``"METHOD": Calibration(...)`` entry of ``CALIBRATIONS`` in
    pairs_cl/uncertainty.py with ``cal``."""
    path = ROOT / "pairs_cl" / "uncertainty.py"
    path.write_text(with_calibration(path.read_text(), cal))
    print(f"# written into {path}")


def with_calibration(text: str, cal) -> str:
    """``text`` (pairs_cl/uncertainty.py's) with its ``cal.method`` entry of
    ``CALIBRATIONS`` replaced by ``cal``, wrapped for the line length."""
    items = [f"{f.name}={_short(getattr(cal, f.name))}" for f in dataclasses.fields(cal)]
    lines = textwrap.wrap(", ".join(items), 84, break_long_words=False)
    entry = f'    "{cal.method}": Calibration(\n' + "".join(
        f"        {line}\n" for line in lines)[:-1] + "),\n"
    pattern = re.compile(rf'    "{re.escape(cal.method)}": Calibration\((?:[^()]|\([^()]*\))*\),\n')
    if len(pattern.findall(text)) != 1:
        raise SystemExit(f"pairs_cl/uncertainty.py: no single CALIBRATIONS entry for "
                         f"{cal.method!r}; paste the line above by hand")
    return pattern.sub(lambda _: entry, text)


def _short(x):
    """A constant as the module writes it: four significant digits."""
    return f'"{x}"' if isinstance(x, str) else repr(float(f"{float(x):.4g}"))


def main() -> None:
    from scipy import optimize

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cache", type=Path, default=DEFAULT_CACHE)
    ap.add_argument("--preset", default="accurate")
    ap.add_argument("--sizes", type=int, nargs="+", default=[512, 1024])
    ap.add_argument("--seeds", type=int, nargs="+", default=list(uncertainty.CALIBRATION_SEEDS))
    ap.add_argument("--check-seeds", type=int, nargs="*",
                    default=list(uncertainty.CHECK_SEEDS))
    ap.add_argument("--held-out", type=int, nargs="*", default=list(HELD_OUT_SEEDS))
    ap.add_argument("--independent", nargs="*", default=list(INDEPENDENT_ROWS),
                    help="rows of bench/independent_images.py reported beside the conditions "
                    "(none: pairs_cl.synthetic's only)")
    ap.add_argument("--fit-independent", action=argparse.BooleanOptionalAction, default=None,
                    help="fit on the --independent rows too (default: yes for a method whose "
                    "engine counts the particle images: its brightness-spread term acts on "
                    "those rows only; --no-fit-independent: they are a check, reported only)")
    ap.add_argument("--independent-weight", type=float, default=1.0,
                    help="the weight in the objective of the independent rows' mean "
                    "deviation beyond 3.5 points, each capped at 3 points")
    ap.add_argument("--independent-sizes", type=int, nargs="+", default=[512])
    ap.add_argument("--sample", type=int, default=3000, help="components per pair in the fit")
    ap.add_argument("--search", choices=("local", "global"), default="local",
                    help="local: Nelder-Mead from the start (the shipped constants), "
                    "--evaluations of the objective; global: differential evolution over "
                    "BOUNDS, --iterations generations")
    ap.add_argument("--evaluations", type=int, default=1500,
                    help="of the local search")
    ap.add_argument("--iterations", type=int, default=120,
                    help="of the global search; 0: no search, the shipped constants' table")
    ap.add_argument("--fixed", nargs="*", default=None,
                    help="weights kept at the module's values (default: accurate's lock "
                    "width, from the truth regression, and its sparse exponent 1; none for "
                    "the other methods)")
    ap.add_argument("--start", nargs="*", default=[], metavar="NAME=VALUE",
                    help="start the search here instead of at the shipped constants")
    ap.add_argument("--write", action="store_true",
                    help="put the refitted constants into pairs_cl/uncertainty.py")
    args = ap.parse_args()
    t_start = time.perf_counter()
    all_seeds = sorted({*args.seeds, *args.check_seeds, *args.held_out})
    folder = make_fields(args.cache, args.preset, args.sizes, all_seeds)
    ind_names = [f"ind:{row}" for row in args.independent]
    ind_folder = (make_fields(args.cache, args.preset, args.independent_sizes, all_seeds,
                              ind_names, INDEPENDENT_FILES) if ind_names else None)
    groups = [(folder, args.sizes, list(synthetic.CONDITIONS)),
              (ind_folder, args.independent_sizes, ind_names)]
    cal0 = uncertainty.calibration_for(pairs_cl.preset(args.preset))
    filtered = pairs_cl.preset(args.preset).denoise != "none"
    fixed = args.fixed if args.fixed is not None else (
        ["lock_width", "sparse_exponent"] if args.preset == "accurate" else [])
    sparse = pairs_cl.preset(args.preset).deformation.sparse_smoothing > 0
    # the engine counts frame A's particle images only for the sparse windows
    counted = pairs_cl.preset(args.preset).correlation.sparse_window > 0
    if args.fit_independent is None:
        args.fit_independent = counted and bool(ind_names)
    names = [n for n in BOUNDS if (filtered or n not in FILTER_ONLY)
             and (sparse or not n.startswith("sparse"))
             and (counted or not n.startswith("spread")) and n not in fixed]
    start = cal0
    if counted and cal0.spread_exponent == 0.0:
        # a calibration from before the brightness-spread term: start it where it acts
        start = dataclasses.replace(start, spread_reference=0.55, spread_exponent=2.0)
    start = dataclasses.replace(start, **{k: float(v) for k, v in
                                          (item.split("=", 1) for item in args.start)})
    rng = np.random.default_rng(0)

    def gather(seeds, sample=None):
        data = {}
        for where, size, seed, name in ((w, *c) for w, sizes, names in groups
                                        for c in itertools.product(sizes, seeds, names)):
            t = terms(where / f"{args.preset}-{size}-{name}-{seed}.npz", args.preset,
                      size, cal0)
            if sample and t["e"].size > sample:
                idx = rng.permutation(t["e"].size)[:sample]
                t = {k: v[idx] for k, v in t.items()}
            data[(size, seed, name)] = t
        return data

    fit = gather(args.seeds, args.sample)
    if not args.fit_independent:
        fit = {k: v for k, v in fit.items() if not k[2].startswith("ind:")}

    def cal_of(p):
        return dataclasses.replace(start, **{n: float(np.clip(x, *BOUNDS[n]))
                                             for n, x in zip(names, p, strict=True)})

    independent = np.array([k[2].startswith("ind:") for k in fit])

    def objective(p):
        """The conditions' 8-norm of |coverage - 68.3 %| plus 0.3 times their largest;
        plus, for the independent rows, the mean of their deviations beyond 3.5 points,
        each capped at 3 (a count of the rows outside 68 +- 5 % made smooth: a row that
        no weight reaches, SNR 4, does not pull every other σ up)."""
        cal = cal_of(p)
        dev = np.abs(np.array([smooth_coverage(cal, t) for t in fit.values()]) - TARGET)
        ours = dev[~independent]
        out = np.mean(ours**8) ** 0.125 + 0.3 * ours.max()
        if independent.any():
            out += args.independent_weight * np.mean(
                np.clip(dev[independent] - 0.035, 0.0, 0.03))
        return float(out)

    x0 = [float(np.clip(getattr(start, n), *BOUNDS[n])) for n in names]
    t = time.perf_counter()
    if args.iterations > 0 and args.search == "local":
        res = optimize.minimize(objective, x0, method="Nelder-Mead",
                                options={"maxfev": args.evaluations, "xatol": 1e-3,
                                         "fatol": 1e-5})
    elif args.iterations > 0:
        res = optimize.differential_evolution(objective, [BOUNDS[n] for n in names],
                                              maxiter=args.iterations, popsize=12,
                                              tol=1e-7, seed=1, polish=False, x0=x0)
    else:  # --iterations 0: the table of the start (the shipped constants) only
        res = SimpleNamespace(x=x0, fun=objective(x0))
    cal = cal_of(res.x)
    shipped = [float(np.clip(getattr(cal0, n), *BOUNDS[n])) for n in names]
    print(f"# search: {time.perf_counter() - t:.0f} s, objective {objective(shipped):.4f} "
          f"(shipped), {objective(x0):.4f} (start) -> {res.fun:.4f}")
    classes = (("fitted", args.seeds), ("check", args.check_seeds),
               ("held out", args.held_out))
    table = {}
    for label, seeds in classes:
        if not seeds:
            continue
        for key, t in gather(seeds).items():
            table[key] = (label, coverage(cal0, t), coverage(cal, t))
    print("| condition | size | seed | shipped | refitted |\n|---|---|---|---|---|")
    for (size, seed, name), (label, before, after) in sorted(
            table.items(), key=lambda kv: (kv[0][2], kv[0][0], kv[0][1])):
        if name.startswith("ind:") and not args.fit_independent:
            label = "not fitted"
        print(f"| {name} | {size} | {seed} ({label}) | {100 * before:.1f} % | "
              f"{100 * after:.1f} % |")
    for label, _ in classes:
        for gen, size in itertools.product(("synthetic", "independent"),
                                           sorted({*args.sizes, *args.independent_sizes})):
            rows = [v for (s, _, n), v in table.items() if v[0] == label and s == size
                    and n.startswith("ind:") == (gen == "independent")]
            if not rows:
                continue
            for i, which in ((1, "shipped"), (2, "refitted")):
                c = [r[i] for r in rows]
                out = sum(abs(x - TARGET) > 0.05 for x in c)
                seeds_of = label if gen == "synthetic" or args.fit_independent else (
                    f"{label} seeds (not fitted: a check)")
                print(f"# {seeds_of}, {gen}, {size} px, {which}: {100 * min(c):.1f}-"
                      f"{100 * max(c):.1f} %, worst {100 * max(abs(x - TARGET) for x in c):.1f}"
                      f" points, {out} of {len(c)} outside 68 +- 5 %")
    print(cal)
    if args.write:
        write_calibration(cal)
    print(f"# {time.perf_counter() - t_start:.0f} s in all")


if __name__ == "__main__":
    main()
