"""Stereoscopic PIV against exact ground truth: geometry, dewarping, reconstruction,
disparity correction, and the whole chain on rendered stereo recordings."""

import numpy as np
import pytest

import pairs_cl
from pairs_cl import calvi, stereo
from pairs_cl.errors import InputError
from pairs_cl.stereo.dewarp import camera_map, dewarp
from pairs_cl.stereo.synthetic import LaserSheet, Uniform3C, Vortex3C, make_recording, make_rig


@pytest.fixture(scope="module")
def rig():
    return make_rig(30.0)


@pytest.fixture(scope="module")
def setup(rig):
    return stereo.StereoSetup.from_models(rig.cameras, [rig.image_shape] * 2)


def test_reconstruct_is_exact_on_consistent_data_and_reports_inconsistency():
    rng = np.random.default_rng(0)
    shape = (5, 7)
    d_true = rng.normal(size=shape + (3,))
    jacs, apparent = [], []
    for _ in range(2):
        jac = rng.normal(size=shape + (2, 3)) + np.array([[8.0, 0, 3], [0, 8.0, 0.5]])
        image_motion = np.einsum("...ij,...j->...i", jac, d_true)
        a = np.linalg.solve(jac[..., :2], image_motion[..., None])[..., 0]
        jacs.append(jac)
        apparent.append((a[..., 0], a[..., 1]))
    u, v, w, res = stereo.reconstruct(apparent, jacs)
    np.testing.assert_allclose(np.stack([u, v, w], -1), d_true, atol=1e-10)
    assert np.max(res) < 1e-9
    # control: one camera's x displacement off by 0.05 mm -> a residual and an error
    bad = [(apparent[0][0] + 0.05, apparent[0][1]), apparent[1]]
    u2, v2, w2, res2 = stereo.reconstruct(bad, jacs)
    assert np.min(res2) > 1e-3
    assert np.max(np.abs(np.stack([u2, v2, w2], -1) - d_true)) > 1e-3
    # a NaN of one camera gives NaN there, not a number made up
    nan = [(np.where(np.arange(7) == 3, np.nan, apparent[0][0]), apparent[0][1]), apparent[1]]
    assert np.isnan(stereo.reconstruct(nan, jacs)[2][:, 3]).all()


def test_sheet_frame_plane_round_trip():
    frame = stereo.SheetFrame.from_plane(0.5, 0.0175, -0.01)
    np.testing.assert_allclose(frame.plane(), (0.5, 0.0175, -0.01), atol=1e-12)
    pts = np.array([[3.0, -2.0, 0.0], [-10.0, 7.0, 0.0]])
    world = frame.to_world(pts)
    np.testing.assert_allclose(world[:, 2], 0.5 + 0.0175 * world[:, 0] - 0.01 * world[:, 1])
    np.testing.assert_allclose(frame.from_world(world), pts, atol=1e-12)


def test_common_grid_is_seen_by_both_cameras_and_refuses_what_is_not(rig, setup):
    g = setup.grid
    for cam, cmap in zip(rig.cameras, setup.maps, strict=True):
        corners = g.points(np.array([0, g.shape[1] - 1, 0, g.shape[1] - 1]),
                           np.array([0, 0, g.shape[0] - 1, g.shape[0] - 1]))
        uv = cam.project(corners)
        assert np.all((uv >= 0) & (uv <= 511)), uv
        assert not cmap.outside[2:-2, 2:-2].any()
    # the grid resolution is the cameras' own (about 10 px/mm along y, 8.7 along x)
    assert 0.09 < g.spacing < 0.12
    with pytest.raises(InputError, match="not seen by every camera"):
        stereo.common_grid(rig.cameras, [rig.image_size] * 2, region=(-40, 40, -5, 5))
    far = make_rig(30.0, distance=500.0)
    shifted = type(far.cameras[1])(far.cameras[1].camera_matrix, far.cameras[1].dist_coeffs,
                                   far.cameras[1].rvec, far.cameras[1].tvec + [80.0, 0, 0])
    with pytest.raises(InputError, match="do not overlap"):
        stereo.common_grid([far.cameras[0], shifted], [far.image_size] * 2)


def test_dewarp_samples_each_camera_at_the_grid_points(rig, setup):
    """A smooth world pattern imaged by each camera comes back on the grid to within the
    cubic interpolation error; a control with the other camera's map does not."""
    def pattern(x, y):
        return 0.5 + 0.25 * np.sin(2 * np.pi * x / 12.0) * np.cos(2 * np.pi * y / 15.0)

    h, w = rig.image_shape
    vv, uu = np.mgrid[0:h, 0:w]
    grid_pts = setup.grid.points()
    truth = pattern(grid_pts[:, 0], grid_pts[:, 1]).reshape(setup.grid.shape)
    images = []
    for cam in rig.cameras:
        world = cam.back_project(np.column_stack((uu.ravel(), vv.ravel())).astype(float), 0.0)
        images.append(pattern(world[:, 0], world[:, 1]).reshape(h, w))
    inner = (slice(5, -5), slice(5, -5))
    for c in range(2):
        out = dewarp(images[c], setup.maps[c])
        assert np.max(np.abs(out[inner] - truth[inner])) < 2e-3
    wrong = dewarp(images[0], setup.maps[1])
    assert np.max(np.abs(wrong[inner] - truth[inner])) > 0.05
    with pytest.raises(InputError, match="shape"):
        dewarp(images[0][:100], setup.maps[0])


def _write_frames(recordings, folder):
    """The recordings' frames as TIFF files: ``{camera: [A, B, A, B, ...] paths}``."""
    import tifffile

    names = {1: [], 2: []}
    for k, r in enumerate(recordings):
        for c in (1, 2):
            for f, frame in zip("ab", r.frames[c - 1], strict=True):
                path = folder / f"cam{c}_{k}_{f}.tif"
                tifffile.imwrite(path, frame)
                names[c].append(str(path))
    return names


