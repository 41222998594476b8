"""Stereoscopic PIV against exact truth and against the 2C engine (a benchmark).

    python bench/stereo_bench.py [--size 512] [--preset accurate] [--seeds 3] [--speed-size 1024]
        [--predictors none,match,warp] [--only accuracy|warping|disparity|speed]
        [--denoise none|wiener] [--thetas 20,30,45] [--no-intensity-change]

1. Accuracy: for half-angles 20, 30, 45 degrees and three 3C fields (uniform, vortex
   with an out-of-plane jet, shear of w), the RMS error of (u, v) and of w over interior
   vectors, beside the 2C engine on a pair of the same in-plane flow (in grid px), seeding,
   particle size and out-of-plane loss (the 2C generator's uniform w = the field's RMS w),
   and beside the geometric limit of w: (in-plane RMS) / tan(theta).
2. Dewarping against warping: the dewarping's interpolation, the stereo predictors
   (``match``, ``warp``) and a control without the out-of-plane change of brightness.
3. Disparity: a sheet 0.5 mm off the target plane and tilted 1 degree; the 3C error
   without and with the correction, the residual disparity, the recovered plane and the
   sheet thickness (truth 1 mm).
4. Correlation: per accuracy row, the correlation rho of the two cameras' x (and y)
   errors (their apparent displacements against the truth mapped through each camera's
   linear model ``a_c = (J_c^xy)^-1 J_c d``, the model the reconstruction inverts),
   ``sqrt((1 - rho_x) / (1 + rho_x))`` beside the measured w / (u RMS / tan), and the w
   of the least squares weighted by each camera's ``u_std`` / ``v_std``;
   ``--no-intensity-change`` renders the recordings without the out-of-plane change of
   brightness (the control).
5. Speed: a stereo pair of two cameras of --speed-size px with the preset; the time split
   (dewarping on the device, the two 2C runs, reconstruction) beside the 2C time of one
   camera's raw pair (same run, after a warm-up).
"""

from __future__ import annotations

import argparse
import math
import os
import time
from dataclasses import dataclass

import numpy as np

from pairs_cl import stereo, synthetic
from pairs_cl.engine import Engine
from pairs_cl.presets import preset
from pairs_cl.runtime import Runtime
from pairs_cl.stereo.geometry import sheet_points
from pairs_cl.stereo.process import StereoProcessor, assemble
from pairs_cl.stereo.synthetic import (
    LaserSheet,
    ShearW,
    Uniform3C,
    Vortex3C,
    make_recording,
    make_rig,
)

TRIM = 3


def _squared_errors(setup, ds, rec):
    """Squared errors of u, v, w (mm^2) over the interior vectors (flat arrays)."""
    inner = ds.isel(x=slice(TRIM, -TRIM), y=slice(TRIM, -TRIM))
    xx, yy = np.meshgrid(inner.x.values, inner.y.values)
    pts = setup.frame.to_world(np.column_stack((xx.ravel(), yy.ravel(), np.zeros(xx.size))))
    truth = np.column_stack(rec.field(pts[:, 0], pts[:, 1], pts[:, 2])) @ setup.frame.rotation
    return [(inner[k].values.ravel() - truth[:, i]) ** 2 for i, k in enumerate("uvw")]


def _rms(squares) -> tuple[float, float, float]:
    """(in-plane, w, u) RMS of pooled squared errors."""
    su, sv, sw = (np.concatenate([s[i] for s in squares]) for i in range(3))
    return (float(np.sqrt(np.nanmean(np.concatenate([su, sv])))),
            float(np.sqrt(np.nanmean(sw))), float(np.sqrt(np.nanmean(su))))


def stereo_errors(setup, ds, rec):
    return _rms([_squared_errors(setup, ds, rec)])


def planar_squared_errors(setup, field3c, engine, seed):
    """The 2C engine on a pair of the same in-plane flow (grid px) and seeding: squared
    in-plane errors (mm^2)."""
    g = setup.grid
    s = g.spacing

    def field(x, y):
        u, v, _ = field3c(g.x0 + s * np.asarray(x), g.y0 + s * np.asarray(y), 0.0 * x)
        return u / s, v / s

    probe = g.points()
    _, _, w = field3c(probe[:, 0], probe[:, 1], probe[:, 2])
    spec = synthetic.ParticleImageSpec(sheet_thickness=1.0, w=float(np.sqrt(np.mean(w**2))))
    pair = synthetic.make_pair(g.shape, field, spec, seed=seed)
    ds = engine.process(pair.frame_a, pair.frame_b)
    inner = ds.isel(x=slice(TRIM, -TRIM), y=slice(TRIM, -TRIM))
    yy, xx = np.meshgrid(inner.y.values, inner.x.values, indexing="ij")
    tu, tv = pair.truth(xx, yy)
    e = np.concatenate([(inner.u.values - tu).ravel(), (inner.v.values - tv).ravel()])
    return (e * s) ** 2


