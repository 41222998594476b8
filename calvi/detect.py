"""Detection of calibration targets: dot grids, with sub-pixel centres, grid order and origin.

The steps, each a small function:

1. ``_segment``: local threshold halfway between a background envelope (grey opening) and
   a dot envelope (grey dilation), both wider than a dot, so uneven light does not matter.
2. ``_blobs``: connected components filtered by area, compactness and image border.
3. ``_centres.dot_centre``: ellipse fitted to sub-pixel edge points (corrected for the
   dot's shading), refined by a 2-D model fit of the pixels about the edge, with a per-dot
   std; ``_centroid`` (background-corrected intensity
   centroid) for small dots and marks.
4. ``_order_grid``: grow the grid from a seed dot by breadth-first search, predicting each
   neighbour from the measured step to it (follows perspective and lens distortion); marks
   off the lattice are rejected.
5. ``assign_axes``: the fiducial (a larger dot, square or triangle, a missing dot or a
   user-given point) is the origin; axes follow the image (X to the right, Y up) unless
   axis points are given, a triangle's apex points along +X, or the rows of a two-level
   plate fix them. Two-level plates (``depth=``) give every other row or column the back
   level's z; their grid growth predicts each step from the last one of the same parity.
   Staggered plates are also ordered one level at a time (``_order_sublattices``: each
   level a square lattice of its own, so a parallax over a quarter step does not scramble
   the labels), the smoother of the two labellings kept.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage
from scipy.spatial import cKDTree

from ._centres import _edge_fit, dot_centre, refined_centre
from ._errors import CalibrationError, TargetNotFoundError

__all__ = ["Detection", "detect"]

_POLARITIES = ("auto", "bright", "dark")
_FIDUCIALS = ("auto", "big_dot", "missing_dot", "square", "triangle", "cross", "none")
_ALTERNATES = ("rows", "columns", "staggered")


@dataclass(frozen=True, eq=False)
class Detection:
    """Marks found in one target image.

    Attributes
    ----------
    image_xy : ndarray, shape (n, 2)
        Sub-pixel centres ``(u, v)`` (column, row; top-left pixel centre at (0, 0)).
    grid_ij : ndarray of int, shape (n, 2)
        Grid indices along the world X and Y axes, the origin mark at (0, 0).
    world_xyz : ndarray, shape (n, 3)
        ``(i pitch, j pitch, z)`` (mm).
    image_shape : (height, width)
    rejected_xy : ndarray, shape (m, 2)
        Blobs found but not on the grid (spurious detections, specks, lost dots).
    name : str
    level : ndarray of int, shape (n,)
        0 for the front level, 1 for the back level of a two-level plate.
    centre_std : ndarray, shape (n,)
        Standard deviation (px, per coordinate) of each centre from its edge fit (NaN for
        the centroid of a large mark).
    axes_px : ndarray, shape (n, 2)
        Semi-axes (px) of each dot's fitted ellipse (for the perspective correction).
    marks : dict of str -> ndarray (k, 2)
        Dot-sized marks found (``'square'``, ``'triangle'``, ``'cross'``): not grid points.
    """

    image_xy: np.ndarray
    grid_ij: np.ndarray
    world_xyz: np.ndarray
    image_shape: tuple[int, int]
    rejected_xy: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    name: str = ""
    level: np.ndarray | None = None
    centre_std: np.ndarray | None = None
    axes_px: np.ndarray | None = None
    marks: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.image_xy)


def _check_image(image: np.ndarray) -> np.ndarray:
    a = np.asarray(image)
    if a.ndim == 3 and a.shape[2] in (3, 4):
        a = a[..., :3].mean(axis=2)
    if a.ndim != 2 or min(a.shape) < 16:
        raise CalibrationError(
            f"image must be a 2-D grey-level array of at least 16 x 16 pixels; got shape "
            f"{np.shape(image)}."
        )
    if not np.issubdtype(a.dtype, np.number):
        raise CalibrationError(f"image must be numeric; got dtype {a.dtype}.")
    return a.astype(float)


def _otsu(values: np.ndarray) -> float:
    hist, edges = np.histogram(values, bins=256)
    mids = (edges[:-1] + edges[1:]) / 2
    w0 = np.cumsum(hist)
    w1 = w0[-1] - w0
    m0 = np.cumsum(hist * mids) / np.maximum(w0, 1)
    m1 = (np.sum(hist * mids) - np.cumsum(hist * mids)) / np.maximum(w1, 1)
    return float(mids[np.argmax(w0 * w1 * (m0 - m1) ** 2)])


def _dot_size(img: np.ndarray) -> float:
    """Typical dot diameter (px) from a global threshold."""
    smooth = ndimage.gaussian_filter(img, 1.0)
    labels, n = ndimage.label(smooth > _otsu(smooth))
    if n == 0:
        raise TargetNotFoundError(
            "no dots found in the image (it looks uniform); check the image and the polarity."
        )
    areas = np.bincount(labels.ravel())[1:]
    areas = areas[areas >= 4]
    if len(areas) == 0:
        raise TargetNotFoundError(
            "no dots of at least 4 pixels found; check the image, polarity and focus."
        )
    return float(2.0 * np.sqrt(np.median(areas) / np.pi))


def _segment(img: np.ndarray, size: int) -> tuple[np.ndarray, np.ndarray]:
    """Binary mask of the dots (bright on dark in ``img``) and the smooth background."""
    smooth = ndimage.gaussian_filter(img, 1.0)  # the mask only; centres use the raw image
    bg = ndimage.uniform_filter(ndimage.grey_opening(smooth, size=size), size)
    top = ndimage.uniform_filter(ndimage.grey_dilation(smooth, size=size), size)
    contrast = top - bg
    mask = (smooth - bg > 0.5 * contrast) & (contrast > 0.25 * np.percentile(contrast, 95))
    return mask, ndimage.uniform_filter(bg, 2 * size + 1)


def _blobs(
    binary: np.ndarray, min_area: float
) -> tuple[np.ndarray, list[tuple[slice, slice]], np.ndarray]:
    labels, n = ndimage.label(binary)
    if n == 0:
        raise TargetNotFoundError(
            "no dots found; check the polarity ('bright' or 'dark') and the exposure."
        )
    areas = np.bincount(labels.ravel())[1:].astype(float)
    return labels, ndimage.find_objects(labels), areas


def _centroid(
    img: np.ndarray,
    sign: float,
    labels: np.ndarray,
    label: int,
    box: tuple[slice, slice],
    grow: int,
    radius: float,
    gain: np.ndarray | None,
    significant: np.ndarray,
) -> tuple[float, float] | None:
    """Sub-pixel centre of one blob, or None when it is too close to the border or to
    another blob. ``img`` is the raw image and ``sign`` +1 for bright, -1 for dark dots."""
    h, w = img.shape
    pad = 2 * grow + 2
    # clipped at the image border: a complete dot next to it keeps its centre (a dot cut
    # by the border was dropped before)
    r0, r1 = max(box[0].start - pad, 0), min(box[0].stop + pad, h)
    c0, c1 = max(box[1].start - pad, 0), min(box[1].stop + pad, w)
    sub = img[r0:r1, c0:c1]
    mask = labels[r0:r1, c0:c1] == label
    inner = ndimage.binary_dilation(mask, iterations=grow)
    ring = ndimage.binary_dilation(mask, iterations=grow + 2) & ~inner
    other = significant[labels[r0:r1, c0:c1]] & ~mask  # specks do not veto
    if np.any(inner & ndimage.binary_dilation(other, iterations=grow)):
        return None  # another blob too close: its light would pull the centre
    ring &= ~ndimage.binary_dilation(other, iterations=grow + 1)
    if ring.sum() < 8:
        return None
    vv, uu = np.mgrid[r0:r1, c0:c1].astype(float)
    um, vm = uu.mean(), vv.mean()
    a = np.column_stack((np.ones(ring.sum()), uu[ring] - um, vv[ring] - vm))
    coef = np.linalg.lstsq(a, sub[ring], rcond=None)[0]
    plane = coef[0] + coef[1] * (uu - um) + coef[2] * (vv - vm)
    signal = sign * (sub - plane)
    peak = np.percentile(signal[mask], 90)
    if peak <= 0:
        return None
    if gain is not None:
        # multiplicative illumination: divide by the smooth light field relative to its
        # value at the blob, which removes the light's gradient across the dot
        g = gain[r0:r1, c0:c1]
        signal = signal / (g / g[mask].mean())
    s = signal[inner]
    u, v = uu[inner], vv[inner]
    cu, cv = float(np.sum(s * u) / s.sum()), float(np.sum(s * v) / s.sum())
    # Gaussian-weighted centroid iterated about the current centre: for a blob symmetric
    # about its centre the weight does not bias, and it damps the noise of the dim edge.
    sw2 = 2.0 * (1.0 * radius + 1.0) ** 2
    for _ in range(20):
        g = s * np.exp(-((u - cu) ** 2 + (v - cv) ** 2) / sw2)
        nu, nv = float(np.sum(g * u) / g.sum()), float(np.sum(g * v) / g.sum())
        done = abs(nu - cu) + abs(nv - cv) < 1e-6
        cu, cv = nu, nv
        if done:
            break
    return cu, cv


def _initial_basis(pts: np.ndarray, tree: cKDTree, seed: int, min_step: float = 0.0
                   ) -> tuple[np.ndarray, np.ndarray]:
    k = min(9 if not min_step else 25, len(pts))
    _, idx = tree.query(pts[seed], k=k)
    vecs = pts[idx[1:]] - pts[seed]
    lengths = np.linalg.norm(vecs, axis=1)
    vecs, lengths = vecs[lengths >= min_step], lengths[lengths >= min_step]
    if len(vecs) < 2:
        raise TargetNotFoundError("too few dots around the seed dot for a 2-D grid.")
    a = vecs[0]
    best, b = None, None
    for v, length in zip(vecs[1:], lengths[1:], strict=True):
        cos = abs(v @ a) / (length * lengths[0])
        if cos < 0.5 and 0.5 < length / lengths[0] < 2.0 and (best is None or length < best):
            best, b = length, v
    if b is None:
        raise TargetNotFoundError(
            "the dots do not form a 2-D grid around the seed dot (no second grid direction); "
            "check that the target is a dot grid and that enough of it is visible."
        )
    return a, b


def _order_grid(
    pts: np.ndarray, seed: int, tol: float = 0.3, alternate: int | None = None,
    min_step: float = 0.0,
) -> dict[int, tuple[int, int]]:
    """Breadth-first growth of the grid from ``seed``: point index -> (i, j) along the two
    lattice directions found at the seed.

    Each point carries the steps to its neighbours, per axis and per parity of the lower
    cell index of the step; a measured step replaces the carried one. Along an ordinary axis
    both parities share one step. Along the ``alternate`` axis (two-level plates: every
    other row lies on the other level and is shifted by the parallax) the even-to-odd and
    odd-to-even steps differ, and each is predicted from the last step of the same kind.
    """
    tree = cKDTree(pts)
    a, b = _initial_basis(pts, tree, seed, min_step)
    init = [[a.copy(), a.copy()], [b.copy(), b.copy()]]
    alt_axes = () if alternate is None else (0, 1) if alternate == 2 else (alternate,)

    def level(c: tuple[int, int]) -> int:
        return (c[0] + c[1]) % 2 if alternate == 2 else c[alternate] % 2 if alt_axes else 0

    for alt in alt_axes:
        # the neighbour on the other side along the alternating axis (cell -1, the other
        # level): the nearest point beyond the seed across the other axis' line, chosen like
        # the second basis vector (shortest, at least 60 degrees from the other axis); it is
        # not at seed - step, which is off by twice the parallax
        v, other = init[alt][0], init[1 - alt][0]
        _, idx = tree.query(pts[seed], k=min(13, len(pts)))
        best = None
        for q in idx[1:]:
            w = pts[q] - pts[seed]
            n = np.linalg.norm(w)
            cos = abs(w @ other) / (n * np.linalg.norm(other))
            if w @ v < 0 and cos < 0.5 and (best is None or n < best[0]):
                best = (n, w)
        if best is not None and 0.5 < best[0] / np.linalg.norm(v) < 2.0:
            init[alt][1] = -best[1]  # step from cell -1 (odd) to cell 0
    index: dict[int, tuple[int, int]] = {seed: (0, 0)}
    cells: dict[tuple[int, int], int] = {(0, 0): seed}
    steps: dict[int, list[list[np.ndarray]]] = {seed: init}
    queue = deque([seed])
    while queue:
        p = queue.popleft()
        cp = index[p]
        for axis in (0, 1):
            for sign in (1, -1):
                cell = (cp[0] + sign, cp[1]) if axis == 0 else (cp[0], cp[1] + sign)
                lower = level(cp if sign > 0 else cell)
                step = sign * steps[p][axis][lower]
                if cell in cells:
                    continue
                dist, q = tree.query(pts[p] + step, k=1)
                other = min(np.linalg.norm(v) for v in steps[p][1 - axis])
                if dist > tol * min(np.linalg.norm(step), other) or q in index:
                    continue
                index[q] = cell
                cells[cell] = q
                new = [[v.copy() for v in steps[p][0]], [v.copy() for v in steps[p][1]]]
                measured = sign * (pts[q] - pts[p])
                if axis in alt_axes:
                    new[axis][lower] = measured
                else:
                    new[axis] = [measured, measured.copy()]
                steps[q] = new
                queue.append(q)
    return index


def _grow(
    pts: np.ndarray, seed: int, alternate: int | None, check: bool = True
) -> dict[int, tuple[int, int]]:
    """The grid grown from ``seed`` or, when that orders fewer dots (a seed next to marks
    or holes starts from a poor basis), from one of its nearest dots; the largest index that
    contains ``seed`` wins."""
    near = np.argsort(np.linalg.norm(pts - pts[seed], axis=1))[: min(7, len(pts))]
    best: dict[int, tuple[int, int]] = {}
    for s in near:
        idx = _order_grid(pts, int(s), alternate=alternate)
        if check:
            idx = _consistent(pts, idx, alternate)
        if int(s) not in idx:
            idx = _order_grid(pts, int(s), alternate=alternate)
        if seed in idx and len(idx) > len(best):
            best = idx
        if len(best) >= 0.9 * len(pts):
            break
    return best or {seed: (0, 0)}


def _order_sublattices(pts: np.ndarray, seed: int) -> dict[int, tuple[int, int]]:
    """A staggered plate ordered one level at a time: the seed's level grown as a square
    lattice of its own (steps of the pitch, at least 1.2 times the nearest-neighbour
    distance: no step crosses the levels, so the parallax does not enter), then each dot
    of the other level put in the square of the first that holds it: its fractional
    index by a local affine map of the 8 nearest first-level dots, less one half and the
    median parallax (the other level's mean shift, in steps), rounded. Works while the
    parallax varies across the image by less than ~0.3 of the pitch (the diagonal growth
    of ``_order_grid`` needs the parallax under a quarter of the diagonal step). Returns
    the index of the diagonal lattice as ``_order_grid(alternate=2)`` does: first-level
    dot (a, b) at (a + b, a - b), the other's dot in square (a, b) at (a + b + 1, a - b)."""
    tree = cKDTree(pts)
    nn = float(np.median(tree.query(pts, k=2)[0][:, 1]))
    best: dict[int, tuple[int, int]] = {}
    for s in np.argsort(np.linalg.norm(pts - pts[seed], axis=1))[: min(5, len(pts))]:
        try:
            first = _order_grid(pts, int(s), min_step=1.2 * nn)
        except TargetNotFoundError:
            continue
        sub = _place_other_level(pts, first)
        if seed in sub and len(sub) > len(best) and (
                not best or _roughness(pts, sub) <= 2 * _roughness(pts, best) + 0.02):
            best = sub
    return best


def _place_other_level(pts: np.ndarray, first: dict[int, tuple[int, int]]
                       ) -> dict[int, tuple[int, int]]:
    """The diagonal index of a staggered plate from one level's square lattice ``first``:
    see ``_order_sublattices``."""
    if len(first) < 4:
        return {}
    keys = np.array(list(first))
    ij = np.array([first[k] for k in keys], dtype=float)
    others = np.setdiff1d(np.arange(len(pts)), keys)
    frac = np.array([_local_affine(pts[keys], ij, pts[q]) for q in others]).reshape(-1, 2)
    off = frac - 0.5
    parallax = np.median(off - np.round(off), axis=0) if len(off) else np.zeros(2)
    g = off - parallax
    cell = np.round(g).astype(int)
    good = np.all(np.abs(g - cell) < 0.3, axis=1)
    out = {int(k): (int(a + b), int(a - b)) for k, (a, b) in zip(keys, ij.astype(int),
                                                                   strict=True)}
    seen: dict[tuple[int, int], list[int]] = {}
    for q, c, ok in zip(others, cell, good, strict=True):
        if ok:
            seen.setdefault((int(c[0]), int(c[1])), []).append(int(q))
    for (a, b), qs in seen.items():
        if len(qs) == 1:  # two dots in one square: neither is labelled
            out[qs[0]] = (a + b + 1, a - b)
    return out


def _roughness(pts: np.ndarray, index: dict[int, tuple[int, int]]) -> float:
    """How far a staggered labelling is from two smooth lattices: the 90th percentile of
    the second differences of same-level neighbours (steps (1, 1) and (1, -1) of the
    diagonal index) over their step; ~0.01-0.05 when right, tenths when scrambled."""
    cells = {c: p for p, c in index.items()}
    out = []
    for c, p in cells.items():
        for e in ((1, 1), (1, -1)):
            a, b = cells.get((c[0] + e[0], c[1] + e[1])), cells.get((c[0] - e[0], c[1] - e[1]))
            if a is not None and b is not None:
                step = np.linalg.norm(pts[a] - pts[b]) / 2 or 1.0
                out.append(np.linalg.norm(pts[a] + pts[b] - 2 * pts[p]) / step)
    return float(np.percentile(out, 90)) if out else np.inf


def _consistent(
    pts: np.ndarray, index: dict[int, tuple[int, int]], alternate: int | None = None
) -> dict[int, tuple[int, int]]:
    """Drop points whose position disagrees with both neighbour pairs along an axis (the
    second difference of the grid positions exceeds a quarter of the local step). Along the
    ``alternate`` axis the neighbours two cells away (same level) are used."""
    cells = {c: p for p, c in index.items()}
    out = dict(index)
    for p, (i, j) in index.items():
        for axis, (di, dj) in enumerate(((1, 0), (0, 1))):
            n = 2 if alternate in (axis, 2) else 1
            nb1, nb2 = cells.get((i + n * di, j + n * dj)), cells.get((i - n * di, j - n * dj))
            if nb1 is None or nb2 is None:
                continue
            d2 = pts[nb1] + pts[nb2] - 2 * pts[p]
            step = np.linalg.norm(pts[nb1] - pts[nb2]) / (2 * n)
            if np.linalg.norm(d2) > 0.25 * n * step:
                out.pop(p, None)
    return out


def _nearest(pts: np.ndarray, xy: Sequence[float], name: str, spacing: float) -> int:
    d = np.linalg.norm(pts - np.asarray(xy, dtype=float), axis=1)
    k = int(np.argmin(d))
    if d[k] > 0.5 * spacing:
        raise CalibrationError(
            f"{name}=({xy[0]:g}, {xy[1]:g}) is {d[k]:.1f} px from the nearest detected dot; "
            "give the pixel position of a dot of the grid."
        )
    return k


def assign_axes(
    xy: np.ndarray,
    rel: np.ndarray,
    spacing: float,
    x_axis: Sequence[float] | None,
    y_axis: Sequence[float] | None,
    x_lattice: tuple[int, int] | None = None,
) -> np.ndarray:
    """World grid indices (n, 2) from lattice indices ``rel`` relative to the origin: +X the
    lattice direction closest to the image's +u (or towards ``x_axis``, or the lattice
    ``(axis, sign)`` given as ``x_lattice``, e.g. by a triangle mark), +Y right-handed with
    +Z towards the camera (or towards ``y_axis``)."""
    xa, ya = _axis_map(xy, rel, spacing, x_axis, y_axis, x_lattice)
    return np.column_stack((rel[:, xa[0]] * xa[1], rel[:, ya[0]] * ya[1]))


def _axis_map(
    xy: np.ndarray,
    rel: np.ndarray,
    spacing: float,
    x_axis: Sequence[float] | None,
    y_axis: Sequence[float] | None,
    x_lattice: tuple[int, int] | None = None,
) -> tuple[tuple[int, int], tuple[int, int]]:
    """``((axis, sign) of X, (axis, sign) of Y)`` in the lattice indices ``rel``."""
    # lattice directions in the image: mean step along each index axis
    steps = []
    for axis in (0, 1):
        cells = {tuple(c): k for k, c in enumerate(rel.tolist())}
        d = [
            xy[cells[(c[0] + (axis == 0), c[1] + (axis == 1))]] - xy[k]
            for c, k in cells.items()
            if (c[0] + (axis == 0), c[1] + (axis == 1)) in cells
        ]
        steps.append(np.mean(d, axis=0) if d else np.zeros(2))
    steps_arr = np.array(steps)

    def axis_from_point(p: Sequence[float], what: str) -> tuple[int, int]:
        k = _nearest(xy, p, what, spacing)
        c = rel[k]
        if (c[0] == 0) == (c[1] == 0):
            raise CalibrationError(
                f"{what}=({p[0]:g}, {p[1]:g}) is not on a grid line through the origin "
                f"(grid offset {tuple(int(v) for v in c)}); pick a dot in line with the origin."
            )
        return (0, int(np.sign(c[0]))) if c[0] else (1, int(np.sign(c[1])))

    if x_axis is not None:
        xa = axis_from_point(x_axis, "x_axis")
    elif x_lattice is not None:
        xa = x_lattice
    else:
        a0 = int(np.argmax(np.abs(steps_arr[:, 0])))
        xa = (a0, int(np.sign(steps_arr[a0, 0])) or 1)
    if y_axis is not None:
        ya = axis_from_point(y_axis, "y_axis")
        if ya[0] == xa[0]:
            raise CalibrationError("x_axis and y_axis lie on the same grid line; pick two.")
    else:
        # the sign that makes the frame right-handed with +Z towards the camera: in the
        # image (v down) X then Y turn counter-clockwise, i.e. cross(X_img, Y_img) < 0
        a1 = 1 - xa[0]
        xs, ys = xa[1] * steps_arr[xa[0]], steps_arr[a1]
        ya = (a1, -int(np.sign(xs[0] * ys[1] - xs[1] * ys[0])) or 1)
    return xa, ya


def detect(
    image: np.ndarray,
    *,
    pitch: float,
    z: float = 0.0,
    polarity: str = "auto",
    fiducial: str = "auto",
    origin: Sequence[float] | None = None,
    x_axis: Sequence[float] | None = None,
    y_axis: Sequence[float] | None = None,
    dot_size: float | None = None,
    min_dots: int = 9,
    name: str = "",
    target: str = "dots",
    depth: float | None = None,
    alternate: str | None = None,
) -> Detection:
    """Find the dots of a dot-grid target, order them into the grid and give world points.

    With ``target="chessboard"`` the inner corners of a chessboard are found instead (see
    :func:`pairs_cl.calvi.chessboard.detect_chessboard`; ``pitch`` is then the side of a
    square and ``min_dots`` the fewest corners; the dot options do not apply).

    Parameters
    ----------
    image : ndarray, shape (height, width)
        Grey-level image (any integer or float dtype, e.g. a 16-bit TIFF).
    pitch : float, keyword-only
        Grid spacing (mm).
    z : float, keyword-only
        World z of the target plane (mm).
    polarity : {'auto', 'bright', 'dark'}, keyword-only
        Bright dots on a dark plate or the reverse; ``'auto'`` takes the minority level.
    fiducial : {'auto', 'big_dot', 'missing_dot', 'square', 'triangle', 'cross', 'none'}
        The mark at the origin: a dot clearly larger than the others, a missing dot inside
        the grid (not one where a blob was seen: a lost dot), a filled square, or a filled
        triangle (when large: centroid on the grid node, apex pointing along +X: it fixes
        the X axis too, also for a target seen from behind), a dot-sized square, triangle or
        cross in a dot's place (kept off the lattice; its node is the origin), or
        (``'auto'``) whichever is found. The shapes are told apart by affine-invariant
        moments (3-fold symmetry: triangle, 4-fold: square), so they are recognised in
        oblique views. The square's centre is a calibration point like the big dot; the
        triangle's is not (its centroid is not centrally symmetric) and it is left out.
        ``'none'``: the origin is the dot nearest the centre of the detections (indices then
        differ between images).
        Ignored when ``origin`` is given.
    origin : (u, v), optional
        Pixel position of the origin dot (e.g. clicked by the user), any dot of the grid
        (of the front level on a two-level plate).
    x_axis, y_axis : (u, v), optional
        Pixel position of any dot on the +X (+Y) axis. By default +X is the grid direction
        closest to the image's +u and +Y is chosen so that X, Y, Z is right-handed with +Z
        towards the camera (Y then points up in the image); give ``y_axis`` for a target seen
        from behind (mirrored).
    dot_size : float, optional
        Dot diameter in pixels; estimated when not given.
    min_dots : int
        Fewer grid dots than this raises :class:`TargetNotFoundError`.
    name : str
        Label stored in the result (e.g. the file name).
    target : {'dots', 'chessboard'}
        The kind of calibration target.
    depth : float, optional
        Two-level plate: the distance (mm) between the front level ``z`` and the back level
        ``z - depth``. Every other row (``alternate="rows"``: odd Y index) or column
        (``"columns"``: odd X index) lies on the back level; the origin mark is on the front
        level. The rows of one level then fix the axes: X along the rows (``"rows"``) or
        across the alternating columns (``"columns"``), towards the image's +u.
    alternate : {'rows', 'columns', 'staggered'} or None
        Which dots lie on the back level: every other row or column, or (``'staggered'``)
        the centres of the front squares, at ``((i + 1/2) pitch, (j + 1/2) pitch,
        z - depth)`` with ``grid_ij = (i, j)`` and ``level = 1``. None: read from the
        parallax pattern (refused when too small to tell); a given value that contradicts
        the pattern seen is refused.

    Returns
    -------
    Detection

    Raises
    ------
    TargetNotFoundError
        No grid, too few dots, or no fiducial mark when one is required.
    """
    if target == "chessboard":
        from .chessboard import detect_chessboard

        return detect_chessboard(
            image, square=pitch, z=z, origin=origin, x_axis=x_axis, y_axis=y_axis,
            min_corners=min_dots, name=name,
        )
    if alternate is not None and alternate not in _ALTERNATES:
        raise CalibrationError(
            f"alternate must be 'rows', 'columns' or 'staggered' (or None: by the pattern); "
            f"got {alternate!r}."
        )
    if depth is not None and not (np.isfinite(depth) and depth >= 0):
        raise CalibrationError(
            f"depth must be the non-negative distance (mm) between the levels; got {depth!r}."
        )
    if target != "dots":
        raise CalibrationError(f"target must be 'dots' or 'chessboard'; got {target!r}.")
    if polarity not in _POLARITIES:
        raise CalibrationError(
            f"polarity must be one of {', '.join(map(repr, _POLARITIES))}; got {polarity!r}."
        )
    if fiducial not in _FIDUCIALS:
        raise CalibrationError(
            f"fiducial must be one of {', '.join(map(repr, _FIDUCIALS))}; got {fiducial!r}."
        )
    if not (np.isfinite(pitch) and pitch > 0):
        raise CalibrationError(f"pitch must be a positive length in mm; got {pitch!r}.")
    raw = _check_image(image)
    img = raw
    if polarity == "auto":
        lo, med, hi = np.percentile(img, [1, 50, 99])
        polarity = "bright" if med - lo < hi - med else "dark"
    if polarity == "dark":
        img = img.max() - img
    if dot_size is None:
        dot_size = _dot_size(img)
    size = int(2 * round(1.5 * dot_size) + 3)
    mask, background = _segment(img, size)
    labels, boxes, areas = _blobs(mask, 4)
    if polarity == "dark":
        background = img.max() - background  # back to the raw image's levels
    # a light field is usable as a gain only where the plate is well above black
    gain = background if background.min() > 0.05 * np.ptp(raw) else None
    typical = areas >= max(4.0, 0.2 * np.pi * dot_size**2 / 4)
    median = float(np.median(areas[typical])) if np.any(typical) else 0.0
    grow = max(2, int(round(dot_size / 3)))
    edge_img = ndimage.gaussian_filter(img, 0.7)
    h, w = img.shape
    significant = np.concatenate(([False], areas >= max(4.0, 0.25 * median)))
    centres, blob_area, blob_label, stds, axes = [], [], [], [], []
    spurious = []
    for lab, (box, area) in enumerate(zip(boxes, areas, strict=True), start=1):
        if box is None:
            continue
        if area < max(4.0, 0.25 * median) or area > 6.0 * median:
            spurious.append(ndimage.center_of_mass(labels[box] == lab))
            spurious[-1] = (spurious[-1][1] + box[1].start, spurious[-1][0] + box[0].start)
            continue
        at_border = box[0].start == 0 or box[1].start == 0 or box[0].stop == h or (
            box[1].stop == w)
        bh, bw = box[0].stop - box[0].start, box[1].stop - box[1].start
        fill = 0.3 if area > 1.8 * median else 0.25  # marks: triangles, crosses
        if area / (bh * bw) < fill or max(bh, bw) > 3.0 * min(bh, bw):
            continue  # not a compact blob
        pix = np.argwhere(labels[box] == lab)
        start = (float(pix[:, 1].mean() + box[1].start), float(pix[:, 0].mean() + box[0].start))
        # shapes are told apart from 50 px up (smaller blobs are too pixelised)
        shape = _mark_shape(pix[:, ::-1].astype(float)) if len(pix) >= 50 else "dot"
        c = None
        if at_border and not (shape == "dot" and _complete(edge_img, start, area, median)):
            continue  # cut by the image border: only a part of the dot is seen
        if shape == "dot" and area >= np.pi * 4.0**2:
            out = dot_centre(img, edge_img, start, float(np.sqrt(area / np.pi)))
            if out is not None:
                c, sd, ax = (float(out[0][0]), float(out[0][1])), out[1], out[2]
        else:
            # marks, and dots under 4 px radius (too few edge pixels; texture is then
            # below the blur): background-corrected, Gaussian-weighted intensity centroid
            c = _centroid(
                raw, 1.0 if polarity == "bright" else -1.0, labels, lab, box, grow,
                np.sqrt(area / np.pi), gain, significant,
            )
            sd, ax = float("nan"), (float("nan"), float("nan"))
            if c is None and shape != "dot":
                c = start
        if c is None or not np.all(np.isfinite(c)):
            spurious.append(start)
            continue
        centres.append(c)
        blob_area.append(area)
        blob_label.append((lab, box, shape))
        stds.append(sd)
        axes.append(ax)
    pts_all = np.array(centres)
    blob_area = np.array(blob_area)
    shapes = [lb[2] for lb in blob_label]
    is_dot = np.array([sh == "dot" for sh in shapes])
    med_area = float(np.median(blob_area[is_dot])) if is_dot.any() else float(np.median(blob_area))
    small_mark = ~is_dot & (blob_area <= 1.8 * med_area)  # dot-sized marks: not on the lattice
    if small_mark.sum() > max(3, 0.05 * len(small_mark)):
        small_mark[:] = False  # so many "marks" are dots whose shape could not be told
    small_mark = _drop_lone_marks(small_mark, shapes, pts_all)
    # a dot whose shape was misread (texture, speckles) and is back on the lattice: its
    # centre from the dot's edge and model, not the mark's intensity centroid (which
    # follows the glint and specks: 1.1-1.3 px off on the 512 px Scheimpflug plates)
    for k in np.flatnonzero(~small_mark & ~is_dot & (blob_area <= 1.8 * med_area)
                            & (blob_area >= np.pi * 4.0**2)):
        out = dot_centre(img, edge_img, tuple(pts_all[k]), float(np.sqrt(blob_area[k] / np.pi)))
        if out is not None and np.linalg.norm(out[0] - pts_all[k]) < 0.25 * np.sqrt(
                blob_area[k] / np.pi):
            pts_all[k], stds[k], axes[k] = out[0], out[1], out[2]
    lattice = np.flatnonzero(~small_mark)
    pts = pts_all[lattice]
    l_area = blob_area[lattice]
    l_std = np.array(stds)[lattice]
    l_axes = np.array(axes, dtype=float).reshape(-1, 2)[lattice]
    marks = {}
    for k in np.flatnonzero(small_mark):
        marks.setdefault(shapes[k], []).append(pts_all[k])
    big = np.flatnonzero(l_area > 1.8 * med_area)
    if len(pts) < 5:
        raise TargetNotFoundError(
            f"{_where(name)}found {len(pts)} dots, too few for a grid; check the image and "
            "the polarity."
        )
    spacing = float(np.median(cKDTree(pts).query(pts, k=2)[0][:, 1]))

    mark = None  # shape of the one large mark, if any
    mark_xy = None  # a dot-sized mark that fixes the origin
    if len(big) == 1:
        lab, box, _ = blob_label[int(lattice[big[0]])]
        mark_pixels = np.argwhere(labels[box] == lab)[:, ::-1] + (box[1].start, box[0].start)
        mark = _mark_shape(mark_pixels.astype(float))
    if origin is not None:
        seed = _nearest(pts, origin, "origin", spacing)
        mark = None
    elif fiducial in ("auto", "big_dot", "square", "triangle", "cross") and len(big) == 1 and (
        fiducial in ("auto", "big_dot") or not marks.get(fiducial)
    ):
        seed = int(big[0])
        if fiducial in ("square", "triangle", "cross") and mark != fiducial:
            raise TargetNotFoundError(
                f"{_where(name)}fiducial={fiducial!r} but the one large mark looks like a "
                f"{mark}; pass fiducial='auto' or origin=(u, v)."
            )
    elif fiducial in ("auto", "square", "triangle", "cross") and any(
        len(marks.get(f, ())) == 1 for f in ("square", "triangle", "cross")
    ):
        want = [fiducial] if fiducial != "auto" else ["square", "triangle", "cross"]
        found = [f for f in want if len(marks.get(f, ())) == 1]
        if not found:
            raise TargetNotFoundError(
                f"{_where(name)}fiducial={fiducial!r} but the image has "
                f"{', '.join(f'{len(v)} {k}' for k, v in marks.items()) or 'no'} marks; "
                "pass another fiducial or origin=(u, v)."
            )
        mark_xy = marks[found[0]][0]
        mark = None
        seed = int(np.argmin(np.linalg.norm(pts - mark_xy, axis=1)))
    elif fiducial in ("big_dot", "square", "triangle", "cross"):
        raise TargetNotFoundError(
            f"{_where(name)}fiducial={fiducial!r} but {len(big)} marks are clearly larger "
            f"than the dots and {sum(len(v) for v in marks.values())} dot-sized marks were "
            "found (need exactly one); pass origin=(u, v) or another fiducial."
        )
    else:
        seed = int(np.argmin(np.linalg.norm(pts - pts.mean(axis=0), axis=1)))
    alt_axis: int | None = None
    if depth:
        index, alt_axis, alternate = _order_two_level(pts, seed, alternate, name)
    else:
        index = _grow(pts, seed, None)
    stagger = alt_axis == 2
    ij = np.array([index[p] for p in sorted(index)])
    keys = np.array(sorted(index))
    origin_ij = np.array(index[seed])
    cells = {tuple(c) for c in ij.tolist()}
    between = False  # a dot-sized mark between the nodes (not in a dot's place)
    if mark_xy is not None:
        node = _hole_at(pts, index, mark_xy, spacing, stagger, name,
                        between_ok=not depth)
        if node is None:
            between = True
            origin_ij = _node_below(pts, index, mark_xy)
        else:
            origin_ij = node
    elif origin is None and fiducial in ("auto", "missing_dot") and not (
        fiducial == "auto" and len(big) == 1
    ):
        holes = [
            (i, j)
            for i in range(ij[:, 0].min() + 1, ij[:, 0].max())
            for j in range(ij[:, 1].min() + 1, ij[:, 1].max())
            if (i, j) not in cells
            and all(c in cells for c in ((i + 1, j), (i - 1, j), (i, j + 1), (i, j - 1)))
        ]
        # a hole where a blob was seen (a lost dot: vetoed, cut, dusty) is no fiducial
        others = np.array(spurious + [tuple(p) for p in np.delete(pts, keys, axis=0)])
        others = others.reshape(-1, 2)
        real = []
        for hole in holes:
            pred = _predict(pts, index, hole, stagger)
            if pred is None or (len(others) and np.min(
                    np.linalg.norm(others - pred, axis=1)) < 0.35 * spacing):
                continue
            real.append(hole)
        if len(real) == 1:
            origin_ij = np.array(real[0])
        else:
            raise TargetNotFoundError(
                f"{_where(name)}no fiducial found: {len(big)} larger dots, "
                f"{sum(len(v) for v in marks.values())} dot-sized marks and {len(real)} missing "
                f"dots (need exactly one; {len(holes) - len(real)} holes have a blob in them, "
                "lost dots, not a fiducial); give the origin (origin=(u, v), --origin U,V) "
                "or fiducial='none'."
            )
    if len(keys) < min_dots:
        raise TargetNotFoundError(
            f"{_where(name)}only {len(keys)} dots could be ordered into a grid "
            f"(min_dots={min_dots}); the target may be too distorted, out of focus or mostly "
            "outside the image."
        )
    rel = ij - origin_ij
    xy = pts[keys]
    if stagger:
        # lattice of nearest neighbours (the front/back diagonals); front dots have an even
        # index sum. Doubled front-lattice coordinates: U = m + n, V = m - n.
        u2, v2 = rel[:, 0] + rel[:, 1], rel[:, 0] - rel[:, 1]
        front = (rel.sum(axis=1) % 2) == 0
        frel = np.column_stack((u2[front] // 2, v2[front] // 2))
        xa, ya = _axis_map(xy[front], frel, spacing, x_axis, y_axis, None)
        d2 = np.column_stack((u2, v2))
        g2 = np.column_stack((d2[:, xa[0]] * xa[1], d2[:, ya[0]] * ya[1]))
        grid = np.floor_divide(g2, 2)
        level = (~front).astype(int)
        zs = np.where(front, float(z), float(z) - float(depth))
        world = np.column_stack((g2 * (float(pitch) / 2.0), zs))
    else:
        x_lattice = None
        if mark == "triangle" and x_axis is None:
            x_lattice = _apex_direction(mark_pixels.astype(float), xy, rel)
        elif alt_axis is not None and x_axis is None:
            k = 1 - alt_axis if alternate == "rows" else alt_axis
            step = _mean_step(xy, rel, k)
            x_lattice = (k, int(np.sign(step[0])) or 1)
        grid = assign_axes(xy, rel, spacing, x_axis, y_axis, x_lattice)
        level = np.zeros(len(grid), int)
        if depth:
            level = (grid[:, 1 if alternate == "rows" else 0] % 2 != 0).astype(int)
        zs = np.where(level == 1, float(z) - float(depth or 0.0), float(z))
        world = np.column_stack((grid * float(pitch), zs))
    if between:
        # the origin is the node whose +X+Y cell holds the mark: the mark at world (½ or 0,
        # ½ or 0) pitch; the world frame is fixed, so a shift of the origin is a translation
        w = _local_world(xy, world[:, :2], mark_xy) / float(pitch)
        shift = np.floor(np.round(2.0 * w) / 2.0 + 1e-9)
        grid = grid - shift.astype(int)
        world = np.column_stack((world[:, :2] - shift * float(pitch), world[:, 2]))
    rejected = np.concatenate((np.delete(pts, keys, axis=0), np.array(spurious).reshape(-1, 2)))
    std, ax = l_std[keys], l_axes[keys]
    if mark == "triangle":  # fixes origin and axes, but is no calibration point
        keep = ~np.all(grid == 0, axis=1)
        xy, grid, world, level, std, ax = (
            xy[keep], grid[keep], world[keep], level[keep], std[keep], ax[keep])
    return Detection(xy, grid, world, img.shape, rejected, name, level, std, ax,
                     {k: np.array(v) for k, v in marks.items()})


def _complete(edge_img: np.ndarray, start: tuple[float, float], area: float,
              median: float) -> bool:
    """Whether a blob that touches the image border is a complete dot: the mask of a dot
    whose outline ends within a pixel or so of the border (its blur) reaches the border
    too. It is complete when its edge ellipse, fitted to the edge points inside the image,
    about the 2-D model fit's centre lies inside the image (the span of the pixel centres,
    the renderer's definition) and its area is a dot's (0.9-1.25 times the median blob's: a
    dot cut by 2.8 px, whose visible edge fits a smaller ellipse inside, gave 0.83)."""
    if area < 0.6 * median or area < np.pi * 4.0**2:
        return False
    fit = _edge_fit(edge_img, start, float(np.sqrt(area / np.pi)))
    if fit is None:
        return False
    _, _, ax, q = fit
    # the model fit's centre (from the same edge fit): the edge ellipse's leans away from
    # the cut
    c = refined_centre(edge_img, fit)[0]
    try:
        half = np.sqrt(np.diag(np.linalg.inv(q)))  # the ellipse's half extents in u, v
    except np.linalg.LinAlgError:
        return False
    h, w = edge_img.shape
    return bool(np.all(c - half >= 0.0) and c[0] + half[0] <= w - 1 and c[1] + half[1] <= h - 1
                and 0.9 * median < np.pi * ax[0] * ax[1] < 1.25 * median)


def _where(name: str) -> str:
    return f"{name}: " if name else ""


def _predict(
    pts: np.ndarray, index: dict[int, tuple[int, int]], cell: tuple[int, int], stagger: bool
) -> np.ndarray | None:
    """Image position of an empty lattice cell from symmetric pairs of neighbours of the same
    level (mean of their midpoints), or None."""
    cells = {c: p for p, c in index.items()}
    offs = [(1, 1), (1, -1), (2, 0), (0, 2)] if stagger else [(1, 0), (0, 1), (1, 1), (1, -1)]
    mids = []
    for di, dj in offs:
        a = cells.get((cell[0] + di, cell[1] + dj))
        b = cells.get((cell[0] - di, cell[1] - dj))
        if a is not None and b is not None:
            mids.append((pts[a] + pts[b]) / 2)
    return np.mean(mids, axis=0) if mids else None


def _local_affine(src: np.ndarray, dst: np.ndarray, at: np.ndarray, k: int = 8) -> np.ndarray:
    """``dst`` at the point ``at`` of ``src`` by an affine map fitted to the ``k`` points of
    ``src`` nearest to it (follows perspective and distortion locally)."""
    near = np.argsort(np.linalg.norm(src - at, axis=1))[: min(k, len(src))]
    a = np.column_stack((src[near], np.ones(len(near))))
    coef = np.linalg.lstsq(a, dst[near], rcond=None)[0]
    return np.append(at, 1.0) @ coef


def _local_world(xy: np.ndarray, world_xy: np.ndarray, at: np.ndarray) -> np.ndarray:
    """World (X, Y) of the image point ``at`` from the nearest grid points."""
    return _local_affine(np.asarray(xy, float), np.asarray(world_xy, float),
                         np.asarray(at, float))


def _mark_fraction(pts: np.ndarray, index: dict[int, tuple[int, int]],
                   xy: np.ndarray) -> np.ndarray:
    """Fractional lattice index of the image point ``xy``."""
    keys = np.array(list(index))
    ij = np.array([index[k] for k in keys], dtype=float)
    return _local_affine(pts[keys], ij, np.asarray(xy, float))


def _node_below(pts: np.ndarray, index: dict[int, tuple[int, int]],
                xy: np.ndarray) -> np.ndarray:
    """A lattice node next to a mark between the nodes (the origin is then moved to the one
    whose +X+Y cell holds the mark, once the axes are known)."""
    return np.floor(_mark_fraction(pts, index, xy) + 1e-9).astype(int)


def _hole_at(
    pts: np.ndarray, index: dict[int, tuple[int, int]], xy: np.ndarray, spacing: float,
    stagger: bool, name: str, between_ok: bool = False,
) -> np.ndarray | None:
    """The lattice cell (empty: a dot-sized mark takes the dot's place) at the mark ``xy``;
    with ``between_ok``, None when the mark lies halfway between nodes (at the centre of a
    lattice square or between two neighbours; single-level plates: on a staggered or
    alternating plate such a place is as near the back level's dots as the front's, and
    the mark would not tell which level is the front)."""
    ij = np.array(list(index.values()))
    taken = set(map(tuple, ij.tolist()))
    best, cell = np.inf, None
    for i in range(ij[:, 0].min() - 1, ij[:, 0].max() + 2):
        for j in range(ij[:, 1].min() - 1, ij[:, 1].max() + 2):
            if (i, j) in taken:
                continue
            pred = _predict(pts, index, (i, j), stagger)
            if pred is not None and np.linalg.norm(pred - xy) < best:
                best, cell = float(np.linalg.norm(pred - xy)), (i, j)
    if (cell is None or best > 0.3 * spacing) and between_ok:
        f = _mark_fraction(pts, index, xy)
        # halfway: every index coordinate a multiple of 1/2 (to 0.15), not all whole
        if np.all(np.abs(2 * f - np.round(2 * f)) < 0.3) and np.any(
                np.abs(f - np.round(f)) > 0.25):
            return None
    if cell is None or best > 0.3 * spacing:
        where = ("on a node of the dot grid or halfway between nodes" if between_ok else
                 "on a node of the dot grid (a mark between the nodes of a two-level plate "
                 "does not tell which level is the front)")
        raise TargetNotFoundError(
            f"{_where(name)}the mark at ({xy[0]:.1f}, {xy[1]:.1f}) px is not {where}; give the "
            "origin instead (origin=(u, v), --origin U,V)."
        )
    return np.array(cell)


def _drop_lone_marks(small_mark: np.ndarray, shapes: Sequence[str],
                     pts_all: np.ndarray) -> np.ndarray:
    """Plates with several dot-sized marks have them side by side (e.g. a square at the
    origin and a triangle on +X): where two marks of different shapes are neighbours, a
    "mark" with no such neighbour is a textured or speckled dot whose shape was misread,
    and goes back to the lattice (else it would be lost, and could be taken for the
    origin). A plate with a single mark is left as it is."""
    cand = np.flatnonzero(small_mark)
    if len(cand) < 2:
        return small_mark
    near = cKDTree(pts_all).query(pts_all, k=2)[0][:, 1]
    reach = 2.2 * float(np.median(near))  # a lattice step, also on a staggered plate
    paired = [k for k in cand
              if any(shapes[m] != shapes[k] and np.linalg.norm(pts_all[m] - pts_all[k]) < reach
                     for m in cand if m != k)]
    if not paired:
        return small_mark
    out = small_mark.copy()
    out[[k for k in cand if k not in paired]] = False
    return out


def _mark_shape(pixels: np.ndarray) -> str:
    """'dot', 'square', 'triangle' or 'cross' from the pixel coordinates (n, 2) of a mark.

    After whitening (the mark's covariance made the identity, which undoes any affine view)
    a circle, a square and a triangle have 0, 4- and 3-fold symmetry: the normalised complex
    moments ``|E[z^3]| / E[|z|^3]`` (triangle 0.66, else ~0) and ``|E[z^4]| / E[|z|^4]``
    (square 0.43, else ~0) tell them apart; the thresholds (0.3, 0.2) are about halfway,
    leaving margin for pixelisation, blur and perspective. A cross is 4-fold like a square
    and is told from it by its solidity (``_solidity``: under 0.78).
    """
    d = pixels - pixels.mean(axis=0)
    cov = d.T @ d / len(d)
    vals, vecs = np.linalg.eigh(cov)
    w = d @ vecs / np.sqrt(vals)
    zc = w[:, 0] + 1j * w[:, 1]
    r = np.abs(zc)
    m3 = abs(np.mean(zc**3)) / np.mean(r**3)
    m4 = abs(np.mean(zc**4)) / np.mean(r**4)
    if m3 > 0.3:
        return "triangle"
    if m4 > 0.2:
        return "cross" if _solidity(pixels) < 0.78 else "square"
    return "dot"


def _solidity(pixels: np.ndarray) -> float:
    """Area of the pixels over that of their convex hull (pixel corners): a square fills
    its hull (0.9-1 with pixelisation), a cross of arms 0.25 of its span does not (~0.6)."""
    from scipy.spatial import ConvexHull, QhullError

    corners = (pixels[:, None, :] + np.array([[-.5, -.5], [-.5, .5], [.5, -.5], [.5, .5]]))
    try:
        hull = ConvexHull(corners.reshape(-1, 2))
    except QhullError:
        return 1.0
    return float(len(pixels) / hull.volume)


def _apex_direction(pixels: np.ndarray, xy: np.ndarray, rel: np.ndarray) -> tuple[int, int]:
    """The lattice direction ``(axis, sign)`` a triangle's apex points along: the one along
    which the mark's pixels are most positively skewed (a long tail towards the apex)."""
    d = pixels - pixels.mean(axis=0)
    best, out = -np.inf, (0, 1)
    for axis in (0, 1):
        step = _mean_step(xy, rel, axis)
        e = step / (np.linalg.norm(step) or 1.0)
        skew = float(np.mean((d @ e) ** 3))
        for sign in (1, -1):
            if sign * skew > best:
                best, out = sign * skew, (axis, sign)
    return out


def _mean_step(xy: np.ndarray, rel: np.ndarray, axis: int) -> np.ndarray:
    cells = {tuple(c): k for k, c in enumerate(rel.tolist())}
    e = (1, 0) if axis == 0 else (0, 1)
    d = [xy[cells[(c[0] + e[0], c[1] + e[1])]] - xy[k] for c, k in cells.items()
         if (c[0] + e[0], c[1] + e[1]) in cells]
    return np.mean(d, axis=0) if d else np.zeros(2)


def _pattern_scores(pts: np.ndarray, index: dict[int, tuple[int, int]]) -> list[float]:
    """Alternation of the dot positions in an ordered grid, as a fraction of the step:
    along lattice axis 0, along axis 1, and staggered (both, by the index sum's parity).

    The parallax flips the second difference's sign from one level to the next along the
    alternating direction(s); the smooth curvature of perspective and distortion does not,
    and averages out of the sign-flipped mean."""
    cells = {c: p for p, c in index.items()}
    d2: dict[int, list] = {0: [], 1: []}
    steps = []
    for c, p in cells.items():
        for k, e in enumerate(((1, 0), (0, 1))):
            up = cells.get((c[0] + e[0], c[1] + e[1]))
            down = cells.get((c[0] - e[0], c[1] - e[1]))
            if up is not None and down is not None:
                d2[k].append((c, pts[up] + pts[down] - 2 * pts[p]))
                steps.append(np.linalg.norm(pts[up] - pts[down]) / 2)
    step = float(np.median(steps)) if steps else 1.0

    def score(sign, axes) -> float:
        v = [sign(c) * d for k in axes for c, d in d2[k]]
        return float(np.linalg.norm(np.mean(v, axis=0)) / step) if v else 0.0

    return [score(lambda c: (-1) ** c[0], (0,)), score(lambda c: (-1) ** c[1], (1,)),
            score(lambda c: (-1) ** (c[0] + c[1]), (0, 1))]


def _contradicts(pts: np.ndarray, seed: int) -> bool:
    """Whether a plate said to be staggered, grown as one with its consistency check,
    shows rows or columns instead (a large parallax can make the free growth read a
    staggered plate as rows; the staggered growth decides)."""
    sc = _pattern_scores(pts, _grow(pts, seed, 2))
    return sc[2] < 0.02 and max(sc[:2]) >= 0.02


def _order_two_level(
    pts: np.ndarray, seed: int, alternate: str | None, name: str = ""
) -> tuple[dict[int, tuple[int, int]], int | None, str]:
    """Order a two-level plate by the pattern its points show.

    The second differences of the dot positions alternate in sign along a lattice axis when
    every other line along it lies on the other level (the parallax shifts it): along one
    axis for alternating rows or columns, along both for a staggered plate (back dots at the
    square centres: the lattice of nearest neighbours is the front lattice's diagonals).
    Returns the index, the alternating axis (0, 1, 2 for both, None when the parallax is too
    small to tell) and the pattern (``alternate`` when given; refused when the points show
    another one).
    """
    # grown with a step per level along both axes (follows any of the three patterns), no
    # consistency filter (it would drop the alternating points this looks for)
    alt = _pattern_scores(pts, _grow(pts, seed, 2, check=False))
    best = int(np.argmax(alt))
    # 2 % of the step: parallax clearly above the centre noise
    seen = None if alt[best] < 0.02 else "staggered" if best == 2 else "rows or columns"
    if alternate is None:
        if seen is None:
            raise CalibrationError(
                f"{_where(name)}the parallax between the levels is too small here to tell "
                "which dots lie on the back level; give alternate='rows', 'columns' or "
                "'staggered' (--alternate)."
            )
        alternate = "staggered" if seen == "staggered" else "rows"
    elif seen is not None and (seen == "staggered") != (alternate == "staggered") and (
        alternate != "staggered" or _contradicts(pts, seed)
    ):
        raise CalibrationError(
            f"{_where(name)}alternate={alternate!r} does not fit the plate: the dot positions "
            f"alternate like a {seen} plate (alternation {alt[0]:.3f}, {alt[1]:.3f} along the "
            f"two grid directions, {alt[2]:.3f} staggered, of the step); check --alternate "
            "and --depth."
        )
    if alternate == "staggered":
        diag = _grow(pts, seed, 2)
        # each level on its own (no parallax limit), when it orders about as many dots and
        # its levels are as smooth (a parallax over a quarter step scrambles ``diag``)
        sub = _order_sublattices(pts, seed)
        use = len(sub) >= 0.9 * len(diag) and _roughness(pts, sub) <= _roughness(pts, diag)
        return (sub if use else diag), 2, alternate
    results = []
    for k in (0, 1):
        idx = _grow(pts, seed, k)
        results.append((len(idx), alt[k], k, idx))
    n, alternation, k, idx = max(results, key=lambda r: (r[0], r[1]))
    return idx, (k if alternation > 0.02 else None), alternate
