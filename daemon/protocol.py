"""Message framing of the daemon protocol (``docs/protocol.md``, section 2).

A :class:`Session` turns (msg_type, content, parent, buffers) into the frames of one ZeroMQ
multipart message and back, signing and verifying them with an HMAC-SHA256 key; it plays
the part of ``jupyter_client.session.Session``.  Arrays travel as their own frames,
described in the content by ``{"buffer", "dtype", "shape"}`` (:func:`pack_array`,
:func:`unpack_array`); result datasets by :func:`pack_dataset` / :func:`unpack_dataset`.

Nothing here touches a socket except :meth:`Session.send` and :meth:`Session.recv`, so the
framing is tested on plain lists of bytes.
"""

from __future__ import annotations

import hashlib
import hmac
import math
import os
import reprlib
import sys
import threading
import time
import uuid
from collections import deque
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from datetime import UTC, datetime
from typing import Any

import msgpack
import numpy as np

from .errors import ArrayError, ContentError, LimitError, MessageError, SignatureError, VersionError

__all__ = [
    "PROTOCOL_VERSION",
    "DELIMITER",
    "DTYPES",
    "Limits",
    "Message",
    "Session",
    "new_key",
    "pack_array",
    "unpack_array",
    "pack_dataset",
    "unpack_dataset",
    "error_content",
    "short_repr",
    "short_text",
    "scan_msgpack",
    "MAX_DEPTH",
    "REPLAY_MAX_AGE_S",
    "REPLAY_MAX_AHEAD_S",
    "REPLAY_HISTORY",
]

PROTOCOL_VERSION = "1.6"
DELIMITER = b"<PAIRS|MSG>"
#: dtypes an array may have on the wire (always little-endian, C order).
DTYPES = ("bool", "uint8", "int8", "uint16", "int16", "uint32", "int32", "uint64", "int64",
          "float32", "float64")
_HEADER_KEYS = ("msg_id", "msg_type", "session", "date", "version")
MiB = 1 << 20
#: containers (maps, arrays) nest at most this deep in a header, parent header or content
MAX_DEPTH = 32
#: objects a header or parent header may hold (a header is 5 strings)
MAX_HEADER_OBJECTS = 256
#: routing identity frames before the delimiter: at most this many, each this small
MAX_IDENTITIES = 4
MAX_IDENTITY_BYTES = 256
#: a signed message must be dated at most this many seconds in the past ...
REPLAY_MAX_AGE_S = 120.0
#: ... and at most this many in the future (clock skew between client and daemon)
REPLAY_MAX_AHEAD_S = 30.0
#: signatures remembered (those of the last REPLAY_MAX_AGE_S + REPLAY_MAX_AHEAD_S seconds)
REPLAY_HISTORY = 1 << 17


@dataclass(frozen=True)
class Limits:
    """What one message, array, job or queue may hold (``docs/protocol.md``, section 4)."""

    max_message_bytes: int = 512 * MiB
    max_array_bytes: int = 256 * MiB
    max_buffers: int = 4096
    max_pairs: int = 100_000
    max_queued_jobs: int = 64
    max_string_bytes: int = 64 * 1024

    def __post_init__(self):
        for name, value in asdict(self).items():
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"Limits.{name} must be a positive integer; got {value!r}")

    def to_dict(self) -> dict[str, int]:
        return asdict(self)

    @property
    def max_objects(self) -> int:
        """Objects (maps, arrays, strings, numbers, ...) one msgpack frame may decode to:
        enough for a job of ``max_pairs`` paths or ``max_buffers`` arrays, no more."""
        return 4 * self.max_pairs + 16 * self.max_buffers + 1024

    @property
    def max_frames(self) -> int:
        """Frames of one message: identities, delimiter, signature, 3 maps, buffers."""
        return MAX_IDENTITIES + 5 + self.max_buffers

    @property
    def hard_frame_bytes(self) -> int:
        """The per-frame cap given to ZeroMQ (``ZMQ_MAXMSGSIZE``): a frame over it closes
        the connection without a reply, so it is never allocated."""
        return 2 * self.max_message_bytes


