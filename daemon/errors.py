"""Errors of the daemon and its protocol.

Each error carries ``ename``, the name sent in an error reply (see ``docs/protocol.md``,
section 3), and a message for people.  They subclass :class:`pairs_cl.errors.PairsError`.
"""

from __future__ import annotations

from pairs_cl.errors import DeviceError, PairsError

__all__ = [
    "DaemonError",
    "MessageError",
    "SignatureError",
    "VersionError",
    "UnknownMessageType",
    "ContentError",
    "ArrayError",
    "LimitError",
    "PathError",
    "NotFound",
    "JobStateError",
    "RemoteError",
    "DaemonTimeoutError",
]


class DaemonError(PairsError):
    """Base class of the daemon's errors."""

    ename = "DaemonError"


class MessageError(DaemonError, ValueError):
    """Not a message of the protocol (frames missing, bad msgpack, bad header)."""

    ename = "MessageError"


class SignatureError(MessageError):
    """Missing, wrong or replayed signature: the message is dropped, never answered."""

    ename = "SignatureError"


class VersionError(MessageError):
    """The header's protocol version has another major number."""

    ename = "VersionError"


class UnknownMessageType(MessageError):
    """The message type is not served on this channel."""

    ename = "UnknownMessageType"


class ContentError(DaemonError, ValueError):
    """A content field is missing or of the wrong type."""

    ename = "ContentError"


class ArrayError(ContentError):
    """An array descriptor is malformed or its buffer doesn't match its dtype and shape."""

    ename = "ArrayError"


class LimitError(DaemonError, ValueError):
    """A message, array, job or queue is over a configured limit."""

    ename = "LimitError"


class PathError(DaemonError, ValueError):
    """A path is outside the allowed directories, missing or unreadable."""

    ename = "PathError"


class NotFound(DaemonError, LookupError):
    """Unknown job, or result not written yet."""

    ename = "NotFound"


class JobStateError(DaemonError):
    """The request doesn't apply to the job in its present state."""

    ename = "JobStateError"


class RemoteError(DaemonError):
    """The daemon answered with ``status: error``; ``ename`` and ``evalue`` are its own."""

    def __init__(self, ename: str, evalue: str, msg_type: str = ""):
        self.ename = str(ename)
        self.evalue = str(evalue)
        self.msg_type = msg_type
        super().__init__(f"{self.ename}: {self.evalue}")


class DaemonTimeoutError(DaemonError, TimeoutError):
    """No reply from the daemon before the deadline."""

    ename = "DaemonTimeoutError"


def error_name(exc: BaseException) -> str:
    """The ``ename`` to send for ``exc``: its own ``ename``; ``DeviceError`` for every
    device failure (no device, kernel build failure, device out of memory: the kind is in
    the message); else the class name for the user-facing errors of pairs-cl; else
    ``InternalError``."""
    name = getattr(type(exc), "ename", None)
    if isinstance(name, str):
        return name
    if isinstance(exc, DeviceError):
        return "DeviceError"
    if isinstance(exc, PairsError):
        return type(exc).__name__
    return "InternalError"
