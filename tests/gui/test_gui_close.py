"""Closing the window while it connects: the daemon the window started is always stopped,
one it merely connected to never is (deterministic: the connection is a stand-in whose
timing the test controls, the window a real Tk under Xvfb)."""

from __future__ import annotations

import threading
from pathlib import Path

import pytest

tk = pytest.importorskip("tkinter")


class _FakeClient:
    """A daemon's client: ``jobs`` and ``tasks`` are the summaries its status lists
    (``client``: who submitted them, as a 1.5 daemon says); ``cancel_delay``: how long a
    task_cancel takes to answer."""

    ME = "window-session"

    def __init__(self):
        from types import SimpleNamespace

        self.calls: list[str] = []
        self.session = SimpleNamespace(session=self.ME)
        self.jobs: list[dict] = []
        self.tasks: list[dict] | None = []
        self.cancel_delay = 0.0

    def heartbeat(self, *, timeout=2.0):
        self.calls.append("heartbeat")
        running = [j for j in self.jobs if j["state"] == "running"]
        out = {"state": "busy" if running else "idle",
               "queued": sum(j["state"] == "queued" for j in self.jobs),
               "tasks_running": sum(t["state"] == "running" for t in self.tasks or [])}
        return out

    def request(self, msg_type, content=None, *, timeout=None, channel="shell"):
        from types import SimpleNamespace

        assert msg_type == "status" and channel == "control"
        self.calls.append("status")
        out = {"jobs": self.jobs}
        if self.tasks is not None:
            out["tasks"] = self.tasks
        return SimpleNamespace(content=out)

    def task_cancel(self, task_id, *, timeout=None):
        import time

        from pairs_cl.daemon.errors import DaemonTimeoutError

        self.calls.append(f"task_cancel {task_id}")
        if self.cancel_delay > timeout:
            time.sleep(timeout)
            raise DaemonTimeoutError("no reply to task_cancel_request")
        time.sleep(self.cancel_delay)
        for t in self.tasks or []:
            if t["task_id"] == task_id:
                t["state"] = "cancelled"
        return "cancelled"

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

        def fake_queue(c, **_kw):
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


# -- closing with work on the daemon: this window's tasks cancelled, others' work kept ----
def _connected(window, started):
    a, client = window(started=started)
    _run_connector_only(a)
    a._tick()
    assert a.conn is not None
    return a, client


def _task(tid, client, state="running"):
    return {"task_id": tid, "kind": "calibrate", "state": state, "client": client}


@pytest.mark.parametrize("started", [False, True])
def test_closing_cancels_this_windows_running_tasks_and_no_other(window, started):
    """A CalVi task this window started on a (remote) daemon is cancelled at close, before
    the client goes; another client's task is not touched."""
    a, client = _connected(window, started)
    client.tasks = [_task("mine", client.ME), _task("theirs", "other-session")]
    a.own_tasks.add("mine")
    a.shutdown()
    assert "task_cancel mine" in client.calls
    assert "task_cancel theirs" not in client.calls
    assert client.calls.index("task_cancel mine") < client.calls.index("close")
    assert any("cancelled 1 calibration task" in n for n in a.closing_notes)
    if started:  # another client's task runs: the daemon stays
        assert "shutdown" not in client.calls
        assert any("task theirs" in n and "left the daemon" in n for n in a.closing_notes)


def test_cancelling_at_close_is_bounded_in_time(window):
    import time

    a, client = _connected(window, started=False)
    client.tasks = [_task("slow", client.ME)]
    client.cancel_delay = 60.0  # the daemon does not answer
    a.own_tasks.add("slow")
    t0 = time.monotonic()
    a.shutdown()
    assert time.monotonic() - t0 < 10.0
    assert "close" in client.calls
    assert any("not cancelled" in n for n in a.closing_notes)


@pytest.mark.parametrize("work", ["their_task", "their_job", "their_queued_job",
                                  "old_daemon_task", "old_daemon_job"])