def _errors(setup, rec, config="standard"):
    """RMS errors (mm) of u, v, w over the interior vectors against the exact field (on
    the setup's sheet surface when it has one), and the result."""
    from pairs_cl.stereo.geometry import surface_z

    ds = stereo.process_pair(setup, rec.frames, config)
    inner = ds.isel(x=slice(3, -3), y=slice(3, -3))
    xx, yy = np.meshgrid(inner.x.values, inner.y.values)
    z = surface_z(setup.surface, xx, yy)
    pts = setup.frame.to_world(np.column_stack((xx.ravel(), yy.ravel(), z)))
    truth = np.column_stack(rec.field(pts[:, 0], pts[:, 1], pts[:, 2])) @ setup.frame.rotation
    return [float(np.sqrt(np.nanmean((inner[k].values.ravel() - truth[:, i]) ** 2)))
            for i, k in enumerate("uvw")], ds


@pytest.mark.slow
def test_uniform_three_components_from_rendered_cameras(rig, setup):
    rec = make_recording(rig, Uniform3C(0.2, 0.1, 0.1), LaserSheet(1.0), seed=3)[0]
    (eu, ev, ew), ds = _errors(setup, rec)
    # 1 px = 0.107 mm on the grid: in-plane errors of ~0.02-0.03 px, and w within the
    # geometric limit (in-plane / tan 30 deg)
    assert eu < 0.004 and ev < 0.004, (eu, ev)
    assert ew < 1.2 * max(eu, ev) / np.tan(np.radians(30)) + 1e-4, (eu, ev, ew)
    assert ds.u.attrs["units"] == "mm" and ds.x.attrs["units"] == "mm"
    assert float(np.nanmedian(ds.residual)) < 0.1  # px: the cameras agree
    # control: swapping the cameras' frames breaks the reconstruction
    swapped = type(rec)(rec.frames[::-1], rec.rig, rec.field, rec.sheet)
    (su, sv, sw), _ = _errors(setup, swapped, "fast")
    assert sw > 10 * ew


@pytest.mark.slow
def test_disparity_correction_recovers_offset_tilted_sheet(rig, setup):
    """Sheet 0.5 mm off the target plane and tilted 1 degree: without correction the 3C
    error shows; with it the residual disparity < 0.1 px, the error within 10 % of the
    aligned case and the thickness within 15 %."""
    field = Vortex3C((0.0, 0.0), 8.0, 0.3, 0.2)
    aligned = make_recording(rig, field, LaserSheet(1.0), seed=5)[0]
    (au, av, aw), _ = _errors(setup, aligned)
    sheet = LaserSheet(1.0, offset=0.5, tilt_x=1.0)
    recs = make_recording(rig, field, sheet, seed=5, n_pairs=5)
    frames = [[r.frames[c][0] for r in recs] for c in range(2)]
    corr = stereo.correct_disparity(setup, frames, tolerance=0.05)
    assert corr.initial > 3.0                       # ~5.7 px of disparity before
    assert corr.residual < 0.1
    a, b, c = corr.plane
    assert abs(a - 0.5) < 0.02 and abs(np.degrees(np.arctan(b)) - 1.0) < 0.05 and abs(c) < 1e-3
    assert abs(corr.thickness - 1.0) < 0.15
    (uu, uv, uw), _ = _errors(setup, recs[0])
    (cu, cv, cw), _ = _errors(corr.setup, recs[0])
    assert uw > 1.5 * aw                            # the misalignment shows in w
    assert cw < 1.1 * aw and cu < 1.15 * au and cv < 1.15 * av, (au, av, aw, cu, cv, cw)


def test_bad_input_is_refused_in_one_line(rig, setup):
    rec = make_recording(rig, Uniform3C(0.1, 0.0, 0.0), seed=1)[0]
    with pytest.raises(InputError, match="camera 2, frame B"):
        stereo.process_pair(setup, [rec.frames[0], (rec.frames[1][0], rec.frames[1][1][:400])])
    with pytest.raises(InputError, match="2 cameras' frames|1 cameras' frames"):
        stereo.process_pair(setup, [rec.frames[0]])
    with pytest.raises(InputError, match="at least two"):
        stereo.StereoSetup.from_models(rig.cameras[:1], [rig.image_shape])
    with pytest.raises(InputError, match="same instants"):
        stereo.measure_disparity(setup, [[rec.frames[0][0]], []])
    assert camera_map(rig.cameras[0], setup.grid, rig.image_shape).outside.dtype == bool


@pytest.mark.slow
def test_whole_chain_from_rendered_target_images_and_the_cli(rig, tmp_path):
    """Detect and calibrate both cameras on rendered dot-target images at three z, save the
    calibration, and run `pairs-cl stereo` on a rendered recording with an offset sheet:
    the result matches the truth as with the exact camera models."""
    import xarray as xr

    from pairs_cl.calvi._render import render_dot_target
    from pairs_cl.cli import main

    views = []
    for c, cam in enumerate(rig.cameras):
        row = []
        for k, z in enumerate((-1.0, 0.0, 1.0)):
            r = render_dot_target(cam, shape=rig.image_shape, pitch=4.0, dot_diameter=1.2,
                                  i_range=range(-7, 8), j_range=range(-7, 8), z=z,
                                  blur_sigma=0.8, noise_sigma=0.01, supersample=4,
                                  seed=10 * c + k)
            o, x, y = cam.project(np.array([[0, 0, z], [4.0, 0, z], [0, 4.0, z]]))
            row.append(calvi.detect(r.image, pitch=4.0, z=z, origin=o, x_axis=x, y_axis=y,
                                    name=f"cam{c + 1}_z{z}"))
        views.append(row)
    cals = calvi.calibrate_cameras(views, model="pinhole")
    assert max(cal.rms for cal in cals) < 0.05
    cal_file = tmp_path / "cams.json"
    calvi.save(list(cals), cal_file)
    sheet = LaserSheet(1.0, offset=0.3)
    rec = make_recording(rig, Uniform3C(0.15, -0.1, 0.12), sheet, seed=8, n_pairs=3)
    names = _write_frames(rec, tmp_path)
    out = tmp_path / "stereo.nc"
    argv = ["stereo", str(cal_file), "--cam1", *names[1], "--cam2", *names[2], "-o", str(out),
            "--preset", "standard", "--dt", "0.001", "-q"]
    assert main(argv) == 0
    with xr.open_dataset(out, engine="h5netcdf") as ds:
        ds = ds.load()
    assert ds.sizes["t"] == 3 and abs(ds.attrs["sheet_thickness_mm"] - 1.0) < 0.15
    inner = ds.isel(x=slice(3, -3), y=slice(3, -3))
    for k, truth in zip("uvw", (0.15, -0.1, 0.12), strict=True):
        rms = float(np.sqrt(np.nanmean((inner[k].values - truth) ** 2)))
        assert rms < (0.004 if k != "w" else 0.008), (k, rms)
    np.testing.assert_allclose(inner.U.values, inner.u.values, rtol=1e-6)  # mm/ms = m/s
    # user mistakes: one line, exit 2, nothing written
    foreign = tmp_path / "notes.nc"
    foreign.write_text("not ours")
    not_ours = [str(foreign) if a == str(out) else a for a in argv]
    assert main(not_ours) == 2                              # a file not ours, no --force
    assert foreign.read_text() == "not ours"
    bad = ["stereo", str(cal_file), "--cam1", *names[1], "--cam2", *names[2][:2], "-o",
           str(tmp_path / "x.nc")]
    assert main(bad) == 2 and not (tmp_path / "x.nc").exists()
    assert main(["stereo", str(cal_file), "--cam1", names[1][0], "--cam2", *names[2][:2],
                 "-o", str(tmp_path / "y.nc")]) == 2
    assert main(["stereo", str(cal_file), "--cam1", *names[1][:2], "--cam2", *names[2][:2],
                 "-o", names[1][0]]) == 2


