"""The pairs-cl daemon: keeps engines warm for batch jobs and a live preview, driven over
ZeroMQ with msgpack messages (the protocol: ``docs/protocol.md``).

Start one with ``pairs-cl daemon start`` (or :class:`Server` in-process) and talk to it with
:class:`Client`.
"""

import importlib

from .client import Client, PreviewResult, PreviewSession, Subscription
from .errors import DaemonError, DaemonTimeoutError, RemoteError
from .protocol import PROTOCOL_VERSION, Limits

__all__ = [
    "PROTOCOL_VERSION",
    "Client",
    "DaemonError",
    "DaemonTimeoutError",
    "Limits",
    "PreviewResult",
    "PreviewSession",
    "RemoteError",
    "Server",
    "Subscription",
]


def __getattr__(name):  # PEP 562: a client (the GUI, a script) never loads the engine
    if name == "Server":
        return importlib.import_module(".server", __name__).Server
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
