"""Connection files and where the daemon binds (``docs/protocol.md``, section 7).

The connection file, like Jupyter's, holds the address, the ports and the key; it is
written owner-only (mode 0600, through a temporary file renamed into place) because the key
in it is what authenticates clients.
"""

from __future__ import annotations

import ipaddress
import json
import os
from pathlib import Path
from typing import Any

from pairs_cl.errors import ConfigError
from pairs_cl.fileio import atomic_write_text

from .errors import PathError
from .protocol import PROTOCOL_VERSION

__all__ = ["CHANNELS", "default_connection_file", "default_state_dir", "write_connection_file",
           "read_connection_file", "is_loopback", "check_bind", "channel_url"]

CHANNELS = ("shell", "control", "iopub", "preview")
_REQUIRED = ("ip", "key", *(f"{c}_port" for c in CHANNELS))


def _xdg(var: str, fallback: str) -> Path:
    value = os.environ.get(var)
    return Path(value) if value and os.path.isabs(value) else Path.home() / fallback


def default_connection_file() -> Path:
    """``$XDG_RUNTIME_DIR/pairs-cl/daemon.json``, else
    ``~/.local/share/pairs-cl/runtime/daemon.json``."""
    runtime = os.environ.get("XDG_RUNTIME_DIR")
    if runtime and os.path.isabs(runtime):
        return Path(runtime) / "pairs-cl" / "daemon.json"
    return Path.home() / ".local" / "share" / "pairs-cl" / "runtime" / "daemon.json"


def default_state_dir() -> Path:
    """``$XDG_STATE_HOME/pairs-cl/daemon`` (default ``~/.local/state/pairs-cl/daemon``)."""
    return _xdg("XDG_STATE_HOME", ".local/state") / "pairs-cl" / "daemon"


def is_loopback(ip: str) -> bool:
    if ip == "localhost":
        return True
    try:
        return ipaddress.ip_address(ip).is_loopback
    except ValueError:
        return False


def check_bind(ip: str, key: str) -> None:
    """Refuse to listen beyond loopback without authentication."""
    if not isinstance(ip, str) or not ip:
        raise ConfigError(f"bind address must be an IP address; got {ip!r}")
    if not is_loopback(ip) and not key:
        raise ConfigError(f"binding to {ip!r} (beyond loopback) needs authentication: give "
                          "a key (or let the daemon generate one) instead of an empty key")


def write_connection_file(path: str | os.PathLike, info: dict[str, Any]) -> Path:
    """Write ``info`` as JSON to ``path``, readable by the owner only."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True, mode=0o700)
    # created 0600 (never readable by others, whatever the umask), then renamed into place
    return atomic_write_text(path, json.dumps({"protocol_version": PROTOCOL_VERSION, **info},
                                              indent=1), mode=0o600)


def read_connection_file(path: str | os.PathLike) -> dict[str, Any]:
    """Read and check a connection file; :class:`PathError` with what to do when it's
    missing or broken."""
    path = Path(path)
    try:
        info = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise PathError(f"no connection file {str(path)!r}: is the daemon running? "
                        "(start it with: pairs-cl daemon start)") from None
    except (OSError, ValueError) as exc:
        raise PathError(f"cannot read connection file {str(path)!r}: {exc}") from None
    if not isinstance(info, dict):
        raise PathError(f"connection file {str(path)!r} does not hold a JSON object")
    missing = [k for k in _REQUIRED if k not in info]
    if missing:
        raise PathError(f"connection file {str(path)!r} lacks {', '.join(missing)}")
    return info


def channel_url(info: dict[str, Any], channel: str) -> str:
    """The address a client connects to for ``channel``."""
    ip = info["ip"]
    if ip in ("0.0.0.0", "*", ""):
        ip = "127.0.0.1"
    elif ip == "::":
        ip = "::1"
    if ":" in ip:
        ip = f"[{ip}]"
    return f"{info.get('transport', 'tcp')}://{ip}:{int(info[f'{channel}_port'])}"