def test_device_dewarping_equals_the_scipy_reference(rig, setup):
    from pairs_cl.runtime import Runtime
    from pairs_cl.stereo.dewarp import Dewarper

    rec = make_recording(rig, Uniform3C(0.1, 0.0, 0.0), seed=2)[0]
    rt = Runtime()
    for c in range(2):
        ref = dewarp(rec.frames[c][0], setup.maps[c])
        dev = Dewarper(rt, setup.maps[c])(rec.frames[c][0])
        # float32 sums of 16 taps on 16-bit values: ~1e-5 of full scale
        assert np.max(np.abs(dev - ref)) < 2e-5 * 65535
        assert np.array_equal(dev == 0, ref == 0) or (dev[setup.maps[c].outside] == 0).all()
    with pytest.raises(InputError, match="shape"):
        Dewarper(rt, setup.maps[0])(rec.frames[0][0][:100])


@pytest.mark.slow
def test_whole_chain_on_real_looking_plates_with_scheimpflug_cameras():
    """Scheimpflug cameras at +-30 degrees (no pinhole model fits them), a staggered
    two-level plate with dot-sized marks, textured and speckled dots, specks, uneven light
    and dots cut by the border, one plane with two border dots missing; CalVi's own
    detection and a Soloff fit, then stereo with the disparity correction on a sheet 0.4
    mm off the target plane: every step without hand-editing."""
    from pairs_cl.calvi._render import render_plate

    rig = make_rig(30.0, scheimpflug=True, magnification=6.0)
    shape = rig.image_shape

    def light(u, v):
        return 0.55 + 0.5 * u / shape[1] + 0.3 * np.exp(-((u - 320) ** 2 + (v - 200) ** 2) / 4e4)

    views = []
    for c, cam in enumerate(rig.cameras):
        row = []
        for k, z in enumerate((-1.0, 0.0, 1.0)):
            missing = ((-4, 2), (-4, 3)) if k == 2 else ()
            r = render_plate(cam, shape=shape, pitch=15.0, dot_diameter=3.0,
                             i_range=range(-4, 5), j_range=range(-4, 5), z=z,
                             layout="staggered", depth=3.0,
                             marks={(0, 0): "square", (1, 0): "triangle"}, texture=0.35,
                             speckles=3, specks=25, illumination=light, blur_sigma=1.0,
                             noise_sigma=0.01, supersample=4, seed=10 * c + k, missing=missing)
            det = calvi.detect(r.image, pitch=15.0, z=z, depth=3.0, alternate="staggered",
                               fiducial="square", name=f"cam{c + 1}_z{z}")
            # no wrong world index: every detected point is a rendered one
            truth = {tuple(p) for p in np.round(r.world_xyz, 6).tolist()}
            assert {tuple(p) for p in np.round(det.world_xyz, 6).tolist()} <= truth
            assert len(det.world_xyz) >= len(r.world_xyz) - 2
            row.append(det)
        views.append(row)
    cals = calvi.calibrate_cameras(views, model="soloff")
    assert max(cal.rms for cal in cals) < 0.08     # measured 0.061, 0.063 px
    models = [cal.model for cal in cals]
    field = Uniform3C(0.3, -0.2, 0.2)
    recs = make_recording(rig, field, LaserSheet(1.0, offset=0.4), seed=3, n_pairs=3)
    setup = stereo.StereoSetup.from_models(models, [shape] * 2)
    corr = stereo.correct_disparity(setup, [[r.frames[c][0] for r in recs] for c in range(2)])
    assert corr.residual < 0.1 and abs(corr.plane[0] - 0.4) < 0.02, corr.describe()
    assert abs(corr.thickness - 1.0) < 0.15
    ds = stereo.process_pair(corr.setup, recs[0].frames, "standard")
    inner = ds.isel(x=slice(3, -3), y=slice(3, -3))
    for k, truth in zip("uvw", (0.3, -0.2, 0.2), strict=True):
        rms = float(np.sqrt(np.nanmean((inner[k].values - truth) ** 2)))
        # the exact cameras give 0.008 / 0.011 / 0.018 mm (0.19 mm grid px)
        # measured: 0.0084 / 0.0102 / 0.0176 mm, as with the exact camera models
        assert rms < (0.0125 if k != "w" else 0.025), (k, rms)


# -- hard conditions, and nothing depending on the generator's idealisations ---------------

@pytest.fixture(scope="module")
def small_rig():
    return make_rig(30.0, image_shape=(256, 256))


@pytest.fixture(scope="module")
def small_setup(small_rig):
    return stereo.StereoSetup.from_models(small_rig.cameras, [small_rig.image_shape] * 2)


def _rms3(setup, rec, config="standard"):
    return _errors(setup, rec, config)[0]


