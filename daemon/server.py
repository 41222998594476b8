"""The daemon: four sockets, each owned by one thread, around the handlers.

======================  ==========================================================
thread                  does
======================  ==========================================================
``shell``               ROUTER: commands, through :func:`handlers.dispatch`
``control``             ROUTER: heartbeat, cancel, shutdown, status (answers while a
                        job runs, whatever the shell thread does)
``preview-in``          PULL: checks ``preview_push`` and puts it in the newest-wins slot
``iopub``               XPUB: publishes what the others queue; welcomes subscribers
``jobs``                runs batch jobs with its own engines
``preview``             runs the live preview with its own engine
``task-*``              one per running task (a calibration: :mod:`.tasks`)
``deferred-*``          deferred replies (``mtf_request``), two at most; the shell
                        thread sends their replies when they end
======================  ==========================================================

:class:`Server` is used in-process by the tests (``start`` / ``stop``) and by
``python -m pairs_cl.daemon`` (``run``).
"""

from __future__ import annotations

import fcntl
import logging
import os
import queue
import threading
import time
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any

import zmq

from pairs_cl.config import PIVConfig
from pairs_cl.errors import ConfigError, PairsError

from . import handlers
from .connection import channel_url, check_bind, is_loopback, write_connection_file
from .engines import EngineCache, engine_factory
from .errors import DaemonError, MessageError, SignatureError, error_name
from .handlers import DaemonState
from .jobs import JobQueue, run_worker
from .preview import run_preview_worker
from .protocol import Limits, Session, error_content, new_key, short_text

__all__ = ["Server"]

log = logging.getLogger("pairs_cl.daemon")
_POLL_MS = 100
_REQUEST_HWM = 16
#: deferred replies (handlers.Deferred) computed at a time, and waiting at most
_DEFERRED_WORKERS = 2
_DEFERRED_PENDING = 8


class _EventHandler(logging.Handler):
    """Publishes the log records of one server's threads as ``log`` events."""

    def __init__(self, server: Server):
        super().__init__(logging.INFO)
        self._server = server

    def emit(self, record: logging.LogRecord) -> None:
        if not record.threadName.startswith(self._server.thread_prefix):
            return
        try:
            message = record.getMessage()
        except Exception:
            message = str(record.msg)
        self._server.publish("log", {"level": record.levelname, "name": record.name,
                                     "message": message})


