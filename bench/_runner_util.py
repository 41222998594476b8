"""Helpers shared by the runner scripts (numpy and the standard library only, so that
they import in every peer's virtual environment).

Protocol between ``bench_piv.py`` and a runner ``peer_*.py`` / ``run_pairscl.py``:

* input: ``--pair PATH.npy`` holding one array (2, H, W) (frame A, frame B; uint16);
* the runner processes the pair ``--repeats`` times (at least once; it stops early once
  ``--max-seconds`` of processing have passed, but always runs twice when it can);
* output: ``--out PATH.npz`` with ``x``, ``y`` (2-D, px, pairs-cl's convention: centre of
  pixel (0, 0) at (0, 0), y downwards), ``u``, ``v`` (px, from A to B, v along +y),
  ``times`` (s per run, the first run included), ``rss_peak`` / ``rss_base`` (bytes:
  the process's peak resident set after the runs, and its RSS just before the first run),
  ``t_wall_first`` (``time.time()`` when the first result was ready) and ``info`` (JSON).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import time

import numpy as np

#: thread settings given to every tool (the machine has 2 cores)
THREADS = 2
THREAD_ENV = {
    "OMP_NUM_THREADS": str(THREADS),
    "OPENBLAS_NUM_THREADS": str(THREADS),
    "MKL_NUM_THREADS": str(THREADS),
    "NUMEXPR_NUM_THREADS": str(THREADS),
    "RAYON_NUM_THREADS": str(THREADS),
    "VECLIB_MAXIMUM_THREADS": str(THREADS),
}


def parser(description: str) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=description)
    p.add_argument("--pair", required=True, help=".npy file holding (2, H, W)")
    p.add_argument("--out", required=True, help=".npz file to write")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--max-seconds", type=float, default=1e9,
                   help="stop repeating once this much processing time has passed")
    return p


def load_pair(path: str) -> tuple[np.ndarray, np.ndarray]:
    arr = np.load(path)
    if arr.ndim != 3 or arr.shape[0] != 2:
        raise SystemExit(f"{path}: expected an array (2, H, W), got shape {arr.shape}")
    return arr[0], arr[1]


def rss_now() -> int:
    """Current resident set size in bytes (Linux /proc)."""
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


def rss_peak() -> int:
    """Peak resident set size of this process in bytes: ``VmHWM`` of /proc/self/status.

    (Not ``getrusage().ru_maxrss``: Linux carries the parent's high-water mark through
    fork and exec into it, so a child of a big parent reports the parent's peak.)"""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


def repeat(run, repeats: int, max_seconds: float):
    """Call ``run()`` up to ``repeats`` times; return (times, last result, wall time of the
    first result).  Stops early when ``max_seconds`` have passed, after two runs."""
    times, result, t_first = [], None, None
    for i in range(max(1, repeats)):
        t0 = time.perf_counter()
        result = run()
        times.append(time.perf_counter() - t0)
        if t_first is None:
            t_first = time.time()
        if i >= 1 and sum(times) > max_seconds:
            break
    return np.array(times), result, t_first


def save(path: str, *, x, y, u, v, times, rss_base: int, t_wall_first: float, info: dict):
    np.savez(path, x=np.asarray(x, np.float64), y=np.asarray(y, np.float64),
             u=np.asarray(u, np.float64), v=np.asarray(v, np.float64),
             times=np.asarray(times, np.float64), rss_peak=rss_peak(), rss_base=rss_base,
             t_wall_first=t_wall_first, info=json.dumps(info))


def peer_field(script: str, venv: str, a, b, extra=(), timeout: float = 900.0):
    """(x, y, u, v) of a peer's runner ``script`` (in this folder) run on the pair ``a``,
    ``b`` with the Python of ``venv`` (this folder's, from setup_peers.sh), in pairs-cl's
    coordinates; None when that environment is missing.  The runners' protocol: one
    ``.npy`` of the stacked frames in (float frames stay float), an ``.npz`` of x, y, u, v
    out."""
    import subprocess
    import tempfile
    from pathlib import Path

    here = Path(__file__).resolve().parent
    py = here / venv / "bin" / "python"
    if not py.exists():
        return None
    with tempfile.TemporaryDirectory(prefix="pairs-cl-peer-") as tmp:
        src, out = Path(tmp) / "pair.npy", Path(tmp) / "out.npz"
        np.save(src, np.stack([a, b]))
        env = dict(os.environ, **THREAD_ENV)
        proc = subprocess.run([str(py), str(here / script), "--pair", str(src), "--out",
                               str(out), "--repeats", "1", *extra], env=env,
                              capture_output=True, text=True, timeout=timeout, check=False)
        if proc.returncode != 0 or not out.exists():
            tail = (proc.stderr or proc.stdout).strip().splitlines()[-3:]
            raise RuntimeError(f"{script} failed: " + " | ".join(tail))
        d = np.load(out)
        return d["x"], d["y"], d["u"], d["v"]


def peer_with_gain(run, a, b, label: str):
    """``(field, gain)`` of ``run(a, b)``, a peer on a pair.  PaIRS-UniNa stops with
    'Not enough correct vectors' on frames of low grey levels (float 0..1, or particles a
    few tens of DN): then once more on the frames times the gain that puts frame A's
    99.9th percentile at 4000 (the same images); ``(None, gain)`` when that fails too,
    ``gain`` None when the first run went through."""
    import sys

    try:
        return run(a, b), None
    except RuntimeError as exc:
        print(f"# {label}: {exc}", file=sys.stderr)
        k = 4000.0 / float(np.quantile(a, 0.999))
        try:
            return run(a * k, b * k), k
        except RuntimeError:
            return None, k
