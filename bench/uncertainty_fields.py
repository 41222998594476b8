"""Keep what the per-vector uncertainty is made of, pair by pair, for a refit.

    python bench/uncertainty_fields.py --cache DIR [--preset accurate] [--size 512]
                                       [--seeds 1 2] [--conditions ...]

For each condition of :data:`pairs_cl.synthetic.CONDITIONS`, size and seed it processes
the pair with the preset and the uncertainty on and writes ``DIR/PRESET-SIZE-NAME-SEED.npz``:
the last pass's correlation statistics, the effective particle count per window (where
the engine counted frame A's particle images), the final and (where the final filter ran) the
unfiltered field, the filter's gains, power, floor and kept vectors, the peak heights and
ratios, the truth at the vectors and the interior fluid mask (40 px from the border).
``bench/uncertainty_fit.py`` makes them itself (:func:`keep_all`) and fits the
calibration on them.

A name ``ind:ROW`` is row ROW of ``bench/independent_images.py`` (the images of the
independent renderer, ``tests/independent_render.py``): its interior mask leaves out the
vectors the engine rejected, as ``bench/independent_uncertainty.py`` does (there is no
solid body; a rejected vector's value is a replacement, not a measurement).
"""

from __future__ import annotations

import argparse
import itertools
import sys
import time
import warnings
from pathlib import Path

import numpy as np

import pairs_cl
from pairs_cl import synthetic, uncertainty
from pairs_cl.errors import QualityWarning
from pairs_cl.validation import rejected

MARGIN = 40
#: the prefix of a condition name that is a row of bench/independent_images.py
INDEPENDENT = "ind:"


def _pair(name: str, size: int, seed: int):
    """The pair of a condition (pairs_cl.synthetic) or of an independent row (``ind:ROW``)
    and its fluid mask at points (x, y)."""
    if not name.startswith(INDEPENDENT):
        pair = synthetic.condition_pair(name, (size, size), seed=seed)
        return pair, pair.fluid_at
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    import independent_images as ii

    pair = ii.ir.render_pair(ii.scene(name[len(INDEPENDENT):], size), seed=seed)
    return pair, lambda x, y: np.ones(np.shape(x), bool)


def fields(name: str, size: int, seed: int, engine) -> dict:
    seen = {}
    real = uncertainty.vector_sigma

    def spy(field, config=None):
        seen["field"] = field
        return real(field, config)

    uncertainty.vector_sigma = spy
    try:
        pair, fluid_at = _pair(name, size, seed)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", QualityWarning)
            ds = engine.process(pair.frame_a, pair.frame_b)
    finally:
        uncertainty.vector_sigma = real
    f = seen["field"]
    yy, xx = np.meshgrid(ds.y.values, ds.x.values, indexing="ij")
    tu, tv = pair.truth(xx, yy)
    inside = ((xx >= MARGIN) & (xx <= size - 1 - MARGIN) & (yy >= MARGIN)
              & (yy <= size - 1 - MARGIN) & fluid_at(xx, yy))
    if name.startswith(INDEPENDENT):
        inside &= ~rejected(ds.flags.values)
    out = {"stats": f.stats, "u": f.u, "v": f.v, "tu": tu, "tv": tv, "inside": inside,
           "ratio": f.peaks.ratio.reshape(f.grid.shape),
           "height": f.peaks.height.reshape(f.grid.shape),
           "u_std": ds.u_std.values, "v_std": ds.v_std.values}
    if getattr(f, "seeding", None) is not None:
        out["smoothing"] = f.seeding
    if getattr(f, "counts", None) is not None:
        out["counts"] = f.counts
    d = getattr(f, "denoised", None)
    if d is not None and d.gain is not None and f.unfiltered is not None:
        out.update(raw_u=f.unfiltered[0], raw_v=f.unfiltered[1], gain=d.gain, power=d.power,
                   noise=np.float64(d.noise),
                   kept=d.kept if d.kept is not None else np.zeros(f.grid.shape, bool))
    return out


def keep_all(cache: Path, preset: str, sizes, seeds, conditions) -> int:
    """Keep every (size, seed, condition) pair not yet under ``cache``; the number made."""
    cfg = pairs_cl.preset(preset)
    eng = pairs_cl.Engine(cfg.replace(correlation=cfg.correlation.replace(
        uncertainty="statistics")))
    cache.mkdir(parents=True, exist_ok=True)
    made = 0
    for size, seed, name in itertools.product(sizes, seeds, conditions):
        path = cache / f"{preset}-{size}-{name}-{seed}.npz"
        if path.exists():
            continue
        t = time.perf_counter()
        data = fields(name, size, seed, eng)
        tmp = path.with_suffix(".tmp.npz")
        np.savez_compressed(tmp, **data)
        tmp.replace(path)
        made += 1
        print(f"{path.name} {time.perf_counter() - t:.1f} s", flush=True)
    return made


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cache", type=Path, required=True)
    ap.add_argument("--preset", default="accurate")
    ap.add_argument("--sizes", type=int, nargs="+", default=[512])
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--conditions", nargs="+", default=list(synthetic.CONDITIONS))
    args = ap.parse_args()
    keep_all(args.cache, args.preset, args.sizes, args.seeds, args.conditions)


if __name__ == "__main__":
    main()