# (recording options, w mm, in-plane RMS bound mm); measured u / v / w RMS mm on 256 px
# cameras with `standard` (the grid px is 0.107 mm: 0.0035 mm is 0.033 px)
HARD = {
    "clean": (dict(), 0.1, 0.0035),                                 # 0.0024 0.0025 0.0055
    "low seeding 0.008 ppp": (dict(density=0.008), 0.1, 0.004),     # 0.0026 0.0024 0.0045
    "small particles d 1.2 px": (dict(diameter=1.2), 0.1, 0.005),   # 0.0039 0.0025 0.0058
    "strong noise 8 %": (dict(noise=0.08), 0.1, 0.011),             # 0.0066 0.0077 0.0153
    "pair loss w 30 % of the sheet": (dict(), 0.3, 0.012),          # 0.0081 0.0082 0.0146
}


@pytest.mark.parametrize("condition", list(HARD))
def test_three_components_under_hard_conditions(small_rig, small_setup, condition):
    """Low seeding, small particles, strong noise, loss of pairs by out-of-plane motion:
    in-plane errors against exact truth within the bound of each condition, and w within
    1.35x the geometric limit (in-plane RMS) / tan(theta) (measured 0.99-1.29 on 256 px
    cameras: ~1300 vectors, few independent)."""
    options, w, bound = HARD[condition]
    rec = make_recording(small_rig, Uniform3C(0.15, -0.1, w), LaserSheet(1.0), seed=1,
                         **options)[0]
    eu, ev, ew = _rms3(small_setup, rec)
    inplane = np.sqrt((eu**2 + ev**2) / 2)
    assert inplane < bound, (condition, eu, ev, ew)
    assert ew < 1.35 * inplane / np.tan(np.radians(30)), (condition, eu, ev, ew)


def _dot_views(rig, rng, *, pitch=1.5, drop=0.3, noise=0.03):
    """Each camera's view of a dot target at z = -1, 0, 1 mm: the exact projections with
    ``noise`` px of centre error, a random ``drop`` of the dots not found and a corner of
    every image (top right) where none is seen; the target's origin is not the images'
    centre."""
    h, w = rig.image_shape
    out = []
    for cam in rig.cameras:
        row = []
        for z in (-1.0, 0.0, 1.0):
            g = np.arange(-16, 17) * pitch
            xx, yy = np.meshgrid(g + 3.0, g - 2.0)
            world = np.column_stack((xx.ravel(), yy.ravel(), np.full(xx.size, z)))
            uv = cam.project(world)
            keep = (uv[:, 0] > 3) & (uv[:, 0] < w - 4) & (uv[:, 1] > 3) & (uv[:, 1] < h - 4)
            keep &= rng.random(len(uv)) > drop
            keep &= ~((uv[:, 0] > 0.7 * w) & (uv[:, 1] < 0.3 * h))
            row.append(calvi.View(uv[keep] + rng.normal(0, noise, (keep.sum(), 2)),
                                  world[keep], f"z{z}"))
        out.append(row)
    return out


def test_nothing_depends_on_the_generators_idealisations():
    """Non-square pixels (fy = 1.12 fx), principal points off the centre, the optical axes
    through (3, -2) mm so the world origin is not at the images' centre, the rig turned 12
    degrees about Z, non-square images; calibrated from dot targets with 30 % of the dots
    and a corner of each image missing: the 3C errors equal those of the exact cameras, and
    of an ideal rig. Control: the ideal rig's camera models on these images are 10x off."""
    field = Uniform3C(0.15, -0.1, 0.1)
    odd = make_rig(30.0, image_shape=(240, 288), pixel_aspect=1.12, aim=(3.0, -2.0),
                   roll=12.0, principal_offset=(9.0, -6.0))
    k = odd.cameras[0].camera_matrix
    assert abs(k[1][1] / k[0][0] - 1.12) < 1e-9
    rec = make_recording(odd, field, LaserSheet(1.0), seed=4)[0]
    exact = stereo.StereoSetup.from_models(odd.cameras, [odd.image_shape] * 2)
    e_exact = _rms3(exact, rec)
    cals = calvi.calibrate_cameras(_dot_views(odd, np.random.default_rng(0)), model="pinhole",
                                   image_size=odd.image_size)
    assert max(c.rms for c in cals) < 0.06                 # measured 0.042 (0.03 px noise)
    fitted = np.asarray(cals[0].model.camera_matrix)
    assert abs(fitted[1, 1] / fitted[0, 0] - 1.12) < 0.01   # the fit finds fy != fx
    setup = stereo.StereoSetup.from_models([c.model for c in cals], [odd.image_shape] * 2)
    e_cal = _rms3(setup, rec)
    # measured: exact 0.0025 / 0.0029 / 0.0047 mm, calibrated the same to 1e-4
    for a, b in zip(e_cal, e_exact, strict=True):
        assert a < 1.1 * b + 2e-4, (e_cal, e_exact)
    assert max(e_cal[:2]) < 0.004 and e_cal[2] < 0.008, e_cal
    square = make_rig(30.0, image_shape=(240, 288))
    wrong = stereo.StereoSetup.from_models(square.cameras, [odd.image_shape] * 2)
    e_wrong = _rms3(wrong, rec)                         # measured 0.024 / 0.043 / 0.006
    assert max(e_wrong[:2]) > 5 * max(e_cal[:2]), e_wrong


