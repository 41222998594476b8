"""Hardening of the daemon (issue 16): nothing partial after a crash, paths checked where they
are used, memory bounded before anything is copied or decoded, no InternalError for bad
input, counters that say what happened, preview cancel, replay protection across restarts."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
import threading
import time
import tracemalloc
from datetime import UTC, datetime, timedelta
from pathlib import Path

import msgpack
import numpy as np
import pytest
import zmq
from _daemon_helpers import KEY, start_server, wait_until
from hypothesis import given, settings
from hypothesis import strategies as st

from pairs_cl.daemon import Client
from pairs_cl.daemon.engines import EngineCache
from pairs_cl.daemon.errors import LimitError, MessageError, SignatureError
from pairs_cl.daemon.handlers import SHELL, DaemonState, dispatch
from pairs_cl.daemon.jobs import JobQueue, run_job
from pairs_cl.daemon.protocol import DELIMITER, Limits, Message, Session, pack_array
from pairs_cl.daemon.testing import FakeEngine, fake_engine_factory
from pairs_cl.errors import DeviceMemoryError, KernelBuildError, NoDeviceError
from pairs_cl.presets import preset


class Events(list):
    def __call__(self, msg_type, content, parent=None, buffers=()):
        self.append((msg_type, content))

    def of(self, msg_type):
        return [c for t, c in self if t == msg_type]


def run_next(jobs, events, factory=None, stopping=None):
    job = jobs.take(0.1)
    assert job is not None
    run_job(job, jobs, EngineCache(factory or fake_engine_factory()), events,
            stopping or threading.Event())
    return job


def plain(msg_type, content=None, buffers=()):
    return Message(Session("").header(msg_type), {}, dict(content or {}), list(buffers))


# -- 1. nothing partial left after a crash -----------------------------------------------------
LEFTOVERS = (".pair_00001.nc.0123abcd.part", ".pair_00001.nc.0123abcd.tmp",
             ".pair_00001.nc.89abcdef.tmp.part")


def test_restart_removes_the_leftovers_of_interrupted_writes(tmp_path, pair):
    user_out = tmp_path / "data" / "out"
    user_out.mkdir(parents=True)
    jobs = JobQueue(tmp_path / "state")
    done = jobs.add(config=preset("fast"), frames=[pair])
    run_next(jobs, Events())
    unfinished = jobs.add(config=preset("fast"), frames=[pair, pair], output_dir=str(user_out))
    for job in (done, unfinished):
        for name in LEFTOVERS:
            (Path(job.output_dir) / name).write_bytes(b"half a netCDF file")
        (jobs.job_dir(job.job_id) / ".job.json.0badc0de.part").write_text("{")
        (jobs.job_dir(job.job_id) / ".job.json.0badc0de.tmp").write_text("{")
    (user_out / "notes.txt").write_text("the user's")  # not ours: stays
    (user_out / ".notes.txt.0123abcd.part").write_text("another program's")  # not ours: stays
    JobQueue(tmp_path / "state")
    for job in (done, unfinished):
        left = sorted(p.name for p in Path(job.output_dir).iterdir())
        hidden = sorted(p.name for p in jobs.job_dir(job.job_id).iterdir()
                        if p.name.startswith("."))
        assert not hidden, hidden
        if job is done:
            assert left == ["pair_00000.nc"]
        else:
            assert left == [".notes.txt.0123abcd.part", "notes.txt"]


def test_job_state_is_written_through_pairs_cl_fileio(tmp_path, pair, monkeypatch):
    import pairs_cl.fileio as fileio

    seen = []
    real = fileio._fsync_file
    monkeypatch.setattr(fileio, "_fsync_file", lambda p: (seen.append(Path(p).name), real(p)))
    jobs = JobQueue(tmp_path / "state")
    jobs.add(config=preset("fast"), frames=[pair])
    assert any(fileio.is_partial(n) and n.startswith(".job.json.") for n in seen), seen
    assert any(n.startswith(".pairs.json.") for n in seen), seen


def test_connection_file_is_written_through_pairs_cl_fileio(tmp_path, monkeypatch):
    import pairs_cl.fileio as fileio
    from pairs_cl.daemon.connection import write_connection_file

    seen = []
    real = fileio._fsync_file
    monkeypatch.setattr(fileio, "_fsync_file", lambda p: (seen.append(Path(p).name), real(p)))
    path = write_connection_file(tmp_path / "rt" / "c.json", {"ip": "127.0.0.1"})
    assert any(fileio.is_partial(n) for n in seen) and path.stat().st_mode & 0o777 == 0o600


_KILL_SCRIPT = """
import os, sys, time
from pathlib import Path

