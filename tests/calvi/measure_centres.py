"""Centre error of CalVi's dot-centre estimators per condition against the renderer's truth
(not a test; ``python tests/calvi/measure_centres.py [method ...]``; the table is in
docs/calvi.md).

Conditions: the staggered plate of ``calvi_plates`` (specks, uneven light, noise 1 % of full
scale, 16 bit) seen frontally and by Scheimpflug cameras at 20, 30 and 45 degrees; texture and
speckles on or off; blur sigma 0.7, 1.0 and 1.5 px. Each complete dot's centre is estimated
from a start 0.5 px off (as a blob's pixel mean is) and compared with two truths: the centre
of the imaged ellipse (what an ellipse or edge fit measures: ``ellipse``) and the projection
of the dot's centre (``projected``, what the calibration needs; the perspective offset between
the two is what ``calibrate(centre_correction=True)`` adds). The reported std is compared with
the observed spread: ``std ratio`` = rms(reported std) * sqrt(2) / rms(error to the ellipse
centre) (1 when honest).
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from calvi_plates import DOT, camera, plate  # noqa: E402

from pairs_cl.calvi import _centres  # noqa: E402
from pairs_cl.calvi._centres import perspective_offset  # noqa: E402

ANGLES = (0.0, 20.0, 30.0, 45.0)


def conditions():
    for angle in ANGLES:
        for tex in (False, True):
            for blur in (0.7, 1.0, 1.5):
                yield angle, tex, blur


def measure(method: str, angle: float, tex: bool, blur: float, seed: int = 3):
    kw = dict(blur_sigma=blur)
    if not tex:
        kw.update(texture=0.0, speckles=0)
    r = plate(angle, 0.0, seed, True, **kw)
    cam = camera(angle)
    img = r.image.astype(float)
    rng = np.random.default_rng(seed)
    ring = np.linspace(0, 2 * np.pi, 32, endpoint=False)
    if method == "dot_centre":
        def fn(im, st, rad):
            return _centres.dot_centre(im, _smooth(im), st, rad)
    else:
        fn = getattr(_centres, method)
    est, std, ok = [], [], []
    t0 = time.perf_counter()
    for w in r.world_xyz:
        uv = cam.project(w + DOT / 2 * np.column_stack((np.cos(ring), np.sin(ring), 0 * ring)))
        c = uv.mean(axis=0)
        a, b = uv - c, np.roll(uv, -1, 0) - c
        rad = float(np.sqrt(np.abs(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]).sum() / 2 / np.pi))
        out = fn(img if method != "edge_centre" else _smooth(img), c + rng.uniform(-0.5, 0.5, 2),
                 rad)
        ok.append(out is not None)
        est.append(out[0] if out is not None else (np.nan, np.nan))
        std.append(out[1] if out is not None else np.nan)
    dt = (time.perf_counter() - t0) / len(r.world_xyz)
    est, std, ok = np.array(est), np.array(std), np.array(ok)
    ell = r.image_xy - perspective_offset(cam, r.world_xyz, DOT / 2)
    e1 = (est - ell)[ok]
    e2 = (est - r.image_xy)[ok]
    rms1 = float(np.sqrt(np.mean(np.sum(e1**2, axis=1))))
    rms2 = float(np.sqrt(np.mean(np.sum(e2**2, axis=1))))
    ratio = float(np.sqrt(2 * np.mean(std[ok] ** 2)) / rms1)
    return dict(n=int(ok.sum()), of=len(ok), ellipse=rms1, projected=rms2,
                bias=np.abs(e1.mean(axis=0)).max(), ratio=ratio, ms=1e3 * dt, err=e1, std=std[ok])


_SM = {}


def _smooth(img):
    from scipy import ndimage

    key = id(img)
    if key not in _SM:
        _SM.clear()
        _SM[key] = ndimage.gaussian_filter(img, 0.7)
    return _SM[key]


def main(methods):
    print("| angle | texture | blur px | method | found | centre RMS px (ellipse / projected) "
          "| max mean px | std ratio | ms per dot |")
    print("|---|---|---|---|---|---|---|---|---|")
    for angle, tex, blur in conditions():
        for m in methods:
            s = measure(m, angle, tex, blur)
            print(f"| {angle:g}° | {'on' if tex else 'off'} | {blur:g} | {m} | {s['n']}/{s['of']} "
                  f"| {s['ellipse']:.3f} / {s['projected']:.3f} | {s['bias']:.3f} "
                  f"| {s['ratio']:.2f} | {s['ms']:.1f} |", flush=True)


if __name__ == "__main__":
    main(sys.argv[1:] or ["edge_centre", "dot_centre"])