def test_cli_refuses_bad_input_in_one_line_and_writes_nothing(small_rig, tmp_path, capsys):
    """The issue's bad input on the command line: calibrations of different world frames, a
    region a camera does not see, sequences of different lengths, frames of different sizes
    (within a camera, and against the calibration): one line, exit status 2, no file."""
    import tifffile

    from pairs_cl.cli import main

    cams = small_rig.cameras
    cal = tmp_path / "cams.json"
    calvi.save(list(cams), cal)
    moved = type(cams[1])(cams[1].camera_matrix, cams[1].dist_coeffs, cams[1].rvec,
                          np.asarray(cams[1].tvec) + [80.0, 0, 0], cams[1].image_size)
    other_frame = tmp_path / "other.json"
    calvi.save([cams[0], moved], other_frame)
    # views that still overlap, camera 2's world frame 4 mm off: only the disparity shows it
    near = type(cams[1])(cams[1].camera_matrix, cams[1].dist_coeffs, cams[1].rvec,
                         np.asarray(cams[1].tvec) + [4.0, 0, 0], cams[1].image_size)
    near_frame = tmp_path / "near.json"
    calvi.save([cams[0], near], near_frame)
    rec = make_recording(small_rig, Uniform3C(0.1, 0.0, 0.05), seed=1, n_pairs=2)
    names = _write_frames(rec, tmp_path)
    cropped = tmp_path / "cropped.tif"
    tifffile.imwrite(cropped, rec[0].frames[1][1][:200])
    small = tmp_path / "small.tif"
    tifffile.imwrite(small, rec[0].frames[1][0][:200, :200])
    out = tmp_path / "out.nc"

    def run(calibration, cam1, cam2, *extra):
        capsys.readouterr()
        disparity = [] if "--disparity" in extra else ["--no-disparity"]
        extra = [e for e in extra if e != "--disparity"]
        code = main(["stereo", str(calibration), "--cam1", *cam1, "--cam2", *cam2, "-o",
                     str(out), *disparity, "--preset", "fast", "-q", *extra])
        err = capsys.readouterr().err
        return code, [line for line in err.splitlines() if line.strip()]

    cases = {
        "different world frames": ((other_frame, names[1][:2], names[2][:2]), "overlap"),
        "different world frames, overlapping": ((near_frame, names[1], names[2],
                                                 "--disparity"), "one world frame"),
        "region not seen": ((cal, names[1][:2], names[2][:2], "--region", "-40", "40", "-5",
                             "5"), "not seen by every camera"),
        "sequences of different lengths": ((cal, names[1], names[2][:2]), "2 pairs"),
        "frames of different sizes": ((cal, names[1][:2], [names[2][0], str(cropped)]),
                                      "one size"),
        "images not of the calibration's size": ((cal, names[1][:2], [str(small), str(small)]),
                                                 "calibration was made on"),
        "a time between frames that is not positive": ((cal, names[1][:2], names[2][:2],
                                                        "--dt", "0"), "--dt must be"),
    }
    for name, (args, words) in cases.items():
        code, lines = run(*args)
        assert code == 2, (name, code, lines)
        assert len(lines) == 1 and words in lines[0] and "Traceback" not in lines[0], (name, lines)
        assert not out.exists(), name
    # control: the same calls with good input write the result (the warping approach and
    # the velocities too)
    code, lines = run(cal, names[1][:2], names[2][:2], "--warping", "--dt", "0.002")
    assert code == 0 and out.exists(), lines
    import xarray as xr

    with xr.open_dataset(out, engine="h5netcdf") as ds:
        np.testing.assert_allclose(ds.W.values, ds.w.values * 0.5, rtol=1e-6)
    out.unlink()
    code, lines = run(cal, names[1], names[2], "--disparity")
    assert code == 0 and out.exists(), lines


def test_predictors_and_the_jacobian_cache(small_rig, small_setup, monkeypatch):
    """The second-pass predictors (``match``, ``warp``) measure what plain dewarping does
    (docs/stereo.md: no gain; ``none`` is the default); the mappings' derivatives at the
    vector positions are computed once per setup and grid, not per pair."""
    from pairs_cl.stereo import process as sp
    from pairs_cl.stereo.dewarp import shifted_map

    cmap = small_setup.maps[0]
    zero = np.zeros(small_setup.grid.shape)
    same = shifted_map(small_rig.cameras[0], small_setup.grid, cmap, zero, zero)
    np.testing.assert_allclose(same.u, cmap.u, atol=1e-9)
    moved = shifted_map(small_rig.cameras[0], small_setup.grid, cmap, zero + 0.1, zero)
    np.testing.assert_allclose(moved.u - cmap.u, 0.1 * cmap.jacobian[..., 0, 0], atol=2e-3)
    np.testing.assert_allclose(moved.v - cmap.v, 0.1 * cmap.jacobian[..., 1, 0], atol=2e-3)

    rec = make_recording(small_rig, Uniform3C(0.2, 0.1, 0.1), LaserSheet(1.0), seed=2)[0]
    calls = []
    real = sp.projection_jacobian
    monkeypatch.setattr(sp, "projection_jacobian",
                        lambda *a, **k: calls.append(1) or real(*a, **k))
    errors = {}
    for mode in ("none", "match", "warp"):
        proc = stereo.StereoProcessor(small_setup, "standard", predictor=mode)
        first = proc.process(rec.frames)
        n = len(calls)
        again = proc.process(rec.frames)
        assert len(calls) == n, "the Jacobians were computed again for the same grid"
        np.testing.assert_array_equal(first.w.values, again.w.values)
        inner = first.isel(x=slice(3, -3), y=slice(3, -3))
        errors[mode] = [float(np.sqrt(np.nanmean((inner[k].values - t) ** 2)))
                        for k, t in zip("uvw", (0.2, 0.1, 0.1), strict=True)]
    for mode in ("match", "warp"):
        for a, b in zip(errors[mode], errors["none"], strict=True):
            assert a < 1.2 * b + 2e-4, errors
    # control: with ``warp`` the second pass sees images from which the predictor took the
    # displacement out (so the offsets added back are what it measures)
    proc = stereo.StereoProcessor(small_setup, "standard", predictor="warp")
    seen = []
    engine_process = proc.engine.process

    def spy(*a, **k):
        ds = engine_process(*a, **k)
        seen.append(ds.copy(deep=True))
        return ds

    proc.engine.process = spy
    proc.process(rec.frames)
    assert len(seen) == 4
    first_u = [float(np.nanmedian(ds.u)) for ds in seen[:2]]      # ~2.4 and ~1.3 px
    second_u = [float(np.nanmedian(ds.u)) for ds in seen[2:]]
    assert min(abs(u) for u in first_u) > 1.0 and max(abs(u) for u in second_u) < 0.05, (
        first_u, second_u)
    with pytest.raises(InputError, match="predictor"):
        stereo.StereoProcessor(small_setup, "standard", predictor="bogus")


