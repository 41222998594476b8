"""The Python client of the daemon.

>>> from pairs_cl.daemon import Client
>>> with Client("~/.local/share/pairs-cl/runtime/daemon.json") as c:   # doctest: +SKIP
...     job = c.submit([["/data/a0.tif", "/data/b0.tif"]], config="fast")
...     c.wait(job, timeout=600)
...     for ds in c.results(job):
...         print(float(ds.u.mean()))

Live preview beside an acquisition::

    def show(result):                  # called in a background thread
        print(result.seq, result.latency_s, result.dataset.u.shape)

    with client.preview(show) as pv:
        for a, b in camera:            # as fast as the camera records
            pv.push(a, b)              # never blocks; False when the pair was dropped

Every call has a deadline; no call waits for ever.  A :class:`Client` may be shared by
threads (each channel is used under a lock); callbacks run in the subscription's own thread.
"""

from __future__ import annotations

import collections
import dataclasses
import logging
import math
import os
import threading
import time
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import zmq

from pairs_cl.config import PIVConfig

from .connection import channel_url, read_connection_file
from .errors import DaemonError, DaemonTimeoutError, RemoteError
from .protocol import Message, Session, pack_array, unpack_array, unpack_dataset

__all__ = ["Client", "Subscription", "PreviewSession", "PreviewResult", "TERMINAL_STATES"]

log = logging.getLogger("pairs_cl.daemon.client")

#: job states after which nothing more happens to a job
TERMINAL_STATES = ("done", "failed", "cancelled", "interrupted")
_JOB_END_EVENTS = ("job_done", "job_failed", "job_cancelled")


def _scaling_spec(scaling: Any) -> dict:
    """A scaling as the protocol's map (a calibration path made absolute)."""
    if hasattr(scaling, "px_per_mm"):  # a pairs_cl.units.Scaling (a dataclass)
        return {k: list(v) if isinstance(v, tuple) else v
                for k, v in dataclasses.asdict(scaling).items()}
    if not isinstance(scaling, Mapping):
        return scaling  # the daemon says what is wrong with it
    spec = dict(scaling)
    if isinstance(spec.get("calibration"), str | os.PathLike):
        spec["calibration"] = os.path.abspath(os.fspath(spec["calibration"]))
    return spec


def _config_spec(config: PIVConfig | str | Mapping | None):
    if config is None or isinstance(config, str):
        return config
    if isinstance(config, PIVConfig):
        return config.to_dict()
    if isinstance(config, Mapping):
        return dict(config)
    raise TypeError(f"config must be a PIVConfig, a preset name or a dict; got "
                    f"{type(config).__name__}")


