"""pairs-cl beside its peers on the same synthetic vortex pairs (a benchmark, not a test).

    bash bench/setup_peers.sh                        # once: the peers' virtual environments
    python bench/bench_piv.py [--sizes 1 4 16] [--repeats 5] [--rounds 2] [--quick]

For every size (MPx: 1 -> 1024x1024, 4 -> 2048x2048, 16 -> 4096x4096) it renders a
Lamb-Oseen vortex pair (``pairs_cl.synthetic``: centre in the middle, core radius
60 px x side/1024, peak 8 px, seed 1; cached under ``bench/out/``), then runs, each tool in
its own fresh process with 2 threads (``_runner_util.THREAD_ENV``):

* pairs-cl's presets ``preview``, ``fast``, ``accurate`` (``run_pairscl.py``, this Python);
* PaIRS-UniNa 0.2.12's C core (``peer_pairs.py`` in ``bench/.venv-pairs``);
* OpenPIV 0.26.1 with its Rust backend and with numpy/scipy (``peer_openpiv.py`` in
  ``bench/.venv-openpiv``),

``--rounds`` times, the tools interleaved, so that a burst of load on this shared machine
hits every tool alike.  It prints (and writes to ``bench/out/results.md`` / ``.json``):
seconds per pair (median of the runs after the first in each process), the first pair
in a process, the fresh-process latency (process start to first result, kernel cache
warm), peak RSS, the RMS error against the truth over interior vectors, and each tool's
ratios to pairs-cl ``accurate``; then pairs-cl's correlation GFLOP/s against the
machine's 230 GFLOP/s fp32 peak and the stage times of one ``accurate`` pair.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))

import _runner_util as ru  # noqa: E402

PEAK_GFLOPS = 230.0  # fp32 peak of the 2 Zen 4 vCPUs (issue 4, docs of the machine)
MARGIN = 32  # px: "interior" vectors have their centre at least this far from every edge

PAIRSCL_PRESETS = ("preview", "fast", "accurate")
TOOLS = (
    "pairs-cl preview", "pairs-cl fast", "pairs-cl accurate",
    "PaIRS-UniNa C", "PaIRS-UniNa C passive", "OpenPIV rust", "OpenPIV scipy",
)
#: tools run by default ("PaIRS-UniNa C passive" is PaIRS with OMP_WAIT_POLICY=PASSIVE:
#: libgomp's spin-waiting threads cost it up to 2x on a loaded machine)
DEFAULT_TOOLS = tuple(t for t in TOOLS if t != "PaIRS-UniNa C passive")
REFERENCE = "pairs-cl accurate"


# -- pairs ---------------------------------------------------------------------------------
def side_of(mpx: float) -> int:
    return int(round(1024 * math.sqrt(mpx)))


def vortex(side: int):
    from pairs_cl import synthetic

    c = (side - 1) / 2.0
    return synthetic.LambOseenVortex((c, c), 60.0 * side / 1024.0, 8.0)


def pair_file(side: int, seed: int, out: Path) -> Path:
    path = out / f"pair_vortex_{side}_seed{seed}.npy"
    if not path.exists():
        from pairs_cl import synthetic

        t0 = time.perf_counter()
        p = synthetic.make_pair((side, side), vortex(side), seed=seed)
        np.save(path, np.stack([p.frame_a, p.frame_b]))
        print(f"  rendered {side}x{side} pair in {time.perf_counter() - t0:.1f} s -> {path}",
              flush=True)
    return path


# -- running the tools ---------------------------------------------------------------------
def command(tool: str) -> list[str] | None:
    """The command line of a tool's runner (without pair/out/repeats), None if missing."""
    if tool.startswith("pairs-cl"):
        return [sys.executable, str(HERE / "run_pairscl.py"), "--preset", tool.split()[1]]
    if tool.startswith("PaIRS-UniNa C"):
        py = HERE / ".venv-pairs" / "bin" / "python"
        return [str(py), str(HERE / "peer_pairs.py")] if py.exists() else None
    if tool.startswith("OpenPIV"):
        py = HERE / ".venv-openpiv" / "bin" / "python"
        be = tool.split()[1]
        return ([str(py), str(HERE / "peer_openpiv.py"), "--backend", be]
                if py.exists() else None)
    raise ValueError(tool)


def child_env(tool: str = "") -> dict[str, str]:
    env = dict(os.environ)
    env.update(ru.THREAD_ENV)
    if tool.endswith(" passive"):
        env["OMP_WAIT_POLICY"] = "PASSIVE"
    # run pairs-cl from this checkout even where it is not installed
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT)] + [p for p in [env.get("PYTHONPATH")] if p])
    return env


