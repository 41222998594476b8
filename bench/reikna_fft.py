"""reikna's batched FFT on this OpenCL device beside pairs-cl's correlation kernel, in one
run (the measurement behind docs/opencl.md's "Why not reikna"; a benchmark, not a test).

    pip install reikna && python bench/reikna_fft.py

reikna is not a dependency of pairs-cl.  For each window size, the windows of a 1 MPx
grid (2 MPx for 256 px windows) at half-window step: reikna's complex 2-D FFT of the whole
batch (compiled once, fastest of 3), counted x 1.5 per window (a correlation needs one
forward and half an inverse transform per window when both frames share one complex FFT
and two real planes share one inverse, as pairs-cl's kernel does), against pairs-cl's
``Correlator`` doing all of it (window cut-out, weighting, forward FFT, spectrum product,
inverse, normalisation) for the same grid.
"""

from __future__ import annotations

import time

import numpy as np


def _best(fn, repeats=3):
    fn()
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return min(ts)


def main():
    from reikna.cluda import ocl_api
    from reikna.fft import FFT

    from pairs_cl.correlation import Correlator
    from pairs_cl.runtime import Runtime
    from pairs_cl.windows import make_grid, weighting_window

    rt = Runtime()
    thr = ocl_api().Thread(rt.queue)
    print(f"device: {rt.description}")
    print("| window | windows | reikna FFT x 1.5, us/window | pairs-cl correlation, us/window "
          "| reikna / pairs-cl |")
    print("|---|---|---|---|---|")
    rng = np.random.default_rng(0)
    for w in (32, 64, 128, 256):
        side = 1024 if w < 256 else 1536
        a = rng.random((side, side), dtype=np.float32)
        b = np.roll(a, (3, -5), (0, 1))
        grid = make_grid(a.shape, (w, w), (w // 2, w // 2))
        x = thr.to_device(rng.random((grid.size, w, w)).astype(np.complex64))
        fft = FFT(x, axes=(1, 2)).compile(thr)

        def reikna_run(fft=fft, x=x):
            fft(x, x, inverse=0)
            thr.synchronize()

        corr = Correlator(rt, grid, weighting_window("blackman", (w, w)))
        ia, ib = rt.to_device(a), rt.to_device(b)

        def ours(corr=corr, grid=grid, ia=ia, ib=ib):
            for first in range(0, grid.size, corr.chunk):
                corr(ia, ib, first=first)
            rt.queue.finish()

        t_r = 1.5 * _best(reikna_run) / grid.size * 1e6
        t_o = _best(ours) / grid.size * 1e6
        print(f"| {w} | {grid.size} | {t_r:.1f} | {t_o:.1f} | {t_r / t_o:.1f}x |", flush=True)


if __name__ == "__main__":
    main()
