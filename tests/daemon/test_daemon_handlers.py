"""The request handlers as plain functions: no sockets, no threads."""

from __future__ import annotations

import os

import numpy as np
import pytest

from pairs_cl.daemon import handlers
from pairs_cl.daemon.handlers import CONTROL, SHELL, DaemonState, dispatch, preview_item
from pairs_cl.daemon.jobs import JobQueue
from pairs_cl.daemon.protocol import Limits, Message, Session, pack_array
from pairs_cl.presets import preset

SESSION = Session("")


def msg(msg_type, content=None, buffers=()):
    return Message(SESSION.header(msg_type), {}, dict(content or {}), list(buffers))


def frames_msg(msg_type, pairs, **extra):
    buffers = []
    items = [{"a": pack_array(a, buffers), "b": pack_array(b, buffers)} for a, b in pairs]
    return msg(msg_type, {"frames": items, **extra}, buffers)


@pytest.fixture
def events():
    return []


@pytest.fixture
def state(tmp_path, data_dir, events):
    def publish(msg_type, content, parent=None, buffers=()):
        events.append((msg_type, content))

    return DaemonState(jobs=JobQueue(tmp_path / "state"), state_dir=tmp_path / "state",
                       allowed_dirs=(data_dir,), publish=publish, limits=Limits(max_pairs=10))


def call(state, m, table=SHELL):
    rtype, content, buffers = dispatch(state, m, table)
    return rtype, content


def ok(state, m, table=SHELL):
    rtype, content = call(state, m, table)
    assert content["status"] == "ok", content
    return content


def err(state, m, ename, match=None, table=SHELL):
    rtype, content = call(state, m, table)
    assert rtype.endswith("_reply")
    assert content["status"] == "error" and content["ename"] == ename, content
    assert content["evalue"]
    if match:
        assert match in content["evalue"], content["evalue"]
    return content


def test_info(state):
    c = ok(state, msg("info_request"))
    assert c["protocol_version"] == "1.6" and "preview" in c["presets"]
    assert c["allowed_dirs"] == [str(state.allowed_dirs[0])]
    assert c["config"] == preset("accurate").to_dict()


def test_every_request_type_gets_its_reply_type(state):
    assert dispatch(state, msg("info_request"), SHELL)[0] == "info_reply"
    assert dispatch(state, msg("heartbeat_request"), CONTROL)[0] == "heartbeat_reply"
    assert dispatch(state, msg("nonsense"), SHELL)[0] == "error_reply"


def test_unknown_types_and_wrong_channel(state):
    err(state, msg("frobnicate_request"), "UnknownMessageType", "frobnicate_request")
    err(state, msg("heartbeat_request"), "UnknownMessageType")
    err(state, msg("submit_request"), "UnknownMessageType", table=CONTROL)


def test_configure(state):
    c = ok(state, msg("configure_request", {"config": "accurate", "preview": "fast"}))
    assert state.config == preset("accurate") and state.preview_config == preset("fast")
    assert c["config"]["passes"][-1]["step"] == [8, 8]
    d = preset("fast").to_dict()
    d["passes"][0]["window"] = 13
    err(state, msg("configure_request", {"config": d}), "ConfigError", "even numbers")
    assert state.config == preset("accurate")  # unchanged on error
    err(state, msg("configure_request", {"config": "nope"}), "ConfigError", "unknown preset")
    err(state, msg("configure_request", {"config": 3}), "ConfigError", "preset name or")
    err(state, msg("configure_request", {"bogus": 1}), "ContentError", "bogus")


def test_submit_paths(state, data_dir, events):
    pairs = [[str(data_dir / "a0.tif"), str(data_dir / "b0.tif")]]
    c = ok(state, msg("submit_request", {"pairs": pairs, "config": "preview"}))
    job = state.jobs.get(c["job_id"])
    assert job.pairs == pairs and job.config == preset("preview").to_dict()
    assert events == [("job_queued", {"job_id": c["job_id"], "pairs_total": 1})]