class Client:
    """A connection to a running daemon.

    Parameters
    ----------
    connection : path or mapping
        The daemon's connection file, or its content.
    timeout : float
        Default deadline of a request, in s.
    """

    def __init__(self, connection: str | os.PathLike | Mapping, *, timeout: float = 10.0):
        if isinstance(connection, Mapping):
            self.connection_info = dict(connection)
        else:
            self.connection_info = read_connection_file(Path(connection).expanduser())
        self.timeout = float(timeout)
        self.session = Session(self.connection_info.get("key", ""), check_replay=False)
        self.ctx = zmq.Context()
        self._sockets: dict[str, zmq.Socket] = {}
        self._locks = {"shell": threading.Lock(), "control": threading.Lock()}
        self._children: list = []
        self._closed = False

    # -- plumbing ---------------------------------------------------------------------
    def url(self, channel: str) -> str:
        return channel_url(self.connection_info, channel)

    def socket(self, kind: int, channel: str) -> zmq.Socket:
        """A new socket connected to ``channel`` (LINGER 0); the caller closes it."""
        s = self.ctx.socket(kind)
        s.linger = 0
        info = self.connection_info
        if info.get("curve_server_key"):  # CurveZMQ: encrypted, this client's key admitted
            s.curve_serverkey = info["curve_server_key"].encode("ascii")
            s.curve_publickey = info["curve_client_key"].encode("ascii")
            s.curve_secretkey = info["curve_client_secret"].encode("ascii")
        s.connect(self.url(channel))
        return s

    def _channel(self, channel: str) -> zmq.Socket:
        s = self._sockets.get(channel)
        if s is None:
            s = self._sockets[channel] = self.socket(zmq.DEALER, channel)
        return s

    def request(self, msg_type: str, content: Mapping | None = None, *,
                buffers: Sequence = (), timeout: float | None = None,
                channel: str = "shell") -> Message:
        """Send ``<type>_request`` on ``channel`` and return its reply.

        Raises :class:`RemoteError` for an error reply (``ename``, ``evalue``) and
        :class:`DaemonTimeoutError` when no reply comes within ``timeout`` s."""
        if channel not in self._locks:
            raise ValueError(f"channel must be 'shell' or 'control'; got {channel!r}")
        if not msg_type.endswith("_request"):
            msg_type += "_request"
        timeout = self.timeout if timeout is None else float(timeout)
        deadline = time.monotonic() + timeout
        with self._locks[channel]:
            sock = self._channel(channel)
            if not sock.poll(max(0, int(timeout * 1000)), zmq.POLLOUT):
                raise self._timeout(msg_type, channel, timeout)
            try:
                header = self.session.send(sock, msg_type, content or {}, buffers=buffers,
                                           flags=zmq.NOBLOCK)
            except zmq.Again:
                raise self._timeout(msg_type, channel, timeout) from None
            while True:
                left = deadline - time.monotonic()
                if left <= 0 or not sock.poll(int(left * 1000) + 1, zmq.POLLIN):
                    raise self._timeout(msg_type, channel, timeout)
                frames = sock.recv_multipart(copy=False)
                try:
                    _, rest = self.session.split_identities(frames)
                    reply = self.session.deserialize(rest)
                except DaemonError as exc:
                    log.warning("dropped a bad reply on %s: %s", channel, exc)
                    continue
                if reply.parent_header.get("msg_id") != header["msg_id"]:
                    continue  # the late reply of an earlier request that timed out
                if reply.content.get("status") == "error":
                    raise RemoteError(reply.content.get("ename", "Error"),
                                      reply.content.get("evalue", ""), reply.msg_type)
                return reply

    def _timeout(self, msg_type: str, channel: str, timeout: float) -> DaemonTimeoutError:
        return DaemonTimeoutError(f"no reply to {msg_type} from the daemon at "
                                  f"{self.url(channel)} within {timeout:g} s; is it running? "
                                  "(pairs-cl daemon status)")

    @staticmethod
    def _content(reply: Message) -> dict:
        return {k: v for k, v in reply.content.items() if k != "status"}

    # -- commands ---------------------------------------------------------------------
    def info(self, *, timeout: float | None = None) -> dict:
        return self._content(self.request("info", timeout=timeout))

    def heartbeat(self, *, timeout: float = 2.0) -> dict:
        """The daemon's state through the control channel (answers while a job runs)."""
        return self._content(self.request("heartbeat", timeout=timeout, channel="control"))

    def configure(self, config: PIVConfig | str | Mapping | None = None, *,
                  preview: PIVConfig | str | Mapping | None = None,
                  timeout: float | None = None) -> dict:
        """Set the daemon's default batch configuration and/or the preview's."""
        content = {}
        if config is not None:
            content["config"] = _config_spec(config)
        if preview is not None:
            content["preview"] = _config_spec(preview)
        return self._content(self.request("configure", content, timeout=timeout))

    def submit(self, pairs: Iterable[Sequence[str | os.PathLike]] | None = None, *,
               frames: Iterable[tuple[np.ndarray, np.ndarray]] | None = None,
               config: PIVConfig | str | Mapping | None = None,
               output_dir: str | os.PathLike | None = None, name: str | None = None,
               stereo: Mapping | None = None, scaling: Any = None,
               dask: str | None = None, timeout: float | None = None,
               pair_indices: Sequence[int] | None = None) -> str:
        """Queue a job of image pairs, by path (made absolute here) or as arrays; returns
        the job id. A stereo job (``stereo={"calibration": path, ...}``, docs/protocol.md)
        takes four paths per pair: camera 1's A and B, then camera 2's.  ``scaling``: the
        physical units of every result, a map ``{"px_per_mm", "dt", "origin"?,
        "y_axis"?}`` or ``{"calibration": path, "dt", "plane_z"?}``, or a
        :class:`pairs_cl.units.Scaling`.  ``dask``: a Dask scheduler's address
        (``tcp://host:8786``): the daemon sends the job's pairs to that cluster instead
        of computing them itself.  ``pair_indices``: each pair's index in the sequence it
        was selected from, recorded in its result as ``pair`` (an older daemon ignores
        it)."""
        content: dict[str, Any] = {}
        if pair_indices is not None:
            content["pair_indices"] = [int(k) for k in pair_indices]
        buffers: list = []
        if pairs is not None:
            content["pairs"] = [[os.path.abspath(os.fspath(p)) for p in pair] for pair in pairs]
        if scaling is not None:
            content["scaling"] = _scaling_spec(scaling)
        if dask is not None:
            content["dask"] = dask
        if stereo is not None:
            spec = dict(stereo)
            cal = spec.get("calibration")
            if cal is not None:
                cal = [cal] if isinstance(cal, str | os.PathLike) else list(cal)
                spec["calibration"] = [os.path.abspath(os.fspath(p)) for p in cal]
            content["stereo"] = spec
        if frames is not None:
            content["frames"] = [{"a": pack_array(a, buffers), "b": pack_array(b, buffers)}
                                 for a, b in frames]
        if config is not None:
            content["config"] = _config_spec(config)
        if output_dir is not None:
            content["output_dir"] = os.path.abspath(os.fspath(output_dir))
        if name:
            content["name"] = name
        reply = self.request("submit", content, buffers=buffers, timeout=timeout)
        return reply.content["job_id"]

    def status(self, job_id: str | None = None, *, timeout: float | None = None) -> dict:
        """``{"job": JOB}`` for one job, else ``{"jobs": [...], "preview": ..., ...}``."""
        content = {"job_id": job_id} if job_id is not None else {}
        return self._content(self.request("status", content, timeout=timeout))

    def cancel(self, job_id: str, *, timeout: float | None = None) -> str:
        """Cancel a job (through the control channel); returns its state."""
        return self.request("cancel", {"job_id": job_id}, timeout=timeout,
                            channel="control").content["state"]

    def resume(self, job_id: str, *, timeout: float | None = None) -> str:
        return self.request("resume", {"job_id": job_id}, timeout=timeout).content["state"]

    def forget(self, job_id: str, *, delete_results: bool = False,
               timeout: float | None = None) -> None:
        self.request("forget", {"job_id": job_id, "delete_results": delete_results},
                     timeout=timeout)

    def shutdown(self, *, timeout: float | None = None) -> None:
        """Ask the daemon to stop (through the control channel)."""
        self.request("shutdown", timeout=timeout, channel="control")

    def wait(self, job_id: str, *, timeout: float | None = None, poll: float = 1.0,
             progress: Callable[[int, int, int], Any] | None = None) -> dict:
        """Wait until the job is done, failed, cancelled or interrupted; returns its
        summary.  Woken by the job's events; polls ``status`` every ``poll`` s as well,
        since PUB may drop events.  ``timeout=None`` waits without a deadline.
        ``progress(pairs_done, pairs_failed, pairs_total)`` is called (in this thread)
        whenever those counts change, from the job's ``job_pair_done`` events and the
        status polls."""
        deadline = None if timeout is None else time.monotonic() + timeout
        wake = threading.Event()
        ended = False
        counts = {"done": 0, "failed": 0}
        # the pairs the events told of, by index: a status poll may have counted a pair
        # before its event arrives, so the counts are the larger of the two, never the sum
        seen: dict[str, set] = {"done": set(), "failed": set()}
        lock = threading.Lock()

        def on_event(msg: Message) -> None:
            nonlocal ended
            if msg.content.get("job_id") != job_id:
                return
            if msg.msg_type in _JOB_END_EVENTS:
                ended = True
            elif msg.msg_type == "job_pair_done":
                kind = "failed" if "ename" in msg.content else "done"
                with lock:
                    seen[kind].add(msg.content.get("pair", len(seen[kind])))
                    counts[kind] = max(counts[kind], len(seen[kind]))
            wake.set()

        topics = _JOB_END_EVENTS + (("job_pair_done",) if progress is not None else ())
        try:
            sub = self.subscribe(on_event, topics=topics,
                                 timeout=min(5.0, timeout if timeout is not None else 5.0))
        except DaemonTimeoutError:
            sub, poll = None, min(poll, 0.2)
        shown = None
        last_status = -math.inf
        try:
            while True:
                wake.clear()
                if ended or time.monotonic() - last_status >= poll or progress is None:
                    job = self.status(job_id)["job"]
                    last_status = time.monotonic()
                    with lock:  # the daemon's counts: events may have been missed
                        counts["done"] = max(counts["done"], job["pairs_done"])
                        counts["failed"] = max(counts["failed"], job["pairs_failed"])
                    if job["state"] in TERMINAL_STATES:
                        final = (job["pairs_done"], job["pairs_failed"])
                        if progress is not None and final != shown:
                            progress(*final, job["pairs_total"])
                        return job
                    total = job["pairs_total"]
                if progress is not None:
                    with lock:
                        now = (counts["done"], counts["failed"])
                    if now != shown:
                        shown = now
                        progress(now[0], now[1], total)
                left = None if deadline is None else deadline - time.monotonic()
                if left is not None and left <= 0:
                    raise DaemonTimeoutError(f"job {job_id} is still {job['state']} after "
                                             f"{timeout:g} s")
                wake.wait(poll if left is None else min(poll, left))
        finally:
            if sub is not None:
                sub.close()

    def result(self, job_id: str, pair: int = 0, *, timeout: float | None = None):
        """The result of one pair as an ``xarray.Dataset``."""
        reply = self.request("result", {"job_id": job_id, "pair": int(pair)}, timeout=timeout)
        return unpack_dataset(reply.content["dataset"], reply.buffers).copy(deep=True)

    def results(self, job_id: str, *, timeout: float | None = None) -> Iterator:
        """The results of the job's pairs that are written, in pair order."""
        job = self.status(job_id, timeout=timeout)["job"]
        failed = {f["pair"] for f in job.get("failures", [])}
        for i in range(job["pairs_total"]):
            if i in failed:
                continue
            try:
                yield self.result(job_id, i, timeout=timeout)
            except RemoteError as exc:
                if exc.ename != "NotFound":
                    raise

    # -- tasks: calibration, MTF ----------------------------------------------------------
    def calibrate(self, images: Sequence[Mapping] | None = None, *,
                  views: Sequence[Mapping] | None = None, options: Mapping | None = None,
                  fit: bool = True, save: str | os.PathLike | None = None,
                  timeout: float | None = None) -> str:
        """Start a calibration task on the daemon; returns its task id.

        ``images``: ``[{"path", "z", "camera", "origin"?, "x_axis"?, "y_axis"?,
        "excluded"?}]`` (paths made absolute here) to detect, then (``fit``) fit; or
        ``views``: ``[{"camera", "z", "name", "image_shape", "image_xy": (n, 2) array,
        "world_xyz": (n, 3) array}]`` of detected points to fit.  ``options``: CalVi's
        detection and model options.  ``save``: where the daemon writes the model file.
        Follow it with :meth:`task_wait` / :meth:`task_result` (docs/protocol.md)."""
        content: dict[str, Any] = {"options": dict(options or {}), "fit": bool(fit)}
        buffers: list = []
        if images is not None:
            content["images"] = [{**dict(im), "path": os.path.abspath(os.fspath(im["path"]))}
                                 if isinstance(im, Mapping) and isinstance(
                                     im.get("path"), str | os.PathLike) else im
                                 for im in images]
        if views is not None:
            content["views"] = [{**{k: v for k, v in dict(vw).items()
                                    if k not in ("image_xy", "world_xyz")},
                                 "image_xy": pack_array(np.asarray(vw["image_xy"], np.float64),
                                                        buffers),
                                 "world_xyz": pack_array(np.asarray(vw["world_xyz"],
                                                                    np.float64), buffers)}
                                for vw in views]
        if save is not None:
            content["save"] = os.path.abspath(os.fspath(save))
        reply = self.request("calibrate", content, buffers=buffers, timeout=timeout)
        return reply.content["task_id"]

    def task_result(self, task_id: str, *, timeout: float | None = None) -> tuple:
        """``(task summary, result content or None, buffers)`` of a task."""
        reply = self.request("task_result", {"task_id": task_id}, timeout=timeout)
        return reply.content["task"], reply.content.get("result"), reply.buffers

    def task_cancel(self, task_id: str, *, timeout: float | None = None) -> str:
        """Cancel a task (through the control channel); returns its state."""
        return self.request("task_cancel", {"task_id": task_id}, timeout=timeout,
                            channel="control").content["state"]

    def task_wait(self, task_id: str, *, timeout: float | None = None, poll: float = 0.2,
                  progress: Callable[[dict], Any] | None = None) -> tuple:
        """Wait until the task has ended (polling its state; ``progress(task summary)``
        whenever its count changes); returns :meth:`task_result`'s tuple."""
        deadline = None if timeout is None else time.monotonic() + timeout
        shown = None
        while True:
            task, result, buffers = self.task_result(task_id)
            if progress is not None and (task["done"], task["step"]) != shown:
                shown = (task["done"], task["step"])
                progress(task)
            if task["state"] != "running":
                return task, result, buffers
            if deadline is not None and time.monotonic() >= deadline:
                raise DaemonTimeoutError(f"task {task_id} is still running after "
                                         f"{timeout:g} s")
            time.sleep(poll)

    def mtf(self, config: PIVConfig | str | Mapping, *, shape: Sequence[int] | None = None,
            backend: str | None = None, timeout: float | None = 60.0) -> dict:
        """The MTF of a configured method and the engine's plan of it (``mtf_request``):
        ``{"wavelengths": [...], "curves": [{"label", "mtf": [...]}], "plan": str}``."""
        content: dict[str, Any] = {"config": _config_spec(config)}
        if shape is not None:
            content["shape"] = [int(shape[0]), int(shape[1])]
        if backend is not None:
            content["backend"] = backend
        return self._content(self.request("mtf", content, timeout=timeout))

    def image(self, path: str | os.PathLike, *, max_size: int = 1024,
              timeout: float | None = 30.0) -> tuple[np.ndarray, dict]:
        """A preview of an image file the *daemon* reads (``image_request``, 1.5):
        ``(float32 block-mean array, {"shape", "dtype", "factor", "min", "max"})``, the
        array's longer side at most ``max_size`` px."""
        reply = self.request("image", {"path": str(path), "max_size": int(max_size)},
                             timeout=timeout)
        info = {k: v for k, v in reply.content.items() if k not in ("status", "preview")}
        return np.array(unpack_array(reply.content["preview"], reply.buffers)), info

    def list_dir(self, dir: str | os.PathLike, *, pattern: str | None = None,
                 timeout: float | None = 30.0) -> list[dict]:
        """The regular files of a directory the *daemon* reads (``list_request``, 1.5):
        ``[{"name", "size", "mtime"}, ...]`` sorted by name (``pattern``: an fnmatch
        filter on the name)."""
        content = {"dir": str(dir)}
        if pattern is not None:
            content["pattern"] = pattern
        return list(self.request("list", content, timeout=timeout).content["files"])

    # -- events -------------------------------------------------------------------------
    def subscribe(self, callback: Callable[[Message], Any], *, topics: Iterable[str] = ("",),
                  timeout: float = 5.0) -> Subscription:
        """Call ``callback(message)`` for each event whose type starts with one of
        ``topics`` (``""``: all), in a background thread, until ``.close()``.  Returns once
        the daemon has acknowledged the subscription (``iopub_welcome``)."""
        sub = Subscription(self, callback, tuple(topics), timeout)
        self._children.append(sub)
        return sub

    def preview(self, callback: Callable[[PreviewResult], Any] | None = None, *,
                config: PIVConfig | str | Mapping | None = None, hwm: int = 2,
                timeout: float = 5.0) -> PreviewSession:
        """A live-preview session: ``push(frame_a, frame_b)``; results to ``callback``."""
        if config is not None:
            self.configure(preview=config)
        pv = PreviewSession(self, callback, hwm=hwm, timeout=timeout)
        self._children.append(pv)
        return pv

    # -- life --------------------------------------------------------------------------
    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        for child in list(self._children):
            child.close()
        for s in self._sockets.values():
            s.close(linger=0)
        if self._children:  # a callback thread that would not stop: don't wait for it
            self.ctx.destroy(linger=0)
        else:
            self.ctx.term()

    def __enter__(self) -> Client:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _discard(items: list, obj) -> None:
    try:
        items.remove(obj)
    except ValueError:
        pass


