"""Rehearsal of the four kept-aside real recordings of issue 13 (a benchmark).

    python bench/rehearsal.py [--scenes jet cylinder wake stereo] [--size N]
                              [--configs accurate high-resolution fast] [--peers ...]
                              [--seed 1] [--maps DIR]

Issue 13 checks the default method on four real recordings we do not have - a jet, a
cylinder wake with the body in view, a large wake, a stereo camera view - by the share of
vectors failing an independent normalized median test (Westerweel & Scarano 2005: eps
0.1 px, threshold 2, 3x3; ``tests/_samples.median_outliers``), goal <= 0.05 % for
``accurate``.  Here each is rebuilt, with a known truth, in the independent renderer
(``tests/independent_render.py``: no code shared with ``pairs_cl.synthetic``), with what
such a recording has (``tests/rehearsal_scenes.py``):

* ``jet``: a planar jet from a nozzle just left of the frame (top-hat core 8 px, ambient
  0.2 px, tanh shear layers 3 px thick at the nozzle growing to 30 px), Lamb-Oseen
  vortices of the layers' sign in both layers (peaks 0.8-1.6 px), the jet fluid seeded 4x
  denser than the ambient, SNR ~25;
* ``cylinder``: a cylinder (r 40 px) in view, stationary in both frames with a textured
  surface and a bright reflecting rim, lit by a sheet from below-left that leaves a wedge
  behind it without lit particles; potential flow of a 6 px free stream, a wake deficit
  and a row of alternating vortices behind it, SNR ~25; ``cylinder-dark``: the same
  with a dark textured body (no rim);
* ``wake``: 1024^2 px, particle images d 1.2 px (fill factor 0.4), 0.015 particles/px,
  low light (SNR ~12), a wide self-similar wake deficit (5 px free stream, 45 % deficit)
  with weak random vortices;
* ``stereo``: a plane seen at 40 degrees (exact homography: x-magnification 1.69x (y 1.30x)
  from one side to the other, seeding per image px following it), a vortex in a 3 px stream
  on the plane, particle images sharp on the left and elongated along x and defocused
  towards the right (std x2.5 along x, x1.6 along y: a Scheimpflug condition not quite
  met), and a sheet brighter at the top-left than at the bottom-right (x3).

Columns: the configurations and the peers (PaIRS-UniNa 0.2.12 C core, ``bench/peer_pairs
.py`` in ``bench/.venv-pairs``; OpenPIV 0.26.1 ``windef``, ``bench/peer_openpiv.py`` in
``bench/.venv-openpiv``, scipy backend).  Each cell ``outliers all / outliers fluid /
RMS``: the median-test share over the whole field (as the issue counts it), over the
vectors off the body and its shadow (their centres more than 16 px from either), and the
RMS error-vector length (px) against the truth over those vectors at least 32 px from the
border (NaN vectors count as outliers and are left out of the RMS).  ``--maps DIR``
writes a PNG per scene with where each column's outliers sit (not committed).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
import warnings
from pathlib import Path

import numpy as np

import pairs_cl

_HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(_HERE.parent / "tests"))
sys.path.insert(0, str(_HERE))

import _samples  # noqa: E402
import independent_render as ir  # noqa: E402
from _runner_util import peer_field, peer_with_gain  # noqa: E402
from rehearsal_scenes import SCENES, scene  # noqa: E402

#: vectors this close to the border are left out of the RMS (px)
MARGIN = 32
#: vectors whose centre is within this of the body or its shadow are not 'fluid' (px)
GROW = 16.0


DEFAULT_CONFIGS = ("accurate", "high-resolution", "fast")


def openpiv_field(a, b):
    return peer_field("peer_openpiv.py", ".venv-openpiv", a, b, ("--backend", "scipy"))


def pairs_field(a, b):
    return peer_field("peer_pairs.py", ".venv-pairs", a, b, ())


PEERS = {"PaIRS-UniNa 0.2.12": pairs_field, "OpenPIV 0.26.1": openpiv_field}


def evaluate(x, y, u, v, pair: ir.RenderedPair) -> dict:
    """The outlier maps and shares, and the RMS against truth (see the module's doc)."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    if x.ndim == 1:
        y, x = np.meshgrid(y, x, indexing="ij")
    u, v = np.asarray(u, float), np.asarray(v, float)
    out = _samples.median_outliers(u, v)
    fluid = ~pair.excluded(x, y, GROW)
    h, w = pair.scene.shape
    inner = fluid & (x >= MARGIN) & (x <= w - 1 - MARGIN) & (y >= MARGIN) & (y <= h - 1 - MARGIN)
    tu, tv = pair.truth(x, y)
    err = np.hypot(u - tu, v - tv)[inner]
    fin = np.isfinite(err)
    return {"x": x, "y": y, "outliers": out, "fluid": fluid,
            "share_all": float(np.mean(out)), "share_fluid": float(np.mean(out[fluid])),
            "n_all": int(out.sum()), "n_fluid": int(out[fluid].sum()), "size": out.size,
            "rms": float(np.sqrt(np.mean(err[fin] ** 2))) if fin.any() else float("inf"),
            "nan": float(np.mean(~fin))}


def run_engine(engine: pairs_cl.Engine, pair: ir.RenderedPair) -> dict:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ds = engine.process(pair.frame_a, pair.frame_b)
    res = evaluate(ds.x.values, ds.y.values, ds.u.values, ds.v.values, pair)
    res["flags"] = ds.flags.values
    return res


def cell(r: dict) -> str:
    return (f"{100 * r['share_all']:.2f} % ({r['n_all']}) / {100 * r['share_fluid']:.2f} % "
            f"({r['n_fluid']}) / {r['rms']:.3f}")


def save_map(path: Path, pair: ir.RenderedPair, results: dict) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(results), figsize=(4 * len(results), 4.2), squeeze=False)
    for ax, (name, r) in zip(axes[0], results.items(), strict=True):
        ax.imshow(pair.frame_a, cmap="gray", vmax=np.quantile(pair.frame_a, 0.995))
        ax.contour(r["x"][0], r["y"][:, 0], r["fluid"].astype(float), [0.5], colors="c")
        o = r["outliers"]
        ax.plot(r["x"][o], r["y"][o], "r+", ms=6)
        ax.set_title(f"{name}: {r['n_all']} ({100 * r['share_all']:.2f} %)", fontsize=8)
        ax.set_axis_off()
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", nargs="+", default=list(SCENES), help=", ".join(SCENES))
    ap.add_argument("--size", type=int, default=None, help="side px (default per scene)")
    ap.add_argument("--configs", nargs="*", default=list(DEFAULT_CONFIGS))
    ap.add_argument("--peers", nargs="*", default=list(PEERS))
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--maps", type=Path, default=None, help="folder for outlier-map PNGs")
    args = ap.parse_args()
    engines = {c: pairs_cl.Engine(pairs_cl.preset(c)) for c in args.configs}
    t0 = time.perf_counter()
    print(f"# rehearsal, seed {args.seed}; cell = median-test outliers whole field (count) "
          f"/ off body and shadow (count) / RMS px vs truth off body, shadow and "
          f"{MARGIN} px border")
    print("# uptime:" + os.popen("uptime").read().rstrip())
    cols = [f"`{c}`" for c in args.configs] + list(args.peers)
    print("| scene | vectors | " + " | ".join(cols) + " |")
    print("|---" * (len(cols) + 2) + "|")
    for name in args.scenes:
        pair = ir.render_pair(scene(name, args.size, args.seed), seed=args.seed)
        results, times, gains = {}, {}, {}
        for c in args.configs:
            t1 = time.perf_counter()
            results[c] = run_engine(engines[c], pair)
            times[c] = time.perf_counter() - t1
        for peer in args.peers:
            t1 = time.perf_counter()
            out, k = peer_with_gain(PEERS[peer], pair.frame_a, pair.frame_b,
                                    f"{name}, {peer}")
            if k is not None and out is not None:
                gains[peer] = k
            times[peer] = time.perf_counter() - t1
            if out is not None:
                results[peer] = evaluate(*out, pair)
        cells = [cell(results[c]) if c in results else "n/a"
                 for c in list(args.configs) + list(args.peers)]
        n = results[args.configs[0]]["size"] if args.configs else ""
        print(f"| {name}: {SCENES[name][0]} (SNR {pair.snr:.0f}, {pair.ppp:.3f} ppp) | {n} | "
              + " | ".join(cells) + " |", flush=True)
        print("# times s: " + ", ".join(f"{k} {v:.1f}" for k, v in times.items())
              + "".join(f"; {k} on the frames x{g:.3g}" for k, g in gains.items()))
        if args.maps is not None:
            args.maps.mkdir(parents=True, exist_ok=True)
            save_map(args.maps / f"rehearsal-{name}.png", pair, results)
    print(f"# {time.perf_counter() - t0:.0f} s; uptime:" + os.popen("uptime").read().rstrip())


if __name__ == "__main__":
    main()
