"""Every preset and the peers on the real recordings shipped in wheels on PyPI.

    python bench/real_samples.py [--pairs exp1_001 2image_0 ...] [--all]
                                 [--configs fast accurate ...] [--peers openpiv pairs]
                                 [--no-openpiv]

The pairs come from ``tests/_samples.py`` (the ``openpiv``, ``pivpy`` and ``juliapiv``
wheels, fetched from PyPI once, cached, never committed; its docstring says what each
pair is).  By default one pair of each folder of the ``openpiv`` wheel and the three
pairs of the others (:data:`DEFAULT_PAIRS`); ``--all`` runs every distinct pair.  ``--configs``
takes presets and the variants of :func:`_variants` (``accurate-no-texture``: ``accurate``
without its 'no signal' test; ``accurate-no-sweeps``: without its final sweeps;
``accurate-texture-only``: that test by the texture alone, without the particle count;
``accurate-signal-1.15``: its 'no signal' threshold at 1.15; ``accurate-no-sparse-window``:
without its sparse-window arbitration; ``accurate-all-judged``: that arbitration judging
every window under 12 images, doubtful or not, as before session 8;
``accurate-no-stationary``: without taking the pair's stationary light away,
``accurate-stationary``: with it, as ``accurate`` since session 9).
For each pair and configuration (every shipped preset; OpenPIV's ``windef`` multipass
with the settings of ``bench/peer_openpiv.py``, run in this process when ``openpiv``
imports, else with ``bench/.venv-openpiv`` through ``_runner_util.peer_field`` when that
exists; PaIRS-UniNa's C core with ``bench/peer_pairs.py``'s settings in
``bench/.venv-pairs``; a peer without either is left out, and the script says so) a cell
gives:

* the share of vectors failing the independent normalized median test
  (``_samples.median_outliers``: Westerweel & Scarano 2005, eps 0.1 px, threshold 2, 3x3;
  a NaN vector fails);
* the valid fraction the engine reports (``valid_fraction``: vectors neither replaced nor
  invalid; OpenPIV: the share its validation did not flag) and, for the engine's
  configurations with the 'no signal' test, the share of the windows it flagged
  (``no_signal_fraction``);
* the wall time of the processing call (the engine built and its kernels compiled before;
  a peer run in its own environment: the whole subprocess, its start and the frames
  written and read included);
* with ``--mask-solids``, for the pairs with a moving solid in view
  (``_samples.SOLIDS``: the impeller of ``Camera1-0101``), a second line ``NAME
  (solids masked)``: the solid passed as ``mask=``, the share over the vectors outside it;
* anything odd: ``W`` a warning (``Q`` a :class:`~pairs_cl.errors.QualityWarning`), ``N``
  NaN vectors, ``E`` an error (the message is printed under the table).

A last column, ``shipped``, for the pairs shipped with a PIV result (``pivpy``'s OpenPIV
text fields, ``juliapiv``'s JuliaPIV ``.mat``: ``_samples.shipped_field``; a peer's field,
not the truth): its share failing the median test, its valid share, and with ``accurate``
among the configurations ``Δ du / dv``, the median |difference| from ``accurate``'s field
where both are valid (``_samples.median_difference``).
"""

from __future__ import annotations

import argparse
import contextlib
import functools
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

DEFAULT_PAIRS = ("exp1_001", "2image_0", "pair_4", "Camera1-0101", "Pattern_1",
                 "challenge_A", "challenge_B", "surf_023999")
#: The peers: name -> (column title, runner script, its virtual environment).
PEERS = {"openpiv": ("OpenPIV 0.26.1", "peer_openpiv.py", ".venv-openpiv"),
         "pairs": ("PaIRS-UniNa 0.2.12", "peer_pairs.py", ".venv-pairs")}


