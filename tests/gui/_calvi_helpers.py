"""Rendered calibration targets for the CalVi and stereo tests: the two Scheimpflug cameras
of :func:`pairs_cl.stereo.synthetic.make_rig` (which no pinhole model describes) seeing a
dot plate at three z, with the pixel positions a user would click (origin, +X, +Y dots)."""

from __future__ import annotations

import numpy as np

PITCH = 5.0
ZS = (-1.0, 0.0, 1.0)


def rig(shape=(256, 256)):
    from pairs_cl.stereo.synthetic import make_rig

    return make_rig(30.0, scheimpflug=True, magnification=6.0, image_shape=shape)


def clicks(cam, z, i=0, j=0):
    """Pixel positions of the dots (i, j), (i+1, j) and (i, j+1) of the plate at z."""
    p = np.array([[i, j, 0], [i + 1, j, 0], [i, j + 1, 0]], float) * [PITCH, PITCH, 1]
    p[:, 2] = z
    return [tuple(float(c) for c in uv) for uv in cam.project(p)]


def write_targets(folder, the_rig, *, seed=0):
    """One TIFF per camera and plane; returns [(path, camera, z, (origin, x, y))]."""
    import tifffile

    from pairs_cl.calvi._render import render_plate

    folder.mkdir(parents=True, exist_ok=True)
    out = []
    for c, cam in enumerate(the_rig.cameras):
        for k, z in enumerate(ZS):
            r = render_plate(cam, shape=the_rig.image_shape, pitch=PITCH, dot_diameter=1.3,
                             i_range=range(-4, 5), j_range=range(-4, 5), z=z,
                             blur_sigma=0.8, noise_sigma=0.01, supersample=3,
                             seed=seed + 10 * c + k)
            path = folder / f"cam{c + 1}_z{z:+.0f}.tif"
            tifffile.imwrite(path, (np.clip(r.image, 0, 1) * 65535).astype(np.uint16)
                             if r.image.dtype.kind == "f" else r.image)
            out.append((path, c, z, clicks(cam, z)))
    return out


TRUTH = (0.4, -0.25, 0.3)  # mm: the uniform displacement of the stereo recordings


def write_recording(folder, the_rig, *, n_pairs=1, seed=5):
    """``folder/cam1``, ``folder/cam2``: ``run_NNN_a.tif`` / ``run_NNN_b.tif`` of a
    uniform 3C displacement :data:`TRUTH` on a sheet 0.2 mm off the target plane."""
    import tifffile

    from pairs_cl.stereo.synthetic import LaserSheet, Uniform3C, make_recording

    recs = make_recording(the_rig, Uniform3C(*TRUTH), LaserSheet(1.0, offset=0.2), seed=seed,
                          n_pairs=n_pairs)
    for c in (0, 1):
        d = folder / f"cam{c + 1}"
        d.mkdir(parents=True, exist_ok=True)
        for k, r in enumerate(recs):
            for f, frame in zip("ab", r.frames[c], strict=True):
                tifffile.imwrite(d / f"run_{k:03d}_{f}.tif", frame)
    return folder / "cam1", folder / "cam2"


def calibration_project(folder, the_rig, *, n_pairs=1):
    """A project with a calibration process (the rendered targets, clicks, Soloff) and a
    stereo process using it, saved as ``folder/stereo.pairs.json``."""
    from pairs_cl.gui_tk.calvi_session import CalViSession
    from pairs_cl.gui_tk.project import Project

    items = write_targets(folder / "targets", the_rig)
    s = CalViSession(pitch=PITCH, model="soloff")
    for path, cam, z, (o, x, y) in items:
        k = s.images.index(s.add(path, z, cam))
        s.set_click(k, "origin", o)
        s.set_click(k, "x_axis", x)
        s.set_click(k, "y_axis", y)
    cam1, cam2 = write_recording(folder / "frames", the_rig, n_pairs=n_pairs)
    proj = Project.new("stereo")
    cal = proj.add_process("calibration", name="Calibration")
    cal.options = s.to_options()
    cal.output.folder = str(folder / "results")
    st = proj.add_process("stereo", name="Stereo")
    st.input.folder = str(cam1)
    st.output.folder = str(folder / "results")
    st.options = {**st.options, "input2": {**st.options["input2"], "folder": str(cam2)},
                  "calibration_process": "Calibration", "disparity_pairs": 1}
    proj.save(folder / "stereo.pairs.json")
    return proj
