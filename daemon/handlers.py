"""The daemon's request handlers: plain functions ``handler(state, msg) -> content``
(or ``(content, buffers)``), tested without sockets.

:func:`dispatch` looks the handler up in a channel's table (:data:`SHELL`, :data:`CONTROL`),
runs it and turns any error into an error reply (``docs/protocol.md``, section 3);
:func:`preview_item` checks a ``preview_push``.
"""

from __future__ import annotations

import logging
import os
import threading
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from pairs_cl import __version__
from pairs_cl.config import PIVConfig
from pairs_cl.errors import PairsError
from pairs_cl.presets import preset, preset_names

from .dask_jobs import check_dask_spec
from .engines import check_frames, parse_config, read_result
from .errors import (
    ArrayError,
    ContentError,
    DaemonError,
    LimitError,
    NotFound,
    PathError,
    UnknownMessageType,
    error_name,
)
from .jobs import DONE, FAILED, JobQueue
from .paths import check_inside, fd_path, open_file, said_of
from .preview import PreviewItem, PreviewSlot
from .protocol import (
    PROTOCOL_VERSION,
    Limits,
    Message,
    error_content,
    pack_dataset,
    short_repr,
    unpack_array,
)
from .stereo_jobs import check_stereo_spec
from .tasks import TaskTable

__all__ = ["DaemonState", "Deferred", "dispatch", "finish", "preview_item", "check_path",
           "SHELL", "CONTROL"]

log = logging.getLogger("pairs_cl.daemon.handlers")


def _no_publish(msg_type, content, parent=None, buffers=()):
    pass


@dataclass
class DaemonState:
    """What the handlers read and change.  The server builds one; tests build their own."""

    jobs: JobQueue
    state_dir: Path
    limits: Limits = field(default_factory=Limits)
    allowed_dirs: tuple[Path, ...] = ()
    config: PIVConfig = field(default_factory=lambda: preset("accurate"))  # as the CLI
    preview_config: PIVConfig = field(default_factory=lambda: preset("preview"))
    preview: PreviewSlot = field(default_factory=PreviewSlot)
    stopping: threading.Event = field(default_factory=threading.Event)
    publish: Callable[..., None] = _no_publish
    session: str = ""
    backend: str = ""
    auth: bool = False
    curve: bool = False
    auth_failures: int = 0
    thread_prefix: str = "pairs-cl-daemon"
    tasks: TaskTable | None = None

    def __post_init__(self):
        self.state_dir = Path(self.state_dir)
        self.allowed_dirs = tuple(Path(d).resolve() for d in self.allowed_dirs)
        self.jobs.allow(self.allowed_dirs)
        self._lock = threading.Lock()
        if self.tasks is None:
            self.tasks = TaskTable(lambda *a, **k: self.publish(*a, **k),
                                   thread_prefix=self.thread_prefix)

    def count_auth_failure(self) -> None:
        with self._lock:
            self.auth_failures += 1


Reply = dict | tuple


# -- content helpers ------------------------------------------------------------------------
def _field(content: Mapping, key: str, types, *, required: bool = True, default=None,
           what: str | None = None):
    what = what or key
    if key not in content or content[key] is None:
        if required:
            raise ContentError(f"field {what!r} is required")
        return default
    value = content[key]
    if isinstance(value, bool) and bool not in (types if isinstance(types, tuple) else (types,)):
        raise ContentError(f"field {what!r} must be {_tname(types)}; got {short_repr(value)}")
    if not isinstance(value, types):
        raise ContentError(f"field {what!r} must be {_tname(types)}; got "
                           f"{type(value).__name__}")
    return value


def _tname(types) -> str:
    types = types if isinstance(types, tuple) else (types,)
    names = {str: "a string", int: "an integer", list: "a list", dict: "a map", bool: "a boolean"}
    return " or ".join(names.get(t, t.__name__) for t in types)


def _q(path: Any) -> str:
    """A path quoted in a message, cut to 300 characters."""
    return short_repr(path, 300)


def _job_id(content: Mapping) -> str:
    return _field(content, "job_id", str)


def _in_allowed(path: Path, allowed: tuple[Path, ...]) -> bool:
    return any(path == d or path.is_relative_to(d) for d in allowed)