class Subscription:
    """Events of the iopub channel delivered to a callback in a background thread."""

    def __init__(self, client: Client, callback: Callable[[Message], Any],
                 topics: tuple[str, ...], timeout: float):
        self._client = client
        self._callback = callback
        self._topics = topics or ("",)
        self._stop = threading.Event()
        self._ready = threading.Event()
        self._welcomed: set[str] = set()
        self._error: BaseException | None = None
        self.dropped = 0
        self._thread = threading.Thread(target=self._run, daemon=True,
                                        name="pairs-cl-client-events")
        self._thread.start()
        if not self._ready.wait(timeout):
            self.close()
            raise DaemonTimeoutError(f"the daemon at {client.url('iopub')} did not acknowledge "
                                     f"the subscription within {timeout:g} s")
        if self._error is not None:
            self.close()
            raise self._error

    def _run(self) -> None:
        try:
            sock = self._client.socket(zmq.SUB, "iopub")
        except Exception as exc:
            self._error = exc
            self._ready.set()
            return
        try:
            for t in self._topics:
                sock.setsockopt(zmq.SUBSCRIBE, t.encode())
            session = self._client.session
            while not self._stop.is_set():
                if not sock.poll(100, zmq.POLLIN):
                    continue
                frames = sock.recv_multipart(copy=False)
                try:
                    _, rest = session.split_identities(frames)
                    msg = session.deserialize(rest)
                except DaemonError:
                    self.dropped += 1
                    continue
                if msg.msg_type == "iopub_welcome":
                    self._welcomed.add(msg.content.get("subscription", ""))
                    if all(t in self._welcomed for t in self._topics):
                        self._ready.set()
                    continue
                try:
                    self._callback(msg)
                except Exception:
                    log.exception("event callback failed on %s", msg.msg_type)
        finally:
            sock.close(linger=0)

    def close(self, timeout: float = 5.0) -> None:
        self._stop.set()
        if self._thread is not threading.current_thread():
            self._thread.join(timeout)
        _discard(self._client._children, self)


