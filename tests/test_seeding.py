"""The particle-image count and the sparse-seeding smoothing (pairs_cl.seeding)."""

import numpy as np
import pytest

from pairs_cl import seeding, synthetic
from pairs_cl.errors import InputError
from pairs_cl.windows import make_grid


def _frame(shape, xs, ys, *, noise=0.0, seed=0, diameter=2.5):
    img = synthetic.render_particles(shape, xs, ys, 0.6, diameter) + 0.02
    if noise:
        img = img + noise * np.random.default_rng(seed).standard_normal(shape)
    return img.astype(np.float32)


def test_isolated_particles_are_counted_one_by_one():
    # 40 particles on a lattice 12 px apart (no two images touch), with camera noise:
    # each image is one peak within 1 px of it; the noise adds a few (~1e-3 per px where
    # it sets the threshold: measured 1 here)
    ys, xs = np.mgrid[10:130:12, 10:58:12].reshape(2, -1).astype(float)
    xs, ys = xs + 0.3, ys - 0.2
    peaks = seeding.particle_peaks(_frame((140, 70), xs, ys, noise=0.005, seed=0))
    py, px = np.nonzero(peaks)
    assert xs.size <= peaks.sum() <= xs.size + 5
    assert np.all(np.min(np.hypot(px[:, None] - xs, py[:, None] - ys), axis=0) < 1.0)
    clean = seeding.particle_peaks(_frame((140, 70), xs, ys))  # no noise: the floor
    assert clean.sum() == xs.size


def test_noise_alone_has_no_particle_images():
    # Gaussian noise on a background, nothing else: ~1.4e-3 false peaks per px at the
    # 3-sigma threshold (measured 92 in 256x256 px); the control: the same frame with 50
    # particles finds (nearly) every one of them within 1.5 px (measured 50 of 50; the
    # noise-only peaks land near 1 of them)
    rng = np.random.default_rng(1)
    flat = (0.02 + 0.005 * rng.standard_normal((256, 256))).astype(np.float32)
    assert seeding.particle_peaks(flat).sum() <= 110
    xs, ys = rng.uniform(5, 250, 50), rng.uniform(5, 250, 50)

    def found(peaks):
        py, px = np.nonzero(peaks)
        d = np.hypot(px[None, :] - xs[:, None], py[None, :] - ys[:, None])
        return int((d.min(axis=1) < 1.5).sum()) if d.size else 0

    assert found(seeding.particle_peaks(flat + _frame((256, 256), xs, ys) - 0.02)) >= 45
    assert found(seeding.particle_peaks(flat)) <= 5


@pytest.mark.parametrize("name,low,high", [("density-0.005", 0.85, 1.1),
                                           ("density-0.01", 0.8, 1.05)])
def test_sparse_seeding_is_counted(name, low, high):
    # measured 0.95 (0.005) and 0.89 (0.01) of the true density at 512 px, seed 1: the
    # misses are images that overlap
    pair = synthetic.condition_pair(name, (512, 512), seed=1)
    m = seeding.seeding_map(pair.frame_a)
    assert low * pair.spec.density <= m.mean <= high * pair.spec.density, m.mean


def test_dense_seeding_gets_no_smoothing():
    # 0.05 particles/px (the clean condition) and over: the count saturates near 0.03
    # where images merge (0.021 at SNR 5), over one per 8x8 px vector cell, so no
    # smoothing; at 0.005 particles/px it is ~7 px nearly everywhere
    grid = make_grid((512, 512), (32, 32), (8, 8))
    for name in ("clean", "density-0.15", "snr-5", "diameter-1.2"):
        dense = synthetic.condition_pair(name, (512, 512), seed=1)
        sig = seeding.seeding_map(dense.frame_a).sigma(grid, 0.6, cap=16.0)
        assert not sig.any(), (name, np.mean(sig > 0), sig.max())
    sparse = synthetic.condition_pair("density-0.005", (512, 512), seed=1)
    sig = seeding.seeding_map(sparse.frame_a).sigma(grid, 0.6, cap=16.0)
    assert 5.0 < np.median(sig) < 9.0 and np.mean(sig > 0) > 0.95, np.median(sig)


