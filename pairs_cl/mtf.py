"""The modulation transfer function (MTF) of a configured method (the paper's Figure 3).

For a sinusoidal displacement ``v = A cos(k (x - xc))`` (``k = 2 pi / wavelength``) the
linearised method is a scalar recurrence per wavelength: after pass ``n`` the measured
field is ``m_n A cos(k (x - xc))`` at the vectors, with

    m_1     = W_1(k)                                   (no predictor yet)
    m_{n+1} = W_{n+1}(k) + T_{n+1}(k) m_n              (the predictor's loop gain T)

``W`` is the transfer function of the pass's normalised effective correlation weight (the
correlation measures the weighted average of the displacement left after the
deformation) and ``T`` that of "sample on the previous grid, interpolate to every pixel
with the predictor interpolation, then take the velocity-averaged predictor minus its
correlation-weighted average at the new vectors".  Repeating the last pass converges to
``m_inf = W / (1 - T)`` where ``|T| < 1`` (stable) and diverges elsewhere.

Without aliasing ``T = (V - W) I`` (``V``: velocity-window transfer, ``I``: interpolation
transfer), the textbook model.  The grid is sampled, though, and the shifted copies
``k + 2 pi l / step`` of the interpolant are not filtered away by ``V = 1`` (radius 0):
there the engine takes the interpolant *at the grid points*, which returns the grid
values exactly, so the true gain is ``1 - W I``-with-aliases, not ``(1 - W) I``.  This
module therefore computes ``T`` numerically through the package's own interpolation
(:func:`~pairs_cl.predictor.grid_coefficients`, :func:`~pairs_cl.predictor.sample_field_numpy`),
velocity average (:func:`~pairs_cl.averaging.velocity_average_numpy`) and weighting
windows (:func:`~pairs_cl.windows.weighting_window`) applied to a sampled sinusoid on a
long 1-D domain; ``aliasing=False`` gives the textbook ``(V - W) I``.  See ``docs/mtf.md``
for the derivation and the check against the engine.

Phase convention: a crest of the sinusoid lies on a vector position that every pass's grid
shares (the grids are centred on the image).  Off the grid's Nyquist wavelength
(``2 * step``) the result does not depend on the phase; at it, this is the crest-sampled
response.

>>> from pairs_cl import preset
>>> from pairs_cl.mtf import method_mtf
>>> r = method_mtf(preset("accurate"), [32, 64, 128])   # doctest: +SKIP
>>> r.final, r.limit, r.stable                           # doctest: +SKIP
"""

from __future__ import annotations

import math
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .averaging import velocity_average_numpy
from .config import PIVConfig, ValidationConfig
from .errors import ConfigError
from .predictor import grid_coefficients, sample_field_numpy
from .windows import Grid, make_grid, weighting_window

__all__ = ["MTFResult", "method_mtf", "measured_response", "plot_mtf", "register"]

#: Extra repetitions of the last pass when none are asked for (the paper's Figure 3).
DEFAULT_ITERATIONS = 10
#: Wavelengths (px) at which ``--measure`` runs the engine (the issue's acceptance set).
MEASURE_WAVELENGTHS = (32.0, 48.0, 64.0, 96.0, 128.0)
_AXES = ("x", "y")


# ---------------------------------------------------------------------------------------
# result