class Server:
    """A pairs-cl daemon.

    Parameters
    ----------
    state_dir : path
        Jobs and their results live here (``docs/protocol.md``, section 6).
    connection_file : path, optional
        Where to write the connection file (mode 0600); none written when omitted.
    ip : str
        Address to bind, ``127.0.0.1`` by default; another one needs a key.
    key : str, optional
        Shared HMAC key; ``None`` generates a random one, ``""`` turns signing off
        (loopback only).
    allowed_dirs : iterable of paths
        The directories the daemon may read images from and write results to.
    limits : Limits
    engine_factory : callable, optional
        ``factory(config) -> engine``; default ``pairs_cl.Engine(config, backend=backend)``.
    backend : str
        Engine backend for the default factory ("opencl" or "numpy").
    resume : bool
        Queue again the jobs left unfinished by an earlier run.
    ports : mapping, optional
        ``{"shell": 5555, ...}``; random free ports for those not given.
    config, preview_config : PIVConfig, optional
        Default batch and preview configurations (presets 'accurate', the CLI's default,
        and 'preview').
    curve : bool, optional
        CurveZMQ on every socket: the transport is encrypted and only peers holding the
        client key of the connection file complete the handshake (checked by a ZAP
        handler).  Default: on when binding beyond loopback, off on loopback.
    """

    def __init__(self, state_dir: str | os.PathLike, *,
                 connection_file: str | os.PathLike | None = None,
                 ip: str = "127.0.0.1", key: str | None = None,
                 allowed_dirs: Iterable[str | os.PathLike] = (), limits: Limits | None = None,
                 engine_factory: Callable[[PIVConfig], Any] | None = None,
                 backend: str = "opencl", resume: bool = True,
                 ports: Mapping[str, int] | None = None, config: PIVConfig | None = None,
                 preview_config: PIVConfig | None = None, curve: bool | None = None):
        key = new_key() if key is None else key
        check_bind(ip, key)
        if curve is None:
            curve = not is_loopback(ip) and _has_curve()
        if curve and not _has_curve():
            raise ConfigError("CurveZMQ was asked for but this libzmq is built without CURVE "
                              "(zmq.has('curve') is False); install a pyzmq wheel with "
                              "libsodium or run without --curve")
        self.curve = bool(curve)
        self._curve_keys: dict[str, bytes] = {}
        self._auth = None
        self.ip = ip
        self.key = key
        self.allowed_dirs = [Path(d) for d in allowed_dirs]
        self.limits = limits or Limits()
        self.state_dir = Path(state_dir)
        self.connection_file = Path(connection_file) if connection_file else None
        self.ports_wanted = dict(ports or {})
        self.factory = engine_factory or _default_factory(backend)
        self.backend = getattr(self.factory, "backend", backend)
        self.session = Session(key, limits=self.limits)  # replaced at start (replay journal)
        self.thread_prefix = f"pairs-cl-daemon-{id(self):x}"
        self.stopping = threading.Event()
        self._resume = resume
        self._config, self._preview_config = config, preview_config
        self._events: queue.Queue = queue.Queue(maxsize=10000)
        self._threads: list[threading.Thread] = []
        self._iopub_done = threading.Event()
        self._log_handler: _EventHandler | None = None
        self._lock_fd: int | None = None
        self._started = self._stopped = False
        self._stop_lock = threading.Lock()
        self._stopped_event = threading.Event()
        self.ctx: zmq.Context | None = None
        self.ports: dict[str, int] = {}
        self.state: DaemonState | None = None
        self._deferred_pool = None
        self._pending: dict[str, list] = {}

    # -- life cycle -------------------------------------------------------------------
    def start(self) -> Server:
        """Bind, write the connection file and start the threads; returns at once."""
        if self._started:
            raise RuntimeError("server already started")
        self._started = True
        self.state_dir.mkdir(parents=True, exist_ok=True)
        self._take_lock()
        try:
            self.session = Session(self.key, limits=self.limits,
                                   replay_journal=self.state_dir / "replay.log")
            jobs = JobQueue(self.state_dir, max_queued=self.limits.max_queued_jobs,
                            resume=self._resume, allowed_dirs=self.allowed_dirs)
            kw = {}
            if self._config is not None:
                kw["config"] = self._config
            if self._preview_config is not None:
                kw["preview_config"] = self._preview_config
            self.state = DaemonState(jobs=jobs, state_dir=self.state_dir, limits=self.limits,
                                     allowed_dirs=tuple(self.allowed_dirs), publish=self.publish,
                                     stopping=self.stopping, session=self.session.session,
                                     backend=str(self.backend), auth=self.session.signed,
                                     curve=self.curve, thread_prefix=self.thread_prefix,
                                     **kw)
            self.ctx = zmq.Context()
            if self.curve:
                self._start_curve()
            socks = self._bind()
        except BaseException:
            self._cleanup_after_failed_start()
            raise
        self._log_handler = _EventHandler(self)
        log.addHandler(self._log_handler)
        if log.level == logging.NOTSET or log.level > logging.INFO:
            log.setLevel(logging.INFO)
        st = self.state
        self._spawn("iopub", self._iopub_loop, socks["iopub"])
        self._spawn("shell", self._serve, socks["shell"], handlers.SHELL, "shell")
        self._spawn("control", self._serve, socks["control"], handlers.CONTROL, "control")
        self._spawn("preview-in", self._preview_in, socks["preview"])
        self._spawn("jobs", run_worker, st.jobs, EngineCache(self.factory), self.publish,
                    self.stopping)
        self._spawn("preview", run_preview_worker, st.preview, EngineCache(self.factory, size=2),
                    lambda: st.preview_config, self.publish, self.stopping)
        if self.connection_file is not None:
            try:
                write_connection_file(self.connection_file, self.connection_info())
            except BaseException:
                self.stop()
                raise
        # a shutdown request stops the server even when nobody waits in run()
        threading.Thread(target=self._reap, name=f"{self.thread_prefix}-reaper",
                         daemon=True).start()
        log.info("daemon listening on %s (shell %d, control %d, iopub %d, preview %d), "
                 "state in %s", self.ip, *(self.ports[c] for c in
                                           ("shell", "control", "iopub", "preview")),
                 self.state_dir)
        return self

    def connection_info(self) -> dict[str, Any]:
        info = {"transport": "tcp", "ip": self.ip,
                **{f"{c}_port": p for c, p in self.ports.items()},
                "key": self.key, "signature_scheme": "hmac-sha256", "pid": os.getpid(),
                "state_dir": str(self.state_dir)}
        if self.curve and self._curve_keys:
            info.update({f"curve_{k}": v.decode("ascii") for k, v in self._curve_keys.items()
                         if k != "server_secret"})
        return info

    def url(self, channel: str) -> str:
        return channel_url(self.connection_info(), channel)

    def run(self) -> None:
        """Start, serve until a shutdown request (or :meth:`stop` from another thread)."""
        if not self._started:
            self.start()
        try:
            while not self._stopped_event.wait(0.5):
                pass
        finally:
            self.stop()

    def wait(self, timeout: float | None = None) -> bool:
        """Wait until the server has stopped; True if it has."""
        return self._stopped_event.wait(timeout)

    def _reap(self) -> None:
        self.stopping.wait()
        self.stop()

    def stop(self, timeout: float = 30.0) -> None:
        """Stop the threads (a running job stops between passes and is marked interrupted),
        close the sockets, remove the connection file.  Idempotent; returns when done."""
        with self._stop_lock:
            if not self._started or self._stopped:
                return
            try:
                self._stop(timeout)
            finally:
                self._stopped = True
                self._stopped_event.set()

    def _stop(self, timeout: float) -> None:
        self.stopping.set()
        if self.state is not None:
            self.state.jobs.cancel_running()
            self.state.tasks.cancel_all()
        if self._deferred_pool is not None:
            self._deferred_pool.shutdown(wait=False, cancel_futures=True)
        deadline = time.monotonic() + timeout
        for t in self._threads:
            if t.name.endswith("-iopub"):
                continue
            t.join(max(0.1, deadline - time.monotonic()))
            if t.is_alive():
                log.warning("thread %s did not stop within %.0f s", t.name, timeout)
        self._iopub_done.set()
        for t in self._threads:
            if t.name.endswith("-iopub"):
                t.join(5.0)
        if self._log_handler is not None:
            log.removeHandler(self._log_handler)
        if self.connection_file is not None:
            try:
                import json

                info = json.loads(self.connection_file.read_text(encoding="utf-8"))
                if info.get("pid") == os.getpid() and info.get("shell_port") == self.ports.get(
                        "shell"):
                    self.connection_file.unlink()
            except (OSError, ValueError):
                pass
        if self._auth is not None:
            self._auth.stop()
        if all(not t.is_alive() for t in self._threads):
            self.ctx.term()
        self.session.close()
        self._release_lock()

    def __enter__(self) -> Server:
        if not self._started:
            self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stop()

    # -- set-up helpers ---------------------------------------------------------------
    def _take_lock(self) -> None:
        path = self.state_dir / "daemon.lock"
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o600)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            raise DaemonError(f"another daemon uses the state directory {str(self.state_dir)!r}; "
                              "stop it first or give another --state-dir") from None
        os.ftruncate(fd, 0)
        os.write(fd, str(os.getpid()).encode())
        self._lock_fd = fd

    def _release_lock(self) -> None:
        if self._lock_fd is not None:
            os.close(self._lock_fd)
            self._lock_fd = None

    def _start_curve(self) -> None:
        """Keys for this run (the server's secret stays in memory; the client's pair goes
        to the connection file) and a ZAP handler admitting the client key only."""
        from zmq.auth.thread import ThreadAuthenticator

        server_public, server_secret = zmq.curve_keypair()
        client_public, client_secret = zmq.curve_keypair()
        self._curve_keys = {"server_key": server_public, "server_secret": server_secret,
                            "client_key": client_public, "client_secret": client_secret}
        self._auth = ThreadAuthenticator(self.ctx, log=logging.getLogger("pairs_cl.zap"))
        self._auth.start()
        self._auth.configure_curve_callback("*", credentials_provider=_OneKey(client_public))

    def _cleanup_after_failed_start(self) -> None:
        if self._auth is not None:
            self._auth.stop()
        self.session.close()
        if self.ctx is not None:
            self.ctx.destroy(linger=0)
        self._release_lock()
        self._stopped = True

    def _bind(self) -> dict[str, zmq.Socket]:
        kinds = {"shell": zmq.ROUTER, "control": zmq.ROUTER, "iopub": zmq.XPUB,
                 "preview": zmq.PULL}
        socks = {}
        for name, kind in kinds.items():
            s = self.ctx.socket(kind)
            socks[name] = s
            # replies and the last events get a moment to leave at shutdown
            s.linger = 1000 if name != "preview" else 0
            s.setsockopt(zmq.MAXMSGSIZE, self.limits.hard_frame_bytes)
            if self.curve:
                s.curve_secretkey = self._curve_keys["server_secret"]
                s.curve_publickey = self._curve_keys["server_key"]
                s.curve_server = True
            if ":" in self.ip:
                s.ipv6 = True
            if kind == zmq.XPUB:
                s.setsockopt(zmq.XPUB_VERBOSE, 1)
                s.sndhwm = 1000
            if kind == zmq.PULL:
                s.rcvhwm = 4  # the newest-wins slot, not the socket, holds the backlog
            if kind == zmq.ROUTER:
                # requests queued per connection before ZeroMQ stops reading from it
                # (back-pressure, nothing is dropped): what a peer can make it hold
                s.rcvhwm = _REQUEST_HWM
            port = self.ports_wanted.get(name)
            addr = f"tcp://{'[' + self.ip + ']' if ':' in self.ip else self.ip}"
            if port:
                s.bind(f"{addr}:{int(port)}")
                self.ports[name] = int(port)
            else:
                self.ports[name] = s.bind_to_random_port(addr)
        return socks

    def _spawn(self, name: str, target, *args) -> None:
        t = threading.Thread(target=target, args=args, name=f"{self.thread_prefix}-{name}",
                             daemon=True)
        self._threads.append(t)
        t.start()

    # -- events -----------------------------------------------------------------------
    def publish(self, msg_type: str, content: dict, parent: dict | None = None,
                buffers=()) -> None:
        """Queue an event for the iopub thread (any thread may call this)."""
        try:
            self._events.put_nowait((msg_type, content, parent or {}, list(buffers)))
        except queue.Full:
            pass  # PUB would drop it for a slow subscriber anyway

    def _iopub_loop(self, sock: zmq.Socket) -> None:
        try:
            while True:
                self._welcome(sock)
                try:
                    msg_type, content, parent, buffers = self._events.get(timeout=0.05)
                except queue.Empty:
                    if self._iopub_done.is_set():
                        break
                    continue
                self._send_event(sock, msg_type, content, parent, buffers)
        finally:
            sock.close()

    def _welcome(self, sock: zmq.Socket) -> None:
        while sock.poll(0, zmq.POLLIN):
            sub = sock.recv()
            if sub[:1] == b"\x01":
                topic = sub[1:]
                self._send_event(sock, "iopub_welcome",
                                 {"subscription": topic.decode("utf-8", "replace")}, {}, [],
                                 topic=topic)

    def _send_event(self, sock, msg_type, content, parent, buffers, topic=None) -> None:
        try:
            self.session.send(sock, msg_type, content, parent=parent, buffers=buffers,
                              identities=[topic if topic is not None else msg_type.encode()],
                              flags=zmq.NOBLOCK)
        except zmq.ZMQError:
            pass
        except Exception:  # an unserialisable event is a bug; don't let it kill iopub
            logging.getLogger("pairs_cl.daemon.iopub").exception("cannot publish %s", msg_type)

    # -- request channels ---------------------------------------------------------------
    def _note_auth_failure(self, channel: str, why: str) -> None:
        self.state.count_auth_failure()
        n = self.state.auth_failures
        if n <= 20 or n % 1000 == 0:
            log.warning("dropped a message on %s: %s (%d dropped so far)", channel, why, n)

    def _serve(self, sock: zmq.Socket, table, channel: str) -> None:
        poller = zmq.Poller()
        poller.register(sock, zmq.POLLIN)
        pending = self._pending.setdefault(channel, [])
        try:
            while not self.stopping.is_set():
                if pending:
                    self._send_deferred(pending)
                if not poller.poll(10 if pending else _POLL_MS):
                    continue
                try:
                    frames = sock.recv_multipart(zmq.NOBLOCK, copy=False)
                except zmq.Again:
                    continue
                try:
                    self._handle(sock, frames, table, channel)
                except Exception:  # never let one message stop the channel
                    log.exception("internal error on %s", channel)
        finally:
            sock.close()

    def _handle(self, sock, frames, table, channel: str) -> None:
        session = self.session
        try:
            identities, rest = session.split_identities(frames)
        except MessageError as exc:
            if session.signed:
                self._note_auth_failure(channel, "no delimiter, unsigned")
                return
            self._reply(sock, exc.identities, "error_reply",
                        error_content(exc.ename, str(exc)), {})
            return
        try:
            msg = session.deserialize(rest, identities=identities)
        except SignatureError as exc:
            self._note_auth_failure(channel, str(exc))
            return
        except DaemonError as exc:
            header = getattr(exc, "header", None) or {}
            rtype = handlers.reply_type(header.get("msg_type")) if header else "error_reply"
            self._reply(sock, identities, rtype, error_content(error_name(exc), str(exc)), header)
            return
        rtype, content, buffers = handlers.dispatch(self.state, msg, table)
        if isinstance(content, handlers.Deferred):
            self._defer(sock, identities, rtype, msg, content, channel)
            return
        self._reply(sock, identities, rtype, content, msg.header, buffers)

    def _defer(self, sock, identities, rtype, msg, deferred, channel: str) -> None:
        """Run a deferred reply's work in the pool; the channel's thread replies when it
        ends (:meth:`_send_deferred`), serving other requests meanwhile."""
        import concurrent.futures as cf

        from .errors import LimitError

        pending = self._pending.setdefault(channel, [])
        if len(pending) >= _DEFERRED_PENDING:
            exc = LimitError(f"{len(pending)} requests of this kind are in progress (the "
                             "daemon's limit); try again when one has been answered")
            self._reply(sock, identities, rtype, error_content(exc.ename, str(exc)),
                        msg.header)
            return
        if self._deferred_pool is None:
            self._deferred_pool = cf.ThreadPoolExecutor(
                _DEFERRED_WORKERS, thread_name_prefix=f"{self.thread_prefix}-deferred")
        fut = self._deferred_pool.submit(deferred.work)
        pending.append((fut, sock, identities, rtype, msg.header))

    def _send_deferred(self, pending: list) -> None:
        for item in [p for p in pending if p[0].done()]:
            pending.remove(item)
            fut, sock, identities, rtype, header = item
            try:
                rtype, content, buffers = handlers.finish(rtype, header.get("msg_type"),
                                                          fut.result)
                self._reply(sock, identities, rtype, content, header, buffers)
            except Exception as exc:  # never let one reply stop the channel
                log.exception("deferred reply %s failed", rtype)
                try:
                    self._reply(sock, identities, rtype,
                                error_content("InternalError", f"the reply could not be "
                                              f"sent: {short_text(str(exc))}"), header)
                except Exception:  # noqa: BLE001 - logged above; the channel goes on
                    pass

    def _reply(self, sock, identities, rtype, content, parent, buffers=()) -> None:
        try:
            self.session.send(sock, rtype, content, parent=parent, buffers=buffers,
                              identities=identities, flags=zmq.NOBLOCK)
        except zmq.ZMQError as exc:  # peer gone or its pipe full: nothing to do
            log.debug("reply %s not sent: %s", rtype, exc)

    # -- preview intake -----------------------------------------------------------------
    def _preview_in(self, sock: zmq.Socket) -> None:
        slot = self.state.preview
        try:
            while not self.stopping.is_set():
                if not sock.poll(_POLL_MS, zmq.POLLIN):
                    continue
                try:
                    frames = sock.recv_multipart(zmq.NOBLOCK, copy=False)
                except zmq.Again:
                    continue
                header: dict = {}
                try:
                    _, rest = self.session.split_identities(frames)
                except MessageError as exc:
                    if self.session.signed:  # not even a message: not authenticated
                        self._note_auth_failure("preview", str(exc))
                    else:
                        self._preview_error(exc, {})
                    continue
                try:
                    msg = self.session.deserialize(rest)
                    header = msg.header
                    item = handlers.preview_item(self.state, msg)
                except SignatureError as exc:
                    self._note_auth_failure("preview", str(exc))
                    continue
                except (DaemonError, PairsError) as exc:
                    # authenticated (or signing off) but malformed: the sender hears of it
                    self._preview_error(exc, getattr(exc, "header", None) or header)
                    continue
                except Exception as exc:
                    log.exception("internal error on preview")
                    self._preview_error(exc, header)
                    continue
                slot.put(item)
        finally:
            sock.close()

    def _preview_error(self, exc: BaseException, parent: dict) -> None:
        self.state.preview.count_error()
        self.publish("preview_error", {"ename": error_name(exc), "evalue": short_text(exc)},
                     parent=parent)


def _default_factory(backend: str):
    return engine_factory(backend)


def _has_curve() -> bool:
    return bool(zmq.has("curve"))


class _OneKey:
    """ZAP credentials of one client key (z85)."""

    def __init__(self, key: bytes):
        self._key = bytes(key)

    def callback(self, domain: str, key: bytes) -> bool:
        import hmac

        return hmac.compare_digest(bytes(key), self._key)