def loadavg() -> float:
    with open("/proc/loadavg") as f:
        return float(f.read().split()[0])


def run_tool(tool, pair: Path, out: Path, repeats: int, max_seconds: float,
             timeout: float) -> dict:
    cmd = command(tool)
    if cmd is None:
        return {"error": f"{tool}: its virtual environment is missing; run bench/setup_peers.sh"}
    cmd = cmd + ["--pair", str(pair), "--out", str(out), "--repeats", str(repeats),
                 "--max-seconds", str(max_seconds)]
    load = loadavg()
    t_launch = time.time()
    try:
        proc = subprocess.run(cmd, env=child_env(tool), capture_output=True, text=True,
                              timeout=timeout)
    except subprocess.TimeoutExpired:
        return {"error": f"{tool}: timed out after {timeout:.0f} s"}
    if proc.returncode != 0 or not out.exists():
        tail = (proc.stderr or proc.stdout).strip().splitlines()[-6:]
        return {"error": f"{tool}: exit {proc.returncode}: " + " | ".join(tail)}
    d = np.load(out)
    r = {k: d[k] for k in ("x", "y", "u", "v", "times")}
    r.update(rss_peak=int(d["rss_peak"]), rss_base=int(d["rss_base"]),
             latency=float(d["t_wall_first"]) - t_launch, load=load,
             info=json.loads(str(d["info"])))
    out.unlink()
    return r


def rms_error(r: dict, side: int) -> tuple[float, int, int]:
    """RMS of the vector error |(u, v) - truth| over interior vectors, their number, and
    the number of interior vectors that were NaN (left out)."""
    x, y, u, v = r["x"], r["y"], r["u"], r["v"]
    ut, vt = vortex(side)(x, y)
    inner = (x >= MARGIN) & (x <= side - 1 - MARGIN) & (y >= MARGIN) & (y <= side - 1 - MARGIN)
    e2 = (u - ut) ** 2 + (v - vt) ** 2
    ok = inner & np.isfinite(e2)
    return float(np.sqrt(np.mean(e2[ok]))), int(ok.sum()), int((inner & ~ok).sum())


def summarise(runs: list[dict], side: int) -> dict:
    good = [r for r in runs if "error" not in r]
    if not good:
        return {"error": runs[-1]["error"] if runs else "not run"}
    firsts = [float(r["times"][0]) for r in good]
    steady = np.concatenate([r["times"][1:] for r in good])
    per_pair = float(np.median(steady)) if steady.size else float(np.median(firsts))
    rms, n, nan = rms_error(good[-1], side)
    info = good[-1]["info"]
    s = {
        "seconds_per_pair": per_pair,
        "runs": int(steady.size) or len(firsts),
        "spread": [float(np.min(steady)), float(np.max(steady))] if steady.size else None,
        "first_pair": float(np.median(firsts)),
        "latency": float(np.median([r["latency"] for r in good])),
        "rss_peak_mib": max(r["rss_peak"] for r in good) / 2**20,
        "rss_base_mib": max(r["rss_base"] for r in good) / 2**20,
        "rms": rms, "vectors": n, "nan_vectors": nan,
        "grid": list(good[-1]["x"].shape),
        "load": [r["load"] for r in good],
        "info": info,
    }
    if "t_import" in info:
        s["startup"] = {"import": float(np.median([r["info"]["t_import"] for r in good])),
                        "engine": float(np.median([r["info"]["t_engine"] for r in good]))}
    return s


# -- pairs-cl extras -----------------------------------------------------------------------
def run_json(args_list: list[str], out: Path, timeout: float) -> dict:
    cmd = [sys.executable, str(HERE / "run_pairscl.py")] + args_list + ["--out", str(out)]
    proc = subprocess.run(cmd, env=child_env(), capture_output=True, text=True, timeout=timeout)
    if proc.returncode != 0:
        tail = (proc.stderr or proc.stdout).strip().splitlines()[-6:]
        return {"error": f"exit {proc.returncode}: " + " | ".join(tail)}
    with open(out) as f:
        d = json.load(f)
    out.unlink()
    return d


def run_extras(pairs: dict, out: Path, timeout: float) -> dict:
    """pairs-cl's correlation GFLOP/s and stage times for every size of ``pairs``."""
    extras: dict = {"gflops": {}, "stages": {}}
    for k, path in pairs.items():
        print(f"pairs-cl correlation GFLOP/s and stage times, {k}", flush=True)
        extras["gflops"][k] = run_json(["--gflops", "--pair", str(path), "--repeats", "7"],
                                       out / "gflops.json", timeout)
        extras["stages"][k] = run_json(["--stages", "--pair", str(path), "--repeats", "3"],
                                       out / "stages.json", timeout)
    return extras


