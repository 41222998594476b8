"""The in-process daemon on 127.0.0.1 (random ports) with the fake engine, driven by the
client and by raw sockets.  Every wait has a deadline."""

from __future__ import annotations

import json
import stat
import threading
import time

import msgpack
import numpy as np
import pytest
from _daemon_helpers import KEY, frames_of, start_server, wait_until

from pairs_cl.daemon import Client, Limits, RemoteError, Server
from pairs_cl.daemon.errors import DaemonError, DaemonTimeoutError
from pairs_cl.daemon.protocol import DELIMITER, Session
from pairs_cl.daemon.testing import fake_engine_factory
from pairs_cl.errors import ConfigError
from pairs_cl.presets import preset


def test_connection_file_is_owner_only_and_removed_at_stop(tmp_path, data_dir):
    srv = start_server(tmp_path)
    try:
        path = srv.connection_file
        assert stat.S_IMODE(path.stat().st_mode) == 0o600
        info = json.loads(path.read_text())
        assert info["ip"] == "127.0.0.1" and info["key"] == KEY
        assert {info[f"{c}_port"] for c in ("shell", "control", "iopub", "preview")} == set(
            srv.ports.values())
    finally:
        srv.stop()
    assert not path.exists()


def test_generated_key_and_loopback_default(tmp_path):
    srv = Server(tmp_path / "s", engine_factory=fake_engine_factory())
    assert srv.ip == "127.0.0.1" and len(srv.key) == 64


def test_other_interfaces_need_authentication(tmp_path):
    with pytest.raises(ConfigError, match="needs authentication"):
        Server(tmp_path / "s", ip="0.0.0.0", key="")
    Server(tmp_path / "s", ip="0.0.0.0", key=KEY)  # allowed: explicit address and a key


def test_one_daemon_per_state_dir(tmp_path, server):
    with pytest.raises(DaemonError, match="another daemon uses the state directory"):
        Server(tmp_path / "state", engine_factory=fake_engine_factory()).start()


def test_a_job_of_arrays(client, pair):
    job = client.submit(frames=frames_of(2, pair), config="preview")
    summary = client.wait(job, timeout=10)
    assert summary["state"] == "done" and summary["pairs_done"] == 2
    results = list(client.results(job))
    assert len(results) == 2
    expected = float(pair[1].mean(dtype=float) - pair[0].mean(dtype=float))
    np.testing.assert_allclose(results[0].u.values, expected, rtol=1e-6)
    assert json.loads(results[0].attrs["config"]) == preset("preview").to_dict()


def test_a_job_of_paths_into_an_output_dir(client, data_dir):
    out = data_dir / "results"
    job = client.submit([(data_dir / "a0.tif", data_dir / "b0.tif"),
                         (data_dir / "a1.tif", data_dir / "b1.tif")], output_dir=out)
    assert client.wait(job, timeout=10)["pairs_done"] == 2
    assert sorted(p.name for p in out.iterdir()) == ["pair_00000.nc", "pair_00001.nc"]


def test_error_replies_raise_remote_errors(client):
    with pytest.raises(RemoteError) as info:
        client.submit([("/etc/passwd", "/etc/passwd")])
    assert info.value.ename == "PathError" and "outside" in info.value.evalue
    with pytest.raises(RemoteError, match="UnknownMessageType"):
        client.request("frobnicate")
    assert client.info()["backend"] == "fake"  # still serving


def test_events_of_a_job(client, pair):
    got = []
    sub = client.subscribe(got.append, topics=("job_",))
    try:
        job = client.submit(frames=frames_of(1, pair), config="fast")  # 2 passes
        client.wait(job, timeout=10)
        wait_until(lambda: got and got[-1].msg_type == "job_done", timeout=5)
    finally:
        sub.close()
    types = [m.msg_type for m in got if m.content.get("job_id") == job]
    assert types == ["job_queued", "job_started", "job_progress", "job_progress",
                     "job_pair_done", "job_done"]
    assert all(m.parent_header["msg_type"] == "submit_request" for m in got)


def test_log_lines_are_events(client):
    got = []
    sub = client.subscribe(got.append, topics=("log",))
    try:
        client.request("shutdown", channel="control")
        wait_until(lambda: any("shutdown requested" in m.content["message"] for m in got))
    finally:
        sub.close()