def check_path(path: Any, allowed: tuple[Path, ...], *, what: str = "path") -> str:
    """The resolved path of a readable regular file inside an allowed directory, or
    :class:`PathError` saying which rule it breaks."""
    if not isinstance(path, str) or not path:
        raise ContentError(f"{what} must be a non-empty string; got {short_repr(path)}")
    if not allowed:
        raise PathError(f"{what} {short_repr(path)}: this daemon reads no paths; start it with "
                        "--allow-dir DIR, or send the frames as arrays")
    try:
        if not os.path.isabs(path):
            raise PathError(f"{what} {_q(path)} must be absolute (the daemon's working "
                            "directory is not the client's)")
        resolved = Path(path).resolve()
        if not _in_allowed(resolved, allowed):
            raise PathError(f"{what} {_q(path)} is outside the directories this daemon may read "
                            f"({', '.join(map(str, allowed))})")
        if not resolved.is_file():
            raise PathError(f"{what} {_q(path)} does not exist or is not a regular file")
        if not os.access(resolved, os.R_OK):
            raise PathError(f"{what} {_q(path)} is not readable by the daemon")
    except (OSError, ValueError) as exc:
        if isinstance(exc, PathError):
            raise
        raise PathError(f"{what} {_q(path)} cannot be used: {exc}") from None
    return str(resolved)


def check_scaling(state: DaemonState, spec: Any) -> str:
    """A submit_request's ``scaling`` map checked and loaded (a calibration file by the
    daemon's path rules, opened where it was checked), as the JSON kept in the job
    (``pairs_cl.units.from_json``); ContentError naming the bad key otherwise."""
    from pairs_cl.errors import ConfigError, InputError
    from pairs_cl.units import load_camera, scaling_from_dict

    def load(path, what):
        checked = check_path(path, state.allowed_dirs, what=what)
        roots = state.jobs.roots
        where = check_inside(checked, roots, what=what) if roots else checked
        fd = open_file(where, what=what)
        try:
            return load_camera(fd_path(fd), what)
        except InputError as exc:
            raise InputError(said_of(str(exc), fd, path)) from None
        finally:
            os.close(fd)

    if not isinstance(spec, Mapping):
        raise ContentError(f"scaling must be a map; got {short_repr(spec)}")
    try:
        return scaling_from_dict(spec, where="scaling", load_model=load).to_json()
    except (ConfigError, InputError) as exc:
        raise ContentError(str(exc)) from None


def _check_output_dir(state: DaemonState, path: Any) -> str:
    if not isinstance(path, str) or not path:
        raise ContentError(f"output_dir must be a non-empty string (an absolute path); got "
                           f"{short_repr(path)}")
    if not os.path.isabs(path):
        raise PathError(f"output_dir {short_repr(path)} must be absolute (the daemon's "
                        "working directory is not the client's)")
    try:
        resolved = Path(path).resolve()
    except (OSError, ValueError) as exc:
        raise PathError(f"output_dir {_q(path)} cannot be used: {exc}") from None
    if not _in_allowed(resolved, state.allowed_dirs):
        raise PathError(f"output_dir {_q(path)} is outside the directories this daemon may "
                        f"use ({', '.join(map(str, state.allowed_dirs)) or 'none'})")
    if resolved.exists() and not resolved.is_dir():
        raise PathError(f"output_dir {_q(path)} exists and is not a directory")
    return str(resolved)


# -- shell handlers -----------------------------------------------------------------------
def info(state: DaemonState, msg: Message) -> Reply:
    return {"protocol_version": PROTOCOL_VERSION, "pairs_cl_version": __version__,
            "session": state.session, "pid": os.getpid(), "backend": state.backend,
            "presets": list(preset_names()), "config": state.config.to_dict(),
            "preview_config": state.preview_config.to_dict(),
            "allowed_dirs": [str(d) for d in state.allowed_dirs],
            "limits": state.limits.to_dict(), "auth": state.auth, "curve": state.curve}


def configure(state: DaemonState, msg: Message) -> Reply:
    c = msg.content
    unknown = sorted(set(c) - {"config", "preview"})
    if unknown:
        raise ContentError(f"configure_request has no field(s) {', '.join(unknown)}; "
                           "known: config, preview")
    config = parse_config(c.get("config"), state.config, what="config")
    preview_config = parse_config(c.get("preview"), state.preview_config, what="preview")
    state.config, state.preview_config = config, preview_config
    return {"config": config.to_dict(), "preview_config": preview_config.to_dict()}


