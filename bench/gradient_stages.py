"""Where the strong-gradient rows' error sits, and which stage of ``accurate`` makes it
(a diagnostic benchmark, issue 13).

    python bench/gradient_stages.py [--size 512] [--seed 1] [--rows rankine sinusoid shear]
                                    [--variants accurate no-denoise ...] [--no-peer]
                                    [--crops 0,0 4,4 ...]

The rows are bench/independent_images.py's (images of tests/independent_render.py).
Each variant is ``accurate`` with one stage switched off or one setting changed
(:data:`VARIANTS`, or ``KEY=VALUE`` terms joined by ``+``: :func:`config_of`; also taken
by bench/real_samples.py and bench/real_crop_spread.py); PaIRS-UniNa 0.2.12
(bench/peer_pairs.py, bench/.venv-pairs) is the reference column.  ``--crops`` repeats
each row on the frames cropped at the top left (the grid's phase against the flow; the
errors against the truth at the shifted positions).  A cell: RMS error length px over
the vectors >= 40 px from the border, then the RMS in each region of :func:`regions`
(the Rankine core's inside / its rim / outside; the sinusoid's strong-gradient /
strong-curvature halves; the shear layer / away from it).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

import pairs_cl

_HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(_HERE))
sys.path.insert(0, str(_HERE.parent / "tests"))

import independent_images as ii  # noqa: E402


def _acc(section=None, **changes):
    def make():
        acc = pairs_cl.preset("accurate")
        if section is None:
            return acc.replace(**changes)
        return acc.replace(**{section: getattr(acc, section).replace(**changes)})
    return make


VARIANTS = {
    "accurate": _acc(),
    "no-denoise": _acc(denoise="none"),
    "no-sweeps": _acc("validation", final_sweeps=0),
    "no-sparse-window": _acc("correlation", sparse_window=0.0),
    "iter-0": _acc(final_iterations=0),
    "iter-2": _acc(final_iterations=2),
    "iter-8": _acc(final_iterations=8),
    "radius-0": _acc("deformation", velocity_radius=0),
    "radius-1": _acc("deformation", velocity_radius=1),
    "radius-2": _acc("deformation", velocity_radius=2),
    "sigma-0.25": _acc("correlation", gaussian_sigma=0.25),
    "sigma-0.2": _acc("correlation", gaussian_sigma=0.2),
    "blackman": _acc("correlation", weighting="blackman"),
    "bspline3-final": _acc("deformation", final_image_interpolation="bspline3"),
    "relaxed": _acc("deformation", gradient_relaxation=2.0),
    "sigma-0.25-relaxed": lambda: _chain(_acc("correlation", gaussian_sigma=0.25)(),
                                         "deformation", gradient_relaxation=2.0),
    "sigma-0.2-relaxed": lambda: _chain(_acc("correlation", gaussian_sigma=0.2)(),
                                        "deformation", gradient_relaxation=2.0),
    "sigma-0.2-iter-8": lambda: _chain(_acc("correlation", gaussian_sigma=0.2)(),
                                       None, final_iterations=8),
    "adaptive-gauss-2": lambda: _adaptive(2),
    "adaptive-gauss-1": lambda: _adaptive(1),
}


def _chain(cfg, section=None, **changes):
    if section is None:
        return cfg.replace(**changes)
    return cfg.replace(**{section: getattr(cfg, section).replace(**changes)})


def _adaptive(n_last: int, **adaptive):
    """``accurate`` whose last ``n_last`` passes (and so its final iterations) adapt the
    width of a Gaussian weighting (pairs_cl.adaptive, Astarita 2009)."""
    acc = pairs_cl.preset("accurate")
    k = len(acc.passes) - n_last
    passes = acc.passes[:k] + tuple(p.replace(adaptive=True) for p in acc.passes[k:])
    return acc.replace(passes=passes,
                       adaptive=acc.adaptive.replace(weighting="gaussian", **adaptive))


def config_of(name: str) -> pairs_cl.PIVConfig:
    """A variant of :data:`VARIANTS`, or ``accurate`` changed by ``KEY=VALUE`` terms joined
    with ``+`` (``KEY`` a field of PIVConfig or ``SECTION.FIELD``), e.g.
    ``deformation.velocity_radius=4+final_iterations=6``."""
    if name in VARIANTS:
        return VARIANTS[name]()
    cfg = pairs_cl.preset("accurate")
    for term in name.split("+"):
        key, value = term.split("=")
        try:
            val = int(value)
        except ValueError:
            try:
                val = float(value)
            except ValueError:
                val = None if value == "None" else value
        section, _, field = key.rpartition(".")
        cfg = _chain(cfg, section or None, **{field: val})
    return cfg


def regions(row: str, x, y, pair) -> dict[str, np.ndarray]:
    """Named boolean masks over the grid (x, y 2-D px)."""
    flow = pair.scene.flow
    if row == "rankine":
        cx, cy = flow.centre
        r = np.hypot(x - cx, y - cy)
        a = flow.radius
        return {"core": r < a - 8, "rim": abs(r - a) <= 8, "out": r > a + 8}
    if row == "sinusoid":
        ph = 2 * np.pi * x / flow.wavelength
        return {"grad": abs(np.cos(ph)) > 0.7071, "curv": abs(np.sin(ph)) > 0.7071}
    if row == "shear":
        d = abs(y - flow.y0)
        return {"layer": d <= 2 * flow.delta, "away": d > 2 * flow.delta}
    return {}


def rings(x, y, u, v, pair, crop=(0, 0), width=4.0, r_max=80.0) -> str:
    """The Rankine row's error in rings of ``width`` px around the centre: per ring, the
    RMS error length and the mean azimuthal error (px, + along the rotation), and the
    number of vectors."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    if x.ndim == 1:
        y, x = np.meshgrid(y, x, indexing="ij")
    x, y = x + crop[1], y + crop[0]
    tu, tv = pair.truth(x, y)
    cx, cy = pair.scene.flow.centre
    r = np.hypot(x - cx, y - cy)
    ex, ey = np.asarray(u, float) - tu, np.asarray(v, float) - tv
    ea = (-(y - cy) * ex + (x - cx) * ey) / np.maximum(r, 1e-9)
    out = []
    for lo in np.arange(0.0, r_max, width):
        m = (r >= lo) & (r < lo + width) & np.isfinite(ex) & np.isfinite(ey)
        if m.any():
            rms = np.sqrt(np.mean(ex[m] ** 2 + ey[m] ** 2))
            out.append(f"{lo:.0f}-{lo + width:.0f}: {rms:.3f} {np.mean(ea[m]):+.3f} ({m.sum()})")
    return "; ".join(out)