def test_smooth_surface_fit_follows_a_bowed_sheet(small_rig, small_setup):
    """A sheet 0.2 mm off the target plane and bowed by 0.0015 (X^2 + Y^2) mm (0.5 mm at the
    grid's corners): the plane cannot follow it (window scatter ~0.4 px, the sheet found
    0.47 mm off at worst); the quadratic surface beside the plane does (scatter ~0.1 px,
    within 0.07 mm), and the 3C result on it is no worse."""
    from pairs_cl.stereo.geometry import surface_z

    field = Vortex3C((0.0, 0.0), 5.0, 0.3, 0.2)
    sheet = LaserSheet(1.0, offset=0.2, bow=0.0015)
    recs = make_recording(small_rig, field, sheet, seed=3, n_pairs=4)
    frames = [[r.frames[c][0] for r in recs] for c in range(2)]
    pts = small_setup.grid.points()

    def sheet_error(corr):
        p = pts.copy()
        if corr.surface is not None:
            p[:, 2] = surface_z(corr.surface, p[:, 0], p[:, 1])
        world = corr.setup.frame.to_world(p)
        return float(np.max(np.abs(world[:, 2] - sheet.z(world[:, 0], world[:, 1]))))

    def errors(setup):
        e, ds = _errors(setup, recs[0])
        assert setup.surface is None or "coefficients" in ds.attrs["sheet_surface"]
        return e

    plane = stereo.correct_disparity(small_setup, frames)
    smooth = stereo.correct_disparity(small_setup, frames, surface=True)
    assert plane.surface is None and len(smooth.surface) == 6
    # measured: plane scatter 0.43 px, 0.48 mm off; surface 0.11 px, 0.07 mm, 0.42 mm bow
    assert plane.scatter > 0.3 and sheet_error(plane) > 0.35, plane.describe()
    assert smooth.residual < 0.1 and smooth.scatter < 0.2, smooth.describe()
    assert sheet_error(smooth) < 0.12 and 0.3 < smooth.surface_deviation() < 0.55
    assert "smooth surface" in smooth.describe()
    e_plane, e_smooth = errors(plane.setup), errors(smooth.setup)
    for a, b in zip(e_smooth, e_plane, strict=True):
        assert a < 1.1 * b + 2e-4, (e_smooth, e_plane)


class _SineW:
    """w = 0.1 sin(2 pi X / wavelength) mm, no in-plane motion."""

    def __init__(self, wavelength):
        self.wavelength = wavelength

    def __call__(self, x, y, z):
        x = np.asarray(x, float)
        return np.zeros_like(x), np.zeros_like(x), 0.1 * np.sin(2 * np.pi * x / self.wavelength)


def test_the_w_filter_lowers_the_out_of_plane_error_and_keeps_w_structures(small_rig,
                                                                            small_setup):
    """With a final-field filter (``accurate``) w goes through the Wiener filter again with
    its own noise floor (pairs_cl.stereo.wfilter): the vortex's w error falls (measured
    0.0040 -> 0.0030 mm; 15-27 % over three seeds), u and v are the cameras' own, and a w
    sinusoid of 4.8 mm (5.6 vectors) keeps its amplitude (0.0912 -> 0.0912 mm). Controls:
    ``standard`` (no filter) leaves w alone; a Gaussian smoothing of w over 1 vector
    lowers the vortex's error less (5 %) and halves the sinusoid (the amplitude check can
    fail)."""
    from scipy import ndimage

    from pairs_cl.stereo.wfilter import filter_w

    assert stereo.StereoProcessor(small_setup, "standard").w_filter is False
    on = stereo.StereoProcessor(small_setup, "accurate")
    assert on.w_filter is True
    off = stereo.StereoProcessor(small_setup, "accurate", w_filter=False, engine=on.engine)
    rec = make_recording(small_rig, Vortex3C((0.0, 0.0), 8.0, 0.3, 0.2), LaserSheet(1.0),
                         seed=1)[0]
    raw, filtered = off.process(rec.frames), on.process(rec.frames)
    assert raw.attrs["w_filter"] == "none" and filtered.attrs["w_filter"] == "wiener"
    np.testing.assert_array_equal(filtered.u.values, raw.u.values)
    np.testing.assert_array_equal(filtered.v.values, raw.v.values)
    ceiling = raw.attrs["w_noise_propagated_mm"]
    w, noise, change = filter_w(raw.w.values, raw.flags.values, ceiling)
    np.testing.assert_allclose(filtered.w.values, w, atol=1e-7)
    assert 0 < change < 3 * noise, (noise, change)

    def w_error(ds, w, field):
        inner = (slice(3, -3), slice(3, -3))
        xx, yy = np.meshgrid(ds.x.values, ds.y.values)
        pts = small_setup.frame.to_world(np.column_stack((xx.ravel(), yy.ravel(),
                                                          np.zeros(xx.size))))
        truth = field(pts[:, 0], pts[:, 1], pts[:, 2])[2].reshape(xx.shape)
        return float(np.sqrt(np.nanmean((w[inner] - truth[inner]) ** 2)))

    e_raw, e_on = w_error(raw, raw.w.values, rec.field), w_error(raw, w, rec.field)
    assert e_on < 0.85 * e_raw, (e_raw, e_on)
    smooth = 1.0   # vectors: plain smoothing gains less (measured 0.0038 mm) and blurs
    assert w_error(raw, ndimage.gaussian_filter(raw.w.values, smooth), rec.field) > e_on

    sine = _SineW(4.8)
    rec = make_recording(small_rig, sine, LaserSheet(1.0), seed=1)[0]
    raw = off.process(rec.frames)
    xx, yy = np.meshgrid(raw.x.values[3:-3], raw.y.values[3:-3])
    pts = small_setup.frame.to_world(np.column_stack((xx.ravel(), yy.ravel(), np.zeros(xx.size))))
    basis = np.sin(2 * np.pi * pts[:, 0] / sine.wavelength)

    def amplitude(w):
        return float(w[3:-3, 3:-3].ravel() @ basis / (basis @ basis))

    a_raw = amplitude(raw.w.values)
    a_on = amplitude(filter_w(raw.w.values, raw.flags.values,
                              raw.attrs["w_noise_propagated_mm"])[0])
    assert a_raw > 0.085 and abs(a_on - a_raw) < 0.02 * a_raw, (a_raw, a_on)
    # the control: the smoothing halves the sinusoid (measured 0.048 mm)
    assert amplitude(ndimage.gaussian_filter(raw.w.values, smooth)) < 0.95 * a_raw