def submit(state: DaemonState, msg: Message) -> Reply:
    c = msg.content
    lim = state.limits
    config = parse_config(c.get("config"), state.config, what="config")
    name = _field(c, "name", str, required=False, default="")
    pairs, frames = c.get("pairs"), c.get("frames")
    if (pairs is None) == (frames is None):
        raise ContentError("submit_request needs exactly one of 'pairs' (paths) and "
                           "'frames' (arrays)")
    stereo = c.get("stereo")
    if stereo is not None and c.get("scaling") is not None:
        raise ContentError("a stereo job's results are in mm already; scaling is for 2C jobs")
    dask = c.get("dask")
    if dask is not None:
        dask = check_dask_spec(dask)
    if stereo is not None:
        if frames is not None:
            raise ContentError("a stereo job takes image paths ('pairs': [a1, b1, a2, b2] per "
                               "pair), not arrays")
        stereo = check_stereo_spec(
            stereo, lambda p, what: check_path(p, state.allowed_dirs, what=what),
            state.jobs.roots)
        # on a cluster the workers' engines run the pairs (and check their own backend)
        if stereo["warping"] and dask is None and state.backend != "opencl":
            raise ContentError(f"stereo.warping runs on the OpenCL backend; this daemon's is "
                               f"{state.backend or 'not OpenCL'}")
    scaling = c.get("scaling")
    if scaling is not None:
        scaling = check_scaling(state, scaling)
    n_paths = 4 if stereo is not None else 2
    items = _field(c, "pairs" if pairs is not None else "frames", list)
    if not items:
        raise ContentError("a job needs at least one pair")
    if len(items) > lim.max_pairs:
        raise LimitError(f"a job of {len(items)} pairs is over the limit of {lim.max_pairs} "
                         "(max_pairs)")
    output_dir = c.get("output_dir")
    if output_dir is not None:
        output_dir = _check_output_dir(state, output_dir)
        user = state.jobs.output_dir_user(output_dir)
        if user is not None:
            raise PathError(f"output_dir {_q(output_dir)} is in use by job {user}; choose "
                            "another directory")
        first = Path(output_dir) / "pair_00000.nc"
        if first.exists():
            raise PathError(f"output_dir {_q(output_dir)} already holds results ({first.name}); "
                            "choose another directory")
    kwargs: dict[str, Any] = {}
    indices = c.get("pair_indices")
    if indices is not None:
        if (not isinstance(indices, list) or len(indices) != len(items) or not all(
                isinstance(k, int) and not isinstance(k, bool) and k >= 0 for k in indices)):
            raise ContentError(f"pair_indices must be a list of {len(items)} integers >= 0 "
                               f"(each pair's index in its sequence); got "
                               f"{short_repr(indices)}")
        kwargs["indices"] = indices
    if pairs is not None:
        if msg.buffers:
            raise ArrayError("a job of paths takes no buffers")
        checked = []
        for i, p in enumerate(items):
            if not isinstance(p, list) or len(p) != n_paths:
                form = "[a1, b1, a2, b2] (a stereo job)" if stereo else "[path_a, path_b]"
                raise ContentError(f"pairs[{i}] must be a list {form}; got {short_repr(p)}")
            checked.append([check_path(x, state.allowed_dirs, what=f"pairs[{i}][{k}]")
                            for k, x in enumerate(p)])
        kwargs["pairs"] = checked
    else:
        used: set[int] = set()
        arrays = []
        for i, f in enumerate(items):
            if not isinstance(f, Mapping):
                raise ContentError(f"frames[{i}] must be a map {{a, b}}")
            a = unpack_array(f.get("a"), msg.buffers, limits=lim, what=f"frames[{i}].a",
                             used=used)
            b = unpack_array(f.get("b"), msg.buffers, limits=lim, what=f"frames[{i}].b",
                             used=used)
            check_frames(a, b, what=f"frames[{i}]")
            arrays.append((a, b))
        _all_used(msg, used)
        kwargs["frames"] = arrays
    try:
        job = state.jobs.add(config=config, output_dir=output_dir, name=name,
                             parent=msg.header, stereo=stereo, scaling=scaling, dask=dask,
                             **kwargs)
    except OSError as exc:
        raise PathError(f"cannot create the job's files: {exc}") from None
    state.publish("job_queued", {"job_id": job.job_id, "pairs_total": job.pairs_total},
                  parent=msg.header)
    return {"job_id": job.job_id, "pairs_total": job.pairs_total}


def _all_used(msg: Message, used: set[int]) -> None:
    unused = sorted(set(range(len(msg.buffers))) - used)
    if unused:
        raise ArrayError(f"buffer(s) {unused[:10]} are not referred to by any array")


