"""Stereo PIV processes: the presenter (no tkinter) of the Stereo tab and the submission of
a stereo process to the daemon as its stereo job type (docs/protocol.md, 1.2; `surface` 1.3;
`w_filter`, `warping` 1.6).

A stereo process is a ``Process`` of kind ``stereo``: its ``input`` is camera 1's frames
(edited in the Input tab), its ``config`` the 2C PIV configuration of each camera's run
(the Process tab's form), and its ``options``::

    {"input2": {"folder", "mode", "pattern_a", "pattern_b", "template"},  camera 2's files
     "calibration": "cams.json",          a CalVi file holding both cameras, or
     "calibration_process": "Calibration", the calibration process of the project writing it
     "disparity": true, "tolerance": 0.1, "disparity_pairs": 20,
     "surface": false,                    fit a smooth (quadratic) sheet surface too
     "w_filter": true,                    w through its own Wiener filter where the 2C
                                          configuration has a final filter (accurate)
     "warping": false}                    the paper's warping approach (about 2.5x the time)

Camera 2 shares camera 1's first / count / step and pairing, so pair k of the job is
camera 1's pair k and camera 2's pair k: ``[a1, b1, a2, b2]``.  Paths are stored relative
to the project file's folder.
"""

from __future__ import annotations

import contextlib
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pairs_cl.errors import ConfigError, InputError, PairsError

from .inputs import InputSpec, loaded_path, stored_path

__all__ = ["STEREO_DEFAULTS", "CAMERA2_FIELDS", "StereoEntry", "check_options",
           "options_paths", "camera2_spec", "stereo_pairs", "calibration_path",
           "submit_stereo"]

CAMERA2_FIELDS = ("folder", "mode", "pattern_a", "pattern_b", "template")
STEREO_DEFAULTS: dict[str, Any] = {
    "input2": {"folder": "", "mode": "pattern", "pattern_a": "*_a.tif",
               "pattern_b": "*_b.tif", "template": "img_{:05d}.tif"},
    "calibration": "", "calibration_process": None,
    "disparity": True, "tolerance": 0.1, "disparity_pairs": 20, "surface": False,
    "w_filter": True, "warping": False}


def check_options(opts: dict[str, Any] | None) -> dict[str, Any]:
    """A stereo process's options completed with the defaults; ConfigError for a bad one."""
    opts = dict(opts or {})
    unknown = sorted(set(opts) - set(STEREO_DEFAULTS))
    if unknown:
        raise ConfigError(f"stereo process has no option(s) {', '.join(unknown)}; known: "
                          f"{', '.join(STEREO_DEFAULTS)}")
    out = {**STEREO_DEFAULTS, **opts}
    inp = dict(out["input2"] or {})
    bad = sorted(set(inp) - set(CAMERA2_FIELDS))
    if bad:
        raise ConfigError(f"camera 2's input has no field(s) {', '.join(bad)}; it shares "
                          "first / count / step / pairing with camera 1")
    inp = {**STEREO_DEFAULTS["input2"], **inp}
    InputSpec(**inp)  # the input's own checks (mode, template)
    out["input2"] = inp
    if not isinstance(out["calibration"], str):
        raise ConfigError(f"stereo calibration must be the path of a CalVi file; got "
                          f"{out['calibration']!r}")
    cp = out["calibration_process"]
    if cp is not None and (not isinstance(cp, str) or not cp.strip()):
        raise ConfigError(f"stereo calibration_process must name a calibration process; got "
                          f"{cp!r}")
    for key in ("disparity", "surface", "w_filter", "warping"):
        if not isinstance(out[key], bool):
            raise ConfigError(f"stereo {key} must be true or false; got {out[key]!r}")
    try:
        tol = float(out["tolerance"])
    except (TypeError, ValueError):
        tol = math.nan
    if not (math.isfinite(tol) and tol > 0):
        raise ConfigError(f"disparity tolerance must be a positive number (px); got "
                          f"{out['tolerance']!r}")
    out["tolerance"] = tol
    n = out["disparity_pairs"]
    try:
        ok = float(n) == int(n) and 1 <= int(n) <= 200
    except (TypeError, ValueError):
        ok = False
    if not ok or isinstance(n, bool):
        raise ConfigError(f"disparity pairs must be a whole number 1..200; got {n!r}")
    out["disparity_pairs"] = int(n)
    return out


def options_paths(opts: dict[str, Any], base: Path, *, relative: bool) -> dict[str, Any]:
    """The options with camera 2's folder and the calibration file relative to (or made
    absolute from) the project folder ``base``."""
    out = dict(opts)
    conv = (lambda p: stored_path(p, base)) if relative else (lambda p: loaded_path(p, base))

    if isinstance(out.get("input2"), dict):
        out["input2"] = {**out["input2"], "folder": conv(out["input2"].get("folder", ""))}
    if isinstance(out.get("calibration"), str):
        out["calibration"] = conv(out["calibration"])
    return out


