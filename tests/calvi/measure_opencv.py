"""CalVi's dot detection and fits against OpenCV's on the same rendered real-condition
plates (not a test; run ``python tests/calvi/measure_opencv.py``, ~1 min; the table is in
docs/calvi.md).

For each camera (nearly frontal, Scheimpflug 30 degrees), three planes of the staggered
plate of ``calvi_plates`` (texture, glint shading, specks, border cuts, uneven light, blur,
noise, 16 bit):

* centres: CalVi ``detect``; OpenCV ``SimpleBlobDetector`` (keypoint centres, as users
  take them); threshold + ``findContours`` + ``fitEllipse`` (the plain ellipse fit);
  ``findCirclesGrid`` (asymmetric grid, the pattern of a staggered plate) for whether it
  finds the grid at all. Each detector's centres are matched to the truth by position
  (nearest true dot within 1.5 px), so the comparison does not depend on labelling.
* fits: Soloff and pinhole fitted by CalVi on each detector's matched points (world
  coordinates from the truth), and ``cv2.calibrateCamera`` on CalVi's points (intrinsic
  guess from CalVi's pinhole: the plate is not planar).
"""

from __future__ import annotations

import sys
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from calvi_plates import DEPTH, PITCH, ZS, plate  # noqa: E402

from pairs_cl.calvi import calibrate, detect  # noqa: E402


def _blob(img8):
    p = cv2.SimpleBlobDetector_Params()
    p.filterByColor, p.blobColor = True, 255
    p.minArea, p.maxArea = 30, 5000
    p.filterByCircularity, p.minCircularity = True, 0.6
    p.filterByInertia = p.filterByConvexity = False
    return np.array([k.pt for k in cv2.SimpleBlobDetector_create(p).detect(img8)]).reshape(-1, 2)


def _ellipse(img8):
    bw = cv2.adaptiveThreshold(img8, 255, cv2.ADAPTIVE_THRESH_MEAN_C, cv2.THRESH_BINARY,
                               51, -10)
    cs, _ = cv2.findContours(bw, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    out = [cv2.fitEllipse(c)[0] for c in cs if len(c) >= 12 and cv2.contourArea(c) > 30]
    return np.array(out).reshape(-1, 2)


def _match(found, r):
    d = np.linalg.norm(found[:, None] - r.image_xy[None], axis=2)
    m = np.argmin(d, axis=1)
    ok = d[np.arange(len(m)), m] < 1.5
    return found[ok], m[ok]


def main():
    print("| camera | detector | dots found (of complete) | centre RMS px | Soloff RMS px "
          "| pinhole RMS px |")
    print("|---|---|---|---|---|---|")
    for angle in (0.0, 30.0):
        rs = [plate(angle, z) for z in ZS]
        cal_views = {}
        for name in ("CalVi detect", "OpenCV SimpleBlobDetector", "OpenCV fitEllipse"):
            views, errs, found, total = [], [], 0, 0
            for r, z in zip(rs, ZS, strict=True):
                total += len(r.image_xy)
                img8 = np.round(r.image / 257.0).astype(np.uint8)
                if name == "CalVi detect":
                    det = detect(r.image, pitch=PITCH, z=z, depth=DEPTH, alternate="staggered",
                                 fiducial="square")
                    xy, m = _match(det.image_xy, r)
                    views.append(det)
                else:
                    xy, m = _match(_blob(img8) if "Blob" in name else _ellipse(img8), r)
                    views.append((xy, r.world_xyz[m]))
                found += len(np.unique(m))
                errs.append(xy - r.image_xy[m])
            e = np.concatenate(errs)
            so = calibrate(views, model="soloff", check=False).rms
            pin = calibrate(views, model="pinhole", check=False)
            cal_views[name] = pin
            print(f"| {angle:.0f}° | {name} | {found} ({total}) | "
                  f"{np.sqrt(np.mean(np.sum(e**2, 1))):.3f} | {so:.3f} | {pin.rms:.3f} |")
        # findCirclesGrid: does it find the staggered grid?
        ok = 0
        for r in rs:
            img8 = np.round(r.image / 257.0).astype(np.uint8)
            for size in ((9, 17), (8, 15), (7, 13)):
                f, _ = cv2.findCirclesGrid(255 - img8, size, flags=cv2.CALIB_CB_ASYMMETRIC_GRID)
                if f:
                    ok += 1
                    break
        print(f"| {angle:.0f}° | OpenCV findCirclesGrid (asymmetric) | grid found in {ok} of "
              f"{len(rs)} images | | | |")
        # OpenCV's calibrateCamera on CalVi's points
        pin = cal_views["CalVi detect"]
        obj = [v.world_xyz.astype(np.float32) for v in pin.views]
        img = [v.image_xy.astype(np.float32) for v in pin.views]
        k0 = pin.model.camera_matrix.copy()
        rms, *_ = cv2.calibrateCamera(obj, img, rs[0].image.shape[::-1], k0,
                                      np.zeros(5), flags=cv2.CALIB_USE_INTRINSIC_GUESS)
        print(f"| {angle:.0f}° | cv2.calibrateCamera on CalVi's points | | | | {rms:.3f} "
              f"(CalVi pinhole {pin.rms:.3f}) |")


if __name__ == "__main__":
    main()
