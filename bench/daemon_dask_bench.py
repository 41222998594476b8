"""Pairs per second of a daemon batch job on the daemon's own engine against the same job
sent to a Dask LocalCluster of 1 and 2 workers (submit_request's ``dask``).

    python bench/daemon_dask_bench.py --size 512 --pairs 12 --preset fast
    python bench/daemon_dask_bench.py --stereo --size 384 --pairs 8 --preset fast

``--stereo``: a stereo job (four frames a pair, the package's stereo generator, cameras
at +-30 degrees); its disparity correction runs once per job in the daemon on both paths,
so the pairs/s are counted from the job's first ``job_progress`` (after the correction) to
its end, and the correction's time is printed apart.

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


def _job(c, pairs, config, dask=None, stereo=None):
    """(seconds from submit to the end, seconds from the first job_progress to the end)."""
    first: list = []
    sub = c.subscribe(lambda m: first.append(time.perf_counter())
                      if m.msg_type == "job_progress" and not first else None,
                      topics=("job_progress",))
    t0 = time.perf_counter()
    job = c.submit(pairs, config=config, dask=dask, stereo=stereo)
    summary = c.wait(job, timeout=600)
    t1 = time.perf_counter()
    sub.close()
    assert summary["state"] == "done" and not summary["pairs_failed"], summary
    return t1 - t0, t1 - (first[0] if first else t0)


def _stereo_data(data, n, size):
    from pairs_cl import calvi
    from pairs_cl.stereo.synthetic import LaserSheet, Uniform3C, make_recording, make_rig

    rig = make_rig(30.0, image_shape=(size, size))
    recs = make_recording(rig, Uniform3C(0.15, -0.1, 0.12), LaserSheet(1.0, offset=0.3),
                          seed=1, n_pairs=n)
    pairs = []
    for k, r in enumerate(recs):
        names = []
        for c in (0, 1):
            for f, frame in zip("ab", r.frames[c], strict=True):
                tifffile.imwrite(data / f"c{c + 1}_{k}{f}.tif", frame)
                names.append(data / f"c{c + 1}_{k}{f}.tif")
        pairs.append(names)
    calvi.save(list(rig.cameras), data / "cams.json")
    return pairs, {"calibration": str(data / "cams.json"), "disparity_pairs": 4}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=512)
    ap.add_argument("--pairs", type=int, default=12)
    ap.add_argument("--preset", default="fast")
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--stereo", action="store_true", help="a stereo job (four frames a pair)")
    args = ap.parse_args(argv)

    from distributed import LocalCluster

    from pairs_cl import synthetic
    from pairs_cl.daemon import Client
    from pairs_cl.daemon.server import Server

    logging.getLogger("distributed").setLevel(logging.ERROR)
    kind = "stereo " if args.stereo else ""
    print(f"load average {os.getloadavg()}; {args.pairs} {kind}pairs of {args.size}x{args.size}"
          f" px, preset {args.preset}", flush=True)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        data = tmp / "data"
        data.mkdir()
        pairs, stereo = [], None
        if args.stereo:
            pairs, stereo = _stereo_data(data, args.pairs, args.size)
        for k in range(0 if args.stereo else args.pairs):
            p = synthetic.make_pair((args.size, args.size), synthetic.Uniform(2.3, -1.1), seed=k)
            tifffile.imwrite(data / f"a{k}.tif", p.frame_a)
            tifffile.imwrite(data / f"b{k}.tif", p.frame_b)
            pairs.append([data / f"a{k}.tif", data / f"b{k}.tif"])
        srv = Server(tmp / "state", connection_file=tmp / "c.json", allowed_dirs=[data]).start()
        try:
            with Client(tmp / "c.json", timeout=30) as c:
                _job(c, pairs[:2], args.preset, stereo=stereo)
                total, t = _job(c, pairs, args.preset, stereo=stereo)
                base = t / args.pairs
                extra = (f"; the job's disparity correction {total - t:.1f} s"
                         if args.stereo else "")
                print(f"daemon's engine: {args.pairs / t:.2f} pairs/s ({1000 * base:.0f} ms/pair"
                      f"{extra})", flush=True)
                for n in args.workers:
                    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                           host="127.0.0.1", dashboard_address="127.0.0.1:0",
                                           silence_logs=logging.ERROR)
                    try:
                        _job(c, pairs[:2 * n], args.preset, cluster.scheduler_address, stereo)
                        total, t = _job(c, pairs, args.preset, cluster.scheduler_address,
                                        stereo)
                    finally:
                        cluster.close()
                    per = t / args.pairs
                    print(f"dask, {n} worker(s): {args.pairs / t:.2f} pairs/s "
                          f"({1000 * per:.0f} ms/pair, {1000 * (per - base):+.0f} ms/pair over "
                          f"the daemon's engine; {total:.1f} s the whole job)", flush=True)
        finally:
            srv.stop()
    print(f"load average {os.getloadavg()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
