"""Pairs per second of a sequence: ``process_sequence`` (reader thread, Zarr store) against
a plain serial loop (read, process, no store) on the same warm engine.

    python bench/sequence_bench.py --size 1024 --pairs 8 --presets fast accurate

Writes ``--pairs`` synthetic 16-bit TIFF pairs (a Lamb-Oseen vortex) to a temporary folder,
warms each preset's engine on one pair, then times both ways over all pairs. Prints one
line per preset and way, and the load average before the run (the machine may be shared).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402
import tifffile  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=1024)
    ap.add_argument("--pairs", type=int, default=8)
    ap.add_argument("--presets", nargs="+", default=["fast", "accurate"])
    args = ap.parse_args(argv)

    import pairs_cl
    from pairs_cl import synthetic
    from pairs_cl.batch import process_sequence
    from pairs_cl.sequence import from_patterns, read_frame

    print(f"load average {os.getloadavg()}; {args.pairs} pairs of {args.size}x{args.size} px",
          flush=True)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        field = synthetic.LambOseenVortex((args.size / 2, args.size / 2), args.size / 16, 8.0)
        for k in range(args.pairs):
            pair = synthetic.make_pair((args.size, args.size), field, seed=k)
            tifffile.imwrite(tmp / f"p{k:04d}_a.tif",
                             np.clip(pair.frame_a, 0, 65535).astype(np.uint16))
            tifffile.imwrite(tmp / f"p{k:04d}_b.tif",
                             np.clip(pair.frame_b, 0, 65535).astype(np.uint16))
        seq = from_patterns(f"{tmp}/p*_a.tif", f"{tmp}/p*_b.tif").check()
        for name in args.presets:
            cfg = pairs_cl.preset(name)
            engine = pairs_cl.Engine(cfg)
            engine.process(read_frame(seq[0].a), read_frame(seq[0].b))  # warm
            t0 = time.perf_counter()
            for p in seq:
                engine.process(read_frame(p.a), read_frame(p.b))
            serial = time.perf_counter() - t0
            rep = process_sequence(seq, tmp / f"{name}.zarr", config=cfg, engine=engine)
            print(f"{name:10s} serial loop (read + process, no store): "
                  f"{len(seq) / serial:6.2f} pairs/s", flush=True)
            print(f"{name:10s} process_sequence (reader thread, hashes, Zarr store): "
                  f"{rep.pairs_per_second:6.2f} pairs/s (engine {rep.compute_seconds:.2f} s "
                  f"of {rep.seconds:.2f} s)", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