def test_own_daemon_is_left_running_while_another_clients_work_is_on_it(window, work):
    a, client = _connected(window, started=True)
    if work == "their_task":
        client.tasks = [_task("t1", "other-session")]
    elif work == "their_job":
        client.jobs = [{"job_id": "j1", "state": "running", "client": "other-session"}]
    elif work == "their_queued_job":
        client.jobs = [{"job_id": "j1", "state": "queued", "client": "other-session"}]
    elif work == "old_daemon_task":  # 1.4: a count of tasks, nobody's
        client.tasks = [_task("t1", None)]
    elif work == "old_daemon_job":  # 1.4: no 'client' in the summary
        client.jobs = [{"job_id": "j1", "state": "queued"}]
    if work == "old_daemon_task":
        tasks = client.tasks
        client.tasks = None  # the status lists no tasks
        client.heartbeat = lambda *, timeout=2.0: {"state": "idle", "queued": 0,
                                                   "tasks_running": len(tasks)}
    a.shutdown()
    assert "shutdown" not in client.calls, client.calls
    assert any("left the daemon this window started running" in n and "another client"
               in n for n in a.closing_notes), a.closing_notes


def test_own_daemon_is_stopped_once_only_finished_work_and_our_cancelled_tasks_are_left(
        window):
    a, client = _connected(window, started=True)
    client.tasks = [_task("mine", client.ME), _task("old", "other-session", "done")]
    client.jobs = [{"job_id": "j0", "state": "done", "client": "other-session"}]
    a.own_tasks.add("mine")
    a.shutdown()
    assert "task_cancel mine" in client.calls and "shutdown" in client.calls


def test_own_daemon_with_this_windows_own_job_goes_on(window):
    a, client = _connected(window, started=True)
    client.jobs = [{"job_id": "j1", "state": "running", "client": client.ME}]
    a.shutdown()
    assert "shutdown" not in client.calls
    assert any("this window's job j1 (running) go on" in n for n in a.closing_notes)


def test_closing_against_a_real_daemon_cancels_only_this_windows_task(
        display, tmp_path, image_dir, server, monkeypatch):
    """A real daemon on loopback (which the window did not start: as a remote one) and a
    second client: each starts a calibration task (whose body, in the daemon, waits until
    it is cancelled); closing the window cancels the window's task through the protocol,
    and the other client's task still runs."""
    from _gui_helpers import wait_until

    from pairs_cl.daemon import Client, calvi_tasks
    from pairs_cl.gui_tk import app as app_mod
    from pairs_cl.gui_tk.calvi_session import calibrate_on_daemon
    from pairs_cl.gui_tk.connect import Connection
    from pairs_cl.gui_tk.settings import Settings

    def waits_for_cancel(req, task, progress, **_kw):
        while True:
            task.check()  # raises once cancelled
            threading.Event().wait(0.02)

    monkeypatch.setattr(calvi_tasks, "run", waits_for_cancel)
    own = Client(server.connection_file, timeout=5.0)
    monkeypatch.setattr(app_mod, "connect", lambda *_a, **_k: Connection(
        own, server.connection_file, False, "test daemon"))
    root = tk.Tk()
    a = app_mod.App(root, daemon=None, mtf=False,
                    settings=Settings(tmp_path / "config" / "gui.json"))
    request = {"images": [{"path": str(sorted(image_dir.glob("*.tif"))[0]), "z": 0.0}],
               "options": {"pitch": 10.0}, "fit": False}
    with Client(server.connection_file, timeout=5.0) as other:
        theirs = other.calibrate(request["images"], options=request["options"], fit=False)
        try:
            a._on_shown()
            wait_until(lambda: (a._tick(), a.conn)[1] is not None, timeout=20)
            t = threading.Thread(target=lambda: _swallow(
                lambda: calibrate_on_daemon(a.conn.client, request, own=a.own_tasks)),
                daemon=True)
            t.start()
            wait_until(lambda: a.own_tasks.ids(), timeout=20)
            (mine,) = a.own_tasks.ids()
        except BaseException:
            a.shutdown()
            raise
        a.shutdown()
        state = {tk_["task_id"]: tk_["state"] for tk_ in
                 other.request("status", {}, channel="control").content["tasks"]}
        assert state == {mine: "cancelled", theirs: "running"}
        other.task_cancel(theirs)