# -- coordinate check ----------------------------------------------------------------------
def check_offsets(out: Path, tools, timeout: float) -> dict:
    """Fit, for every tool, the offset that best aligns its vectors with sinusoidal fields
    (v = 2 sin(2 pi x / 128), then u = 2 sin(2 pi y / 128)) on 512x512 pairs: after the
    conversions of the runners it should be 0 (px) for everyone."""
    from scipy.optimize import least_squares

    from pairs_cl import synthetic

    res = {}
    for axis in ("x", "y"):
        field = synthetic.Sinusoidal(2.0, 128.0, axis=axis)
        p = synthetic.make_pair((512, 512), field, seed=2)
        path = out / f"pair_sin{axis}.npy"
        np.save(path, np.stack([p.frame_a, p.frame_b]))
        for tool in tools:
            if tool != REFERENCE and not tool.startswith(("PaIRS", "OpenPIV")):
                continue
            r = run_tool(tool, path, out / "check.npz", 1, 1e9, timeout)
            if "error" in r:
                res.setdefault(tool, {})[axis] = r["error"]
                continue
            x, y, u, v = r["x"], r["y"], r["u"], r["v"]
            m = (x > 40) & (x < 471) & (y > 40) & (y < 471) & np.isfinite(u) & np.isfinite(v)
            val, pos = (v[m], x[m]) if axis == "x" else (u[m], y[m])
            def resid(q, pos=pos, val=val):
                return q[1] * 2.0 * np.sin(2 * np.pi * (pos + q[0]) / 128.0) - val

            fit = least_squares(resid, [0.0, 1.0])
            res.setdefault(tool, {})[axis] = {"offset_px": float(fit.x[0]),
                                              "gain": float(fit.x[1])}
        path.unlink()
    return res


# -- report --------------------------------------------------------------------------------
def fmt(v, spec=".3g", unit=""):
    return "—" if v is None else f"{v:{spec}}{unit}"


def _best(s: dict) -> float:
    """The fastest steady-state pair (the least disturbed by other load)."""
    return s["spread"][0] if s.get("spread") else s["seconds_per_pair"]