def test_the_warping_approach_deforms_the_original_images_through_the_mapping(small_rig,
                                                                             small_setup):
    """``warping=True``: every pass after the first samples each camera's original frames
    through the mapping at the grid moved by -/+ half the engine's predictor; it measures
    the vortex as the dewarping does (measured, `standard`, 3 passes: u / v / w 0.0029 /
    0.0035 / 0.0069 mm against 0.0030 / 0.0037 / 0.0071). Control: a warp that gives the
    plain dewarped frames back (no deformation) makes the engine count the displacement
    twice (0.31 mm)."""
    rec = make_recording(small_rig, Vortex3C((0.0, 0.0), 8.0, 0.3, 0.2), LaserSheet(1.0),
                         seed=3)[0]
    plain = stereo.StereoProcessor(small_setup, "standard")
    warping = stereo.StereoProcessor(small_setup, "standard", runtime=plain.runtime,
                                     warping=True)
    calls = []
    make = warping._warp

    def spy(c, fa, fb):
        inner = make(c, fa, fb)

        def warp(u, v, kind):
            calls.append((c, float(np.abs(u).max())))
            return inner(u, v, kind)
        return warp

    warping._warp = spy
    e_plain = _errors_of(small_setup, plain.process(rec.frames), rec)
    e_warp = _errors_of(small_setup, warping.process(rec.frames), rec)
    passes = len(plain.engine.plan(small_setup.grid.shape).passes)
    assert sorted({c for c, _ in calls}) == [0, 1] and len(calls) == 2 * (passes - 1)
    assert all(m > 1.0 for _, m in calls)             # the predictor moved the samples
    for k in range(3):
        assert e_warp[k] < 1.2 * e_plain[k], (e_plain, e_warp)
    assert e_warp[0] < 0.0045 and e_warp[2] < 0.0095, e_warp
    # control: no deformation at all through the hook
    warping._warp = lambda c, fa, fb: (lambda u, v, kind: (small_setup.dewarp(c, fa),
                                                           small_setup.dewarp(c, fb)))
    e_none = _errors_of(small_setup, warping.process(rec.frames), rec)
    assert e_none[0] > 5 * e_plain[0], (e_plain, e_none)
    with pytest.raises(InputError, match="no stereo predictor"):
        stereo.StereoProcessor(small_setup, "standard", warping=True, predictor="warp")


def _errors_of(setup, ds, rec):
    inner = ds.isel(x=slice(3, -3), y=slice(3, -3))
    xx, yy = np.meshgrid(inner.x.values, inner.y.values)
    pts = setup.frame.to_world(np.column_stack((xx.ravel(), yy.ravel(), np.zeros(xx.size))))
    truth = np.column_stack(rec.field(pts[:, 0], pts[:, 1], pts[:, 2])) @ setup.frame.rotation
    return [float(np.sqrt(np.nanmean((inner[k].values.ravel() - truth[:, i]) ** 2)))
            for i, k in enumerate("uvw")]


def test_the_warpings_moved_maps_equal_the_exact_projection(small_rig, small_setup):
    """The warping's image positions of moved grid nodes (the camera's map, projected once
    with a margin, interpolated bilinearly) against the exact projection of the moved
    points (measured 3e-5 px), out to the grid's borders; the control: the unmoved map is
    pixels off."""
    from pairs_cl.stereo.dewarp import shifted_map
    from pairs_cl.stereo.warping import MovedMaps

    s = small_setup
    rows, cols = s.grid.shape
    xx = np.mgrid[0:rows, 0:cols][1]
    du = 1.5 + 2.0 * np.sin(xx / 20.0)
    dv = -0.7 * du
    for c in range(2):
        moved = MovedMaps(s.models[c], s.grid, s.maps[c], s.frame)(du, dv)
        exact = shifted_map(s.models[c], s.grid, s.maps[c], du * s.grid.spacing,
                            dv * s.grid.spacing, frame=s.frame)
        seen = ~exact.outside
        assert np.array_equal(moved.outside, exact.outside)
        assert np.abs(moved.u - exact.u)[seen].max() < 1e-3
        assert np.abs(moved.v - exact.v)[seen].max() < 1e-3
        assert np.abs(s.maps[c].u - exact.u)[seen].max() > 1.0          # the control


@pytest.mark.slow
def test_out_of_plane_within_the_geometric_limit_with_accurate(small_rig, small_setup):
    """The issue's acceptance for w, with ``accurate`` (its filter and the w filter):
    w RMS <= 1.2 (in-plane RMS) / tan(theta), pooled over 4 recordings (one recording
    scatters by ~0.1; docs/stereo.md has 8 per row at 512 px). Measured at 256 px: uniform
    1.01, vortex 0.93; the control, the same results without the w filter: 1.19 and 1.16
    (the excess the cameras' anti-correlated x errors make, docs/stereo.md)."""
    from pairs_cl.stereo.wfilter import filter_w

    proc = stereo.StereoProcessor(small_setup, "accurate", w_filter=False)
    tan = np.tan(np.radians(30.0))
    for field in (Uniform3C(0.15, -0.1, 0.1), Vortex3C((0.0, 0.0), 8.0, 0.3, 0.2)):
        sq = {"off": [], "on": []}
        for seed in (1, 2, 3, 4):
            rec = make_recording(small_rig, field, LaserSheet(1.0), seed=seed)[0]
            ds = proc.process(rec.frames)
            w = filter_w(ds.w.values, ds.flags.values, ds.attrs["w_noise_propagated_mm"])[0]
            for key, wk in (("off", ds.w.values), ("on", w)):
                e = _errors_of(small_setup, ds.assign(w=ds.w.copy(data=wk.astype(np.float32))),
                               rec)
                sq[key].append(np.square(e))
        ratio = {}
        for key, s in sq.items():
            m = np.mean(s, axis=0)                    # pooled (equal counts per recording)
            ratio[key] = np.sqrt(m[2]) * tan / np.sqrt((m[0] + m[1]) / 2)
        assert ratio["on"] <= 1.2, (field, ratio)
        assert ratio["off"] > 1.1 * ratio["on"], (field, ratio)