def _config(args):
    """The preset, with its final-field filter switched when ``--denoise`` is given."""
    cfg = preset(args.preset)
    return cfg if args.denoise is None else cfg.replace(denoise=args.denoise)


def _name(args) -> str:
    return args.preset + ("" if args.denoise is None else f", denoise {args.denoise}")


def accuracy(args, rt):
    fields = {
        "uniform (0.2, 0.1, 0.1) mm": Uniform3C(0.2, 0.1, 0.1),
        "vortex 0.3 mm, w jet 0.2 mm": Vortex3C((0.0, 0.0), 8.0, 0.3, 0.2),
        "shear w = 0.01 X mm": ShearW(0.01),
    }
    cfg = _config(args)
    engine = Engine(cfg, runtime=rt)
    modes = args.predictors.split(",")
    print(f"\n## Accuracy ({args.size} px cameras, preset {_name(args)}, 0.05 ppp, d 2.5 px, "
          f"sheet 1 mm, {args.seeds} seeds pooled, load {os.getloadavg()[0]:.1f})\n")
    print("| half-angle | field | predictor | in-plane RMS mm | 2C RMS mm | ratio | w RMS mm | "
          "in-plane/tan | ratio | u RMS mm | u/tan | ratio | s/pair |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for theta in (20.0, 30.0, 45.0):
        rig = make_rig(theta, image_shape=(args.size, args.size))
        setup = stereo.StereoSetup.from_models(rig.cameras, [rig.image_shape] * 2)
        procs = {m: StereoProcessor(setup, cfg, runtime=rt, predictor=m) for m in modes}
        tan = math.tan(math.radians(theta))
        for k, (name, field) in enumerate(fields.items()):
            seeds = [10 + k + 100 * i for i in range(args.seeds)]
            recs = [make_recording(rig, field, LaserSheet(1.0), seed=sd)[0] for sd in seeds]
            ref = float(np.sqrt(np.nanmean(np.concatenate(
                [planar_squared_errors(setup, field, engine, sd) for sd in seeds]))))
            for m, proc in procs.items():
                proc.process(recs[0].frames)        # warm: kernels built, plans made
                squares, t0 = [], time.perf_counter()
                for rec in recs:
                    squares.append(_squared_errors(setup, proc.process(rec.frames), rec))
                dt = (time.perf_counter() - t0) / len(recs)
                ip, ew, eu = _rms(squares)
                print(f"| {theta:.0f} | {name} | {m} | {ip:.5f} | {ref:.5f} | {ip / ref:.2f} | "
                      f"{ew:.5f} | {ip / tan:.5f} | {ew * tan / ip:.2f} | {eu:.5f} | "
                      f"{eu / tan:.5f} | {ew * tan / eu:.2f} | {dt:.2f} |", flush=True)


def warping(args, rt):
    """Dewarping against the warping variants on the same recordings (30 degrees, pooled
    seeds): the dewarping's interpolation (bilinear, B-spline 3, the default: the engine's
    last pass's, B-spline 7 with ``accurate``), the stereo
    predictors (``match``, ``warp``: the images resampled once through the mapping and the
    predicted displacement), and a control without the particles' out-of-plane change of
    brightness (no loss of pairs)."""
    cfg = _config(args)
    theta = 30.0
    tan = math.tan(math.radians(theta))
    rig = make_rig(theta, image_shape=(args.size, args.size))
    setup = stereo.StereoSetup.from_models(rig.cameras, [rig.image_shape] * 2)
    variants = [("dewarp, bilinear", dict(dewarp_interpolation="bilinear"), True),
                ("dewarp, B-spline 3", dict(dewarp_interpolation="bspline3"), True),
                ("dewarp, the engine's last (default)", {}, True),
                ("predictor match", dict(predictor="match"), True),
                ("predictor warp", dict(predictor="warp"), True),
                ("warping in the engine's loop", dict(warping=True), True),
                ("control: no brightness change", {}, False)]
    fields = {"uniform (0.2, 0.1, 0.1) mm": Uniform3C(0.2, 0.1, 0.1),
              "vortex 0.3 mm, w jet 0.2 mm": Vortex3C((0.0, 0.0), 8.0, 0.3, 0.2)}
    print(f"\n## Dewarping and warping ({theta:.0f} deg, {args.size} px, preset {_name(args)}, "
          f"{args.seeds} seeds pooled, load {os.getloadavg()[0]:.1f})\n")
    print("| field | variant | in-plane RMS mm | w RMS mm | w / (in-plane/tan) | s/pair |")
    print("|---|---|---|---|---|---|")
    for k, (name, field) in enumerate(fields.items()):
        seeds = [10 + k + 100 * i for i in range(args.seeds)]
        recs = {change: [make_recording(rig, field, LaserSheet(1.0), seed=sd,
                                        intensity_change=change)[0] for sd in seeds]
                for change in (True, False)}
        for label, options, change in variants:
            proc = StereoProcessor(setup, cfg, runtime=rt, **options)
            proc.process(recs[change][0].frames)    # warm
            squares, t0 = [], time.perf_counter()
            for rec in recs[change]:
                squares.append(_squared_errors(setup, proc.process(rec.frames), rec))
            dt = (time.perf_counter() - t0) / len(seeds)
            ip, ew, _ = _rms(squares)
            print(f"| {name} | {label} | {ip:.5f} | {ew:.5f} | {ew * tan / ip:.2f} | {dt:.2f} |",
                  flush=True)


def disparity(args, rt):
    rig = make_rig(30.0, image_shape=(args.size, args.size))
    setup = stereo.StereoSetup.from_models(rig.cameras, [rig.image_shape] * 2)
    field = Vortex3C((0.0, 0.0), 8.0, 0.3, 0.2)
    cfg = _config(args)
    aligned = make_recording(rig, field, LaserSheet(1.0), seed=5)[0]
    a = stereo_errors(setup, StereoProcessor(setup, cfg, runtime=rt).process(aligned.frames),
                      aligned)
    sheet = LaserSheet(1.0, offset=0.5, tilt_x=1.0)
    recs = make_recording(rig, field, sheet, seed=5, n_pairs=args.frames)
    t0 = time.perf_counter()
    corr = stereo.correct_disparity(setup, [[r.frames[c][0] for r in recs] for c in range(2)],
                                    tolerance=0.05, runtime=rt)
    dt = time.perf_counter() - t0
    u = stereo_errors(setup, StereoProcessor(setup, cfg, runtime=rt).process(recs[0].frames),
                      recs[0])
    c = stereo_errors(corr.setup,
                      StereoProcessor(corr.setup, cfg, runtime=rt).process(recs[0].frames),
                      recs[0])
    print(f"\n## Disparity correction (30 deg, sheet offset 0.5 mm, tilt 1 deg, thickness 1 mm, "
          f"{args.frames} frames ensemble)\n")
    print("| case | in-plane RMS mm | w RMS mm | 3C RMS mm |")
    print("|---|---|---|---|")
    for name, (ip, ew, _) in (("aligned sheet", a), ("offset, uncorrected", u),
                              ("offset, corrected", c)):
        three = math.sqrt((2 * ip**2 + ew**2) / 3)
        print(f"| {name} | {ip:.5f} | {ew:.5f} | {three:.5f} |")
    pa, pb, pc = corr.plane
    print(f"\n{corr.describe()}; plane truth Z = 0.5 + {math.tan(math.radians(1)):.5f} X; "
          f"correction {dt:.1f} s")


def _solve(rows, rhs):
    """Least squares per vector: rows S x 4 x 3, rhs S x 4."""
    mtm = np.einsum("...ki,...kj->...ij", rows, rows)
    mtb = np.einsum("...ki,...k->...i", rows, rhs)
    return np.linalg.solve(mtm, mtb[..., None])[..., 0]


def _camera_errors(setup, proc, rec):
    """Each camera's apparent-displacement errors (mm, interior, S x 2) against the truth
    through its linear model, and the 3C errors of the plain and of the u_std/v_std
    weighted least squares (S x 3 each)."""
    res = [proc.engine.process(proc._dewarp(c, fa), proc._dewarp(c, fb))
           for c, (fa, fb) in enumerate(rec.frames)]
    cache: dict = {}
    assemble(setup, res, jacobians=cache)
    jac, inp = next(iter(cache.values()))
    py, px = np.meshgrid(res[0].y.values, res[0].x.values, indexing="ij")
    world = setup.frame.to_world(sheet_points(setup.grid, setup.surface, px, py))
    d = (np.column_stack(rec.field(world[:, 0], world[:, 1], world[:, 2]))
         @ setup.frame.rotation).reshape(*py.shape, 3)
    s = setup.grid.spacing
    inner = (slice(TRIM, -TRIM), slice(TRIM, -TRIM))
    model = [np.linalg.solve(inp[c], jac[c]) for c in range(2)]          # S x 2 x 3
    a = [np.stack([s * r.u.values, s * r.v.values], -1).astype(float) for r in res]
    sig = [np.stack([s * r.u_std.values, s * r.v_std.values], -1).astype(float) for r in res]
    cams = [(a[c] - np.einsum("...ij,...j->...i", model[c], d))[inner] for c in range(2)]
    rows, rhs = np.concatenate(model, -2), np.concatenate(a, -1)
    wgt = 1.0 / np.concatenate(sig, -1)
    wgt = np.where(np.isfinite(wgt), wgt, np.nanmedian(wgt))
    plain = (_solve(rows, rhs) - d)[inner]
    weighted = (_solve(rows * wgt[..., None], rhs * wgt) - d)[inner]
    return cams, plain, weighted


def correlation(args, rt):
    cfg = _config(args)
    change = not args.no_intensity_change
    fields = {"uniform": Uniform3C(0.2, 0.1, 0.1), "vortex": Vortex3C((0.0, 0.0), 8.0, 0.3, 0.2),
              "shear": ShearW(0.01)}
    print(f"\n## The cameras' error correlation ({args.size} px, preset {_name(args)}, "
          f"brightness change {change}, {args.seeds} seeds pooled, "
          f"load {os.getloadavg()[0]:.1f})\n")
    print("| half-angle | field | rho_x | rho_y | sigma_x1/sigma_x2 | w / (u/tan) | "
          "sqrt((1-rho_x)/(1+rho_x)) | w RMS mm, plain / weighted | v RMS mm, plain / weighted |")
    print("|---|---|---|---|---|---|---|---|---|")
    for theta in (float(t) for t in args.thetas.split(",")):
        rig = make_rig(theta, image_shape=(args.size, args.size))
        setup = stereo.StereoSetup.from_models(rig.cameras, [rig.image_shape] * 2)
        proc = StereoProcessor(setup, cfg, runtime=rt)
        tan = math.tan(math.radians(theta))
        for k, (name, field) in enumerate(fields.items()):
            parts = []
            for i in range(args.seeds):
                rec = make_recording(rig, field, LaserSheet(1.0), seed=10 + k + 100 * i,
                                     intensity_change=change)[0]
                cams, plain, weighted = _camera_errors(setup, proc, rec)
                parts.append(np.column_stack([cams[0].reshape(-1, 2), cams[1].reshape(-1, 2),
                                              plain.reshape(-1, 3), weighted.reshape(-1, 3)]))
            e = np.concatenate(parts)
            e = e[np.all(np.isfinite(e), axis=1)]
            rms = np.sqrt(np.mean(e ** 2, axis=0))
            rx = float(np.corrcoef(e[:, 0], e[:, 2])[0, 1])
            ry = float(np.corrcoef(e[:, 1], e[:, 3])[0, 1])
            print(f"| {theta:.0f} | {name} | {rx:+.3f} | {ry:+.3f} | {rms[0] / rms[2]:.2f} | "
                  f"{rms[6] * tan / rms[4]:.2f} | {math.sqrt((1 - rx) / (1 + rx)):.2f} | "
                  f"{rms[6]:.5f} / {rms[9]:.5f} | {rms[5]:.5f} / {rms[8]:.5f} |", flush=True)


@dataclass(frozen=True)
class SineW:
    """An out-of-plane sinusoid ``w = amplitude sin(2 pi X / wavelength)`` (mm), no
    in-plane motion: the w filter's response to a structure (its MTF)."""

    wavelength: float
    amplitude: float = 0.1

    def __call__(self, x, y, z):
        x = np.asarray(x, float)
        return (np.zeros_like(x), np.zeros_like(x),
                self.amplitude * np.sin(2 * np.pi * x / self.wavelength))


def _per_seed(setup, ds, rec, tan):
    """(in-plane RMS, w RMS, w / limit) of one recording, without and with the w filter."""
    from pairs_cl.stereo.wfilter import filter_w

    out = []
    for filtered in (False, True):
        if filtered:
            w, _, _ = filter_w(ds.w.values, ds.flags.values,
                               ds.attrs.get("w_noise_propagated_mm"))
            ds = ds.assign(w=ds.w.copy(data=w.astype(ds.w.dtype)))
        ip, ew, _ = stereo_errors(setup, ds, rec)
        out.append((ip, ew, ew * tan / ip))
    return out


def seeds(args, rt):
    """Per recording (seed), w / geometric limit without and with the w filter
    (:mod:`pairs_cl.stereo.wfilter`): mean, spread (sample std) and the pooled ratio of
    ``--seeds`` recordings per row; then the w filter's response to w sinusoids."""
    fields = {"uniform": Uniform3C(0.2, 0.1, 0.1), "vortex": Vortex3C((0.0, 0.0), 8.0, 0.3, 0.2),
              "shear": ShearW(0.01)}
    cfg = _config(args)
    print(f"\n## w / limit per seed ({args.size} px cameras, preset {_name(args)}, "
          f"{args.seeds} seeds, load {os.getloadavg()[0]:.1f})\n")
    print("| half-angle | field | w filter | in-plane RMS mm | w RMS mm | w / limit per seed | "
          "mean | std | max | pooled |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for theta in (float(t) for t in args.thetas.split(",")):
        rig = make_rig(theta, image_shape=(args.size, args.size))
        setup = stereo.StereoSetup.from_models(rig.cameras, [rig.image_shape] * 2)
        proc = StereoProcessor(setup, cfg, runtime=rt, w_filter=False)
        tan = math.tan(math.radians(theta))
        for k, (name, field) in enumerate(fields.items()):
            rows = []
            for i in range(args.seeds):
                rec = make_recording(rig, field, LaserSheet(1.0), seed=10 + k + 100 * i)[0]
                rows.append(_per_seed(setup, proc.process(rec.frames), rec, tan))
            for j, label in enumerate(("off", "on")):
                r = np.array([row[j] for row in rows])
                ip, ew = np.sqrt(np.mean(r[:, 0] ** 2)), np.sqrt(np.mean(r[:, 1] ** 2))
                print(f"| {theta:.0f} | {name} | {label} | {ip:.5f} | {ew:.5f} | "
                      f"{' '.join(f'{x:.2f}' for x in r[:, 2])} | {r[:, 2].mean():.2f} | "
                      f"{r[:, 2].std(ddof=1):.2f} | {r[:, 2].max():.2f} | {ew * tan / ip:.2f} |",
                      flush=True)
    theta = 30.0
    rig = make_rig(theta, image_shape=(args.size, args.size))
    setup = stereo.StereoSetup.from_models(rig.cameras, [rig.image_shape] * 2)
    proc = StereoProcessor(setup, cfg, runtime=rt, w_filter=False)
    print(f"\n## The w filter's response to w = 0.1 sin(2 pi X / wavelength) mm ({theta:.0f} "
          f"deg, {args.size} px, preset {_name(args)}, 2 seeds; vector step "
          f"{setup.grid.spacing * 8:.2f} mm at 8 px)\n")
    print("| wavelength mm | amplitude found, filter off / on | w RMS error mm, off / on |")
    print("|---|---|---|")
    from pairs_cl.stereo.wfilter import filter_w

    for lam in (3.2, 4.8, 6.4, 9.6, 16.0):
        amp, err = [[], []], [[], []]
        for i in range(2):
            rec = make_recording(rig, SineW(lam), LaserSheet(1.0), seed=7 + 100 * i)[0]
            ds = proc.process(rec.frames)
            for j in range(2):
                if j:
                    w, _, _ = filter_w(ds.w.values, ds.flags.values,
                                       ds.attrs.get("w_noise_propagated_mm"))
                    ds = ds.assign(w=ds.w.copy(data=w.astype(ds.w.dtype)))
                inner = ds.isel(x=slice(TRIM, -TRIM), y=slice(TRIM, -TRIM))
                xx, yy = np.meshgrid(inner.x.values, inner.y.values)
                pts = setup.frame.to_world(np.column_stack((xx.ravel(), yy.ravel(),
                                                            np.zeros(xx.size))))
                basis = np.sin(2 * np.pi * pts[:, 0] / lam)
                wv = inner.w.values.ravel()
                ok = np.isfinite(wv)
                amp[j].append(float(wv[ok] @ basis[ok] / (basis[ok] @ basis[ok])))
                err[j].append(float(np.sqrt(np.mean((wv[ok] - 0.1 * basis[ok]) ** 2))))
        print(f"| {lam:.1f} | {np.mean(amp[0]):.4f} / {np.mean(amp[1]):.4f} | "
              f"{np.mean(err[0]):.5f} / {np.mean(err[1]):.5f} |", flush=True)


def speed(args, rt):
    from pairs_cl.stereo.wfilter import filter_w, propagated_floor

    n = args.speed_size
    rig = make_rig(30.0, image_shape=(n, n), magnification=10.0 * n / 512)
    setup = stereo.StereoSetup.from_models(rig.cameras, [rig.image_shape] * 2)
    rec = make_recording(rig, Uniform3C(0.2, 0.1, 0.1), LaserSheet(1.0), seed=1)[0]
    cfg = _config(args)
    proc = StereoProcessor(setup, cfg, runtime=rt)
    proc.process(rec.frames)  # warm-up: kernels built, plans made
    engine = proc.engine
    engine.process(*rec.frames[0])
    best = {}
    for _ in range(args.repeats):
        t = {}
        t0 = time.perf_counter()
        dew = [[proc._dewarp(c, f) for f in rec.frames[c]] for c in range(2)]
        t["dewarp (device)"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        res = [engine.process(*dew[c]) for c in range(2)]
        t["two 2C runs"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        assemble(setup, res)
        t["reconstruction, Jacobians computed"] = time.perf_counter() - t0
        cache: dict = {}
        assemble(setup, res, jacobians=cache)
        t0 = time.perf_counter()
        ds = assemble(setup, res, jacobians=cache)
        t["reconstruction"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        if proc.w_filter:
            jac, inplane = next(iter(cache.values()))
            ceiling = propagated_floor(jac, inplane,
                                       [r.attrs.get("denoise_noise_px") for r in res],
                                       setup.grid.spacing)
            filter_w(ds.w.values, ds.flags.values, ceiling)
        t["w filter"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        engine.process(*rec.frames[0])
        t["2C raw"] = time.perf_counter() - t0
        for k, v in t.items():
            best[k] = min(best.get(k, math.inf), v)
    total = (best["dewarp (device)"] + best["two 2C runs"] + best["reconstruction"]
             + best["w filter"])
    print(f"\n## Speed (2 x {n}x{n} px cameras, grid {setup.grid.shape[1]}x{setup.grid.shape[0]}"
          f", preset {_name(args)}, best of {args.repeats}, load {os.getloadavg()[0]:.1f})\n")
    print("| stage | s |")
    print("|---|---|")
    for k in ("dewarp (device)", "two 2C runs", "reconstruction", "w filter"):
        print(f"| {k} | {best[k]:.3f} |")
    print(f"| (reconstruction without the Jacobian cache) | "
          f"{best['reconstruction, Jacobians computed']:.3f} |")
    print(f"| **stereo pair total** | {total:.3f} |")
    print(f"| 2C, one camera's raw pair | {best['2C raw']:.3f} |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=512)
    ap.add_argument("--speed-size", type=int, default=1024)
    ap.add_argument("--preset", default="accurate")
    ap.add_argument("--frames", type=int, default=5)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--seeds", type=int, default=3, help="recordings per accuracy row (pooled)")
    ap.add_argument("--predictors", default="none",
                    help="stereo predictors to compare (pairs_cl.stereo.PREDICTORS)")
    ap.add_argument("--only", choices=("accuracy", "seeds", "warping", "disparity",
                                       "correlation", "speed"))
    ap.add_argument("--thetas", default="20,30,45", help="half-angles of --only correlation")
    ap.add_argument("--no-intensity-change", action="store_true",
                    help="correlation: recordings without the out-of-plane brightness change")
    ap.add_argument("--denoise", choices=("none", "wiener"),
                    help="the preset's final-field filter switched (default: the preset's)")
    args = ap.parse_args()
    rt = Runtime()
    print(f"device: {rt.description}; load {os.getloadavg()[0]:.1f}")
    for name, fn in (("accuracy", accuracy), ("seeds", seeds), ("warping", warping),
                     ("disparity", disparity), ("correlation", correlation), ("speed", speed)):
        if args.only == name or (args.only is None and name not in ("correlation", "seeds")):
            fn(args, rt)


if __name__ == "__main__":
    main()
