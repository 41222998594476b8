"""Every preset and OpenPIV on the real recordings shipped in the ``openpiv`` wheel.

    python bench/real_samples.py [--pairs exp1_001 2image_0 ...] [--all]
                                 [--configs fast accurate ...] [--no-openpiv]

The pairs come from ``tests/_samples.py`` (fetched from PyPI once, cached, never
committed; its docstring says what each pair is).  By default one pair of each folder of
the wheel (:data:`DEFAULT_PAIRS`); ``--all`` runs every distinct pair.  ``--configs``
takes presets and the variants of :func:`_variants` (``accurate-no-texture``: ``accurate``
without its 'no signal' test; ``accurate-no-sweeps``: without its final sweeps;
``accurate-signal-1.15``: its 'no signal' threshold at 1.15; ``accurate-no-sparse-window``:
without its sparse-window arbitration; ``accurate-all-judged``: that arbitration judging
every window under 12 images, doubtful or not, as before session 8;
``accurate-no-stationary``: without taking the pair's stationary light away,
``accurate-stationary``: with it, as ``accurate`` since session 9).
For each pair and configuration (every shipped preset, and OpenPIV's ``windef`` multipass
with the settings of ``bench/peer_openpiv.py``, run in this process when ``openpiv``
imports) a cell gives:

* the share of vectors failing the independent normalized median test
  (``_samples.median_outliers``: Westerweel & Scarano 2005, eps 0.1 px, threshold 2, 3x3;
  a NaN vector fails);
* the valid fraction the engine reports (``valid_fraction``: vectors neither replaced nor
  invalid; OpenPIV: the share its validation did not flag);
* the wall time of the processing call (the engine built and its kernels compiled before);
* with ``--mask-solids``, for the pairs with a moving solid in view
  (``_samples.SOLIDS``: the impeller of ``Camera1-0101``), a second line ``NAME
  (solids masked)``: the solid passed as ``mask=``, the share over the vectors outside it;
* anything odd: ``W`` a warning (``Q`` a :class:`~pairs_cl.errors.QualityWarning`), ``N``
  NaN vectors, ``E`` an error (the message is printed under the table).
"""

from __future__ import annotations

import argparse
import contextlib
import io
import os
import sys
import time
import warnings
from pathlib import Path

import numpy as np

import pairs_cl
from pairs_cl.errors import QualityWarning

_HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(_HERE.parent / "tests"))
sys.path.insert(0, str(_HERE))

import _samples  # noqa: E402

DEFAULT_PAIRS = ("exp1_001", "2image_0", "pair_4", "Camera1-0101", "Pattern_1")


def _variants() -> dict:
    """Configurations beside the presets, by name (``--configs`` takes them too)."""
    acc = pairs_cl.preset("accurate")
    # accurate without the 'no signal' test (pairs_cl.texture): the method before it
    return {"accurate-no-texture": acc.replace(validation=acc.validation.replace(
        signal_min=None)),
            # accurate without its final sweeps of the median test: the method before them
            "accurate-no-sweeps": acc.replace(validation=acc.validation.replace(
                final_sweeps=0)),
            # its 'no signal' threshold at 1.15 (bench/independent_images.py)
            "accurate-signal-1.15": acc.replace(validation=acc.validation.replace(
                signal_min=1.15)),
            # accurate without its sparse-window arbitration (pairs_cl.sparse_window)
            "accurate-no-sparse-window": acc.replace(correlation=acc.correlation.replace(
                sparse_window=0.0)),
            # its arbitration judging every window under 12 images, doubtful or not
            # (before session 8: docs/presets.md, "Sparse windows")
            "accurate-all-judged": acc.replace(correlation=acc.correlation.replace(
                sparse_window_always=None)),
            # its final iterations over-relaxed in strong gradients (pairs_cl.relaxation)
            "accurate-relaxed": acc.replace(deformation=acc.deformation.replace(
                gradient_relaxation=2.0)),
            # the pair's stationary light taken away or kept (pairs_cl.stationary)
            "accurate-stationary": acc.replace(preprocess=acc.preprocess.replace(
                stationary="auto")),
            "accurate-no-stationary": acc.replace(preprocess=acc.preprocess.replace(
                stationary="none"))}


def configuration(name: str):
    return _variants()[name] if name in _variants() else pairs_cl.preset(name)


