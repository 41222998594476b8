"""Pairs per second of a daemon batch job on the daemon's own engine against the same job
sent to a Dask LocalCluster of 1 and 2 workers (submit_request's ``dask``).

    python bench/daemon_dask_bench.py --size 512 --pairs 12 --preset fast

The daemon runs in this process (the real OpenCL engine); each configuration first runs
a warm-up job of 2 pairs (kernels built, workers' engines made), then the timed job. The
time is from submit to the job's end, as ``pairs-cl submit --wait`` sees it.
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import tifffile  # noqa: E402


def _job(c, pairs, config, dask=None):
    t0 = time.perf_counter()
    job = c.submit(pairs, config=config, dask=dask)
    summary = c.wait(job, timeout=600)
    assert summary["state"] == "done" and not summary["pairs_failed"], summary
    return time.perf_counter() - t0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=512)
    ap.add_argument("--pairs", type=int, default=12)
    ap.add_argument("--preset", default="fast")
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    args = ap.parse_args(argv)

    from distributed import LocalCluster

    from pairs_cl import synthetic
    from pairs_cl.daemon import Client
    from pairs_cl.daemon.server import Server

    logging.getLogger("distributed").setLevel(logging.ERROR)
    print(f"load average {os.getloadavg()}; {args.pairs} pairs of {args.size}x{args.size} px, "
          f"preset {args.preset}", flush=True)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        data = tmp / "data"
        data.mkdir()
        pairs = []
        for k in range(args.pairs):
            p = synthetic.make_pair((args.size, args.size), synthetic.Uniform(2.3, -1.1), seed=k)
            tifffile.imwrite(data / f"a{k}.tif", p.frame_a)
            tifffile.imwrite(data / f"b{k}.tif", p.frame_b)
            pairs.append([data / f"a{k}.tif", data / f"b{k}.tif"])
        srv = Server(tmp / "state", connection_file=tmp / "c.json", allowed_dirs=[data]).start()
        try:
            with Client(tmp / "c.json", timeout=30) as c:
                _job(c, pairs[:2], args.preset)
                t = _job(c, pairs, args.preset)
                base = t / args.pairs
                print(f"daemon's engine: {args.pairs / t:.2f} pairs/s ({1000 * base:.0f} ms/pair)",
                      flush=True)
                for n in args.workers:
                    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                           host="127.0.0.1", dashboard_address=None,
                                           silence_logs=logging.ERROR)
                    try:
                        _job(c, pairs[:2 * n], args.preset, cluster.scheduler_address)
                        t = _job(c, pairs, args.preset, cluster.scheduler_address)
                    finally:
                        cluster.close()
                    per = t / args.pairs
                    print(f"dask, {n} worker(s): {args.pairs / t:.2f} pairs/s "
                          f"({1000 * per:.0f} ms/pair, {1000 * (per - base):+.0f} ms/pair over "
                          f"the daemon's engine)", flush=True)
        finally:
            srv.stop()
    print(f"load average {os.getloadavg()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