def test_submit_arrays_are_stored_for_resume(state, pair):
    c = ok(state, frames_msg("submit_request", [pair]))
    job = state.jobs.get(c["job_id"])
    np.testing.assert_array_equal(np.load(job.pairs[0][0]), pair[0])


@pytest.mark.parametrize("content, ename, match", [
    ({}, "ContentError", "exactly one of"),
    ({"pairs": "a.tif"}, "ContentError", "must be a list"),
    ({"pairs": []}, "ContentError", "at least one pair"),
    ({"pairs": [["/x"]]}, "ContentError", "[path_a, path_b]"),
    ({"pairs": [[1, 2]]}, "ContentError", "non-empty string"),
    ({"pairs": [["a0.tif", "b0.tif"]]}, "PathError", "must be absolute"),
    ({"pairs": [["/etc/passwd", "/etc/passwd"]]}, "PathError", "outside the directories"),
    ({"pairs": [["/etc/passwd\0", "/x"]]}, "PathError", "cannot be used"),
    ({"pairs": [[]] * 11}, "LimitError", "max_pairs"),
    ({"pairs": [["/a", "/b"]], "config": {"passes": []}}, "ConfigError", "at least one pass"),
    ({"pairs": [["/a", "/b"]], "name": 5}, "ContentError", "'name' must be a string"),
    ({"frames": [{"a": 1}]}, "ArrayError", "frames[0].a must be a map"),
    ({"frames": [3]}, "ContentError", "frames[0] must be a map"),
])
def test_submit_refusals(state, content, ename, match):
    err(state, msg("submit_request", content), ename, match)
    assert state.jobs.summaries() == []


def test_paths_checked_after_resolving_symlinks(state, data_dir, tmp_path):
    outside = tmp_path / "secret.tif"
    outside.write_bytes(b"x")
    link = data_dir / "link.tif"
    os.symlink(outside, link)
    err(state, msg("submit_request", {"pairs": [[str(link), str(link)]]}), "PathError",
        "outside the directories")
    dotdot = str(data_dir / ".." / "secret.tif")
    err(state, msg("submit_request", {"pairs": [[dotdot, dotdot]]}), "PathError", "outside")


def test_missing_and_non_file_paths(state, data_dir):
    err(state, msg("submit_request", {"pairs": [[str(data_dir / "nope.tif")] * 2]}),
        "PathError", "does not exist")
    err(state, msg("submit_request", {"pairs": [[str(data_dir)] * 2]}), "PathError",
        "not a regular file")


def test_no_allowed_dirs_reads_no_paths(tmp_path):
    st = DaemonState(jobs=JobQueue(tmp_path / "s"), state_dir=tmp_path / "s")
    err(st, msg("submit_request", {"pairs": [["/a", "/b"]]}), "PathError", "--allow-dir")


def test_output_dir_must_be_allowed(state, data_dir, pair):
    err(state, frames_msg("submit_request", [pair], output_dir="/tmp/elsewhere"), "PathError",
        "outside")
    out = data_dir / "out"
    c = ok(state, frames_msg("submit_request", [pair], output_dir=str(out)))
    assert state.jobs.get(c["job_id"]).output_dir == str(out)
    err(state, frames_msg("submit_request", [pair], output_dir=str(out)), "PathError",
        "in use by job")
    state.jobs.cancel(c["job_id"])
    (out / "pair_00000.nc").write_bytes(b"")
    err(state, frames_msg("submit_request", [pair], output_dir=str(out)), "PathError",
        "already holds")


def test_frames_of_different_shapes_or_kinds(state, pair):
    a, b = pair
    err(state, frames_msg("submit_request", [(a, b[:64])]), "InputError", "different shapes")
    err(state, frames_msg("submit_request", [(a[0], b[0])]), "InputError", "2-D")
    # every real dtype of the wire format is a frame (pairs_cl.images.FRAME_DTYPES): one
    # policy, the engine's; only a non-2-D array or a mismatch is refused
    ok(state, frames_msg("submit_request", [(a.astype(np.int16), b.astype(np.int16))]))