def test_control_answers_while_a_job_runs(tmp_path, data_dir, pair):
    gate = threading.Event()  # the fake engine waits on it: the job can't end meanwhile
    srv = start_server(tmp_path, gate=gate)
    try:
        with Client(srv.connection_file, timeout=5) as c:
            job = c.submit(frames=frames_of(2, pair))
            wait_until(lambda: c.heartbeat()["state"] == "busy", timeout=5)
            hb = c.heartbeat(timeout=2.0)
            assert hb["running_job"] == job
            assert c.status(job)["job"]["state"] == "running"  # shell too: jobs run elsewhere
            assert c.info()["backend"] == "fake"
            gate.set()
            assert c.wait(job, timeout=10)["state"] == "done"
    finally:
        gate.set()
        srv.stop()


def test_cancel_during_a_job_keeps_written_results(slow_server, pair):
    with Client(slow_server.connection_file, timeout=5) as c:
        job = c.submit(frames=frames_of(4, pair))  # 2 passes x 0.2 s per pair
        wait_until(lambda: c.status(job)["job"]["pairs_done"] >= 1, timeout=10)
        c.cancel(job)
        summary = c.wait(job, timeout=5)
        assert summary["state"] == "cancelled" and 1 <= summary["pairs_done"] < 4
        results = list(c.results(job))
        assert len(results) == summary["pairs_done"]


def test_shutdown_during_a_job_then_resume(tmp_path, data_dir, pair):
    srv = start_server(tmp_path, delay=0.2)
    try:
        with Client(srv.connection_file, timeout=5) as c:
            job = c.submit(frames=frames_of(4, pair))
            wait_until(lambda: c.status(job)["job"]["pairs_done"] >= 1, timeout=10)
            c.shutdown()
        assert srv.wait(10)
        assert not srv.connection_file.exists()
    finally:
        srv.stop()
    written = sorted((tmp_path / "state" / "jobs" / job / "results").glob("*.nc"))
    assert srv.state.jobs.get(job).state == "interrupted"
    before = {p.name: p.read_bytes() for p in written}
    assert before
    srv2 = start_server(tmp_path)
    try:
        with Client(srv2.connection_file, timeout=5) as c:
            summary = c.wait(job, timeout=10)
            assert summary["state"] == "done" and summary["pairs_done"] == 4
            for name, data in before.items():  # nothing written before was lost or redone
                assert (tmp_path / "state" / "jobs" / job / "results" / name).read_bytes() == data
    finally:
        srv2.stop()