@dataclass(frozen=True)
class MTFResult:
    """The MTF of a method at a set of wavelengths.

    Every array has the wavelengths along its last axis.  Values are signed amplitude
    ratios (measured / true, in phase with the truth): a top-hat window's side lobes give
    negative values.

    Attributes
    ----------
    wavelengths : ndarray (nw,)
        Wavelength of the sinusoidal displacement, px.
    passes : ndarray (n_passes, nw)
        MTF after each configured pass.
    iterations : ndarray (N + 1, nw)
        MTF after 0 .. N extra repetitions of the last pass (row 0 = ``passes[-1]``).
    limit : ndarray (nw,)
        ``W / (1 - T)`` of the repeated last pass: the limit of infinite iterations where
        ``stable``; where not, the iteration diverges and this fixed point is not reached.
    stable : ndarray of bool (nw,)
        ``|T| < 1`` for the repeated last pass.
    correlation : ndarray (n_passes, nw)
        ``W``: transfer function of each pass's normalised correlation weight.
    velocity : ndarray (n_passes, nw)
        ``V``: transfer function of each pass's velocity-averaging window (1 at radius 0).
    interpolation : ndarray (n_passes, nw)
        ``I``: sampling on the previous pass's grid and interpolating to the pixels with
        the predictor interpolation, projected on the sinusoid and averaged over phase
        (pass 0 has no predictor: 0).
    gain : ndarray (n_passes, nw)
        ``T``: the predictor's loop gain of each pass (0 for the first pass).
    repeat_gain : ndarray (nw,)
        ``T`` of the last pass repeated on its own grid.
    aliasing : bool
        Whether ``T`` includes the grid's aliases (the engine's behaviour) or is the
        textbook ``(V - W) I``.
    axis : {'x', 'y'}
        The axis the sinusoid varies along.
    """

    wavelengths: np.ndarray
    passes: np.ndarray
    iterations: np.ndarray
    limit: np.ndarray
    stable: np.ndarray
    correlation: np.ndarray
    velocity: np.ndarray
    interpolation: np.ndarray
    gain: np.ndarray
    repeat_gain: np.ndarray
    aliasing: bool
    axis: str
    config: PIVConfig

    @property
    def final(self) -> np.ndarray:
        """MTF after all passes and all extra iterations (``iterations[-1]``)."""
        return self.iterations[-1]

    def table(self, wavelengths: Sequence[float] | None = None,
              measured: dict[float, float] | None = None) -> str:
        """A plain-text table: wavelength, MTF after each pass, after the extra iterations,
        the limit and its stability (and the measured ratio, where given)."""
        lam = self.wavelengths
        idx = (range(lam.size) if wavelengths is None
               else [int(np.argmin(np.abs(lam - w))) for w in wavelengths])
        n_it = self.iterations.shape[0] - 1
        head = ["lambda px"] + [f"pass {i + 1}" for i in range(self.passes.shape[0])]
        if n_it:
            head.append(f"+{n_it} it")
        head += ["limit", "stable"]
        if measured:
            head.append("measured")
        rows = [head]
        for i in idx:
            row = [f"{lam[i]:.4g}"] + [f"{v:+.3f}" for v in self.passes[:, i]]
            if n_it:
                row.append(f"{self.iterations[-1, i]:+.3f}")
            row += [f"{self.limit[i]:+.3f}", "yes" if self.stable[i] else "NO"]
            if measured:
                m = measured.get(float(lam[i]))
                row.append("" if m is None else f"{m:+.3f}")
            rows.append(row)
        widths = [max(len(r[c]) for r in rows) for c in range(len(head))]
        return "\n".join("  ".join(c.rjust(w) for c, w in zip(r, widths, strict=True))
                         for r in rows)


# ---------------------------------------------------------------------------------------
# the linearised method on a long 1-D domain


def _transposed(config: PIVConfig) -> PIVConfig:
    """The same method with x and y swapped (a sinusoid along y becomes one along x)."""
    passes = tuple(p.replace(window=tuple(p.window[::-1]), step=tuple(p.step[::-1]))
                   for p in config.passes)
    return config.replace(passes=passes)


@dataclass(frozen=True)
class _Pass:
    window: tuple[int, int]
    step: tuple[int, int]
    weight: np.ndarray  # marginal of the effective correlation weight along x, normalised
    vkind: str
    vradius: int
    sigma: float