def cell(row, x, y, u, v, pair, crop=(0, 0)) -> str:
    """The cell of one field; ``crop`` (dy, dx) px: the field is of the frames cropped by
    that much at the top left (its coordinates shifted back to the scene's)."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    if x.ndim == 1:
        y, x = np.meshgrid(y, x, indexing="ij")
    x, y = x + crop[1], y + crop[0]
    tu, tv = pair.truth(x, y)
    h, w = pair.scene.shape
    m = ii.MARGIN
    inside = (x >= m) & (x <= w - 1 - m) & (y >= m) & (y <= h - 1 - m)
    err = np.hypot(np.asarray(u, float) - tu, np.asarray(v, float) - tv)

    def rms(mask):
        e = err[mask & inside]
        e = e[np.isfinite(e)]
        return float(np.sqrt(np.mean(e ** 2))) if e.size else float("nan")

    parts = [f"{rms(np.ones_like(inside)):.4f}"]
    parts += [f"{k} {rms(msk):.4f}" for k, msk in regions(row, x, y, pair).items()]
    return " / ".join(parts)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=512)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--rows", nargs="+", default=["rankine", "sinusoid", "shear"])
    ap.add_argument("--variants", nargs="+", default=list(VARIANTS))
    ap.add_argument("--no-peer", action="store_true")
    ap.add_argument("--crops", nargs="+", default=["0,0"],
                    help="dy,dx px cut off the frames' top left (the grid's phase), one "
                         "block each")
    ap.add_argument("--rings", action="store_true",
                    help="Rankine: also the error per 4 px ring (RMS, mean azimuthal, n)")
    args = ap.parse_args()
    crops = [tuple(int(t) for t in c.split(",")) for c in args.crops]
    print("# uptime:" + os.popen("uptime").read().rstrip())
    t0 = time.perf_counter()
    engines = {k: pairs_cl.Engine(config_of(k)) for k in args.variants}
    for row in args.rows:
        pair = ii.ir.render_pair(ii.scene(row, args.size), seed=args.seed)
        for dy, dx in crops:
            a, b = pair.frame_a[dy:, dx:], pair.frame_b[dy:, dx:]
            at = f", crop {dy},{dx}" if (dy, dx) != (0, 0) else ""
            print(f"## {row} ({args.size} px, seed {args.seed}{at})", flush=True)
            if not args.no_peer:
                out = ii.pairs_field(a, b)
                print(f"| PaIRS-UniNa | {cell(row, *out, pair, (dy, dx))} |", flush=True)
                if args.rings and row == "rankine":
                    print(f"#   rings: {rings(*out, pair, (dy, dx))}")
            for k in args.variants:
                ds = engines[k].process(a, b)
                f = (ds.x.values, ds.y.values, ds.u.values, ds.v.values)
                print(f"| {k} | {cell(row, *f, pair, (dy, dx))} |", flush=True)
                if args.rings and row == "rankine":
                    print(f"#   rings: {rings(*f, pair, (dy, dx))}")
    print(f"# {time.perf_counter() - t0:.0f} s; uptime:" + os.popen("uptime").read().rstrip())


if __name__ == "__main__":
    main()
