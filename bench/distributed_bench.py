"""Pairs per second of a sequence on a Dask LocalCluster of 1 and 2 workers against the
in-process ``process_sequence``, and the overhead per pair.

    python bench/distributed_bench.py --size 512 --pairs 12 --preset fast

Each run writes its own store; the cluster's workers are started and warmed (one pair
each, kernels built) before the timed run, so the numbers are steady-state.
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
    ap.add_argument("--size", type=int, default=512)
    ap.add_argument("--pairs", type=int, default=12)
    ap.add_argument("--preset", default="fast")
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    args = ap.parse_args(argv)

    import logging

    from distributed import Client, LocalCluster

    import pairs_cl
    from pairs_cl import synthetic
    from pairs_cl.batch import process_sequence
    from pairs_cl.distributed import process_sequence_distributed
    from pairs_cl.sequence import from_patterns

    logging.getLogger("distributed").setLevel(logging.ERROR)
    print(f"load average {os.getloadavg()}; {args.pairs} pairs of {args.size}x{args.size} px, "
          f"preset {args.preset}", flush=True)
    cfg = pairs_cl.preset(args.preset)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        field = synthetic.Uniform(2.3, -1.1)
        for k in range(args.pairs + 2):
            pair = synthetic.make_pair((args.size, args.size), field, seed=k)
            tifffile.imwrite(tmp / f"p{k:04d}_a.tif", pair.frame_a.astype(np.uint16))
            tifffile.imwrite(tmp / f"p{k:04d}_b.tif", pair.frame_b.astype(np.uint16))
        seq = from_patterns(f"{tmp}/p*_a.tif", f"{tmp}/p*_b.tif").check()
        warm, timed = seq.select(0, 2), seq.select(2)
        engine = pairs_cl.Engine(cfg)
        process_sequence(warm, tmp / "warm.zarr", config=cfg, engine=engine)
        rep = process_sequence(timed, tmp / "local.zarr", config=cfg, engine=engine)
        local = rep.seconds / rep.written
        print(f"in-process:  {rep.pairs_per_second:6.2f} pairs/s ({local * 1e3:.0f} ms/pair)",
              flush=True)
        for n in args.workers:
            with LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                              host="127.0.0.1", dashboard_address="127.0.0.1:0",
                              silence_logs=logging.ERROR) as cluster, Client(cluster) as client:
                t0 = time.perf_counter()
                process_sequence_distributed(warm, tmp / f"warm{n}.zarr", config=cfg,
                                             client=client)
                client.run(lambda: None)
                startup = time.perf_counter() - t0
                rep = process_sequence_distributed(timed, tmp / f"d{n}.zarr", config=cfg,
                                                   client=client)
                per = rep.seconds / rep.written
                print(f"{n} worker(s): {rep.pairs_per_second:6.2f} pairs/s ({per * 1e3:.0f} "
                      f"ms/pair, {(per - local) * 1e3:+.0f} ms/pair over in-process; warm-up "
                      f"{startup:.1f} s)", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