class _TurbulentW:
    """w: 40 plane waves of random directions and phases, wavelengths 2.5-8 mm (the 2C
    windows' and the filter's noise band's scales), RMS ``rms`` mm; no in-plane motion."""

    def __init__(self, rms, seed=0):
        r = np.random.default_rng(seed)
        lam, ang, self.phase = (r.uniform(2.5, 8.0, 40), r.uniform(0, 2 * np.pi, 40),
                                r.uniform(0, 2 * np.pi, 40))
        self.k = np.stack([np.cos(ang), np.sin(ang)], 1) * (2 * np.pi / lam)[:, None]
        self.amp = rms * np.sqrt(2 / 40)

    def __call__(self, x, y, z):
        x, y = np.asarray(x, float), np.asarray(y, float)
        arg = np.outer(self.k[:, 0], x.ravel()) + np.outer(self.k[:, 1], y.ravel())
        w = self.amp * np.cos(arg + self.phase[:, None]).sum(0).reshape(x.shape)
        return np.zeros_like(x), np.zeros_like(x), w


def test_the_w_filter_leaves_turbulent_w_alone(small_rig, small_setup):
    """A w of real structures at the noise band's scales (turbulence): the floor w's own
    spectrum gives takes them for noise; bounded by the cameras' floors propagated
    through the reconstruction (``w_noise_propagated_mm``) the filter leaves them
    (measured: w error 0.0064 -> 0.0067 mm with the bound, 0.0096 without it; at 512 px
    +1 % and +20 %). The propagated
    floor equals a Monte Carlo of the cameras' white noise through ``reconstruct``."""
    from pairs_cl.stereo.process import assemble
    from pairs_cl.stereo.reconstruction import reconstruct
    from pairs_cl.stereo.wfilter import filter_w, propagated_floor

    field = _TurbulentW(0.02)
    rec = make_recording(small_rig, field, LaserSheet(1.0), seed=2)[0]
    proc = stereo.StereoProcessor(small_setup, "accurate", w_filter=False)
    ds = proc.process(rec.frames)
    ceiling = ds.attrs["w_noise_propagated_mm"]
    xx, yy = np.meshgrid(ds.x.values, ds.y.values)
    truth = field(xx, yy, 0 * xx)[2]

    def err(w):
        return float(np.sqrt(np.nanmean((w - truth)[3:-3, 3:-3] ** 2)))

    e_raw = err(ds.w.values)
    w_bounded, floor, _ = filter_w(ds.w.values, ds.flags.values, ceiling)
    w_own, own, _ = filter_w(ds.w.values, ds.flags.values)
    assert own > 2 * ceiling and floor == pytest.approx(ceiling), (own, ceiling, floor)
    assert err(w_bounded) < 1.06 * e_raw, (e_raw, err(w_bounded))
    assert err(w_own) > 1.2 * e_raw, (e_raw, err(w_own))                  # the control
    # the propagation, against white noise of the cameras' floors through reconstruct
    res = [proc.engine.process(proc._dewarp(c, fa), proc._dewarp(c, fb))
           for c, (fa, fb) in enumerate(rec.frames)]
    cache: dict = {}
    assemble(small_setup, res, jacobians=cache)
    jac, inplane = next(iter(cache.values()))
    floors = [r.attrs["denoise_noise_px"] for r in res]
    assert propagated_floor(jac, inplane, floors, small_setup.grid.spacing) == pytest.approx(
        ceiling)
    rng = np.random.default_rng(0)
    s = small_setup.grid.spacing
    noise = [tuple(rng.normal(0, f / np.sqrt(2) * s, (64,) + ds.w.shape) for _ in range(2))
             for f in floors]
    wn = reconstruct(noise, [np.broadcast_to(j, (64,) + j.shape) for j in jac],
                     [np.broadcast_to(j, (64,) + j.shape) for j in inplane])[2]
    assert float(np.sqrt(np.mean(wn ** 2))) == pytest.approx(ceiling, rel=0.03)


def test_the_warping_approach_refuses_per_frame_pre_processing(small_setup):
    # its passes after the first sample the cameras' original frames, which the per-frame
    # steps never saw: a high-pass would hold for the first pass only
    cfg = pairs_cl.preset("standard")
    cfg = cfg.replace(preprocess=cfg.preprocess.replace(highpass=4))
    with pytest.raises(InputError, match="original frames.*first pass only"):
        stereo.StereoProcessor(small_setup, cfg, warping=True)
    stereo.StereoProcessor(small_setup, cfg)  # control: with dewarping it is taken


def test_the_warping_approach_takes_the_stationary_light_from_the_original_frames(
        small_rig, small_setup):
    # the warp samples the cameras' original frames at every pass after the first: the
    # stationary light (a band across each camera's frames) must be gone from those too,
    # not only from the dewarped frames of the first pass
    rec = make_recording(small_rig, Vortex3C((0.0, 0.0), 8.0, 0.3, 0.2), LaserSheet(1.0),
                         seed=3)[0]
    h, w = small_rig.image_shape
    yy = np.arange(h, dtype=np.float64)[:, None]
    top = max(float(np.max(f)) for pair in rec.frames for f in pair)
    band = np.rint(0.6 * top * np.exp(-2.0 * ((yy - 0.6 * h) / 4.0) ** 2)
                   * np.ones((1, w))).astype(np.float32)
    frames = [tuple(np.asarray(f, np.float32) + band for f in pair) for pair in rec.frames]
    cfg = pairs_cl.preset("standard")
    cfg = cfg.replace(preprocess=cfg.preprocess.replace(stationary="auto"))
    proc = stereo.StereoProcessor(small_setup, cfg, warping=True)
    seen = []
    make = proc._warp

    def spy(c, fa, fb):
        seen.append((fa, fb))
        return make(c, fa, fb)

    proc._warp = spy
    proc.process(frames)
    rows = np.abs(yy[:, 0] - 0.6 * h) < 3
    for (fa, fb), (ra, rb) in zip(seen, frames, strict=True):
        # the band's rows lost most of its light (0.6 of the frames' top) in both frames
        assert np.mean((ra - fa)[rows]) > 0.3 * top and np.mean((rb - fb)[rows]) > 0.3 * top
    # control: with the light kept ('none') the warp gets the frames as recorded
    cfg = cfg.replace(preprocess=cfg.preprocess.replace(stationary="none"))
    proc = stereo.StereoProcessor(small_setup, cfg, runtime=proc.runtime, warping=True)
    seen.clear()
    make = proc._warp
    proc._warp = spy
    proc.process(frames)
    assert all(np.array_equal(fa, ra) for (fa, _), (ra, _) in zip(seen, frames, strict=True))
