"""Presets against OpenPIV and PaIRS-UniNa on images of an independent renderer (a benchmark).

    python bench/independent_images.py [--size 512] [--configs accurate fast ...]
                                       [--rows clean photons-5 ...] [--peers ...]
                                       [--seeds 1 2]

The images come from ``tests/independent_render.py`` (its own physics: particles in a 3-D
slab moved through a Gaussian laser sheet, lognormal image diameters, Gaussian spots
integrated over pixels of fill factor 0.6, a camera with shot, dark and read noise, gain,
pedestal, quantisation and saturation) - not from ``pairs_cl.synthetic``, which the
presets were tuned on.  Rows are :data:`ROWS` (name -> description, scene factory);
columns the configurations and the peers of ``bench/robustness.py`` (OpenPIV 0.26.1
``windef``, 4 passes 64/32 -> 32/8, scipy backend, in ``bench/.venv-openpiv``; PaIRS-UniNa
0.2.12 C core, in ``bench/.venv-pairs``).

Each cell: ``RMS / outliers``: the RMS error-vector length (px) over the vectors at least
40 px from the image border, and the share of those vectors whose error is over 0.5 px
(a NaN vector counts as an outlier and is left out of the RMS).  ``--flags`` adds, for
pairs-cl, the share of interior vectors flagged 'no_signal' ("ns").  PaIRS-UniNa stops
("Not enough correct vectors") on frames of low grey levels (float 0..1, or particles a
few tens of DN above the background): it is then run on the frames times a gain that puts
their 99.9th percentile at 4000, and the cell says ``(xk)``.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import numpy as np

import pairs_cl

_HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(_HERE.parent / "tests"))
sys.path.insert(0, str(_HERE))

import independent_render as ir  # noqa: E402
from _runner_util import peer_field, peer_with_gain  # noqa: E402

MARGIN = 40
OUTLIER = 0.5


def _base(shape) -> ir.Scene:
    h, w = shape
    flow = ir.Burgers(centre=(0.5 * (w - 1) + 3.3, 0.5 * (h - 1) - 2.1), core=0.08 * w, peak=6.0)
    return ir.Scene(flow, shape=tuple(shape))


def _cam(**kw):
    return lambda s: replace(s, camera=replace(s.camera, **kw))


def _seed(**kw):
    return lambda s: replace(s, seeding=replace(s.seeding, **kw))


def _bg(**kw):
    return lambda s: replace(s, background=replace(s.background, **kw))


def _both(*fs):
    def f(s):
        for g in fs:
            s = g(s)
        return s
    return f


def _flow(make):
    return lambda s: replace(s, flow=make(s.shape))


# photons of a median particle for a given image SNR: SNR = qe N g^2 / sqrt(dark + read^2),
# g^2 = 0.20 (d 2.6 px on pixels of fill 0.6): N = SNR * 3.32 / (0.6 * 0.2)
def _photons(snr: float) -> float:
    return snr * np.sqrt(2.0 + 9.0) / (0.6 * 0.2002)


#: name -> (description, change of the base scene); the base: a Burgers vortex (6 px peak,
#: core 0.08 of the width), 0.03 particles/px, d 2.6 px lognormal (0.25), Gaussian sheet
#: with 5 % out-of-plane loss, 12-bit camera, pedestal 100 DN, SNR ~730
ROWS: dict[str, tuple[str, Callable[[ir.Scene], ir.Scene]]] = {
    "clean": ("base: Burgers vortex, 0.03 ppp, d 2.6, 12-bit, pedestal 100, SNR ~700",
              lambda s: s),
    "photons-8": ("low photon count: SNR 8 (shot + read noise)", _cam(photons=_photons(8))),
    "photons-4": ("low photon count: SNR 4", _cam(photons=_photons(4))),
    "photons-4-ped": ("SNR 4, pedestal 1000 DN, gain 2 DN/e-",
                      _cam(photons=_photons(4), pedestal=1000.0, gain=2.0)),
    "photons-4-float": ("SNR 4, float 0..1 (DN / 4095)",
                        _cam(photons=_photons(4), output="float")),
    "photons-4-sub": ("SNR 4, pedestal subtracted, clipped at 0",
                      _cam(photons=_photons(4), output="subtracted")),
    "8bit": ("8-bit, gain 0.05 DN/e-, pedestal 4, SNR ~40",
             _cam(bits=8, gain=0.05, pedestal=4.0, photons=_photons(40))),
    "16bit-float": ("16-bit float 0..1, gain 2, pedestal 0 (noise clipped)",
                    _cam(bits=16, gain=2.0, pedestal=0.0, output="float")),
    "sparse-0.005": ("0.005 particles/px", _seed(density=0.005)),
    "sparse-0.01": ("0.01 particles/px", _seed(density=0.01)),
    "sparse-0.01-snr6": ("0.01 particles/px at SNR 6",
                         _both(_seed(density=0.01), _cam(photons=_photons(6)))),
    "sparse-0.005-snr10": ("0.005 particles/px at SNR 10",
                           _both(_seed(density=0.005), _cam(photons=_photons(10)))),
    "density-0.02-snr5": ("0.02 particles/px at SNR 5",
                          _both(_seed(density=0.02), _cam(photons=_photons(5)))),
    "dense-0.1": ("0.1 particles/px", _seed(density=0.1)),
    "small-d1.2": ("d median 1.2 px (lognormal 0.2)", _seed(diameter=1.2, log_spread=0.2)),
    "small-d1.2-snr8": ("d 1.2 px at SNR 8",
                        _both(_seed(diameter=1.2, log_spread=0.2), _cam(photons=_photons(8)))),
    "thick-loss25": ("out-of-plane w: 25 % of the sheet's particles lost", _seed(w=0.26)),
    "tophat-loss25": ("top-hat sheet, 25 % loss, SNR 10",
                      _both(_seed(w=0.25, profile="tophat"), _cam(photons=_photons(10)))),
    "shear": ("tanh shear layer du 5 px, delta 6 px (gradient 0.83 px/px)",
              _flow(lambda sh: ir.ShearLayer(y0=0.5 * sh[0] + 0.3, du=5.0, delta=6.0))),
    "rankine": ("Rankine vortex 7 px peak at r = 30 px",
                _flow(lambda sh: ir.Rankine((0.5 * sh[1] - 1.7, 0.5 * sh[0] + 2.2), 30.0, 7.0))),
    "sinusoid": ("v = 2 sin(2 pi x / 96), u 0.3",
                 _flow(lambda sh: ir.Sinusoid(2.0, 96.0, 0.3))),
    "uniform": ("uniform (3.3, -1.7): peak locking", _flow(lambda sh: ir.Uniform(3.3, -1.7))),
    "uniform-d1": ("uniform (3.3, -1.7), d 1.0 px (lognormal 0.15): peak locking",
                   _both(_flow(lambda sh: ir.Uniform(3.3, -1.7)),
                         _seed(diameter=1.0, log_spread=0.15))),
    "glow": ("an off-centre glow of 2000 photons/px (shot noise 5x the background's)",
             _bg(glow=2000.0)),
    "band": ("a stationary reflection band (4 px, 0.9 of full scale) across the flow",
             _bg(band=12000.0)),
    "glow-band": ("glow (400 photons/px) and the reflection band",
                  _bg(glow=400.0, band=12000.0)),
    "8bit-saturated": ("8-bit, gain 0.12 DN/e-: an in-focus median particle's peak at "
                       "1.1x full scale (0.6 % of the pixels saturated)",
                       _cam(bits=8, gain=0.12, pedestal=4.0)),
    "hot-pixels": ("hot pixels 0.002 per px (300-1000 e-, same in A and B)",
                   _bg(hot_pixels=0.002, hot_level=1000.0)),
}
DEFAULT_CONFIGS = ("accurate", "fast", "standard", "high-resolution")


def _signal_min(value):
    def make():
        acc = pairs_cl.preset("accurate")
        # (without the test, its particle count goes too: it qualifies the test alone)
        count = acc.validation.signal_particles if value is not None else None
        return acc.replace(validation=acc.validation.replace(signal_min=value,
                                                             signal_particles=count))
    return make


def _texture_only():
    """``accurate`` whose 'no signal' test is the texture alone, without the particle
    count (``signal_particles`` unset: the method before it)."""
    acc = pairs_cl.preset("accurate")
    return acc.replace(validation=acc.validation.replace(signal_particles=None))


def _relaxation(value):
    acc = pairs_cl.preset("accurate")
    return acc.replace(deformation=acc.deformation.replace(gradient_relaxation=value))


#: configurations beside the presets: ``accurate`` without its 'no signal' test, and with
#: its threshold at 1.15 (pure noise's texture: 0.97 +- 0.04, at most 1.12 of 60 000),
#: and by the texture alone (no particle count, ``signal_particles`` unset);
#: with its final iterations over-relaxed in strong gradients (gradient_relaxation 2);
#: with the pair's stationary light taken away or kept (accurate-stationary /
#: accurate-no-stationary)
VARIANTS: dict[str, Callable[[], pairs_cl.PIVConfig]] = {
    "accurate-no-texture": _signal_min(None),
    "accurate-signal-1.15": _signal_min(1.15),
    "accurate-texture-only": lambda: _texture_only(),
    "accurate-relaxed": lambda: _relaxation(2.0),
    "accurate-no-sparse-window": lambda: _no_sparse_window(),
    "accurate-all-judged": lambda: _all_judged(),
    "accurate-stationary": lambda: _stationary("auto"),
    "accurate-no-stationary": lambda: _stationary("none"),
}


def _stationary(mode: str):
    """``accurate`` with the stationary light of the pair taken away ('auto') or kept
    ('none'): ``PreprocessConfig.stationary`` (pairs_cl.stationary)."""
    acc = pairs_cl.preset("accurate")
    return acc.replace(preprocess=acc.preprocess.replace(stationary=mode))


def _all_judged():
    """``accurate`` whose arbitration judges every window under 12 images, doubtful or not
    (``accurate`` before session 8: ``sparse_window_always`` unset; docs/presets.md,
    "Sparse windows")."""
    acc = pairs_cl.preset("accurate")
    return acc.replace(correlation=acc.correlation.replace(sparse_window_always=None))


def _no_sparse_window():
    acc = pairs_cl.preset("accurate")
    return acc.replace(correlation=acc.correlation.replace(sparse_window=0.0))


def config_of(name: str) -> pairs_cl.PIVConfig:
    return VARIANTS[name]() if name in VARIANTS else pairs_cl.preset(name)


def scene(row: str, size: int) -> ir.Scene:
    return ROWS[row][1](_base((size, size)))


def field_errors(x, y, u, v, pair: ir.RenderedPair, margin=MARGIN):
    """Error lengths (px) of the interior vectors (NaN where the vector is NaN), and the
    interior mask; x, y 1-D (nx), (ny) or 2-D."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    if x.ndim == 1:
        y, x = np.meshgrid(y, x, indexing="ij")
    tu, tv = pair.truth(x, y)
    h, w = pair.scene.shape
    inside = (x >= margin) & (x <= w - 1 - margin) & (y >= margin) & (y <= h - 1 - margin)
    err = np.hypot(np.asarray(u, float) - tu, np.asarray(v, float) - tv)
    return err[inside], inside