def test_smoothing_sigma_rule():
    step = (8, 8)
    # one particle image per vector cell: the threshold
    assert seeding.smoothing_sigma(1.0 / 64, step, 0.5, cap=16.0) == 0.0
    assert seeding.smoothing_sigma(0.1, step, 0.5, cap=16.0) == 0.0
    # 0.005 per px: spacing^2 = 200 px^2 -> 0.5 * sqrt(200 - 64)
    assert seeding.smoothing_sigma(0.005, step, 0.5, cap=16.0) == pytest.approx(
        0.5 * np.sqrt(136.0))
    # no particle image counted, or very few: the cap
    assert seeding.smoothing_sigma(0.0, step, 0.5, cap=16.0) == 16.0
    assert seeding.smoothing_sigma(1e-6, step, 0.5, cap=16.0) == 16.0


def test_smooth_field_keeps_constant_and_linear_fields():
    y, x = np.mgrid[0:20, 0:24].astype(float)
    u, v = np.full(x.shape, 1.5), 0.1 * x - 0.05 * y
    su, sv = seeding.smooth_field(u, v, 8.0, (8, 8))
    assert np.allclose(su, 1.5)  # renormalised at the border too
    inner = (slice(4, -4), slice(4, -4))  # 3 sigma of 1 step from the border
    assert np.allclose(sv[inner], v[inner], atol=1e-9)
    # sigma 0 leaves every vector as it is; a per-vector sigma blends the levels
    assert np.array_equal(seeding.smooth_field(u, v, 0.0, (8, 8))[1], v)
    bump = np.zeros(x.shape)
    bump[10, 12] = 1.0
    sig = np.where(x < 12, 0.0, 8.0)
    out = seeding.smooth_field(bump, bump, sig, (8, 8))[0]
    assert out[10, 11] == 0.0 and 0 < out[10, 12] < 0.5 and out[10, 13] > 0


def test_untrusted_vectors_give_nothing():
    u = np.zeros((15, 15))
    u[7, 7] = 5.0
    w = np.ones(u.shape)
    w[7, 7] = 0.0
    su, _ = seeding.smooth_field(u, u, 8.0, (8, 8), weight=w)
    assert np.allclose(np.delete(su.ravel(), 7 * 15 + 7), 0.0)
    # the vector itself keeps the share of itself it had: 5 g0 / (g0 + neighbours' weight)
    plain, _ = seeding.smooth_field(u, u, 8.0, (8, 8))
    assert su[7, 7] == pytest.approx(plain[7, 7]) and 0 < su[7, 7] < 5.0


def test_regularise_does_not_spread_a_cluster_of_wrong_vectors():
    # two neighbouring vectors 8 px off that the median test let through (they agree with
    # each other): the robust smoothing keeps them out of their neighbours' values (each
    # keeps its own share of itself: the next pass measures them again); the control, the
    # plain smoothing, spreads ~1 px over their neighbours
    y, x = np.mgrid[0:20, 0:20].astype(float)
    u, v = 0.02 * x, 0.01 * y
    bad_u = u.copy()
    bad_u[9, 9:11] += 8.0
    cluster = np.zeros(u.shape, bool)
    cluster[9, 9:11] = True
    inner = np.zeros(u.shape, bool)
    inner[3:-3, 3:-3] = True  # a linear field is bent at the border by the renormalisation
    su, sv = seeding.regularise(bad_u, v, 8.0, (8, 8))
    # (left out, the field's 0.02 px per vector is averaged lopsidedly: ~0.01 px)
    assert np.max(np.abs(su - u)[inner & ~cluster]) < 0.02, np.abs(su - u)[8:11, 8:12]
    assert np.all((su - u)[cluster] < 8.0 * 0.5)
    assert np.max(np.abs(sv - v)[inner]) < 0.01
    plain, _ = seeding.smooth_field(bad_u, v, 8.0, (8, 8))
    assert np.max(np.abs(plain - u)[inner & ~cluster]) > 1.0