@dataclass
class Message:
    """One received message.  ``buffers`` are zero-copy memoryviews of the frames."""

    header: dict[str, Any]
    parent_header: dict[str, Any]
    content: dict[str, Any]
    buffers: list[memoryview] = field(default_factory=list)
    identities: list[bytes] = field(default_factory=list)

    @property
    def msg_type(self) -> str:
        return self.header["msg_type"]

    @property
    def msg_id(self) -> str:
        return self.header["msg_id"]


def new_key() -> str:
    """A random 256-bit key, as 64 hex digits."""
    return os.urandom(32).hex()


def utcnow() -> str:
    return datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%S.%fZ")


#: characters of an error message sent or stored at most
MAX_EVALUE = 2000


def short_text(value: Any, n: int = MAX_EVALUE) -> str:
    """``str(value)`` cut to ``n`` characters (an error quoting a huge value stays short)."""
    text = str(value)
    return text if len(text) <= n else text[: n - 3] + "..."


def error_content(ename: str, evalue: str) -> dict[str, str]:
    """The content of an error reply."""
    return {"status": "error", "ename": str(ename), "evalue": short_text(evalue)}


_REPR = reprlib.Repr()
_REPR.maxlevel = 3
_REPR.maxstring = 60
_REPR.maxother = 60
_REPR.maxlist = _REPR.maxtuple = _REPR.maxdict = _REPR.maxset = 6


def short_repr(value: Any, n: int = 80) -> str:
    """``repr(value)`` cut to about ``n`` characters, never recursing deeper than 3 levels
    (a value nested a thousand deep is quoted as ``[[[...]]]``, not a RecursionError)."""
    try:
        if isinstance(value, (str, bytes)):
            text = repr(value[:n])
        elif isinstance(value, (bool, int, float)) or value is None:
            text = repr(value) if not isinstance(value, int) or abs(value) < 10**60 else "<int>"
        else:
            text = _REPR.repr(value)
    except Exception:  # a repr that fails: its type is all we say
        text = f"<{type(value).__name__}>"
    return text if len(text) <= n else text[: n - 3] + "..."


# msgpack type bytes: the total size of fixed-size items (0: not a fixed-size item)
_FIXED = [0] * 256
for _b in list(range(0x00, 0x80)) + list(range(0xE0, 0x100)) + [0xC0, 0xC2, 0xC3]:
    _FIXED[_b] = 1
for _b, _n in ((0xCA, 5), (0xCB, 9), (0xCC, 2), (0xCD, 3), (0xCE, 5), (0xCF, 9),
               (0xD0, 2), (0xD1, 3), (0xD2, 5), (0xD3, 9)):
    _FIXED[_b] = _n
_EXT = frozenset((0xC7, 0xC8, 0xC9, 0xD4, 0xD5, 0xD6, 0xD7, 0xD8))
_STR = frozenset(range(0xA0, 0xC0)) | {0xD9, 0xDA, 0xDB}
_LEN_BYTES = {0xC4: 1, 0xD9: 1, 0xC5: 2, 0xDA: 2, 0xC6: 4, 0xDB: 4,  # bin, str: length
              0xDC: 2, 0xDD: 4, 0xDE: 2, 0xDF: 4}  # array, map: count