def test_buffers_must_match_their_descriptors(state, pair):
    m = frames_msg("submit_request", [pair])
    m.buffers[1] = m.buffers[1][:-2]
    err(state, m, "ArrayError", "holds")
    m = frames_msg("submit_request", [pair])
    m.buffers.append(memoryview(b"extra"))
    err(state, m, "ArrayError", "not referred to")
    m = msg("info_request", {}, [memoryview(b"x")])
    err(state, m, "ArrayError", "takes no buffers")


def test_status_result_cancel_forget(state, pair):
    job_id = ok(state, frames_msg("submit_request", [pair]))["job_id"]
    s = ok(state, msg("status_request", {"job_id": job_id}))["job"]
    assert s["state"] == "queued" and s["pairs_total"] == 1
    all_ = ok(state, msg("status_request"))
    assert [j["job_id"] for j in all_["jobs"]] == [job_id]
    assert all_["preview"] == {"received": 0, "processed": 0, "dropped": 0, "errors": 0}
    err(state, msg("result_request", {"job_id": job_id, "pair": 0}), "NotFound", "not written")
    err(state, msg("result_request", {"job_id": job_id, "pair": 5}), "NotFound", "pairs 0 to 0")
    err(state, msg("result_request", {"job_id": job_id, "pair": "0"}), "ContentError", "integer")
    err(state, msg("forget_request", {"job_id": job_id}), "JobStateError", "cancel it first")
    assert ok(state, msg("cancel_request", {"job_id": job_id}), CONTROL)["state"] == "cancelled"
    assert ok(state, msg("resume_request", {"job_id": job_id}))["state"] == "queued"
    err(state, msg("resume_request", {"job_id": job_id}), "JobStateError", "queued")
    ok(state, msg("cancel_request", {"job_id": job_id}))
    ok(state, msg("forget_request", {"job_id": job_id, "delete_results": True}))
    err(state, msg("status_request", {"job_id": job_id}), "NotFound", "no job")
    err(state, msg("cancel_request", {}), "ContentError", "'job_id' is required")
    err(state, msg("cancel_request", {"job_id": ["x"]}), "ContentError", "must be a string")


def test_queue_limit(tmp_path, pair):
    st = DaemonState(jobs=JobQueue(tmp_path / "s", max_queued=2), state_dir=tmp_path / "s")
    for _ in range(2):
        ok(st, frames_msg("submit_request", [pair]))
    err(st, frames_msg("submit_request", [pair]), "LimitError", "max_queued_jobs")


def test_heartbeat_and_shutdown(state):
    c = ok(state, msg("heartbeat_request"), CONTROL)
    assert c["state"] == "idle" and c["queued"] == 0
    ok(state, msg("shutdown_request"), CONTROL)
    assert state.stopping.is_set()


def test_a_bug_in_a_handler_is_an_internal_error_reply(state, monkeypatch, caplog):
    def boom(state, m):
        raise ZeroDivisionError("oops")

    monkeypatch.setitem(handlers.SHELL, "info_request", boom)
    err(state, msg("info_request"), "InternalError", "oops")
    assert "internal error handling info_request" in caplog.text


def test_preview_item(state, pair):
    buffers = []
    content = {"a": pack_array(pair[0], buffers), "b": pack_array(pair[1], buffers), "seq": 7}
    item = preview_item(state, msg("preview_push", content, buffers))
    assert item.seq == 7 and item.a.shape == (128, 128)
    with pytest.raises(Exception, match="different shapes"):
        buffers = []
        content = {"a": pack_array(pair[0], buffers), "b": pack_array(pair[1][:8], buffers)}
        preview_item(state, msg("preview_push", content, buffers))
    with pytest.raises(Exception, match="preview_push only"):
        preview_item(state, msg("info_request"))