def _passes(config: PIVConfig) -> list[_Pass]:
    sigma = config.correlation.gaussian_sigma
    out = []
    for i, p in enumerate(config.passes):
        w2 = weighting_window(config.pass_weighting(i), p.window, sigma=sigma)
        # the field varies along x only, so the 2-D weighted average is the average with
        # the weight's marginal along x (the 1-D cut itself for a separable window)
        wx = w2.sum(axis=0)
        if not wx.sum() > 0:
            raise ConfigError(f"pass {i + 1}: weighting window {config.pass_weighting(i)!r} "
                              f"of {p.window} px has no positive weight")
        vkind, vr = config.pass_velocity_window(i)
        out.append(_Pass(p.window, p.step, wx / wx.sum(), vkind, int(vr), sigma))
    return out


class _Domain:
    """A 1-D row of ``length`` px (pixel centres 0 .. length-1) holding the grids that the
    engine makes for an image ``image_size`` px long, continued to the right: the length
    is ``image_size`` plus a multiple of every step, so that :func:`make_grid` places each
    pass's grid where it is in the image.  ``xc``, the crest of the model's sinusoid, is
    the last pass's vector nearest the image's centre (as in :func:`measured_response`)."""

    def __init__(self, needed: float, passes: list[_Pass], image_size: int):
        period = math.lcm(*(p.step[1] for p in passes))
        extra = max(0, int(math.ceil((needed - image_size) / period)))
        self.length = int(image_size + extra * period)
        self.x = np.arange(self.length, dtype=np.float64)
        self.passes = passes
        last = self.grid(passes[-1])
        centre = (image_size - 1) / 2.0
        self.xc = float(last.x[int(np.argmin(np.abs(last.x - centre)))])

    def grid(self, p: _Pass, *, rows: int = 2, y0: int = 0, height: int | None = None) -> Grid:
        """The pass's grid (``rows`` rows of vectors from ``y0``) over the row."""
        wh, ww = p.window
        sy, sx = p.step
        g = make_grid((wh, self.length), (wh, ww), (sy, sx))
        h = height if height is not None else y0 + wh + sy * (rows - 1)
        return Grid((h, self.length), (wh, ww), (sy, sx), rows, g.nx, y0, g.x0)

    def interior(self, g: Grid, margin: float) -> np.ndarray:
        return (g.x >= margin) & (g.x <= self.length - 1 - margin)


def _project(x: np.ndarray, values: np.ndarray, k: float, xc: float) -> tuple[float, float]:
    """(in-phase, quadrature) amplitude of ``values`` at ``x`` on cos/sin(k (x - xc)),
    by least squares with a Hann taper (which keeps other frequencies from leaking in)."""
    n = x.size
    taper = np.sin(np.pi * (np.arange(n) + 0.5) / n) ** 2
    sw = np.sqrt(taper)
    ph = k * (x - xc)
    a = np.stack([np.cos(ph), np.sin(ph)], axis=1) * sw[:, None]
    sol, *_ = np.linalg.lstsq(a, values * sw, rcond=1e-8)
    return float(sol[0]), float(sol[1])


def _interpolant(dom: _Domain, old: Grid, samples: np.ndarray, kind: str):
    """Coefficients of the grid field (two identical rows) and its values at every pixel
    of the row through the grid's first vector row."""
    vals = np.repeat(samples[None, :], old.ny, axis=0)
    coef = grid_coefficients(vals, kind)
    dense = sample_field_numpy(old, coef, kind, dom.x, np.full(dom.length, old.y[0]))
    return coef, dense


def _correlation_average(dense: np.ndarray, g: Grid, p: _Pass) -> np.ndarray:
    """The correlation-weighted average of a field along x over every window of ``g``."""
    idx = g.x0 + g.step[1] * np.arange(g.nx)[:, None] + np.arange(p.window[1])[None, :]
    return dense[idx] @ p.weight


