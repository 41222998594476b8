"""Robustness of every preset on hard and real images, beside OpenPIV (a benchmark).

    python bench/robustness.py [--size 1024] [--configs accurate peer-like ...]
                               [--rows clean snr-5 ...] [--no-openpiv] [--no-mtf]

Prints issue 13's table: rows are the package's named synthetic conditions
(``pairs_cl.synthetic.CONDITIONS``: by default the clean vortex, SNR 5, 25 % pair loss,
d = 1.2 px particles, 0.01 particles/px) and OpenPIV's real pair exp1_001
(``tests/_samples.py`` fetches it from the ``openpiv`` wheel and caches it); columns are
the configurations (every preset, the variants of :data:`VARIANTS`) and OpenPIV's
``windef`` multipass with the settings of ``bench/peer_openpiv.py`` (4 passes
64/32 -> 32/16 -> 32/8 -> 32/8, B-spline 3 deformation, normalised median test; its
scipy backend, run in this process when ``openpiv`` imports) and PaIRS-UniNa's C core with
those of ``bench/peer_pairs.py`` (in ``bench/.venv-pairs`` when ``bench/setup_peers.sh``
made it).

* synthetic rows: RMS of the error vectors' length in px over the vectors at least
  40 px from the image border (and in the fluid), against the exact field;
* the real row: the share of vectors failing an independent normalized median test
  (Westerweel & Scarano 2005: eps 0.1 px, threshold 2, 3x3; ``_samples.median_outliers``,
  not the engine's validation);
* MTF rows: the amplitude ratio of v = 0.5 sin(2 pi x / lambda) for lambda = 48 and 32 px
  (``pairs_cl.mtf.measured_response``, 256x1024, validation off: the linear method; the
  peers with their validation on, fitted the same way by :func:`peer_mtf`).
"""

from __future__ import annotations

import argparse
import contextlib
import io
import os
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

import pairs_cl
from pairs_cl import mtf, synthetic
from pairs_cl.config import PIVConfig

_HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(_HERE.parent / "tests"))
sys.path.insert(0, str(_HERE))

import _samples  # noqa: E402
from _runner_util import peer_field  # noqa: E402

DEFAULT_ROWS = ("clean", "snr-5", "loss-25", "diameter-1.2", "density-0.01")
MARGIN = 40


def _peer_like() -> PIVConfig:
    # what PaIRS-UniNa's GUI does by default: a Blackman velocity window over the whole
    # 32 px interrogation window, second-peak substitution, distance-weighted replacement,
    # on the passes of the accurate preset before issue 13
    c = _before()
    return c.replace(deformation=c.deformation.replace(velocity_window="blackman",
                                                       velocity_radius=16),
                     validation=c.validation.replace(substitute_peaks=1,
                                                     replacement="weighted"))


def _before() -> PIVConfig:
    from pairs_cl import presets

    return presets._accurate_blackman()


def _unfiltered() -> PIVConfig:
    # the shipped accurate preset with its noise-adaptive filter switched off (the control)
    return pairs_cl.preset("accurate").replace(denoise="none")


def _accurate_with(section: str, **changes) -> Callable[[], PIVConfig]:
    """A factory of the shipped accurate preset with ``changes`` to one of its sections
    (``correlation``, ``validation``, ``deformation``, ``preprocess``)."""
    def make() -> PIVConfig:
        c = pairs_cl.preset("accurate")
        return c.replace(**{section: getattr(c, section).replace(**changes)})
    return make


#: Configurations beside the presets (name -> factory), for the comparison and tuning:
#: ``accurate-before`` is the accurate preset before issue 13 (Blackman, 4 passes);
#: ``accurate-unfiltered`` the shipped one without its final noise-adaptive filter;
#: ``accurate-no-texture`` without its 'no signal' test, ``accurate-texture-only`` with it
#: by the texture alone (no particle count); ``accurate-unsmoothed`` without
#: its sparse-seeding smoothing; ``accurate-no-sparse-window`` without its sparse-window
#: arbitration; ``accurate-all-judged`` with it judging every window under 12 images (the
#: method before session 8); ``accurate-relaxed`` with its final iterations over-relaxed
#: in strong gradients (``gradient_relaxation = 2``); ``accurate-stationary`` /
#: ``accurate-no-stationary`` with ``PreprocessConfig.stationary`` 'auto' / 'none'.
VARIANTS: dict[str, Callable[[], PIVConfig]] = {"accurate-before": _before,
                                                "accurate-unfiltered": _unfiltered,
                                                # without the 'no signal' test
                                                "accurate-no-texture": _accurate_with(
                                                    "validation", signal_min=None,
                                                    signal_particles=None),
                                                # the 'no signal' test by the texture
                                                # alone (before the particle count)
                                                "accurate-texture-only": _accurate_with(
                                                    "validation", signal_particles=None),
                                                # without the sparse-seeding smoothing
                                                "accurate-unsmoothed": _accurate_with(
                                                    "deformation", sparse_smoothing=0.0),
                                                # without the sparse-window arbitration
                                                "accurate-no-sparse-window": _accurate_with(
                                                    "correlation", sparse_window=0.0),
                                                # arbitration of every window under 12
                                                # images, doubtful or not (before session 8)
                                                "accurate-all-judged": _accurate_with(
                                                    "correlation", sparse_window_always=None),
                                                # final iterations over-relaxed in strong
                                                # gradients (off in the preset)
                                                "accurate-relaxed": _accurate_with(
                                                    "deformation", gradient_relaxation=2.0),
                                                # the stationary light of the pair
                                                # taken away, or kept (pairs_cl.stationary)
                                                "accurate-stationary": _accurate_with(
                                                    "preprocess", stationary="auto"),
                                                "accurate-no-stationary": _accurate_with(
                                                    "preprocess", stationary="none"),
                                                "peer-like": _peer_like}


