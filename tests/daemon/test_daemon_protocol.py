"""Message framing, signing and arrays, on plain lists of frames (no sockets)."""

from __future__ import annotations

import msgpack
import numpy as np
import pytest
import xarray as xr
from hypothesis import given, settings
from hypothesis import strategies as st

from pairs_cl.daemon.errors import (
    ArrayError,
    LimitError,
    MessageError,
    SignatureError,
    VersionError,
)
from pairs_cl.daemon.protocol import (
    DELIMITER,
    DTYPES,
    PROTOCOL_VERSION,
    Limits,
    Session,
    pack_array,
    pack_dataset,
    unpack_array,
    unpack_dataset,
)

KEY = "k" * 64


def roundtrip(frames, key=KEY, **kw):
    return Session(key, **kw).deserialize(frames)


def test_header_has_the_fields_of_the_protocol():
    s = Session(KEY)
    header, frames = s.serialize("info_request", {})
    assert set(header) == {"msg_id", "msg_type", "session", "date", "version"}
    assert header["version"] == PROTOCOL_VERSION and header["session"] == s.session
    assert header["date"].endswith("Z")
    assert frames[0] == DELIMITER and len(frames) == 5


def test_roundtrip_with_parent_and_buffers():
    s = Session(KEY)
    parent = s.header("submit_request")
    arr = np.arange(12, dtype=np.uint16).reshape(3, 4)
    buffers = []
    desc = pack_array(arr, buffers)
    header, frames = s.serialize("job_queued", {"a": desc, "n": [1, 2]}, parent=parent,
                                 buffers=buffers)
    msg = roundtrip([bytes(f) for f in frames])
    assert msg.header == header and msg.parent_header == parent
    assert msg.content["n"] == [1, 2]
    out = unpack_array(msg.content["a"], msg.buffers)
    np.testing.assert_array_equal(out, arr)
    assert not out.flags.writeable


def test_arrays_are_not_copied():
    arr = np.arange(1 << 16, dtype=np.float32)
    buffers = []
    pack_array(arr, buffers)
    assert np.shares_memory(np.frombuffer(buffers[0], np.float32), arr)
    out = unpack_array({"buffer": 0, "dtype": "float32", "shape": [1 << 16]}, buffers)
    assert np.shares_memory(out, arr)


def test_big_endian_arrays_travel_little_endian():
    arr = np.arange(6, dtype=">u2").reshape(2, 3)
    buffers = []
    desc = pack_array(arr, buffers)
    assert desc == {"buffer": 0, "dtype": "uint16", "shape": [2, 3]}
    assert bytes(buffers[0])[:2] == b"\x00\x00" and bytes(buffers[0])[2:4] == b"\x01\x00"
    np.testing.assert_array_equal(unpack_array(desc, buffers), arr)


def test_object_arrays_are_refused():
    with pytest.raises(ArrayError, match="dtype object"):
        pack_array(np.array([object()]), [])


@pytest.mark.parametrize("desc, match", [
    ({"buffer": 0, "dtype": "uint16", "shape": [3, 3]}, "holds 16 bytes but shape"),
    ({"buffer": 1, "dtype": "uint16", "shape": [2, 4]}, "index of one of the 1 buffers"),
    ({"buffer": 0, "dtype": "object", "shape": [2, 4]}, "dtype must be one of"),
    ({"buffer": 0, "dtype": "uint16", "shape": [-2, -4]}, "non-negative"),
    ({"buffer": 0, "dtype": "uint16", "shape": "2x4"}, "shape must be a list"),
    ({"buffer": True, "dtype": "uint16", "shape": [2, 4]}, "index"),
    ({"dtype": "uint16", "shape": [2, 4]}, "lacks buffer"),
    ([0, "uint16"], "must be a map"),
])
def test_bad_array_descriptors_say_what_is_wrong(desc, match):
    with pytest.raises(ArrayError, match=match):
        unpack_array(desc, [b"\0" * 16])


def test_array_limit_is_checked_before_the_bytes():
    lim = Limits(max_array_bytes=100)
    with pytest.raises(LimitError, match="max_array_bytes"):
        unpack_array({"buffer": 0, "dtype": "float64", "shape": [10**6, 10**6]}, [b""],
                     limits=lim)


def test_a_buffer_cannot_be_used_twice():
    used = set()
    d = {"buffer": 0, "dtype": "uint8", "shape": [4]}
    unpack_array(d, [b"abcd"], used=used)
    with pytest.raises(ArrayError, match="used by another"):
        unpack_array(d, [b"abcd"], used=used)


@settings(max_examples=50, deadline=None)
@given(st.sampled_from(DTYPES), st.lists(st.integers(0, 5), min_size=0, max_size=3),
       st.integers(0, 2**31))
def test_any_allowed_array_roundtrips(dtype, shape, seed):
    rng = np.random.default_rng(seed)
    arr = (rng.random(shape) * 100).astype(dtype)
    buffers = []
    desc = pack_array(arr, buffers)
    _, frames = Session(KEY).serialize("x", {"a": desc}, buffers=buffers)
    msg = roundtrip([bytes(f) for f in frames])
    np.testing.assert_array_equal(unpack_array(msg.content["a"], msg.buffers), arr)