def _velocity_average(dom: _Domain, dense: np.ndarray, p: _Pass, new: Grid,
                      old: Grid | None = None, coef=None, kind: str | None = None):
    """The velocity-averaged predictor at the vectors of ``new`` (radius 0: the
    interpolant itself at the vectors, as the engine does)."""
    if p.vradius == 0:
        if old is None:  # a field given at the pixels: its value at the vectors
            return np.interp(new.x, dom.x, dense)
        return sample_field_numpy(old, coef, kind, new.x, np.full(new.nx, old.y[0]))
    r = p.vradius
    # one row of vectors with all the rows of the velocity window inside the array (the
    # field is constant along y, so the y weights cancel)
    vg = dom.grid(p, rows=1, y0=r + 1, height=p.window[0] + 2 * r + 2)
    plane = np.broadcast_to(dense, (vg.image_shape[0], dom.length))
    return velocity_average_numpy(plane, vg, r, p.vkind, p.sigma)[0]


def _pass_terms(dom: _Domain, k: float, prev: _Pass | None, p: _Pass, kind: str,
                margin: float) -> tuple[float, float, float, float]:
    """(W, V, I, T) of pass ``p`` following ``prev`` at wavenumber ``k``."""
    new = dom.grid(p)
    inner = dom.interior(new, margin)
    xs = new.x[inner]
    # W: the exact transfer function of the pixel-sampled weight (symmetric)
    offs = np.arange(p.window[1]) - (p.window[1] - 1) / 2.0
    w_k = float(p.weight @ np.cos(k * offs))
    # V: the velocity window applied to the sinusoid itself
    wave = np.cos(k * (dom.x - dom.xc))
    if p.vradius == 0:
        v_k = 1.0
    else:
        v_k = _project(xs, _velocity_average(dom, wave, p, new)[inner], k, dom.xc)[0]
    if prev is None:
        return w_k, v_k, 0.0, 0.0
    old = dom.grid(prev)
    # I: interpolation of the grid samples, in-phase part averaged over the phase
    pix = (dom.x >= margin) & (dom.x <= dom.length - 1 - margin)
    i_parts = []
    for shift in (0.0, -0.5 * np.pi):  # cos and sin samples: the two quadratures
        samples = np.cos(k * (old.x - dom.xc) + shift)
        _, dense = _interpolant(dom, old, samples, kind)
        ip, q = _project(dom.x[pix], dense[pix], k, dom.xc)
        i_parts.append(ip if shift == 0.0 else q)
    i_k = 0.5 * (i_parts[0] + i_parts[1])
    # T: the whole predictor path, crest on the common vector xc
    coef, dense = _interpolant(dom, old, np.cos(k * (old.x - dom.xc)), kind)
    out = (_velocity_average(dom, dense, p, new, old, coef, kind)
           - _correlation_average(dense, new, p))
    t_k = _project(xs, out[inner], k, dom.xc)[0]
    return w_k, v_k, i_k, t_k


def _needed(wavelength: float, margin: float) -> float:
    """The domain length that holds the margins and at least 8 wavelengths (1024 px)."""
    return 2 * margin + max(8.0 * wavelength, 1024.0)


def _as_wavelengths(wavelengths) -> np.ndarray:
    lam = np.atleast_1d(np.asarray(wavelengths, dtype=np.float64))
    if lam.ndim != 1 or lam.size == 0:
        raise ConfigError("wavelengths must be a non-empty 1-D sequence of px; "
                          f"got {wavelengths!r}")
    if not np.all(np.isfinite(lam)) or np.any(lam <= 2.0):
        raise ConfigError("wavelengths must be finite and longer than 2 px (the pixel "
                          f"Nyquist wavelength); got {lam.tolist()!r}")
    return lam


