"""Helpers of the front-end tests (imported by the tests and by conftest.py)."""

from __future__ import annotations

import time

from pairs_cl.daemon import Server
from pairs_cl.daemon.testing import fake_engine_factory

KEY = "0123456789abcdef" * 4


def write_pairs(folder, frames, n=None):
    import tifffile

    folder.mkdir(parents=True, exist_ok=True)
    n = len(frames) if n is None else n
    for i in range(n):
        p = frames[i % len(frames)]
        tifffile.imwrite(folder / f"run_{i:03d}_a.tif", p.frame_a)
        tifffile.imwrite(folder / f"run_{i:03d}_b.tif", p.frame_b)
    return folder


def start_server(tmp_path, *, delay=0.0, allowed=None, name="state", **kw) -> Server:
    allowed = [tmp_path / "data"] if allowed is None else allowed
    (tmp_path / "data").mkdir(exist_ok=True)
    return Server(tmp_path / name, connection_file=tmp_path / f"{name}.json", key=KEY,
                  allowed_dirs=allowed, engine_factory=fake_engine_factory(delay),
                  **kw).start()


def wait_until(pred, timeout=10.0, step=0.02):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        v = pred()
        if v:
            return v
        time.sleep(step)
    raise AssertionError(f"condition not met within {timeout} s")


def count_requests(monkeypatch, msg_type: str, record) -> list:
    """The daemon's handler of ``msg_type`` (e.g. ``"mtf_request"``) counted: the list it
    returns gets ``record(msg.content)`` of every request served (in-process daemons)."""
    from pairs_cl.daemon import handlers

    seen = []
    real = handlers.SHELL[msg_type]

    def counted(state, msg):
        seen.append(record(msg.content))
        return real(state, msg)

    monkeypatch.setitem(handlers.SHELL, msg_type, counted)
    return seen
