"""Image pre-processing: known answers for backgrounds, geometry, capping, high-pass, masks."""

import json
import logging

import numpy as np
import pytest
import tifffile

from pairs_cl import ConfigError, InputError, preprocess
from pairs_cl.preprocess import (
    PreprocessConfig,
    apply,
    apply_pair,
    background,
    background_pair,
    combine_masks,
    frame_mask,
    load_mask,
    output_shape,
    polygon_mask,
    window_mask_fraction,
)
from pairs_cl.synthetic import ParticleImageSpec, make_pair
from pairs_cl.windows import make_grid

SHAPE = (64, 80)
# noise-free, sparse particles: where a pixel is particle-free in at least one frame its
# historical minimum is exactly the background (16 frames leave ~1e-10 of pixels covered)
SPARSE = ParticleImageSpec(density=0.01, noise=0.0, background=0.0, bit_depth=16)


def _particles(n, *, seed0=0, spec=SPARSE):
    """n particle-only uint16 frames (frame A of pairs with different seeds)."""
    return [make_pair(SHAPE, spec=spec, seed=seed0 + i).frame_a for i in range(n)]


def _pattern():
    """A steady uint16 background: an offset, a gradient and a bright reflection."""
    y, x = np.mgrid[: SHAPE[0], : SHAPE[1]]
    bg = 1000 + 20 * x + 5 * y
    bg[20:30, 40:60] += 8000
    return bg.astype(np.int64)


def _add(frame, bg):
    return np.clip(frame.astype(np.int64) + bg, 0, 65535).astype(np.uint16)


def test_public_surface_is_pinned():
    assert sorted(preprocess.__all__) == sorted([
        "ROTATIONS", "FLIPS", "BACKGROUND_KINDS", "PreprocessConfig", "apply", "apply_pair",
        "geometry", "output_shape", "BackgroundReport", "background", "background_pair",
        "polygon_mask",
        "load_mask", "combine_masks", "frame_mask", "window_mask_fraction",
    ])


# ---------------------------------------------------------------------- backgrounds


def test_minimum_background_recovers_the_added_background_and_the_particles():
    parts = _particles(16)
    bg = _pattern()
    frames = (_add(p, bg) for p in parts)  # a generator: read once, never as a stack
    image, report = background(frames, "min")
    assert image.dtype == np.float32 and image.shape == SHAPE
    assert report.n_frames == 16 and report.n_used == 16 and report.rejected == ()
    # integer frames, no noise: exact wherever one frame is particle-free (all but ~1e-10)
    assert np.array_equal(image, bg.astype(np.float32))
    back = apply(_add(parts[3], bg), PreprocessConfig(), background=image)
    # exact: integers below 2**24 are exact in float32
    np.testing.assert_array_equal(back, parts[3].astype(np.float32))