def scan_msgpack(data, *, max_objects: int, max_depth: int = MAX_DEPTH,
                 what: str = "content") -> int:
    """Walk the msgpack bytes of ``data`` without building anything and refuse what the
    protocol forbids before it is decoded: more than ``max_objects`` objects
    (:class:`LimitError`), containers nested deeper than ``max_depth``, map keys that are
    not strings, extension types (:class:`MessageError`).  Returns the object count.

    Cost: one step per object, stopped at ``max_objects``; memory: one entry per open
    container (at most ``max_depth``)."""
    view = _as_view(data)
    n = len(view)
    i = objects = 0
    stack: list[tuple[int, bool]] = []
    remaining, in_map = 1, False
    while True:
        while remaining == 0:
            if not stack:
                if i != n:
                    raise MessageError(f"{what} is not valid msgpack ("
                                       f"{'truncated' if i > n else 'bytes after the end'})")
                return objects
            remaining, in_map = stack.pop()
        if i >= n:
            raise MessageError(f"{what} is not valid msgpack (truncated)")
        is_key = in_map and remaining % 2 == 0
        remaining -= 1
        objects += 1
        if objects > max_objects:
            raise LimitError(f"{what} holds more than {max_objects} msgpack objects; the "
                             "limit follows max_pairs and max_buffers")
        b = view[i]
        if is_key and b not in _STR:
            raise MessageError(f"{what}: map keys must be strings (msgpack str); got type "
                               f"byte 0x{b:02x}")
        size = _FIXED[b]
        if size:
            i += size
            continue
        if 0xA0 <= b <= 0xBF:
            i += 1 + (b & 0x1F)
            continue
        if 0x80 <= b <= 0x9F:
            count, i = b & 0x0F, i + 1
            is_map = b < 0x90
        elif b in _LEN_BYTES:
            k = _LEN_BYTES[b]
            if i + 1 + k > n:
                raise MessageError(f"{what} is not valid msgpack (truncated)")
            count = int.from_bytes(view[i + 1:i + 1 + k], "big")
            i += 1 + k
            if b < 0xDC:  # bin or str: skip the bytes
                i += count
                continue
            is_map = b >= 0xDE
        elif b in _EXT:
            raise MessageError(f"{what}: msgpack extension types are not allowed (type byte "
                               f"0x{b:02x}); the protocol has none")
        else:
            raise MessageError(f"{what} is not valid msgpack (type byte 0x{b:02x})")
        if len(stack) + 1 > max_depth:  # this container's depth (the outermost is 1)
            raise MessageError(f"{what}: maps and arrays nested more than {max_depth} "
                               "deep; the protocol allows no deeper nesting")
        if count:
            stack.append((remaining, in_map))
            remaining, in_map = (2 * count, True) if is_map else (count, False)


def _parse_date(value: str) -> float | None:
    """Seconds since the epoch of an ISO 8601 date; None when it isn't one."""
    try:
        d = datetime.fromisoformat(value[:64])
    except ValueError:
        return None
    if d.tzinfo is None:
        d = d.replace(tzinfo=UTC)
    return d.timestamp()


def _as_view(obj) -> memoryview:
    """A flat byte memoryview of a frame, bytes or array, without copying."""
    buf = getattr(obj, "buffer", None)  # zmq.Frame
    view = buf if isinstance(buf, memoryview) else memoryview(obj)
    if view.ndim != 1 or view.format != "B":
        view = view.cast("B") if view.c_contiguous else memoryview(bytes(view))
    return view


class _ReplayGuard:
    """The signatures of the last ``ttl`` seconds, to drop replayed messages; with a
    ``journal`` file they outlive the process (appended one line per message, read back and
    compacted at start), so a message recorded before a restart doesn't replay after it.

    A message is refused when its signature was seen while it could still pass the date
    check, that is within ``ttl`` = the past window plus the future window."""

    def __init__(self, ttl: float, *, n: int = REPLAY_HISTORY,
                 journal: str | os.PathLike | None = None):
        self._ttl = float(ttl)
        self._n = n
        self._order: deque[tuple[float, bytes]] = deque()
        self._seen: set[bytes] = set()
        self._lock = threading.Lock()
        self._journal = None
        self._written = 0
        if journal is not None:
            self._path = os.fspath(journal)
            self._load()

    def _load(self) -> None:
        now = time.time()
        try:
            with open(self._path, encoding="ascii", errors="replace") as f:
                for line in f:
                    sig, _, expiry = line.strip().partition(" ")
                    try:
                        t = float(expiry)
                    except ValueError:
                        continue
                    if t > now and sig:
                        self._remember(sig.encode("ascii", "replace"), t)
        except FileNotFoundError:
            pass
        self._compact()

    def _compact(self) -> None:
        from pairs_cl.fileio import atomic_write_text

        if self._journal is not None:
            self._journal.close()
        atomic_write_text(self._path, "".join(f"{s.decode()} {t:.3f}\n"
                                              for t, s in self._order), mode=0o600)
        self._journal = open(self._path, "a", encoding="ascii")  # noqa: SIM115 (kept open)
        self._written = len(self._order)

    def _remember(self, sig: bytes, expiry: float) -> None:
        self._seen.add(sig)
        self._order.append((expiry, sig))

    def check_and_add(self, sig: bytes) -> str | None:
        """None when ``sig`` is new (and is now remembered), else why it is refused."""
        now = time.time()
        with self._lock:
            while self._order and self._order[0][0] <= now:
                self._seen.discard(self._order.popleft()[1])
            if sig in self._seen:
                return "replayed message (signature already seen)"
            if len(self._order) >= self._n:
                return (f"more than {self._n} messages within {self._ttl:g} s: the replay "
                        "history is full, wait")
            expiry = now + self._ttl
            self._remember(sig, expiry)
            if self._journal is not None:
                try:
                    self._journal.write(f"{sig.decode()} {expiry:.3f}\n")
                    self._journal.flush()
                    self._written += 1
                    if self._written > 2 * len(self._order) + 4096:
                        self._compact()
                except (OSError, ValueError):  # a full disk: memory still protects
                    pass
            return None

    def close(self) -> None:
        with self._lock:
            if self._journal is not None:
                self._journal.close()
                self._journal = None


