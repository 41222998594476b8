"""A noise-adaptive Wiener filter of the final vector field, driven by the field itself.

The random error of a PIV field is broadband: with 32 px windows every 8 px its spectrum
is flat up to wavelengths of ~36 px and falls beyond, while the displacement of most
flows lives at long wavelengths.  :func:`wiener_field` measures the error's power from the
field (no truth, no condition name) and takes away, wavenumber by wavenumber, the share of
the power that is noise:

1. vectors that measure nothing (correlation peak height below ``reliable`` times the
   field's median: a wall, a body, a glare; masked vectors) are left out: filled smoothly
   from their measured neighbours for the transform and given back unchanged; those the
   validation replaced keep their replacement for the transform, stay out of the noise
   estimate and take the filtered value;
2. a least-squares quadratic trend is taken out (and put back at the end), and the rest
   of the field (u and v) goes through a 2-D DCT-II (an even extension: no jump at the
   borders, so no leakage; the trend keeps it from flattening a gradient at the edges);
3. the noise power per coefficient ``N`` is measured in the band of wavelengths
   2/0.5 .. 2/0.25 grid steps (32-64 px at an 8 px step) twice: the median power of the
   band's coefficients over ln 2 (the median of the exponential distribution of a noise
   coefficient's power, u and v together), which a structure of few wavenumbers (a
   sinusoid, a vortex) does not move, and the median over the vectors of the band-passed
   field's local energy (5x5 vectors; a Gaussian band-pass in wavenumber), which a
   structure of few vectors (a wall, a reflection line) does not move; the smaller of
   the two, and at most what the correlation quality allows (:data:`QUALITY_GAIN`
   sqrt(1 - h) / h for the median peak height h: a field whose band holds real small
   structures - turbulence - is not taken for noise);
4. every coefficient is multiplied by ``H = max(0, 1 - 0.7 N / P)``, with ``P`` its
   power averaged over its 3x3 neighbours (spectral subtraction, the empirical Wiener
   gain, a little under-subtracted: :data:`SUBTRACT`), the mean kept.

The engine (:meth:`pairs_cl.Engine.process`) runs it twice, with the validation's median
test between the two: the vectors the test rejects on the smoothed field are replaced and
left out of the second run.

On clean images ``N`` is tiny and ``H`` is 1 wherever the field has a structure: the
response to a sinusoid (the MTF) is unchanged; on noisy images the filter removes what
the noise swamps, so the resolution falls with the image quality, as it should.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .config import DENOISERS  # the final-field filters of PIVConfig.denoise
from .gridfilters import box_mean, dctn_ortho, erode_cross, gaussian_nearest, idctn_ortho, median

__all__ = ["WienerResult", "wiener_field", "DENOISERS"]

BAND = (0.25, 0.5)  # the noise band: DCT index / size (1 = the grid's Nyquist)
#: The noise floor the correlation quality allows: QUALITY_GAIN sqrt(1 - h) / h px for a
#: median peak height h.  The floor measured from the field, over sqrt(1 - h) / h, is
#: 0.25-0.38 on the noise, pair-loss and diameter conditions of the synthetic test bed
#: (0.47-0.56 at 0.005-0.01 particles/px, which the cap then lowers a little); a field
#: whose band holds real structures (random turbulence down to 32 px: up to 5.4) is capped.
QUALITY_GAIN = 0.4
#: Under-subtraction: the gain is 1 - SUBTRACT N / P, so that a floor over-estimated by
#: up to 1 / SUBTRACT (structures in the band that pass the cap) removes no signal.
SUBTRACT = 0.7


@dataclass(frozen=True)
class WienerResult:
    """The filtered field and what was measured.

    Attributes
    ----------
    u, v : ndarray
        The filtered components (NaN where the input was NaN).
    noise : float
        The noise floor, px: sqrt of the noise power per coefficient (u and v together),
        the RMS error-vector length of a white noise of that floor.
    removed : float
        The RMS length of the change made to the vectors, px.
    reliable : ndarray of bool
        The vectors that took part (the others are given back unchanged).
    gain : ndarray or None
        The gain of every DCT coefficient (ny, nx) (None where nothing was filtered):
        with ``power`` and ``kept``, what the propagation of a random error through the
        filter needs (:func:`pairs_cl.uncertainty.filter_variance_factor`).
    power : ndarray or None
        The coefficients' power averaged over their 3x3 neighbours (u and v together),
        px^2: the measured spectrum the gain was made from.
    kept : ndarray of bool or None
        The vectors given back unchanged (no vector, or one that measures nothing).
    """

    u: np.ndarray
    v: np.ndarray
    noise: float
    removed: float
    reliable: np.ndarray
    gain: np.ndarray | None = None
    power: np.ndarray | None = None
    kept: np.ndarray | None = None


def _fill(values: np.ndarray, good: np.ndarray) -> np.ndarray:
    """``values`` (fields stacked on the first axis, one ``good`` for all) with the
    entries where ``good`` is False filled smoothly from the good ones: normalised
    convolution with Gaussians of 1, 2, 4, ... grid steps, the smallest that reaches
    each entry (a jump at a hole's edge would put power at every wavenumber, which the
    global gain would take for signal); what none reaches, from the nearest.  (The
    fields share the weights, so they are filtered together: each comes out as alone.)"""
    if good.all():
        return values
    out = np.where(good, values, 0.0)
    todo = ~good
    w = good.astype(np.float64)
    sigma = 1.0
    while todo.any() and sigma <= max(good.shape):
        smooth = gaussian_nearest(np.concatenate([out * w, w[None]]), sigma, axes=(1, 2))
        num, den = smooth[:-1], smooth[-1]
        reach = todo & (den > 1e-3)
        out[:, reach] = num[:, reach] / den[reach]
        todo &= ~reach
        sigma *= 2.0
    if todo.any():  # (rare: a few measured vectors far apart)
        from scipy import ndimage

        idx = ndimage.distance_transform_edt(todo, return_distances=False, return_indices=True)
        out = out[(slice(None), *idx)]
    return out


def _trend(u: np.ndarray, v: np.ndarray, good: np.ndarray):
    """The least-squares quadratic surfaces through ``u`` and ``v`` at ``good`` (the
    normal equations of 6 terms: an SVD of the whole basis costs 10x more)."""
    ny, nx = u.shape
    y, x = np.meshgrid(np.linspace(-1, 1, ny), np.linspace(-1, 1, nx), indexing="ij")
    basis = np.stack([np.ones_like(x), x, y, x * x, x * y, y * y], axis=-1)
    b = basis[good]
    coef = np.linalg.solve(b.T @ b, b.T @ np.stack([u[good], v[good]], axis=1))
    return basis @ coef[:, 0], basis @ coef[:, 1]


def wiener_field(u, v, height=None, *, exclude=None, leave=None,
                 reliable: float = 0.5, ceiling: float | None = None) -> WienerResult:
    """Filter the field (u, v) on its grid (see the module docstring).

    Parameters
    ----------
    u, v : array_like (ny, nx)
        The displacement, px; NaN where there is no vector.
    height : array_like (ny, nx), optional
        The correlation peak height of every vector (the quality that tells which
        vectors measure anything).
    exclude : array_like of bool (ny, nx), optional
        Vectors to leave out of the estimate besides (those the validation rejected and
        replaced by their neighbours' average): they take the filtered value of the
        field filled from their measured neighbours, so they stay in line with them.
    leave : array_like of bool (ny, nx), optional
        Vectors to leave as they are, like the unmeasured ones (the engine: those whose
        window reaches into a mask, which carry the mask's border error).
    reliable : float
        Vectors whose peak height is below this fraction of the median are left out.
    ceiling : float, optional
        An upper bound of the noise floor (in the units of ``noise``: u and v together),
        known from elsewhere (the stereo w filter: the cameras' floors propagated through
        the reconstruction), like the correlation quality's bound.
    """
    u = np.asarray(u, np.float64)
    v = np.asarray(v, np.float64)
    finite = np.isfinite(u) & np.isfinite(v)
    good = finite.copy()
    if leave is not None:
        good &= ~np.asarray(leave, bool)
    if height is not None:  # measured: a peak of a height like the others'
        h = np.asarray(height, np.float64)
        good &= np.isfinite(h)
        if good.any():
            good &= h >= reliable * median(h[good])
    keep = ~good  # given back unchanged: no vector, or one that measures nothing
    if exclude is not None:
        good &= ~np.asarray(exclude, bool)
    good_h = None if height is None else h[good]
    ny, nx = u.shape
    if good.sum() < 16 or min(ny, nx) < 4:
        return WienerResult(u.copy(), v.copy(), float("nan"), 0.0, good)
    # the unmeasured vectors filled smoothly from the measured ones; the replaced ones
    # keep the validation's replacement (an average of their neighbours)
    uf, vf = _fill(np.stack([u, v]), ~keep)
    # a quadratic trend (least squares over the measured vectors) is taken out first and
    # put back after: the DCT's even extension flattens a gradient at the border, which
    # would bias the edge vectors of a sheared flow
    trend_u, trend_v = _trend(uf, vf, good)
    uf, vf = uf - trend_u, vf - trend_v
    cu = dctn_ortho(uf)
    cv = dctn_ortho(vf)
    power = cu * cu + cv * cv
    ky, kx = np.meshgrid(np.arange(ny) / ny, np.arange(nx) / nx, indexing="ij")
    k = np.hypot(ky, kx)
    band = (k >= BAND[0]) & (k < BAND[1])
    if band.sum() < 8:
        return WienerResult(u.copy(), v.copy(), float("nan"), 0.0, good)
    # the noise floor twice, each robust where the other is not: the median power of the
    # band's coefficients (not moved by a structure of few wavenumbers: a sinusoid) and
    # the median over the field of the band-passed field's local energy (not moved by a
    # structure of few vectors: a wall, a reflection); the smaller is the floor
    spectral = median(power[band]) / np.log(2.0)
    # (the band-pass is a Gaussian in wavenumber, centred in the band: a sharp one rings
    # far from a wall's jump)
    taper = np.exp(-0.5 * ((k - 0.5 * (BAND[0] + BAND[1])) / 0.08) ** 2)
    bu = idctn_ortho(taper * cu)
    bv = idctn_ortho(taper * cv)
    local = box_mean(bu * bu + bv * bv, 5)
    # (over the vectors at least 3 from an unmeasured one: a filled hole is no noise)
    far = erode_cross(~keep, 3, border_value=1) & good
    spatial = median(local[far if far.sum() >= 16 else good]) * (ny * nx) / np.sum(
        taper * taper)
    noise = min(spectral, spatial)
    if good_h is not None:  # what the correlation quality allows
        hm = float(np.clip(median(good_h), 1e-3, 1.0))
        noise = min(noise, (QUALITY_GAIN * np.sqrt(1.0 - hm) / hm) ** 2)
    if ceiling is not None:
        noise = min(noise, float(ceiling) ** 2)
    noise = float(noise)
    smooth = box_mean(power, 3)
    with np.errstate(divide="ignore", invalid="ignore"):
        gain = np.clip(1.0 - SUBTRACT * noise / smooth, 0.0, 1.0)
    gain[~np.isfinite(gain)] = 0.0
    gain[0, 0] = 1.0
    ou = idctn_ortho(cu * gain) + trend_u
    ov = idctn_ortho(cv * gain) + trend_v
    ou = np.where(keep, u, ou)
    ov = np.where(keep, v, ov)
    d2 = ((ou - u) ** 2 + (ov - v) ** 2)[good]
    return WienerResult(ou, ov, float(np.sqrt(noise)), float(np.sqrt(np.mean(d2))), good,
                        gain=gain, power=smooth, kept=keep)