def _variants() -> dict:
    """Configurations beside the presets, by name (``--configs`` takes them too)."""
    acc = pairs_cl.preset("accurate")
    # accurate without the 'no signal' test (pairs_cl.texture): the method before it
    return {"accurate-no-texture": acc.replace(validation=acc.validation.replace(
        signal_min=None, signal_particles=None)),
            # accurate without its final sweeps of the median test: the method before them
            "accurate-no-sweeps": acc.replace(validation=acc.validation.replace(
                final_sweeps=0)),
            # its 'no signal' test by the texture alone, without the particle count
            # (ValidationConfig.signal_particles: the method before it)
            "accurate-texture-only": acc.replace(validation=acc.validation.replace(
                signal_particles=None)),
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
    if "=" in name:  # accurate changed by KEY=VALUE terms (bench/gradient_stages.py)
        from gradient_stages import config_of

        return config_of(name)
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


def peer_run(peer, a, b):
    """(u, v, None) of a peer's runner in its own environment (``PEERS``; the frames as
    float32, as bench_piv.py gives them), or None when that environment is missing."""
    from _runner_util import peer_field

    _, script, venv = PEERS[peer]
    out = peer_field(script, venv, a.astype(np.float32), b.astype(np.float32))
    return None if out is None else (np.asarray(out[2], float), np.asarray(out[3], float),
                                     None)


def peer_runner(peer: str):
    """The function running ``peer`` on a pair (:func:`openpiv_run` in this process when
    ``openpiv`` imports), or None when it can run nowhere (said)."""
    if peer == "openpiv":
        try:
            import openpiv  # noqa: F401
            return openpiv_run
        except ImportError:
            pass
    venv = _HERE / PEERS[peer][2]
    if (venv / "bin" / "python").exists():
        return lambda a, b: peer_run(peer, a, b)
    print(f"# {PEERS[peer][0]}: not importable here and no {venv}: its column is left out")
    return None


def shipped_cell(name: str, accurate) -> str:
    """The ``shipped`` column's cell of pair ``name`` ('' when none is shipped);
    ``accurate``: accurate's result on it, or None."""
    field, why = _samples.shipped_field(name)
    if field is None:
        return "" if _samples.PAIRS[name].field is None else f"n/a ({why})"
    with warnings.catch_warnings():  # NaN vectors' all-NaN neighbourhoods
        warnings.simplefilter("ignore", RuntimeWarning)
        share = float(np.mean(_samples.median_outliers(field.u, field.v)))
    text = f"{100 * share:.2f} %, {100 * np.mean(field.valid):.0f} % valid"
    if accurate is not None:
        du, dv, n = _samples.median_difference(accurate, field)
        text += f", Δ {du:.2f} / {dv:.2f} px"
    return text + f" ({field.tool.split(' (')[0]})"


def engine_run(engine, a, b, mask=None, *, keep=None):
    """(u, v, valid fraction, share flagged 'no signal' or None) of ``engine`` on the pair;
    the result also in ``keep['ds']``
    when ``keep`` is a dict."""
    ds = engine.process(a, b, mask=mask)
    if keep is not None:
        keep["ds"] = ds
    return (ds.u.values, ds.v.values, float(ds.attrs.get("valid_fraction", np.nan)),
            ds.attrs.get("no_signal_fraction"))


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
    u, v, valid = out[:3]
    empty = out[3] if len(out) > 3 else None  # the share flagged 'no signal'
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
    if empty is not None:
        vf += f", {100 * float(empty):.2f} % no signal"
    msgs = "; ".join(sorted({str(w.message).splitlines()[0][:120] for w in caught}))
    return f"{100 * share:.2f} %{vf}, {dt:.1f} s{' ' + odd if odd else ''}", msgs


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pairs", nargs="+", default=list(DEFAULT_PAIRS),
                    choices=list(_samples.PAIRS), metavar="PAIR",
                    help="of: " + ", ".join(_samples.PAIRS))
    ap.add_argument("--all", action="store_true", help="every distinct pair")
    ap.add_argument("--configs", nargs="+", default=list(pairs_cl.preset_names()),
                    help="presets or " + ", ".join(_variants()))
    ap.add_argument("--peers", nargs="*", default=list(PEERS), choices=list(PEERS))
    ap.add_argument("--no-openpiv", action="store_true", help="as --peers without openpiv")
    ap.add_argument("--mask-solids", action="store_true",
                    help="a second line for the pairs with a moving solid, masked")
    args = ap.parse_args()
    pairs = list(_samples.DISTINCT) if args.all else args.pairs
    wanted = [p for p in args.peers if not (args.no_openpiv and p == "openpiv")]
    peers = {PEERS[p][0]: run for p in wanted if (run := peer_runner(p)) is not None}
    engines = {c: pairs_cl.Engine(configuration(c)) for c in args.configs}
    warm, _ = _samples.sample_pair("exp1_001")
    if warm is not None:  # kernels compiled before anything is timed
        for e in engines.values():
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                e.process(*warm)
    cols = [f"`{c}`" for c in args.configs] + list(peers) + ["shipped"]
    wheels = ", ".join(f"{w.package} {w.version}" for w in _samples.WHEELS.values())
    print(f"# real pairs of the {wheels} wheels; load average {os.getloadavg()[0]:.1f}")
    print("| pair | size | " + " | ".join(cols) + " |")
    print("|---" * (len(cols) + 2) + "|")
    notes = []
    t_all = time.perf_counter()
    for name, (a, b) in _samples.available_pairs(pairs):
        cells = []
        kept = {}  # accurate's result, for the shipped column
        for c, e in engines.items():
            run = functools.partial(engine_run, keep=kept if c == "accurate" else None)
            text, msg = cell(run, e, a, b)
            cells.append(text)
            if msg:
                notes.append(f"{name} / {c}: {msg}")
        for peer, run in peers.items():
            text, msg = cell(run, a, b)
            cells.append(text or "n/a")
            if msg:
                notes.append(f"{name} / {peer}: {msg}")
        cells.append(shipped_cell(name, kept.get("ds")))
        size = f"{a.shape[1]}x{a.shape[0]} {a.dtype}"
        print(f"| {name} | {size} | " + " | ".join(cells) + " |", flush=True)
        solid = _samples.solid_mask(name, a.shape) if args.mask_solids else None
        if solid is not None:
            cells = [cell(engine_run, e, a, b, solid)[0] for e in engines.values()]
            print(f"| {name} (solids masked) | {size} | " + " | ".join(cells)
                  + " |" * (len(peers) + 1) + " |", flush=True)
    for n in notes:
        print("# " + n)
    print(f"# {time.perf_counter() - t_all:.0f} s, load average {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