def status(state: DaemonState, msg: Message) -> Reply:
    job_id = _field(msg.content, "job_id", str, required=False)
    if job_id is not None:
        return {"job": state.jobs.summary(job_id)}
    return {"jobs": state.jobs.summaries(), "tasks": state.tasks.summaries(),
            "preview": state.preview.stats(), "auth_failures": state.auth_failures}


def result(state: DaemonState, msg: Message) -> Reply:
    job = state.jobs.get(_job_id(msg.content))
    pair = _field(msg.content, "pair", int)
    if not 0 <= pair < job.pairs_total:
        raise NotFound(f"job {job.job_id} has pairs 0 to {job.pairs_total - 1}; got {pair}")
    mark = job.progress[pair]
    path = job.result_path(pair)
    if mark == FAILED:
        why = next((f for f in job.failures if f.get("pair") == pair), {})
        raise NotFound(f"pair {pair} of job {job.job_id} failed: "
                       f"{why.get('ename', '?')}: {why.get('evalue', '')}")
    if mark != DONE or not path.exists():
        raise NotFound(f"pair {pair} of job {job.job_id} is not written yet "
                       f"(job {job.state})")
    # opened where it is, through no symlink: an output directory swapped for a link to
    # elsewhere since the job ran is refused (PathError), not followed
    if state.jobs.roots is not None:
        check_inside(path, state.jobs.roots, what="result file")
    fd = open_file(path, what="result file")
    try:
        ds = read_result(fd_path(fd))
    except OSError as exc:
        raise NotFound(f"result file {str(path)!r} cannot be read: {exc}") from None
    finally:
        os.close(fd)
    buffers: list = []
    return {"dataset": pack_dataset(ds, buffers), "path": str(path)}, buffers


def cancel(state: DaemonState, msg: Message) -> Reply:
    return {"state": state.jobs.cancel(_job_id(msg.content))}


def resume(state: DaemonState, msg: Message) -> Reply:
    return {"state": state.jobs.resume(_job_id(msg.content), parent=msg.header)}


def forget(state: DaemonState, msg: Message) -> Reply:
    delete = _field(msg.content, "delete_results", bool, required=False, default=False)
    state.jobs.forget(_job_id(msg.content), delete_results=delete)
    return {}


def shutdown(state: DaemonState, msg: Message) -> Reply:
    log.info("shutdown requested (session %s)", msg.header.get("session"))
    state.stopping.set()
    state.jobs.cancel_running()
    state.tasks.cancel_all()
    return {}


# -- tasks: calibration; the MTF ------------------------------------------------------------
class Deferred:
    """A reply computed off the channel's thread: the server runs ``work()`` (which returns
    the reply's content, or raises as a handler does) in a worker thread and sends the
    reply when it ends; meanwhile the channel serves other requests."""

    def __init__(self, work: Callable[[], Reply]):
        self.work = work


def calibrate(state: DaemonState, msg: Message) -> Reply:
    from . import calvi_tasks

    req = calvi_tasks.check_request(
        msg.content, buffers=msg.buffers, limits=state.limits,
        check_path=lambda p, what: check_path(p, state.allowed_dirs, what=what),
        check_save=lambda p: calvi_tasks.check_save_path(p, state.allowed_dirs))
    roots = state.jobs.roots
    tasks = state.tasks

    def work(task):
        return calvi_tasks.run(req, task, tasks.progress, roots=roots, limits=state.limits)

    task = tasks.start("calibrate", work, total=req.total, parent=msg.header)
    return {"task_id": task.task_id, "images_total": req.total}


def task_result(state: DaemonState, msg: Message) -> Reply:
    task = state.tasks.get(_field(msg.content, "task_id", str))
    out: dict[str, Any] = {"task": task.summary()}
    if task.state == "done" and task.result is not None:
        content, buffers = task.result
        return {**out, "result": content}, list(buffers)
    return out


def task_cancel(state: DaemonState, msg: Message) -> Reply:
    return {"state": state.tasks.cancel(_field(msg.content, "task_id", str))}


def mtf(state: DaemonState, msg: Message) -> Reply:
    from .mtf import check_mtf_request, mtf_reply

    cfg, shape, backend = check_mtf_request(msg.content)
    return Deferred(lambda: mtf_reply(cfg, shape, backend))


