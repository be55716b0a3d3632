"""Tests of the policy channel's wire protocol (clo.runtime.protocol) and of the Observation
object the sandboxed child hands to policies. Fast."""
from __future__ import annotations

import io
import json
import os
import time

import numpy as np
import pytest

from clo.obs.observation import (Observation, ObservationExpired, ObservationFieldRemoved,
                                 UnknownObservationField)
from clo.runtime import protocol
from runtime_helpers import (REMOVED_MSG)


# ------------------------------------------------------------------------------------------
# protocol


def test_protocol_roundtrip_fd_and_stream():
    arrays = {
        "f64": np.linspace(0, 1, 7),
        "f32": np.arange(6, dtype=np.float32).reshape(2, 3),
        "i32": np.array([1, -2, 3], dtype=np.int32),
        "i64": np.array(5, dtype=np.int64),                    # 0-d
        "u8": np.arange(24, dtype=np.uint8).reshape(2, 3, 4),
        "b": np.array([True, False, True]),
        "empty": np.zeros((0, 3)),
        "strided": np.arange(20.0)[::3],                       # non-contiguous
        "big_endian": np.arange(4, dtype=">f8"),
    }
    header = {"op": "act", "step": 3, "instruction": "öffne", "nested": {"a": [1, 2.5, None]}}
    r, w = os.pipe()
    try:
        protocol.send(w, header, arrays)
        h, a = protocol.recv(r)
    finally:
        os.close(r)
        os.close(w)
    buf = io.BytesIO()
    protocol.send(buf, header, arrays)
    buf.seek(0)
    h2, a2 = protocol.recv(buf)
    for hh, aa in ((h, a), (h2, a2)):
        assert hh == header
        assert list(aa) == list(arrays)
        for k, v in arrays.items():
            assert aa[k].shape == v.shape and np.array_equal(aa[k], v), k
            assert not aa[k].flags.writeable
        assert aa["big_endian"].dtype == np.dtype("<f8")


def test_protocol_large_message_through_pipe_nonblocking():
    import threading
    img = np.random.default_rng(0).integers(0, 255, (480, 640, 3), dtype=np.uint8)
    r, w = os.pipe()
    os.set_blocking(w, False)
    out = {}
    t = threading.Thread(target=lambda: out.update(m=protocol.recv(r)))
    t.start()
    protocol.send(w, {"op": "field"}, {"value": img}, deadline=time.monotonic() + 10)
    t.join(10)
    os.close(r)
    os.close(w)
    assert np.array_equal(out["m"][1]["value"], img)


def test_fd_reader_back_to_back_and_large_messages():
    import threading
    r, w = os.pipe()
    big = np.arange(400_000, dtype=np.float32)            # 1.6 MB: the direct-read path
    msgs = [({"i": 0}, {"a": np.arange(3.0)}), ({"i": 1}, {}), ({"i": 2}, {"big": big}),
            ({"i": 3}, {"b": np.array([True])})]

    def writer():
        for h, a in msgs:
            protocol.send(w, h, a)

    t = threading.Thread(target=writer)
    t.start()
    reader = protocol.FdReader(r)
    got = [protocol.recv(reader, deadline=time.monotonic() + 10) for _ in msgs]
    t.join(10)
    os.close(r)
    os.close(w)
    assert [h["i"] for h, _ in got] == [0, 1, 2, 3]
    assert np.array_equal(got[2][1]["big"], big) and not got[2][1]["big"].flags.writeable
    assert np.array_equal(got[0][1]["a"], [0.0, 1.0, 2.0])
    assert got[0][1]["a"].ctypes.data % 8 == 0             # payload is 8-byte aligned
    with pytest.raises(ValueError):                         # bytes-backed: cannot be unlocked
        got[0][1]["a"].flags.writeable = True