def test_dark_and_empty_frames_are_rejected_and_reported():
    parts = _particles(14)
    bg = _pattern()
    frames = [_add(p, bg) for p in parts]
    frames.insert(3, (bg // 10).astype(np.uint16))           # laser misfire: dark
    frames.insert(7, np.full(SHAPE, 20000, np.uint16))       # bright but constant: empty
    frames.insert(12, np.zeros(SHAPE, np.uint16))            # after the warm-up: dark
    image, report = background(iter(frames), "min")
    assert report.rejected == (3, 7, 12)
    assert report.reasons[0].startswith("dark") and report.reasons[2].startswith("dark")
    assert report.reasons[1].startswith("nearly constant")
    assert report.n_frames == 17 and report.n_used == 14 and report.unsettled == ()
    assert np.array_equal(image, bg.astype(np.float32))  # exact, as above
    json.dumps(report.to_dict())
    # without the rejection the dark frames become the background
    image_all, report_all = background(frames, "min", reject_dark=False)
    assert report_all.rejected == () and image_all.max() == 0


def test_a_verdict_the_running_median_got_wrong_is_reported():
    rng = np.random.default_rng(0)
    means = [100, 100] + [40] * 6  # the light drops for good after two frames
    frames = [m + rng.random(SHAPE) for m in means]
    with pytest.warns(UserWarning, match=r"frames \[2\] would be judged differently"):
        _, report = background(frames, warmup=2)
    # frame 2 met a running median of 100 and was left out; against the final 40 it is fine
    assert report.rejected == (2,) and report.unsettled == (2,)


def test_mean_background_of_image_files(tmp_path):
    rng = np.random.default_rng(5)
    stack = rng.integers(100, 4000, size=(6, *SHAPE)).astype(np.uint16)
    paths = []
    for i, f in enumerate(stack):
        p = tmp_path / f"a{i:02d}.tif"
        tifffile.imwrite(p, f)
        paths.append(p)
    image, report = background([str(p) for p in paths], "mean")
    assert report.kind == "mean" and report.n_used == 6
    # sums of uint16 values in float64 are exact; the one float32 rounding is < 1e-3 counts
    np.testing.assert_allclose(image, stack.astype(np.float64).mean(axis=0), atol=1e-3)


def test_background_pair_does_a_and_b_separately():
    a = [np.full(SHAPE, 10.0) + i for i in range(4)]
    b = [np.full(SHAPE, 500.0) - i for i in range(4)]
    for f in a + b:
        f[0, 0] += 50  # not constant, so that no frame is "empty"
    (bg_a, bg_b), (rep_a, rep_b) = background_pair(a, b, "min")
    assert bg_a[5, 5] == 10.0 and bg_b[5, 5] == 497.0  # exact: small integers
    assert rep_a.n_used == rep_b.n_used == 4


def test_background_logs_progress(caplog):
    frames = [np.arange(16.0).reshape(4, 4) + i for i in range(3)]
    with caplog.at_level(logging.INFO, logger="pairs_cl.preprocess"):
        background(frames, label="frames A")
    assert "frames A (min): 3 frames read, 3 used, 0 left out" in caplog.text


def test_background_errors_say_what_and_where():
    with pytest.raises(InputError, match="no frames"):
        background([])
    with pytest.raises(InputError, match=r"frame 1 is 4x5 px but the first frame is 4x4 px"):
        background([np.ones((4, 4)), np.ones((4, 5))])
    with pytest.raises(InputError, match="not a single 2-D image"):
        background(np.ones((4, 4)))
    with pytest.raises(ConfigError, match=r"background\.kind must be one of 'min', 'mean'"):
        background([np.ones((4, 4))], "median")
    bright_flat = np.full((4, 4), 10.0)
    dim_busy = np.ones((4, 4))
    dim_busy[0] = 11.0
    with pytest.raises(InputError, match="all 2 frames were left out"):
        # medians: mean 6.75, std 2.17: one frame is nearly constant, the other dark
        background([bright_flat, dim_busy], dark_fraction=0.9, flat_fraction=0.5)


def test_background_subtraction_clips_at_zero_and_checks_the_shape():
    out = apply(np.array([[5, 1]], np.uint8), background=np.array([[2, 3]]))
    np.testing.assert_array_equal(out, [[3, 0]])
    with pytest.raises(InputError, match="background of frame A is 4x4 px but the frame is"):
        apply_pair(np.ones((8, 8)), np.ones((8, 8)), backgrounds=(np.ones((4, 4)), None))


# ---------------------------------------------------------------------- geometry


@pytest.mark.parametrize("rotate", [0, 90, 180, 270])
@pytest.mark.parametrize("flip", ["none", "horizontal", "vertical"])
def test_rotate_and_flip_match_numpy(rotate, flip):
    img = np.random.default_rng(1).random((6, 9)).astype(np.float32)
    expected = np.rot90(img, rotate // 90)
    expected = {"none": expected, "horizontal": np.fliplr(expected),
                "vertical": np.flipud(expected)}[flip]
    out = apply(img, PreprocessConfig(rotate=rotate, flip=flip))
    assert out.flags.c_contiguous and out.dtype == np.float32
    np.testing.assert_array_equal(out, expected)
    assert output_shape(img.shape, PreprocessConfig(rotate=rotate)) == expected.shape


def test_rotation_is_counter_clockwise_as_displayed():
    # the top-right pixel moves to the top-left
    out = apply(np.array([[1, 2], [3, 4]]), PreprocessConfig(rotate=90))
    np.testing.assert_array_equal(out, [[2, 4], [1, 3]])


def test_roi_cuts_after_the_rotation_and_refuses_what_does_not_fit():
    img = np.arange(12 * 10, dtype=np.float32).reshape(12, 10)
    np.testing.assert_array_equal(apply(img, PreprocessConfig(roi=(2, 3, 4, 5))),
                                  img[2:6, 3:8])
    np.testing.assert_array_equal(apply(img, PreprocessConfig(roi=(1, 0, 2, 12), rotate=90)),
                                  np.rot90(img)[1:3, :])
    with pytest.raises(InputError,
                       match=r"ROI \(y0=900, x0=0, 200x100\) extends beyond the image "
                             r"1024x1024 px \(frame\); PreprocessConfig.roi needs "
                             r"y0 \+ height <= 1024"):
        apply(np.zeros((1024, 1024), np.uint8), PreprocessConfig(roi=(900, 0, 200, 100)))
    with pytest.raises(InputError, match=r"beyond the image 10x12 px \(after rotate/flip\)"):
        output_shape(img.shape, PreprocessConfig(roi=(0, 0, 12, 10), rotate=270))


# ---------------------------------------------------------------------- intensity


def test_capping_clips_bright_pixels_to_the_level_and_leaves_faint_ones():
    spec = ParticleImageSpec(density=0.03, peak_intensity=0.8, diameter_spread=1.0, noise=0.01)
    img = make_pair(SHAPE, spec=spec, seed=3).frame_a.astype(np.float32)
    level = img.mean(dtype=np.float64) + 1.5 * img.std(dtype=np.float64)
    out = apply(img, PreprocessConfig(cap=1.5))
    # the level is rounded once to float32: relative 6e-8
    assert out.max() <= level * (1 + 1e-7)
    assert np.count_nonzero(img > level) > 50  # the test does cap something
    faint = img <= np.float32(level)
    np.testing.assert_array_equal(out[faint], img[faint])  # untouched, bit for bit
    np.testing.assert_allclose(out[~faint], level, rtol=1e-7)  # float32 rounding of the level


def test_highpass_removes_a_smooth_gradient():
    spec = ParticleImageSpec(density=0.05, noise=0.0, background=0.0, bit_depth=0)
    parts = make_pair(SHAPE, spec=spec, seed=4).frame_a.astype(np.float64)
    y, x = np.mgrid[: SHAPE[0], : SHAPE[1]]
    ramp = 0.3 + 0.01 * x + 0.004 * y  # a plane, up to ~1.3x the particle peak
    cfg = PreprocessConfig(highpass=4.0)
    out = apply(parts + ramp, cfg)
    ref = apply(parts, cfg)
    # a plane is its own Gaussian average (odd reflection at the borders keeps it one), so
    # the ramp goes entirely, up to float32 rounding of values ~1 (1e-6 relative)
    np.testing.assert_allclose(out, ref, atol=1e-5)
    assert (parts + ramp).mean() > 10 * parts.mean()
    # the mean drops to near the particle-only mean: the high-pass keeps the particle peaks
    # and loses only their local average (well under half here)
    assert 0.5 * parts.mean() < out.mean() < 1.05 * parts.mean()
    assert out.min() >= 0.0


def test_steps_run_in_the_documented_order():
    # background, then rotation, then ROI, then cap: the cap level comes from the ROI only
    img = np.zeros((4, 6), np.float32)
    img[0, 5] = 100.0  # top right -> top left after rotate=90
    img[3, 0] = 7.0  # bottom left -> bottom right after rotate=90
    cfg = PreprocessConfig(rotate=90, roi=(0, 0, 3, 4))
    out = apply(img + 1.0, cfg, background=np.ones((4, 6)))
    assert out.shape == (3, 4) and out[0, 0] == 100.0 and out.sum() == 100.0
    capped = apply(img, cfg.replace(cap=1.0))
    roi = np.rot90(img)[0:3, 0:4]
    assert capped[0, 0] == pytest.approx(roi.mean() + roi.std(), rel=1e-6)  # float32


# ---------------------------------------------------------------------- masks


def test_polygon_masks_have_the_expected_pixel_counts():
    # pixel edges at half-integers: the square covers columns and rows 2..5 exactly
    square = [(1.5, 1.5), (5.5, 1.5), (5.5, 5.5), (1.5, 5.5)]
    m = polygon_mask((10, 12), [square])
    assert m.sum() == 16 and m[2:6, 2:6].all()
    # integer corners: half-open like a slice, so still 16 pixels (rows/cols 2..5)
    m = polygon_mask((10, 12), [[(2, 2), (6, 2), (6, 6), (2, 6)]])
    assert m.sum() == 16 and m[2:6, 2:6].all()
    # x >= 1, y >= 1 and x + y < 11 (centres on the hypotenuse are on its right-hand side)
    m = polygon_mask((12, 12), [[(0.5, 0.5), (10.5, 0.5), (0.5, 10.5)]])
    assert m.sum() == 45
    yy, xx = np.mgrid[:12, :12]
    np.testing.assert_array_equal(m, (xx >= 1) & (yy >= 1) & (xx + yy < 11))


def test_polygon_mask_even_odd_rule_and_union():
    # a square with a square hole, drawn as one polygon through a doubled bridge edge
    ring = [(0, 0), (10, 0), (10, 10), (0, 10), (0, 0), (3, 3), (3, 7), (7, 7), (7, 3), (3, 3)]
    m = polygon_mask((12, 12), [ring])
    assert m.sum() == 100 - 16 and not m[3:7, 3:7].any()
    # two squares sharing an edge: the shared column is masked once, 4x8 in all
    left, right = [(0, 0), (4, 0), (4, 4), (0, 4)], [(4, 0), (8, 0), (8, 4), (4, 4)]
    assert polygon_mask((6, 10), [left, right]).sum() == 32
    # parts outside the image are simply cut off
    assert polygon_mask((4, 4), [[(-5, -5), (2, -5), (2, 9), (-5, 9)]]).sum() == 8


def test_polygon_mask_agrees_with_matplotlib():
    path_mod = pytest.importorskip("matplotlib.path")
    rng = np.random.default_rng(7)
    t = np.sort(rng.uniform(0, 2 * np.pi, 11))
    r = rng.uniform(5, 18, 11)
    verts = np.c_[20.3 + r * np.cos(t), 19.7 + r * np.sin(t)]  # a concave star
    m = polygon_mask((40, 44), [verts.tolist()])
    yy, xx = np.mgrid[:40, :44]
    ref = path_mod.Path(verts).contains_points(np.c_[xx.ravel(), yy.ravel()]).reshape(40, 44)
    assert m.sum() > 100
    # random real vertices: no pixel centre lies on an edge, so both rules must agree
    np.testing.assert_array_equal(m, ref)


def test_window_mask_fraction_equals_brute_force():
    rng = np.random.default_rng(2)
    mask = rng.random((40, 52)) < 0.3
    grid = make_grid(mask.shape, (8, 16), (4, 6))
    frac = window_mask_fraction(mask, grid)
    assert frac.shape == (grid.ny, grid.nx) and frac.dtype == np.float32
    oy, ox = grid.origins()
    brute = np.array([mask[y:y + 8, x:x + 16].mean() for y, x in zip(oy, ox, strict=True)])
    # both are exact counts / 128 rounded once to float32
    np.testing.assert_array_equal(frac, brute.reshape(grid.ny, grid.nx).astype(np.float32))
    with pytest.raises(InputError, match="does not match the grid's image 40x52 px"):
        window_mask_fraction(mask[:, :50], grid)


def test_mask_file_and_polygons_follow_the_frame_geometry(tmp_path):
    raw = np.zeros((10, 14), np.uint8)
    raw[4, 5] = 255  # lands at (4, 2) of the output
    tifffile.imwrite(tmp_path / "mask.tif", raw)
    file_mask = load_mask(tmp_path / "mask.tif", shape=(10, 14))
    assert file_mask.dtype == bool and file_mask.sum() == 1
    cfg = PreprocessConfig(rotate=90, flip="vertical", roi=(1, 2, 12, 6),
                           mask_polygons=[[(0.5, 4.5), (4.5, 4.5), (4.5, 6.5), (0.5, 6.5)]])
    m = frame_mask((10, 14), cfg, mask=file_mask)
    # the same pixels marked on an image and pre-processed land where the mask says
    marked = file_mask | polygon_mask((10, 14), cfg.mask_polygons)
    expected = apply(marked.astype(np.uint8), cfg) > 0
    assert m.shape == output_shape((10, 14), cfg) == (12, 6)
    np.testing.assert_array_equal(m, expected)
    assert m.sum() == 1 + 8 and m[4, 2]
    assert frame_mask((10, 14), PreprocessConfig()) is None
    with pytest.raises(InputError, match=r"mask image .* is 10x14 px but the frames are 8x8"):
        load_mask(tmp_path / "mask.tif", shape=(8, 8))


def test_combine_masks():
    a = np.zeros((3, 3), bool)
    a[0, 0] = True
    b = np.eye(3, dtype=np.uint8)
    np.testing.assert_array_equal(combine_masks(a, None, b), np.eye(3, dtype=bool))
    assert combine_masks(None) is None
    assert not combine_masks(shape=(2, 2)).any()
    with pytest.raises(InputError, match=r"mask 1 is 2x3 px but the masks before it are 3x3"):
        combine_masks(a, np.zeros((2, 3)))


# ---------------------------------------------------------------------- configuration


def test_config_round_trips_through_json():
    cfg = PreprocessConfig(roi=[1, 2, 30, 40], rotate=270, flip="Horizontal", cap=2,
                           highpass=5, mask_polygons=[[[0, 0], [4, 0], [4, 4.5]]])
    assert cfg.flip == "horizontal" and cfg.roi == (1, 2, 30, 40) and cfg.cap == 2.0
    again = PreprocessConfig.from_dict(json.loads(json.dumps(cfg.to_dict())))
    assert again == cfg and hash(again) == hash(cfg)
    assert PreprocessConfig().is_identity and not cfg.is_identity


@pytest.mark.parametrize("changes, pattern", [
    ({"rotate": 45}, r"PreprocessConfig\.rotate must be one of 0, 90, 180, 270.*got 45"),
    ({"rotate": -90}, r"PreprocessConfig\.rotate .*use 270 for a clockwise"),
    ({"flip": "diagonal"}, r"PreprocessConfig\.flip must be one of 'none', 'horizontal'"),
    ({"cap": -1}, r"PreprocessConfig\.cap must be > 0.0; got -1"),
    ({"cap": float("nan")}, r"PreprocessConfig\.cap must be a finite number"),
    ({"highpass": 0}, r"PreprocessConfig\.highpass must be > 0.0; got 0"),
    ({"roi": (0, 0, 10)}, r"PreprocessConfig\.roi must be None or \(y0, x0, height, width\)"),
    ({"roi": (0, -1, 10, 10)}, r"PreprocessConfig\.roi must be \(y0, x0, height, width\)"),
    ({"roi": (0, 0, 0, 10)}, r"PreprocessConfig\.roi .*height and width >= 1"),
    ({"mask_polygons": [[(0, 0), (1, 1)]]},
     r"PreprocessConfig\.mask_polygons\[0\] must have at least 3 vertices"),
    ({"mask_polygons": [[(0, 0), (1, 1), (2,)]]},
     r"PreprocessConfig\.mask_polygons\[0\]\[2\] must be a vertex \(x, y\)"),
    ({"mask_polygons": "square"}, r"PreprocessConfig\.mask_polygons must be a list"),
])
def test_config_errors_name_the_field(changes, pattern):
    with pytest.raises(ConfigError, match=pattern):
        PreprocessConfig(**changes)


def test_from_dict_refuses_unknown_fields():
    with pytest.raises(ConfigError, match=r"PreprocessConfig has no field\(s\) rotation"):
        PreprocessConfig.from_dict({"rotation": 90})