def test_dataset_roundtrip():
    ds = xr.Dataset({"u": (("y", "x"), np.ones((2, 3), np.float32), {"units": "px"}),
                     "flags": (("y", "x"), np.zeros((2, 3), np.uint8))},
                    coords={"x": [8.0, 24.0, 40.0], "y": [8.0, 24.0]},
                    attrs={"config": "{}", "n": np.int64(3), "t": np.array([1, 2])})
    buffers = []
    desc = pack_dataset(ds, buffers)
    _, frames = Session(KEY).serialize("x", {"dataset": desc}, buffers=buffers)
    msg = roundtrip([bytes(f) for f in frames])
    out = unpack_dataset(msg.content["dataset"], msg.buffers)
    xr.testing.assert_identical(out, ds.assign_attrs(n=3, t=[1, 2]))


def test_dataset_roundtrip_keeps_cf_attributes_in_the_variables_type():
    """CF wants flag_masks / flag_values / _FillValue of the variable's own type; msgpack
    carries plain numbers, which come back as int64 unless cast (the control: a value
    that does not fit the type stays as it came)."""
    flags = xr.Variable(("y", "x"), np.zeros((2, 3), np.uint8),
                        {"flag_masks": np.array([1, 2, 128], np.uint8),
                         "flag_values": np.array([0, 300]), "_FillValue": 1.5})
    ds = xr.Dataset({"flags": flags})
    buffers = []
    desc = pack_dataset(ds, buffers)
    _, frames = Session(KEY).serialize("x", {"dataset": desc}, buffers=buffers)
    msg = roundtrip([bytes(f) for f in frames])
    attrs = unpack_dataset(msg.content["dataset"], msg.buffers)["flags"].attrs
    assert attrs["flag_masks"].dtype == np.uint8
    assert attrs["flag_masks"].tolist() == [1, 2, 128]
    assert attrs["flag_values"] == [0, 300]  # 300 does not fit uint8: left as a list
    assert attrs["_FillValue"] == 1.5


# -- signing ---------------------------------------------------------------------------
def test_unsigned_and_wrongly_signed_messages_are_refused():
    _, frames = Session("").serialize("info_request", {})
    with pytest.raises(SignatureError, match="unsigned"):
        roundtrip(frames)
    _, frames = Session("other").serialize("info_request", {})
    with pytest.raises(SignatureError, match="wrong signature"):
        roundtrip(frames)


def test_tampering_with_any_frame_breaks_the_signature():
    s = Session(KEY)
    buffers = []
    pack_array(np.zeros(4, np.uint8), buffers)
    _, frames = s.serialize("submit_request", {"x": 1}, buffers=buffers)
    frames = [bytes(f) for f in frames]
    for i in range(2, len(frames)):
        bad = list(frames)
        bad[i] = bad[i][:-1] + bytes([bad[i][-1] ^ 1]) if bad[i] else b"\x01"
        with pytest.raises(SignatureError):
            roundtrip(bad)


def test_replayed_messages_are_refused():
    receiver = Session(KEY)
    _, frames = Session(KEY).serialize("info_request", {})
    receiver.deserialize(frames)
    with pytest.raises(SignatureError, match="replayed"):
        receiver.deserialize(frames)


# -- malformed messages -------------------------------------------------------------------
def _frames(header=None, parent=b"\x80", content=b"\x80", n=None):
    h = Session("").header("info_request") if header is None else header
    frames = [DELIMITER, b"", msgpack.packb(h) if isinstance(h, dict) else h, parent, content]
    return frames[:n] if n else frames


@pytest.mark.parametrize("frames, err, match", [
    (_frames(n=3), MessageError, "at least 5"),
    (_frames(content=b"\xc1"), MessageError, "content is not valid msgpack"),
    (_frames(content=msgpack.packb([1, 2])), MessageError, "must be a msgpack map"),
    (_frames(header=b"\x92\x01\x02"), MessageError, "header must be a msgpack map"),
    (_frames(header={"msg_type": "x"}), MessageError, "header field 'msg_id'"),
    (_frames(header={**Session().header("x"), "version": "2.0"}), VersionError, "2.0"),
    (_frames(content=msgpack.packb({1: 2})), MessageError, "keys must be strings"),
    (_frames(content=msgpack.packb({"a": msgpack.ExtType(1, b"x")})), MessageError, "msgpack"),
])
def test_malformed_messages(frames, err, match):
    with pytest.raises(err, match=match):
        roundtrip(frames, key="")


def test_oversized_message_and_too_many_buffers():
    lim = Limits(max_message_bytes=1000, max_buffers=3)
    with pytest.raises(LimitError, match="max_message_bytes"):
        Session("", limits=lim).deserialize(_frames() + [b"x" * 1000])
    with pytest.raises(LimitError, match="max_buffers"):
        Session("", limits=lim).deserialize(_frames() + [b"x"] * 4)


def test_long_strings_are_refused():
    lim = Limits(max_string_bytes=100)
    with pytest.raises(MessageError, match="max_str_len"):
        Session("", limits=lim).deserialize(_frames(content=msgpack.packb({"p": "x" * 101})))


def test_no_delimiter_gives_the_identity_to_reply_to():
    with pytest.raises(MessageError) as info:
        Session.split_identities([b"peer", b"junk"])
    assert info.value.identities == [b"peer"]
    ids, rest = Session.split_identities([b"peer", DELIMITER, b"sig"])
    assert ids == [b"peer"] and rest == [DELIMITER, b"sig"]


def test_limits_are_validated():
    with pytest.raises(ValueError, match="max_pairs"):
        Limits(max_pairs=0)