def method_mtf(config: PIVConfig, wavelengths, *, iterations: int | None = None,
               axis: str = "x", image_size: int = 1024, aliasing: bool = True) -> MTFResult:
    """The modulation transfer function of a configured method.

    Parameters
    ----------
    config : PIVConfig
        The method (passes, weighting windows, velocity windows, predictor interpolation).
    wavelengths : array_like (nw,)
        Wavelengths of the sinusoidal displacement, px (> 2).
    iterations : int, optional
        Extra repetitions N of the last pass to report (``result.iterations`` holds
        0 .. N); default 10, as in the paper's Figure 3.
    axis : {'x', 'y'}
        Axis along which the displacement varies (windows and steps of that axis count).
    image_size : int
        Extent of the image along ``axis``, px (default 1024).  The engine centres each
        pass's grid on the image, so the size sets how the grids of the passes lie
        relative to each other (and to the sinusoid's crest, on the last pass's vector
        nearest the image centre); it matters where a pass's step does not divide the
        next one's (e.g. a 64/32 pass followed by 32/32) or near a grid's Nyquist
        wavelength.
    aliasing : bool
        True (default): the predictor's loop gain includes the grid's aliases, as the
        engine has them; False: the textbook product ``(V - W) I``.

    Returns
    -------
    MTFResult
    """
    if not isinstance(config, PIVConfig):
        raise ConfigError(f"config must be a PIVConfig; got {type(config).__name__}")
    if axis not in _AXES:
        raise ConfigError(f"axis must be one of 'x', 'y'; got {axis!r}")
    n_it = DEFAULT_ITERATIONS if iterations is None else iterations
    if isinstance(n_it, bool) or not isinstance(n_it, (int, np.integer)) or n_it < 0:
        raise ConfigError(f"iterations must be an integer >= 0; got {iterations!r}")
    n_it = int(n_it)
    lam = _as_wavelengths(wavelengths)
    cfg = _transposed(config) if axis == "y" else config
    passes = _passes(cfg)
    big = max(p.window[1] for p in passes)
    if isinstance(image_size, bool) or not isinstance(image_size, (int, np.integer)) \
            or image_size < big:
        raise ConfigError(f"image_size must be an integer of at least the largest window "
                          f"({big} px); got {image_size!r}")
    size = int(image_size)
    kind = cfg.deformation.predictor_interpolation
    big_w = max(p.window[1] for p in passes)
    big_s = max(p.step[1] for p in passes)
    big_r = max(p.vradius for p in passes)
    # edge effects of one application (prefilter transient, interpolation support, window,
    # velocity window) stay within this margin of the domain's ends
    margin = 16 * big_s + big_w + 2 * big_r + 8
    npass = len(passes)
    w_arr, v_arr, i_arr, t_arr = (np.zeros((npass, lam.size)) for _ in range(4))
    t_rep = np.zeros(lam.size)
    for j, wl in enumerate(lam):
        k = 2.0 * np.pi / wl
        dom = _Domain(_needed(wl, margin), passes, size)
        for n, p in enumerate(passes):
            prev = passes[n - 1] if n else None
            w_arr[n, j], v_arr[n, j], i_arr[n, j], t_arr[n, j] = _pass_terms(
                dom, k, prev, p, kind, margin)
        t_rep[j] = _pass_terms(dom, k, passes[-1], passes[-1], kind, margin)[3]
    if not aliasing:
        t_arr = (v_arr - w_arr) * i_arr
        t_arr[0] = 0.0
        t_rep = (v_arr[-1] - w_arr[-1]) * _repeat_interpolation(passes[-1], lam, kind, margin, size)
    m = np.zeros((npass, lam.size))
    m[0] = w_arr[0]
    for n in range(1, npass):
        m[n] = w_arr[n] + t_arr[n] * m[n - 1]
    its = np.zeros((n_it + 1, lam.size))
    its[0] = m[-1]
    for n in range(1, n_it + 1):
        its[n] = w_arr[-1] + t_rep * its[n - 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        limit = w_arr[-1] / (1.0 - t_rep)
    return MTFResult(lam, m, its, limit, np.abs(t_rep) < 1.0, w_arr, v_arr, i_arr, t_arr,
                     t_rep, bool(aliasing), axis, config)


def _repeat_interpolation(p: _Pass, lam, kind, margin, size) -> np.ndarray:
    """``I`` of the last grid onto itself (for the textbook gain of the repeated pass)."""
    out = np.zeros(lam.size)
    for j, wl in enumerate(lam):
        dom = _Domain(_needed(wl, margin), [p], size)
        out[j] = _pass_terms(dom, 2.0 * np.pi / wl, p, p, kind, margin)[2]
    return out


# ---------------------------------------------------------------------------------------
# the engine's response


def _final_grid_crest(engine, shape, axis: str) -> float:
    g = engine.grids(shape)[-1]
    pos = g.x if axis == "x" else g.y
    centre = (shape[1] - 1) / 2.0 if axis == "x" else (shape[0] - 1) / 2.0
    return float(pos[int(np.argmin(np.abs(pos - centre)))])


def _measure(config: PIVConfig, wavelength: float, *, amplitude: float, shape, seed: int,
             axis: str, margin: float | None, backend: str, runtime) -> dict[str, Any]:
    from . import synthetic
    from .engine import Engine

    if axis not in _AXES:
        raise ConfigError(f"axis must be one of 'x', 'y'; got {axis!r}")
    wl = float(_as_wavelengths([wavelength])[0])
    shape = (int(shape[0]), int(shape[1]))
    engine = Engine(config, backend=backend, runtime=runtime)
    k = 2.0 * np.pi / wl
    xc = _final_grid_crest(engine, shape, axis)
    # sin(k s + phase) = cos(k (s - xc)): a crest on the middle vector, as in the model
    field = synthetic.Sinusoidal(amplitude, wl, phase=0.5 * np.pi - k * xc, axis=axis)
    pair = synthetic.make_pair(shape, field, seed=seed)
    ds = engine.process(pair.frame_a, pair.frame_b)
    if axis == "x":
        pos, comp, extent = ds.x.values, ds.v.values, shape[1]
        flags = ds.flags.values
    else:
        pos, comp, extent = ds.y.values, ds.u.values.T, shape[0]
        flags = ds.flags.values.T
    if margin is None:
        margin = sum(max(p.window) for p in config.passes[-2:]) * 1.5
    inner = (pos >= margin) & (pos <= extent - 1 - margin)
    if inner.sum() < 3:
        raise ConfigError(f"the image ({shape[0]}x{shape[1]} px) leaves fewer than 3 vectors "
                          f"{margin:g} px from its edges along {axis}; use a larger shape")
    s = np.repeat(pos[inner][None, :], comp.shape[0], axis=0).ravel()
    vals = comp[:, inner].ravel()
    ph = k * (s - xc)
    a = np.stack([np.cos(ph), np.sin(ph)], axis=1)
    sol, *_ = np.linalg.lstsq(a, vals, rcond=1e-8)
    return {"ratio": float(sol[0] / amplitude), "quadrature": float(sol[1] / amplitude),
            "vectors": int(vals.size),
            "replaced": int(np.count_nonzero(flags[:, inner] & 4))}


def measured_response(config: PIVConfig, wavelength: float, *, amplitude: float = 2.0,
                      shape=(256, 1024), seed: int = 0, axis: str = "x",
                      margin: float | None = None, backend: str = "opencl",
                      runtime=None) -> float:
    """The engine's amplitude ratio for a sinusoidal displacement of ``wavelength`` px.

    Renders ``synthetic.make_pair(shape, synthetic.Sinusoidal(amplitude, wavelength, ...),
    seed=seed)`` with a crest on the middle vector of the last pass (the model's phase),
    processes it with ``Engine(config)`` and fits ``a cos + b sin`` of the known phase to
    the measured component over the vectors at least ``margin`` px from the edges (default
    1.5 times the sum of the last two passes' windows); returns ``a / amplitude``.

    Parameters
    ----------
    config : PIVConfig
    wavelength : float
        px.
    amplitude : float
        Of the displacement, px.
    shape : (int, int)
        Image (height, width), px; make it long along ``axis``.
    seed : int
        Of the synthetic pair.
    axis : {'x', 'y'}
        ``'x'``: ``v`` varies along x; ``'y'``: ``u`` varies along y.
    backend, runtime
        Passed to :class:`~pairs_cl.engine.Engine`.

    Notes
    -----
    The MTF is that of the linear method: vector validation is not part of it.  The
    normalised median test rejects the crests of a clean sinusoid (there the neighbours'
    residual median is ~0), so compare with a configuration whose validation is off
    (``config.replace(validation=ValidationConfig(method='none'))``); see ``docs/mtf.md``.
    """
    return _measure(config, wavelength, amplitude=amplitude, shape=shape, seed=seed,
                    axis=axis, margin=margin, backend=backend, runtime=runtime)["ratio"]


def without_validation(config: PIVConfig) -> PIVConfig:
    """``config`` with the vector validation switched off (the MTF's linear method)."""
    return config.replace(validation=ValidationConfig(method="none"))


# ---------------------------------------------------------------------------------------
# figure


def _runs(mask: np.ndarray):
    """(start, stop) index pairs of the runs of True in ``mask``."""
    edges = np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(int), [0]])))
    return list(zip(edges[::2], edges[1::2] - 1, strict=True))


