"""Run pairs-cl on one pair in a fresh process (so that its peak memory and start-up are
measured like the peers'); executed by ``bench_piv.py`` with the main environment's
Python (protocol in ``_runner_util``).

Modes:

* ``--preset NAME``: ``Engine(preset(NAME)).process(a, b)`` ``--repeats`` times; ``info``
  also holds the start-up split: ``t_import`` (importing pairs_cl), ``t_engine`` (making
  the engine: OpenCL context and queue) and the first pair (plans, program builds or
  PoCL-cache loads, buffers), so the fresh-process first-pair latency is
  ``t_import + t_engine + times[0]`` plus the interpreter's start;
* ``--stages``: ``--repeats`` pairs of the ``accurate`` preset (after a warm-up pair) with
  every stage of every pass timed separately (``queue.finish()`` before and after each
  stage, so the stages are serialised; the total is a little above the normal time per
  pair); the fastest (least disturbed) repeat is reported;
* ``--gflops``: the batched FFT correlation kernel (``pairs_cl.correlation.Correlator``)
  timed alone on this pair for the grids of the ``accurate`` passes, counting
  5 N log2 N flops per complex FFT of N points, two 2-D FFTs per window (the kernel packs
  both frames' windows into one complex FFT and makes one inverse) plus 6 N for the
  spectrum product.
"""

from __future__ import annotations

import json
import os
import sys
import time

T_START = time.perf_counter()
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import _runner_util as ru  # noqa: E402
import numpy as np  # noqa: E402


def run_preset(args, a, b):
    t0 = time.perf_counter()
    import pairs_cl

    t_import = time.perf_counter() - t0
    t0 = time.perf_counter()
    engine = pairs_cl.Engine(pairs_cl.preset(args.preset))
    t_engine = time.perf_counter() - t0
    rss_base = ru.rss_now()
    times, ds, t_first = ru.repeat(lambda: engine.process(a, b), args.repeats, args.max_seconds)
    yy, xx = np.meshgrid(ds["y"].values, ds["x"].values, indexing="ij")
    info = {"tool": f"pairs-cl {args.preset}", "version": pairs_cl.__version__
            if hasattr(pairs_cl, "__version__") else "?", "device": engine.device,
            "t_import": t_import, "t_engine": t_engine,
            "t_script_to_first": t_first - (time.time() - (time.perf_counter() - T_START)),
            "pocl_cache": os.environ.get("POCL_CACHE_DIR")}
    ru.save(args.out, x=xx, y=yy, u=ds["u"].values, v=ds["v"].values, times=times,
            rss_base=rss_base, t_wall_first=t_first, info=info)
    print(json.dumps(info))


class _StageTimer:
    """Wraps callables so that each call is timed between two ``queue.finish()``."""

    def __init__(self, queue):
        self.queue = queue
        self.current_pass = 0
        self.table: dict[tuple[int, str], float] = {}

    def wrap(self, owner, attr: str, label: str) -> bool:
        fn = getattr(owner, attr, None)
        if fn is None:
            return False
        timer = self

        def timed(*a, **k):
            timer.queue.finish()
            t0 = time.perf_counter()
            out = fn(*a, **k)
            timer.queue.finish()
            key = (timer.current_pass, label)
            timer.table[key] = timer.table.get(key, 0.0) + time.perf_counter() - t0
            return out

        setattr(owner, attr, timed)
        return True


def run_stages(args, a, b):
    import pairs_cl
    import pairs_cl.correlation as corr_mod
    import pairs_cl.engine as engine_mod
    import pairs_cl.peak as peak_mod

    engine = pairs_cl.Engine(pairs_cl.preset("accurate"))
    engine.process(a, b)  # warm: plans, programs, buffers
    be = engine._backend
    q = be.rt.queue
    st = _StageTimer(q)
    wrapped = []
    for owner, attr, label in (
        (be, "upload_pair", "upload"),
        (be, "prefilter_pair", "B-spline prefilter"),
        (engine_mod, "grid_coefficients", "predictor coefficients (host)"),
        (be, "dense_predictor", "dense predictor"),
        (be, "deform", "deform (incl. predictor)"),
        (be, "predictor_at", "predictor at the vectors"),
        (corr_mod.Correlator, "__call__", "correlate (FFT)"),
        (peak_mod.PeakFinder, "enqueue", "peaks"),
        (peak_mod.PeakFinder, "read", "peaks read-back"),
        (engine_mod, "validate", "validation (medians on the device)"),
        (engine_mod, "make_dataset", "result dataset"),
    ):
        if st.wrap(owner, attr, label):
            wrapped.append(label)

    def progress(done, total):
        st.current_pass = done

    t_total = []
    tables = []
    for _ in range(max(1, args.repeats)):
        st.table = {}
        st.current_pass = 0
        q.finish()
        t0 = time.perf_counter()
        engine.process(a, b, progress=progress)
        t_total.append(time.perf_counter() - t0)
        tables.append(st.table)
    # the least disturbed repeat (the fastest), reported whole so that its stages add up
    best = int(np.argmin(t_total))
    table = {f"{p}|{lab}": float(t) for (p, lab), t in sorted(tables[best].items())}
    out = {"stages": table, "total": float(t_total[best]), "totals": t_total,
           "wrapped": wrapped,
           "passes": [f"{p.window[0]}/{p.step[0]}" for p in engine.config.passes]}
    with open(args.out, "w") as f:
        json.dump(out, f)
    print(json.dumps(out))


def run_gflops(args, a, b):
    from pairs_cl.correlation import Correlator
    from pairs_cl.runtime import Runtime
    from pairs_cl.windows import make_grid, weighting_window

    rt = Runtime()
    ia = rt.to_device(np.ascontiguousarray(a, np.float32))
    ib = rt.to_device(np.ascontiguousarray(b, np.float32))
    res = []
    for w, s in ((64, 32), (32, 16), (32, 8)):
        grid = make_grid(a.shape, (w, w), (s, s))
        c = Correlator(rt, grid, weighting_window("blackman", (w, w)))

        def whole_grid(c=c, grid=grid):
            # one launch per chunk of windows through the same plane buffers, as the engine
            for first in range(0, grid.size, c.chunk):
                c(ia, ib, first=first)
            rt.queue.finish()

        whole_grid()  # build + first launch
        times = []
        for _ in range(max(3, args.repeats)):
            t0 = time.perf_counter()
            whole_grid()
            times.append(time.perf_counter() - t0)
        n = w * w
        flops = grid.size * (2 * 5 * n * np.log2(n) + 6 * n)
        t = float(np.median(times))
        res.append({"grid": f"{w}/{s}", "windows": grid.size, "seconds": t,
                    "gflops": flops / t / 1e9, "min_seconds": float(min(times))})
    with open(args.out, "w") as f:
        json.dump({"device": rt.description, "results": res}, f)
    print(json.dumps(res))


def main():
    p = ru.parser(__doc__.splitlines()[0])
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--preset")
    g.add_argument("--stages", action="store_true")
    g.add_argument("--gflops", action="store_true")
    args = p.parse_args()
    a, b = ru.load_pair(args.pair)
    if args.preset:
        run_preset(args, a, b)
    elif args.stages:
        run_stages(args, a, b)
    else:
        run_gflops(args, a, b)


if __name__ == "__main__":
    main()