def test_two_clients_at_once(server, pair):
    errors, jobs = [], []

    def work(seed):
        try:
            with Client(server.connection_file, timeout=5) as c:
                a, b = pair
                j = c.submit(frames=[(a, b)] * 3, name=f"client{seed}")
                jobs.append((j, c.wait(j, timeout=20)))
        except Exception as exc:  # reported below
            errors.append(exc)

    threads = [threading.Thread(target=work, args=(i,)) for i in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(30)
    assert not errors and len(jobs) == 2
    assert all(s["state"] == "done" and s["pairs_done"] == 3 for _, s in jobs)


def test_a_client_that_disappears_mid_job(slow_server, pair):
    c = Client(slow_server.connection_file, timeout=5)
    job = c.submit(frames=frames_of(2, pair))
    c.close()  # gone before the job ends
    with Client(slow_server.connection_file, timeout=5) as other:
        assert other.wait(job, timeout=10)["state"] == "done"


def test_request_timeout_when_nobody_answers(tmp_path):
    info = {"ip": "127.0.0.1", "key": KEY, "shell_port": 1, "control_port": 1,
            "iopub_port": 1, "preview_port": 1}
    with Client(info, timeout=0.2) as c:
        t0 = time.monotonic()
        with pytest.raises(DaemonTimeoutError, match="is it running"):
            c.info()
        assert time.monotonic() - t0 < 2


# -- authentication ------------------------------------------------------------------------
def test_unsigned_and_wrongly_signed_messages_are_dropped_and_logged(server, raw, caplog):
    r = raw(server.url("shell"))
    _, unsigned = Session("").serialize("info_request", {})
    _, wrong = Session("wrong key").serialize("info_request", {})
    for frames in (unsigned, wrong, [b"no delimiter"]):
        r.send([bytes(f) for f in frames])
        assert r.recv(timeout=0.3) is None
    _, replayed = Session(KEY).serialize("info_request", {})
    r.send([bytes(f) for f in replayed])
    assert r.recv(timeout=2) is not None
    r.send([bytes(f) for f in replayed])
    assert r.recv(timeout=0.3) is None
    with Client(server.connection_file, timeout=5) as c:
        assert c.heartbeat()["auth_failures"] == 4
    assert "unsigned message" in caplog.text and "wrong signature" in caplog.text
    assert "replayed" in caplog.text


def test_a_client_with_the_wrong_key_gets_no_answer(server):
    info = {**json.loads(server.connection_file.read_text()), "key": "0" * 64}
    with Client(info, timeout=0.3) as c, pytest.raises(DaemonTimeoutError):
        c.info()


def test_signing_off_on_loopback(tmp_path, data_dir, pair):
    srv = start_server(tmp_path, key="")
    try:
        with Client(srv.connection_file, timeout=5) as c:
            assert c.info()["auth"] is False
            assert c.wait(c.submit(frames=frames_of(1, pair)), timeout=10)["state"] == "done"
    finally:
        srv.stop()


# -- robustness over the wire ----------------------------------------------------------------
@pytest.fixture
def open_server(tmp_path, data_dir):
    """Signing off, small limits: malformed messages reach the parser."""
    srv = start_server(tmp_path, key="", limits=Limits(max_message_bytes=256 * 1024,
                                                       max_array_bytes=128 * 1024))
    yield srv
    srv.stop()


def _reply(r, frames, timeout=2.0):
    r.send(frames)
    reply = r.recv(timeout)
    assert reply is not None, "no reply"
    i = reply.index(DELIMITER)
    return msgpack.unpackb(reply[i + 3]), msgpack.unpackb(reply[i + 4])


def _valid(msg_type="info_request", content=None, buffers=()):
    _, frames = Session("").serialize(msg_type, content or {}, buffers=buffers)
    return [bytes(f) for f in frames]


def _with(frames, index, value):
    out = list(frames)
    out[index] = value
    return out


@pytest.mark.parametrize("make, ename", [
    (lambda: _with(_valid(), 4, b"\xc1\xc1"), "MessageError"),  # malformed msgpack
    (lambda: _with(_valid(), 4, msgpack.packb("text")), "MessageError"),  # content not a map
    (lambda: _valid()[:3], "MessageError"),  # truncated
    (lambda: [b"no delimiter at all"], "MessageError"),
    (lambda: _with(_valid(), 2, msgpack.packb({"msg_type": 3})), "MessageError"),
    (lambda: _valid("frobnicate_request"), "UnknownMessageType"),
    (lambda: _valid("submit_request", {"pairs": 3}), "ContentError"),  # wrong type
    (lambda: _valid("result_request", {"pair": 0}), "ContentError"),  # missing field
    (lambda: _valid("submit_request", {"frames": [
        {"a": {"buffer": 0, "dtype": "uint16", "shape": [64, 64]},
         "b": {"buffer": 1, "dtype": "uint16", "shape": [64, 64]}}]},
        [b"\0" * 8192, b"\0" * 8000]), "ArrayError"),  # bytes don't match the shape
    (lambda: _valid("submit_request", {"frames": [
        {"a": {"buffer": 0, "dtype": "uint8", "shape": [64, 64]},
         "b": {"buffer": 1, "dtype": "uint8", "shape": [32, 64]}}]},
        [b"\0" * 4096, b"\0" * 2048]), "InputError"),  # frames of different shapes
    (lambda: _valid("submit_request", {"frames": [
        {"a": {"buffer": 0, "dtype": "float64", "shape": [256, 256]},
         "b": {"buffer": 0, "dtype": "float64", "shape": [256, 256]}}]},
        [b"\0" * 8]), "LimitError"),  # array over max_array_bytes
    (lambda: _valid("info_request", {}, [b"\0" * 100_000] * 3), "LimitError"),  # oversized
    (lambda: _valid("submit_request", {"pairs": [["/nope/a.tif", "/nope/b.tif"]]}),
     "PathError"),
])
def test_bad_messages_get_error_replies(open_server, raw, make, ename):
    r = raw(open_server.url("shell"))
    parent, content = _reply(r, make())
    assert content["status"] == "error" and content["ename"] == ename, content
    assert content["evalue"]
    parent, content = _reply(r, _valid())  # and the daemon goes on
    assert content["status"] == "ok"


def test_a_frame_over_the_hard_cap_drops_the_connection_only(open_server, raw):
    r = raw(open_server.url("shell"))
    r.send(_valid("info_request", {}, [b"\0" * (open_server.limits.hard_frame_bytes + 1)]))
    assert r.recv(timeout=0.5) is None
    with Client(open_server.connection_file, timeout=5) as c:
        assert c.info()["limits"]["max_message_bytes"] == 256 * 1024


def test_control_channel_refuses_shell_commands(open_server, raw):
    r = raw(open_server.url("control"))
    _, content = _reply(r, _valid("submit_request", {"pairs": []}))
    assert content["ename"] == "UnknownMessageType"


def test_version_mismatch(open_server, raw):
    s = Session("")
    header = {**s.header("info_request"), "version": "7.0"}
    _, frames = s.serialize("info_request", {}, header=header)
    parent, content = _reply(raw(open_server.url("shell")), [bytes(f) for f in frames])
    assert content["ename"] == "VersionError" and parent["msg_id"] == header["msg_id"]


def _deep_bytes(depth, leaf=b"\xc0"):
    """msgpack of a value nested ``depth`` arrays deep, without recursion."""
    return b"\x91" * depth + leaf


def _raw_content(rng):
    """msgpack content bytes the document forbids or that stress the decoder."""
    k = rng.integers(7)
    if k == 0:  # nested deeper than MAX_DEPTH, up to beyond msgpack's own stack
        return b"\x81\xa6config\x81\xa6passes" + _deep_bytes(int(rng.integers(30, 3000)))
    if k == 1:  # bin keys
        return b"\x81\xc4\x05pairs" + b"\x91\x92\xa2/a\xa2/b"
    if k == 2:  # extension types, zero-length and timestamps
        ext = [b"\xc7\x00\x01", b"\xd4\x01\x00", b"\xd6\xff\0\0\0\0",
               b"\xc8\x00\x00\x05"][rng.integers(4)]
        return b"\x81\xa1a" + ext
    if k == 3:  # containers that claim more items than there are bytes
        return b"\x81\xa5pairs\xdd\xff\xff\xff\xff\x80"
    if k == 4:  # integer, nil, float and array map keys
        return bytes([0x81]) + [b"\x01", b"\xc0", b"\xca\0\0\0\0", b"\x90"][
            rng.integers(4)] + b"\x80"
    if k == 5:  # many empty maps
        n = int(rng.integers(1, 5000))
        return b"\x81\xa6frames\xdd" + n.to_bytes(4, "big") + b"\x80" * n
    # deep enough for repr() to overflow where a message quotes the value
    return b"\x81\xa4pairs\x91" + _deep_bytes(int(rng.integers(980, 1020)), b"\xa2/x")


def _mutations(rng, base_messages):
    """Random and mutated messages (seeded)."""
    kinds = ["info_request", "status_request", "result_request", "submit_request",
             "configure_request", "cancel_request", "resume_request", "forget_request",
             "heartbeat_request", "x", ""]
    while True:
        k = rng.integers(9)
        frames = [bytes(f) for f in base_messages[rng.integers(len(base_messages))]]
        if k == 0:  # flip bytes in one frame
            i = rng.integers(1, len(frames))
            b = bytearray(frames[i] or b"\0")
            for _ in range(rng.integers(1, 4)):
                b[rng.integers(len(b))] = rng.integers(256)
            frames[i] = bytes(b)
        elif k == 1:  # truncate a frame or the message
            if rng.random() < 0.5:
                frames = frames[: rng.integers(1, len(frames) + 1)]
            else:
                i = rng.integers(len(frames))
                frames[i] = frames[i][: rng.integers(len(frames[i]) + 1)]
        elif k == 2:  # random bytes
            frames = [rng.bytes(int(rng.integers(0, 64))) for _ in range(rng.integers(1, 8))]
        elif k == 3:  # random content of a known type
            content = {str(rng.integers(5)): _random_obj(rng, 3),
                       "job_id": _random_obj(rng, 1), "pairs": _random_obj(rng, 2),
                       "frames": _random_obj(rng, 2), "config": _random_obj(rng, 2),
                       "output_dir": _random_obj(rng, 1)}
            frames = _valid(kinds[rng.integers(len(kinds))],
                            {k2: v for k2, v in content.items() if rng.random() < 0.5})
        elif k == 4:  # header fields of random types
            h = Session("").header(kinds[rng.integers(len(kinds))])
            h[list(h)[rng.integers(len(h))]] = _random_obj(rng, 1)
            frames = _with(frames, 2, msgpack.packb(h))
        elif k == 5:  # duplicated or extra frames
            frames = frames + [frames[rng.integers(len(frames))]] * int(rng.integers(1, 3))
        elif k == 6:  # content, header or parent the document forbids (issue 16)
            kind = "submit_request" if rng.random() < 0.5 else kinds[rng.integers(len(kinds))]
            frames = _with(_valid(kind), int(rng.choice([2, 3, 4, 4, 4])), _raw_content(rng))
        elif k == 7:  # identity-like frames before the delimiter
            frames = [rng.bytes(int(rng.integers(0, 600)))
                      for _ in range(rng.integers(1, 7))] + frames
        else:  # array descriptors that lie
            n = int(rng.integers(0, 3))
            desc = {"buffer": int(rng.integers(-1, 3)), "dtype": ["uint8", "float64", "x"][
                rng.integers(3)], "shape": [int(rng.integers(-2, 70)) for _ in range(n)]}
            frames = _valid("submit_request", {"frames": [{"a": desc, "b": desc}]},
                            [rng.bytes(int(rng.integers(0, 5000)))])
        yield frames


def _random_obj(rng, depth):
    k = rng.integers(8 if depth > 0 else 5)
    if k == 0:
        return int(rng.integers(-2**40, 2**40))
    if k == 1:
        return rng.bytes(int(rng.integers(0, 8))).decode("latin-1")
    if k == 2:
        return float(rng.normal())
    if k == 3:
        return None
    if k == 4:
        return bool(rng.integers(2))
    if k == 5:
        return rng.bytes(int(rng.integers(0, 8)))
    if k == 6:
        return [_random_obj(rng, depth - 1) for _ in range(rng.integers(0, 4))]
    return {str(i): _random_obj(rng, depth - 1) for i in range(rng.integers(0, 4))}


def test_fuzz_then_a_normal_job_succeeds(open_server, raw, pair):
    """A few thousand random or mutated messages, each answered; bounded in count and
    time; the daemon then still runs a job."""
    rng = np.random.default_rng(20261213)
    buffers = []
    from pairs_cl.daemon.protocol import pack_array

    frames_content = {"frames": [{"a": pack_array(pair[0][:64, :64], buffers),
                                  "b": pack_array(pair[1][:64, :64], buffers)}]}
    bases = [_valid(), _valid("status_request", {"job_id": "x"}),
             _valid("submit_request", frames_content, [bytes(b) for b in buffers]),
             _valid("configure_request", {"config": "fast"}),
             _valid("result_request", {"job_id": "x", "pair": 0})]
    r = raw(open_server.url("shell"))
    gen = _mutations(rng, bases)
    sent = answered = 0
    internal = []
    deadline = time.monotonic() + 30
    while sent < 3000 and time.monotonic() < deadline:
        batch = 50
        for _ in range(batch):
            r.send(next(gen))
        sent += batch
        for _ in range(batch):
            reply = r.recv(timeout=2.0)
            if reply is None:
                break
            answered += 1
            content = msgpack.unpackb(reply[reply.index(DELIMITER) + 4])
            if content.get("ename") == "InternalError":
                internal.append(content["evalue"])
    assert sent >= 1000, "the fuzz loop was too slow"
    assert answered == sent  # without a key every message gets a reply
    assert not internal, internal[:5]  # bad input is never a bug of the daemon
    with Client(open_server.connection_file, timeout=5) as c:
        # mutated submits that were still valid queued jobs: clear them out of the way
        for j in c.status()["jobs"]:
            if j["state"] in ("queued", "running"):
                c.cancel(j["job_id"])
        c.configure("fast")
        job = c.submit(frames=frames_of(1, pair))
        assert c.wait(job, timeout=20)["state"] == "done"
        assert len(list(c.results(job))) == 1


def test_fuzz_with_authentication_everything_is_dropped(server, raw, pair):
    rng = np.random.default_rng(7)
    r = raw(server.url("shell"))
    gen = _mutations(rng, [_valid(), _valid("status_request", {})])
    for _ in range(500):
        r.send(next(gen))
    assert r.recv(timeout=0.5) is None
    with Client(server.connection_file, timeout=5) as c:
        assert c.heartbeat()["auth_failures"] == 500
        assert c.wait(c.submit(frames=frames_of(1, pair)), timeout=10)["state"] == "done"


# -- live preview over the wire ----------------------------------------------------------------
def test_preview_push_and_results(tmp_path, data_dir, pair):
    srv = start_server(tmp_path, delay=0.02)
    results = []
    try:
        with Client(srv.connection_file, timeout=5) as c:
            with c.preview(results.append, config="preview") as pv:
                for i in range(30):
                    pv.push(*pair)
                    time.sleep(0.004)
                    if i == 15:  # the control channel answers during the preview
                        c.heartbeat(timeout=2.0)

                def settled():
                    st = c.status()["preview"]
                    return (st["received"] + pv.dropped_local == 30 and st["processed"]
                            + st["dropped"] == st["received"] and len(results) == st["processed"]
                            and st)

                stats = wait_until(settled, timeout=10)
    finally:
        srv.stop()
    ok = [r for r in results if r.error is None]
    assert ok and all(r.latency_s > 0 for r in ok)
    assert stats["received"] + pv.dropped_local == 30
    assert stats["processed"] + stats["dropped"] == stats["received"]
    assert stats["dropped"] > 0  # pushed at 4 ms, processed at 40 ms
    assert results[-1].dropped == stats["dropped"]
    assert results[-1].dataset.u.dims == ("y", "x")


def test_preview_errors_are_events(client, pair):
    results = []
    with client.preview(results.append) as pv:
        pv.push(pair[0], pair[1][:64])
        wait_until(lambda: results, timeout=5)
    assert results[0].error.startswith("InputError") and results[0].dataset is None
    assert client.status()["preview"]["errors"] == 1


def test_a_late_reply_is_not_taken_for_the_next_one(server, client, monkeypatch):
    from pairs_cl.daemon import handlers

    def slow_info(state, m):
        time.sleep(0.5)
        return {"slow": True}

    monkeypatch.setitem(handlers.SHELL, "info_request", slow_info)
    with pytest.raises(DaemonTimeoutError):
        client.info(timeout=0.1)
    assert client.heartbeat(timeout=2)["state"] == "idle"  # control is not held up
    assert "jobs" in client.status(timeout=2)  # the late info_reply is skipped


def test_unsigned_preview_pushes_are_dropped(server, zctx, pair):
    import zmq

    from pairs_cl.daemon.protocol import pack_array

    sock = zctx.socket(zmq.PUSH)
    sock.linger = 0
    sock.connect(server.url("preview"))
    try:
        buffers = []
        content = {"a": pack_array(pair[0], buffers), "b": pack_array(pair[1], buffers)}
        _, frames = Session("").serialize("preview_push", content, buffers=buffers)
        sock.send_multipart(frames)
        sock.send_multipart([b"junk"])
        wait_until(lambda: server.state.auth_failures == 2, timeout=5)
    finally:
        sock.close()
    assert server.state.preview.stats()["received"] == 0


def test_an_unwritable_connection_file_stops_the_server_cleanly(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("")
    srv = Server(tmp_path / "s", connection_file=blocker / "c.json", key=KEY,
                 engine_factory=fake_engine_factory())
    with pytest.raises(OSError):
        srv.start()
    assert srv.wait(10)
    Server(tmp_path / "s", engine_factory=fake_engine_factory()).start().stop()  # lock freed