def test_a_mask_does_not_thin_the_seeding_beside_it():
    # 0.01 particles/px over the top half, a solid (no particles) below: beside the solid
    # the counted density is halved without the mask (its cells average in the empty
    # ones) and the fluid's with it; the masked cells have no density of their own (inf:
    # no smoothing)
    rng = np.random.default_rng(4)
    n = int(0.01 * 256 * 512)
    xs, ys = rng.uniform(2, 509, n), rng.uniform(2, 253, n)
    frame = _frame((512, 512), xs, ys, noise=0.005, seed=4)
    masked = np.zeros(frame.shape, bool)
    masked[256:] = True
    near = slice(14, 16)  # the two rows of cells just above the solid (rows 224-255)
    plain = seeding.seeding_map(frame).density[near, 3:-3].mean()
    with_mask = seeding.seeding_map(frame, masked=masked)
    assert 0.4 * 0.01 < plain < 0.8 * 0.01, plain
    assert 0.85 * 0.01 < with_mask.density[near, 3:-3].mean() < 1.1 * 0.01
    assert np.isinf(with_mask.density[20:]).all()
    grid = make_grid((512, 512), (32, 32), (8, 8))
    assert not with_mask.sigma(grid, 0.6, cap=16.0)[grid.y > 300].any()


def test_a_bright_spot_or_a_masked_wall_does_not_set_the_height():
    # dim particles (peak 0.05 of full scale, 0.005 per px): a particle image must stand
    # 2 % of the brightest images' height out of its cell; with the frame's maximum, one
    # 3x3 saturated spot made that 0.02 of full scale and the count fell from 0.0050 to
    # 0.0003 (the predictor smoothed as if sparse: a vortex core 0.10 -> 0.24 px); now
    # the brightest cell is left out (0.00499).  A masked bright wall (a lit solid with a
    # saturated reflection line) is in neither the height nor the noise: measured 0.00295
    # before, 0.00477 now, of 0.00496 without the wall (5 %: the tolerance)
    spec = synthetic.ParticleImageSpec(density=0.005, peak_intensity=0.05, noise=0.001,
                                       background=0.02)
    a = synthetic.make_pair((256, 256), synthetic.Uniform(1, 1), spec, seed=2).frame_a
    plain = seeding.seeding_map(a).mean
    assert plain == pytest.approx(0.005, rel=0.1)
    spot = a.copy()
    spot[100:103, 100:103] = 65535
    assert seeding.seeding_map(spot).mean == pytest.approx(plain, rel=0.02)
    wall = a.copy()
    wall[220:] = 30000
    wall[220:222] = 65535
    masked = np.zeros(a.shape, bool)
    masked[220:] = True
    assert seeding.seeding_map(wall, masked=masked).mean == pytest.approx(
        seeding.seeding_map(a, masked=masked).mean, rel=0.05)
    # the control: spots in more cells than are left out (3 of 256) set it again
    for y, x in ((20, 20), (20, 200), (200, 20)):
        spot[y:y + 3, x:x + 3] = 65535
    assert seeding.seeding_map(spot).mean < 0.3 * plain


