"""Closing the window while it connects: the daemon the window started is always stopped,
one it merely connected to never is (deterministic: the connection is a stand-in whose
timing the test controls, the window a real Tk under Xvfb)."""

from __future__ import annotations

import threading
from pathlib import Path

import pytest

tk = pytest.importorskip("tkinter")


class _FakeClient:
    def __init__(self):
        self.calls: list[str] = []

    def heartbeat(self, *, timeout=2.0):
        self.calls.append("heartbeat")
        return {"state": "idle", "queued": 0}

    def shutdown(self, *, timeout=2.0):
        self.calls.append("shutdown")
        return {}

    def close(self):
        self.calls.append("close")


class _FakeQueue:
    def __init__(self, client):
        import queue

        self.client = client
        self.closed = False
        self.log: list = []
        self.daemon_alive = True
        self.results = queue.Queue()

    def poll(self):
        return False

    def close(self):
        self.closed = True


@pytest.fixture
def window(display, tmp_path, monkeypatch):
    """``make(started, gate=None)``: an App whose connector gets a stand-in connection
    (``started``: this window started the daemon), after ``gate`` is set when given."""
    from pairs_cl.gui_tk import app as app_mod
    from pairs_cl.gui_tk.connect import Connection
    from pairs_cl.gui_tk.settings import Settings

    made = []

    def make(started, gate=None, queue_fails=False):
        client = _FakeClient()

        def fake_connect(daemon, *, start=True, allow_dirs=()):
            if gate is not None:
                assert gate.wait(30), "the test never released the connector"
            return Connection(client, Path(tmp_path / "daemon.json"), started, "fake daemon")

        def fake_queue(c):
            if queue_fails:
                from pairs_cl.daemon.errors import DaemonError

                raise DaemonError("no reply to subscribe")
            return _FakeQueue(c)

        monkeypatch.setattr(app_mod, "connect", fake_connect)
        monkeypatch.setattr(app_mod, "RunQueue", fake_queue)
        root = tk.Tk()
        a = app_mod.App(root, daemon=None, mtf=False,
                        settings=Settings(tmp_path / "config" / "gui.json"))
        made.append(a)
        return a, client

    yield make
    for a in made:
        a.shutdown()


def _run_connector_only(a):
    """Start the connector as the window does once shown, and let it finish, without
    running the Tk loop: its posted _connected is still undrained (the window closed
    between the connector's end and the next tick)."""
    a._on_shown()
    a._connector.join(30)
    assert not a._connector.is_alive()
    assert a.conn is None  # what the Tk thread knows: nothing yet


def test_close_after_the_connector_ended_but_before_its_result_reached_tk(window):
    """The race of the whole-suite runs: the window's own daemon was not stopped."""
    a, client = window(started=True)
    _run_connector_only(a)
    a.shutdown()
    assert "shutdown" in client.calls and "close" in client.calls


def test_close_while_the_connector_is_still_starting_the_daemon(window):
    gate = threading.Event()
    a, client = window(started=True, gate=gate)
    a._on_shown()
    assert a._connector.is_alive()
    threading.Timer(0.5, gate.set).start()  # the daemon answers while the window closes
    a.shutdown()
    assert "shutdown" in client.calls


def test_close_when_the_queue_failed_after_the_daemon_was_started(window):
    a, client = window(started=True, queue_fails=True)
    _run_connector_only(a)
    a.shutdown()
    assert "shutdown" in client.calls


@pytest.mark.parametrize("drained", [False, True])
def test_closing_never_stops_a_daemon_the_window_only_connected_to(window, drained):
    a, client = window(started=False)
    _run_connector_only(a)
    if drained:
        a._tick()  # _connected ran: the window knows the connection
        assert a.conn is not None
    a.shutdown()
    assert "shutdown" not in client.calls and "heartbeat" not in client.calls
    assert "close" in client.calls