def _swallow(fn):
    try:
        fn()
    except Exception:
        pass


def test_a_started_daemon_running_another_clients_job_is_left_running(
        display, tmp_path, image_dir, slow_server, monkeypatch):
    """A real daemon, as if the window had started it: another client's job runs on it,
    so closing the window leaves it running (and says so); with only finished work left
    a second window's close stops it."""
    from pairs_cl.daemon import Client
    from pairs_cl.gui_tk import app as app_mod
    from pairs_cl.gui_tk.connect import Connection
    from pairs_cl.gui_tk.settings import Settings

    def window():
        own = Client(slow_server.connection_file, timeout=5.0)
        monkeypatch.setattr(app_mod, "connect", lambda *_a, **_k: Connection(
            own, slow_server.connection_file, True, "test daemon"))
        a = app_mod.App(tk.Tk(), daemon=None, mtf=False,
                        settings=Settings(tmp_path / "config" / "gui.json"))
        a._on_shown()
        from _gui_helpers import wait_until

        wait_until(lambda: (a._tick(), a.conn)[1] is not None, timeout=20)
        return a

    pairs = [(image_dir / "run_000_a.tif", image_dir / "run_000_b.tif")] * 4
    with Client(slow_server.connection_file, timeout=5.0) as other:
        job = other.submit(pairs)
        a = window()
        a.shutdown()
        assert other.heartbeat()["state"] in ("busy", "idle")  # still answers
        assert any(f"job {job}" in n and "another client" in n for n in a.closing_notes)
        other.cancel(job)
        from _gui_helpers import wait_until

        wait_until(lambda: other.status(job)["job"]["state"] == "cancelled", timeout=20)
        b = window()
        b.shutdown()
        assert not b.closing_notes
    wait_until(slow_server.stopping.is_set, timeout=20)  # the shutdown_request came


@pytest.mark.parametrize("busy", [True, False])
def test_a_daemon_that_answers_but_not_its_status_is_never_terminated_while_busy(
        window, monkeypatch, busy):
    """The heartbeat answers, the status does not: a busy daemon (another client's job,
    nobody can tell) is left running, never SIGTERMed; an idle one is shut down as usual
    (the control: no work, so it goes)."""
    from pairs_cl.daemon.errors import DaemonTimeoutError
    from pairs_cl.gui_tk import app as app_mod

    a, client = _connected(window, started=True)
    if busy:
        client.jobs = [{"job_id": "j1", "state": "running", "client": "other-session"}]

    def no_status(*_a, **_k):
        raise DaemonTimeoutError("no reply to status_request")

    client.request = no_status
    killed = []
    monkeypatch.setattr(app_mod, "terminate_local_daemon", lambda f: killed.append(f))
    a.shutdown()
    assert not killed
    if busy:
        assert "shutdown" not in client.calls
        assert any("did not say whose work" in n for n in a.closing_notes), a.closing_notes
    else:
        assert "shutdown" in client.calls


def test_the_mtf_says_at_once_when_no_daemon_will_come(display, tmp_path, monkeypatch):
    """The connection failed: the MTF request ends with 'no daemon' within seconds, not
    after its 120 s wait ("computing..." meanwhile)."""
    import threading
    import time

    from pairs_cl.daemon.errors import DaemonError
    from pairs_cl.gui_tk import app as app_mod
    from pairs_cl.gui_tk.settings import Settings

    def no_daemon(daemon, *, start=True, allow_dirs=()):
        raise DaemonError("no daemon answers at tcp://127.0.0.1:9")

    monkeypatch.setattr(app_mod, "connect", no_daemon)
    root = tk.Tk()
    a = app_mod.App(root, daemon=None, mtf=False,
                    settings=Settings(tmp_path / "config" / "gui.json"))
    try:
        a._on_shown()
        a._connector.join(30)
        got = threading.Event()
        out = []
        a._ready = True
        t0 = time.monotonic()
        a.compute_mtf({}, done=lambda res, err: (out.append(err), got.set()))
        assert got.wait(20), "the MTF request never ended"
        assert time.monotonic() - t0 < 10 and "no daemon" in out[0], out
    finally:
        a.shutdown()
