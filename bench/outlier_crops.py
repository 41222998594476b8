"""Crops of the real pairs around ``accurate``'s remaining outliers, with a reference.

    python bench/outlier_crops.py [--pairs 2image_0 pair_4 ...] [--config accurate]
                                  [--reference high-resolution] [--peer DIR] [--out DIR]

For each pair: the vectors failing the independent normalized median test
(``_samples.median_outliers``) grouped into clusters (8-connected after a one-vector
dilation), and for each cluster a line (its centre in px, size, flags, window texture,
peak ratio and height, distance to the frame edge) with the vectors of the configuration,
of ``--reference`` (another configuration on the same pair) and, where ``--peer`` holds
``NAME-pairs.npz`` (``bench/peer_pairs.py``'s output for the pair), of PaIRS-UniNa at
the same points (bilinear on its grid), and a PNG crop of frames A and B with the
vectors drawn (``--out``; never committed): yellow measured, orange rejected by the
engine, red the outliers, cyan PaIRS, lime the reference, each at half its length.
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
sys.path.insert(0, str(_HERE))

import _samples  # noqa: E402
import real_samples  # noqa: E402

import pairs_cl  # noqa: E402
from pairs_cl.texture import SignalMap  # noqa: E402
from pairs_cl.validation import rejected  # noqa: E402


def peer_at(path: Path, xs, ys):
    """PaIRS's (u, v) bilinear at the points (xs, ys), NaN outside its grid."""
    if not path.is_file():
        return None
    p = np.load(path, allow_pickle=True)
    px, py = p["x"][0], p["y"][:, 0]
    out = []
    for f in (p["u"], p["v"]):
        fx = np.interp(xs, px, np.arange(px.size), left=np.nan, right=np.nan)
        fy = np.interp(ys, py, np.arange(py.size), left=np.nan, right=np.nan)
        ok = np.isfinite(fx) & np.isfinite(fy)
        val = np.full(np.shape(xs), np.nan)
        x0 = np.clip(np.floor(fx[ok]).astype(int), 0, px.size - 2)
        y0 = np.clip(np.floor(fy[ok]).astype(int), 0, py.size - 2)
        tx, ty = fx[ok] - x0, fy[ok] - y0
        val[ok] = ((1 - ty) * ((1 - tx) * f[y0, x0] + tx * f[y0, x0 + 1])
                   + ty * ((1 - tx) * f[y0 + 1, x0] + tx * f[y0 + 1, x0 + 1]))
        out.append(val)
    return out


def clusters(out: np.ndarray):
    from scipy import ndimage

    lab, n = ndimage.label(ndimage.binary_dilation(out, np.ones((3, 3), bool)),
                           np.ones((3, 3), int))
    return [np.argwhere(out & (lab == k)) for k in range(1, n + 1)]


