"""Prototype of a per-vector uncertainty: correlation statistics (Wieneke 2015).

    python bench/uncertainty_prototype.py [--size 512] [--conditions clean snr-5 ...]

Not the engine (issue 13 asks for ``u_std``, ``v_std`` computed on the device; the lead
moves it there after the engine's restructure): this script processes each named
synthetic condition with the ``accurate`` preset, deforms both frames by half the final
field each way (cubic B-spline, scipy), and in every final window (32 px, the preset's
weighting applied as sqrt to each frame, mean removed) computes the correlation at shifts
0 and +-1 px along x and y and the per-pixel contributions of their difference,

    dC_i = I1(i) I2(i + e) - I1(i + e) I2(i),    sigma_dC^2 = sum_i (dC_i - mean dC)^2,

then propagates +-sigma_dC / 2 through the three-point Gaussian estimator (Wieneke 2015,
Meas. Sci. Technol. 26 074002):

    sigma_x = |x(C0, C+ + s/2, C- - s/2) - x(C0, C+ - s/2, C- + s/2)| / 2.

It prints, per condition, the RMS error, the median sigma and the coverage: the share of
interior vectors whose true error component lies within +-1 sigma (68 % for a calibrated
Gaussian uncertainty) - for the correlation statistics alone and combined with the
field's vector-to-vector scatter about a local quadratic fit (:func:`with_unseen_part`:
the iterated, overlapping windows leave a part of the error that the window's own
correlation cannot see).  (Summing the covariances of neighbouring pixels' contributions,
lags up to 1-3 px, was tried and made it worse: they are negatively correlated.)
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view
from scipy import ndimage
from scipy.interpolate import RectBivariateSpline

import pairs_cl
from pairs_cl import synthetic
from pairs_cl.windows import weighting_window

sys.path.insert(0, str(Path(__file__).resolve().parent))

MARGIN = 40
DEFAULT = ("clean", "snr-20", "snr-10", "snr-5", "loss-10", "loss-25", "loss-40",
           "density-0.005", "density-0.02", "density-0.15", "diameter-1.2", "diameter-5",
           "gradient", "saturated-8bit")


def deformed_pair(a, b, ds):
    """Frames A and B resampled at x -/+ d(x)/2 by the final field (cubic B-spline)."""
    h, w = a.shape
    x, y = ds.x.values, ds.y.values
    fu = RectBivariateSpline(y, x, ds.u.values, kx=3, ky=3)
    fv = RectBivariateSpline(y, x, ds.v.values, kx=3, ky=3)
    yy, xx = np.arange(h, dtype=float), np.arange(w, dtype=float)
    du, dv = fu(yy, xx), fv(yy, xx)  # extrapolated flat enough at the borders
    gy, gx = np.meshgrid(yy, xx, indexing="ij")
    out = []
    for sign, img in ((-0.5, a), (0.5, b)):
        out.append(ndimage.map_coordinates(img.astype(np.float64),
                                           [gy + sign * dv, gx + sign * du], order=3,
                                           mode="nearest"))
    return out


def _gauss3(cm, c0, cp):
    with np.errstate(invalid="ignore", divide="ignore"):
        lm, l0, lp = np.log(cm), np.log(c0), np.log(cp)
        return (lm - lp) / (2.0 * (lm + lp - 2.0 * l0))


def correlation_statistics(da, db, ds, config):
    """(sigma_u, sigma_v) per vector, px."""
    win = config.passes[-1].window
    wgt = weighting_window(config.pass_weighting(len(config.passes) - 1), win,
                           sigma=config.correlation.gaussian_sigma)
    sq = np.sqrt(wgt)
    wh, ww = win
    x0 = np.rint(ds.x.values - (ww - 1) / 2).astype(int)
    y0 = np.rint(ds.y.values - (wh - 1) / 2).astype(int)
    # windows one px larger on each side, for the +-1 shifts
    pa = np.pad(da, 1, mode="edge")
    pb = np.pad(db, 1, mode="edge")
    va = sliding_window_view(pa, (wh + 2, ww + 2))
    vb = sliding_window_view(pb, (wh + 2, ww + 2))
    sig = []
    for axis in (1, 0):  # x then y
        s_out = np.empty((y0.size, x0.size))
        for j, yj in enumerate(y0):
            A = va[yj, x0].copy()  # (nx, wh + 2, ww + 2)
            B = vb[yj, x0].copy()
            A -= A[:, 1:-1, 1:-1].mean(axis=(1, 2))[:, None, None]
            B -= B[:, 1:-1, 1:-1].mean(axis=(1, 2))[:, None, None]
            core = (slice(None), slice(1, -1), slice(1, -1))
            if axis == 1:
                sh = (slice(None), slice(1, -1), slice(2, None))
            else:
                sh = (slice(None), slice(2, None), slice(1, -1))
            i1, i2 = A[core] * sq, B[core] * sq
            i1s, i2s = A[sh] * sq, B[sh] * sq  # the same pixels one step along the axis
            c0 = (i1 * i2).sum(axis=(1, 2))
            prod_p = i1 * i2s  # I1(i) I2(i + e): C(+1)
            prod_m = i1s * i2  # I1(i + e) I2(i): C(-1)
            cp, cm = prod_p.sum(axis=(1, 2)), prod_m.sum(axis=(1, 2))
            dc = (prod_p - prod_m).reshape(len(x0), -1)
            s = np.sqrt(((dc - dc.mean(axis=1, keepdims=True)) ** 2).sum(axis=1))
            hi = _gauss3(cm - s / 2, c0, cp + s / 2)
            lo = _gauss3(cm + s / 2, c0, cp - s / 2)
            s_out[j] = 0.5 * np.abs(hi - lo)
        sig.append(s_out)
    return sig[0], sig[1]


def _quadratic_centre_kernel(half: int = 2) -> np.ndarray:
    """The (2h+1)^2 stencil giving the centre value of a least-squares quadratic surface
    (a 2-D Savitzky-Golay filter)."""
    o = np.arange(-half, half + 1, dtype=float)
    yy, xx = np.meshgrid(o, o, indexing="ij")
    x, y = xx.ravel(), yy.ravel()
    design = np.stack([np.ones_like(x), x, y, x * x, x * y, y * y], axis=1)
    row = np.linalg.pinv(design)[0]  # the constant term's weights
    return row.reshape(xx.shape)


def with_unseen_part(sigma, f, ds, config):
    """sigma combined with the part of the error a window cannot see: the field's local
    deviation from a quadratic surface fitted to its 5x5 neighbours (a smooth flow is
    locally quadratic; the noise that varies from vector to vector is not), its square
    averaged over 3x3 and scaled by 1 / (1 - k0) for the fit's own share of the noise."""
    k = _quadratic_centre_kernel(2)
    dev = f - ndimage.correlate(f, k, mode="nearest")
    var = ndimage.uniform_filter(dev**2, 3, mode="nearest") / (1.0 - k[2, 2])
    return np.sqrt(sigma**2 + var)