def camera2_spec(proc) -> InputSpec:
    """Camera 2's input: its own files, camera 1's first / count / step / pairing."""
    opts = check_options(proc.options)
    return InputSpec(**{**proc.input.to_dict(), **opts["input2"]})


@dataclass
class StereoEntry:
    index: int
    paths: tuple[Path, Path, Path, Path]  # a1, b1, a2, b2
    problem: str = ""

    @property
    def ok(self) -> bool:
        return not self.problem


def stereo_pairs(proc, *, check: bool = True, listings=None) -> list[StereoEntry]:
    """The quadruplets of a stereo process; InputError when the cameras' pair counts
    differ.  With ``check`` each frame is opened (missing, unreadable, A/B sizes).
    ``listings``: folder (``InputSpec.folder_key``) -> another machine's listing of it
    (``InputSpec.pairs(listing=...)``), for the folders this machine cannot list."""
    listings = listings or {}
    specs = (proc.input, camera2_spec(proc))
    one, two = (s.pairs(check=check, listing=listings.get(s.folder_key())) for s in specs)
    if len(one) != len(two):
        raise InputError(f"camera 1 has {len(one)} pairs but camera 2 has {len(two)}: the "
                         "cameras' frames must pair up (Stereo tab)")
    out = []
    for k, (e1, e2) in enumerate(zip(one, two, strict=True)):
        problem = "; ".join(f"camera {c}: {e.problem}" for c, e in ((1, e1), (2, e2))
                            if not e.ok)
        out.append(StereoEntry(k, (e1.a, e1.b, e2.a, e2.b), problem))
    return out


def calibration_path(project, proc) -> Path:
    """The CalVi file of a stereo process: its calibration process's file, or the file it
    names.  ConfigError when neither is set."""
    from .calvi_session import calibration_file

    opts = check_options(proc.options)
    if opts["calibration_process"]:
        cal = project.process(opts["calibration_process"])
        if cal.kind != "calibration":
            raise ConfigError(f"process {cal.name!r} is not a calibration process")
        return calibration_file(cal)
    if not opts["calibration"]:
        raise ConfigError(f"{proc.name}: no calibration: choose a CalVi file or a calibration "
                          "process of the project (Stereo tab)")
    return Path(opts["calibration"])


def submit_stereo(rq, job, proc, cal: Path) -> None:
    """Submit a stereo process as the daemon's stereo job (in the queue's worker thread);
    the outcome goes to ``rq.events`` as the queue's other submissions do."""
    from pairs_cl.daemon.stereo_jobs import stereo_request

    from . import inputs
    from .runqueue import _within, daemon_listing, run_folder

    try:
        opts = check_options(proc.options)
        # folders only the daemon can list (a remote daemon's): from its listings
        listings = {s.folder_key(): lst for s in (proc.input, camera2_spec(proc))
                    if (lst := daemon_listing(rq.client, s)) is not None}
        entries = stereo_pairs(proc, check=True, listings=listings)
        if not entries:
            raise InputError(f"{proc.name}: no pairs (check the inputs of both cameras)")
        bad = [e for e in entries if not e.ok]
        if bad:
            raise InputError(f"{len(bad)} of {len(entries)} stereo pairs cannot be read, e.g. "
                             f"pair {bad[0].index}: {bad[0].problem}")
        if not (cal.is_file() if inputs.folder_here(cal.parent) else
                rq.client.list_dir(str(cal.parent), pattern=cal.name, timeout=30.0)):
            raise InputError(f"no calibration file {str(cal)!r}: run the calibration process "
                             "(or choose the file) first")
        allowed = rq.info().get("allowed_dirs", [])
        for p in [cal, *(p for e in entries for p in e.paths)]:
            if not _within(p, allowed):
                raise InputError(f"the daemon may not read {str(p)!r}: a stereo job sends "
                                 f"paths, not images; start the daemon with --allow-dir "
                                 f"{Path(p).parent}")
        out = run_folder(Path(proc.output.folder), proc.name, rq.client)
        kw: dict[str, Any] = {"config": proc.config, "name": f"{job.project}/{proc.name}"}
        if _within(out.parent, allowed):
            # the daemon makes it too: a remote daemon's folder may not be makeable here
            with contextlib.suppress(OSError):
                out.mkdir(parents=True, exist_ok=True)
            kw["output_dir"] = out
        else:
            job.copy_to = str(out)
        # only the options not the default travel: a plain job stays protocol 1.2's
        # (w_filter True: as the configuration's final filter, the daemon's own choice)
        stereo = stereo_request(str(cal), disparity=opts["disparity"],
                                tolerance=opts["tolerance"],
                                disparity_pairs=opts["disparity_pairs"],
                                surface=opts["surface"],
                                w_filter=None if opts["w_filter"] else False,
                                warping=opts["warping"])
        job_id = rq.client.submit([[str(p) for p in e.paths] for e in entries],
                                  stereo=stereo, timeout=60.0, **kw)
    except (PairsError, OSError) as exc:
        rq.events.put(("failed", job, str(exc)))
        return
    rq.events.put(("submitted", job, job_id, len(entries), out))