def crop_png(path, a, b, ds, ref, peer_uv, members, out, half=56):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    x, y = ds.x.values, ds.y.values
    cy = float(np.mean(y[members[:, 0]]))
    cx = float(np.mean(x[members[:, 1]]))
    span = max(half, int(np.ptp(y[members[:, 0]]) / 2 + 40), int(np.ptp(x[members[:, 1]]) / 2 + 40))
    y0, y1 = max(0, int(cy) - span), min(a.shape[0], int(cy) + span)
    x0, x1 = max(0, int(cx) - span), min(a.shape[1], int(cx) + span)
    u, v, flags = ds.u.values, ds.v.values, ds.flags.values
    iy = np.nonzero((y >= y0) & (y < y1))[0]
    ix = np.nonzero((x >= x0) & (x < x1))[0]
    gy, gx = np.meshgrid(iy, ix, indexing="ij")
    fig, axes = plt.subplots(1, 2, figsize=(12, 6))
    for ax, img, title in ((axes[0], a, "A"), (axes[1], b, "B")):
        c = img[y0:y1, x0:x1].astype(float)
        lo, hi = np.percentile(c, [1, 99.5])
        ax.imshow(c, cmap="gray", vmin=lo, vmax=max(hi, lo + 1),
                  extent=(x0 - .5, x1 - .5, y1 - .5, y0 - .5))
        bad = rejected(flags[gy, gx])
        isout = out[gy, gx]
        for sel, col in ((~bad & ~isout, "yellow"), (bad & ~isout, "orange"), (isout, "red")):
            ax.quiver(x[gx[sel]], y[gy[sel]], u[gy[sel], gx[sel]], v[gy[sel], gx[sel]],
                      color=col, angles="xy", scale_units="xy", scale=2.0, width=0.003)
        my, mx = members[:, 0], members[:, 1]
        if ref is not None:
            ax.quiver(x[mx], y[my], ref[0][my, mx], ref[1][my, mx], color="lime", angles="xy",
                      scale_units="xy", scale=2.0, width=0.003)
        if peer_uv is not None:
            pu, pv = peer_uv
            ax.quiver(x[gx], y[gy], pu[gy, gx], pv[gy, gx], color="cyan", angles="xy",
                      scale_units="xy", scale=2.0, width=0.002, alpha=0.6)
        ax.set_xlim(x0 - .5, x1 - .5)
        ax.set_ylim(y1 - .5, y0 - .5)
        ax.set_title(f"{path.stem} frame {title}")
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pairs", nargs="+", default=["2image_0", "pair_4", "Camera1-0101"])
    ap.add_argument("--config", default="accurate")
    ap.add_argument("--reference", default="high-resolution")
    ap.add_argument("--peer", default=None, help="folder of NAME-pairs.npz")
    ap.add_argument("--out", default=str(_HERE / "out" / "outlier_crops"))
    ap.add_argument("--max-png", type=int, default=12)
    args = ap.parse_args()
    out_dir = Path(args.out)
    out_dir.mkdir(parents=True, exist_ok=True)
    print(f"# load average {os.getloadavg()[0]:.1f}")
    eng = pairs_cl.Engine(real_samples.configuration(args.config))
    ref_eng = (pairs_cl.Engine(real_samples.configuration(args.reference))
               if args.reference else None)
    for name, (a, b) in _samples.available_pairs(args.pairs):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            ds = eng.process(a, b)
            rds = ref_eng.process(a, b) if ref_eng else None
        u, v, flags = ds.u.values, ds.v.values, ds.flags.values
        out = _samples.median_outliers(u, v)
        grid = eng.grids(a.shape)[-1]
        tex = SignalMap(a, b).texture(grid)
        x, y = ds.x.values, ds.y.values
        gx, gy = np.meshgrid(x, y)
        peer = peer_at(Path(args.peer) / f"{name}-pairs.npz", gx, gy) if args.peer else None
        ref = None
        if rds is not None and rds.u.shape == ds.u.shape:
            ref = (rds.u.values, rds.v.values)
        groups = sorted(clusters(out), key=len, reverse=True)
        print(f"## {name}: {out.sum()} outliers of {out.size}, {len(groups)} clusters")
        for k, m in enumerate(groups):
            my, mx = m[:, 0], m[:, 1]
            edge = int(min(np.min(y[my]), np.min(a.shape[0] - 1 - y[my]), np.min(x[mx]),
                           np.min(a.shape[1] - 1 - x[mx])))
            fl = ",".join(str(f) for f in flags[my, mx])
            ratio = np.median(ds.peak_ratio.values[my, mx])
            height = np.median(ds.peak_height.values[my, mx])
            line = (f"  #{k:2d} at (y {np.mean(y[my]):6.0f}, x {np.mean(x[mx]):6.0f}) "
                    f"n {len(m):2d} edge {edge:4d} px flags {fl} tex "
                    f"{np.min(tex[my, mx]):.1f}/{np.median(tex[my, mx]):.1f} ratio {ratio:.1f}"
                    f" height {height:.2f}")
            print(line)
            for j in range(min(len(m), 6)):
                iy, ix = my[j], mx[j]
                s = f"      ({iy:3d},{ix:3d}) {args.config} ({u[iy, ix]:+6.2f},{v[iy, ix]:+6.2f})"
                if ref is not None:
                    s += f" {args.reference} ({ref[0][iy, ix]:+6.2f},{ref[1][iy, ix]:+6.2f})"
                if peer is not None:
                    s += f" PaIRS ({peer[0][iy, ix]:+6.2f},{peer[1][iy, ix]:+6.2f})"
                nb = (slice(max(iy - 1, 0), iy + 2), slice(max(ix - 1, 0), ix + 2))
                s += f" nb-median ({np.median(u[nb]):+6.2f},{np.median(v[nb]):+6.2f})"
                print(s)
            if k < args.max_png:
                crop_png(out_dir / f"{name}-{k:02d}.png", a, b, ds, ref, peer, m, out)


if __name__ == "__main__":
    main()