class Session:
    """Build, sign, parse and verify messages.  Thread-safe (one session may serve all the
    daemon's threads, sharing the replay history).

    Parameters
    ----------
    key : str or bytes
        Shared HMAC key; empty: messages are neither signed nor verified.
    session : str, optional
        This side's session id (default: a new uuid).
    limits : Limits, optional
        What a received message may hold.
    check_replay : bool
        Drop a signed message whose signature was already seen, or whose header date is
        more than ``max_age_s`` old or ``max_ahead_s`` ahead (the daemon does; clients
        reading the iopub channel don't need to).
    replay_journal : path, optional
        File keeping the signatures seen across restarts (the daemon's state directory).
    """

    def __init__(self, key: str | bytes = b"", *, session: str | None = None,
                 limits: Limits | None = None, check_replay: bool = True,
                 replay_journal: str | os.PathLike | None = None,
                 max_age_s: float = REPLAY_MAX_AGE_S, max_ahead_s: float = REPLAY_MAX_AHEAD_S):
        self.key = key.encode("ascii") if isinstance(key, str) else bytes(key)
        self.session = session or uuid.uuid4().hex
        self.limits = limits or Limits()
        self.max_age_s, self.max_ahead_s = float(max_age_s), float(max_ahead_s)
        self._history = (_ReplayGuard(self.max_age_s + self.max_ahead_s,
                                      journal=replay_journal if self.key else None)
                         if check_replay else None)

    def close(self) -> None:
        """Close the replay journal."""
        if self._history is not None:
            self._history.close()

    @property
    def signed(self) -> bool:
        return bool(self.key)

    # -- building ---------------------------------------------------------------------
    def header(self, msg_type: str) -> dict[str, str]:
        return {"msg_id": uuid.uuid4().hex, "msg_type": msg_type, "session": self.session,
                "date": utcnow(), "version": PROTOCOL_VERSION}

    def sign(self, parts: Iterable) -> bytes:
        if not self.key:
            return b""
        mac = hmac.new(self.key, digestmod=hashlib.sha256)
        for p in parts:
            mac.update(p)
        return mac.hexdigest().encode("ascii")

    def serialize(self, msg_type: str, content: Mapping | None = None, *,
                  parent: Mapping | None = None, buffers: Sequence = (),
                  header: Mapping | None = None) -> tuple[dict, list]:
        """(header, frames) of a message; frames start at the delimiter."""
        header = dict(header) if header is not None else self.header(msg_type)
        parts = [
            msgpack.packb(header, use_bin_type=True),
            msgpack.packb(dict(parent or {}), use_bin_type=True),
            msgpack.packb(dict(content or {}), use_bin_type=True),
        ]
        bufs = [_as_view(b) for b in buffers]
        sig = self.sign(parts + bufs)
        return header, [DELIMITER, sig, *parts, *bufs]

    def send(self, socket, msg_type: str, content: Mapping | None = None, *,
             parent: Mapping | None = None, buffers: Sequence = (),
             identities: Sequence[bytes] = (), flags: int = 0) -> dict:
        """Send a message; returns its header.  Buffers go without a copy: don't write
        into them until ZeroMQ has sent them."""
        header, frames = self.serialize(msg_type, content, parent=parent, buffers=buffers)
        socket.send_multipart([*identities, *frames], flags=flags, copy=False)
        return header

    # -- parsing ----------------------------------------------------------------------
    @staticmethod
    def split_identities(frames: Sequence) -> tuple[list[bytes], list]:
        """(routing identities, the frames from the delimiter on).  Without a delimiter,
        the first frame is taken as the identity (what a ROUTER adds for a DEALER) and
        :class:`MessageError` is raised with ``identities`` set on it.

        Nothing is copied but small identity frames: more than a few identities, or one
        larger than a ZeroMQ routing id, is refused as it is."""
        for i, f in enumerate(frames):
            if i > MAX_IDENTITIES or len(f) > MAX_IDENTITY_BYTES:
                break
            if len(f) == len(DELIMITER) and bytes(_as_view(f)) == DELIMITER:
                return [bytes(_as_view(x)) for x in frames[:i]], list(frames[i:])
        first = frames[:1] if frames and len(frames[0]) <= MAX_IDENTITY_BYTES else []
        exc = MessageError("message has no delimiter frame <PAIRS|MSG> among its first "
                           f"{MAX_IDENTITIES + 1} frames, or routing identities over "
                           f"{MAX_IDENTITY_BYTES} bytes")
        exc.identities = [bytes(_as_view(x)) for x in first]
        raise exc

    def deserialize(self, frames: Sequence, *, identities: Sequence[bytes] = ()) -> Message:
        """Parse and verify ``frames`` (starting at the delimiter).

        Raises :class:`SignatureError` (drop, don't answer), :class:`LimitError`,
        :class:`VersionError` or :class:`MessageError`."""
        lim = self.limits
        # sizes first, from the frames' lengths: nothing is copied, hashed or decoded
        # for a message over the limits
        nframes = len(frames)
        total = sum(len(f) for f in frames[1:])
        over = None
        if nframes > 5 + lim.max_buffers:
            over = (f"message has {nframes - 5} buffers; the limit is {lim.max_buffers} "
                    "(max_buffers)")
        elif total > lim.max_message_bytes:
            over = (f"message of {total} bytes is over the limit of "
                    f"{lim.max_message_bytes} bytes (max_message_bytes)")
        if over and self.key:  # can't be answered: its sender is not authenticated
            raise SignatureError(over + "; dropped before its signature was checked")
        if over:
            raise LimitError(over)
        views = [_as_view(f) for f in frames[1:]]
        # the signature first, before anything else is looked at: an unauthenticated
        # peer gets no reply at all, not even about the message's shape
        if self.key:
            if not views:
                raise SignatureError("unsigned message (no signature frame)")
            sig = bytes(views[0])
            expected = self.sign(views[1:])
            if not hmac.compare_digest(sig, expected):
                raise SignatureError("missing or wrong signature" if sig else "unsigned message")
            if self._history is not None:
                why = self._history.check_and_add(sig)
                if why:
                    raise SignatureError(why)
        if len(frames) < 5:
            raise MessageError(f"message has {len(frames)} frames from the delimiter on; "
                               "at least 5 are needed (delimiter, signature, header, "
                               "parent_header, content)")
        nbuf = len(views) - 4
        if nbuf > lim.max_buffers:
            raise LimitError(f"message has {nbuf} buffers; the limit is {lim.max_buffers} "
                             "(max_buffers)")
        header = self._unpack_map(views[1], "header")
        for k in _HEADER_KEYS:
            if not isinstance(header.get(k), str):
                raise MessageError(f"header field {k!r} must be a string; got "
                                   f"{short_repr(header.get(k))}")
        if self.key and self._history is not None:
            self._check_date(header["date"])
        parent = self._unpack_map(views[2], "parent_header")
        version = header["version"]
        if version.split(".", 1)[0] != PROTOCOL_VERSION.split(".", 1)[0]:
            exc = VersionError(f"protocol version {short_repr(version)} is not supported; "
                               f"this daemon speaks {PROTOCOL_VERSION}")
            exc.header = header
            raise exc
        try:
            content = self._unpack_map(views[3], "content")
        except MessageError as exc:
            exc.header = header
            raise
        return Message(header, parent, content, views[4:], list(identities))

    def _check_date(self, date: str) -> None:
        """Refuse (as a replay) a signed message dated outside the window."""
        when = _parse_date(date)
        if when is None:
            raise MessageError(f"header field 'date' must be an ISO 8601 date; got "
                               f"{short_repr(date)}")
        offset = when - time.time()
        if offset < -self.max_age_s or offset > self.max_ahead_s:
            raise SignatureError(
                f"message dated {short_repr(date)} is {abs(offset):.0f} s "
                f"{'old' if offset < 0 else 'ahead'}; messages must be dated within "
                f"{self.max_age_s:g} s before and {self.max_ahead_s:g} s after the daemon's "
                "clock (replay protection): check the clocks")

    def _unpack_map(self, data: memoryview, what: str) -> dict:
        scan_msgpack(data, what=what, max_objects=(
            self.limits.max_objects if what == "content" else MAX_HEADER_OBJECTS))
        lim = self.limits.max_string_bytes
        try:
            obj = msgpack.unpackb(
                data, raw=False, strict_map_key=True, use_list=True,
                max_str_len=lim, max_bin_len=lim, max_ext_len=0,
                max_array_len=self.limits.max_pairs * 2 + 16,
                max_map_len=self.limits.max_pairs + 16,
            )
        except Exception as exc:  # msgpack raises ValueError, TypeError, its own types
            raise MessageError(f"{what} is not valid msgpack ({type(exc).__name__}: "
                               f"{str(exc)[:200]})") from None
        if not isinstance(obj, dict):
            raise MessageError(f"{what} must be a msgpack map; got {type(obj).__name__}")
        return obj

    def recv(self, socket, *, flags: int = 0) -> Message:
        """Receive and parse one message (see :meth:`deserialize`)."""
        frames = socket.recv_multipart(flags=flags, copy=False)
        identities, rest = self.split_identities(frames)
        return self.deserialize(rest, identities=identities)