def openpiv_run(a, b):
    """(u, v, None) of OpenPIV's windef (bench/peer_openpiv.py's settings, scipy backend;
    it returns no flags of its last pass, so no valid fraction), or None when openpiv does
    not import."""
    try:
        import peer_openpiv
    except ImportError:
        return None
    s = peer_openpiv.settings("scipy")
    with contextlib.redirect_stdout(io.StringIO()):  # its "Found 0 bad peak(s)" lines
        _, _, u, v = peer_openpiv.process(a.astype(np.float32), b.astype(np.float32), s)
    return np.asarray(u, float), np.asarray(v, float), None


def engine_run(engine, a, b, mask=None):
    ds = engine.process(a, b, mask=mask)
    return ds.u.values, ds.v.values, float(ds.attrs.get("valid_fraction", np.nan))


def cell(fn, *args):
    """(text, error message or '') of one run."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        t0 = time.perf_counter()
        try:
            out = fn(*args)
        except Exception as exc:  # a benchmark reports, never stops
            return "E", f"{type(exc).__name__}: {exc}"
        dt = time.perf_counter() - t0
    if out is None:
        return None, ""
    u, v, valid = out
    odd = ""
    if any(issubclass(w.category, QualityWarning) for w in caught):
        odd += "Q"
    elif caught:
        odd += "W"
    finite = np.isfinite(u) & np.isfinite(v)
    masked = len(args) > 3 and args[3] is not None  # engine_run's mask: NaN there
    nan = int(np.sum(~finite))
    if nan and not masked:
        odd += f"N{nan}"
    with warnings.catch_warnings():  # the masked windows' all-NaN neighbourhoods
        warnings.simplefilter("ignore", RuntimeWarning)
        out = _samples.median_outliers(u, v)
        share = float(np.mean(out[finite])) if masked else float(np.mean(out))
    vf = "" if valid is None or np.isnan(valid) else f", {100 * valid:.0f} % valid"
    msgs = "; ".join(sorted({str(w.message).splitlines()[0][:120] for w in caught}))
    return f"{100 * share:.2f} %{vf}, {dt:.1f} s{' ' + odd if odd else ''}", msgs


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pairs", nargs="+", default=list(DEFAULT_PAIRS),
                    help="of: " + ", ".join(_samples.PAIRS))
    ap.add_argument("--all", action="store_true", help="every distinct pair")
    ap.add_argument("--configs", nargs="+", default=list(pairs_cl.preset_names()),
                    help="presets or " + ", ".join(_variants()))
    ap.add_argument("--no-openpiv", action="store_true")
    ap.add_argument("--mask-solids", action="store_true",
                    help="a second line for the pairs with a moving solid, masked")
    args = ap.parse_args()
    pairs = list(_samples.DISTINCT) if args.all else args.pairs
    try:
        import openpiv
        peer = f"OpenPIV {openpiv.__version__}"
    except ImportError:
        peer = None
        print("# openpiv is not importable here: its column is left out")
    if args.no_openpiv:
        peer = None
    engines = {c: pairs_cl.Engine(configuration(c)) for c in args.configs}
    warm, _ = _samples.openpiv_pair("exp1_001")
    if warm is not None:  # kernels compiled before anything is timed
        for e in engines.values():
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                e.process(*warm)
    cols = [f"`{c}`" for c in args.configs] + ([peer] if peer else [])
    print(f"# real pairs of the openpiv {_samples.OPENPIV_VERSION} wheel; "
          f"load average {os.getloadavg()[0]:.1f}")
    print("| pair | size | " + " | ".join(cols) + " |")
    print("|---" * (len(cols) + 2) + "|")
    notes = []
    t_all = time.perf_counter()
    for name in pairs:
        pair, why = _samples.openpiv_pair(name)
        if pair is None:
            print(f"# {name} skipped: {why}")
            continue
        a, b = pair
        cells = []
        for c, e in engines.items():
            text, msg = cell(engine_run, e, a, b)
            cells.append(text)
            if msg:
                notes.append(f"{name} / {c}: {msg}")
        if peer:
            text, msg = cell(openpiv_run, a, b)
            cells.append(text or "n/a")
            if msg:
                notes.append(f"{name} / {peer}: {msg}")
        size = f"{a.shape[1]}x{a.shape[0]} {a.dtype}"
        print(f"| {name} | {size} | " + " | ".join(cells) + " |", flush=True)
        solid = _samples.solid_mask(name, a.shape) if args.mask_solids else None
        if solid is not None:
            cells = [cell(engine_run, e, a, b, solid)[0] for e in engines.values()]
            print(f"| {name} (solids masked) | {size} | " + " | ".join(cells)
                  + (" | |" if peer else " |"), flush=True)
    for n in notes:
        print("# " + n)
    print(f"# {time.perf_counter() - t_all:.0f} s, load average {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
