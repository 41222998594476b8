"""Where the error that survives the final Wiener filter lies in wavenumber (a diagnosis).

    python bench/uncertainty_fields.py --cache DIR --preset accurate --sizes 512 1024 --seeds 1
    python bench/uncertainty_spectrum.py --cache DIR [--sizes 512 1024] [--seed 1]

For each kept pair (bench/uncertainty_fields.py) of the filtered ``accurate`` method it
prints, over the interior fluid vectors:

- ``measured``: the filtered field's mean square error over the unfiltered one's (truth);
- ``r``: the mean of :func:`pairs_cl.uncertainty.filter_variance_factor` as the method
  computes it (the field's power capped at the filter's noise floor N);
- ``r_true``: the same propagation with the spectrum of the true unfiltered error
  (u and v, 3x3-averaged) in place of the capped power: what ``r`` would be if the
  error's spectrum were known;
- the true error's mean power over N in bands of DCT index / size (max over the axes),
  and the filter's mean gain in the same bands.

It needs the truth, so it is a bench, not part of the method.
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

import numpy as np
from scipy import fft, ndimage
from uncertainty_fit import field_of

from pairs_cl import synthetic, uncertainty

BANDS = ((0.0, 0.05), (0.05, 0.1), (0.1, 0.25), (0.25, 0.5), (0.5, 1.01))


def row(path: Path, size: int) -> str:
    with np.load(path) as zf:
        z = dict(zf)
    d = field_of(z, "accurate", size).denoised
    m = z["inside"]
    raw = [z["raw_u"] - z["tu"], z["raw_v"] - z["tv"]]
    fil = [z["u"] - z["tu"], z["v"] - z["tv"]]
    measured = (np.mean([np.mean(e[m] ** 2) for e in fil])
                / np.mean([np.mean(e[m] ** 2) for e in raw]))
    spec = 0.5 * sum(fft.dctn(e, norm="ortho") ** 2 for e in raw)
    true = dataclasses.replace(d, power=ndimage.uniform_filter(spec, 3, mode="nearest"),
                               noise=np.inf)
    r = uncertainty.filter_variance_factor(d)[m].mean()
    r_true = uncertainty.filter_variance_factor(true)[m].mean()
    ny, nx = spec.shape
    ky, kx = np.mgrid[0:ny, 0:nx]
    k = np.maximum(ky / ny, kx / nx)
    sel = [(k >= a) & (k < b) for a, b in BANDS]
    s_n = " ".join(f"{spec[s].mean() / d.noise**2:6.2f}" for s in sel)
    gain = " ".join(f"{d.gain[s].mean():4.2f}" for s in sel)
    return f"{measured:8.3f} {r:6.3f} {r_true:6.3f} | {s_n} | {gain}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cache", type=Path, required=True)
    ap.add_argument("--sizes", type=int, nargs="+", default=[512, 1024])
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    bands = " ".join(f"{a:g}-{b:g}" for a, b in BANDS)
    print(f"condition size measured r r_true | error power / N in {bands} | gain")
    for name in synthetic.CONDITIONS:
        for size in args.sizes:
            path = args.cache / f"accurate-{size}-{name}-{args.seed}.npz"
            print(f"{name:20s} {size:5d} {row(path, size)}", flush=True)


if __name__ == "__main__":
    main()