def _coverage(eu, ev, su, sv):
    ok = np.isfinite(su) & np.isfinite(sv)
    cover = float(np.mean(np.concatenate([np.abs(eu[ok]) <= su[ok], np.abs(ev[ok]) <= sv[ok]])))
    return float(np.median(np.concatenate([su[ok], sv[ok]]))), cover, int((~ok).sum())


def evaluate(name, shape, seed, engine):
    """RMS error and (median sigma, coverage, NaN count) of the raw correlation
    statistics and of the combined estimate, over the interior fluid vectors."""
    pair = synthetic.condition_pair(name, shape, seed=seed)
    ds = engine.process(pair.frame_a, pair.frame_b)
    da, db = deformed_pair(pair.frame_a, pair.frame_b, ds)
    su, sv = correlation_statistics(da, db, ds, engine.config)
    cu = with_unseen_part(su, ds.u.values, ds, engine.config)
    cv = with_unseen_part(sv, ds.v.values, ds, engine.config)
    yy, xx = np.meshgrid(ds.y.values, ds.x.values, indexing="ij")
    tu, tv = pair.truth(xx, yy)
    h, w = shape
    inside = ((xx >= MARGIN) & (xx <= w - 1 - MARGIN) & (yy >= MARGIN) & (yy <= h - 1 - MARGIN)
              & pair.fluid_at(xx, yy))
    eu, ev = (ds.u.values - tu)[inside], (ds.v.values - tv)[inside]
    rms_c = float(np.sqrt(np.mean(np.concatenate([eu, ev]) ** 2)))
    return (rms_c, _coverage(eu, ev, su[inside], sv[inside]),
            _coverage(eu, ev, cu[inside], cv[inside]))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=512)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--preset", default="accurate")
    ap.add_argument("--conditions", nargs="+", default=list(DEFAULT))
    args = ap.parse_args()
    eng = pairs_cl.Engine(pairs_cl.preset(args.preset))
    t0 = time.perf_counter()
    print(f"# {args.size}x{args.size} px, seed {args.seed}, preset {args.preset}, "
          f"load average {os.getloadavg()[0]:.1f}")
    print("| condition | RMS error per component (px) | Wieneke sigma, median (px) "
          "| coverage | combined sigma, median (px) | coverage |")
    print("|---|---|---|---|---|---|")
    for name in args.conditions:
        rms_c, raw, comb = evaluate(name, (args.size, args.size), args.seed, eng)
        cells = [f"{rms_c:.4f}"]
        for med, cover, nan in (raw, comb):
            cells += [f"{med:.4f}", f"{100 * cover:.0f} %" + (f" ({nan} NaN)" if nan else "")]
        print(f"| {name} | " + " | ".join(cells) + " |", flush=True)
    print(f"# {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