def test_a_bright_stationary_body_does_not_set_the_height():
    # dim particles (peak 0.02 of full scale, 0.005 per px) moving (3, 1) px beside a
    # stationary body (r 32 px, 1500 DN) with a rim at 60000 DN (~30x a particle's peak)
    # in 17 of the 256 cells: more than the 0.25 % of cells left out, so frame A alone
    # takes the rim for the brightest images and counts 0 outside the body (the control:
    # the old rule); with frame B the rim's cells, as bright there, are left out: 308 of
    # the 302 without the body (the body's edge adds a few; 5 %: the tolerance).  A hot
    # pixel in both frames, or in frame A only, still sets nothing; with nothing moving
    # (frame B = frame A: a slow flow) every cell is stationary and the rule is frame A's
    spec = synthetic.ParticleImageSpec(density=0.005, peak_intensity=0.02, noise=0.0005,
                                       background=0.02)
    p = synthetic.make_pair((256, 256), synthetic.Uniform(3, 1), spec, seed=2)
    yy, xx = np.mgrid[0:256, 0:256]
    r = np.hypot(xx - 128.3, yy - 120.6)
    body = r < 32

    def with_body(f):
        g = f.copy()
        g[body] = 1500
        g[np.abs(r - 30) < 2.0] = 60000
        return g

    def outside(f, **kw):
        ys, xs = seeding.particle_positions(f, **kw)
        return int((~body[ys, xs]).sum())

    plain = outside(p.frame_a, frame_b=p.frame_b)
    assert plain == outside(p.frame_a) and plain == pytest.approx(0.005 * 256 * 256 * 0.95,
                                                                  rel=0.15)
    a, b = with_body(p.frame_a), with_body(p.frame_b)
    assert outside(a, frame_b=b) == pytest.approx(plain, rel=0.05)
    assert outside(a) < 0.3 * plain  # the old rule: frame A alone
    assert outside(a, frame_b=a) == outside(a)
    hot_a, hot_b = a.copy(), b.copy()
    hot_a[60, 200] = hot_b[60, 200] = 65535
    hot_a[200, 40] = 65535  # a flicker: frame A only
    assert outside(hot_a, frame_b=hot_b) == pytest.approx(outside(a, frame_b=b), abs=2)
    m = seeding.seeding_map(a, frame_b=b)
    assert m.mean == pytest.approx(seeding.seeding_map(p.frame_a).mean, rel=0.1)
    with pytest.raises(InputError, match="frame_b has shape"):
        seeding.particle_positions(a, frame_b=b[:-1])
    # the gate (seeding.GATE, 2x): a rim that raises the height 1.9x over the moving cells'
    # (3000 DN) leaves it as frame A alone gives it; at 2.5x (3500 DN) it is the moving
    # cells' (the control: the gate acts)
    def heights(rim):
        f, g = with_body(p.frame_a), with_body(p.frame_b)
        f[np.abs(r - 30) < 2.0] = g[np.abs(r - 30) < 2.0] = rim
        s, med = seeding._binomial16(f.astype(np.float32)), 16.0 * seeding._cell_median(f, 16)
        return seeding._brightest(s, 16, None)[0], seeding._brightest(s, 16, None, g, med)[0]

    assert heights(3000)[1] == heights(3000)[0]
    old, new = heights(3500)
    assert new < 0.8 * old and new == pytest.approx(heights(1500)[1], rel=0.01)


@pytest.mark.parametrize("shape,cell", [((1012, 1008), 16), ((37, 50), 16), ((9, 23), 4)])
def test_cell_medians_of_a_frame_not_a_whole_number_of_cells(shape, cell):
    # a frame that is not a whole number of cells (2image_0: 1012 x 1008 px): each cell's
    # median is np.nanmedian's of its pixels (the partial cells' of their own) bit for bit,
    # on grey levels with ties, signed values and magnitudes 1e-8..1e8 (partitions instead
    # of nanmedian's masked sort: 6 ms instead of 200 at 1 MPx); the control: a cell one
    # pixel off (the frame shifted by a row) differs
    def reference(f):
        ny, nx = -(-f.shape[0] // cell), -(-f.shape[1] // cell)
        pad = np.pad(f.astype(np.float64), ((0, ny * cell - f.shape[0]),
                                            (0, nx * cell - f.shape[1])), constant_values=np.nan)
        return np.nanmedian(pad.reshape(ny, cell, nx, cell).transpose(0, 2, 1, 3).reshape(
            ny, nx, -1), axis=2)

    rng = np.random.default_rng(2)
    frames = [rng.integers(0, 6, shape).astype(np.float32),
              rng.standard_normal(shape).astype(np.float32),
              (rng.standard_normal(shape) * 10.0 ** rng.integers(-8, 8, shape)).astype(np.float32)]
    for f in frames:
        got = seeding._cell_median(f, cell)
        assert got.dtype == np.float64 and np.array_equal(got, reference(f))
    shifted = np.roll(frames[1], 1, axis=0)
    assert not np.array_equal(seeding._cell_median(shifted, cell), reference(frames[1]))