def plot_mtf(result: MTFResult, path, *, measured: dict[float, float] | None = None,
             title: str | None = None) -> Path:
    """Write a figure of ``result``: MTF against wavelength (log axis), one curve per extra
    iteration of the last pass (0 .. N), the limit of infinite iterations, the wavelengths
    where that iteration is unstable shaded, and ``measured`` ratios (wavelength -> ratio)
    as points.  Returns the path written."""
    import matplotlib
    from matplotlib.figure import Figure

    lam = result.wavelengths
    order = np.argsort(lam)
    lam = lam[order]
    fig = Figure(figsize=(7.0, 4.4), dpi=120)  # no pyplot: an embedding GUI keeps its state
    ax = fig.subplots()
    n_it = result.iterations.shape[0]
    cmap = matplotlib.colormaps["viridis"]
    for i in range(n_it):
        ax.semilogx(lam, result.iterations[i, order], color=cmap(i / max(n_it - 1, 1)),
                    lw=1.0, label=f"iteration {i}" if i in (0, n_it - 1) else None)
    stable = result.stable[order]
    lim = np.where(stable, result.limit[order], np.nan)
    ax.semilogx(lam, lim, "k--", lw=1.8, label="limit (infinite iterations)")
    first = True
    for a, b in _runs(~stable):
        lo = lam[a] if a == 0 else np.sqrt(lam[a - 1] * lam[a])
        hi = lam[b] if b == lam.size - 1 else np.sqrt(lam[b] * lam[b + 1])
        ax.axvspan(lo, hi, color="tab:red", alpha=0.15, lw=0,
                   label="unstable iteration" if first else None)
        first = False
    if measured:
        mx = np.array(sorted(measured), float)
        ax.plot(mx, [measured[w] for w in mx], "o", mfc="none", mec="tab:red", ms=7,
                label="engine (measured)")
    ax.axhline(1.0, color="0.6", lw=0.6)
    ax.axhline(0.0, color="0.6", lw=0.6)
    ax.set_xlabel("wavelength (px)")
    ax.set_ylabel("MTF (amplitude ratio)")
    lo, hi = np.nanmin(result.iterations), np.nanmax(result.iterations)
    ax.set_ylim(min(-0.2, lo - 0.05), max(1.1, min(hi, 2.0) + 0.05))
    ax.set_xlim(lam[0], lam[-1])
    ax.set_title(title or _describe(result.config), fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path)
    return path