marker = Path(sys.argv[1])
real_replace = os.replace

def replace(src, dst, *a, **kw):
    # the result of pair 1 is fully written under its temporary name: be killed here
    if Path(dst).name == "pair_00001.nc":
        marker.write_text(os.path.realpath(src))
        time.sleep(60)
    return real_replace(src, dst, *a, **kw)

os.replace = replace
from pairs_cl.daemon.__main__ import main

sys.exit(main(sys.argv[2:]))
"""


@pytest.mark.slow
def test_kill_9_of_the_daemon_mid_write_then_restart_leaves_only_complete_results(
        tmp_path, pair):
    marker, log, conn = tmp_path / "marker", tmp_path / "log", tmp_path / "state.json"
    env = {**os.environ, "PAIRS_CL_DAEMON_KEY": KEY}
    with open(log, "wb") as out:
        proc = subprocess.Popen(
            [sys.executable, "-c", textwrap.dedent(_KILL_SCRIPT), str(marker), "--backend",
             "fake", "--state-dir", str(tmp_path / "state"), "--connection", str(conn)],
            stdout=out, stderr=subprocess.STDOUT, env=env)
    try:
        wait_until(lambda: conn.exists() or proc.poll() is not None, timeout=60)
        assert proc.poll() is None, log.read_text()
        with Client(conn, timeout=10) as c:
            job_id = c.submit(frames=[pair, pair, pair])
        wait_until(lambda: marker.exists() or proc.poll() is not None, timeout=60)
        assert marker.exists(), log.read_text()
        partial = Path(marker.read_text())
        assert partial.exists()  # a real leftover of the interrupted write
    finally:
        proc.kill()  # SIGKILL: no finally, no atexit
        proc.wait(10)
    out_dir = partial.parent
    assert sorted(p.name for p in out_dir.iterdir()) == sorted(["pair_00000.nc", partial.name])
    srv = start_server(tmp_path)  # the same state directory, resume on
    try:
        with Client(srv.connection_file, timeout=10) as c:
            assert c.wait(job_id, timeout=20)["state"] == "done"
            assert len(list(c.results(job_id))) == 3
    finally:
        srv.stop()
    assert sorted(p.name for p in out_dir.iterdir()) == [
        "pair_00000.nc", "pair_00001.nc", "pair_00002.nc"]


# -- 2. paths checked where they are used ---------------------------------------------------
@pytest.fixture
def swap_dirs(tmp_path, pair):
    """An allowed data/run with a pair and an allowed data/out; outside/ holds other images."""
    import tifffile

    run, out = tmp_path / "data" / "run", tmp_path / "data" / "out"
    outside = tmp_path / "outside"
    for d in (run, out, outside / "run", outside / "out"):
        d.mkdir(parents=True, exist_ok=True)
    for d in (run, outside / "run"):
        tifffile.imwrite(d / "a.tif", pair[0])
        tifffile.imwrite(d / "b.tif", pair[1] if d == run else pair[0])
    return run, out, outside


def _swap_for_symlink(path: Path, target: Path) -> None:
    path.rename(path.with_name(path.name + ".old"))
    path.symlink_to(target, target_is_directory=True)


@pytest.mark.parametrize("swapped", ["input", "output", "both"])
def test_a_directory_swapped_for_a_symlink_after_submit_is_not_followed(
        tmp_path, swap_dirs, swapped):
    run, out, outside = swap_dirs
    state = DaemonState(jobs=JobQueue(tmp_path / "state"), state_dir=tmp_path / "state",
                        allowed_dirs=(tmp_path / "data",))
    _, content, _ = dispatch(state, plain("submit_request", {
        "pairs": [[str(run / "a.tif"), str(run / "b.tif")]], "output_dir": str(out)}), SHELL)
    assert content["status"] == "ok", content
    if swapped in ("input", "both"):
        _swap_for_symlink(run, outside / "run")
    if swapped in ("output", "both"):
        _swap_for_symlink(out, outside / "out")
    ev = Events()
    reads = []

    class Spy(FakeEngine):
        def process(self, a, b, **kw):
            reads.append(float(b.mean()) - float(a.mean()))
            return super().process(a, b, **kw)

    job = run_next(state.jobs, ev, factory=lambda c: Spy(c))
    assert list((outside / "out").iterdir()) == []  # nothing written outside
    assert reads == []  # nothing read from outside (outside's pair has a == b)
    failed = ev.of("job_pair_done") + ev.of("job_failed")
    assert failed and all(f.get("ename") == "PathError" for f in failed), failed
    assert job.state in ("done", "failed") and "d" not in job.progress


def test_result_request_does_not_follow_a_swapped_output_dir(tmp_path, swap_dirs, pair):
    run, out, outside = swap_dirs
    state = DaemonState(jobs=JobQueue(tmp_path / "state"), state_dir=tmp_path / "state",
                        allowed_dirs=(tmp_path / "data",))
    buffers = []
    items = [{"a": pack_array(pair[0], buffers), "b": pack_array(pair[1], buffers)}]
    _, content, _ = dispatch(state, plain("submit_request", {"frames": items,
                                                             "output_dir": str(out)}, buffers),
                             SHELL)
    job = run_next(state.jobs, Events())
    assert job.state == "done"
    # outside/out gets a result file of its own, then out is swapped for a link to it
    (outside / "out" / "pair_00000.nc").write_bytes((out / "pair_00000.nc").read_bytes())
    _swap_for_symlink(out, outside / "out")
    _, content, _ = dispatch(state, plain("result_request", {"job_id": job.job_id, "pair": 0}),
                             SHELL)
    assert content["status"] == "error" and content["ename"] in ("PathError", "NotFound")


# -- 3. memory bounded before anything is copied or decoded ----------------------------------
def test_frame_count_and_bytes_are_checked_before_the_signature(monkeypatch):
    lim = Limits(max_message_bytes=10_000, max_buffers=8)
    receiver = Session(KEY, limits=lim)
    _, frames = Session(KEY).serialize("info_request", {})
    calls = []
    real = Session.sign
    monkeypatch.setattr(Session, "sign", lambda self, parts: (calls.append(1), real(
        self, parts))[1])
    for extra in ([b"x"] * 20, [b"x" * 20_000]):
        with pytest.raises(SignatureError, match="limit"):
            receiver.deserialize(list(frames) + extra)
    assert calls == []


def test_identity_frames_are_not_copied_when_large():
    big = b"\0" * (1 << 20)
    _, frames = Session("").serialize("info_request", {})
    with pytest.raises(MessageError, match="identit"):
        Session.split_identities([big, big, *frames])


def test_decoded_object_count_is_bounded_before_decoding():
    # the attack of the issue: a msgpack content made of millions of empty maps
    n = 2_000_000
    content = (b"\x81\xa1a\xdd" + n.to_bytes(4, "big") + b"\x80" * n)
    s = Session(KEY)
    header = msgpack.packb(s.header("info_request"))
    parts = [header, b"\x80", content]
    frames = [DELIMITER, s.sign(parts), *parts]
    lim = Limits(max_pairs=1000)  # max_objects 70 560 (466 560 by default): a quicker walk
    tracemalloc.start()
    try:
        with pytest.raises(LimitError, match="objects"):
            Session(KEY, limits=lim).deserialize(frames)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 8 << 20, peak  # decoded: about 150 MiB


def test_a_job_of_many_paths_is_still_within_the_object_bound(tmp_path):
    pairs = [[f"/data/a{i:06d}.tif", f"/data/b{i:06d}.tif"] for i in range(100_000)]
    s = Session(KEY)
    _, frames = s.serialize("submit_request", {"pairs": pairs, "config": "fast"})
    t0 = time.perf_counter()
    msg = Session(KEY).deserialize(frames)
    assert len(msg.content["pairs"]) == 100_000
    assert time.perf_counter() - t0 < 5.0


# -- 4. bad input is a MessageError or ContentError, never an InternalError -------------------
def _deep(n):
    v = []
    for _ in range(n):
        v = [v]
    return v


@pytest.mark.parametrize("content, match", [
    ({"config": _deep(1000)}, "nested"),
    ({"pairs": _deep(40)}, "nested"),
    ({b"pairs": [["/a", "/b"]]}, "key"),
    ({"a": msgpack.ExtType(1, b"")}, "extension"),
    (b"\x81\xa1a\xd6\xff\0\0\0\0", "extension"),  # a timestamp
    ({1: 2}, "key"),
])
def test_messages_the_document_forbids_are_message_errors(content, match):
    s = Session("")
    header = msgpack.packb(s.header("submit_request"))
    if not isinstance(content, bytes):
        content = msgpack.packb(content, use_bin_type=True)
    frames = [DELIMITER, b"", header, b"\x80", content]
    with pytest.raises(MessageError, match=match):
        s.deserialize(frames)


def test_nesting_up_to_the_documented_depth_is_accepted():
    from pairs_cl.daemon.protocol import MAX_DEPTH

    s = Session("")
    header = msgpack.packb(s.header("info_request"))
    ok = msgpack.packb({"x": _deep(MAX_DEPTH - 2)})  # the content map is one level
    assert s.deserialize([DELIMITER, b"", header, b"\x80", ok]).content["x"]
    too_deep = msgpack.packb({"x": _deep(MAX_DEPTH - 1)})
    with pytest.raises(MessageError, match="nested"):
        s.deserialize([DELIMITER, b"", header, b"\x80", too_deep])


@pytest.mark.parametrize("content", [
    {"pairs": [_deep(3000)]},
    {"pairs": [["/x", _deep(3000)]]},
    {"pairs": [[_deep(3000), "/x"]]},
    {"frames": [_deep(3000)]},
    {"frames": [{"a": _deep(3000), "b": 1}]},
    {"name": _deep(3000), "pairs": []},
    {"job_id": _deep(3000)},
    {"output_dir": _deep(3000), "pairs": [["/a", "/b"]]},
])
def test_deeply_nested_values_built_in_process_give_readable_errors(tmp_path, content):
    state = DaemonState(jobs=JobQueue(tmp_path / "state"), state_dir=tmp_path / "state",
                        allowed_dirs=(tmp_path,))
    for msg_type in ("submit_request", "status_request"):
        _, reply, _ = dispatch(state, plain(msg_type, content), SHELL)
        assert reply["status"] == "error" or msg_type == "status_request" and "jobs" in reply
        if reply["status"] == "error":
            assert reply["ename"] != "InternalError", reply
            assert len(reply["evalue"]) < 1000


# -- 5. counters and replies ----------------------------------------------------------------
def test_relative_output_dir_is_a_path_error(tmp_path, pair):
    state = DaemonState(jobs=JobQueue(tmp_path / "state"), state_dir=tmp_path / "state",
                        allowed_dirs=(tmp_path,))
    buffers = []
    items = [{"a": pack_array(pair[0], buffers), "b": pack_array(pair[1], buffers)}]
    _, reply, _ = dispatch(state, plain("submit_request", {"frames": items,
                                                           "output_dir": "out/here"}, buffers),
                           SHELL)
    assert reply["status"] == "error" and reply["ename"] == "PathError", reply
    _, reply, _ = dispatch(state, plain("submit_request", {"frames": items, "output_dir": 3},
                                        buffers), SHELL)
    assert reply["ename"] == "ContentError", reply


def test_signed_but_malformed_preview_pushes_are_preview_errors(tmp_path, data_dir, pair):
    srv = start_server(tmp_path)
    try:
        s = Session(KEY)
        buffers = []
        good = {"a": pack_array(pair[0], buffers), "b": pack_array(pair[1], buffers)}
        wrong_type = s.serialize("submit_request", good, buffers=buffers)[1]
        h = {**s.header("preview_push"), "session": 7}
        bad_header = s.serialize("preview_push", good, buffers=buffers, header=h)[1]
        parts = [msgpack.packb(s.header("preview_push"))]
        too_few = [DELIMITER, s.sign(parts), *parts]
        events = []
        with Client(srv.connection_file, timeout=5) as c:
            sub = c.subscribe(events.append, topics=("preview_",))
            push = c.socket(zmq.PUSH, "preview")
            try:
                for frames in (wrong_type, bad_header, too_few):
                    push.send_multipart(frames)
                wait_until(lambda: len(events) >= 3, timeout=5)
            finally:
                push.close()
                sub.close()
            st = c.status()
        assert [e.msg_type for e in events] == ["preview_error"] * 3
        assert [e.content["ename"] for e in events] == [
            "UnknownMessageType", "MessageError", "MessageError"]
        assert st["auth_failures"] == 0 and st["preview"]["errors"] == 3
    finally:
        srv.stop()


def test_the_protocol_document_lists_every_cli_option():
    import argparse

    from pairs_cl.daemon import cli

    doc = (Path(__file__).parents[2] / "docs" / "protocol.md").read_text()
    synopsis = doc.split("**Command line**", 1)[1].split("\n\n", 1)[0]
    parser = argparse.ArgumentParser()
    cli.register(parser.add_subparsers())
    missing = []
    for action in parser._subparsers._group_actions:
        for name, sub in action.choices.items():
            subs = [(name, sub)]
            for a in sub._actions:
                if isinstance(a, argparse._SubParsersAction):
                    subs += [(f"{name} {n}", p) for n, p in a.choices.items()]
            for label, p in subs:
                for a in p._actions:
                    for opt in a.option_strings:
                        if opt.startswith("--") and opt != "--help" and opt not in synopsis:
                            missing.append(f"{label} {opt}")
    assert not missing, missing


# -- 6. preview cancel, preview configuration, device errors ----------------------------------
def test_shutdown_does_not_wait_for_a_slow_preview(pair):
    from pairs_cl.daemon.preview import PreviewItem, PreviewSlot, run_preview_worker

    gate = threading.Event()  # never set: the preview would take for ever
    slot = PreviewSlot()
    stopping = threading.Event()
    ev = Events()
    t = threading.Thread(target=run_preview_worker, daemon=True, args=(
        slot, EngineCache(fake_engine_factory(gate=gate)), lambda: preset("preview"), ev,
        stopping))
    t.start()
    slot.put(PreviewItem(*pair))
    wait_until(lambda: slot._item is None, timeout=2)  # taken by the worker
    time.sleep(0.1)
    stopping.set()
    t.join(2.0)
    alive = t.is_alive()
    gate.set()
    assert not alive
    assert ev.of("preview_result") == []


def test_daemon_start_takes_a_preview_configuration(tmp_path):
    from pairs_cl.daemon.__main__ import build_parser, server_options

    args = build_parser().parse_args(["--preview", "accurate"])
    assert server_options(args)["preview_config"] == preset("accurate")
    cfg = tmp_path / "p.json"
    cfg.write_text(preset("fast").to_json())
    args = build_parser().parse_args(["--preview", str(cfg)])
    assert server_options(args)["preview_config"] == preset("fast")
    from pairs_cl.errors import ConfigError

    with pytest.raises(ConfigError):
        server_options(build_parser().parse_args(["--preview", "no-such-preset"]))


def test_daemon_start_passes_the_preview_option_on(tmp_path):
    import argparse

    from pairs_cl.daemon import cli

    parser = argparse.ArgumentParser()
    cli.register(parser.add_subparsers())
    args = parser.parse_args(["daemon", "start", "--preview", "accurate", "--state-dir",
                              str(tmp_path)])
    cmd = cli.daemon_command(args, tmp_path / "c.json", tmp_path)
    assert cmd[cmd.index("--preview") + 1] == "accurate"


@pytest.mark.parametrize("where", ["build", "process"])
def test_device_errors_have_their_own_name(tmp_path, pair, where):
    exc = {"build": KernelBuildError("the kernel failed to build: log ..."),
           "process": NoDeviceError("no OpenCL device")}[where]

    class Broken(FakeEngine):
        def process(self, a, b, **kw):
            raise exc

    def factory(config):
        if where == "build":
            raise exc
        return Broken(config)

    jobs = JobQueue(tmp_path / "state")
    jobs.add(config=preset("fast"), frames=[pair])
    ev = Events()
    run_next(jobs, ev, factory=factory)
    names = [e["ename"] for e in ev.of("job_failed") + ev.of("job_pair_done")]
    assert names == ["DeviceError"], ev


def test_device_errors_in_the_preview_have_their_own_name(pair):
    from pairs_cl.daemon.preview import PreviewItem, PreviewSlot, run_preview_worker

    class Oom(FakeEngine):
        def process(self, a, b, **kw):
            raise DeviceMemoryError("the device ran out of memory")

    slot, stopping, ev = PreviewSlot(), threading.Event(), Events()
    t = threading.Thread(target=run_preview_worker, daemon=True, args=(
        slot, EngineCache(lambda c: Oom(c)), lambda: preset("preview"), ev, stopping))
    t.start()
    slot.put(PreviewItem(*pair))
    wait_until(lambda: ev.of("preview_error"), timeout=5)
    stopping.set()
    t.join(2)
    assert ev.of("preview_error")[0]["ename"] == "DeviceError"


# -- 7. replay protection across restarts ------------------------------------------------------
def _dated(s, msg_type, when):
    header = {**s.header(msg_type), "date": when.strftime("%Y-%m-%dT%H:%M:%S.%fZ")}
    return s.serialize(msg_type, {}, header=header)[1]


@pytest.mark.parametrize("offset_s", [-3600, -200, 200, 3600])
def test_messages_dated_outside_the_window_are_dropped(offset_s):
    s = Session(KEY)
    frames = _dated(s, "info_request", datetime.now(UTC) + timedelta(seconds=offset_s))
    with pytest.raises(SignatureError, match="dated"):
        Session(KEY).deserialize(frames)


def test_messages_dated_inside_the_window_pass():
    s = Session(KEY)
    for offset_s in (-60, -1, 0, 10):
        frames = _dated(s, "info_request",
                        datetime.now(UTC) + timedelta(seconds=offset_s))
        Session(KEY).deserialize(frames)


def test_replay_history_survives_a_new_session(tmp_path):
    journal = tmp_path / "replay.log"
    _, frames = Session(KEY).serialize("info_request", {})
    first = Session(KEY, replay_journal=journal)
    first.deserialize(frames)
    first.close()
    again = Session(KEY, replay_journal=journal)
    try:
        with pytest.raises(SignatureError, match="replayed"):
            again.deserialize(frames)
    finally:
        again.close()
    other = Session(KEY, replay_journal=tmp_path / "elsewhere.log")  # the control
    other.deserialize(frames)
    other.close()


def test_a_message_recorded_before_a_restart_does_not_replay_after_it(tmp_path, data_dir, raw):
    _, frames = Session(KEY).serialize("status_request", {})
    frames = [bytes(f) for f in frames]
    srv = start_server(tmp_path)
    try:
        r = raw(srv.url("shell"))
        r.send(frames)
        assert r.recv(5.0) is not None
    finally:
        srv.stop()
    srv = start_server(tmp_path)
    try:
        r = raw(srv.url("shell"))
        r.send(frames)
        assert r.recv(0.5) is None
        wait_until(lambda: srv.state.auth_failures == 1, timeout=2)
    finally:
        srv.stop()


# -- 3. CurveZMQ on loopback -------------------------------------------------------------------
needs_curve = pytest.mark.skipif(not zmq.has("curve"), reason="libzmq built without CURVE")


@needs_curve
def test_curve_encrypts_and_authenticates_every_channel(tmp_path, data_dir, pair, zctx):
    import json

    srv = start_server(tmp_path, curve=True)
    try:
        info = json.loads(srv.connection_file.read_text())
        assert {"curve_server_key", "curve_client_key", "curve_client_secret"} <= set(info)
        events, results = [], []
        with Client(srv.connection_file, timeout=5) as c:
            assert c.info()["curve"] is True
            sub = c.subscribe(events.append, topics=("job_",))
            try:
                job = c.submit(frames=[pair])
                assert c.wait(job, timeout=10)["state"] == "done"
                wait_until(lambda: any(e.msg_type == "job_done" for e in events), timeout=5)
            finally:
                sub.close()
            with c.preview(results.append) as pv:
                pv.push(*pair)
                wait_until(lambda: results, timeout=5)
            assert results[0].error is None
        # a peer without the client key: no handshake, no reply, nothing counted
        _, frames = Session(KEY).serialize("info_request", {})
        plain_sock = zctx.socket(zmq.DEALER)
        plain_sock.linger = 0
        plain_sock.connect(srv.url("shell"))
        stranger = zctx.socket(zmq.DEALER)
        stranger.linger = 0
        pub, sec = zmq.curve_keypair()
        stranger.curve_serverkey = info["curve_server_key"].encode()
        stranger.curve_publickey, stranger.curve_secretkey = pub, sec
        stranger.connect(srv.url("shell"))
        for sock in (plain_sock, stranger):
            try:  # the handshake fails: the message can't even leave
                sock.send_multipart(frames, flags=zmq.NOBLOCK)
            except zmq.Again:
                pass
            assert not sock.poll(500, zmq.POLLIN)
        assert srv.state.auth_failures == 0
        plain_sock.close()
        stranger.close()
    finally:
        srv.stop()


def test_curve_is_on_by_default_beyond_loopback_only(tmp_path):
    from pairs_cl.daemon import Server

    factory = fake_engine_factory()
    assert Server(tmp_path / "a", ip="10.1.2.3", key=KEY, engine_factory=factory).curve is True
    assert Server(tmp_path / "b", ip="10.1.2.3", key=KEY, engine_factory=factory,
                  curve=False).curve is False
    assert Server(tmp_path / "c", key=KEY, engine_factory=factory).curve is False


def test_daemon_start_passes_curve_on(tmp_path):
    import argparse

    from pairs_cl.daemon import cli

    parser = argparse.ArgumentParser()
    cli.register(parser.add_subparsers())
    for flag in ("--curve", "--no-curve"):
        args = parser.parse_args(["daemon", "start", flag])
        assert flag in cli.daemon_command(args, tmp_path / "c.json", tmp_path)
    args = parser.parse_args(["daemon", "start"])
    cmd = cli.daemon_command(args, tmp_path / "c.json", tmp_path)
    assert "--curve" not in cmd and "--no-curve" not in cmd


def test_curve_refused_without_support(tmp_path, monkeypatch):
    from pairs_cl.daemon import server as server_mod
    from pairs_cl.errors import ConfigError

    monkeypatch.setattr(server_mod, "_has_curve", lambda: False)
    with pytest.raises(ConfigError, match="CURVE"):
        server_mod.Server(tmp_path / "s", curve=True, engine_factory=fake_engine_factory())



def test_fuzz_signed_malformed_preview_pushes_are_all_preview_errors(tmp_path, data_dir):
    """Correctly signed pushes with bad headers, types and contents (seeded, bounded): each
    one is a preview_error, none an authentication failure or an InternalError."""
    rng = np.random.default_rng(16)
    s = Session(KEY)
    forbidden = [b"\x81\xa1a" + b"\x91" * 1000 + b"\xc0", b"\x81\xc4\x01a\x80",
                 b"\x81\xa1a\xc7\x00\x05", b"\x81\x01\x80", b"\x81\xa1a\xdd\xff\xff\xff\xff"]

    def push():
        k = rng.integers(5)
        header = s.header("preview_push")
        content = msgpack.packb({"a": {"buffer": 0, "dtype": "uint8", "shape": [8, 8]},
                                 "b": int(rng.integers(-5, 5)), "seq": 1})
        if k == 0:
            header["msg_type"] = ["submit_request", "", "preview_pushx"][rng.integers(3)]
        elif k == 1:
            header[list(header)[rng.integers(5)]] = [3, None, [], {}, b"x"][rng.integers(5)]
        elif k == 2:
            content = forbidden[rng.integers(len(forbidden))]
        elif k == 3:
            content = msgpack.packb(["not", "a", "map"])
        parts = [msgpack.packb(header, use_bin_type=True), b"\x80", content]
        if k == 4:
            parts = parts[: rng.integers(1, 3)]  # too few frames
        return [DELIMITER, s.sign(parts), *parts]

    srv = start_server(tmp_path)
    events = []
    n = 120
    try:
        with Client(srv.connection_file, timeout=5) as c:
            sub = c.subscribe(events.append, topics=("preview_",))
            sock = c.socket(zmq.PUSH, "preview")
            try:
                for _ in range(n):
                    sock.send_multipart(push())
                    time.sleep(0.002)
                wait_until(lambda: len(events) >= n, timeout=10)
            finally:
                sock.close()
                sub.close()
            st = c.status()
    finally:
        srv.stop()
    assert [e.msg_type for e in events] == ["preview_error"] * n
    assert not [e for e in events if e.content["ename"] == "InternalError"]
    assert st["auth_failures"] == 0 and st["preview"]["errors"] == n


def test_an_error_quoting_a_huge_value_stays_short(tmp_path):
    state = DaemonState(jobs=JobQueue(tmp_path / "state"), state_dir=tmp_path / "state")
    huge = {"schema_version": 1, "passes": ["x" * 60_000] * 20}
    _, reply, _ = dispatch(state, plain("configure_request", {"config": huge}), SHELL)
    assert reply["status"] == "error" and reply["ename"] == "ConfigError", reply
    assert len(reply["evalue"]) <= 2000


_leaves = (st.none() | st.booleans() | st.integers(-2**63, 2**64 - 1)
           | st.floats(-3e38, 3e38) | st.text(max_size=300) | st.binary(max_size=300))
_values = st.recursive(_leaves, lambda kids: st.lists(kids, max_size=20)
                       | st.dictionaries(st.text(max_size=40), kids, max_size=20),
                       max_leaves=25)


def _count(v):
    if isinstance(v, list):
        return 1 + sum(_count(x) for x in v)
    if isinstance(v, dict):
        return 1 + sum(1 + _count(x) for x in v.values())
    return 1


@settings(max_examples=40, deadline=None, derandomize=True)
@given(st.dictionaries(st.text(max_size=20), _values, max_size=10),
       st.booleans())
def test_the_scan_accepts_what_msgpack_packs_and_counts_its_objects(content, single_float):
    from pairs_cl.daemon.protocol import scan_msgpack

    data = msgpack.packb(content, use_bin_type=True, use_single_float=single_float)
    assert scan_msgpack(data, max_objects=10**6, max_depth=10**3) == _count(content)
    assert Session("").deserialize([DELIMITER, b"", msgpack.packb(
        Session("").header("x")), b"\x80", data]).content == msgpack.unpackb(data)


def test_the_scan_refuses_truncated_msgpack():
    from pairs_cl.daemon.protocol import scan_msgpack

    data = msgpack.packb({"a": [1, "xyz", {"b": b"\0" * 300}, 2.5]}, use_bin_type=True)
    for n in range(len(data)):
        with pytest.raises(MessageError):
            scan_msgpack(data[:n], max_objects=100)
    with pytest.raises(MessageError, match="after the end"):
        scan_msgpack(data + b"\xc0", max_objects=100)
    assert scan_msgpack(data, max_objects=100) == 9  # map, key, list, 1, "xyz", map, key, bin, 2.5