def _raw(header_obj, payload=b"", magic=protocol.MAGIC, hlen=None, plen=None):
    hb = json.dumps(header_obj).encode()
    import struct
    return (struct.pack("<4sIQ", magic, len(hb) if hlen is None else hlen,
                        len(payload) if plen is None else plen) + hb + payload)


@pytest.mark.parametrize("data, match", [
    (_raw({"h": {}, "a": []}, magic=b"\x80\x04\x95X"), "bad magic"),      # a pickle opcode
    (_raw({"h": {}, "a": [["x", "object", [1]]]}, b"\0" * 8), "not allowed"),
    (_raw({"h": {}, "a": [["x", "float64", [3]]]}, b"\0" * 8), "do not fit"),
    (_raw({"h": {}, "a": [["x", "float64", [1]]]}, b"\0" * 16), "does not match"),
    (_raw({"h": {}, "a": [["x", "float64", [-1]]]}, b"\0" * 8), "bad shape"),
    (_raw({"h": {}, "a": [["x", "uint8", [1]], ["x", "uint8", [1]]]}, b"\0" * 9),
     "duplicate"),
    (_raw({"h": [], "a": []}), "JSON object"),
    (b"CLO1" + b"\x05\0\0\0" + b"\0" * 8 + b"{nope", "not valid JSON"),
    (_raw({"h": {}, "a": []}, plen=1 << 40), "exceeds"),
])
def test_protocol_rejects_malformed(data, match):
    with pytest.raises(protocol.ProtocolError, match=match):
        protocol.recv(io.BytesIO(data), max_size=1 << 20)


def test_protocol_truncated_and_unsendable():
    full = io.BytesIO()
    protocol.send(full, {"op": "x"}, {"a": np.zeros(100)})
    with pytest.raises(protocol.ChannelClosed):
        protocol.recv(io.BytesIO(full.getvalue()[:-10]))
    with pytest.raises(protocol.ChannelClosed):
        protocol.recv(io.BytesIO(b""))
    with pytest.raises(TypeError, match="not allowed"):
        protocol.send(io.BytesIO(), {}, {"o": np.array([object()])})
    with pytest.raises(TypeError, match="not allowed"):
        protocol.send(io.BytesIO(), {}, {"c": np.zeros(2, np.complex128)})
    with pytest.raises(TypeError, match="JSON"):
        protocol.send(io.BytesIO(), {"x": object()})
    with pytest.raises(ValueError, match="exceeds"):
        protocol.send(io.BytesIO(), {}, {"a": np.zeros(1000)}, max_size=1000)
    r, w = os.pipe()
    os.set_blocking(r, False)
    with pytest.raises(protocol.ChannelTimeout):
        protocol.recv(r, deadline=time.monotonic() + 0.05)
    os.close(r)
    os.close(w)


# ------------------------------------------------------------------------------------------
# Observation object (in-process unit test of the class the child uses)


def test_observation_mapping_semantics():
    calls = []
    img = np.zeros((2, 2, 3), np.uint8)
    obs = Observation({"a": np.ones(3)}, ["img"], {"depth": REMOVED_MSG},
                      fetch=lambda n: calls.append(n) or img)
    assert obs.keys() == ["a", "img"] and len(obs) == 2
    assert "img" in obs and "depth" not in obs and "zzz" not in obs
    assert calls == []
    assert obs["img"] is obs["img"] and calls == ["img"]
    assert not obs["img"].flags.writeable
    with pytest.raises(ObservationFieldRemoved) as ei:
        obs["depth"]
    assert str(ei.value) == REMOVED_MSG and isinstance(ei.value, KeyError)
    with pytest.raises(UnknownObservationField, match="available fields: a, img"):
        obs["zzz"]
    assert obs.get("depth", "dflt") == "dflt"
    with pytest.raises(TypeError):
        obs["a"] = 1
    obs2 = Observation({}, ["img"], {}, fetch=lambda n: img)
    obs2._expire()
    with pytest.raises(ObservationExpired):
        obs2["img"]