def _describe(config: PIVConfig) -> str:
    last = config.passes[-1]
    vk, vr = config.pass_velocity_window(len(config.passes) - 1)
    return (f"{len(config.passes)} passes, last {last.window[1]} px "
            f"{config.pass_weighting(len(config.passes) - 1)} step {last.step[1]} px, "
            f"velocity {vk} r={vr} px, predictor {config.deformation.predictor_interpolation}")


# ---------------------------------------------------------------------------------------
# command line


def _parse_wavelengths(text: str | None, config: PIVConfig) -> np.ndarray:
    if text is None:
        last = config.passes[-1]
        return np.geomspace(max(4.0, 2.0 * min(last.step)), 64.0 * max(last.window), 121)
    try:
        if ":" in text:
            a, b, n = text.split(":")
            lo, hi, count = float(a), float(b), int(n)
            if not (0 < lo < hi) or count < 2:
                raise ValueError
            return np.geomspace(lo, hi, count)
        return np.array([float(t) for t in text.split(",") if t.strip()], float)
    except ValueError:
        raise ConfigError(f"--wavelengths must be a comma list (e.g. 32,64,128) or "
                          f"START:STOP:COUNT, log-spaced (e.g. 8:1024:100); got {text!r}") from None


def _parse_count(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        n = -1
    if n < 0:
        raise ConfigError(f"--iterations must be an integer >= 0; got {text!r}")
    return n


def _cmd_mtf(args) -> int:
    from .cli import config_from_args
    from .cli_experiment import check_plot_path

    check_plot_path(args.output, force=args.force, option="-o")  # before the work
    config = config_from_args(args)
    n_it = _parse_count(args.iterations)
    lam = _parse_wavelengths(args.wavelengths, config)
    measured: dict[float, float] = {}
    extra: list[float] = []
    if args.measure is not None:
        extra = [float(w) for w in _parse_wavelengths(args.measure, config)]
        lam = np.unique(np.concatenate([lam, extra]))
    result = method_mtf(config, lam, iterations=n_it)
    if extra:
        mcfg = config if args.keep_validation else without_validation(config)
        runtime = None
        if args.backend == "opencl":  # one runtime: the kernels are built once
            from .runtime import Runtime

            runtime = Runtime()
        for w in extra:
            measured[w] = _measure(mcfg, w, amplitude=2.0, shape=(256, 1024), seed=args.seed,
                                   axis="x", margin=None, backend=args.backend,
                                   runtime=runtime)["ratio"]
    path = plot_mtf(result, args.output, measured=measured or None)
    if not args.quiet:
        shown = extra or (lam if lam.size <= 16 else
                          np.unique(result.wavelengths[np.linspace(0, lam.size - 1, 12)
                                                       .round().astype(int)]))
        print(result.table(shown, measured or None))
        print(f"wrote {path}")
    return 0


def register(subparsers) -> None:
    """Add the ``mtf`` subcommand to the ``pairs-cl`` command line."""
    p = subparsers.add_parser(
        "mtf", help="modulation transfer function of a method (plot and table)",
        description="Compute the MTF of a method for sinusoidal displacements: after each "
                    "pass, after N extra iterations of the last pass, and the limit of "
                    "infinite iterations with its stability.")
    from .cli import add_config_arguments

    add_config_arguments(p, "accurate")
    p.add_argument("-o", "--output", default="mtf.png", help="figure to write (default mtf.png)")
    p.add_argument("--force", action="store_true",
                   help="replace an existing file that matplotlib did not make")
    p.add_argument("--iterations", default=str(DEFAULT_ITERATIONS), metavar="N",
                   help=f"extra iterations of the last pass (default {DEFAULT_ITERATIONS})")
    p.add_argument("--wavelengths", metavar="LIST",
                   help="px: a comma list, or START:STOP:COUNT log-spaced (default from twice "
                        "the last step to 64 windows)")
    p.add_argument("--measure", nargs="?", metavar="LIST",
                   const=",".join(f"{w:g}" for w in MEASURE_WAVELENGTHS),
                   help="also run the engine on synthetic sinusoids at these wavelengths "
                        "(default 32,48,64,96,128) and overlay the measured ratios")
    p.add_argument("--keep-validation", action="store_true",
                   help="measure with the configuration's vector validation (default: off, "
                        "the MTF being that of the linear method)")
    p.add_argument("--seed", type=int, default=0, help="of the synthetic pairs (default 0)")
    p.add_argument("--backend", default="opencl", choices=("opencl", "numpy"))
    p.add_argument("-q", "--quiet", action="store_true", help="print nothing but errors")
    p.set_defaults(func=_cmd_mtf)


if __name__ == "__main__":  # pragma: no cover
    from .cli import main

    sys.exit(main(["mtf", *sys.argv[1:]]))