def summary(err) -> tuple[float, float]:
    """(RMS over the finite errors, share of errors > OUTLIER or NaN)."""
    fin = np.isfinite(err)
    rms = float(np.sqrt(np.mean(err[fin] ** 2))) if fin.any() else float("inf")
    return rms, float(np.mean(~fin | (err > OUTLIER)))


def openpiv_field(a, b):
    """OpenPIV (bench/peer_openpiv.py's settings, scipy backend) in its own environment."""
    return _peer("peer_openpiv.py", ".venv-openpiv", a, b, ("--backend", "scipy"))


def pairs_field(a, b):
    return _peer("peer_pairs.py", ".venv-pairs", a, b, ())


def _peer(script, venv, a, b, extra):
    return peer_field(script, venv, a, b, extra)


PEERS = {"OpenPIV 0.26.1": openpiv_field, "PaIRS-UniNa 0.2.12": pairs_field}


def run_config(engine: pairs_cl.Engine, pair: ir.RenderedPair):
    ds = engine.process(pair.frame_a, pair.frame_b)
    err, inside = field_errors(ds.x.values, ds.y.values, ds.u.values, ds.v.values, pair)
    flags = ds.flags.values[inside]
    return summary(err), float(np.mean((flags & 128) != 0))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=512)
    ap.add_argument("--configs", nargs="*", default=list(DEFAULT_CONFIGS),
                    help="presets or of: " + ", ".join(VARIANTS))
    ap.add_argument("--rows", nargs="+", default=list(ROWS), help="of: " + ", ".join(ROWS))
    ap.add_argument("--peers", nargs="*", default=list(PEERS))
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--flags", action="store_true", help="add pairs-cl's no_signal share")
    args = ap.parse_args()
    engines = {c: pairs_cl.Engine(config_of(c)) for c in args.configs}
    t0 = time.perf_counter()
    print(f"# independent renderer, {args.size}x{args.size} px, seed {args.seed}; "
          f"cell = RMS error length px / share of errors > {OUTLIER} px "
          f"(vectors >= {MARGIN} px from the border)")
    print("# uptime:" + os.popen("uptime").read().rstrip())
    cols = [f"`{c}`" for c in args.configs] + list(args.peers)
    print("| images | loss | " + " | ".join(cols) + " |")
    print("|---" * (len(cols) + 2) + "|")
    for row in args.rows:
        pair = ir.render_pair(scene(row, args.size), seed=args.seed)
        cells = []
        for c in args.configs:
            (r, o), ns = run_config(engines[c], pair)
            extra = f" ({100 * ns:.0f} % ns)" if args.flags and ns > 0 else ""
            cells.append(f"{r:.4f} / {100 * o:.1f} %{extra}")
        for peer in args.peers:
            out, k = peer_with_gain(PEERS[peer], pair.frame_a, pair.frame_b, f"{row}, {peer}")
            mark = "" if k is None else f" (x{k:.3g})"
            if out is None and k is not None:
                cells.append("fails")
                continue
            if out is None:
                cells.append("n/a")
                continue
            r, o = summary(field_errors(*out, pair)[0])
            cells.append(f"{r:.4f} / {100 * o:.1f} %{mark}")
        print(f"| {row}: {ROWS[row][0]} (SNR {pair.snr:.0f}, {pair.ppp:.3f} ppp) | "
              f"{100 * pair.loss:.0f} % | " + " | ".join(cells) + " |", flush=True)
    print(f"# {time.perf_counter() - t0:.0f} s; uptime:" + os.popen("uptime").read().rstrip())


if __name__ == "__main__":
    main()