# -- arrays -------------------------------------------------------------------------------
def pack_array(arr, buffers: list) -> dict[str, Any]:
    """Append ``arr``'s bytes to ``buffers`` (no copy when it is already C-contiguous and
    little-endian) and return its descriptor."""
    arr = np.asarray(arr)
    name = arr.dtype.name
    if name not in DTYPES:
        raise ArrayError(f"arrays of dtype {arr.dtype} can't be sent; allowed: "
                         f"{', '.join(DTYPES)}")
    if arr.dtype.byteorder == ">" or (arr.dtype.byteorder == "=" and sys.byteorder == "big"):
        arr = arr.astype(arr.dtype.newbyteorder("<"))
    arr = np.ascontiguousarray(arr)
    buffers.append(memoryview(arr.reshape(-1).view(np.uint8)))
    return {"buffer": len(buffers) - 1, "dtype": name, "shape": list(arr.shape)}


def unpack_array(desc: Any, buffers: Sequence, *, limits: Limits | None = None,
                 what: str = "array", used: set | None = None) -> np.ndarray:
    """The array a descriptor refers to, read-only, sharing the frame's memory.

    ``used`` collects the buffer indices taken, so that one buffer can't be claimed twice."""
    limits = limits or Limits()
    if not isinstance(desc, Mapping):
        raise ArrayError(f"{what} must be a map {{buffer, dtype, shape}}; got {_short(desc)}")
    missing = [k for k in ("buffer", "dtype", "shape") if k not in desc]
    if missing:
        raise ArrayError(f"{what} lacks {', '.join(missing)} (an array is "
                         "{buffer, dtype, shape})")
    index, dtype, shape = desc["buffer"], desc["dtype"], desc["shape"]
    if isinstance(index, bool) or not isinstance(index, int) or not 0 <= index < len(buffers):
        raise ArrayError(f"{what}.buffer must be the index of one of the {len(buffers)} "
                         f"buffers of the message; got {_short(index)}")
    if used is not None:
        if index in used:
            raise ArrayError(f"{what}.buffer {index} is used by another array too")
        used.add(index)
    if not isinstance(dtype, str) or dtype not in DTYPES:
        raise ArrayError(f"{what}.dtype must be one of {', '.join(DTYPES)}; got {_short(dtype)}")
    if (not isinstance(shape, list) or len(shape) > 8
            or not all(isinstance(n, int) and not isinstance(n, bool) and n >= 0 for n in shape)):
        raise ArrayError(f"{what}.shape must be a list of at most 8 non-negative integers; "
                         f"got {_short(shape)}")
    dt = np.dtype(dtype).newbyteorder("<")
    nbytes = math.prod(shape) * dt.itemsize
    if nbytes > limits.max_array_bytes:
        raise LimitError(f"{what} of shape {tuple(shape)} and dtype {dtype} takes {nbytes} "
                         f"bytes; the limit is {limits.max_array_bytes} (max_array_bytes)")
    buf = _as_view(buffers[index])
    if len(buf) != nbytes:
        raise ArrayError(f"{what}: buffer {index} holds {len(buf)} bytes but shape "
                         f"{tuple(shape)} of {dtype} needs {nbytes}")
    arr = np.frombuffer(buf, dtype=dt).reshape(shape)
    if arr.flags.writeable:
        arr.flags.writeable = False
    return arr