def report(results: dict, extras: dict, meta: dict) -> str:
    lines = [f"# pairs-cl vs peers, {meta['date']}",
             "",
             f"Machine: {meta['machine']}; load average before {meta['load_before']}, "
             f"after {meta['load_after']}; 1-min load at each run's start "
             f"{meta['load_min']:.2f}–{meta['load_max']:.2f} (2 cores, shared).",
             f"Runs: {meta['rounds']} round(s) x up to {meta['repeats']} pairs per process, "
             "tools interleaved." + (f" pairs-cl at {meta['commit']}." if "commit" in meta else ""),
             ""]
    hdr = ("| size | tool | s/pair | best | pairs/s | first pair | fresh process | peak RSS MiB "
           "| RMS px | vectors | time / acc | best / acc | RMS / acc | RSS / acc |")
    lines += [hdr, "|" + "---|" * 14]
    for size, per_tool in results.items():
        ref = per_tool.get(REFERENCE, {})
        for tool, s in per_tool.items():
            if "error" in s:
                lines.append(f"| {size} | {tool} | n/a: {s['error'][:160]} |" + " |" * 12)
                continue
            ok = bool(ref) and "error" not in ref
            best = _best(s)
            lines.append(
                f"| {size} | {tool} | {s['seconds_per_pair']:.3f} | {best:.3f} | "
                f"{1 / s['seconds_per_pair']:.1f} | {s['first_pair']:.3f} | "
                f"{s['latency']:.2f} | {s['rss_peak_mib']:.0f} | {s['rms']:.4f} | "
                f"{s['grid'][0]}x{s['grid'][1]} | "
                f"{fmt(s['seconds_per_pair'] / ref['seconds_per_pair'] if ok else None, '.2f')} | "
                f"{fmt(best / _best(ref) if ok else None, '.2f')} | "
                f"{fmt(s['rms'] / ref['rms'] if ok else None, '.2f')} | "
                f"{fmt(s['rss_peak_mib'] / ref['rss_peak_mib'] if ok else None, '.2f')} |")
    # start-up of pairs-cl
    lines += ["", "pairs-cl fresh-process start-up, kernel cache warm (s, median of the rounds): "
              "process start to first result = interpreter + `import pairs_cl` + `Engine()` "
              "+ first pair (plans, programs from PoCL's cache, buffers):", "",
              "| size | preset | import | Engine() | first pair | later pairs "
              "| process start to first result |",
              "|---|---|---|---|---|---|---|"]
    for size, per_tool in results.items():
        for tool, s in per_tool.items():
            if "startup" in s:
                lines.append(f"| {size} | {tool.split()[1]} | {s['startup']['import']:.2f} | "
                             f"{s['startup']['engine']:.2f} | {s['first_pair']:.2f} | "
                             f"{s['seconds_per_pair']:.2f} | {s['latency']:.2f} |")
    # linearity
    lines += ["", "Best seconds per pair per MPx (linear scaling means equal numbers along a "
              "row):", ""]
    sizes = list(results)
    lines += ["| tool | " + " | ".join(sizes) + " |", "|---|" + "---|" * len(sizes)]
    for tool in TOOLS:
        row = []
        for size in sizes:
            s = results[size].get(tool)
            mpx = float(size.split()[0])
            row.append("—" if not s or "error" in s else f"{_best(s) / mpx:.3f}")
        if any(c != "—" for c in row):
            lines.append(f"| {tool} | " + " | ".join(row) + " |")
    if extras.get("gflops"):
        lines += ["", f"pairs-cl batched FFT correlation alone (`Correlator`, Blackman, "
                  f"median of repeats; peak {PEAK_GFLOPS:.0f} GFLOP/s fp32):", "",
                  "| size | grid | windows | ms | GFLOP/s | % of peak |",
                  "|---|---|---|---|---|---|"]
        for size, g in extras["gflops"].items():
            if "error" in g:
                lines.append(f"| {size} | n/a: {g['error'][:160]} | | | | |")
                continue
            for r in g["results"]:
                lines.append(f"| {size} | {r['grid']} | {r['windows']} | {1e3 * r['seconds']:.1f} "
                             f"| {r['gflops']:.1f} | {100 * r['gflops'] / PEAK_GFLOPS:.0f} % |")
    if extras.get("stages"):
        lines += ["", "pairs-cl `accurate`, stage times of one pair (ms, the fastest of 3 "
                  "pairs; each stage between two `queue.finish()`):", ""]
        for size, st in extras["stages"].items():
            if "error" in st:
                lines.append(f"- {size}: n/a: {st['error'][:200]}")
                continue
            passes = st["passes"]
            labels = sorted({k.split("|", 1)[1] for k in st["stages"]})
            lines += [f"{size} (total {1e3 * st['total']:.0f} ms):", "",
                      "| stage | " + " | ".join(f"pass {i + 1} {p}" for i, p in enumerate(passes))
                      + " | after | all |", "|---|" + "---|" * (len(passes) + 2)]
            for lab in labels:
                vals = [st["stages"].get(f"{i}|{lab}", 0.0) for i in range(len(passes) + 1)]
                lines.append(f"| {lab} | " + " | ".join(f"{1e3 * v:.1f}" for v in vals)
                             + f" | {1e3 * sum(vals):.1f} |")
            tot = sum(st["stages"].values())
            lines.append("| other (host, Python) |" + " |" * (len(passes) + 1)
                         + f" {1e3 * (st['total'] - tot):.1f} |")
            lines.append("")
    if extras.get("offsets"):
        lines += ["", "Coordinate check (offset that best aligns each tool's vectors with "
                  "sinusoidal fields; 0 px means the conversion to pairs-cl's convention is "
                  "right):", ""]
        for tool, d in extras["offsets"].items():
            parts = [f"{ax}: " + (f"{v['offset_px']:+.3f} px (gain {v['gain']:.3f})"
                                  if isinstance(v, dict) else v) for ax, v in d.items()]
            lines.append(f"- {tool}: " + "; ".join(parts))
    return "\n".join(lines) + "\n"


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sizes", type=float, nargs="+", default=[1, 4, 16], help="MPx")
    p.add_argument("--repeats", type=int, default=5, help="pairs per process")
    p.add_argument("--rounds", type=int, default=2, help="fresh processes per tool and size")
    p.add_argument("--max-seconds", type=float, default=60.0,
                   help="a process stops repeating after this much processing (>= 2 pairs)")
    p.add_argument("--tools", nargs="+", default=list(DEFAULT_TOOLS), choices=TOOLS,
                   metavar="TOOL",
                   help=f"subset of: {', '.join(repr(t) for t in TOOLS)}")
    p.add_argument("--quick", action="store_true",
                   help="1 MPx only, 3 pairs per process, one round")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--no-extras", action="store_true", help="skip GFLOP/s and stage times")
    p.add_argument("--check-offsets", action="store_true",
                   help="also fit each tool's coordinate offset on sinusoidal fields")
    p.add_argument("--timeout", type=float, default=1800.0, help="s per process")
    p.add_argument("--out-dir", type=Path, default=HERE / "out")
    p.add_argument("--report", type=Path, metavar="RESULTS_JSON",
                   help="only print the report of an earlier run's results.json")
    p.add_argument("--extras-for", type=Path, metavar="RESULTS_JSON",
                   help="rerun only pairs-cl's extras (GFLOP/s, stage times) for the sizes of "
                        "an earlier run's results.json and rewrite that run's report")
    args = p.parse_args(argv)
    if args.extras_for:
        with open(args.extras_for) as f:
            d = json.load(f)
        out = args.out_dir
        pairs = {k: pair_file(side_of(float(k.split()[0])), args.seed, out) for k in d["results"]}
        d["extras"].update(run_extras(pairs, out, args.timeout))
        d["meta"]["extras_date"] = time.strftime("%Y-%m-%d %H:%M")
        text = report(d["results"], d["extras"], d["meta"])
        print(text, end="")
        (out / "results.md").write_text(text)
        with open(out / "results.json", "w") as f:
            json.dump(d, f, indent=1, default=float)
        return
    if args.report:
        with open(args.report) as f:
            d = json.load(f)
        print(report(d["results"], d["extras"], d["meta"]), end="")
        return
    if args.quick:
        args.sizes, args.repeats, args.rounds = [1], 3, 1
    out = args.out_dir
    out.mkdir(parents=True, exist_ok=True)
    meta = {"date": time.strftime("%Y-%m-%d %H:%M"), "repeats": args.repeats,
            "rounds": args.rounds, "load_before": os.getloadavg()}
    try:
        cpu = [ln.split(":", 1)[1].strip() for ln in open("/proc/cpuinfo")
               if ln.startswith("model name")]
        meta["machine"] = f"{len(cpu)} x {cpu[0]}"
    except (OSError, IndexError):
        meta["machine"] = "unknown"
    try:
        rev = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"],
                             capture_output=True, text=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(ROOT), "status", "--porcelain", "--",
                                "pairs_cl", "kernels"], capture_output=True, text=True).stdout
        meta["commit"] = rev + (" + uncommitted pairs_cl/kernels changes" if dirty else "")
    except OSError:
        meta["commit"] = "unknown"
    print(f"load average {meta['load_before']}; pairs-cl {meta['commit']}", flush=True)

    sizes = {f"{s:g} MPx": side_of(s) for s in args.sizes}
    pairs = {k: pair_file(side, args.seed, out) for k, side in sizes.items()}
    tools = list(args.tools)

    # warm PoCL's kernel cache (and the OS page cache) for every pairs-cl preset and size
    for k in sizes:
        for t in tools:
            if t.startswith("pairs-cl"):
                r = run_tool(t, pairs[k], out / "warm.npz", 1, 1e9, args.timeout)
                if "error" in r:
                    print(f"  warm-up {t} {k}: {r['error']}", flush=True)

    runs: dict[str, dict[str, list]] = {k: {t: [] for t in tools} for k in sizes}
    for rnd in range(args.rounds):
        for k in sizes:
            for t in tools:
                print(f"round {rnd + 1}/{args.rounds}  {k:>7}  {t:<18}", end=" ", flush=True)
                r = run_tool(t, pairs[k], out / "run.npz", args.repeats, args.max_seconds,
                             args.timeout)
                runs[k][t].append(r)
                if "error" in r:
                    print(r["error"], flush=True)
                else:
                    print("s/pair " + " ".join(f"{x:.3f}" for x in r["times"])
                          + f"  rss {r['rss_peak'] / 2**20:.0f} MiB  load {r['load']:.2f}",
                          flush=True)
    results = {k: {t: summarise(runs[k][t], sizes[k]) for t in tools} for k in sizes}

    extras: dict = {}
    if not args.no_extras:
        extras.update(run_extras(pairs, out, args.timeout))
    if args.check_offsets:
        print("coordinate check on sinusoidal fields", flush=True)
        extras["offsets"] = check_offsets(out, tools, args.timeout)

    loads = [r["load"] for k in runs for t in runs[k] for r in runs[k][t] if "load" in r]
    meta.update(load_after=os.getloadavg(), load_min=min(loads, default=0.0),
                load_max=max(loads, default=0.0))
    text = report(results, extras, meta)
    print()
    print(text)
    (out / "results.md").write_text(text)
    with open(out / "results.json", "w") as f:
        json.dump({"meta": meta, "results": results, "extras": extras}, f, indent=1,
                  default=float)
    print(f"written {out / 'results.md'} and {out / 'results.json'}")


if __name__ == "__main__":
    main()