def config_of(name: str) -> PIVConfig:
    """A preset or a variant by name."""
    if name in VARIANTS:
        return VARIANTS[name]()
    return pairs_cl.preset(name)


def interior_errors(x, y, u, v, pair, shape, margin=MARGIN):
    """(du, dv) over the interior fluid vectors of a field on the grid x (nx), y (ny), or
    at the positions x, y (ny, nx)."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    if x.ndim == 1:
        yy, xx = np.meshgrid(y, x, indexing="ij")
    else:
        xx, yy = x, y
    tu, tv = pair.truth(xx, yy)
    h, w = shape
    inside = ((xx >= margin) & (xx <= w - 1 - margin) & (yy >= margin) & (yy <= h - 1 - margin)
              & pair.fluid_at(xx, yy))
    return (np.asarray(u) - tu)[inside], (np.asarray(v) - tv)[inside]


def rms(du, dv) -> float:
    """RMS of the error vectors' length, sqrt(mean(du^2 + dv^2)) (as bench_piv.py and the
    issue; docs/presets.md's older table is per component, smaller by sqrt 2); a NaN
    vector counts as a failure: inf."""
    e2 = np.asarray(du) ** 2 + np.asarray(dv) ** 2
    return float(np.sqrt(np.mean(e2))) if np.all(np.isfinite(e2)) else float("inf")


def openpiv_field(a, b):
    """(x, y, u, v) of OpenPIV's windef multipass (bench/peer_openpiv.py's settings,
    scipy backend) in pairs-cl's coordinates: in this process where openpiv imports, else
    in ``bench/.venv-openpiv`` (bench/setup_peers.sh); None when neither has it."""
    try:
        import peer_openpiv

        s = peer_openpiv.settings("scipy")
    except ImportError:
        return peer_field("peer_openpiv.py", ".venv-openpiv", a, b, ("--backend", "scipy"))
    with contextlib.redirect_stdout(io.StringIO()):  # its "Found 0 bad peak(s)" lines
        x, y, u, v = peer_openpiv.process(a.astype(np.float32), b.astype(np.float32), s)
    return x[0, :], y[:, 0], u, v


def pairs_field(a, b):
    """(x, y, u, v) of PaIRS-UniNa's C core (bench/peer_pairs.py's settings, the GUI's
    defaults matched to ``accurate``), run in ``bench/.venv-pairs`` (bench/setup_peers.sh),
    in pairs-cl's coordinates; or None when that environment is missing."""
    return peer_field("peer_pairs.py", ".venv-pairs", a, b, timeout=600.0)


PEERS = {"OpenPIV 0.26.1": openpiv_field, "PaIRS-UniNa 0.2.12": pairs_field}


class Runner:
    """Runs configurations on the rows, keeping one engine per configuration."""

    def __init__(self, size: int, seed: int = 1):
        self.shape = (size, size)
        self.seed = seed
        self._pairs: dict[str, synthetic.SyntheticPair] = {}
        self._engines: dict[str, pairs_cl.Engine] = {}
        self._real = None

    def pair(self, row: str) -> synthetic.SyntheticPair:
        if row not in self._pairs:
            self._pairs[row] = synthetic.condition_pair(row, self.shape, seed=self.seed)
        return self._pairs[row]

    def real(self):
        if self._real is None:
            self._real = _samples.openpiv_exp1()
        return self._real

    def engine(self, name: str, config: PIVConfig | None = None) -> pairs_cl.Engine:
        if name not in self._engines:
            self._engines[name] = pairs_cl.Engine(config or config_of(name))
        return self._engines[name]

    def synthetic_rms(self, name: str, row: str, config: PIVConfig | None = None) -> float:
        p = self.pair(row)
        ds = self.engine(name, config).process(p.frame_a, p.frame_b)
        return rms(*interior_errors(ds.x.values, ds.y.values, ds.u.values, ds.v.values, p,
                                    self.shape))

    def real_outliers(self, name: str, config: PIVConfig | None = None) -> float:
        pair, _ = self.real()
        if pair is None:
            return float("nan")
        ds = self.engine(name, config).process(*pair)
        return float(np.mean(_samples.median_outliers(ds.u.values, ds.v.values)))

    def peer_rms(self, peer: str, row: str) -> float | None:
        p = self.pair(row)
        out = PEERS[peer](p.frame_a, p.frame_b)
        if out is None:
            return None
        return rms(*interior_errors(*out, p, self.shape))

    def peer_outliers(self, peer: str) -> float | None:
        pair, _ = self.real()
        if pair is None:
            return None
        out = PEERS[peer](*pair)
        return None if out is None else float(np.mean(_samples.median_outliers(out[2], out[3])))