_short = short_repr


# -- datasets ------------------------------------------------------------------------------
def _plain(value: Any) -> Any:
    """An attribute value reduced to what msgpack carries (str, number, bool, lists)."""
    if isinstance(value, (str, bool, int, float)) or value is None:
        return value
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, (np.ndarray, list, tuple)):
        return [_plain(v) for v in np.asarray(value).tolist()] if isinstance(
            value, np.ndarray) else [_plain(v) for v in value]
    if isinstance(value, bytes):
        return value.decode("utf-8", "replace")
    return str(value)


def _plain_attrs(attrs: Mapping) -> dict[str, Any]:
    return {str(k): _plain(v) for k, v in attrs.items()}


def pack_dataset(ds, buffers: list) -> dict[str, Any]:
    """Describe an ``xarray.Dataset`` for a message, its arrays appended to ``buffers``."""

    def var(v):
        return {"dims": [str(d) for d in v.dims], "data": pack_array(v.values, buffers),
                "attrs": _plain_attrs(v.attrs)}

    return {
        "coords": {str(k): var(v) for k, v in ds.coords.items()},
        "data_vars": {str(k): var(v) for k, v in ds.data_vars.items()},
        "attrs": _plain_attrs(ds.attrs),
    }


#: CF attributes whose values have the variable's own type (msgpack carries numbers and
#: lists of them only, which would come back as int64 / float64)
_VARIABLE_TYPED = ("flag_values", "flag_masks", "valid_min", "valid_max", "valid_range",
                   "_FillValue", "missing_value")