@dataclass
class PreviewResult:
    """A preview result (or error) for one pushed pair."""

    seq: int | None
    dataset: Any  # xarray.Dataset, None for an error
    latency_s: float | None  # from push() to the result's arrival; None if not pushed here
    compute_s: float | None
    dropped: int  # pairs the daemon dropped so far (newest-wins)
    error: str | None = None


class PreviewSession:
    """Push frame pairs for the live preview; results go to ``callback``.

    ``push`` never blocks: when the daemon falls behind, the pipe's high-water mark is
    reached and the pair is dropped here (``dropped_local``); the daemon also drops stale
    pairs itself (``PreviewResult.dropped``).  Arrays are sent without a copy: don't write
    into a frame after pushing it (pass ``copy=True`` if the camera reuses its buffers).
    """

    def __init__(self, client: Client, callback: Callable[[PreviewResult], Any] | None, *,
                 hwm: int = 2, timeout: float = 5.0):
        self._client = client
        self._callback = callback
        self._sent: collections.OrderedDict[str, float] = collections.OrderedDict()
        self._lock = threading.Lock()
        self.pushed = 0
        self.dropped_local = 0
        self.results = 0
        self.errors = 0
        self.latencies: collections.deque[float] = collections.deque(maxlen=100_000)
        self._seq = 0
        self._push = client.socket(zmq.PUSH, "preview")
        self._push.sndhwm = max(1, int(hwm))
        try:
            self._sub = client.subscribe(self._on_event, topics=("preview_",), timeout=timeout)
        except BaseException:
            self._push.close(linger=0)
            raise
        self._closed = False

    def push(self, frame_a: np.ndarray, frame_b: np.ndarray, *, seq: int | None = None,
             copy: bool = False) -> bool:
        """Offer a pair to the preview; False when it was dropped here (daemon behind)."""
        t0 = time.perf_counter()
        if copy:
            frame_a, frame_b = np.array(frame_a), np.array(frame_b)
        if seq is None:
            seq = self._seq
        self._seq = seq + 1
        buffers: list = []
        content = {"a": pack_array(frame_a, buffers), "b": pack_array(frame_b, buffers),
                   "seq": int(seq)}
        header, frames = self._client.session.serialize("preview_push", content,
                                                        buffers=buffers)
        with self._lock:
            self._sent[header["msg_id"]] = t0
            while len(self._sent) > 10_000:
                self._sent.popitem(last=False)
        try:
            self._push.send_multipart(frames, flags=zmq.NOBLOCK, copy=False)
        except zmq.Again:
            with self._lock:
                self._sent.pop(header["msg_id"], None)
            self.dropped_local += 1
            return False
        self.pushed += 1
        return True

    def _on_event(self, msg: Message) -> None:
        with self._lock:
            t0 = self._sent.pop(msg.parent_header.get("msg_id", ""), None)
        if t0 is None:
            return  # another client's pair
        latency = time.perf_counter() - t0
        c = msg.content
        if msg.msg_type == "preview_result":
            try:
                ds = unpack_dataset(c["dataset"], msg.buffers).copy(deep=True)
            except (DaemonError, KeyError) as exc:
                self.errors += 1
                result = PreviewResult(c.get("seq"), None, latency, None, 0, f"bad result: {exc}")
            else:
                self.results += 1
                self.latencies.append(latency)
                result = PreviewResult(c.get("seq"), ds, latency, c.get("compute_s"),
                                       int(c.get("dropped", 0)))
        elif msg.msg_type == "preview_error":
            self.errors += 1
            result = PreviewResult(c.get("seq"), None, latency, None, 0,
                                   f"{c.get('ename')}: {c.get('evalue')}")
        else:
            return
        if self._callback is not None:
            self._callback(result)

    def close(self) -> None:
        if getattr(self, "_closed", True):
            return
        self._closed = True
        self._sub.close()
        self._push.close(linger=0)
        _discard(self._client._children, self)

    def __enter__(self) -> PreviewSession:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