def mtf_of(config: PIVConfig, wavelength: float) -> float:
    """Amplitude ratio at ``wavelength`` px, 0.5 px amplitude, validation off."""
    return mtf.measured_response(mtf.without_validation(config), wavelength, amplitude=0.5,
                                 shape=(256, 1024), seed=3)


def peer_mtf(peer: str, wavelength: float) -> float | None:
    """A peer's amplitude ratio for v = 0.5 cos(2 pi x / wavelength) (the same pair as
    :func:`mtf_of` would render, 256x1024), fitted over vectors >= 96 px from the edges."""
    shape = (256, 1024)
    field = synthetic.Sinusoidal(0.5, wavelength, phase=0.5 * np.pi)
    p = synthetic.make_pair(shape, field, seed=3)
    out = PEERS[peer](p.frame_a, p.frame_b)
    if out is None:
        return None
    x, y, _, v = (np.asarray(a, float) for a in out)
    if x.ndim == 1:
        x = np.broadcast_to(x[None, :], v.shape)
    inner = (x >= 96) & (x <= shape[1] - 1 - 96) & np.isfinite(v)
    k = 2 * np.pi / wavelength
    basis = np.stack([np.cos(k * x[inner]), np.sin(k * x[inner])], axis=1)
    sol, *_ = np.linalg.lstsq(basis, v[inner], rcond=None)
    return float(sol[0] / 0.5)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=1024, help="square image side, px")
    ap.add_argument("--configs", nargs="*",
                    default=list(pairs_cl.preset_names()) + list(VARIANTS))
    ap.add_argument("--rows", nargs="+", default=list(DEFAULT_ROWS),
                    help=f"conditions, of: {', '.join(synthetic.condition_names())}")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--peers", nargs="*", default=list(PEERS), help="of: " + ", ".join(PEERS))
    ap.add_argument("--no-real", action="store_true")
    ap.add_argument("--no-mtf", action="store_true")
    args = ap.parse_args()
    run = Runner(args.size, args.seed)
    t0 = time.perf_counter()
    cols = list(args.configs) + list(args.peers)
    print(f"# {args.size}x{args.size} px synthetic pairs (seed {args.seed}), "
          f"load average {os.getloadavg()[0]:.1f}")
    print("| images | " + " | ".join(f"`{c}`" for c in cols) + " |")
    print("|---" * (len(cols) + 1) + "|")

    def line(label, values):
        cells = ["n/a" if v is None or (isinstance(v, float) and np.isnan(v)) else v
                 for v in values]
        print(f"| {label} | " + " | ".join(cells) + " |", flush=True)

    for row in args.rows:
        vals = [f"{run.synthetic_rms(c, row):.4f}" for c in args.configs]
        for peer in args.peers:
            o = run.peer_rms(peer, row)
            vals.append(None if o is None else f"{o:.4f}")
        line(f"{row}: {synthetic.CONDITIONS[row].description} (RMS px)", vals)
    if not args.no_real:
        pair, why = run.real()
        if pair is None:
            print(f"(real pair skipped: {why})")
        else:
            vals = [f"{100 * run.real_outliers(c):.2f} %" for c in args.configs]
            for peer in args.peers:
                o = run.peer_outliers(peer)
                vals.append(None if o is None else f"{100 * o:.2f} %")
            line("real pair exp1_001: vectors failing an independent normalized median test",
                 vals)
    if not args.no_mtf:
        for lam in (48.0, 32.0):
            vals = [f"{mtf_of(config_of(c), lam):.3f}" for c in args.configs]
            line(f"MTF at lambda = {lam:g} px (0.5 px amplitude)",
                 vals + [None if (m := peer_mtf(peer, lam)) is None else f"{m:.3f}"
                         for peer in args.peers])
    print(f"# {time.perf_counter() - t0:.0f} s, load average {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