def _typed_attrs(attrs: dict, dtype) -> dict:
    """``attrs`` with the :data:`_VARIABLE_TYPED` ones cast to the variable's ``dtype``
    (a value that does not fit it is left as it came)."""
    for key in _VARIABLE_TYPED:
        value = attrs.get(key)
        if isinstance(value, (list, int, float)) and not isinstance(value, bool):
            try:
                with np.errstate(invalid="ignore", over="ignore"):
                    cast = np.asarray(value).astype(dtype)
            except (TypeError, ValueError, OverflowError):
                continue
            if cast.shape == np.shape(value) and np.array_equal(cast, np.asarray(value)):
                attrs[key] = cast
    return attrs


def unpack_dataset(desc: Any, buffers: Sequence, *, limits: Limits | None = None):
    """The ``xarray.Dataset`` a :func:`pack_dataset` description refers to."""
    import xarray as xr

    if not isinstance(desc, Mapping):
        raise ContentError(f"dataset must be a map; got {_short(desc)}")
    used: set[int] = set()
    parts: dict[str, dict] = {}
    for group in ("coords", "data_vars"):
        items = desc.get(group, {})
        if not isinstance(items, Mapping):
            raise ContentError(f"dataset.{group} must be a map; got {_short(items)}")
        out = {}
        for name, v in items.items():
            if not isinstance(v, Mapping) or not isinstance(v.get("dims"), list):
                raise ContentError(f"dataset.{group}.{name} must be a map {{dims, data, attrs}}")
            arr = unpack_array(v.get("data"), buffers, limits=limits,
                               what=f"dataset.{group}.{name}.data", used=used)
            out[name] = (v["dims"], arr, _typed_attrs(dict(v.get("attrs") or {}), arr.dtype))
        parts[group] = out
    attrs = desc.get("attrs") or {}
    if not isinstance(attrs, Mapping):
        raise ContentError("dataset.attrs must be a map")
    return xr.Dataset(parts["data_vars"], coords=parts["coords"], attrs=dict(attrs))