def image(state: DaemonState, msg: Message) -> Reply:
    from .images import check_image_request, preview_reply

    path, max_size = check_image_request(
        msg.content, lambda p: check_path(p, state.allowed_dirs, what="path"))
    return Deferred(lambda: preview_reply(path, max_size, state.allowed_dirs,
                                         limits=state.limits))


def list_dir(state: DaemonState, msg: Message) -> Reply:
    from .listing import check_list_request, list_reply

    d, pattern = check_list_request(msg.content)
    return Deferred(lambda: list_reply(d, pattern, state.allowed_dirs))


def heartbeat(state: DaemonState, msg: Message) -> Reply:
    running = state.jobs.running
    tasks = sum(1 for t in state.tasks.summaries() if t["state"] == "running")
    out = {"state": "busy" if running is not None else "idle", "queued": state.jobs.queued,
           "tasks_running": tasks,
           "auth_failures": state.auth_failures,
           "time": datetime.now(UTC).isoformat()}
    if running is not None:
        out["running_job"] = running.job_id
    return out


SHELL: dict[str, Callable[[DaemonState, Message], Reply]] = {
    "info_request": info,
    "configure_request": configure,
    "submit_request": submit,
    "status_request": status,
    "result_request": result,
    "cancel_request": cancel,
    "resume_request": resume,
    "forget_request": forget,
    "shutdown_request": shutdown,
    "calibrate_request": calibrate,
    "task_result_request": task_result,
    "task_cancel_request": task_cancel,
    "mtf_request": mtf,
    "image_request": image,
    "list_request": list_dir,
}
CONTROL: dict[str, Callable[[DaemonState, Message], Reply]] = {
    "heartbeat_request": heartbeat,
    "cancel_request": cancel,
    "shutdown_request": shutdown,
    "status_request": status,
    "task_cancel_request": task_cancel,
}
_TAKES_BUFFERS = {"submit_request", "calibrate_request"}


def reply_type(msg_type: Any) -> str:
    if isinstance(msg_type, str) and msg_type.endswith("_request") and len(msg_type) < 64:
        return msg_type[: -len("_request")] + "_reply"
    return "error_reply"


def dispatch(state: DaemonState, msg: Message,
             table: Mapping[str, Callable]) -> tuple[str, dict, list]:
    """Run the handler of ``msg`` from ``table``: (reply msg_type, content, buffers).
    Never raises for a bad request: errors become error replies."""
    rtype = reply_type(msg.msg_type)

    def call():
        handler = table.get(msg.msg_type)
        if handler is None:
            raise UnknownMessageType(
                f"message type {short_repr(msg.msg_type)} is not served on this channel; known: "
                f"{', '.join(sorted(table))}")
        if msg.buffers and msg.msg_type not in _TAKES_BUFFERS:
            raise ArrayError(f"{msg.msg_type} takes no buffers; got {len(msg.buffers)}")
        return handler(state, msg)

    return finish(rtype, msg.msg_type, call)


def finish(rtype: str, msg_type: Any, call: Callable[[], Any]):
    """``(rtype, content, buffers)`` of ``call()`` (a handler's reply), its errors turned
    into error replies; a :class:`Deferred` is returned as the content, for the server to
    run and :func:`finish` again."""
    try:
        out = call()
        if isinstance(out, Deferred):
            return rtype, out, []
    except (DaemonError, PairsError) as exc:
        return rtype, error_content(error_name(exc), str(exc)), []
    except Exception as exc:
        log.exception("internal error handling %s", msg_type)
        return rtype, error_content("InternalError",
                                    f"internal error in the daemon ({type(exc).__name__}: "
                                    f"{exc}); it is logged and the daemon goes on"), []
    content, buffers = out if isinstance(out, tuple) else (out, [])
    return rtype, {"status": "ok", **content}, list(buffers)


def preview_item(state: DaemonState, msg: Message) -> PreviewItem:
    """Check a ``preview_push`` and make the item the preview worker processes."""
    if msg.msg_type != "preview_push":
        raise UnknownMessageType(f"the preview channel takes preview_push only; got "
                                 f"{short_repr(msg.msg_type)}")
    seq = _field(msg.content, "seq", int, required=False)
    used: set[int] = set()
    a = unpack_array(msg.content.get("a"), msg.buffers, limits=state.limits, what="a", used=used)
    b = unpack_array(msg.content.get("b"), msg.buffers, limits=state.limits, what="b", used=used)
    _all_used(msg, used)
    check_frames(a, b, what="preview_push")
    return PreviewItem(a, b, parent=msg.header, seq=seq)
